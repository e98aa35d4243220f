"""Adaptation while it drives (the paper's Sect. 7): a sonar that breaks, a world that changes.

    python reproduce/adapt.py sonar     # 10 seeds x sonars 1, 2 dead from cycle 10000 of 20000
    python reproduce/adapt.py sonar --seeds 4 --cycles 4000 --out tmp
    python reproduce/adapt.py sonar --fault stuck --sonars 0,1,2,3
    python reproduce/adapt.py world     # 10 seeds: 20000 cycles in the office, 10000 in gen:1000
    python reproduce/adapt.py world --world-b gen:1003 --b-cycles 5000 --out tmp

``sonar``: each chosen sonar (observation order: 0 front-left 30°, 1 front 10°, 2 front -10°,
3 front-right -30°, 4 rear-right, 5 rear-left) fails from ``--fault-cycle`` on (``dead``: it
reads the maximum range; ``stuck``: it keeps its reading, or ``--stuck-at``), in runs seeded
SEED..SEED+SEEDS-1; each broken run is paired with its intact twin (the same seed and
config without the fault, the same run up to the failure). Per pair: the reward over the
last ``--late-cycles`` against the twin's, and against the broken run's own first
``--after-cycles`` after the failure (paired tests over the pairs).

``world``: a network trained ``--cycles`` cycles in ``--world-a``, then ``--b-cycles`` in
``--world-b`` in three arms: *continued* (the same network learning and growing on),
*frozen* (the same network with every adaptation off) and *fresh* (a new network started in
world B). Per seed: each arm's reward over cycles ``--b-skip``..``--b-cycles`` of B, the arms
compared by paired tests over the seeds.

Writes OUT/adapt_sonar.{json,png} or OUT/adapt_world.{json,png} (every per-seed value, the
tests, the targets met or not, and the reward curves: mean over seeds with a 95% band);
tracked in MLflow (experiment "adapt") unless --no-mlflow; resumable like every script
(runs stored in OUT/runs are reused). Runs of one config step together (``--batch auto``,
the scripts' default; the same numbers as ``--batch off``). See docs/reproduce.md.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from reproduce import cli
from reproduce.config import (
    GENERATED,
    NUM_SONARS,
    OFFICE,
    ConfigError,
    Continuation,
    ExperimentConfig,
    check_world,
)
from reproduce.curves import ALPHA, Curve, curve, describe_paired, paired
from reproduce.experiment import Plan, Report, reuse_line, run_script
from reproduce.parallel import Sweep
from reproduce.plots import mark_cycle, plot_curves
from reproduce.runner import CYCLE_COLUMNS, RunRecords, RunResult, table1_row
from sim import SensorFault

EXPERIMENT = "adapt"
COMMANDS = ("sonar", "world")
#: The broken-sonar target: the late reward at least this share of the intact twins'.
TWIN_SHARE = 0.9
ARMS = ("continued", "frozen", "fresh")
INTACT = "intact"
#: Flags that do not change what runs (left out of a rerun's command line).
_RUN_ONLY_FLAGS = (
    "out",
    "workers",
    "no_mlflow",
    "experiment",
    "run_name",
    "no_progress",
    "executor",
    "ray_address",
    "checkpoint_every",
    "resume",
    "dry_run",
    "batch",
)


def metres(text: str) -> float:
    """A distance flag (m): a finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not finite")
    return value


metres.__name__ = "metres"


@dataclass(frozen=True)
class SonarArgs(cli.CommonArgs):
    """Flags of ``adapt.py sonar`` (plus the common flags; ``--cycles`` is the run length)."""

    seeds: int = cli.flag(
        10, "seeds: each sonar's broken runs and the intact twins", cli.positive_int
    )
    sonars: str = cli.flag(
        "1,2", "the sonars that fail, in observation order (0-5), comma-separated", metavar="K,K"
    )
    fault: str = cli.flag("dead", "how a sonar fails", choices=("dead", "stuck"))
    stuck_at: float | None = cli.flag(
        None,
        "with --fault stuck: the reading it sticks at, m (default: its reading at the failure)",
        metres,
        metavar="M",
    )
    fault_cycle: int | None = cli.flag(
        None,
        "cycle from which the sonar fails (default: half the run, 10000 of 20000)",
        cli.non_negative_int,
    )
    after_cycles: int | None = cli.flag(
        None,
        "cycles right after the failure that the late reward is compared with (default: a "
        "tenth of the run, 2000 of 20000)",
        cli.positive_int,
    )
    late_cycles: int | None = cli.flag(
        None,
        "cycles at the end of the run whose reward is compared (default: the last quarter, "
        "5000 of 20000)",
        cli.positive_int,
    )


