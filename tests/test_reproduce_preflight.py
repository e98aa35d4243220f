"""Before any run, as a new user meets it: the plan printed, ``--dry-run``, and one line with
exit 2 for a tracking store that cannot be used, an ``--out`` that cannot be written and an
``--out`` in use by a running reproduction; Ctrl-C ends with one line and exit code 130.

The scripts run as subprocesses at tiny size; the tracking tests use a real ``mlflow server``
on 127.0.0.1 (``conftest.server``) and ports on 127.0.0.1 that refuse or never answer."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest
from scriptkit import signal_when, start_script

from reproduce import fig5, fig6, sweep, table1, targets, video
from reproduce.config import ExperimentConfig
from reproduce.mlflow_server import free_port
from reproduce.tracking import PROBE_TIMEOUT_S

REPO = Path(__file__).resolve().parents[1]
TINY = ["--cycles", "100", "--no-progress"]


def start(name: str, args: list[str], cwd: Path, uri: str | None = None) -> subprocess.Popen:
    env = {k: v for k, v in os.environ.items() if k != "MLFLOW_TRACKING_URI"}
    if uri is not None:
        env["MLFLOW_TRACKING_URI"] = uri
    return start_script(name, args, cwd, env)


def run(name: str, args: list[str], cwd: Path, uri: str | None = None):
    proc = start(name, args, cwd, uri)
    out, err = proc.communicate(timeout=300)
    return proc.returncode, out, err


def one_line(err: str) -> str:
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err.strip()


def wait_for(check, what: str, timeout: float = 240.0) -> None:
    deadline = time.monotonic() + timeout
    while not check():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.2)


# ---------------------------------------------------------------------- the tracking store
def test_a_refused_tracking_server_stops_at_once_with_one_line(tmp_path):
    uri = f"http://127.0.0.1:{free_port()}"  # nothing listens there
    t0 = time.monotonic()
    code, out, err = run("table1", ["--runs", "1", *TINY], tmp_path, uri)
    assert code == 2 and out == ""
    line = one_line(err)
    assert line.startswith("table1.py: error: MLflow tracking server") and uri in line
    assert "--no-mlflow" in line
    assert time.monotonic() - t0 < 120  # startup only: MLflow's own retries take ~255 s
    assert list(tmp_path.iterdir()) == []  # no out/, no mlflow.db: nothing ran


def test_a_tracking_server_that_never_answers_times_out_in_seconds(tmp_path):
    """A port that accepts connections and never replies (a hung server): the probe gives up
    after its timeout, the script exits 2 with one line and writes nothing."""
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen(8)
        uri = f"http://127.0.0.1:{listener.getsockname()[1]}"
        proc = start("fig5", ["--seeds", "1", *TINY], tmp_path, uri)
        out, err = proc.communicate(timeout=300)
    assert proc.returncode == 2 and out == ""
    line = one_line(err)
    assert uri in line and f"within {PROBE_TIMEOUT_S:g} s" in line
    assert list(tmp_path.iterdir()) == []


def test_the_notebooks_runner_raises_before_any_run_for_a_dead_server(tmp_path):
    from reproduce.notebook_utils import run_variants
    from reproduce.tracking import TrackingUnavailable

    uri = f"http://127.0.0.1:{free_port()}"
    variants = {"default": ExperimentConfig(cycles=100)}
    with pytest.raises(TrackingUnavailable, match="does not answer"):
        run_variants("nb", "nb", "test", variants, [0], tmp_path / "out", 1, uri)
    assert list(tmp_path.iterdir()) == []


def test_an_unwritable_sqlite_store_or_out_folder_is_one_line(tmp_path):
    (tmp_path / "a_file").write_text("not a folder\n")
    uri = f"sqlite:///{tmp_path / 'a_file' / 'mlflow.db'}"
    code, out, err = run("fig6", ["--seeds", "1", *TINY], tmp_path, uri)
    assert code == 2 and uri in one_line(err) and "is not a folder" in err
    code, out, err = run(
        "table1", ["--runs", "1", *TINY, "--no-mlflow", "--out", "a_file/out"], tmp_path
    )
    assert code == 2
    assert one_line(err) == (
        f"table1.py: error: --out 'a_file/out' cannot be made: {tmp_path / 'a_file'} is not "
        "a folder"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


def test_the_plan_names_the_runs_and_a_real_server_and_the_run_follows_it(tmp_path, server):
    """Against a real server: the plan printed first says how many runs of which kind (the
    baselines too), the executor, the folder and the tracking; the run logs that many."""
    from mlflow import MlflowClient

    url, _ = server
    args = ["--runs", "2", "--baseline-runs", "1", "--workers", "1", "--out", "o", *TINY]
    since = int(time.time() * 1000)
    code, out, err = run("table1", args, tmp_path, url)
    assert code == 0, err
    lines = err.splitlines()[:7]
    assert lines[0] == "table1.py: 5 runs of 100 cycles (5 to run, 0 reused from o/runs)"
    assert lines[1].split() == ["growsnn", "seeds", "0..1", "2", "runs"]
    assert lines[2].split() == ["random", "(baseline)", "seed", "0", "1", "run"]
    assert [ln.split()[0] for ln in lines[3:5]] == ["braitenberg", "handwired"]
    executor = "  executor: local, 1 worker process, runs of one config batched"
    assert lines[5:] == [executor, "  results: o (runs in o/runs)"]
    assert err.splitlines()[7] == f"  tracking: MLflow {url}, experiment 'table1'"
    client = MlflowClient(tracking_uri=url)
    exp = client.get_experiment_by_name("table1")
    runs = [r for r in client.search_runs([exp.experiment_id]) if r.info.start_time >= since]
    parents = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]
    assert len(parents) == 1
    children = [r for r in runs if r.data.tags.get("mlflow.parentRunId") == parents[0].info.run_id]
    assert len(children) == 5
    # the same command again: the plan says every run is reused
    code, out, err = run("table1", [*args, "--dry-run"], tmp_path, url)
    assert code == 0, err
    assert json.loads(out)["reused"] == 5
    assert err.splitlines()[0].endswith("(0 to run, 5 reused from o/runs)")


# ---------------------------------------------------------------------- --dry-run
BASELINE_LABELS = [f"{b} (baseline)" for b in table1.BASELINES]
DRY = [
    (table1, ["--runs", "2"], 2 + 5 + 1 + 1, ["growsnn", *BASELINE_LABELS]),
    (fig5, ["--seeds", "2"], 6, list(fig5.VARIANTS)),
    (fig6, ["--seeds", "2"], 4, [fig6.OFF, fig6.ON]),
    (sweep, ["--grid", "eta_a=0.01,0.02", "--seeds", "2"], 4, ["eta_a=0.01", "eta_a=0.02"]),
    (targets, ["--parts", "office,fig6", "--office-seeds", "2", "--fig-seeds", "2"], 4,
     ["office (also Fig. 6)", f"Fig. 6: {fig6.OFF}"]),
]  # fmt: skip


@pytest.mark.parametrize("module, argv, runs, labels", DRY, ids=[d[0].__name__ for d in DRY])
def test_dry_run_prints_the_config_and_the_plan_and_writes_nothing(
    module, argv, runs, labels, tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    with pytest.raises(SystemExit) as stop:
        module.main([*argv, "--cycles", "300", "--set", "network.eta_d=0.03", "--dry-run"])
    assert stop.value.code == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    config = ExperimentConfig.from_dict(doc["config"])  # the full stored form
    assert doc["config"] == config.to_dict() and doc["config_hash"] == config.config_hash()
    assert config.cycles == 300 and config.network.eta_d == 0.03
    assert doc["runs"] == runs == sum(len(v["seeds"]) for v in doc["variants"])
    assert [v["label"] for v in doc["variants"]] == labels
    assert doc["reused"] == 0 and doc["out"] == "out"
    assert doc["tracking"] == {
        "uri": f"sqlite:///{tmp_path / 'mlflow.db'}",
        "experiment": module.__name__.rpartition(".")[2],
    }
    assert captured.err.splitlines()[0].startswith(f"{doc['script']}: {runs} runs of 300 cycles")
    assert list(tmp_path.iterdir()) == []  # no out/, no mlflow.db


def test_video_dry_run_prints_the_config_and_the_frames(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as stop:
        video.main(["--cycles", "305", "--every", "10", "--no-mlflow", "--dry-run"])
    assert stop.value.code == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert ExperimentConfig.from_dict(doc["config"]).cycles == 305
    assert doc["frames"] == 31 and doc["tracking"] is None  # 30 every 10 cycles + the last
    assert "31 frames" in captured.err
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------- Ctrl-C and the lock
def checkpoints(out: Path) -> list[Path]:
    return sorted((out / "runs").glob("*.ckpt.safetensors"))


@pytest.mark.parametrize(
    "workers, signum", [("1", signal.SIGINT), ("2", signal.SIGINT), ("2", signal.SIGTERM)]
)
def test_ctrl_c_or_sigterm_leaves_checkpoints_and_ends_with_one_line(tmp_path, workers, signum):
    """Ctrl-C (SIGINT to the process group, as a terminal sends it), or SIGTERM: exit code
    128 + the signal, no traceback, the last line says what is stored and how to go on."""
    args = ["--runs", "2", "--baseline-runs", "0", "--cycles", "20000", "--workers", workers]
    args += ["--checkpoint-every", "100", "--no-mlflow", "--no-progress", "--out", "o"]
    proc = start("table1", args, tmp_path)
    _, err = signal_when(proc, lambda: checkpoints(tmp_path / "o"), signum)
    assert proc.returncode == 128 + signum, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("table1.py: interrupted: 0 of 2 runs stored in o/runs, ")
    assert last.endswith("with a checkpoint; the same command with --resume continues")
    assert checkpoints(tmp_path / "o")


def test_a_second_run_into_the_same_out_refuses_and_a_killed_one_leaves_no_lock(tmp_path):
    args = ["--runs", "1", "--baseline-runs", "0", "--workers", "1", "--no-mlflow", "--out", "o"]
    lock = tmp_path / "o" / ".lock"
    first = start("table1", [*args, "--cycles", "20000", "--no-progress"], tmp_path)
    try:
        wait_for(lambda: lock.is_file() and lock.read_text().startswith(f"{first.pid} "), "lock")
        code, out, err = run("table1", [*args, *TINY], tmp_path)
        assert code == 2 and out == ""
        line = one_line(err)
        assert line.startswith("table1.py: error: --out 'o' is in use: ")
        assert f"PID {first.pid} (table1.py since " in line
        assert first.poll() is None  # the first one runs on
    finally:
        os.killpg(first.pid, signal.SIGKILL)  # no chance to clean up
        first.wait()
    code, out, err = run("table1", [*args, *TINY], tmp_path)
    assert code == 0, err  # the system released the killed process's lock
    assert json.loads((tmp_path / "o" / "table1.json").read_text())["config"]["cycles"] == 100


def test_world_selects_a_generated_office_and_refuses_anything_else(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    with pytest.raises(SystemExit) as stop:
        table1.main(["--runs", "1", "--cycles", "100", "--world", "gen:1003", "--dry-run"])
    assert stop.value.code == 0
    doc = json.loads(capsys.readouterr().out)
    assert ExperimentConfig.from_dict(doc["config"]).env.world == "gen:1003"
    for argv, needle in (
        (["--world", "gen:x"], "gen:x"),
        (["--world", "office.map"], "--map"),
        (["--world", "gen:3", "--map", "x.map"], "at most one"),
    ):
        with pytest.raises(SystemExit) as stop:
            table1.main([*argv, "--no-mlflow"])
        assert stop.value.code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and needle in err, err
    assert list(tmp_path.iterdir()) == []
