"""The targets of the robot experiment, judged on seeds and worlds that never chose anything.

    python reproduce/targets.py                                   # every part at its full size
    python reproduce/targets.py --set network.eta_a=0.03 --out out/candidate
    python reproduce/targets.py --parts office,growth --office-seeds 10 --cycles 5000 --out tmp
    python reproduce/targets.py --office-seeds 4 --amroffice-seeds 4 --worlds 2 --world-seeds 2 \\
        --sonar-seeds 2 --world-change-seeds 2 --fig-seeds 2 --cycles 3000 --out tmp

Runs the growing controller with the robot experiment's configuration (today's defaults, or
them with the ``--set`` overrides: a candidate set of constants) in every part that
``--parts`` selects (default: all), and reports each target met or not, with its figures.
Each part's size is a flag whose default is the size the target is stated for; every run is
``--cycles`` long (20000):

* ``office``, the built-in office, ``--office-seeds`` 50: Table 1's nine row averages in the
  paper's min-max bands (9 of 9); at most 6 crashes per run (the paper's average is 4.5); the
  reward of the last quarter above the first's in at least 70 % of runs, and the crashes per
  1000 cycles lower in the last quarter than in the first in at least 70 % (table1.py's
  learning counts).
* ``amroffice``, the paper's Fig. 4 world, ``--amroffice-seeds`` 50: 9 of 9 rows in band, at
  most 13 crashes per run. The map is ``--amroffice PATH``, by default
  ``maps/AMROffice.map`` in the shared data folder (``GROWSNN_SHARED``, else ``shared``
  beside the repository, where the tests find it); the robot starts at the map's Dock cairn,
  as ``table1.py --map`` places it (sim.mapfile). Without the map at its default place the
  part is reported as not run (map missing).
* ``worlds``, the validation worlds ``gen:1000`` .. (``--worlds`` 20) x ``--world-seeds`` 3:
  the row averages over all their runs 9 of 9 in band, at most 13 crashes per run.
* ``sonar``, ``adapt.py sonar`` at its defaults (``--sonar-seeds`` 10 x sonars 1 and 2 dead
  from half-way: 20 pairs with intact twins): the late reward (last quarter) at least 90 % of
  the twins' (ratio of the means), and above the broken runs' first tenth after the failure
  (paired t-test, p < 0.05).
* ``world_change``, ``adapt.py world`` at its defaults (``--world-change-seeds`` 10: the
  office, then half as many cycles in ``gen:1000``): over cycles 2000..10000 of world B the
  network that learns on earns more than the frozen one and than a fresh one (paired,
  p < 0.05 each).
* ``growth``, the office part's runs (run for it if ``office`` is not selected): at least 3
  hidden neurons per network on average, learned inhibitory axons in at least 20 % of runs.
* ``fig5`` and ``fig6``, fig5.py and fig6.py at ``--fig-seeds`` 10: each holds as
  :func:`reproduce.figures.figure_holds` judges it (those scripts print it too): Run 3 /
  local inhibition ends with the highest mean late reward, significantly (Welch, p < 0.05).
  Fig. 6's strong form: no run without local inhibition has a *sustained positive phase*,
  1000 consecutive cycles in which the reward smoothed over 200 cycles is above 0.1
  (:func:`reproduce.curves.longest_positive_phase`).

Held out by construction: the seeds are ``--seed`` .. ``--seed`` + N - 1 for each part's N,
refused (one line, exit 2) unless all lie in 0..99 (``search.HELD_OUT_SEEDS``, which the
search refuses); the worlds are the office, AMROffice and ``sim.validation_worlds(N)``, which
names validation worlds only; ``--map``, ``--world`` and ``--set`` of a world, start pose,
fault, continuation, reward, controller or local inhibition are refused.

The parts share their runs where they are the same runs (the office's seeds are the sonar
twins, world A, Fig. 5's Run 3 and Fig. 6's local inhibition): each (config, seed) runs once,
stored in OUT/runs and reused from there by any script with the same configuration. Writes
OUT/targets.json and OUT/targets.md; tracked in MLflow (experiment "targets") unless
--no-mlflow. See docs/reproduce.md.
"""

from __future__ import annotations

import operator
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, TypeVar

from reproduce import adapt, cli, fig5, fig6, paper, table1
from reproduce.config import OFFICE, ConfigError, ExperimentConfig, check_world
from reproduce.curves import (
    ALPHA,
    POSITIVE_LEVEL,
    SMOOTH_WINDOW,
    SUSTAINED_PHASE_CYCLES,
    describe_paired,
    describe_test,
    longest_positive_phase,
)
from reproduce.experiment import Plan, Report, reuse_line, run_script
from reproduce.figures import evaluate_figure, figure_holds
from reproduce.parallel import Sweep
from reproduce.runner import TABLE1_ROWS, RunResult, table1_row
from reproduce.search import HELD_OUT_SEEDS
from sim import VALIDATION_WORLDS, load_map, resolve_world, validation_worlds

