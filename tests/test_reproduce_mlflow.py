"""MLflow tracking, read back through MlflowClient: a real ``mlflow server`` and the default
local store (sqlite:///mlflow.db in the working directory)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

import growsnn_torch
from reproduce import fig6, table1, tracking
from reproduce.config import ExperimentConfig, flatten
from reproduce.runner import replay, run_one
from reproduce.table1 import BASELINES
from reproduce.tracking import param_items

REPO = Path(__file__).resolve().parents[1]
CHILD_ARTIFACTS = {
    "network.safetensors",
    "network.png",
    "events.jsonl",
    "trajectory.png",
    "run.json",
}


def runs_of(client, experiment: str, since_ms: int = 0):
    """Parent and nested runs of ``experiment`` started at or after ``since_ms`` (the server is
    shared by the whole session: other tests log reproductions into the same experiments)."""
    exp = client.get_experiment_by_name(experiment)
    assert exp is not None, experiment
    runs = [r for r in client.search_runs([exp.experiment_id]) if r.info.start_time >= since_ms]
    parents = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]
    ids = {r.info.run_id for r in parents}
    children = [r for r in runs if r.data.tags.get("mlflow.parentRunId") in ids]
    return parents, children


def artifact_names(client, run_id: str) -> set[str]:
    return {a.path for a in client.list_artifacts(run_id)}


def check_table1_runs(
    client, tmp: Path, cycles: int, runs: int, baseline_runs: int, since_ms: int = 0
):
    parents, children = runs_of(client, "table1", since_ms)
    assert len(parents) == 1
    parent = parents[0]
    pid = parent.info.run_id
    assert parent.info.status == "FINISHED"
    assert len(children) == runs + len(BASELINES) * baseline_runs
    assert {c.data.tags["mlflow.parentRunId"] for c in children} == {pid}
    # tags: git commit, paper table, config hash, seed
    assert parent.data.tags["paper"] == "Table 1"
    assert parent.data.tags["git_commit"] and parent.data.tags["config_hash"]
    growsnn = sorted(
        (c for c in children if c.data.tags["controller"] == "growsnn"),
        key=lambda c: int(c.data.tags["seed"]),
    )
    assert [c.data.tags["seed"] for c in growsnn] == [str(s) for s in range(runs)]
    # params: the full resolved config
    config = ExperimentConfig(cycles=cycles)
    expected = dict(param_items(flatten(config.to_dict())))
    assert len(expected) > 60
    for run in (parent, growsnn[0]):
        for key, value in expected.items():
            assert run.data.params[key] == value, key
    assert growsnn[0].data.params["seed"] == "0"
    assert growsnn[0].data.tags["config_hash"] == config.config_hash()
    # metrics: histories at a stride (network size where it changes), and the Table 1 values
    cid = growsnn[0].info.run_id
    for key in ("reward_smoothed", "crashes", "speed_mm_s", "neurons", "inhibitory_axons_local"):
        history = client.get_metric_history(cid, key)
        assert len(history) >= (10 if key in ("reward_smoothed", "speed_mm_s") else 1), key
        steps = [m.step for m in history]
        assert steps == sorted(steps) and steps[-1] == cycles
    assert "table1.total_reward" in growsnn[0].data.metrics
    assert "total_reward.avg" in parent.data.metrics
    # artifacts: checkpoint, drawing, events, trajectory; the table files on the parent
    assert artifact_names(client, cid) == CHILD_ARTIFACTS
    assert {"table1.json", "table1.md", "table1.csv"} <= artifact_names(client, pid)
    local = Path(client.download_artifacts(cid, "network.safetensors", str(tmp)))
    net = growsnn_torch.load(local)
    doc = json.loads(Path(client.download_artifacts(cid, "run.json", str(tmp))).read_text())
    assert net.summary().neurons == doc["table1"]["neurons"]
    baseline = next(c for c in children if c.data.tags["controller"] == "braitenberg")
    assert "network.safetensors" not in artifact_names(client, baseline.info.run_id)
    assert "neurons" not in baseline.data.metrics


class _RecordingClient:
    """Stands in for MlflowClient in MlflowReporter: keeps every log_batch call."""

    def __init__(self) -> None:
        self.batches: list[list] = []

    def create_run(self, experiment_id, tags=None, run_name=None):
        return SimpleNamespace(info=SimpleNamespace(run_id="run"))

    def log_batch(self, run_id, metrics=(), params=(), tags=()):
        if metrics:
            self.batches.append(list(metrics))

    def log_artifacts(self, run_id, folder):
        pass

    def set_terminated(self, run_id, status="FINISHED"):
        pass


def test_network_size_is_logged_where_it_changes_and_draws_the_same_line(monkeypatch):
    """The size metrics keep, of each flat stretch of the per-stride series, its first and
    last point: filled forward from the kept points, they give every stride's value back.
    The other metrics keep every stride; batches are full (1000) except the last."""
    monkeypatch.setattr(tracking, "stage_run_artifacts", lambda result, folder: [])
    client = _RecordingClient()
    config = ExperimentConfig(cycles=1500, record_every=3)
    result = run_one(config, 1)
    replay(result, [tracking.MlflowReporter(client, "0", stride=3)])
    assert len(client.batches) >= 2
    assert [len(b) for b in client.batches[:-1]] == [1000] * (len(client.batches) - 1)
    points: dict[str, list[tuple[int, float]]] = {}
    for m in (m for b in client.batches for m in b):
        points.setdefault(m.key, []).append((m.step, m.value))
    strides = np.arange(3, config.cycles + 1, 3)
    for key in ("reward_smoothed", "crashes", "speed_mm_s"):
        assert [s for s, _ in points[key]] == strides.tolist(), key
    changes = 0
    for key in ("neurons", "excitatory_axons", "excitatory_dendrites",
                "inhibitory_axons_local", "inhibitory_axons_learned"):  # fmt: skip
        every = result.records.size[key][strides // config.record_every - 1]
        steps, values = (np.array(v) for v in zip(*points[key], strict=True))
        assert steps[0] == strides[0] and steps[-1] == config.cycles, key
        assert np.all(np.diff(steps) > 0) and np.isin(steps, strides).all(), key
        filled = values[np.searchsorted(steps, strides, side="right") - 1]
        assert np.array_equal(filled, every), key
        assert len(steps) <= 2 * (np.count_nonzero(np.diff(every)) + 1), key
        changes += np.count_nonzero(np.diff(every))
    assert changes > 0  # the network grew: the test saw a change, not only flat series
    assert points["wall_s"][0][0] == config.cycles and "table1.total_reward" in points


_NO_IMPORT_IN_HOOKS = """
import sys
from types import SimpleNamespace
from reproduce.config import ExperimentConfig
from reproduce.runner import run_one
from reproduce.tracking import MlflowReporter

