"""The simulator's "physics floor": wall time of one control cycle with fixed wheel commands.

One cycle = physics substeps + bumper contact polls + one rayTestBatch for the six sonars +
reward; this is what every experiment pays 20000 times per run, before any network work.

    python bench/sim_floor.py [--cycles 3000] [--world office|PATH.map ...]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import numpy as np

from sim import PeoplebotWanderEnv, WanderConfig

#: Wheel commands cycled through during the benchmark: straight, gentle curves, a spin, reverse.
COMMANDS = ((1.0, 1.0), (0.8, 0.5), (0.5, 0.8), (1.0, -1.0), (-0.5, -0.5))


def measure_sim_cycle(
    cycles: int,
    world: str = "office",
    physics_hz: int | None = None,
    block: int = 50,
    physics: str = "dynamic",
) -> dict[str, object]:
    """Run ``cycles`` control cycles in ``physics`` (``"dynamic"`` or ``"kinematic"``) and
    return their wall times.

    The wheel commands change every ``block`` cycles through :data:`COMMANDS`, so the robot
    drives, turns, bumps into things and backs off like a learning robot would. Returns
    ``{"world", "physics", "cycles", "physics_hz", "per_cycle_s" (list), "mean_ms",
    "cpu_mean_ms" (process CPU time per cycle), "median_ms", "p95_ms", "crashes",
    "distance_m", "reset_s"}``.
    """
    if cycles < 1:
        raise ValueError(f"cycles={cycles}; expected >= 1")
    cfg = WanderConfig(world=world, max_cycles=cycles + 1, physics=physics)
    if physics_hz is not None:
        cfg = WanderConfig(
            world=world, max_cycles=cycles + 1, physics_hz=physics_hz, physics=physics
        )
    env = PeoplebotWanderEnv(cfg)
    t0 = time.perf_counter()
    env.reset(seed=0)
    reset_s = time.perf_counter() - t0
    actions = [np.array(c, np.float32) for c in COMMANDS]
    times = np.empty(cycles)
    info: dict = {}
    clock = time.perf_counter
    cpu0 = time.process_time()
    for i in range(cycles):
        a = actions[(i // block) % len(actions)]
        t = clock()
        _, _, _, _, info = env.step(a)
        times[i] = clock() - t
    cpu_s = time.process_time() - cpu0
    env.close()
    ms = times * 1000
    return {
        "world": world,
        "physics": physics,
        "cycles": cycles,
        "physics_hz": cfg.physics_hz,
        "per_cycle_s": times.tolist(),
        "mean_ms": float(ms.mean()),
        "cpu_mean_ms": cpu_s / cycles * 1000,
        "median_ms": float(statistics.median(ms)),
        "p95_ms": float(np.percentile(ms, 95)),
        "crashes": int(info.get("crashes", 0)),
        "distance_m": float(info.get("distance_m", 0.0)),
        "reset_s": reset_s,
    }


def _default_worlds() -> list[str]:
    worlds = ["office"]
    shared = Path(os.environ.get("GROWSNN_SHARED", Path(__file__).resolve().parents[2] / "shared"))
    amr = shared / "maps" / "AMROffice.map"
    if amr.is_file():
        worlds.append(str(amr))
    return worlds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=3000)
    ap.add_argument("--world", action="append", help="'office' or a .map path (repeatable)")
    ap.add_argument("--physics-hz", type=int, default=None)
    ap.add_argument("--physics", choices=("dynamic", "kinematic"), default="dynamic")
    args = ap.parse_args()
    for world in args.world or _default_worlds():
        r = measure_sim_cycle(args.cycles, world, args.physics_hz, physics=args.physics)
        print(
            f"{Path(str(r['world'])).name:>16}  {r['physics_hz']} Hz  {r['cycles']} cycles: "
            f"mean {r['mean_ms']:.3f} ms, median {r['median_ms']:.3f} ms, "
            f"p95 {r['p95_ms']:.3f} ms  (reset {r['reset_s'] * 1000:.0f} ms, "
            f"{r['crashes']} crashes, {r['distance_m']:.1f} m)"
        )


if __name__ == "__main__":
    main()
