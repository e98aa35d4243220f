"""One control cycle as tensor ops over explicit state: the tables and a compiled topology.

Pure step code in the manner of Norse: :func:`propagate` (Eqs. 2–5) and :func:`learn`
(Eqs. 6–10) read and write the three tables, through the packed buffers of a
:class:`~growsnn_torch.compile.Topology` compiled from them; they keep no state of their
own. :class:`growsnn_torch.network.Network` is the thin wrapper that owns the tables and
decides when to recompile.

These are the fast copies of the readable per-equation functions of
:mod:`growsnn_torch.dynamics` (the reference the tests check them against): the same
operations in the same order, written into preallocated buffers, so the same bits. Why
they are written this way is measured in bench/RESULTS.md ("Why the cycle is written this
way").
"""

from __future__ import annotations

import torch
from torch import Tensor

from . import dynamics as eq
from .compile import Topology
from .config import NetworkConfig
from .dynamics import Scalar
from .tables import AxonTable, DendriteTable, NeuronTable


# ---------------------------------------------------------------------- fast copies
def dendrite_term(
    dendrite_out: Tensor, dendrite_weight: Tensor, *, out: Tensor | None = None
) -> Tensor:
    """Reference: the products ``O_d · w_d`` of :func:`dynamics.neuron_input` (Eq. 4).

    What a dendrite adds to the input of its neuron, a term of Eq. 4."""
    return torch.mul(dendrite_out, dendrite_weight, out=out)


def signed_neuron_input(terms: Tensor, target: Tensor, *, out: Tensor) -> Tensor:
    """Reference: :func:`dynamics.neuron_input` (Eq. 4).

    Eq. 4 as one sum: ``I_j = Σ O_d · w_d − Σ O_a- · w_a-`` over the signed ``terms``,
    the dendrites' ``O_d · w_d`` (:func:`dendrite_term`) followed by the inhibitory axons'
    ``O_a- · (−w_a-)``; ``target`` indexes ``out`` (zeroed by the caller), which they are
    added into. The additions per neuron are those of the reference in the same order
    (its dendrites, then ``+ (−O·w)`` where it adds ``O·w`` times −1), so the same bits."""
    return out.index_add_(0, target, terms)


def leak(potential: Tensor, decay: Tensor, *, out: Tensor | None = None) -> Tensor:
    """Reference: the first term of :func:`dynamics.integrate_and_fire` (Eq. 5).

    ``δ P_j(t)`` does not depend on this cycle's spikes, so the cycle applies it to every
    layer at once before the feed-forward pass."""
    return torch.mul(potential, decay, out=out)


