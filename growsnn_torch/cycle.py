"""One control cycle of a whole population as tensor ops over explicit state.

Pure step code in the manner of Norse: :func:`propagate` (Eqs. 2–5) and :func:`learn`
(Eqs. 6–10) read and write the population's storage tables (every run's table columns,
:mod:`growsnn_torch.population`) through the packed slots of
:class:`~growsnn_torch.slots.PopulationSlots`; they keep no state of their own. The ops do
not depend on the number of runs: one cycle is the same ops for 1 or 50 networks (about
150 for networks of 6 non-input layers, 12 more per layer).
:class:`growsnn_torch.population.Population` is the thin wrapper that owns the state and
decides when to recompile; a single :class:`growsnn_torch.network.Network` steps as a
population of one.

These are the fast copies of the readable per-equation functions of
:mod:`growsnn_torch.dynamics` (the reference the tests check them against): the same
operations in the same order, written into preallocated buffers, so the same bits. Why
they are written this way is measured in bench/RESULTS.md ("Why the cycle is written this
way").
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from . import dynamics as eq
from .compile import Constants
from .config import NetworkConfig
from .dynamics import Scalar
from .slots import PopulationSlots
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


def dendrites_into_neurons(
    constants: Constants,
    excitatory_out: Tensor,
    excitatory_dendrite: Tensor,
    dendrite_in: Tensor,
    dendrite_out: Tensor,
    dendrite_weight: Tensor,
    dendrite_terms: Tensor,
    neuron_terms: Tensor,
    neuron_term_target: Tensor,
    neuron_in: Tensor,
) -> Tensor:
    """Reference: :func:`dynamics.dendrite_input` (Eq. 2), :func:`dynamics.dendrite_output`
    (Eq. 3) and :func:`dynamics.neuron_input` (Eq. 4), into the given buffers.

    The excitatory axons' ``O_a+ · w_a+`` (``excitatory_out``) are added into
    ``dendrite_in`` (zeroed by the caller) at ``excitatory_dendrite``; Eq. 3 gives
    ``dendrite_out``; the products ``O_d · w_d`` go to ``dendrite_terms``, the start (or the
    whole) of ``neuron_terms``, which are added into ``neuron_in`` (zeroed by the caller) at
    ``neuron_term_target`` (:func:`signed_neuron_input`). Returns ``neuron_in``."""
    k = constants
    eq.dendrite_input(excitatory_out, excitatory_dendrite, dendrite_in.numel(), out=dendrite_in)
    eq.dendrite_output(
        dendrite_in,
        k.dendrite_threshold,
        k.dendrite_steepness,
        out=dendrite_out,
        one=k.one,
        minus_steepness=k.minus_dendrite_steepness,
    )
    dendrite_term(dendrite_out, dendrite_weight, out=dendrite_terms)
    return signed_neuron_input(neuron_terms, neuron_term_target, out=neuron_in)


# ---------------------------------------------------------------------- one cycle
def propagate(
    slots: PopulationSlots,
    neurons: NeuronTable,
    dendrites: DendriteTable,
    axons: AxonTable,
    input_current: Tensor,
    config: NetworkConfig,
) -> None:
    """Eqs. 2–5 and the traces φ_j, φ_d for one cycle of every run, in place on the storage.

    Reference: :func:`dynamics.integrate_and_fire_input`, then per layer
    :func:`dynamics.dendrite_input`, :func:`dynamics.dendrite_output`,
    :func:`dynamics.neuron_input` and :func:`dynamics.integrate_and_fire`, then
    :func:`dynamics.trace`. ``input_current`` holds every run's input currents, run by run
    (``[N · n_inputs]``). The inputs integrate their current (Eq. 5, input variant); each
    non-input layer then runs in ascending layer order, so a spike at an input reaches an
    output in the same cycle; local inhibition reads its layer's spikes of the last cycle.
    With exploration noise (``config.neuron_noise_std``) the caller has drawn each run's
    noise into ``slots.noise_rows``.
    """
    c = config
    nt, dt, at = neurons, dendrites, axons
    s, k = slots, slots.constants
    # Gather what this cycle reads into the packed buffers (one op per column).
    torch.index_select(nt.spike, 0, s.rows_neurons, out=s.spike)
    torch.index_select(nt.potential, 0, s.rows_neurons, out=s.potential)
    torch.index_select(at.weight, 0, s.forward_axons, out=s.axon_weight)
    s.axon_weight.mul_(s.forward_axon_sign)  # −w_a-: Eq. 4 in one sum per layer
    torch.index_select(dt.weight, 0, s.rows_dendrites, out=s.dendrite_weight)
    s.sums.zero_()  # neuron_in and dendrite_in: Eqs. 2 and 4 add into them
    eq.integrate_and_fire_input(
        s.input_potential,
        input_current,
        s.input_decay,
        s.input_threshold,
        out=s.input_potential,
        spike_out=s.input_spike,
        cap=s.input_cap,
        fired_out=s.input_fired,
        scratch=s.input_scratch,
    )
    # Eq. 5's leak δ·P does not depend on this cycle's spikes: all layers at once.
    leak(s.hidden_potential, s.hidden_decay, out=s.hidden_potential)
    noise = c.neuron_noise_std > 0.0
    if noise:
        torch.index_select(s.noise_rows, 0, s.rows_neurons, out=s.noise)
    # Layer by layer in feed-forward order: a layer reads the spikes its predecessors
    # fired in this cycle (and its own layer's, for local inhibition, of the last cycle).
    for li in s.layers:
        torch.index_select(s.spike, 0, li.axon_source_packed, out=li.axon_out)
        eq.axon_output(li.axon_out, li.axon_weight, out=li.axon_out)
        dendrites_into_neurons(
            k,
            li.exc_out,
            li.exc_dendrite_local,
            li.dendrite_in,
            li.dendrite_out,
            li.dendrite_weight,
            li.dendrite_terms,
            li.neuron_terms,
            li.neuron_term_target,
            li.neuron_in,
        )
        if noise:
            li.neuron_in.add_(li.noise)
        fire(li.potential, li.neuron_in, li.threshold, out=li.potential, spike_out=li.spike)
    fired = s.hidden_fired.copy_(s.hidden_spike)  # (into a bool buffer: no allocation)
    reset(s.hidden_potential, fired, out=s.hidden_potential, rest=k.zero)
    # Write back what changed, then the traces φ_j and φ_d of every row. (scatter_ costs
    # less per call than index_copy_; the rows are distinct but for the dummy row, which
    # every padding entry writes the same value to.)
    nt.potential.scatter_(0, s.rows_neurons, s.potential)
    nt.spike.scatter_(0, s.rows_neurons, s.spike)
    dt.output.scatter_(0, s.rows_dendrites, s.dendrite_out)
    for activity, value, scratch in (
        (nt.activity, nt.spike, s.trace_scratch),
        (dt.activity, dt.output, s.dendrite_trace_scratch),
    ):
        eq.trace(
            activity,
            value,
            k.activity_decay,
            complement=k.activity_complement,
            out=activity,
            scratch=scratch,
        )
    torch.index_select(nt.spike, 0, s.output_rows, out=s.output)


def baseline_corrected_reward(
    config: NetworkConfig, reward: np.ndarray, baseline: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The rewards Eqs. 6–9 learn from, and the next reward baselines, one per run (float64,
    the arithmetic of Python floats): the raw ``reward`` (the paper), or with
    ``config.reward_baseline_decay`` > 0 the reward minus its running mean ``baseline``,
    clipped to [−1, 1] (a deviation; docs/model.md)."""
    if config.reward_baseline_decay > 0.0:
        corrected = np.clip(reward - baseline, -1.0, 1.0)
        d = config.reward_baseline_decay
        return corrected, d * baseline + (1.0 - d) * reward
    return reward, baseline


