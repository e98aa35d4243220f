"""Many (config, seed) runs on a process pool, each stored as soon as it ends, resumable.

Each run is stored atomically under ``OUT/runs/`` as ``<config_hash>_<seed>.json`` (written
last: its presence marks the run finished) beside ``.npz`` records, a ``.safetensors`` network
checkpoint (growsnn runs) and an ``.events.jsonl`` growth event log. A restarted sweep skips
every run whose JSON is there and whose files are intact.

Workers only compute and store; the parent reads every result back from its files (fresh and
skipped runs alike), so results depend neither on the number of workers nor on the order in
which runs finish: they come back in the order of the jobs given. Each run is deterministic
(seeded, one torch thread), so ``--workers 1`` and ``--workers 8`` give identical numbers.

Interruptions (issue 6, docs/reliability.md): a run writes ``<stem>.ckpt.safetensors`` every
``checkpoint_every`` cycles and on SIGINT/SIGTERM (reproduce/resume.py); ``resume=True``
continues unfinished runs from it, bit-identically. The checkpoint is removed once the run's
result is stored. Workers get SIGTERM when the parent dies (Linux ``PR_SET_PDEATHSIG``), so a
killed sweep leaves no orphan computing on; an interrupted parent sends SIGTERM to its workers,
which checkpoint and exit.
"""

from __future__ import annotations

import ctypes
import json
import multiprocessing as mp
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

import growsnn_torch
from growsnn_torch.checkpoint import atomic_write

from . import resume as resume_
from .config import ExperimentConfig
from .runner import RunRecords, RunResult, run_one

if TYPE_CHECKING:
    from .executors import Executor

FORMAT = "growsnn-reproduce-run"
FORMAT_VERSION = 1

Job = tuple[ExperimentConfig, int]


@dataclass
class Sweep:
    """What :func:`run_many` did: the results in job order, and how many ran or were skipped."""

    results: list[RunResult]
    ran: int
    skipped: int


def default_workers() -> int:
    """All cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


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


def git_commit(folder: str | os.PathLike[str] | None = None) -> str:
    """``git rev-parse HEAD`` of the code's checkout, or "unknown" outside a git repository."""
    folder = folder or Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=folder,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


# ---------------------------------------------------------------------- the pool
def _init_worker(parent: int | None = None) -> None:
    torch.set_num_threads(1)
    if parent is not None and sys.platform.startswith("linux"):
        # SIGTERM (checkpoint, then exit) when the parent dies, even by SIGKILL
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        if os.getppid() != parent:  # the parent died before prctl
            os._exit(128 + signal.SIGTERM)


def _work(
    config: ExperimentConfig,
    seed: int,
    runs_dir: str,
    checkpoint_every: int = 0,
    resume: bool = False,
    in_pool: bool = False,
) -> str:
    ckpt = resume_.checkpoint_path(runs_dir, config, seed)
    try:
        result = run_one(
            config, seed, checkpoint=ckpt, checkpoint_every=checkpoint_every, resume=resume
        )
    except resume_.RunInterrupted as stop:
        if in_pool:  # leave the worker at once: never pick up another job after a signal
            os._exit(128 + stop.signum)
        raise
    path = save_result(result, runs_dir)
    ckpt.unlink(missing_ok=True)  # finished: the result supersedes the checkpoint
    return str(path)


def _tidy(runs_dir: Path, jobs: Sequence[Job]) -> None:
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


