"""The paper's per-cycle equations as pure tensor functions (no state, no autograd).

Each function names the equation it implements. :class:`growsnn_torch.network.Network`
composes them over the index tables; tests check each one against hand computation.
"""

from __future__ import annotations

import torch
from torch import Tensor


def dendrite_input(
    presynaptic_spike: Tensor, axon_weight: Tensor, axon_dendrite: Tensor, num_dendrites: int
) -> Tensor:
    """Eq. 2: ``I_d = Σ O_a+ · w_a+`` over the excitatory axons of each dendrite.

    ``axon_dendrite`` holds each axon's target dendrite as an index in ``[0, num_dendrites)``.
    """
    out = torch.zeros(num_dendrites, dtype=axon_weight.dtype)
    return out.index_add_(0, axon_dendrite, presynaptic_spike * axon_weight)


def dendrite_output(dendrite_in: Tensor, threshold: float, steepness: float) -> Tensor:
    """Eq. 3: ``O_d = 1 / (1 + exp(-b (I_d - θ_d)))``."""
    return torch.sigmoid((dendrite_in - threshold) * steepness)


def neuron_input(
    dendrite_out: Tensor,
    dendrite_weight: Tensor,
    dendrite_owner: Tensor,
    inhibitory_spike: Tensor,
    inhibitory_weight: Tensor,
    inhibitory_target: Tensor,
    num_neurons: int,
) -> Tensor:
    """Eq. 4: ``I_j = Σ O_d · w_d − Σ O_a- · w_a-`` (owners/targets index ``[0, num_neurons)``)."""
    out = torch.zeros(num_neurons, dtype=dendrite_out.dtype)
    out.index_add_(0, dendrite_owner, dendrite_out * dendrite_weight)
    out.index_add_(0, inhibitory_target, -(inhibitory_spike * inhibitory_weight))
    return out


def integrate_and_fire(
    potential: Tensor, neuron_in: Tensor, decay: Tensor, threshold: Tensor
) -> tuple[Tensor, Tensor]:
    """Eq. 5: ``P_j(t+1) = δ P_j(t) + I_j``; fire when ``P ≥ θ_j``, then reset to rest (0).

    No refractory period. Returns ``(new_potential, spike)`` with spike as 0/1 floats.
    """
    p = potential * decay + neuron_in
    fired = p >= threshold
    return p.masked_fill(fired, 0.0), fired.to(p.dtype)


def integrate_and_fire_input(
    potential: Tensor, current: Tensor, decay: Tensor, threshold: Tensor
) -> tuple[Tensor, Tensor]:
    """Eq. 5 for input neurons, which turn a sensor current into spikes: ``P ← δ P + I``, fire
    when ``P ≥ θ``, then subtract θ instead of resetting to rest. The overshoot is kept, so
    with δ = 1 and currents in [0, θ] the firing rate is exactly ``current / θ`` (resetting to
    rest would give the staircase ``1 / ceil(θ / current)``: 0.9 → 1/2, 0.3 → 1/4). The
    remainder is capped below θ, so a current above θ fires every cycle without P growing.
    """
    p = potential * decay + current
    fired = p >= threshold
    p = torch.where(fired, torch.minimum(p - threshold, threshold * 0.999999), p)
    return p, fired.to(p.dtype)


def trace(activity: Tensor, value: Tensor, decay: float) -> Tensor:
    """Recent activity φ as an exponential moving average, kept in [0, 1] for inputs in [0, 1]."""
    return activity * decay + value * (1.0 - decay)


def presynaptic_activity(activity: Tensor, pivot: float) -> Tensor:
    """φ_i of Eqs. 7 and 9: the trace mapped to [-1, 1], negative for very little activity.

    Piecewise linear: trace 0 → -1, trace ``pivot`` → 0, trace 1 → 1 (Sect. 4.2: "kept
    between -1 and 0 for very little activity and from 0 to 1 for more activity").
    """
    low = activity / pivot - 1.0
    high = (activity - pivot) / (1.0 - pivot)
    return torch.where(activity < pivot, low, high)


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


def excitatory_axon_change(
    eta_a: float, post_reward: Tensor, pre_activity: Tensor, post_activity: Tensor
) -> Tensor:
    """Eq. 7: ``Δw_a+ = η_a · ρ_j · φ_i · φ_j``."""
    return eta_a * post_reward * pre_activity * post_activity


def dendrite_change(
    eta_d: float, owner_reward: Tensor, dendrite_activity: Tensor, owner_activity: Tensor
) -> Tensor:
    """Eq. 8 (before normalisation): ``Δw_d = η_d · ρ_j · φ_d · φ_j``."""
    return eta_d * owner_reward * dendrite_activity * owner_activity


def equal_shares(owner: Tensor, num_owners: int, dtype: torch.dtype = torch.float32) -> Tensor:
    """1 / (number of dendrites of the owner), per dendrite: the weights of a neuron whose
    dendrite weights are all zero (a topology property; the network compiles it once)."""
    return 1.0 / torch.bincount(owner, minlength=num_owners)[owner].to(dtype)


def normalise_per_owner(
    weight: Tensor, owner: Tensor, num_owners: int, equal: Tensor | None = None
) -> Tensor:
    """Eq. 8 (after): dendrite weights of each neuron rescaled to add up to 1 (a neuron whose
    weights are all 0 gets equal shares, ``equal`` = :func:`equal_shares` if given)."""
    total = torch.zeros(num_owners, dtype=weight.dtype).index_add_(0, owner, weight)
    denom = total[owner]
    if equal is None:
        equal = equal_shares(owner, num_owners, weight.dtype)
    return torch.where(denom > 0, weight / denom.clamp(min=1e-12), equal)


def inhibitory_axon_change(
    eta_a: float, post_reward: Tensor, pre_activity: Tensor, post_activity: Tensor
) -> Tensor:
    """Eq. 9: ``Δw_a- = −η_a · ρ_j · φ_i · φ_j``, and no change while φ_i < 0."""
    change = -eta_a * post_reward * pre_activity * post_activity
    return torch.where(pre_activity < 0, torch.zeros_like(change), change)


def reward_potential(potential: Tensor, decay: float, activity: Tensor, reward: Tensor) -> Tensor:
    """Eq. 10: ``R_j(t+1) = δ_R · R_j(t) + φ_j · ρ_j(t)``."""
    return potential * decay + activity * reward


__all__ = [
    "backpropagate_reward",
    "dendrite_change",
    "dendrite_input",
    "dendrite_output",
    "equal_shares",
    "excitatory_axon_change",
    "inhibitory_axon_change",
    "integrate_and_fire",
    "integrate_and_fire_input",
    "neuron_input",
    "normalise_per_owner",
    "presynaptic_activity",
    "reward_potential",
    "trace",
]
