"""An ablation sweep: a grid over configuration keys x seeds, on the local pool or a Ray cluster.

    python reproduce/sweep.py --grid theta_R_positive=10,20 eta_a=0.01,0.02 --seeds 3
    python reproduce/sweep.py --grid theta_R=10,20,40 --seeds 5   # θ_R: both thresholds
    python reproduce/sweep.py --grid network.local_inhibition=false,true reward=run1,run3 \\
        --seeds 20 --executor ray --ray-address ray://head:10001

Each ``--grid KEY=V1,V2,...`` is one axis; the grid is every combination of the axes' values,
and every grid point runs the same seeds SEED..SEED+SEEDS-1 of the growing controller. KEY is
anything ``--set`` takes (``network.eta_a``, ``reward``, ``coding.motor_gain``, ...) or a
short form: a field name found in exactly one section (``eta_a`` = ``network.eta_a``). Values
are read as ``--set`` reads them (JSON; commas inside [...] or {...} do not split). Resumable
like table1.py: finished runs under OUT/runs are reused. Writes OUT/sweep.json, OUT/sweep.md
(per grid point: mean ± 95% CI over seeds of the Table 1 rows and the late reward) and
OUT/sweep.png (per grid point: the smoothed reward, mean over seeds with a 95% band). Tracked
in MLflow (experiment "sweep": a parent run per sweep, a nested run per grid point and seed)
unless --no-mlflow. See docs/cluster.md.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from reproduce import cli, paper
from reproduce.config import ADDED_KEYS, SECTIONS, ConfigError, ExperimentConfig, flatten
from reproduce.curves import Curve, curve
from reproduce.experiment import Plan, Report, reuse_line, run_script
from reproduce.parallel import Sweep
from reproduce.runner import TABLE1_ROWS, RunResult, table1_row

#: What the summary reports per grid point: Table 1's rows, then the late reward.
SUMMARY_ROWS = (*TABLE1_ROWS, "late_reward")
LABELS = {**paper.TABLE1_LABELS, "late_reward": "Late reward"}


@dataclass(frozen=True)
class Args(cli.CommonArgs):
    """Flags of this script (plus the common flags)."""

    grid: tuple[str, ...] = cli.flag(
        (), "grid axes, KEY=V1,V2,... each (keys as --set takes them, or a field name)"
    )
    seeds: int = cli.flag(3, "seeds per grid point, the same for every point", cli.positive_int)


# ---------------------------------------------------------------------- the grid
#: Grid axes that set several keys to one value: the paper's θ_R names both growth thresholds
#: (Sect. 5: "different thresholds for positive and negative feedback are possible").
ALIASES: dict[str, tuple[str, ...]] = {
    "network.theta_R": ("network.theta_R_positive", "network.theta_R_negative"),
}


def resolve_key(key: str, base: ExperimentConfig) -> str:
    """``key`` as ``--set`` names it: a full key stays; a bare field name of exactly one
    section becomes ``section.field``. Unknown or ambiguous keys raise :class:`ConfigError`."""
    data = base.to_dict()
    if key in ALIASES or f"network.{key}" in ALIASES:
        return key if key in ALIASES else f"network.{key}"
    if "." in key or key in data:
        return key  # with_overrides checks it
    found = [f"{s}.{key}" for s in SECTIONS if key in data[s]]
    if len(found) == 1:
        return found[0]
    if found:
        raise ConfigError(f"--grid {key}: ambiguous config key, say which: {', '.join(found)}")
    raise ConfigError(
        f"unknown config key {key!r}: not a top-level key ({', '.join(data)}) "
        f"nor a field of {', '.join(SECTIONS)}"
    )


def _targets(key: str) -> tuple[str, ...]:
    """The configuration keys a (resolved) grid key sets."""
    return ALIASES.get(key, (key,))


def split_values(text: str) -> list[str]:
    """``"1,[2,3],{"a":4}"`` → ``["1", "[2,3]", '{"a":4}']``: commas split except inside
    brackets, braces or double quotes."""
    out, depth, quoted, start = [], 0, False, 0
    for i, ch in enumerate(text):
        if ch == '"':
            quoted = not quoted
        elif not quoted and ch in "[{":
            depth += 1
        elif not quoted and ch in "]}":
            depth -= 1
        elif not quoted and depth == 0 and ch == ",":
            out.append(text[start:i])
            start = i + 1
    out.append(text[start:])
    return [v.strip() for v in out]


def parse_grid(
    axes: Sequence[str], base: ExperimentConfig, fixed: Sequence[str] = ()
) -> tuple[dict[str, list[str]], list[tuple[dict[str, Any], ExperimentConfig]]]:
    """The axes (resolved key → value texts) and every grid point as (key → normalised value,
    its config), the last axis varying fastest. ``fixed``: the ``--set`` keys, which may not
    be grid axes too. Any mistake raises :class:`ConfigError` with one line."""
    if not axes:
        raise ConfigError("--grid: give at least one axis, e.g. --grid network.eta_a=0.01,0.02")
    set_keys = {t for a in fixed for t in _targets(resolve_key(a.partition("=")[0].strip(), base))}
    grid: dict[str, list[str]] = {}
    covered: set[str] = set()
    for axis in axes:
        name, sep, values = axis.partition("=")
        if not sep or not name.strip() or not values.strip():
            raise ConfigError(f"--grid {axis!r}: expected KEY=V1,V2,...")
        key = resolve_key(name.strip(), base)
        targets = _targets(key)
        if covered & set(targets):
            raise ConfigError(f"--grid: {key} is given twice (or as part of {', '.join(ALIASES)})")
        if set_keys & set(targets):
            raise ConfigError(f"--grid {key}: also set with --set; give it in one place")
        covered |= set(targets)
        texts = split_values(values)
        if any(not t for t in texts):
            raise ConfigError(f"--grid {axis!r}: an empty value")
        grid[key] = texts
    points, seen = [], {}
    for combo in itertools.product(*grid.values()):
        config = base.with_overrides(
            [f"{t}={v}" for k, v in zip(grid, combo, strict=True) for t in _targets(k)]
        )
        # (the stored form leaves out a key added later at the value its absence means)
        flat = {**ADDED_KEYS, **flatten(config.to_dict())}
        values = {k: flat[_targets(k)[0]] for k in grid}
        h = config.config_hash()
        if h in seen:
            raise ConfigError(f"--grid: {seen[h]} and {values} are the same configuration")
        seen[h] = values
        points.append((values, config))
    return grid, points


def point_label(values: dict[str, Any]) -> str:
    """``network.eta_a=0.01, reward=run1`` → ``eta_a=0.01, reward=run1`` (short names)."""
    return ", ".join(f"{k.rpartition('.')[2]}={value_text(v)}" for k, v in values.items())


def value_text(value: Any) -> str:
    """A grid value as text: strings as they are, anything else as JSON (as MLflow params)."""
    return value if isinstance(value, str) else json.dumps(value)


# ---------------------------------------------------------------------- the summary
def mean_ci(values: Sequence[float]) -> dict[str, Any]:
    """Mean, half-width of its 95% Student-t interval (None for one value), min, max, n."""
    from scipy import stats

    n = len(values)
    mean = math.fsum(values) / n
    half = None
    if n > 1:
        sd = math.sqrt(math.fsum((v - mean) ** 2 for v in values) / (n - 1))
        half = float(stats.t.ppf(0.975, n - 1) * sd / math.sqrt(n))
    return {"mean": mean, "ci95": half, "min": min(values), "max": max(values), "n": n}


def run_value(result: RunResult, row: str) -> float:
    t = result.table1
    return float(t["extra"]["reward_last_quarter"] if row == "late_reward" else t[row])


def build_doc(
    args: Args,
    base: ExperimentConfig,
    grid: dict[str, list[str]],
    points: Sequence[tuple[dict[str, Any], ExperimentConfig]],
    results: Sequence[Sequence[RunResult]],
) -> dict[str, Any]:
    return {
        "grid": grid,
        "seeds": cli.seeds(args.seed, args.seeds),
        "cycles": args.cycles,
        "executor": args.executor,
        "ci": "mean ± half-width of the 95% Student-t interval over seeds",
        "config": base.to_dict(),
        "config_hash": base.config_hash(),
        "points": [
            {
                "label": point_label(values),
                "values": values,
                "config_hash": config.config_hash(),
                "summary": {
                    row: mean_ci([run_value(r, row) for r in runs]) for row in SUMMARY_ROWS
                },
                "reward_improved": sum(bool(r.table1["extra"]["reward_improved"]) for r in runs),
                "runs": [table1_row(r) for r in runs],
            }
            for (values, config), runs in zip(points, results, strict=True)
        ],
    }


def _pm(s: dict[str, Any]) -> str:
    half = "" if s["ci95"] is None else f" ± {s['ci95']:.3g}"
    return f"{s['mean']:.3g}{half}"


def render_markdown(doc: dict[str, Any]) -> str:
    keys = list(doc["grid"])
    head = [k.rpartition(".")[2] for k in keys] + ["n"] + [LABELS[r] for r in SUMMARY_ROWS]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for p in doc["points"]:
        cells = [value_text(p["values"][k]) for k in keys] + [str(len(p["runs"]))]
        cells += [_pm(p["summary"][r]) for r in SUMMARY_ROWS]
        out.append("| " + " | ".join(cells) + " |")
    seeds = doc["seeds"]
    out += [
        "",
        f"{len(doc['points'])} grid points x {len(seeds)} seeds ({seeds[0]}..{seeds[-1]}) x "
        f"{doc['cycles']} cycles; {doc['ci']}. Late reward: mean reward of the last quarter.",
        "Grid: " + "; ".join(f"{k} = {', '.join(v)}" for k, v in doc["grid"].items()) + ".",
    ]
    return "\n".join(out) + "\n"


def plot_sweep(curves: dict[str, Curve], doc: dict[str, Any], path: Path) -> None:
    """One panel per grid point: its smoothed reward (mean over seeds, 95% band, seeds thin)."""
    from matplotlib.figure import Figure

    n = len(curves)
    cols = min(n, 3)
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(4.2 * cols, 3.0 * rows), layout="constrained")  # room for the titles
    axes = fig.subplots(rows, cols, squeeze=False, sharex=True, sharey=True).ravel()
    for ax, (label, c), p in zip(axes, curves.items(), doc["points"], strict=False):
        for seed_curve in c.per_seed:
            ax.plot(c.cycles, seed_curve, color="C0", lw=0.5, alpha=0.3)
        ax.plot(c.cycles, c.mean, color="C0", lw=1.6)
        if len(c.per_seed) > 1:
            ax.fill_between(c.cycles, c.lo, c.hi, color="C0", alpha=0.2, lw=0)
        ax.axhline(0.0, color="0.3", lw=0.6)
        ax.locator_params(axis="x", nbins=4)  # 20000-cycle labels must not run together
        s = p["summary"]
        ax.set_title(
            f"{label}\nlate reward {_pm(s['late_reward'])}, crashes {_pm(s['crashes'])}",
            fontsize="small",
        )
    for i, ax in enumerate(axes):
        if i >= n:
            ax.set_visible(False)
        elif i + cols >= n:  # nothing below it: its own cycle axis
            ax.xaxis.set_tick_params(labelbottom=True)
            ax.set_xlabel("control cycle")
    for ax in axes[::cols]:
        ax.set_ylabel("reward (smoothed)")
    fig.suptitle(
        f"sweep: {len(doc['seeds'])} seeds x {doc['cycles']} cycles per point "
        "(mean over seeds, 95% band)",
        fontsize="medium",
    )
    fig.savefig(path, dpi=110, bbox_inches="tight")


# ---------------------------------------------------------------------- main
def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser, args = cli.parse_args(Args, argv, "sweep.py", __doc__)
    base = cli.experiment_config(parser, args, controller="growsnn")
    try:
        grid, points = parse_grid(args.grid, base, args.set)
    except ConfigError as exc:
        parser.fail(str(exc))
    seeds = cli.seeds(args.seed, args.seeds)
    tags_of = {}  # config hash -> the tags of its runs: the grid point's values
    for values, config in points:
        tags = {f"grid.{k}": value_text(v) for k, v in values.items()}
        tags_of[config.config_hash()] = tags | {"variant": point_label(values)}
    plan = Plan(
        "sweep",
        "ablation sweep",
        f"sweep-{len(points)}x{args.seeds}x{args.cycles}",
        base=base,
        jobs=[(config, s) for _, config in points for s in seeds],
        params=cli.args_dict(args),
        tags_of=lambda r: tags_of[r.config.config_hash()],
        parent_tags={"grid": json.dumps(grid)},
        desc="sweep",
        label_of=lambda c: tags_of[c.config_hash()]["variant"],
    )
    paths = [args.out / "sweep.json", args.out / "sweep.md", args.out / "sweep.png"]

    def build(sweep: Sweep) -> Report:
        n = len(seeds)
        results = [sweep.results[i : i + n] for i in range(0, len(plan.jobs), n)]
        doc = build_doc(args, base, grid, points, results)
        curves = {
            p["label"]: curve([r.records.cycle["reward"] for r in runs])
            for p, runs in zip(doc["points"], results, strict=True)
        }
        plot_sweep(curves, doc, paths[2])
        summary = {
            f"{p['label']}.{row}.{stat}": p["summary"][row][stat]
            for p in doc["points"]
            for row in SUMMARY_ROWS
            for stat in ("mean", "ci95")
        }
        return Report(summary, doc, paths[0], {paths[1]: render_markdown(doc)}, paths)

    done = run_script(plan, args, build)
    sweep, doc = done.sweep, done.report.doc
    assert doc is not None

    print(f"sweep: {len(points)} grid points x {args.seeds} seeds x {args.cycles} cycles")
    print(reuse_line(sweep, args.out))
    print(render_markdown(doc), end="")
    print(f"wrote {', '.join(str(p) for p in paths)}")
    return doc


if __name__ == "__main__":
    main()
