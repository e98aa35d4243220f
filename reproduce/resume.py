"""Checkpoints inside a run, so that a stopped run continues bit-identically.

A run's checkpoints are ONE file, ``OUT/runs/<config_hash>_<seed>.ckpt.safetensors``: a log
of frames, one appended per checkpoint, each frame a safetensors blob (tensors for everything
binary, JSON metadata for the rest, a SHA-256 over both, no pickle anywhere). A frame holds

* the controller: the network as its own signed checkpoint (``growsnn_torch.checkpoint``:
  tables, uids, counters, random generator, event log), the output decoder's rates, or the
  random baseline's generator and held command;
* the simulator: ``PeoplebotWanderEnv.get_state()`` (or the same robot's state in a vector
  env) — in dynamic physics pybullet's serialized world (``saveBullet``, restored with
  ``restoreState``), in kinematic physics the pose; counters, velocity ramp, numpy generator
  and the reward function's own state (sonar faults included);
* the loop: cycles done, the last observation and reward, the wall time so far, the global
  generators ``seed_everything`` seeded (Python, numpy, torch), and the records of the cycles
  since the frame before (``records_from``: that frame's cycle), so that a checkpoint writes
  only its own cycles' records, never the run's whole records again.

Each frame names the digest of the frame before (``previous``), so the log is one chain: the
run's records are its frames' records end to end, and its state is the last frame's. The
first frame is written atomically (:func:`growsnn_torch.checkpoint.atomic_write`: the file
exists only with a whole frame in it); the next ones are appended without an fsync, and a
frame cut short (a process killed while appending) is a torn tail that readers ignore and the
next checkpoint overwrites: the run continues from the frame before. A whole frame that fails
its checksum or does not continue the chain is refused. A file of format version 1 (one frame
holding all records so far) is read as a log of one frame and continued with frames of
version 2.

Restoring builds the env and controller exactly as a fresh run does (``reset(seed)``), then
overwrites their state; the test ``tests/test_resume.py`` shows the resumed run's records,
network bytes and Table 1 values equal those of a run that never stopped. A run in a batch
(reproduce/batch.py) writes the same frames at the same cycles as it would alone, so a
checkpoint resumes alone or in a batch, whichever wrote it (``tests/test_batch_resume.py``).
"""

from __future__ import annotations

import json
import os
import random
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save

from growsnn_torch import SpikingController
from growsnn_torch import checkpoint as net_ckpt
from growsnn_torch.checkpoint import atomic_write

from .baselines import BraitenbergController, Controller, RandomController
from .config import ExperimentConfig

FORMAT = "growsnn-reproduce-run-checkpoint"
FORMAT_VERSION = 2
SUFFIX = ".ckpt.safetensors"
#: Cycles between two checkpoints by default: 10 per 20000-cycle run, ~1 % of its time.
DEFAULT_EVERY = 2000


class RunCheckpointError(ValueError):
    """A run checkpoint that cannot be trusted or does not belong to the run."""


class RunInterrupted(BaseException):  # noqa: N818 - like KeyboardInterrupt, not an error
    """SIGINT or SIGTERM stopped a run, or a batch of runs, after writing their checkpoints.

    ``saved``: each run's checkpoint path -> the cycles done in it (0: the run had none yet).
    """

    def __init__(self, signum: int, saved: Mapping[Path, int]) -> None:
        self.signum = signum
        self.saved = dict(saved)
        if len(self.saved) == 1:
            ((path, cycle),) = self.saved.items()
            text = f"stopped after cycle {cycle}, checkpoint {path}"
        else:
            lo, hi = min(self.saved.values()), max(self.saved.values())
            cycles = f"cycle {lo}" if lo == hi else f"cycles {lo}..{hi}"
            folders = ", ".join(sorted({str(p.parent) for p in self.saved}))
            text = f"stopped {len(self.saved)} runs after {cycles}, checkpoints in {folders}"
        super().__init__(f"signal {signum}: {text}")


class Resumable(Protocol):
    """What a run checkpoint reads from and restores into: one robot's simulator state (a
    :class:`sim.PeoplebotWanderEnv`, or one robot of a vector env)."""

    def get_state(self) -> dict[str, Any]: ...

    def set_state(self, state: dict[str, Any]) -> None: ...


