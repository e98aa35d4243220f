"""The whole closed loop, runs stepped one at a time against runs stepped together.

    python bench/batch_loop.py [--cycles C] [--repeats R] [--modes M,..] [--sizes N,..] [--quick]

Prints robot-cycles per second (run-cycles per wall second) of

- ``alone``: one run at a time, the loop of ``reproduce.runner.run_cycles`` with one
  ``PeoplebotWanderEnv`` and one controller (what every run did before batches), in each
  physics mode;
- ``batch N``: N runs of the same config stepped together (``reproduce.batch.step_batch``:
  one ``PeoplebotWanderVectorEnv``, one ``Population``, coding on ``[N, ...]`` arrays), in
  each physics mode, at N = 1, 10, 25 and 50 (``--modes``, ``--sizes``: fewer);

each as a ratio to ``alone`` dynamic (today's default run) and to ``alone`` in the same mode,
and as the process CPU time per robot-cycle (less moved than the wall clock by other jobs on a
shared machine; "x dyn" is nan without the dynamic mode).
Every measurement is C cycles of the default Table 1 config (growsnn, growth and learning
live, fresh networks), seeds 0..N-1, env built and warm-up done before the clock starts;
the measurements are interleaved and repeated R times, and the median is shown (the machine
may be shared: compare the ratios, not the absolute figures). Per batch: the network's share
(``Population.step``, µs per run-cycle), the physics' (``env.step``, µs per robot-cycle: the
median cycle's wall time, and the mean CPU time), the
latency of one population cycle (p50 / p99.9 / max over all repeats, ms), the latency of one
whole loop cycle (p99.9, ms: coding, network, physics and records), and the resident memory
of a fresh process (as a worker is) after 50 cycles of that batch (MB). Single-threaded
torch, as in a worker. Nothing here asserts a speed.
"""

from __future__ import annotations

import argparse
import math
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # reproduce/ when not installed

from growsnn_torch import warm_up  # noqa: E402
from reproduce import resume  # noqa: E402
from reproduce.batch import start_batch, step_batch  # noqa: E402
from reproduce.config import ExperimentConfig  # noqa: E402
from reproduce.runner import RunRecords, make_controller, run_cycles  # noqa: E402
from sim import PeoplebotWanderEnv  # noqa: E402

SIZES = (1, 10, 25, 50)
MODES = ("dynamic", "kinematic")


def config_of(physics: str, cycles: int) -> ExperimentConfig:
    return ExperimentConfig(cycles=cycles).with_overrides([f"physics={physics}"])


def rss_mb() -> float:
    """Resident memory of this process now (MB)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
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
) -> Callable[..., Any]:
    def call(*args: Any) -> Any:
        t, c = time.perf_counter(), time.process_time()
        out = fn(*args)
        into.append(time.perf_counter() - t)
        if starts is not None:
            starts.append(t)
        if cpu is not None:
            cpu.append(time.process_time() - c)
        return out

    return call


def batched(physics: str, n: int, cycles: int) -> dict[str, Any]:
    """One batch of ``n`` runs: robot-cycles per second, the population's and the env's
    per-cycle times (s), the RSS after it."""
    batch = start_batch(config_of(physics, cycles), range(n))
    network: list[float] = []
    starts: list[float] = []
    physics_: list[float] = []
    physics_cpu: list[float] = []
    # (instance attributes: step_batch looks the methods up on the objects)
    batch.population.step = _timed(batch.population.step, network, starts)  # type: ignore[method-assign,union-attr]
    batch.env.step = _timed(batch.env.step, physics_, cpu=physics_cpu)  # type: ignore[method-assign]
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        step_batch(batch)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        batch.env.close()
    loop = np.diff(starts)  # one whole cycle: coding, network, physics, records
    return {
        "rate": n * cycles / wall,
        "cpu": 1e6 * cpu / (n * cycles),
        "network": network,
        "physics": physics_,
        "physics_cpu": 1e6 * sum(physics_cpu) / (n * cycles),
        "loop": loop,
    }


def worker_rss(physics: str, n: int, cycles: int) -> float:
    """RSS (MB) of a fresh process (as a worker is) after ``cycles`` cycles of a batch of ``n``."""
    out = subprocess.run(
        [sys.executable, __file__, "--rss-of", physics, str(n), "--cycles", str(cycles)],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    return float(out.split()[-1])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cycles", type=int, default=300, help="cycles per measurement")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved repeats")
    parser.add_argument("--modes", default=",".join(MODES), help="physics modes, comma-separated")
    parser.add_argument("--sizes", default=",".join(map(str, SIZES)), help="batch sizes N")
    parser.add_argument("--quick", action="store_true", help="a smoke run: 30 cycles, N = 1, 3")
    parser.add_argument("--rss-of", nargs=2, metavar=("PHYSICS", "N"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    if args.rss_of:  # (the child of worker_rss)
        mode, n = args.rss_of[0], int(args.rss_of[1])
        batch = start_batch(config_of(mode, args.cycles), range(n))
        step_batch(batch)
        print(rss_mb())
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
    solo: dict[str, list[tuple[float, float]]] = {m: [] for m in modes}
    runs: dict[tuple[str, int], list[dict[str, Any]]] = {(m, n): [] for m in modes for n in sizes}
    for _ in range(repeats):
        for mode in modes:
            solo[mode].append(alone(mode, cycles))
            for n in sizes:
                runs[mode, n].append(batched(mode, n, cycles))
    memory = {(m, n): worker_rss(m, n, min(cycles, 50)) for m in modes for n in sizes}
    base = {m: statistics.median(r for r, _ in v) for m, v in solo.items()}
    base_cpu = {m: statistics.median(c for _, c in v) for m, v in solo.items()}
    dyn = base.get("dynamic", math.nan)
    print(f"{cycles} cycles per measurement, median of {repeats}; ratios to alone dynamic / "
          f"alone in the same mode")  # fmt: skip
    head = ("loop", "robot-cycles/s", "x dyn", "x mode", "CPU us/robot", "net us/run",
            "phys us/robot", "phys CPU us", "pop p50 ms", "pop p99.9 ms", "pop max ms",
            "loop p99.9 ms", "worker MB")  # fmt: skip
    print("  ".join(f"{h:>13}" for h in head))
    for mode in modes:
        row = (f"alone {mode[:3]}", base[mode], base[mode] / dyn, 1.0, base_cpu[mode])
        print("  ".join(f"{v:>13.4g}" if not isinstance(v, str) else f"{v:>13}" for v in row))
        for n in sizes:
            done = runs[mode, n]
            rate = statistics.median(d["rate"] for d in done)
            net = np.concatenate([d["network"] for d in done])
            phys = np.concatenate([d["physics"] for d in done])
            loop = np.concatenate([d["loop"] for d in done])
            row = (
                f"batch {mode[:3]} {n}",
                rate,
                rate / dyn,
                rate / base[mode],
                statistics.median(d["cpu"] for d in done),
                1e6 * float(np.median(net)) / n,
                1e6 * float(np.median(phys)) / n,
                statistics.median(d["physics_cpu"] for d in done),
                1e3 * float(np.median(net)),
                1e3 * float(np.quantile(net, 0.999)),
                1e3 * float(net.max()),
                1e3 * float(np.quantile(loop, 0.999)),
                memory[mode, n],
            )
            print("  ".join(f"{v:>13.4g}" if not isinstance(v, str) else f"{v:>13}" for v in row))


if __name__ == "__main__":
    main()
