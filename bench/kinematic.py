"""Robot-cycles per second of the simulator alone: dynamic vs kinematic, single vs batched.

    python bench/kinematic.py [--cycles 400] [--sizes 1,10,25,50] [--world office|gen:SEED|PATH.map]

Measures, in one run and on the same random wheel commands (one stream per robot, held 10
cycles each, so robots drive, turn, crash and push): the dynamic single env, the kinematic
single env, and the kinematic vector env at each batch size N; prints robot-cycles/s (process
CPU time, and wall time), µs of CPU per robot-cycle and the ratio of CPU rates against the
dynamic single env. Each case runs ``--repeats`` times, round-robin, and keeps its best: on a
shared machine the wall clock mostly measures the neighbours. Robots start at the world's
start pose (they never see each other). Nothing is asserted; the ratios are what counts.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from sim import PeoplebotWanderEnv, PeoplebotWanderVectorEnv, WanderConfig


def commands(cycles: int, robots: int, seed: int = 0) -> np.ndarray:
    """(cycles, robots, 2) random wheel commands in [-1, 1], each held for 10 cycles."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-1, 1, (cycles // 10 + 1, robots, 2))
    return np.repeat(a, 10, axis=0)[:cycles].astype(np.float32)


def single_rate(cfg: WanderConfig, cycles: int) -> tuple[float, float]:
    """(CPU, wall) robot-cycles per second of one :class:`PeoplebotWanderEnv` stepping."""
    env = PeoplebotWanderEnv(cfg)
    env.reset(seed=0)
    acts = commands(cycles, 1)[:, 0]
    t, c = time.perf_counter(), time.process_time()
    for a in acts:
        env.step(a)
    rates = cycles / (time.process_time() - c), cycles / (time.perf_counter() - t)
    env.close()
    return rates


def vector_rate(cfg: WanderConfig, n: int, cycles: int) -> tuple[float, float]:
    """(CPU, wall) robot-cycles per second of a :class:`PeoplebotWanderVectorEnv` of ``n``."""
    venv = PeoplebotWanderVectorEnv.of(cfg, n)
    venv.reset(seed=0)
    acts = commands(cycles, n)
    t, c = time.perf_counter(), time.process_time()
    for a in acts:
        venv.step(a)
    rates = n * cycles / (time.process_time() - c), n * cycles / (time.perf_counter() - t)
    venv.close()
    return rates


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=400)
    ap.add_argument("--sizes", default="1,10,25,50")
    ap.add_argument("--world", default="office", help="office, gen:SEED[:clutter=C] or a .map")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    if args.cycles < 10:
        ap.error(f"--cycles={args.cycles}; expected >= 10")
    if args.repeats < 1:
        ap.error(f"--repeats={args.repeats}; expected >= 1")
    try:
        sizes = [int(s) for s in args.sizes.split(",")]
    except ValueError:
        ap.error(f"--sizes={args.sizes!r}; expected comma-separated ints")
    dyn = WanderConfig(world=args.world, max_cycles=args.cycles + 1)
    kin = WanderConfig(world=args.world, max_cycles=args.cycles + 1, physics="kinematic")
    cases = [
        ("dynamic, single env", lambda: single_rate(dyn, args.cycles)),
        ("kinematic, single env", lambda: single_rate(kin, args.cycles)),
    ] + [
        (f"kinematic, vector env N={n}", lambda n=n: vector_rate(kin, n, args.cycles))
        for n in sizes
    ]
    best = {name: (0.0, 0.0) for name, _ in cases}
    for _ in range(args.repeats):
        for name, run in cases:
            cpu, wall = run()
            best[name] = (max(best[name][0], cpu), max(best[name][1], wall))
    base = best[cases[0][0]][0]
    print(f"world {Path(args.world).name}, {args.cycles} cycles per robot, best of {args.repeats}")
    for name, (cpu, wall) in best.items():
        print(
            f"{name:>28}: {cpu:8.0f} robot-cycles/s CPU ({wall:6.0f} wall)  "
            f"{1e6 / cpu:7.1f} us/robot-cycle  x{cpu / base:5.2f}"
        )


if __name__ == "__main__":
    main()
