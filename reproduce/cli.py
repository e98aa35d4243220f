"""Command-line plumbing shared by the scripts: flags, up-front validation, tracking switch.

A bad flag or value ends the script with ONE line on stderr and exit code 2, before anything
is written or run (argparse's usage block is left out: ``--help`` shows it).
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from types import ModuleType
from typing import Any, NoReturn, TypeVar

from .config import (
    GENERATED,
    OFFICE,
    ConfigError,
    ExperimentConfig,
    check_world,
    parse_assignment,
)
from .executors import (
    BATCH_MODES,
    EXECUTORS,
    RAY_INSTALL_HINT,
    Executor,
    make_executor,
    ray_available,
)
from .resume import DEFAULT_EVERY as DEFAULT_CHECKPOINT_EVERY
from .store import Job, bad_checkpoints, folder_problem, write_json


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line: ``prog: error: message``."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")

    def fail(self, message: str) -> NoReturn:
        self.error(message)


def bounded_int(low: int):
    """An argparse type: an integer of at least ``low``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{value} is below {low}")
        return value

    parse.__name__ = f"integer >= {low}"
    return parse


positive_int = bounded_int(1)
non_negative_int = bounded_int(0)


#: How to install neat-python, which the NEAT scripts need (an optional extra).
NEAT_INSTALL_HINT = 'pip install -c constraints.txt -e ".[neat]"'


def import_extra(prog: str, module: str, needs: str, package: str, hint: str) -> ModuleType:
    """``import module``; if the module ``needs`` it imports is missing (the optional
    ``package``), exit 2 with one line saying how to install it."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        if exc.name != needs:
            raise
        Parser(prog=prog).fail(f"{package} is not installed; {hint}")


def name_text(text: str) -> str:
    """A name (of an MLflow experiment or run): any text but a blank one."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"{text!r} is blank; expected a name")
    return text


name_text.__name__ = "name"


def flag(default: Any, help: str, type: Any = None, choices: Any = None, metavar: Any = None):
    """A field of an Args dataclass that is also a command-line flag (``--field-name``)."""
    meta = {"help": help, "type": type, "choices": choices, "metavar": metavar}
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class BaseArgs:
    """Flags of every script: seeds, output folder, world, tracking, the plan."""

    workers: int | None = flag(None, "worker processes (default: all cores)", type=positive_int)
    seed: int = flag(0, "first seed; runs use seed, seed+1, ...", type=non_negative_int)
    out: Path = flag(Path("out"), "output folder; runs are stored in OUT/runs", type=Path)
    map: str | None = flag(None, "a MobileRobots .map world instead of the office", metavar="PATH")
    world: str | None = flag(
        None,
        "a generated office instead of the built-in one: gen:SEED or gen:SEED:clutter=C "
        "(seeds 0-999 train, 1000-1999 validate; docs/sim.md)",
        metavar="SPEC",
    )
    no_mlflow: bool = flag(False, "do not track in MLflow")
    experiment: str | None = flag(
        None,
        "MLflow experiment (default: MLFLOW_EXPERIMENT_NAME, else the script's name)",
        type=name_text,
        metavar="NAME",
    )
    run_name: str | None = flag(
        None,
        "name of the MLflow parent run (default: script, size and --set)",
        type=name_text,
        metavar="NAME",
    )
    no_progress: bool = flag(False, "no progress bar")
    set: tuple[str, ...] = flag((), "config overrides, e.g. network.eta_a=0.02 coding.motor_gain=1")
    dry_run: bool = flag(
        False,
        "print the resolved configuration (JSON) and the plan, then exit without running or "
        "writing anything",
    )


@dataclass(frozen=True)
class CommonArgs(BaseArgs):
    """Flags every script of closed-loop runs has (:class:`BaseArgs` and how the runs run)."""

    cycles: int = flag(20000, "control cycles per run", type=positive_int)
    executor: str = flag(
        "local", "where runs execute: local process pool or Ray tasks", choices=EXECUTORS
    )
    ray_address: str | None = flag(
        None,
        "Ray cluster for --executor ray (default: RAY_ADDRESS, else a local Ray instance)",
        metavar="ADDRESS",
    )
    checkpoint_every: int = flag(
        DEFAULT_CHECKPOINT_EVERY,
        "cycles between checkpoints of a running run (0: only on SIGINT/SIGTERM)",
        type=non_negative_int,
    )
    resume: bool = flag(False, "continue unfinished runs from their checkpoints in OUT/runs")
    batch: str = flag(
        "auto",
        "auto: each worker steps its share of the runs of one config together, each run "
        "checkpointed and resumed as alone; off: one run at a time (the same results)",
        choices=BATCH_MODES,
    )


