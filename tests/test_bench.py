"""bench/: the numpy reference computes what the library computes, and bench/run.py runs.

No speed is asserted here: speed figures are ratios printed by bench/run.py.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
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
from reproduce.batch import MAX_DYNAMIC_BATCH  # noqa: E402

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
    "table1_cpu_min",
    "alone_dynamic_robot_cycles_per_s",
    "alone_kinematic_robot_cycles_per_s",
    *(
        f"population_{mode}_{n}_robot_cycles_per_s"
        for mode in ("dynamic", "kinematic")
        for n in (1, 10, 25, 50)
    ),
    "population_kinematic_50_us_per_robot_cycle",
    "physics_kinematic_50_us_per_robot_cycle",
    "physics_kinematic_50_cpu_us_per_robot_cycle",
    "physics_dynamic_50_us_per_robot_cycle",
    "physics_dynamic_50_cpu_us_per_robot_cycle",
    "floor_pybullet_us_per_robot_cycle",
    "network_us_per_run_cycle",
    "network_median_us_per_run_cycle",
    *(
        f"population_{what}_latency_{q}_ms"
        for what in ("cycle", "cycle_cpu", "step")
        for q in ("p50", "p99.9", "max")
    ),
    "worker_kinematic_50_peak_rss_mb",
    f"worker_dynamic_{MAX_DYNAMIC_BATCH}_peak_rss_mb",  # (the largest dynamic batch)
    *(f"collector_50_cycle_latency_{q}_ms" for q in ("p50", "p99.9", "max")),
    "collector_50_full_gc_max_ms",
    "collector_50_robot_cycles_per_s",
    "worker_kinematic_50_rss_end_mb",
    "worker_kinematic_50_gc_objects_end",
    "checkpoint_write_ms",
    "checkpoint_write_cpu_ms",
    "checkpoint_mb_per_run",
    "batch_checkpoints_append_wall_s",
    "batch_checkpoints_rewrite_wall_s",
}
#: figures that may be 0 (with their baselines): a short loop may have no full collection
MAY_BE_ZERO = {"collector_50_full_gc_max_ms"}
#: present where a C compiler is
C_FLOOR = "floor_c_us_per_robot_cycle"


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


def _run_bench(script: str, *args: str) -> subprocess.CompletedProcess[str]:
    """Run ``bench/<script>`` with ``args`` from the repository root; it must succeed."""
    proc = subprocess.run(
        [sys.executable, str(ROOT / "bench" / script), *args],
        capture_output=True,
        text=True,
        cwd=str(ROOT),
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    return proc


@pytest.mark.slow
def test_bench_run_quick_writes_json(tmp_path):
    out = tmp_path / "bench"
    _run_bench("run.py", "--quick", "--out", str(out))
    data = json.loads((out / "bench.json").read_text())
    figures = {e["name"]: e for e in data["figures"]}
    compiler = shutil.which("cc") or shutil.which("gcc")
    assert set(figures) == EXPECTED | ({C_FLOOR} if compiler else set())
    for e in figures.values():
        assert set(e) == {"name", "value", "unit", "baseline", "ratio"}
        zero = 0.0 if e["name"] in MAY_BE_ZERO else None
        assert math.isfinite(e["value"]) and (e["value"] > 0 or e["value"] == zero)
        if e["baseline"] is not None:
            assert math.isfinite(e["baseline"]) and (e["baseline"] > 0 or e["baseline"] == zero)
            if e["baseline"] == 0:
                assert e["ratio"] is None
            else:
                assert math.isfinite(e["ratio"]) and (e["ratio"] > 0 or e["value"] == zero)
    assert figures["network_cycle_us"]["baseline"] is not None
    assert figures["closed_loop_cycle_ms"]["baseline"] is not None
    # runs stepped together: each population against the run alone in its mode, of this run;
    # the kinematic world's figures against the C floor where there is one
    for mode in ("dynamic", "kinematic"):
        alone = figures[f"alone_{mode}_robot_cycles_per_s"]["value"]
        for n in (1, 10, 25, 50):
            assert figures[f"population_{mode}_{n}_robot_cycles_per_s"]["baseline"] == alone
    floor = figures[C_FLOOR]["value"] if compiler else None
    for name in ("population_kinematic_50_us_per_robot_cycle", "floor_pybullet_us_per_robot_cycle"):
        assert figures[name]["baseline"] == floor
    batches = data["meta"]["batches"]
    assert [(r["loop"], r["physics"], r["n"]) for r in batches["loops"]] == [
        (loop, mode, n)
        for mode in ("dynamic", "kinematic")
        for loop, n in (("alone", 1), ("batch", 1), ("batch", 10), ("batch", 25), ("batch", 50))
    ]
    assert (batches["floors"]["c"] is None) == (compiler is None)
    # every target the bench names has a verdict, and the verdict is the figure's
    targets = data["meta"]["targets"]
    assert len(targets) == 13
    for name, verdict in targets.items():
        e = figures[name]
        kind, op, bound = verdict["target"].split()[:3]
        x, bound = e[kind], float(bound.rstrip("x"))
        assert verdict["met"] == (x <= bound if op == "<=" else x >= bound), name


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
    proc = _run_bench("batch_loop.py", "--quick")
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


def test_c_floor_computes_the_simulators_rays_and_footprint_checks(tmp_path):
    """The C floor times the kinematic world's own geometry: its ray fractions are pybullet's
    for the same rays (but for a ray that grazes a corner, which Bullet's tolerance counts as
    a hit), and each bumper half's least separation over a cycle's substep poses is the one
    sim.kinematics computes for the same poses and rectangles. Without a C compiler there is
    no C floor, and the reason names the missing compiler."""
    import numpy as np
    from c_floor import compile_library, learning_path, scene

    from sim.resolve import resolve_world

    path, config = learning_path(10, 300)  # (robot 8 of these reaches a wall by cycle 200)
    driven = scene(path, config)
    so, why = compile_library(tmp_path)
    if shutil.which("cc") is None and shutil.which("gcc") is None:
        assert so is None and "compiler" in why
        return
    assert so is not None, why
    # and robots at random poses, alone in their cycle: many near, some in a wall or box
    x0, y0, x1, y1 = resolve_world(config.world).bounds
    rng = np.random.default_rng(0)
    scattered = rng.uniform((x0, y0, -np.pi), (x1, y1, np.pi), (6, 500, 1, 3))
    for s, least_near in ((driven, 1), (dataclasses.replace(driven, poses=scattered), 300)):
        rays_off, rays, hits, near = _check_c_floor(so, s, config.world)
        assert hits > rays // 10 and near >= least_near  # rays hit walls; robots near some
        assert rays_off <= rays // 1000


def _check_c_floor(so, s, world_name: str) -> tuple[int, int, int, int]:
    """Scene ``s`` cycle by cycle: C against pybullet's rays and sim.kinematics' footprint
    separations (asserted); (rays off, rays, rays that hit, robot-cycles near a rectangle)."""
    import numpy as np
    import pybullet as p
    from c_floor import CGeometry, ray_points

    import sim.robot as rb
    from sim.bullet_world import build_static_world, connect
    from sim.kinematics import ContactModel
    from sim.resolve import resolve_world

    geometry = CGeometry(so, s)
    cycles, n, q, _ = s.poses.shape
    world = resolve_world(world_name)
    contact = ContactModel([world], np.zeros(n * q, int))
    client = connect()
    build_static_world(client, world)
    rays_off, rays, hits, near = 0, 0, 0, 0
    try:
        for t in range(cycles):
            frac, sep = geometry.cycle(t)
            found = p.rayTestBatch(*ray_points(s, t), physicsClientId=client)
            ref = np.array([h[2] if h[0] >= 0 else 1.0 for h in found]).reshape(frac.shape)
            rays_off += int((np.abs(ref - frac) > 1e-9).sum())
            rays, hits = rays + ref.size, hits + int((ref < 1).sum())
            poses = s.poses[t].reshape(-1, 3)
            pr, pb = contact.near_pairs(
                np.arange(n * q), poses[:, 0], poses[:, 1], np.full(n * q, rb.BUMPER_TRAVEL_M)
            )
            least = np.full((n, 2), np.inf)
            if len(pr):
                np.minimum.at(least, pr // q, contact.separations(pr, pb, *poses.T))
            assert (np.isfinite(least) == np.isfinite(sep)).all(), t
            np.testing.assert_allclose(sep[np.isfinite(sep)], least[np.isfinite(least)], atol=1e-12)
            near += int(np.isfinite(sep).any(axis=1).sum())
    finally:
        p.disconnect(physicsClientId=client)
    return rays_off, rays, hits, near


def test_bench_slots_quick_prints_a_repack_and_a_write():
    """bench/slots.py --quick: the re-pack's ms and the slot write's µs, both positive."""
    proc = _run_bench("slots.py", "--quick")
    words = proc.stdout.splitlines()[-1].split()
    assert words[0] == "re-pack" and words[3] == "slot", words
    assert float(words[1]) > 0 and float(words[5]) > 0
