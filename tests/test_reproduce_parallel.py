"""reproduce.parallel: stored results, resume, order and worker-count independence."""

from __future__ import annotations

import json

import numpy as np
import pytest

import growsnn_torch
from reproduce.config import ExperimentConfig
from reproduce.parallel import is_finished, load_result, result_path, run_many, save_result
from reproduce.runner import run_one
from sim import WanderConfig

CFG = ExperimentConfig(cycles=120)


def test_saved_result_round_trips(tmp_path):
    r = run_one(CFG, 2)
    path = save_result(r, tmp_path)
    assert path == result_path(tmp_path, CFG, 2)
    assert path.name == f"{CFG.config_hash()}_2.json"
    names = sorted(p.name for p in tmp_path.iterdir())
    stem = f"{CFG.config_hash()}_2"
    assert names == sorted(f"{stem}{s}" for s in (".json", ".npz", ".safetensors", ".events.jsonl"))
    back = load_result(path)
    assert back.config == CFG and back.seed == 2 and back.table1 == r.table1
    for k, v in r.records.cycle.items():
        assert np.array_equal(v, back.records.cycle[k])
    for k, v in r.records.size.items():
        assert np.array_equal(v, back.records.size[k])
    assert back.events == r.events
    assert back.network.summary() == r.network.summary()
    assert growsnn_torch.checkpoint.to_bytes(back.network) == growsnn_torch.checkpoint.to_bytes(
        r.network
    )
    doc = json.loads(path.read_text())
    assert doc["config"] == CFG.to_dict() and doc["config_hash"] == CFG.config_hash()
    assert is_finished(tmp_path, CFG, 2)
    assert not is_finished(tmp_path, CFG.replace(cycles=121), 2)


def test_resume_skips_finished_runs_and_redoes_broken_ones(tmp_path):
    jobs = [(CFG, s) for s in range(3)] + [(CFG.replace(controller="braitenberg"), 0)]
    first = run_many(jobs, tmp_path, workers=1, progress=False)
    assert (first.ran, first.skipped) == (4, 0)
    again = run_many(jobs, tmp_path, workers=1, progress=False)
    assert (again.ran, again.skipped) == (0, 4)
    assert [r.table1 for r in again.results] == [r.table1 for r in first.results]
    # an interrupted run (records written, JSON not yet) and a damaged one are run again
    result_path(tmp_path / "runs", CFG, 1).unlink()
    damaged = result_path(tmp_path / "runs", CFG, 2)
    damaged.write_text(damaged.read_text()[:100])
    third = run_many(jobs, tmp_path, workers=1, progress=False)
    assert (third.ran, third.skipped) == (2, 2)
    assert [r.table1 for r in third.results] == [r.table1 for r in first.results]
    assert [(r.config.controller, r.seed) for r in third.results] == [
        ("growsnn", 0),
        ("growsnn", 1),
        ("growsnn", 2),
        ("braitenberg", 0),
    ]
    assert not list((tmp_path / "runs").glob("*.tmp"))


def test_pool_results_equal_in_process_results(tmp_path):
    jobs = [(CFG, s) for s in (5, 3)]
    one = run_many(jobs, tmp_path / "w1", workers=1, progress=False)
    two = run_many(jobs, tmp_path / "w2", workers=2, progress=False)
    assert [r.seed for r in two.results] == [5, 3]  # job order, whatever finished first
    assert [r.table1 for r in one.results] == [r.table1 for r in two.results]
    for a, b in zip(one.results, two.results, strict=True):
        for k, v in a.records.to_arrays().items():  # every per-cycle record and size sample
            assert np.array_equal(v, b.records.to_arrays()[k]), k
        assert a.events == b.events
        assert a.files["network"].read_bytes() == b.files["network"].read_bytes()


def test_failures_propagate_and_duplicates_are_refused(tmp_path):
    missing = ExperimentConfig(cycles=10, env=WanderConfig(world=str(tmp_path / "absent.map")))
    with pytest.raises(ValueError, match="absent.map"):
        run_many([(missing, 0)], tmp_path, workers=1, progress=False)
    with pytest.raises(ValueError, match="twice"):
        run_many([(CFG, 0), (CFG, 0)], tmp_path, workers=1, progress=False)


def test_on_result_gets_each_run_once_as_it_is_stored(tmp_path):
    """Runs that ran reach on_result while the sweep goes on (the reproductions log them to
    MLflow there), reused ones after it; each result once, the same objects as returned."""
    jobs = [(CFG, s) for s in range(3)]
    run_many(jobs[1:2], tmp_path, workers=1, progress=False)  # seed 1 is reused
    got, stored_then = [], []

    def on_result(result):
        got.append(result)
        stored_then.append(sum(is_finished(tmp_path / "runs", c, s) for c, s in jobs))

    sweep = run_many(jobs, tmp_path, workers=1, progress=False, on_result=on_result)
    assert [r.seed for r in got] == [0, 2, 1]  # ran (in the order they finished), then reused
    assert stored_then[0] == 2  # seed 0 was logged before seed 2 had run
    assert sorted(map(id, got)) == sorted(map(id, sweep.results))
    assert [r.seed for r in sweep.results] == [0, 1, 2] and (sweep.ran, sweep.skipped) == (2, 1)
