"""What Figures 5 and 6 share: variants x seeds → reward curves, a band, a test, outputs.

Each variant is one :class:`ExperimentConfig`; every variant runs the same seeds. The figure
shows the smoothed reward of each variant (mean over seeds, 95% band, thin per-seed lines);
the JSON holds the curves' data, every run's late reward and Table 1 values, and the test of
the difference in late reward between two named variants; :func:`figure_holds` judges from
it whether the figure shows what the paper says.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from . import cli
from .config import ExperimentConfig
from .curves import (
    ALPHA,
    LATE_FRACTION,
    POSITIVE_LEVEL,
    SMOOTH_WINDOW,
    Curve,
    compare,
    curve,
    describe_test,
    late_reward,
    positive_share,
)
from .experiment import Plan, Report, reuse_line, run_script
from .parallel import Sweep
from .plots import plot_curves
from .runner import RunResult, table1_row


def run_figure(
    name: str,
    paper_ref: str,
    title: str,
    variants: Mapping[str, ExperimentConfig],
    test_pair: tuple[str, str],
    args: Any,
    metric_keys: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """Run every variant on seeds ``args.seed .. args.seed + args.seeds - 1``; write
    ``OUT/<name>.png`` and ``OUT/<name>.json``; track in MLflow (experiment ``name``).
    ``metric_keys``: label -> the variant's part of the parent run's metric names
    (``late_reward.<key>.mean``); default the label."""
    keys = {label: (metric_keys or {}).get(label, label) for label in variants}
    seeds = cli.seeds(args.seed, args.seeds)
    run_name = f"{name}-{args.seeds}seeds-{args.cycles}"
    plan = Plan.of_variants(name, paper_ref, run_name, variants, seeds, cli.args_dict(args))
    png, js = args.out / f"{name}.png", args.out / f"{name}.json"

    def build(sweep: Sweep) -> Report:
        doc, curves = evaluate_figure(variants, sweep.results, test_pair, seeds)
        plot_curves(curves, f"{title}\n{describe_test(doc['test'])}", png)
        summary = {
            f"{stat}.{keys[k]}.mean": v["mean"]
            for stat in ("late_reward", "late_positive_share")
            for k, v in doc[stat].items()
        }
        summary |= {f"test.{k}": doc["test"][k] for k in ("welch_p", "mannwhitney_p", "difference")}
        return Report(summary, doc, js, artifacts=[png, js])

    done = run_script(plan, args, build)
    sweep, doc = done.sweep, done.report.doc
    assert doc is not None

    print(f"{paper_ref}: {len(variants)} variants x {args.seeds} seeds x {args.cycles} cycles")
    print(reuse_line(sweep, args.out))
    for label, v in doc["late_reward"].items():
        per_seed = ", ".join(f"{x:.3f}" for x in v["per_seed"])
        print(f"  {label:>28}: late reward mean {v['mean']:.3f}  (per seed: {per_seed})")
    for label, v in doc["late_positive_share"].items():
        print(
            f"  {label:>28}: share of the last quarter above {POSITIVE_LEVEL} (smoothed) "
            f"{v['mean']:.2f}"
        )
    print(describe_test(doc["test"]))
    print(
        f"{paper_ref} holds ({test_pair[0]} ends highest, Welch p < {ALPHA}): "
        f"{'yes' if figure_holds(doc, test_pair) else 'no'}"
    )
    print(f"wrote {png}, {js}")
    return doc


def evaluate_figure(
    variants: Mapping[str, ExperimentConfig],
    results: Sequence[RunResult],
    test_pair: tuple[str, str],
    seeds: Sequence[int],
) -> tuple[dict[str, Any], dict[str, Curve]]:
    """The figure's document (:func:`figure_doc`) and its curves, from ``results`` holding
    every variant's runs (any other runs among them are left out)."""
    by_variant = {
        label: [r for r in results if r.config == config] for label, config in variants.items()
    }
    curves = {
        label: curve([r.records.cycle["reward"] for r in runs])
        for label, runs in by_variant.items()
    }
    return figure_doc(by_variant, curves, variants, test_pair, seeds), curves


def figure_holds(doc: Mapping[str, Any], test_pair: tuple[str, str]) -> bool:
    """Whether the figure shows what the paper says of it: the first variant of ``test_pair``
    (Fig. 5: Run 3; Fig. 6: local inhibition) has the highest mean late reward of all the
    variants, and its difference from the second is significant (Welch's two-sided p below
    :data:`reproduce.curves.ALPHA`)."""
    best, _ = test_pair
    late = {label: v["mean"] for label, v in doc["late_reward"].items()}
    p = doc["test"]["welch_p"]
    others = [m for label, m in late.items() if label != best]
    return bool(late[best] > max(others) and p is not None and p < ALPHA)


def figure_doc(
    by_variant: Mapping[str, Sequence[RunResult]],
    curves: Mapping[str, Curve],
    variants: Mapping[str, ExperimentConfig],
    test_pair: tuple[str, str],
    seeds: Sequence[int],
) -> dict[str, Any]:
    """The figure's JSON: curves, late rewards, the test, each run's Table 1 values."""
    late = {
        label: [late_reward(r.records.cycle["reward"]) for r in runs]
        for label, runs in by_variant.items()
    }
    positive = {
        label: [positive_share(r.records.cycle["reward"]) for r in runs]
        for label, runs in by_variant.items()
    }
    a, b = test_pair
    return {
        "seeds": list(seeds),
        "smooth_window": SMOOTH_WINDOW,
        "late_fraction": LATE_FRACTION,
        "curves": {label: c.to_dict() for label, c in curves.items()},
        "late_reward": _per_seed_and_mean(late),
        "positive_level": POSITIVE_LEVEL,
        "late_positive_share": _per_seed_and_mean(positive),
        "test": compare(late[a], late[b], a, b),
        "runs": {label: [table1_row(r) for r in runs] for label, runs in by_variant.items()},
        "configs": {label: c.to_dict() for label, c in variants.items()},
        "config_hashes": {label: c.config_hash() for label, c in variants.items()},
    }


def _per_seed_and_mean(values: Mapping[str, list[float]]) -> dict[str, dict[str, Any]]:
    return {
        label: {"per_seed": per_seed, "mean": sum(per_seed) / len(per_seed)}
        for label, per_seed in values.items()
    }


__all__ = ["evaluate_figure", "figure_doc", "figure_holds", "run_figure"]
