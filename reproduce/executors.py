"""Where runs execute: one small interface, a local process pool (default) and Ray.

An :class:`Executor` gets the (config, seed) jobs that :func:`reproduce.parallel.run_many` has
not found stored, and must store each finished run under ``runs_dir`` exactly as
:func:`reproduce.store.save_result` does (the run's JSON written last), calling
``on_done()`` once per stored run. Everything after that (results read back in job order,
resume, MLflow logging from the stored files) is the same whatever the executor::

    from reproduce.executors import RayExecutor
    sweep = run_many(jobs, "out", executor=RayExecutor(address="ray://head:10001"))

* :class:`LocalExecutor` — the spawn process pool of :func:`run_pool`; with ``batch``, each
  worker steps its share of the runs of one network config together
  (:func:`reproduce.batch.run_batch`, the same results).
* :class:`RayExecutor` — each run is a Ray task of one CPU (:mod:`reproduce.ray_runs`). The
  task runs in a temporary folder *on the worker* and sends the driver bytes only: its
  checkpoints while it runs, the stored run's files at the end; the driver writes them into
  ``runs_dir`` (JSON last). So the workers need not share the driver's file system, and a
  task that dies half way leaves nothing but its latest checkpoint behind. A run whose
  worker or node is lost is submitted again (``max_retries``) and continues from that
  checkpoint; an exception raised by the run itself is not retried (it would fail again)
  and ends the sweep, with every run finished so far kept.

Ray is an optional extra (``pip install -e .[ray]``); nothing here imports it until a
:class:`RayExecutor` runs.
"""

from __future__ import annotations

import abc
import ctypes
import multiprocessing as mp
import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

import torch

from . import resume as resume_
from .batch import batchable, max_batch, run_batch, split
from .config import ExperimentConfig
from .ray_runs import RunFiles, map_runs_on_ray, run_task, store_files
from .ray_runs import Task as RayTask
from .runner import run_one
from .store import Job, save_result, start_network

EXECUTORS = ("local", "ray")
#: ``--batch``: ``auto`` steps the runs of one config together in each worker, ``off`` one
#: run at a time.
BATCH_MODES = ("auto", "off")
#: One worker's task: a config and the seeds of its runs (more than one: one batch).
Task = tuple[ExperimentConfig, list[int]]
RAY_INSTALL_HINT = "pip install -e .[ray]"


