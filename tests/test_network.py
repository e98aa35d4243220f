"""The network of Sects. 3-6: initial topology, one cycle, pruning, growth, ceilings,
invariants under random use, determinism, and refusal of bad input and bad configuration."""

from __future__ import annotations

import math
import random
import subprocess
import sys

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from netkit import (
    axons_between,
    axons_into,
    combination_neuron,
    dendrites_of,
    run,
    small_net,
    wire,
)

from growsnn_torch import ConfigError, Network, NetworkConfig, check_invariants, growth, network
from growsnn_torch.checkpoint import from_bytes, to_bytes
from growsnn_torch.config import from_dict, to_dict
from growsnn_torch.tables import HIDDEN, INPUT, OUTPUT

# ---------------------------------------------------------------------- initial network


def test_initial_network_of_sect6() -> None:
    net = Network.initial(NetworkConfig(), seed=0)
    nt = net.neurons
    assert nt.kind[:12].eq(INPUT).all() and nt.layer[:12].eq(0).all()
    assert nt.kind[12:16].eq(OUTPUT).all() and nt.layer[12:16].eq(1).all()
    s = net.summary()
    assert (s.neurons, s.hidden_neurons, s.layers) == (16, 0, 2)
    assert (s.excitatory_axons, s.excitatory_dendrites) == (0, 0)
    assert (s.inhibitory_axons, s.local_inhibitory_axons) == (4, 4)
    # the four axons are each motor's forward/backward pair inhibiting each other
    pairs = sorted(
        (int(net.axons.source[r]), int(net.axons.target_neuron[r]))
        for r in net.axons.alive_rows().tolist()
    )
    assert pairs == [(12, 13), (13, 12), (14, 15), (15, 14)]
    assert net.events.count("axon_created", "initial_local_inhibition") == 4
    check_invariants(net)


def test_initial_network_without_local_inhibition_has_no_axon() -> None:
    net = Network.initial(NetworkConfig(local_inhibition=False), seed=0)
    assert net.summary().inhibitory_axons == 0 and net.axons.num_alive == 0


def test_first_step_connects_each_output_to_one_input_by_one_axon_on_one_dendrite() -> None:
    net = Network.initial(NetworkConfig(), seed=3)
    net.step(torch.zeros(12), 0.0)
    c = net.config
    for out in range(12, 16):
        (den,) = dendrites_of(net, out)
        (ax,) = axons_into(net, den)
        assert int(net.axons.source[ax]) < 12
        assert float(net.axons.weight[ax]) == c.new_connection_weight
        assert float(net.dendrites.weight[den]) == 1.0
    assert net.events.count("axon_created", "no_input") == 4
    assert net.events.count("dendrite_created", "no_input") == 4
    assert net.summary().excitatory_axons == 4


def test_configured_layer_positions_place_the_neurons_and_steer_the_first_connection() -> None:
    """input_positions / output_positions replace the even spread; with the two forward
    neurons' places swapped (the robot experiment's crossed layout), output 0 first connects
    near position 2/3 and output 2 near 0 — the other side of the input layer than before."""
    crossed = NetworkConfig(output_positions=(2 / 3, 1 / 3, 0, 1))
    assert crossed.output_positions == (2 / 3, 1 / 3, 0.0, 1.0)
    assert from_dict(to_dict(crossed)) == crossed
    reversed_inputs = NetworkConfig(input_positions=tuple(1 - k / 11 for k in range(12)))
    assert Network.initial(reversed_inputs).neurons.position[:12].tolist() == pytest.approx(
        [1 - k / 11 for k in range(12)]
    )
    first = {0: [], 2: []}
    for seed in range(100):
        net = Network.initial(crossed, seed=seed)
        assert net.neurons.position[12:16].tolist() == pytest.approx([2 / 3, 1 / 3, 0, 1])
        net.step(torch.zeros(12), 0.0)
        for out in first:
            (ax,) = axons_into(net, dendrites_of(net, 12 + out)[0])
            first[out].append(float(net.neurons.position[int(net.axons.source[ax])]))
    assert sum(first[0]) / 100 > 0.5 > 0.25 > sum(first[2]) / 100


def test_first_connection_prefers_a_predecessor_with_similar_relative_position() -> None:
    """Over 300 seeds: the nearest input is the most frequent choice of each output, the
    mean position gap is far below a uniform choice's, and the choice is still random."""
    gaps = []
    picks = {out: [] for out in range(12, 16)}
    for seed in range(300):
        net = Network.initial(NetworkConfig(), seed=seed)
        net.step(torch.zeros(12), 0.0)
        for out in range(12, 16):
            (ax,) = axons_into(net, dendrites_of(net, out)[0])
            src = int(net.axons.source[ax])
            picks[out].append(src)
            gaps.append(abs(float(net.neurons.position[src] - net.neurons.position[out])))
    uniform_gap = {
        out: sum(abs(k / 11 - (out - 12) / 3) for k in range(12)) / 12 for out in range(12, 16)
    }
    assert sum(gaps) / len(gaps) < 0.5 * min(uniform_gap.values())
    for out, chosen in picks.items():
        pos = (out - 12) / 3
        near = [k for k in range(12) if abs(k / 11 - pos) <= 0.1]
        share = sum(chosen.count(k) for k in near) / len(chosen)
        assert share > 2 * len(near) / 12, (out, share)  # uniform choice: len(near) / 12
        assert max(set(chosen), key=chosen.count) in near
        assert len(set(chosen)) >= 3  # a preference, not a fixed wiring


# ---------------------------------------------------------------------- one cycle
def test_a_spike_at_an_input_reaches_an_output_in_the_same_cycle_through_two_hidden_layers():
    net = small_net()
    wire(net, 1, 3)
    h1 = combination_neuron(net, 2, [0])  # Fig. 3.b: a new layer in front of the outputs
    h2 = combination_neuron(net, 2, [h1])  # its source lies in layer 1: another new layer
    wire(net, h2, 2)  # output 0 hears input 0 only through h1 and h2
    layer = net.neurons.layer
    assert (int(layer[h1]), int(layer[h2]), int(layer[2]), int(layer[3])) == (1, 2, 3, 3)
    check_invariants(net)
    spikes = net.step(torch.tensor([1.0, 0.0]), 0.0)  # first cycle: input 0 fires
    assert float(net.neurons.spike[0]) == 1.0
    assert float(net.neurons.spike[h1]) == 1.0 and float(net.neurons.spike[h2]) == 1.0
    assert spikes.tolist() == [1.0, 0.0]


def test_cycle_processes_layers_in_feed_forward_order() -> None:
    net = small_net()
    wire(net, 1, 3)
    h1 = combination_neuron(net, 2, [0])
    h2 = combination_neuron(net, 2, [h1])
    wire(net, h2, 2)
    net.step(torch.zeros(2), 0.0)
    order = [int(net.neurons.layer[li.neurons[0]]) for li in net.topology().layers]
    assert order == sorted(order) == [1, 2, 3]
    for li in net.topology().layers:  # every excitatory source lies in an earlier layer
        here = int(net.neurons.layer[li.neurons[0]])
        assert (net.neurons.layer[li.exc_source] < here).all()


def test_step_returns_the_output_spikes_and_refuses_bad_input() -> None:
    net = small_net()
    with pytest.raises(ValueError, match=r"input_current has shape \(3,\); expected \(2,\)"):
        net.step(torch.zeros(3), 0.0)
    with pytest.raises(ValueError, match=r"input_current has shape \(1, 2\)"):
        net.step(torch.zeros(1, 2), 0.0)
    for bad in (1.5, -1.01, math.nan, math.inf):
        with pytest.raises(ValueError, match=r"reward=.*expected a value in \[-1, 1\]"):
            net.step(torch.zeros(2), bad)
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match=r"input_current .*: expected finite values"):
            net.step(torch.tensor([0.5, bad]), 0.0)
    assert net.cycle == 0  # nothing ran
    assert net.step(torch.zeros(2), 1.0).shape == (2,)
    assert net.step(torch.zeros(2), -1.0).shape == (2,)


