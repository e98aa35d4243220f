"""Many (config, seed) runs, each stored as soon as it ends, resumable: :func:`run_many`.

Runs that are already stored under ``OUT/runs`` (:mod:`reproduce.store`, found by their
configuration hash) are reused; the others go to an executor (:mod:`reproduce.executors`:
the local spawn process pool by default, or Ray), which stores each one as it finishes.

Workers only compute and store; the parent reads every result back from its files (fresh and
skipped runs alike), so results depend neither on the number of workers nor on the order in
which runs finish: they come back in the order of the jobs given. Each run is deterministic
(seeded, one torch thread), so ``--workers 1`` and ``--workers 8`` give identical numbers.

Interruptions (docs/reliability.md): a run, alone or in a batch, writes
``<stem>.ckpt.safetensors`` every ``checkpoint_every`` cycles and on SIGINT/SIGTERM
(reproduce/resume.py); ``resume=True`` continues unfinished runs from it, bit-identically.
The checkpoint is removed once the run's result is stored. Workers get SIGTERM when the
parent dies (Linux ``PR_SET_PDEATHSIG``), so a killed sweep leaves no orphan computing on; an
interrupted parent sends SIGTERM to its workers, which checkpoint and exit.

A run that continues another (``config.continues``: it starts from that run's final network,
reproduce/adapt.py) runs after it: the jobs go to the executor in waves (:func:`waves`), each
wave once the runs it continues are stored.

The storage names (``save_result``, ``load_result``, ``is_finished``, ``result_path``,
``bad_checkpoints``, ``Job``) and the pool (``run_pool``, ``default_workers``) are re-exported
here from :mod:`reproduce.store` and :mod:`reproduce.executors`, where they live.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from .config import ExperimentConfig
from .executors import Executor, LocalExecutor, default_workers, run_pool
from .gitinfo import git_commit
from .runner import RunResult
from .store import (
    Job,
    bad_checkpoints,
    is_finished,
    load_result,
    result_path,
    save_result,
    tidy,
)


@dataclass
class Sweep:
    """What :func:`run_many` did: the results in job order, and how many ran or were skipped."""

    results: list[RunResult]
    ran: int
    skipped: int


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
    ``LocalExecutor(workers)``, the spawn process pool of :func:`reproduce.executors.
    run_pool`). Whatever the executor, the results are read back from ``out_dir/runs`` in job order.

    ``on_result(result)`` is called in this process with every result once: with each run
    that ran as soon as it is stored (in the order they finish, while the others still run:
    the reproductions log to MLflow there), then with the runs reused from an earlier
    invocation, in job order. An exception from it stops the sweep like a failed run.
    """
    from tqdm import tqdm

    runs_dir = Path(out_dir) / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    if len({(c.config_hash(), s) for c, s in jobs}) != len(jobs):
        raise ValueError("run_many: the same (config, seed) appears twice in the jobs")
    tidy(runs_dir, jobs)
    running = [i for i, (c, s) in enumerate(jobs) if not is_finished(runs_dir, c, s)]
    todo = [jobs[i] for i in running]
    order = waves(todo, runs_dir)  # (a run that continues an unplanned one fails here)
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
        for wave in order:
            executor.map_runs(wave, runs_dir, stored)
    finally:
        bar.close()
    results = [loaded[i] if i in loaded else load(i) for i in range(len(jobs))]
    return Sweep(results=results, ran=len(todo), skipped=skipped)


def waves(todo: Sequence[Job], runs_dir: Path) -> list[list[Job]]:
    """``todo`` in the order it can run: a run that continues another run of ``todo``
    (``config.continues``, the same seed) comes in a later wave than that run; within a wave,
    the order of ``todo``. Raises :class:`ValueError` (one line) for a run that continues one
    neither in ``todo`` nor stored under ``runs_dir``."""
    planned = {(c.config_hash(), s) for c, s in todo}

    def depth(config: ExperimentConfig, seed: int) -> int:
        if config.continues is None:
            return 0
        before = config.continues.run
        if (before.config_hash(), seed) in planned:
            return 1 + depth(before, seed)
        if is_finished(runs_dir, before, seed):
            return 0
        raise ValueError(
            f"run {config.config_hash()[:12]} seed {seed} continues run "
            f"{before.config_hash()[:12]} seed {seed}, which is neither stored in {runs_dir} "
            "nor among the jobs"
        )

    levels = [depth(c, s) for c, s in todo]
    return [
        [job for job, d in zip(todo, levels, strict=True) if d == k] for k in sorted(set(levels))
    ]


__all__ = [
    "Job",
    "Sweep",
    "bad_checkpoints",
    "default_workers",
    "git_commit",
    "is_finished",
    "load_result",
    "result_path",
    "run_many",
    "run_pool",
    "save_result",
    "waves",
]
