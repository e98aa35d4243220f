"""reproduce/targets.py: the real script at tiny size (every part, 2 seeds x 300 cycles, 2
validation worlds), each target's verdict recomputed here from its figures and the stored
runs with the thresholds the targets state, its documents equal to the scripts' own, the
map-missing report, and seeds and worlds held out by construction."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from kinkit import shared_map
from scipy import stats
from scriptkit import finish, script_env, start_script

from reproduce import adapt, fig5, fig6, paper, table1, targets
from reproduce.config import ExperimentConfig
from reproduce.runner import TABLE1_ROWS
from reproduce.store import load_result, result_path
from sim import world_split

SIZES = ["--office-seeds", "2", "--amroffice-seeds", "2", "--worlds", "2", "--world-seeds", "2"]
SIZES += ["--sonar-seeds", "2", "--world-change-seeds", "2", "--fig-seeds", "2"]
TINY = [*SIZES, "--cycles", "300", "--workers", "2", "--no-progress"]
#: What the targets ask, as stated, written out here rather than read from the script.
STATED = {
    "office crashes": 6.0,
    "crashes": 13.0,
    "share of runs": 0.7,
    "twin share": 0.9,
    "alpha": 0.05,
    "hidden neurons": 3.0,
    "learned inhibition share": 0.2,
    "phase level": 0.1,
    "phase window": 200,
    "phase cycles": 1000,
}


@pytest.fixture(scope="module")
def targets_run(tmp_path_factory):
    """``targets.py`` at tiny size, every part, tracked in the default local store."""
    tmp = tmp_path_factory.mktemp("targets")
    out, err = finish(start_script("targets", TINY, tmp, script_env()), timeout=600)
    return tmp, json.loads((tmp / "out" / "targets.json").read_text()), out, err


# ---------------------------------------------------------------------- independent figures
def _mean(values) -> float:
    return sum(values) / len(values)


def _paired_p(a, b) -> float | None:
    d = np.asarray(a) - np.asarray(b)
    return None if np.std(d) <= 1e-12 else float(stats.ttest_rel(a, b).pvalue)


def _longest_phase(reward: np.ndarray) -> int:
    """Cycles in a row whose trailing mean over the last 200 cycles is above 0.1."""
    w, level = STATED["phase window"], STATED["phase level"]
    best = run = 0
    for t in range(len(reward)):
        if reward[max(0, t - w + 1) : t + 1].mean() > level:
            run += 1
            best = max(best, run)
        else:
            run = 0
    return best


def _table_figures(section: dict) -> dict[str, float]:
    runs = section["runs"]
    averages = {row: _mean([r[row] for r in runs]) for row in TABLE1_ROWS}
    in_band = sum(lo <= averages[row] <= hi for row, (lo, hi, _) in paper.TABLE1.items())
    return {
        "rows_in_band": in_band,
        "crashes": averages["crashes"],
        "rose": _mean([r["extra"]["reward_improved"] for r in runs]),
        "fell": _mean([r["extra"]["crashes_fell"] for r in runs]),
    }


def _stored_rewards(out: Path, section: dict) -> dict[str, list[np.ndarray]]:
    """Each figure variant's per-seed reward, read back from OUT/runs."""
    rewards = {}
    for label, stored in section["configs"].items():
        config = ExperimentConfig.from_dict(stored)
        rewards[label] = [
            load_result(result_path(out / "runs", config, s), network=False).records.cycle["reward"]
            for s in section["seeds"]
        ]
    return rewards


def _welch(a, b) -> float:
    return float(stats.ttest_ind(a, b, equal_var=False).pvalue)


