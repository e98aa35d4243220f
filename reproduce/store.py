"""Where runs are stored, and which are finished: paths, save/load, and result documents.

Each run is stored atomically under ``OUT/runs/`` as ``<config_hash>_<seed>.json`` (written
last: its presence marks the run finished) beside ``.npz`` records, a ``.safetensors`` network
checkpoint (growsnn runs) and an ``.events.jsonl`` growth event log. A restarted sweep skips
every run whose JSON is there and whose files are intact: runs are found by the hash of their
configuration (:meth:`reproduce.config.ExperimentConfig.config_hash`). Every file is written
through :func:`growsnn_torch.checkpoint.atomic_write` (temporary file, fsync, rename), the
result documents of the scripts too (:func:`write_json`, :func:`write_text`).

Nothing here runs anything: :mod:`reproduce.executors` runs jobs and stores them here.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

import growsnn_torch
from growsnn_torch.checkpoint import atomic_write

from . import resume as resume_
from .config import ExperimentConfig
from .gitinfo import git_commit
from .runner import Reporter, RunRecords, RunResult

if TYPE_CHECKING:
    from growsnn_torch import Network

FORMAT = "growsnn-reproduce-run"
FORMAT_VERSION = 1

Job = tuple[ExperimentConfig, int]


def run_stem(config: ExperimentConfig, seed: int) -> str:
    return f"{config.config_hash()}_{seed}"


def result_path(runs_dir: str | os.PathLike[str], config: ExperimentConfig, seed: int) -> Path:
    """Where the result JSON of (config, seed) lives."""
    return Path(runs_dir) / f"{run_stem(config, seed)}.json"


# ---------------------------------------------------------------------- storing results
def save_result(result: RunResult, runs_dir: str | os.PathLike[str]) -> Path:
    """Store ``result`` under ``runs_dir``; the JSON is written last. Returns its path."""
    runs_dir = Path(runs_dir)
    runs_dir.mkdir(parents=True, exist_ok=True)
    stem = run_stem(result.config, result.seed)
    files: dict[str, str | None] = {
        "records": f"{stem}.npz",
        "events": f"{stem}.events.jsonl",
        "network": f"{stem}.safetensors" if result.network is not None else None,
    }
    arrays = result.records.to_arrays()
    atomic_write(runs_dir / files["records"], lambda fh: np.savez_compressed(fh, **arrays))
    lines = "".join(json.dumps(e) + "\n" for e in result.events).encode()
    atomic_write(runs_dir / files["events"], lambda fh: fh.write(lines))
    if result.network is not None:
        growsnn_torch.save(result.network, runs_dir / files["network"])
    doc = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "config_hash": result.config.config_hash(),
        "seed": result.seed,
        "cycles": result.config.cycles,
        "table1": result.table1,
        "wall_s": result.wall_s,
        "git_commit": git_commit(),
        "files": files,
        "config": result.config.to_dict(),
    }
    text = json.dumps(doc, indent=1).encode()
    path = runs_dir / f"{stem}.json"
    atomic_write(path, lambda fh: fh.write(text))
    result.files = {k: runs_dir / v for k, v in files.items() if v is not None}
    result.files["result"] = path
    return path


class StoreRuns(Reporter):
    """A reporter that stores each finished run under ``runs_dir`` (:func:`save_result`) and
    then removes the run's checkpoint there, which the result supersedes."""

    def __init__(self, runs_dir: str | os.PathLike[str]) -> None:
        self.runs_dir = Path(runs_dir)

    def on_run_end(self, result: RunResult) -> None:
        save_result(result, self.runs_dir)
        resume_.checkpoint_path(self.runs_dir, result.config, result.seed).unlink(missing_ok=True)


def load_result(path: str | os.PathLike[str], network: bool = True) -> RunResult:
    """Read back what :func:`save_result` stored (the network too, unless ``network=False``)."""
    path = Path(path)
    doc = json.loads(path.read_text(encoding="utf-8"))
    if doc.get("format") != FORMAT or doc.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{path}: not a run result of format {FORMAT} v{FORMAT_VERSION}")
    config = ExperimentConfig.from_dict(doc["config"])
    folder = path.parent
    files = {k: folder / v for k, v in doc["files"].items() if v is not None}
    with np.load(files["records"]) as arrays:
        records = RunRecords.from_arrays(arrays)
    events = [
        json.loads(line)
        for line in files["events"].read_text(encoding="utf-8").splitlines()
        if line
    ]
    net = growsnn_torch.load(files["network"]) if network and "network" in files else None
    files["result"] = path
    return RunResult(
        config=config,
        seed=int(doc["seed"]),
        records=records,
        table1=doc["table1"],
        network=net,
        events=events,
        wall_s=float(doc["wall_s"]),
        files=files,
    )


def is_finished(runs_dir: str | os.PathLike[str], config: ExperimentConfig, seed: int) -> bool:
    """Whether (config, seed) is stored complete under ``runs_dir``."""
    path = result_path(runs_dir, config, seed)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        if doc["config_hash"] != config.config_hash() or doc["seed"] != seed:
            return False
        return all((path.parent / v).is_file() for v in doc["files"].values() if v is not None)
    except (OSError, ValueError, KeyError, TypeError):
        return False