def fire(
    leaked: Tensor,
    neuron_in: Tensor,
    threshold: Tensor,
    *,
    out: Tensor | None = None,
    spike_out: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """Reference: :func:`dynamics.integrate_and_fire` (Eq. 5), after :func:`leak`.

    Given :func:`leak`'s ``δ P_j(t)``: ``P_j(t+1) = δ P_j(t) + I_j``; the neuron
    fires when ``P ≥ θ_j``. Returns ``(P, spike)`` with spike as 0/1 floats; the reset to rest
    of the neurons that fired is :func:`reset` (the network resets all layers at the end)."""
    p = torch.add(leaked, neuron_in, out=out)
    if spike_out is None:
        return p, (p >= threshold).to(p.dtype)
    return p, torch.ge(p, threshold, out=spike_out)


def reset(
    potential: Tensor, fired: Tensor, *, out: Tensor | None = None, rest: Scalar = 0.0
) -> Tensor:
    """Reference: the reset of :func:`dynamics.integrate_and_fire` (Eq. 5).

    A neuron that fired goes back to rest (``rest``: 0, or a 0-dim tensor holding 0). No
    refractory period."""
    if out is None:
        return potential.masked_fill(fired, rest)
    if out is not potential:
        out.copy_(potential)
    return out.masked_fill_(fired, rest)


# ---------------------------------------------------------------------- one cycle
def propagate(
    topo: Topology,
    neurons: NeuronTable,
    dendrites: DendriteTable,
    axons: AxonTable,
    input_current: Tensor,
    config: NetworkConfig,
    generator: torch.Generator,
) -> None:
    """Eqs. 2–5 and the traces φ_j, φ_d for one cycle, in place on the tables.

    Reference: :func:`dynamics.integrate_and_fire_input`, then per layer
    :func:`dynamics.dendrite_input`, :func:`dynamics.dendrite_output`,
    :func:`dynamics.neuron_input` and :func:`dynamics.integrate_and_fire`, then
    :func:`dynamics.trace`. The inputs integrate their current (Eq. 5, input variant); each
    non-input layer then runs in ascending layer order, so a spike at an input reaches an
    output in the same cycle; local inhibition reads its layer's spikes of the last cycle.
    ``generator`` draws the exploration noise (``config.neuron_noise_std``).
    """
    c = config
    nt, dt, at = neurons, dendrites, axons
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
    leak(b.hidden_potential, b.hidden_decay, out=b.hidden_potential)
    noise = c.neuron_noise_std > 0.0
    if noise:
        drawn = torch.randn(nt.n, generator=generator).mul_(c.neuron_noise_std)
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
        dendrite_term(li.dendrite_out, li.dendrite_weight, out=li.dendrite_terms)
        signed_neuron_input(li.neuron_terms, li.neuron_term_target, out=li.neuron_in)
        if noise:
            li.neuron_in.add_(li.noise)
        fire(li.potential, li.neuron_in, li.threshold, out=li.potential, spike_out=li.spike)
    fired = b.hidden_fired.copy_(b.hidden_spike)  # (into a bool buffer: no allocation)
    reset(b.hidden_potential, fired, out=b.hidden_potential, rest=k.zero)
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


def baseline_corrected_reward(
    config: NetworkConfig, reward: float, baseline: float
) -> tuple[float, float]:
    """The reward Eqs. 6–9 learn from, and the next reward baseline: the raw ``reward`` (the
    paper), or with ``config.reward_baseline_decay`` > 0 the reward minus its running mean
    ``baseline``, clipped to [−1, 1] (a deviation; docs/model.md)."""
    if config.reward_baseline_decay > 0.0:
        corrected = min(1.0, max(-1.0, reward - baseline))
        d = config.reward_baseline_decay
        return corrected, d * baseline + (1.0 - d) * reward
    return reward, baseline


def learn(
    topo: Topology,
    neurons: NeuronTable,
    dendrites: DendriteTable,
    axons: AxonTable,
    config: NetworkConfig,
    reward: float,
    learning_reward: float,
) -> None:
    """Eqs. 6–10 for one cycle, in place on the tables, and the structural trigger tests.

    Reference: :func:`dynamics.backpropagate_reward` (Eq. 6, as the compiled gain),
    :func:`dynamics.presynaptic_activity`, :func:`dynamics.excitatory_axon_change`,
    :func:`dynamics.inhibitory_axon_change`, :func:`dynamics.dendrite_change`,
    :func:`dynamics.normalise_per_owner` and :func:`dynamics.reward_potential`. ``reward``
    is the cycle's global reward, ``learning_reward`` what :func:`baseline_corrected_reward` made of
    it. Eqs. 7, 9 and 8 change every synapse in one batch; weights are clamped to [0, 1].
    Leaves ``topo.buffers.due`` = [weak synapses | neurons whose |R_j| reached θ_R].
    """
    c = config
    nt, dt, at = neurons, dendrites, axons
    b, k = topo.buffers, topo.constants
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
        delayed_punishment(topo, dendrites, axons, learning_reward <= c.punishment_level)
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


def delayed_punishment(
    topo: Topology, dendrites: DendriteTable, axons: AxonTable, punished: bool
) -> None:
    """Reference: :func:`dynamics.eligibility_trace` and :func:`dynamics.weight_change`.

    A deviation for Sect. 4.3 (``NetworkConfig.punishment_trace_decay``): advance each
    synapse's eligibility trace by this cycle's pre · φ_j; in a punished cycle, Eqs. 7–9
    change the weights by ``rate · ρ_j · g_p · e`` instead of ``rate · ρ_j · pre · φ_j``,
    so that a collision's −1 also reaches the activity of the approach to it."""
    b, k = topo.buffers, topo.constants
    at, dt = axons, dendrites
    torch.index_select(at.eligibility, 0, topo.learned_axon_rows, out=b.axon_eligibility)
    torch.index_select(dt.eligibility, 0, topo.rows.dendrites, out=b.dendrite_eligibility)
    torch.mul(b.pre, b.post_activity, out=b.coactivity)
    eq.eligibility_trace(b.eligibility, b.coactivity, k.punishment_trace_decay, out=b.eligibility)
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


__all__ = [
    "baseline_corrected_reward",
    "delayed_punishment",
    "dendrite_term",
    "fire",
    "leak",
    "learn",
    "propagate",
    "reset",
    "signed_neuron_input",
]