@dataclass(frozen=True)
class LogEnd:
    """Where a run's checkpoint log ends: ``size`` bytes of whole frames, the last of them at
    ``cycle`` cycles done, with digest ``sha256`` (None: no frame yet). The log holds the
    records of cycles ``[0, cycle)``; the next frame is written at byte ``size``."""

    size: int = 0
    cycle: int = 0
    sha256: str | None = None


@dataclass
class LoopState:
    """Where a run stands between two cycles."""

    env: Resumable
    controller: Controller
    cycle: int
    obs: np.ndarray
    reward: float
    arrays: dict[str, np.ndarray]
    """Records of the cycles done: ``cycle.<col>`` rows [0, cycle), ``size.<col>`` samples."""
    wall_s: float
    log: LogEnd = LogEnd()
    """The run's checkpoint log so far: where :func:`load` found it ending, or where the next
    :func:`save` appends (its frame then holds the records of cycles ``[log.cycle, cycle)``)."""


@dataclass(frozen=True)
class Frame:
    """One verified frame of a checkpoint log, ending at byte ``end`` of the log."""

    meta: dict[str, Any]
    tensors: dict[str, torch.Tensor]
    end: int


def checkpoint_path(runs_dir: str | os.PathLike[str], config: ExperimentConfig, seed: int) -> Path:
    return Path(runs_dir) / f"{config.config_hash()}_{seed}{SUFFIX}"


# ---------------------------------------------------------------------- writing
def to_bytes(config: ExperimentConfig, seed: int, state: LoopState) -> bytes:
    """The frame that continues the log ``state.log`` with ``state``: its whole state, and the
    records of cycles ``[state.log.cycle, state.cycle)``."""
    return _frame(config, seed, state)[0]