class Client:
    def create_run(self, experiment_id, tags=None, run_name=None):
        return SimpleNamespace(info=SimpleNamespace(run_id="run"))
    def log_batch(self, run_id, metrics=(), params=(), tags=()):
        pass
    def log_artifacts(self, run_id, folder):
        self.artifacts = sorted(p.name for p in __import__("pathlib").Path(folder).iterdir())
    def set_terminated(self, run_id, status="FINISHED"):
        pass

client = Client()
light = "matplotlib" not in sys.modules
reporter = MlflowReporter(client, "0")
before = set(sys.modules)
run_one(ExperimentConfig(cycles=300), 0, reporters=(reporter,))
new = sorted(m for m in set(sys.modules) - before if m.split(".")[0] in ("matplotlib", "PIL"))
print(light, client.artifacts, new)
"""


def test_a_live_runs_hooks_import_no_plotting_module(tmp_path):
    """The reporter imports matplotlib when it is made, not in a hook between two blocks of
    control cycles (0.3-0.45 s once per process: a stall of the loop); the run's figures
    are still drawn."""
    out = subprocess.run(
        [sys.executable, "-c", _NO_IMPORT_IN_HOOKS],
        capture_output=True, text=True, check=True, cwd=tmp_path, timeout=300,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )  # fmt: skip
    line = out.stdout.strip().splitlines()[-1]
    assert line.startswith("True "), line  # importing reproduce.tracking stays light
    assert "'network.png'" in line and "'trajectory.png'" in line, line
    assert line.endswith(" []"), line  # no matplotlib or PIL module imported during the run


def test_reproduction_against_a_real_mlflow_server(server, tmp_path):
    from mlflow import MlflowClient

    url, _ = server
    since_ms = int(time.time() * 1000) - 1000
    env = {**os.environ, "MLFLOW_TRACKING_URI": url, "MPLBACKEND": "Agg"}
    args = ["--runs", "2", "--cycles", "150", "--workers", "1", "--baseline-runs", "1"]
    proc = subprocess.run(
        [sys.executable, str(REPO / "reproduce" / "table1.py"), *args, "--no-progress"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    client = MlflowClient(tracking_uri=url)
    check_table1_runs(client, tmp_path, cycles=150, runs=2, baseline_runs=1, since_ms=since_ms)
    assert not (tmp_path / "mlflow.db").exists()  # everything went to the server

    # a figure reproduction: its own experiment, the figure and its data on the parent
    os.environ["MLFLOW_TRACKING_URI"] = url
    try:
        fig6.main(["--seeds", "1", "--cycles", "100", "--workers", "1", "--no-progress",
                   "--out", str(tmp_path / "out")])  # fmt: skip
    finally:
        del os.environ["MLFLOW_TRACKING_URI"]
    parents, children = runs_of(client, "fig6", since_ms)
    assert len(parents) == 1 and len(children) == 2
    assert {c.data.tags["variant"] for c in children} == {
        fig6.OFF,
        fig6.ON,
    }
    assert parents[0].data.tags["paper"] == "Fig. 6"
    assert {"fig6.png", "fig6.json"} <= artifact_names(client, parents[0].info.run_id)


def test_default_local_store_in_the_working_directory(tmp_path, monkeypatch):
    from mlflow import MlflowClient

    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    table1.main(["--runs", "1", "--cycles", "120", "--workers", "1", "--baseline-runs", "1",
                 "--no-progress"])  # fmt: skip
    assert (tmp_path / "mlflow.db").is_file()
    client = MlflowClient(tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}")
    parents, children = runs_of(client, "table1")
    assert len(parents) == 1 and len(children) == 1 + len(BASELINES)
    cid = next(c for c in children if c.data.tags["controller"] == "growsnn").info.run_id
    assert artifact_names(client, cid) == CHILD_ARTIFACTS
    assert (tmp_path / "mlartifacts" / "table1").is_dir()
    assert client.get_metric_history(cid, "reward_smoothed")


def test_a_store_created_twice_at_once_keeps_the_first_and_its_open_connections(
    tmp_path, monkeypatch
):
    """Two processes creating one sqlite store at once (two notebooks in one folder): the
    second, finishing its tables after the first store is in place and in use, must not
    replace it. It did (os.replace), and the first process's next write failed with "attempt
    to write a readonly database"."""
    from mlflow import MlflowClient

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    first: list[MlflowClient] = []

    class SlowCreator(MlflowClient):  # the second process; the first finishes meanwhile
        def search_experiments(self, *args, **kwargs):
            result = super().search_experiments(*args, **kwargs)
            if not first:
                monkeypatch.setattr("mlflow.MlflowClient", MlflowClient)
                tracking.create_sqlite_store(uri)  # the first process creates the store ...
                client = MlflowClient(tracking_uri=uri)
                client.create_experiment("first")  # ... and uses it
                first.append(client)
            return result

    monkeypatch.setattr("mlflow.MlflowClient", SlowCreator)
    tracking.create_sqlite_store(uri)
    monkeypatch.setattr("mlflow.MlflowClient", MlflowClient)
    (client,) = first
    client.create_experiment("second write")  # the readonly-database error was here
    names = {e.name for e in MlflowClient(tracking_uri=uri).search_experiments()}
    assert {"first", "second write"} <= names
    assert not list(tmp_path.glob(".mlflow.db.*.creating"))  # the loser's file is removed


