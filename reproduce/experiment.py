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
A plan's :class:`OtherRuns` (runs that are not closed-loop runs: NEAT seeds) run after the
sweep and before ``build``, each logged as a nested run as soon as it is stored.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import cli, resume, store
from .config import ExperimentConfig, flatten
from .executors import Executor, default_workers
from .parallel import Sweep, run_many
from .runner import RunResult, seed_everything
from .store import Job, write_json, write_text
from .tracking import NestedRun, TrackedConfig, experiment_name, reproduction_key


@dataclass(frozen=True)
class OtherRuns:
    """Runs of a reproduction that are not closed-loop runs of its sweep (NEAT seeds): part
    of its reproduction key and its printed plan; :func:`run_experiment` calls ``run(log)``
    after the sweep and before ``build``, and ``run`` hands each stored run's nested run to
    ``log`` (the tracker logs it at once)."""

    label: str
    """What they are, e.g. ``NEAT``."""
    what: str
    """What one of them is, e.g. ``50 generations x 50 genomes x 1000 cycles``."""
    config: TrackedConfig
    seeds: Sequence[int]
    where: Path
    """Where they are stored (for the plan and the interrupted line)."""
    stored: Callable[[], int]
    """How many of them are stored finished now."""
    run: Callable[[Callable[[NestedRun], None]], None]


@dataclass(frozen=True)
class Plan:
    """What one reproduction runs and how it is tracked."""

    experiment: str
    """MLflow experiment (and the reproduction key's name), e.g. ``table1``."""
    paper: str
    """The paper's figure or table, the runs' ``paper`` tag, e.g. ``Table 1``."""
    run_name: str
    """Name of the parent run."""
    base: TrackedConfig
    """The configuration logged as the parent run's params (an ExperimentConfig; a plan of
    other runs only may give theirs)."""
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
    label_of: Callable[[ExperimentConfig], str] | None = None
    """How the printed plan names the runs of a config (default: how it differs from
    ``base``)."""
    others: Sequence[OtherRuns] = ()
    """Further runs that are not closed-loop runs (see :class:`OtherRuns`)."""

    def key_jobs(self) -> list[tuple[TrackedConfig, int]]:
        """Every (config, seed) the reproduction is made of: its jobs and its other runs."""
        return [*self.jobs, *((o.config, s) for o in self.others for s in o.seeds)]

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
            label_of=lambda c: label_of[c.config_hash()],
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
        key = reproduction_key(plan.experiment, plan.key_jobs(), out) if plan.keyed else None
        tracker.start(
            plan.base, plan.params, run_name=plan.run_name, tags=dict(plan.parent_tags) or None,
            key=key,
        )  # fmt: skip

        def log(result: RunResult) -> None:
            tracker.log_result(result, tags=dict(plan.tags_of(result)))

        # each run goes to MLflow as soon as it is stored, while the others still run
        sweep = Sweep([], 0, 0)
        if plan.jobs:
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
        for other in plan.others:
            other.run(tracker.log_nested)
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


def run_script(plan: Plan, args: Any, build: Callable[[Sweep], Report]) -> Outcome:
    """:func:`run_experiment` as the scripts call it: seed, output folder, executor, tracking
    and the ``--resume`` check from the common flags (``args``: a
    :class:`reproduce.cli.CommonArgs`; a plan without closed-loop runs needs only the
    :class:`reproduce.cli.BaseArgs` and ``resume``).

    Before any run: the ``--resume`` check, the tracking store probed
    (:func:`reproduce.cli.tracking_target`) and the output folder locked
    (:func:`reproduce.store.folder_lock`: a second invocation into the same ``--out`` while
    one runs stops), each failing with one line and exit 2; then the plan is printed on stderr
    (:func:`plan_lines`). ``--dry-run`` prints :func:`plan_doc` (JSON, stdout) and the plan and
    exits 0 before the lock, writing nothing. Ctrl-C (SIGINT) or SIGTERM ends the script with
    one line (finished runs stay stored, running ones leave their checkpoints) and exit code
    130 or 143."""
    prog = f"{plan.experiment}.py"
    cli.check_resume(prog, args, plan.jobs)
    uri = cli.tracking_target(args, prog)
    if args.dry_run:
        print(json.dumps(plan_doc(plan, args, uri), indent=1, allow_nan=False))
        print("\n".join(plan_lines(plan, args, uri)), file=sys.stderr)
        raise SystemExit(0)
    try:
        with store.folder_lock(args.out, f"{prog} since {time.strftime('%Y-%m-%d %H:%M:%S')}"):
            print("\n".join(plan_lines(plan, args, uri)), file=sys.stderr, flush=True)
            return run_experiment(
                plan,
                lambda: cli.open_tracker(args, plan.experiment, plan.paper, prog),
                args.out,
                build,
                seed=args.seed,
                executor=cli.executor(args) if plan.jobs else None,
                progress=not args.no_progress,
            )
    except store.FolderInUse as exc:
        cli.Parser(prog=prog).fail(
            f"--out {str(args.out)!r} is in use: {exc}; wait for that run to end or choose "
            "another --out"
        )
    except OSError as exc:
        inside = Path(exc.filename or "/").absolute().is_relative_to(Path(args.out).absolute())
        if exc.filename is None or not inside:
            raise  # not the output folder's fault: a real error, with its traceback
        cli.Parser(prog=prog).fail(f"--out {str(args.out)!r}: {exc.strerror}: {exc.filename}")
    except KeyboardInterrupt:
        print(_interrupted(plan, args, prog), file=sys.stderr)
        raise SystemExit(128 + signal.SIGINT) from None
    except SystemExit as stop:
        if stop.code == 128 + signal.SIGTERM:  # reproduce.executors.run_pool on SIGTERM
            print(_interrupted(plan, args, prog), file=sys.stderr)
        raise


