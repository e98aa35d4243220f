"""The Ray executor on a real local Ray instance (127.0.0.1, no dashboard; one per module):
results identical to the local executor, a killed worker retried and logged once, and a tiny
sweep through ``--ray-address`` against a real ``mlflow server``."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from reproduce import resume, sweep, table1
from reproduce.config import ExperimentConfig
from reproduce.executors import RayExecutor, run_task
from reproduce.parallel import load_result, run_many
from reproduce.ray_runs import LOST
from reproduce.tracking import Tracker
from sim import WanderConfig

REPO = Path(__file__).resolve().parents[1]
TINY = ["--cycles", "200", "--no-progress"]


@pytest.fixture(scope="module")
def ray_address():
    """A local Ray instance of 2 CPUs for this module; yields its address for other drivers."""
    ray = pytest.importorskip("ray")
    ray.init(
        address="local",
        num_cpus=2,
        include_dashboard=False,
        _node_ip_address="127.0.0.1",
        log_to_driver=False,
    )
    try:
        address = ray.get_runtime_context().gcs_address
        assert address.startswith("127.0.0.1:"), address  # tests/conftest.py keeps it local
        yield address
    finally:
        ray.shutdown()


class FakeRay:
    """Just what RayExecutor calls, recorded; tasks run at once in this process."""

    def __init__(self, initialized: bool) -> None:
        self.initialized, self.calls = initialized, []

    def is_initialized(self):
        return self.initialized

    def init(self, **kwargs):
        self.calls.append(("init", kwargs))

    def shutdown(self):
        self.calls.append(("shutdown", {}))

    exceptions = SimpleNamespace(**{name: type(name, (Exception,), {}) for name in LOST})

    def remote(self, **options):
        self.calls.append(("remote", options))
        self.submitted = []

        def submit(fn):
            def remote(config, seeds, *args):
                self.submitted.append(seeds)
                return fn(config, seeds, *args)  # a task: its stream of messages

            return type("Remote", (), {"remote": staticmethod(remote)})

        return submit

    def wait(self, pending, num_returns):
        return pending[:num_returns], pending[num_returns:]

    def get(self, ref):
        if isinstance(ref, Exception):  # what a lost or failed task's stream gives
            raise ref
        return ref

    def cluster_resources(self):
        return {"CPU": 1.0}  # two tasks submitted at a time

    def cancel(self, ref, force):
        self.calls.append(("cancel", {"force": force}))


@pytest.mark.parametrize(
    "initialized, address, expected",
    [
        (False, None, [("init", {"address": "local", "num_cpus": 3, "include_dashboard": False,
                                 "_node_ip_address": "127.0.0.1", "log_to_driver": False})]),
        (False, "head:6379", [("init", {"address": "head:6379", "log_to_driver": False})]),
        (True, "head:6379", []),  # an existing connection is used as it is, and kept
    ],
)  # fmt: skip
def test_ray_executor_connects_and_owns_only_what_it_started(
    initialized, address, expected, tmp_path, monkeypatch
):
    fake = FakeRay(initialized)
    monkeypatch.setitem(sys.modules, "ray", fake)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)

    def task(config, seeds, checkpoints, checkpoint_every):
        for seed in seeds:
            files = {f"h_{seed}.json": b"{}", f"h_{seed}.npz": b"records"}
            yield "result", {"seed": seed, "files": files}

    done = []
    executor = RayExecutor(address=address, workers=3, max_retries=5, task=task)
    jobs = [(ExperimentConfig(cycles=10), s) for s in (0, 1)]
    executor.map_runs(jobs, tmp_path, lambda: done.append(1))
    owned = [("shutdown", {})] if not initialized else []
    remote = {"num_cpus": 1, "max_retries": 0, "num_returns": "streaming"}  # retries: ours
    assert fake.calls == [*expected, ("remote", remote), *owned]
    assert len(done) == 2  # one progress step per stored run
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "h_0.json",
        "h_0.npz",
        "h_1.json",
        "h_1.npz",
    ]
    monkeypatch.setenv("RAY_ADDRESS", "from-env:6379")
    assert RayExecutor().address == "from-env:6379"


def files_of(config: dict, seed: int) -> dict:
    stem = f"{ExperimentConfig.from_dict(config).config_hash()}_{seed}"
    return {"seed": seed, "files": {f"{stem}.json": b"{}", f"{stem}.npz": b"records"}}


def losing_task(lost_attempts: int, calls: list):
    """A fake Ray task body: the first ``lost_attempts`` attempts of a task that runs seed 0
    send the results of its other seeds, then a checkpoint of seed 0 (b"c1", b"c2", ...),
    and then lose their node; every other attempt sends its results."""

    def task(config, seeds, checkpoints, checkpoint_every):
        calls.append((list(seeds), dict(checkpoints), checkpoint_every))
        cycles = {s: 100 if s in checkpoints else 0 for s in seeds}
        yield "started", {"cycles": cycles, "node": "n1"}
        n = sum(1 for c in calls if 0 in c[0])
        if 0 in seeds and n <= lost_attempts:
            for seed in seeds[1:]:
                yield "result", files_of(config, seed)
            yield "checkpoint", {"seed": 0, "data": f"c{n}".encode(), "at": 0}
            yield FakeRay.exceptions.NodeDiedError("node n1 died")
        for seed in seeds:
            yield "result", files_of(config, seed)

    return task


def test_a_lost_run_is_submitted_again_with_its_latest_checkpoint(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", FakeRay(initialized=True))
    config = ExperimentConfig(cycles=10)
    jobs = [(config, 0), (config, 1)]
    calls, done = [], []
    task = losing_task(lost_attempts=2, calls=calls)
    executor = RayExecutor(max_retries=2, task=task, checkpoint_every=100)
    executor.map_runs(jobs, tmp_path, lambda: done.append(1))
    assert [c for c in calls if c[0] == [0]] == [
        ([0], {}, 100),
        ([0], {0: b"c1"}, 100),
        ([0], {0: b"c2"}, 100),
    ]
    assert [c for c in calls if c[0] == [1]] == [([1], {}, 100)]
    assert len(done) == 2
    stems = [f"{config.config_hash()}_{s}" for s in (0, 1)]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        f"{stem}.{ext}" for stem in stems for ext in ("json", "npz")
    )  # stored once each, the checkpoint removed with the result
    err = capsys.readouterr().err
    assert err.count("node lost (NodeDiedError); retry") == 2
    assert err.count("continues from cycle 100") == 2

    # one loss more than max_retries: the loss is raised, the latest checkpoint kept
    calls.clear()
    ckpt = resume.checkpoint_path(tmp_path / "again", config, 0)
    ckpt.parent.mkdir()
    executor = RayExecutor(max_retries=1, task=task, checkpoint_every=100)
    with pytest.raises(FakeRay.exceptions.NodeDiedError):
        executor.map_runs(jobs, ckpt.parent)
    assert [c[1] for c in calls if c[0] == [0]] == [{}, {0: b"c1"}]
    assert ckpt.read_bytes() == b"c2"


def test_about_two_tasks_per_cpu_are_submitted_at_a_time(tmp_path, monkeypatch):
    fake = FakeRay(initialized=True)  # a cluster of 1 CPU
    monkeypatch.setitem(sys.modules, "ray", fake)
    jobs = [(ExperimentConfig(cycles=10), s) for s in range(5)]
    seen = []
    task = losing_task(lost_attempts=0, calls=[])
    RayExecutor(task=task).map_runs(jobs, tmp_path, lambda: seen.append(len(fake.submitted)))
    assert seen == [2, 3, 4, 5, 5]  # submitted so far, at each stored run
    assert fake.submitted == [[0], [1], [2], [3], [4]]


def test_a_failing_run_is_not_submitted_again_and_the_others_are_cancelled(tmp_path, monkeypatch):
    fake = FakeRay(initialized=True)
    monkeypatch.setitem(sys.modules, "ray", fake)
    calls = []

    def task(config, seeds, checkpoints, checkpoint_every):
        calls.append(seeds)
        yield "started", {"cycles": dict.fromkeys(seeds, 0), "node": "n1"}
        yield ValueError(f"seed {seeds[0]}: bad map")  # the run's own exception

    jobs = [(ExperimentConfig(cycles=10), s) for s in (0, 1)]
    with pytest.raises(ValueError, match="seed 0: bad map"):
        RayExecutor(task=task).map_runs(jobs, tmp_path)
    assert calls == [[0]]  # not submitted again (seed 1's fake stream never started)
    assert fake.calls[-1] == ("cancel", {"force": True})  # seed 1's, still pending
    assert list(tmp_path.iterdir()) == []


def test_without_ray_executor_ray_exits_2_with_the_install_hint(tmp_path):
    hide_ray = "import runpy, sys; sys.modules['ray'] = None; sys.argv[0] = sys.argv[1]; "
    hide_ray += "del sys.argv[1]; runpy.run_path(sys.argv[0], run_name='__main__')"
    script = str(REPO / "reproduce" / "table1.py")
    cmd = [sys.executable, "-c", hide_ray, script, "--executor", "ray", "--out", "out", *TINY]
    proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert (
        proc.stderr
        == "table1.py: error: --executor ray: Ray is not installed; pip install -e .[ray]\n"
    )
    assert not (tmp_path / "out").exists() and not (tmp_path / "mlflow.db").exists()


def test_table1_is_identical_on_the_local_and_the_ray_executor(ray_address, tmp_path):
    """On Ray's 2 CPUs the 3 growing runs are one batch and the 2 random runs another beside
    the lone Braitenberg and hand-wired runs (--batch auto, the default), locally one run at
    a time: the same numbers and files."""
    args = ["--runs", "3", "--baseline-runs", "2", "--no-mlflow", *TINY]
    local = table1.main(
        [*args, "--workers", "1", "--batch", "off", "--out", str(tmp_path / "local")]
    )
    on_ray = table1.main([*args, "--executor", "ray", "--out", str(tmp_path / "ray")])
    assert on_ray["sweep"] == {"ran": 7, "skipped": 0}
    for key in ("rows", "runs", "baselines", "extra_rows", "learning", "config_hash"):
        assert json.dumps(on_ray[key]) == json.dumps(local[key]), key  # bit for bit (repr)
    # the stored runs too: same files, same records, events and networks
    names = sorted(p.name for p in (tmp_path / "local" / "runs").iterdir())
    assert sorted(p.name for p in (tmp_path / "ray" / "runs").iterdir()) == names
    for name in (n for n in names if n.endswith(".json")):
        a, b = (load_result(tmp_path / d / "runs" / name) for d in ("local", "ray"))
        for k in a.records.cycle:
            assert np.array_equal(a.records.cycle[k], b.records.cycle[k]), (name, k)
        assert a.events == b.events
        if a.network is not None:
            stem = name.removesuffix(".json")
            files = [tmp_path / d / "runs" / f"{stem}.safetensors" for d in ("local", "ray")]
            assert files[0].read_bytes() == files[1].read_bytes()
    docs = [json.loads((tmp_path / "ray" / "runs" / n).read_text()) for n in names
            if n.endswith(".json")]  # fmt: skip
    wall = {(d["config"]["controller"], d["seed"]): d["wall_s"] for d in docs}
    # the runs of a batch ended together
    assert wall["growsnn", 0] == wall["growsnn", 1] == wall["growsnn", 2]
    assert wall["random", 0] == wall["random", 1] != wall["growsnn", 0]
    assert len(set(wall.values())) == 4


def dies_on_first_attempt(folder: Path, seed_to_kill: int):
    """A Ray task body that kills its worker process (``os._exit``) on the first attempt of
    ``seed_to_kill``; each attempt appends a line to ``folder/attempts_<seed>``."""

    def task(config, seeds, checkpoints, checkpoint_every):
        for seed in seeds:
            with (folder / f"attempts_{seed}").open("a") as fh:
                fh.write(f"{os.getpid()}\n")
        attempts = folder / f"attempts_{seed_to_kill}"
        if seed_to_kill in seeds and len(attempts.read_text().splitlines()) == 1:
            os._exit(1)  # the worker dies: no exception, no result
        yield from run_task(config, seeds, checkpoints, checkpoint_every)

    return task


def test_a_killed_worker_is_retried_and_its_run_logged_once(ray_address, server, tmp_path):
    from mlflow import MlflowClient

    url, _ = server
    config = ExperimentConfig(cycles=150)
    jobs = [(config, 0), (config, 1)]
    executor = RayExecutor(max_retries=2, task=dies_on_first_attempt(tmp_path, seed_to_kill=0))
    with Tracker("ray-killed-worker", paper="test", uri=url) as tracker:
        parent = tracker.start(config, {"test": "killed worker"})
        done = run_many(jobs, tmp_path / "out", executor=executor, progress=False)
        for r in done.results:
            tracker.log_result(r)
    attempts = [(tmp_path / f"attempts_{s}").read_text().splitlines() for s in (0, 1)]
    assert len(attempts[0]) == 2 and attempts[0][0] != attempts[0][1]  # died, ran again elsewhere
    assert len(attempts[1]) == 1
    assert (done.ran, done.skipped) == (2, 0)
    assert [r.seed for r in done.results] == [0, 1]
    assert not list((tmp_path / "out" / "runs").glob("*.tmp"))
    client = MlflowClient(tracking_uri=url)
    exp = client.get_experiment_by_name("ray-killed-worker")
    children = client.search_runs(
        [exp.experiment_id], filter_string=f"tags.mlflow.parentRunId = '{parent}'"
    )
    assert sorted(c.data.tags["seed"] for c in children) == ["0", "1"]  # each run once
    assert {c.info.status for c in children} == {"FINISHED"}
    assert client.get_run(parent).info.status == "FINISHED"


def test_an_error_in_a_run_is_raised_not_retried(ray_address, tmp_path):
    missing = ExperimentConfig(cycles=10, env=WanderConfig(world=str(tmp_path / "absent.map")))
    with pytest.raises(ValueError, match="absent.map"):
        run_many([(missing, 0)], tmp_path, executor=RayExecutor(), progress=False)
    assert not list((tmp_path / "runs").iterdir())


def test_sweep_on_ray_against_a_real_mlflow_server(ray_address, server, tmp_path):
    """2 grid points x 2 seeds x 200 cycles, the script as a user runs it (another driver,
    joining the cluster by --ray-address), then read back through MlflowClient."""
    from mlflow import MlflowClient

    url, _ = server
    env = {**os.environ, "MLFLOW_TRACKING_URI": url, "MPLBACKEND": "Agg"}
    env.pop("RAY_ADDRESS", None)
    grid = ["--grid", "theta_R_positive=10,20", "--seeds", "2"]
    cmd = [sys.executable, str(REPO / "reproduce" / "sweep.py"), *grid, *TINY]
    cmd += ["--executor", "ray", "--ray-address", ray_address, "--out", "out"]
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((tmp_path / "out" / "sweep.json").read_text())
    assert doc["sweep"] == {"ran": 4, "skipped": 0} and doc["executor"] == "ray"
    assert doc["grid"] == {"network.theta_R_positive": ["10", "20"]}
    assert [p["values"] for p in doc["points"]] == [
        {"network.theta_R_positive": 10.0},
        {"network.theta_R_positive": 20.0},
    ]
    for p in doc["points"]:
        assert [r["seed"] for r in p["runs"]] == [0, 1]
        s = p["summary"]["average_reward"]
        values = [r["average_reward"] for r in p["runs"]]
        assert s["n"] == 2 and s["mean"] == pytest.approx(np.mean(values))
        assert s["ci95"] is not None and s["min"] <= s["mean"] <= s["max"]
    md = (tmp_path / "out" / "sweep.md").read_text()
    assert md.startswith("| theta_R_positive | n | Total reward |") and "Crashes" in md
    assert (tmp_path / "out" / "sweep.png").stat().st_size > 10_000

    client = MlflowClient(tracking_uri=url)
    exp = client.get_experiment_by_name("sweep")
    runs = client.search_runs([exp.experiment_id])
    parents = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]
    children = [r for r in runs if "mlflow.parentRunId" in r.data.tags]
    assert len(parents) == 1 and parents[0].info.status == "FINISHED"
    pid = parents[0].info.run_id
    assert {c.data.tags["mlflow.parentRunId"] for c in children} == {pid}
    seen = sorted(
        (c.data.params["network.theta_R_positive"], c.data.tags["seed"]) for c in children
    )
    assert seen == [("10.0", "0"), ("10.0", "1"), ("20.0", "0"), ("20.0", "1")]  # each once
    by_key = {
        (c.data.tags["grid.network.theta_R_positive"], c.data.tags["seed"]): c for c in children
    }
    for p in doc["points"]:
        for r in p["runs"]:
            child = by_key[(str(p["values"]["network.theta_R_positive"]), str(r["seed"]))]
            assert child.data.metrics["table1.average_reward"] == r["average_reward"]
            assert child.data.tags["variant"] == p["label"]
    assert parents[0].data.params["args.executor"] == "ray"
    assert {"sweep.json", "sweep.md", "sweep.png"} <= {a.path for a in client.list_artifacts(pid)}
    assert "theta_R_positive_10.0.average_reward.mean" in parents[0].data.metrics

    # resumable: a second invocation reuses every run (here in-process, on this driver's Ray)
    again = sweep.main(
        [*grid, *TINY, "--no-mlflow", "--executor", "ray", "--out", str(tmp_path / "out")]
    )
    assert again["sweep"] == {"ran": 0, "skipped": 4}
    assert again["points"] == doc["points"]


def assert_same_files(a: dict, b: dict) -> None:
    """Two stored runs' files (name -> bytes) are the same but for the JSON's wall time."""
    a, b = dict(a), dict(b)
    assert sorted(a) == sorted(b)
    for name in sorted(a):
        if name.endswith(".json"):
            x, y = json.loads(a.pop(name)), json.loads(b.pop(name))
            assert x.pop("wall_s") > 0 and y.pop("wall_s") > 0 and x == y
        elif name.endswith(".npz"):
            x, y = np.load(io.BytesIO(a.pop(name))), np.load(io.BytesIO(b.pop(name)))
            assert x.files == y.files
            assert all(np.array_equal(x[k], y[k]) for k in x.files)
    assert a == b  # network checkpoint and growth events: byte for byte


@pytest.mark.parametrize("seeds", [[3], [2, 3, 6]], ids=["one-run", "a-batch"])
def test_a_task_sends_each_runs_checkpoints_and_continues_from_them_bit_identically(seeds):
    """The task body alone (no Ray): the messages it sends, and runs continued from the
    bytes of their first checkpoints (at different cycles when a robot was in contact) end
    with the same stored files as the runs that never stopped; a batch's runs store the
    files of their runs alone."""
    config = ExperimentConfig(cycles=300).to_dict()
    whole = list(run_task(config, seeds, {}, 100))
    kinds = [kind for kind, _ in whole]
    assert kinds[0] == "started" and whole[0][1]["cycles"] == dict.fromkeys(seeds, 0)
    assert set(kinds[1 : -len(seeds)]) == {"checkpoint"}
    assert kinds[-len(seeds) :] == ["result"] * len(seeds)
    results = {p["seed"]: p["files"] for kind, p in whole if kind == "result"}
    firsts: dict[int, bytes] = {}
    logs: dict[int, bytes] = {}  # each run's log as the driver writes it from the messages
    for kind, p in whole:
        if kind == "checkpoint":
            firsts.setdefault(p["seed"], p["data"])
            assert p["at"] == len(logs.get(p["seed"], b""))  # each frame after the one before
            logs[p["seed"]] = logs.get(p["seed"], b"") + p["data"]
    assert sorted(results) == sorted(firsts) == sorted(seeds)
    for seed, log in logs.items():
        sent = sum(1 for kind, p in whole if kind == "checkpoint" and p["seed"] == seed)
        assert len(resume.frames(log)) == sent  # one chain, a frame per checkpoint
    cycles = {s: resume.read(data)[0]["cycle"] for s, data in firsts.items()}
    assert all(100 <= c < 300 for c in cycles.values())
    continued = list(run_task(config, seeds, firsts, 100))
    assert continued[0][0] == "started" and continued[0][1]["cycles"] == cycles
    for kind, p in continued:
        if kind == "result":
            assert_same_files(p["files"], results[p["seed"]])
    if len(seeds) > 1:
        for seed in seeds:
            (alone,) = [p for kind, p in run_task(config, [seed], {}, 0) if kind == "result"]
            assert_same_files(alone["files"], results[seed])


def test_a_lost_batch_sends_only_its_unfinished_runs_again(tmp_path, monkeypatch, capsys):
    """A batch task of 4 runs loses its node after 3 results and a checkpoint of the 4th:
    only the 4th is submitted again, with that checkpoint; each run is stored once."""
    monkeypatch.setitem(sys.modules, "ray", FakeRay(initialized=True))
    config = ExperimentConfig(cycles=10)
    calls, done = [], []
    task = losing_task(lost_attempts=1, calls=calls)
    executor = RayExecutor(max_retries=1, task=task, checkpoint_every=100, batch=True)
    executor.map_runs([(config, s) for s in range(4)], tmp_path, lambda: done.append(1))
    assert calls == [([0, 1, 2, 3], {}, 100), ([0], {0: b"c1"}, 100)]
    assert len(done) == 4
    stems = [f"{config.config_hash()}_{s}" for s in range(4)]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        f"{stem}.{ext}" for stem in stems for ext in ("json", "npz")
    )
    err = capsys.readouterr().err.splitlines()
    label = f"(config {config.config_hash()[:12]})"
    assert err == [  # the line names the runs submitted again
        f"run growsnn seed 0 {label}: node lost (NodeDiedError); retry 1 of 1",
        f"run growsnn seed 0 {label}: continues from cycle 100 on node n1",
    ]