def test_a_killed_creations_leftover_is_removed_a_live_ones_kept(tmp_path):
    from mlflow import MlflowClient

    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()  # fmt: skip
    dead = tmp_path / f".mlflow.db.{gone}.0a1b2c3d.creating"
    live = tmp_path / f".mlflow.db.{os.getpid()}.4e5f6a7b.creating"
    dead.write_bytes(b"half a migration")
    live.write_bytes(b"")
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    tracking.create_sqlite_store(uri)
    assert not dead.exists() and live.exists()
    MlflowClient(tracking_uri=uri).create_experiment("works")


def test_fig5_logs_its_summary_with_variant_labels_mlflow_refuses_raw(tmp_path, monkeypatch):
    """fig5's variant labels ("Run 1 (run1)") carry characters MLflow refuses in metric names;
    the full-size reproduction failed there after its runs had finished."""
    from mlflow import MlflowClient

    from reproduce import fig5
    from reproduce.tracking import metric_name

    assert metric_name("late_reward.Run 1 (run1).mean") == "late_reward.Run 1 _run1_.mean"
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    fig5.main(["--seeds", "1", "--cycles", "120", "--workers", "1", "--no-progress"])
    client = MlflowClient(tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}")
    parents, children = runs_of(client, "fig5")
    assert len(parents) == 1 and len(children) == 3
    names = set(parents[0].data.metrics)
    assert "late_reward.Run 1 _run1_.mean" in names
