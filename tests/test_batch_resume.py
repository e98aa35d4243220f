"""Checkpoints inside a batch (reproduce/batch.py): each run of a batch writes its own run
checkpoint at the cycles it writes it alone, a batch stopped by an error or a signal
continues from those files, in batches or alone, and every run ends bit-identical to the
same run that never stopped and ran alone; a lone run's checkpoint continues in a batch. For
the growing network and for the baselines without one (a random run's generator and held
command, a Braitenberg run's turn), in both physics modes."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scriptkit import finish, signal_when, start_script
from test_batch import FAST_GROWTH, assert_same_result

from reproduce import resume
from reproduce.baselines import BraitenbergController
from reproduce.batch import run_batch, start_batch
from reproduce.config import ExperimentConfig
from reproduce.executors import tasks_of
from reproduce.runner import SIGNAL_GRACE_CYCLES, Reporter, run_one

REPO = Path(__file__).resolve().parents[1]

CYCLES = 400
SEEDS = [0, 1, 2]  # seed 2 touches a wall for many cycles in both modes
EVERY = 97
#: A baseline's world: sonar noise, so that the seeds of a Braitenberg run differ too, and a
#: start 0.6 m from the hall's south wall, facing it, so that random runs touch it.
BASELINE_WORLD = ("sonar_noise_std_m=0.02", "start_pose=[8.0,7.5,-1.5708]")


def tiny(physics: str, cycles: int = CYCLES, controller: str = "growsnn") -> ExperimentConfig:
    config = ExperimentConfig(cycles=cycles, controller=controller)
    world = FAST_GROWTH if controller == "growsnn" else BASELINE_WORLD
    return config.with_overrides([f"physics={physics}", *world])


@pytest.fixture(
    scope="module",
    params=[(p, c) for c in ("growsnn", "random") for p in ("kinematic", "dynamic")],
    ids=lambda pc: "-".join(pc),
)
def alone(request):
    """The runs alone, never stopped."""
    physics, controller = request.param
    config = tiny(physics, controller=controller)
    runs = {s: run_one(config, s) for s in SEEDS}
    c = runs[2].records.cycle
    assert (c["bumper_front"] | c["bumper_rear"]).sum() > 20  # a dynamic checkpoint waits
    return config, runs


def path_of(folder: Path, config: ExperimentConfig, seed: int) -> Path:
    folder.mkdir(exist_ok=True)
    return resume.checkpoint_path(folder, config, seed)


def cycle_of(folder: Path, config: ExperimentConfig, seed: int) -> int:
    return resume.verify(path_of(folder, config, seed), config, seed)["cycle"]


def comparable(path: Path) -> list[tuple[dict, dict]]:
    """A checkpoint log's frames, each its metadata and tensors without what depends on the
    process or the clock: the wall time and the global generators (which no run draws
    from), and so the digests."""
    out = []
    for frame in resume.frames(path.read_bytes(), str(path)):
        meta = dict(frame.meta)
        for key in ("wall_s", "python_random", "numpy_random", "sha256", "previous"):
            meta.pop(key)
        out.append((meta, {k: v for k, v in frame.tensors.items() if not k.startswith("global.")}))
    return out


def assert_same_checkpoint(got: Path, want: Path) -> None:
    """The same frames: cycles, rewards, records, env and controller states
    (:func:`comparable`)."""
    frames_got, frames_want = comparable(got), comparable(want)
    assert len(frames_got) == len(frames_want)
    for (meta_got, tensors_got), (meta_want, tensors_want) in zip(
        frames_got, frames_want, strict=True
    ):
        assert meta_got == meta_want
        assert tensors_got.keys() == tensors_want.keys()
        for key, value in tensors_want.items():
            assert tensors_got[key].dtype == value.dtype, key
            assert tensors_got[key].numpy().tobytes() == value.numpy().tobytes(), key


class FailAfter(Reporter):
    """Raises once the run of ``seed`` has written ``count`` checkpoints (a crash)."""

    def __init__(self, seed: int, count: int) -> None:
        self.seed, self.count, self.seen = seed, count, 0

    def on_checkpoint(self, path: Path, cycle: int) -> None:
        if path.name.endswith(f"_{self.seed}{resume.SUFFIX}"):
            self.seen += 1
            if self.seen == self.count:
                raise RuntimeError(f"crash after cycle {cycle}")


def test_a_batch_writes_each_run_the_checkpoint_it_writes_alone(alone, tmp_path) -> None:
    config, runs = alone
    (tmp_path / "b").mkdir()
    batched = run_batch(config, SEEDS, checkpoints=tmp_path / "b", checkpoint_every=EVERY)
    for result in batched:
        assert_same_result(result, runs[result.seed])  # checkpointing disturbs nothing
    for s in SEEDS:
        run_one(config, s, checkpoint=path_of(tmp_path / "a", config, s), checkpoint_every=EVERY)
        assert CYCLES - EVERY - 60 < cycle_of(tmp_path / "b", config, s) < CYCLES
        assert_same_checkpoint(
            path_of(tmp_path / "b", config, s), path_of(tmp_path / "a", config, s)
        )


def test_a_batch_stopped_in_its_loop_continues_in_a_batch_and_alone_bit_identical(
    alone, tmp_path
) -> None:
    config, runs = alone
    folder = tmp_path / "runs"
    folder.mkdir()
    with pytest.raises(RuntimeError, match="crash after cycle"):
        run_batch(config, SEEDS, [FailAfter(1, 2)], checkpoints=folder, checkpoint_every=EVERY)
    cycles = [cycle_of(folder, config, s) for s in SEEDS]
    assert all(EVERY <= c < 3 * EVERY for c in cycles), cycles
    saved = {s: path_of(folder, config, s).read_bytes() for s in SEEDS}
    # in a batch in another order, beside a fresh run
    got = run_batch(config, [2, 5, 0, 1], checkpoints=folder, checkpoint_every=EVERY, resume=True)
    assert [r.seed for r in got] == [2, 5, 0, 1]
    for result in got:
        assert_same_result(result, runs.get(result.seed) or run_one(config, result.seed))
    # each alone, from the file the batch wrote
    for s in SEEDS:
        path = path_of(tmp_path / "alone", config, s)
        path.parent.mkdir(exist_ok=True)
        path.write_bytes(saved[s])
        assert_same_result(run_one(config, s, checkpoint=path, resume=True), runs[s])


def test_lone_checkpoints_at_different_cycles_continue_in_one_batch(alone, tmp_path) -> None:
    """Files written alone at about 50, 130 and 250 cycles and a run with none: the batch
    steps each group of runs at one cycle, and every run ends as it does alone."""
    config, runs = alone
    folder = tmp_path / "runs"
    for s, every in zip(SEEDS, (50, 130, 250), strict=True):
        with pytest.raises(RuntimeError):
            run_one(config, s, [FailAfter(s, 1)], checkpoint=path_of(folder, config, s),
                    checkpoint_every=every)  # fmt: skip
    cycles = [cycle_of(folder, config, s) for s in SEEDS]
    assert len(set(cycles)) == 3 and cycles[0] >= 50, cycles
    with pytest.raises(ValueError, match=r"runs at cycles \[.*\]: a batch steps runs at one"):
        start_batch(config, SEEDS, [path_of(folder, config, s) for s in SEEDS])
    got = run_batch(config, [3, *SEEDS], checkpoints=folder, checkpoint_every=0, resume=True)
    for result in got:
        assert_same_result(result, runs.get(result.seed) or run_one(config, result.seed))
    assert [cycle_of(folder, config, s) for s in SEEDS] == cycles  # (every 0: none written)


def test_a_batch_killed_after_any_checkpoint_continues_bit_identical(alone, tmp_path) -> None:
    """Each run's log cut after any of its frames, with the next frame torn (a batch killed
    while appending it): the batch continues every run from that frame to its lone run."""
    config, runs = alone
    folder = tmp_path / "runs"
    folder.mkdir()
    run_batch(config, SEEDS, checkpoints=folder, checkpoint_every=EVERY)
    logs = {s: path_of(folder, config, s).read_bytes() for s in SEEDS}
    ends = {s: [f.end for f in resume.frames(data)] for s, data in logs.items()}
    assert min(len(e) for e in ends.values()) >= 3
    for k in range(min(len(e) for e in ends.values()) - 1):
        for s in SEEDS:
            torn = logs[s][: ends[s][k] + 100]
            path_of(folder, config, s).write_bytes(torn)
        got = run_batch(config, SEEDS, checkpoints=folder, resume=True)
        for result in got:
            assert_same_result(result, runs[result.seed])


KILLED_CHILD = """
import sys
from reproduce.batch import run_batch
from reproduce.config import ExperimentConfig
config = ExperimentConfig.from_dict(__import__("json").loads(sys.argv[2]))
run_batch(config, {seeds}, checkpoints=sys.argv[1], checkpoint_every=3)
"""


def test_a_batch_sigkilled_while_it_appends_continues_bit_identical(tmp_path) -> None:
    """A real SIGKILL of a batch that appends a frame to each run's log every 3 cycles, at
    a random moment once every run has some: each log reads (a torn frame ignored) and
    every run continues to its lone run."""
    config = tiny("kinematic")
    folder = tmp_path / "runs"
    folder.mkdir()
    code = KILLED_CHILD.format(seeds=SEEDS)
    args = [sys.executable, "-c", code, str(folder), json.dumps(config.to_dict())]
    proc = subprocess.Popen(args, cwd=REPO)
    try:
        deadline = time.monotonic() + 120
        while not all(path_of(folder, config, s).is_file() for s in SEEDS):
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.01)
        time.sleep(float(np.random.default_rng().uniform(0.0, 1.0)))
    finally:
        proc.kill()
        proc.wait()
    cycles = [cycle_of(folder, config, s) for s in SEEDS]
    assert all(0 < c < CYCLES for c in cycles), cycles  # (killed before the end)
    got = run_batch(config, SEEDS, checkpoints=folder, resume=True)
    for result in got:
        assert_same_result(result, run_one(config, result.seed))


class SignalAt(Reporter):
    """Sends ``signum`` to this process after the block that ends at ``cycle``."""

    def __init__(self, signum: int, cycle: int) -> None:
        self.signum, self.cycle = signum, cycle

    def on_cycle_block(self, records, start: int, end: int) -> None:
        if end == self.cycle:
            self.cycle = -1  # once
            os.kill(os.getpid(), self.signum)


def test_a_signal_stops_a_batch_once_each_run_wrote_a_checkpoint(alone, tmp_path) -> None:
    config, runs = alone
    folder = tmp_path / "runs"
    folder.mkdir()
    handler = signal.getsignal(signal.SIGTERM)
    with pytest.raises(resume.RunInterrupted) as stop:
        run_batch(config, SEEDS, [SignalAt(signal.SIGTERM, 150)], block=50,
                  checkpoints=folder, checkpoint_every=0)  # fmt: skip
    cycles = [cycle_of(folder, config, s) for s in SEEDS]
    assert stop.value.signum == signal.SIGTERM
    assert stop.value.saved == {
        path_of(folder, config, s): c for s, c in zip(SEEDS, cycles, strict=True)
    }
    assert all(151 <= c < 151 + SIGNAL_GRACE_CYCLES for c in cycles), cycles
    if config.env.physics == "kinematic":  # exact in contact too: all at the first cycle
        assert cycles == [151] * 3
    lo, hi = min(cycles), max(cycles)
    span = f"cycle {lo}" if lo == hi else f"cycles {lo}..{hi}"
    assert str(stop.value) == f"signal 15: stopped 3 runs after {span}, checkpoints in {folder}"
    assert signal.getsignal(signal.SIGTERM) is handler  # put back
    got = run_batch(config, SEEDS, checkpoints=folder, resume=True)
    for result in got:
        assert_same_result(result, runs[result.seed])


def test_a_kinematic_checkpoint_during_contact_resumes_exactly(tmp_path) -> None:
    """Kinematic physics holds no contact state outside ``get_state``: a checkpoint due
    while the robot is pressed against a wall is written at once and resumes exactly."""
    config = tiny("kinematic")
    whole = run_one(config, 2)
    c = whole.records.cycle
    pressed = c["bumper_front"] | c["bumper_rear"]
    due = int(np.flatnonzero(pressed[:-50])[-1]) + 1  # cycles done, the robot pressed
    path = path_of(tmp_path, config, 2)
    with pytest.raises(RuntimeError):
        run_one(config, 2, [FailAfter(2, 1)], checkpoint=path, checkpoint_every=due)
    assert cycle_of(tmp_path, config, 2) == due and pressed[due - 1]
    assert_same_result(run_one(config, 2, checkpoint=path, resume=True), whole)


#: A Braitenberg world with turns in it (sonar noise, so that its seeds differ), and a cycle
#: after which its run of seed 0 is mid-turn with its four front sonars beyond the stop
#: distance: only the turn's own state keeps the robot turning on the next cycle.
BRAITENBERG_WORLD = ("sonar_noise_std_m=0.02", "world=gen:3:clutter=0.8")
MID_TURN = {"kinematic": 305, "dynamic": 342}


@pytest.mark.parametrize("physics", ["kinematic", "dynamic"])
def test_a_braitenberg_batch_stopped_mid_turn_continues_its_turn(physics, tmp_path) -> None:
    """A batch stopped while a run turns on the spot writes that run's turn into its
    checkpoint as alone, and every run continues from its file, in a batch and alone, to
    the run that never stopped."""
    config = ExperimentConfig(cycles=CYCLES, controller="braitenberg")
    config = config.with_overrides([f"physics={physics}", *BRAITENBERG_WORLD])
    runs = {s: run_one(config, s) for s in SEEDS}
    cut = MID_TURN[physics]
    c = runs[0].records.cycle
    left, right = c["action_left"][cut - 1 : cut + 1], c["action_right"][cut - 1 : cut + 1]
    assert (np.abs(left) == 0.5).all() and (left == -right).all()  # turning on the spot
    assert min(c[f"sonar_{k}"][cut] for k in range(4)) > BraitenbergController().stop_m
    (tmp_path / "b").mkdir()
    last = FailAfter(SEEDS[-1], 1)  # (the batch writes its runs' files in order)
    with pytest.raises(RuntimeError, match=f"crash after cycle {cut}"):
        run_batch(config, SEEDS, [last], checkpoints=tmp_path / "b", checkpoint_every=cut)
    for s in SEEDS:
        with pytest.raises(RuntimeError, match=f"crash after cycle {cut}"):
            run_one(config, s, [FailAfter(s, 1)], checkpoint=path_of(tmp_path / "a", config, s),
                    checkpoint_every=cut)  # fmt: skip
        assert_same_checkpoint(
            path_of(tmp_path / "b", config, s), path_of(tmp_path / "a", config, s)
        )
    assert resume.verify(path_of(tmp_path / "b", config, 0), config, 0)["controller"]["spin"]
    got = run_batch(config, [2, 0, 1], checkpoints=tmp_path / "b", resume=True)
    for result in got:
        assert_same_result(result, runs[result.seed])
    for s in SEEDS:
        path = path_of(tmp_path / "a", config, s)
        assert_same_result(run_one(config, s, checkpoint=path, resume=True), runs[s])


def test_resumed_tasks_batch_the_runs_that_continue_from_one_cycle() -> None:
    grown, random_ = tiny("kinematic"), tiny("kinematic").replace(controller="random")
    jobs = [(grown, s) for s in range(5)] + [(random_, 0)]
    start = [300, 0, 300, 120, 300, 40]
    # one batch per cycle the runs continue from, the most cycles to go first (the three
    # runs with 100 cycles left are cheaper together than any of the others)
    assert tasks_of(jobs, 2, batch=True, start=start) == [
        (grown, [1]),
        (grown, [3]),
        (random_, [0]),
        (grown, [0, 2, 4]),
    ]
    assert tasks_of(jobs, 2, batch=True) == tasks_of(jobs, 2, batch=True, start=[0] * 6)


def checkpoints(out: Path) -> list[Path]:
    return sorted((out / "runs").glob(f"*{resume.SUFFIX}"))


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_batched_table1_stopped_by_a_signal_resumes_to_the_runs_made_alone(tmp_path, signum):
    """table1.py --batch auto on one worker (one batch of 3 runs) stopped by a signal after
    its runs wrote checkpoints, then the same command with --resume: the same table1.json
    and stored records as --batch off that never stopped."""
    args = ["--runs", "3", "--baseline-runs", "0", "--cycles", "2500", "--checkpoint-every", "100"]
    args += ["--workers", "1", "--no-mlflow", "--no-progress"]
    env = {k: v for k, v in os.environ.items() if k != "MLFLOW_TRACKING_URI"}
    batched = [*args, "--batch", "auto", "--out", "o"]
    proc = start_script("table1", batched, tmp_path, env)
    _, err = signal_when(proc, lambda: len(checkpoints(tmp_path / "o")) == 3, signum)
    assert proc.returncode == 128 + signum, err
    assert "Traceback" not in err
    assert f"signal {signum}: stopped 3 runs after cycle" in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("table1.py: interrupted: 0 of 3 runs stored in o/runs, 3 unfinished")
    cycles = [resume.read(p.read_bytes())[0]["cycle"] for p in checkpoints(tmp_path / "o")]
    assert all(100 <= c < 2500 for c in cycles), cycles

    finish(start_script("table1", [*batched, "--resume"], tmp_path, env))
    finish(start_script("table1", [*args, "--batch", "off", "--out", "ref"], tmp_path, env))
    got, want = (json.loads((tmp_path / d / "table1.json").read_text()) for d in ("o", "ref"))
    assert got["runs"] == want["runs"] and got["rows"] == want["rows"]
    assert not checkpoints(tmp_path / "o")  # each removed once its run was stored
    for path in sorted((tmp_path / "ref" / "runs").glob("*.npz")):
        a, b = np.load(path), np.load(tmp_path / "o" / "runs" / path.name)
        assert a.files == b.files and all(a[k].tobytes() == b[k].tobytes() for k in a.files)
