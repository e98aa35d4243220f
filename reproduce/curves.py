"""Reward curves over seeds (mean and 95% band) and the test of a difference in late reward.

Used by Figures 5 and 6. The paper shows one run per curve; here each curve is the mean of
several seeds, with a 95% confidence band of that mean (Student t), and the difference in
*late reward* (mean reward of a run's last quarter) between two variants is tested with
Welch's t-test (two-sided, unequal variances), with the Mann–Whitney U test beside it.
Runs that come in pairs (a run and its twin of the same seed, reproduce/adapt.py) are
compared by :func:`paired`: the paired t-test, with the Wilcoxon signed-rank test beside it.
A difference counts as significant at :data:`ALPHA`. :func:`longest_positive_phase` measures
the paper's "phase in which significant positive feedback was received" (Fig. 6).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Trailing window (cycles) of the moving average that smooths a reward curve.
SMOOTH_WINDOW = 200
#: Points per stored or plotted curve.
CURVE_POINTS = 400
#: Late reward: the mean over this last fraction of a run.
LATE_FRACTION = 0.25
#: Smoothed reward above which a cycle counts as positive feedback in :func:`positive_share`:
#: half the paper's Table 1 average reward (0.20).
POSITIVE_LEVEL = 0.1
#: Significance level of the tests whose outcome decides something (a target, a figure that
#: holds): two-sided p below it.
ALPHA = 0.05
#: Cycles (100 s) the smoothed reward must stay above :data:`POSITIVE_LEVEL` for a *sustained
#: positive phase* (:func:`longest_positive_phase`): five smoothing windows, a twentieth of
#: the paper's 20000-cycle run. The paper's Fig. 6 without local inhibition shows "only short
#: periods of positive reward ... where the robot acted appropriately by chance", and no
#: phase of significant positive feedback.
SUSTAINED_PHASE_CYCLES = 1000


def smooth(reward: np.ndarray, window: int = SMOOTH_WINDOW) -> np.ndarray:
    """Trailing moving average; entry t is the mean of rows max(0, t-window+1)..t."""
    reward = np.asarray(reward, dtype=np.float64)
    c = np.concatenate([[0.0], np.cumsum(reward)])
    t = np.arange(1, len(reward) + 1)
    lo = np.maximum(0, t - window)
    return (c[t] - c[lo]) / (t - lo)


def _last(values: np.ndarray, fraction: float) -> np.ndarray:
    """The last ``fraction`` of ``values`` (at least one entry)."""
    n = len(values)
    return values[n - max(1, int(round(n * fraction))) :]


def late_reward(reward: np.ndarray, fraction: float = LATE_FRACTION) -> float:
    """Mean reward over the last ``fraction`` of the run."""
    return float(np.mean(_last(reward, fraction)))


def positive_share(
    reward: np.ndarray,
    fraction: float = LATE_FRACTION,
    level: float = POSITIVE_LEVEL,
    window: int = SMOOTH_WINDOW,
) -> float:
    """Share of the last ``fraction`` of a run in which the smoothed reward (:func:`smooth`) is
    above ``level``: how steadily the run earns positive feedback at its end, the measure of
    Fig. 5's "most stable" reward. A robot that stands still scores 0, one whose positive
    phases come and go scores their share, one that keeps driving scores near 1."""
    return float(np.mean(_last(smooth(reward, window), fraction) > level))


def longest_positive_phase(
    reward: np.ndarray, level: float = POSITIVE_LEVEL, window: int = SMOOTH_WINDOW
) -> int:
    """The most consecutive cycles in which the smoothed reward (:func:`smooth`) is above
    ``level``: a run has a *sustained positive phase* when this reaches
    :data:`SUSTAINED_PHASE_CYCLES`. A robot that stands still scores 0, one that earns
    positive reward all the way the run's length."""
    above = smooth(reward, window) > level
    if not above.any():
        return 0
    # lengths of the runs of True: the gaps between the indices where ``above`` changes
    edges = np.flatnonzero(np.diff(np.concatenate([[False], above, [False]]).astype(np.int8)))
    return int((edges[1::2] - edges[::2]).max())


@dataclass
class Curve:
    """A smoothed reward curve over seeds, sampled at ``cycles`` (1-based cycle numbers)."""

    cycles: np.ndarray
    mean: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    per_seed: list[np.ndarray]

    def to_dict(self) -> dict[str, Any]:
        return {
            "cycles": self.cycles.tolist(),
            "mean": _rounded(self.mean),
            "band95_lo": _rounded(self.lo),
            "band95_hi": _rounded(self.hi),
            "per_seed": [_rounded(s) for s in self.per_seed],
        }


def curve(
    rewards: Sequence[np.ndarray], window: int = SMOOTH_WINDOW, points: int = CURVE_POINTS
) -> Curve:
    """Smooth each seed's per-cycle reward; mean and 95% t-band of the mean at ``points``
    evenly spaced cycles (no band for a single seed: lo = hi = mean)."""
    if not rewards:
        raise ValueError("curve: no runs")
    n = min(len(r) for r in rewards)
    idx = np.unique(np.linspace(0, n - 1, min(points, n)).round().astype(int))
    per_seed = [smooth(r[:n], window)[idx] for r in rewards]
    return band(idx + 1, per_seed)