def learn(
    slots: PopulationSlots,
    neurons: NeuronTable,
    dendrites: DendriteTable,
    axons: AxonTable,
    config: NetworkConfig,
    punished: np.ndarray | None,
) -> None:
    """Eqs. 6–10 for one cycle of every run, in place on the storage, and the structural
    trigger tests.

    Reference: :func:`dynamics.backpropagate_reward` (Eq. 6, as the compiled gain),
    :func:`dynamics.presynaptic_activity`, :func:`dynamics.excitatory_axon_change`,
    :func:`dynamics.inhibitory_axon_change`, :func:`dynamics.dendrite_change`,
    :func:`dynamics.normalise_per_owner` and :func:`dynamics.reward_potential`. The caller
    has put each run's learning reward (float32) in ``slots.learning_reward`` and, when
    Eq. 10 takes the raw reward instead (a reward baseline not used for growth), that in
    ``slots.growth_reward_run``; ``punished``: per run whether
    delayed punishment applies this cycle (with ``config.punishment_trace_decay`` > 0).
    Eqs. 7, 9 and 8 change every synapse in one batch; weights are clamped to [0, 1].
    Leaves ``slots.due`` = [weak synapses | neurons whose |R_j| reached θ_R].
    """
    c = config
    nt, dt, at = neurons, dendrites, axons
    s, k = slots, slots.constants
    # Eq. 6 is linear in the global reward: ρ = gain · reward, gain compiled once per run.
    torch.index_select(s.learning_reward, 0, s.row_run, out=s.row_reward)
    torch.mul(s.reward_gain, s.row_reward, out=nt.reward)
    eq.presynaptic_activity(
        nt.activity,
        k.activity_pivot,
        pivot_complement=k.activity_pivot_complement,
        silent=c.phi_i_silent,
        out=s.phi,
        scratch=s.phi_scratch,
        below_out=s.phi_below_pivot,
        one=k.one,
    )
    # Eqs. 7, 9 and 8 over all synapses at once: Δw = rate · ρ_j · pre · φ_j.
    torch.index_select(s.phi, 0, s.learned_axon_source, out=s.axon_pre)
    torch.index_select(dt.activity, 0, s.rows_dendrites, out=s.dendrite_pre)
    torch.index_select(nt.reward, 0, s.synapse_post, out=s.post_reward)
    torch.index_select(nt.activity, 0, s.synapse_post, out=s.post_activity)
    eq.weight_change(s.synapse_rate, s.post_reward, s.pre, s.post_activity, out=s.change)
    if c.punishment_trace_decay > 0.0:
        delayed_punishment(s, dendrites, axons, punished)
    # Eq. 9: a learned inhibitory axon is unchanged while φ_i < 0 (local ones are fixed).
    # (Without learned inhibitory axons, as in most robot networks, nothing is frozen.)
    if s.has_learned_inhibition:
        torch.lt(s.pre, s.synapse_frozen_below, out=s.frozen)
        s.change.masked_fill_(s.frozen, k.zero)
    # (The forward pass gathered the dendrite weights; they have not changed since.)
    torch.index_select(at.weight, 0, s.learned_axon_rows, out=s.learned_axon_weight)
    if c.class_axon_probation_cycles > 0:  # (on the weights this cycle's spikes met)
        probation(s, nt, at, c, punished)
    s.weight.add_(s.change).clamp_(k.zero, k.one)
    # Eq. 8's normalisation follows its adaptation: with η_d = 0 no dendrite weight changed,
    # and normalising sums that are already 1 would only re-round them (a frozen network
    # keeps every weight bit for bit).
    if c.eta_d > 0.0:
        eq.normalise_per_owner(
            s.dendrite_weight,
            s.dendrite_owner,
            nt.n,
            s.dendrite_equal_share,
            out=s.dendrite_weight,
            total=s.normalise_total,
            scratch=s.normalise_scratch,
            has_weight_out=s.normalise_has_weight,
            zero=k.zero,
            smallest=k.normalise_floor,
        )
    at.weight.scatter_(0, s.learned_axon_rows, s.learned_axon_weight)
    dt.weight.scatter_(0, s.rows_dendrites, s.dendrite_weight)
    torch.lt(s.weight, s.synapse_prune_below, out=s.weak)
    if c.prune_unfireable:
        unfireable(s)
    # Eq. 10: reward potential.
    rows = s.non_input_rows
    torch.index_select(nt.reward_potential, 0, rows, out=s.reward_potential)
    torch.index_select(nt.activity, 0, rows, out=s.activity)
    growth_reward_run = (
        s.growth_reward_run
        if c.reward_baseline_decay > 0.0 and not c.baseline_for_growth
        else s.learning_reward
    )
    torch.index_select(growth_reward_run, 0, s.non_input_run, out=s.growth_reward)
    s.growth_reward.mul_(s.reward_gain_non_input)
    eq.reward_potential(
        s.reward_potential,
        k.reward_potential_decay,
        s.activity,
        s.growth_reward,
        out=s.reward_potential,
        scratch=s.growth_reward,
    )
    nt.reward_potential.scatter_(0, rows, s.reward_potential)
    torch.ge(s.reward_potential, k.theta_R_positive, out=s.grow)
    torch.le(s.reward_potential, k.minus_theta_R_negative, out=s.grow_negative)
    s.grow.logical_or_(s.grow_negative)


