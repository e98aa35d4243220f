"""The constructive spiking network: tensor tables, one control cycle, learning and growth.

State lives in three :mod:`growsnn_torch.tables` (neurons, dendrites, axons). A compiled
:class:`Topology` of index tensors (rebuilt only when the structure changes) lets one cycle
run as batched tensor ops, layer by layer in feed-forward order, so that a spike at an input
can reach an output in the same cycle. Growth and pruning are rare events; they are the only
code that walks individual rows in Python.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor

from . import dynamics as eq
from . import growth
from .config import NetworkConfig
from .events import EventLog
from .tables import HIDDEN, INPUT, OUTPUT, AxonTable, DendriteTable, NeuronTable

_COMPACT_MIN_ROWS = 64
_warmed_up = False  # whether this process has run _warm_up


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

    numpy arrays: only the compile reads them (:meth:`Network._reward_gain`)."""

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

    Besides index tensors it holds views of the table columns (``*_rows``); a change of the
    tables' structure (growth, pruning, compaction) must reset ``Network._topology``.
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
    constants: _Constants
    config: NetworkConfig  # the configuration the constants were compiled from
    # views of the table columns, rows [0, n)
    activity_rows: Tensor
    spike_rows: Tensor
    reward_rows: Tensor
    dendrite_activity_rows: Tensor
    dendrite_output_rows: Tensor
    output_spikes: Tensor


@dataclass
class NetworkSummary:
    """Topology counts as in Table 1 of the paper, with inhibition split by kind."""

    neurons: int
    hidden_neurons: int
    layers: int
    excitatory_axons: int
    excitatory_dendrites: int
    inhibitory_axons: int
    local_inhibitory_axons: int
    learned_inhibitory_axons: int