@dataclass(frozen=True)
class WorldArgs(cli.CommonArgs):
    """Flags of ``adapt.py world`` (plus the common flags; ``--cycles`` is phase A's length)."""

    seeds: int = cli.flag(10, "seeds: one network trained in world A per seed", cli.positive_int)
    world_a: str = cli.flag(
        OFFICE, "world A, where the network is trained: office, gen:SEED or a .map", metavar="SPEC"
    )
    world_b: str = cli.flag(
        "gen:1000",
        "world B, the one it changes to (default: the first validation world)",
        metavar="SPEC",
    )
    b_cycles: int | None = cli.flag(
        None, "cycles in world B (default: half of --cycles, 10000 of 20000)", cli.positive_int
    )
    b_skip: int | None = cli.flag(
        None,
        "cycles at the start of B left out of the comparison (default: a fifth of B, 2000 of "
        "10000)",
        cli.non_negative_int,
    )


# ---------------------------------------------------------------------- measures
def window_mean(reward: np.ndarray, lo: int, hi: int) -> float:
    """Mean reward of rows ``[lo, hi)`` (row t: control cycle t + 1)."""
    if not 0 <= lo < hi <= len(reward):
        raise ValueError(f"window [{lo}, {hi}) outside the {len(reward)} cycles of the run")
    return float(np.mean(reward[lo:hi]))


def same_until(a: RunRecords, b: RunRecords, cycle: int) -> bool:
    """Whether two runs' records are the same, bit for bit, in every column up to row
    ``cycle`` (exclusive) and in every network-size sample taken by then."""
    if a.start_pose.tobytes() != b.start_pose.tobytes():
        return False
    for k in CYCLE_COLUMNS:
        if a.cycle[k][:cycle].tobytes() != b.cycle[k][:cycle].tobytes():
            return False
    taken = a.size["size_cycle"] <= cycle
    return all(np.array_equal(a.size[k][taken], b.size[k][taken]) for k in a.size)


#: The record columns of what the robot did (its sonar readings left out: a broken sonar's
#: differ from its twin's by definition).
BEHAVIOUR_COLUMNS = tuple(k for k in CYCLE_COLUMNS if not k.startswith("sonar_"))


def differs_from(a: RunRecords, b: RunRecords, cycle: int) -> bool:
    """Whether two robots behaved differently (:data:`BEHAVIOUR_COLUMNS`) anywhere from row
    ``cycle`` on: a network without a connection from a broken sonar's inputs does not
    notice the failure."""
    return any(
        a.cycle[k][cycle:].tobytes() != b.cycle[k][cycle:].tobytes() for k in BEHAVIOUR_COLUMNS
    )


def sonar_pair(
    broken: RunResult, intact: RunResult, fault_cycle: int, after: int, late: int
) -> dict[str, Any]:
    """One broken run against its intact twin (the same seed): the late reward (the last
    ``late`` cycles) of both and their ratio (None when the twin's is not positive), the
    broken run's reward right after the failure (rows ``fault_cycle .. fault_cycle + after``)
    and the twin's there, the crashes from the failure on, and whether the pair is the same
    run before the failure (it must be) and differs after it."""
    if broken.seed != intact.seed:
        raise ValueError(f"broken seed {broken.seed} paired with intact seed {intact.seed}")
    rb, ri = broken.records.cycle["reward"], intact.records.cycle["reward"]
    n = len(rb)
    late_b, late_i = window_mean(rb, n - late, n), window_mean(ri, n - late, n)
    after_b = window_mean(rb, fault_cycle, fault_cycle + after)
    (fault,) = broken.config.env.faults
    return {
        "sonar": fault.sonar,
        "seed": broken.seed,
        "late_broken": late_b,
        "late_intact": late_i,
        "late_ratio": late_b / late_i if late_i > 0 else None,
        "after_broken": after_b,
        "after_intact": window_mean(ri, fault_cycle, fault_cycle + after),
        "gap": late_b - late_i,
        "recovery": late_b - after_b,
        "crashes_broken_from_fault": int(broken.records.cycle["crash"][fault_cycle:].sum()),
        "crashes_intact_from_fault": int(intact.records.cycle["crash"][fault_cycle:].sum()),
        "identical_before_fault": same_until(broken.records, intact.records, fault_cycle),
        "affected": differs_from(broken.records, intact.records, fault_cycle),
    }


