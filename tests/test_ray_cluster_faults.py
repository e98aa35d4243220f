"""Sweeps on a real two-node Ray cluster (tests/raycluster.py: ``ray start --head`` plus a
worker node joined with ``ray start --address``, all on 127.0.0.1) tracked on a real ``mlflow
server``, under the failures users meet: the worker node lost mid-sweep (SIGKILL of its
raylet, then of its other processes, as when its machine goes away), and the driver killed
mid-sweep and started again with the same command.

Each ends with exactly the requested runs, bit-identical to a local run of the same seeds,
each logged once under one MLflow parent; runs cut short continue from their last checkpoint
(streamed to the driver, no shared disk needed), not from cycle 0."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from raycluster import RayCluster, session
from scriptkit import finish, start_script

from reproduce import resume
from reproduce.store import load_result

pytest.importorskip("ray")
pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
# 9 growing runs + 3 baselines (random, braitenberg, handwired) = 12 runs
CYCLES = 1000
ARGS = ["--runs", "9", "--baseline-runs", "1", "--cycles", str(CYCLES)]
ARGS += ["--checkpoint-every", "100", "--no-progress"]
JOBS = 12
CONTINUES = re.compile(r"seed (\d+) \(config (\w+)\): continues from cycle (\d+)")
LOST = re.compile(r": (?:node|worker|output) lost \(\w+\); retry 1 of")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A head of 1 CPU and (see ``worker``) a worker node of 2 CPUs."""
    c = RayCluster(tmp_path_factory.mktemp("raycluster"))
    try:
        c.start_head(num_cpus=1)
        yield c
    finally:
        c.stop()