def _interrupted(plan: Plan, args: Any, prog: str) -> str:
    """The line a script ends with when a signal stopped it."""
    runs = Path(args.out) / "runs"
    stored = _reused(plan, Path(args.out))
    saved = sum(
        resume.checkpoint_path(runs, c, s).is_file() and not store.is_finished(runs, c, s)
        for c, s in plan.jobs
    )
    parts = [f"{stored} of {len(plan.jobs)} runs stored in {runs}"] if plan.jobs else []
    parts += [
        f"{o.stored()} of {len(o.seeds)} {o.label} runs stored in {o.where}" for o in plan.others
    ]
    checkpointed = f", {saved} unfinished with a checkpoint" if plan.jobs else ""
    return (
        f"{prog}: interrupted: {', '.join(parts)}{checkpointed}; the same command with "
        "--resume continues"
    )


# ---------------------------------------------------------------------- the plan
def _groups(plan: Plan) -> list[tuple[ExperimentConfig, list[int]]]:
    """The jobs grouped by config, in job order: (config, its seeds)."""
    groups: dict[str, tuple[ExperimentConfig, list[int]]] = {}
    for config, seed in plan.jobs:
        groups.setdefault(config.config_hash(), (config, []))[1].append(seed)
    return list(groups.values())


def _differences(config: ExperimentConfig, base: TrackedConfig) -> dict[str, Any]:
    """The flattened keys where ``config`` differs from ``base``, with ``config``'s values."""
    ours, theirs = flatten(config.to_dict()), flatten(base.to_dict())
    return {k: v for k, v in ours.items() if theirs.get(k, object()) != v}


def _label(plan: Plan, config: ExperimentConfig) -> str:
    if plan.label_of is not None:
        return plan.label_of(config)
    diff = _differences(config, plan.base)
    return ", ".join(f"{k}={json.dumps(v)}" for k, v in diff.items()) or "base"


def _seed_text(seeds: Sequence[int]) -> str:
    if len(seeds) == 1:
        return f"seed {seeds[0]}"
    if list(seeds) == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"seeds {seeds[0]}..{seeds[-1]}"
    return "seeds " + ",".join(str(s) for s in seeds)


def _workers(args: Any, todo: int) -> dict[str, Any]:
    """Where the runs will execute, as the executors resolve the flags."""
    if getattr(args, "executor", "local") == "ray":
        address = args.ray_address or os.environ.get("RAY_ADDRESS") or None
        workers = args.workers or default_workers()
        return {"name": "ray", "address": address, "workers": workers, "batch": args.batch}
    workers = max(1, min(args.workers or default_workers(), todo or 1))
    # (a script without closed-loop runs has no --batch)
    return {"name": "local", "workers": workers, "batch": getattr(args, "batch", None)}


def _reused(plan: Plan, out: Path) -> int:
    runs = out / "runs"
    return sum(store.is_finished(runs, c, s) for c, s in plan.jobs)