def unfireable(slots: PopulationSlots) -> None:
    """Reference: :func:`dynamics.input_ceiling`, :func:`dynamics.cannot_fire` (and
    :func:`dynamics.firing_input`, compiled into the slots), as ``growth.unfireable_neurons``
    runs them on the tables.

    ``NetworkConfig.prune_unfireable``: after this cycle's learning, mark in
    ``slots.unfireable`` (a part of ``slots.due``) the storage rows of the neurons whose
    excitatory axons cannot fire them, all firing at once with no inhibition. A learned
    inhibitory axon and a padding entry add into a sink dendrite, and the sink and padding
    dendrites into the dummy row, whose firing input is −∞ as that of every row without a
    dendrite (never marked). Each neuron's terms are added in the order of its rows, as in
    the reference."""
    s = slots
    s.ceiling_sums.zero_()
    dendrites_into_neurons(
        s.constants,
        s.learned_axon_weight,  # (every axon firing: O_a+ · w_a+ = w_a+)
        s.learned_axon_dendrite,
        s.dendrite_ceiling_in,
        s.dendrite_ceiling_out,
        s.dendrite_weight,
        s.ceiling_terms,
        s.ceiling_terms,
        s.dendrite_owner,
        s.neuron_ceiling,
    )
    eq.cannot_fire(s.neuron_ceiling, s.firing_input, out=s.unfireable)


