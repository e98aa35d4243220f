"""The one sequence every reproduction follows, so that each script only says what it runs and
what it reports (Table 1, Figures 5 and 6, the sweep, the notebooks' variants)::

    plan = Plan("table1", "Table 1", run_name, base=config, jobs=jobs, params=args_dict(args),
                tags_of=lambda r: {"variant": r.config.controller})
    done = run_script(plan, args, build)   # build(sweep) -> Report; done.sweep, done.report

:func:`run_experiment` owns, in this order: the fixed seeding block, the resume check, the
tracker (a parent run; with ``Plan.keyed`` it is found again and resumed by its
:func:`reproduce.tracking.reproduction_key`), :func:`reproduce.parallel.run_many` with every
stored run logged as a nested run as soon as it is stored, the script's ``build`` (its
document, its figures), ``doc["sweep"]`` (how many runs ran and how many were reused), the
documents written atomically (:mod:`reproduce.store`), the summary metrics and the artifacts.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import cli
from .config import ExperimentConfig
from .executors import Executor
from .parallel import Sweep, run_many
from .runner import RunResult, seed_everything
from .store import Job, write_json, write_text
from .tracking import reproduction_key


@dataclass(frozen=True)
class Plan:
    """What one reproduction runs and how it is tracked."""

    experiment: str
    """MLflow experiment (and the reproduction key's name), e.g. ``table1``."""
    paper: str
    """The paper's figure or table, the runs' ``paper`` tag, e.g. ``Table 1``."""
    run_name: str
    """Name of the parent run."""
    base: ExperimentConfig
    """The configuration logged as the parent run's params."""
    jobs: Sequence[Job]
    """Every (config, seed) of the reproduction, in the order results come back."""
    params: Mapping[str, Any]
    """Further parent-run params, logged as ``args.<key>`` (the script's flags)."""
    tags_of: Callable[[RunResult], Mapping[str, str]]
    """Tags of the nested run of a result (its variant)."""
    parent_tags: Mapping[str, str] = field(default_factory=dict)
    """Extra tags of the parent run."""
    keyed: bool = True
    """Resume an unfinished parent run of the same jobs and output folder."""
    desc: str = "runs"
    """Progress bar label."""
    log_live: bool = True
    """Log each run as soon as it is stored (else all of them after the sweep, in job order)."""

    @classmethod
    def of_variants(
        cls,
        experiment: str,
        paper: str,
        run_name: str,
        variants: Mapping[str, ExperimentConfig],
        seeds: Sequence[int],
        params: Mapping[str, Any],
        run_tags: Mapping[str, str] | None = None,
        *,
        parent_tags: Mapping[str, str] | None = None,
        keyed: bool = True,
        desc: str = "runs",
        log_live: bool = True,
    ) -> Plan:
        """Every variant (label -> config) on every seed; the base is the first variant, each
        nested run is tagged ``variant`` = its label (plus ``run_tags``)."""
        label_of = {config.config_hash(): label for label, config in variants.items()}
        extra = dict(run_tags or {})
        return cls(
            experiment,
            paper,
            run_name,
            base=next(iter(variants.values())),
            jobs=[(config, s) for config in variants.values() for s in seeds],
            params=params,
            tags_of=lambda r: {"variant": label_of[r.config.config_hash()], **extra},
            parent_tags=dict(parent_tags or {}),
            keyed=keyed,
            desc=desc,
            log_live=log_live,
        )


@dataclass
class Report:
    """What a reproduction writes and logs once its runs are done."""

    summary: Mapping[str, float | None]
    """Summary metrics of the parent run."""
    doc: dict[str, Any] | None = None
    """The result document, written to ``json`` (``doc["sweep"]`` is added)."""
    json: Path | None = None
    texts: Mapping[Path, str] = field(default_factory=dict)
    """Text documents (markdown, CSV) to write."""
    artifacts: Sequence[Path] = ()
    """Files logged as the parent run's artifacts (after they are all written)."""


@dataclass
class Outcome:
    """What :func:`run_experiment` did."""

    sweep: Sweep
    report: Report
    parent_run_id: str | None
    """The MLflow parent run (None without tracking)."""


def run_experiment(
    plan: Plan,
    open_tracker: Callable[[], Any],
    out_dir: str | os.PathLike[str],
    build: Callable[[Sweep], Report],
    *,
    seed: int,
    executor: Executor | None = None,
    workers: int | None = None,
    progress: bool = True,
    check: Callable[[], None] = lambda: None,
) -> Outcome:
    """Run ``plan`` (see the module doc): the sweep, the report ``build`` made, the parent run.

    ``check()`` comes first (the scripts' ``--resume`` check, which exits on a bad checkpoint
    before anything is written); then ``open_tracker()`` opens a
    :class:`reproduce.tracking.Tracker` (or a :class:`reproduce.cli.NullTracker`), its store
    opened at once, so that an unreachable one fails before any run."""
    # fixed seeding block (each run is also seeded by its own seed inside run_one)
    seed_everything(seed)
    check()
    tracker = open_tracker()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with tracker:
        key = reproduction_key(plan.experiment, plan.jobs, out) if plan.keyed else None
        tracker.start(
            plan.base, plan.params, run_name=plan.run_name, tags=dict(plan.parent_tags) or None,
            key=key,
        )  # fmt: skip

        def log(result: RunResult) -> None:
            tracker.log_result(result, tags=dict(plan.tags_of(result)))

        # each run goes to MLflow as soon as it is stored, while the others still run
        sweep = run_many(
            plan.jobs,
            out,
            workers,
            progress=progress,
            desc=plan.desc,
            executor=executor,
            on_result=log if plan.log_live else None,
        )
        if not plan.log_live:
            for result in sweep.results:
                log(result)
        report = build(sweep)
        if report.doc is not None:
            report.doc["sweep"] = {"ran": sweep.ran, "skipped": sweep.skipped}
            assert report.json is not None, "a Report with a doc needs its json path"
            write_json(report.json, report.doc)
        for path, text in report.texts.items():
            write_text(path, text)
        tracker.log_summary(report.summary)
        if report.artifacts:
            tracker.log_artifacts(list(report.artifacts))
    return Outcome(sweep, report, tracker.parent_run_id)


def run_script(plan: Plan, args: cli.CommonArgs, build: Callable[[Sweep], Report]) -> Outcome:
    """:func:`run_experiment` as the scripts call it: seed, output folder, executor, tracking
    and the ``--resume`` check from the common flags."""
    return run_experiment(
        plan,
        lambda: cli.open_tracker(args, experiment=plan.experiment, paper=plan.paper),
        args.out,
        build,
        seed=args.seed,
        executor=cli.executor(args),
        progress=not args.no_progress,
        check=lambda: cli.check_resume(f"{plan.experiment}.py", args, plan.jobs),
    )


def reuse_line(sweep: Sweep, out_dir: str | os.PathLike[str]) -> str:
    """``(ran N runs, reused M finished ones from OUT/runs)``, as the scripts print it."""
    runs = Path(out_dir) / "runs"
    return f"(ran {sweep.ran} runs, reused {sweep.skipped} finished ones from {runs})"


__all__ = ["Outcome", "Plan", "Report", "reuse_line", "run_experiment", "run_script"]
