"""NEAT on the robot task: genomes evolved offline, each evaluated for E control cycles.

    python reproduce/neat_baseline.py        # 10 seeds x 50 generations x 50 genomes x 1000 cycles
    python reproduce/neat_baseline.py --seeds 2 --generations 3 --evaluation-cycles 200 --out tmp

The genomes (neat-python 2.0, config reproduce/neat.cfg) map the paper's 12 coded sonar inputs
to its 4 outputs through the growing network's encoder and decoder; a genome's fitness is the
run3 reward summed over its E cycles; a generation's genomes drive one robot each of one
kinematic vector env. Runs SEED..SEED+SEEDS-1 in parallel, each stored under OUT/neat
(finished runs are reused); writes OUT/neat_baseline.json and OUT/neat_baseline.png (the best
genome's reward and crashes against the robot-cycles spent). Tracked in MLflow (experiment
"neat_baseline": one parent, one nested run per seed, metrics per generation) unless
--no-mlflow. See docs/reproduce.md, "NEAT against growth".

--resume continues unfinished runs from neat-python's checkpoints in OUT/neat. They are
pickles, and loading a pickle runs code: only ever resume from checkpoints this script wrote
into an OUT that nobody else can write, never from a copied or downloaded one.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from reproduce import cli
from reproduce.config import parse_assignment
from reproduce.experiment import Plan, Report, run_script

PROG = "neat_baseline.py"
PAPER = "Sect. 2 (evolution, offline)"
#: ``--set`` keys that mean nothing to a genome (it is no growing network, E has its flag).
NOT_FOR_NEAT = ("cycles", "controller", "record_every")

evo = cli.import_extra(PROG, "reproduce.evolution", "neat", "neat-python", cli.NEAT_INSTALL_HINT)


@dataclass(frozen=True)
class Args(evo.NeatArgs, cli.BaseArgs):
    """Flags of this script (the NEAT flags and the common ones)."""

    resume: bool = cli.flag(
        False,
        "continue unfinished runs from their checkpoints in OUT/neat (pickles: only ones this "
        "script wrote into an OUT nobody else can write)",
    )


def evaluation_config(parser: cli.Parser, args: Args) -> Any:
    """The world, reward and coding of the evaluation from the flags (kinematic physics);
    ``--set`` keys of the growing network or of the run length are refused."""
    for text in args.set:
        key, _ = parse_assignment(text)
        head = key.partition(".")[0]
        if head in NOT_FOR_NEAT or (head == "network" and key != "network.output_pairs"):
            parser.fail(
                f"--set {text!r}: {key} does not apply to NEAT genomes (E is "
                "--evaluation-cycles; of the network section only network.output_pairs)"
            )
    cli.check_out(parser, args.out)
    world = cli.world_of(parser, args)
    values = {"cycles": args.evaluation_cycles, "world": world, "physics": "kinematic"}
    return cli.config_of(parser, values, args.set)


def build_doc(evolution: evo.EvolutionConfig, done: evo.Evolutions) -> dict[str, Any]:
    """The result document: per seed its best genome's row and last row, the curves over
    seeds, and the final best reward's mean with its 95 % band."""
    curves = evo.neat_curves(done.runs)
    final = curves["reward"]
    return {
        "config": evolution.to_dict(),
        "config_hash": evolution.config_hash(),
        "seeds": [r.seed for r in done.runs],
        "runs": [
            {
                "seed": r.seed,
                "robot_cycles": r.robot_cycles,
                "wall_s": r.doc["wall_s"],
                "best": r.doc["best"],
                "final": r.doc["final"],
                "folder": r.folder.name,
            }
            for r in done.runs
        ],
        "final_best_reward": {
            "mean": float(final.mean[-1]),
            "band95_lo": float(final.lo[-1]),
            "band95_hi": float(final.hi[-1]),
        },
        "curves": {k: c.to_dict() for k, c in curves.items()},
        "neat_runs": {"ran": done.ran, "reused": done.reused},
    }


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser, args = cli.parse_args(Args, argv, PROG, __doc__)
    evaluation = evaluation_config(parser, args)
    evolution = evo.evolution_of(parser, args, evaluation)
    seeds = cli.seeds(args.seed, args.seeds)
    done: list[evo.Evolutions] = []
    others = evo.neat_runs(
        evolution, seeds, args.out, args.workers, args.resume, not args.no_progress,
        "neat_baseline", done.append,
    )  # fmt: skip
    p, e, g = evolution.population_size, evolution.evaluation_cycles, evolution.generations
    plan = Plan(
        "neat_baseline",
        PAPER,
        f"neat_baseline-{args.seeds}x{g}gen-{p}x{e}",
        base=evolution,
        jobs=[],
        params=cli.args_dict(args),
        tags_of=lambda r: {},
        others=[others],
    )

    def build(_sweep: Any) -> Report:
        doc = build_doc(evolution, done[0])
        json_, png = args.out / "neat_baseline.json", args.out / "neat_baseline.png"
        from reproduce.plots import plot_cycle_curves

        curves = evo.neat_curves(done[0].runs)
        plot_cycle_curves(
            {
                "best genome's reward per cycle": {"NEAT": curves["reward"]},
                "best genome's crashes per 1000 cycles": {"NEAT": curves["crashes"]},
            },
            f"NEAT: {len(seeds)} seeds, {g} generations x {p} genomes x {e} cycles",
            png,
        )
        summary = {
            "final_best_reward.mean": doc["final_best_reward"]["mean"],
            "robot_cycles_per_run": float(done[0].runs[0].robot_cycles),
        }
        return Report(summary, doc, json_, artifacts=[json_, png])

    outcome = run_script(plan, args, build)
    doc = outcome.report.doc
    assert doc is not None
    f = doc["final_best_reward"]
    print(
        f"NEAT: {len(seeds)} seeds x {g} generations; final best genome's reward per cycle "
        f"{f['mean']:.3f} (95 % band {f['band95_lo']:.3f}..{f['band95_hi']:.3f}) after "
        f"{doc['runs'][0]['robot_cycles']:.3g} robot-cycles per seed"
    )
    print(f"(ran {done[0].ran} NEAT runs, reused {done[0].reused} from {args.out / 'neat'})")
    print(f"wrote {', '.join(str(p) for p in outcome.report.artifacts)}", file=sys.stdout)
    return doc


if __name__ == "__main__":
    main()