def _frame(config: ExperimentConfig, seed: int, state: LoopState) -> tuple[bytes, str]:
    """The frame's bytes and its digest."""
    since = state.log.cycle
    if not 0 <= since < state.cycle:
        raise ValueError(f"log at cycle {since}: expected a frame of a later cycle than it")
    tensors: dict[str, torch.Tensor] = {}
    meta: dict[str, Any] = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "config_hash": config.config_hash(),
        "seed": seed,
        "cycle": state.cycle,
        "records_from": since,
        "previous": state.log.sha256,
        "reward": state.reward,
        "wall_s": state.wall_s,
    }
    tensors["loop.obs"] = torch.from_numpy(np.array(state.obs, copy=True))
    first = {"cycle.": since, "size.": since // config.record_every}
    for name, arr in state.arrays.items():
        rows = next((arr[n:] for prefix, n in first.items() if name.startswith(prefix)), arr)
        tensors[f"records.{name}"] = torch.from_numpy(np.ascontiguousarray(rows).copy())
    meta["env"] = _pack(state.env.get_state(), "env.", tensors)
    meta["controller"] = _controller_state(state.controller, tensors)
    py = random.getstate()
    meta["python_random"] = [py[0], list(py[1]), py[2]]
    kind, keys, pos, has_gauss, gauss = np.random.get_state()  # noqa: NPY002 - the global one
    tensors["global.numpy_keys"] = torch.from_numpy(np.asarray(keys, np.int64))
    meta["numpy_random"] = [kind, int(pos), int(has_gauss), float(gauss)]
    tensors["global.torch"] = torch.get_rng_state()
    meta["sha256"] = net_ckpt.digest(tensors, meta)
    return st_save(tensors, metadata={"growsnn_run": json.dumps(meta)}), meta["sha256"]


def save(
    path: str | os.PathLike[str], config: ExperimentConfig, seed: int, state: LoopState
) -> LogEnd:
    """Write ``state``'s frame (:func:`to_bytes`) at the end of the log ``state.log`` in the
    file at ``path`` (:func:`write_at`); returns where the log ends now."""
    data, digest = _frame(config, seed, state)
    write_at(path, data, state.log.size)
    return LogEnd(state.log.size + len(data), state.cycle, digest)


def write_at(path: str | os.PathLike[str], data: bytes, at: int) -> None:
    """Write log bytes ``data`` at byte ``at`` of the checkpoint file at ``path``: at 0 the
    file is replaced atomically (:func:`~growsnn_torch.checkpoint.atomic_write`), so that it
    exists only with a whole first frame; later, whatever follows byte ``at`` (a torn frame)
    is cut off and ``data`` appended, without an fsync (a frame cut short by a crash is
    ignored by readers, who continue from the frame before)."""
    path = Path(path)
    if at == 0:
        atomic_write(path, lambda fh: fh.write(data))
        return
    try:
        fd = os.open(path, os.O_WRONLY)
    except OSError as exc:
        raise RunCheckpointError(f"{path}: {exc.strerror}; expected a log to append to") from exc
    try:
        size = os.fstat(fd).st_size
        if size < at:
            raise RunCheckpointError(f"{path}: {size} bytes; expected at least {at} to append to")
        os.ftruncate(fd, at)
        view = memoryview(data)
        while view:
            view = view[os.pwrite(fd, view, at + len(data) - len(view)) :]
    finally:
        os.close(fd)


def _pack(values: dict[str, Any], prefix: str, tensors: dict[str, torch.Tensor]) -> dict:
    """JSON for a state dict: bytes and arrays go to tensors, int-keyed dicts to pairs."""
    out: dict[str, Any] = {}
    for key, value in values.items():
        if isinstance(value, bytes | bytearray):
            tensors[prefix + key] = torch.frombuffer(bytearray(value), dtype=torch.uint8)
            out[key] = {"tensor": "bytes"}
        elif isinstance(value, np.ndarray):
            tensors[prefix + key] = torch.from_numpy(np.array(value, copy=True))
            out[key] = {"tensor": "array"}
        elif isinstance(value, dict) and any(not isinstance(k, str) for k in value):
            out[key] = {"pairs": [[k, v] for k, v in value.items()]}
        else:
            out[key] = {"json": value}
    return out


def _unpack(packed: dict[str, Any], prefix: str, tensors: dict[str, torch.Tensor]) -> dict:
    out: dict[str, Any] = {}
    for key, how in packed.items():
        if how.get("tensor") == "bytes":
            out[key] = tensors[prefix + key].numpy().tobytes()
        elif how.get("tensor") == "array":
            out[key] = tensors[prefix + key].numpy().copy()
        elif "pairs" in how:
            out[key] = {k: v for k, v in how["pairs"]}
        else:
            out[key] = how["json"]
    return out


def _controller_state(controller: Controller, tensors: dict[str, torch.Tensor]) -> dict:
    if isinstance(controller, SpikingController):
        data = net_ckpt.to_bytes(controller.network)
        tensors["controller.network"] = torch.frombuffer(bytearray(data), dtype=torch.uint8)
        tensors["controller.rates"] = controller.decoder.rates.clone()
        return {"kind": "growsnn"}
    if isinstance(controller, RandomController):
        tensors["controller.action"] = torch.from_numpy(controller._action.copy())
        return {
            "kind": "random",
            "rng": controller.rng.bit_generator.state,
            "left": controller._left,
        }
    if isinstance(controller, BraitenbergController):
        return {"kind": "braitenberg", "spin": controller.spin}
    raise TypeError(f"no checkpoint support for controller {type(controller).__name__}")


# ---------------------------------------------------------------------- reading
def read(data: bytes, source: str = "<bytes>") -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """Verified (metadata, tensors) of the last frame of checkpoint bytes (:func:`frames`)."""
    last = frames(data, source)[-1]
    return last.meta, last.tensors


def frames(data: bytes, source: str = "<bytes>") -> list[Frame]:
    """Every whole frame of checkpoint bytes, verified, in order; the bytes after the last
    whole frame (a frame cut short while it was appended) are ignored.
    :class:`RunCheckpointError` if there is no whole frame (a truncated file), or a frame is
    foreign, from a newer format version, tampered with, or does not continue the one
    before."""
    out: list[Frame] = []
    pos = 0
    while (end := _frame_end(data, pos, source)) is not None:
        meta, tensors = _read_frame(data[pos:end], f"{source} (frame at byte {pos})")
        _check_chain(meta, out[-1].meta if out else None, f"{source} (frame at byte {pos})")
        out.append(Frame(meta, tensors, end))
        pos = end
    if not out:
        raise RunCheckpointError(f"{source}: not a readable run checkpoint (no whole frame)")
    return out


def _frame_end(data: bytes, pos: int, source: str) -> int | None:
    """Where the frame starting at byte ``pos`` ends; None if the data end before it does."""
    if len(data) < pos + 8:
        return None
    header_end = pos + 8 + int.from_bytes(data[pos : pos + 8], "little")
    if len(data) < header_end:
        return None
    try:
        header = json.loads(data[pos + 8 : header_end])
        offsets = [v["data_offsets"][1] for k, v in header.items() if k != "__metadata__"]
        if not all(isinstance(x, int) for x in offsets):
            raise TypeError(f"data offsets {offsets}: expected integers")
    except (ValueError, KeyError, TypeError, IndexError, AttributeError) as exc:
        where = f"{source} (frame at byte {pos})"
        raise RunCheckpointError(f"{where}: not a readable run checkpoint ({exc})") from exc
    end = header_end + max(offsets, default=0)
    return end if end <= len(data) else None


def _read_frame(data: bytes, source: str) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """Verified (metadata, tensors) of one frame."""
    try:
        tensors = st_load(data)
        header_len = int.from_bytes(data[:8], "little")
        header = json.loads(data[8 : 8 + header_len])
        meta = json.loads(header["__metadata__"]["growsnn_run"])
    except (SafetensorError, ValueError, KeyError, TypeError, OverflowError) as exc:
        raise RunCheckpointError(f"{source}: not a readable run checkpoint ({exc})") from exc
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise RunCheckpointError(f"{source}: not a run checkpoint of format {FORMAT!r}")
    version = meta.get("format_version")
    if not isinstance(version, int) or not 1 <= version <= FORMAT_VERSION:
        raise RunCheckpointError(
            f"{source}: format version {version!r}; this code reads versions 1..{FORMAT_VERSION}"
        )
    if meta.get("sha256") != net_ckpt.digest(tensors, meta):
        raise RunCheckpointError(f"{source}: checksum mismatch (corrupted or tampered checkpoint)")
    return meta, tensors


def _check_chain(meta: dict[str, Any], before: dict[str, Any] | None, source: str) -> None:
    """A frame continues the frame ``before`` it (None: it is the first): the same run, a
    later cycle, the records from that frame's cycle on, that frame's digest named. A frame
    of version 1 holds all records so far: it can only be the first."""
    if meta["format_version"] == 1:
        chained, since = before is None, 0
    else:
        since = meta.get("records_from")
        if before is None:
            chained = since == 0 and meta.get("previous") is None
        else:
            chained = (
                meta.get("previous") == before["sha256"]
                and since == before.get("cycle")
                and (meta.get("config_hash"), meta.get("seed"))
                == (before.get("config_hash"), before.get("seed"))
            )
    cycle = meta.get("cycle")
    if not chained or not isinstance(cycle, int) or not isinstance(since, int) or cycle <= since:
        raise RunCheckpointError(f"{source}: does not continue the frame before it")


def log_end(path: str | os.PathLike[str]) -> LogEnd:
    """Where the log in the checkpoint file at ``path`` ends (:class:`LogEnd`; empty when
    there is no file)."""
    path = Path(path)
    if not path.is_file():
        return LogEnd()
    return _log_end(frames(_read_bytes(path), str(path)))


def _log_end(found: list[Frame]) -> LogEnd:
    last = found[-1]
    return LogEnd(last.end, int(last.meta["cycle"]), last.meta["sha256"])


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise RunCheckpointError(f"{path}: {exc.strerror}") from exc


def verify(path: str | os.PathLike[str], config: ExperimentConfig, seed: int) -> dict[str, Any]:
    """Check the file at ``path`` is an intact checkpoint of (config, seed) (every whole frame
    verified, :func:`frames`); the metadata of its last frame."""
    path = Path(path)
    return _verified(path, frames(_read_bytes(path), str(path)), config, seed)


def _verified(
    path: Path, found: list[Frame], config: ExperimentConfig, seed: int
) -> dict[str, Any]:
    meta = found[-1].meta
    if meta.get("config_hash") != config.config_hash() or meta.get("seed") != seed:
        raise RunCheckpointError(f"{path}: a checkpoint of another run (config hash or seed)")
    if not isinstance(meta.get("cycle"), int) or not 0 < meta["cycle"] <= config.cycles:
        raise RunCheckpointError(f"{path}: cycle {meta.get('cycle')!r} outside the run")
    return meta


def start_cycle(path: str | os.PathLike[str], config: ExperimentConfig, seed: int) -> int:
    """The cycle that (config, seed) resumed from the checkpoint at ``path`` continues from
    (:func:`verify`d), or 0 when there is no file."""
    return int(verify(path, config, seed)["cycle"]) if Path(path).is_file() else 0


def load(
    path: str | os.PathLike[str],
    config: ExperimentConfig,
    seed: int,
    env: Resumable,
    controller: Controller,
) -> LoopState:
    """Restore ``env`` (already reset with ``seed``) and ``controller`` (fresh) in place and the
    global generators from the last frame of the checkpoint at ``path``; returns the loop
    state, with the records of all its frames and where its log ends."""
    path = Path(path)
    found = frames(_read_bytes(path), str(path))
    meta = _verified(path, found, config, seed)
    tensors = found[-1].tensors
    try:
        env.set_state(_unpack(meta["env"], "env.", tensors))
        _restore_controller(controller, meta["controller"], tensors, str(path))
        version, internal, gauss_next = meta["python_random"]
        random.setstate((version, tuple(internal), gauss_next))
        kind, pos, has_gauss, gauss = meta["numpy_random"]
        keys = tensors["global.numpy_keys"].numpy().astype(np.uint32)
        np.random.set_state((kind, keys, pos, has_gauss, gauss))  # noqa: NPY002
        torch.set_rng_state(tensors["global.torch"])
        obs = tensors["loop.obs"].numpy().copy()
        return LoopState(
            env, controller, int(meta["cycle"]), obs, float(meta["reward"]), _records(found),
            meta["wall_s"], _log_end(found),
        )  # fmt: skip
    except net_ckpt.CheckpointError as exc:
        raise RunCheckpointError(f"{path}: {exc}") from exc
    except (KeyError, TypeError, ValueError, RuntimeError, IndexError) as exc:
        raise RunCheckpointError(f"{path}: inconsistent run checkpoint ({exc})") from exc


def _records(found: list[Frame]) -> dict[str, np.ndarray]:
    """The records of a log: each ``records.*`` column of every frame end to end (the
    columns every frame has), the start pose the last frame's."""
    names = set.intersection(*({k for k in f.tensors if k.startswith("records.")} for f in found))
    out = {}
    for name in names:
        parts = [f.tensors[name].numpy() for f in found]
        out[name[len("records.") :]] = (
            parts[-1].copy() if name == "records.start_pose" else np.concatenate(parts)
        )
    return out


def _restore_controller(
    controller: Controller, state: dict, tensors: dict[str, torch.Tensor], source: str
) -> None:
    kind = state["kind"]
    if isinstance(controller, SpikingController) and kind == "growsnn":
        data = tensors["controller.network"].numpy().tobytes()
        controller.network = net_ckpt.from_bytes(data, source)
        controller.decoder.rates.copy_(tensors["controller.rates"])
    elif isinstance(controller, RandomController) and kind == "random":
        controller.rng.bit_generator.state = state["rng"]
        controller._left = int(state["left"])
        controller._action = tensors["controller.action"].numpy().copy()
    elif isinstance(controller, BraitenbergController) and kind == "braitenberg":
        controller.spin = int(state.get("spin", 0))  # (files before the turn's state: 0)
    else:
        raise RunCheckpointError(f"{source}: checkpoint of a {kind!r} controller")


__all__ = [
    "DEFAULT_EVERY",
    "FORMAT_VERSION",
    "Frame",
    "LogEnd",
    "LoopState",
    "Resumable",
    "RunCheckpointError",
    "RunInterrupted",
    "checkpoint_path",
    "frames",
    "load",
    "log_end",
    "read",
    "save",
    "start_cycle",
    "to_bytes",
    "verify",
    "write_at",
]