PROG = "targets.py"
PARTS = ("office", "amroffice", "worlds", "sonar", "world_change", "growth", "fig5", "fig6")
#: The size each target is stated for, by the flag that sets it (also its default).
TARGET_SIZES = {
    "office_seeds": 50,
    "amroffice_seeds": 50,
    "worlds": 20,
    "world_seeds": 3,
    "sonar_seeds": 10,
    "world_change_seeds": 10,
    "fig_seeds": 10,
}
#: The flags that size each part.
PART_SIZES = {
    "office": ("office_seeds",),
    "amroffice": ("amroffice_seeds",),
    "worlds": ("worlds", "world_seeds"),
    "sonar": ("sonar_seeds",),
    "world_change": ("world_change_seeds",),
    "growth": ("office_seeds",),
    "fig5": ("fig_seeds",),
    "fig6": ("fig_seeds",),
}
#: The broken sonars (adapt.py sonar's default: the two front ones).
SONARS = (1, 2)
#: The targets' thresholds.
OFFICE_CRASHES = 6.0
CRASHES = paper.TABLE1["crashes"][1]  # 13, the top of the paper's band
SHARE_OF_RUNS = 0.7
HIDDEN_NEURONS = 3.0
LEARNED_INHIBITION_SHARE = 0.2
#: ``--set`` keys the parts set themselves.
FIXED_KEYS = (
    "world",
    "start_pose",
    "faults",
    "continues",
    "controller",
    "reward",
    "network.local_inhibition",
)
#: Every target: name -> (part, what it asks).
TARGETS: dict[str, tuple[str, str]] = {
    "office.rows_in_band": ("office", "Table 1: all 9 row averages in the paper's bands"),
    "office.crashes": ("office", f"at most {OFFICE_CRASHES:g} crashes per run"),
    "office.reward_rose": (
        "office",
        f"reward of the last quarter above the first's in at least {SHARE_OF_RUNS:.0%} of runs",
    ),
    "office.crash_rate_fell": (
        "office",
        f"crash rate of the last quarter below the first's in at least {SHARE_OF_RUNS:.0%} of runs",
    ),
    "amroffice.rows_in_band": ("amroffice", "Table 1: all 9 row averages in the paper's bands"),
    "amroffice.crashes": ("amroffice", f"at most {CRASHES:g} crashes per run"),
    "worlds.rows_in_band": (
        "worlds",
        "Table 1: all 9 row averages over every world's runs in the paper's bands",
    ),
    "worlds.crashes": ("worlds", f"at most {CRASHES:g} crashes per run"),
    "sonar.late_share_of_twin": (
        "sonar",
        f"late reward at least {adapt.TWIN_SHARE:.0%} of the intact twins' (ratio of the means)",
    ),
    "sonar.late_above_after_failure": (
        "sonar",
        f"late reward above the first cycles after the failure (paired, p < {ALPHA})",
    ),
    "world_change.continued_above_frozen": (
        "world_change",
        f"learning on earns more in world B than the frozen network (paired, p < {ALPHA})",
    ),
    "world_change.continued_above_fresh": (
        "world_change",
        f"learning on earns more in world B than a fresh network (paired, p < {ALPHA})",
    ),
    "growth.hidden_neurons": (
        "growth",
        f"at least {HIDDEN_NEURONS:g} hidden neurons per network on average",
    ),
    "growth.learned_inhibition": (
        "growth",
        f"learned inhibitory axons in at least {LEARNED_INHIBITION_SHARE:.0%} of runs",
    ),
    "fig5.holds": (
        "fig5",
        f"Run 3 ends highest, significantly above Run 1 (Welch, p < {ALPHA})",
    ),
    "fig6.holds": (
        "fig6",
        f"local inhibition ends higher than none, significantly (Welch, p < {ALPHA})",
    ),
    "fig6.strong_form": (
        "fig6",
        "no run without local inhibition has a sustained positive phase (smoothed reward "
        f"> {POSITIVE_LEVEL} for {SUSTAINED_PHASE_CYCLES} cycles)",
    ),
}
A = TypeVar("A", bound=cli.CommonArgs)
RELATIONS: dict[str, Callable[[Any, Any], bool]] = {
    ">=": operator.ge,
    "<=": operator.le,
    ">": operator.gt,
    "<": operator.lt,
}


