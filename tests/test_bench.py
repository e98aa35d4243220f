"""bench/: the numpy reference computes what the library computes, and bench/run.py runs.

No speed is asserted here: speed figures are ratios printed by bench/run.py.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

from numpy_reference import (  # noqa: E402
    NumpyReference,
    check_agreement,
    frozen_config,
    grow_network,
)
from scaling import build_network, measure_scaling, synapse_count  # noqa: E402

from growsnn_torch import NetworkConfig  # noqa: E402
from growsnn_torch.invariants import check_invariants  # noqa: E402

EXPECTED = {
    "network_cycle_us",
    "network_cycle_op_floor_us",
    "closed_loop_cycle_ms",
    "closed_loop_cycle_cpu_ms",
    "closed_loop_without_controller_ms",
    "controller_latency_p50_us",
    "controller_latency_p99_us",
    "controller_latency_p99.9_us",
    "controller_latency_max_us",
    "controller_latency_cpu_p50_us",
    "controller_latency_cpu_p99_us",
    "controller_latency_cpu_p99.9_us",
    "controller_latency_cpu_max_us",
    "peak_rss_mb",
    "scaling_1000_synapses_ms",
    "scaling_10000_synapses_ms",
    "scaling_100000_synapses_ms",
    "dense_1000_synapses_ms",
    "dense_10000_synapses_ms",
    "scaling_loglog_slope",
    "tracking_overhead",
    "tracking_overhead_cpu",
    "tracking_overhead_in_run",
    "tracking_overhead_in_run_cpu",
    "table1_wall_min",
}


@pytest.mark.parametrize("punishment_trace_decay", [0.0, 0.95])
def test_numpy_reference_agrees_with_network(punishment_trace_decay: float):
    config = NetworkConfig(theta_R_positive=2.0, theta_R_negative=2.0, punishment_trace_decay=0.0)
    net = grow_network(seed=3, target_neurons=24, target_axons=120, max_cycles=3000, config=config)
    # (the delayed punishment, a deviation, is switched on after growing: its trace starts at 0)
    net.config = dataclasses.replace(
        net.config, punishment_trace_decay=punishment_trace_decay, punishment_trace_gain=2.0
    )
    s = net.summary()
    assert s.hidden_neurons > 0 and s.layers >= 3  # a grown network, not the initial one
    before = net.axons.weight[: net.axons.n].clone()
    report = check_agreement(net, cycles=200, seed=1)
    assert report["spikes"] > 0
    assert (net.axons.weight[: net.axons.n] - before).abs().max() > 0  # learning happened
    assert report["max_axon_weight_diff"] <= 1e-5
    assert report["max_dendrite_weight_diff"] <= 1e-5
    assert bool(net.axons.eligibility[: net.axons.n].any()) == (punishment_trace_decay > 0)


def test_numpy_reference_reports_structural_tests():
    net = grow_network(seed=0, target_neurons=20, target_axons=80, max_cycles=2000)
    ref = NumpyReference(net)
    ref.c = dataclasses.replace(net.config, prune_threshold=0.99)
    ref.step(ref.threshold[: ref.n_inputs] * 0, 0.0)
    assert ref.last_checks[0] and not ref.last_checks[2]


def test_scaling_networks_are_valid_and_match_the_numpy_reference():
    net = build_network(2000, seed=1)
    assert abs(synapse_count(net) - 2000) <= 30
    net.step(torch.rand(net.config.n_inputs), 0.5)  # compiles; frozen: nothing grows
    check_invariants(net)
    s = net.summary()
    assert s.layers == 5 and s.learned_inhibitory_axons == s.neurons - net.config.n_inputs
    report = check_agreement(net, cycles=30, seed=2)
    assert report["max_axon_weight_diff"] <= 1e-5


def test_scaling_measure_at_tiny_size():
    rows, fit = measure_scaling([300, 1000], cycles=6, dense_up_to=300)
    assert [r["synapses"] for r in rows] == sorted(r["synapses"] for r in rows)
    for r in rows:
        assert r["ours_ms"] > 0 and r["numpy_ms"] > 0
    assert rows[0]["dense_ms"] > 0 and rows[1]["dense_ms"] is None
    assert math.isfinite(fit["slope"])


@pytest.mark.slow
def test_bench_run_quick_writes_json(tmp_path):
    out = tmp_path / "bench"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "run.py"), "--quick", "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=str(ROOT),
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads((out / "bench.json").read_text())
    figures = {e["name"]: e for e in data["figures"]}
    assert set(figures) == EXPECTED
    for e in figures.values():
        assert set(e) == {"name", "value", "unit", "baseline", "ratio"}
        assert math.isfinite(e["value"]) and e["value"] > 0
        if e["baseline"] is not None:
            assert math.isfinite(e["baseline"]) and e["baseline"] > 0
            assert math.isfinite(e["ratio"]) and e["ratio"] > 0
    assert figures["network_cycle_us"]["baseline"] is not None
    assert figures["closed_loop_cycle_ms"]["baseline"] is not None


def test_op_count_counts_every_kernel_call_of_a_network_cycle():
    """The op floor's count: two known calls count 2; a frozen network's cycle counts the
    same twice in a row, and more with delayed punishment's trace than without."""
    from run import count_torch_ops

    x, y = torch.ones(4), torch.ones(4)
    assert count_torch_ops(lambda: (x.mul_(y), torch.add(x, y, out=y))) == 2
    grown = NetworkConfig(theta_R_positive=2.0, theta_R_negative=2.0)
    counts = {}
    for decay in (0.0, 0.95):
        net = grow_network(seed=0, target_neurons=24, target_axons=80, config=grown)
        net.config = frozen_config(NetworkConfig(punishment_trace_decay=decay))
        current = torch.rand(net.config.n_inputs)
        net.step(current, 0.1)  # compiled: the counted cycles are ordinary ones
        first = count_torch_ops(lambda net=net, current=current: net.step(current, 0.1))
        assert first == count_torch_ops(lambda net=net, current=current: net.step(current, 0.1))
        counts[decay] = first
    assert 40 < counts[0.0] < counts[0.95]


def test_bench_batch_loop_quick_prints_every_loop(tmp_path):
    """bench/batch_loop.py --quick: one line per loop, alone and batched, in both modes."""
    proc = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "batch_loop.py"), "--quick"],
        capture_output=True,
        text=True,
        cwd=str(ROOT),
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    rows = {}
    for line in proc.stdout.splitlines()[2:]:
        words = line.split()
        k = 2 if words[0] == "alone" else 3
        rows[" ".join(words[:k])] = [float(v) for v in words[k:]]
    assert list(rows) == ["alone dyn", "batch dyn 1", "batch dyn 3", "alone kin", "batch kin 1",
                          "batch kin 3"]  # fmt: skip
    for name, values in rows.items():
        assert len(values) == (4 if name.startswith("alone") else 12), name
        assert all(math.isfinite(v) and v > 0 for v in values), name
