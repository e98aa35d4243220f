"""Class axons on probation (``NetworkConfig.class_axon_probation_cycles``, docs/model.md):
a new class axon is removed at the end of its probation unless the reward went with what its
own spikes added to its dendrite, and with the key off nothing of it happens."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch
from netkit import small_config, wire

from growsnn_torch import Network, check_invariants, dynamics, edit, growth

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from reproduce.config import robot_network  # noqa: E402

PROBATION = 50


def _one_class(**changes) -> tuple[Network, int, int]:
    """Input 0 wired to the one output, then a class axon from input 1 into that class
    (the only dendrite and the only candidate source). No weight learning (η = 0), so only
    the probation can remove it. Returns the network, the first axon's row and the class
    axon's row."""
    config = small_config(
        n_outputs=1,
        output_pairs=(),
        dendrite_threshold=0.15,  # the library's: one axon of 0.3 switches its dendrite on
        eta_a=0.0,
        eta_d=0.0,
        class_axon_probation_cycles=PROBATION,
        **changes,
    )
    net = Network.initial(config, seed=0)
    _, first = wire(net, 0, config.n_inputs)
    assert growth.add_class_axon(net)
    member = net.axons.n - 1
    assert int(net.axons.source[member]) == 1 and bool(net.axons.on_probation[member])
    return net, first, member


def _drive(net: Network, current: list[float], rewards: list[float]) -> None:
    x = torch.tensor(current)
    for reward in rewards:
        net.step(x, reward)


def _removed_on_probation(net: Network) -> list[dict]:
    return [
        e
        for e in net.events.to_records()
        if (e["kind"], e["reason"]) == ("axon_removed", "probation_failed")
    ]


@pytest.mark.parametrize("reward", [-0.3, -0.05])
def test_a_class_axon_whose_own_activity_goes_with_punishment_is_removed_at_its_probations_end(
    reward,
) -> None:
    """Its source fires alone (its class's first member is silent), its spikes switch the
    class on and the neuron fires, and the reward is negative: alive and on probation for
    P cycles after its birth, removed at the end, the class's first member left alone."""
    net, first, member = _one_class()
    _drive(net, [0.0, 1.0], [reward] * PROBATION)  # cycles 0 .. P-1
    at = net.axons
    assert bool(at.alive[member]) and bool(at.on_probation[member])
    assert float(at.probation_credit[member]) < 0.0
    _drive(net, [0.0, 1.0], [reward])  # cycle P: its probation ends
    assert not bool(at.alive[member]) and bool(at.alive[first])
    removed = _removed_on_probation(net)
    assert [(e["cycle"], e["uids"][0]) for e in removed] == [(PROBATION, int(at.uid[member]))]
    check_invariants(net)


def test_a_class_axon_whose_own_activity_goes_with_reward_is_kept() -> None:
    net, _, member = _one_class()
    _drive(net, [0.0, 1.0], [0.3] * (PROBATION + 1))
    at = net.axons
    assert float(at.probation_credit[member]) > 0.0
    assert bool(at.alive[member]) and not bool(at.on_probation[member])  # judged, kept
    _drive(net, [0.0, 1.0], [0.3] * 100)  # and no second verdict later
    assert bool(at.alive[member]) and not _removed_on_probation(net)


def test_a_silent_class_axon_has_not_proved_itself_and_is_removed() -> None:
    net, _, member = _one_class()
    _drive(net, [1.0, 0.0], [0.5] * (PROBATION + 1))  # its class earns reward without it
    assert float(net.axons.probation_credit[member]) == 0.0
    assert not bool(net.axons.alive[member])


def test_what_its_class_does_without_it_earns_a_class_axon_almost_nothing() -> None:
    """The same reward, the same spikes of the class axon: firing alone it switches its
    dendrite on (m = σ(3) − σ(−3) ≈ 0.9); firing with the class's first member, which
    switches the dendrite on anyway, it adds only σ(13) − σ(7) ≈ 0.0009."""
    credit = {}
    for name, current in (("alone", [0.0, 1.0]), ("with its class", [1.0, 1.0])):
        net, _, member = _one_class()
        _drive(net, current, [0.3] * 20)
        credit[name] = float(net.axons.probation_credit[member])
    assert credit["alone"] > 2.0
    assert 0.0 < credit["with its class"] < 0.002 * credit["alone"]


def test_the_own_effect_is_what_the_spike_adds_to_the_dendrites_output() -> None:
    """dynamics.own_effect against Eq. 3 computed twice, with and without the axon's term."""
    dendrite_in = torch.tensor([0.3, 0.8, 0.0, 0.5])
    term = torch.tensor([0.3, 0.3, 0.0, 0.5])
    out = dynamics.dendrite_output(dendrite_in.clone(), 0.15, 20.0)
    without = dynamics.dendrite_output(dendrite_in - term, 0.15, 20.0)
    got = dynamics.own_effect(dendrite_in.clone(), out, term.clone(), 0.15, 20.0)
    assert torch.equal(got, out - without)
    assert got[2] == 0.0 and got[0] > 0.9 and got[1] < 0.001