# ---------------------------------------------------------------------- weights, pruning
def test_weights_stay_in_unit_interval_under_saturating_reward() -> None:
    net = small_net(eta_a=0.5, eta_d=0.5)
    den, _ = wire(net, 0, 2)
    wire(net, 1, 2, dendrite=den, weight=0.9)
    wire(net, 1, 2)
    wire(net, 1, 3)
    run(net, [1.0, 1.0], 1.0, 200)
    w = net.axons.weight[net.axons.alive_rows()]
    assert float(w.max()) == 1.0 and bool((w >= 0).all())
    check_invariants(net)


def test_learning_weakens_an_axon_that_does_not_fit_its_class_until_it_is_removed() -> None:
    """Sect. 5: "an axon that does not fit into the class will be weakened" — input 1 stays
    silent (φ_i < 0) while its class fires under good feedback, so Eq. 7 weakens its axon
    every cycle until pruning removes it and logs (cycle, kind, reason, uids)."""
    net = small_net()
    den, fits = wire(net, 0, 2, weight=0.6)
    _, misfit = wire(net, 1, 2, weight=0.3, dendrite=den)
    wire(net, 1, 3)
    uids = (int(net.axons.uid[misfit]), int(net.neurons.uid[1]), int(net.neurons.uid[2]))
    weights = []
    for _ in range(100):
        net.step(torch.tensor([1.0, 0.0]), 1.0)
        if net.events.count("axon_removed"):
            break
        weights.append(float(net.axons.weight[misfit]))
    assert len(weights) >= 3 and weights == sorted(weights, reverse=True)
    assert weights[-1] >= net.config.prune_threshold
    (removed,) = [e for e in net.events if e.kind == "axon_removed"]
    assert (removed.cycle, removed.reason, removed.uids) == (net.cycle - 1, "weak_weight", uids)
    assert axons_into(net, den) == [fits] and float(net.axons.weight[fits]) > 0.6
    assert net.events.count("dendrite_removed") == 0
    check_invariants(net)


def test_an_axon_into_a_silent_neuron_is_not_weakened_further() -> None:
    """Eq. 7 has φ_j as a factor: bad feedback weakens the only axon of output 0 until the
    output stops firing, and then leaves it alone (it is not pruned by learning)."""
    net = small_net()
    _, ax = wire(net, 0, 2)
    wire(net, 1, 3)
    run(net, [1.0, 0.0], -1.0, 200)
    w = float(net.axons.weight[ax])
    assert net.config.prune_threshold < w < 0.5
    assert float(net.neurons.activity[2]) < 0.01
    run(net, [1.0, 0.0], -1.0, 50)
    assert float(net.axons.weight[ax]) == pytest.approx(w, abs=1e-4)


def test_with_the_default_thresholds_a_punished_lone_axon_is_pruned_while_it_still_fires() -> None:
    """With the default constants, unlike the pinned ones of the test above, and its input
    firing every cycle under a reward of −1, the lone axon still fires output 0 when bad
    feedback has weakened it below `prune_threshold`; it is removed and the output connects
    anew instead of settling silent. At lower input rates it can fall silent first, above
    the prune threshold (the dead zone, tests/test_dead_zone.py)."""
    net = Network.initial(
        NetworkConfig(n_inputs=2, n_outputs=2, output_pairs=((0, 1),), class_axon_rate=0.0)
    )
    _, ax = wire(net, 0, 2)
    wire(net, 1, 3)
    uids = (int(net.axons.uid[ax]), int(net.neurons.uid[0]), int(net.neurons.uid[2]))
    for _ in range(200):
        activity = float(net.neurons.activity[2])
        net.step(torch.tensor([1.0, 0.0]), -1.0)
        if net.events.count("axon_removed"):
            break
    (removed,) = [e for e in net.events if e.kind == "axon_removed"]
    assert (removed.reason, removed.uids) == ("weak_weight", uids)
    assert activity > 0.1  # output 0 was still active when its axon went
    (new,) = [e for e in net.events if e.kind == "axon_created" and e.reason == "no_input"]
    assert new.cycle == removed.cycle and new.uids[2] == uids[2]
    check_invariants(net)


def test_pruning_the_last_axon_removes_its_dendrite_and_the_output_reconnects() -> None:
    net = small_net()
    den, ax = wire(net, 0, 2)
    wire(net, 1, 3)
    net.step(torch.zeros(2), 0.0)
    uids = (int(net.axons.uid[ax]), int(net.neurons.uid[0]), int(net.neurons.uid[2]))
    den_uid = int(net.dendrites.uid[den])
    net.axons.weight[ax] = 0.5 * net.config.prune_threshold
    net.step(torch.zeros(2), 0.0)
    removed = [(e.reason, e.uids) for e in net.events if e.kind == "axon_removed"]
    assert removed == [("weak_weight", uids)]
    gone = [(e.reason, e.uids) for e in net.events if e.kind == "dendrite_removed"]
    assert gone == [("no_axons", (den_uid, uids[2]))]
    # the output had no input left, so it connected to a predecessor again (Sect. 5)
    (new,) = [e for e in net.events if e.reason == "no_input" and e.kind == "axon_created"]
    assert new.cycle == 1 and new.uids[2] == uids[2]
    assert len(dendrites_of(net, 2)) == 1
    check_invariants(net)


def test_pruning_a_joining_axon_removes_the_hidden_neuron_left_without_output() -> None:
    net = small_net(young_cycles=0)
    den = _two_input_class(net)
    _drive(net)
    net.neurons.reward_potential[2] = 10.0
    net.step(torch.ones(2), 0.0)
    (h,) = _hidden(net)
    h_uid = int(net.neurons.uid[h])
    (join,) = axons_between(net, h, 2, inhibitory=False)
    assert axons_into(net, den).count(join) == 1
    net.axons.weight[join] = 0.0
    net.step(torch.ones(2), 0.0)
    assert [e.uids for e in net.events if e.kind == "neuron_removed"] == [(h_uid,)]
    assert net.events.count("dendrite_removed", "no_output") == 2
    assert net.events.count("axon_removed", "neuron_removed") == 2  # its two input axons
    assert _hidden(net) == [] and net.summary().hidden_neurons == 0
    check_invariants(net)


# ---------------------------------------------------------------------- growth (Sect. 5)
def _two_input_class(net: Network) -> int:
    """Output 0's dendrite holds axons from both inputs; output 1 hears input 1."""
    den, _ = wire(net, 0, 2, weight=0.6)
    wire(net, 1, 2, weight=0.4, dendrite=den)
    wire(net, 1, 3)
    return den


def _drive(net: Network, current=(1.0, 1.0), cycles: int = 20) -> None:
    """Make the inputs and the evaluated dendrite recently active, without learning."""
    run(net, list(current), 0.0, cycles)


def _source_weight(net: Network, axon: int) -> tuple[int, float]:
    return int(net.axons.source[axon]), round(float(net.axons.weight[axon]), 6)


def _sources(net: Network, neuron: int) -> list[int]:
    """Presynaptic neuron rows of all excitatory axons into ``neuron``, sorted."""
    return sorted(
        int(net.axons.source[a]) for d in dendrites_of(net, neuron) for a in axons_into(net, d)
    )


