"""An interrupted sweep: ``python reproduce/table1.py`` SIGKILLed at a random moment
and started again with the same arguments ends with exactly the requested runs, the same
numbers as a sweep that never stopped, and one MLflow parent showing each run once."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import time
from pathlib import Path

from scriptkit import finish, start_script

from reproduce import resume

REPO = Path(__file__).resolve().parents[1]
ARGS = ["--runs", "2", "--cycles", "300", "--baseline-runs", "1", "--workers", "2"]
ARGS += ["--checkpoint-every", "100", "--no-progress", "--out", "out"]
JOBS = 5  # 2 growsnn runs + 1 random + 1 braitenberg + 1 handwired


def start(cwd: Path, extra: list[str] = ()) -> subprocess.Popen:
    env = {**os.environ, "MLFLOW_TRACKING_URI": f"sqlite:///{cwd / 'mlflow.db'}"}
    return start_script("table1", [*ARGS, *extra], cwd, env)


def wait_gone(pids: list[int], timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        alive = [p for p in pids if Path(f"/proc/{p}").exists() and _state(p) != "Z"]
        if not alive:
            return
        time.sleep(0.1)
    raise AssertionError(f"processes {alive} outlived their killed parent")


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "Z"


def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True)
    return [int(p) for p in out.stdout.split()]


def test_a_sigkilled_sweep_restarted_finishes_every_run_once(tmp_path):
    from mlflow import MlflowClient

    ref_dir, dir_ = tmp_path / "ref", tmp_path / "killed"
    ref_dir.mkdir()
    dir_.mkdir()
    t0 = time.monotonic()
    finish(start(ref_dir, ["--no-mlflow"]))
    duration = time.monotonic() - t0
    moment = random.Random().uniform(0.2, 1.0) * duration
    print(f"SIGKILL after {moment:.2f} s of a {duration:.2f} s sweep")  # to reproduce a failure

    proc = start(dir_, ["--resume"])
    time.sleep(moment)
    workers = _children(proc.pid)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    wait_gone(workers)  # the workers end with their parent (after a checkpoint)

    out, _ = finish(start(dir_, ["--resume"]))
    runs = dir_ / "out" / "runs"
    assert len(list(runs.glob("*.json"))) == JOBS  # none lost, none twice
    assert not list(runs.glob("*.tmp")) and not list(runs.glob(f"*{resume.SUFFIX}"))
    doc = json.loads((dir_ / "out" / "table1.json").read_text())
    ref = json.loads((ref_dir / "out" / "table1.json").read_text())
    assert doc["sweep"]["ran"] + doc["sweep"]["skipped"] == JOBS
    assert doc["runs"] == ref["runs"] and doc["rows"] == ref["rows"]  # none half-counted
    assert doc["baselines"] == ref["baselines"]
    assert "reused" in out

    client = MlflowClient(tracking_uri=f"sqlite:///{dir_ / 'mlflow.db'}")
    exp = client.get_experiment_by_name("table1")
    runs_ = client.search_runs([exp.experiment_id])
    parents = [r for r in runs_ if "mlflow.parentRunId" not in r.data.tags]
    assert len(parents) == 1 and parents[0].info.status == "FINISHED"
    children = [r for r in runs_ if "mlflow.parentRunId" in r.data.tags]
    finished = [c for c in children if c.info.status == "FINISHED"]
    keys = sorted((c.data.tags["controller"], c.data.tags["seed"]) for c in finished)
    assert keys == [
        ("braitenberg", "0"),
        ("growsnn", "0"),
        ("growsnn", "1"),
        ("handwired", "0"),
        ("random", "0"),
    ]
    assert all(c.info.status == "FAILED" for c in children if c not in finished)
    for c in finished:
        assert c.data.tags["mlflow.parentRunId"] == parents[0].info.run_id
        assert "table1.total_reward" in c.data.metrics


def test_a_restarted_reproduction_resumes_its_parent_and_logs_each_run_once(tmp_path):
    """Deterministic version of the kill during logging: the parent was left RUNNING with one
    nested run FINISHED and one cut short (RUNNING); the restart resumes that parent, keeps
    the finished run, marks the cut one FAILED and logs it anew."""
    from reproduce.config import ExperimentConfig
    from reproduce.runner import run_one
    from reproduce.tracking import Tracker, reproduction_key

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    cfg = ExperimentConfig(cycles=30, controller="braitenberg")
    results = [run_one(cfg, s) for s in (0, 1)]
    key = reproduction_key("t", [(cfg, 0), (cfg, 1)], tmp_path / "out")
    first = Tracker("t", paper="Table 1", uri=uri)
    parent = first.start(cfg, {"runs": 2}, key=key)
    done = first.log_result(results[0])
    cut = first.client.create_run(
        first.experiment_id,
        tags={"mlflow.parentRunId": parent, "config_hash": cfg.config_hash(), "seed": "1"},
    ).info.run_id  # killed here: no __exit__, the parent stays RUNNING

    with Tracker("t", paper="Table 1", uri=uri) as again:
        assert again.start(cfg, {"runs": 2, "workers": 8}, key=key) == parent
        assert again.log_result(results[0]) == done  # not logged twice
        redone = again.log_result(results[1])
    c = again.client
    assert c.get_run(parent).info.status == "FINISHED"
    assert c.get_run(parent).data.tags["attempts"] == "2"
    assert c.get_run(cut).info.status == "FAILED" and c.get_run(cut).data.tags["cut_short"]
    assert c.get_run(done).info.status == c.get_run(redone).info.status == "FINISHED"
    assert len(c.search_runs([again.experiment_id])) == 4  # parent, 2 finished, 1 failed
    # a finished reproduction invoked again is the same record: nothing is logged twice
    with Tracker("t", paper="Table 1", uri=uri) as third:
        assert third.start(cfg, {"runs": 2}, key=key) == parent
        assert [third.log_result(r) for r in results] == [done, redone]
    assert len(c.search_runs([again.experiment_id])) == 4
    assert c.get_run(parent).data.tags["attempts"] == "3"


def test_a_sigkilled_batched_sweep_restarted_gives_the_numbers_of_runs_alone(tmp_path):
    """--batch auto (on 2 workers a batch of the 4 network runs beside the lone baselines,
    each run checkpointing every 100 cycles) SIGKILLed at a random moment and started again
    with --resume: every run stored once, the same table1.json numbers as the same sweep run
    one at a time."""
    ref_dir, dir_ = tmp_path / "ref", tmp_path / "killed"
    ref_dir.mkdir()
    dir_.mkdir()
    batched = ["--runs", "4", "--no-mlflow", "--batch", "auto", "--resume"]
    t0 = time.monotonic()
    finish(start(ref_dir, ["--runs", "4", "--no-mlflow", "--batch", "off"]))
    moment = random.Random().uniform(0.2, 1.0) * (time.monotonic() - t0)
    print(f"SIGKILL after {moment:.2f} s")  # to reproduce a failure

    proc = start(dir_, batched)
    time.sleep(moment)
    workers = _children(proc.pid)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    wait_gone(workers)

    finish(start(dir_, batched))
    runs = dir_ / "out" / "runs"
    assert len(list(runs.glob("*.json"))) == JOBS + 2  # 4 growsnn runs + the 3 baselines
    assert not list(runs.glob("*.tmp")) and not list(runs.glob(f"*{resume.SUFFIX}"))
    doc = json.loads((dir_ / "out" / "table1.json").read_text())
    ref = json.loads((ref_dir / "out" / "table1.json").read_text())
    assert doc["runs"] == ref["runs"] and doc["rows"] == ref["rows"]
    assert doc["baselines"] == ref["baselines"]
