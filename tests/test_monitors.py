"""Spike and rate monitors: what they record is what the network fired, by uid, through growth
and pruning; the raster plot shows every recorded spike."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from matplotlib.figure import Figure
from netkit import many_hidden, small_net

from growsnn_torch import Network, NetworkConfig, RateMonitor, SpikeMonitor, plot_raster


def _random_drive(net: Network, cycles: int, monitor, seed: int = 3):
    """Step with random currents and rewards; yields the output spikes step() returned."""
    g = torch.Generator().manual_seed(seed)
    for _ in range(cycles):
        out = net.step(torch.rand(net.config.n_inputs, generator=g), 2 * torch.rand(1).item() - 1)
        monitor.record(net)
        yield out.clone()


def test_spike_monitor_equals_the_networks_spikes_cycle_by_cycle() -> None:
    net = Network.initial(NetworkConfig(theta_R_positive=2.0, theta_R_negative=2.0), seed=3)
    torch.manual_seed(0)
    mon = SpikeMonitor()
    out_uids = net.neurons.uid[net.output_rows].numpy().copy()
    outputs = list(_random_drive(net, 1500, mon))
    assert net.summary().hidden_neurons > 0  # it grew while recorded
    assert len(mon) == 1500 and mon.cycles.tolist() == list(range(1, 1501))
    fired_outputs = 0
    for (cycle, uids), out in zip(mon, outputs, strict=True):
        expected = set(out_uids[out.numpy() > 0].tolist())  # step()'s own return value
        assert set(uids.tolist()) & set(out_uids.tolist()) == expected, cycle
        fired_outputs += len(expected)
    assert fired_outputs > 50
    cycles, uids = mon.events()
    assert len(cycles) == len(uids) == sum(len(u) for _, u in mon)
    assert np.all(np.diff(cycles) >= 0)


def test_input_spikes_and_rates_match_the_hand_computation() -> None:
    """Inputs integrate perfectly (δ = 1, θ = 1, Eq. 5): a constant current c fires at rate c,
    so over 40 cycles current 0.25 fires 10 times, 0.5 20 times and 1.0 40 times."""
    net = small_net()  # two inputs, two outputs
    rates = RateMonitor(window=40)
    spikes = SpikeMonitor(capacity=40)
    in_uids = net.neurons.uid[net.input_rows].tolist()
    current = torch.tensor([0.25, 1.0])
    output_counts = torch.zeros(2)
    history = []
    for _ in range(100):
        out = net.step(current, 0.0)
        rates.record(net)
        spikes.record(net)
        history.append(out.clone())
    output_counts = torch.stack(history[-40:]).sum(0)  # the window: the last 40 cycles
    r = rates.rates()
    assert r[in_uids[0]] == pytest.approx(0.25) and r[in_uids[1]] == pytest.approx(1.0)
    out_uids = net.neurons.uid[net.output_rows].tolist()
    for uid, count in zip(out_uids, output_counts.tolist(), strict=True):
        assert rates.rate(uid) == pytest.approx(count / 40)
    counts = spikes.spike_counts()
    assert counts[in_uids[0]] == 10 and counts[in_uids[1]] == 40
    assert len(spikes) == 40 and spikes.cycles[0] == 61  # the ring buffer kept the last 40
    # before the window is full, the rate is over the cycles recorded so far
    early = RateMonitor(window=40)
    for _ in range(4):
        net.step(current, 0.0)
        early.record(net)
    assert early.recorded == 4 and early.rate(in_uids[1]) == 1.0
    assert early.rate(in_uids[0]) == pytest.approx(0.25)


def test_monitors_follow_neurons_by_uid_through_growth_pruning_and_compaction() -> None:
    """Forty hidden neurons are grown, most are pruned and the tables compacted (rows move):
    the survivors' records go on under their uids, the pruned ones' history stays."""
    net, hidden = many_hidden(40)
    mon = SpikeMonitor()
    rates = RateMonitor(window=1000)
    current = torch.tensor([1.0, 1.0])
    for _ in range(5):
        net.step(current, 0.0)
        mon.record(net)
        rates.record(net)
    hidden_uids = net.neurons.uid[hidden].tolist()
    keep = hidden[::5]
    keep_uids = net.neurons.uid[keep].tolist()
    doomed_uids = sorted(set(hidden_uids) - set(keep_uids))
    counts = mon.spike_counts()
    assert all(counts[u] > 0 for u in hidden_uids)  # every hidden neuron fired before
    rows_before = {u: r for u, r in zip(keep_uids, keep, strict=True)}
    a = net.axons
    rows = a.alive_rows()
    doomed = torch.tensor([h for h in hidden if h not in keep])
    a.weight[rows[torch.isin(a.source[rows], doomed) & ~a.local[rows]]] = 0.0
    survivor_spikes = {u: [] for u in keep_uids}
    for _ in range(20):
        net.step(current, 0.0)
        mon.record(net)
        rates.record(net)
        found = net.neurons.rows_of_uids(torch.tensor(keep_uids))
        for u, r in zip(keep_uids, found.tolist(), strict=True):
            survivor_spikes[u].append(bool(net.neurons.spike[r] > 0))
    assert net.events.count("neuron_removed", "no_output") == len(doomed_uids)
    moved = net.neurons.rows_of_uids(torch.tensor(keep_uids)).tolist()
    assert moved != [rows_before[u] for u in keep_uids]  # compaction moved the rows
    late = [(c, set(u.tolist())) for c, u in mon if c > 5]
    for u in keep_uids:  # the monitor's record of a survivor is its spikes, read by uid
        assert [u in uids for _, uids in late] == survivor_spikes[u]
        assert any(survivor_spikes[u])
    new_counts = mon.spike_counts()
    for u in doomed_uids:  # pruned: the history is kept, nothing new is recorded
        assert new_counts[u] >= counts[u] > 0
        assert all(u not in uids for _, uids in late[1:])
    assert set(rates.rates()) == set(net.neurons.uid[net.neurons.alive_rows()].tolist())


def test_recording_a_cycle_twice_is_refused() -> None:
    net = small_net()
    mon = SpikeMonitor(capacity=3)
    net.step(torch.ones(2), 0.0)
    mon.record(net)
    with pytest.raises(ValueError, match="cycle 1: expected one after the last recorded, 1"):
        mon.record(net)
    with pytest.raises(ValueError, match="capacity=0"):
        SpikeMonitor(capacity=0)
    with pytest.raises(ValueError, match="window=0"):
        RateMonitor(window=0)


def test_raster_plot_draws_every_recorded_spike_in_the_window() -> None:
    net = Network.initial(NetworkConfig(theta_R_positive=2.0, theta_R_negative=2.0), seed=3)
    torch.manual_seed(0)
    mon = SpikeMonitor()
    list(_random_drive(net, 300, mon))
    labels = {int(net.neurons.uid[0]): "sensor 0 grows"}
    fig = plot_raster(mon, net, labels=labels)
    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    cycles, _ = mon.events()
    dots = sum(len(c.get_offsets()) for c in ax.collections)
    assert dots == len(cycles) > 100
    assert "sensor 0 grows" in [t.get_text() for t in ax.get_yticklabels()]
    # the last 50 cycles only, in seconds of 0.1 s per cycle
    fig = plot_raster(mon, net, last_cycles=50, seconds_per_cycle=0.1)
    ax = fig.axes[0]
    dots = sum(len(c.get_offsets()) for c in ax.collections)
    assert dots == int((mon.events()[0] > 250).sum())
    assert ax.get_xlim()[1] == pytest.approx(30.0)
    assert "s" in ax.get_xlabel()
