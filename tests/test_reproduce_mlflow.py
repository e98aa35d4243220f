"""MLflow tracking, read back through MlflowClient: a real ``mlflow server`` and the default
local store (sqlite:///mlflow.db in the working directory)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
import urllib.request
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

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
    """The size metrics and the cumulative crashes keep, of each flat stretch of the
    per-stride series, its first and last point: filled forward from the kept points, they
    give every stride's value back. The other metrics keep every stride; batches are full
    (1000) except the last."""
    monkeypatch.setattr(tracking, "stage_run_artifacts", lambda result, folder: [])
    client = _RecordingClient()
    config = ExperimentConfig(cycles=1500, record_every=3)
    result = run_one(config, 6)  # (a seed that crashes within these cycles)
    replay(result, [tracking.MlflowReporter(client, "0", stride=3)])
    assert len(client.batches) >= 2
    assert [len(b) for b in client.batches[:-1]] == [1000] * (len(client.batches) - 1)
    points: dict[str, list[tuple[int, float]]] = {}
    for m in (m for b in client.batches for m in b):
        points.setdefault(m.key, []).append((m.step, m.value))
    strides = np.arange(3, config.cycles + 1, 3)
    for key in ("reward_smoothed", "speed_mm_s"):
        assert [s for s, _ in points[key]] == strides.tolist(), key
    changes = 0
    crashes = np.cumsum(result.records.cycle["crash"])[strides - 1]
    assert crashes[-1] > 0  # (the robot crashed: the crash series is not flat)
    for key in ("crashes", "neurons", "excitatory_axons", "excitatory_dendrites",
                "inhibitory_axons_local", "inhibitory_axons_learned"):  # fmt: skip
        every = (
            crashes if key == "crashes"
            else result.records.size[key][strides // config.record_every - 1]
        )  # fmt: skip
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


TABLE1_ARGS = ["--runs", "2", "--cycles", "150", "--workers", "1", "--baseline-runs", "1"]


def run_table1(url: str, cwd: Path, *args: str, **env: str) -> subprocess.CompletedProcess:
    """``reproduce/table1.py`` in a subprocess, tracked at ``url``; it must succeed."""
    proc = subprocess.run(
        [sys.executable, str(REPO / "reproduce" / "table1.py"), *args, "--no-progress"],
        cwd=cwd,
        env={**os.environ, "MLFLOW_TRACKING_URI": url, "MPLBACKEND": "Agg", **env},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    return proc


@pytest.fixture(scope="module")
def table1_on_server(server, tmp_path_factory):
    """One tiny Table 1 reproduction logged to the real server: (url, its folder, the
    process, the time it started in ms)."""
    url, _ = server
    folder = tmp_path_factory.mktemp("table1_on_server")
    since_ms = int(time.time() * 1000) - 1000
    commit = head_commit()
    proc = run_table1(url, folder, *TABLE1_ARGS)
    assert head_commit() == commit, "a commit during the run: its tags cannot be checked"
    return url, folder, proc, since_ms


def head_commit() -> str:
    return subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True,
                          text=True, check=True).stdout.strip()  # fmt: skip


def rest(url: str, endpoint: str, body: dict | None = None, **query: str) -> dict:
    """``url/api/2.0/mlflow/<endpoint>``, the server's REST API as the UI reads it: GET with
    ``query``, or POST of the JSON ``body``."""
    from urllib.parse import urlencode

    address = f"{url}/api/2.0/mlflow/{endpoint}?{urlencode(query)}"
    data = None if body is None else json.dumps(body).encode()
    request = urllib.request.Request(address, data, {"Content-Type": "application/json"})
    with urllib.request.urlopen(request, timeout=30) as r:
        return json.load(r)


def test_reproduction_against_a_real_mlflow_server(table1_on_server, tmp_path):
    from mlflow import MlflowClient

    url, folder, _, since_ms = table1_on_server
    client = MlflowClient(tracking_uri=url)
    check_table1_runs(client, tmp_path, cycles=150, runs=2, baseline_runs=1, since_ms=since_ms)
    assert not (folder / "mlflow.db").exists()  # everything went to the server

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
    assert {"late_reward.inhibition_on.mean", "late_reward.inhibition_off.mean"} <= set(
        parents[0].data.metrics
    )
    assert {c.info.run_name for c in children} == {
        f"fig6 {fig6.OFF} seed0",
        f"fig6 {fig6.ON} seed0",
    }


def test_the_experiment_is_a_model_training_one_and_the_metrics_have_steps(table1_on_server):
    """Read back as the UI reads it (the REST API): the experiment tag that makes MLflow 3's
    UI open on the runs, not on its GenAI tracing wizard; per-cycle metrics with steps (the
    cycle numbers), which the UI draws as curves; summary metrics at one step."""
    url, _, _, since_ms = table1_on_server
    exp = rest(url, "experiments/get-by-name", experiment_name="table1")["experiment"]
    tags = {t["key"]: t["value"] for t in exp["tags"]}
    assert tags[tracking.EXPERIMENT_KIND_TAG] == "custom_model_development"
    found = rest(
        url, "runs/search", {"experiment_ids": [exp["experiment_id"]], "max_results": 1000}
    )
    runs = [r for r in found["runs"] if int(r["info"]["start_time"]) >= since_ms]
    nested = [r for r in runs if r["info"]["run_name"] == "table1 growsnn seed1"]
    assert len(nested) == 1
    for key in ("reward_smoothed", "crashes", "speed_mm_s", "neurons"):
        history = rest(url, "metrics/get-history", run_id=nested[0]["info"]["run_id"],
                       metric_key=key)["metrics"]  # fmt: skip
        steps = [int(m.get("step", 0)) for m in history]
        assert steps == sorted(set(steps)) and steps[-1] == 150, key
    rewards = rest(url, "metrics/get-history", run_id=nested[0]["info"]["run_id"],
                   metric_key="reward_smoothed")["metrics"]  # fmt: skip
    assert len(rewards) >= 10  # a curve, not a bar
    (parent,) = [r for r in runs if r["info"]["run_name"] == "table1-2x150"]
    history = rest(url, "metrics/get-history", run_id=parent["info"]["run_id"],
                   metric_key="total_reward.avg")["metrics"]  # fmt: skip
    assert [int(m.get("step", 0)) for m in history] == [0]


def test_runs_carry_the_standard_tags_and_names_without_spaces(table1_on_server):
    from mlflow import MlflowClient

    url, folder, proc, since_ms = table1_on_server
    client = MlflowClient(tracking_uri=url)
    parents, children = runs_of(client, "table1", since_ms)
    (parent,) = parents
    commit = head_commit()
    for run in (parent, *children):
        t = run.data.tags
        assert t["mlflow.source.git.commit"] == commit
        assert t["mlflow.source.name"].endswith("table1.py") and t["mlflow.user"]
        assert t["mlflow.source.type"] == "LOCAL"
    assert parent.info.run_name == "table1-2x150"
    assert sorted(c.info.run_name for c in children) == [
        "table1 braitenberg seed0", "table1 growsnn seed0", "table1 growsnn seed1",
        "table1 handwired seed0", "table1 random seed0",
    ]  # fmt: skip
    # the summary: the nine row averages, how many lie in the paper's band, learning counts
    doc = json.loads((folder / "out" / "table1.json").read_text())
    metrics = parent.data.metrics
    assert {f"{k}.avg" for k in doc["rows"]} <= set(metrics)
    assert metrics["rows_in_paper_range"] == sum(v is True for v in doc["in_paper_range"].values())
    for run in (parent, *children):
        for name in run.data.metrics:
            assert re.fullmatch(r"[A-Za-z0-9_.]+", name), name
    assert "table1.png" in artifact_names(client, parent.info.run_id)
    # one line says where the runs went; none of MLflow's "View run" lines
    lines = [line for line in proc.stdout.splitlines() if "MLflow" in line or "View" in line]
    assert lines == [
        f"MLflow: parent run 'table1-2x150', 5 nested runs (5 logged now), experiment 'table1': "
        f"{url}/#/experiments/{parent.info.experiment_id}/runs?workflowType=machine_learning"
    ]


def test_running_a_finished_command_again_logs_no_twin_runs(table1_on_server):
    """The same command again: the parent is found by its reproduction key, the nested runs by
    config hash and seed; no run is added, no summary point either."""
    from mlflow import MlflowClient

    url, folder, _, since_ms = table1_on_server
    client = MlflowClient(tracking_uri=url)
    before = runs_of(client, "table1", since_ms)
    again = run_table1(url, folder, *TABLE1_ARGS)
    after = runs_of(client, "table1", since_ms)
    ids = [sorted(r.info.run_id for r in runs) for runs in (*before, *after)]
    assert ids[0] == ids[2] and ids[1] == ids[3] and len(ids[1]) == 5
    (parent,) = after[0]
    assert parent.info.status == "FINISHED" and parent.data.tags["attempts"] == "2"
    assert len(client.get_metric_history(parent.info.run_id, "total_reward.avg")) == 1
    assert "(0 logged now)" in again.stdout


def test_experiment_from_the_environment_or_the_flag_and_a_run_name(server, tmp_path):
    """MLFLOW_EXPERIMENT_NAME routes a script's runs; --experiment wins over it; a --set
    ablation's parent is named by its overrides, or by --run-name."""
    from mlflow import MlflowClient

    url, _ = server
    client = MlflowClient(tracking_uri=url)
    tiny = ["--runs", "1", "--cycles", "100", "--workers", "1", "--baseline-runs", "0"]
    env = {"MLFLOW_EXPERIMENT_NAME": "table1-ablations"}
    run_table1(url, tmp_path, *tiny, "--set", "network.eta_a=0.02", **env)
    run_table1(url, tmp_path, *tiny, "--set", "network.eta_a=0.08", "--experiment",
               "table1-mine", "--run-name", "eta 0.08", **env)  # fmt: skip
    for name, run_name, eta in (
        ("table1-ablations", "table1-1x100 network.eta_a=0.02", "0.02"),
        ("table1-mine", "eta 0.08", "0.08"),
    ):
        exp = client.get_experiment_by_name(name)
        assert exp.tags[tracking.EXPERIMENT_KIND_TAG] == tracking.EXPERIMENT_KIND
        parents, children = runs_of(client, name)
        assert [p.info.run_name for p in parents] == [run_name]
        assert [c.info.run_name for c in children] == ["table1 growsnn seed0"]
        assert children[0].data.params["network.eta_a"] == eta


