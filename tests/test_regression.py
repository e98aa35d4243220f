"""Regression against stored statistics (reproduce/reference/, see its README.md).

* The reduced configuration (2 runs x 1500 cycles + 1 run of each baseline) is re-run and must
  give exactly the stored Table 1 values: runs are deterministic given config and seed.
* The stored full-size Table 1 (50 x 20000, the defaults of `python reproduce/table1.py`) is
  checked against the paper's min–max bands: rows listed in FULL_IN_BAND must lie inside, and
  the rows we know do not (FULL_OUT_OF_BAND, explained in docs/results.md) must still be
  outside — so that docs/results.md and README.md cannot silently go stale either way.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from reproduce import paper, table1
from reproduce.runner import TABLE1_ROWS

REFERENCE = Path(__file__).resolve().parent.parent / "reproduce" / "reference"
REDUCED_ARGS = ["--runs", "2", "--cycles", "1500", "--baseline-runs", "1", "--workers", "1"]


def _load(name: str) -> dict:
    path = REFERENCE / name
    assert path.is_file(), f"{path} is missing: regenerate it (reproduce/reference/README.md)"
    return json.loads(path.read_text(encoding="utf-8"))


def test_reduced_configuration_reproduces_the_stored_statistics_exactly(tmp_path: Path) -> None:
    stored = _load("reduced_table1.json")
    doc = table1.main([*REDUCED_ARGS, "--out", str(tmp_path), "--no-mlflow", "--no-progress"])
    assert doc["config"] == stored["config"], "the reduced configuration changed"
    assert doc["seeds"] == stored["seeds"]
    for row in TABLE1_ROWS:
        assert doc["rows"][row] == stored["rows"][row], f"row {row} changed"
    assert doc["runs"] == stored["runs"]
    assert doc["baselines"] == stored["baselines"]


FULL_IN_BAND = {
    "total_reward",
    "average_reward",
    "max_speed",
    "average_speed",
    "neurons",
    "excitatory_axons",
    "excitatory_dendrites",
}
FULL_OUT_OF_BAND = {"crashes", "inhibitory_axons"}


def test_full_reference_is_the_paper_protocol() -> None:
    doc = _load("table1.json")
    assert len(doc["runs"]) == paper.TABLE1_RUNS
    assert doc["config"]["cycles"] == paper.TABLE1_CYCLES
    assert doc["config"]["controller"] == "growsnn" and doc["config"]["reward"] == "run3"


@pytest.mark.parametrize("row", TABLE1_ROWS)
def test_full_reference_rows_against_the_paper_bands(row: str) -> None:
    assert FULL_IN_BAND | FULL_OUT_OF_BAND == set(TABLE1_ROWS)
    doc = _load("table1.json")
    avg = doc["rows"][row]["avg"]
    lo, hi, _ = paper.TABLE1[row]
    assert math.isfinite(avg)
    inside = lo <= avg <= hi
    if row in FULL_IN_BAND:
        assert inside, f"{row}: our 50-run average {avg:.2f} left the paper's [{lo}, {hi}]"
    else:
        assert not inside, (
            f"{row}: our average {avg:.2f} is now inside [{lo}, {hi}]: move it to FULL_IN_BAND "
            "and update docs/results.md"
        )


def test_full_reference_shows_learning_against_the_random_baseline() -> None:
    doc = _load("table1.json")
    runs = doc["runs"]
    improved = sum(
        r["extra"]["reward_last_quarter"] > r["extra"]["reward_first_quarter"] for r in runs
    )
    assert improved > len(runs) / 2, f"reward improved in only {improved}/{len(runs)} runs"
    ours = doc["rows"]["average_reward"]["avg"]
    random_avg = doc["baselines"]["random"]["rows"]["average_reward"]["avg"]
    assert ours > random_avg
    assert all(r["average_reward"] > random_avg for r in runs), "a run did worse than random"


def test_full_reference_inhibition_initial_plus_learned_is_the_papers_row() -> None:
    """docs/results.md: Table 1's inhibitory row (4-7) matches the 4 initial local axons plus
    the learned ones, not our whole local-inhibition web."""
    doc = _load("table1.json")
    lo, hi, _ = paper.TABLE1["inhibitory_axons"]
    learned = [4 + r["extra"]["inhibitory_axons_learned"] for r in doc["runs"]]
    assert lo <= sum(learned) / len(learned) <= hi


@pytest.mark.parametrize(
    ("name", "better", "worse"),
    [("fig5.json", "Run 3 (run3)", "Run 1 (run1)"), ("fig6.json", "Run 2: local inhibition",
     "Run 1: no local inhibition")],
)  # fmt: skip
def test_stored_figures_support_the_papers_claims(name: str, better: str, worse: str) -> None:
    """docs/results.md: Fig. 5 (run3 beats run1) and Fig. 6 (local inhibition beats none)
    hold over 5 seeds at p < 0.05 in the stored full-size data."""
    doc = _load(name)
    test = doc["test"]
    assert test["groups"] == [better, worse]
    assert test["n"] == [5, 5] and test["difference"] > 0
    assert test["welch_p"] < 0.05 and test["mannwhitney_p"] < 0.05
    assert {better, worse} <= set(doc["runs"]) and all(
        len(doc["runs"][g]) == 5 for g in (better, worse)
    )
