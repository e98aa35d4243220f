"""The paper's per-cycle equations as pure tensor functions (no state, no autograd).

Each function names the equation it implements; tests check each one against hand
computation. They are the readable reference of one control cycle: the network's cycle
(:mod:`growsnn_torch.cycle`) calls them, or, where it splits an equation across the layers
of its packed buffers, runs a fast copy that names the function here it copies.

Every function returns a new tensor unless it is given ``out=`` (and, where it needs room for
intermediate products, ``scratch=``): then it writes there and returns ``out``, allocating
nothing. The network passes views of buffers it compiled for the current topology, so that a
cycle runs without allocating; where ``out`` may be one of the inputs (an update in place) the
function says so. The results are the same bits either way: the same operations run in the
same order.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np
import torch
from torch import Tensor

Scalar = float | Tensor
"""A constant: a Python float or a 0-dim float32 tensor holding the same value (cheaper to
pass to a torch op; the op rounds a Python float to float32 first, so the results agree)."""

ArrayT = TypeVar("ArrayT", Tensor, np.ndarray)


def axon_output(
    presynaptic_spike: Tensor, axon_weight: Tensor, *, out: Tensor | None = None
) -> Tensor:
    """``O_a · w_a``: what an axon carries, a term of Eq. 2 (excitatory axons, added to the
    input of their dendrite) or of Eq. 4 (inhibitory axons, subtracted from the input of their
    neuron). ``out`` may be ``presynaptic_spike``. With ``−w_a-`` for the inhibitory axons
    (the network's forward pass gathers them so) the products are Eq. 4's signed terms for
    :func:`growsnn_torch.cycle.signed_neuron_input`: ``O · (−w) = −(O · w)`` exactly."""
    return torch.mul(presynaptic_spike, axon_weight, out=out)


def dendrite_input(
    axon_output: Tensor, axon_dendrite: Tensor, num_dendrites: int, *, out: Tensor | None = None
) -> Tensor:
    """Eq. 2: ``I_d = Σ O_a+ · w_a+`` over the excitatory axons of each dendrite.

    ``axon_output`` holds each axon's ``O_a+ · w_a+`` (:func:`axon_output`), ``axon_dendrite``
    its target dendrite as an index in ``[0, num_dendrites)``. With ``out`` (``num_dendrites``
    long, zeroed by the caller) the sums are added into it.
    """
    if out is None:
        out = torch.zeros(num_dendrites, dtype=axon_output.dtype)
    return out.index_add_(0, axon_dendrite, axon_output)


def dendrite_output(
    dendrite_in: Tensor,
    threshold: Scalar,
    steepness: Scalar,
    *,
    out: Tensor | None = None,
    one: Scalar = 1.0,
    minus_steepness: Scalar | None = None,
) -> Tensor:
    """Eq. 3: ``O_d = 1 / (1 + exp(-b (I_d - θ_d)))``.

    Written as those four ops (negate, exp, add 1, reciprocal), not ``sigmoid``: torch's
    ``sigmoid`` rounds its vectorised body and its scalar tail differently (1 ulp on some
    inputs), so a dendrite's output would depend on where it lies in the tensor, and a
    run's bits on where it sits in a population. ``exp`` and ``reciprocal`` give the same
    bits at every position (``tests/test_population.py``). ``one``: 1, or a 0-dim tensor
    holding it; ``minus_steepness``: −b, if given (``x · (−b)`` is ``−(x · b)`` exactly)."""
    if minus_steepness is None:
        minus_steepness = -steepness
    x = torch.sub(dendrite_in, threshold, out=out)
    return x.mul_(minus_steepness).exp_().add_(one).reciprocal_()


def neuron_input(
    dendrite_out: Tensor,
    dendrite_weight: Tensor,
    dendrite_owner: Tensor,
    inhibitory_output: Tensor,
    inhibitory_target: Tensor,
    num_neurons: int,
    *,
    out: Tensor | None = None,
    scratch: Tensor | None = None,
) -> Tensor:
    """Eq. 4: ``I_j = Σ O_d · w_d − Σ O_a- · w_a-`` (owners/targets index ``[0, num_neurons)``).

    ``inhibitory_output`` holds each inhibitory axon's ``O_a- · w_a-`` (:func:`axon_output`).
    With ``out`` (zeroed by the caller) the sums are added into it; ``scratch`` (one entry per
    dendrite) takes the products ``O_d · w_d``.
    """
    if out is None:
        out = torch.zeros(num_neurons, dtype=dendrite_out.dtype)
    out.index_add_(0, dendrite_owner, torch.mul(dendrite_out, dendrite_weight, out=scratch))
    return out.index_add_(0, inhibitory_target, inhibitory_output, alpha=-1)


def integrate_and_fire(
    potential: Tensor, neuron_in: Tensor, decay: Tensor, threshold: Tensor
) -> tuple[Tensor, Tensor]:
    """Eq. 5: ``P_j(t+1) = δ P_j(t) + I_j``; fire when ``P ≥ θ_j``, then reset to rest (0).

    No refractory period. Returns ``(new_potential, spike)`` with spike as 0/1 floats.
    """
    p = torch.add(torch.mul(potential, decay), neuron_in)
    spike = (p >= threshold).to(p.dtype)
    return p.masked_fill(spike.bool(), 0.0), spike


def input_ceiling(
    axon_weight: Tensor,
    axon_dendrite: Tensor,
    dendrite_weight: Tensor,
    dendrite_owner: Tensor,
    num_neurons: int,
    threshold: Scalar,
    steepness: Scalar,
) -> Tensor:
    """The most Eq. 4 can give each neuron: ``I_j`` with every excitatory axon firing
    (``O_a+ = 1`` in Eq. 2, so ``I_d = Σ w_a+``) and no inhibitory axon firing, i.e.
    ``Σ_d w_d · O_d(Σ_a w_a+)`` (Eq. 3 is increasing in ``I_d``, so no input gives more).

    ``axon_weight`` and ``axon_dendrite`` are the excitatory axons' weights and target
    dendrites (indices into ``dendrite_weight``), ``dendrite_owner`` each dendrite's neuron
    in ``[0, num_neurons)``. The sums run in the order of the arguments (:func:`dendrite_input`,
    :func:`neuron_input`)."""
    dendrite_in = dendrite_input(axon_weight, axon_dendrite, dendrite_weight.numel())
    none = torch.zeros(0, dtype=dendrite_weight.dtype)
    return neuron_input(
        dendrite_output(dendrite_in, threshold, steepness),
        dendrite_weight,
        dendrite_owner,
        none,
        none.long(),
        num_neurons,
    )


def firing_input(threshold: Tensor, decay: Tensor) -> Tensor:
    """Eq. 5: ``θ_j (1 − δ)``, the input a neuron must get in every cycle to ever fire. From
    any potential below θ_j, inputs ``I_j ≤ θ_j (1 − δ)`` keep ``P_j(t+1) = δ P_j(t) + I_j``
    below θ_j; a constant input above it fires the neuron within finitely many cycles."""
    return torch.mul(threshold, torch.rsub(decay, 1.0))


def cannot_fire(ceiling: Tensor, firing: Tensor, *, out: Tensor | None = None) -> Tensor:
    """Whether a neuron's inputs cannot fire it: :func:`input_ceiling` ≤ :func:`firing_input`
    (bool)."""
    return torch.le(ceiling, firing, out=out)


def integrate_and_fire_input(
    potential: Tensor,
    current: Tensor,
    decay: Tensor,
    threshold: Tensor,
    *,
    out: Tensor | None = None,
    spike_out: Tensor | None = None,
    cap: Tensor | None = None,
    fired_out: Tensor | None = None,
    scratch: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """Eq. 5 for input neurons, which turn a sensor current into spikes: ``P ← δ P + I``, fire
    when ``P ≥ θ``, then subtract θ instead of resetting to rest. The overshoot is kept, so
    with δ = 1 and currents in [0, θ] the firing rate is exactly ``current / θ`` (resetting to
    rest would give the staircase ``1 / ceil(θ / current)``: 0.9 → 1/2, 0.3 → 1/4). The
    remainder is capped below θ, so a current above θ fires every cycle without P growing
    (``cap`` is that bound, :func:`input_remainder_cap` of ``threshold``, if given).
    ``fired_out`` (bool) and ``scratch`` (float), each as long as ``potential``, are work
    space for the test and the capped remainder.
    """
    p = torch.mul(potential, decay, out=out).add_(current)
    fired = torch.ge(p, threshold, out=fired_out)
    if cap is None:
        cap = input_remainder_cap(threshold)
    remainder = torch.sub(p, threshold, out=scratch)
    p = torch.where(fired, torch.minimum(remainder, cap, out=remainder), p, out=out)
    if spike_out is None:
        return p, fired.to(p.dtype)
    return p, spike_out.copy_(fired)


def input_remainder_cap(threshold: ArrayT) -> ArrayT:
    """The largest potential an input neuron keeps after firing, just below its θ
    (:func:`integrate_and_fire_input`); θ is fixed, so the network computes it once.

    A float32 tensor or numpy array, and the same bits for either (the factor rounds to
    float32, and one float32 product rounds alike in both)."""
    return threshold * 0.999999


def trace(
    activity: Tensor,
    value: Tensor,
    decay: Scalar,
    *,
    complement: Scalar | None = None,
    out: Tensor | None = None,
    scratch: Tensor | None = None,
) -> Tensor:
    """Recent activity φ as an exponential moving average, kept in [0, 1] for inputs in [0, 1]:
    ``φ ← decay · φ + (1 − decay) · value``. ``complement`` is ``1 − decay`` (computed here
    from a float ``decay`` when not given)."""
    if complement is None:
        complement = 1.0 - decay
    new_part = torch.mul(value, complement, out=scratch)
    return torch.mul(activity, decay, out=out).add_(new_part)


def presynaptic_activity(
    activity: Tensor,
    pivot: Scalar,
    *,
    pivot_complement: Scalar | None = None,
    silent: float = -1.0,
    out: Tensor | None = None,
    scratch: Tensor | None = None,
    below_out: Tensor | None = None,
    one: Scalar = 1.0,
) -> Tensor:
    """φ_i of Eqs. 7 and 9: the trace mapped to [silent, 1], negative for very little activity.

    Piecewise linear: trace 0 → ``silent`` (default -1), trace ``pivot`` → 0, trace 1 → 1
    (Sect. 4.2: "kept between -1 and 0 for very little activity and from 0 to 1 for more
    activity"). ``pivot_complement`` is ``1 − pivot`` (computed here from a float ``pivot``
    if not given); ``one`` is 1 (or a 0-dim tensor of it), ``below_out`` (bool, as long as
    ``activity``) work space for the test ``activity < pivot``.
    """
    if pivot_complement is None:
        pivot_complement = 1.0 - pivot
    low = torch.div(activity, pivot, out=out).sub_(one)
    if silent != -1.0:  # (at the default the scaling by 1 is skipped: one op less per cycle)
        low.mul_(-silent)
    high = torch.sub(activity, pivot, out=scratch).div_(pivot_complement)
    return torch.where(torch.lt(activity, pivot, out=below_out), low, high, out=out)


def backpropagate_reward(
    post_reward: Tensor, edge_sign: Tensor, edge_source: Tensor, num_sources: int
) -> tuple[Tensor, Tensor]:
    """Eq. 6: ``ρ_i = (Σ ρ_j+ − Σ ρ_j-) / (N_+ + N_-)`` over the postsynaptic neurons of i.

    One edge per (presynaptic, postsynaptic) neuron pair; ``edge_sign`` is +1 for an
    excitatory and -1 for an inhibitory connection. Returns ``(ρ, has_post)``; neurons with
    no postsynaptic neuron get ρ = 0.
    """
    total = torch.zeros(num_sources, dtype=post_reward.dtype)
    total.index_add_(0, edge_source, post_reward * edge_sign)
    count = torch.zeros(num_sources, dtype=post_reward.dtype)
    count.index_add_(0, edge_source, torch.ones_like(post_reward))
    has_post = count > 0
    return total / count.clamp(min=1.0), has_post


def weight_change(
    rate: Scalar,
    post_reward: Tensor,
    pre_activity: Tensor,
    post_activity: Tensor,
    *,
    out: Tensor | None = None,
) -> Tensor:
    """The form Eqs. 7, 8 and 9 share: ``Δw = rate · ρ_j · pre · φ_j``, with the rate η_a
    (Eq. 7), η_d (Eq. 8) or −η_a (Eq. 9) and ``pre`` = φ_i (axons) or φ_d (dendrites).
    ``rate`` may be a tensor with one rate per connection: the network changes all its
    weights in one call."""
    return torch.mul(post_reward, rate, out=out).mul_(pre_activity).mul_(post_activity)


def excitatory_axon_change(
    eta_a: float, post_reward: Tensor, pre_activity: Tensor, post_activity: Tensor
) -> Tensor:
    """Eq. 7: ``Δw_a+ = η_a · ρ_j · φ_i · φ_j``."""
    return weight_change(eta_a, post_reward, pre_activity, post_activity)


def dendrite_change(
    eta_d: float, owner_reward: Tensor, dendrite_activity: Tensor, owner_activity: Tensor
) -> Tensor:
    """Eq. 8 (before normalisation): ``Δw_d = η_d · ρ_j · φ_d · φ_j``."""
    return weight_change(eta_d, owner_reward, dendrite_activity, owner_activity)


def inhibitory_axon_change(
    eta_a: float, post_reward: Tensor, pre_activity: Tensor, post_activity: Tensor
) -> Tensor:
    """Eq. 9: ``Δw_a- = −η_a · ρ_j · φ_i · φ_j``, and no change while φ_i < 0."""
    change = weight_change(-eta_a, post_reward, pre_activity, post_activity)
    return change.masked_fill_(pre_activity < 0, 0.0)


def eligibility_trace(
    eligibility: Tensor, coactivity: Tensor, decay: Scalar, *, out: Tensor | None = None
) -> Tensor:
    """A deviation for Sect. 4.3's delayed feedback: ``e ← λ_p · e + pre · φ_j`` per synapse,
    the discounted sum of the products Eqs. 7–9 multiply the reward by (``coactivity``). A
    punished cycle's change ``η · ρ_j · g_p · e`` is then what the same reward would have
    changed, discounted by λ_p per cycle, had it arrived in each of the cycles before.
    ``out`` may be ``eligibility``."""
    return torch.mul(eligibility, decay, out=out).add_(coactivity)


def own_effect(
    dendrite_in: Tensor,
    dendrite_out: Tensor,
    axon_term: Tensor,
    threshold: Scalar,
    steepness: Scalar,
    *,
    out: Tensor | None = None,
    one: Scalar = 1.0,
    minus_steepness: Scalar | None = None,
) -> Tensor:
    """A deviation for Sect. 5's class axons (``class_axon_probation_cycles``): what an
    axon's spike added to its dendrite's output this cycle, ``m = O_d(I_d) − O_d(I_d − O_a
    w_a)`` (Eqs. 2–3), given its dendrite's input ``I_d`` and output ``O_d`` and its own term
    ``O_a · w_a`` of Eq. 2. About 0 when the axon is silent or its class was on without it
    (the dendrite is an OR, Sect. 3), up to ~1 when its spike alone switched the class on.
    ``out`` may be ``dendrite_in`` or ``axon_term``."""
    without = dendrite_output(
        torch.sub(dendrite_in, axon_term, out=out),
        threshold,
        steepness,
        out=out,
        one=one,
        minus_steepness=minus_steepness,
    )
    return without.neg_().add_(dendrite_out)  # (O_d − without, the same bits)


def equal_shares(owner: Tensor, num_owners: int, dtype: torch.dtype = torch.float32) -> Tensor:
    """1 / (number of dendrites of the owner), per dendrite: the weights of a neuron whose
    dendrite weights are all zero (a topology property; the network compiles it once)."""
    return 1.0 / torch.bincount(owner, minlength=num_owners)[owner].to(dtype)


def normalise_per_owner(
    weight: Tensor,
    owner: Tensor,
    num_owners: int,
    equal: Tensor | None = None,
    *,
    out: Tensor | None = None,
    total: Tensor | None = None,
    scratch: Tensor | None = None,
    has_weight_out: Tensor | None = None,
    zero: Scalar = 0,
    smallest: Scalar = 1e-12,
) -> Tensor:
    """Eq. 8 (after): dendrite weights of each neuron rescaled to add up to 1 (a neuron whose
    weights are all 0 gets equal shares, ``equal`` = :func:`equal_shares` if given).

    ``total`` (``num_owners`` long), ``scratch`` (one entry per dendrite) and
    ``has_weight_out`` (bool, one per dendrite) are work space; ``zero`` and ``smallest``
    (the divisor's floor, 1e-12) may be 0-dim float32 tensors holding those values."""
    if total is None:
        total = torch.zeros(num_owners, dtype=weight.dtype)
    else:
        total.zero_()
    total.index_add_(0, owner, weight)
    denom = torch.index_select(total, 0, owner, out=scratch)
    has_weight = torch.gt(denom, zero, out=has_weight_out)
    if equal is None:
        equal = equal_shares(owner, num_owners, weight.dtype)
    ratio = torch.div(weight, denom.clamp_(min=smallest), out=denom)
    return torch.where(has_weight, ratio, equal, out=out)


def reward_potential(
    potential: Tensor,
    decay: Scalar,
    activity: Tensor,
    reward: Tensor,
    *,
    out: Tensor | None = None,
    scratch: Tensor | None = None,
) -> Tensor:
    """Eq. 10: ``R_j(t+1) = δ_R · R_j(t) + φ_j · ρ_j(t)``."""
    gathered = torch.mul(activity, reward, out=scratch)
    return torch.mul(potential, decay, out=out).add_(gathered)


__all__ = [
    "axon_output",
    "backpropagate_reward",
    "cannot_fire",
    "dendrite_change",
    "dendrite_input",
    "dendrite_output",
    "eligibility_trace",
    "equal_shares",
    "excitatory_axon_change",
    "firing_input",
    "inhibitory_axon_change",
    "input_ceiling",
    "integrate_and_fire",
    "input_remainder_cap",
    "integrate_and_fire_input",
    "neuron_input",
    "normalise_per_owner",
    "presynaptic_activity",
    "reward_potential",
    "trace",
    "weight_change",
]
