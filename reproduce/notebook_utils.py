"""What the ablation notebooks in ``notebooks/`` share: run variants x seeds into MLflow, read
the runs back, turn their metric histories into curves, and measure a sensor failure.

The notebooks plot only what they read back from the tracking store, never the in-memory
results, so a figure shows what anyone opening the MLflow UI would find::

    parent = run_variants("local_inhibition", "notebook-local-inhibition", "Fig. 6",
                          {"on": on, "off": off}, seeds=[0, 1, 2], out_dir="out")
    runs = child_runs(parent)                           # one row per (variant, seed)
    curves = metric_curves(runs)                        # variant -> reproduce.curves.Curve
    plot_curves(curves, "local inhibition", "figures/local_inhibition.png")

Runs go through :func:`reproduce.parallel.run_many` (stored under ``out_dir/runs``, reused when
the same (config, seed) was run before) and :class:`reproduce.tracking.Tracker` (a parent run
with one nested run per (variant, seed), the project's tags plus ``notebook`` and
``variant``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .config import ExperimentConfig
from .curves import SMOOTH_WINDOW, Curve, curve
from .executors import Executor, LocalExecutor
from .experiment import Plan, Report, run_experiment
from .gitinfo import CODE_PATHS, short_commit
from .parallel import Sweep
from .plots import mark_cycle
from .tracking import Tracker, probe, tracking_uri

if TYPE_CHECKING:
    import pandas as pd

#: The reward curve each nested run carries (trailing mean over ``SMOOTH_WINDOW`` cycles).
REWARD_METRIC = "reward_smoothed"
#: Late reward of a run as read back: mean reward of its last quarter (Table 1 extra).
LATE_METRIC = "metrics.table1.reward_last_quarter"


def run_variants(
    notebook: str,
    experiment: str,
    paper: str,
    variants: Mapping[str, ExperimentConfig],
    seeds: Sequence[int],
    out_dir: str | os.PathLike[str],
    workers: int | None = 1,
    uri: str | None = None,
    args: Mapping[str, Any] | None = None,
    progress: bool = False,
    executor: Executor | None = None,
) -> str:
    """Run every variant on every seed and log it: returns the MLflow parent run id.

    Parent run: params = the first variant's full config + ``args.*`` (the notebook's
    parameters); tags = the project's (``paper``, ``git_commit``, ...) + ``notebook``; summary
    metrics ``late_reward.<variant>.mean`` (the variant's label as
    :func:`reproduce.tracking.metric_name` maps it). Nested runs: tags ``variant`` and
    ``notebook``. Run again with the same variants, seeds and ``out_dir``, it logs nothing
    twice: the parent run is found again by its reproduction key.
    ``executor``: where the runs execute (:mod:`reproduce.executors`, e.g. a
    ``RayExecutor()``); default the local process pool of ``workers`` processes, each
    stepping its share of a variant's seeds as one batch (``--batch auto``). A tracking
    store that cannot be used raises :class:`reproduce.tracking.TrackingUnavailable` before
    any run (:func:`reproduce.tracking.probe`: a server must answer within seconds).
    """
    if not variants:
        raise ValueError("run_variants: no variants")
    probe(uri)
    seeds = [int(s) for s in seeds]
    cycles = {c.cycles for c in variants.values()}
    label_of = {c.config_hash(): label for label, c in variants.items()}
    params = {"notebook": notebook, "variants": list(variants), "seeds": list(seeds)}
    plan = Plan.of_variants(
        experiment,
        paper,
        f"{notebook}-{len(seeds)}seeds-{'/'.join(str(c) for c in sorted(cycles))}",
        variants,
        seeds,
        params | dict(args or {}),
        run_tags={"notebook": notebook},
        parent_tags={"notebook": notebook},
        desc=notebook,
        log_live=False,
    )

    def build(sweep: Sweep) -> Report:
        late: dict[str, list[float]] = {label: [] for label in variants}
        for result in sweep.results:
            late[label_of[result.config.config_hash()]].append(
                result.table1["extra"]["reward_last_quarter"]
            )
        return Report({f"late_reward.{k}.mean": float(np.mean(v)) for k, v in late.items()})

    if executor is None:
        executor = LocalExecutor(workers, batch=True)
    done = run_experiment(
        plan, lambda: Tracker(experiment, paper=paper, uri=uri), out_dir, build,
        seed=seeds[0] if seeds else 0, executor=executor, workers=workers, progress=progress,
    )  # fmt: skip
    sweep, parent = done.sweep, done.parent_run_id
    print(
        f"{notebook}: {len(variants)} variants x {len(seeds)} seeds "
        f"(ran {sweep.ran}, reused {sweep.skipped} from {Path(out_dir) / 'runs'}); "
        f"MLflow parent run {parent} in experiment {experiment!r} at {tracking_uri(uri)}"
    )
    return parent


def child_runs(parent_run_id: str, uri: str | None = None, experiment: str | None = None):
    """The nested runs of ``parent_run_id``, read back with ``mlflow.search_runs``: a
    DataFrame sorted by variant order of creation and seed, with an int ``seed`` column."""
    import mlflow

    mlflow.set_tracking_uri(tracking_uri(uri))
    kwargs: dict[str, Any] = {"search_all_experiments": True}
    if experiment is not None:
        kwargs = {"experiment_names": [experiment]}
    runs = mlflow.search_runs(
        filter_string=f"tags.mlflow.parentRunId = '{parent_run_id}'",
        order_by=["attributes.start_time ASC"],
        max_results=10_000,
        **kwargs,
    )
    runs["seed"] = runs["tags.seed"].astype(int)
    return runs.reset_index(drop=True)


def metric_histories(
    runs: pd.DataFrame, metric: str = REWARD_METRIC, uri: str | None = None
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """run id -> (steps, values) of ``metric``, read back from the store (sorted by step)."""
    from mlflow import MlflowClient

    client = MlflowClient(tracking_uri=tracking_uri(uri))
    out = {}
    for run_id in runs["run_id"]:
        points = sorted((m.step, m.value) for m in client.get_metric_history(run_id, metric))
        steps, values = zip(*points, strict=True) if points else ((), ())
        out[run_id] = (np.asarray(steps, dtype=np.int64), np.asarray(values, dtype=np.float64))
    return out


def metric_curves(
    runs: pd.DataFrame,
    by: str = "tags.variant",
    metric: str = REWARD_METRIC,
    uri: str | None = None,
    histories: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
) -> dict[str, Curve]:
    """Group -> :class:`reproduce.curves.Curve` (mean over the group's runs, 95% t-band, per-run
    lines) of an already smoothed metric history, at its logged steps (cycle numbers).

    Groups come in the order they first appear in ``runs``."""
    histories = histories if histories is not None else metric_histories(runs, metric, uri)
    out = {}
    for label in dict.fromkeys(runs[by]):
        ids = runs.loc[runs[by] == label, "run_id"]
        out[str(label)] = stack_curve([histories[i] for i in ids])
    return out


def stack_curve(histories: Sequence[tuple[np.ndarray, np.ndarray]]) -> Curve:
    """Mean and 95% band over runs of (steps, values) histories logged at the same steps."""
    n = min(len(s) for s, _ in histories)
    steps = histories[0][0][:n]
    for s, _ in histories:
        if not np.array_equal(s[:n], steps):
            raise ValueError("stack_curve: the runs were logged at different steps")
    c = curve([v[:n] for _, v in histories], window=1, points=n)  # window 1: no re-smoothing
    c.cycles = steps[c.cycles - 1]
    return c


def by_group(runs: pd.DataFrame, column: str, by: str = "tags.variant") -> dict[str, list[float]]:
    """Group -> the values of ``column`` (e.g. :data:`LATE_METRIC`), groups in order of
    appearance, runs in row order."""
    return {str(k): g[column].astype(float).tolist() for k, g in runs.groupby(by, sort=False)}


def summarize(
    runs: pd.DataFrame, columns: Mapping[str, str], by: str = "tags.variant"
) -> pd.DataFrame:
    """Per group: ``n`` and, for each ``name: column``, the mean and the half-width of its 95%
    t-interval (``<name> ±95%``; nan for a single run)."""
    import pandas as pd
    from scipy import stats

    rows = {}
    for label, g in runs.groupby(by, sort=False):
        row: dict[str, float] = {"n": len(g)}
        for name, col in columns.items():
            v = g[col].astype(float).to_numpy()
            half = math.nan
            if len(v) > 1:
                half = float(stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / math.sqrt(len(v)))
            row[name], row[f"{name} ±95%"] = float(v.mean()), half
        rows[str(label)] = row
    return pd.DataFrame.from_dict(rows, orient="index")


def params_float(runs: pd.DataFrame, key: str) -> pd.Series:
    """A config param of each run (``network.eta_a`` ...) as float; params are JSON text."""
    return runs[f"params.{key}"].astype(float)


def window_mean(steps: np.ndarray, values: np.ndarray, lo: float, hi: float) -> float:
    """Mean of ``values`` at the steps in (lo, hi]; nan if there is none."""
    sel = (steps > lo) & (steps <= hi)
    return float(values[sel].mean()) if sel.any() else math.nan


def trailing_rate(
    steps: np.ndarray, cumulative: np.ndarray, window: int = SMOOTH_WINDOW, per: float = 1000.0
) -> np.ndarray:
    """Events per ``per`` cycles over the trailing ``window`` cycles at each logged step, from a
    cumulative count logged at ``steps`` (such as ``crashes``); the count ``window`` cycles
    back is interpolated linearly between logged steps (0 before the first)."""
    steps = np.asarray(steps, dtype=np.float64)
    cumulative = np.asarray(cumulative, dtype=np.float64)
    back = np.interp(steps - window, np.r_[0.0, steps], np.r_[0.0, cumulative])
    span = np.minimum(steps, window)
    return (cumulative - back) / np.maximum(span, 1.0) * per


def fault_response(
    faulty: Mapping[int, tuple[np.ndarray, np.ndarray]],
    intact: Mapping[int, tuple[np.ndarray, np.ndarray]],
    fail_cycle: int,
    window: int,
    lag: int = SMOOTH_WINDOW,
) -> dict[str, Any]:
    """The dip after a sensor failure and the recovery, from smoothed reward histories of
    runs that fail at ``fail_cycle`` and of the same seeds without the failure.

    Each smoothed point is a trailing mean over ``lag`` cycles, so the windows (``window``
    cycles of the curve each) are: *pre* (F - window, F], wholly before the failure; *post*
    (F + lag, F + lag + window], the first stretch wholly after it; *late*, the last
    ``window`` cycles of the run. Per seed (paired):

    * ``dip`` = post(faulty) - post(intact): what the failure cost right after it;
    * ``recovery`` = late(faulty) - post(faulty): how far the failed runs climbed back;
    * ``gap`` = late(faulty) - late(intact): what is still missing at the end;
    * ``drop`` = post(faulty) - pre(faulty), and the same for the intact runs (``drop_intact``).

    Tests: paired t-tests (two-sided) of post(faulty) vs post(intact) (``dip``), late(faulty)
    vs post(faulty) (``recovery``) and late(faulty) vs late(intact) (``gap``); p is None with
    fewer than two seeds or no variance. ``identical_before`` says whether each pair was the
    same run up to the failure (it must be: the fault changes nothing before ``fail_cycle``);
    ``affected`` whether they differ at all after it (a network that never grew a connection
    from the broken sensor's input neurons does not notice the failure).
    """
    from scipy import stats

    seeds = sorted(set(faulty) & set(intact))
    if not seeds:
        raise ValueError("fault_response: no seed has both a faulty and an intact run")
    end = int(max(faulty[seeds[0]][0]))
    wins = {
        "pre": (fail_cycle - window, fail_cycle),
        "post": (fail_cycle + lag, fail_cycle + lag + window),
        "late": (end - window, end),
    }
    per_seed: dict[str, list[float]] = {f"{w}_{g}": [] for w in wins for g in ("faulty", "intact")}
    identical, affected = [], []
    for s in seeds:
        for group, runs in (("faulty", faulty), ("intact", intact)):
            steps, values = runs[s]
            for w, (lo, hi) in wins.items():
                per_seed[f"{w}_{group}"].append(window_mean(steps, values, lo, hi))
        (sf, vf), (si, vi) = faulty[s], intact[s]
        before_f, before_i = vf[sf <= fail_cycle], vi[si <= fail_cycle]
        identical.append(bool(np.array_equal(before_f, before_i)))
        affected.append(not np.array_equal(vf[sf > fail_cycle], vi[si > fail_cycle]))
    a = {k: np.asarray(v) for k, v in per_seed.items()}
    diffs = {
        "dip": a["post_faulty"] - a["post_intact"],
        "recovery": a["late_faulty"] - a["post_faulty"],
        "gap": a["late_faulty"] - a["late_intact"],
        "drop": a["post_faulty"] - a["pre_faulty"],
        "drop_intact": a["post_intact"] - a["pre_intact"],
    }
    pairs = {
        "dip": ("post_faulty", "post_intact"),
        "recovery": ("late_faulty", "post_faulty"),
        "gap": ("late_faulty", "late_intact"),
    }
    tests = {}
    for name, (x, y) in pairs.items():
        p = t = None
        d = a[x] - a[y]
        if len(seeds) >= 2 and np.all(np.isfinite(d)) and np.std(d) > 1e-12:
            r = stats.ttest_rel(a[x], a[y])
            t, p = float(r.statistic), float(r.pvalue)
        tests[name] = {"compare": f"{x} vs {y}", "t": t, "p": p, "test": "paired t, two-sided"}
    return {
        "seeds": seeds,
        "fail_cycle": fail_cycle,
        "window": window,
        "lag": lag,
        "windows": {k: list(v) for k, v in wins.items()},
        "per_seed": {k: v.tolist() for k, v in (a | diffs).items()},
        "mean": {k: float(np.mean(v)) for k, v in (a | diffs).items()},
        "tests": tests,
        "identical_before": identical,
        "affected": affected,
    }


__all__ = [
    "CODE_PATHS",
    "LATE_METRIC",
    "REWARD_METRIC",
    "by_group",
    "child_runs",
    "fault_response",
    "mark_cycle",
    "metric_curves",
    "metric_histories",
    "params_float",
    "run_variants",
    "short_commit",
    "stack_curve",
    "summarize",
    "trailing_rate",
    "window_mean",
]