def shared_amroffice() -> Path:
    """Where AMROffice.map is looked for by default: ``maps/`` in the shared data folder
    (``GROWSNN_SHARED``, else ``shared`` beside the repository). It is GPL data, never copied
    into the repository."""
    root = os.environ.get("GROWSNN_SHARED")
    base = Path(root) if root else Path(__file__).resolve().parents[2] / "shared"
    return base / "maps" / "AMROffice.map"


@dataclass(frozen=True)
class Args(cli.CommonArgs):
    """Flags of this script (plus the common flags; ``--map``/``--world`` do not apply)."""

    parts: str = cli.flag(
        ",".join(PARTS),
        f"the parts to run, comma-separated, of {', '.join(PARTS)} (default: all)",
        metavar="PART,PART",
    )
    office_seeds: int = cli.flag(
        TARGET_SIZES["office_seeds"],
        "runs in the built-in office (the growth part's too)",
        cli.positive_int,
    )
    amroffice_seeds: int = cli.flag(
        TARGET_SIZES["amroffice_seeds"], "runs in AMROffice", cli.positive_int
    )
    amroffice: str | None = cli.flag(
        None,
        "AMROffice.map (default: maps/AMROffice.map in GROWSNN_SHARED, else in shared beside "
        "the repository)",
        metavar="PATH",
    )
    worlds: int = cli.flag(
        TARGET_SIZES["worlds"], "validation worlds gen:1000.. of the worlds part", cli.positive_int
    )
    world_seeds: int = cli.flag(
        TARGET_SIZES["world_seeds"], "runs in each validation world", cli.positive_int
    )
    sonar_seeds: int = cli.flag(
        TARGET_SIZES["sonar_seeds"],
        "seeds of the broken-sonar pairs (x sonars 1, 2)",
        cli.positive_int,
    )
    world_change_seeds: int = cli.flag(
        TARGET_SIZES["world_change_seeds"], "seeds of the world change", cli.positive_int
    )
    fig_seeds: int = cli.flag(
        TARGET_SIZES["fig_seeds"], "seeds per curve of Figs. 5 and 6", cli.positive_int
    )


@dataclass(frozen=True)
class Part:
    """What one part runs: each of its configs (by label) on each of its seeds."""

    name: str
    configs: Mapping[str, ExperimentConfig]
    seeds: Sequence[int]
    prefix: str = ""
    """How the plan names its configs: ``prefix: label`` (none: the label alone)."""

    def jobs(self) -> list[tuple[ExperimentConfig, int]]:
        return [(c, s) for c in self.configs.values() for s in self.seeds]

    def roles(self) -> list[tuple[ExperimentConfig, str]]:
        return [(c, f"{self.prefix}: {k}" if self.prefix else k) for k, c in self.configs.items()]


# ---------------------------------------------------------------------- judging
def condition(key: str, quantity: str, value: Any, relation: str, threshold: float) -> dict:
    """One thing a target asks: ``value`` (None: not defined) ``relation`` ``threshold``."""
    return {
        "key": key,
        "quantity": quantity,
        "value": value,
        "relation": relation,
        "threshold": threshold,
    }


def holds(c: Mapping[str, Any]) -> bool:
    """Whether a condition is met (never with an undefined value)."""
    return c["value"] is not None and RELATIONS[c["relation"]](c["value"], c["threshold"])


def paired_higher(test: Mapping[str, Any]) -> list[dict]:
    """A "higher, significantly" target from a paired test (reproduce.curves.paired): the
    mean difference positive and the paired t-test's p below ALPHA."""
    a, b = test["groups"]
    return [
        condition("difference", f"mean difference ({a} - {b})", test["difference"], ">", 0.0),
        condition("paired_p", "paired t-test p", test["paired_p"], "<", ALPHA),
    ]


def rows_condition(doc: Mapping[str, Any]) -> dict:
    ok = sum(v is True for v in doc["in_paper_range"].values())
    return condition(
        "rows_in_band", "row averages in the paper's bands", ok, ">=", len(paper.TABLE1)
    )


def crashes_condition(doc: Mapping[str, Any], most: float) -> dict:
    avg = doc["rows"]["crashes"]["avg"]
    return condition("crashes", "crashes per run", avg, "<=", most)


def share_condition(what: str, count: int, runs: int, least: float) -> dict:
    """At least a share ``least`` of the ``runs`` did ``what`` (``count`` of them did)."""
    quantity = f"share of runs {what} ({count} of {runs})"
    return condition("fraction", quantity, count / runs, ">=", least)


