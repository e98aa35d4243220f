"""reproduce/video.py as the user runs it: a video of a live or stored run, read back frame by
frame, tracked in MLflow, and one-line errors with exit code 2 on bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest

import growsnn_torch
from growsnn_torch import to_graph_dict
from reproduce import video
from reproduce.config import ExperimentConfig
from reproduce.parallel import save_result
from reproduce.runner import run_one

REPO = Path(__file__).resolve().parents[1]
TINY = ["--no-mlflow", "--no-progress", "--dpi", "40"]


def run_video(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "MLFLOW_TRACKING_URI"}
    env["MPLBACKEND"] = "Agg"
    return subprocess.run(
        [sys.executable, str(REPO / "reproduce" / "video.py"), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def stored(path: Path) -> growsnn_torch.Network:
    """The network in a network or run checkpoint, as the script reads it."""
    parser = video.cli.Parser(prog="test")
    return video.stored_network(parser, video.Args(from_checkpoint=path))[2]


def frame_count(path: Path) -> int:
    if path.suffix == ".gif":
        return len(imageio.mimread(path))
    with imageio.get_reader(path) as reader:
        return reader.count_frames()


@pytest.fixture(scope="module")
def stored_run(tmp_path_factory) -> Path:
    """A stored 100-cycle run (result JSON, records, network) and its run checkpoint."""
    runs = tmp_path_factory.mktemp("stored") / "runs"
    runs.mkdir()
    config = ExperimentConfig(cycles=100)
    result = run_one(config, 3, checkpoint=runs / "run.ckpt.safetensors", checkpoint_every=50)
    return save_result(result, runs)


def test_a_live_run_writes_an_mp4_with_one_frame_every_k_cycles(tmp_path) -> None:
    proc = run_video(["--cycles", "60", "--every", "10", "--out", "out", *TINY], tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "out"
    assert frame_count(out / "run.mp4") == 6
    with imageio.get_reader(out / "run.mp4") as reader:
        first = reader.get_data(0)
    assert first.shape == (360, 640, 3)  # 16 x 9 inches at 40 dpi
    doc = json.loads((out / "video.json").read_text())
    assert doc["frames"] == 6 and doc["cycles"] == 60 and doc["source"] == "live"
    assert doc["network_cycles"] == [0, 60]
    assert (out / "last_frame.png").stat().st_size > 10_000
    assert sorted(p.name for p in out.iterdir()) == [
        "last_frame.png",
        "network.safetensors",
        "run.mp4",
        "video.json",
    ]  # no partial file left


def test_the_live_video_shows_the_run_that_the_runner_records(tmp_path) -> None:
    """Same seeding as every script: the path in the video is run_one's, to the last bit."""
    args = ["--cycles", "40", "--every", "20", "--seed", "2", "--out", str(tmp_path)]
    summary = video.main([*args, *TINY])
    result = run_one(ExperimentConfig(cycles=40), 2)
    assert summary["final_pose"] == result.records.poses()[-1].tolist()
    assert summary["total_reward"] == result.table1["total_reward"]
    assert summary["crashes"] == result.table1["crashes"]
    assert summary["network"]["neurons"] == result.table1["neurons"]


def test_a_stored_run_drives_on_into_a_gif(stored_run, tmp_path) -> None:
    args = ["--from-run", str(stored_run), "--cycles", "30", "--every", "10", "--format", "gif"]
    proc = run_video([*args, "--out", "gif", *TINY], tmp_path)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((tmp_path / "gif" / "video.json").read_text())
    assert doc["network_cycles"] == [100, 130] and doc["seed"] == 3
    assert doc["source"] == str(stored_run)
    assert frame_count(tmp_path / "gif" / "run.gif") == 3


def test_a_stored_frozen_network_drives_on_frozen(tmp_path) -> None:
    """A hand-wired run's network is frozen (θ_R = ∞, which JSON cannot hold): the video's
    configuration keeps the run's own section, and the network drives on unchanged."""
    runs = tmp_path / "runs"
    runs.mkdir()
    result = run_one(ExperimentConfig(cycles=40, controller="handwired"), 1)
    path = save_result(result, runs)
    proc = run_video(["--from-run", str(path), "--cycles", "20", "--out", "o", *TINY], tmp_path)
    assert proc.returncode == 0, proc.stderr
    start = growsnn_torch.load(tmp_path / "o" / "start_network.safetensors")
    end = growsnn_torch.load(tmp_path / "o" / "network.safetensors")
    assert start.config == end.config == result.network.config
    assert start.config.theta_R_positive == float("inf")
    assert to_graph_dict(end)["axons"] == to_graph_dict(start)["axons"]


