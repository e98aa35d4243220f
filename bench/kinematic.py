"""Robot-cycles per second of the simulator alone: dynamic vs kinematic, single vs batched.

    python bench/kinematic.py [--cycles 400] [--sizes 1,10,25,50] [--world office|PATH.map]

Measures, in one run and on the same random wheel commands (one stream per robot, held 10
cycles each, so robots drive, turn, crash and push): the dynamic single env, the kinematic
single env, and the kinematic vector env at each batch size N; prints robot-cycles/s, µs per
robot-cycle and the ratio against the dynamic single env. Robots start at the world's start
pose (they never see each other). Nothing is asserted; the ratios are what counts.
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


def single_rate(cfg: WanderConfig, cycles: int) -> float:
    """Robot-cycles per second of one :class:`PeoplebotWanderEnv` (wall time of ``step``)."""
    env = PeoplebotWanderEnv(cfg)
    env.reset(seed=0)
    acts = commands(cycles, 1)[:, 0]
    t = time.perf_counter()
    for a in acts:
        env.step(a)
    rate = cycles / (time.perf_counter() - t)
    env.close()
    return rate


def vector_rate(cfg: WanderConfig, n: int, cycles: int) -> float:
    """Robot-cycles per second of a :class:`PeoplebotWanderVectorEnv` of ``n`` robots."""
    venv = PeoplebotWanderVectorEnv.of(cfg, n)
    venv.reset(seed=0)
    acts = commands(cycles, n)
    t = time.perf_counter()
    for a in acts:
        venv.step(a)
    rate = n * cycles / (time.perf_counter() - t)
    venv.close()
    return rate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=400)
    ap.add_argument("--sizes", default="1,10,25,50")
    ap.add_argument("--world", default="office")
    args = ap.parse_args()
    if args.cycles < 10:
        ap.error(f"--cycles={args.cycles}; expected >= 10")
    try:
        sizes = [int(s) for s in args.sizes.split(",")]
    except ValueError:
        ap.error(f"--sizes={args.sizes!r}; expected comma-separated ints")
    dyn = WanderConfig(world=args.world, max_cycles=args.cycles + 1)
    kin = WanderConfig(world=args.world, max_cycles=args.cycles + 1, physics="kinematic")
    base = single_rate(dyn, args.cycles)
    rows = [("dynamic, single env", base), ("kinematic, single env", single_rate(kin, args.cycles))]
    rows += [(f"kinematic, vector env N={n}", vector_rate(kin, n, args.cycles)) for n in sizes]
    print(f"world {Path(args.world).name}, {args.cycles} cycles per robot")
    for name, rate in rows:
        print(
            f"{name:>28}: {rate:9.0f} robot-cycles/s  {1e6 / rate:7.1f} us/robot-cycle  "
            f"x{rate / base:5.2f}"
        )


if __name__ == "__main__":
    main()