def probation(
    slots: PopulationSlots,
    neurons: NeuronTable,
    axons: AxonTable,
    config: NetworkConfig,
    punished: np.ndarray | None,
) -> None:
    """Reference: :func:`dynamics.own_effect`, :func:`dynamics.eligibility_trace` and the
    form of :func:`dynamics.weight_change` (rate 1).

    A deviation for Sect. 5's class axons (``NetworkConfig.class_axon_probation_cycles``):
    add to every learned excitatory axon's own credit ``ρ_j · m · φ_j``, m what its spike
    added to its dendrite's output this cycle (:func:`dynamics.own_effect`) — the change
    Eq. 7 would make at rate 1 with m in place of φ_i. With delayed punishment, in a
    punished cycle of a run ``ρ_j · g_p · e`` instead, e ← λ_p e + m · φ_j the trace of
    that own activity, as :func:`delayed_punishment` does for the weights (it has set
    ``slots.punished_synapse`` for this cycle). Called after this cycle's Eq. 6 and before
    the weights change. Learned inhibitory axons and padding read the dummy row's spike
    (0), so their m, and their credit, stay 0."""
    s, k = slots, slots.constants
    at, nla = axons, slots.n_learned
    torch.index_select(neurons.spike, 0, s.own_source, out=s.own_term)
    s.own_term.mul_(s.learned_axon_weight)  # O_a · w_a, Eq. 2's term of the axon
    torch.index_select(s.dendrite_in, 0, s.learned_axon_dendrite, out=s.own_in)
    torch.index_select(s.dendrite_out, 0, s.learned_axon_dendrite, out=s.own_out)
    effect = eq.own_effect(
        s.own_in,
        s.own_out,
        s.own_term,
        k.dendrite_threshold,
        k.dendrite_steepness,
        out=s.own_in,
        one=k.one,
        minus_steepness=k.minus_dendrite_steepness,
    )
    own_activity = effect.mul_(s.post_activity[:nla])  # m · φ_j
    post_reward = s.post_reward[:nla]
    torch.mul(post_reward, own_activity, out=s.own_credit_change)
    torch.index_select(at.probation_credit, 0, s.learned_axon_rows, out=s.probation_credit)
    if config.punishment_trace_decay > 0.0:
        torch.index_select(at.probation_trace, 0, s.learned_axon_rows, out=s.probation_trace)
        eq.eligibility_trace(
            s.probation_trace, own_activity, k.punishment_trace_decay, out=s.probation_trace
        )
        at.probation_trace.scatter_(0, s.learned_axon_rows, s.probation_trace)
        if punished is not None and punished.any():
            torch.mul(post_reward, s.probation_trace, out=s.own_punished_change)
            s.own_punished_change.mul_(k.punishment_trace_gain)
            torch.where(
                s.punished_synapse[:nla],
                s.own_punished_change,
                s.own_credit_change,
                out=s.own_credit_change,
            )
    s.probation_credit.add_(s.own_credit_change)
    at.probation_credit.scatter_(0, s.learned_axon_rows, s.probation_credit)