@pytest.fixture
def worker(cluster):
    """A live worker node of 2 CPUs (a fresh one if a test lost the last)."""
    node = next((n for n in reversed(cluster.nodes) if n.name != "head"), None)
    if node is None or not node.alive():
        if node is not None:
            node.stop()
        node = cluster.add_worker(num_cpus=2)
    for n in cluster.nodes:  # every node, head included, listens on 127.0.0.1 only
        if n.alive():
            assert n.listening() and {a for a, _ in n.listening()} == {"127.0.0.1"}, n.name
    return node


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The same Table 1 on the local pool, untracked: what every cluster run must equal."""
    folder = tmp_path_factory.mktemp("local")
    cmd = [sys.executable, str(REPO / "reproduce" / "table1.py"), *ARGS]
    cmd += ["--workers", "2", "--no-mlflow", "--out", str(folder / "out")]
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run(cmd, cwd=folder, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return folder / "out"


def start_driver(cluster: RayCluster, cwd: Path, url: str, extra: list[str] = ()):
    """``table1.py --executor ray`` joining ``cluster``, tracked on the server at ``url``."""
    args = [*ARGS, *extra, "--executor", "ray", "--ray-address", cluster.address]
    env = {**cluster.env, "MLFLOW_TRACKING_URI": url}
    return start_script("table1", [*args, "--out", str(cwd / "out")], cwd, env)


def wait_for(condition, what: str, proc: subprocess.Popen, timeout: float = 120.0):
    deadline = time.monotonic() + timeout
    while True:
        found = condition()
        if found:
            return found
        if proc.poll() is not None or time.monotonic() > deadline:
            err = proc.communicate()[1] if proc.poll() is not None else ""
            raise AssertionError(f"never saw {what} (driver exit {proc.poll()}): {err[-3000:]}")
        time.sleep(0.05)


def wait_gone(processes, what: str, timeout: float = 60.0) -> None:
    """Wait until ``processes()`` is empty (a child such as ``git`` may outlive a SIGKILLed
    driver by a moment)."""
    deadline = time.monotonic() + timeout
    while left := processes():
        assert time.monotonic() < deadline, f"{what} still run: {left}"
        time.sleep(0.2)


def checkpoints(runs: Path) -> dict[str, int]:
    """Run stem -> cycle of each checkpoint the driver holds in ``runs``."""
    out = {}
    for path in runs.glob(f"*{resume.SUFFIX}"):
        try:
            meta, _ = resume.read(path.read_bytes(), str(path))
        except (OSError, resume.RunCheckpointError):
            continue  # being replaced
        out[path.name.removesuffix(resume.SUFFIX)] = meta["cycle"]
    return out


def assert_same_as_reference(out: Path, reference: Path) -> None:
    runs, ref_runs = out / "runs", reference / "runs"
    names = sorted(p.name for p in ref_runs.iterdir())
    assert len([n for n in names if n.endswith(".json")]) == JOBS
    assert sorted(p.name for p in runs.iterdir()) == names  # none lost, none extra, no leftovers
    doc = json.loads((out / "table1.json").read_text())
    ref = json.loads((reference / "table1.json").read_text())
    for key in ("rows", "runs", "baselines", "extra_rows", "learning", "config_hash"):
        assert json.dumps(doc[key]) == json.dumps(ref[key]), key  # bit for bit (repr)
    for name in (n for n in names if n.endswith(".json")):
        a, b = load_result(runs / name), load_result(ref_runs / name)
        for k in a.records.cycle:
            assert np.array_equal(a.records.cycle[k], b.records.cycle[k]), (name, k)
        assert a.events == b.events
        stem = name.removesuffix(".json")
        if (ref_runs / f"{stem}.safetensors").exists():
            network = f"{stem}.safetensors"
            assert (runs / network).read_bytes() == (ref_runs / network).read_bytes()


def tracked(url: str, out: Path):
    """The MLflow parent run of the Table 1 written to ``out``, and its nested runs."""
    from mlflow import MlflowClient

    client = MlflowClient(tracking_uri=url)
    exp = client.get_experiment_by_name("table1")
    parents = client.search_runs([exp.experiment_id], filter_string=f"params.`args.out` = '{out}'")
    assert len(parents) == 1, [p.info.run_id for p in parents]  # one reproduction, one parent
    parent = parents[0]
    children = client.search_runs(
        [exp.experiment_id], filter_string=f"tags.mlflow.parentRunId = '{parent.info.run_id}'"
    )
    return parent, children


def assert_each_run_logged_once(url: str, out: Path) -> object:
    parent, children = tracked(url, out)
    assert parent.info.status == "FINISHED"
    finished = [c for c in children if c.info.status == "FINISHED"]
    keys = sorted((c.data.tags["controller"], c.data.tags["seed"]) for c in finished)
    expected = [("braitenberg", "0"), *[("growsnn", str(s)) for s in range(9)]]
    expected += [("handwired", "0"), ("random", "0")]
    assert keys == sorted(expected)  # each run once
    assert all(c.info.status == "FAILED" for c in children if c not in finished)
    for c in finished:
        assert "table1.total_reward" in c.data.metrics
    return parent


def test_a_lost_worker_node_loses_no_run_runs_none_twice_and_retries_from_checkpoints(
    cluster, worker, server, reference, tmp_path
):
    """The worker node lost (its raylet SIGKILLed, then its other processes) while runs whose
    checkpoints the driver holds run there (seen in the node's own TMPDIR, the node paused):
    they are submitted again and go on on the head, each from its last checkpoint."""
    url, _ = server
    proc = start_driver(cluster, tmp_path, url)
    runs = tmp_path / "out" / "runs"

    def on_worker() -> dict[str, int]:
        """Run stem -> cycles done, of each run whose checkpoint log is on the worker node
        (the cycle of its last whole frame)."""
        done = {}
        for path in worker.temp_files(f"*{resume.SUFFIX}"):
            with contextlib.suppress(resume.RunCheckpointError):  # (gone as its task ended)
                done[path.name.removesuffix(resume.SUFFIX)] = resume.log_end(path).cycle
        return done

    def in_flight():
        """Runs in flight on the worker node, far from done, whose checkpoints the driver
        holds: run stem -> the cycle of the driver's checkpoint. Seen with the node paused,
        and left paused when some are found. The driver's checkpoints lag behind the runs
        (it takes their messages one at a time), and a run's checkpoint log stays on the
        node until its task ends, after the run has sent its result; but a run whose own log
        on the paused node ends far from its last cycle has not sent it, and cannot."""
        if not any(0 < c <= CYCLES - 400 for c in on_worker().values()):
            return None
        worker.pause()
        found = {}
        try:
            far = {s for s, c in on_worker().items() if 0 < c <= CYCLES - 400}
            deadline = time.monotonic() + 5.0  # the driver takes what the node sent before
            while far and not found and time.monotonic() < deadline:
                found = {s: c for s, c in checkpoints(runs).items() if s in far}
                time.sleep(0.05)
        finally:
            if not found:
                worker.resume()
        return found

    held = wait_for(in_flight, "a run on the worker node whose checkpoint the driver holds", proc)
    worker.kill()
    out, err = finish(proc)
    assert not worker.alive()  # the node is gone, with its workers
    print(err)  # the driver's lines on lost and continued runs

    assert 1 <= len(LOST.findall(err)) <= 2, err  # the worker node's runs (2 CPUs), once each
    continued = {(h, int(seed)): int(c) for seed, h, c in CONTINUES.findall(err)}
    for stem, cycle in held.items():  # each from its checkpoint, not from cycle 0
        config_hash, seed = stem.split("_")
        assert continued[(config_hash[:12], int(seed))] >= cycle > 0, err
    assert_same_as_reference(tmp_path / "out", reference)
    assert_each_run_logged_once(url, tmp_path / "out")


def test_a_killed_driver_started_again_reuses_runs_resumes_checkpoints_and_its_parent(
    cluster, worker, server, reference, tmp_path
):
    """The driver (the script) SIGKILLed with some runs stored and others half done; the same
    command started again stores only the missing runs, continuing the half-done ones from
    the checkpoints it holds, and resumes the same MLflow parent run."""
    url, _ = server
    proc = start_driver(cluster, tmp_path, url, ["--resume"])
    runs = tmp_path / "out" / "runs"

    def some_stored_some_held():
        stored = list(runs.glob("*.json"))
        held = checkpoints(runs)
        return (len(stored), held) if 3 <= len(stored) < JOBS and held else None

    n_stored, held = wait_for(some_stored_some_held, "runs stored and checkpoints held", proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    wait_gone(lambda: session(proc.pid), "processes of the killed driver")

    first_parent, _ = tracked(url, tmp_path / "out")
    assert first_parent.info.status == "RUNNING"  # killed: nobody closed it

    nodes = [n for n in cluster.nodes if n.alive()]  # nothing computes on for nobody:
    wait_gone(lambda: [p for n in nodes for p in n.busy_workers()], "tasks of the killed driver")

    out, err = finish(start_driver(cluster, tmp_path, url, ["--resume"]))
    doc = json.loads((tmp_path / "out" / "table1.json").read_text())
    assert doc["sweep"]["skipped"] >= n_stored and doc["sweep"]["ran"] + doc["sweep"]["skipped"]
    assert doc["sweep"]["ran"] + doc["sweep"]["skipped"] == JOBS
    assert "reused" in out
    print(err)
    continued = [int(c) for _, _, c in CONTINUES.findall(err)]
    assert continued and min(continued) > 0, err  # half-done runs went on from a checkpoint
    assert_same_as_reference(tmp_path / "out", reference)
    parent = assert_each_run_logged_once(url, tmp_path / "out")
    assert parent.info.run_id == first_parent.info.run_id
    assert parent.data.tags["attempts"] == "2"


def test_the_cluster_never_hands_one_port_to_two_components():
    """Every node's ports are picked before any node binds them; a port the kernel gives twice
    made Ray refuse to start a head ("used by other components")."""
    from raycluster import free_port

    ports = [free_port() for _ in range(500)]
    assert len(set(ports)) == len(ports)
