"""A reproducible search for the robot experiment's constants, on training worlds and seeds only.

    python reproduce/search.py --trials 40 --out out/search
    python reproduce/search.py --trials 60 --out out/search        # the same study, 20 more
    python reproduce/search.py --trials 3 --cycles 2000 --worlds 1 --seeds 2 --out tmp

Each trial draws the keys of :data:`SPACE` (Optuna's TPE sampler; trial 0 is the robot
experiment's configuration itself, :func:`default_values`, and the trials up to
:data:`STARTUP_TRIALS` draw at random; the negative growth threshold θ_R⁻ is drawn as
the sustained punishment it needs, :data:`SUSTAINED_PUNISHMENT`) and runs the growing
controller with them on the training runs: every seed SEED..SEED+SEEDS-1 in the built-in
office and in the generated training offices ``gen:0`` .. ``gen:WORLDS-1`` (docs/sim.md),
and the office seeds SEED..SEED+BROKEN_SEEDS-1 once more with each front sonar
(:data:`BROKEN_SONARS`) dead from half the run, so that a controller that cannot adapt to a
failed sensor scores lower. Its score is

    score = mean over all these runs of the average reward − CRASH_COST × mean crashes per run,

so that with the default cost 0.01 a run's 10 crashes weigh as much as 0.1 of average
reward (today's office runs earn ~0.2); with ``--crash-cap C`` a run's crashes count at most
C, so that one robot stuck at a wall (hundreds of crashes) cannot decide a trial. A study
keeps what its score was made of (training runs, cycles, crash cost and cap): continuing it
with other values is refused, since its trials would not be comparable. The search never
sees what the results are judged on: seeds 0..99 (Table 1 and its fresh seeds) and
validation worlds are refused (:data:`HELD_OUT_SEEDS`, :func:`sim.require_training_world`).

Reproducible and resumable: the study lives in OUT/search.db (Optuna's SQLite storage), the
sampler is seeded per trial (seed = SEED × 1000 + the number of finished trials) and sees
only the finished trials before it, so a study run again, interrupted or not, proposes the same
trials; a trial cut short is evaluated again first, with its runs that had finished reused
from OUT/runs (found by configuration hash, like every script). Each trial is a parent run in
MLflow (experiment "search") with its sampled keys as params ``trial.<key>`` and its score,
its runs nested under it, so that trials compare side by side in the UI. Writes
OUT/search.json (every trial: keys, score, metrics; the best trial) and OUT/search.md (the
trials by score) after each trial. See docs/reproduce.md.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from growsnn_torch import NetworkConfig
from reproduce import cli
from reproduce.config import (
    OFFICE,
    ConfigError,
    ExperimentConfig,
    parse_assignment,
    robot_network,
)
from reproduce.experiment import Plan, Report, run_script
from reproduce.parallel import Sweep
from reproduce.runner import RunResult
from reproduce.store import write_json, write_text
from reproduce.table1 import growth_summary, learning_summary

#: Seeds the results are reported on, never used to choose anything: Table 1's 0..49 and
#: the fresh seeds 50..99.
HELD_OUT_SEEDS = range(0, 100)

#: Trials (the first, the defaults', included) before TPE models the scores; the others draw
#: at random.
STARTUP_TRIALS = 10


@dataclass(frozen=True)
class Dimension:
    """One searched key: a float range (``log``: sampled on a log scale), an int range, or
    a choice among ``choices``."""

    low: float = 0.0
    high: float = 1.0
    log: bool = False
    integer: bool = False
    choices: tuple[Any, ...] = ()

    def distribution(self) -> Any:
        from optuna.distributions import (
            CategoricalDistribution,
            FloatDistribution,
            IntDistribution,
        )

        if self.choices:
            return CategoricalDistribution(self.choices)
        if self.integer:
            return IntDistribution(int(self.low), int(self.high), log=self.log)
        return FloatDistribution(self.low, self.high, log=self.log)


#: Not a configuration key: the sustained punishment |φ_j ρ_j| per cycle that negative growth
#: needs, θ_R⁻ (1 − δ_R). Eq. 10's leaky sum cannot go below φ_j ρ / (1 − δ_R) for the lowest
#: reward ρ that lasts (a held contact's −0.2), so θ_R⁻ drawn apart from δ_R would lie out of
#: reach in most of the space; drawn as this share, it lies within reach at every δ_R
#: (:func:`config_values` turns it into ``network.theta_R_negative``).
SUSTAINED_PUNISHMENT = "sustained_punishment"


def sustained_punishment(network: NetworkConfig) -> float:
    """The sustained punishment per cycle that ``network``'s negative growth needs:
    θ_R⁻ (1 − δ_R) (:func:`config_values` is its inverse)."""
    return network.theta_R_negative * (1.0 - network.reward_potential_decay)


#: The robot experiment's own θ_R⁻ (1 − δ_R): 0.2 up to rounding, the edge of reach, and the
#: top of the range, so that the defaults are a point of the space (:func:`default_values`).
_DEFAULT_SUSTAINED_PUNISHMENT = sustained_punishment(robot_network())

#: What the search varies: the learning and growth constants of Sects. 4-5 that the paper
#: leaves open, and the deviations that are switches (docs/model.md). Ranges bracket the
#: defaults by about an order of magnitude where the paper gives no scale.
SPACE: dict[str, Dimension] = {
    "network.eta_a": Dimension(0.005, 0.2, log=True),
    "network.eta_d": Dimension(0.005, 0.2, log=True),
    "network.prune_threshold": Dimension(0.02, 0.2),
    "network.activity_pivot": Dimension(0.03, 0.3, log=True),
    "network.phi_i_silent": Dimension(-1.0, -0.05),
    "network.theta_R_positive": Dimension(2.0, 60.0, log=True),
    SUSTAINED_PUNISHMENT: Dimension(0.02, _DEFAULT_SUSTAINED_PUNISHMENT, log=True),
    "network.reward_potential_decay": Dimension(0.9, 0.999),
    "network.young_cycles": Dimension(20, 2000, log=True, integer=True),
    "network.dendrite_active_threshold": Dimension(0.05, 0.6),
    "network.class_axon_rate": Dimension(0.0002, 0.02, log=True),
    "network.class_axons_where_punished": Dimension(choices=(True, False)),
    "network.reward_baseline_decay": Dimension(choices=(0.0, 0.99, 0.999)),
    "network.baseline_for_growth": Dimension(choices=(False, True)),
    "network.punishment_trace_gain": Dimension(0.5, 4.0),
    "network.punishment_trace_decay": Dimension(0.8, 0.98),
    "network.prune_unfireable": Dimension(choices=(False, True)),
    "network.local_inhibition_radius": Dimension(0.1, 1.0),
}

#: The front sonars that fail in the broken training runs (as in ``adapt.py sonar``).
BROKEN_SONARS = (1, 2)


@dataclass(frozen=True)
class Args(cli.CommonArgs):
    """Flags of this script (plus the common flags; ``--world``/``--map`` do not apply)."""

    trials: int = cli.flag(40, "finished trials the study should hold", cli.positive_int)
    seed: int = cli.flag(
        1000, "first seed of the training runs, and the sampler's seed", cli.non_negative_int
    )
    seeds: int = cli.flag(4, "seeds per training world", cli.positive_int)
    worlds: int = cli.flag(
        2, "generated training worlds gen:0.. besides the office", cli.non_negative_int
    )
    broken_seeds: int = cli.flag(
        2,
        "office seeds SEED.. whose runs also go with a front sonar (1, then 2) dead from half "
        "the run, scored with the others (0: none)",
        cli.non_negative_int,
    )
    crash_cost: float = cli.flag(0.01, "score lost per crash per run", float)
    crash_cap: int = cli.flag(
        0, "crashes of one run counted in the score at most (0: all)", cli.non_negative_int
    )
    study: str = cli.flag("robot", "name of the Optuna study in OUT/search.db", cli.name_text)


def training_worlds(count: int) -> list[str]:
    """The office, then ``gen:0`` .. ``gen:count-1``: all training worlds (docs/sim.md)."""
    return [OFFICE, *(f"gen:{w}" for w in range(count))]


def check_training_runs(seeds: Sequence[int], worlds: Sequence[str]) -> None:
    """Refuse (``ConfigError``) a held-out seed or a validation world."""
    from sim import require_training_world

    held = sorted(set(seeds) & set(HELD_OUT_SEEDS))
    if held:
        raise ConfigError(
            f"seed {held[0]} is held out (seeds {HELD_OUT_SEEDS.start}.."
            f"{HELD_OUT_SEEDS.stop - 1} judge the results); use --seed >= {HELD_OUT_SEEDS.stop}"
        )
    for world in worlds:
        try:
            require_training_world(world)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None


def config_values(values: Mapping[str, Any], base: ExperimentConfig) -> dict[str, Any]:
    """A trial's drawn values as configuration keys: :data:`SUSTAINED_PUNISHMENT` s becomes
    ``network.theta_R_negative`` = s / (1 − δ_R), with the trial's δ_R
    (``network.reward_potential_decay``, else the base's)."""
    out = {k: v for k, v in values.items() if k != SUSTAINED_PUNISHMENT}
    if SUSTAINED_PUNISHMENT in values:
        decay = out.get("network.reward_potential_decay", base.network.reward_potential_decay)
        out["network.theta_R_negative"] = values[SUSTAINED_PUNISHMENT] / (1.0 - decay)
    return out


def default_values(base: ExperimentConfig) -> dict[str, Any]:
    """``base``'s own values of the :data:`SPACE` keys (the sustained punishment from its
    θ_R⁻ and δ_R): a study's first trial, so that every study scores the configuration it
    starts from on its own training runs, and TPE starts from it."""
    out: dict[str, Any] = {}
    for key in SPACE:
        if key == SUSTAINED_PUNISHMENT:
            out[key] = sustained_punishment(base.network)
        else:
            section, name = key.split(".", 1)
            out[key] = getattr(getattr(base, section), name)
    return out


def trial_config(base: ExperimentConfig, values: Mapping[str, Any]) -> ExperimentConfig:
    """``base`` with a trial's keys set (:func:`config_values`)."""
    keys = config_values(values, base)
    return base.with_overrides([f"{k}={json.dumps(v)}" for k, v in sorted(keys.items())])


def score(results: Sequence[RunResult], crash_cost: float, crash_cap: int = 0) -> dict[str, float]:
    """The trial's score (see the module doc) and what it is made of, over all its runs;
    ``crash_cap`` > 0: a run's crashes count at most that many in the score (``crashes``
    stays the true mean)."""
    n = len(results)
    reward = sum(r.table1["average_reward"] for r in results) / n
    crashes = sum(r.table1["crashes"] for r in results) / n
    scored = crashes
    if crash_cap > 0:
        scored = sum(min(r.table1["crashes"], crash_cap) for r in results) / n
    growth, learning = growth_summary(results), learning_summary(results)
    return {
        "score": reward - crash_cost * scored,
        "average_reward": reward,
        "crashes": crashes,
        "hidden_neurons": growth["hidden_neurons_mean"],
        "learned_inhibition_fraction": growth["learned_inhibition_fraction"],
        "reward_improved_fraction": learning["reward_improved_fraction"],
        "crash_rate_fell_fraction": learning["crash_rate_fell_fraction"],
    }


def sampler(seed: int, index: int) -> Any:
    """The sampler of the ``index``-th trial (counting finished trials): its draws depend
    only on the seed, the index and the finished trials, so a resumed study proposes what an
    uninterrupted one would."""
    import optuna

    return optuna.samplers.TPESampler(seed=seed * 1000 + index, n_startup_trials=STARTUP_TRIALS)


def open_study(path: Path, name: str) -> Any:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = optuna.storages.RDBStorage(f"sqlite:///{path}")
    return optuna.create_study(
        study_name=name, storage=storage, direction="maximize", load_if_exists=True
    )


def check_objective(study: Any, objective: Mapping[str, Any]) -> None:
    """Keep ``objective`` (what a trial's score is made of) with a new study; refuse
    (``ConfigError``) one that was scored otherwise."""
    held = study.user_attrs.get("objective")
    if held is None:
        if study.get_trials(deepcopy=False):  # (a study from before objectives were kept)
            return
        study.set_user_attr("objective", dict(objective))
        return
    for key, value in objective.items():
        if held.get(key) != value:
            raise ConfigError(
                f"{key}={json.dumps(value)}: study {study.study_name!r} was scored with "
                f"{json.dumps(held.get(key))}; use the same value or another --study"
            )


def finished(study: Any) -> list[Any]:
    """The study's finished trials, in the order they were asked for."""
    import optuna

    states = (optuna.trial.TrialState.COMPLETE,)
    return sorted(study.get_trials(deepcopy=False, states=states), key=lambda t: t.number)


def next_trial(study: Any, seed: int) -> tuple[int, Any]:
    """The next trial and its index (how many trials finished before it). A trial an
    interruption cut short is marked failed and asked for again with its keys."""
    import optuna

    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        study.tell(t.number, state=optuna.trial.TrialState.FAIL)
        study.enqueue_trial(t.params)
    index = len(finished(study))
    study.sampler = sampler(seed, index)
    return index, study.ask({k: d.distribution() for k, d in SPACE.items()})


def trial_rows(study: Any) -> list[dict[str, Any]]:
    return [
        {"trial": i, "score": t.value, "keys": t.params, "metrics": t.user_attrs}
        for i, t in enumerate(finished(study))
    ]


def render_markdown(rows: Sequence[dict[str, Any]]) -> str:
    keys = list(SPACE)
    head = ["trial", "score", "reward", "crashes", "hidden", "sonar late share"]
    head += [k.split(".")[-1] for k in keys]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in sorted(rows, key=lambda r: -r["score"]):
        m = row["metrics"]
        cells = [str(row["trial"]), f"{row['score']:.4f}", f"{m['average_reward']:.3f}"]
        cells += [f"{m['crashes']:.1f}", f"{m['hidden_neurons']:.1f}"]
        share = m.get("sonar_late_share")
        cells.append("—" if share is None else f"{share:.2f}")
        cells += [_cell(row["keys"].get(k)) for k in keys]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def main(argv: Sequence[str] | None = None) -> None:
    parser, args = cli.parse_args(Args, argv, "search.py", __doc__)
    if args.map is not None or args.world is not None:
        parser.fail("--map/--world: the search runs on its training worlds (--worlds)")
    if not math.isfinite(args.crash_cost) or args.crash_cost < 0:
        parser.fail(f"--crash-cost {args.crash_cost}: expected a finite number >= 0")
    if args.broken_seeds > args.seeds:
        parser.fail(
            f"--broken-seeds {args.broken_seeds}: expected at most --seeds {args.seeds} (each "
            "broken run is compared with its intact twin, the office run of its seed)"
        )
    base = cli.experiment_config(parser, args)
    seeds = list(range(args.seed, args.seed + args.seeds))
    worlds = training_worlds(args.worlds)
    try:
        check_training_runs(seeds, worlds)
        searched = config_values(dict.fromkeys(SPACE, 0.0), base)  # (the keys a trial sets)
        fixed = set(searched) & {parse_assignment(text)[0] for text in args.set}
        if fixed:
            raise ConfigError(f"--set {sorted(fixed)[0]}: that key is searched; leave it out")
    except ConfigError as exc:
        parser.fail(str(exc))
    if args.dry_run:
        _run_trial(args, base, worlds, seeds, {}, number=0)  # prints the plan and exits
    (args.out / "trials").mkdir(parents=True, exist_ok=True)
    study = open_study(args.out / "search.db", args.study)
    objective = {"worlds": worlds, "seeds": seeds, "cycles": base.cycles}
    objective |= {"broken_seeds": args.broken_seeds, "crash_cost": args.crash_cost}
    objective |= {"crash_cap": args.crash_cap, "set": sorted(args.set)}
    try:
        check_objective(study, objective)
    except ConfigError as exc:
        parser.fail(str(exc))
    if not study.get_trials(deepcopy=False):
        study.enqueue_trial(default_values(base))  # trial 0: the configuration searched from
    while len(trial_rows(study)) < args.trials:
        index, trial = next_trial(study, args.seed)
        metrics = _run_trial(args, base, worlds, seeds, trial.params, index)
        for name, value in metrics.items():
            trial.set_user_attr(name, value)
        study.tell(trial, metrics["score"])
        rows = trial_rows(study)
        best = max(rows, key=lambda r: r["score"])
        doc = {"study": args.study, "space": {k: vars(d) for k, d in SPACE.items()}}
        doc |= objective | {"broken_sonars": list(BROKEN_SONARS)}
        doc |= {"base": base.to_dict(), "best": best}
        write_json(args.out / "search.json", doc | {"trials": rows})
        write_text(args.out / "search.md", render_markdown(rows))
        print(f"trial {index}: score {metrics['score']:.4f} (best: trial {best['trial']})")


def broken_configs(office: ExperimentConfig, cycles: int) -> dict[str, ExperimentConfig]:
    """The office trial config with each of :data:`BROKEN_SONARS` dead from half the run, by
    label (``adapt.py sonar``'s labels)."""
    from reproduce.adapt import INTACT, sonar_configs

    configs = sonar_configs(office, BROKEN_SONARS, "dead", cycles // 2)
    del configs[INTACT]
    return configs


def sonar_share(broken: Sequence[RunResult], intact: Sequence[RunResult]) -> float | None:
    """The broken runs' mean reward over the last quarter of the run, as a share of their
    intact twins' (the intact run of the same seed): ``adapt.py sonar``'s late share; None
    when the twins earn nothing there."""
    from reproduce.adapt import window_mean

    twins = {r.seed: r for r in intact}

    def late(r: RunResult) -> float:
        reward = r.records.cycle["reward"]
        return window_mean(reward, len(reward) - max(1, len(reward) // 4), len(reward))

    mine = sum(late(r) for r in broken)
    theirs = sum(late(twins[r.seed]) for r in broken)
    return mine / theirs if theirs > 0 else None


def _run_trial(
    args: Args,
    base: ExperimentConfig,
    worlds: Sequence[str],
    seeds: Sequence[int],
    values: Mapping[str, Any],
    number: int,
) -> dict[str, Any]:
    configs = {w: trial_config(base.replace(world=w), values) for w in worlds}
    broken = broken_configs(configs[OFFICE], base.cycles) if args.broken_seeds else {}
    broken_seeds = range(args.seed, args.seed + args.broken_seeds)
    plan = Plan.of_variants(
        "search",
        "constants search",
        f"search {args.study} trial {number}",
        configs | broken,
        seeds,
        params={"study": args.study, "trial": number, "set": list(args.set)}
        | {f"trial.{k}": v for k, v in values.items()},
        parent_tags={"study": args.study, "trial": str(number)},
    )
    jobs = [(c, s) for c in configs.values() for s in seeds]
    plan = replace(plan, jobs=jobs + [(c, s) for c in broken.values() for s in broken_seeds])
    found: dict[str, Any] = {}

    def build(sweep: Sweep) -> Report:
        found.update(score(sweep.results, args.crash_cost, args.crash_cap))
        if broken:
            found["sonar_late_share"] = sonar_share(
                [r for r in sweep.results if r.config.env.faults],
                [
                    r
                    for r in sweep.results
                    if r.config.env.world == OFFICE and not r.config.env.faults
                ],
            )
        doc = {"trial": number, "keys": dict(values), "metrics": found}
        return Report(found, doc, args.out / "trials" / f"trial_{number:04d}.json")

    run_script(plan, args, build)
    return found


if __name__ == "__main__":
    main()