def _raise_on_sigterm(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


def run_pool(
    todo: Sequence[Job],
    runs_dir: str | os.PathLike[str],
    workers: int | None = None,
    on_done: Callable[[], None] = lambda: None,
    checkpoint_every: int = 0,
    resume: bool = False,
) -> None:
    """Run and store every job on a spawn process pool of ``workers`` processes (default: all
    cores); with 1 in this process (with one torch thread meanwhile, like the workers).
    ``on_done()`` is called after each stored run; the first failure is raised, runs not
    started yet are cancelled (finished ones stay stored). :class:`reproduce.executors.
    LocalExecutor` is this function. ``checkpoint_every`` / ``resume``: see :func:`run_many`.

    SIGTERM to this process (main thread) raises ``SystemExit(143)`` here; on that, Ctrl-C or
    any failure the running workers get SIGTERM, write their checkpoints and exit."""
    workers = max(1, min(workers or default_workers(), len(todo) or 1))
    extra = (checkpoint_every, resume)
    if workers == 1:
        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # as in a worker, so that the numbers are the same
        try:
            for config, seed in todo:
                _work(config, seed, str(runs_dir), *extra)
                on_done()
        except resume_.RunInterrupted as stop:
            print(f"{stop}; continue with --resume", file=sys.stderr)
            if stop.signum == signal.SIGINT:
                raise KeyboardInterrupt from None
            raise SystemExit(128 + stop.signum) from None
        finally:
            torch.set_num_threads(threads)
        return
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _raise_on_sigterm) if main else None
    ctx = mp.get_context("spawn")
    init = (os.getpid(),)
    try:
        with ProcessPoolExecutor(workers, ctx, initializer=_init_worker, initargs=init) as pool:
            futures = {pool.submit(_work, c, s, str(runs_dir), *extra, True) for c, s in todo}
            try:
                while futures:
                    done, futures = wait(futures, return_when=FIRST_COMPLETED)
                    for f in done:
                        f.result()  # re-raises a worker's exception
                        on_done()
            except BaseException:
                for f in futures:  # runs not started yet; finished ones stay stored
                    f.cancel()
                # running ones: SIGTERM makes them write their checkpoint and exit
                for proc in list(getattr(pool, "_processes", {}).values()):
                    if proc.is_alive():
                        os.kill(proc.pid, signal.SIGTERM)
                raise
    finally:
        if main:
            signal.signal(signal.SIGTERM, previous)


def run_many(
    jobs: Sequence[Job],
    out_dir: str | os.PathLike[str],
    workers: int | None = None,
    progress: bool = True,
    desc: str = "runs",
    load_networks: bool = True,
    executor: Executor | None = None,
    checkpoint_every: int = 0,
    resume: bool = False,
    on_result: Callable[[RunResult], None] | None = None,
) -> Sweep:
    """Run every (config, seed) not already stored under ``out_dir/runs``; return all results.

    ``executor`` runs and stores them (:mod:`reproduce.executors`; default: a
    ``LocalExecutor(workers)``, the spawn process pool of :func:`run_pool`). Whatever the
    executor, the results are read back from ``out_dir/runs`` in job order.

    ``on_result(result)`` is called in this process with every result once: with each run
    that ran as soon as it is stored (in the order they finish, while the others still run:
    the reproductions log to MLflow there), then with the runs reused from an earlier
    invocation, in job order. An exception from it stops the sweep like a failed run.
    """
    from tqdm import tqdm

    from .executors import LocalExecutor

    runs_dir = Path(out_dir) / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    if len({(c.config_hash(), s) for c, s in jobs}) != len(jobs):
        raise ValueError("run_many: the same (config, seed) appears twice in the jobs")
    _tidy(runs_dir, jobs)
    running = [i for i, (c, s) in enumerate(jobs) if not is_finished(runs_dir, c, s)]
    todo = [jobs[i] for i in running]
    skipped = len(jobs) - len(todo)
    if executor is None:
        executor = LocalExecutor(workers, checkpoint_every=checkpoint_every, resume=resume)
    bar = tqdm(
        total=len(jobs),
        initial=skipped,
        desc=desc,
        unit="run",
        disable=not progress,
        file=sys.stderr,
    )
    loaded: dict[int, RunResult] = {}  # job index -> result, as on_result got it

    def load(i: int) -> RunResult:
        config, seed = jobs[i]
        result = load_result(result_path(runs_dir, config, seed), network=load_networks)
        if on_result is not None:
            on_result(result)
            loaded[i] = result
        return result

    def stored() -> None:
        """The executor stored one more run: hand the new result(s) to on_result."""
        bar.update()
        if on_result is not None:
            for i in [i for i in running if is_finished(runs_dir, *jobs[i])]:
                running.remove(i)
                load(i)

    try:
        if todo:
            executor.map_runs(todo, runs_dir, stored)
    finally:
        bar.close()
    results = [loaded[i] if i in loaded else load(i) for i in range(len(jobs))]
    return Sweep(results=results, ran=len(todo), skipped=skipped)


__all__ = [
    "Job",
    "bad_checkpoints",
    "Sweep",
    "default_workers",
    "git_commit",
    "is_finished",
    "load_result",
    "result_path",
    "run_many",
    "run_pool",
    "save_result",
]