def band(cycles: np.ndarray, per_seed: Sequence[np.ndarray]) -> Curve:
    """The mean over seeds of curves sampled at the same ``cycles`` and the 95% Student-t
    band of that mean (no band for a single seed: lo = hi = mean)."""
    if not per_seed:
        raise ValueError("band: no runs")
    stack = np.vstack(per_seed).astype(np.float64)
    mean = stack.mean(axis=0)
    if len(per_seed) > 1:
        from scipy import stats

        sem = stack.std(axis=0, ddof=1) / math.sqrt(len(per_seed))
        half = stats.t.ppf(0.975, len(per_seed) - 1) * sem
    else:
        half = np.zeros_like(mean)
    return Curve(np.asarray(cycles), mean, mean - half, mean + half, list(per_seed))


def compare(a: Sequence[float], b: Sequence[float], label_a: str, label_b: str) -> dict[str, Any]:
    """Welch's t-test and the Mann–Whitney U test (both two-sided) of ``a`` vs ``b``.

    p-values are None when a group has fewer than two values (or no variance at all).
    """
    from scipy import stats

    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    out: dict[str, Any] = {
        "quantity": f"late reward (mean reward of the last {LATE_FRACTION:.0%} of each run)",
        "groups": [label_a, label_b],
        "n": [int(a.size), int(b.size)],
        "mean": [_num(a.mean()) if a.size else None, _num(b.mean()) if b.size else None],
        "difference": _num(a.mean() - b.mean()) if a.size and b.size else None,
        "welch_t": None,
        "welch_p": None,
        "mannwhitney_u": None,
        "mannwhitney_p": None,
        "test": "Welch's t-test, two-sided (Mann-Whitney U, two-sided, beside it)",
    }
    if a.size >= 2 and b.size >= 2:
        with np.errstate(all="ignore"):
            t = stats.ttest_ind(a, b, equal_var=False)
        out["welch_t"], out["welch_p"] = _num(t.statistic), _num(t.pvalue)
        u = stats.mannwhitneyu(a, b, alternative="two-sided")
        out["mannwhitney_u"], out["mannwhitney_p"] = _num(u.statistic), _num(u.pvalue)
    return out


def paired(
    a: Sequence[float], b: Sequence[float], label_a: str, label_b: str, quantity: str
) -> dict[str, Any]:
    """The paired t-test and the Wilcoxon signed-rank test (both two-sided) of ``a`` vs
    ``b``, where ``a[i]`` and ``b[i]`` are one pair (two runs of a seed, or two windows of one
    run). ``difference`` is the mean of ``a[i] - b[i]``; p-values are None with fewer than
    two pairs or differences without any variance."""
    from scipy import stats

    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"paired: {a.shape} and {b.shape} values; expected one list of pairs")
    d = a - b
    out: dict[str, Any] = {
        "quantity": quantity,
        "groups": [label_a, label_b],
        "n": int(a.size),
        "mean": [_num(a.mean()) if a.size else None, _num(b.mean()) if b.size else None],
        "difference": _num(d.mean()) if a.size else None,
        "paired_t": None,
        "paired_p": None,
        "wilcoxon_w": None,
        "wilcoxon_p": None,
        "test": "paired t-test, two-sided (Wilcoxon signed-rank, two-sided, beside it)",
    }
    if a.size >= 2 and np.all(np.isfinite(d)) and np.std(d) > 1e-12:
        t = stats.ttest_rel(a, b)
        out["paired_t"], out["paired_p"] = _num(t.statistic), _num(t.pvalue)
        w = stats.wilcoxon(a, b, alternative="two-sided")
        out["wilcoxon_w"], out["wilcoxon_p"] = _num(w.statistic), _num(w.pvalue)
    return out


def describe_paired(result: dict[str, Any]) -> str:
    """One line: what was compared, the means, the mean difference and the p-values."""
    a, b = result["groups"]
    ma, mb = result["mean"]
    p, w = result["paired_p"], result["wilcoxon_p"]
    p_text = f"paired t p = {p:.3g}" if p is not None else "p not defined"
    w_text = f", Wilcoxon p = {w:.3g}" if w is not None else ""
    return (
        f"{result['quantity']}: {a} {_fmt(ma)} vs {b} {_fmt(mb)}, difference "
        f"{_fmt(result['difference'])} (n = {result['n']} pairs): {p_text}{w_text}"
    )


def describe_test(result: dict[str, Any]) -> str:
    """One line: the test, the means and the p-value."""
    a, b = result["groups"]
    ma, mb = result["mean"]
    p = result["welch_p"]
    p_text = f"p = {p:.3g}" if p is not None else "p not defined (fewer than 2 runs per group)"
    mu = result["mannwhitney_p"]
    mu_text = f", Mann-Whitney p = {mu:.3g}" if mu is not None else ""
    return (
        f"late reward {a} {_fmt(ma)} vs {b} {_fmt(mb)} (n = {result['n'][0]}, {result['n'][1]}): "
        f"Welch's t-test, two-sided, {p_text}{mu_text}"
    )


def _fmt(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.3f}"


def _num(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _rounded(a: np.ndarray) -> list[float]:
    return [round(float(v), 6) for v in a]


__all__ = [
    "ALPHA",
    "CURVE_POINTS",
    "Curve",
    "LATE_FRACTION",
    "POSITIVE_LEVEL",
    "SMOOTH_WINDOW",
    "SUSTAINED_PHASE_CYCLES",
    "band",
    "compare",
    "curve",
    "describe_paired",
    "describe_test",
    "late_reward",
    "longest_positive_phase",
    "paired",
    "positive_share",
    "smooth",
]