def delayed_punishment(
    slots: PopulationSlots,
    dendrites: DendriteTable,
    axons: AxonTable,
    punished: np.ndarray | None,
) -> None:
    """Reference: :func:`dynamics.eligibility_trace` and :func:`dynamics.weight_change`.

    A deviation for Sect. 4.3 (``NetworkConfig.punishment_trace_decay``): advance each
    synapse's eligibility trace by this cycle's pre · φ_j; in a punished cycle of a run
    (``punished``, per run), Eqs. 7–9 change its weights by ``rate · ρ_j · g_p · e``
    instead of ``rate · ρ_j · pre · φ_j``, so that a collision's −1 also reaches the
    activity of the approach to it."""
    s, k = slots, slots.constants
    at, dt = axons, dendrites
    torch.index_select(at.eligibility, 0, s.learned_axon_rows, out=s.axon_eligibility)
    torch.index_select(dt.eligibility, 0, s.rows_dendrites, out=s.dendrite_eligibility)
    torch.mul(s.pre, s.post_activity, out=s.coactivity)
    eq.eligibility_trace(s.eligibility, s.coactivity, k.punishment_trace_decay, out=s.eligibility)
    at.eligibility.scatter_(0, s.learned_axon_rows, s.axon_eligibility)
    dt.eligibility.scatter_(0, s.rows_dendrites, s.dendrite_eligibility)
    if punished is not None and punished.any():
        eq.weight_change(
            s.synapse_rate,
            s.post_reward,
            s.eligibility,
            k.punishment_trace_gain,
            out=s.punished_change,
        )
        s.punished_run_np[:] = punished
        torch.index_select(s.punished_run, 0, s.synapse_run, out=s.punished_synapse)
        torch.where(s.punished_synapse, s.punished_change, s.change, out=s.change)


__all__ = [
    "baseline_corrected_reward",
    "delayed_punishment",
    "dendrite_term",
    "dendrites_into_neurons",
    "fire",
    "leak",
    "learn",
    "probation",
    "propagate",
    "reset",
    "signed_neuron_input",
    "unfireable",
]
