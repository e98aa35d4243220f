"""Checkpoints inside a run, so that a stopped run continues bit-identically.

A run checkpoint is ONE safetensors file, ``OUT/runs/<config_hash>_<seed>.ckpt.safetensors``,
written atomically (:func:`growsnn_torch.checkpoint.atomic_write`): tensors for everything
binary, JSON metadata for the rest, a SHA-256 over both, no pickle anywhere. It holds

* the controller: the network as its own signed checkpoint (``growsnn_torch.checkpoint``:
  tables, uids, counters, random generator, event log), the output decoder's rates, or the
  random baseline's generator and held command;
* the simulator: ``PeoplebotWanderEnv.get_state()`` (or the same robot's state in a vector
  env) — in dynamic physics pybullet's serialized world (``saveBullet``, restored with
  ``restoreState``), in kinematic physics the pose; counters, velocity ramp, numpy generator
  and the reward function's own state (sonar faults included);
* the loop: cycles done, the last observation and reward, the records so far, the wall time
  so far, and the global generators ``seed_everything`` seeded (Python, numpy, torch).

Restoring builds the env and controller exactly as a fresh run does (``reset(seed)``), then
overwrites their state; the test ``tests/test_resume.py`` shows the resumed run's records,
network bytes and Table 1 values equal those of a run that never stopped. A run in a batch
(reproduce/batch.py) writes the same file at the same cycles as it would alone, so a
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
FORMAT_VERSION = 1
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


def checkpoint_path(runs_dir: str | os.PathLike[str], config: ExperimentConfig, seed: int) -> Path:
    return Path(runs_dir) / f"{config.config_hash()}_{seed}{SUFFIX}"


# ---------------------------------------------------------------------- writing
def to_bytes(config: ExperimentConfig, seed: int, state: LoopState) -> bytes:
    tensors: dict[str, torch.Tensor] = {}
    meta: dict[str, Any] = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "config_hash": config.config_hash(),
        "seed": seed,
        "cycle": state.cycle,
        "reward": state.reward,
        "wall_s": state.wall_s,
    }
    tensors["loop.obs"] = torch.from_numpy(np.array(state.obs, copy=True))
    for name, arr in state.arrays.items():
        tensors[f"records.{name}"] = torch.from_numpy(np.ascontiguousarray(arr).copy())
    meta["env"] = _pack(state.env.get_state(), "env.", tensors)
    meta["controller"] = _controller_state(state.controller, tensors)
    py = random.getstate()
    meta["python_random"] = [py[0], list(py[1]), py[2]]
    kind, keys, pos, has_gauss, gauss = np.random.get_state()  # noqa: NPY002 - the global one
    tensors["global.numpy_keys"] = torch.from_numpy(np.asarray(keys, np.int64))
    meta["numpy_random"] = [kind, int(pos), int(has_gauss), float(gauss)]
    tensors["global.torch"] = torch.get_rng_state()
    meta["sha256"] = net_ckpt.digest(tensors, meta)
    return st_save(tensors, metadata={"growsnn_run": json.dumps(meta)})


def save(
    path: str | os.PathLike[str], config: ExperimentConfig, seed: int, state: LoopState
) -> Path:
    data = to_bytes(config, seed, state)
    return atomic_write(path, lambda fh: fh.write(data))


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
    """Verified (metadata, tensors) of checkpoint bytes; :class:`RunCheckpointError` if the
    file is truncated, foreign, from a newer format version or tampered with."""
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


def verify(path: str | os.PathLike[str], config: ExperimentConfig, seed: int) -> dict[str, Any]:
    """Check the file at ``path`` is an intact checkpoint of (config, seed); its metadata."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RunCheckpointError(f"{path}: {exc.strerror}") from exc
    meta, _ = read(data, str(path))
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
    global generators from the checkpoint at ``path``; returns the loop state."""
    path = Path(path)
    verify(path, config, seed)
    meta, tensors = read(path.read_bytes(), str(path))
    try:
        env.set_state(_unpack(meta["env"], "env.", tensors))
        _restore_controller(controller, meta["controller"], tensors, str(path))
        version, internal, gauss_next = meta["python_random"]
        random.setstate((version, tuple(internal), gauss_next))
        kind, pos, has_gauss, gauss = meta["numpy_random"]
        keys = tensors["global.numpy_keys"].numpy().astype(np.uint32)
        np.random.set_state((kind, keys, pos, has_gauss, gauss))  # noqa: NPY002
        torch.set_rng_state(tensors["global.torch"])
        arrays = {
            k[len("records.") :]: v.numpy().copy()
            for k, v in tensors.items()
            if k.startswith("records.")
        }
        obs = tensors["loop.obs"].numpy().copy()
        return LoopState(
            env, controller, int(meta["cycle"]), obs, float(meta["reward"]), arrays, meta["wall_s"]
        )
    except net_ckpt.CheckpointError as exc:
        raise RunCheckpointError(f"{path}: {exc}") from exc
    except (KeyError, TypeError, ValueError, RuntimeError, IndexError) as exc:
        raise RunCheckpointError(f"{path}: inconsistent run checkpoint ({exc})") from exc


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
    "LoopState",
    "Resumable",
    "RunCheckpointError",
    "RunInterrupted",
    "checkpoint_path",
    "load",
    "read",
    "save",
    "start_cycle",
    "to_bytes",
    "verify",
]