def plan_doc(plan: Plan, args: Any, uri: str | None) -> dict[str, Any]:
    """What ``--dry-run`` prints: the resolved base configuration in its full stored form,
    every config of the plan (its label, hash, seeds and how it differs from the base), the
    run counts, the plan's other runs (label, what, hash, seeds, how many are stored, where,
    their full configuration), the executor, where results and tracking go, and the flags."""
    reused = _reused(plan, Path(args.out))
    others = [
        {
            "label": o.label,
            "what": o.what,
            "config_hash": o.config.config_hash(),
            "seeds": list(o.seeds),
            "reused": o.stored(),
            "where": str(o.where),
            "config": o.config.to_dict(),
        }
        for o in plan.others
    ]
    todo = max([len(plan.jobs) - reused] + [len(o["seeds"]) - o["reused"] for o in others])
    return {
        "script": f"{plan.experiment}.py",
        "config": plan.base.to_dict(),
        "config_hash": plan.base.config_hash(),
        "variants": [
            {
                "label": _label(plan, config),
                "config_hash": config.config_hash(),
                "seeds": seeds,
                "differs_from_config": _differences(config, plan.base),
            }
            for config, seeds in _groups(plan)
        ],
        "runs": len(plan.jobs),
        "reused": reused,
        "cycles": sorted({c.cycles for c, _ in plan.jobs}),
        "others": others,
        "executor": _workers(args, todo),
        "out": str(args.out),
        "tracking": None
        if uri is None
        else {"uri": uri, "experiment": experiment_name(plan.experiment, args.experiment)},
        "args": cli.args_dict(args),
    }


def plan_lines(plan: Plan, args: Any, uri: str | None) -> list[str]:
    """The plan in a few lines: how many runs of how many cycles, by config and seeds, how
    many are reused from ``OUT/runs``, the executor, where results and tracking go."""
    doc = plan_doc(plan, args, uri)
    parts = []
    if plan.jobs:
        n, reused = doc["runs"], doc["reused"]
        cycles = " / ".join(str(c) for c in doc["cycles"])
        parts.append(
            f"{n} run{'s' * (n != 1)} of {cycles} cycles ({n - reused} to run, {reused} "
            f"reused from {Path(args.out) / 'runs'})"
        )
    for o in doc["others"]:
        n, reused = len(o["seeds"]), o["reused"]
        parts.append(
            f"{n} {o['label']} run{'s' * (n != 1)} of {o['what']} ({n - reused} to run, "
            f"{reused} reused from {o['where']})"
        )
    rows = [(v["label"], _seed_text(v["seeds"]), len(v["seeds"])) for v in doc["variants"]]
    rows += [(o["label"], _seed_text(o["seeds"]), len(o["seeds"])) for o in doc["others"]]
    width = [max((len(r[i]) for r in rows), default=0) for i in (0, 1)]
    lines = [f"{doc['script']}: {'; '.join(parts) or 'nothing to run'}"]
    lines += [f"  {a:<{width[0]}}  {b:<{width[1]}}  {k} run{'s' * (k != 1)}" for a, b, k in rows]
    ex = doc["executor"]
    batched = ex["batch"] == "auto"
    if ex["name"] == "ray":
        where = ex["address"] or f"a local Ray instance of {ex['workers']} CPUs"
        unit = "batch of a config's runs" if batched else "run"
        lines.append(f"  executor: Ray ({where}), one task per {unit}")
    else:
        w = ex["workers"]
        how = {"auto": ", runs of one config batched", "off": ", one run at a time"}
        lines.append(
            f"  executor: local, {w} worker process{'es' * (w != 1)}{how.get(ex['batch'], '')}"
        )
    where = [f"runs in {Path(args.out) / 'runs'}"] if plan.jobs else []
    where += [f"{o['label']} runs in {o['where']}" for o in doc["others"]]
    lines.append(f"  results: {args.out} ({', '.join(where)})")
    if uri is None:
        lines.append("  tracking: off (--no-mlflow)")
    else:
        lines.append(f"  tracking: MLflow {uri}, experiment {doc['tracking']['experiment']!r}")
    return lines


def reuse_line(sweep: Sweep, out_dir: str | os.PathLike[str]) -> str:
    """``(ran N runs, reused M finished ones from OUT/runs)``, as the scripts print it."""
    runs = Path(out_dir) / "runs"
    return f"(ran {sweep.ran} runs, reused {sweep.skipped} finished ones from {runs})"


__all__ = [
    "Outcome",
    "Plan",
    "Report",
    "plan_doc",
    "plan_lines",
    "reuse_line",
    "run_experiment",
    "run_script",
]
