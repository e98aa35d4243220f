"""Figures: reward curves with a band, a run's trajectory, Table 1 against the paper's bands,
and (re-exported from the library) the drawing of a grown network.

All draw on bare Agg ``Figure`` objects (no pyplot state, no GUI backend).
"""

from __future__ import annotations

import gc
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from growsnn_torch.draw import plot_network

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from .curves import Curve
    from .runner import RunResult


def import_matplotlib() -> None:
    """Import what the figures draw with (matplotlib's ``Figure``, the Agg canvas and PIL's
    PNG writer): 0.3–0.45 s once per process, which a live run's reporter pays when it is
    made (:class:`reproduce.tracking.MlflowReporter`) rather than in a hook between blocks
    of control cycles, where it would stall the loop. The first call also runs the full
    garbage collection that the import's ~40k new objects make due (0.1–0.3 s), which
    would otherwise fall into whichever later code allocates: a run's hooks."""
    if "matplotlib.backends.backend_agg" in sys.modules:
        return
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.figure  # noqa: F401
    from PIL import Image

    Image.preinit()  # the image plugins PIL loads at its first save
    gc.collect()


def plot_trajectory(result: RunResult, path: str | os.PathLike[str] | None = None) -> Figure:
    """Top-down plot of one run's path and crashes in its world (sim.plot.plot_trajectory)."""
    from sim import resolve_world
    from sim.plot import plot_trajectory as draw

    records = result.records
    ax = draw(resolve_world(result.config.env.world), records.poses(), records.crash_xy())
    ax.set_title(
        f"{ax.get_title()}: {result.config.controller}, {result.config.env.reward}, "
        f"seed {result.seed}, {len(records)} cycles"
    )
    if path is not None:
        # margins fixed in inches instead of bbox_inches="tight", which lays out every text
        # once more to measure it (~20 ms of the ~100 this figure costs per tracked run)
        fig = ax.figure
        width, height = fig.get_size_inches()
        fig.subplots_adjust(
            left=0.75 / width, right=1 - 0.2 / width, bottom=0.55 / height, top=1 - 0.35 / height
        )
        fig.savefig(path, dpi=100, pil_kwargs={"compress_level": 1})  # fast zlib: +5 % bytes
    return ax.figure


def draw_curves(ax: Any, curves: Mapping[str, Curve]) -> None:
    """On ``ax``: per curve its mean (labelled with the number of seeds), its 95% band and
    thin per-seed lines, colour C0, C1, ... in order."""
    for i, (label, c) in enumerate(curves.items()):
        colour = f"C{i}"
        for seed_curve in c.per_seed:
            ax.plot(c.cycles, seed_curve, color=colour, lw=0.5, alpha=0.25)
        ax.plot(c.cycles, c.mean, color=colour, lw=1.8, label=f"{label} (n={len(c.per_seed)})")
        if len(c.per_seed) > 1:
            ax.fill_between(c.cycles, c.lo, c.hi, color=colour, alpha=0.2, lw=0)


def plot_curves(
    curves: Mapping[str, Curve],
    title: str,
    path: str | Path | None = None,
    ylabel: str = "reward (smoothed)",
) -> Figure:
    """One line per curve (mean over seeds), its 95% band, and thin per-seed lines."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 4.8))
    ax = fig.add_subplot()
    draw_curves(ax, curves)
    ax.axhline(0.0, color="0.3", lw=0.6)
    ax.set_xlabel("control cycle")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize="medium")
    ax.legend(loc="lower right", fontsize="small")
    if path is not None:
        fig.savefig(path, dpi=120, bbox_inches="tight")
    return fig


def mark_cycle(fig: Figure, cycle: float, label: str, path: str | os.PathLike[str] | None = None):
    """A dashed vertical line at ``cycle`` on every axes of ``fig`` (saved again to ``path``)."""
    for ax in fig.axes:
        ax.axvline(cycle, color="k", ls="--", lw=1.0, label=label)
        ax.legend(loc="lower right", fontsize="small")
    if path is not None:
        fig.savefig(path, dpi=120, bbox_inches="tight")
    return fig


def plot_cycle_curves(
    panels: Mapping[str, Mapping[str, Curve]],
    title: str,
    path: str | Path | None = None,
    levels: Mapping[str, Sequence[float]] | None = None,
) -> Figure:
    """Curves against robot-cycles of experience, on a log axis: one panel per entry of
    ``panels`` (its y label → label → curve: mean line, 95% band, thin per-seed lines),
    dashed horizontal lines at ``levels[ylabel]``."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 3.6 * len(panels)), layout="constrained")
    axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (ylabel, curves) in zip(axes, panels.items(), strict=True):
        draw_curves(ax, curves)
        for level in (levels or {}).get(ylabel, ()):
            ax.axhline(level, color="0.4", lw=0.8, ls="--")
        ax.set_xscale("log")
        ax.set_ylabel(ylabel)
        ax.legend(loc="best", fontsize="small")
    axes[-1].set_xlabel("robot-cycles of experience (100 ms each)")
    axes[0].set_title(title, fontsize="medium")
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig


def plot_table1(
    rows: Mapping[str, Mapping[str, float | None]],
    runs: Sequence[Mapping[str, Any]],
    path: str | Path | None = None,
) -> Figure:
    """Table 1 against the paper: one panel per row (its own units), the paper's min–max band
    shaded and its average a black line; our runs as dots, our average a diamond, green where
    it lies in the paper's band, red where not. ``rows``: row -> our min/max/avg (Table 1's
    ``rows``); ``runs``: each run's values (its ``runs``)."""
    from matplotlib.figure import Figure

    from .paper import TABLE1, TABLE1_LABELS

    fig = Figure(figsize=(10, 5.6), layout="constrained")
    axes = fig.subplots(3, 3).ravel()
    inside = 0
    for ax, (key, (lo, hi, avg)) in zip(axes, TABLE1.items(), strict=True):
        ours = rows[key]["avg"]
        values = [float(r[key]) for r in runs if r.get(key) is not None]
        ax.axvspan(lo, hi, color="0.85", lw=0, label="paper min–max")
        ax.axvline(avg, color="k", lw=1.2, label="paper avg")
        ax.plot(values, [0.0] * len(values), "o", color="C0", ms=4, alpha=0.5, label="our runs")
        title = TABLE1_LABELS[key]
        if ours is not None:
            ok = lo <= ours <= hi
            inside += ok
            colour = "C2" if ok else "C3"
            ax.plot([ours], [0.0], "D", color=colour, ms=9, mec="k", label="our avg")
            title += f": ours {ours:.4g}, paper {avg:.4g}"
        ax.set_title(title, fontsize="small")
        ax.set_yticks([])
        ax.set_ylim(-1, 1)
        ax.tick_params(axis="x", labelsize="small")
        ax.margins(x=0.08)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=4, fontsize="small")
    fig.suptitle(
        f"Table 1: {len(runs)} runs against the paper's 50; "
        f"{inside} of {len(TABLE1)} averages inside the paper's min–max",
        fontsize="medium",
    )
    if path is not None:
        fig.savefig(path, dpi=90)
    return fig


__all__ = [
    "draw_curves",
    "import_matplotlib",
    "mark_cycle",
    "plot_curves",
    "plot_cycle_curves",
    "plot_network",
    "plot_table1",
    "plot_trajectory",
]
