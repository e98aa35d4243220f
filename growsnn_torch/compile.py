"""The topology compiler: one network's tables, in the orders a cycle uses.

:func:`compile_topology` turns the three tables of one network into a :class:`Topology`:
its non-input layers in feed-forward order with the layer-local indices Eqs. 2 and 4 sum
over, the synapses of learning, Eq. 6's reward gain and Eq. 8's equal shares. It runs
after every structural change (the rule is :class:`growsnn_torch.network.Network`'s);
:class:`growsnn_torch.population.Population` writes the result into that run's slots of
the population's packed buffers, where the batched cycle (:mod:`growsnn_torch.cycle`)
reads it. Much of the compile is numpy: bench/RESULTS.md ("Why the cycle is written this
way").
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from .config import NetworkConfig
from .tables import INPUT, AxonTable, DendriteTable, NeuronTable


@dataclass
class LayerIndex:
    """One non-input layer of one network's forward pass (Eqs. 2–5), compiled once per
    structural change: the table rows of the layer in packed order and the layer-local
    indices Eqs. 2 and 4 sum over. :class:`growsnn_torch.population.Population` writes it
    into the run's slots of the population's layer block."""

    neurons: Tensor  # the layer's neuron rows, ascending
    dendrites: Tensor  # dendrite rows of the layer's neurons (ascending rows)
    inh_axons: Tensor  # rows of the inhibitory axons onto the layer's neurons
    inh_source: Tensor
    exc_axons: Tensor  # rows of the excitatory axons into the layer's dendrites
    exc_source: Tensor
    exc_dendrite_local: Tensor  # target dendrite of each excitatory axon, index into `dendrites`
    dendrite_owner_local: Tensor  # owner of each dendrite, index into `neurons`
    inh_target_local: Tensor  # target of each inhibitory axon, index into `neurons`


@dataclass
class CompiledArrays:
    """A compiled topology's arrays as numpy (the tensors of :class:`Topology` share their
    memory): what a population's slot write reads
    (:meth:`growsnn_torch.slots.PopulationSlots.write`), a few array assignments for all
    layers at once instead of a few per layer, and no tensor-to-array conversions.

    The non-input layers end to end: each field from ``neurons`` to ``exc_dendrite_local``
    the concatenation, in feed-forward order, of that field of every :class:`LayerIndex`
    (``dendrite_owner``: the owner row of each dendrite), with per layer its counts. Then
    the synapses of learning (excitatory axons in forward order, then the learned
    inhibitory ones), the non-input neurons and Eq. 6's gains."""

    counts: np.ndarray  # [4, layers]: per layer its neurons, dendrites, inh and exc axons
    neurons: np.ndarray
    dendrites: np.ndarray
    dendrite_owner: np.ndarray
    dendrite_owner_local: np.ndarray
    dendrite_equal_share: np.ndarray
    inh_axons: np.ndarray
    inh_source: np.ndarray
    inh_target_local: np.ndarray
    exc_axons: np.ndarray
    exc_source: np.ndarray
    exc_dendrite_local: np.ndarray
    learned_axons: np.ndarray  # [excitatory (Topology.exc_axons) | learned inhibitory]
    learned_source: np.ndarray
    learned_post: np.ndarray
    non_input_neurons: np.ndarray
    reward_gain: np.ndarray
    reward_gain_non_input: np.ndarray

    def layer_indices(self) -> list[LayerIndex]:
        """Each layer's :class:`LayerIndex` (tensors sharing these arrays' memory)."""
        t = torch.from_numpy
        ends = self.counts.cumsum(axis=1).T.tolist()
        starts = [[0, 0, 0, 0], *ends[:-1]]
        out = []
        for (n0, d0, h0, e0), (n1, d1, h1, e1) in zip(starts, ends, strict=True):
            out.append(
                LayerIndex(
                    neurons=t(self.neurons[n0:n1]),
                    dendrites=t(self.dendrites[d0:d1]),
                    inh_axons=t(self.inh_axons[h0:h1]),
                    inh_source=t(self.inh_source[h0:h1]),
                    exc_axons=t(self.exc_axons[e0:e1]),
                    exc_source=t(self.exc_source[e0:e1]),
                    exc_dendrite_local=t(self.exc_dendrite_local[e0:e1]),
                    dendrite_owner_local=t(self.dendrite_owner_local[d0:d1]),
                    inh_target_local=t(self.inh_target_local[h0:h1]),
                )
            )
        return out


