"""Where runs execute: one small interface, a local process pool (default) and Ray.

An :class:`Executor` gets the (config, seed) jobs that :func:`reproduce.parallel.run_many` has
not found stored, and must store each finished run under ``runs_dir`` exactly as
:func:`reproduce.store.save_result` does (the run's JSON written last), calling
``on_done()`` once per stored run. Everything after that (results read back in job order,
resume, MLflow logging from the stored files) is the same whatever the executor::

    from reproduce.executors import RayExecutor
    sweep = run_many(jobs, "out", executor=RayExecutor(address="ray://head:10001"))

* :class:`LocalExecutor` — the spawn process pool of :func:`run_pool`; with ``batch``, each
  worker steps its share of the runs of one config together
  (:func:`reproduce.batch.run_batch`, the same results, each run checkpointed and resumed
  from its own file as alone).
* :class:`RayExecutor` — each run, or with ``batch`` each batch of runs, is a Ray task of
  one CPU (:mod:`reproduce.ray_runs`). The task runs in a temporary folder *on the worker*
  and sends the driver bytes only: each run's checkpoints while it runs, each stored run's
  files as it ends; the driver writes them into ``runs_dir`` (JSON last). So the workers
  need not share the driver's file system, and a task that dies half way leaves nothing but
  its runs' latest checkpoints behind. The unfinished runs of a task whose worker or node is
  lost are submitted again (``max_retries``), each continuing from its checkpoint; an
  exception raised by a run itself is not retried (it would fail again) and ends the sweep,
  with every run finished so far kept.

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
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

import torch

from growsnn_torch import Network

from . import resume as resume_
from .batch import Task, run_seeds, start_cycles, tasks_of
from .ray_runs import RunFiles, map_runs_on_ray, run_task, store_files
from .ray_runs import Task as RayTask
from .store import Job, StoreRuns, start_network

EXECUTORS = ("local", "ray")
#: ``--batch``: ``auto`` steps the runs of one config together in each worker, ``off`` one
#: run at a time.
BATCH_MODES = ("auto", "off")
RAY_INSTALL_HINT = "pip install -e .[ray]"


def default_workers() -> int:
    """All cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


# ---------------------------------------------------------------------- the pool
def init_worker(parent: int | None = None) -> None:
    """A pool worker's start: one torch thread (numbers as in this process), and SIGTERM
    when the parent ``parent`` dies (Linux), so that a killed script leaves no orphan."""
    torch.set_num_threads(1)
    if parent is not None and sys.platform.startswith("linux"):
        # SIGTERM (checkpoint, then exit) when the parent dies, even by SIGKILL
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        if os.getppid() != parent:  # the parent died before prctl
            os._exit(128 + signal.SIGTERM)


def _run_task(task: Task, runs_dir: str, extra: tuple[int, bool], in_pool: bool = False) -> int:
    """Run one task, each run stored under ``runs_dir`` as it ends (a batch's runs when
    their batch ends) and checkpointing into it while it runs; returns how many runs it
    stored."""
    config, seeds = task
    checkpoint_every, resume = extra
    try:
        starts = _start_networks(task, runs_dir, resume)
        run_seeds(config, seeds, [StoreRuns(runs_dir)], start_networks=starts,
                  checkpoints=runs_dir, checkpoint_every=checkpoint_every,
                  resume=resume)  # fmt: skip
        return len(seeds)
    except resume_.RunInterrupted as stop:
        if in_pool:  # leave the worker at once: never pick up another job after a signal
            os._exit(128 + stop.signum)
        raise


def stop_pool(pool: ProcessPoolExecutor, futures: Iterable[Future[Any]]) -> None:
    """After a failure or a signal: the tasks not started yet are cancelled (finished ones
    stay stored), the running ones get SIGTERM (a run writes its checkpoint and exits)."""
    for f in futures:
        f.cancel()
    for proc in list(getattr(pool, "_processes", {}).values()):
        if proc.is_alive():
            os.kill(proc.pid, signal.SIGTERM)


def _start_networks(task: Task, runs_dir: str, resume: bool) -> list[Network | None] | None:
    """The networks the runs of ``task`` start from when its config continues other runs
    (stored under ``runs_dir``, :func:`reproduce.store.start_network`); None for a run that
    resumes from its checkpoint there, which holds its network whole."""
    config, seeds = task
    if config.continues is None:
        return None
    return [
        None
        if resume and resume_.checkpoint_path(runs_dir, config, s).is_file()
        else start_network(runs_dir, config, s)
        for s in seeds
    ]


def raise_on_sigterm(signum: int, frame: object) -> None:
    """A SIGTERM handler: ``SystemExit(143)`` in the main thread, which unwinds like Ctrl-C."""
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

    With ``batch``, the runs of each config are split into batches (:func:`tasks_of`: a big
    config about one per worker, small ones whole, the costliest first), each stepped
    together and stored run by run when the batch ends, with the same results. Each run of
    a batch checkpoints into its own file as it would alone; with ``resume``, the runs that
    continue from one cycle are batched together.

    SIGTERM to this process (main thread) raises ``SystemExit(143)`` here; on that, Ctrl-C or
    any failure the running workers get SIGTERM, write their checkpoints and exit."""
    workers = max(1, min(workers or default_workers(), len(todo) or 1))
    extra = (checkpoint_every, resume)
    start = start_cycles(todo, runs_dir) if batch and resume else None
    tasks = tasks_of(todo, workers, batch, start)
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
    previous = signal.signal(signal.SIGTERM, raise_on_sigterm) if main else None
    ctx = mp.get_context("spawn")
    init = (os.getpid(),)
    try:
        with ProcessPoolExecutor(workers, ctx, initializer=init_worker, initargs=init) as pool:
            futures = {pool.submit(_run_task, t, str(runs_dir), extra, True) for t in tasks}
            try:
                while futures:
                    done, futures = wait(futures, return_when=FIRST_COMPLETED)
                    for f in done:
                        for _ in range(f.result()):  # (re-raises a worker's exception)
                            on_done()
            except BaseException:
                stop_pool(pool, futures)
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
        """Step the runs of one config together, in batches sized for the workers (see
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
    """Each run, or with ``batch`` each batch of a config's runs (sized for the CPUs of the
    cluster, :func:`reproduce.batch.tasks_of`), is a Ray task of one CPU
    (``num_cpus=1``). A task whose worker or node is lost is submitted again, up to
    ``max_retries`` times, with its unfinished runs, each from its latest checkpoint (written
    every ``checkpoint_every`` cycles; 0: none, a lost run starts again). With ``resume``,
    runs continue from the checkpoints an earlier invocation left in ``runs_dir``.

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
        batch: bool = False,
    ) -> None:
        self.address = address or os.environ.get("RAY_ADDRESS") or None
        self.workers = workers
        self.max_retries = max_retries
        self.task = task
        self.checkpoint_every = checkpoint_every
        self.resume = resume
        self.batch = batch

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
                self.batch,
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
    (run checkpoints, reproduce/resume.py) and ``batch`` (several runs of one config in one
    worker or task, reproduce/batch.py) apply to both."""
    if name == "local":
        return LocalExecutor(workers, checkpoint_every, resume, batch)
    if name == "ray":
        return RayExecutor(
            address=ray_address,
            workers=workers,
            checkpoint_every=checkpoint_every,
            resume=resume,
            batch=batch,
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
    "init_worker",
    "make_executor",
    "raise_on_sigterm",
    "ray_available",
    "run_pool",
    "run_task",
    "start_cycles",
    "stop_pool",
    "store_files",
    "tasks_of",
]