A = TypeVar("A", bound=BaseArgs)


def parse_args(cls: type[A], argv: Sequence[str] | None, prog: str, doc: str) -> tuple[Parser, A]:
    """Parse ``argv`` into the Args dataclass ``cls`` (one flag per field)."""
    parser = Parser(prog=prog, description=doc.split("\n\n")[0])
    for f in fields(cls):
        name, m = "--" + f.name.replace("_", "-"), f.metadata
        if isinstance(f.default, bool):
            parser.add_argument(name, action="store_true", help=m["help"])
        elif isinstance(f.default, tuple):  # --set, --grid: one or more KEY=VALUE words
            parser.add_argument(
                name, nargs="+", action="extend", default=[], metavar="KEY=VALUE", help=m["help"]
            )
        else:
            parser.add_argument(
                name,
                type=m["type"] or str,
                default=f.default,
                choices=m["choices"],
                metavar=m["metavar"],
                help=m["help"] if "default" in m["help"] else f"{m['help']} (default: {f.default})",
            )
    values = vars(parser.parse_args(argv))
    for f in fields(cls):
        if isinstance(f.default, tuple):
            values[f.name] = tuple(values[f.name])
    return parser, cls(**values)


def experiment_config(parser: Parser, args: CommonArgs, **fixed: Any) -> ExperimentConfig:
    """The validated config from the flags (exits 2 with one line on any mistake).

    ``fixed``: top-level fields the script sets itself (e.g. ``controller``).
    """
    check_out(parser, args.out)
    if args.executor == "ray" and not ray_available():
        parser.fail(f"--executor ray: Ray is not installed; {RAY_INSTALL_HINT}")
    if args.ray_address is not None and args.executor != "ray":
        parser.fail("--ray-address is for --executor ray")
    values: dict[str, Any] = {"cycles": args.cycles, "world": world_of(parser, args)}
    if getattr(args, "reward", None) is not None:
        values["reward"] = args.reward
    return config_of(parser, values | fixed, args.set)


def config_of(parser: Parser, values: dict[str, Any], overrides: Sequence[str]) -> ExperimentConfig:
    """The experiment's default configuration with ``values`` (keys of the stored form) and
    the ``--set`` ``overrides`` applied; exits 2 with one line on any mistake."""
    default = ExperimentConfig().to_dict()  # with today's value of every added key
    try:
        return ExperimentConfig.from_dict(default | values).with_overrides(overrides)
    except ConfigError as exc:
        parser.fail(str(exc))


def refuse_set(parser: Parser, args: BaseArgs, keys: Sequence[str], why: str) -> None:
    """Exit 2 with one line if a ``--set`` names one of ``keys`` (a key, or the top-level key
    of a section's field, ``network`` for ``network.eta_a``), which the script sets itself
    (``why`` says so). A malformed ``--set`` is left to :func:`config_of` to name."""
    for text in args.set:
        try:
            key = parse_assignment(text)[0]
        except ConfigError:
            continue
        if key in keys or key.split(".")[0] in keys:
            parser.fail(f"--set {text!r}: {why}")


def world_of(parser: Parser, args: BaseArgs) -> str:
    """The world ``--map`` or ``--world`` names (checked now: a .map is parsed in full), else
    the built-in office; exits 2 with one line on a bad one."""
    world = OFFICE
    if args.map is not None and args.world is not None:
        parser.fail("--map and --world: expected at most one of them")
    if args.map is not None:
        world = str(Path(args.map).expanduser().resolve())
        try:
            check_world(world)
        except ConfigError as exc:
            parser.fail(f"--map {args.map!r}: {exc}")
    if args.world is not None:
        world = args.world
        if not world.startswith(GENERATED):
            parser.fail(f"--world {world!r}: expected {GENERATED}SEED[:clutter=C]; a .map: --map")
        try:
            check_world(world)
        except ConfigError as exc:
            parser.fail(f"--world {world!r}: {exc}")
    return world