@dataclass
class RewardEdges:
    """Unique (presynaptic, postsynaptic) neuron pairs whose source lies in one layer (Eq. 6).

    numpy arrays: only the compile reads them (:func:`reward_gain`)."""

    sources: np.ndarray  # distinct source rows in this layer
    edge_source_local: np.ndarray  # per edge: index into `sources`
    edge_post: np.ndarray  # per edge: postsynaptic neuron row
    edge_sign: np.ndarray  # float32: +1 excitatory, -1 inhibitory


@dataclass
class Topology:
    """One network's structure, compiled from its tables after each structural change.

    Table rows of the network, in the orders a cycle uses: its non-input layers in
    feed-forward order (:class:`LayerIndex`), the synapses of learning (excitatory axons,
    learned inhibitory axons, dendrites), Eq. 6's reward gain and the equal shares of
    Eq. 8. It holds no buffers and no views of the tables: the batched cycle runs over the
    population's packed slots (:mod:`growsnn_torch.population`), into which this is written.
    The network recompiles when its event log changed since the compile
    (``Network.topology_is_stale``).
    """

    reward_layers: list[RewardEdges]  # from the layer before the outputs back to the inputs
    exc_axons: Tensor  # excitatory axons, by their target's layer (forward order)
    exc_source: Tensor
    exc_post: Tensor
    learned_inh_axons: Tensor
    learned_inh_source: Tensor
    learned_inh_post: Tensor
    dendrites: Tensor  # by their owner's layer (forward order)
    dendrite_owner: Tensor
    non_input_neurons: Tensor  # ascending rows
    reward_gain: Tensor  # ρ_i / global reward for every neuron row (Eq. 6 is linear)
    reward_gain_non_input: Tensor
    owner_count: int  # neuron rows spanned
    dendrite_equal_share: Tensor  # 1 / dendrites of the owner, per dendrite (Eq. 8 fallback)
    config: NetworkConfig  # the configuration it was compiled from
    arrays: CompiledArrays  # the non-input layers' indices end to end

    @functools.cached_property
    def layers(self) -> list[LayerIndex]:
        """The non-input layers in feed-forward order (made on first use: the population's
        cycle reads :attr:`arrays`)."""
        return self.arrays.layer_indices()


def reward_gain(reward_layers: list[RewardEdges], num_rows: int, output_rows: slice) -> np.ndarray:
    """Eq. 6 with a global reward of 1: outputs take it, every other neuron averages its
    successors' (minus for inhibitory connections), from the layer before the outputs back
    to the input layer. Eq. 6 is linear, so each cycle's ρ is this gain times the reward.

    In numpy float32, the operations of :func:`dynamics.backpropagate_reward` in the same
    order, so the same bits: each ρ_j · (±1) is exact, ``np.add.at`` adds a source's terms
    in edge order as ``index_add_`` does, and the mean is one IEEE float32 division by the
    edge count (an exact integer, at least 1: every source has an edge).
    ``tests/test_network.py`` checks it against ``backpropagate_reward`` bit for bit.
    """
    gain = np.zeros(num_rows, dtype=np.float32)
    gain[output_rows] = 1.0
    for edges in reward_layers:
        k = edges.sources.size
        total = np.zeros(k, dtype=np.float32)
        np.add.at(total, edges.edge_source_local, gain[edges.edge_post] * edges.edge_sign)
        count = np.bincount(edges.edge_source_local, minlength=k).astype(np.float32)
        gain[edges.sources] = total / count
    return gain


