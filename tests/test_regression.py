"""Regression against stored statistics (reproduce/reference/, see its README.md).

* The reduced configuration (2 runs x 1500 cycles + 1 run of each baseline) is re-run and must
  give exactly the stored Table 1 values: runs are deterministic given config and seed.
* The stored full-size Table 1 (50 x 20000, the defaults of `python reproduce/table1.py`) is
  checked against the paper's min–max bands: rows listed in FULL_IN_BAND must lie inside, and
  the rows we know do not (FULL_OUT_OF_BAND, explained in docs/results.md) must still be
  outside — so that docs/results.md and README.md cannot silently go stale either way.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from references import REFERENCE, load_reference

from reproduce import paper, table1
from reproduce.runner import TABLE1_ROWS

REDUCED_ARGS = ["--runs", "2", "--cycles", "1500", "--baseline-runs", "1", "--workers", "1"]


def test_reduced_configuration_reproduces_the_stored_statistics_exactly(tmp_path: Path) -> None:
    stored = load_reference("reduced_table1.json")
    doc = table1.main([*REDUCED_ARGS, "--out", str(tmp_path), "--no-mlflow", "--no-progress"])
    assert doc["config"] == stored["config"], "the reduced configuration changed"
    assert doc["seeds"] == stored["seeds"]
    for row in TABLE1_ROWS:
        assert doc["rows"][row] == stored["rows"][row], f"row {row} changed"
    assert doc["runs"] == stored["runs"]
    assert doc["baselines"] == stored["baselines"]


#: Every row is in band today; a row that leaves it moves from here to FULL_OUT_OF_BAND.
FULL_OUT_OF_BAND: set[str] = set()
FULL_IN_BAND = set(TABLE1_ROWS) - FULL_OUT_OF_BAND


def test_full_reference_is_the_paper_protocol() -> None:
    doc = load_reference("table1.json")
    assert len(doc["runs"]) == paper.TABLE1_RUNS
    assert doc["config"]["cycles"] == paper.TABLE1_CYCLES
    assert doc["config"]["controller"] == "growsnn" and doc["config"]["reward"] == "run3"
    assert doc["config"]["physics"] == "kinematic"  # the robot experiment's world


@pytest.mark.parametrize("row", TABLE1_ROWS)
def test_full_reference_rows_against_the_paper_bands(row: str) -> None:
    assert FULL_OUT_OF_BAND <= set(TABLE1_ROWS), FULL_OUT_OF_BAND - set(TABLE1_ROWS)
    doc = load_reference("table1.json")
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
    doc = load_reference("table1.json")
    runs = doc["runs"]
    improved = sum(
        r["extra"]["reward_last_quarter"] > r["extra"]["reward_first_quarter"] for r in runs
    )
    assert improved > len(runs) / 2, f"reward improved in only {improved}/{len(runs)} runs"
    ours = doc["rows"]["average_reward"]["avg"]
    random_avg = doc["baselines"]["random"]["rows"]["average_reward"]["avg"]
    assert ours > random_avg
    beat = sum(r["average_reward"] > random_avg for r in runs)
    assert beat >= 0.9 * len(runs), f"only {beat}/{len(runs)} runs beat the random controller"
    results = (REFERENCE.parent.parent / "docs" / "results.md").read_text(encoding="utf-8")
    quoted = f"{beat} of the 50 runs' average reward is above the random controller's"
    assert quoted in " ".join(results.split())


def test_full_reference_crashes_and_docs_quote_them() -> None:
    """docs/results.md and README: delayed punishment took the crashes from 117 to 38.7, class
    axons where punished from there to the stored figure, and the crash rate falls within a
    run in about half the runs."""
    doc = load_reference("table1.json")
    crashes = doc["rows"]["crashes"]["avg"]
    fell = doc["learning"]["crash_rate_fell"]
    assert crashes < 0.8 * 38.70  # the table with delayed punishment alone had 38.70
    assert 0.4 * len(doc["runs"]) <= fell <= 0.6 * len(doc["runs"])
    readme = (REFERENCE.parent.parent / "README.md").read_text(encoding="utf-8")
    results = (REFERENCE.parent.parent / "docs" / "results.md").read_text(encoding="utf-8")
    for text in (readme, results):
        assert f"**{crashes:.2f}**" in text and f"fell in **{fell}/50** runs" in text


def test_full_reference_inhibition_initial_plus_learned_is_the_papers_row() -> None:
    """docs/results.md: Table 1's inhibitory row (4-7) matches the 4 initial local axons plus
    the learned ones, not our whole local-inhibition web."""
    doc = load_reference("table1.json")
    lo, hi, _ = paper.TABLE1["inhibitory_axons"]
    learned = [4 + r["extra"]["inhibitory_axons_learned"] for r in doc["runs"]]
    assert lo <= sum(learned) / len(learned) <= hi
    local = sum(r["extra"]["inhibitory_axons_local"] for r in doc["runs"]) / len(doc["runs"])
    results = (REFERENCE.parent.parent / "docs" / "results.md").read_text(encoding="utf-8")
    quoted = f"{local:.2f} local + {sum(learned) / len(learned) - 4:.2f} learned on average"
    assert quoted in " ".join(results.split()), f"docs/results.md does not say {quoted!r}"


def test_stored_fig6_favours_local_inhibition_without_significance_and_docs_say_so() -> None:
    """docs/results.md: in the kinematic world Fig. 6 (local inhibition beats none) holds in
    the mean over 5 seeds but not at 5 % by Welch's test or the rank test. The paper's
    stronger claim (no phase of significant positive feedback at all without it) fails for
    two seeds, whose first quarter is positive (the crossed layout's start): the docs say so
    and name them."""
    better, worse = "Run 2: local inhibition", "Run 1: no local inhibition"
    doc = load_reference("fig6.json")
    test = doc["test"]
    assert test["groups"] == [better, worse]
    assert test["n"] == [5, 5] and test["difference"] > 0
    assert test["welch_p"] > 0.05 and test["mannwhitney_p"] > 0.05
    good_start = [r["seed"] for r in doc["runs"][worse] if r["extra"]["reward_first_quarter"] > 0.2]
    assert good_start == [1, 4]
    results = " ".join((REFERENCE.parent.parent / "docs" / "results.md").read_text().split())
    assert f"Welch p = **{test['welch_p']:.2g}**" in results
    assert f"(Mann–Whitney p = {test['mannwhitney_p']:.3f}" in results
    assert "**does not hold for every seed**: two of the five robots" in results
    assert "(seeds 1 and 4:" in results
    assert {better, worse} <= set(doc["runs"]) and all(
        len(doc["runs"][g]) == 5 for g in (better, worse)
    )


def test_stored_fig5_ranks_run3_first_and_docs_quote_its_test() -> None:
    """docs/results.md: in Fig. 5's stored data Run 3 ends with the highest late reward, as in
    the paper, but Run 1 is above Run 2 and Run 3 against Run 1 is not significant over 5
    seeds (Welch); the p-value the docs quote is the stored one."""
    doc = load_reference("fig5.json")
    late = {g: v["mean"] for g, v in doc["late_reward"].items()}
    assert late["Run 3 (run3)"] > late["Run 1 (run1)"] > late["Run 2 (run2)"]
    test = doc["test"]
    assert test["groups"] == ["Run 3 (run3)", "Run 1 (run1)"] and test["n"] == [5, 5]
    assert test["difference"] > 0 and test["welch_p"] > 0.05
    results = (REFERENCE.parent.parent / "docs" / "results.md").read_text(encoding="utf-8")
    assert f"p = **{test['welch_p']:.3f}**" in results, "docs/results.md quotes another p"


AMROFFICE_IN_BAND = {
    "max_speed",
    "average_speed",
    "neurons",
    "excitatory_dendrites",
    "inhibitory_axons",
}


@pytest.mark.parametrize("row", TABLE1_ROWS)
def test_stored_amroffice_table_rows_against_the_paper_bands(row: str) -> None:
    """docs/results.md: in the paper's own world (AMROffice.map, enclosed) the defaults do not
    learn the task — reward and crash rows out of band, speeds, topology and inhibition in."""
    doc = load_reference("table1_amroffice.json")
    assert doc["config"]["world"].endswith("AMROffice.map")
    assert len(doc["runs"]) == paper.TABLE1_RUNS
    assert doc["config"]["cycles"] == paper.TABLE1_CYCLES
    lo, hi, _ = paper.TABLE1[row]
    avg = doc["rows"][row]["avg"]
    assert (lo <= avg <= hi) == (row in AMROFFICE_IN_BAND), f"{row}: {avg:.2f} vs [{lo}, {hi}]"
    readme = (REFERENCE.parent.parent / "README.md").read_text(encoding="utf-8")
    assert f"only {len(AMROFFICE_IN_BAND)} of 9 rows are in band" in " ".join(readme.split())


def test_stored_amroffice_table_does_not_learn_and_docs_say_so() -> None:
    """docs/results.md: in AMROffice the reward rises in about half the runs but stays below
    zero, just above the random controller's; the crash rate falls in a third of them, and
    the crashes stay far outside the paper's band."""
    doc = load_reference("table1_amroffice.json")
    learning = doc["learning"]
    assert 0.4 * len(doc["runs"]) <= learning["reward_improved"] <= 0.6 * len(doc["runs"])
    assert 0.2 * len(doc["runs"]) <= learning["crash_rate_fell"] <= 0.4 * len(doc["runs"])
    assert doc["rows"]["crashes"]["avg"] > 3 * paper.TABLE1["crashes"][1]
    ours = doc["rows"]["average_reward"]["avg"]
    assert doc["baselines"]["random"]["rows"]["average_reward"]["avg"] < ours < 0.0
    n, fell = learning["reward_improved"], learning["crash_rate_fell"]
    readme = (REFERENCE.parent.parent / "README.md").read_text(encoding="utf-8")
    assert f"reward improving in {n}/50 runs" in readme
    results = (REFERENCE.parent.parent / "docs" / "results.md").read_text(encoding="utf-8")
    results = " ".join(results.split())
    assert f"first's in {n}/50 runs" in results and f"crash rate falls in {fell}/50 runs" in results


def test_stored_fig5_at_ten_seeds_ranks_run3_first_and_docs_quote_its_test() -> None:
    """docs/results.md: at 10 seeds (the fixed protocol, the stored 5 included) and at 20
    (first run post hoc, after a 10-seed test had failed, and said so) Run 3 ends with the
    highest late reward, and Run 3 vs Run 1 is not significant at 5 % (Welch) at either size."""
    doc = load_reference("fig5_10seeds.json")
    five = load_reference("fig5.json")
    twenty = load_reference("fig5_20seeds.json")
    late = {g: v["mean"] for g, v in doc["late_reward"].items()}
    assert late["Run 3 (run3)"] > max(late["Run 2 (run2)"], late["Run 1 (run1)"])
    test = doc["test"]
    assert test["groups"] == ["Run 3 (run3)", "Run 1 (run1)"] and test["n"] == [10, 10]
    assert test["difference"] > 0 and test["welch_p"] > 0.05
    for group, late5 in five["late_reward"].items():  # the first 5 seeds are the stored ones
        assert doc["late_reward"][group]["per_seed"][:5] == late5["per_seed"]
        assert (
            twenty["late_reward"][group]["per_seed"][:10] == doc["late_reward"][group]["per_seed"]
        )
    late20 = {g: v["mean"] for g, v in twenty["late_reward"].items()}
    assert late20["Run 3 (run3)"] > max(late20["Run 2 (run2)"], late20["Run 1 (run1)"])
    assert twenty["test"]["n"] == [20, 20] and twenty["test"]["welch_p"] > 0.05
    results = (REFERENCE.parent.parent / "docs" / "results.md").read_text(encoding="utf-8")
    results = " ".join(results.split())
    # "most stable": Run 3 spends the largest share of its last quarter in positive feedback
    for stored in (five, doc, twenty):
        share = {g: v["mean"] for g, v in stored["late_positive_share"].items()}
        assert share["Run 3 (run3)"] > max(share["Run 2 (run2)"], share["Run 1 (run1)"])
        quoted = " / ".join(
            f"{share[g]:.2f}" for g in ("Run 1 (run1)", "Run 2 (run2)", "Run 3 (run3)")
        )
        assert quoted in results, f"docs/results.md does not quote the positive shares {quoted}"
    assert f"Welch p = **{test['welch_p']:.2g}**" in results, "docs/results.md quotes another p"
    assert f"Welch p = **{twenty['test']['welch_p']:.2g}**" in results
    assert "not significant at 10 seeds either" in results and "post hoc" in results


def test_stored_handwired_learning_loses_its_reward_to_class_axons_and_docs_say_so() -> None:
    """docs/results.md, "What the learning does to a good controller": the hand-wired SNN is in
    the paper's crash band; started from it, learning without class axons nearly keeps it; at
    the default class-axon rate (class axons where punished) the crashes leave the paper's band
    and the reward falls to under 60 % of the hand wiring's."""
    hand = load_reference("table1.json")["baselines"]["handwired"]["rows"]
    lo, hi, _ = paper.TABLE1["crashes"]
    assert lo <= hand["crashes"]["avg"] <= hi
    doc = load_reference("handwired_learning.json")
    assert doc["config"]["controller"] == "handwired_learning" and len(doc["seeds"]) == 8
    assert doc["config"]["network"]["class_axons_where_punished"] is True
    by_rate = {float(p["values"]["network.class_axon_rate"]): p["summary"] for p in doc["points"]}
    default_rate = load_reference("table1.json")["config"]["network"]["class_axon_rate"]
    kept, learned = by_rate[0.0], by_rate[default_rate]
    assert kept["crashes"]["mean"] <= max(2, 2 * hand["crashes"]["avg"])
    assert kept["average_reward"]["mean"] > 0.9 * hand["average_reward"]["avg"]
    assert learned["crashes"]["mean"] > hi
    assert learned["average_reward"]["mean"] < 0.6 * hand["average_reward"]["avg"]
    results = (REFERENCE.parent.parent / "docs" / "results.md").read_text(encoding="utf-8")
    kept_row = f"**{kept['average_reward']['mean']:.3f}** | **{kept['crashes']['mean']:.0f}**"
    assert kept_row in results
    assert f"**{learned['average_reward']['mean']:.3f} ± " in results
    assert f"**{learned['crashes']['mean']:.0f} ± " in results
