"""Speed figures of one run, each measured side by side with its baseline in the same run.

    python bench/run.py [--quick] [--out DIR]

Prints a table and writes ``DIR/bench.json`` (default ``bench/out``): a list of
``{name, value, unit, baseline, ratio}`` (``baseline``/``ratio`` are null when a figure has
none). Figures:

- ``network_cycle_us``: median µs of ``Network.step`` (growth checks included) on a network
  grown to about 40 neurons with random input and then frozen, against the plain-numpy
  reference of the same equations (``bench/numpy_reference.py``), timings interleaved;
- ``network_cycle_op_floor_us``: the torch operations one such cycle dispatches (counted)
  times the median cost of the cheapest one (an in-place multiply on as many floats),
  measured in the same run: what any eager design with that many operations costs at least;
- ``closed_loop_cycle_ms``: wall time per control cycle of ``reproduce.runner.run_one`` with
  the growsnn controller, against the physics floor (``bench/sim_floor.measure_sim_cycle``,
  same world, physics mode and cycles, fixed wheel commands, no controller);
  ``closed_loop_cycle_cpu_ms``: the same in process CPU time (a loaded machine inflates wall
  time, much less CPU time);
  ``closed_loop_without_controller_ms``: that loop minus the controller's mean step time,
  against the same floor: what the loop would cost with a free controller. ``meta`` gives
  ``controller_budget_us``, the controller time per cycle that 1.3× leaves after it;
- ``controller_latency_{p50,p99,p99.9,max}_us``: ``controller.step`` latencies over that
  learning run (growth and pruning cycles included); ``controller_latency_cpu_*_us``: the
  same in the thread's CPU time (on a shared machine a step's wall time includes waiting
  for a core);
- ``peak_rss_mb``: peak resident memory of the worker process that did that run (its
  ``VmHWM``: ``getrusage``'s ``ru_maxrss`` reported the bench process's own peak when that
  was higher, as Linux keeps it across ``fork`` and ``exec``);
- ``scaling_<N>_synapses_ms``: median ms of ``Network.step`` on networks built to N synapses
  (10 per neuron, ``bench/scaling.py``) against the numpy reference on the same network, and
  ``scaling_loglog_slope`` (fit over all sizes); ``dense_<N>_synapses_ms``: the
  dense-weight-matrix design on as many neurons (only where it is small enough to run);
- ``tracking_overhead``: ``run_one`` with a live MLflow reporter (a temporary sqlite store)
  against the same run with tracking off, mean of each over 2 pairs of 20000-cycle runs in
  the order off, on, on, off (1 pair of 1000 in ``--quick``): this machine's speed drifts by
  several % per minute, and a steady drift cancels in those means, not in a best-of-each;
  ``tracking_overhead_cpu`` the same in process CPU time;
  ``tracking_overhead_in_run``: the tracked run against itself minus the time
  spent in the reporter's hooks; ``tracking_overhead_in_run_cpu``: the same in process CPU
  time;
- ``table1_wall_min``, ``table1_cpu_min``: the minutes of runs of ``python
  reproduce/table1.py`` with its defaults (57 runs x 20000 cycles), *estimated*, not timed,
  from this bench's figures as the runner runs them today: its tasks
  (``reproduce.batch.tasks_of``: batches) on ``os.cpu_count()`` workers, costed by the
  measured kinematic batches (below), their checkpoints (``checkpoint_write_ms``) and the
  tracked run's hook time, from wall times (each worker as busy a core as this bench's
  process had) and from CPU times (cores to itself) (:func:`table1_estimate`).

Runs stepped together (``bench/batch_loop.py``'s functions; the default Table 1 config,
growsnn with growth and learning live, fresh networks, seeds 0..N-1):

- ``alone_{dynamic,kinematic}_robot_cycles_per_s``: one run stepped at a time, the loop of
  ``reproduce.runner.run_cycles`` with one env and one controller, in each physics mode (how
  every run was stepped before batches);
- ``population_{dynamic,kinematic}_<N>_robot_cycles_per_s``, N = 1, 10, 25, 50: N runs
  stepped together (``reproduce.batch.step_batch``: one vector env, one ``Population``),
  against the run alone in the same physics mode; these loops are interleaved, 3 × 1000
  cycles each (1 × 100 in ``--quick``), medians;
- ``physics_{dynamic,kinematic}_50_us_per_robot_cycle`` (and ``_cpu_``): ``env.step`` of
  those batches of 50, mean wall (process CPU) µs per robot-cycle;
  ``population_kinematic_50_us_per_robot_cycle``: the whole kinematic loop at N = 50;
  both kinematic figures against the C floor;
- ``floor_pybullet_us_per_robot_cycle`` and ``floor_c_us_per_robot_cycle``: the floors under
  the kinematic world's geometry (``bench/c_floor.py``, on the poses of that batch of 50):
  its rays and footprint checks as pybullet's C calls and nothing else (one
  ``rayTestBatch`` per cycle, one ``getClosestPoints`` per robot and substep), and written
  in C, compiled when the bench runs (absent without a C compiler);
- from a worker process that steps 50 kinematic runs of 20000 cycles (300 in ``--quick``;
  ``batch_loop.worker``): ``network_us_per_run_cycle``, ``Population.step``'s mean µs per
  run-cycle over the whole run (growth included; ``network_median_*`` the median cycle's);
  ``population_cycle_latency_{p50,p99.9,max}_ms``: one whole cycle of the batch (coding,
  network, physics, records), ``population_cycle_cpu_latency_*`` the same in thread CPU
  time, ``population_step_latency_*`` one ``Population.step``;
  ``worker_kinematic_50_peak_rss_mb``: that process's peak resident memory, and
  ``worker_dynamic_<M>_peak_rss_mb`` the same of a worker stepping M dynamic runs, M =
  ``reproduce.batch.MAX_DYNAMIC_BATCH`` (the largest dynamic batch a worker is given);
  ``worker_kinematic_50_rss_end_mb``: the first worker's resident memory after its last
  block of 1000 cycles, against its first block's plus the records written since, and
  ``worker_kinematic_50_gc_objects_end`` the objects the garbage collector tracks then
  (beyond those frozen at the loop's start), against the first block's. The workers run
  with the garbage collector as the runner sets it for a loop
  (``reproduce.runner.loop_gc``);
- ``collector_50_*``: the kinematic batch of 50 with that setting against Python's default
  collector, alternated (the loops' cycles and repeats): one whole cycle's latency
  (``cycle_latency_{p50,p99.9,max}_ms``), the longest full collection (``full_gc_max_ms``;
  0 when there was none) and the robot-cycles per second.

Checkpoints (``bench/checkpoints.py``; a checkpoint appends a frame to the run's log,
against the rewrite of all records so far that each checkpoint made before):

- ``checkpoint_write_ms`` (``_cpu_``): the mean wall (process CPU) ms of one run's
  checkpoint at each checkpoint cycle of a 20000-cycle run (every 2000; 2000 cycles every
  200 in ``--quick``), against the rewrite; ``checkpoint_mb_per_run``: the bytes those
  checkpoints write;
- ``batch_checkpoints_{append,rewrite}_wall_s``: a batch of 25 runs of 20000 cycles
  (5 of 2000 in ``--quick``) checkpointed every 2000 (200) cycles by each path, against the
  same batch without checkpoints, each in a fresh process.

Those figures' targets (:data:`BATCH_TARGETS`) are printed with met / not met, and are in
``meta.targets``.

The closed-loop run happens in a child process (``--worker``) so its memory is its own.
Timings are single-threaded torch; nothing here asserts a speed.
"""