def _hidden(net: Network) -> list[int]:
    rows = net.neurons.alive_rows()
    return rows[net.neurons.kind[rows] == HIDDEN].tolist()


def test_positive_reward_potential_stores_the_combination_in_a_new_neuron() -> None:
    net = small_net(young_cycles=0)
    den = _two_input_class(net)
    _drive(net)
    net.neurons.reward_potential[2] = 10.0  # ≥ θ_R+ = 4 (netkit.MECH) after one decay step
    net.step(torch.ones(2), 0.0)
    (h,) = _hidden(net)
    nt, dt, at = net.neurons, net.dendrites, net.axons
    assert float(nt.reward_potential[2]) == 0.0  # reset after the evaluation
    # one dendrite per influential axon, each with a copy of that axon
    dens = dendrites_of(net, h)
    assert len(dens) == 2 and bool(dt.combination[dens].all())
    assert dt.weight[dens].tolist() == [0.5, 0.5]
    copies = sorted(
        (int(at.source[a]), round(float(at.weight[a]), 6)) for d in dens for a in axons_into(net, d)
    )
    originals = sorted(
        (int(at.source[a]), round(float(at.weight[a]), 6))
        for a in axons_into(net, den)
        if not at.joins[a]
    )
    assert copies == originals and [s for s, _ in copies] == [0, 1]
    # joined to the evaluated dendrite by a new excitatory axon
    (join,) = axons_between(net, h, 2)
    assert int(at.target_dendrite[join]) == den and bool(at.joins[join])
    assert float(at.weight[join]) == net.config.new_connection_weight
    # the sources lie in the input layer, so a new layer is created in front of the outputs
    assert int(nt.layer[h]) == 1 and nt.layer[2:4].tolist() == [2, 2]
    assert net.events.count("layer_created") == 1
    assert abs(float(nt.position[h]) - float(nt.position[2])) < 0.1
    (created,) = [e for e in net.events if e.kind == "neuron_created"]
    assert created.uids == (int(nt.uid[h]), int(nt.uid[2]))
    check_invariants(net)


def test_negative_reward_potential_joins_the_new_neuron_by_an_inhibitory_axon() -> None:
    net = small_net(young_cycles=0)
    den, _ = wire(net, 0, 2)  # a single axon is worth remembering after bad feedback
    wire(net, 1, 3)
    _drive(net, (1.0, 0.0))
    net.neurons.reward_potential[2] = -10.0
    net.step(torch.tensor([1.0, 0.0]), 0.0)
    (h,) = _hidden(net)
    (d,) = dendrites_of(net, h)
    (copy,) = axons_into(net, d)
    assert int(net.axons.source[copy]) == 0
    (inh,) = axons_between(net, h, 2)
    at = net.axons
    assert bool(at.inhibitory[inh]) and not bool(at.local[inh])
    assert float(at.weight[inh]) == net.config.inhibitory_weight
    assert all(int(at.source[a]) != h for a in axons_into(net, den))  # no join into the dendrite
    assert net.summary().learned_inhibitory_axons == 1
    check_invariants(net)


def test_positive_reward_needs_at_least_two_influential_axons() -> None:
    net = small_net(young_cycles=0)
    _two_input_class(net)
    _drive(net, (1.0, 0.0))  # input 1 silent: only one influential axon
    net.neurons.reward_potential[2] = 10.0
    net.step(torch.tensor([1.0, 0.0]), 0.0)
    assert _hidden(net) == [] and net.events.count("neuron_created") == 0
    assert float(net.neurons.reward_potential[2]) == 0.0


def test_below_threshold_reward_potential_grows_nothing() -> None:
    net = small_net(young_cycles=0)
    _two_input_class(net)
    _drive(net)
    net.neurons.reward_potential[2] = 3.9  # θ_R+ = θ_R- = 4 (netkit.MECH)
    net.neurons.reward_potential[3] = -3.9
    net.step(torch.ones(2), 0.0)
    assert _hidden(net) == []


def test_young_and_inactive_dendrites_are_ignored() -> None:
    net = small_net(young_cycles=1000)
    _two_input_class(net)
    _drive(net)
    net.neurons.reward_potential[2] = 10.0
    net.step(torch.ones(2), 0.0)
    assert _hidden(net) == []  # the dendrite is 21 cycles old
    net = small_net(young_cycles=0)
    _two_input_class(net)
    _drive(net, (0.0, 0.0))  # mature, but not recently active
    net.neurons.reward_potential[2] = 10.0
    net.step(torch.zeros(2), 0.0)
    assert _hidden(net) == []


def test_new_neuron_goes_into_the_existing_previous_layer_with_local_inhibition() -> None:
    """Fig. 3.a: no source lies in the previous (hidden) layer, so no new layer; the new
    neuron gets local inhibition to and from each neuron already in that layer."""
    net = small_net(young_cycles=0)
    wire(net, 0, 3)
    h = combination_neuron(net, 3, [0])
    wire(net, h, 3, dendrite=dendrites_of(net, 3)[0])
    den, _ = wire(net, 0, 2)
    wire(net, 1, 2, dendrite=den)
    _drive(net)
    net.neurons.reward_potential[2] = 10.0
    net.step(torch.ones(2), 0.0)
    (n,) = [r for r in _hidden(net) if r != h]
    assert int(net.neurons.layer[n]) == int(net.neurons.layer[h]) == 1
    assert net.events.count("layer_created") == 1  # only the one made for h
    for a, b in ((n, h), (h, n)):
        (ax,) = axons_between(net, a, b)
        assert bool(net.axons.local[ax]) and bool(net.axons.inhibitory[ax])
        assert float(net.axons.weight[ax]) == net.config.local_inhibition_weight
    check_invariants(net)


def test_new_layer_in_front_when_a_source_lies_in_the_previous_layer() -> None:
    """Fig. 3.b: the evaluated dendrite hears input 0 and hidden h (layer 1), so the new
    neuron cannot go into layer 1; a new layer 2 is created in front of the outputs."""
    net = small_net(young_cycles=0)
    den, _ = wire(net, 0, 3)
    h = combination_neuron(net, 3, [1])
    wire(net, h, 3, dendrite=den)
    wire(net, 1, 2)
    _drive(net)
    net.neurons.reward_potential[3] = 10.0
    net.step(torch.ones(2), 0.0)
    (n,) = [r for r in _hidden(net) if r != h]
    layer = net.neurons.layer
    assert (int(layer[h]), int(layer[n]), int(layer[3])) == (1, 2, 3)
    assert net.events.count("layer_created") == 2
    assert sorted(
        int(net.axons.source[a]) for d in dendrites_of(net, n) for a in axons_into(net, d)
    ) == [0, h]
    assert axons_between(net, n, h) == [] and axons_between(net, h, n)  # h feeds n, no local
    check_invariants(net)


def test_without_local_inhibition_new_neurons_get_none() -> None:
    net = small_net(young_cycles=0, local_inhibition=False)
    wire(net, 0, 3)
    h = combination_neuron(net, 3, [0])
    den, _ = wire(net, 0, 2)
    wire(net, 1, 2, dendrite=den)
    wire(net, h, 3, dendrite=dendrites_of(net, 3)[0])
    _drive(net)
    net.neurons.reward_potential[2] = 10.0
    net.step(torch.ones(2), 0.0)
    assert len(_hidden(net)) == 2 and net.summary().local_inhibitory_axons == 0


