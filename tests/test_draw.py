"""Introspection: graph export (dict / networkx) and the Fig. 1.a-style drawing."""

from __future__ import annotations

import json

import pytest
import torch
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from growsnn_torch import (
    Network,
    NetworkConfig,
    io_labels,
    plot_network,
    to_graph_dict,
    to_networkx,
)


def _grown(seed: int = 3, cycles: int = 1500) -> Network:
    net = Network.initial(NetworkConfig(theta_R_positive=2.0, theta_R_negative=2.0), seed=seed)
    g = torch.Generator().manual_seed(seed)
    for _ in range(cycles):
        net.step(torch.rand(12, generator=g), float(torch.rand((), generator=g)) * 2 - 1)
    return net


def test_graph_dict_matches_the_summary_and_round_trips_through_json() -> None:
    net = _grown()
    s = net.summary()
    data = json.loads(json.dumps(to_graph_dict(net)))
    assert len(data["neurons"]) == s.neurons and s.hidden_neurons > 0
    assert len(data["dendrites"]) == s.excitatory_dendrites
    exc = [a for a in data["axons"] if not a["inhibitory"]]
    local = [a for a in data["axons"] if a["local"]]
    assert len(exc) == s.excitatory_axons and len(local) == s.local_inhibitory_axons
    uids = {n["uid"] for n in data["neurons"]}
    dens = {d["uid"]: d["owner"] for d in data["dendrites"]}
    layer = {n["uid"]: n["layer"] for n in data["neurons"]}
    for a in data["axons"]:
        assert a["source"] in uids and a["target"] in uids
        if a["inhibitory"]:
            assert a["dendrite"] is None
        else:
            assert dens[a["dendrite"]] == a["target"]
            assert layer[a["source"]] < layer[a["target"]]


def test_networkx_graph_has_one_edge_per_axon() -> None:
    net = _grown()
    g = to_networkx(net)
    s = net.summary()
    assert g.number_of_nodes() == s.neurons
    assert g.number_of_edges() == s.excitatory_axons + s.inhibitory_axons
    kinds = {d["kind"] for _, d in g.nodes(data=True)}
    assert kinds == {"input", "hidden", "output"}


def test_drawing_returns_a_figure_with_every_connection(tmp_path) -> None:
    net = _grown()
    fig = plot_network(net, tmp_path / "net.png")
    assert isinstance(fig, Figure) and (tmp_path / "net.png").stat().st_size > 1000
    ax = fig.axes[0]
    s = net.summary()
    # excitatory axons are the segments of one line collection, inhibitory ones arrows
    (axons,) = [c for c in ax.collections if isinstance(c, LineCollection)]
    assert len(axons.get_segments()) == s.excitatory_axons
    assert len(ax.patches) == s.inhibitory_axons  # inhibitory axons are arrows


def test_drawing_labels_inputs_and_outputs_into_a_given_panel() -> None:
    net = _grown()
    names_in = [f"s{k // 2} {'grows' if k % 2 == 0 else 'shrinks'}" for k in range(12)]
    names_out = ["left fwd", "left back", "right fwd", "right back"]
    labels = io_labels(net, names_in, names_out)
    assert labels[int(net.neurons.uid[0])] == "s0 grows"
    assert labels[int(net.neurons.uid[net.output_rows][3])] == "right back"
    fig = Figure(figsize=(12, 6))
    left, right = fig.subplots(1, 2)
    assert plot_network(net, ax=right, labels=labels) is fig
    texts = [t.get_text() for t in right.texts]
    assert sorted(texts) == sorted(names_in + names_out)
    assert not left.texts and not left.collections  # only the given panel was drawn into
    with pytest.raises(ValueError, match="3 output names: expected 4"):
        io_labels(net, names_in, names_out[:3])


def test_drawing_shows_each_neurons_firing_rate_as_a_halo() -> None:
    net = _grown()
    outputs = net.neurons.uid[net.output_rows].tolist()
    activity = {outputs[0]: 1.0, outputs[1]: 0.25, outputs[2]: 0.0, 10**9: 0.5}  # (unknown uid)
    ax = plot_network(net, activity=activity).axes[0]
    halos = [c for c in ax.collections if c.get_zorder() == 2.5]
    (halo,) = halos
    assert sorted(halo.get_sizes().tolist()) == [60.0 + 540.0 * 0.25, 600.0]  # the two that fired
    assert "fired (rate)" in [t.get_text() for t in ax.get_legend().get_texts()]
    assert not [c for c in plot_network(net).axes[0].collections if c.get_zorder() == 2.5]