def default_workers() -> int:
    """All cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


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
            config,
            seed,
            checkpoint=ckpt,
            checkpoint_every=checkpoint_every,
            resume=resume,
            start_network=start_network(runs_dir, config, seed),
        )
    except resume_.RunInterrupted as stop:
        if in_pool:  # leave the worker at once: never pick up another job after a signal
            os._exit(128 + stop.signum)
        raise
    path = save_result(result, runs_dir)
    ckpt.unlink(missing_ok=True)  # finished: the result supersedes the checkpoint
    return str(path)


def _work_batch(config: ExperimentConfig, seeds: list[int], runs_dir: str) -> list[str]:
    """Runs ``seeds`` of ``config`` as one batch (:func:`reproduce.batch.run_batch`, no
    checkpoints), each stored as :func:`_work` stores a run."""
    paths = []
    starts = None
    if config.continues is not None:
        starts = [start_network(runs_dir, config, s) for s in seeds]
    for result in run_batch(config, seeds, starts):
        paths.append(str(save_result(result, runs_dir)))
        resume_.checkpoint_path(runs_dir, config, result.seed).unlink(missing_ok=True)
    return paths


def _run_task(task: Task, runs_dir: str, extra: tuple[int, bool], in_pool: bool = False) -> int:
    """Run and store one task; returns how many runs it stored."""
    config, seeds = task
    if len(seeds) > 1:
        return len(_work_batch(config, seeds, runs_dir))
    _work(config, seeds[0], runs_dir, *extra, in_pool)
    return 1


def tasks_of(todo: Sequence[Job], workers: int, batch: bool) -> list[Task]:
    """The jobs as worker tasks: with ``batch``, the runs of each batchable config in
    ``workers`` batches (reproduce/batch.py; more when a batch would exceed the config's
    :func:`~reproduce.batch.max_batch`), the largest first; otherwise one run each."""
    if not batch:
        return [(config, [seed]) for config, seed in todo]
    groups: dict[str, Task] = {}
    for config, seed in todo:
        groups.setdefault(config.config_hash(), (config, []))[1].append(seed)
    tasks: list[Task] = []
    for config, seeds in groups.values():
        limit = max_batch(config) or len(seeds)
        batches = max(workers, -(-len(seeds) // limit))
        chunks = split(seeds, batches) if batchable(config) else [[s] for s in seeds]
        tasks += [(config, chunk) for chunk in chunks]
    return sorted(tasks, key=lambda t: -len(t[1]))


def _raise_on_sigterm(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


def run_pool(
    todo: Sequence[Job],
    runs_dir: str | os.PathLike[str],
    workers: int | None = None,
    on_done: Callable[[], None] = lambda: None,
    checkpoint_every: int = 0,
    resume: bool = False,
    batch: bool = False,
) -> None:
    """Run and store every job on a spawn process pool of ``workers`` processes (default: all
    cores); with 1 in this process (with one torch thread meanwhile, like the workers).
    ``on_done()`` is called after each stored run; the first failure is raised, runs not
    started yet are cancelled (finished ones stay stored). :class:`reproduce.executors.
    LocalExecutor` is this function. ``checkpoint_every`` / ``resume``: see :func:`run_many`.

    With ``batch`` (and not ``resume``), the runs of one network config are split into one
    batch per worker (:func:`tasks_of`), each stepped together and stored run by run when the
    batch ends, with the same results; a batch writes no checkpoint (an interrupted one runs
    again from its start), so ``resume`` runs one run at a time.

    SIGTERM to this process (main thread) raises ``SystemExit(143)`` here; on that, Ctrl-C or
    any failure the running workers get SIGTERM, write their checkpoints and exit."""
    workers = max(1, min(workers or default_workers(), len(todo) or 1))
    extra = (checkpoint_every, resume)
    tasks = tasks_of(todo, workers, batch and not resume)
    if workers == 1:
        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # as in a worker, so that the numbers are the same
        try:
            for task in tasks:
                for _ in range(_run_task(task, str(runs_dir), extra)):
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
            futures = {pool.submit(_run_task, t, str(runs_dir), extra, True) for t in tasks}
            try:
                while futures:
                    done, futures = wait(futures, return_when=FIRST_COMPLETED)
                    for f in done:
                        for _ in range(f.result()):  # (re-raises a worker's exception)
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


class Executor(abc.ABC):
    """Runs (config, seed) jobs and stores each finished one under ``runs_dir``."""

    name: str = ""

    @abc.abstractmethod
    def map_runs(
        self, jobs: Sequence[Job], runs_dir: Path, on_done: Callable[[], None] = lambda: None
    ) -> None:
        """Run and store every job (``save_result`` layout); ``on_done()`` after each stored
        run. Raises the first failure; runs stored before it stay stored."""


class LocalExecutor(Executor):
    """The local spawn process pool (``workers`` processes, default all cores; 1: in this
    process)."""

    name = "local"

    def __init__(
        self,
        workers: int | None = None,
        checkpoint_every: int = 0,
        resume: bool = False,
        batch: bool = False,
    ) -> None:
        self.workers = workers
        self.batch = batch
        """Step the runs of one network config together, one batch per worker (see
        :func:`run_pool`)."""
        self.checkpoint_every = checkpoint_every
        """Cycles between run checkpoints (0: only on SIGINT/SIGTERM); see reproduce/resume.py."""
        self.resume = resume
        """Continue unfinished runs from their checkpoints."""

    def map_runs(
        self, jobs: Sequence[Job], runs_dir: Path, on_done: Callable[[], None] = lambda: None
    ) -> None:
        run_pool(
            jobs, runs_dir, self.workers, on_done, self.checkpoint_every, self.resume, self.batch
        )


# ---------------------------------------------------------------------- Ray
def ray_available() -> bool:
    """Whether Ray can be imported (``pip install -e .[ray]``)."""
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


class RayExecutor(Executor):
    """Each run is a Ray task of one CPU (``num_cpus=1``), submitted again up to
    ``max_retries`` times when its worker or node is lost, from its latest checkpoint
    (written every ``checkpoint_every`` cycles; 0: none, a lost run starts again). With
    ``resume``, runs continue from the checkpoints an earlier invocation left in ``runs_dir``.

    Cluster: ``address`` (e.g. ``ray://head:10001`` or ``head:6379``), else ``RAY_ADDRESS``;
    when neither is given, a local Ray instance of ``workers`` CPUs (default: all cores) is
    started on 127.0.0.1 without a dashboard and shut down afterwards. When Ray is already
    initialised in this process (a notebook, a test), that connection is used as it is.
    ``task`` is what each Ray task runs (:func:`reproduce.ray_runs.run_task`; tests wrap it).
    """

    name = "ray"

    def __init__(
        self,
        address: str | None = None,
        workers: int | None = None,
        max_retries: int = 3,
        task: RayTask = run_task,
        checkpoint_every: int = 0,
        resume: bool = False,
    ) -> None:
        self.address = address or os.environ.get("RAY_ADDRESS") or None
        self.workers = workers
        self.max_retries = max_retries
        self.task = task
        self.checkpoint_every = checkpoint_every
        self.resume = resume

    def _connect(self, ray: Any) -> bool:
        """Initialise Ray unless it is already; returns whether this call did (and so owns the
        connection)."""
        if ray.is_initialized():
            return False
        if self.address:
            ray.init(address=self.address, log_to_driver=False)
        else:
            ray.init(
                address="local",
                num_cpus=self.workers or default_workers(),
                include_dashboard=False,
                _node_ip_address="127.0.0.1",
                log_to_driver=False,
            )
        return True

    def map_runs(
        self, jobs: Sequence[Job], runs_dir: Path, on_done: Callable[[], None] = lambda: None
    ) -> None:
        try:
            import ray
        except ImportError:
            raise RuntimeError(f"--executor ray needs Ray: {RAY_INSTALL_HINT}") from None
        owned = self._connect(ray)
        try:
            map_runs_on_ray(
                ray,
                self.task,
                jobs,
                runs_dir,
                on_done,
                self.max_retries,
                self.checkpoint_every,
                self.resume,
            )
        finally:
            if owned:
                ray.shutdown()


def make_executor(
    name: str,
    workers: int | None = None,
    ray_address: str | None = None,
    checkpoint_every: int = 0,
    resume: bool = False,
    batch: bool = False,
) -> Executor:
    """The executor called ``name`` (:data:`EXECUTORS`). ``checkpoint_every`` / ``resume``
    (run checkpoints, reproduce/resume.py) apply to both; ``batch`` (:func:`run_pool`) to the
    local one."""
    if name == "local":
        return LocalExecutor(workers, checkpoint_every, resume, batch)
    if name == "ray":
        return RayExecutor(
            address=ray_address, workers=workers, checkpoint_every=checkpoint_every, resume=resume
        )
    raise ValueError(f"executor {name!r}: expected one of {EXECUTORS}")


__all__ = [
    "BATCH_MODES",
    "EXECUTORS",
    "RAY_INSTALL_HINT",
    "Executor",
    "LocalExecutor",
    "RayExecutor",
    "RunFiles",
    "Task",
    "default_workers",
    "make_executor",
    "ray_available",
    "run_pool",
    "run_task",
    "store_files",
    "tasks_of",
]
