"""reproduce/adapt.py: the real script at tiny size (a broken sonar against intact twins, a
world change in three arms), its one-line errors and plan, the pieces it measures with, and
the comparison of a rerun with a stored document."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
from scriptkit import finish, script_env, start_script

from reproduce import adapt
from reproduce.batch import run_batch
from reproduce.config import ExperimentConfig
from reproduce.runner import CYCLE_COLUMNS, RunRecords, RunResult, run_one
from sim import SensorFault

TINY = ["--cycles", "300", "--seeds", "2", "--workers", "2", "--no-progress"]
TOPOLOGY = ("neurons", "excitatory_axons", "excitatory_dendrites", "inhibitory_axons")


@pytest.fixture(scope="module")
def sonar_run(tmp_path_factory):
    """``adapt.py sonar`` at 300 cycles, 2 seeds: sonars 1 and 2 dead from cycle 150."""
    tmp = tmp_path_factory.mktemp("sonar")
    out, _ = finish(start_script("adapt", ["sonar", *TINY, "--no-mlflow"], tmp, script_env()))
    return tmp, json.loads((tmp / "out" / "adapt_sonar.json").read_text()), out


@pytest.fixture(scope="module")
def world_run(tmp_path_factory):
    """``adapt.py world`` at 300 + 150 cycles, 2 seeds, tracked in the default local store."""
    tmp = tmp_path_factory.mktemp("world")
    out, _ = finish(start_script("adapt", ["world", *TINY], tmp, script_env()))
    return tmp, json.loads((tmp / "out" / "adapt_world.json").read_text()), out


# ---------------------------------------------------------------------- the script
def test_sonar_pairs_every_broken_run_with_its_intact_twin(sonar_run) -> None:
    tmp, doc, stdout = sonar_run
    assert (tmp / "out" / "adapt_sonar.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert doc["fault"] == {"kind": "dead", "from_cycle": 150, "value_m": None}
    assert doc["windows"] == {"after": [150, 180], "late": [225, 300]}  # defaults: /10, /4
    assert [(p["sonar"], p["seed"]) for p in doc["pairs"]] == [(1, 0), (1, 1), (2, 0), (2, 1)]
    assert all(p["identical_before_fault"] for p in doc["pairs"])
    intact = {r["seed"]: r for r in doc["runs"]["intact"]}
    for p in doc["pairs"]:
        assert p["gap"] == pytest.approx(p["late_broken"] - p["late_intact"], abs=1e-15)
        assert p["late_intact"] == pytest.approx(
            next(q["late_intact"] for q in doc["pairs"] if q["seed"] == p["seed"])
        )
        assert intact[p["seed"]]["crashes"] >= p["crashes_intact_from_fault"]
    assert doc["tests"]["gap"]["n"] == doc["summary"]["pairs"] == 4
    assert doc["targets"]["late_at_least_share_of_twin"]["share"] == adapt.TWIN_SHARE
    assert (
        set(doc["curves"])
        == set(doc["configs"])
        == {
            "intact",
            "sonar 1 dead from 150",
            "sonar 2 dead from 150",
        }
    )
    for c in doc["curves"].values():
        assert c["seeds"] == [0, 1] and len(c["per_seed"]) == 2
    faults = {label: c["faults"] for label, c in doc["configs"].items()}
    assert faults["intact"] == [] and faults["sonar 2 dead from 150"] == [
        {"sonar": 2, "kind": "dead", "from_cycle": 150, "value_m": None}
    ]
    assert "paired t p =" in stdout and "targets met:" in stdout


def test_sonar_is_resumable_and_the_same_one_run_at_a_time(sonar_run) -> None:
    tmp, doc, _ = sonar_run
    again, _ = finish(start_script("adapt", ["sonar", *TINY, "--no-mlflow"], tmp, script_env()))
    assert "reused 6 finished ones" in again
    rerun = json.loads((tmp / "out" / "adapt_sonar.json").read_text())
    assert rerun["sweep"] == {"ran": 0, "skipped": 6}
    args = ["sonar", *TINY, "--no-mlflow", "--batch", "off", "--workers", "1", "--out", "one"]
    finish(start_script("adapt", args, tmp, script_env()))
    one = json.loads((tmp / "one" / "adapt_sonar.json").read_text())
    for key in ("pairs", "summary", "tests", "targets", "curves", "runs", "configs"):
        assert one[key] == doc[key], key


def test_world_compares_the_three_arms_in_world_b(world_run) -> None:
    tmp, doc, stdout = world_run
    assert (tmp / "out" / "adapt_world.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert doc["worlds"] == {"a": "office", "b": "gen:1000"}
    assert doc["cycles"] == {"a": 300, "b": 150} and doc["window"] == [30, 150]
    assert [p["seed"] for p in doc["per_seed"]] == doc["seeds"] == [0, 1]
    assert set(doc["tests"]) == {"continued_vs_frozen", "continued_vs_fresh", "frozen_vs_fresh"}
    assert set(doc["targets"]) == {"continued_above_frozen", "continued_above_fresh"}
    configs = doc["configs"]
    trained = configs["trained in A"]
    assert configs["continued"]["continues"] == {"run": trained, "learning": True}
    assert configs["frozen"]["continues"] == {"run": trained, "learning": False}
    assert "continues" not in configs["fresh"] and configs["fresh"]["world"] == "gen:1000"
    runs = doc["runs"]
    for i in range(2):  # a frozen network ends as it was trained; its topology too
        assert [runs["frozen"][i][k] for k in TOPOLOGY] == [
            runs["trained in A"][i][k] for k in TOPOLOGY
        ]
    for arm in adapt.ARMS:
        assert doc["summary"]["reward_mean"][arm] == pytest.approx(
            np.mean([p["reward"][arm] for p in doc["per_seed"]])
        )
    assert "continued" in stdout and "targets met:" in stdout


def test_world_is_tracked_as_one_parent_with_a_nested_run_per_run(world_run) -> None:
    from mlflow import MlflowClient

    tmp, doc, _ = world_run
    client = MlflowClient(tracking_uri=f"sqlite:///{tmp / 'mlflow.db'}")
    exp = client.get_experiment_by_name("adapt")
    runs = client.search_runs([exp.experiment_id])
    parents = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]
    children = [r for r in runs if "mlflow.parentRunId" in r.data.tags]
    assert len(parents) == 1 and len(children) == 8
    (parent,) = parents
    assert parent.data.tags["adapt"] == "world" and parent.data.params["args.command"] == "world"
    assert parent.data.metrics["reward.continued.mean"] == pytest.approx(
        doc["summary"]["reward_mean"]["continued"]
    )
    variants = sorted(c.data.tags["variant"] for c in children)
    assert variants == sorted(["trained in A", *adapt.ARMS] * 2)
    frozen = next(c for c in children if c.data.tags["variant"] == "frozen")
    assert frozen.data.tags["phase"] == "B"
    assert frozen.data.params["continues.learning"] == "false"
    assert frozen.data.params["continues.run.world"] == "office"


# ---------------------------------------------------------------------- bad input, plan
BAD = [
    (["sonar", "--sonars", "7"], "--sonars '7': sonar 7 is not one of the robot's 0-5"),
    (["sonar", "--sonars", "1,x"], "--sonars '1,x': expected sonar indices 0-5"),
    (["sonar", "--sonars", "1,1"], "expected each sonar once"),
    (["sonar", "--fault-cycle", "300"], "--fault-cycle 300: expected a cycle inside the run"),
    (["sonar", "--late-cycles", "200"], "--late-cycles 200: expected at most the 150 cycles"),
    (["sonar", "--fault-cycle", "290", "--after-cycles", "20"], "ends beyond the run's 300"),
    (["sonar", "--stuck-at", "1"], "--stuck-at: only with --fault stuck"),
    (["sonar", "--fault", "stuck", "--stuck-at", "9"], "SensorFault.value_m=9.0"),
    (["sonar", "--set", "faults=[]"], "adapt.py sonar sets the faults itself"),
    (["world", "--world-b", "nowhere"], "--world-b 'nowhere': expected office, gen:SEED"),
    (["world", "--world-a", "gen:x"], "--world-a 'gen:x': world='gen:x'"),
    (["world", "--world-b", "missing.map"], "no such .map file"),
    (["world", "--map", "x.map"], "--map: adapt.py world takes --world-a and --world-b"),
    (["world", "--set", "world=gen:3"], "adapt.py world sets it itself"),
    (["world", "--b-skip", "150"], "--b-skip 150: expected fewer than the 150 cycles"),
    (["fault"], "expected a command, sonar or world, first (got 'fault')"),
    ([], "expected a command, sonar or world, first (got none)"),
]  # fmt: skip


@pytest.mark.parametrize("argv, needle", BAD, ids=[" ".join(b[0]) or "none" for b in BAD])
def test_bad_input_ends_with_one_line_and_exit_2_before_anything_is_written(
    argv, needle, tmp_path, monkeypatch, capsys
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    tail = ["--cycles", "300"] if argv else []
    with pytest.raises(SystemExit) as stop:
        adapt.main([*argv, *tail])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error: " in err and needle in err, err
    assert list(tmp_path.iterdir()) == []


def test_dry_run_prints_the_plan_of_both_phases_and_writes_nothing(
    tmp_path, monkeypatch, capsys
) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as stop:
        adapt.main(["world", *TINY, "--no-mlflow", "--dry-run"])
    assert stop.value.code == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert [v["label"] for v in doc["variants"]] == ["trained in A", *adapt.ARMS]
    assert doc["runs"] == 8 and doc["cycles"] == [150, 300]
    assert doc["args"]["batch"] == "auto"
    assert "trained in A" in captured.err and list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------- the pieces
def _result(config: ExperimentConfig, seed: int, reward: np.ndarray) -> RunResult:
    records = RunRecords.empty(len(reward))
    records.cycle["reward"][:] = reward
    return RunResult(config, seed, records, {}, None, [])


def test_each_broken_run_is_paired_with_the_intact_run_of_its_own_seed() -> None:
    intact = ExperimentConfig(cycles=100)
    broken = intact.replace(faults=(SensorFault(1, "dead", 40),))
    flat = np.full(100, 0.5)
    results = [
        _result(broken, 1, np.r_[np.zeros(40), np.full(10, -1.0), np.full(50, 0.2)]),
        _result(intact, 0, flat),
        _result(broken, 0, flat),
        _result(intact, 1, flat * 2),
    ]
    pairs = [
        adapt.sonar_pair(b, i, fault_cycle=40, after=10, late=25)
        for b, i in adapt.pair_runs(results, intact, [broken])
    ]
    assert [(p["sonar"], p["seed"]) for p in pairs] == [(1, 1), (1, 0)]
    seed1, seed0 = pairs
    assert seed1["late_intact"] == 1.0 and seed0["late_intact"] == 0.5  # its own twin's
    assert seed1["late_broken"] == pytest.approx(0.2) and seed1["after_broken"] == -1.0
    assert seed1["recovery"] == pytest.approx(1.2) and seed1["late_ratio"] == pytest.approx(0.2)
    assert seed0["gap"] == 0.0 and not seed0["affected"] and seed1["affected"]
    with pytest.raises(ValueError, match="seed 1: a broken run without its intact twin"):
        adapt.pair_runs(results[1:3], intact, [broken]) + adapt.pair_runs(
            results[:1], intact, [broken]
        )


def test_window_mean_refuses_a_window_outside_the_run() -> None:
    reward = np.arange(10.0)
    assert adapt.window_mean(reward, 8, 10) == 8.5
    with pytest.raises(ValueError, match=r"window \[5, 11\) outside the 10 cycles"):
        adapt.window_mean(reward, 5, 11)


@pytest.mark.parametrize("physics", ["dynamic", "kinematic"])
@pytest.mark.parametrize("kind", ["dead", "stuck"])
def test_a_broken_run_is_its_twin_bit_for_bit_until_the_fault_cycle(physics, kind) -> None:
    intact = ExperimentConfig(cycles=300).with_overrides([f"physics={physics}"])
    twin = run_one(intact, 3)
    seen = twin.records.cycle["sonar_1"]
    fail = 100 + int(np.argmax(seen[100:] < 5.0))  # a cycle where the sonar sees a wall
    assert seen[fail] < 5.0
    broken = intact.replace(faults=(SensorFault(1, kind, fail),))
    run = run_one(broken, 3)
    assert adapt.same_until(run.records, twin.records, fail)
    sonar = run.records.cycle["sonar_1"]
    if kind == "dead":
        assert np.all(sonar[fail:] == 5.0)
        assert not adapt.same_until(run.records, twin.records, fail + 1)  # the first reading
    else:
        assert np.all(sonar[fail:] == seen[fail])
        assert not adapt.same_until(run.records, twin.records, len(seen))
    if physics == "kinematic":  # the fleet's faults (a batch) too
        (batched,) = run_batch(broken, [3])
        for k in CYCLE_COLUMNS:
            assert batched.records.cycle[k].tobytes() == run.records.cycle[k].tobytes(), k


# ---------------------------------------------------------------------- regression
def test_a_rerun_of_some_seeds_matches_the_stored_document_and_a_change_is_named(
    sonar_run, tmp_path, monkeypatch
) -> None:
    _, stored, _ = sonar_run
    monkeypatch.chdir(tmp_path)
    argv = adapt.rerun_argv(stored, 1, tmp_path / "rerun")
    assert argv[0] == "sonar" and "--set" not in argv and "--seeds" in argv
    rerun = adapt.main([*argv, "--workers", "1"])
    assert rerun["seeds"] == [0]
    assert adapt.regression_differences(rerun, stored) == []
    changed = copy.deepcopy(stored)
    changed["pairs"][2]["late_broken"] += 1e-12  # sonar 2, seed 0
    changed["runs"]["intact"][0]["crashes"] += 1
    problems = adapt.regression_differences(rerun, changed)
    assert len(problems) == 2
    assert problems[0].startswith("pairs (2, 0):")
    assert problems[1] == "runs['intact'] seed 0: Table 1 values differ"
    other = copy.deepcopy(stored)
    other["configs"]["intact"]["cycles"] = 301
    assert adapt.regression_differences(rerun, other)[0].startswith("configs:")
    assert adapt.regression_differences(stored, stored) == []


def test_rerun_argv_repeats_every_flag_that_changes_what_runs() -> None:
    args = {**{k: None for k in adapt._RUN_ONLY_FLAGS}, "seeds": 10, "seed": 5, "cycles": 900}
    args |= {"set": ["physics=kinematic", "network.eta_a=0.05"], "no_mlflow": False}
    args |= {"world_b": "gen:1003", "b_skip": None, "dry_run": True}
    argv = adapt.rerun_argv({"experiment": "world", "args": args}, 2, Path("o"))
    assert argv == [
        "world", "--seed", "5", "--cycles", "900", "--set", "physics=kinematic",
        "network.eta_a=0.05", "--world-b", "gen:1003", "--seeds", "2", "--out", "o",
        "--no-mlflow", "--no-progress",
    ]  # fmt: skip