def start_network_path(
    runs_dir: str | os.PathLike[str], config: ExperimentConfig, seed: int
) -> Path | None:
    """The network file that run (config, seed) starts from: the stored final network of
    the run it continues (``config.continues``, the same seed) under ``runs_dir``; None for a
    run that continues none. Raises :class:`FileNotFoundError` (one line naming both runs)
    when that run is not stored there."""
    if config.continues is None:
        return None
    before = config.continues.run
    path = result_path(runs_dir, before, seed)
    if not is_finished(runs_dir, before, seed):
        raise FileNotFoundError(
            f"run {config.config_hash()[:12]} seed {seed} continues run "
            f"{before.config_hash()[:12]} seed {seed}, which is not stored in {runs_dir}"
        )
    doc = json.loads(path.read_text(encoding="utf-8"))
    return Path(runs_dir) / doc["files"]["network"]


def start_network(
    runs_dir: str | os.PathLike[str], config: ExperimentConfig, seed: int
) -> Network | None:
    """The network run (config, seed) starts from (:func:`start_network_path`), loaded."""
    path = start_network_path(runs_dir, config, seed)
    return None if path is None else growsnn_torch.load(path)


def tidy(runs_dir: Path, jobs: Sequence[Job]) -> None:
    """Remove what interrupted runs left behind: temporary files of unfinished writes, and
    the checkpoint of a run whose result got stored just before the interruption."""
    for config, seed in jobs:
        stem = run_stem(config, seed)
        for tmp in runs_dir.glob(f"{stem}.*.tmp"):
            tmp.unlink(missing_ok=True)
        if is_finished(runs_dir, config, seed):
            resume_.checkpoint_path(runs_dir, config, seed).unlink(missing_ok=True)


def bad_checkpoints(jobs: Sequence[Job], out_dir: str | os.PathLike[str]) -> list[str]:
    """One line per checkpoint of an unfinished job under ``out_dir/runs`` that cannot be
    resumed from (truncated, tampered, newer format, another run's): what ``resume`` refuses."""
    runs_dir = Path(out_dir) / "runs"
    errors = []
    for config, seed in jobs:
        path = resume_.checkpoint_path(runs_dir, config, seed)
        if path.is_file() and not is_finished(runs_dir, config, seed):
            try:
                resume_.verify(path, config, seed)
            except resume_.RunCheckpointError as exc:
                errors.append(str(exc))
    return errors


# ---------------------------------------------------------------------- the output folder
LOCK_NAME = ".lock"


def folder_problem(folder: str | os.PathLike[str]) -> str | None:
    """Why ``folder`` cannot be used as an output folder (made if missing, then written into),
    or None. Nothing is created: the nearest existing ancestor must be a writable folder."""
    path = Path(folder).absolute()
    if path.exists():
        if not path.is_dir():
            return "exists and is not a folder"
        return None if os.access(path, os.W_OK | os.X_OK) else "is not writable"
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        return f"cannot be made: {parent} is not a folder"
    if not os.access(parent, os.W_OK | os.X_OK):
        return f"cannot be made: {parent} is not writable"
    return None


class FolderInUse(Exception):
    """Another live process holds the lock of an output folder."""

    def __init__(self, path: Path, holder: str) -> None:
        super().__init__(f"{path} is held by {holder or 'another process'}")
        self.path = path
        self.holder = holder


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike[str], owner: str) -> Iterator[Path]:
    """Hold ``folder/.lock`` (made, with ``folder``, if missing) for the ``with`` block, or
    raise :class:`FolderInUse` at once if another process holds it. The lock is an
    ``fcntl.flock`` on the open file, so the system releases it when its process ends, by
    SIGKILL too: a killed run leaves no stale lock. The file keeps ``PID owner`` of the last
    holder and is not removed (removing it would race with the next process opening it).
    Where ``fcntl`` is missing (Windows) nothing is locked."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not on POSIX
        yield Path(folder) / LOCK_NAME
        return
    path = Path(folder) / LOCK_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid, _, owner = os.pread(fd, 512, 0).decode("utf-8", "replace").strip().partition(" ")
            holder = f"PID {pid}" + (f" ({owner})" if owner else "") if pid else ""
            raise FolderInUse(path, holder) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()} {owner}\n".encode(), 0)
        yield path
    finally:
        os.close(fd)  # closing the last descriptor releases the lock


def write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write a text file (UTF-8) atomically."""
    data = text.encode("utf-8")
    return atomic_write(path, lambda fh: fh.write(data))


def write_json(path: str | os.PathLike[str], data: Any) -> Path:
    """Write a result document as indented JSON, atomically; NaN and infinity are refused."""
    return write_text(path, json.dumps(data, indent=1, allow_nan=False) + "\n")


__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "FolderInUse",
    "Job",
    "LOCK_NAME",
    "StoreRuns",
    "bad_checkpoints",
    "folder_lock",
    "folder_problem",
    "is_finished",
    "load_result",
    "result_path",
    "run_stem",
    "save_result",
    "start_network",
    "start_network_path",
    "tidy",
    "write_json",
    "write_text",
]
