"""The packed slots of a population: N networks' compiled topologies as one set of flat tensors.

A population (:mod:`growsnn_torch.population`) keeps the table columns of all its runs in
one storage table per kind (neurons, dendrites, axons; row 0 of each is an inert dummy row),
and steps them with one batched cycle (:mod:`growsnn_torch.cycle`). The cycle runs over the
packed buffers laid out here. Each non-input layer ``k`` of the population (the ``k``-th
non-input layer of every run, feed-forward order) is one block per buffer; in it each run
owns a *slot* of fixed capacity, followed by one sink entry per block::

    neurons:   [inputs of run 0 | run 1 | ...] [layer 1: slot run 0 | slot run 1 | ... | sink] ...
    dendrites:                                 [layer 1: slot run 0 | slot run 1 | ... | sink] ...
    terms:     per layer [dendrites | inhibitory axons (slots) | excitatory axons (slots)]
    synapses:  [learned axons: slot run 0 | slot run 1 | ...] [dendrites, as above]
    non-input neurons: [slot run 0 | slot run 1 | ...]

Padding entries are inert: they read and write the dummy rows, have zero weights and rates,
an infinite threshold and a pruning threshold of −∞, and they add only into a block's sink,
so that no real entry ever reads what padding computed. A run's entries in each slot are in
the order of its :class:`~growsnn_torch.compile.Topology`, which is the order of the network
alone: every sum (``index_add_``) adds a row's terms in the same order, and every other op is
elementwise, so a run's bits do not depend on the other runs or on its position.

A structural change of run ``r`` rewrites only run ``r``'s slots (:meth:`PopulationSlots.write`);
when its new topology does not fit its capacities, the population builds new slots for all
runs (:func:`build_slots`), with capacities grown by half.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from . import dynamics as eq
from .compile import Constants, Topology
from .config import NetworkConfig
from .tables import AxonTable, DendriteTable, NeuronTable

DUMMY_ROW = 0
"""Row 0 of every storage table: the inert row every padding entry reads and writes."""


@dataclass
class Needs:
    """What one run's topology takes of each slot: per non-input layer (feed-forward order)
    its neurons, dendrites, inhibitory and excitatory axons; its learned axons and its
    non-input neurons."""

    neurons: list[int]
    dendrites: list[int]
    inh: list[int]
    exc: list[int]
    learned: int
    non_input: int

    @classmethod
    def of(cls, topo: Topology) -> Needs:
        neurons, dendrites, inh, exc = topo.arrays.counts.tolist()
        return cls(
            neurons=neurons,
            dendrites=dendrites,
            inh=inh,
            exc=exc,
            learned=_learned(topo),
            non_input=topo.non_input_neurons.numel(),
        )


def _learned(topo: Topology) -> int:
    """The learned-axon slots a topology takes: its excitatory and learned inhibitory axons."""
    return topo.exc_axons.numel() + topo.learned_inh_axons.numel()


_PER_LAYER = ("neurons", "dendrites", "inh", "exc")


def _headroom(need: np.ndarray) -> np.ndarray:
    """Slot capacities for needs (ints ≥ 0): half as much again, and at least 2 more."""
    return need + np.maximum(2, (need + 1) // 2)  # ((need + 1) // 2: ⌈need / 2⌉)


def capacities(
    needs: list[Needs], previous: dict[str, np.ndarray] | None = None
) -> dict[str, np.ndarray]:
    """Slot capacities for runs with these needs: per layer ``[L, N]`` arrays for neurons,
    dendrites, inh and exc (L: the most layers of any run, plus one spare layer), and ``[N]``
    for learned and non_input. A layer's capacity covers the need of the layer itself and
    of its neighbours, so that a run that inserts a layer (its layers move up by one) still
    fits. With the ``previous`` capacities (of the same runs), no capacity shrinks: a run
    whose network shrank (pruning) and grows again fits where it fitted before, so that
    re-packs become rarer as the runs age."""
    n_layers = max(len(n.neurons) for n in needs) + 1
    if previous is not None:
        n_layers = max(n_layers, previous["neurons"].shape[0])
    # per kind, layer (shifted by one, a zero on either side) and run: the need
    padded = np.zeros((len(_PER_LAYER), n_layers + 2, len(needs)), dtype=np.int64)
    for r, need in enumerate(needs):
        if need.neurons:
            padded[:, 1 : 1 + len(need.neurons), r] = [getattr(need, k) for k in _PER_LAYER]
    # layer k's capacity covers the needs of layers k − 1, k and k + 1 (needs are ≥ 0)
    near = np.maximum(np.maximum(padded[:, :-2], padded[:, 1:-1]), padded[:, 2:])
    per_layer = _headroom(near)
    out: dict[str, np.ndarray] = {}
    for i, name in enumerate(_PER_LAYER):
        cap = per_layer[i]
        if previous is not None:
            before = previous[name]
            np.maximum(cap[: before.shape[0]], before, out=cap[: before.shape[0]])
        out[name] = cap
    for name in ("learned", "non_input"):
        out[name] = _headroom(np.array([getattr(n, name) for n in needs], dtype=np.int64))
        if previous is not None:
            np.maximum(out[name], previous[name], out=out[name])
    return out


def _ranges(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """The positions ``starts[k] + i`` for ``i < counts[k]``, for every k in turn."""
    total = int(counts.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    return np.repeat(starts - (counts.cumsum() - counts), counts) + np.arange(total)


def _spread(counts: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """For each kind ``i`` of entries laid out ``counts[i, k]`` per layer k in turn
    (``counts``: ``[kinds, L]``): each entry's layer and its index within its layer (the
    positions of :func:`_ranges` are then ``starts[layer] + index``). All kinds in one pass
    (a slot write's share of numpy calls is its cost)."""
    flat = counts.ravel()
    group = np.arange(flat.size).repeat(flat)  # (kind i, layer k) as i · L + k
    index = np.arange(group.size) - (flat.cumsum() - flat)[group]
    layer = group % counts.shape[1]
    ends = counts.sum(axis=1).cumsum().tolist()
    return [(layer[a:b], index[a:b]) for a, b in zip([0, *ends[:-1]], ends, strict=True)]


@dataclass
class LayerBlock:
    """One non-input layer of the population's forward pass: views of the packed buffers
    (:class:`PopulationSlots`) that one cycle's ops for this layer read and write."""

    axon_source_packed: Tensor  # the sources' positions in the packed neuron buffers
    axon_out: Tensor  # O_a of the sources, then O_a · w_a (−w_a for inhibitory axons)
    axon_weight: Tensor
    exc_out: Tensor  # the excitatory part of axon_out (Eq. 2)
    exc_dendrite_local: Tensor  # target dendrite of each excitatory axon, in the block
    neuron_terms: Tensor  # [O_d · w_d of the dendrites | −O_a · w_a of the inhibitory axons]
    dendrite_terms: Tensor
    neuron_term_target: Tensor  # the neuron of the block each term goes to
    dendrite_in: Tensor
    dendrite_out: Tensor
    dendrite_weight: Tensor
    neuron_in: Tensor
    potential: Tensor
    threshold: Tensor
    spike: Tensor
    noise: Tensor


def _carve(dtype: torch.dtype, **sizes: int) -> dict[str, Tensor]:
    """Zeroed 1-D tensors of the given sizes, as views of one block (one allocation)."""
    block = torch.zeros(sum(sizes.values()), dtype=dtype)
    return dict(zip(sizes, block.split_with_sizes(list(sizes.values())), strict=True))


def _layout(caps: np.ndarray, sink: int) -> tuple[np.ndarray, np.ndarray]:
    """Per layer ``[L]`` the block starts (relative), and per ``[L, N]`` slot start within
    its block, for slots of ``caps`` with ``sink`` extra entries at the end of each block."""
    sizes = caps.sum(axis=1) + sink
    block_start = np.cumsum(sizes) - sizes
    slot_start = np.cumsum(caps, axis=1) - caps
    return block_start, slot_start


class PopulationSlots:
    """Index tensors, per-entry constants and work buffers of one batched cycle over all runs.

    Built by :func:`build_slots` for given capacities; :meth:`write` puts one run's compiled
    topology into its slots. The integer and float arrays that slots hold are numpy arrays
    sharing memory with the tensors the cycle reads (``torch.from_numpy``), so that a
    slot write is a few numpy slice assignments.
    """

    def __init__(
        self,
        caps: dict[str, np.ndarray],
        n_runs: int,
        config: NetworkConfig,
        constants: Constants,
        neuron_rows: int,
        dendrite_rows: int,
    ) -> None:
        c = config
        self.caps = caps
        self.n_runs = N = n_runs
        self.config = c
        self.constants = constants
        self.n_in, self.n_out = c.n_inputs, c.n_outputs
        L = caps["neurons"].shape[0]
        self.n_layers = L
        cn, cd, ch, ce = caps["neurons"], caps["dendrites"], caps["inh"], caps["exc"]
        n_inputs = N * self.n_in
        # neuron and dendrite blocks (one sink each), forward axons [inh | exc] per layer
        nb, self.n_slot = _layout(cn, 1)
        db, self.d_slot = _layout(cd, 1)
        self.n_block = nb + n_inputs
        self.d_block = db
        self.n_size = cn.sum(axis=1) + 1
        self.d_size = cd.sum(axis=1) + 1
        self.h_size = ch.sum(axis=1)
        self.e_size = ce.sum(axis=1)
        self.h_slot = np.cumsum(ch, axis=1) - ch
        self.e_slot = np.cumsum(ce, axis=1) - ce
        f_sizes = self.h_size + self.e_size
        self.f_block = np.cumsum(f_sizes) - f_sizes
        t_sizes = self.d_size + f_sizes
        self.t_block = np.cumsum(t_sizes) - t_sizes
        # per layer: where its entries start among the excitatory axons' dendrites, and
        # among the terms' targets ([dendrites | inhibitory axons] per layer)
        self.e_block = np.cumsum(self.e_size) - self.e_size
        g_sizes = self.d_size + self.h_size
        self.g_block = np.cumsum(g_sizes) - g_sizes
        # per layer its sinks: the neuron's packed position and index in the block, and the
        # dendrite's index in the block
        self.n_sink_local = self.n_size - 1
        self.n_sink_packed = self.n_block + self.n_sink_local
        self.d_sink_local = self.d_size - 1
        nn = int(n_inputs + self.n_size.sum())
        nd = int(self.d_size.sum())
        nf = int(f_sizes.sum())
        nt_ = int(t_sizes.sum())
        self.la_slot = np.cumsum(caps["learned"]) - caps["learned"]
        self.ni_slot = np.cumsum(caps["non_input"]) - caps["non_input"]
        nla = int(caps["learned"].sum())
        nni = int(caps["non_input"].sum())
        nsyn = nla + nd
        self.n_learned = nla
        self.n_synapses, self.n_non_input = nsyn, nni
        S, SD = neuron_rows, dendrite_rows

        def ints(size: int, fill: int = 0) -> tuple[np.ndarray, Tensor]:
            a = np.full(size, fill, dtype=np.int64)
            return a, torch.from_numpy(a)

        def floats(size: int, fill: float = 0.0) -> tuple[np.ndarray, Tensor]:
            a = np.full(size, fill, dtype=np.float32)
            return a, torch.from_numpy(a)

        # ---- index arrays and per-entry constants (numpy twins written by `write`)
        self.rows_neurons_np, self.rows_neurons = ints(nn)
        self.decay_np, self.decay = floats(nn)
        self.threshold_np, self.threshold = floats(nn, math.inf)
        self.rows_dendrites_np, self.rows_dendrites = ints(nd)
        self.equal_share_np, self.dendrite_equal_share = floats(nd)
        self.forward_axons_np, self.forward_axons = ints(nf)
        self.source_packed_np, self.source_packed = ints(nf)
        self.forward_sign_np, self.forward_axon_sign = floats(nf, 1.0)
        self.exc_local_np, self.exc_dendrite_local = ints(int(self.e_size.sum()))
        self.term_target_np, self.neuron_term_target = ints(int((self.d_size + self.h_size).sum()))
        self.learned_rows_np, self.learned_axon_rows = ints(nla)
        self.learned_source_np, self.learned_axon_source = ints(nla)
        # the packed dendrite of each learned excitatory axon; the others' is the sink of
        # the first layer's block (whose owner is the dummy row)
        self.dendrite_sink = int(self.d_block[0] + self.d_size[0] - 1)
        self.learned_dendrite_np, self.learned_axon_dendrite = ints(nla, self.dendrite_sink)
        # the source of each learned excitatory axon; the dummy row (which never fires) for
        # the others, whose own effect is then 0 (class_axon_probation_cycles)
        self.own_source_np, self.own_source = ints(nla)
        self.synapse_post_np, self.synapse_post = ints(nsyn)
        self.synapse_rate_np, self.synapse_rate = floats(nsyn)
        self.frozen_below_np, self.synapse_frozen_below = floats(nsyn, -math.inf)
        self.prune_below_np, self.synapse_prune_below = floats(nsyn, -math.inf)
        self.synapse_run_np, self.synapse_run = ints(nsyn)
        self.non_input_np, self.non_input_rows = ints(nni)
        self.gain_ni_np, self.reward_gain_non_input = floats(nni)
        self.ni_run_np, self.non_input_run = ints(nni)
        self.ni_local_row = np.full(nni, -1, dtype=np.int64)  # the run's own row (growth)
        self.gain_rows_np, self.reward_gain = floats(S)
        # θ_j (1 − δ) of each row of a neuron with a dendrite, else −∞ (prune_unfireable)
        self.firing_input_np, self.firing_input = floats(S, -math.inf)
        self.row_run_np, self.row_run = ints(S)
        self.output_rows_np, self.output_rows = ints(N * self.n_out)
        self.learned_inh_count = np.zeros(N, dtype=np.int64)
        self.layer_count = np.zeros(N, dtype=np.int64)  # non-input layers of each run
        # padding defaults that are not the fill value of their array
        self._pad_all()
        # what each run's slots hold, the rest being padding: per layer [4, L, N] its
        # neurons, dendrites, inhibitory and excitatory axons; learned axons and non-input
        # neurons [N]
        self.held = np.zeros((4, L, N), dtype=np.int64)
        self.per_layer_caps = np.stack([caps[name] for name in _PER_LAYER])  # [4, L, N]
        self.held_learned = np.zeros(N, dtype=np.int64)
        self.held_non_input = np.zeros(N, dtype=np.int64)

        # ---- work buffers
        f = _carve(
            torch.float32,
            spike=nn, potential=nn, sums=nn + nd, noise=nn, dendrite_out=nd,
            terms=nt_, axon_weight=nf,
            weight=nsyn, pre=nsyn, post_reward=nsyn, post_activity=nsyn, change=nsyn,
            punished_change=nsyn, eligibility=nsyn, coactivity=nsyn,
            normalise_total=S, normalise_scratch=nd,
            phi=S, phi_scratch=S, trace_scratch=S, row_reward=S, noise_rows=S,
            dendrite_trace_scratch=SD,
            reward_potential=nni, activity=nni, growth_reward=nni,
            input_scratch=n_inputs, output=N * self.n_out,
            learning_reward=N, growth_reward_run=N,
            ceiling_sums=nd + S, dendrite_ceiling_out=nd, ceiling_terms=nd,
            own_term=nla, own_in=nla, own_out=nla, own_credit_change=nla,
            own_punished_change=nla, probation_trace=nla, probation_credit=nla,
        )  # fmt: skip
        b = _carve(
            torch.bool,
            frozen=nsyn, due=nsyn + nni + S, grow_negative=nni, input_fired=n_inputs,
            hidden_fired=nn - n_inputs, phi_below_pivot=S, normalise_has_weight=nd,
            punished_synapse=nsyn, punished_run=N,
        )  # fmt: skip
        for name, t in {**f, **b}.items():
            setattr(self, name, t)
        self.neuron_in, self.dendrite_in = self.sums[:nn], self.sums[nn:]
        self.input_spike, self.input_potential = self.spike[:n_inputs], self.potential[:n_inputs]
        self.input_decay, self.input_threshold = self.decay[:n_inputs], self.threshold[:n_inputs]
        self.input_cap_np, self.input_cap = floats(n_inputs)
        self.hidden_spike = self.spike[n_inputs:]
        self.hidden_potential = self.potential[n_inputs:]
        self.hidden_decay = self.decay[n_inputs:]
        self.learned_axon_weight, self.dendrite_weight = self.weight[:nla], self.weight[nla:]
        self.axon_pre, self.dendrite_pre = self.pre[:nla], self.pre[nla:]
        self.dendrite_owner = self.synapse_post[nla:]  # storage row of each dendrite's owner
        self.axon_eligibility = self.eligibility[:nla]
        self.dendrite_eligibility = self.eligibility[nla:]
        self.weak, self.grow = self.due[:nsyn], self.due[nsyn : nsyn + nni]
        self.unfireable = self.due[nsyn + nni :]  # per storage row (prune_unfireable)
        # the input ceiling's sums: per dendrite, then per storage row
        self.dendrite_ceiling_in = self.ceiling_sums[:nd]
        self.neuron_ceiling = self.ceiling_sums[nd:]
        self.learning_reward_np = self.learning_reward.numpy()
        self.growth_reward_run_np = self.growth_reward_run.numpy()
        self.punished_run_np = self.punished_run.numpy()
        self.due_array = self.due.numpy()
        self.output_spikes = self.output.view(N, self.n_out)
        self.all_layers = [self._layer_block(k) for k in range(L)]
        self.layers: list[LayerBlock] = []  # those some run has entries in (the cycle's)

    # ------------------------------------------------------------------ layout
    def _pad_all(self) -> None:
        """Make every entry padding: the arrays' fill values are, but for the terms' targets,
        the axons' sources and their dendrites (each layer's sinks) and the runs of the learned
        axons' and non-input neurons' padding."""
        for k in range(self.n_layers):
            g0, f0, e0 = int(self.g_block[k]), int(self.f_block[k]), int(self.e_block[k])
            self.term_target_np[g0 : g0 + int(self.d_size[k] + self.h_size[k])] = int(
                self.n_sink_local[k]
            )
            f_end = f0 + int(self.h_size[k] + self.e_size[k])
            self.source_packed_np[f0:f_end] = int(self.n_sink_packed[k])
            self.exc_local_np[e0 : e0 + int(self.e_size[k])] = int(self.d_sink_local[k])
        runs = np.arange(self.n_runs)
        self.synapse_run_np[: self.n_learned] = runs.repeat(self.caps["learned"])
        self.ni_run_np[:] = runs.repeat(self.caps["non_input"])

    def _layer_block(self, k: int) -> LayerBlock:
        ns = slice(int(self.n_block[k]), int(self.n_block[k] + self.n_size[k]))
        ds = slice(int(self.d_block[k]), int(self.d_block[k] + self.d_size[k]))
        nd_k, nh_k, ne_k = int(self.d_size[k]), int(self.h_size[k]), int(self.e_size[k])
        t0 = int(self.t_block[k])
        f0 = int(self.f_block[k])
        fs = slice(f0, f0 + nh_k + ne_k)
        block = self.terms[t0 : t0 + nd_k + nh_k + ne_k]
        axon_out = block[nd_k:]
        e0, g0 = int(self.e_block[k]), int(self.g_block[k])
        return LayerBlock(
            axon_source_packed=self.source_packed[fs],
            axon_out=axon_out,
            axon_weight=self.axon_weight[fs],
            exc_out=axon_out[nh_k:],
            exc_dendrite_local=self.exc_dendrite_local[e0 : e0 + ne_k],
            neuron_terms=block[: nd_k + nh_k],
            dendrite_terms=block[:nd_k],
            neuron_term_target=self.neuron_term_target[g0 : g0 + nd_k + nh_k],
            dendrite_in=self.dendrite_in[ds],
            dendrite_out=self.dendrite_out[ds],
            dendrite_weight=self.dendrite_weight[ds],
            neuron_in=self.neuron_in[ns],
            potential=self.potential[ns],
            threshold=self.threshold[ns],
            spike=self.spike[ns],
            noise=self.noise[ns],
        )

    # ------------------------------------------------------------------ one run
    def fits(self, r: int, topo: Topology) -> bool:
        """Whether run ``r``'s compiled ``topo`` fits its slots."""
        counts = topo.arrays.counts
        n_layers = counts.shape[1]
        if n_layers > self.n_layers:
            return False
        if _learned(topo) > self.caps["learned"][r]:
            return False
        if topo.non_input_neurons.numel() > self.caps["non_input"][r]:
            return False
        return bool((counts <= self.per_layer_caps[:, :n_layers, r]).all())

    def _pad(self, r: int, held: np.ndarray, gone: np.ndarray) -> None:
        """Make padding the entries of run ``r``'s slots from ``held`` on, ``gone`` of each kind
        and layer (``[4, L]``, as :attr:`held`): the entries its last write held and the next
        one does not."""
        nla = self.n_learned
        hn, hd, hh, he = held
        gn, gd, gh, ge = gone
        at = _ranges(self.n_block + self.n_slot[:, r] + hn, gn)
        self.rows_neurons_np[at] = DUMMY_ROW
        self.decay_np[at] = 0.0
        self.threshold_np[at] = math.inf
        at = _ranges(self.d_block + self.d_slot[:, r] + hd, gd)
        self.rows_dendrites_np[at] = DUMMY_ROW
        self.equal_share_np[at] = 0.0
        at += nla
        self.synapse_post_np[at] = DUMMY_ROW
        self.synapse_rate_np[at] = 0.0
        self.frozen_below_np[at] = -math.inf
        self.prune_below_np[at] = -math.inf
        self.synapse_run_np[at] = 0
        sink = self.n_sink_local
        self.term_target_np[_ranges(self.g_block + self.d_slot[:, r] + hd, gd)] = sink.repeat(gd)
        at = _ranges(self.g_block + self.d_size + self.h_slot[:, r] + hh, gh)
        self.term_target_np[at] = sink.repeat(gh)
        for start, count in (
            (self.f_block + self.h_slot[:, r] + hh, gh),
            (self.f_block + self.h_size + self.e_slot[:, r] + he, ge),
        ):
            at = _ranges(start, count)
            self.forward_axons_np[at] = DUMMY_ROW
            self.source_packed_np[at] = self.n_sink_packed.repeat(count)
            self.forward_sign_np[at] = 1.0
        at = _ranges(self.e_block + self.e_slot[:, r] + he, ge)
        self.exc_local_np[at] = self.d_sink_local.repeat(ge)

    def write(
        self,
        r: int,
        topo: Topology,
        starts: tuple[int, int, int],
        row_capacity: int,
        neurons: NeuronTable,
    ) -> None:
        """Write run ``r``'s compiled ``topo`` into its slots (which it must fit: see
        :meth:`fits`). ``starts``: where its neuron, dendrite and axon tables begin in the
        storage tables, ``row_capacity`` its neuron rows there, ``neurons`` the storage
        neuron table (for δ and θ, set when a neuron is created).

        Every layer at once, each kind of entry by one array of positions (:func:`_spread`);
        of the padding, only the entries the run's last write held and this one does not
        are written (:meth:`_pad`: the rest of each slot is padding already)."""
        c = self.config
        bn, bd, ba = starts
        n_in, n_out = self.n_in, self.n_out
        nla = self.n_learned
        a = topo.arrays
        n_layers = a.counts.shape[1]
        held = np.zeros((4, self.n_layers), dtype=np.int64)
        held[:, :n_layers] = a.counts
        decay, threshold = neurons.view("decay"), neurons.view("threshold")
        # storage rows of the run: Eq. 6's gain and the run of each row
        n_rows = topo.owner_count
        self.gain_rows_np[bn : bn + n_rows] = a.reward_gain
        self.gain_rows_np[bn + n_rows : bn + row_capacity] = 0.0
        if c.prune_unfireable:
            # (every row of the run, and rows it held before it moved: none is marked
            # unfireable but the rows of neurons with a dendrite)
            self.firing_input_np[self.row_run_np == r] = -math.inf
            self.firing_input_np[bn : bn + row_capacity] = -math.inf
            fed = bn + np.unique(a.dendrite_owner)
            self.firing_input_np[fed] = eq.firing_input(
                torch.from_numpy(threshold[fed]), torch.from_numpy(decay[fed])
            ).numpy()
        self.row_run_np[bn : bn + row_capacity] = r
        self.output_rows_np[r * n_out : (r + 1) * n_out] = np.arange(bn + n_in, bn + n_in + n_out)
        # inputs: rows [0, n_in), packed run by run
        packed_of_row = np.full(n_rows, -1, dtype=np.int64)
        i0 = r * n_in
        ins = slice(i0, i0 + n_in)
        self.rows_neurons_np[ins] = np.arange(bn, bn + n_in)
        self.decay_np[ins] = decay[bn : bn + n_in]
        self.threshold_np[ins] = threshold[bn : bn + n_in]
        self.input_cap_np[ins] = eq.input_remainder_cap(self.threshold_np[ins])
        packed_of_row[:n_in] = np.arange(i0, i0 + n_in)
        # neurons, layer by layer in their slots (the axons' sources may lie in any layer)
        spread = _spread(held)
        (n_layer, n_index), (d_layer, d_index), (h_layer, h_index), (e_layer, e_index) = spread
        n_slot, d_slot = self.n_slot[:, r], self.d_slot[:, r]
        at = (self.n_block + n_slot)[n_layer] + n_index
        rows = a.neurons
        self.rows_neurons_np[at] = bn + rows
        self.decay_np[at] = decay[bn + rows]
        self.threshold_np[at] = threshold[bn + rows]
        packed_of_row[rows] = at
        # dendrites: their rows and, as synapses of learning, their owners and constants
        d_start = self.d_block + d_slot
        at = d_start[d_layer] + d_index
        self.rows_dendrites_np[at] = bd + a.dendrites
        self.equal_share_np[at] = a.dendrite_equal_share
        at += nla
        self.synapse_post_np[at] = bn + a.dendrite_owner
        self.synapse_rate_np[at] = np.float32(c.eta_d)
        self.frozen_below_np[at] = -math.inf
        self.prune_below_np[at] = np.float32(c.dendrite_prune_threshold)
        self.synapse_run_np[at] = r
        # the terms of Eq. 4, [dendrites | inhibitory axons] per layer, and their neurons
        at = (self.g_block + d_slot)[d_layer] + d_index
        self.term_target_np[at] = n_slot[d_layer] + a.dendrite_owner_local
        at = (self.g_block + self.d_size + self.h_slot[:, r])[h_layer] + h_index
        self.term_target_np[at] = n_slot[h_layer] + a.inh_target_local
        # forward axons, [inhibitory | excitatory] per layer
        at = (self.f_block + self.h_slot[:, r])[h_layer] + h_index
        self.forward_axons_np[at] = ba + a.inh_axons
        self.source_packed_np[at] = packed_of_row[a.inh_source]
        self.forward_sign_np[at] = -1.0
        at = (self.f_block + self.h_size + self.e_slot[:, r])[e_layer] + e_index
        self.forward_axons_np[at] = ba + a.exc_axons
        self.source_packed_np[at] = packed_of_row[a.exc_source]
        self.forward_sign_np[at] = 1.0
        # the excitatory axons' dendrites: in the block (Eq. 2), and packed (learning)
        exc_dendrite = d_slot[e_layer] + a.exc_dendrite_local
        self.exc_local_np[(self.e_block + self.e_slot[:, r])[e_layer] + e_index] = exc_dendrite
        exc_dendrite += self.d_block[e_layer]
        gone = self.held[:, :, r] - held
        if (gone > 0).any():
            self._pad(r, held, np.maximum(gone, 0))
        self.held[:, :, r] = held
        # learned axons: excitatory (forward order), then learned inhibitory
        la0 = int(self.la_slot[r])
        ne, ni = topo.exc_axons.numel(), topo.learned_inh_axons.numel()
        ls, es, hs = slice(la0, la0 + ne + ni), slice(la0, la0 + ne), slice(la0 + ne, la0 + ne + ni)
        self.learned_rows_np[ls] = ba + a.learned_axons
        self.learned_source_np[ls] = bn + a.learned_source
        self.synapse_post_np[ls] = bn + a.learned_post
        self.own_source_np[es] = self.learned_source_np[es]
        self.own_source_np[hs] = DUMMY_ROW
        self.learned_dendrite_np[es] = exc_dendrite
        self.learned_dendrite_np[hs] = self.dendrite_sink
        self.synapse_rate_np[es] = np.float32(c.eta_a)
        self.synapse_rate_np[hs] = np.float32(-c.eta_a)
        self.frozen_below_np[es] = -math.inf
        self.frozen_below_np[hs] = 0.0  # Eq. 9: no change while φ_i < 0
        self.prune_below_np[ls] = np.float32(c.prune_threshold)
        if self.held_learned[r] > ne + ni:
            pad = slice(la0 + ne + ni, la0 + int(self.held_learned[r]))
            self.learned_rows_np[pad] = DUMMY_ROW
            self.learned_source_np[pad] = DUMMY_ROW
            self.learned_dendrite_np[pad] = self.dendrite_sink
            self.own_source_np[pad] = DUMMY_ROW
            self.synapse_post_np[pad] = DUMMY_ROW
            self.synapse_rate_np[pad] = 0.0
            self.frozen_below_np[pad] = -math.inf
            self.prune_below_np[pad] = -math.inf
        self.held_learned[r] = ne + ni
        self.learned_inh_count[r] = ni
        self.layer_count[r] = n_layers
        self.layers = self.all_layers[: int(self.layer_count.max())]
        # non-input neurons (Eq. 10)
        q0 = int(self.ni_slot[r])
        rows = a.non_input_neurons
        qs = slice(q0, q0 + rows.size)
        self.non_input_np[qs] = bn + rows
        self.gain_ni_np[qs] = a.reward_gain_non_input
        self.ni_local_row[qs] = rows
        if self.held_non_input[r] > rows.size:
            pad = slice(q0 + rows.size, q0 + int(self.held_non_input[r]))
            self.non_input_np[pad] = DUMMY_ROW
            self.gain_ni_np[pad] = 0.0
            self.ni_local_row[pad] = -1
        self.held_non_input[r] = rows.size

    @property
    def has_learned_inhibition(self) -> bool:
        """Whether some run has a learned inhibitory axon (Eq. 9's freeze is then applied)."""
        return bool(self.learned_inh_count.any())

    def runs_due(self) -> tuple[set[int], dict[int, list[int]]]:
        """After a cycle's learning: the runs with a weak synapse or a neuron its inputs
        cannot fire (pruning due), and per run the rows of its neurons whose |R_j| reached
        θ_R (growth due), ascending."""
        due = self.due_array
        n_syn, n_ni = self.n_synapses, self.n_non_input
        weak_runs = set(self.synapse_run_np[due[:n_syn]].tolist())
        if self.config.prune_unfireable:  # (else no row is ever marked)
            weak_runs.update(self.row_run_np[due[n_syn + n_ni :]].tolist())
        grow = np.flatnonzero(due[n_syn : n_syn + n_ni])
        rows: dict[int, list[int]] = {}
        for run, row in zip(
            self.ni_run_np[grow].tolist(), self.ni_local_row[grow].tolist(), strict=True
        ):
            rows.setdefault(run, []).append(row)
        return weak_runs, rows


def build_slots(
    topologies: list[Topology],
    starts: list[tuple[int, int, int]],
    row_capacities: list[int],
    config: NetworkConfig,
    constants: Constants,
    neurons: NeuronTable,
    dendrites: DendriteTable,
    axons: AxonTable,
    previous: dict[str, np.ndarray] | None = None,
) -> PopulationSlots:
    """New slots for every run, with capacities from their current topologies (and at
    least the ``previous`` ones, :func:`capacities`), each run's topology written into its
    own."""
    del axons  # (the axon storage is read by the cycle only)
    caps = capacities([Needs.of(t) for t in topologies], previous)
    slots = PopulationSlots(caps, len(topologies), config, constants, neurons.n, dendrites.n)
    for r, topo in enumerate(topologies):
        slots.write(r, topo, starts[r], row_capacities[r], neurons)
    return slots


__all__ = [
    "DUMMY_ROW",
    "LayerBlock",
    "Needs",
    "PopulationSlots",
    "build_slots",
    "capacities",
]