@pytest.mark.parametrize("name", ["network", "run checkpoint"])
def test_a_checkpoint_drives_on_and_the_video_is_an_mlflow_artifact(
    stored_run, tmp_path, monkeypatch, name
) -> None:
    from mlflow import MlflowClient

    path = (
        stored_run.with_suffix(".safetensors")
        if name == "network"
        else stored_run.parent / "run.ckpt.safetensors"
    )
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    out = str(tmp_path / "out")
    args = ["--from-checkpoint", str(path), "--cycles", "20", "--every", "10", "--out", out]
    summary = video.main([*args, "--no-progress", "--dpi", "40"])
    start = 100 if name == "network" else 50  # the run checkpoint was written at cycle 50
    assert summary["network_cycles"] == [start, start + 20] and summary["frames"] == 2
    client = MlflowClient(tracking_uri=uri)
    (run,) = client.search_runs([client.get_experiment_by_name("video").experiment_id])
    assert run.info.status == "FINISHED" and run.data.tags["source"] == str(path)
    assert run.data.metrics["frames"] == 2
    assert run.data.params["cycles"] == "20"
    artifacts = {a.path for a in client.list_artifacts(run.info.run_id)}
    assert {"run.mp4", "last_frame.png", "video.json", "network.safetensors"} <= artifacts
    assert "start_network.safetensors" in artifacts
    started = growsnn_torch.load(tmp_path / "out" / "start_network.safetensors")
    assert started.cycle == start and to_graph_dict(started) == to_graph_dict(stored(path))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--every", "0"], "argument --every: 0 is below 1"),
        (["--format", "avi"], "argument --format: invalid choice: 'avi'"),
        (["--raster-seconds", "nan"], "argument --raster-seconds: nan is not a finite number"),
        (["--from-run", "missing.json"], "--from-run 'missing.json': no such file"),
        (["--from-checkpoint", "video.json"], "--from-checkpoint 'video.json': "),
        (["--from-run", "a", "--from-checkpoint", "b"], "expected at most one of them"),
        (["--set", "controller=random"], "a baseline without a network has nothing to show"),
        (["--set", "network.eta_a=-1"], "network.eta_a"),
        (["--map", "nowhere.map"], "nowhere.map': no such .map file"),
        (["--out", "video.json"], "--out 'video.json' exists and is not a folder"),
    ],
)
def test_bad_input_stops_with_one_line_and_exit_2(tmp_path, monkeypatch, capsys, args, message):
    monkeypatch.chdir(tmp_path)
    Path("video.json").write_text("{}")  # an existing file that is no checkpoint, no folder
    with pytest.raises(SystemExit) as stop:
        video.main([*args, *TINY])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("video.py: error: ") and message in err
    assert sorted(os.listdir(tmp_path)) == ["video.json"]  # nothing written


def test_a_stored_network_keeps_its_parameters(stored_run, tmp_path) -> None:
    args = ["--from-run", str(stored_run), "--set", "network.eta_a=0.01", "--out", "o", *TINY]
    proc = run_video(args, tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "video.py: error: --set network.eta_a=0.01: a stored network keeps its own parameters"
    ]
    assert not (tmp_path / "o").exists()


def test_labels_name_every_input_and_output_of_the_robot() -> None:
    config = ExperimentConfig()
    names = video.sonar_names(config)
    assert names[:2] == ["sonar 0 (+30°) far", "sonar 0 (+30°) near"] and len(names) == 12
    motors = video.motor_names(config)
    assert motors == [
        "left wheel forward",
        "left wheel backward",
        "right wheel forward",
        "right wheel backward",
    ]
    assert np.unique(names + motors).size == 16


def test_a_run_stopped_part_way_leaves_no_half_written_video(tmp_path, monkeypatch) -> None:
    drawn = []
    real_draw = video.FramePainter.draw

    def draw_then_stop(self, *args):
        if drawn:
            raise KeyboardInterrupt  # Ctrl-C while the second frame is drawn
        drawn.append(1)
        return real_draw(self, *args)

    monkeypatch.setattr(video.FramePainter, "draw", draw_then_stop)
    with pytest.raises(KeyboardInterrupt):
        video.main(["--cycles", "20", "--every", "10", "--out", str(tmp_path), *TINY])
    assert drawn == [1] and list(tmp_path.iterdir()) == []