# ---------------------------------------------------------------------- the parts
@dataclass(frozen=True)
class Setting:
    """What a part's evaluation needs besides its runs: the flags and the windows of the
    adaptation parts (``adapt.sonar_windows``, ``adapt.world_windows``)."""

    args: Args
    windows: Mapping[str, int]

    def adapt_args(self, cls: type[A], **values: Any) -> A:
        """The ``adapt.py`` flags that give the same runs as this part (its documents log
        them): the common flags as given here, the part's own as ``values``."""
        return cls(**{f.name: getattr(self.args, f.name) for f in fields(cli.CommonArgs)}, **values)


Section = tuple[dict[str, Any], dict[str, list[dict]]]
"""A part's section of the document and the conditions of each of its targets."""


def by_label(part: Part, results: Sequence[RunResult]) -> dict[str, list[RunResult]]:
    """A part's runs by the label of their config, in seed order."""
    return {label: [r for r in results if r.config == c] for label, c in part.configs.items()}


def table_part(part: Part, results: Sequence[RunResult]) -> dict[str, Any]:
    """A part of Table 1 runs (office, AMROffice, the validation worlds): the nine rows over
    all its runs (``table1.py``'s summaries) and each run's values."""
    rows = table1.summarise(results, TABLE1_ROWS)
    return {
        "rows": rows,
        "in_paper_range": table1.in_range(rows),
        "extra_rows": table1.summarise(results, table1.EXTRA_ROWS),
        "learning": table1.learning_summary(results),
        "runs": [table1_row(r) | {"world": r.config.env.world} for r in results],
        "baselines": {},
        "config_hashes": {label: c.config_hash() for label, c in part.configs.items()},
    }


def office_part(part: Part, results: Sequence[RunResult], setting: Setting) -> Section:
    doc = table_part(part, results)
    learn = doc["learning"]
    n = learn["runs"]
    return doc, {
        "office.rows_in_band": [rows_condition(doc)],
        "office.crashes": [crashes_condition(doc, OFFICE_CRASHES)],
        "office.reward_rose": [
            share_condition("whose reward rose", learn["reward_improved"], n, SHARE_OF_RUNS)
        ],
        "office.crash_rate_fell": [
            share_condition("whose crash rate fell", learn["crash_rate_fell"], n, SHARE_OF_RUNS)
        ],
    }


def amroffice_part(part: Part, results: Sequence[RunResult], setting: Setting) -> Section:
    doc = table_part(part, results)
    (config,) = part.configs.values()
    docks = [c for c in load_map(config.env.world).cairns if c.kind == "Dock"]
    doc["map"] = config.env.world
    doc["start_pose"] = list(resolve_world(config.env.world).start_pose)
    doc["dock_mm_deg"] = [docks[0].x, docks[0].y, docks[0].theta_deg] if docks else None
    return doc, {
        "amroffice.rows_in_band": [rows_condition(doc)],
        "amroffice.crashes": [crashes_condition(doc, CRASHES)],
    }


def worlds_part(part: Part, results: Sequence[RunResult], setting: Setting) -> Section:
    doc = table_part(part, results)
    doc["worlds"] = list(part.configs)
    doc["per_world"] = {
        w: table1.summarise(runs, ("average_reward", "crashes"))
        for w, runs in by_label(part, results).items()
    }
    return doc, {
        "worlds.rows_in_band": [rows_condition(doc)],
        "worlds.crashes": [crashes_condition(doc, CRASHES)],
    }


def sonar_part(part: Part, results: Sequence[RunResult], setting: Setting) -> Section:
    """``adapt.py sonar``'s document of these runs, and its two targets."""
    w = setting.windows
    flags = setting.adapt_args(adapt.SonarArgs, seeds=setting.args.sonar_seeds)
    doc, _ = adapt.sonar_doc(part.configs, results, w["fault_cycle"], w["after"], w["late"], flags)
    ratio = doc["summary"]["late_ratio_of_means"]
    quantity = "late reward broken / intact (ratio of the means)"
    return doc, {
        "sonar.late_share_of_twin": [condition("ratio", quantity, ratio, ">=", adapt.TWIN_SHARE)],
        "sonar.late_above_after_failure": paired_higher(doc["tests"]["recovery"]),
    }


def world_change_part(part: Part, results: Sequence[RunResult], setting: Setting) -> Section:
    """``adapt.py world``'s document of these runs, and its two targets."""
    trained, *arms = part.configs.values()
    flags = setting.adapt_args(
        adapt.WorldArgs, seeds=setting.args.world_change_seeds, world_b=arms[0].env.world
    )
    arm_configs = dict(zip(adapt.ARMS, arms, strict=True))
    doc, _ = adapt.world_doc(trained, arm_configs, results, setting.windows["b_skip"], flags)
    return doc, {
        f"world_change.continued_above_{other}": paired_higher(
            doc["tests"][f"continued_vs_{other}"]
        )
        for other in ("frozen", "fresh")
    }