def compile_topology(
    neurons: NeuronTable,
    dendrites: DendriteTable,
    axons: AxonTable,
    config: NetworkConfig,
) -> Topology:
    """Compile the tables into a :class:`Topology` (after every structural change).

    The index arithmetic (which rows are alive, the layer-by-layer packing, Eq. 6's edges)
    runs on numpy views of the table columns and becomes torch tensors without a copy.
    Eq. 6's gain and the equal shares are float32 arithmetic in numpy: the same operations
    in the same order as torch's, each exactly rounded, so the same bits
    (:func:`reward_gain`, :func:`_equal_shares`).
    """
    c = config
    nt, dt, at = neurons, dendrites, axons
    output_rows = slice(c.n_inputs, c.n_inputs + c.n_outputs)
    n, nd = nt.n, dt.n
    layer = nt.view("layer")
    alive_n = nt.view("alive")
    # Neurons packed layer by layer (inputs are layer 0: rows [0, n_inputs) come first).
    alive_rows = alive_n.nonzero()[0]
    neuron_rows = alive_rows[layer[alive_rows].argsort(kind="stable")]
    # the layers present, ascending, and their sizes (layer numbers are small: one more
    # than the number of layers ever inserted)
    layer_sizes = np.bincount(layer[neuron_rows])
    layer_values = layer_sizes.nonzero()[0]
    neuron_counts = layer_sizes[layer_values]
    n_layers = layer_values.size
    layer_id = _filled(n, -1)  # per row: index into layer_values
    layer_id[neuron_rows] = np.arange(n_layers).repeat(neuron_counts)
    neuron_local = _filled(n, -1)  # per row: position within its layer
    neuron_local[neuron_rows] = np.arange(neuron_rows.size) - _starts(neuron_counts).repeat(
        neuron_counts
    )
    # Dendrites, by their owner's layer.
    owner = dt.view("owner")
    dendrite_rows, dendrite_layer = _by_layer(dt.view("alive"), owner, layer_id)
    dendrite_owner = owner[dendrite_rows]
    dendrite_counts = np.bincount(dendrite_layer, minlength=n_layers)
    dendrite_local = _filled(nd, -1)  # per row: index within its layer
    dendrite_local[dendrite_rows] = np.arange(dendrite_rows.size) - _starts(dendrite_counts).repeat(
        dendrite_counts
    )
    # Axons, by their target's layer: per layer its inhibitory, then its excitatory axons.
    ax_alive = at.view("alive")
    inh = at.view("inhibitory")
    source = at.view("source")
    target_neuron = at.view("target_neuron")
    axon_rows = ax_alive.nonzero()[0]
    axon_inh = inh[axon_rows]
    key = layer_id[target_neuron[axon_rows]] * 2
    key += ~axon_inh
    order = key.argsort(kind="stable")
    forward_axons = axon_rows[order]
    forward_inh = axon_inh[order]
    counts = np.bincount(key[order], minlength=2 * n_layers)
    exc_rows = forward_axons[~forward_inh]
    inh_rows = forward_axons[forward_inh]
    exc_dendrite_local = dendrite_local[at.view("target_dendrite")[exc_rows]]
    inh_target_local = neuron_local[target_neuron[inh_rows]]
    learned_inh = (ax_alive & inh & ~at.view("local")).nonzero()[0]
    layer_list = layer_values.tolist()
    reward_layers = compile_reward_edges(
        source, target_neuron, exc_rows, learned_inh, layer, layer_list, output_rows
    )
    gain = reward_gain(reward_layers, n, output_rows)
    non_input = (alive_n & (nt.view("kind") != INPUT)).nonzero()[0]
    t = torch.from_numpy
    # the non-input layers: all but the input layer (layer 0, the first)
    per_layer = np.array([neuron_counts, dendrite_counts, counts[0::2], counts[1::2]])
    n0 = d0 = h0 = e0 = 0
    if n_layers and layer_list[0] == 0:
        n0, d0, h0, e0 = per_layer[:, 0].tolist()
        per_layer = per_layer[:, 1:]
    learned = np.concatenate([exc_rows, learned_inh])
    ne = exc_rows.size
    learned_source, learned_post = source[learned], target_neuron[learned]
    shares = _equal_shares(dendrite_owner, n)
    arrays = CompiledArrays(
        counts=per_layer,
        neurons=neuron_rows[n0:],
        dendrites=dendrite_rows[d0:],
        dendrite_owner=dendrite_owner[d0:],
        dendrite_owner_local=neuron_local[dendrite_owner[d0:]],
        dendrite_equal_share=shares[d0:],
        inh_axons=inh_rows[h0:],
        inh_source=source[inh_rows[h0:]],
        inh_target_local=inh_target_local[h0:],
        exc_axons=exc_rows[e0:],
        exc_source=learned_source[e0:ne],
        exc_dendrite_local=exc_dendrite_local[e0:],
        learned_axons=learned,
        learned_source=learned_source,
        learned_post=learned_post,
        non_input_neurons=non_input,
        reward_gain=gain,
        reward_gain_non_input=gain[non_input],
    )
    return Topology(
        reward_layers=reward_layers,
        exc_axons=t(exc_rows),
        exc_source=t(learned_source[:ne]),
        exc_post=t(learned_post[:ne]),
        learned_inh_axons=t(learned_inh),
        learned_inh_source=t(learned_source[ne:]),
        learned_inh_post=t(learned_post[ne:]),
        dendrites=t(dendrite_rows),
        dendrite_owner=t(dendrite_owner),
        non_input_neurons=t(non_input),
        reward_gain=t(gain),
        reward_gain_non_input=t(arrays.reward_gain_non_input),
        owner_count=n,
        dendrite_equal_share=t(shares),
        config=c,
        arrays=arrays,
    )


