"""Introspection: the network as a graph (JSON-ready dict or networkx) and a drawing in the
style of the paper's Fig. 1.a (layers as columns, excitatory and inhibitory axons told apart).

matplotlib and networkx are imported only when these functions are called.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

import numpy as np

from .network import Network
from .tables import HIDDEN, INPUT, OUTPUT

if TYPE_CHECKING:
    import networkx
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


def plot_network(network: Network, path: str | os.PathLike[str] | None = None) -> Figure:
    """Layers as columns (inputs left, outputs right), neurons at their relative position in
    the layer; excitatory axons blue (opacity by weight), local inhibitory axons red (arcs
    within a layer), learned inhibitory axons orange dashed."""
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
    fig = Figure(figsize=(2.2 * max(3, len(layers)), 6))
    ax = fig.add_subplot()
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
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.06), ncol=6, fontsize=7)
    # margins fixed in inches (title above, tick labels and legend below) instead of
    # bbox_inches="tight", which lays out every text once more to measure it
    width, height = fig.get_size_inches()
    fig.subplots_adjust(
        left=0.15 / width, right=1 - 0.15 / width, bottom=0.62 / height, top=1 - 0.45 / height
    )
    if path is not None:
        fig.savefig(path, dpi=110, pil_kwargs={"compress_level": 1})  # fast zlib: ~+10 % bytes
    return fig