def _grown_beside_a_busy_peer(radius: float) -> tuple[Network, int, int]:
    """Output 3 (position 1) hears input 1 through hidden h; output 2 (position 0) grows a
    neuron n for its class {input 0, input 1}, which goes into h's layer (Fig. 3.a), with the
    library's local inhibition weight (1) and the given radius. Returns (net, h, n)."""
    net = small_net(
        young_cycles=0,
        theta_R_positive=1000.0,  # only the growth triggered below
        local_inhibition_weight=1.0,
        local_inhibition_radius=radius,
    )
    _two_input_class(net)
    h = combination_neuron(net, 3, [1])
    wire(net, h, 3, dendrite=dendrites_of(net, 3)[0])
    _drive(net)
    net.neurons.reward_potential[2] = 2000.0
    net.step(torch.ones(2), 0.0)
    (n,) = [r for r in _hidden(net) if r != h]
    assert int(net.neurons.layer[n]) == int(net.neurons.layer[h])
    return net, h, n


def test_a_new_neuron_beside_a_busy_peer_is_silenced_and_loses_its_joining_axon() -> None:
    """With the web over the whole layer, a peer that fires every cycle cancels the new
    neuron's whole dendrite input (1 − 1 = 0): it never fires, its φ_i stays at the
    silent end, and Eq. 7 weakens its joining axon under the very reward that grew it until
    the prune removes it, and the neuron with it (no output left)."""
    net, h, n = _grown_beside_a_busy_peer(radius=1.0)
    assert axons_between(net, h, n) and axons_between(net, n, h)
    uid = int(net.neurons.uid[n])
    fired = 0
    for _ in range(30):
        net.step(torch.ones(2), 1.0)
        alive = net.neurons.alive_rows()
        if uid not in net.neurons.uid[alive].tolist():
            break
        fired += int(net.neurons.spike[n])
    assert fired == 0
    assert uid not in net.neurons.uid[net.neurons.alive_rows()].tolist()
    removed = [e for e in net.events if e.kind == "axon_removed" and e.uids[1] == uid]
    assert [e.reason for e in removed][0] == "weak_weight"  # the joining axon, pruned first
    assert net.events.count("neuron_removed", "no_output") == 1
    check_invariants(net)


def test_a_local_inhibition_radius_keeps_the_web_to_neighbours_and_the_new_neuron_lives() -> None:
    """``local_inhibition_radius`` limits the web to neurons of the layer within that
    distance of the new neuron's relative position (Sect. 5: "limited to certain areas
    within a layer"): n (near position 0) and h (near 1) are not joined, so n fires with
    its combination and its joining axon is strengthened, not pruned."""
    net, h, n = _grown_beside_a_busy_peer(radius=0.5)
    assert axons_between(net, h, n) == [] and axons_between(net, n, h) == []
    (join,) = axons_between(net, n, 2)
    fired = 0
    for _ in range(30):
        net.step(torch.ones(2), 1.0)
        fired += int(net.neurons.spike[n])
    assert fired >= 25 and bool(net.axons.alive[join])
    assert float(net.axons.weight[join]) > net.config.new_connection_weight
    check_invariants(net)


def test_a_local_inhibition_radius_joins_the_new_neuron_to_its_near_peers_only() -> None:
    net, h, n = _grown_beside_a_busy_peer(radius=0.5)
    near = combination_neuron(net, 2, [0])  # made for output 2 too: near position 0
    assert int(net.neurons.layer[near]) == int(net.neurons.layer[n])
    for a, b in ((near, n), (n, near)):
        (ax,) = axons_between(net, a, b)
        assert bool(net.axons.local[ax]) and float(net.axons.weight[ax]) == 1.0
    assert axons_between(net, near, h) == [] and axons_between(net, h, near) == []
    check_invariants(net)


def test_a_combination_already_stored_grows_no_new_neuron_and_is_connected_once() -> None:
    net = small_net(young_cycles=0)
    den2 = _two_input_class(net)
    den3 = dendrites_of(net, 3)[0]
    wire(net, 0, 3, dendrite=den3)  # output 1's class holds the same two inputs
    _drive(net)
    net.neurons.reward_potential[2] = 10.0
    net.step(torch.ones(2), 0.0)
    (h,) = _hidden(net)
    axons = net.axons.num_alive
    # the same evaluation again: stored, already connected -> nothing changes
    net.neurons.reward_potential[2] = 10.0
    net.step(torch.ones(2), 0.0)
    assert _hidden(net) == [h] and net.axons.num_alive == axons
    # output 1 evaluates the same combination: connect the stored neuron, grow none
    net.neurons.reward_potential[3] = 10.0
    net.step(torch.ones(2), 0.0)
    assert _hidden(net) == [h] and net.events.count("neuron_created") == 1
    (join,) = axons_between(net, h, 3)
    assert int(net.axons.target_dendrite[join]) == den3 and bool(net.axons.joins[join])
    assert len(axons_between(net, h, 2)) == 1 and den2 != den3
    check_invariants(net)


def test_repeated_positive_growth_does_not_chain_copies_of_copies() -> None:
    """The joining axon feeds the evaluated dendrite next to the axons it copied; evaluating
    again must not store "copies + new neuron" as another combination (see docs/model.md)."""
    net = small_net(young_cycles=0, eta_a=0.0, eta_d=0.0)
    _two_input_class(net)
    _drive(net)
    for _ in range(20):
        net.neurons.reward_potential[2] = 10.0
        net.step(torch.ones(2), 0.0)
    assert len(_hidden(net)) == 1 and net.summary().layers == 3


def test_size_ceiling_stops_growth_logs_once_and_the_run_goes_on() -> None:
    net = small_net(young_cycles=0, max_neurons=4)
    _two_input_class(net)
    _drive(net)
    for _ in range(3):
        net.neurons.reward_potential[2] = 10.0
        net.step(torch.ones(2), 0.0)
    assert _hidden(net) == []
    (ceiling,) = [e for e in net.events if e.kind == "ceiling_reached"]
    assert "max_neurons=4" in ceiling.reason
    run(net, [1.0, 0.5], 0.3, 100)
    assert net.cycle == 123 and net.events.count("ceiling_reached") == 1
    check_invariants(net)


def test_event_log_is_bounded_counts_every_event_and_changes_nothing_else() -> None:
    """max_events keeps the first events, counts the rest (memory bounded in long runs of
    structural churn); the network evolves exactly as with an unbounded log."""
    cfg = dict(class_axon_rate=0.2, young_cycles=0, theta_R_positive=2.0, theta_R_negative=2.0)
    nets = [Network.initial(NetworkConfig(max_events=m, **cfg), seed=3) for m in (10**9, 25)]
    gen = torch.Generator().manual_seed(1)
    for _ in range(400):
        x, r = torch.rand(12, generator=gen), float(torch.rand((), generator=gen)) * 2 - 1
        for net in nets:
            net.step(x, r)
    full, bounded = nets
    assert full.events.total > 60 and full.events.dropped == 0
    assert len(bounded.events) == 25 and bounded.events.total == full.events.total
    assert [e for e in bounded.events] == [e for e in full.events][:25]
    for kind in ("axon_created", "axon_removed", "dendrite_created", "neuron_created"):
        assert bounded.events.count(kind) == full.events.count(kind)
    assert to_dict(full.config) != to_dict(bounded.config)
    for name in ("weight", "source", "alive"):
        assert torch.equal(getattr(full.axons, name), getattr(bounded.axons, name))
    back = from_bytes(to_bytes(bounded))
    assert back.events.total == bounded.events.total and len(back.events) == 25
    assert back.events.count("axon_removed") == bounded.events.count("axon_removed")
    check_invariants(bounded)


