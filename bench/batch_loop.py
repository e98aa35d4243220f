"""The whole closed loop, runs stepped one at a time against runs stepped together.

    python bench/batch_loop.py [--cycles C] [--repeats R] [--modes M,..] [--sizes N,..] [--quick]

Prints robot-cycles per second (run-cycles per wall second) of

- ``alone``: one run at a time, the loop of ``reproduce.runner.run_cycles`` with one
  ``PeoplebotWanderEnv`` and one controller (what every run did before batches), in each
  physics mode;
- ``batch N``: N runs of the same config stepped together (``reproduce.batch.step_batch``:
  one ``PeoplebotWanderVectorEnv``, one ``Population``, coding on ``[N, ...]`` arrays), in
  each physics mode, at N = 1, 10, 25 and 50 (``--modes``, ``--sizes``: fewer);

each as a ratio to ``alone`` dynamic (how every run was stepped before batches and the
kinematic world) and to ``alone`` in the same mode, and as the process CPU time per
robot-cycle (less moved than the wall clock by other jobs on a shared machine; "x dyn" is nan
without the dynamic mode).
Every measurement is C cycles of the default Table 1 config (growsnn, growth and learning
live, fresh networks), seeds 0..N-1, env built and warm-up done before the clock starts;
the measurements are interleaved and repeated R times, and the median is shown (the machine
may be shared: compare the ratios, not the absolute figures). Per batch: the network's share
(``Population.step``, µs per run-cycle), the physics' (``env.step``, µs per robot-cycle: the
median cycle's wall time, and the mean CPU time), the latency of one ``Population.step``
(p50 / p99.9 / max over all repeats, ms), the latency of one whole loop cycle (p99.9, ms:
coding, network, physics and records), and the peak resident memory of a fresh process (as a
worker is) that steps 50 cycles of that batch (MB). Single-threaded torch, as in a worker.
Nothing here asserts a speed. ``bench/run.py`` takes its figures from the same functions
(:func:`measure_loops`, :func:`loop_table`, :func:`worker`).
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import math
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # reproduce/ when not installed

from growsnn_torch import warm_up  # noqa: E402
from reproduce import resume  # noqa: E402
from reproduce.batch import start_batch, step_batch  # noqa: E402
from reproduce.config import ExperimentConfig  # noqa: E402
from reproduce.runner import (  # noqa: E402
    Reporter,
    RunRecords,
    loop_gc,
    make_controller,
    run_cycles,
)
from sim import PeoplebotWanderEnv  # noqa: E402

SIZES = (1, 10, 25, 50)
MODES = ("dynamic", "kinematic")


def config_of(physics: str, cycles: int) -> ExperimentConfig:
    return ExperimentConfig(cycles=cycles).with_overrides([f"physics={physics}"])


def rss_mb(field: str = "VmRSS") -> float:
    """Resident memory of this process (MB): now (``VmRSS``) or at its peak (``VmHWM``; the
    peak of this process image alone, where ``getrusage``'s ``ru_maxrss`` keeps the parent's
    peak across ``fork`` and ``exec``)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(f"{field}:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def alone(physics: str, cycles: int) -> tuple[float, float]:
    """Robot-cycles per second of one run stepped alone (seed 0), and its CPU µs per cycle."""
    config = config_of(physics, cycles)
    env = PeoplebotWanderEnv(config.env)
    try:
        warm_up(config.network)
        controller = make_controller(config, 0)
        obs, _ = env.reset(seed=0)
        state = resume.LoopState(env, controller, 0, obs, 0.0, {}, 0.0)
        records = RunRecords.empty(cycles, config.record_every)
        t0, c0 = time.perf_counter(), time.process_time()
        run_cycles(env, controller, state, records, config.record_every, cycles, [])
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        env.close()
    return cycles / wall, 1e6 * cpu / cycles


def _timed(
    fn: Callable[..., Any],
    into: list[float],
    starts: list[float] | None = None,
    cpu: list[float] | None = None,
    cpu_starts: list[float] | None = None,
) -> Callable[..., Any]:
    """``fn``, appending each call's wall time to ``into``, and where given its wall-clock
    start to ``starts``, its process CPU time to ``cpu``, the thread CPU clock at its start
    to ``cpu_starts``."""

    def call(*args: Any) -> Any:
        if cpu_starts is not None:
            cpu_starts.append(time.thread_time())
        t, c = time.perf_counter(), time.process_time()
        out = fn(*args)
        into.append(time.perf_counter() - t)
        if starts is not None:
            starts.append(t)
        if cpu is not None:
            cpu.append(time.process_time() - c)
        return out

    return call


class FullCollections:
    """While its ``with`` block runs: the wall time (s) of each full (generation 2) garbage
    collection, in ``seconds``."""

    def __init__(self) -> None:
        self.seconds: list[float] = []
        self._t0 = 0.0

    def _on_gc(self, phase: str, info: dict[str, int]) -> None:
        if info["generation"] == 2:
            if phase == "start":
                self._t0 = time.perf_counter()
            else:
                self.seconds.append(time.perf_counter() - self._t0)

    def __enter__(self) -> FullCollections:
        gc.callbacks.append(self._on_gc)
        return self

    def __exit__(self, *exc: object) -> None:
        gc.callbacks.remove(self._on_gc)


class MemoryTrace(Reporter):
    """Samples the process's resident memory (MB) and the objects the garbage collector
    tracks (outside those frozen, ``gc.freeze``) after each block of a batch's cycles
    (``samples``: (cycles done, MB, objects))."""

    def __init__(self) -> None:
        self.samples: list[tuple[int, float, int]] = []

    def on_cycle_block(self, records: RunRecords, start: int, end: int) -> None:
        if not self.samples or self.samples[-1][0] != end:  # (called once per run)
            self.samples.append((end, rss_mb(), len(gc.get_objects())))


def batched(
    physics: str, n: int, cycles: int, collector: bool = True, trace: MemoryTrace | None = None
) -> dict[str, Any]:
    """One batch of ``n`` runs: robot-cycles per second (wall), the process CPU µs per
    robot-cycle, the population's and the env's per-cycle times (s), the env's CPU µs per
    robot-cycle, each whole cycle's wall and thread CPU time (s: coding, network, physics and
    records, from one population step's start to the next's), the wall time of each full
    garbage collection (s), and the robots' path (``[cycles + 1, n, 3]``: start pose, then
    (x, y, yaw) after each cycle). ``collector``: with the garbage collector set as the
    runner sets it for a batch (``reproduce.runner.loop_gc``), else Python's defaults;
    ``trace``: sampled after each block of 1000 cycles."""
    batch = start_batch(config_of(physics, cycles), range(n))
    network: list[float] = []
    starts: list[float] = []
    cpu_starts: list[float] = []
    physics_: list[float] = []
    physics_cpu: list[float] = []
    # (instance attributes: step_batch looks the methods up on the objects)
    batch.population.step = _timed(  # type: ignore[method-assign]
        batch.population.step, network, starts, cpu_starts=cpu_starts
    )
    batch.env.step = _timed(batch.env.step, physics_, cpu=physics_cpu)  # type: ignore[method-assign]
    setting = loop_gc() if collector else contextlib.nullcontext()
    try:
        with FullCollections() as full, setting:
            t0, c0 = time.perf_counter(), time.process_time()
            step_batch(batch, [trace] if trace is not None else [])
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        batch.env.close()
    c = batch.records.cycle
    path = np.concatenate(
        [batch.records.start_pose[None], np.stack([c["x"].T, c["y"].T, c["yaw"].T], axis=-1)]
    )
    return {
        "rate": n * cycles / wall,
        "cpu": 1e6 * cpu / (n * cycles),
        "network": network,
        "physics": physics_,
        "physics_cpu": 1e6 * sum(physics_cpu) / (n * cycles),
        "loop": np.diff(starts),
        "loop_cpu": np.diff(cpu_starts),
        "full_gc": full.seconds,
        "path": path,
    }


def quantiles_ms(seconds: Sequence[float] | np.ndarray) -> dict[str, float]:
    """p50, p99.9 and max of durations in seconds, as ms."""
    ms = 1e3 * np.asarray(seconds, np.float64)
    return {
        "p50": float(np.median(ms)),
        "p99.9": float(np.quantile(ms, 0.999)),
        "max": float(ms.max()),
    }


def batch_figures(done: Sequence[dict[str, Any]], n: int) -> dict[str, Any]:
    """The figures of one batch size from its measurements ``done`` (:func:`batched`, one per
    repeat): medians over the repeats of the rates, medians (``*_us``) and means
    (``*_mean_us``) of the per-cycle times over all cycles, per run-cycle (network) or
    robot-cycle (physics), and the latencies of one population step (``population_ms``),
    one whole cycle (``loop_ms``) and its thread CPU time (``loop_cpu_ms``), and the full
    garbage collections (``full_gc``: how many in all repeats, the longest in ms)."""
    net = np.concatenate([d["network"] for d in done])
    full_gc = [s for d in done for s in d["full_gc"]]
    phys = np.concatenate([d["physics"] for d in done])
    return {
        "n": n,
        "rate": statistics.median(d["rate"] for d in done),
        "cpu_us": statistics.median(d["cpu"] for d in done),
        "network_us": 1e6 * float(np.median(net)) / n,
        "network_mean_us": 1e6 * float(net.mean()) / n,
        "physics_us": 1e6 * float(np.median(phys)) / n,
        "physics_mean_us": 1e6 * float(phys.mean()) / n,
        "physics_cpu_us": statistics.median(d["physics_cpu"] for d in done),
        "population_ms": quantiles_ms(net),
        "loop_ms": quantiles_ms(np.concatenate([d["loop"] for d in done])),
        "loop_cpu_ms": quantiles_ms(np.concatenate([d["loop_cpu"] for d in done])),
        "full_gc": {"count": len(full_gc), "max_ms": 1e3 * max(full_gc, default=0.0)},
    }


def worker(physics: str, n: int, cycles: int) -> dict[str, Any]:
    """One batch of ``n`` runs of ``cycles`` cycles in a fresh process, as a worker steps it
    (records sized for ``cycles``, the garbage collector set as the runner sets it):
    :func:`batch_figures` of it, its resident memory at the end (``rss_mb``) and at its peak
    (``peak_rss_mb``, MB), and ``memory``: (cycles done, MB, objects the collector tracks
    outside those frozen at the start) after each block of 1000 cycles
    (:class:`MemoryTrace`)."""
    out = subprocess.run(
        [sys.executable, __file__, "--worker-of", physics, str(n), "--cycles", str(cycles)],
        capture_output=True, text=True, check=True,
        env=dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1"),
    ).stdout  # fmt: skip
    return json.loads(out.strip().splitlines()[-1])


def measure_loops(
    modes: Sequence[str], sizes: Sequence[int], cycles: int, repeats: int
) -> tuple[dict[str, list[tuple[float, float]]], dict[tuple[str, int], list[dict[str, Any]]]]:
    """Every loop ``repeats`` times, interleaved (per repeat, per mode: alone, then each
    batch size): the :func:`alone` figures by mode, the :func:`batched` ones by (mode, N)."""
    solo: dict[str, list[tuple[float, float]]] = {m: [] for m in modes}
    runs: dict[tuple[str, int], list[dict[str, Any]]] = {(m, n): [] for m in modes for n in sizes}
    for _ in range(repeats):
        for mode in modes:
            solo[mode].append(alone(mode, cycles))
            for n in sizes:
                runs[mode, n].append(batched(mode, n, cycles))
    return solo, runs


def measure_collector(physics: str, n: int, cycles: int, repeats: int) -> dict[str, Any]:
    """A batch of ``n`` runs (``cycles`` cycles) with the garbage collector set as the runner
    sets it (``runner``) and with Python's defaults (``default``), alternated ``repeats``
    times: :func:`batch_figures` of each."""
    done: dict[str, list[dict[str, Any]]] = {"runner": [], "default": []}
    for i in range(repeats):
        for key in ("runner", "default") if i % 2 == 0 else ("default", "runner"):
            done[key].append(batched(physics, n, cycles, collector=key == "runner"))
    return {key: batch_figures(runs, n) for key, runs in done.items()}


def loop_table(
    solo: dict[str, list[tuple[float, float]]], runs: dict[tuple[str, int], list[dict[str, Any]]]
) -> list[dict[str, Any]]:
    """One row per loop, alone and batched (:func:`batch_figures`, with ``loop`` and
    ``physics``), each with its rate's ratio to alone dynamic (``x_dynamic``, nan without
    it) and to alone in its mode (``x_mode``)."""
    base = {m: statistics.median(r for r, _ in v) for m, v in solo.items()}
    dyn = base.get("dynamic", math.nan)
    rows: list[dict[str, Any]] = []
    for mode, done in solo.items():
        cpu = statistics.median(c for _, c in done)
        rows.append({"loop": "alone", "physics": mode, "n": 1, "rate": base[mode], "cpu_us": cpu})
        for (m, n), batches in runs.items():
            if m == mode:
                rows.append({"loop": "batch", "physics": m, **batch_figures(batches, n)})
    for row in rows:
        row["x_dynamic"] = row["rate"] / dyn
        row["x_mode"] = row["rate"] / base[row["physics"]]
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cycles", type=int, default=300, help="cycles per measurement")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved repeats")
    parser.add_argument("--modes", default=",".join(MODES), help="physics modes, comma-separated")
    parser.add_argument("--sizes", default=",".join(map(str, SIZES)), help="batch sizes N")
    parser.add_argument("--quick", action="store_true", help="a smoke run: 30 cycles, N = 1, 3")
    parser.add_argument("--worker-of", nargs=2, metavar=("PHYSICS", "N"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    if args.worker_of:  # (the child of worker)
        mode, n = args.worker_of[0], int(args.worker_of[1])
        trace = MemoryTrace()
        figures = batch_figures([batched(mode, n, args.cycles, trace=trace)], n)
        memory = {"rss_mb": rss_mb(), "peak_rss_mb": rss_mb("VmHWM"), "memory": trace.samples}
        print(json.dumps({**figures, **memory}))
        return
    modes = tuple(args.modes.split(","))
    if not modes or any(m not in MODES for m in modes):
        parser.error(f"--modes={args.modes!r}; expected some of {','.join(MODES)}")
    try:
        sizes = tuple(int(n) for n in args.sizes.split(","))
    except ValueError:
        parser.error(f"--sizes={args.sizes!r}; expected comma-separated ints")
    if any(n < 1 for n in sizes):
        parser.error(f"--sizes={args.sizes!r}; expected batch sizes >= 1")
    cycles, repeats = args.cycles, args.repeats
    if args.quick:
        modes, sizes, cycles, repeats = MODES, (1, 3), 30, 1
    rows = loop_table(*measure_loops(modes, sizes, cycles, repeats))
    memory = {(m, n): worker(m, n, min(cycles, 50))["peak_rss_mb"] for m in modes for n in sizes}
    print(f"{cycles} cycles per measurement, median of {repeats}; ratios to alone dynamic / "
          f"alone in the same mode")  # fmt: skip
    print_loop_table(rows, memory)


def print_loop_table(
    rows: Sequence[dict[str, Any]], memory: dict[tuple[str, int], float] | None = None
) -> None:
    """:func:`loop_table`'s rows as a table, with each batch's worker MB where ``memory``
    gives them (by physics and N)."""
    head = ("loop", "robot-cycles/s", "x dyn", "x mode", "CPU us/robot", "net us/run",
            "phys us/robot", "phys CPU us", "pop p50 ms", "pop p99.9 ms", "pop max ms",
            "loop p99.9 ms") + (("worker MB",) if memory is not None else ())  # fmt: skip
    print("  ".join(f"{h:>13}" for h in head))
    for r in rows:
        name = f"{r['loop']} {r['physics'][:3]}" + (f" {r['n']}" if r["loop"] == "batch" else "")
        row: tuple[Any, ...] = (name, r["rate"], r["x_dynamic"], r["x_mode"], r["cpu_us"])
        if r["loop"] == "batch":
            pop = r["population_ms"]
            row += (r["network_us"], r["physics_us"], r["physics_cpu_us"], pop["p50"],
                    pop["p99.9"], pop["max"], r["loop_ms"]["p99.9"])  # fmt: skip
            if memory is not None:
                row += (memory[r["physics"], r["n"]],)
        print("  ".join(f"{v:>13.4g}" if not isinstance(v, str) else f"{v:>13}" for v in row))


if __name__ == "__main__":
    main()
