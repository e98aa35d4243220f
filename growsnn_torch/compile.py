"""The topology compiler: the tables, packed into index tensors and buffers for one cycle.

:func:`compile_topology` turns the three tables into a :class:`Topology`, everything a
cycle (:mod:`growsnn_torch.cycle`) needs to run as batched tensor ops, layer by layer in
feed-forward order: per layer its index tensors and its views of the packed
:class:`CycleBuffers`, Eq. 6's reward gain, and the per-synapse constants of learning. It
runs after every structural change (the rule is :class:`growsnn_torch.network.Network`'s).
Why the cycle is packed this way, and why much of the compile is numpy, is measured in
bench/RESULTS.md ("Why the cycle is written this way").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from . import dynamics as eq
from .config import NetworkConfig
from .tables import INPUT, AxonTable, DendriteTable, NeuronTable


@dataclass
class PackedRows:
    """The table rows of the packed cycle buffers (:class:`CycleBuffers`), in packed order."""

    neurons: Tensor  # layer by layer, inputs first
    dendrites: Tensor  # by their owner's layer
    forward_axons: Tensor  # by their target's layer: inhibitory, then excitatory axons
    forward_axon_source: Tensor  # the source neuron row of each


@dataclass
class LayerIndex:
    """One non-input layer of the forward pass (Eqs. 2–5), compiled once per structural change.

    The layer-local indices Eqs. 2 and 4 sum over and the layer's slices of the cycle buffers
    (:class:`CycleBuffers`): views, so that a cycle only runs tensor ops. The table rows of
    the layer (``neurons``, ``exc_axons``, ...) are properties, for inspection and
    ``bench/numpy_reference.py``.
    """

    # the layer's incoming axons, inhibitory then excitatory: their sources' positions in
    # the packed neuron buffers, and their slices of CycleBuffers.terms / axon_weight
    axon_source_packed: Tensor
    axon_out: Tensor  # O_a of the sources, then O_a · w_a (−w_a for inhibitory axons)
    axon_weight: Tensor  # w_a, and −w_a for the inhibitory axons
    exc_out: Tensor  # the excitatory part of axon_out (Eq. 2)
    exc_dendrite_local: Tensor  # target dendrite of each excitatory axon, index into `dendrites`
    # Eq. 4's signed terms, [O_d · w_d of the dendrites | −O_a · w_a of the inhibitory axons]
    # (the layer's block of CycleBuffers.terms: the axons' part is axon_out's start), and the
    # neuron each term goes to: [dendrite_owner_local | inh_target_local] (indices into
    # `neurons`; the two parts are properties)
    neuron_terms: Tensor
    dendrite_terms: Tensor
    neuron_term_target: Tensor
    # this layer's slices of the other cycle buffers
    dendrite_in: Tensor
    dendrite_out: Tensor
    dendrite_weight: Tensor
    neuron_in: Tensor
    potential: Tensor
    threshold: Tensor
    spike: Tensor
    noise: Tensor | None  # only with exploration noise
    # where the layer lies in the packed orders
    rows: PackedRows
    neuron_slice: slice
    dendrite_slice: slice
    axon_slice: slice
    n_inh: int

    @property
    def dendrite_owner_local(self) -> Tensor:
        """Owner of each dendrite of the layer, index into `neurons`."""
        return self.neuron_term_target[: self.dendrite_in.numel()]

    @property
    def inh_target_local(self) -> Tensor:
        """Target of each inhibitory axon into the layer, index into `neurons`."""
        return self.neuron_term_target[self.dendrite_in.numel() :]

    @property
    def neurons(self) -> Tensor:
        """Neuron rows of this layer."""
        return self.rows.neurons[self.neuron_slice]

    @property
    def dendrites(self) -> Tensor:
        """Dendrite rows of this layer's neurons."""
        return self.rows.dendrites[self.dendrite_slice]

    @property
    def exc_axons(self) -> Tensor:
        """Rows of the excitatory axons into this layer's dendrites."""
        return self.rows.forward_axons[self.axon_slice][self.n_inh :]

    @property
    def exc_source(self) -> Tensor:
        """Their presynaptic neuron rows."""
        return self.rows.forward_axon_source[self.axon_slice][self.n_inh :]

    @property
    def inh_axons(self) -> Tensor:
        """Rows of the inhibitory axons onto this layer's neurons."""
        return self.rows.forward_axons[self.axon_slice][: self.n_inh]

    @property
    def inh_source(self) -> Tensor:
        return self.rows.forward_axon_source[self.axon_slice][: self.n_inh]