def growth_part(part: Part, results: Sequence[RunResult], setting: Setting) -> Section:
    doc = table1.growth_summary(results)
    keys = ("hidden_neurons", "inhibitory_axons_learned")
    doc["per_run"] = [{"seed": r.seed} | {k: r.table1["extra"][k] for k in keys} for r in results]
    hidden = doc["hidden_neurons_mean"]
    learned, n = doc["learned_inhibition_runs"], doc["runs"]
    return doc, {
        "growth.hidden_neurons": [
            condition("hidden_neurons", "hidden neurons per network", hidden, ">=", HIDDEN_NEURONS)
        ],
        "growth.learned_inhibition": [
            share_condition("with a learned inhibitory axon", learned, n, LEARNED_INHIBITION_SHARE)
        ],
    }


def figure_part(
    part: Part, results: Sequence[RunResult], test_pair: tuple[str, str]
) -> tuple[dict[str, Any], list[dict]]:
    """A figure's document as its script computes it, whether it holds
    (:func:`reproduce.figures.figure_holds`), and the two conditions that judgment is made of."""
    doc, _ = evaluate_figure(part.configs, results, test_pair, part.seeds)
    best, other = test_pair
    late = {label: v["mean"] for label, v in doc["late_reward"].items()}
    margin = late[best] - max(m for label, m in late.items() if label != best)
    doc["holds"] = figure_holds(doc, test_pair)
    return doc, [
        condition("margin", f"late reward of {best} minus the highest other", margin, ">", 0.0),
        condition("welch_p", f"Welch p, {best} vs {other}", doc["test"]["welch_p"], "<", ALPHA),
    ]


def fig5_part(part: Part, results: Sequence[RunResult], setting: Setting) -> Section:
    doc, holds_if = figure_part(part, results, fig5.TEST_PAIR)
    return doc, {"fig5.holds": holds_if}


def fig6_part(part: Part, results: Sequence[RunResult], setting: Setting) -> Section:
    """Fig. 6 as fig6.py computes it, and its strong form: the longest positive phase
    (:func:`reproduce.curves.longest_positive_phase`) of every run."""
    doc, holds_if = figure_part(part, results, fig6.TEST_PAIR)
    longest = {
        label: [longest_positive_phase(r.records.cycle["reward"]) for r in runs]
        for label, runs in by_label(part, results).items()
    }
    sustained = sum(n >= SUSTAINED_PHASE_CYCLES for n in longest[fig6.OFF])
    doc["phases"] = {
        "level": POSITIVE_LEVEL,
        "smooth_window": SMOOTH_WINDOW,
        "sustained_cycles": SUSTAINED_PHASE_CYCLES,
        "seeds": list(part.seeds),
        "longest": longest,
        "sustained_without_local_inhibition": sustained,
    }
    quantity = "runs without local inhibition with a sustained positive phase"
    strong = condition("runs_with_phase", quantity, sustained, "<=", 0)
    return doc, {"fig6.holds": holds_if, "fig6.strong_form": [strong]}


#: Each part's evaluation: (its part, its runs in job order, the setting) -> its section.
EVALUATIONS: dict[str, Callable[[Part, Sequence[RunResult], Setting], Section]] = {
    "office": office_part,
    "amroffice": amroffice_part,
    "worlds": worlds_part,
    "sonar": sonar_part,
    "world_change": world_change_part,
    "growth": growth_part,
    "fig5": fig5_part,
    "fig6": fig6_part,
}


# ---------------------------------------------------------------------- the plan
def parse_parts(parser: cli.Parser, text: str) -> list[str]:
    """The parts ``--parts`` names, in :data:`PARTS` order; exits 2 on a bad one."""
    names = [p.strip() for p in text.split(",")]
    for name in names:
        if name not in PARTS:
            parser.fail(
                f"--parts {text!r}: unknown part {name!r}; expected some of {', '.join(PARTS)}, "
                "comma-separated"
            )
    if len(set(names)) != len(names):
        parser.fail(f"--parts {text!r}: expected each part once")
    return [p for p in PARTS if p in names]


def held_out_seeds(parser: cli.Parser, args: Args, parts: Sequence[str]) -> None:
    """Exit 2 unless every seed the parts run lies in the held-out seeds 0..99."""
    for flag in dict.fromkeys(f for p in parts for f in PART_SIZES[p] if f != "worlds"):
        count = getattr(args, flag)
        last = args.seed + count - 1
        if last not in HELD_OUT_SEEDS:
            dashed = "--" + flag.replace("_", "-")
            parser.fail(
                f"--seed {args.seed} {dashed} {count}: seeds {args.seed}..{last} leave the "
                f"held-out seeds {HELD_OUT_SEEDS.start}..{HELD_OUT_SEEDS.stop - 1}, on which "
                f"the targets are judged; expected --seed + {dashed} <= {HELD_OUT_SEEDS.stop}"
            )