def pair_runs(
    results: Sequence[RunResult], intact: ExperimentConfig, broken: Sequence[ExperimentConfig]
) -> list[tuple[RunResult, RunResult]]:
    """(broken run, its intact twin) for every broken config and seed, in config then seed
    order; the twin is the intact run of the same seed."""
    twins = {r.seed: r for r in results if r.config == intact}
    pairs = []
    for config in broken:
        for r in (r for r in results if r.config == config):
            if r.seed not in twins:
                raise ValueError(f"seed {r.seed}: a broken run without its intact twin")
            pairs.append((r, twins[r.seed]))
    return pairs


def world_seed(arms: Mapping[str, RunResult], trained: RunResult, skip: int) -> dict[str, Any]:
    """One seed of the world change: each arm's reward over rows ``skip..`` of world B (and
    before ``skip``), its crashes there, and the trained network's late reward in world A."""
    seeds = {r.seed for r in arms.values()} | {trained.seed}
    if len(seeds) != 1:
        raise ValueError(f"seeds {sorted(seeds)}: expected the arms of one seed")
    out: dict[str, Any] = {"seed": trained.seed}
    reward = {arm: r.records.cycle["reward"] for arm, r in arms.items()}
    out["reward"] = {arm: window_mean(x, skip, len(x)) for arm, x in reward.items()}
    out["reward_before_skip"] = (
        {arm: window_mean(x, 0, skip) for arm, x in reward.items()} if skip else None
    )
    out["crashes"] = {arm: int(r.records.cycle["crash"][skip:].sum()) for arm, r in arms.items()}
    out["late_reward_in_a"] = trained.table1["extra"]["reward_last_quarter"]
    return out


def _target(test: dict[str, Any]) -> dict[str, Any]:
    """A "higher, significantly" target from a paired test."""
    d, p = test["difference"], test["paired_p"]
    return {
        "difference": d,
        "paired_p": p,
        "met": bool(d is not None and d > 0 and p is not None and p < ALPHA),
    }


def _curves_doc(curves: Mapping[str, Curve], seeds: Mapping[str, Sequence[int]]) -> dict:
    """The curves as stored, each with the seeds of its ``per_seed`` rows."""
    return {label: c.to_dict() | {"seeds": list(seeds[label])} for label, c in curves.items()}


