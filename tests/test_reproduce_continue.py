"""Runs that continue another run's network (``ExperimentConfig.continues``): the stored form
and its hash, the waves of a sweep, and what the three arms of a world change do to the
network — continued learning changes it, a frozen one keeps every weight, a fresh one starts
from the initial network — alone, batched and under ``run_many``."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

from growsnn_torch.checkpoint import to_bytes
from reproduce.batch import run_batch
from reproduce.config import ConfigError, Continuation, ExperimentConfig
from reproduce.executors import LocalExecutor
from reproduce.parallel import run_many, waves
from reproduce.resume import SUFFIX, checkpoint_path, verify
from reproduce.runner import Reporter, RunResult, run_one
from reproduce.store import start_network

#: Growth within a few hundred cycles (as tests/test_batch.py), in the faster physics.
FAST = (
    "physics=kinematic",
    "network.theta_R_positive=2.0",
    "network.theta_R_negative=2.0",
    "network.class_axon_rate=0.05",
)
A = ExperimentConfig(cycles=400).with_overrides(FAST)
B = A.replace(cycles=300, world="gen:1000")
CONTINUED = B.replace(continues=Continuation(A))
FROZEN = B.replace(continues=Continuation(A, learning=False))
SEEDS = (0, 1)


def _weights(result: RunResult) -> dict[str, torch.Tensor]:
    net = result.network
    assert net is not None
    return {
        "axons": net.axons.weight[: net.axons.n].clone(),
        "axon_uids": net.axons.uid[: net.axons.n].clone(),
        "dendrites": net.dendrites.weight[: net.dendrites.n].clone(),
        "neuron_uids": net.neurons.uid[: net.neurons.n].clone(),
    }


def _same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return all(torch.equal(a[k], b[k]) for k in a)


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """The three arms and the runs they continue, continued arms listed first."""
    out = tmp_path_factory.mktemp("continue")
    jobs = [(c, s) for c in (CONTINUED, FROZEN, B, A) for s in SEEDS]
    done = run_many(jobs, out, executor=LocalExecutor(1), progress=False)
    return out, {(r.config.config_hash(), r.seed): r for r in done.results}


def test_the_stored_form_names_the_run_it_continues_and_round_trips() -> None:
    data = json.loads(json.dumps(FROZEN.to_dict()))
    assert data["continues"] == {"run": A.to_dict(), "learning": False}
    assert ExperimentConfig.from_dict(data) == FROZEN
    assert ExperimentConfig.from_dict(data).config_hash() == FROZEN.config_hash()
    assert "continues" not in B.to_dict()  # absent when None: older runs keep their hash
    hashes = {c.config_hash() for c in (B, CONTINUED, FROZEN)}
    hashes.add(B.replace(continues=Continuation(A.replace(cycles=401))).config_hash())
    assert len(hashes) == 4


@pytest.mark.parametrize(
    "change, needle",
    [
        ({"controller": "random"}, "continues: controller='random'"),
        (
            {"continues": Continuation(A.replace(controller="braitenberg"))},
            "continues.run.controller='braitenberg'",
        ),
        ({"continues": {"run": {"cycles": 0}}}, "continues.run: cycles=0"),
        ({"continues": {"run": {}, "learning": "no"}}, "continues.learning='no'"),
        ({"continues": 3}, "continues=3"),
    ],
)
def test_a_bad_continuation_is_refused_in_one_line(change, needle) -> None:
    with pytest.raises(ConfigError) as err:
        CONTINUED.replace(**change)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_another_output_pairing_than_the_continued_network_is_refused() -> None:
    other = B.with_overrides(["network.output_pairs=[[0, 2], [1, 3]]"])
    with pytest.raises(ConfigError, match="network.output_pairs=.*the network it continues"):
        other.replace(continues=Continuation(A))


def test_waves_put_a_run_after_the_run_it_continues(tmp_path) -> None:
    jobs = [(CONTINUED, 0), (B, 0), (A, 0), (FROZEN, 1), (A, 1)]
    assert waves(jobs, tmp_path) == [[(B, 0), (A, 0), (A, 1)], [(CONTINUED, 0), (FROZEN, 1)]]
    with pytest.raises(ValueError, match=r"continues run \w{12} seed 1, which is neither"):
        waves([(CONTINUED, 1)], tmp_path)


def test_the_frozen_arm_keeps_every_weight_of_the_network_it_continues(sweep) -> None:
    _, results = sweep
    for s in SEEDS:
        before = results[(A.config_hash(), s)]
        frozen = results[(FROZEN.config_hash(), s)]
        assert _same(_weights(before), _weights(frozen))
        assert frozen.events == before.events  # no growth, pruning or class axon
        assert frozen.network.cycle == A.cycles + B.cycles
        assert frozen.records.cycle["reward"].any()  # it drove in world B


def test_the_continued_arm_changes_the_network_it_continues(sweep) -> None:
    _, results = sweep
    changed = 0
    for s in SEEDS:
        before = results[(A.config_hash(), s)]
        cont = results[(CONTINUED.config_hash(), s)]
        assert cont.network.cycle == A.cycles + B.cycles
        assert cont.events[: len(before.events)] == before.events  # its history, continued
        changed += len(cont.events) > len(before.events) or not _same(
            _weights(before), _weights(cont)
        )
    assert changed == len(SEEDS)


def test_the_fresh_arm_starts_from_the_initial_network(sweep) -> None:
    _, results = sweep
    for s in SEEDS:
        fresh = results[(B.config_hash(), s)]
        assert fresh.network.cycle == B.cycles
        assert all(e["cycle"] <= B.cycles for e in fresh.events)
        assert to_bytes(fresh.network) == to_bytes(run_one(B, s).network)


def test_a_continued_run_is_the_same_alone_batched_and_in_a_sweep(sweep) -> None:
    out, results = sweep
    runs = out / "runs"
    for config in (CONTINUED, FROZEN):
        starts = [start_network(runs, config, s) for s in SEEDS]
        batched = run_batch(config, SEEDS, start_networks=starts)
        for got, s in zip(batched, SEEDS, strict=True):
            want = results[(config.config_hash(), s)]
            alone = run_one(config, s, start_network=start_network(runs, config, s))
            for other in (got, alone):
                assert to_bytes(other.network) == to_bytes(want.network)
                assert other.table1 == want.table1
                a, b = other.records.to_arrays(), want.records.to_arrays()
                assert all(a[k].tobytes() == b[k].tobytes() for k in a)


class FailAt(Reporter):
    """Raises once the last run of a batch (the last to write) has written its checkpoint
    at ``cycle`` (a crash)."""

    def __init__(self, cycle: int) -> None:
        self.cycle = cycle

    def on_checkpoint(self, path: Path, cycle: int) -> None:
        if cycle >= self.cycle and path.name.endswith(f"_{SEEDS[-1]}{SUFFIX}"):
            raise RuntimeError(f"crash after cycle {cycle}")


def test_a_batch_of_continued_runs_resumes_from_its_checkpoints_without_start_networks(
    sweep, tmp_path
) -> None:
    """A checkpoint of a continued run holds its whole (reconfigured) network: a batch
    stopped half way continues from its files with no start network, batched and alone, to
    the runs that never stopped."""
    out, results = sweep
    runs = out / "runs"
    for config in (CONTINUED, FROZEN):
        folder = tmp_path / config.config_hash()[:12]
        folder.mkdir()
        starts = [start_network(runs, config, s) for s in SEEDS]
        with pytest.raises(RuntimeError, match="crash after cycle"):
            run_batch(config, SEEDS, [FailAt(150)], start_networks=starts, checkpoints=folder,
                      checkpoint_every=75)  # fmt: skip
        files = [checkpoint_path(folder, config, s) for s in SEEDS]
        cycles = [verify(f, config, s)["cycle"] for f, s in zip(files, SEEDS, strict=True)]
        assert cycles == [150, 150]
        saved = [f.read_bytes() for f in files]
        batched = run_batch(config, SEEDS, checkpoints=folder, resume=True)
        for f, data in zip(files, saved, strict=True):
            f.write_bytes(data)
        pairs = zip(SEEDS, files, strict=True)
        alone = [run_one(config, s, checkpoint=f, resume=True) for s, f in pairs]
        for got in (*batched, *alone):
            want = results[(config.config_hash(), got.seed)]
            assert to_bytes(got.network) == to_bytes(want.network)
            assert got.network.config == want.network.config  # (frozen stays frozen)
            a, b = got.records.to_arrays(), want.records.to_arrays()
            assert all(a[k].tobytes() == b[k].tobytes() for k in a)
    with pytest.raises(ValueError, match="expected it as start_network"):
        run_batch(CONTINUED, SEEDS, checkpoints=tmp_path / "none", resume=True)


def test_a_continued_run_needs_its_start_network(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="expected it as start_network"):
        run_one(CONTINUED, 0)
    with pytest.raises(FileNotFoundError, match=r"continues run \w{12} seed 0, which is not"):
        start_network(tmp_path, CONTINUED, 0)
    assert start_network(tmp_path, B, 0) is None


def test_a_continued_run_gets_its_start_network_from_the_ray_driver(
    sweep, tmp_path, monkeypatch
) -> None:
    """Under Ray the driver sends the stored network with the task (a fake Ray that runs
    each task here, the real task body): the same runs as the local pool's."""
    from test_reproduce_ray import FakeRay

    from reproduce.executors import RayExecutor

    class HereRay(FakeRay):
        def get_runtime_context(self):  # what the task body asks for its node
            return SimpleNamespace(get_node_id=lambda: "here")

    monkeypatch.setitem(sys.modules, "ray", HereRay(initialized=True))
    _, results = sweep
    jobs = [(FROZEN, 1), (CONTINUED, 1), (A, 1)]
    done = run_many(jobs, tmp_path, executor=RayExecutor(), progress=False)
    for got in done.results:
        want = results[(got.config.config_hash(), got.seed)]
        assert to_bytes(got.network) == to_bytes(want.network)
        assert got.records.to_arrays()["cycle.reward"].tobytes() == (
            want.records.to_arrays()["cycle.reward"].tobytes()
        )