def expected_verdicts(doc: dict, out: Path) -> dict[str, tuple[list, bool]]:
    """Each judged target's figures and verdict, computed here from the per-run values in
    the document and the runs stored in ``out``, against :data:`STATED`'s thresholds."""
    parts, alpha = doc["parts"], STATED["alpha"]
    want: dict[str, tuple[list, bool]] = {}
    for name, most in (("office", STATED["office crashes"]), ("amroffice", STATED["crashes"])):
        if parts[name]["status"] != "run":
            continue
        f = _table_figures(parts[name])
        want[f"{name}.rows_in_band"] = ([f["rows_in_band"]], f["rows_in_band"] == 9)
        want[f"{name}.crashes"] = ([f["crashes"]], f["crashes"] <= most)
        if name == "office":
            share = STATED["share of runs"]
            want["office.reward_rose"] = ([f["rose"]], f["rose"] >= share)
            want["office.crash_rate_fell"] = ([f["fell"]], f["fell"] >= share)
    f = _table_figures(parts["worlds"])
    want["worlds.rows_in_band"] = ([f["rows_in_band"]], f["rows_in_band"] == 9)
    want["worlds.crashes"] = ([f["crashes"]], f["crashes"] <= STATED["crashes"])

    pairs = parts["sonar"]["pairs"]
    late_b, late_i = [p["late_broken"] for p in pairs], [p["late_intact"] for p in pairs]
    after = [p["after_broken"] for p in pairs]
    ratio = _mean(late_b) / _mean(late_i) if _mean(late_i) > 0 else None
    want["sonar.late_share_of_twin"] = (
        [ratio],
        ratio is not None and ratio >= STATED["twin share"],
    )
    diff, p = _mean(late_b) - _mean(after), _paired_p(late_b, after)
    want["sonar.late_above_after_failure"] = ([diff, p], diff > 0 and p is not None and p < alpha)

    per_seed = parts["world_change"]["per_seed"]
    reward = {arm: [s["reward"][arm] for s in per_seed] for arm in adapt.ARMS}
    for other in ("frozen", "fresh"):
        diff = _mean(reward["continued"]) - _mean(reward[other])
        p = _paired_p(reward["continued"], reward[other])
        met = diff > 0 and p is not None and p < alpha
        want[f"world_change.continued_above_{other}"] = ([diff, p], met)

    office = parts["office"]["runs"]
    hidden = _mean([r["extra"]["hidden_neurons"] for r in office])
    learned = _mean([r["extra"]["inhibitory_axons_learned"] > 0 for r in office])
    want["growth.hidden_neurons"] = ([hidden], hidden >= STATED["hidden neurons"])
    want["growth.learned_inhibition"] = ([learned], learned >= STATED["learned inhibition share"])

    for name, (best, other) in (("fig5", fig5.TEST_PAIR), ("fig6", fig6.TEST_PAIR)):
        rewards = _stored_rewards(out, parts[name])
        late = {k: [float(r[-len(r) // 4 :].mean()) for r in v] for k, v in rewards.items()}
        margin = _mean(late[best]) - max(_mean(v) for k, v in late.items() if k != best)
        p = _welch(late[best], late[other])
        want[f"{name}.holds"] = ([margin, p], margin > 0 and p < alpha)
        if name == "fig6":
            phases = [_longest_phase(r) for r in rewards[fig6.OFF]]
            sustained = sum(n >= STATED["phase cycles"] for n in phases)
            want["fig6.strong_form"] = ([sustained], sustained == 0)
    return want


# ---------------------------------------------------------------------- the script
def test_every_target_is_reported_once_with_the_conditions_that_decide_it(targets_run) -> None:
    tmp, doc, stdout, stderr = targets_run
    assert [t["name"] for t in doc["targets"]] == list(targets.TARGETS)
    assert doc["selected"] == list(targets.PARTS) and set(doc["parts"]) == set(targets.PARTS)
    amroffice = "run" if shared_map().is_file() else "not run: map missing"
    for name, section in doc["parts"].items():
        assert section["status"] == (amroffice if name == "amroffice" else "run"), name
    for t in doc["targets"]:
        if t["part"] == "amroffice" and amroffice != "run":
            assert t["status"] == amroffice and t["met"] is None and t["conditions"] == []
            continue
        assert t["conditions"], t["name"]
        for c in t["conditions"]:
            assert set(c) == {"key", "quantity", "value", "relation", "threshold"}
            assert c["relation"] in (">=", "<=", ">", "<")
        assert t["status"] == ("met" if t["met"] else "not met")
        assert t["at_target_size"] is False  # 2 seeds x 300 cycles is not the targets' size
    s = doc["summary"]
    judged = [t for t in doc["targets"] if t["met"] is not None]
    assert s["judged"] == len(judged) == s["met"] + s["not_met"]
    assert s["met"] == sum(t["met"] for t in judged) and s["not_selected"] == 0
    assert s["judged"] + s["not_run"] == len(targets.TARGETS)
    assert doc["parts"]["office"]["size"] == {
        "office_seeds": 2,
        "cycles": 300,
        "target": {"office_seeds": 50, "cycles": 20000},
        "at_target_size": False,
    }
    assert doc["held_out"] == {"seeds": [0, 99], "worlds": ["gen:1000", "gen:1999"]}
    md = (tmp / "out" / "targets.md").read_text()
    for t in doc["targets"]:
        assert f"| `{t['name']}` |" in md
        assert t["name"] in stdout
    assert f"targets: {s['met']} of {s['judged']} judged met" in stdout
    assert "a check, not the result" in stdout
    # each (config, seed) ran once although the office runs serve five parts
    plan = next(line for line in stderr.splitlines() if " runs of " in line)
    runs = 2 + 4 + 4 + 6 + 4 + 2 + (2 if amroffice == "run" else 0)  # office first
    assert plan.startswith(f"targets.py: {runs} runs of 150 / 300 cycles")
    assert "office (also sonar, world change, growth, Fig. 5, Fig. 6)" in stderr


def test_each_verdict_agrees_with_its_figures_recomputed_from_the_runs(targets_run) -> None:
    tmp, doc, _, _ = targets_run
    want = expected_verdicts(doc, tmp / "out")
    got = {t["name"]: t for t in doc["targets"] if t["met"] is not None}
    assert set(want) == set(got)
    for name, (figures, met) in want.items():
        values = [c["value"] for c in got[name]["conditions"]]
        # (an undefined figure is None on both sides; pytest >= 9.2 refuses None in approx)
        assert [v is None for v in values] == [f is None for f in figures], name
        defined = [(v, f) for v, f in zip(values, figures, strict=True) if f is not None]
        assert [v for v, _ in defined] == pytest.approx(
            [f for _, f in defined], rel=1e-9, abs=1e-12
        ), name
        assert got[name]["met"] is met, name
    # the adaptation parts agree with adapt.py's own verdicts of the same documents
    sonar, world = doc["parts"]["sonar"], doc["parts"]["world_change"]
    assert (
        got["sonar.late_share_of_twin"]["met"]
        is sonar["targets"]["late_at_least_share_of_twin"]["met"]
    )
    assert (
        got["world_change.continued_above_fresh"]["met"]
        is world["targets"]["continued_above_fresh"]["met"]
    )


def test_the_amroffice_robot_starts_at_the_maps_dock(targets_run) -> None:
    _, doc, _, _ = targets_run
    section = doc["parts"]["amroffice"]
    if section["status"] != "run":
        assert section["map"].endswith("AMROffice.map") and not shared_map().is_file()
        return
    x, y, theta = section["dock_mm_deg"]
    assert section["start_pose"] == pytest.approx([x / 1000, y / 1000, math.radians(theta)])
    assert section["map"] == str(shared_map().resolve())
    assert {r["world"] for r in section["runs"]} == {section["map"]}


def test_the_parts_documents_are_the_scripts_own(targets_run, monkeypatch) -> None:
    """adapt.py, fig5.py, fig6.py and table1.py, run into the same folder, reuse every run
    and compute what the parts hold."""
    tmp, doc, _, _ = targets_run
    monkeypatch.chdir(tmp)
    common = ["--cycles", "300", "--out", "out", "--no-mlflow", "--no-progress"]
    parts = doc["parts"]
    sonar = adapt.main(["sonar", "--seeds", "2", *common])
    world = adapt.main(["world", "--seeds", "2", *common])
    for section, own in ((parts["sonar"], sonar), (parts["world_change"], world)):
        assert own["sweep"]["ran"] == 0
        for key in set(own) - {"args", "sweep"}:
            assert section[key] == own[key], key
    for module, name in ((fig5, "fig5"), (fig6, "fig6")):
        own = module.main(["--seeds", "2", *common])
        for key in set(own) - {"sweep"}:
            assert parts[name][key] == own[key], (name, key)
        verdict = next(t["met"] for t in doc["targets"] if t["name"] == f"{name}.holds")
        assert parts[name]["holds"] is verdict
    office = table1.main(["--runs", "2", "--baseline-runs", "0", *common])
    assert office["sweep"]["ran"] == 0
    for key in ("rows", "in_paper_range", "extra_rows", "learning"):
        assert parts["office"][key] == office[key], key


def test_a_second_invocation_reuses_every_run_and_its_mlflow_parent(targets_run) -> None:
    from mlflow import MlflowClient

    tmp, doc, _, _ = targets_run
    again, _ = finish(start_script("targets", TINY, tmp, script_env()), timeout=600)
    rerun = json.loads((tmp / "out" / "targets.json").read_text())
    runs = doc["sweep"]["ran"] + doc["sweep"]["skipped"]
    assert rerun["sweep"] == {"ran": 0, "skipped": runs} and f"reused {runs}" in again
    assert rerun["targets"] == doc["targets"]
    client = MlflowClient(tracking_uri=f"sqlite:///{tmp / 'mlflow.db'}")
    exp = client.get_experiment_by_name("targets")
    found = client.search_runs([exp.experiment_id])
    parents = [r for r in found if "mlflow.parentRunId" not in r.data.tags]
    children = [r for r in found if "mlflow.parentRunId" in r.data.tags]
    assert len(parents) == 1 and len(children) == runs
    (parent,) = parents
    ran = [p for p in targets.PARTS if p != "amroffice" or shared_map().is_file()]
    assert parent.data.tags["parts"] == ",".join(ran)  # (AMROffice runs only with its map)
    assert parent.data.metrics["targets.met"] == doc["summary"]["met"]
    for t in doc["targets"]:
        if t["met"] is not None:
            assert parent.data.metrics[f"{t['name']}.met"] == float(t["met"])
    office = [c for c in children if c.data.tags["variant"].startswith("office (also")]
    assert len(office) == 2
    assert office[0].data.tags["parts"] == "office,sonar,world_change,growth,fig5,fig6"


# ---------------------------------------------------------------------- without the map
def test_without_amroffice_its_part_is_reported_as_not_run(tmp_path) -> None:
    args = ["--parts", "amroffice", "--cycles", "300", "--no-mlflow", "--no-progress"]
    out, err = finish(start_script("targets", args, tmp_path, script_env(GROWSNN_SHARED="nowhere")))
    doc = json.loads((tmp_path / "out" / "targets.json").read_text())
    assert doc["parts"]["amroffice"] == {
        "status": "not run: map missing",
        "map": str(Path("nowhere") / "maps" / "AMROffice.map"),
    }
    for t in doc["targets"]:
        expected = "not run: map missing" if t["part"] == "amroffice" else "not selected"
        assert t["status"] == expected and t["met"] is None
    assert doc["summary"] | {"at_target_size": None} == {
        "targets": len(targets.TARGETS),
        "judged": 0,
        "met": 0,
        "not_met": 0,
        "not_run": 2,
        "not_selected": len(targets.TARGETS) - 2,
        "at_target_size": None,
    }
    assert "no AMROffice map at nowhere/maps/AMROffice.map" in err
    assert "targets.py: nothing to run" in err and "not run: map missing" in out


# ---------------------------------------------------------------------- held out
def test_seeds_and_worlds_are_held_out_by_construction(tmp_path, monkeypatch, capsys) -> None:
    """At the largest sizes the flags allow, every run's seed lies in 0..99 and every world
    is the office, AMROffice or a validation world: there is no flag that names another."""
    monkeypatch.chdir(tmp_path)
    most = ["--office-seeds", "100", "--amroffice-seeds", "100", "--sonar-seeds", "100"]
    most += ["--world-change-seeds", "100", "--fig-seeds", "100", "--worlds", "1000"]
    most += ["--world-seeds", "1", "--no-mlflow"]
    with pytest.raises(SystemExit) as stop:
        targets.main([*most, "--cycles", "300", "--dry-run"])
    assert stop.value.code == 0
    plan = json.loads(capsys.readouterr().out)
    worlds = set()
    for variant in plan["variants"]:
        assert set(variant["seeds"]) <= set(range(100)), variant["label"]
        world = variant["differs_from_config"].get("world", "office")
        worlds.add(world)
        assert (
            world == "office"
            or world.endswith("AMROffice.map")
            or (world_split(world) == "validation")
        ), world
    assert len([w for w in worlds if w.startswith("gen:")]) == 1000
    assert plan["runs"] == 100 * (1 + 1 + 2 + 3 + 2 + 1) + 1000 - 100 * (not shared_map().is_file())
    with pytest.raises(SystemExit) as stop:  # one seed more is refused
        targets.main([*most, "--seed", "1", "--out", "o"])
    assert stop.value.code == 2
    assert "leave the held-out seeds 0..99" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