def test_occasional_class_axons_join_existing_classes_only() -> None:
    net = Network.initial(NetworkConfig(class_axon_rate=0.2, young_cycles=0), seed=5)
    gen = torch.Generator().manual_seed(0)
    for _ in range(300):
        net.step(torch.rand(12, generator=gen), 0.0)
    at, dt = net.axons, net.dendrites
    added = [e for e in net.events if e.reason == "class_axon"]
    assert len(added) >= 10
    for e in added:
        row = int(at.rows_of_uids(torch.tensor([e.uids[0]])))
        if row < 0:
            continue  # pruned since
        den = int(at.target_dendrite[row])
        assert not bool(dt.combination[den])
        sources = [int(at.source[a]) for a in axons_into(net, den)]
        assert len(sources) == len(set(sources))  # never a second axon from the same neuron
    check_invariants(net)


# ---------------------------------------------------------------------- optional deviations
def _two_classes(**changes) -> Network:
    """Six inputs, outputs 6 and 7 with one class dendrite each (fed by inputs 0 and 1)."""
    net = small_net(n_inputs=6, class_axons_where_punished=True, **changes)
    wire(net, 0, 6)
    wire(net, 1, 7)
    return net


def _class_axon_targets(net: Network, tries: int) -> list[int]:
    targets = []
    for _ in range(tries):
        before = net.axons.n
        if growth.add_class_axon(net):
            targets.append(int(net.axons.target_neuron[before]))
    return targets


def test_class_axons_where_punished_join_only_punished_classes_while_reward_is_earned() -> None:
    """class_axons_where_punished: with a running mean reward >= 0 only the class of the
    neuron with R_j < 0 (output 6) gets new members; the rewarded one (7) is left alone."""
    net = _two_classes()
    net.neurons.reward_potential[6] = -1.0
    net.neurons.reward_potential[7] = 3.0
    net.reward_mean = 0.2
    assert _class_axon_targets(net, 5) == [6] * 5  # inputs 1-5 join it, then it is full
    assert not growth.add_class_axon(net)
    check_invariants(net)


def test_class_axons_where_punished_join_any_class_while_the_reward_mean_is_negative() -> None:
    net = _two_classes()
    net.neurons.reward_potential[6] = 3.0
    net.neurons.reward_potential[7] = 3.0
    net.reward_mean = 0.2
    assert not growth.add_class_axon(net)  # nobody punished, reward earned: no new member
    net.reward_mean = -0.01
    assert set(_class_axon_targets(net, 40)) == {6, 7}
    check_invariants(net)


def _one_class(n_inputs: int, **changes) -> Network:
    """``n_inputs`` inputs; output row ``n_inputs`` (relative position 0) has one class dendrite
    fed by input 0; any class may take new members."""
    net = small_net(n_inputs=n_inputs, **changes)
    wire(net, 0, n_inputs)
    return net


@pytest.mark.parametrize(
    ("cycle", "low", "high"),
    [(0, 200, 200), (round(1000 * math.log(2)), 75, 125), (10_000, 0, 0)],
)
def test_annealed_class_axons_are_made_with_probability_e_to_the_minus_t_over_t(
    cycle: int, low: int, high: int
) -> None:
    """class_axon_anneal_cycles = T: a due class axon is made with probability e^(−t/T):
    always at t = 0, about half the time at t = T·ln 2, (almost) never at t = 10 T."""
    net = _one_class(300, class_axon_anneal_cycles=1000.0)
    net.cycle = cycle
    made = len(_class_axon_targets(net, 200))
    assert low <= made <= high
    check_invariants(net)


def test_class_axons_are_made_at_every_try_without_annealing() -> None:
    net = _one_class(300)
    net.cycle = 10_000
    assert len(_class_axon_targets(net, 200)) == 200


def _class_axon_source_positions(prefers_position: bool) -> np.ndarray:
    net = _one_class(101, class_axon_prefers_position=prefers_position)
    before = net.axons.n
    assert len(_class_axon_targets(net, 30)) == 30
    sources = net.axons.source[before : net.axons.n]
    return net.neurons.position[sources].numpy()


def test_class_axon_sources_prefer_the_owners_relative_position_unless_switched_off() -> None:
    """The owner sits at relative position 0 among 101 inputs spread over [0, 1]: with the
    preference (position_spread 0.15) the new members come from near it, without it from
    anywhere (uniformly, mean position ~0.5)."""
    near = _class_axon_source_positions(True)
    anywhere = _class_axon_source_positions(False)
    assert near.mean() < 0.25
    assert 0.35 < anywhere.mean() < 0.65
    assert (near > 0.5).mean() < 0.2 < 0.3 < (anywhere > 0.5).mean()


def test_the_running_mean_reward_follows_its_ema_only_when_the_rule_is_on() -> None:
    net = _two_classes(class_axon_reward_decay=0.9)
    mean = 0.0
    for reward in (0.5, -1.0, 0.25):
        net.step(torch.zeros(6), reward)
        mean = 0.9 * mean + (1.0 - 0.9) * reward
        assert net.reward_mean == mean
    off = small_net(n_inputs=6)
    off.step(torch.zeros(6), 0.5)
    assert off.reward_mean == 0.0


@pytest.mark.parametrize("for_growth", [False, True])
def test_reward_baseline_learns_from_reward_minus_its_running_mean(for_growth: bool) -> None:
    """reward_baseline_decay = d: Eqs. 7-9 see r - b with b ← d b + (1 - d) r; Eq. 10 sees
    the raw reward unless baseline_for_growth."""
    net = small_net(reward_baseline_decay=0.9, baseline_for_growth=for_growth)
    wire(net, 0, 2)
    wire(net, 1, 3)
    baseline, potential = 0.0, 0.0
    for _ in range(5):
        net.step(torch.tensor([1.0, 0.0]), 0.5)
        learned = 0.5 - baseline  # what Eqs. 7-9 use in this cycle
        baseline = 0.9 * baseline + 0.1 * 0.5
        phi = float(net.neurons.activity[2])
        potential = 0.99 * potential + phi * (learned if for_growth else 0.5)
        assert float(net.neurons.reward[2]) == pytest.approx(learned, abs=1e-6)
        assert net.reward_baseline == pytest.approx(baseline)
        assert float(net.neurons.reward_potential[2]) == pytest.approx(potential, abs=1e-5)
    assert phi > 0  # the output did fire, so R really moved


def test_without_baseline_the_raw_reward_is_learned_from() -> None:
    net = small_net()
    wire(net, 0, 2)
    wire(net, 1, 3)
    for _ in range(5):
        net.step(torch.tensor([1.0, 0.0]), 0.5)
        assert float(net.neurons.reward[2]) == 0.5 and net.reward_baseline == 0.0


def test_delayed_punishment_weakens_an_axon_whose_input_fell_silent_before_the_collision():
    """punishment_trace_decay = λ_p: an input that drove its neuron during the approach and
    fell silent just before the −1 (φ_i < 0 at the collision) is strengthened by Eq. 7 alone
    (ρ < 0, φ_i < 0) but weakened with the trace, which remembers the approach."""

    def approach(**changes) -> tuple[float, float]:
        net = small_net(prune_threshold=0.0, theta_R_negative=1e9, **changes)
        _, ax = wire(net, 0, 2, weight=0.6)
        wire(net, 1, 3)
        run(net, [1.0, 0.0], 0.0, 20)  # the approach: output 0 fires, ρ = 0 learns nothing
        run(net, [0.0, 0.0], 0.0, 12)  # input 0 falls silent, φ_i drops below the pivot
        before = float(net.axons.weight[ax])
        net.step(torch.tensor([0.0, 0.0]), -1.0)  # the collision
        return before, float(net.axons.weight[ax])

    before, after = approach()
    assert before == pytest.approx(0.6) and after > before
    before, after = approach(punishment_trace_decay=0.95, punishment_trace_gain=1.0)
    assert before == pytest.approx(0.6) and after < before - 0.05


