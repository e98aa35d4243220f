"""reproduce.batch: runs of one config stepped together give each run exactly what it gives
alone — records, Table 1 values, final network bytes and event log — whatever the batch and
the run's position in it, in both physics modes, growth included, and the baselines without
a network (random, Braitenberg) too."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from growsnn_torch.checkpoint import to_bytes
from reproduce.batch import (
    MAX_DYNAMIC_BATCH,
    batch_cost,
    batchable,
    max_batch,
    run_batch,
    split,
)
from reproduce.config import CONTROLLERS, ExperimentConfig
from reproduce.executors import tasks_of
from reproduce.runner import RunResult, run_one

REPO = Path(__file__).resolve().parents[1]
CYCLES = 700
#: Growth within a few hundred cycles: low reward-potential thresholds, frequent class axons.
FAST_GROWTH = (
    "network.theta_R_positive=2.0",
    "network.theta_R_negative=2.0",
    "network.class_axon_rate=0.05",
)
SEEDS = range(7)
#: Batches of 1, 3 and 7, so that runs sit at different positions in each.
BATCHES = ([4], [5, 2, 0], [6, 3, 1, 0, 5, 2, 4])


def tiny(physics: str, controller: str = "growsnn") -> ExperimentConfig:
    config = ExperimentConfig(cycles=CYCLES, controller=controller)
    return config.with_overrides([f"physics={physics}", *FAST_GROWTH])


def assert_same_result(got: RunResult, want: RunResult) -> None:
    assert (got.config, got.seed) == (want.config, want.seed)
    a, b = got.records.to_arrays(), want.records.to_arrays()
    assert a.keys() == b.keys()
    for key in a:
        assert a[key].dtype == b[key].dtype, key
        assert a[key].tobytes() == b[key].tobytes(), key
    assert got.table1 == want.table1
    assert got.events == want.events
    if want.network is None:
        assert got.network is None
    else:
        assert to_bytes(got.network) == to_bytes(want.network)


@pytest.fixture(scope="module", params=["kinematic", "dynamic"])
def alone(request):
    config = tiny(request.param)
    return config, {s: run_one(config, s) for s in SEEDS}


def test_a_run_is_the_same_alone_and_in_batches_of_1_3_and_7(alone) -> None:
    config, runs = alone
    grown = [r for r in runs.values() if r.table1["extra"]["hidden_neurons"]]
    assert len(grown) >= 3, "the tiny config should grow hidden neurons in most runs"
    assert len({r.table1["total_reward"] for r in runs.values()}) == len(runs)
    for seeds in BATCHES:
        results = run_batch(config, seeds)
        assert [r.seed for r in results] == seeds
        for result in results:
            assert_same_result(result, runs[result.seed])
        for column in results[-1].records.cycle.values():
            assert column.shape == (CYCLES,)
    # a batch's networks are their own: one steps on alone, the others stay as they were
    first, second = results[0].network, results[1].network
    before = to_bytes(second)
    first.step(torch.full((config.network.n_inputs,), 0.5), 0.5)
    assert first.cycle == CYCLES + 1 and to_bytes(second) == before


def baseline(physics: str, controller: str) -> ExperimentConfig:
    """A baseline's tiny config; sonar noise, so that the Braitenberg runs of different seeds
    differ too (a noise-free world gives it one run for every seed)."""
    cycles = CYCLES if physics == "kinematic" else 200
    config = tiny(physics, controller).replace(cycles=cycles)
    return config.with_overrides(["sonar_noise_std_m=0.02"])


@pytest.mark.parametrize("physics", ["kinematic", "dynamic"])
@pytest.mark.parametrize("controller", ["random", "braitenberg"])
def test_a_baseline_run_is_the_same_alone_and_in_batches(physics, controller) -> None:
    config = baseline(physics, controller)
    assert batchable(config)
    seeds = [0, 1, 2, 3]
    alone = {s: run_one(config, s) for s in seeds}
    assert len({r.table1["total_reward"] for r in alone.values()}) == len(seeds)
    for batch in ([2], [3, 0, 1], [1, 2, 3, 0]):
        results = run_batch(config, batch)
        assert [r.seed for r in results] == batch
        for result in results:
            assert_same_result(result, alone[result.seed])
            assert result.network is None and result.events == []
            assert result.table1["neurons"] is None


def test_every_controller_is_batched() -> None:
    assert all(batchable(tiny("kinematic", c)) for c in CONTROLLERS)


def test_class_axons_on_probation_give_a_run_the_same_results_alone_and_batched() -> None:
    """``network.class_axon_probation_cycles`` (a credit per axon in the batched cycle, a
    verdict per run): each run of a batch of 3 as it runs alone, with class axons removed
    at their probation's end."""
    config = tiny("kinematic").with_overrides(["network.class_axon_probation_cycles=100"])
    seeds = [2, 0, 1]
    failed = 0
    for result in run_batch(config, seeds):
        want = run_one(config, result.seed)
        assert_same_result(result, want)
        failed += want.network.events.count("axon_removed", "probation_failed")
    assert failed >= 1


def test_split_keeps_the_order_and_balances_the_batches() -> None:
    assert split(list(range(7)), 3) == [[0, 1, 2], [3, 4], [5, 6]]
    assert split([5, 9], 4) == [[5], [9]]
    assert split([], 2) == []
    with pytest.raises(ValueError, match="batches=0"):
        split([1], 0)


def test_run_batch_refuses_an_empty_or_repeated_seed_list() -> None:
    config = tiny("kinematic")
    with pytest.raises(ValueError, match=r"seeds=\[\]"):
        run_batch(config, [])
    with pytest.raises(ValueError, match=r"seeds=\[1, 1\]: expected each seed once"):
        run_batch(config, [1, 1])