from __future__ import annotations

import argparse
import gc
import heapq
import json
import math
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(1, str(HERE.parent))  # reproduce/ and sim/ when not installed

from batch_loop import (  # noqa: E402
    MODES,
    config_of,
    loop_table,
    measure_collector,
    measure_loops,
    print_loop_table,
    rss_mb,
)
from batch_loop import SIZES as BATCH_SIZES  # noqa: E402
from batch_loop import worker as batch_worker  # noqa: E402
from c_floor import measure_floors  # noqa: E402
from checkpoints import batch_costs, frame_costs  # noqa: E402
from numpy_reference import NumpyReference, grow_network  # noqa: E402
from scaling import measure_scaling  # noqa: E402

from growsnn_torch import warm_up  # noqa: E402
from reproduce.batch import MAX_DYNAMIC_BATCH  # noqa: E402
from reproduce.runner import CYCLE_COLUMNS  # noqa: E402

#: the per-run targets, by figure name: (comparison, bound) on value or ratio. The
#: per-run network-cycle and closed-loop bounds are kept for comparison only: the way to
#: speed a reproduction up is to step its runs together, not to shave one run.
TARGETS = {
    "network_cycle_us": "value <= 100 us and ratio <= 3x",
    "closed_loop_cycle_ms": "ratio <= 1.3x",
    "closed_loop_cycle_cpu_ms": "ratio <= 1.3x",
    "controller_latency_p99.9_us": "value <= 1000 us",
    "controller_latency_max_us": "value <= 5000 us",
    "peak_rss_mb": "value <= 500 MB",
    "scaling_loglog_slope": "value <= 1.1",
    "scaling_1000000_synapses_ms": "value <= 15 ms and ratio <= 1.5x",
    "tracking_overhead": "ratio <= 1.05x",
    "tracking_overhead_cpu": "ratio <= 1.05x",
    "tracking_overhead_in_run": "ratio <= 1.05x",
    "tracking_overhead_in_run_cpu": "ratio <= 1.05x",
    "table1_wall_min": "value <= 1.5 min",
    "table1_cpu_min": "value <= 1.5 min",
}


def _entry(name: str, value: float, unit: str, baseline: float | None = None) -> dict:
    ratio = value / baseline if baseline else None
    return {"name": name, "value": value, "unit": unit, "baseline": baseline, "ratio": ratio}


