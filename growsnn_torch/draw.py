"""Introspection: the network as a graph (JSON-ready dict or networkx), a drawing in the
style of the paper's Fig. 1.a (layers as columns, excitatory and inhibitory axons told apart,
inputs and outputs optionally labelled), and a spike raster of a :class:`SpikeMonitor`.

matplotlib and networkx are imported only when these functions are called.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from .monitors import SpikeMonitor
from .network import Network
from .tables import HIDDEN, INPUT, OUTPUT

if TYPE_CHECKING:
    import networkx
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

_KIND_COLOUR = {INPUT: "tab:green", HIDDEN: "0.45", OUTPUT: "tab:blue"}
_KIND_NAME = {INPUT: "input", HIDDEN: "hidden", OUTPUT: "output"}


def to_graph_dict(network: Network) -> dict[str, Any]:
    """The live network as plain data: neurons (uid, kind, layer, position, threshold),
    dendrites (uid, owner uid, weight) and axons (uid, source uid, target neuron uid, target
    dendrite uid or None, weight, inhibitory, local), all by stable uid."""
    nt, dt, at = network.neurons, network.dendrites, network.axons
    n_uid, d_uid = nt.uid, dt.uid
    neurons = [
        {
            "uid": int(n_uid[r]),
            "kind": _KIND_NAME[int(nt.kind[r])],
            "layer": int(nt.layer[r]),
            "position": float(nt.position[r]),
            "threshold": float(nt.threshold[r]),
        }
        for r in nt.alive_rows().tolist()
    ]
    dendrites = [
        {"uid": int(d_uid[r]), "owner": int(n_uid[int(dt.owner[r])]), "weight": float(dt.weight[r])}
        for r in dt.alive_rows().tolist()
    ]
    axons = []
    for r in at.alive_rows().tolist():
        td = int(at.target_dendrite[r])
        axons.append(
            {
                "uid": int(at.uid[r]),
                "source": int(n_uid[int(at.source[r])]),
                "target": int(n_uid[int(at.target_neuron[r])]),
                "dendrite": None if td < 0 else int(d_uid[td]),
                "weight": float(at.weight[r]),
                "inhibitory": bool(at.inhibitory[r]),
                "local": bool(at.local[r]),
            }
        )
    return {"cycle": network.cycle, "neurons": neurons, "dendrites": dendrites, "axons": axons}


def to_networkx(network: Network) -> networkx.MultiDiGraph:
    """The live network as a ``networkx.MultiDiGraph``: one node per neuron (by uid, with the
    attributes of :func:`to_graph_dict`), one edge per axon (keyed by axon uid)."""
    import networkx

    data = to_graph_dict(network)
    g = networkx.MultiDiGraph(cycle=data["cycle"])
    for n in data["neurons"]:
        g.add_node(n["uid"], **{k: v for k, v in n.items() if k != "uid"})
    for a in data["axons"]:
        attrs = {k: v for k, v in a.items() if k not in ("uid", "source", "target")}
        g.add_edge(a["source"], a["target"], key=a["uid"], **attrs)
    return g


def io_labels(
    network: Network, input_names: Sequence[str], output_names: Sequence[str]
) -> dict[int, str]:
    """uid → name of every input and output neuron: ``input_names[k]`` for input ``k``,
    ``output_names[k]`` for output ``k`` (inputs and outputs are never removed, so their uids
    stay valid for the whole run), for :func:`plot_network` and :func:`plot_raster`."""
    c = network.config
    for what, names, count in (
        ("input", input_names, c.n_inputs),
        ("output", output_names, c.n_outputs),
    ):
        if len(names) != count:
            raise ValueError(f"{len(names)} {what} names: expected {count}, one per {what} neuron")
    uid = network.neurons.view("uid")
    rows = [*range(network.input_rows.start, network.input_rows.stop)]
    rows += [*range(network.output_rows.start, network.output_rows.stop)]
    return {int(uid[r]): str(n) for r, n in zip(rows, [*input_names, *output_names], strict=True)}


def plot_network(
    network: Network,
    path: str | os.PathLike[str] | None = None,
    *,
    ax: Axes | None = None,
    labels: Mapping[int, str] | None = None,
    activity: Mapping[int, float] | None = None,
) -> Figure:
    """Layers as columns (inputs left, outputs right), neurons at their relative position in
    the layer; excitatory axons blue (opacity by weight), local inhibitory axons red (arcs
    within a layer), learned inhibitory axons orange dashed.

    ``activity`` (uid → firing rate in spikes per cycle, e.g. :meth:`RateMonitor.rates`)
    draws a yellow halo behind each neuron that fired, its area growing with the rate.

    ``labels`` (uid → text, e.g. from :func:`io_labels`) are written beside their neurons:
    left of the first layer's, right of the others'. With ``ax`` the drawing goes into those
    axes (e.g. a panel of a larger figure) and keeps that figure's layout; returns the figure.
    """
    from matplotlib.collections import LineCollection
    from matplotlib.colors import to_rgba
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
    own_figure = ax is None
    if ax is None:
        ax = Figure(figsize=(2.2 * max(3, len(layers)), 6)).add_subplot()
    fig = ax.figure
    a_alive = at.alive[: at.n].numpy()
    src = at.source[: at.n].numpy()
    dst = at.target_neuron[: at.n].numpy()
    weight = at.weight[: at.n].numpy()
    inhibitory = at.inhibitory[: at.n].numpy()
    local = at.local[: at.n].numpy()
    wmax = max(float(weight[a_alive].max()) if a_alive.any() else 1.0, 1e-9)
    # the excitatory axons as one artist, opacity by weight (a Line2D each cost ~0.3 ms)
    exc = np.flatnonzero(a_alive & ~inhibitory)
    colours = np.tile(to_rgba("tab:blue"), (exc.size, 1))
    colours[:, 3] = 0.15 + 0.85 * np.minimum(1.0, weight[exc].astype(float) / wmax)
    segments = np.stack([xy[src[exc]], xy[dst[exc]]], axis=1)
    ax.add_collection(LineCollection(segments, colors=colours, linewidths=1.0, zorder=1))
    for row in np.flatnonzero(a_alive & inhibitory):
        colour, style = ("tab:red", "-") if local[row] else ("tab:orange", "--")
        arrow = FancyArrowPatch(
            tuple(xy[src[row]]),
            tuple(xy[dst[row]]),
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
    if activity:
        uid = nt.uid[: nt.n].numpy()
        rows = np.flatnonzero(alive)
        rate = np.array([activity.get(int(uid[r]), 0.0) for r in rows], dtype=float)
        lit = rate > 0
        area = 60.0 + 540.0 * np.clip(rate[lit], 0.0, 1.0)
        ax.scatter(xy[rows[lit], 0], xy[rows[lit], 1], s=area, c="gold", alpha=0.7, zorder=2.5)
    for k, colour in _KIND_COLOUR.items():
        rows = np.flatnonzero(alive & (kind == k))
        ax.scatter(xy[rows, 0], xy[rows, 1], s=60, c=colour, edgecolors="k", zorder=3)
    pad = 0.0
    if labels:
        uid = nt.uid[: nt.n].numpy()
        for row in np.flatnonzero(alive):
            text = labels.get(int(uid[row]))
            if text is None:
                continue
            left = column[int(layer[row])] == 0
            ax.annotate(
                text,
                tuple(xy[row]),
                xytext=(-7 if left else 7, 0),
                textcoords="offset points",
                ha="right" if left else "left",
                va="center",
                fontsize=7,
                zorder=4,
            )
        pad = 0.7  # room for the labels beside the outer columns
    s = network.summary()
    ax.set_xticks(range(len(layers)), [f"layer {v}" for v in layers])
    ax.set_yticks([])
    ax.set_xlim(-0.5 - pad, len(layers) - 0.5 + pad)
    ax.set_ylim(-0.1, 1.1)
    ax.set_title(
        f"cycle {network.cycle}: {s.neurons} neurons, {s.excitatory_axons} excitatory axons, "
        f"{s.excitatory_dendrites} dendrites,\n{s.local_inhibitory_axons} local + "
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
    if activity:
        handles.append(
            Line2D([], [], marker="o", ls="", ms=10, color="gold", alpha=0.7, label="fired (rate)")
        )
    ax.legend(
        handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.06), ncol=len(handles),
        fontsize=7,
    )  # fmt: skip
    if own_figure:
        # margins fixed in inches (title above, tick labels and legend below) instead of
        # bbox_inches="tight", which lays out every text once more to measure it
        width, height = fig.get_size_inches()
        fig.subplots_adjust(
            left=0.15 / width, right=1 - 0.15 / width, bottom=0.62 / height, top=1 - 0.45 / height
        )
    if path is not None:
        fig.savefig(path, dpi=110, pil_kwargs={"compress_level": 1})  # fast zlib: ~+10 % bytes
    return fig


def plot_raster(
    monitor: SpikeMonitor,
    network: Network | None = None,
    *,
    labels: Mapping[int, str] | None = None,
    last_cycles: int | None = None,
    seconds_per_cycle: float | None = None,
    ax: Axes | None = None,
    path: str | os.PathLike[str] | None = None,
) -> Figure:
    """A spike raster: one row per neuron, one tick per recorded spike.

    With ``network`` the rows are its live neurons by layer and position (inputs at the
    bottom, outputs at the top, coloured as in :func:`plot_network`); neurons of the record
    no longer alive follow above them in grey. Without it, rows are by uid. ``labels`` (uid →
    text) name rows on the y axis. ``last_cycles``: only the spikes of the latest that many
    cycles (those after ``last recorded − last_cycles``). ``seconds_per_cycle``: the x axis in
    seconds instead of cycles. Draws into ``ax`` if given; returns the figure.
    """
    from matplotlib.figure import Figure

    if last_cycles is not None and last_cycles < 1:
        raise ValueError(f"last_cycles={last_cycles!r}: expected an int >= 1 or None")
    if seconds_per_cycle is not None and not seconds_per_cycle > 0:
        raise ValueError(f"seconds_per_cycle={seconds_per_cycle!r}: expected a value > 0")
    if ax is None:
        ax = Figure(figsize=(8, 4)).add_subplot()
    kept = monitor.cycles
    end = int(kept[-1]) if len(kept) else 0
    start = (
        max(0, end - last_cycles)
        if last_cycles is not None
        else int(kept[0]) - 1
        if len(kept)
        else 0
    )
    cycles, uids = monitor.events(since=start + 1)
    kind_of: dict[int, int] = {}
    order: list[int] = []
    if network is not None:
        nt = network.neurons
        rows = np.flatnonzero(nt.view("alive"))
        key = np.lexsort((nt.view("uid")[rows], nt.view("position")[rows], nt.view("layer")[rows]))
        order = nt.view("uid")[rows[key]].tolist()
        kind_of = dict(zip(order, nt.view("kind")[rows[key]].tolist(), strict=True))
    order += sorted(set(np.unique(uids).tolist()) - set(order))
    y_of = {u: i for i, u in enumerate(order)}
    y = np.array([y_of[u] for u in uids.tolist()], dtype=float)
    scale = seconds_per_cycle or 1.0
    x = cycles * scale
    kinds = np.array([kind_of.get(u, -1) for u in uids.tolist()], dtype=np.int64)
    colours = {**_KIND_COLOUR, -1: "0.7"}
    for k, colour in colours.items():
        sel = kinds == k
        ax.scatter(x[sel], y[sel], marker="|", s=30, c=colour, linewidths=1.2)
    labels = labels or {}
    ticks = [(y_of[u], text) for u, text in labels.items() if u in y_of]
    ax.set_yticks([t for t, _ in ticks], [text for _, text in ticks], fontsize=7)
    if not ticks:
        ax.set_ylabel("neurons by layer" if network is not None else "neurons by uid")
    ax.set_ylim(-0.7, max(len(order), 1) - 0.3)
    ax.set_xlim(start * scale, max(end, start + 1) * scale)
    ax.set_xlabel("time (s)" if seconds_per_cycle else "control cycle")
    ax.set_title(f"spikes: {len(cycles)} in cycles {start + 1}..{end}", fontsize="small")
    if path is not None:
        ax.figure.savefig(path, dpi=110)
    return ax.figure