def amroffice_map(parser: cli.Parser, args: Args) -> tuple[str | None, str]:
    """The AMROffice world (absolute path, loaded now) and where it was looked for; None
    when the default place has no map (an explicit ``--amroffice`` must load)."""
    path = shared_amroffice() if args.amroffice is None else Path(args.amroffice).expanduser()
    where = str(path)
    if args.amroffice is None and not path.is_file():
        return None, where
    world = str(path.resolve())
    try:
        check_world(world)
    except ConfigError as exc:
        parser.fail(f"--amroffice {where!r}: {exc}")
    return world, where


def make_parts(
    args: Args,
    base: ExperimentConfig,
    selected: Sequence[str],
    amroffice: str | None,
    windows: Mapping[str, int],
) -> dict[str, Part]:
    """Every selected part that can run (AMROffice only with its map)."""

    def seeds(flag: str) -> list[int]:
        return cli.seeds(args.seed, getattr(args, flag))

    world_b = validation_worlds(1)[0]
    trained, arms = adapt.world_configs(base, OFFICE, world_b, windows["b_cycles"])
    build = {
        "office": lambda: Part("office", {"office": base}, seeds("office_seeds")),
        "amroffice": lambda: Part(
            "amroffice", {"AMROffice": base.replace(world=amroffice)}, seeds("amroffice_seeds")
        ),
        "worlds": lambda: Part(
            "worlds",
            {w: base.replace(world=w) for w in validation_worlds(args.worlds)},
            seeds("world_seeds"),
        ),
        "sonar": lambda: Part(
            "sonar",
            adapt.sonar_configs(base, SONARS, "dead", windows["fault_cycle"]),
            seeds("sonar_seeds"),
            "sonar",
        ),
        "world_change": lambda: Part(
            "world_change",
            {"trained in A": trained, **arms},
            seeds("world_change_seeds"),
            "world change",
        ),
        "growth": lambda: Part("growth", {"office": base}, seeds("office_seeds")),
        "fig5": lambda: Part("fig5", fig5.variants(base), seeds("fig_seeds"), "Fig. 5"),
        "fig6": lambda: Part("fig6", fig6.variants(base), seeds("fig_seeds"), "Fig. 6"),
    }
    return {
        name: build[name]() for name in selected if not (name == "amroffice" and amroffice is None)
    }


def plan_of(args: Args, base: ExperimentConfig, parts: Mapping[str, Part]) -> Plan:
    """One plan of every part's runs, each (config, seed) once; a config's label names
    every part it serves."""
    jobs: dict[tuple[str, int], tuple[ExperimentConfig, int]] = {}
    labels: dict[str, str] = {}
    used_by: dict[str, list[Part]] = {}
    for part in parts.values():
        for config, seed in part.jobs():
            jobs.setdefault((config.config_hash(), seed), (config, seed))
        for config, role in part.roles():
            labels.setdefault(config.config_hash(), role)
            used_by.setdefault(config.config_hash(), []).append(part)
    for h, users in used_by.items():
        if len(users) > 1:
            labels[h] += f" (also {', '.join(p.prefix or p.name for p in users[1:])})"
    selected = "all" if len(parts) == len(PARTS) else "+".join(parts)
    return Plan(
        "targets",
        "targets (Table 1, Figs. 5-6, Sect. 7)",
        args.run_name or f"targets-{selected}-{base.cycles}",
        base=base,
        jobs=list(jobs.values()),
        params=cli.args_dict(args),
        tags_of=lambda r: {
            "variant": labels[r.config.config_hash()],
            "parts": ",".join(p.name for p in used_by[r.config.config_hash()]),
        },
        parent_tags={"parts": ",".join(parts)},
        label_of=lambda c: labels[c.config_hash()],
    )


# ---------------------------------------------------------------------- the document
def size_of(args: Args, name: str, cycles: int) -> dict[str, Any]:
    """A part's size: its flags' values against the targets' sizes, and whether it has them."""
    ours = {f: getattr(args, f) for f in PART_SIZES[name]}
    full = all(ours[f] >= TARGET_SIZES[f] for f in ours) and cycles == paper.TABLE1_CYCLES
    return {
        **ours,
        "cycles": cycles,
        "target": {f: TARGET_SIZES[f] for f in ours} | {"cycles": paper.TABLE1_CYCLES},
        "at_target_size": full,
    }