def test_delayed_punishment_is_the_trace_times_the_gain_and_only_at_strong_punishment():
    """Δw = η · ρ_j · g_p · e with e ← λ_p · e + φ_i · φ_j (computed here by hand from the
    traces), applied only when the reward is ≤ punishment_level; other cycles are Eq. 7's."""
    lam, gain = 0.9, 2.0
    net = small_net(
        punishment_trace_decay=lam, punishment_trace_gain=gain, punishment_level=-0.5,
        prune_threshold=0.0, theta_R_negative=1e9, theta_R_positive=1e9,
    )  # fmt: skip
    _, ax = wire(net, 0, 2, weight=0.6)
    wire(net, 1, 3)
    e = 0.0
    pivot = net.config.activity_pivot
    rewards = [0.3, 0.0, -0.2, -1.0, 0.4, -0.6, 0.0]
    for reward in rewards:
        w0 = float(net.axons.weight[ax])
        net.step(torch.tensor([0.7, 0.0]), reward)
        trace_i, phi_j = float(net.neurons.activity[0]), float(net.neurons.activity[2])
        phi_i = trace_i / pivot - 1 if trace_i < pivot else (trace_i - pivot) / (1 - pivot)
        e = lam * e + phi_i * phi_j
        product = gain * e if reward <= -0.5 else phi_i * phi_j
        expected = min(1.0, max(0.0, w0 + net.config.eta_a * reward * product))
        assert float(net.axons.weight[ax]) == pytest.approx(expected, abs=1e-6)
        assert float(net.axons.eligibility[ax]) == pytest.approx(e, abs=1e-6)


def test_without_delayed_punishment_the_trace_stays_zero_and_changes_nothing() -> None:
    net = small_net()
    _, ax = wire(net, 0, 2)
    wire(net, 1, 3)
    run(net, [1.0, 0.0], -1.0, 20)
    assert not net.axons.eligibility.any() and not net.dendrites.eligibility.any()


def test_exploration_noise_makes_a_silent_network_fire_reproducibly() -> None:
    def spikes(std: float, seed: int) -> torch.Tensor:
        net = small_net(seed=seed, neuron_noise_std=std)
        wire(net, 0, 2)
        wire(net, 1, 3)
        return torch.stack([net.step(torch.zeros(2), 0.0).clone() for _ in range(200)])

    assert spikes(0.0, 0).sum() == 0  # no input, no noise: silence
    noisy = spikes(0.5, 0)
    assert noisy.sum() >= 10 and noisy[:, 0].sum() > 0 and noisy[:, 1].sum() > 0
    assert torch.equal(noisy, spikes(0.5, 0)) and not torch.equal(noisy, spikes(0.5, 1))


# ---------------------------------------------------------------------- properties
_GROWTHY = st.fixed_dictionaries(
    {
        "n_inputs": st.integers(2, 6),
        "n_outputs": st.integers(2, 4),
        "theta_R_positive": st.floats(0.3, 3.0),
        "theta_R_negative": st.floats(0.3, 3.0),
        "young_cycles": st.integers(0, 40),
        "class_axon_rate": st.floats(0.0, 0.2),
        "eta_a": st.floats(0.0, 0.3),
        "eta_d": st.floats(0.0, 0.3),
        "prune_threshold": st.floats(0.0, 0.2),
        "dendrite_prune_threshold": st.floats(0.0, 0.1),
        "dendrite_active_threshold": st.floats(0.0, 0.5),
        "local_inhibition": st.booleans(),
        "extra_neurons": st.integers(0, 30),
    }
)


def _live_uids(table) -> set[int]:
    return set(table.uid[table.alive_rows()].tolist())


def _logged(net: Network, created: str, removed: str, initial: set[int]) -> set[int]:
    live = set(initial)
    for e in net.events:
        if e.kind == created:
            live.add(e.uids[0])
        elif e.kind == removed:
            live.discard(e.uids[0])
    return live


def _random_run(net: Network, seed: int, cycles: int, check) -> None:
    """Held random input patterns (some inputs silent) and a reward that follows the
    outputs; ``check(net)`` every 25 cycles and at the end."""
    gen = torch.Generator().manual_seed(seed)
    n = net.config.n_inputs
    reward = 0.0
    for t in range(cycles):
        if t % 37 == 0:
            reward = float(torch.rand((), generator=gen)) * 2 - 1
            pattern = torch.rand(n, generator=gen) * (torch.rand(n, generator=gen) < 0.6)
        spikes = net.step(pattern, reward)
        assert bool(((spikes == 0) | (spikes == 1)).all())
        reward = max(-1.0, min(1.0, 0.7 * reward + 0.3 * float(spikes[0] - spikes[1])))
        if t % 25 == 0 or t == cycles - 1:
            check(net)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(params=_GROWTHY, seed=st.integers(0, 2**31 - 1), data=st.data())
def test_random_inputs_and_rewards_keep_every_invariant(params, seed, data) -> None:
    params["output_pairs"] = ((0, 1),)
    params["max_neurons"] = params["n_inputs"] + params["n_outputs"] + params.pop("extra_neurons")
    net = Network.initial(NetworkConfig(**params), seed=seed)
    seen = [_live_uids(net.neurons)]

    def check(net: Network) -> None:
        check_invariants(net)
        now = _live_uids(net.neurons)
        created = {e.uids[0] for e in net.events if e.kind == "neuron_created"}
        removed = {e.uids[0] for e in net.events if e.kind == "neuron_removed"}
        assert now - seen[0] <= created  # new ids are logged ones
        assert seen[0] - now <= removed  # existing ids survive unless logged as removed
        seen[0] = now

    _random_run(net, seed, data.draw(st.integers(100, 300), label="cycles"), check)
    for table in (net.neurons, net.dendrites, net.axons):
        assert table.n <= table.capacity
        for name in table.column_dtypes():
            assert getattr(table, name).numel() == table.capacity, name
        for name, col in table.columns().items():
            if col.is_floating_point():
                assert bool(torch.isfinite(col).all()), name
    # the event log accounts for every live row
    initial = set(range(params["n_inputs"] + params["n_outputs"]))
    assert _live_uids(net.neurons) == _logged(net, "neuron_created", "neuron_removed", initial)
    assert _live_uids(net.dendrites) == _logged(net, "dendrite_created", "dendrite_removed", set())
    assert _live_uids(net.axons) == _logged(net, "axon_created", "axon_removed", set())
    event(f"grew={net.events.count('neuron_created') > 0}")
    event(f"pruned={net.events.count('axon_removed', 'weak_weight') > 0}")
    event(f"ceiling={net.events.count('ceiling_reached') > 0}")
    s = net.summary()
    assert s.neurons == net.neurons.num_alive and s.excitatory_dendrites == net.dendrites.num_alive
    data = to_bytes(net)  # whatever state the run reached, it checkpoints bit-exactly
    assert to_bytes(from_bytes(data)) == data
    assert s.excitatory_axons + s.inhibitory_axons == net.axons.num_alive


def test_the_property_inputs_do_grow_prune_and_reach_the_ceiling() -> None:
    """Guard for the property test above: its inputs and parameter range exercise growth,
    pruning and the ceiling (so its invariants are checked on networks that changed)."""
    cfg = NetworkConfig(
        n_inputs=4,
        n_outputs=2,
        output_pairs=((0, 1),),
        theta_R_positive=0.5,
        theta_R_negative=0.5,
        young_cycles=5,
        class_axon_rate=0.1,
        eta_a=0.2,
        eta_d=0.2,
        prune_threshold=0.1,
        max_neurons=10,
    )
    net = Network.initial(cfg, seed=3)
    _random_run(net, 3, 300, check_invariants)
    assert net.events.count("neuron_created") >= 5
    assert net.events.count("neuron_removed") >= 3
    assert net.events.count("axon_removed", "weak_weight") >= 5
    assert net.events.count("ceiling_reached") == 1


