"""Figures: a drawing of a grown network, reward curves with a band, a run's trajectory.

All draw on bare Agg ``Figure`` objects (no pyplot state, no GUI backend).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from growsnn_torch import Network
from growsnn_torch.tables import HIDDEN, INPUT, OUTPUT

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from .curves import Curve
    from .runner import RunResult

_KIND_COLOUR = {INPUT: "tab:green", HIDDEN: "0.45", OUTPUT: "tab:blue"}


def plot_network(network: Network, path: str | os.PathLike[str] | None = None) -> Figure:
    """Layers as columns (inputs left, outputs right), neurons at their relative position in
    the layer; excitatory axons blue (opacity by weight), local inhibitory axons red (arcs
    within a layer), learned inhibitory axons orange dashed."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import FancyArrowPatch

    nt, at = network.neurons, network.axons
    alive = nt.alive[: nt.n].numpy()
    layer = nt.layer[: nt.n].numpy()
    kind = nt.kind[: nt.n].numpy()
    pos = nt.position[: nt.n].numpy().astype(float)
    layers = sorted(set(layer[alive].tolist()))
    column = {v: i for i, v in enumerate(layers)}
    xy = np.zeros((nt.n, 2))
    for value, col in column.items():
        rows = np.flatnonzero(alive & (layer == value))
        rows = rows[np.argsort(pos[rows], kind="stable")]
        ys = pos[rows]
        if len(rows) > 1 and np.min(np.diff(ys)) < 0.04:  # neurons on top of each other
            ys = np.linspace(0.0, 1.0, len(rows))
        xy[rows, 0], xy[rows, 1] = col, ys
    fig = Figure(figsize=(2.2 * max(3, len(layers)), 6))
    ax = fig.add_subplot()
    a_alive = at.alive[: at.n].numpy()
    src = at.source[: at.n].numpy()
    dst = at.target_neuron[: at.n].numpy()
    weight = at.weight[: at.n].numpy()
    inhibitory = at.inhibitory[: at.n].numpy()
    local = at.local[: at.n].numpy()
    wmax = max(float(weight[a_alive].max()) if a_alive.any() else 1.0, 1e-9)
    for row in np.flatnonzero(a_alive):
        p, q = xy[src[row]], xy[dst[row]]
        if not inhibitory[row]:
            alpha = 0.15 + 0.85 * min(1.0, float(weight[row]) / wmax)
            ax.plot(*zip(p, q, strict=True), color="tab:blue", lw=1.0, alpha=alpha, zorder=1)
            continue
        colour, style = ("tab:red", "-") if local[row] else ("tab:orange", "--")
        arrow = FancyArrowPatch(
            tuple(p),
            tuple(q),
            connectionstyle="arc3,rad=0.35",
            arrowstyle="-|>",
            mutation_scale=8,
            color=colour,
            ls=style,
            lw=0.8,
            alpha=0.7,
            zorder=2,
        )
        ax.add_patch(arrow)
    for k, colour in _KIND_COLOUR.items():
        rows = np.flatnonzero(alive & (kind == k))
        ax.scatter(xy[rows, 0], xy[rows, 1], s=60, c=colour, edgecolors="k", zorder=3)
    s = network.summary()
    ax.set_xticks(range(len(layers)), [f"layer {v}" for v in layers])
    ax.set_yticks([])
    ax.set_xlim(-0.5, len(layers) - 0.5)
    ax.set_ylim(-0.1, 1.1)
    ax.set_title(
        f"cycle {network.cycle}: {s.neurons} neurons, {s.excitatory_axons} excitatory axons, "
        f"{s.excitatory_dendrites} dendrites, {s.local_inhibitory_axons} local + "
        f"{s.learned_inhibitory_axons} learned inhibitory axons",
        fontsize="small",
    )
    handles = [
        Line2D([], [], marker="o", ls="", color=_KIND_COLOUR[INPUT], label="input"),
        Line2D([], [], marker="o", ls="", color=_KIND_COLOUR[HIDDEN], label="hidden"),
        Line2D([], [], marker="o", ls="", color=_KIND_COLOUR[OUTPUT], label="output"),
        Line2D([], [], color="tab:blue", label="excitatory axon"),
        Line2D([], [], color="tab:red", label="local inhibitory"),
        Line2D([], [], color="tab:orange", ls="--", label="learned inhibitory"),
    ]
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.06), ncol=6, fontsize=7)
    if path is not None:
        fig.savefig(path, dpi=110, bbox_inches="tight")
    return fig


def plot_trajectory(result: RunResult, path: str | os.PathLike[str] | None = None) -> Figure:
    """Top-down plot of one run's path and crashes in its world (sim.plot.plot_trajectory)."""
    from sim import resolve_world
    from sim.plot import plot_trajectory as draw

    records = result.records
    ax = draw(resolve_world(result.config.world), records.poses(), records.crash_xy())
    ax.set_title(
        f"{ax.get_title()}: {result.config.controller}, {result.config.reward}, "
        f"seed {result.seed}, {len(records)} cycles"
    )
    if path is not None:
        ax.figure.savefig(path, dpi=100, bbox_inches="tight")
    return ax.figure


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
    for i, (label, c) in enumerate(curves.items()):
        colour = f"C{i}"
        for seed_curve in c.per_seed:
            ax.plot(c.cycles, seed_curve, color=colour, lw=0.5, alpha=0.25)
        ax.plot(c.cycles, c.mean, color=colour, lw=1.8, label=f"{label} (n={len(c.per_seed)})")
        if len(c.per_seed) > 1:
            ax.fill_between(c.cycles, c.lo, c.hi, color=colour, alpha=0.2, lw=0)
    ax.axhline(0.0, color="0.3", lw=0.6)
    ax.set_xlabel("control cycle")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize="medium")
    ax.legend(loc="lower right", fontsize="small")
    if path is not None:
        fig.savefig(path, dpi=120, bbox_inches="tight")
    return fig


__all__ = ["plot_curves", "plot_network", "plot_trajectory"]