def compile_reward_edges(
    source: np.ndarray,
    target_neuron: np.ndarray,
    exc_rows: np.ndarray,
    inh_rows: np.ndarray,
    layer: np.ndarray,
    layer_values: list[int],
    output_rows: slice,
) -> list[RewardEdges]:
    """Eq. 6's edges by the layer of their source (numpy columns and rows, as in
    :func:`compile_topology`)."""
    n = max(layer.size, 1)
    src = np.concatenate([source[exc_rows], source[inh_rows]])
    post = np.concatenate([target_neuron[exc_rows], target_neuron[inh_rows]])
    # Edges by the layer of their source, the layer before the outputs first: rank r is
    # layer output_layer - 1 - r; sources in the output layer rank last and are left out.
    output_layer = max(layer[output_rows].tolist())
    rank = output_layer - 1 - layer[src]
    rank[rank < 0] = output_layer
    # Eq. 6 counts postsynaptic *neurons*: one edge per (source, post, sign). One sort by
    # (rank, source, post, sign) puts each rank's edges in one run, sources ascending.
    key = rank * n
    key += src
    key *= n
    key += post
    key *= 2
    key[exc_rows.size :] += 1  # (inhibitory)
    key.sort()
    key = key[_first_of_runs(key)]
    edge_sign = _SIGNS[key & 1]
    rest, edge_post = np.divmod(key >> 1, n)
    edge_rank, src_u = np.divmod(rest, n)
    first = _first_of_runs(src_u)  # (a source has one rank: its runs do not span two)
    sources, inverse = src_u[first], first.cumsum() - 1
    edge_counts = np.bincount(edge_rank, minlength=output_layer + 1)
    source_counts = np.bincount(edge_rank[first], minlength=output_layer + 1)
    edge_start = _starts(edge_counts).tolist()
    source_start = _starts(source_counts).tolist()
    edge_counts, source_counts = edge_counts.tolist(), source_counts.tolist()
    out: list[RewardEdges] = []
    for value in sorted(layer_values, reverse=True):
        if value >= output_layer:
            continue
        r = output_layer - 1 - value
        e = slice(edge_start[r], edge_start[r] + edge_counts[r])
        s0 = source_start[r]
        out.append(
            RewardEdges(
                sources=sources[s0 : s0 + source_counts[r]],
                edge_source_local=inverse[e] - s0,
                edge_post=edge_post[e],
                edge_sign=edge_sign[e],
            )
        )
    return out


_SIGNS = np.array([1.0, -1.0], dtype=np.float32)  # an edge's sign by its key's last bit


