"""The dead zone of a punished lone axon (Eq. 7 and pruning, Sect. 5).

A neuron with one dendrite and one excitatory axon of weight w fires under steady input
(its source firing every cycle) only if 2·σ(b (w − θ_d)) reaches θ_j: with δ = 0.5 the
potential of Eq. 5 tends to I_j / (1 − δ). With the defaults (θ_d = 0.15, b = 20, θ_j = 0.9)
that is w ≥ θ_d + logit(θ_j (1 − δ)) / b ≈ 0.13997, just above ``prune_threshold`` = 0.13.

Eq. 7 weakens a punished axon only while its neuron is active (φ_j is a factor). Driven at a
rate below 1, the neuron stops firing before w gets there, φ_j then decays by
``activity_decay`` per cycle, and what Eq. 7 still takes off in that tail is finite: the
weight can come to rest in [prune_threshold, 0.13997). There the neuron cannot fire whatever
its input, so φ_j stays 0 and nothing changes it again; the axon is not weak enough to be
pruned, and the neuron has an input, so it does not reconnect.

``NetworkConfig.prune_unfireable`` removes it: a neuron that its excitatory axons cannot fire,
all firing every cycle with no inhibition (``dynamics.input_ceiling`` ≤
``dynamics.firing_input``), loses them, and reconnects as a neuron without input.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from netkit import wire

from growsnn_torch import Network, NetworkConfig, Population, check_invariants, cycle, growth
from reproduce.config import robot_network

CASES = {
    # (network, input rate, reward): the library's defaults, and the robot experiment's
    # network, whose η_a = 0.04 halves the punishment that gives the same trajectory; −0.4
    # stays above its punishment_level (−0.5), where delayed punishment would take over.
    "library": (NetworkConfig(), 0.6, -0.8),
    "robot": (robot_network(), 0.6, -0.4),
}


def firing_weight(c: NetworkConfig) -> float:
    """The least weight of a lone axon (one dendrite, weight 1) that fires its neuron with
    its source firing every cycle: σ(b (w − θ_d)) = θ_j (1 − δ), Eqs. 3 and 5."""
    q = c.neuron_threshold * (1.0 - c.potential_decay)
    return c.dendrite_threshold + math.log(q / (1.0 - q)) / c.dendrite_steepness


def lone_axon(config: NetworkConfig) -> tuple[Network, int]:
    """Two inputs and two outputs of ``config``; output 0 (row 2) has one dendrite with one
    axon from input 0, output 1 one from input 1. No occasional class axons (the only thing
    that could still wake a dead neuron), so that the run is the rule alone."""
    c = config.replace(
        n_inputs=2,
        n_outputs=2,
        output_pairs=[[0, 1]],
        output_positions=None,
        class_axon_rate=0.0,
    )
    net = Network.initial(c)
    _, ax = wire(net, 0, 2)
    wire(net, 1, 3)
    return net, int(net.axons.uid[ax])


def weight_of(net: Network, uid: int) -> float | None:
    """The weight of the axon with this uid, or None once it is removed."""
    at = net.axons
    rows = at.alive_rows()
    rows = rows[at.uid[rows] == uid]
    return float(at.weight[rows[0]]) if rows.numel() else None


@pytest.mark.parametrize("case", CASES)
def test_without_prune_unfireable_a_punished_lone_axon_settles_in_the_dead_zone(case: str) -> None:
    """The rule without ``prune_unfireable`` (its absence, the default): the axon stays above
    the prune threshold with its neuron silent for 1200 cycles, and even steady input cannot
    fire the neuron."""
    config, rate, reward = CASES[case]
    net, uid = lone_axon(config)
    c = net.config
    current = torch.tensor([rate, 0.0])
    for _ in range(300):
        net.step(current, reward)
    settled = weight_of(net, uid)
    assert settled is not None and c.prune_threshold <= settled < firing_weight(c)
    fired = 0
    for _ in range(1200):
        fired += int(net.step(current, reward)[0])
    assert fired == 0
    assert weight_of(net, uid) == settled  # Eq. 7 no longer changes it (φ_j = 0)
    assert net.events.count("axon_removed") == 0
    # steady input, the most its source can give: output 0 still cannot fire
    for _ in range(200):
        fired += int(net.step(torch.tensor([1.0, 0.0]), 0.0)[0])
    assert fired == 0 and weight_of(net, uid) == settled
    check_invariants(net)


@pytest.mark.parametrize("case", CASES)
def test_with_prune_unfireable_the_axon_is_pruned_and_the_neuron_reconnects(case: str) -> None:
    """The same run with ``prune_unfireable``: in the cycle the axon can no longer fire its
    neuron it is removed, although above the prune threshold, and the neuron connects anew
    (Sect. 5); at the end no neuron is beyond the reach of its inputs, and steady input fires
    output 0."""
    config, rate, reward = CASES[case]
    net, uid = lone_axon(config.replace(prune_unfireable=True))
    c = net.config
    current = torch.tensor([rate, 0.0])
    before = None
    for _ in range(300):
        if weight_of(net, uid) is None:
            break
        before = weight_of(net, uid)
        net.step(current, reward)
    (removed,) = [e for e in net.events if e.kind == "axon_removed"]
    assert (removed.reason, removed.uids[0]) == ("neuron_cannot_fire", uid)
    assert before is not None and before >= c.prune_threshold  # not weak: kept without the key
    (new,) = [e for e in net.events if e.kind == "axon_created" and e.reason == "no_input"]
    assert new.cycle == removed.cycle and new.uids[2] == removed.uids[2]
    for _ in range(1200):
        net.step(current, reward)
    assert growth.unfireable_neurons(net).size == 0
    fired = sum(int(net.step(torch.tensor([1.0, 0.0]), 0.0)[0]) for _ in range(200))
    assert fired > 0
    check_invariants(net)


def test_the_batched_test_finds_what_the_rule_finds_bit_for_bit(monkeypatch) -> None:
    """In every cycle of three growing runs of one population, the batched cycle's input
    ceilings (``cycle.unfireable``) have the bits of the reference on each run's tables
    (``growth.input_ceiling``) and mark exactly the neurons ``growth.unfireable_neurons``
    finds; neurons are marked, and neurons of several dendrites are compared."""
    config = robot_network().replace(
        prune_unfireable=True,
        theta_R_positive=2.0,
        theta_R_negative=2.0,
        young_cycles=20,
        class_axon_rate=0.05,
    )
    seeds = (0, 1, 2)
    pop = Population([Network.initial(config, seed=s) for s in seeds])
    seen = {"cycles": 0, "marked": 0, "multi_dendrite": 0}
    original = cycle.unfireable

    def checked(slots) -> None:
        original(slots)
        for i, net in enumerate(pop.members):
            b, n = pop.starts["neurons"][i], net.neurons.n
            ceiling = slots.neuron_ceiling[b : b + n]
            assert torch.equal(
                ceiling.view(torch.int32), growth.input_ceiling(net).view(torch.int32)
            )
            marked = np.flatnonzero(slots.unfireable[b : b + n].numpy())
            assert marked.tolist() == growth.unfireable_neurons(net).tolist()
            owners = net.dendrites.view("owner")[net.dendrites.view("alive")]
            seen["marked"] += marked.size
            seen["multi_dendrite"] += int((np.bincount(owners, minlength=n) > 1).sum())
        seen["cycles"] += 1

    monkeypatch.setattr(cycle, "unfireable", checked)
    gen = torch.Generator().manual_seed(7)
    x = torch.rand(len(seeds), config.n_inputs, generator=gen)
    for t in range(600):
        if t % 7 == 0:
            x = torch.rand(len(seeds), config.n_inputs, generator=gen)
        reward = (torch.rand(len(seeds), generator=gen) * 1.4 - 0.9).clamp(-1.0, 1.0)
        pop.step(x, reward.tolist())
    assert seen["cycles"] == 600 and seen["marked"] >= 3 and seen["multi_dendrite"] >= 1, seen
    for i in range(len(seeds)):
        check_invariants(pop.network(i))
