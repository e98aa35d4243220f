"""Each equation of dynamics.py (paper Eqs. 2-10) against values worked out by hand.

Every expected number in this file is computed in the comment beside it, not by calling the
function under test in another way. The hand-wired networks come from ``netkit.small_net``,
whose constants (``netkit.MECH``: θ_d = .25, φ decay .8, η_a = .05, local inhibition .5, ...)
are the ones these computations assume, whatever the library's defaults are.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from netkit import axons_between, combination_neuron, dendrites_of, run, small_net, wire

from growsnn_torch import Network, NetworkConfig, cycle, edit
from growsnn_torch import dynamics as eq

T = torch.tensor


def close(actual: torch.Tensor, expected: list[float], tol: float = 1e-6) -> None:
    assert actual.shape == (len(expected),), (actual.shape, expected)
    assert torch.allclose(actual, T(expected, dtype=actual.dtype), atol=tol), (actual, expected)


def sig(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x))


# ------------------------------------------------------------------------- Eq. 2
def test_eq2_dendrite_input_sums_weights_of_fired_axons_per_dendrite() -> None:
    # axons: (spike, weight, dendrite) = (1, .5, 0) (0, .9, 0) (1, .25, 1) (1, .125, 1) (1, .3, 2)
    spikes = T([1.0, 0.0, 1.0, 1.0, 1.0])
    weights = T([0.5, 0.9, 0.25, 0.125, 0.3])
    dendrite = T([0, 0, 1, 1, 2])
    # I_0 = .5 (the silent axon adds nothing), I_1 = .25 + .125, I_2 = .3, I_3 = 0 (no axon)
    close(eq.dendrite_input(eq.axon_output(spikes, weights), dendrite, 4), [0.5, 0.375, 0.3, 0.0])


def test_eq2_no_axons_gives_zero_input() -> None:
    empty = torch.zeros(0)
    close(eq.dendrite_input(empty, torch.zeros(0, dtype=torch.int64), 2), [0.0, 0.0])


# ------------------------------------------------------------------------- Eq. 3
def test_eq3_sigmoid_values_with_threshold_and_steepness() -> None:
    i_d = T([0.25, 0.35, 0.15, 0.0, 1.0])
    out = eq.dendrite_output(i_d, threshold=0.25, steepness=20.0)
    # at θ_d the output is exactly 1/2; ±0.1 off θ_d with b=20 gives sigmoid(±2)
    close(out, [0.5, sig(2.0), sig(-2.0), sig(-5.0), sig(15.0)])
    assert abs(float(out[1]) - 0.8807970779778823) < 1e-6


def test_eq3_steepness_b_sets_the_abruptness() -> None:
    i_d = T([0.3])
    soft = eq.dendrite_output(i_d, threshold=0.25, steepness=2.0)  # sigmoid(0.1)
    hard = eq.dendrite_output(i_d, threshold=0.25, steepness=200.0)  # sigmoid(10)
    close(soft, [sig(0.1)])
    close(hard, [sig(10.0)])
    assert float(hard) > 0.9999 and float(soft) < 0.53


# ------------------------------------------------------------------------- Eq. 4
def test_eq4_weighted_dendrites_minus_inhibitory_axons() -> None:
    # neuron 0: dendrites (O_d .8, w .25) and (O_d .4, w .75); inhibitory axon (1, .5)
    # neuron 1: dendrite (O_d 1, w 1); inhibitory axons (0, .9) silent and (1, .2)
    # neuron 2: nothing
    o_d = T([0.8, 0.4, 1.0])
    w_d = T([0.25, 0.75, 1.0])
    owner = T([0, 0, 1])
    inh_spike = T([1.0, 0.0, 1.0])
    inh_w = T([0.5, 0.9, 0.2])
    inh_target = T([0, 1, 1])
    out = eq.neuron_input(o_d, w_d, owner, eq.axon_output(inh_spike, inh_w), inh_target, 3)
    # I_0 = .8*.25 + .4*.75 - .5 = .2 + .3 - .5 = 0 ; I_1 = 1 - .2 = .8 ; I_2 = 0
    close(out, [0.0, 0.8, 0.0])
    # the same sum as one index_add over the signed terms [O_d·w_d | O_a-·(−w_a-)]
    terms = torch.cat([cycle.dendrite_term(o_d, w_d), eq.axon_output(inh_spike, -inh_w)])
    signed = cycle.signed_neuron_input(terms, torch.cat([owner, inh_target]), out=torch.zeros(3))
    close(signed, [0.0, 0.8, 0.0])


def test_eq4_as_one_signed_sum_gives_the_same_bits() -> None:
    g = torch.Generator().manual_seed(0)
    o_d, w_d = torch.rand(50, generator=g), torch.rand(50, generator=g)
    inh_spike = (torch.rand(30, generator=g) < 0.5).float()
    inh_w = torch.rand(30, generator=g)
    owner, inh_target = (
        torch.randint(0, 7, (50,), generator=g),
        torch.randint(0, 7, (30,), generator=g),
    )
    two_sums = eq.neuron_input(o_d, w_d, owner, eq.axon_output(inh_spike, inh_w), inh_target, 7)
    terms = torch.cat([cycle.dendrite_term(o_d, w_d), eq.axon_output(inh_spike, -inh_w)])
    one_sum = cycle.signed_neuron_input(terms, torch.cat([owner, inh_target]), out=torch.zeros(7))
    assert torch.equal(one_sum, two_sums)


# ------------------------------------------------------------------------- Eq. 5
def test_eq5_decay_fire_at_threshold_and_reset_to_rest() -> None:
    potential = T([0.4, 0.4, 0.8, -0.2])
    neuron_in = T([0.5, 0.8, 0.1, 0.0])
    decay = T([0.5, 0.5, 1.0, 0.5])
    threshold = T([0.9, 0.9, 0.9, 0.9])
    p, s = eq.integrate_and_fire(potential, neuron_in, decay, threshold)
    # P = δP + I: .2+.5 = .7 (below θ), .2+.8 = 1.0 (fires, reset to 0),
    # .8+.1 = .9 (reaches θ exactly: fires), -.1 (decays towards rest 0)
    close(p, [0.7, 0.0, 0.0, -0.1])
    close(s, [0.0, 1.0, 1.0, 0.0])


def test_eq5_no_refractory_period_a_driven_neuron_fires_on_consecutive_cycles() -> None:
    p = torch.zeros(1)
    spikes = []
    for _ in range(5):
        p, s = eq.integrate_and_fire(p, T([1.2]), T([0.5]), T([0.9]))
        spikes.append(float(s))
    assert spikes == [1.0] * 5


def test_eq5_potential_builds_up_over_cycles_before_firing() -> None:
    # I = .5 each cycle, δ = .5, θ = .9: P = .5, .75, .875, .9375 -> fires on the 4th cycle
    p = torch.zeros(1)
    trace = []
    for _ in range(5):
        p, s = eq.integrate_and_fire(p, T([0.5]), T([0.5]), T([0.9]))
        trace.append((round(float(p), 6), float(s)))
    assert trace == [(0.5, 0.0), (0.75, 0.0), (0.875, 0.0), (0.0, 1.0), (0.5, 0.0)]


def test_input_ceiling_is_eq4_with_every_excitatory_axon_firing_and_no_inhibition() -> None:
    # neuron 0: dendrite 0 (w_d .25) with axons .1 + .05 -> I_d = .15 = θ_d, O_d = .5;
    # dendrite 1 (w_d .75) with one axon .5 -> O_d = σ(20 · .35) = σ(7).
    # neuron 1: one dendrite (w_d 1) with one axon .138 -> σ(20 · (−.012)); neuron 2: none.
    ceiling = eq.input_ceiling(
        T([0.1, 0.5, 0.05, 0.138]),
        torch.tensor([0, 1, 0, 2]),
        T([0.25, 0.75, 1.0]),
        torch.tensor([0, 0, 1]),
        3,
        0.15,
        20.0,
    )
    lone = 1.0 / (1.0 + math.exp(-20 * (0.138 - 0.15)))
    close(ceiling, [0.25 * 0.5 + 0.75 / (1.0 + math.exp(-7.0)), lone, 0.0])


def test_a_neuron_cannot_fire_when_its_input_ceiling_is_at_most_theta_times_1_minus_delta() -> None:
    firing = eq.firing_input(T([0.9, 0.9, 0.9]), T([0.5, 0.0, 1.0]))
    close(firing, [0.45, 0.9, 0.0])
    assert eq.cannot_fire(T([0.44, 0.45, 0.46]), T([0.45] * 3)).tolist() == [True, True, False]
    # the ceiling θ (1 − δ) only approaches θ: P = .45, .675, ... stays below .9
    p = torch.zeros(1)
    for _ in range(200):
        p, s = eq.integrate_and_fire(p, T([0.449]), T([0.5]), T([0.9]))
        assert float(s) == 0.0
    # just above it, the neuron fires
    fired = 0.0
    for _ in range(200):
        p, s = eq.integrate_and_fire(p, T([0.451]), T([0.5]), T([0.9]))
        fired += float(s)
    assert fired > 0


@pytest.mark.parametrize("current", [0.1, 0.3, 0.5, 0.7, 0.9, 1.0])
def test_input_neurons_fire_at_a_rate_equal_to_their_current(current: float) -> None:
    """Input neurons (δ = 1, θ = 1) keep the overshoot when they fire, so over T cycles they
    fire ⌊T·current⌋ times: the rate is the current (docs/model.md, deviations)."""
    p = torch.zeros(1)
    count = 0
    cycles = 1000
    for _ in range(cycles):
        p, s = eq.integrate_and_fire_input(p, T([current]), T([1.0]), T([1.0]))
        count += int(s)
    assert abs(count - current * cycles) <= 1


def test_input_neuron_potential_stays_bounded_for_currents_above_threshold() -> None:
    p = torch.zeros(1)
    for _ in range(100):
        p, s = eq.integrate_and_fire_input(p, T([3.0]), T([1.0]), T([1.0]))
        assert float(s) == 1.0
    assert float(p) < 1.0


def test_input_remainder_cap_is_the_same_bits_from_numpy_and_torch() -> None:
    """The slots compute the cap with numpy, the reference with torch."""
    bits = torch.randint(0, 2**31 - 1, (200_000,), generator=torch.Generator().manual_seed(5))
    theta = bits.view(torch.float32)
    theta = torch.cat([theta[torch.isfinite(theta)], T([0.0, 1.0, 0.5, 2.0, 1e-30])])
    from_torch = eq.input_remainder_cap(theta)
    from_numpy = eq.input_remainder_cap(theta.numpy())
    assert from_numpy.dtype == np.float32
    assert np.array_equal(from_numpy.view(np.int32), from_torch.numpy().view(np.int32))


def test_input_neurons_in_the_network_fire_at_the_rate_of_their_current() -> None:
    net = Network.initial(NetworkConfig(n_inputs=2, n_outputs=2, output_pairs=((0, 1),)))
    count = torch.zeros(2)
    for _ in range(1000):
        net.step(T([0.9, 0.3]), 0.0)
        count += net.neurons.spike[:2]
    assert abs(float(count[0]) - 900) <= 1 and abs(float(count[1]) - 300) <= 1


# ------------------------------------------------------------------------- φ
def test_trace_is_an_exponential_moving_average() -> None:
    act = T([0.0, 0.5, 1.0])
    # .8 a + .2 x: 0 + .2 = .2 ; .4 + 0 = .4 ; .8 + .2 = 1
    close(eq.trace(act, T([1.0, 0.0, 1.0]), 0.8), [0.2, 0.4, 1.0])


def test_presynaptic_activity_is_piecewise_linear_through_the_pivot() -> None:
    act = T([0.0, 0.05, 0.1, 0.55, 1.0])
    # below pivot .1: a/.1 - 1 -> -1, -.5 ; at the pivot 0 ; above: (a-.1)/.9 -> .5, 1
    close(eq.presynaptic_activity(act, 0.1), [-1.0, -0.5, 0.0, 0.5, 1.0])
    # a milder weakening of silent inputs (NetworkConfig.phi_i_silent): trace 0 -> -0.1
    close(eq.presynaptic_activity(act, 0.1, silent=-0.1), [-0.1, -0.05, 0.0, 0.5, 1.0])


# ------------------------------------------------------------------------- Eq. 6
def test_eq6_reward_is_mean_over_postsynaptic_neurons_with_inhibition_negated() -> None:
    # source 0 -> posts with ρ = .8 (exc), -.4 (exc), .6 (inh); source 1 -> ρ = .5 (inh);
    # source 2 -> no postsynaptic neuron
    post_reward = T([0.8, -0.4, 0.6, 0.5])
    sign = T([1.0, 1.0, -1.0, -1.0])
    source = T([0, 0, 0, 1])
    rho, has_post = eq.backpropagate_reward(post_reward, sign, source, 3)
    # ρ_0 = (.8 + -.4 - .6) / (2 + 1) = -.2/3 ; ρ_1 = -.5/1 ; ρ_2 = 0
    close(rho, [-0.2 / 3, -0.5, 0.0])
    assert has_post.tolist() == [True, True, False]


def test_eq6_counts_postsynaptic_neurons_not_axons_in_the_network() -> None:
    """Input 0 feeds output 0 through two dendrites and inhibits output 1: N_+ = N_- = 1, so
    ρ = (ρ - ρ)/2 = 0 (counting axons would give (2ρ - ρ)/3 = ρ/3)."""
    net = small_net()
    wire(net, 0, 2)
    wire(net, 0, 2)
    wire(net, 1, 3)
    edit.add_inhibitory_axon(net, 0, 3, local=False, reason="test")
    net.step(torch.zeros(2), 0.6)
    rho = net.neurons.reward
    assert float(rho[2]) == pytest.approx(0.6) and float(rho[3]) == pytest.approx(0.6)
    assert float(rho[0]) == pytest.approx(0.0, abs=1e-7)
    assert float(rho[1]) == pytest.approx(0.6)


def test_eq6_local_inhibition_carries_no_reward() -> None:
    """Two hidden neurons of one layer inhibit each other locally; each feeds one output.
    Their reward is exactly the global value: the local axons do not enter Eq. 6."""
    net = small_net()
    wire(net, 0, 2)
    wire(net, 1, 3)
    h0 = combination_neuron(net, 2, [0])
    h1 = combination_neuron(net, 3, [1])
    assert int(net.neurons.layer[h0]) == int(net.neurons.layer[h1]) == 1
    assert axons_between(net, h0, h1, inhibitory=True) and axons_between(net, h1, h0)
    wire(net, h0, 2, dendrite=dendrites_of(net, 2)[0])
    wire(net, h1, 3, dendrite=dendrites_of(net, 3)[0])
    net.step(torch.zeros(2), -0.7)
    rho = net.neurons.reward
    assert float(rho[h0]) == pytest.approx(-0.7) and float(rho[h1]) == pytest.approx(-0.7)


# ------------------------------------------------------------------------- Eq. 7
def test_eq7_sign_behaviour() -> None:
    rho = T([1.0, 1.0, -1.0, -1.0, 0.5])
    phi_i = T([0.5, -0.5, 0.5, -0.5, 1.0])
    phi_j = T([0.8, 0.8, 0.8, 0.8, 0.0])
    d = eq.excitatory_axon_change(0.1, rho, phi_i, phi_j)
    # η ρ φ_i φ_j: .1*1*.5*.8 = .04 (strengthen); inactive pre: -.04 (weaken);
    # negative reward reverses both; inactive post (φ_j = 0): no change
    close(d, [0.04, -0.04, -0.04, 0.04, 0.0])


# ------------------------------------------------------------------------- Eq. 8
def test_eq8_change_then_normalisation_to_one_per_neuron() -> None:
    w = T([0.5, 0.5, 1.0])
    owner = T([0, 0, 1])
    rho = T([1.0, 1.0, -1.0])
    phi_d = T([1.0, 0.0, 1.0])
    phi_j = T([0.5, 0.5, 0.5])
    d = eq.dendrite_change(0.2, rho, phi_d, phi_j)
    # η ρ φ_d φ_j: .2*.5 = .1 for the active dendrite, 0 for the silent one, -.1 for neuron 1
    close(d, [0.1, 0.0, -0.1])
    normed = eq.normalise_per_owner(w + d, owner, 3)
    # neuron 0: (.6, .5) / 1.1 ; neuron 1: .9 / .9 = 1
    close(normed, [0.6 / 1.1, 0.5 / 1.1, 1.0])
    sums = torch.zeros(3).index_add_(0, owner, normed)
    close(sums, [1.0, 1.0, 0.0])


def test_eq8_normalisation_of_all_zero_weights_gives_equal_shares() -> None:
    normed = eq.normalise_per_owner(T([0.0, 0.0, 0.0, 0.0]), T([1, 1, 1, 0]), 2)
    close(normed, [1 / 3, 1 / 3, 1 / 3, 1.0])


# ------------------------------------------------------------------------- Eq. 9
def test_eq9_inhibitory_change_and_unchanged_while_presynaptic_is_inactive() -> None:
    rho = T([1.0, -1.0, 1.0, -1.0])
    phi_i = T([0.5, 0.5, -0.5, -0.5])
    phi_j = T([0.8, 0.8, 0.8, 0.8])
    d = eq.inhibitory_axon_change(0.1, rho, phi_i, phi_j)
    # -η ρ φ_i φ_j: good feedback weakens (-.04), bad strengthens (+.04); φ_i < 0: kept
    close(d, [-0.04, 0.04, 0.0, 0.0])


def test_eq9_in_the_network_local_inhibition_fixed_learned_inhibition_adapted() -> None:
    net = small_net()
    wire(net, 0, 2)
    wire(net, 1, 3)
    learned = edit.add_inhibitory_axon(net, 0, 2, local=False, reason="test")
    local = axons_between(net, 3, 2, inhibitory=True) + axons_between(net, 2, 3)
    assert len(local) == 2 and bool(net.axons.local[local].all())
    before = net.axons.weight[local].clone()
    w0 = float(net.axons.weight[learned])
    run(net, [1.0, 1.0], -1.0, 30)
    assert torch.equal(net.axons.weight[local], before)
    assert float(net.axons.weight[learned]) > w0  # it failed to prevent bad feedback


def test_eq9_in_the_network_inactive_presynaptic_leaves_inhibition_unchanged() -> None:
    net = small_net()
    wire(net, 0, 2)
    wire(net, 1, 3)
    learned = edit.add_inhibitory_axon(net, 1, 2, local=False, reason="test")
    w0 = float(net.axons.weight[learned])
    run(net, [1.0, 0.0], -1.0, 30)  # input 1 silent: φ_i = -1 < 0
    assert float(net.axons.weight[learned]) == w0


# ------------------------------------------------------------------------- Eq. 10
def test_eq10_reward_potential() -> None:
    r = eq.reward_potential(T([1.0, -2.0, 0.0]), 0.9, T([0.5, 1.0, 0.0]), T([1.0, -0.5, 1.0]))
    # .9*1 + .5*1 = 1.4 ; -1.8 + -.5 = -2.3 ; 0 (silent neuron gathers nothing)
    close(r, [1.4, -2.3, 0.0])


# ------------------------------------------------------------------- in the network
def test_one_cycle_of_the_network_matches_hand_computation() -> None:
    """Both inputs fire into one dendrite of output 0 (Eqs. 2-5), which learns (Eqs. 6-10)."""
    net = small_net()
    den, ax0 = wire(net, 0, 2, weight=0.5)
    _, ax1 = wire(net, 1, 2, weight=0.25, dendrite=den)
    wire(net, 1, 3)
    net.step(torch.ones(2), 1.0)
    nt, dt, at = net.neurons, net.dendrites, net.axons
    # Eq. 2: I_d = .5 + .25 = .75 ; Eq. 3: O_d = sigmoid(20 (.75 - .25)) = sigmoid(10)
    assert float(dt.output[den]) == pytest.approx(sig(10.0))
    # Eqs. 4-5: one dendrite of weight 1 -> I_j = O_d ≥ θ_j = .9: fires and resets. Local
    # inhibition from output 1 reads the previous cycle's spikes (none), so nothing is taken.
    assert float(nt.spike[2]) == 1.0 and float(nt.potential[2]) == 0.0
    assert abs(float(nt.activity[2]) - 0.2) < 1e-7  # φ_j = .8 * 0 + .2 * 1
    # Eq. 6: ρ of the inputs = ρ of their (only) postsynaptic outputs = 1
    assert float(nt.reward[0]) == 1.0 and float(nt.reward[1]) == 1.0
    # Eq. 7: φ_i = (.2 - .1) / .9 for both inputs, φ_j = .2, ρ = 1, η_a = .05
    dw = 0.05 * 1.0 * (0.1 / 0.9) * 0.2
    assert float(at.weight[ax0]) == pytest.approx(0.5 + dw, abs=1e-7)
    assert float(at.weight[ax1]) == pytest.approx(0.25 + dw, abs=1e-7)
    # Eq. 8: a single dendrite renormalises back to 1
    assert float(dt.weight[den]) == pytest.approx(1.0)
    # Eq. 10: R = .99 * 0 + φ_j ρ = .2
    assert float(nt.reward_potential[2]) == pytest.approx(0.2)


def test_same_layer_inhibition_uses_the_previous_cycles_spikes() -> None:
    """Output 1 fires in cycle t; its local inhibition lowers output 0's input in cycle t+1."""
    net = small_net(local_inhibition_weight=0.5)
    wire(net, 0, 2)
    wire(net, 1, 3)
    net.step(torch.tensor([0.0, 1.0]), 0.0)
    assert net.neurons.spike[2:4].tolist() == [0.0, 1.0]
    net.neurons.potential[2] = 0.0
    net.step(torch.tensor([0.0, 0.0]), 0.0)  # output 0 has no excitation this cycle
    # P = .5 * 0 + (O_d(0) * 1) - .5 * 1  with O_d(0) = sigmoid(-5)
    assert float(net.neurons.potential[2]) == pytest.approx(sig(-5.0) - 0.5, abs=1e-6)
