"""The scripts as the user runs them: outputs, one-line errors with exit 2, determinism, resume."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from reproduce import fig5, fig6, paper, search, table1, targets
from reproduce.curves import SUSTAINED_PHASE_CYCLES, longest_positive_phase, positive_share
from reproduce.figures import figure_holds
from reproduce.runner import TABLE1_ROWS

REPO = Path(__file__).resolve().parents[1]
TINY = ["--cycles", "200", "--no-mlflow", "--no-progress"]


def run_script(name: str, args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "MLFLOW_TRACKING_URI"}
    env["MPLBACKEND"] = "Agg"
    return subprocess.run(
        [sys.executable, str(REPO / "reproduce" / f"{name}.py"), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.fixture(scope="module")
def table1_out(tmp_path_factory):
    """table1.py --runs 2 --cycles 200 --workers 2 (and baselines, 1 run each)."""
    tmp = tmp_path_factory.mktemp("table1")
    args = ["--runs", "2", "--workers", "2", "--baseline-runs", "1", "--out", "out", *TINY]
    proc = run_script("table1", args, tmp)
    assert proc.returncode == 0, proc.stderr
    return tmp, proc


def test_table1_writes_the_nine_rows(table1_out):
    tmp, proc = table1_out
    out = tmp / "out"
    doc = json.loads((out / "table1.json").read_text())
    assert list(doc["rows"]) == list(TABLE1_ROWS)
    for row in doc["rows"].values():
        assert set(row) == {"min", "max", "avg"} and row["min"] <= row["avg"] <= row["max"]
    assert [r["seed"] for r in doc["runs"]] == [0, 1]
    for r in doc["runs"]:
        assert set(TABLE1_ROWS) <= set(r) and "inhibitory_axons_local" in r["extra"]
    assert doc["config"]["cycles"] == 200 and doc["config"]["network"]
    assert set(doc["baselines"]) == {"random", "braitenberg", "handwired"}
    assert doc["baselines"]["braitenberg"]["rows"]["neurons"]["avg"] is None
    assert doc["baselines"]["handwired"]["rows"]["neurons"]["avg"] == 16.0
    assert doc["paper"]["total_reward"] == dict(
        zip(("min", "max", "avg"), paper.TABLE1["total_reward"], strict=True)
    )
    assert set(doc["in_paper_range"]) == set(TABLE1_ROWS)
    assert doc["sweep"] == {"ran": 5, "skipped": 0}
    rows = list(csv.reader((out / "table1.csv").open()))
    assert rows[0][:4] == ["row", "ours_min", "ours_max", "ours_avg"]
    assert [r[0] for r in rows[1:]] == list(TABLE1_ROWS)
    md = (out / "table1.md").read_text()
    assert "| Total reward |" in md and "Inhibitory axons split" in md
    assert "total_reward" in proc.stdout and "paper_avg" in proc.stdout
    assert len(list((out / "runs").glob("*.json"))) == 5
    # random and Braitenberg have no network; the hand-wired baseline has one
    assert len(list((out / "runs").glob("*.safetensors"))) == 3


def test_table1_is_independent_of_the_worker_count_and_resumes(table1_out):
    tmp, _ = table1_out
    args = ["--runs", "2", "--workers", "1", "--baseline-runs", "1", *TINY]
    proc = run_script("table1", [*args, "--out", "one"], tmp)
    assert proc.returncode == 0, proc.stderr
    two = json.loads((tmp / "out" / "table1.json").read_text())
    one = json.loads((tmp / "one" / "table1.json").read_text())
    assert one["runs"] == two["runs"] and one["rows"] == two["rows"]
    assert one["baselines"] == two["baselines"]
    # a second invocation on the same folder reuses every finished run
    proc = run_script("table1", [*args, "--out", "out"], tmp)
    assert proc.returncode == 0, proc.stderr
    again = json.loads((tmp / "out" / "table1.json").read_text())
    assert again["sweep"] == {"ran": 0, "skipped": 5}
    assert again["runs"] == two["runs"]
    assert "reused 5" in proc.stdout


@pytest.mark.parametrize("name", ["fig5", "fig6"])
def test_figure_scripts_write_png_and_json(tmp_path, name):
    proc = run_script(name, ["--seeds", "2", "--workers", "2", "--out", "o", *TINY], tmp_path)
    assert proc.returncode == 0, proc.stderr
    png, js = tmp_path / "o" / f"{name}.png", tmp_path / "o" / f"{name}.json"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    doc = json.loads(js.read_text())
    variants = 3 if name == "fig5" else 2
    assert len(doc["curves"]) == variants == len(doc["late_reward"])
    for c in doc["curves"].values():
        assert len(c["per_seed"]) == 2 and len(c["mean"]) == len(c["cycles"])
        assert all(
            lo <= m <= hi
            for lo, m, hi in zip(c["band95_lo"], c["mean"], c["band95_hi"], strict=True)
        )
    assert doc["late_positive_share"].keys() == doc["late_reward"].keys()
    for v in doc["late_positive_share"].values():
        assert len(v["per_seed"]) == 2 and all(0.0 <= x <= 1.0 for x in v["per_seed"])
    t = doc["test"]
    assert t["n"] == [2, 2] and "Welch" in t["test"] and t["welch_p"] is not None
    assert 0.0 <= t["welch_p"] <= 1.0
    assert "Welch" in proc.stdout and "p =" in proc.stdout
    if name == "fig6":
        flags = [c["network"]["local_inhibition"] for c in doc["configs"].values()]
        assert flags == [False, True]
    else:
        assert [c["reward"] for c in doc["configs"].values()] == ["run1", "run2", "run3"]


def test_positive_share_is_the_late_share_of_smoothed_reward_above_the_level():
    """Fig. 5's "most stable" measure: the share of the last quarter in which the 200-cycle
    smoothed reward is above 0.1."""
    still = np.zeros(4000)
    assert positive_share(still) == 0.0
    driving = np.full(4000, 0.5)
    driving[::100] = -1.0  # a crash every 10 s does not stop it from counting as positive
    assert positive_share(driving) == 1.0
    # Positive from cycle 3000 to 3499 only: the smoothed reward exceeds 0.1 once more than 40
    # of the last 200 cycles earned 0.5 (from cycle 3040) and until fewer than 40 do (3659).
    burst = np.zeros(4000)
    burst[3000:3500] = 0.5
    assert positive_share(burst) == pytest.approx(0.62, abs=0.002)
    assert positive_share(burst, level=0.3) < positive_share(burst)


def test_longest_positive_phase_counts_the_cycles_the_smoothed_reward_stays_above_the_level():
    """Fig. 6's strong form: a sustained positive phase is 1000 cycles of smoothed reward
    above 0.1; short periods of positive reward "by chance" do not make one."""
    assert longest_positive_phase(np.zeros(4000)) == 0
    assert longest_positive_phase(np.full(4000, 0.5)) == 4000
    # 0.5 in cycles 1000..1999: the 200-cycle mean exceeds 0.1 once more than 40 of its cycles
    # earned 0.5 (from cycle 1040) and until fewer than 41 do (cycle 2158): 1119 cycles
    burst = np.zeros(4000)
    burst[1000:2000] = 0.5
    assert longest_positive_phase(burst) == 1119 >= SUSTAINED_PHASE_CYCLES
    # short periods of positive reward, each 300 cycles, 1000 apart: none is sustained
    short = np.zeros(6000)
    for start in range(0, 6000, 1300):
        short[start : start + 300] = 0.5
    assert 0 < longest_positive_phase(short) < SUSTAINED_PHASE_CYCLES
    # the longest of two phases, not their sum
    two = np.concatenate([burst, np.zeros(1000), np.full(500, 0.5)])
    assert longest_positive_phase(two) == 1119
    assert longest_positive_phase(burst, level=0.3) < 1119


def test_a_figure_holds_when_its_variant_ends_highest_and_the_test_is_significant():
    def doc(late: dict[str, float], p: float | None) -> dict:
        return {"late_reward": {k: {"mean": v} for k, v in late.items()}, "test": {"welch_p": p}}

    run3_first = {"Run 1 (run1)": 0.1, "Run 2 (run2)": 0.05, "Run 3 (run3)": 0.3}
    assert figure_holds(doc(run3_first, 0.01), fig5.TEST_PAIR)
    assert not figure_holds(doc(run3_first, 0.2), fig5.TEST_PAIR)
    assert not figure_holds(doc(run3_first, None), fig5.TEST_PAIR)
    run2_first = run3_first | {"Run 2 (run2)": 0.4}  # above Run 1 significantly, but not first
    assert not figure_holds(doc(run2_first, 0.01), fig5.TEST_PAIR)
    assert figure_holds(doc({fig6.OFF: 0.0, fig6.ON: 0.2}, 0.04), fig6.TEST_PAIR)
    assert not figure_holds(doc({fig6.OFF: 0.3, fig6.ON: 0.2}, 0.04), fig6.TEST_PAIR)


BAD = [
    (table1, ["--runs", "0"], "--runs"),
    (table1, ["--runs", "many"], "--runs"),
    (table1, ["--cycles", "-5"], "--cycles"),
    (table1, ["--workers", "0"], "--workers"),
    (table1, ["--baseline-runs", "-1"], "--baseline-runs"),
    (table1, ["--bogus"], "--bogus"),
    (table1, ["--reward", "run9"], "--reward"),
    (table1, ["--map", "nowhere.map"], "nowhere.map"),
    (table1, ["--map", "office.txt"], "office.txt"),
    (table1, ["--set", "network.eta_a=5"], "network.eta_a"),
    (table1, ["--set", "network.nope=1"], "network.nope"),
    (table1, ["--set", "coding.motor_gain=fast"], "coding.motor_gain"),
    (table1, ["--set", "eta_a"], "KEY=VALUE"),
    (fig5, ["--seeds", "0"], "--seeds"),
    (fig5, ["--set", "reward=run1"], "reward"),
    (fig5, ["--reward", "run1"], "--reward"),
    (fig6, ["--set", "network.local_inhibition=false"], "local_inhibition"),
    (fig6, ["--set", "record_every=0"], "record_every"),
    (search, ["--seed", "42"], "seed 42 is held out"),
    (search, ["--worlds", "1001"], "'gen:1000' is a validation world"),
    (search, ["--set", "network.eta_a=0.1"], "--set network.eta_a: that key is searched"),
    (search, ["--set", "network.theta_R_negative=9"], "network.theta_R_negative: that key is"),
    (search, ["--world", "gen:3"], "--map/--world: the search runs on its training worlds"),
    (search, ["--crash-cost", "-1"], "--crash-cost -1.0: expected a finite number >= 0"),
    (search, ["--crash-cap", "-3"], "--crash-cap"),
    (search, ["--seeds", "1"], "--broken-seeds 2: expected at most --seeds 1"),
    (targets, ["--parts", "office,offfice"], "unknown part 'offfice'; expected some of office,"),
    (targets, ["--parts", "fig5,fig5"], "--parts 'fig5,fig5': expected each part once"),
    (targets, ["--seed", "60"], "seeds 60..109 leave the held-out seeds 0..99"),
    (targets, ["--parts", "fig6", "--fig-seeds", "101"], "expected --seed + --fig-seeds <= 100"),
    (targets, ["--fig-seeds", "0"], "--fig-seeds"),
    (targets, ["--world", "gen:3"], "--world: targets.py runs its own worlds"),
    (targets, ["--map", "x.map"], "--map: targets.py runs its own worlds"),
    (targets, ["--set", "world=gen:3"], "'world=gen:3': targets.py sets it itself"),
    (targets, ["--set", "start_pose=[0, 0, 0]"], "targets.py sets it itself"),
    (targets, ["--set", "network.local_inhibition=false"], "targets.py sets it itself"),
    (targets, ["--set", "reward=run1"], "targets.py sets it itself"),
    (targets, ["--worlds", "1001"], "--worlds 1001: count=1001; expected an int in 0..1000"),
    (targets, ["--amroffice", "nowhere.map"], "--amroffice 'nowhere.map'"),
    (targets, ["--cycles", "1"], "--cycles 1: too short for the broken sonar"),
]


@pytest.mark.parametrize("module, argv, needle", BAD, ids=[" ".join(b[1]) for b in BAD])
def test_bad_flags_exit_2_with_one_line_before_anything_is_written(
    module, argv, needle, tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    with pytest.raises(SystemExit) as stop:
        module.main([*argv, "--out", "o"])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error:" in err and needle in err
    assert list(tmp_path.iterdir()) == []  # no output folder, no mlflow.db


def test_bad_map_file_and_out_file_are_refused(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "broken.map").write_text("not a map\n")
    (tmp_path / "taken").write_text("")
    for argv, needle in ((["--map", "broken.map"], "2D-Map"), (["--out", "taken"], "taken")):
        with pytest.raises(SystemExit) as stop:
            table1.main([*argv, "--no-mlflow"])
        assert stop.value.code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and needle in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken.map", "taken"]


def test_a_bad_flag_from_the_real_command_line_is_one_stderr_line(tmp_path):
    proc = run_script("table1", ["--set", "network.eta_a=2"], tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stderr.startswith("table1.py: error: network.eta_a=2.0")
    assert list(tmp_path.iterdir()) == []