# ---------------------------------------------------------------------- sonar
def sonar_doc(
    configs: Mapping[str, ExperimentConfig],
    results: Sequence[RunResult],
    fault_cycle: int,
    after: int,
    late: int,
    args: SonarArgs,
) -> tuple[dict[str, Any], dict[str, Curve]]:
    """The broken-sonar document (see docs/reproduce.md) and its curves."""
    intact, *broken = configs.values()
    pairs = [
        sonar_pair(b, i, fault_cycle, after, late) for b, i in pair_runs(results, intact, broken)
    ]
    col = {k: [p[k] for p in pairs] for k in ("late_broken", "late_intact", "after_broken")}
    mean_b, mean_i = float(np.mean(col["late_broken"])), float(np.mean(col["late_intact"]))
    ratio = mean_b / mean_i if mean_i > 0 else None
    late_q = f"mean reward of the last {late} cycles"
    tests = {
        "gap": paired(col["late_broken"], col["late_intact"], "broken", INTACT, late_q),
        "recovery": paired(
            col["late_broken"],
            col["after_broken"],
            "broken, last cycles",
            "broken, right after the failure",
            f"mean reward of the last {late} cycles vs the first {after} after the failure",
        ),
    }
    by_label = {label: [r for r in results if r.config == c] for label, c in configs.items()}
    curves = {
        label: curve([r.records.cycle["reward"] for r in runs]) for label, runs in by_label.items()
    }
    n = len(results[0].records)
    doc = {
        "experiment": "sonar",
        "args": cli.args_dict(args),
        "seeds": sorted({p["seed"] for p in pairs}),
        "sonars": sorted({p["sonar"] for p in pairs}),
        "fault": {"kind": args.fault, "from_cycle": fault_cycle, "value_m": args.stuck_at},
        "windows": {"after": [fault_cycle, fault_cycle + after], "late": [n - late, n]},
        "pairs": pairs,
        "summary": {
            "pairs": len(pairs),
            "late_broken_mean": mean_b,
            "late_intact_mean": mean_i,
            "late_ratio_of_means": ratio,
            "pairs_at_least_share_of_twin": sum(
                p["late_broken"] >= TWIN_SHARE * p["late_intact"] for p in pairs
            ),
            "pairs_below_twin": sum(p["gap"] < 0 for p in pairs),
            "pairs_affected": sum(p["affected"] for p in pairs),
            "all_identical_before_fault": all(p["identical_before_fault"] for p in pairs),
        },
        "tests": tests,
        "targets": {
            "late_at_least_share_of_twin": {
                "share": TWIN_SHARE,
                "late_ratio_of_means": ratio,
                "met": bool(ratio is not None and ratio >= TWIN_SHARE),
            },
            "late_above_right_after_failure": _target(tests["recovery"]),
        },
        "alpha": ALPHA,
        "curves": _curves_doc(curves, {k: [r.seed for r in v] for k, v in by_label.items()}),
        "runs": {label: [table1_row(r) for r in runs] for label, runs in by_label.items()},
        "configs": {label: c.to_dict() for label, c in configs.items()},
        "config_hashes": {label: c.config_hash() for label, c in configs.items()},
    }
    return doc, curves


def _sonars(parser: cli.Parser, text: str) -> list[int]:
    try:
        sonars = [int(k) for k in text.split(",")]
    except ValueError:
        parser.fail(f"--sonars {text!r}: expected sonar indices 0-{NUM_SONARS - 1}, e.g. 1,2")
    bad = [k for k in sonars if not 0 <= k < NUM_SONARS]
    if bad:
        parser.fail(
            f"--sonars {text!r}: sonar {bad[0]} is not one of the robot's 0-{NUM_SONARS - 1} "
            "(observation order: 0-3 front-left to front-right, 4 rear-right, 5 rear-left)"
        )
    if len(set(sonars)) != len(sonars):
        parser.fail(f"--sonars {text!r}: expected each sonar once")
    return sonars