@dataclass
class Network:
    """The network of Sections 3–5 of the paper, starting as the initial network of Sect. 6.

    Build with :meth:`Network.initial`; drive with :meth:`step` once per control cycle.
    """

    config: NetworkConfig
    neurons: NeuronTable
    dendrites: DendriteTable
    axons: AxonTable
    generator: torch.Generator
    cycle: int = 0
    events: EventLog = field(default_factory=EventLog)
    next_class_axon_cycle: int = 0
    ceiling_logged: bool = False
    reward_baseline: float = 0.0
    reward_mean: float = 0.0  # running mean reward (EMA) of config.class_axons_where_punished
    _topology: Topology | None = None
    _constants: _Constants | None = None
    _prepared_at_event: int = -1  # events.total when _prepare_structure ran, until compiled

    # ------------------------------------------------------------------ building
    @classmethod
    def initial(cls, config: NetworkConfig | None = None, seed: int = 0) -> Network:
        """Sect. 6: inputs in layer 0, outputs in layer 1, no excitatory connection, and local
        inhibition between the two outputs of each motor (``config.output_pairs``)."""
        config = config or NetworkConfig()
        gen = torch.Generator().manual_seed(int(seed))
        net = cls(
            config,
            NeuronTable(),
            DendriteTable(),
            AxonTable(),
            gen,
            events=EventLog(config.max_events),
        )
        for k in range(config.n_inputs):
            net.neurons.add(
                layer=0,
                kind=INPUT,
                threshold=config.input_threshold,
                decay=config.input_decay,
                position=_position(config.input_positions, k, config.n_inputs),
                born=0,
            )
        for k in range(config.n_outputs):
            net.neurons.add(
                layer=1,
                kind=OUTPUT,
                threshold=config.neuron_threshold,
                decay=config.potential_decay,
                position=_position(config.output_positions, k, config.n_outputs),
                born=0,
            )
        if config.local_inhibition:
            for a, b in config.output_pairs:
                for src, dst in ((a, b), (b, a)):
                    net._add_inhibitory(
                        config.n_inputs + src,
                        config.n_inputs + dst,
                        local=True,
                        reason="initial_local_inhibition",
                    )
        net.next_class_axon_cycle = net._draw_next_class_axon()
        global _warmed_up
        if not _warmed_up:
            _warmed_up = True
            _warm_up(config)
        return net

    @property
    def input_rows(self) -> slice:
        """Input neurons are always rows ``[0, n_inputs)`` (they are never removed)."""
        return slice(0, self.config.n_inputs)

    @property
    def output_rows(self) -> slice:
        """Output neurons are always the rows right after the inputs."""
        n_in = self.config.n_inputs
        return slice(n_in, n_in + self.config.n_outputs)

    def add_class(self, owner: int, sources: Sequence[int], weight: float = 1.0) -> int:
        """Wire by hand: a new dendrite (one class, Eqs. 2–3) on neuron row ``owner`` with one
        excitatory axon of ``weight`` from each row in ``sources``; returns the dendrite row.

        For hand-wired networks (a baseline with the paper's neurons but no growth, or a start
        for learning); the grown network never needs it. The owner's dendrite weights are
        renormalised to sum to 1 (Sect. 3). Sources must be live neurons of earlier layers.
        """
        nt = self.neurons
        alive, layer, kind = nt.view("alive"), nt.view("layer"), nt.view("kind")
        if not (0 <= owner < nt.n and alive[owner]) or kind[owner] == INPUT:
            raise ValueError(f"owner={owner}: expected the row of a live non-input neuron")
        if not sources:
            raise ValueError("sources=[]: expected at least one presynaptic neuron row")
        for s in sources:
            if not (0 <= s < nt.n and alive[s] and layer[s] < layer[owner]):
                raise ValueError(
                    f"source {s}: expected a live neuron row in a layer before {owner}'s"
                )
        if len(set(sources)) != len(sources):
            raise ValueError(f"sources={list(sources)}: expected each row once")
        if not 0.0 <= weight <= 1.0:
            raise ValueError(f"weight={weight!r}: expected a value in [0, 1]")
        den = growth._add_dendrite(self, owner, 1.0, "hand_wired")
        for s in sources:
            growth._add_excitatory(self, int(s), den, float(weight), "hand_wired")
        growth._renormalise(self, owner)
        self._topology = None
        return den

    # ------------------------------------------------------------------ one cycle
    def step(self, input_current: Tensor, reward: float) -> Tensor:
        """One control cycle: propagate spikes (Eqs. 2–5), then learn from the global
        ``reward`` in [-1, 1] (Eqs. 6–10) and grow or prune (Sect. 5).

        ``input_current`` (shape ``[n_inputs]``) drives the input neurons through Eq. 5.
        Returns the output neurons' spikes (0/1 floats) as a view valid until the next step.
        """
        if input_current.shape != (self.config.n_inputs,):
            raise ValueError(
                f"input_current has shape {tuple(input_current.shape)}; "
                f"expected ({self.config.n_inputs},)"
            )
        if not -1.0 <= reward <= 1.0:
            raise ValueError(f"reward={reward!r}: expected a value in [-1, 1]")
        current = input_current
        if current.dtype != torch.float32:  # (.to returns the tensor itself, after a dispatch)
            current = current.to(torch.float32)
        # A NaN or ±inf makes the sum non-finite; float32 values summed as Python floats
        # (doubles) cannot overflow. For the robot's dozen inputs tolist + sum costs ~0.6 µs,
        # a torch reduction and its float() ~2.7 µs.
        if not math.isfinite(sum(current.tolist())):
            # a NaN would stay in the input's potential forever (and fail check_invariants)
            raise ValueError(f"input_current {current.tolist()}: expected finite values")
        with torch.inference_mode():
            if self.cycle == 0 or self._topology is None:
                self._structural_update()
            elif self._topology.config is not self.config:
                self._topology = self._compile()  # constants changed, structure did not
            self._propagate(current)
            reward = float(reward)
            self._learn(reward)
            if self.config.class_axons_where_punished:
                d = self.config.class_axon_reward_decay
                self.reward_mean = d * self.reward_mean + (1.0 - d) * reward
            self._structural_checks()
            self.cycle += 1
        topo = self._topology  # (None after a structural change: compiled next cycle)
        return topo.output_spikes if topo is not None else self.output_spikes()

    def _topo(self) -> Topology:
        if self._topology is None:
            self._topology = self._compile()
            self._prepared_at_event = -1  # (as in _structural_update)
        return self._topology

    def _propagate(self, input_current: Tensor) -> None:
        c = self.config
        nt, dt, at = self.neurons, self.dendrites, self.axons
        topo = self._topo()
        b, k = topo.buffers, topo.constants
        # Gather what this cycle reads into the packed buffers (one op per column).
        torch.index_select(nt.spike, 0, topo.rows.neurons, out=b.spike)
        torch.index_select(nt.potential, 0, topo.rows.neurons, out=b.potential)
        torch.index_select(at.weight, 0, topo.rows.forward_axons, out=b.axon_weight)
        b.axon_weight.mul_(topo.forward_axon_sign)  # −w_a-: Eq. 4 in one sum per layer
        torch.index_select(dt.weight, 0, topo.rows.dendrites, out=b.dendrite_weight)
        b.sums.zero_()  # neuron_in and dendrite_in: Eqs. 2 and 4 add into them
        eq.integrate_and_fire_input(
            b.input_potential,
            input_current,
            b.input_decay,
            b.input_threshold,
            out=b.input_potential,
            spike_out=b.input_spike,
            cap=b.input_cap,
            fired_out=b.input_fired,
            scratch=b.input_scratch,
        )
        # Eq. 5's leak δ·P does not depend on this cycle's spikes: all layers at once.
        eq.leak(b.hidden_potential, b.hidden_decay, out=b.hidden_potential)
        noise = c.neuron_noise_std > 0.0
        if noise:
            drawn = torch.randn(nt.n, generator=self.generator).mul_(c.neuron_noise_std)
            torch.index_select(drawn, 0, topo.rows.neurons, out=b.noise)
        # Layer by layer in feed-forward order: a layer reads the spikes its predecessors
        # fired in this cycle (and its own layer's, for local inhibition, of the last cycle).
        for li in topo.layers:
            torch.index_select(b.spike, 0, li.axon_source_packed, out=li.axon_out)
            eq.axon_output(li.axon_out, li.axon_weight, out=li.axon_out)
            eq.dendrite_input(
                li.exc_out, li.exc_dendrite_local, li.dendrite_in.numel(), out=li.dendrite_in
            )
            eq.dendrite_output(
                li.dendrite_in, k.dendrite_threshold, k.dendrite_steepness, out=li.dendrite_out
            )
            eq.dendrite_term(li.dendrite_out, li.dendrite_weight, out=li.dendrite_terms)
            eq.signed_neuron_input(li.neuron_terms, li.neuron_term_target, out=li.neuron_in)
            if noise:
                li.neuron_in.add_(li.noise)
            eq.fire(li.potential, li.neuron_in, li.threshold, out=li.potential, spike_out=li.spike)
        fired = b.hidden_fired.copy_(b.hidden_spike)  # (into a bool buffer: no allocation)
        eq.reset(b.hidden_potential, fired, out=b.hidden_potential, rest=k.zero)
        # Write back what changed, then the traces φ_j and φ_d of every row.
        # (scatter_ costs less per call than index_copy_; the rows are distinct, so the same)
        nt.potential.scatter_(0, topo.rows.neurons, b.potential)
        nt.spike.scatter_(0, topo.rows.neurons, b.spike)
        dt.output.scatter_(0, topo.rows.dendrites, b.dendrite_out)
        for activity, value, scratch in (
            (topo.activity_rows, topo.spike_rows, b.trace_scratch),
            (topo.dendrite_activity_rows, topo.dendrite_output_rows, b.dendrite_trace_scratch),
        ):
            eq.trace(
                activity,
                value,
                k.activity_decay,
                complement=k.activity_complement,
                out=activity,
                scratch=scratch,
            )

    def _learn(self, reward: float) -> None:
        c = self.config
        nt, dt, at = self.neurons, self.dendrites, self.axons
        topo = self._topo()
        b, k = topo.buffers, topo.constants
        learning_reward = reward
        if c.reward_baseline_decay > 0.0:
            learning_reward = min(1.0, max(-1.0, reward - self.reward_baseline))
            d = c.reward_baseline_decay
            self.reward_baseline = d * self.reward_baseline + (1.0 - d) * reward
        # Eq. 6 is linear in the global reward: ρ = gain · reward, gain compiled once. (The
        # rewards go in as 0-dim float32 tensors: a torch op costs less with a tensor operand
        # than with a Python float, and rounds the float to float32 the same way.)
        learning_reward_t = b.learning_reward.fill_(learning_reward)
        torch.mul(topo.reward_gain, learning_reward_t, out=topo.reward_rows)
        growth_reward_t = (
            b.growth_reward_scalar.fill_(reward)
            if c.reward_baseline_decay > 0.0 and not c.baseline_for_growth
            else learning_reward_t
        )
        eq.presynaptic_activity(
            topo.activity_rows,
            k.activity_pivot,
            pivot_complement=k.activity_pivot_complement,
            silent=c.phi_i_silent,
            out=b.phi,
            scratch=b.phi_scratch,
            below_out=b.phi_below_pivot,
            one=k.one,
        )
        # Eqs. 7, 9 and 8 over all synapses at once: Δw = rate · ρ_j · pre · φ_j.
        torch.index_select(b.phi, 0, topo.learned_axon_source, out=b.axon_pre)
        torch.index_select(dt.activity, 0, topo.rows.dendrites, out=b.dendrite_pre)
        torch.index_select(topo.reward_rows, 0, topo.synapse_post, out=b.post_reward)
        torch.index_select(topo.activity_rows, 0, topo.synapse_post, out=b.post_activity)
        eq.weight_change(topo.synapse_rate, b.post_reward, b.pre, b.post_activity, out=b.change)
        if c.punishment_trace_decay > 0.0:
            self._delayed_punishment(topo, learning_reward <= c.punishment_level)
        # Eq. 9: a learned inhibitory axon is unchanged while φ_i < 0 (local ones are fixed).
        # (Without learned inhibitory axons, as in most robot networks, nothing is frozen.)
        if topo.learned_inh_axons.numel():
            torch.lt(b.pre, topo.synapse_frozen_below, out=b.frozen)
            b.change.masked_fill_(b.frozen, k.zero)
        # (The forward pass gathered the dendrite weights; they have not changed since.)
        torch.index_select(at.weight, 0, topo.learned_axon_rows, out=b.learned_axon_weight)
        b.weight.add_(b.change).clamp_(k.zero, k.one)
        eq.normalise_per_owner(
            b.dendrite_weight,
            topo.dendrite_owner,
            topo.owner_count,
            topo.dendrite_equal_share,
            out=b.dendrite_weight,
            total=b.normalise_total,
            scratch=b.normalise_scratch,
            has_weight_out=b.normalise_has_weight,
            zero=k.zero,
            smallest=k.normalise_floor,
        )
        at.weight.scatter_(0, topo.learned_axon_rows, b.learned_axon_weight)
        dt.weight.scatter_(0, topo.rows.dendrites, b.dendrite_weight)
        torch.lt(b.weight, topo.synapse_prune_below, out=b.weak)
        # Eq. 10: reward potential.
        rows = topo.non_input_neurons
        torch.index_select(nt.reward_potential, 0, rows, out=b.reward_potential)
        torch.index_select(topo.activity_rows, 0, rows, out=b.activity)
        torch.mul(topo.reward_gain_non_input, growth_reward_t, out=b.growth_reward)
        eq.reward_potential(
            b.reward_potential,
            k.reward_potential_decay,
            b.activity,
            b.growth_reward,
            out=b.reward_potential,
            scratch=b.growth_reward,
        )
        nt.reward_potential.scatter_(0, rows, b.reward_potential)
        torch.ge(b.reward_potential, k.theta_R_positive, out=b.grow)
        torch.le(b.reward_potential, k.minus_theta_R_negative, out=b.grow_negative)
        b.grow.logical_or_(b.grow_negative)

    def _delayed_punishment(self, topo: Topology, punished: bool) -> None:
        """A deviation for Sect. 4.3 (``NetworkConfig.punishment_trace_decay``): advance each
        synapse's eligibility trace by this cycle's pre · φ_j; in a punished cycle, Eqs. 7–9
        change the weights by ``rate · ρ_j · g_p · e`` instead of ``rate · ρ_j · pre · φ_j``,
        so that a collision's −1 also reaches the activity of the approach to it."""
        b, k = topo.buffers, topo.constants
        at, dt = self.axons, self.dendrites
        torch.index_select(at.eligibility, 0, topo.learned_axon_rows, out=b.axon_eligibility)
        torch.index_select(dt.eligibility, 0, topo.rows.dendrites, out=b.dendrite_eligibility)
        torch.mul(b.pre, b.post_activity, out=b.coactivity)
        eq.eligibility_trace(
            b.eligibility, b.coactivity, k.punishment_trace_decay, out=b.eligibility
        )
        at.eligibility.scatter_(0, topo.learned_axon_rows, b.axon_eligibility)
        dt.eligibility.scatter_(0, topo.rows.dendrites, b.dendrite_eligibility)
        if punished:
            eq.weight_change(
                topo.synapse_rate,
                b.post_reward,
                b.eligibility,
                k.punishment_trace_gain,
                out=b.change,
            )

    def _reward_gain(self, reward_layers: list[RewardEdges]) -> np.ndarray:
        """Eq. 6 with a global reward of 1: outputs take it, every other neuron averages its
        successors' (minus for inhibitory connections), from the layer before the outputs back
        to the input layer. Eq. 6 is linear, so each cycle's ρ is this gain times the reward.

        In numpy float32, the operations of :func:`dynamics.backpropagate_reward` in the same
        order, so the same bits: each ρ_j · (±1) is exact, ``np.add.at`` adds a source's terms
        in edge order as ``index_add_`` does, and the mean is one IEEE float32 division by the
        edge count (an exact integer, at least 1: every source has an edge).
        ``tests/test_network.py`` checks it against ``backpropagate_reward`` bit for bit.
        """
        gain = np.zeros(self.neurons.n, dtype=np.float32)
        gain[self.output_rows] = 1.0
        for edges in reward_layers:
            k = edges.sources.size
            total = np.zeros(k, dtype=np.float32)
            np.add.at(total, edges.edge_source_local, gain[edges.edge_post] * edges.edge_sign)
            count = np.bincount(edges.edge_source_local, minlength=k).astype(np.float32)
            gain[edges.sources] = total / count
        return gain

    # ------------------------------------------------------------------ structure
    def _structural_checks(self) -> None:
        """Cheap per-cycle tests that trigger the rare structural changes of Sect. 5."""
        topo = self._topo()
        b = topo.buffers
        events = self.events.total
        # The trigger tests were computed by _learn from the values it had just written:
        # b.due = [weak synapses | neurons whose |R_j| reached θ_R], one test for both, read
        # through a numpy view (np.count_nonzero: ~0.3 µs, bool(Tensor.any()) ~2.5 µs).
        if np.count_nonzero(b.due_array):
            if np.count_nonzero(b.due_array[: b.weak.numel()]):
                growth.prune(self)
            due = b.grow
            if bool(due.any()):
                for row in topo.non_input_neurons[due].tolist():
                    growth.grow_from_reward_potential(self, row)
        if self.cycle >= self.next_class_axon_cycle:
            growth.add_class_axon(self)
            self.next_class_axon_cycle = self.cycle + self._draw_next_class_axon()
        if self.events.total != events:
            # The recompile is left to the start of the next cycle (step's
            # _structural_update), so that a growth or pruning and the compile after it land
            # in two control cycles instead of one: the same work and the same results, and
            # a slowest cycle ~30 % shorter (bench/RESULTS.md, 2026-12-17).
            self._prepare_structure()
        else:
            # Every structural change is an event; an evaluation that stored nothing (it
            # only reset R_j) leaves the compiled topology valid: no recompile.
            self._topology = topo

    def _prepare_structure(self) -> None:
        """After a change: connect neurons without input, compact if worth it; the topology
        is left to be compiled."""
        self._topology = None
        growth.connect_inputless(self)
        self._maybe_compact()
        self._prepared_at_event = self.events.total

    def _structural_update(self) -> None:
        """After a change: :meth:`_prepare_structure` (unless the cycle before ran it after
        the last structural change: every change is an event), then recompile."""
        if self._prepared_at_event != self.events.total:
            self._prepare_structure()
        self._topology = self._compile()
        self._prepared_at_event = -1  # (a later invalidation prepares again)

    def _draw_next_class_axon(self) -> int:
        """Cycles until the next occasional class axon (geometric, from the seeded generator)."""
        p = self.config.class_axon_rate
        if p <= 0.0:
            return 2**62
        if p >= 1.0:
            return 1
        u = float(torch.rand((), generator=self.generator))
        # a tiny rate makes the ratio overflow: cap at "never" like p = 0
        return 1 + int(min(math.log(max(u, 1e-300)) / math.log1p(-p), 2.0**62))

    def _add_inhibitory(self, src: int, dst: int, *, local: bool, reason: str) -> int:
        c = self.config
        w = c.local_inhibition_weight if local else c.inhibitory_weight
        row = self.axons.add(
            source=src,
            target_neuron=dst,
            target_dendrite=-1,
            weight=w,
            inhibitory=True,
            local=local,
            born=self.cycle,
        )
        self.events.record(
            self.cycle,
            "axon_created",
            reason,
            (self.axons.item("uid", row), *(self.neurons.item("uid", r) for r in (src, dst))),
        )
        self._topology = None
        return row

    def _maybe_compact(self) -> None:
        tables = (self.neurons, self.dendrites, self.axons)
        if not any(t.n >= _COMPACT_MIN_ROWS and t.num_alive * 2 < t.n for t in tables):
            return
        nmap = self.neurons.compact()
        d = self.dendrites
        d.owner[: d.n] = nmap[d.owner[: d.n]].clamp(min=0)
        dmap = d.compact()
        a = self.axons
        a.source[: a.n] = nmap[a.source[: a.n]].clamp(min=0)
        a.target_neuron[: a.n] = nmap[a.target_neuron[: a.n]].clamp(min=0)
        td = a.target_dendrite[: a.n]
        a.target_dendrite[: a.n] = torch.where(td >= 0, dmap[td.clamp(min=0)], td)
        a.compact()

    def _compile(self) -> Topology:
        """Compile the tables into a :class:`Topology` (after every structural change).

        The index arithmetic (which rows are alive, the layer-by-layer packing, Eq. 6's
        edges) runs on numpy views of the table columns: the same integer operations as in
        torch, at ~0.1–1 µs a call on these small arrays against ~1–3 µs for torch's (a
        compile makes about a hundred). The results become torch tensors
        (``torch.from_numpy``, no copy). Eq. 6's gain and the equal shares are float32
        arithmetic in numpy too: the same operations in the same order as torch's, each
        exactly rounded, so the same bits (:meth:`_reward_gain`, :func:`_equal_shares`). The
        inputs' cap is torch's; otherwise numpy only makes float32 constants (±1, the rates
        and thresholds per synapse), rounding each float as torch does. Array methods
        (``x.cumsum()``, ``x.argsort()``) stand for numpy's functions, and
        ``split_with_sizes`` for ``Tensor.split``: the same calls without a Python wrapper
        (~0.5–2 µs each).
        """
        c = self.config
        nt, dt, at = self.neurons, self.dendrites, self.axons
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
        reward_layers = self._compile_reward_edges(
            source, target_neuron, exc_rows, learned_inh, layer, layer_list
        )
        reward_gain = self._reward_gain(reward_layers)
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
        if self._constants is None or self._constants.config is not c:
            self._constants = _Constants.of(c)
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
            reward_gain=t(reward_gain),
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
            reward_gain_non_input=t(reward_gain[non_input]),
            buffers=b,
            constants=self._constants,
            config=c,
            activity_rows=nt.activity[:n],
            spike_rows=nt.spike[:n],
            reward_rows=nt.reward[:n],
            dendrite_activity_rows=dt.activity[:nd],
            dendrite_output_rows=dt.output[:nd],
            output_spikes=nt.spike[self.output_rows],
        )

    def _compile_reward_edges(
        self,
        source: np.ndarray,
        target_neuron: np.ndarray,
        exc_rows: np.ndarray,
        inh_rows: np.ndarray,
        layer: np.ndarray,
        layer_values: list[int],
    ) -> list[RewardEdges]:
        """Eq. 6's edges by the layer of their source (numpy columns and rows, as in
        :meth:`_compile`)."""
        n = max(self.neurons.n, 1)
        src = np.concatenate([source[exc_rows], source[inh_rows]])
        post = np.concatenate([target_neuron[exc_rows], target_neuron[inh_rows]])
        neg = np.concatenate(
            [np.zeros(exc_rows.size, dtype=np.int64), np.ones(inh_rows.size, dtype=np.int64)]
        )
        # Edges by the layer of their source, the layer before the outputs first: rank r is
        # layer output_layer - 1 - r; sources in the output layer rank last and are left out.
        output_layer = int(layer[self.output_rows].max())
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

    # ------------------------------------------------------------------ inspection
    def summary(self) -> NetworkSummary:
        """Counts of live neurons and connections (Table 1's topology rows)."""
        nt, dt, at = self.neurons, self.dendrites, self.axons
        alive_n = nt.alive[: nt.n]
        alive_a = at.alive[: at.n]
        inh = at.inhibitory[: at.n] & alive_a
        local = inh & at.local[: at.n]
        return NetworkSummary(
            neurons=int(alive_n.sum()),
            hidden_neurons=int((alive_n & (nt.kind[: nt.n] == HIDDEN)).sum()),
            layers=int(torch.unique(nt.layer[: nt.n][alive_n]).numel()),
            excitatory_axons=int((alive_a & ~at.inhibitory[: at.n]).sum()),
            excitatory_dendrites=int(dt.alive[: dt.n].sum()),
            inhibitory_axons=int(inh.sum()),
            local_inhibitory_axons=int(local.sum()),
            learned_inhibitory_axons=int((inh & ~local).sum()),
        )

    def output_spikes(self) -> Tensor:
        return self.neurons.spike[self.output_rows]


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
class _Constants:
    """The configuration's per-cycle constants as 0-dim float32 tensors: a torch op with a
    tensor operand costs less than one with a Python float, and computes the same value
    (the op rounds the float to float32 first)."""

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
    def of(cls, c: NetworkConfig) -> _Constants:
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


def _warm_up(config: NetworkConfig) -> None:
    """Run a throwaway network of ``config`` through a few cycles, a growth and a pruning,
    once per process: torch initialises each operation on its first call (several ms in
    all), which would otherwise land in the first control cycles of the real network. It
    has its own generator and touches no other state."""
    net = Network.initial(config, seed=0)
    current = torch.full((config.n_inputs,), 0.6)
    for _ in range(3):
        net.step(current, 0.5)
    net.neurons.reward_potential[net.output_rows] = 1e30  # every output evaluates (growth)
    net.step(current, 0.5)
    net.axons.weight[: net.axons.n] = 0.0  # every learned axon is weak (pruning)
    net.step(current, -0.5)


def _position(positions: tuple[float, ...] | None, k: int, count: int) -> float:
    """Relative position of neuron k of `count` in its layer: the configured one, else evenly
    spread over [0, 1] in index order."""
    if positions is not None:
        return positions[k]
    return 0.5 if count == 1 else k / (count - 1)


__all__ = ["INPUT", "HIDDEN", "OUTPUT", "Network", "NetworkSummary", "Topology"]