def test_with_delayed_punishment_a_collision_counts_against_the_own_activity_before_it() -> None:
    """Nine cycles of +0.3, then a −1, over and over, while the class axon alone drives its
    neuron. Cycle by cycle the credit is positive (9 · 0.3 > 1): kept. With delayed
    punishment the −1 is credited to the discounted own activity of the cycles before it
    (g_p · e, e ← λ_p e + m φ_j): removed."""
    rewards = ([0.3] * 9 + [-1.0]) * (PROBATION // 10) + [0.3]
    kept = {}
    for decay in (0.0, 0.95):
        net, _, member = _one_class(punishment_trace_decay=decay, punishment_trace_gain=2.0)
        _drive(net, [0.0, 1.0], rewards)
        kept[decay] = bool(net.axons.alive[member])
        trace = float(net.axons.probation_trace[member])
        assert (trace > 1.0) if decay else (trace == 0.0)
    assert kept == {0.0: True, 0.95: False}


def test_removing_a_failed_class_axon_removes_what_it_leaves_useless() -> None:
    """A class axon that became its class's only member: when it fails, its dendrite goes
    with it, and the neuron, left without input, connects to a new predecessor (Sect. 5)."""
    net, first, member = _one_class()
    edit.remove_axons(net, torch.tensor([first]), "test")
    _drive(net, [0.0, 1.0], [-0.3] * (PROBATION + 1))
    kinds = [(e["kind"], e["reason"]) for e in net.events.to_records() if e["cycle"] == PROBATION]
    assert kinds[:2] == [("axon_removed", "probation_failed"), ("dendrite_removed", "no_axons")]
    assert ("axon_created", "no_input") in kinds
    check_invariants(net)


def test_the_probations_bookkeeping_changes_nothing_before_a_verdict() -> None:
    """The robot's network with frequent class axons, the key off and on with a probation
    longer than the run: the same spikes, weights, events and generator; only the probation
    columns differ (zero with the key off)."""
    runs = {}
    for probation in (0, 10_000):
        config = robot_network().replace(
            class_axon_rate=0.05,
            class_axons_where_punished=False,
            class_axon_probation_cycles=probation,
        )
        net = Network.initial(config, seed=3)
        gen = torch.Generator().manual_seed(7)
        spikes = []
        for t in range(300):
            if t % 9 == 0:
                x = torch.rand(12, generator=gen)
            reward = -1.0 if t % 37 == 36 else float(torch.rand((), generator=gen)) - 0.3
            spikes.append(net.step(x, reward).clone())
        runs[probation] = torch.stack(spikes), net
    (off_spikes, off), (on_spikes, on) = runs[0], runs[10_000]
    assert torch.equal(off_spikes, on_spikes)
    assert off.events.to_records() == on.events.to_records()
    assert torch.equal(off.generator.get_state(), on.generator.get_state())
    probation_columns = ("on_probation", "probation_trace", "probation_credit")
    for name in ("neurons", "dendrites", "axons"):
        a, b = getattr(off, name).columns(), getattr(on, name).columns()
        for col in a:
            if col in probation_columns:
                assert not a[col].any(), col  # off: never written
            else:
                assert torch.equal(a[col], b[col]), (name, col)
    made = on.events.count("axon_created", "class_axon")
    assert made >= 5 and int(on.axons.on_probation.sum()) >= 1
    live = on.axons.alive[: on.axons.n] & ~on.axons.inhibitory[: on.axons.n]
    assert on.axons.probation_credit[: on.axons.n][live].abs().sum() > 0


def test_the_next_end_of_a_probation_is_the_oldest_class_axons_birth_plus_p() -> None:
    """Two class axons, born at cycles 0 and 10: the population steps to each verdict."""
    config = small_config(
        n_inputs=3, n_outputs=1, output_pairs=(), eta_a=0.0, eta_d=0.0,
        class_axon_probation_cycles=PROBATION,
    )  # fmt: skip
    net = Network.initial(config, seed=0)
    wire(net, 0, config.n_inputs)
    assert net.next_probation_end() == growth.NEVER
    assert growth.add_class_axon(net)
    assert net.next_probation_end() == PROBATION
    _drive(net, [0.0, 1.0, 1.0], [0.3] * 10)
    assert growth.add_class_axon(net)
    assert net.next_probation_end() == PROBATION
    _drive(net, [0.0, 1.0, 1.0], [0.3] * (PROBATION - 10 + 1))  # cycles 10 .. P
    assert net.next_probation_end() == 10 + PROBATION
    assert int(net.axons.on_probation.sum()) == 1
    _drive(net, [0.0, 1.0, 1.0], [0.3] * 9)
    assert int(net.axons.on_probation.sum()) == 1
    _drive(net, [0.0, 1.0, 1.0], [0.3])  # cycle 10 + P
    assert net.next_probation_end() == growth.NEVER
    assert int(net.axons.on_probation.sum()) == 0