@dataclass
class RewardEdges:
    """Unique (presynaptic, postsynaptic) neuron pairs whose source lies in one layer (Eq. 6).

    numpy arrays: only the compile reads them (:func:`reward_gain`)."""

    sources: np.ndarray  # distinct source rows in this layer
    edge_source_local: np.ndarray  # per edge: index into `sources`
    edge_post: np.ndarray  # per edge: postsynaptic neuron row
    edge_sign: np.ndarray  # float32: +1 excitatory, -1 inhibitory


@dataclass
class CycleBuffers:
    """Per-topology work space of one cycle: every live row of the tables once, *packed*.

    Neurons are packed layer by layer (inputs first), and so are dendrites and the axons of
    the forward pass (by the layer of their target; inhibitory, then excitatory axons), each
    in ascending row order within a layer, so that a layer's share of a buffer is one
    contiguous slice (a view in its :class:`LayerIndex`). ``terms`` holds per layer
    ``[O_d · w_d | −O_a- · w_a- | O_a+ · w_a+]``: its first two parts are Eq. 4's sum, one
    op, and its last two the axons' outputs, one op. A cycle gathers the state it reads
    from the tables into these buffers, computes in them, and writes what it changed back:
    the tables stay the only state between cycles.

    Learning (Eqs. 7–9) runs over all its connections at once, the *synapses*: excitatory
    axons, then learned inhibitory axons, then dendrites. ``weight`` holds their weights;
    the forward pass reads its dendrite part, ``dendrite_weight``.
    """

    # neurons (packed); input_* and hidden_* are views of the inputs and of the rest
    spike: Tensor
    potential: Tensor
    decay: Tensor  # δ and θ are set when a neuron is created: gathered at compile time
    threshold: Tensor
    neuron_in: Tensor
    noise: Tensor
    input_spike: Tensor
    input_potential: Tensor
    input_decay: Tensor
    input_threshold: Tensor
    input_cap: Tensor  # below θ: what an input keeps after firing (Eq. 5 for inputs)
    input_fired: Tensor  # bool, and a float scratch: Eq. 5 for inputs' work space
    input_scratch: Tensor
    hidden_spike: Tensor
    hidden_potential: Tensor
    hidden_decay: Tensor
    hidden_fired: Tensor  # bool copy of hidden_spike, for the reset
    # dendrites (packed)
    dendrite_in: Tensor
    dendrite_out: Tensor
    sums: Tensor  # [neuron_in | dendrite_in], adjacent: a cycle zeroes both in one op
    # per layer: dendrites, inhibitory and excitatory axons of the forward pass (packed)
    terms: Tensor
    axon_weight: Tensor  # the forward pass's axons (packed), −w for inhibitory ones
    # synapses: learning (views: axon_weight = excitatory and learned inhibitory axons,
    # dendrite_weight; axon_pre, dendrite_pre)
    weight: Tensor
    learned_axon_weight: Tensor
    dendrite_weight: Tensor
    pre: Tensor  # φ_i of each axon's source, φ_d of each dendrite
    axon_pre: Tensor
    dendrite_pre: Tensor
    post_reward: Tensor
    post_activity: Tensor
    change: Tensor
    eligibility: Tensor  # per synapse: the trace of NetworkConfig.punishment_trace_decay
    axon_eligibility: Tensor
    dendrite_eligibility: Tensor
    coactivity: Tensor  # pre · φ_j
    frozen: Tensor  # bool: Eq. 9's "no change while φ_i < 0"
    due: Tensor  # bool: [weak | grow], so that one test per cycle covers both
    due_array: np.ndarray  # due as a numpy view (the per-cycle test reads it)
    weak: Tensor  # bool, per synapse: below its pruning threshold
    normalise_total: Tensor
    normalise_scratch: Tensor
    normalise_has_weight: Tensor  # bool, per dendrite
    # neuron rows [0, n): φ_i, and a scratch for it
    phi: Tensor
    phi_scratch: Tensor
    phi_below_pivot: Tensor  # bool
    trace_scratch: Tensor
    dendrite_trace_scratch: Tensor
    # non-input neurons (ascending rows): Eq. 10
    reward_potential: Tensor
    activity: Tensor
    growth_reward: Tensor
    grow: Tensor  # bool, per non-input neuron: |R_j| reached θ_R
    grow_negative: Tensor
    # 0-dim: this cycle's rewards (learning_reward: Eq. 6; growth_reward_scalar: Eq. 10)
    learning_reward: Tensor
    growth_reward_scalar: Tensor