# ---------------------------------------------------------------------- (a) network cycle
def measure_network_cycle(cycles: int, repeats: int, seed: int = 0) -> tuple[dict, dict]:
    """Median µs per cycle of ``Network.step`` and of the numpy reference, interleaved in
    ``repeats`` blocks of ``cycles`` calls each (same inputs for both)."""
    from numpy_reference import frozen_config

    from growsnn_torch import NetworkConfig
    from reproduce.config import robot_network

    # Grown fast (low θ_R) under the library's rule to the paper's size (40 neurons, 249
    # axons, 6 non-input layers), then run as the robot experiment's network (delayed
    # punishment and class axons where punished on), frozen. Random rewards do not grow the
    # robot's network itself: it stayed at the initial 16 neurons and 8 axons for 20000
    # cycles, which is what this figure measured from 817d8b3 to 715f469.
    net = grow_network(seed=seed, config=NetworkConfig(theta_R_positive=2.0, theta_R_negative=2.0))
    net.config = frozen_config(robot_network())
    net.topology()
    ref = NumpyReference(net)
    s = net.summary()
    rng = np.random.default_rng(seed)
    currents = rng.random((cycles, net.config.n_inputs), dtype=np.float32)
    currents_t = [torch.from_numpy(row) for row in currents]
    rewards = rng.uniform(-1, 1, cycles).tolist()
    clock = time.perf_counter
    ours: list[float] = []
    theirs: list[float] = []
    one_op: list[float] = []  # the cheapest op's cost, measured between the blocks
    for _ in range(repeats):
        for t in range(cycles):
            t0 = clock()
            net.step(currents_t[t], rewards[t])
            ours.append(clock() - t0)
        for t in range(cycles):
            t0 = clock()
            ref.step(currents[t], rewards[t])
            theirs.append(clock() - t0)
        one_op.append(one_op_us(net.neurons.n, blocks=max(1, cycles // 100)))
    warm = min(len(ours) // 10, 50)
    ours_us = statistics.median(ours[warm:]) * 1e6
    ref_us = statistics.median(theirs[warm:]) * 1e6
    size = {
        "neurons": s.neurons,
        "axons": s.excitatory_axons + s.inhibitory_axons,
        "dendrites": s.excitatory_dendrites,
        "layers": s.layers,
        "grown_cycles": net.cycle - cycles * repeats,
    }
    ops = count_torch_ops(lambda: net.step(currents_t[0], rewards[0]))
    size["torch_ops_per_cycle"] = ops
    size["one_op_us"] = statistics.median(one_op)
    return _entry("network_cycle_us", ours_us, "us", ref_us), size


def count_torch_ops(call: Callable[[], object]) -> int:
    """ATen operations that one ``call()`` dispatches (every kernel call, views included)."""
    from torch.utils._python_dispatch import TorchDispatchMode

    class Count(TorchDispatchMode):
        n = 0

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            Count.n += 1
            return func(*args, **(kwargs or {}))

    with Count():
        call()
    return Count.n


def one_op_us(size: int, blocks: int, calls: int = 100) -> float:
    """Median µs of the cheapest kind of torch call on tensors of ``size`` floats (an
    in-place multiply, ``Tensor.mul_``, in inference mode), over ``blocks`` blocks of
    ``calls`` calls: what each of a cycle's operations costs at least, Python binding and
    dispatch included."""
    x, y = torch.ones(size), torch.ones(size)
    clock = time.perf_counter
    per_call = []
    with torch.inference_mode():
        for _ in range(blocks):
            t0 = clock()
            for _ in range(calls):
                x.mul_(y)
            per_call.append((clock() - t0) / calls)
    return statistics.median(per_call) * 1e6


# ---------------------------------------------------------------------- (b–d) closed loop
class _TimedController:
    """Wraps a controller and records the wall and the thread CPU time of every ``step``."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.network = inner.network
        self.times: list[float] = []
        self.cpu_times: list[float] = []

    def step(self, observation, reward):
        c0, t0 = time.thread_time(), time.perf_counter()
        action = self.inner.step(observation, reward)
        self.times.append(time.perf_counter() - t0)
        self.cpu_times.append(time.thread_time() - c0)
        return action


def worker(cycles: int, seed: int = 0) -> dict:
    """One ``run_one`` with the growsnn controller, timed; returns the raw figures."""
    import reproduce.runner as runner
    from reproduce.config import ExperimentConfig

    made: list[_TimedController] = []
    original = runner.make_controller

    def timed(*args, **kwargs):  # make_controller's own arguments, whatever they are
        made.append(_TimedController(original(*args, **kwargs)))
        return made[-1]

    runner.make_controller = timed
    try:
        config = ExperimentConfig(cycles=cycles, controller="growsnn")
        cpu0 = time.process_time()
        result = runner.run_one(config, seed)
        cpu_s = time.process_time() - cpu0
    finally:
        runner.make_controller = original
    lat_us = np.asarray(made[0].times) * 1e6
    cpu_us = np.asarray(made[0].cpu_times) * 1e6
    s = result.network.summary()
    return {
        "cycles": cycles,
        "physics_hz": config.env.physics_hz,
        "physics": config.env.physics,
        "wall_s": result.wall_s,
        "per_cycle_ms": result.wall_s / cycles * 1e3,
        "cpu_per_cycle_ms": cpu_s / cycles * 1e3,
        "latency_us": {
            "p50": float(np.percentile(lat_us, 50)),
            "p99": float(np.percentile(lat_us, 99)),
            "p99.9": float(np.percentile(lat_us, 99.9)),
            "max": float(lat_us.max()),
            "mean": float(lat_us.mean()),
        },
        "latency_cpu_us": {
            "p50": float(np.percentile(cpu_us, 50)),
            "p99": float(np.percentile(cpu_us, 99)),
            "p99.9": float(np.percentile(cpu_us, 99.9)),
            "max": float(cpu_us.max()),
        },
        "controller_share": float(lat_us.sum() / 1e6 / result.wall_s),
        "peak_rss_mb": rss_mb("VmHWM"),
        "final_network": {
            "neurons": s.neurons,
            "axons": s.excitatory_axons + s.inhibitory_axons,
            "dendrites": s.excitatory_dendrites,
        },
    }


def _run_worker(cycles: int) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    proc = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--worker", str(cycles)],
        capture_output=True,
        text=True,
        check=True,
        env=env,
        cwd=str(HERE.parent),
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def measure_closed_loop(cycles: int) -> tuple[list[dict], dict]:
    from sim_floor import measure_sim_cycle

    loop = _run_worker(cycles)
    floor = measure_sim_cycle(cycles, "office", loop["physics_hz"], physics=loop["physics"])
    floor_ms = floor["mean_ms"]
    lat = loop["latency_us"]
    # the loop without the controller's own time: physics (slower than the floor's, as the
    # robot drives differently and the network's work evicts pybullet's caches), recording
    rest_ms = loop["per_cycle_ms"] - lat["mean"] / 1e3
    entries = [
        _entry("closed_loop_cycle_ms", loop["per_cycle_ms"], "ms", floor_ms),
        _entry("closed_loop_cycle_cpu_ms", loop["cpu_per_cycle_ms"], "ms", floor["cpu_mean_ms"]),
        _entry("closed_loop_without_controller_ms", rest_ms, "ms", floor_ms),
        _entry("controller_latency_p50_us", lat["p50"], "us"),
        _entry("controller_latency_p99_us", lat["p99"], "us"),
        _entry("controller_latency_p99.9_us", lat["p99.9"], "us"),
        _entry("controller_latency_max_us", lat["max"], "us"),
        *(
            _entry(f"controller_latency_cpu_{q}_us", loop["latency_cpu_us"][q], "us")
            for q in ("p50", "p99", "p99.9", "max")
        ),
        _entry("peak_rss_mb", loop["peak_rss_mb"], "MB"),
    ]
    info = {k: v for k, v in loop.items() if k not in ("latency_us", "latency_cpu_us")}
    info["floor_median_ms"] = floor["median_ms"]
    info["floor_mean_ms"] = floor_ms
    info["floor_reset_s"] = floor["reset_s"]
    info["latency_mean_us"] = lat["mean"]
    # what a 1.3x loop leaves the controller per cycle, given the rest of this loop
    info["controller_budget_us"] = (1.3 * floor_ms - rest_ms) * 1e3
    return entries, info


# ---------------------------------------------------------------------- scaling
def scaling_entries(sizes: list[int], cycles: int, dense_up_to: int) -> tuple[list[dict], dict]:
    rows, fit = measure_scaling(sizes, cycles, dense_up_to)
    entries = []
    for r in rows:
        n = r["synapses"]
        size = 10 ** round(math.log10(n))
        entries.append(_entry(f"scaling_{size}_synapses_ms", r["ours_ms"], "ms", r["numpy_ms"]))
        if r["dense_ms"] is not None:
            entries.append(_entry(f"dense_{size}_synapses_ms", r["dense_ms"], "ms"))
    entries.append(_entry("scaling_loglog_slope", fit["slope"], "1"))
    return entries, {"rows": rows, **fit}


# ---------------------------------------------------------------------- tracking
class _TimedReporter:
    """Forwards the reporter hooks and adds up the wall and process CPU time spent in them,
    and the wall time of the full (generation 2) garbage collections that ran inside them: a
    full collection walks the whole heap (~0.1-0.4 s here), and whichever code allocates when
    one falls due pays for it."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.seconds = 0.0
        self.cpu_seconds = 0.0
        self.full_gc_seconds = 0.0
        self._gc_t0 = 0.0

    def _on_gc(self, phase: str, info: dict) -> None:
        if info["generation"] == 2:
            if phase == "start":
                self._gc_t0 = time.perf_counter()
            else:
                self.full_gc_seconds += time.perf_counter() - self._gc_t0

    def _timed(self, hook: str, *args) -> None:
        gc.callbacks.append(self._on_gc)
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            getattr(self.inner, hook)(*args)
        finally:
            self.seconds += time.perf_counter() - t0
            self.cpu_seconds += time.process_time() - c0
            gc.callbacks.remove(self._on_gc)

    def on_run_start(self, *args) -> None:
        self._timed("on_run_start", *args)

    def on_cycle_block(self, *args) -> None:
        self._timed("on_cycle_block", *args)

    def on_run_end(self, *args) -> None:
        self._timed("on_run_end", *args)


def measure_tracking(cycles: int, repeats: int, seed: int = 0) -> tuple[list[dict], dict]:
    """Wall seconds of ``run_one`` with a live MLflow reporter (nested under a parent run in
    a temporary sqlite store, artifacts included) and without, in ``repeats`` pairs ordered
    off-on, on-off, ...; the figure compares the means.

    Also, from the tracked runs alone, the time spent inside the reporter's hooks (all of
    tracking: reporters are called only between blocks of cycles and at the run's start and
    end): ``tracking_overhead_in_run`` = run time / (run time − hook time), the best run;
    ``tracking_overhead_in_run_cpu`` the same in process CPU time, which a loaded machine
    inflates much less. The two runs of the first figure are seconds apart on a loaded
    machine; the others are measured within one run. The tracked run is the first one this
    process logs; its reporter imports matplotlib when it is made, outside the run (since
    24a8939; before, the run's last hook did): ``reporter_setup_s`` times that, and
    ``store_setup_s`` the creation of the store and the parent run."""
    import tempfile

    from reproduce.config import ExperimentConfig
    from reproduce.runner import run_one
    from reproduce.tracking import MlflowReporter, Tracker

    config = ExperimentConfig(cycles=cycles, controller="growsnn")
    off: list[float] = []
    off_cpu: list[float] = []
    on: list[float] = []
    reporter_setup: list[float] = []
    hooks: list[float] = []
    on_cpu: list[float] = []
    hooks_cpu: list[float] = []
    hooks_gc: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        tracker = Tracker("bench", paper="bench", uri=f"sqlite:///{tmp}/mlflow.db")
        parent = tracker.start(config, {"bench": "tracking"})
        setup_s = time.perf_counter() - t0

        def untracked() -> None:
            t0, c0 = time.perf_counter(), time.process_time()
            run_one(config, seed)
            off.append(time.perf_counter() - t0)
            off_cpu.append(time.process_time() - c0)

        def tracked() -> None:
            t0 = time.perf_counter()  # (the first one imports matplotlib: once per process)
            reporter = _TimedReporter(MlflowReporter(tracker.client, tracker.experiment_id, parent))
            reporter_setup.append(time.perf_counter() - t0)
            t0, c0 = time.perf_counter(), time.process_time()
            run_one(config, seed, reporters=(reporter,))
            on.append(time.perf_counter() - t0)
            on_cpu.append(time.process_time() - c0)
            hooks.append(reporter.seconds)
            hooks_cpu.append(reporter.cpu_seconds)
            hooks_gc.append(reporter.full_gc_seconds)

        for i in range(repeats):  # off-on, on-off, ...: a steady drift cancels in the means
            for run in (untracked, tracked) if i % 2 == 0 else (tracked, untracked):
                run()
        tracker.__exit__(None, None, None)
    in_run = [w / (w - h) for w, h in zip(on, hooks, strict=True)]
    in_run_cpu = [w / (w - h) for w, h in zip(on_cpu, hooks_cpu, strict=True)]
    info = {
        "cycles": cycles,
        "off_s": off,
        "off_cpu_s": off_cpu,
        "on_s": on,
        "hook_s": hooks,
        "on_cpu_s": on_cpu,
        "hook_cpu_s": hooks_cpu,
        "hook_full_gc_s": hooks_gc,
        "store_setup_s": setup_s,
        "reporter_setup_s": reporter_setup,
    }
    best = int(np.argmin(in_run))
    cpu = int(np.argmin(in_run_cpu))
    entries = [
        _entry("tracking_overhead", statistics.mean(on), "s", statistics.mean(off)),
        _entry("tracking_overhead_cpu", statistics.mean(on_cpu), "s", statistics.mean(off_cpu)),
        _entry("tracking_overhead_in_run", on[best], "s", on[best] - hooks[best]),
        _entry("tracking_overhead_in_run_cpu", on_cpu[cpu], "s", on_cpu[cpu] - hooks_cpu[cpu]),
    ]
    return entries, info


def table1_estimate(
    loops: list[dict], worker: dict, frame: dict, tracking: dict
) -> tuple[list[dict], dict]:
    """Minutes of runs for ``python reproduce/table1.py`` with its defaults, as it runs them
    today: its 57 jobs (``reproduce.table1.table1_jobs``) in the tasks that
    ``reproduce.batch.tasks_of`` makes for ``os.cpu_count()`` workers, each task taken by
    the next free worker in that order. A task's time is its estimated CPU cost
    (``reproduce.batch.batch_cost``, whose ratios size the tasks) scaled so that a batch of
    25 kinematic growsnn runs costs what this bench measured (``loops``: the 1000-cycle
    loop of 25, times the whole-run ``worker``'s per-robot-cycle time at N = 50 over the
    1000-cycle loop's, for networks that grow and learn over 20000 cycles), plus its runs'
    checkpoints (``frame``: :func:`checkpoints.frame_costs`'s appended frame, every
    ``reproduce.resume.DEFAULT_EVERY`` cycles), plus the parent's MLflow logging of the 57
    runs (``tracking``: the tracked run's hook time per run, an upper bound for the
    baselines), spread over the workers, and the last run's. ``table1_wall_min`` from wall
    times: what it takes with each worker as busy a core as this bench's process had;
    ``table1_cpu_min`` from CPU times: what it takes on cores it has to itself. Estimated,
    not timed."""
    from reproduce.batch import batch_cost, tasks_of
    from reproduce.config import ExperimentConfig
    from reproduce.resume import DEFAULT_EVERY
    from reproduce.table1 import table1_jobs

    workers = os.cpu_count() or 1
    row = {(r["loop"], r["physics"], r["n"]): r for r in loops}
    loop25, loop50 = row["batch", "kinematic", 25], row["batch", "kinematic", 50]
    config = ExperimentConfig()  # Table 1's defaults: kinematic growsnn runs of 20000 cycles
    frames = len(range(DEFAULT_EVERY, config.cycles, DEFAULT_EVERY))
    jobs = table1_jobs(config, 50, 5)
    tasks = tasks_of(jobs, workers, batch=True)
    # per robot-cycle (µs) of the batch of 25, by clock: the loop's, grown as the worker's
    robot_cycle_us = {
        "wall": 1e6 / loop25["rate"] * loop50["rate"] / worker["rate"],
        "cpu": loop25["cpu_us"] * worker["cpu_us"] / loop50["cpu_us"],
    }
    frame_s = {"wall": frame["ms"] / 1e3, "cpu": frame["cpu_ms"] / 1e3}
    log_s = {"wall": min(tracking["hook_s"]), "cpu": min(tracking["hook_cpu_s"])}
    entries, info = [], {"workers": workers, "frames_per_run": frames}
    for clock in ("wall", "cpu"):
        scale = 25e-6 * robot_cycle_us[clock] / batch_cost(config, 25, cycles=1)
        costs = [
            scale * batch_cost(c, len(seeds)) + len(seeds) * frames * frame_s[clock]
            for c, seeds in tasks
        ]
        free = [0.0] * workers
        for cost in costs:
            heapq.heapreplace(free, free[0] + cost)
        total_s = max(free) + len(jobs) * log_s[clock] / workers + log_s[clock]
        entries.append(_entry(f"table1_{clock}_min", total_s / 60.0, "min"))
        info[clock] = {
            "tasks": [
                [c.controller, len(seeds), cost]
                for (c, seeds), cost in zip(tasks, costs, strict=True)
            ],
            "batch_25_us_per_robot_cycle": robot_cycle_us[clock],
            "checkpoint_frame_s": frame_s[clock],
            "logging_per_run_s": log_s[clock],
            "workers_busy_s": sorted(free),
        }
    return entries, info


# ---------------------------------------------------------------------- runs stepped together
@dataclass(frozen=True)
class Target:
    """A speed target of runs stepped together: a figure's ``field`` (``"value"`` or
    ``"ratio"``) ``op`` ``bound``."""

    field: str
    op: str
    bound: float
    unit: str

    def met(self, entry: dict) -> bool | None:
        x = entry[self.field]
        if x is None:
            return None
        return x <= self.bound if self.op == "<=" else x >= self.bound

    def text(self) -> str:
        return f"{self.field} {self.op} {self.bound:g}{self.unit}"


#: robot-cycles per second of the population against runs stepped one at a time, by physics
SPEEDUP = {"kinematic": 5.0, "dynamic": 1.5}
#: the targets of runs stepped together, by figure name
BATCH_TARGETS: dict[str, Target] = {
    **{
        f"population_{mode}_{n}_robot_cycles_per_s": Target("ratio", ">=", x, "x")
        for mode, x in SPEEDUP.items()
        for n in BATCH_SIZES
    },
    "network_us_per_run_cycle": Target("value", "<=", 10.0, " us"),
    "population_cycle_latency_p99.9_ms": Target("value", "<=", 10.0, " ms"),
    "population_step_latency_p99.9_ms": Target("value", "<=", 10.0, " ms"),
    "worker_kinematic_50_peak_rss_mb": Target("value", "<=", 500.0, " MB"),
    f"worker_dynamic_{MAX_DYNAMIC_BATCH}_peak_rss_mb": Target("value", "<=", 500.0, " MB"),
}


def measure_batches(cycles: int, repeats: int, worker_cycles: int) -> tuple[list[dict], dict]:
    """Runs stepped one at a time and together, side by side (``bench/batch_loop.py``): the
    loops of :func:`batch_loop.measure_loops` in both physics modes at N = 1, 10, 25, 50
    (``cycles`` cycles, ``repeats`` interleaved repeats, medians); the kinematic batch of 50
    with the garbage collector as the runner sets it and with Python's defaults
    (:func:`batch_loop.measure_collector`, as many cycles and repeats); two full-size worker
    processes (:func:`batch_loop.worker`, ``worker_cycles`` cycles: 50 kinematic runs, and
    the largest dynamic batch a worker is given, ``reproduce.batch.MAX_DYNAMIC_BATCH``); and
    the floors under the kinematic world's geometry (``bench/c_floor.py``) on the path of the
    kinematic batch of 50."""
    solo, runs = measure_loops(MODES, BATCH_SIZES, cycles, repeats)
    rows = loop_table(solo, runs)
    collector = measure_collector("kinematic", 50, cycles, repeats)
    path = runs["kinematic", 50][-1]["path"]
    floors = measure_floors(path, config_of("kinematic", cycles).env, repeats=3)
    kin = batch_worker("kinematic", 50, worker_cycles)
    dyn = batch_worker("dynamic", MAX_DYNAMIC_BATCH, worker_cycles)
    row = {(r["loop"], r["physics"], r["n"]): r for r in rows}
    alone = {m: row["alone", m, 1]["rate"] for m in MODES}
    c_us = floors["c"]["us"] if floors["c"] else None
    pyb_us = floors["pybullet"]["us"]
    per_s = "1/s"
    entries = [
        _entry("alone_dynamic_robot_cycles_per_s", alone["dynamic"], per_s),
        _entry("alone_kinematic_robot_cycles_per_s", alone["kinematic"], per_s, alone["dynamic"]),
    ]
    for mode in MODES:
        for n in BATCH_SIZES:
            rate = row["batch", mode, n]["rate"]
            name = f"population_{mode}_{n}_robot_cycles_per_s"
            entries.append(_entry(name, rate, per_s, alone[mode]))
    kin50, dyn50 = row["batch", "kinematic", 50], row["batch", "dynamic", 50]
    entries += [
        _entry("population_kinematic_50_us_per_robot_cycle", 1e6 / kin50["rate"], "us", c_us),
        _entry("physics_kinematic_50_us_per_robot_cycle", kin50["physics_mean_us"], "us", c_us),
        _entry("physics_kinematic_50_cpu_us_per_robot_cycle", kin50["physics_cpu_us"], "us"),
        _entry("physics_dynamic_50_us_per_robot_cycle", dyn50["physics_mean_us"], "us"),
        _entry("physics_dynamic_50_cpu_us_per_robot_cycle", dyn50["physics_cpu_us"], "us"),
        _entry("floor_pybullet_us_per_robot_cycle", pyb_us, "us", c_us),
    ]
    if c_us is not None:
        entries.append(_entry("floor_c_us_per_robot_cycle", c_us, "us"))
    entries += [
        _entry("network_us_per_run_cycle", kin["network_mean_us"], "us"),
        _entry("network_median_us_per_run_cycle", kin["network_us"], "us"),
        *(
            _entry(f"population_{what}_latency_{q}_ms", kin[key][q], "ms")
            for what, key in (
                ("cycle", "loop_ms"),
                ("cycle_cpu", "loop_cpu_ms"),
                ("step", "population_ms"),
            )  # fmt: skip
            for q in ("p50", "p99.9", "max")
        ),
        _entry("worker_kinematic_50_peak_rss_mb", kin["peak_rss_mb"], "MB"),
        _entry(f"worker_dynamic_{MAX_DYNAMIC_BATCH}_peak_rss_mb", dyn["peak_rss_mb"], "MB"),
        *collector_entries(collector, kin),
    ]
    info = {
        "cycles": cycles,
        "repeats": repeats,
        "loops": rows,
        "collector": collector,
        "floors": floors,
        "workers": {"kinematic_50": kin, f"dynamic_{MAX_DYNAMIC_BATCH}": dyn},
        "worker_cycles": worker_cycles,
    }
    return entries, info


def collector_entries(collector: dict, kin: dict) -> list[dict]:
    """The kinematic batch of 50 with the garbage collector as the runner sets it against
    Python's defaults (:func:`batch_loop.measure_collector`): the latency of one whole cycle,
    the longest full collection, the robot-cycles per second; and from the 20000-cycle
    worker (the runner's setting), its memory after its last block of 1000 cycles against
    its first: the resident MB against the first block's plus the records written since
    (each cycle's row of 50 runs' records), and the objects the collector tracks."""
    ours, default = collector["runner"], collector["default"]
    (first, rss0, objects0), (last, rss1, objects1) = kin["memory"][0], kin["memory"][-1]
    row_bytes = sum(np.dtype(t).itemsize for t in CYCLE_COLUMNS.values())
    records_mb = 50 * (last - first) * row_bytes / 2**20
    latency, full_gc = ours["loop_ms"], ours["full_gc"]["max_ms"]
    return [
        *(
            _entry(f"collector_50_cycle_latency_{q}_ms", latency[q], "ms", default["loop_ms"][q])
            for q in ("p50", "p99.9", "max")
        ),
        _entry("collector_50_full_gc_max_ms", full_gc, "ms", default["full_gc"]["max_ms"]),
        _entry("collector_50_robot_cycles_per_s", ours["rate"], "1/s", default["rate"]),
        _entry("worker_kinematic_50_rss_end_mb", rss1, "MB", rss0 + records_mb),
        _entry("worker_kinematic_50_gc_objects_end", float(objects1), "1", float(objects0)),
    ]


def measure_checkpoints(
    cycles: int, every: int, repeats: int, runs: int
) -> tuple[list[dict], dict]:
    """Checkpoints appended as frames against rewritten with all records so far
    (``bench/checkpoints.py``): one run's checkpoint writes at each checkpoint cycle of a
    ``cycles``-cycle run (every ``every``, ``repeats`` alternated repeats), and a batch of
    ``runs`` runs of ``cycles`` cycles without checkpoints and with them by each path."""
    frames = frame_costs(cycles, every, repeats)
    batches = batch_costs(runs, cycles, every)
    new, old, none = frames["append"], frames["rewrite"], batches["none"]
    entries = [
        _entry("checkpoint_write_ms", new["ms"], "ms", old["ms"]),
        _entry("checkpoint_write_cpu_ms", new["cpu_ms"], "ms", old["cpu_ms"]),
        _entry("checkpoint_mb_per_run", new["bytes"] / 1e6, "MB", old["bytes"] / 1e6),
        *(
            _entry(f"batch_checkpoints_{how}_wall_s", batches[how]["wall_s"], "s", none["wall_s"])
            for how in ("append", "rewrite")
        ),
    ]
    info = {"cycles": cycles, "every": every, "runs": runs, "frames": frames, "batches": batches}
    return entries, info


# ---------------------------------------------------------------------- main
def _fmt(x: float | None) -> str:
    if x is None:
        return "-"
    return f"{x:.3g}" if abs(x) < 100 else f"{x:.0f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short runs (a few minutes)")
    ap.add_argument("--out", default=str(HERE / "out"), help="directory for bench.json")
    ap.add_argument("--worker", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    if args.worker is not None:
        print(json.dumps(worker(args.worker)))
        return 0
    warm_up()  # torch's one-off costs, before anything is timed
    t_start = time.perf_counter()
    load_start = os.getloadavg()
    net_cycles, repeats = (500, 3) if args.quick else (2000, 5)
    loop_cycles = 2000 if args.quick else 20000
    cycle_entry, size = measure_network_cycle(net_cycles, repeats)
    loop_entries, loop_info = measure_closed_loop(loop_cycles)
    sizes = [10**3, 10**4, 10**5] if args.quick else [10**3, 10**4, 10**5, 10**6]
    scale_entries, scale_info = scaling_entries(sizes, 100 if args.quick else 200, 10**4)
    # the paper's run length in the full bench: the reporter's cost is mostly per run
    track_entries, track_info = measure_tracking(*((1000, 1) if args.quick else (20000, 2)))
    batch_entries, batch_info = measure_batches(
        *((100, 1, 300) if args.quick else (1000, 3, 20000))
    )
    ckpt_entries, ckpt_info = measure_checkpoints(
        *((2000, 200, 1, 5) if args.quick else (20000, 2000, 3, 25))
    )
    t1_entries, t1_info = table1_estimate(
        batch_info["loops"],
        batch_info["workers"]["kinematic_50"],
        ckpt_info["frames"]["append"],
        track_info,
    )
    op_floor = _entry(
        "network_cycle_op_floor_us", size["torch_ops_per_cycle"] * size["one_op_us"], "us"
    )
    entries = [cycle_entry, op_floor, *loop_entries, *scale_entries, *track_entries, *t1_entries]
    entries += batch_entries + ckpt_entries
    verdicts = {
        e["name"]: {
            "target": BATCH_TARGETS[e["name"]].text(),
            "met": BATCH_TARGETS[e["name"]].met(e),
        }
        for e in batch_entries
        if e["name"] in BATCH_TARGETS
    }
    for e in entries:
        for k in ("value", "baseline", "ratio"):
            if e[k] is not None and not math.isfinite(e[k]):
                raise RuntimeError(f"{e['name']}: {k} = {e[k]}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    meta = {
        "quick": args.quick,
        "machine": " ".join(os.uname()),
        "nproc": os.cpu_count(),
        "loadavg_start": load_start,
        "loadavg": os.getloadavg(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "network": size,
        "network_cycles_timed": net_cycles * repeats,
        "closed_loop": loop_info,
        "scaling": scale_info,
        "tracking": track_info,
        "table1_estimate": t1_info,
        "batches": batch_info,
        "checkpoints": ckpt_info,
        "targets": verdicts,
        "bench_wall_s": time.perf_counter() - t_start,
    }
    (out / "bench.json").write_text(json.dumps({"figures": entries, "meta": meta}, indent=2))
    print(
        f"network: {size['neurons']} neurons, {size['axons']} axons, "
        f"{size['dendrites']} dendrites, {size['layers']} layers, "
        f"{size['torch_ops_per_cycle']} torch ops per cycle at >= {size['one_op_us']:.2f} us; "
        f"closed loop {loop_cycles} cycles at {loop_info['physics_hz']} Hz physics"
    )
    print(f"{'figure':<44}{'value':>10} {'unit':<5}{'baseline':>10}{'ratio':>8}  target")
    for e in entries:
        target = TARGETS.get(e["name"], "")
        if e["name"] in verdicts:
            v = verdicts[e["name"]]
            target = f"{v['target']}: " + {True: "met", False: "NOT met", None: "-"}[v["met"]]
        print(
            f"{e['name']:<44}{_fmt(e['value']):>10} {e['unit']:<5}{_fmt(e['baseline']):>10}"
            f"{_fmt(e['ratio']):>8}  {target}"
        )
    print(
        f"runs stepped together: {batch_info['cycles']} cycles per loop, median of "
        f"{batch_info['repeats']}; ratios to alone dynamic / alone in the same mode"
    )
    print_loop_table(batch_info["loops"])
    load = "/".join(f"{x:.2f}" for x in load_start), "/".join(f"{x:.2f}" for x in meta["loadavg"])
    print(f"load average (1/5/15 min) {load[0]} at the start, {load[1]} at the end")
    print(f"wrote {out / 'bench.json'} in {meta['bench_wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