# ---------------------------------------------------------------------- compiled topology
@pytest.mark.parametrize(
    "changes",
    [
        {},
        {"local_inhibition": False},
        {"theta_R_positive": 0.5, "theta_R_negative": 3.0, "max_neurons": 40},
    ],
)
def test_compiled_reward_gain_and_equal_shares_are_the_torch_equations_bit_for_bit(
    changes, monkeypatch
) -> None:
    """compile_topology computes Eq. 6's gain and the equal shares in numpy float32: at every
    compile of growing runs they have the bits of dynamics.backpropagate_reward (layer by layer, as
    the docs describe) and of dynamics.equal_shares on the compiled edges and owners."""
    import growsnn_torch.dynamics as eq

    def bits(x: torch.Tensor) -> torch.Tensor:
        return x.view(torch.int32)  # tells -0.0 from 0.0, unlike torch.equal

    original = network.compile_topology
    checked = []

    def compile_and_check(neurons, dendrites, axons, config):
        topo = original(neurons, dendrites, axons, config)
        gain = torch.zeros(neurons.n)
        gain[config.n_inputs : config.n_inputs + config.n_outputs] = 1.0
        for e in topo.reward_layers:
            value, has_post = eq.backpropagate_reward(
                torch.index_select(gain, 0, torch.from_numpy(e.edge_post)),
                torch.from_numpy(e.edge_sign),
                torch.from_numpy(e.edge_source_local),
                e.sources.size,
            )
            assert bool(has_post.all())  # every source has an edge: the count is never 0
            gain.index_copy_(0, torch.from_numpy(e.sources), value)
        assert torch.equal(bits(topo.reward_gain), bits(gain))
        assert torch.equal(bits(topo.reward_gain_non_input), bits(gain[topo.non_input_neurons]))
        shares = eq.equal_shares(topo.dendrite_owner, topo.owner_count)
        assert torch.equal(bits(topo.dendrite_equal_share), bits(shares))
        checked.append(len(topo.reward_layers))
        return topo

    monkeypatch.setattr(network, "compile_topology", compile_and_check)
    for seed in (0, 1):
        base = {"theta_R_positive": 1.0, "theta_R_negative": 1.0, "class_axon_rate": 0.05}
        cfg = NetworkConfig(young_cycles=20, **(base | changes))
        net = Network.initial(cfg, seed=seed)
        gen = torch.Generator().manual_seed(seed)
        for _ in range(600):
            net.step(torch.rand(12, generator=gen), float(torch.rand((), generator=gen)) * 2 - 1)
    assert len(checked) >= 20 and max(checked) >= 2  # recompiled often, with hidden layers


# ---------------------------------------------------------------------- determinism
def _trajectory(seed: int, input_seed: int = 7, cycles: int = 500, compile_at_once: bool = False):
    """500 growing cycles: the spikes, the network and the number of steps that left the
    topology to be compiled by the next one; with ``compile_at_once`` it is compiled right
    after each step (as before the compile moved to the start of the next cycle)."""
    cfg = NetworkConfig(
        theta_R_positive=1.0, theta_R_negative=1.0, young_cycles=20, class_axon_rate=0.05
    )
    net = Network.initial(cfg, seed=seed)
    gen = torch.Generator().manual_seed(input_seed)
    spikes, reward, deferred = [], 0.0, 0
    for _ in range(cycles):
        s = net.step(torch.rand(12, generator=gen), reward).clone()
        spikes.append(s)
        reward = float((s[0] + s[2] - s[1] - s[3]).clamp(-1, 1)) * 0.5
        deferred += net.topology_is_stale
        if compile_at_once:
            net.topology()
    return torch.stack(spikes), net, deferred


def _assert_same_run(s1, n1, s2, n2) -> None:
    assert torch.equal(s1, s2)
    for name in ("neurons", "dendrites", "axons"):
        c1, c2 = getattr(n1, name).columns(), getattr(n2, name).columns()
        assert c1.keys() == c2.keys()
        for col in c1:
            assert torch.equal(c1[col], c2[col]), (name, col)
    assert n1.events.to_records() == n2.events.to_records()


def test_same_seed_gives_identical_spikes_tables_and_events() -> None:
    s1, n1, _ = _trajectory(11)
    s2, n2, _ = _trajectory(11)
    _assert_same_run(s1, n1, s2, n2)
    assert len(n1.events) > 20 and n1.events.count("neuron_created") >= 1


def test_compiling_at_the_next_step_gives_the_same_run_as_compiling_at_once() -> None:
    # a structural change leaves the topology to the next step (the slowest cycles ~30 %
    # shorter); compiled right away instead, the run must be the same
    s1, n1, deferred = _trajectory(11)
    s2, n2, _ = _trajectory(11, compile_at_once=True)
    assert deferred >= 10
    _assert_same_run(s1, n1, s2, n2)


def test_the_topology_is_stale_exactly_when_the_event_log_changed_since_the_compile() -> None:
    net = small_net()
    assert net.topology_is_stale  # never compiled
    run(net, [0.0, 0.0], 0.0, 1)
    assert not net.topology_is_stale  # the first step compiled (and connected the outputs)
    before = net.topology()
    run(net, [0.0, 0.0], 0.0, 3)  # nothing fires: no structural change
    assert not net.topology_is_stale and net.topology() is before
    events = net.events.total
    wire(net, 0, 2)  # a hand edit records its events
    assert net.events.total > events and net.topology_is_stale
    run(net, [0.0, 0.0], 0.0, 1)
    assert not net.topology_is_stale and net.topology() is not before


_WARM_UP_RUN = """
import hashlib, sys, torch
import growsnn_torch
from growsnn_torch import Network, NetworkConfig
cfg = NetworkConfig(
    theta_R_positive=1.0, theta_R_negative=1.0, young_cycles=20, class_axon_rate=0.05
)
if sys.argv[1] == "warm":
    growsnn_torch.warm_up(cfg)
net = Network.initial(cfg, seed=3)
gen = torch.Generator().manual_seed(5)
h = hashlib.sha256()
for _ in range(400):
    reward = float(torch.rand((), generator=gen)) * 2 - 1
    h.update(net.step(torch.rand(12, generator=gen), reward).numpy().tobytes())
for table in (net.neurons, net.dendrites, net.axons):
    for name, column in sorted(table.columns().items()):
        h.update(name.encode() + column.numpy().tobytes())
h.update(repr(net.events.to_records()).encode())
print(h.hexdigest(), net.events.count("axon_created"), net.events.count("neuron_created"))
"""


def test_results_do_not_depend_on_whether_the_warm_up_ran() -> None:
    """The same run in a fresh process without and with growsnn_torch.warm_up first (the
    first network of a process used to warm up as a side effect of its constructor)."""
    cold, warm = (
        subprocess.run(
            [sys.executable, "-c", _WARM_UP_RUN, mode],
            capture_output=True,
            text=True,
            check=True,
            timeout=300,
        ).stdout
        for mode in ("cold", "warm")
    )
    assert cold == warm
    _, axons, neurons = cold.split()
    assert int(axons) > 20 and int(neurons) > 0  # the run grew


def test_the_warm_up_leaves_the_global_random_states_alone() -> None:
    # (the runner seeds these globals: a warm-up that drew from them would shift a run)
    numpy_state = np.random.get_state()[1].copy()  # noqa: NPY002
    torch_state, python_state = torch.get_rng_state(), random.getstate()
    network.warm_up(NetworkConfig(neuron_noise_std=0.1))
    assert torch.equal(torch.get_rng_state(), torch_state) and random.getstate() == python_state
    assert np.array_equal(np.random.get_state()[1], numpy_state)  # noqa: NPY002