def sonar_windows(
    cycles: int, fault_cycle: int | None, after: int | None, late: int | None
) -> tuple[int, int, int]:
    """The fault cycle, the window right after the failure and the late window of a run of
    ``cycles``, each its flag's value or, when None, its default (half the run, a tenth, a
    quarter); ``ConfigError`` (one line naming the flag) when they do not fit the run."""
    fault_cycle = cycles // 2 if fault_cycle is None else fault_cycle
    after = max(1, cycles // 10) if after is None else after
    late = max(1, cycles // 4) if late is None else late
    if not 0 < fault_cycle < cycles:
        raise ConfigError(
            f"--fault-cycle {fault_cycle}: expected a cycle inside the run, 1..{cycles - 1}"
        )
    if fault_cycle + after > cycles:
        raise ConfigError(
            f"--after-cycles {after}: the window after the failure (from cycle {fault_cycle}) "
            f"ends beyond the run's {cycles} cycles"
        )
    if late > cycles - fault_cycle:
        raise ConfigError(
            f"--late-cycles {late}: expected at most the {cycles - fault_cycle} cycles after "
            f"the failure at cycle {fault_cycle}"
        )
    return fault_cycle, after, late


def sonar_configs(
    base: ExperimentConfig,
    sonars: Sequence[int],
    fault: str,
    fault_cycle: int,
    stuck_at: float | None = None,
) -> dict[str, ExperimentConfig]:
    """The intact config (``base``) and, for each sonar, ``base`` with that sonar failing from
    ``fault_cycle`` on, by label: ``intact``, ``sonar K dead from N``, ...; ``ValueError`` for
    a ``stuck_at`` the fault refuses."""
    configs = {INTACT: base}
    for k in sonars:
        sensor = SensorFault(k, fault, fault_cycle, stuck_at)  # type: ignore[arg-type]
        configs[f"sonar {k} {fault} from {fault_cycle}"] = base.replace(faults=(sensor,))
    return configs


def sonar_main(argv: Sequence[str]) -> dict[str, Any]:
    prog = "adapt.py sonar"
    parser, args = cli.parse_args(SonarArgs, argv, prog, __doc__)
    cli.refuse_set(
        parser, args, ("faults",), "adapt.py sonar sets the faults itself (--sonars, --fault)"
    )
    base = cli.experiment_config(parser, args, controller="growsnn")
    cycles = base.cycles
    sonars = _sonars(parser, args.sonars)
    try:
        fault_cycle, after, late = sonar_windows(
            cycles, args.fault_cycle, args.after_cycles, args.late_cycles
        )
    except ConfigError as exc:
        parser.fail(str(exc))
    if args.stuck_at is not None and args.fault != "stuck":
        parser.fail("--stuck-at: only with --fault stuck")
    try:
        configs = sonar_configs(base, sonars, args.fault, fault_cycle, args.stuck_at)
    except ValueError as exc:
        parser.fail(f"--stuck-at {args.stuck_at}: {exc}")
    seeds = cli.seeds(args.seed, args.seeds)
    plan = Plan.of_variants(
        EXPERIMENT,
        "Sect. 7 (a broken sonar)",
        args.run_name or f"adapt-sonar-{args.seeds}seeds-{cycles}",
        configs,
        seeds,
        {"command": "sonar", **cli.args_dict(args)},
        {"adapt": "sonar"},
        parent_tags={"adapt": "sonar"},
    )
    png, js = args.out / "adapt_sonar.png", args.out / "adapt_sonar.json"

    def build(sweep: Sweep) -> Report:
        doc, curves = sonar_doc(configs, sweep.results, fault_cycle, after, late, args)
        s = doc["summary"]
        title = (
            f"Sonar{'s' * (len(sonars) > 1)} {args.sonars} {args.fault} from cycle "
            f"{fault_cycle}: late reward {s['late_broken_mean']:.3f} broken vs "
            f"{s['late_intact_mean']:.3f} intact ({len(doc['pairs'])} pairs)"
        )
        mark_cycle(plot_curves(curves, title), fault_cycle, "failure", png)
        summary = {f"summary.{k}": None if v is None else float(v) for k, v in s.items()}
        return Report(summary | _test_metrics(doc), doc, js, artifacts=[png, js])

    def row(p: Mapping[str, Any]) -> str:
        return (
            f"  sonar {p['sonar']} seed {p['seed']}: late {p['late_broken']:+.3f} vs twin "
            f"{p['late_intact']:+.3f}, right after the failure {p['after_broken']:+.3f}"
            f"{'' if p['affected'] else ' (unaffected)'}"
        )

    pairs = len(sonars) * args.seeds
    head = f"adapt.py sonar: {pairs} pairs ({args.seeds} seeds x sonars {args.sonars})"
    return _run_and_print(plan, args, build, head, "pairs", row)


# ---------------------------------------------------------------------- world
def world_doc(
    trained: ExperimentConfig,
    arms: Mapping[str, ExperimentConfig],
    results: Sequence[RunResult],
    skip: int,
    args: WorldArgs,
) -> tuple[dict[str, Any], dict[str, Curve]]:
    """The world-change document (see docs/reproduce.md) and its curves (world B)."""
    runs = {
        c.config_hash(): {r.seed: r for r in results if r.config == c}
        for c in (trained, *arms.values())
    }
    a = runs[trained.config_hash()]
    seeds = sorted(a)
    per_seed = [
        world_seed({arm: runs[c.config_hash()][s] for arm, c in arms.items()}, a[s], skip)
        for s in seeds
    ]
    reward = {arm: [p["reward"][arm] for p in per_seed] for arm in arms}
    q = f"mean reward over cycles {skip}..{arms['fresh'].cycles} in world B"
    tests = {
        f"{x}_vs_{y}": paired(reward[x], reward[y], x, y, q)
        for x, y in (("continued", "frozen"), ("continued", "fresh"), ("frozen", "fresh"))
    }
    curves = {
        arm: curve([runs[c.config_hash()][s].records.cycle["reward"] for s in seeds])
        for arm, c in arms.items()
    }
    doc = {
        "experiment": "world",
        "args": cli.args_dict(args),
        "seeds": seeds,
        "worlds": {"a": trained.env.world, "b": arms["fresh"].env.world},
        "cycles": {"a": trained.cycles, "b": arms["fresh"].cycles},
        "window": [skip, arms["fresh"].cycles],
        "per_seed": per_seed,
        "summary": {
            "reward_mean": {arm: float(np.mean(v)) for arm, v in reward.items()},
            "crashes_mean": {
                arm: float(np.mean([p["crashes"][arm] for p in per_seed])) for arm in arms
            },
            "late_reward_in_a_mean": float(np.mean([p["late_reward_in_a"] for p in per_seed])),
        },
        "tests": tests,
        "targets": {
            "continued_above_frozen": _target(tests["continued_vs_frozen"]),
            "continued_above_fresh": _target(tests["continued_vs_fresh"]),
        },
        "alpha": ALPHA,
        "curves": _curves_doc(curves, dict.fromkeys(arms, seeds)),
        "runs": {
            "trained in A": [table1_row(a[s]) for s in seeds],
            **{
                arm: [table1_row(runs[c.config_hash()][s]) for s in seeds]
                for arm, c in arms.items()
            },
        },
        "configs": {"trained in A": trained.to_dict()}
        | {arm: c.to_dict() for arm, c in arms.items()},
        "config_hashes": {"trained in A": trained.config_hash()}
        | {arm: c.config_hash() for arm, c in arms.items()},
    }
    return doc, curves


def world_flag(parser: cli.Parser, flag: str, text: str) -> str:
    """The world a flag names: office, a generated office or a .map path (made absolute),
    loaded now (exit 2 with one line if it cannot be)."""
    if text == OFFICE or text.startswith(GENERATED):
        world = text
    elif text.lower().endswith(".map"):
        world = str(Path(text).expanduser().resolve())
    else:
        parser.fail(
            f"{flag} {text!r}: expected {OFFICE}, {GENERATED}SEED[:clutter=C] or a .map file"
        )
    try:
        check_world(world)
    except ConfigError as exc:
        parser.fail(f"{flag} {text!r}: {exc}")
    return world


def world_windows(cycles: int, b_cycles: int | None, b_skip: int | None) -> tuple[int, int]:
    """The cycles in world B and those left out at its start, after a phase A of ``cycles``:
    each its flag's value or, when None, its default (half of A, a fifth of B);
    ``ConfigError`` (one line naming the flag) when nothing of B would be compared."""
    b_cycles = max(1, cycles // 2) if b_cycles is None else b_cycles
    skip = b_cycles // 5 if b_skip is None else b_skip
    if skip >= b_cycles:
        raise ConfigError(f"--b-skip {skip}: expected fewer than the {b_cycles} cycles in world B")
    return b_cycles, skip


def world_configs(
    base: ExperimentConfig, world_a: str, world_b: str, b_cycles: int
) -> tuple[ExperimentConfig, dict[str, ExperimentConfig]]:
    """The run trained in world A (``base`` there) and the three arms in world B, by name
    (:data:`ARMS`): the trained network learning on, frozen, and a fresh network."""
    trained = base.replace(world=world_a)
    b = trained.replace(cycles=b_cycles, world=world_b)
    arms = {
        "continued": b.replace(continues=Continuation(trained)),
        "frozen": b.replace(continues=Continuation(trained, learning=False)),
        "fresh": b,
    }
    return trained, arms


def world_main(argv: Sequence[str]) -> dict[str, Any]:
    prog = "adapt.py world"
    parser, args = cli.parse_args(WorldArgs, argv, prog, __doc__)
    if args.map is not None or args.world is not None:
        parser.fail(
            f"{'--map' if args.map else '--world'}: adapt.py world takes --world-a and --world-b"
        )
    cli.refuse_set(
        parser, args, ("world", "continues"), "adapt.py world sets it itself (--world-a, --world-b)"
    )
    world_a = world_flag(parser, "--world-a", args.world_a)
    world_b = world_flag(parser, "--world-b", args.world_b)
    base = cli.experiment_config(parser, args, controller="growsnn")
    try:
        b_cycles, skip = world_windows(base.cycles, args.b_cycles, args.b_skip)
    except ConfigError as exc:
        parser.fail(str(exc))
    trained, arms = world_configs(base, world_a, world_b, b_cycles)
    seeds = cli.seeds(args.seed, args.seeds)
    labels = {trained.config_hash(): "trained in A"} | {
        c.config_hash(): arm for arm, c in arms.items()
    }
    plan = Plan(
        EXPERIMENT,
        "Sect. 7 (a world that changes)",
        args.run_name or f"adapt-world-{args.seeds}seeds-{base.cycles}+{b_cycles}",
        base=trained,
        jobs=[(c, s) for c in (trained, *arms.values()) for s in seeds],
        params={"command": "world", **cli.args_dict(args)},
        tags_of=lambda r: {
            "variant": labels[r.config.config_hash()],
            "adapt": "world",
            "phase": "A" if r.config == trained else "B",
        },
        parent_tags={"adapt": "world"},
        label_of=lambda c: labels[c.config_hash()],
    )
    png, js = args.out / "adapt_world.png", args.out / "adapt_world.json"

    def build(sweep: Sweep) -> Report:
        doc, curves = world_doc(trained, arms, sweep.results, skip, args)
        means = doc["summary"]["reward_mean"]
        title = (
            f"{world_a} ({base.cycles} cycles) then {world_b}: "
            + ", ".join(f"{arm} {means[arm]:.3f}" for arm in ARMS)
            + f" (cycles {skip}..{b_cycles} of B, {len(doc['seeds'])} seeds)"
        )
        fig = plot_curves(curves, title)
        if skip:
            mark_cycle(fig, skip, "compared from here")
        fig.axes[0].set_xlabel("control cycle in world B")
        fig.savefig(png, dpi=120, bbox_inches="tight")
        summary: dict[str, float | None] = {f"reward.{k}.mean": v for k, v in means.items()}
        summary |= {f"crashes.{k}.mean": v for k, v in doc["summary"]["crashes_mean"].items()}
        return Report(summary | _test_metrics(doc), doc, js, artifacts=[png, js])

    def row(p: Mapping[str, Any]) -> str:
        arms = (f"{arm} {p['reward'][arm]:+.3f} ({p['crashes'][arm]} crashes)" for arm in ARMS)
        return f"  seed {p['seed']}: " + ", ".join(arms)

    head = (
        f"adapt.py world: {args.seeds} seeds, {base.cycles} cycles in {world_a}, "
        f"{b_cycles} in {world_b}"
    )
    return _run_and_print(plan, args, build, head, "per_seed", row)


def _test_metrics(doc: Mapping[str, Any]) -> dict[str, float | None]:
    """The parent run's metrics of the tests (``<test>.difference``, ``<test>.paired_p``) and
    how many targets are met (``targets_met``)."""
    out: dict[str, float | None] = {}
    for name, test in doc["tests"].items():
        out[f"{name}.difference"] = test["difference"]
        out[f"{name}.paired_p"] = test["paired_p"]
    out["targets_met"] = sum(t["met"] for t in doc["targets"].values())
    return out


def _run_and_print(
    plan: Plan,
    args: Any,
    build: Callable[[Sweep], Report],
    head: str,
    items: str,
    row: Callable[[Mapping[str, Any]], str],
) -> dict[str, Any]:
    """Run a command's plan (:func:`reproduce.experiment.run_script`) and print what it
    found: a head line, the reuse line, ``row`` of each of the document's ``items`` (pairs or
    seeds), the tests, the targets met or not, and the files written. Returns the document."""
    done = run_script(plan, args, build)
    doc = done.report.doc
    assert doc is not None
    print(head)
    print(reuse_line(done.sweep, args.out))
    print("\n".join(row(p) for p in doc[items]))
    for test in doc["tests"].values():
        print(describe_paired(test))
    met = [name for name, t in doc["targets"].items() if t["met"]]
    missed = [name for name, t in doc["targets"].items() if not t["met"]]
    print(f"targets met: {', '.join(met) or 'none'}; not met: {', '.join(missed) or 'none'}")
    print(f"wrote {', '.join(str(p) for p in done.report.artifacts)}")
    return doc


# ---------------------------------------------------------------------- regression
def regression_differences(doc: Mapping[str, Any], reference: Mapping[str, Any]) -> list[str]:
    """How ``doc``, a rerun of some of ``reference``'s seeds (the same command otherwise),
    differs from the stored ``reference``: one line per difference, none when every
    configuration and every per-seed value of ``doc`` (each pair or seed, each run's Table 1
    values, each seed's curve) equals the reference's exactly. When the seeds are the
    reference's own, the summary, tests and targets must be equal too."""
    out: list[str] = []
    for key in ("experiment", "configs", "config_hashes", "alpha"):
        if doc.get(key) != reference.get(key):
            out.append(f"{key}: {doc.get(key)!r} != stored {reference.get(key)!r}")
    if out:
        return out
    for key in ("fault", "windows", "worlds", "cycles", "window"):
        if doc.get(key) != reference.get(key):
            out.append(f"{key}: {doc.get(key)!r} != stored {reference.get(key)!r}")
    missing = set(doc["seeds"]) - set(reference["seeds"])
    if missing:
        return [*out, f"seeds {sorted(missing)}: not in the stored reference"]
    rows = "pairs" if doc["experiment"] == "sonar" else "per_seed"

    def ident(row: Mapping[str, Any]) -> tuple:
        return (row.get("sonar"), row["seed"])

    stored = {ident(r): r for r in reference[rows]}
    for row in doc[rows]:
        if row != stored.get(ident(row)):
            out.append(f"{rows} {ident(row)}: {row!r} != stored {stored.get(ident(row))!r}")
    for label, runs in doc["runs"].items():
        by_seed = {r["seed"]: r for r in reference["runs"].get(label, [])}
        out += [
            f"runs[{label!r}] seed {r['seed']}: Table 1 values differ"
            for r in runs
            if r != by_seed.get(r["seed"])
        ]
    for label, c in doc["curves"].items():
        ref = reference["curves"].get(label, {})
        by_seed = dict(zip(ref.get("seeds", []), ref.get("per_seed", []), strict=True))
        if c["cycles"] != ref.get("cycles"):
            out.append(f"curves[{label!r}]: sampled at other cycles")
            continue
        out += [
            f"curves[{label!r}] seed {s}: the smoothed reward differs"
            for s, values in zip(c["seeds"], c["per_seed"], strict=True)
            if values != by_seed.get(s)
        ]
    if doc["seeds"] == reference["seeds"]:
        for key in ("summary", "tests", "targets"):
            if doc[key] != reference[key]:
                out.append(f"{key}: {doc[key]!r} != stored {reference[key]!r}")
    return out


def rerun_argv(reference: Mapping[str, Any], seeds: int, out: str | Path) -> list[str]:
    """The command line (after ``adapt.py``) that reruns the first ``seeds`` seeds of a
    stored document into ``out``, without tracking: its logged flags, all but those that do
    not change what runs."""
    argv = [reference["experiment"]]
    for key, value in reference["args"].items():
        if key in _RUN_ONLY_FLAGS or key == "seeds" or value is None or value is False:
            continue
        flag = "--" + key.replace("_", "-")
        if value is True:
            argv.append(flag)
        elif isinstance(value, list):
            argv += [flag, *map(str, value)] if value else []
        else:
            argv += [flag, str(value)]
    return [*argv, "--seeds", str(seeds), "--out", str(out), "--no-mlflow", "--no-progress"]


# ---------------------------------------------------------------------- main
def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("-h", "--help"):
        print(__doc__)
        raise SystemExit(0)
    if not argv or argv[0] not in COMMANDS:
        got = f"{argv[0]!r}" if argv else "none"
        cli.Parser(prog="adapt.py").fail(
            f"expected a command, sonar or world, first (got {got}); adapt.py --help"
        )
    command, rest = argv[0], argv[1:]
    return sonar_main(rest) if command == "sonar" else world_main(rest)


__all__ = [
    "ALPHA",
    "ARMS",
    "SonarArgs",
    "TWIN_SHARE",
    "WorldArgs",
    "differs_from",
    "main",
    "pair_runs",
    "regression_differences",
    "rerun_argv",
    "same_until",
    "sonar_configs",
    "sonar_doc",
    "sonar_pair",
    "sonar_windows",
    "window_mean",
    "world_configs",
    "world_doc",
    "world_flag",
    "world_seed",
    "world_windows",
]


if __name__ == "__main__":
    main()