def assert_tasks_hold_each_job_once(tasks: list, jobs: list) -> None:
    """Every job in one task; a config's batches of sizes differing by at most one (within
    its max_batch), in seed order; the costliest task first."""
    assert sorted((c.config_hash(), s) for c, seeds in tasks for s in seeds) == sorted(
        (c.config_hash(), s) for c, s in jobs
    )
    for config in {c for c, _ in tasks}:
        sizes = [len(seeds) for c, seeds in tasks if c == config]
        assert max(sizes) - min(sizes) <= 1 and max(sizes) <= (max_batch(config) or max(sizes))
        assert [s for c, seeds in tasks if c == config for s in seeds] == sorted(
            s for c, s in jobs if c == config
        )
    costs = [batch_cost(c, len(seeds)) for c, seeds in tasks]
    assert costs == sorted(costs, reverse=True)


def test_table1s_tasks_split_the_network_runs_per_worker_and_keep_the_baselines_whole() -> None:
    """Table 1's 57 runs (kinematic): the 50 network runs in about one batch per worker, the
    cheap baseline batches whole behind them, the lone hand-wired run (the costliest of
    them) first, so that they fill the ends of the two workers' loads."""
    config = ExperimentConfig()
    assert config.cycles == 20000 and config.env.physics == "kinematic"
    random_, braitenberg, handwired = (
        config.replace(controller=c) for c in ("random", "braitenberg", "handwired")
    )
    jobs = [(config, s) for s in range(50)] + [(random_, s) for s in range(5)]
    jobs += [(braitenberg, 0), (handwired, 0)]
    assert tasks_of(jobs, 2, batch=True) == [
        (config, list(range(25))),
        (config, list(range(25, 50))),
        (handwired, [0]),
        (random_, [0, 1, 2, 3, 4]),
        (braitenberg, [0]),
    ]
    for workers in (1, 2, 3, 4, 8, 64):
        tasks = tasks_of(jobs, workers, batch=True)
        assert_tasks_hold_each_job_once(tasks, jobs)
        assert (random_, [0, 1, 2, 3, 4]) in tasks
        network_batches = len([t for t in tasks if t[0] == config])
        assert network_batches <= workers and (network_batches > 1) == (workers > 1)
    assert tasks_of(jobs, 2, batch=False) == [(c, [s]) for c, s in jobs]


def test_a_config_is_split_only_where_the_split_ends_sooner() -> None:
    grown, random_ = tiny("kinematic"), tiny("kinematic", "random")
    # alone, its runs share the workers
    assert tasks_of([(grown, s) for s in range(3)], 2, batch=True) == [
        (grown, [0, 1]),
        (grown, [2]),
    ]
    assert tasks_of([(grown, s) for s in range(3)], 1, batch=True) == [(grown, [0, 1, 2])]
    # beside a batch that fills the other worker, a batch of 5 is cheaper than 3 + 2
    jobs = [(grown, s) for s in range(5)] + [(random_, 0), (random_, 1)]
    assert tasks_of(jobs, 2, batch=True) == [(grown, [0, 1, 2, 3, 4]), (random_, [0, 1])]
    assert tasks_of([], 2, batch=True) == []
    # a dynamic world is a pybullet client per robot: batches of at most MAX_DYNAMIC_BATCH
    dynamic = tiny("dynamic")
    jobs = [(dynamic, s) for s in range(2 * MAX_DYNAMIC_BATCH + 1)]
    many = tasks_of(jobs, 2, batch=True)
    assert_tasks_hold_each_job_once(many, jobs)
    assert len(many) >= 3
    assert max_batch(grown) is None


def _table1(cwd: Path, out: str, extra: list[str]) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "MLFLOW_TRACKING_URI"}
    proc = subprocess.run(
        [sys.executable, str(REPO / "reproduce" / "table1.py"), "--runs", "3", "--cycles", "300",
         "--baseline-runs", "2", "--no-mlflow", "--no-progress", "--out", out, *extra],
        cwd=cwd, env={**env, "MPLBACKEND": "Agg"}, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return json.loads((cwd / out / "table1.json").read_text())


def test_table1_gives_the_same_document_batched_and_one_run_at_a_time(tmp_path) -> None:
    """table1.py --batch auto on 2 workers (the 3 network runs in one batch, the 2 random
    runs in another, the lone Braitenberg and hand-wired runs) and --batch off on 1: the
    same table1.json, every run's records the same bytes."""
    batched = _table1(tmp_path, "batched", ["--workers", "2", "--batch", "auto"])
    alone = _table1(tmp_path, "alone", ["--workers", "1", "--batch", "off"])
    assert batched == alone
    runs = sorted((tmp_path / "alone" / "runs").glob("*.npz"))
    assert len(runs) == 7
    for path in runs:
        a, b = np.load(path), np.load(tmp_path / "batched" / "runs" / path.name)
        assert a.files == b.files and all(a[k].tobytes() == b[k].tobytes() for k in a.files)
    # (the runs of one batch end together and share their wall time)
    docs = [json.loads(p.read_text()) for p in (tmp_path / "batched" / "runs").glob("*.json")]
    wall = {(d["config"]["controller"], d["seed"]): d["wall_s"] for d in docs}
    assert wall["growsnn", 0] == wall["growsnn", 1] == wall["growsnn", 2]
    assert wall["random", 0] == wall["random", 1] != wall["growsnn", 0]
    assert len(set(wall.values())) == 4