def test_different_seeds_give_different_networks() -> None:
    s1, n1, _ = _trajectory(11)
    s2, n2, _ = _trajectory(12)
    assert not torch.equal(s1, s2)
    assert n1.events.to_records() != n2.events.to_records()


# ---------------------------------------------------------------------- configuration
def test_config_round_trips_through_plain_data() -> None:
    cfg = NetworkConfig(eta_a=0.1, output_pairs=((1, 0), (2, 3)), local_inhibition=False)
    assert from_dict(to_dict(cfg)) == cfg
    assert cfg.replace(eta_d=0.2).eta_d == 0.2 and cfg.replace(eta_d=0.2).eta_a == 0.1
    assert from_dict({"n_inputs": 12.0}).n_inputs == 12  # JSON numbers


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"eta": 0.1}, r"unknown network config key 'eta'"),
        ({"eta_a": "0.1"}, r"eta_a='0.1': expected a number"),
        ({"n_inputs": 2.5}, r"n_inputs=2.5: expected an integer"),
        ({"n_inputs": True}, r"n_inputs=True: expected an integer"),
        ({"local_inhibition": 1}, r"local_inhibition=1: expected true or false"),
        ({"class_axons_where_punished": "yes"}, r"class_axons_where_punished='yes': expected true"),
        ({"class_axon_reward_decay": 1.0}, r"class_axon_reward_decay=1.0: expected a value in"),
        ({"output_pairs": [[0]]}, r"output_pairs=.*expected a list of \[int, int\] pairs"),
        ({"output_pairs": "01"}, r"output_pairs=.*expected a list of \[int, int\] pairs"),
        ({"eta_a": -0.1}, r"eta_a=-0.1: expected a value in \[0.0, 1.0\]"),
        ({"potential_decay": 1.5}, r"potential_decay=1.5: expected a value in"),
        ({"theta_R_positive": 0.0}, r"theta_R_positive=0.0: expected a value in"),
        ({"dendrite_steepness": math.nan}, r"dendrite_steepness=nan"),
        ({"young_cycles": -1}, r"young_cycles=-1: expected a non-negative integer"),
        ({"max_neurons": 10}, r"max_neurons=10: expected at least n_inputs \+ n_outputs = 16"),
        ({"n_outputs": 0}, r"n_outputs=0: expected at least one of each"),
        ({"output_pairs": [[0, 4]]}, r"output_pairs entry \(0, 4\): expected two different"),
        ({"output_pairs": [[1, 1]]}, r"output_pairs entry \(1, 1\)"),
        ({"n_outputs": 2}, r"output_pairs entry \(2, 3\)"),  # default pairs need 4 outputs
        ({"output_positions": [0.0, 1.0]}, r"output_positions=\(0.0, 1.0\): expected null or 4"),
        ({"output_positions": [0, 0.5, 1, 1.5]}, r"output_positions=.*numbers in \[0, 1\]"),
        ({"input_positions": "left"}, r"input_positions='left': expected null or a list"),
        ({"input_positions": [True] * 12}, r"input_positions=.*expected null or a list"),
        ({"output_positions": [math.nan, 0, 0, 0]}, r"output_positions=\(nan"),
    ],
)
def test_config_refuses_bad_keys_and_values_with_a_one_line_message(data, message) -> None:
    with pytest.raises(ConfigError, match=message) as info:
        from_dict(data)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("eta_a", "0.1"),
        ("n_inputs", 2.5),
        ("local_inhibition", "yes"),
        ("output_pairs", ((0, 1.5),)),
        ("output_pairs", ((0,),)),
        ("max_axons", -5),
    ],
)
def test_config_constructor_refuses_mistyped_values_naming_the_field(field, value) -> None:
    with pytest.raises(ConfigError, match=field if field != "output_pairs" else "output_pairs"):
        NetworkConfig(**{field: value})


def test_config_stores_integers_given_for_float_keys_as_floats() -> None:
    cfg = NetworkConfig(eta_a=1, prune_threshold=0, theta_R_positive=4)
    assert [type(v) for v in (cfg.eta_a, cfg.prune_threshold, cfg.theta_R_positive)] == [float] * 3
    same = NetworkConfig(eta_a=1.0, prune_threshold=0.0, theta_R_positive=4.0)
    assert type(cfg.n_inputs) is int and cfg == same
    assert to_dict(cfg) == to_dict(from_dict(to_dict(cfg)))


def test_config_is_frozen() -> None:
    cfg = NetworkConfig()
    with pytest.raises(AttributeError):
        cfg.eta_a = 0.2  # type: ignore[misc]


# ---------------------------------------------------------------------- reconfigure
def _grown(seed: int = 0, cycles: int = 1500) -> Network:
    """A network grown from random inputs and rewards (low θ_R, occasional class axons)."""
    net = Network.initial(NetworkConfig(theta_R_positive=2.0, theta_R_negative=2.0), seed=seed)
    gen = torch.Generator().manual_seed(seed + 1)
    for _ in range(cycles):
        net.step(torch.rand(net.config.n_inputs, generator=gen), float(torch.rand(()) * 2 - 1))
    return net


def _tables(net: Network) -> dict[str, torch.Tensor]:
    return {
        f"{name}.{col}": values.clone()
        for name, table in (("n", net.neurons), ("d", net.dendrites), ("a", net.axons))
        for col, values in table.columns().items()
        if col in ("uid", "alive", "layer", "owner", "source", "target_dendrite", "weight")
    }


def test_reconfigured_with_adaptation_off_a_grown_network_keeps_every_weight() -> None:
    from reproduce.baselines import frozen  # every adaptation of Sects. 4-5 off

    net = _grown()
    assert net.summary().hidden_neurons > 0 and net.config.class_axon_rate > 0
    net.next_class_axon_cycle = net.cycle + 5  # due under the old schedule
    before, events = _tables(net), net.events.total
    net.reconfigure(frozen(net.config))
    assert net.next_class_axon_cycle > net.cycle + 10**15  # never, at rate 0
    gen = torch.Generator().manual_seed(7)
    spikes = 0.0
    for _ in range(500):
        reward = float(torch.rand((), generator=gen)) - 0.5
        out = net.step(torch.rand(net.config.n_inputs, generator=gen), reward)
        spikes += float(out.sum())
    assert spikes > 0  # it still runs Eqs. 2-5
    assert net.events.total == events
    after = _tables(net)
    assert before.keys() == after.keys()
    for key, value in before.items():
        assert torch.equal(value, after[key]), key


def test_reconfigured_with_an_equal_config_a_network_runs_on_bit_for_bit() -> None:
    a = _grown(seed=3, cycles=400)
    b = from_bytes(to_bytes(a))
    b.reconfigure(NetworkConfig.replace(b.config))  # equal, not the same object
    gen_a, gen_b = torch.Generator().manual_seed(1), torch.Generator().manual_seed(1)
    for _ in range(300):
        a.step(torch.rand(12, generator=gen_a), 0.3)
        b.step(torch.rand(12, generator=gen_b), 0.3)
    assert to_bytes(a) == to_bytes(b)


def test_reconfigure_refuses_another_structure_in_one_line() -> None:
    net = Network.initial(NetworkConfig())
    with pytest.raises(ValueError, match=r"^config.output_pairs=\(\(0, 2\), \(1, 3\)\): the net"):
        net.reconfigure(NetworkConfig(output_pairs=((0, 2), (1, 3))))
    assert net.config == NetworkConfig()