def check_out(parser: Parser, out: Path) -> None:
    """Exit 2 with one line unless ``out`` can be made (if missing) and written into; nothing
    is created here."""
    problem = folder_problem(out)
    if problem is not None:
        parser.fail(f"--out {str(out)!r} {problem}")


def executor(args: CommonArgs) -> Executor:
    """The executor the flags ask for (``--executor``, ``--workers``, ``--ray-address``,
    ``--checkpoint-every``, ``--resume``, ``--batch``)."""
    return make_executor(
        args.executor,
        workers=args.workers,
        ray_address=args.ray_address,
        checkpoint_every=args.checkpoint_every,
        resume=args.resume,
        batch=args.batch == "auto",
    )


def check_resume(prog: str, args: CommonArgs, jobs: Sequence[Job]) -> None:
    """With ``--resume``, refuse (one line, exit 2, nothing written) a checkpoint of the jobs
    that cannot be resumed from: truncated, tampered, from a newer format, another run's."""
    if not args.resume:
        return
    parser = Parser(prog=prog)
    bad = bad_checkpoints(jobs, args.out)
    if bad:
        more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
        parser.fail(f"--resume: {bad[0]}{more}; delete the file to run that run again")


class NullTracker:
    """Stands in for :class:`reproduce.tracking.Tracker` under ``--no-mlflow``: does nothing."""

    parent_run_id = None

    def __enter__(self) -> NullTracker:
        return self

    def __exit__(self, *exc: Any) -> None:
        return None

    def start(self, *args: Any, **kwargs: Any) -> None:
        return None

    def log_result(self, *args: Any, **kwargs: Any) -> None:
        return None

    def log_nested(self, *args: Any, **kwargs: Any) -> None:
        return None

    def log_summary(self, *args: Any, **kwargs: Any) -> None:
        return None

    def log_artifacts(self, *args: Any, **kwargs: Any) -> None:
        return None


def tracking_target(args: Any, prog: str) -> str | None:
    """The tracking URI, probed now (:func:`reproduce.tracking.probe`: a server must answer
    within seconds, a local store's folder must be writable), or None with ``--no-mlflow``.
    Exits 2 with one line naming the URI when the store cannot be used."""
    if args.no_mlflow:
        return None
    from .tracking import TrackingUnavailable, probe

    try:
        return probe()
    except TrackingUnavailable as exc:
        Parser(prog=prog).fail(
            f"{exc}; set MLFLOW_TRACKING_URI to a store that works, or use --no-mlflow"
        )


def open_tracker(args: Any, experiment: str, paper: str, prog: str | None = None) -> Any:
    """A :class:`reproduce.tracking.Tracker` (probed first, :func:`tracking_target`; its store
    and experiment opened now, so that an unusable store fails before any run), or a
    :class:`NullTracker` with ``--no-mlflow``."""
    uri = tracking_target(args, prog or f"{experiment}.py")
    if uri is None:
        return NullTracker()
    from .tracking import Tracker, experiment_name

    return Tracker(
        experiment_name(experiment, getattr(args, "experiment", None)),
        paper=paper,
        uri=uri,
        source=experiment,
        run_name=getattr(args, "run_name", None),
        announce=True,
    )


def args_dict(args: BaseArgs) -> dict[str, Any]:
    """The parsed flags as plain data (paths as strings, tuples as lists), for params and JSON."""
    out = {}
    for f in fields(args):
        v = getattr(args, f.name)
        out[f.name] = str(v) if isinstance(v, Path) else list(v) if isinstance(v, tuple) else v
    return out


def seeds(first: int, count: int) -> list[int]:
    return list(range(first, first + count))


__all__ = [
    "NullTracker",
    "Parser",
    "BaseArgs",
    "CommonArgs",
    "NEAT_INSTALL_HINT",
    "args_dict",
    "bounded_int",
    "check_out",
    "check_resume",
    "config_of",
    "executor",
    "experiment_config",
    "non_negative_int",
    "flag",
    "import_extra",
    "open_tracker",
    "parse_args",
    "positive_int",
    "refuse_set",
    "seeds",
    "tracking_target",
    "world_of",
    "write_json",
]
