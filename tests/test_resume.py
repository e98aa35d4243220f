"""Resume inside a run (reproduce/resume.py): a run stopped at a checkpoint or by a signal
continues bit-identically; checkpoints are safe files; bad ones are refused."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from fuzzkit import MUTATION, fuzz_settings, mutate
from hypothesis import given
from hypothesis import strategies as st
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save

from growsnn_torch import checkpoint as net_ckpt
from reproduce import resume, table1
from reproduce.baselines import BraitenbergController
from reproduce.config import ExperimentConfig
from reproduce.parallel import run_many
from reproduce.runner import run_one
from sim import PeoplebotWanderEnv, SensorFault, WanderConfig

REPO = Path(__file__).resolve().parents[1]
#: Long enough for the robot to grow, hit walls and be pressed against them for many cycles.
#: Dynamic physics: its checkpoints wait for a cycle without contact and hold pybullet's state
#: (a kinematic run's are exact at any cycle: tests/test_batch_resume.py).
CFG = ExperimentConfig(cycles=1200).replace(physics="dynamic")
SEED = 6  # a run with contact (149 of 1200 cycles pressed): checkpoints must wait for it


def same_run(a, b) -> bool:
    """Records, final network (checkpoint bytes: tables, generator, events) and Table 1."""
    ca, cb = a.records.cycle, b.records.cycle
    sa, sb = a.records.size, b.records.size
    return (
        all(np.array_equal(ca[k], cb[k]) for k in ca)
        and all(np.array_equal(sa[k], sb[k]) for k in sa)
        and np.array_equal(a.records.start_pose, b.records.start_pose)
        and (a.network is None) == (b.network is None)
        and (a.network is None or net_ckpt.to_bytes(a.network) == net_ckpt.to_bytes(b.network))
        and a.table1 == b.table1
        and a.events == b.events
    )


@pytest.fixture(scope="module")
def reference():
    ref = run_one(CFG, SEED)
    pressed = ref.records.cycle["bumper_front"] | ref.records.cycle["bumper_rear"]
    assert pressed.sum() >= 20 and ref.network.events.count("axon_created") > 0
    return ref


@pytest.fixture(scope="module")
def checkpoint_bytes(reference, tmp_path_factory) -> bytes:
    path = tmp_path_factory.mktemp("ck") / "run.ckpt.safetensors"
    run_one(CFG, SEED, checkpoint=path, checkpoint_every=400)
    return path.read_bytes()


# ---------------------------------------------------------------------- exact resume
@pytest.mark.parametrize("every", [97, 400])
def test_resume_from_a_checkpoint_ends_bit_identical(reference, tmp_path, every):
    path = tmp_path / "run.ckpt.safetensors"
    written = run_one(CFG, SEED, checkpoint=path, checkpoint_every=every)
    assert same_run(written, reference)  # checkpointing does not disturb the run
    cycle = resume.verify(path, CFG, SEED)["cycle"]
    assert CFG.cycles - every - 60 < cycle < CFG.cycles
    resumed = run_one(CFG, SEED, checkpoint=path, resume=True)
    assert same_run(resumed, reference)


def test_checkpoints_wait_for_a_cycle_without_robot_contact(reference, tmp_path):
    """A checkpoint due while the robot touches something is written at the first cycle
    without contact (where pybullet's restore is exact), and resuming from it is exact."""
    c = reference.records.cycle
    pressed = c["bumper_front"] | c["bumper_rear"]
    due = int(np.flatnonzero(pressed[:-50])[-1]) + 1  # a cycle count at which contact holds
    path = tmp_path / "run.ckpt.safetensors"
    run_one(CFG.replace(cycles=due + 40), SEED, checkpoint=path, checkpoint_every=due)
    cycle = resume.verify(path, CFG.replace(cycles=due + 40), SEED)["cycle"]
    assert cycle >= due and not pressed[cycle - 1] and pressed[due - 1]


def test_pybullet_restore_is_exact_without_contact_and_close_during_contact(reference):
    """Why checkpoints avoid contact: restoreState(saveBullet) into a fresh env continues
    bit-identically when the last cycle had no robot contact, but not during a contact
    (contact solver state is not serialized); the drift is then a few cm over 10 s here, and
    can reach tens of cm (0.68 m in seed 5 of this configuration under an earlier default)."""
    c = reference.records.cycle
    actions = np.column_stack([c["action_left"], c["action_right"]])
    pressed = c["bumper_front"] | c["bumper_rear"]
    free = [int(t) for t in np.flatnonzero(~pressed[:-100])][::97][:5]
    touching = [int(t) for t in np.flatnonzero(pressed[:-100])][::7][:5]
    env = PeoplebotWanderEnv(CFG.env)
    env.reset(seed=SEED)
    fresh = PeoplebotWanderEnv(CFG.env)
    drift = {}
    for t in range(max(free + touching) + 1):
        env.step(actions[t])
        if t in free or t in touching:
            fresh.reset(seed=SEED)
            fresh.set_state(env.get_state())
            x = [fresh.step(actions[u])[4]["pose"][0] for u in range(t + 1, t + 101)]
            drift[t] = float(np.abs(np.array(x) - c["x"][t + 1 : t + 101]).max())
    env.close()
    fresh.close()
    assert all(drift[t] == 0.0 for t in free), drift
    assert max(drift[t] for t in touching) < 0.25, drift  # close, not exact: documented


def test_a_random_baseline_with_noise_and_a_stuck_sonar_resumes_exactly(tmp_path):
    fault = SensorFault(2, "stuck", 60)  # the env keeps the stuck value: an int-keyed dict
    cfg = ExperimentConfig(
        cycles=300, controller="random", env=WanderConfig(sonar_noise_std_m=0.02, faults=(fault,))
    )
    ref = run_one(cfg, 4)
    path = tmp_path / "b.ckpt.safetensors"
    run_one(cfg, 4, checkpoint=path, checkpoint_every=130)
    assert same_run(run_one(cfg, 4, checkpoint=path, resume=True), ref)


def test_a_braitenberg_turn_survives_a_checkpoint():
    # the avoider keeps turning on the spot until the front is clear: that state is saved
    tensors: dict = {}
    turning = BraitenbergController()
    turning.spin = -1
    state = resume._controller_state(turning, tensors)
    fresh = BraitenbergController()
    resume._restore_controller(fresh, state, tensors, "test")
    assert fresh.spin == -1
    resume._restore_controller(fresh, {"kind": "braitenberg"}, {}, "an older file")
    assert fresh.spin == 0


SIGNAL_CHILD = """
import sys
from reproduce.config import ExperimentConfig
from reproduce.runner import Reporter, run_one
class Started(Reporter):
    def on_cycle_block(self, records, start, end):
        print("running", flush=True)
run_one(ExperimentConfig(cycles={cycles}).replace(physics="dynamic"), {seed}, [Started()], block=50,
        checkpoint=sys.argv[1], checkpoint_every=0)
print("finished", flush=True)
"""


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_writes_a_checkpoint_and_resume_is_bit_identical(reference, tmp_path, signum):
    path = tmp_path / "run.ckpt.safetensors"
    code = SIGNAL_CHILD.format(cycles=CFG.cycles, seed=SEED)
    proc = subprocess.Popen(
        [sys.executable, "-c", code, str(path)], stdout=subprocess.PIPE, text=True, cwd=REPO
    )
    assert proc.stdout.readline().strip() == "running"
    time.sleep(float(np.random.default_rng(signum).uniform(0.0, 0.3)))
    proc.send_signal(signum)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode != 0 and "finished" not in out
    cycle = resume.verify(path, CFG, SEED)["cycle"]
    assert 50 <= cycle < CFG.cycles
    assert not list(tmp_path.glob("*.tmp"))
    assert same_run(run_one(CFG, SEED, checkpoint=path, resume=True), reference)


def test_run_many_resumes_and_removes_the_checkpoint_once_stored(checkpoint_bytes, tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    ckpt = resume.checkpoint_path(runs, CFG, SEED)
    ckpt.write_bytes(checkpoint_bytes)
    (runs / f"{ckpt.name}.abc123.tmp").write_bytes(b"half")  # a write cut short by SIGKILL
    sweep = run_many([(CFG, SEED)], tmp_path, workers=1, progress=False, resume=True)
    assert sweep.ran == 1 and not ckpt.exists() and not list(runs.glob("*.tmp"))
    assert sweep.results[0].table1 == run_one(CFG, SEED).table1


# ---------------------------------------------------------------------- safe files
def split(data: bytes) -> list[bytes]:
    """A checkpoint log's whole frames, each its own bytes."""
    ends = [f.end for f in resume.frames(data)]
    return [data[a:b] for a, b in zip([0, *ends[:-1]], ends, strict=True)]


def test_a_checkpoint_is_a_log_of_safetensors_frames_of_tensors_and_json(checkpoint_bytes):
    """Each checkpoint appended one frame (a safetensors blob, JSON metadata) holding the
    run's state and only the records since the frame before; the frames chain by digest."""
    found = resume.frames(checkpoint_bytes)
    assert len(found) == 2 and found[-1].end == len(checkpoint_bytes)
    before = None
    for frame, data in zip(found, split(checkpoint_bytes), strict=True):
        meta, tensors = frame.meta, frame.tensors
        assert meta["format"] == resume.FORMAT and meta["format_version"] == resume.FORMAT_VERSION
        json.dumps(meta)  # plain JSON
        assert st_load(data).keys() == tensors.keys() and data[8:9] == b"{"
        assert {"env.bullet", "controller.network", "records.cycle.reward"} <= set(tensors)
        since = 0 if before is None else before["cycle"]
        assert meta["records_from"] == since and meta["previous"] == (before or {}).get("sha256")
        assert len(tensors["records.cycle.reward"]) == meta["cycle"] - since  # its cycles only
        before = meta
    assert b"pickle" not in checkpoint_bytes and resume.read(checkpoint_bytes)[0] == before


def _parts(data: bytes):
    n = int.from_bytes(data[:8], "little")
    return st_load(data), json.loads(json.loads(data[8 : 8 + n])["__metadata__"]["growsnn_run"])


def _resigned(tensors, meta) -> bytes:
    meta = {**meta, "sha256": net_ckpt.digest(tensors, meta)}
    return st_save(tensors, metadata={"growsnn_run": json.dumps(meta)})


def bad_variants(data: bytes) -> dict[str, tuple[bytes, str]]:
    """Damaged logs of ``data``'s first two frames, each with the error it must raise."""
    first, later = split(data)[:2]
    tensors, meta = _parts(later)
    tampered = dict(tensors)
    tampered["records.cycle.reward"] = tampered["records.cycle.reward"].clone()
    tampered["records.cycle.reward"][3] += 1.0
    reward = st_save(tampered, metadata={"growsnn_run": json.dumps(meta)})
    first_tensors, first_meta = _parts(first)
    return {
        "truncated": (first[: len(first) // 2], "no whole frame"),
        "empty": (b"", "no whole frame"),
        "newer": (first + _resigned(tensors, {**meta, "format_version": 99}), "format version 99"),
        "tampered": (first + reward, "checksum mismatch"),
        "tampered-meta": (
            first + st_save(tensors, metadata={"growsnn_run": json.dumps({**meta, "cycle": 5})}),
            "checksum mismatch",
        ),
        "other-run": (_resigned(first_tensors, {**first_meta, "seed": 77}), "another run"),
        "without-its-first-frame": (later, "does not continue the frame before"),
        "frames-swapped": (later + first, "does not continue the frame before"),
        "spliced": (
            first + _resigned(tensors, {**meta, "previous": "0" * 64}),
            "does not continue the frame before",
        ),
        "version-1-after-the-first": (
            first + _resigned(tensors, {**meta, "format_version": 1}),
            "does not continue the frame before",
        ),
    }


BAD = [
    "truncated",
    "empty",
    "newer",
    "tampered",
    "tampered-meta",
    "other-run",
    "without-its-first-frame",
    "frames-swapped",
    "spliced",
    "version-1-after-the-first",
]


@pytest.mark.parametrize("kind", BAD)
def test_bad_checkpoints_are_refused(checkpoint_bytes, tmp_path, kind):
    data, needle = bad_variants(checkpoint_bytes)[kind]
    path = tmp_path / "run.ckpt.safetensors"
    path.write_bytes(data)
    with pytest.raises(resume.RunCheckpointError, match=needle):
        resume.verify(path, CFG, SEED)
    with pytest.raises(resume.RunCheckpointError):
        run_one(CFG, SEED, checkpoint=path, resume=True)


@pytest.mark.parametrize("kind", ["truncated", "newer", "tampered"])
def test_resume_with_a_bad_checkpoint_exits_2_before_anything_is_written(
    checkpoint_bytes, tmp_path, monkeypatch, capsys, kind
):
    monkeypatch.chdir(tmp_path)
    data, needle = bad_variants(checkpoint_bytes)[kind]
    runs = tmp_path / "o" / "runs"
    runs.mkdir(parents=True)
    resume.checkpoint_path(runs, CFG, 0).write_bytes(data)
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    argv = ["--runs", "1", "--cycles", str(CFG.cycles), "--baseline-runs", "0", "--out", "o"]
    argv += ["--set", "physics=dynamic"]  # CFG's world
    with pytest.raises(SystemExit) as stop:
        table1.main([*argv, "--resume", "--no-progress"])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--resume" in err and needle in err
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


def test_a_torn_last_frame_is_ignored_and_overwritten_by_the_next_checkpoint(
    reference, checkpoint_bytes, tmp_path
):
    """A frame cut short at any byte (a process killed while appending it) leaves the log
    of the frames before it: the run resumes from the last whole frame, bit-identically, and
    its next checkpoint writes over the torn bytes."""
    first, later = split(checkpoint_bytes)
    cycle = resume.frames(first)[0].meta["cycle"]
    path = tmp_path / "run.ckpt.safetensors"
    for cut in (1, 7, 8, 9, len(later) // 3, len(later) - 1):
        path.write_bytes(first + later[:cut])
        assert resume.verify(path, CFG, SEED)["cycle"] == cycle
        assert resume.log_end(path) == resume.LogEnd(len(first), cycle, _parts(first)[1]["sha256"])
    resumed = run_one(CFG, SEED, checkpoint=path, checkpoint_every=300, resume=True)
    assert same_run(resumed, reference)
    data = path.read_bytes()
    assert data.startswith(first) and len(resume.frames(data)) > 1
    assert resume.frames(data)[-1].end == len(data)  # no torn bytes left


def test_write_at_replaces_at_byte_0_cuts_a_torn_tail_and_refuses_a_gap(checkpoint_bytes, tmp_path):
    first, later = split(checkpoint_bytes)
    path = tmp_path / "run.ckpt.safetensors"
    path.write_bytes(b"an older run's log")
    resume.write_at(path, first, 0)  # a fresh run's first frame replaces the file
    assert path.read_bytes() == first
    path.write_bytes(first + later[:50])  # a torn append
    resume.write_at(path, later, len(first))
    assert path.read_bytes() == checkpoint_bytes
    with pytest.raises(resume.RunCheckpointError, match="expected at least"):
        resume.write_at(path, later, len(checkpoint_bytes) + 1)
    with pytest.raises(resume.RunCheckpointError, match="expected a log to append to"):
        resume.write_at(tmp_path / "missing.ckpt.safetensors", later, len(first))
    assert path.read_bytes() == checkpoint_bytes and not list(tmp_path.glob("*.tmp"))


def test_resuming_from_each_frame_of_a_log_is_bit_identical(reference, checkpoint_bytes, tmp_path):
    """A run killed right after any of its checkpoints continues from that frame."""
    path = tmp_path / "run.ckpt.safetensors"
    found = resume.frames(checkpoint_bytes)
    for frame in found[:-1]:  # (the last: test_resume_from_a_checkpoint_ends_bit_identical)
        path.write_bytes(checkpoint_bytes[: frame.end])
        assert resume.verify(path, CFG, SEED)["cycle"] == frame.meta["cycle"]
        assert same_run(run_one(CFG, SEED, checkpoint=path, resume=True), reference)


def as_version_1(data: bytes) -> bytes:
    """The checkpoint the code of format version 1 wrote at the log's last cycle: one
    safetensors file holding the run's state and all its records so far."""
    found = resume.frames(data)
    tensors = dict(found[-1].tensors)
    for name in tensors:
        if name.startswith(("records.cycle.", "records.size.")):
            tensors[name] = torch.cat([f.tensors[name] for f in found])
    meta = {k: v for k, v in found[-1].meta.items() if k not in ("records_from", "previous")}
    return _resigned(tensors, {**meta, "format_version": 1})


def test_a_version_1_checkpoint_resumes_and_is_continued_with_version_2_frames(
    reference, checkpoint_bytes, tmp_path
):
    old = as_version_1(checkpoint_bytes)
    path = tmp_path / "run.ckpt.safetensors"
    path.write_bytes(old)
    (frame,) = resume.frames(old)
    assert frame.meta["format_version"] == 1 and frame.end == len(old)
    assert resume.verify(path, CFG, SEED)["cycle"] == resume.read(checkpoint_bytes)[0]["cycle"]
    # continued with checkpoints: version 2 frames after the old one, and each resumes
    assert same_run(run_one(CFG, SEED, checkpoint=path, checkpoint_every=150, resume=True),
                    reference)  # fmt: skip
    found = resume.frames(path.read_bytes())
    assert path.read_bytes().startswith(old) and len(found) > 1
    assert {f.meta["format_version"] for f in found[1:]} == {resume.FORMAT_VERSION}
    path.write_bytes(path.read_bytes()[: found[1].end])
    assert same_run(run_one(CFG, SEED, checkpoint=path, resume=True), reference)


@fuzz_settings(200)
@given(mutations=st.lists(MUTATION, min_size=1, max_size=4), header=st.booleans())
def test_fuzzed_checkpoints_read_cleanly_or_raise_the_clear_error(
    checkpoint_bytes, mutations, header
):
    span = 8 + int.from_bytes(checkpoint_bytes[:8], "little") if header else None
    try:
        meta, _ = resume.read(mutate(checkpoint_bytes, mutations, span))
    except resume.RunCheckpointError as exc:
        assert "\n" not in str(exc)
        return
    assert meta["seed"] == SEED  # only unchanged frames pass (a torn tail is cut off)