def test_metric_names_are_a_stable_mapping_without_spaces_or_punctuation():
    m = tracking.metric_name
    assert m("late_reward.Run 1 (run1).mean") == "late_reward.Run_1_run1.mean"
    assert m("eta_a=0.02, reward=run1.crashes.mean") == "eta_a_0.02_reward_run1.crashes.mean"
    assert m("late_reward.θ_R x0.4, η x1.mean") == "late_reward.theta_R_x0.4_eta_x1.mean"
    assert m("total_reward.avg") == "total_reward.avg"
    assert m(m("a (b).c")) == m("a (b).c")


def test_two_labels_that_map_to_one_metric_name_are_refused(tmp_path):
    cfg = ExperimentConfig(cycles=30, controller="braitenberg")
    with tracking.Tracker("clash", paper="test", uri=f"sqlite:///{tmp_path / 'db'}") as tr:
        tr.start(cfg, {})
        with pytest.raises(ValueError, match="both map to 'late_reward.a_b.mean'"):
            tr.log_summary({"late_reward.a b.mean": 1.0, "late_reward.a(b).mean": 2.0})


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
    the full-size reproduction failed there after its runs had finished. Its metrics are
    named by the reward variant instead."""
    from mlflow import MlflowClient

    from reproduce import fig5

    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    fig5.main(["--seeds", "1", "--cycles", "120", "--workers", "1", "--no-progress"])
    client = MlflowClient(tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}")
    parents, children = runs_of(client, "fig5")
    assert len(parents) == 1 and len(children) == 3
    names = set(parents[0].data.metrics)
    assert {f"{m}.{r}.mean" for m in ("late_reward", "late_positive_share")
            for r in ("run1", "run2", "run3")} <= names  # fmt: skip
    assert "test.difference" in names  # (the p-values need two seeds a variant)