def targets_doc(
    setting: Setting,
    base: ExperimentConfig,
    selected: Sequence[str],
    parts: Mapping[str, Part],
    results: Sequence[RunResult],
    amroffice_where: str,
) -> dict[str, Any]:
    """Every part's section and every target, met or not (see docs/reproduce.md)."""
    args = setting.args
    found = {(r.config.config_hash(), r.seed): r for r in results}
    sections: dict[str, dict[str, Any]] = {}
    judged: dict[str, list[dict]] = {}
    for name in PARTS:
        if name not in selected:
            sections[name] = {"status": "not selected"}
            continue
        if name not in parts:
            sections[name] = {"status": "not run: map missing", "map": amroffice_where}
            continue
        runs = [found[(c.config_hash(), s)] for c, s in parts[name].jobs()]
        doc, conditions = EVALUATIONS[name](parts[name], runs, setting)
        sections[name] = {"status": "run", "size": size_of(args, name, base.cycles), **doc}
        judged |= conditions
    targets = []
    for tname, (part, what) in TARGETS.items():
        entry: dict[str, Any] = {"name": tname, "part": part, "what": what}
        if tname in judged:
            met = all(holds(c) for c in judged[tname])
            entry |= {"status": "met" if met else "not met", "met": met}
            entry |= {"at_target_size": sections[part]["size"]["at_target_size"]}
            entry["conditions"] = judged[tname]
        else:
            entry |= {"status": sections[part]["status"], "met": None, "at_target_size": None}
            entry["conditions"] = []
        targets.append(entry)
    done = [t for t in targets if t["met"] is not None]
    return {
        "targets": targets,
        "summary": {
            "targets": len(targets),
            "judged": len(done),
            "met": sum(t["met"] for t in done),
            "not_met": sum(not t["met"] for t in done),
            "not_run": sum(t["status"].startswith("not run") for t in targets),
            "not_selected": sum(t["status"] == "not selected" for t in targets),
            "at_target_size": bool(done) and all(t["at_target_size"] for t in done),
        },
        "selected": list(selected),
        "parts": sections,
        "alpha": ALPHA,
        "held_out": {
            "seeds": [HELD_OUT_SEEDS.start, HELD_OUT_SEEDS.stop - 1],
            "worlds": [f"gen:{VALIDATION_WORLDS.start}", f"gen:{VALIDATION_WORLDS.stop - 1}"],
        },
        "windows": dict(setting.windows),
        "config": base.to_dict(),
        "config_hash": base.config_hash(),
        "set": list(args.set),
        "args": cli.args_dict(args),
    }


def summary_metrics(doc: Mapping[str, Any]) -> dict[str, float | None]:
    """The parent run's metrics: ``<target>.met`` (1 or 0) and each condition's value as
    ``<target>.<key>`` for every judged target, and the counts (``targets.met`` ...)."""
    out: dict[str, float | None] = {}
    for t in doc["targets"]:
        if t["met"] is None:
            continue
        out[f"{t['name']}.met"] = float(t["met"])
        for c in t["conditions"]:
            out[f"{t['name']}.{c['key']}"] = None if c["value"] is None else float(c["value"])
    s = doc["summary"]
    return out | {f"targets.{k}": float(s[k]) for k in ("judged", "met", "not_met", "not_run")}


def _num(v: Any) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, int) or float(v).is_integer():
        return str(int(v))
    return f"{v:.3g}"


def figures_text(t: Mapping[str, Any]) -> str:
    """A target's figures in one line: each condition's value against its threshold."""
    return "; ".join(
        f"{c['quantity']} {_num(c['value'])} (target {c['relation']} {_num(c['threshold'])})"
        for c in t["conditions"]
    )


def size_text(size: Mapping[str, Any]) -> str:
    ours = ", ".join(f"{k.replace('_', ' ')} {size[k]}" for k in size["target"] if k != "cycles")
    text = f"{ours}, {size['cycles']} cycles"
    if size["at_target_size"]:
        return f"{text} (the targets' size)"
    target = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in size["target"].items())
    return f"{text} (reduced; the targets' size: {target})"


def section_lines(name: str, section: Mapping[str, Any]) -> list[str]:
    """A part's figures in markdown: Table 1's rows, the adaptation tests, the figure's test
    (and Fig. 6's phases) or the growth."""
    if name in ("office", "amroffice", "worlds"):
        learn = section["learning"]
        return [
            *table1.rows_markdown(section),
            "",
            f"Reward rose in {learn['reward_improved']}/{learn['runs']} runs, crash rate fell "
            f"in {learn['crash_rate_fell']}/{learn['runs']}.",
        ]
    if name in ("sonar", "world_change"):
        return [f"* {describe_paired(test)}" for test in section["tests"].values()]
    if name in ("fig5", "fig6"):
        out = [describe_test(section["test"])]
        if name == "fig6":
            phases = section["phases"]
            seeds = ", ".join(map(str, phases["seeds"]))
            out += [
                f"* {label}: the longest positive phase of seeds {seeds}: "
                f"{', '.join(map(str, cycles))} cycles"
                for label, cycles in phases["longest"].items()
            ]
        return out
    return [
        f"{section['hidden_neurons_mean']:.2f} hidden neurons per network; learned inhibition "
        f"in {section['learned_inhibition_runs']}/{section['runs']} runs."
    ]


