"""Regression against the stored NEAT-against-growth comparison (reproduce/reference/).

* The reduced configuration (2 seeds; growing runs of 1500 cycles; NEAT 3 generations x 10
  genomes x 200 cycles; frozen tests of 500 cycles) is re-run and must give exactly the stored
  document: growing runs, NEAT's genomes (neat-python seeded per seed) and the frozen tests are
  all deterministic given configuration and seed, under any number of workers.
* The stored full-size comparison (`python reproduce/neat_vs_growth.py`'s defaults: 10 seeds
  each) is checked for its protocol and for what docs/results.md and README.md say it shows,
  and the docs must quote its figures, so that neither can go stale silently.
"""

from __future__ import annotations

from pathlib import Path

from references import REFERENCE, load_reference

from reproduce import neat_vs_growth
from reproduce.config import ExperimentConfig

REDUCED_ARGS = ["--seeds", "2", "--cycles", "1500", "--generations", "3", "--population", "10",
                "--evaluation-cycles", "200", "--test-cycles", "500"]  # fmt: skip


def test_reduced_comparison_reproduces_the_stored_document_exactly(tmp_path: Path) -> None:
    stored = load_reference("reduced_neat_vs_growth.json")
    args = [*REDUCED_ARGS, "--workers", "2", "--out", str(tmp_path), "--no-mlflow", "--no-progress"]
    doc = neat_vs_growth.main(args)
    for key in ("config", "neat_config"):
        assert doc[key] == stored[key], f"the reduced {key} changed"
    assert doc["seeds"] == stored["seeds"] == [0, 1]
    for method in ("growth", "neat"):
        assert doc[method]["runs"] == stored[method]["runs"], f"{method}'s runs changed"
        assert doc[method]["curves"] == stored[method]["curves"], f"{method}'s curves changed"
    assert doc["summary"] == stored["summary"]


# ------------------------------------------------ the stored full-size comparison
#: The full size of `python reproduce/neat_vs_growth.py` (its defaults).
FULL = {"seeds": 10, "cycles": 20000, "generations": 50, "population": 50, "evaluation": 1000}
#: A frozen test that drove less than this far in 20000 cycles was pinned at a wall.
PINNED_M = 200.0


def _full() -> dict:
    return load_reference("neat_vs_growth.json")


def test_full_reference_is_the_scripts_default_protocol() -> None:
    doc = _full()
    assert doc["seeds"] == list(range(FULL["seeds"]))
    default = ExperimentConfig().to_dict() | {"cycles": FULL["cycles"], "physics": "kinematic"}
    assert doc["config_hash"] == ExperimentConfig.from_dict(default).config_hash()
    ev = doc["neat_config"]
    assert (ev["generations"], ev["population_size"], ev["evaluation_cycles"]) == (
        FULL["generations"], FULL["population"], FULL["evaluation"])  # fmt: skip
    assert doc["test_cycles"] == FULL["cycles"] and doc["window"] == FULL["evaluation"]
    spent = FULL["generations"] * FULL["population"] * FULL["evaluation"]
    assert [r["robot_cycles"] for r in doc["neat"]["runs"]] == [spent] * FULL["seeds"]
    assert [r["robot_cycles"] for r in doc["growth"]["runs"]] == [FULL["cycles"]] * FULL["seeds"]


def test_full_reference_neat_spends_over_ten_times_the_experience_to_reach_each_level() -> None:
    """Both reach a smoothed reward of 0.2 and 0.3 on every seed; NEAT's first generation
    (50 000 robot-cycles) already holds such a genome, the growing run needs its first few
    thousand cycles."""
    s = _full()["summary"]
    for level in ("0.2", "0.3"):
        g, n = s["growth"][f"cycles_to_{level}"], s["neat"][f"cycles_to_{level}"]
        assert g["n"] == n["n"] == FULL["seeds"]
        assert n["median"] >= 10 * g["median"], (level, g["median"], n["median"])


def test_full_reference_evolved_fitness_does_not_carry_over_to_20000_frozen_cycles() -> None:
    """NEAT's best genomes earn ~0.93 per cycle in their 1000-cycle evaluation; frozen for
    20000 cycles in a validation world or with a dead sonar, both methods' controllers are
    mostly pinned at a wall after their first crash."""
    doc = _full()
    s = doc["summary"]
    assert s["neat"]["final_reward"]["lo"] > 0.9
    for method in ("growth", "neat"):
        for test in ("validation_world", "broken_sonar"):
            assert s[method][f"{test}.average_reward"]["mean"] < 0.1, (method, test)
            pinned = [r for r in doc[method]["runs"] if r["tests"][test]["distance_m"] < PINNED_M]
            assert len(pinned) >= 7, (method, test, len(pinned))


def test_docs_quote_the_stored_comparison() -> None:
    s = _full()["summary"]
    results = (REFERENCE.parent.parent / "docs" / "results.md").read_text(encoding="utf-8")
    readme = (REFERENCE.parent.parent / "README.md").read_text(encoding="utf-8")
    quoted = [
        f"{s['growth']['cycles_to_0.2']['median']:,.0f}",
        f"{s['neat']['cycles_to_0.2']['median']:,.0f}",
        f"{s['neat']['final_reward']['mean']:.3f}",
        f"{s['growth']['validation_world.average_reward']['mean']:.3f}",
        f"{s['neat']['validation_world.average_reward']['mean']:.3f}",
    ]
    for text in quoted:
        assert text in results, f"docs/results.md does not quote {text}"
    assert "neat_vs_growth" in readme and quoted[1] in readme
