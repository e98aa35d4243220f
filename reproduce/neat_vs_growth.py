"""What learning in real time saves: the growing network against NEAT, in robot-cycles.

    python reproduce/neat_vs_growth.py --batch auto    # 10 seeds each (the defaults below)
    python reproduce/neat_vs_growth.py --seeds 2 --cycles 2000 --generations 3 --population 10 \\
        --evaluation-cycles 200 --test-cycles 500 --out tmp

The same task both ways: the same world, sonars, motors, coding and run3 reward, kinematic
physics. The growing network: one run of CYCLES cycles per seed (Table 1's runs: stored ones
under OUT/runs are reused, e.g. those of ``table1.py --set physics=kinematic`` into the same
OUT). NEAT: GENERATIONS generations of POPULATION genomes, each evaluated for E
(--evaluation-cycles) cycles (reproduce/neat_baseline.py; stored runs under OUT/neat are
reused). Compared against the robot-cycles each has spent: NEAT's best genome's reward and
crashes per generation at population x E x generations, the growing run's smoothed reward
(a trailing mean over E cycles, NEAT's evaluation) and crash rate at its own cycles; the
cycles each needs to first reach a smoothed reward of 0.2 and 0.3; and each final controller
tested frozen for TEST_CYCLES cycles in a validation world (gen:1000 + the seed's index) and in
the training world with one sonar dead from the start. Writes OUT/neat_vs_growth.json, .md
and .png; MLflow experiment "neat_vs_growth" (one nested run per growing run and per NEAT
seed) unless --no-mlflow. See docs/reproduce.md, "NEAT against growth".

--resume also continues unfinished NEAT runs from neat-python's checkpoints in OUT/neat:
pickles, which run code when loaded; only ever resume from checkpoints this script (or
neat_baseline.py) wrote into an OUT that nobody else can write.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

import growsnn_torch
from growsnn_torch import ControllerConfig, SpikingController
from reproduce import cli
from reproduce.baselines import Controller, frozen
from reproduce.config import ConfigError, ExperimentConfig
from reproduce.curves import Curve, band, smooth
from reproduce.executors import default_workers, init_worker
from reproduce.experiment import Plan, Report, run_script
from reproduce.parallel import Sweep
from reproduce.resume import LoopState
from reproduce.runner import RunRecords, RunResult, run_cycles, table1_values
from sim import PeoplebotWanderEnv, SensorFault, validation_worlds

PROG = "neat_vs_growth.py"
PAPER = "Sect. 2 (online growth vs offline evolution)"
#: Smoothed rewards whose first crossing is measured.
LEVELS = (0.2, 0.3)
#: Points per growing-run curve (log-spaced cycles).
CURVE_POINTS = 300
TESTS = ("validation_world", "broken_sonar")

evo = cli.import_extra(PROG, "reproduce.evolution", "neat", "neat-python", cli.NEAT_INSTALL_HINT)


@dataclass(frozen=True)
class Args(evo.NeatArgs, cli.CommonArgs):
    """Flags of this script: the common ones (``--cycles``: a growing run's length), the
    NEAT ones, and the frozen tests."""

    resume: bool = cli.flag(
        False,
        "continue unfinished runs from their checkpoints in OUT/runs and OUT/neat (NEAT's are "
        "pickles: only ones written by these scripts into an OUT nobody else can write)",
    )
    test_cycles: int = cli.flag(20000, "cycles of each frozen test", cli.positive_int)
    fault_sonar: int = cli.flag(
        1,
        "the sonar (observation order 0-5; 1: front-left inner) dead in the broken-sonar test",
        cli.non_negative_int,
    )


# ---------------------------------------------------------------------- the frozen tests
def test_configs(config: ExperimentConfig, args: Args, index: int) -> dict[str, ExperimentConfig]:
    """The two frozen tests of the seed at ``index``: the validation world gen:1000+index, and
    the training world with sonar ``--fault-sonar`` dead from the first cycle."""
    base = config.replace(cycles=args.test_cycles)
    dead = SensorFault(sonar=args.fault_sonar, kind="dead", from_cycle=0)
    return {
        "validation_world": base.replace(world=validation_worlds(index + 1)[index]),
        "broken_sonar": base.replace(faults=[dead]),
    }


def drive_frozen(controller: Controller, config: ExperimentConfig, seed: int) -> dict[str, Any]:
    """``controller`` driven for ``config.cycles`` cycles in ``config``'s world by the
    runner's own loop (:func:`reproduce.runner.run_cycles`), from the world's start pose:
    its reward per cycle, crashes (and per 1000 cycles), path length and mean speed."""
    env = PeoplebotWanderEnv(config.env)
    try:
        obs, info = env.reset(seed=seed)
        records = RunRecords.empty(config.cycles)
        records.start_pose = np.array(info["pose"], dtype=np.float64)
        state = LoopState(env, controller, 0, obs, 0.0, {}, 0.0)
        run_cycles(env, controller, state, records, 1, config.cycles, ())
    finally:
        env.close()
    t = table1_values(records, None)
    return {
        "world": config.env.world,
        "faults": [f.sonar for f in config.env.faults],
        "cycles": config.cycles,
        "average_reward": t["average_reward"],
        "crashes": t["crashes"],
        "crashes_per_1000": 1000.0 * t["crashes"] / config.cycles,
        "distance_m": t["extra"]["distance_m"],
        "average_speed": t["average_speed"],
    }


def frozen_network(path: Path, coding: ControllerConfig, seed: int) -> SpikingController:
    """The final network of a growing run, read from its stored file, with every
    adaptation off (:func:`reproduce.baselines.frozen`), as a controller."""
    network = growsnn_torch.load(path)
    network.config = frozen(network.config)
    controller = SpikingController(network.config, coding, seed=seed)
    controller.network = network
    return controller


@dataclass(frozen=True)
class FrozenTest:
    """One final controller in one test: a grown network's file, or a NEAT genome."""

    test: str
    config: ExperimentConfig
    seed: int
    network: Path | None = None
    genome: Mapping[str, Any] | None = None
    evolution: evo.EvolutionConfig | None = None

    def run(self) -> dict[str, Any]:
        if self.network is not None:
            controller: Controller = frozen_network(self.network, self.config.coding, self.seed)
        else:
            assert self.genome is not None and self.evolution is not None
            controller = evo.genome_controller(self.genome, self.evolution)
        return drive_frozen(controller, self.config, self.seed)


def run_frozen_tests(tests: Sequence[FrozenTest], workers: int | None) -> list[dict[str, Any]]:
    """Every test, on a spawn process pool of ``workers`` (default: all cores; 1: in this
    process, with one torch thread as in a worker), results in the order given."""
    workers = max(1, min(workers or default_workers(), len(tests)))
    if workers == 1:
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            return [t.run() for t in tests]
        finally:
            torch.set_num_threads(threads)
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(workers, ctx, initializer=init_worker, initargs=(os.getpid(),)) as p:
        return list(p.map(FrozenTest.run, tests))


# ---------------------------------------------------------------------- the comparison
def growth_curves(results: Sequence[RunResult], window: int) -> dict[str, Curve]:
    """Over seeds, at log-spaced cycles from ``window`` on (full windows only): the
    trailing mean reward over ``window`` cycles, and the crashes per 1000 cycles in it."""
    n = min(len(r.records) for r in results)
    at = np.unique(np.geomspace(min(window, n), n, CURVE_POINTS).round().astype(int))
    reward = [smooth(r.records.cycle["reward"][:n], window)[at - 1] for r in results]
    crash = [1000.0 * smooth(r.records.cycle["crash"][:n], window)[at - 1] for r in results]
    return {"reward": band(at, reward), "crashes": band(at, crash)}


def growth_reaching(result: RunResult, window: int) -> dict[str, int | None]:
    """The first cycle (from ``window`` on) at which the run's trailing mean reward over
    ``window`` cycles reaches each level."""
    s = smooth(result.records.cycle["reward"], window)
    cycles = np.arange(1, len(s) + 1)
    full = cycles >= window
    return {f"{lv:g}": evo.first_reaching(cycles[full], s[full], lv) for lv in LEVELS}


def neat_reaching(run: evo.EvolutionRun) -> dict[str, int | None]:
    """The robot-cycles spent when a generation's best genome first reaches each level."""
    x = np.array([r["robot_cycles"] for r in run.rows])
    y = np.array([r["best_reward"] for r in run.rows])
    return {f"{lv:g}": evo.first_reaching(x, y, lv) for lv in LEVELS}


def stats(values: Sequence[float | None]) -> dict[str, Any]:
    """Mean and 95 % Student-t band of the mean of the values given (None: not reached),
    their median and how many there are."""
    have = [float(v) for v in values if v is not None]
    out: dict[str, Any] = {"n": len(have), "of": len(values)}
    if not have:
        return out | {"mean": None, "lo": None, "hi": None, "median": None}
    c = band(np.zeros(1), [np.array([v]) for v in have])
    return out | {
        "mean": float(c.mean[0]),
        "lo": float(c.lo[0]),
        "hi": float(c.hi[0]),
        "median": float(np.median(have)),
    }


def method_summary(runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per quantity of one method's runs: :func:`stats` over its seeds."""
    out = {
        "robot_cycles": stats([r["robot_cycles"] for r in runs]),
        "final_reward": stats([r["final_reward"] for r in runs]),
        "final_crashes_per_1000": stats([r["final_crashes_per_1000"] for r in runs]),
    }
    for lv in LEVELS:
        out[f"cycles_to_{lv:g}"] = stats([r["first_reaching"][f"{lv:g}"] for r in runs])
    for test in TESTS:
        for k in ("average_reward", "crashes_per_1000"):
            out[f"{test}.{k}"] = stats([r["tests"][test][k] for r in runs])
    return out


def growth_run(result: RunResult, window: int, tests: Mapping[str, Any]) -> dict[str, Any]:
    c = result.records.cycle
    return {
        "seed": result.seed,
        "robot_cycles": len(result.records),
        "final_reward": float(c["reward"][-window:].mean()),
        "final_crashes_per_1000": 1000.0 * float(c["crash"][-window:].mean()),
        "total_crashes": int(c["crash"].sum()),
        "first_reaching": growth_reaching(result, window),
        "tests": dict(tests),
    }


def neat_run(run: evo.EvolutionRun, e: int, tests: Mapping[str, Any]) -> dict[str, Any]:
    return {
        "seed": run.seed,
        "robot_cycles": run.robot_cycles,
        "final_reward": run.best["best_reward"],
        "final_crashes_per_1000": 1000.0 * run.best["best_crashes"] / e,
        "best_generation": run.best["generation"],
        "first_reaching": neat_reaching(run),
        "tests": dict(tests),
    }


def _cell(s: Mapping[str, Any], fmt: str = "{:.3f}") -> str:
    if s["mean"] is None:
        return f"never (0 of {s['of']})"
    text = fmt.format(s["mean"])
    if s["lo"] != s["hi"]:
        text += f" [{fmt.format(s['lo'])}, {fmt.format(s['hi'])}]"
    return text if s["n"] == s["of"] else f"{text} ({s['n']} of {s['of']})"


def _reach(s: Mapping[str, Any]) -> str:
    if s["median"] is None:
        return f"never (0 of {s['of']})"
    return f"{s['median']:,.0f} ({s['n']} of {s['of']} seeds)"


def render_markdown(doc: dict[str, Any]) -> str:
    g, n = doc["summary"]["growth"], doc["summary"]["neat"]
    e, fault = doc["window"], doc["fault_sonar"]
    rows = [
        ("seeds", str(g["robot_cycles"]["of"]), str(n["robot_cycles"]["of"])),
        ("robot-cycles of experience per seed", _cell(g["robot_cycles"], "{:,.0f}"),
         _cell(n["robot_cycles"], "{:,.0f}")),
        (f"final reward per cycle (last {e} cycles; best genome)", _cell(g["final_reward"]),
         _cell(n["final_reward"])),
        ("final crashes per 1000 cycles", _cell(g["final_crashes_per_1000"], "{:.2f}"),
         _cell(n["final_crashes_per_1000"], "{:.2f}")),
    ]  # fmt: skip
    for lv in LEVELS:
        key = f"cycles_to_{lv:g}"
        rows.append(
            (f"robot-cycles to a smoothed reward of {lv:g}: median", _reach(g[key]), _reach(n[key]))
        )
    names = {
        "validation_world": "frozen, validation world (gen:1000 + seed index)",
        "broken_sonar": f"frozen, training world, sonar {fault} dead",
    }
    for test, name in names.items():
        rows.append((f"{name}: reward per cycle", _cell(g[f"{test}.average_reward"]),
                     _cell(n[f"{test}.average_reward"])))  # fmt: skip
        rows.append((f"{name}: crashes per 1000 cycles",
                     _cell(g[f"{test}.crashes_per_1000"], "{:.2f}"),
                     _cell(n[f"{test}.crashes_per_1000"], "{:.2f}")))  # fmt: skip
    out = ["| | growing network | NEAT |", "|---|---|---|"]
    out += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    ev = doc["neat_config"]
    out += [
        "",
        f"Mean [95 % Student-t band of the mean] over seeds {doc['seeds'][0]}.."
        f"{doc['seeds'][-1]}. Growing network: one run of {doc['config']['cycles']} cycles per "
        f"seed. NEAT: {ev['generations']} generations x {ev['population_size']} genomes x "
        f"{ev['evaluation_cycles']} cycles. Smoothed reward: the trailing mean over {e} cycles "
        "(NEAT: the best genome's mean over its evaluation). Frozen tests: "
        f"{doc['test_cycles']} cycles each, no learning, growth or evolution.",
    ]
    return "\n".join(out) + "\n"


def summary_metrics(doc: dict[str, Any]) -> dict[str, float | None]:
    out: dict[str, float | None] = {}
    for method, s in doc["summary"].items():
        for key, v in s.items():
            stat = "median" if key.startswith("cycles_to") else "mean"
            out[f"{method}.{key.replace('.', '_')}.{stat}"] = v[stat]
    return out


# ---------------------------------------------------------------------- main
def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser, args = cli.parse_args(Args, argv, PROG, __doc__)
    config = cli.experiment_config(parser, args, controller="growsnn", physics="kinematic")
    evolution = evo.evolution_of(parser, args, config)
    seeds = cli.seeds(args.seed, args.seeds)
    try:
        tests = [test_configs(config, args, k) for k in range(len(seeds))]
    except (ConfigError, ValueError) as exc:
        parser.fail(f"--fault-sonar {args.fault_sonar}: {' '.join(str(exc).split())}")
    done: list[evo.Evolutions] = []
    others = evo.neat_runs(
        evolution, seeds, args.out, args.workers, args.resume, not args.no_progress,
        "neat_vs_growth", done.append,
    )  # fmt: skip
    e = evolution.evaluation_cycles
    plan = Plan(
        "neat_vs_growth",
        PAPER,
        f"neat_vs_growth-{args.seeds}x{args.cycles}-neat{evolution.generations}gen",
        base=config,
        jobs=[(config, s) for s in seeds],
        params=cli.args_dict(args),
        tags_of=lambda r: {"variant": "growth"},
        label_of=lambda c: "growth",
        others=[others],
    )

    def build(sweep: Sweep) -> Report:
        growth, neat = sweep.results, done[0].runs
        todo = []
        for k, (result, run) in enumerate(zip(growth, neat, strict=True)):
            for name, test in tests[k].items():
                todo.append(FrozenTest(name, test, result.seed, network=result.files["network"]))
                todo.append(FrozenTest(name, test, run.seed, genome=run.best["best_genome"],
                                       evolution=evolution))  # fmt: skip
        outcomes = iter(run_frozen_tests(todo, args.workers))
        g_tests: list[dict[str, Any]] = [{} for _ in seeds]
        n_tests: list[dict[str, Any]] = [{} for _ in seeds]
        for k in range(len(seeds)):
            for name in tests[k]:
                g_tests[k][name], n_tests[k][name] = next(outcomes), next(outcomes)
        g_runs = [growth_run(r, e, t) for r, t in zip(growth, g_tests, strict=True)]
        n_runs = [neat_run(r, e, t) for r, t in zip(neat, n_tests, strict=True)]
        g_curves, n_curves = growth_curves(growth, e), evo.neat_curves(neat)
        doc = {
            "config": config.to_dict(),
            "config_hash": config.config_hash(),
            "neat_config": evolution.to_dict(),
            "neat_config_hash": evolution.config_hash(),
            "seeds": seeds,
            "window": e,
            "levels": list(LEVELS),
            "test_cycles": args.test_cycles,
            "fault_sonar": args.fault_sonar,
            "summary": {"growth": method_summary(g_runs), "neat": method_summary(n_runs)},
            "growth": {"runs": g_runs, "curves": {k: c.to_dict() for k, c in g_curves.items()}},
            "neat": {"runs": n_runs, "curves": {k: c.to_dict() for k, c in n_curves.items()}},
            "neat_runs": {"ran": done[0].ran, "reused": done[0].reused},
        }
        out = args.out
        json_, md, png = (out / f"neat_vs_growth.{x}" for x in ("json", "md", "png"))
        from reproduce.plots import plot_cycle_curves

        reward_label, crash_label = "reward per cycle (smoothed)", "crashes per 1000 cycles"
        plot_cycle_curves(
            {
                reward_label: {"growing network": g_curves["reward"], "NEAT": n_curves["reward"]},
                crash_label: {"growing network": g_curves["crashes"], "NEAT": n_curves["crashes"]},
            },
            f"growing network ({len(seeds)} runs of {args.cycles} cycles) vs NEAT (best genome, "
            f"{evolution.population_size} genomes x {e} cycles per generation)",
            png,
            levels={reward_label: LEVELS},
        )
        texts = {md: render_markdown(doc)}
        return Report(summary_metrics(doc), doc, json_, texts, artifacts=[json_, md, png])

    outcome = run_script(plan, args, build)
    doc = outcome.report.doc
    assert doc is not None
    print(render_markdown(doc), end="")
    print(f"wrote {', '.join(str(p) for p in outcome.report.artifacts)}")
    return doc


if __name__ == "__main__":
    main()