@dataclass
class Topology:
    """Everything one cycle needs, compiled from the tables after each structural change.

    Besides index tensors it holds views of the table columns (``*_rows``), so a change of
    the tables' structure (growth, pruning, compaction) makes it stale: every such change
    is an event, and the network recompiles when its event log changed since the compile
    (``Network.topology_is_stale``).
    """

    layers: list[LayerIndex]
    reward_layers: list[RewardEdges]  # from the layer before the outputs back to the inputs
    exc_axons: Tensor
    exc_source: Tensor
    exc_post: Tensor
    learned_inh_axons: Tensor
    learned_inh_source: Tensor
    learned_inh_post: Tensor
    dendrites: Tensor
    dendrite_owner: Tensor
    non_input_neurons: Tensor
    reward_gain: Tensor  # ρ_i / global reward for every neuron row (Eq. 6 is linear)
    owner_count: int  # neuron rows spanned (for normalisation buffers)
    dendrite_equal_share: Tensor  # 1 / dendrites of the owner, per dendrite (Eq. 8 fallback)
    rows: PackedRows  # table rows of the packed cycle buffers
    forward_axon_sign: Tensor  # +1 excitatory, −1 inhibitory (Eq. 4 subtracts them)
    learned_axon_rows: Tensor  # excitatory then learned inhibitory axons (learning order)
    learned_axon_source: Tensor
    # synapses (learning): per synapse
    synapse_post: Tensor  # postsynaptic neuron row (the dendrite's owner)
    synapse_rate: Tensor  # η_a, −η_a (Eq. 9) or η_d
    synapse_frozen_below: Tensor  # 0 for learned inhibition (Eq. 9), −∞ for the others
    synapse_prune_below: Tensor  # pruning threshold of each synapse
    reward_gain_non_input: Tensor
    buffers: CycleBuffers
    constants: Constants
    config: NetworkConfig  # the configuration the constants were compiled from
    # views of the table columns, rows [0, n)
    activity_rows: Tensor
    spike_rows: Tensor
    reward_rows: Tensor
    dendrite_activity_rows: Tensor
    dendrite_output_rows: Tensor
    output_spikes: Tensor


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
    constants: Constants | None = None,
) -> Topology:
    """Compile the tables into a :class:`Topology` (after every structural change).

    ``constants``: those of an earlier compile, reused when they were derived from this
    very ``config`` (see :class:`Constants`).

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
    alive_rows = np.flatnonzero(alive_n)
    neuron_rows = alive_rows[layer[alive_rows].argsort(kind="stable")]
    # the layers present, ascending, and their sizes (layer numbers are small: one more
    # than the number of layers ever inserted)
    layer_sizes = np.bincount(layer[neuron_rows])
    layer_values = np.flatnonzero(layer_sizes)
    neuron_counts = layer_sizes[layer_values]
    n_layers = layer_values.size
    layer_id = np.full(n, -1, dtype=np.int64)  # per row: index into layer_values
    layer_id[neuron_rows] = np.arange(n_layers).repeat(neuron_counts)
    packed = np.full(n, -1, dtype=np.int64)  # per row: position in the neuron buffers
    packed[neuron_rows] = np.arange(neuron_rows.size)
    neuron_local = packed - _starts(neuron_counts)[layer_id]
    # Dendrites, by their owner's layer.
    owner = dt.view("owner")
    dendrite_rows, dendrite_layer = _by_layer(dt.view("alive"), owner, layer_id)
    dendrite_owner = owner[dendrite_rows]
    dendrite_counts = np.bincount(dendrite_layer, minlength=n_layers)
    dendrite_local = np.full(nd, -1, dtype=np.int64)  # per row: index within its layer
    dendrite_local[dendrite_rows] = (
        np.arange(dendrite_rows.size) - _starts(dendrite_counts)[dendrite_layer]
    )
    # Axons, by their target's layer: per layer its inhibitory, then its excitatory axons.
    ax_alive = at.view("alive")
    inh = at.view("inhibitory")
    source = at.view("source")
    target_neuron = at.view("target_neuron")
    axon_rows = np.flatnonzero(ax_alive)
    axon_inh = inh[axon_rows]
    key = layer_id[target_neuron[axon_rows]] * 2 + ~axon_inh
    order = key.argsort(kind="stable")
    forward_axons = axon_rows[order]
    forward_inh = axon_inh[order]
    forward_source = source[forward_axons]
    counts = np.bincount(key[order], minlength=2 * n_layers).reshape(n_layers, 2)
    exc_rows = forward_axons[~forward_inh]
    inh_rows = forward_axons[forward_inh]
    exc_post = target_neuron[exc_rows]
    exc_dendrite_local = dendrite_local[at.view("target_dendrite")[exc_rows]]
    inh_target_local = neuron_local[target_neuron[inh_rows]]
    learned_inh = np.flatnonzero(ax_alive & inh & ~at.view("local"))
    learned_axon_rows = np.concatenate([exc_rows, learned_inh])
    learned_inh_post = target_neuron[learned_inh]
    # Synapses (learning): excitatory axons, learned inhibitory axons, dendrites.
    ne, ni, ndl = exc_rows.size, learned_inh.size, dendrite_rows.size
    parts = [ne, ni, ndl]

    def per_synapse(*values: float) -> Tensor:
        # one float32 constant per part (numpy rounds a float to float32 as torch does)
        return torch.from_numpy(np.array(values, dtype=np.float32).repeat(parts))

    layer_list = layer_values.tolist()
    reward_layers = compile_reward_edges(
        source, target_neuron, exc_rows, learned_inh, layer, layer_list, output_rows
    )
    gain = reward_gain(reward_layers, n, output_rows)
    non_input = np.flatnonzero(alive_n & (nt.view("kind") != INPUT))
    noise = c.neuron_noise_std > 0.0
    t = torch.from_numpy
    rows = PackedRows(t(neuron_rows), t(dendrite_rows), t(forward_axons), t(forward_source))
    b = _allocate_buffers(
        nt, neuron_rows, c.n_inputs, forward_axons.size, ne + ni, ndl, n, nd,
        non_input.size,
    )  # fmt: skip
    # Per layer: the slices of the packed orders.
    source_packed = t(packed[forward_source])
    exc_dendrite_local_t = t(exc_dendrite_local)
    dendrite_owner_local = neuron_local[dendrite_owner]
    neuron_counts = neuron_counts.tolist()
    dendrite_counts = dendrite_counts.tolist()
    inh_counts, exc_counts = counts.T.tolist()
    layers = []
    at_n = at_d = at_e = at_h = 0
    for k in range(n_layers):
        ns = slice(at_n, at_n + neuron_counts[k])
        ds = slice(at_d, at_d + dendrite_counts[k])
        es = slice(at_e, at_e + exc_counts[k])
        hs = slice(at_h, at_h + inh_counts[k])
        fs = slice(at_e + at_h, es.stop + hs.stop)
        at_n, at_d, at_e, at_h = ns.stop, ds.stop, es.stop, hs.stop
        if layer_list[k] == 0:
            continue  # the input layer: Eq. 5 for inputs, before the layers
        # the layer's block of b.terms: [dendrites | inhibitory | excitatory axons]
        block = b.terms[ds.start + fs.start : ds.stop + fs.stop]
        nd_k, ni_k = dendrite_counts[k], inh_counts[k]
        axon_out = block[nd_k:]
        layers.append(
            LayerIndex(
                axon_source_packed=source_packed[fs],
                axon_out=axon_out,
                axon_weight=b.axon_weight[fs],
                exc_out=axon_out[ni_k:],
                exc_dendrite_local=exc_dendrite_local_t[es],
                neuron_terms=block[: nd_k + ni_k],
                dendrite_terms=block[:nd_k],
                neuron_term_target=t(
                    np.concatenate([dendrite_owner_local[ds], inh_target_local[hs]])
                ),
                dendrite_in=b.dendrite_in[ds],
                dendrite_out=b.dendrite_out[ds],
                dendrite_weight=b.dendrite_weight[ds],
                neuron_in=b.neuron_in[ns],
                potential=b.potential[ns],
                threshold=b.threshold[ns],
                spike=b.spike[ns],
                noise=b.noise[ns] if noise else None,
                rows=rows,
                neuron_slice=ns,
                dendrite_slice=ds,
                axon_slice=fs,
                n_inh=ni_k,
            )
        )
    if constants is None or constants.config is not c:
        constants = Constants.of(c)
    dendrite_owner_t = t(dendrite_owner)
    exc_post_t, learned_inh_post_t = t(exc_post), t(learned_inh_post)
    non_input_t = t(non_input)
    return Topology(
        layers=layers,
        reward_layers=reward_layers,
        exc_axons=t(exc_rows),
        exc_source=t(source[exc_rows]),
        exc_post=exc_post_t,
        learned_inh_axons=t(learned_inh),
        learned_inh_source=t(source[learned_inh]),
        learned_inh_post=learned_inh_post_t,
        dendrites=rows.dendrites,
        dendrite_owner=dendrite_owner_t,
        non_input_neurons=non_input_t,
        reward_gain=t(gain),
        owner_count=n,
        dendrite_equal_share=t(_equal_shares(dendrite_owner, n)),
        rows=rows,
        forward_axon_sign=t(np.where(forward_inh, np.float32(-1), np.float32(1))),
        learned_axon_rows=t(learned_axon_rows),
        learned_axon_source=t(source[learned_axon_rows]),
        synapse_post=t(np.concatenate([exc_post, learned_inh_post, dendrite_owner])),
        synapse_rate=per_synapse(c.eta_a, -c.eta_a, c.eta_d),
        synapse_frozen_below=per_synapse(-math.inf, 0.0, -math.inf),
        synapse_prune_below=per_synapse(
            c.prune_threshold, c.prune_threshold, c.dendrite_prune_threshold
        ),
        reward_gain_non_input=t(gain[non_input]),
        buffers=b,
        constants=constants,
        config=c,
        activity_rows=nt.activity[:n],
        spike_rows=nt.spike[:n],
        reward_rows=nt.reward[:n],
        dendrite_activity_rows=dt.activity[:nd],
        dendrite_output_rows=dt.output[:nd],
        output_spikes=nt.spike[output_rows],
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
    neg = np.concatenate(
        [np.zeros(exc_rows.size, dtype=np.int64), np.ones(inh_rows.size, dtype=np.int64)]
    )
    # Edges by the layer of their source, the layer before the outputs first: rank r is
    # layer output_layer - 1 - r; sources in the output layer rank last and are left out.
    output_layer = int(layer[output_rows].max())
    src_layer = layer[src]
    rank = np.where(src_layer < output_layer, output_layer - 1 - src_layer, output_layer)
    # Eq. 6 counts postsynaptic *neurons*: one edge per (source, post, sign). One sort by
    # (rank, source, post, sign) puts each rank's edges in one run, sources ascending.
    key = np.sort(((rank * n + src) * n + post) * 2 + neg)
    key = key[_first_of_runs(key)]
    edge_sign = np.where(key % 2 == 1, np.float32(-1), np.float32(1))
    edge_post = (key // 2) % n
    src_u = (key // 2 // n) % n
    edge_rank = key // 2 // n // n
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


def _by_layer(
    alive: np.ndarray, target: np.ndarray, layer_id: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The live rows, ordered by the layer of ``target[row]`` (ascending rows within a
    layer); returns them and their layer indices."""
    rows = np.flatnonzero(alive)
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
    once (:meth:`of`) and never change (the dataclass and the config are frozen). The rule
    for refreshing them: a :class:`Topology` holds the constants of the config it was
    compiled from (``Topology.config``), and :meth:`Network.step` recompiles when
    ``Network.config`` is another object (a replaced configuration). The per-synapse
    tensors of learning (``Topology.synapse_rate``, ``synapse_prune_below``, ...) are derived
    from the same config at each compile. An op with such a tensor operand computes the
    value it would with the float (the op rounds the float to float32 first).
    """

    dendrite_threshold: Tensor
    dendrite_steepness: Tensor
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


def _allocate_buffers(
    nt: NeuronTable,
    neuron_rows: np.ndarray,
    n_inputs: int,
    n_forward_axons: int,
    n_axon: int,
    n_dendrites: int,
    n_rows: int,
    n_dendrite_rows: int,
    n_non_input: int,
) -> CycleBuffers:
    """The buffers of :class:`CycleBuffers`, carved out of one float and one bool block."""
    nn = neuron_rows.size
    n_syn = n_axon + n_dendrites
    floats = _carve(
        torch.float32,
        spike=nn, potential=nn, sums=nn + n_dendrites, noise=nn, dendrite_out=n_dendrites,
        terms=n_dendrites + n_forward_axons, axon_weight=n_forward_axons,
        weight=n_syn, pre=n_syn, post_reward=n_syn, post_activity=n_syn, change=n_syn,
        eligibility=n_syn, coactivity=n_syn,
        normalise_total=n_rows, normalise_scratch=n_dendrites,
        phi=n_rows, phi_scratch=n_rows, trace_scratch=n_rows,
        dendrite_trace_scratch=n_dendrite_rows,
        reward_potential=n_non_input, activity=n_non_input, growth_reward=n_non_input,
        input_scratch=n_inputs,
    )  # fmt: skip
    bools = _carve(
        torch.bool, frozen=n_syn, due=n_syn + n_non_input, grow_negative=n_non_input,
        input_fired=n_inputs, hidden_fired=nn - n_inputs, phi_below_pivot=n_rows,
        normalise_has_weight=n_dendrites,
    )  # fmt: skip
    # δ and θ are set when a neuron is created: gathered (copied) once per compile
    decay = torch.from_numpy(nt.view("decay")[neuron_rows])
    threshold = torch.from_numpy(nt.view("threshold")[neuron_rows])
    spike, potential = floats["spike"], floats["potential"]
    weight, pre, due = floats["weight"], floats["pre"], bools["due"]
    sums = floats["sums"]
    return CycleBuffers(
        neuron_in=sums[:nn],
        dendrite_in=sums[nn:],
        **floats,
        **bools,
        decay=decay,
        threshold=threshold,
        input_spike=spike[:n_inputs],
        input_potential=potential[:n_inputs],
        input_decay=decay[:n_inputs],
        input_threshold=threshold[:n_inputs],
        input_cap=eq.input_remainder_cap(threshold[:n_inputs]),
        hidden_spike=spike[n_inputs:],
        hidden_potential=potential[n_inputs:],
        hidden_decay=decay[n_inputs:],
        learned_axon_weight=weight[:n_axon],
        dendrite_weight=weight[n_axon:],
        axon_pre=pre[:n_axon],
        dendrite_pre=pre[n_axon:],
        axon_eligibility=floats["eligibility"][:n_axon],
        dendrite_eligibility=floats["eligibility"][n_axon:],
        weak=due[:n_syn],
        grow=due[n_syn:],
        due_array=due.numpy(),
        learning_reward=torch.zeros((), dtype=torch.float32),
        growth_reward_scalar=torch.zeros((), dtype=torch.float32),
    )


def _carve(dtype: torch.dtype, **sizes: int) -> dict[str, Tensor]:
    """Zeroed 1-D tensors of the given sizes, as views of one block (one allocation)."""
    block = torch.zeros(sum(sizes.values()), dtype=dtype)
    return dict(zip(sizes, block.split_with_sizes(list(sizes.values())), strict=True))


__all__ = [
    "Constants",
    "CycleBuffers",
    "LayerIndex",
    "PackedRows",
    "RewardEdges",
    "Topology",
    "compile_reward_edges",
    "compile_topology",
    "reward_gain",
]