def _filled(size: int, value: int) -> np.ndarray:
    """``np.full(size, value)`` of int64 (the same array, made at a fraction of the cost)."""
    out = np.empty(size, dtype=np.int64)
    out.fill(value)
    return out


def _by_layer(
    alive: np.ndarray, target: np.ndarray, layer_id: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The live rows, ordered by the layer of ``target[row]`` (ascending rows within a
    layer); returns them and their layer indices."""
    rows = alive.nonzero()[0]
    layer_of = layer_id[target[rows]]
    order = layer_of.argsort(kind="stable")
    return rows[order], layer_of[order]


def _starts(counts: np.ndarray) -> np.ndarray:
    """Where each group of ``counts`` starts in their concatenation (exclusive cumsum)."""
    return counts.cumsum() - counts


def _first_of_runs(x: np.ndarray) -> np.ndarray:
    """Per element of ``x``: whether it starts a run of equal values."""
    first = np.ones(x.size, dtype=bool)
    first[1:] = x[1:] != x[:-1]
    return first


def _equal_shares(owner: np.ndarray, num_owners: int) -> np.ndarray:
    """:func:`dynamics.equal_shares` in numpy, float32: 1 / (dendrites of the owner) per
    dendrite. The counts are exact integers and the division is IEEE float32 in both, so
    the bits are the same."""
    count = np.bincount(owner, minlength=num_owners)[owner].astype(np.float32)
    return np.float32(1.0) / count


@dataclass(frozen=True)
class Constants:
    """The per-cycle constants of one :class:`NetworkConfig`, as 0-dim float32 tensors.

    The configuration's floats are the source of truth; these tensors are derived from them
    once (:meth:`of`) and never change (the dataclass and the config are frozen). A
    :class:`~growsnn_torch.population.Population` holds the constants of its one config,
    and the per-synapse constants of learning (rates, pruning thresholds) in its slots;
    :meth:`Network.step` builds its population of one again when ``Network.config`` is
    another object (a replaced configuration). An op with such a tensor operand computes
    the value it would with the float (the op rounds the float to float32 first).
    """

    dendrite_threshold: Tensor
    dendrite_steepness: Tensor
    minus_dendrite_steepness: Tensor
    activity_decay: Tensor
    activity_complement: Tensor  # 1 − decay, computed in double like `1.0 - decay`
    activity_pivot: Tensor
    activity_pivot_complement: Tensor
    reward_potential_decay: Tensor
    theta_R_positive: Tensor
    minus_theta_R_negative: Tensor
    punishment_trace_decay: Tensor
    punishment_trace_gain: Tensor
    zero: Tensor
    one: Tensor
    normalise_floor: Tensor  # Eq. 8's divisor is at least this (1e-12)
    config: NetworkConfig  # the configuration they were made from

    @classmethod
    def of(cls, c: NetworkConfig) -> Constants:
        """The constants of ``c``, each rounded to float32 once."""

        def t(x: float) -> Tensor:
            return torch.tensor(float(x), dtype=torch.float32)

        return cls(
            dendrite_threshold=t(c.dendrite_threshold),
            dendrite_steepness=t(c.dendrite_steepness),
            minus_dendrite_steepness=t(-c.dendrite_steepness),
            activity_decay=t(c.activity_decay),
            activity_complement=t(1.0 - c.activity_decay),
            activity_pivot=t(c.activity_pivot),
            activity_pivot_complement=t(1.0 - c.activity_pivot),
            reward_potential_decay=t(c.reward_potential_decay),
            theta_R_positive=t(c.theta_R_positive),
            minus_theta_R_negative=t(-c.theta_R_negative),
            punishment_trace_decay=t(c.punishment_trace_decay),
            punishment_trace_gain=t(c.punishment_trace_gain),
            zero=t(0.0),
            one=t(1.0),
            normalise_floor=t(1e-12),
            config=c,
        )


__all__ = [
    "Constants",
    "CompiledArrays",
    "LayerIndex",
    "RewardEdges",
    "Topology",
    "compile_reward_edges",
    "compile_topology",
    "reward_gain",
]