def render_markdown(doc: Mapping[str, Any]) -> str:
    s, held = doc["summary"], doc["held_out"]
    sets = " ".join(f"`{a}`" for a in doc["set"])
    out = [
        "# Targets",
        "",
        f"Configuration: today's defaults{' with ' + sets if sets else ''} (config hash "
        f"`{doc['config_hash'][:12]}`), judged on seeds {'..'.join(map(str, held['seeds']))} "
        f"and validation worlds {'..'.join(held['worlds'])} only.",
        "",
        f"**{s['met']} of {s['judged']} judged targets met** ({s['not_run']} not run, "
        f"{s['not_selected']} not selected); "
        + ("every judged part at the targets' size." if s["at_target_size"] else "not every "
           "judged part at the targets' size, so these are a check, not the result."),
        "",
        "| target | part | asks | status | figures |",
        "|---|---|---|---|---|",
    ]  # fmt: skip
    for t in doc["targets"]:
        status = {"met": "**met**", "not met": "**not met**"}.get(t["status"], t["status"])
        out.append(f"| `{t['name']}` | {t['part']} | {t['what']} | {status} | {figures_text(t)} |")
    for name, section in doc["parts"].items():
        if section["status"] == "not selected":
            continue
        out += ["", f"## {name}", ""]
        if section["status"] != "run":
            out.append(f"{section['status']} (looked for {section['map']})")
            continue
        out += [size_text(section["size"]), "", *section_lines(name, section)]
    return "\n".join(out) + "\n"


# ---------------------------------------------------------------------- main
def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser, args = cli.parse_args(Args, argv, PROG, __doc__)
    selected = parse_parts(parser, args.parts)
    if args.map is not None or args.world is not None:
        parser.fail(
            f"{'--map' if args.map else '--world'}: targets.py runs its own worlds (the office, "
            "--amroffice, the validation worlds of --worlds)"
        )
    cli.refuse_set(parser, args, FIXED_KEYS, "targets.py sets it itself for each part")
    base = cli.experiment_config(parser, args, controller="growsnn")
    held_out_seeds(parser, args, selected)
    try:
        validation_worlds(args.worlds)
    except ValueError as exc:
        parser.fail(f"--worlds {args.worlds}: {exc}")
    b_cycles, b_skip = adapt.world_windows(base.cycles, None, None)
    windows = {"b_cycles": b_cycles, "b_skip": b_skip}
    if "sonar" in selected:
        try:
            fault_cycle, after, late = adapt.sonar_windows(base.cycles, None, None, None)
        except ConfigError as exc:
            parser.fail(f"--cycles {base.cycles}: too short for the broken sonar: {exc}")
        windows |= {"fault_cycle": fault_cycle, "after": after, "late": late}
    amroffice, where = amroffice_map(parser, args) if "amroffice" in selected else (None, "")
    if amroffice is None and "amroffice" in selected:
        print(f"{PROG}: no AMROffice map at {where}: that part is not run", file=sys.stderr)
    parts = make_parts(args, base, selected, amroffice, windows)
    plan = plan_of(args, base, parts)
    json_, md = args.out / "targets.json", args.out / "targets.md"

    def build(sweep: Sweep) -> Report:
        setting = Setting(args, windows)
        doc = targets_doc(setting, base, selected, parts, sweep.results, where)
        return Report(summary_metrics(doc), doc, json_, {md: render_markdown(doc)}, [json_, md])

    done = run_script(plan, args, build)
    doc = done.report.doc
    assert doc is not None
    s = doc["summary"]
    print(
        f"targets: {s['met']} of {s['judged']} judged met, {s['not_run']} not run, "
        f"{s['not_selected']} not selected"
        + ("" if s["at_target_size"] else " (below the targets' size: a check, not the result)")
    )
    print(reuse_line(done.sweep, args.out))
    width = max(len(t["name"]) for t in doc["targets"])
    for t in doc["targets"]:
        status = {"met": "met", "not met": "NOT MET"}.get(t["status"], t["status"])
        figures = figures_text(t)
        print(f"  {t['name']:<{width}}  {status}" + (f": {figures}" if figures else ""))
    print(f"wrote {json_}, {md}")
    return doc


if __name__ == "__main__":
    main()
