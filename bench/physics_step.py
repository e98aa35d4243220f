"""What the physics step does to the robot's motion: the same drive at several physics rates.

    python bench/physics_step.py [--rates 20,30,50,100,200] [--reference 500] [--cycles 600]

Drives the PeopleBot through a fixed script of wheel commands (accelerate straight, curve,
spin, reverse, then straight into a wall and push) at each ``physics_hz`` and at a fine
reference rate, and reports per rate: the wheel contact (substeps where a drive wheel has no
contact with the floor, the spread of its normal force, the base's height jitter), the wheel
slip (rim speed of the wheels against the measured speed while driving straight), the motion
(speed after 1 s and 3 s, spin rate, distance), the position error against the reference
after every cycle, the crash cycles, and the wall time per cycle. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from sim import PeoplebotWanderEnv, WanderConfig
from sim._pybullet import import_pybullet_quietly

p = import_pybullet_quietly()

#: (cycles, left, right): 3 s straight, 2 s curve, 2 s spin, 2 s reverse, then straight on.
SCRIPT = ((30, 1.0, 1.0), (20, 1.0, 0.5), (20, 1.0, -1.0), (20, -0.6, -0.6))
#: Start in the hall facing a free 10 m run, then the office block's wall.
START = (10.0, 12.0, -math.pi / 2)


class _ProbedEnv(PeoplebotWanderEnv):
    """Records the drive wheels' floor contact and the base height after every substep
    (``_bumpers`` is called after each one)."""

    def _bumpers(self) -> tuple[bool, bool]:
        floor = self._static[0]
        for i, w in enumerate(self._wheels):
            cps = p.getContactPoints(
                bodyA=self.robot, bodyB=floor, linkIndexA=w, physicsClientId=self._client
            )
            self.probe_force[i].append(sum(cp[9] for cp in cps) if cps else -1.0)
        pos, _ = p.getBasePositionAndOrientation(self.robot, physicsClientId=self._client)
        self.probe_z.append(pos[2])
        return super()._bumpers()


def commands(cycles: int) -> list[tuple[float, float]]:
    out: list[tuple[float, float]] = []
    for n, left, right in SCRIPT:
        out += [(left, right)] * n
    return (out + [(1.0, 1.0)] * cycles)[:cycles]


def drive(physics_hz: int, cycles: int, solver_iterations: int = 10) -> dict:
    cfg = WanderConfig(
        physics_hz=physics_hz,
        solver_iterations=solver_iterations,
        start_pose=START,
        max_cycles=cycles + 1,
    )
    env = _ProbedEnv(cfg)
    env.probe_force = ([], [])
    env.probe_z = []
    env.reset(seed=0)
    env.probe_force = ([], [])
    env.probe_z = []
    poses, speeds, wheels, crashes = [], [], [], []
    t0 = time.perf_counter()
    for t, (left, right) in enumerate(commands(cycles)):
        _, _, _, _, info = env.step(np.array([left, right], np.float32))
        poses.append(info["pose"])
        speeds.append(info["speed_mm_s"])
        wheels.append(info["wheel_speeds_mm_s"])
        if info["crash"]:
            crashes.append(t + 1)
    wall = time.perf_counter() - t0
    env.close()
    force = np.asarray(env.probe_force)
    z = np.asarray(env.probe_z)
    sub = physics_hz // 10
    free = slice(10 * sub, 30 * sub)  # substeps of cycles 10-30: straight, before any wall
    speeds_a = np.asarray(speeds)
    wheels_a = np.asarray(wheels)
    straight = slice(10, 30)
    slip = np.abs(wheels_a[straight].mean(axis=1) - speeds_a[straight])
    return {
        "physics_hz": physics_hz,
        "solver_iterations": solver_iterations,
        "poses": np.asarray(poses),
        "crash_cycles": crashes,
        "wall_ms_per_cycle": wall / cycles * 1e3,
        "wheel_no_contact_substeps": int((force < 0).sum()),
        "wheel_zero_force_substeps_driving": int((force[:, : 90 * sub] == 0).sum()),
        "wheel_substeps_driving": int(force[:, : 90 * sub].size),
        "wheel_force_rel_std": float(force[:, free].std() / force[:, free].mean()),
        "base_z_std_mm": float(z[free].std() * 1e3),
        "slip_mm_s": float(slip.mean()),
        "speed_1s_mm_s": float(speeds_a[9]),
        "speed_3s_mm_s": float(speeds_a[29]),
        "spin_rad_s": float(np.mean(np.diff(np.unwrap(np.asarray(poses)[55:70, 2]))) / 0.1),
        "distance_m": float(np.hypot(*np.diff(np.asarray(poses)[:, :2], axis=0).T).sum()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rates", default="20,30,50,100,200")
    ap.add_argument("--reference", type=int, default=500)
    ap.add_argument("--cycles", type=int, default=600)
    ap.add_argument("--json", default=None, help="also write the table here")
    args = ap.parse_args()
    ref = drive(args.reference, args.cycles)
    rows = []
    for hz in [int(r) for r in args.rates.split(",")] + [args.reference]:
        r = ref if hz == args.reference else drive(hz, args.cycles)
        err = np.hypot(*(r["poses"][:, :2] - ref["poses"][:, :2]).T) * 1e3
        row = {k: v for k, v in r.items() if k != "poses"}
        first_crash = r["crash_cycles"][:1]
        row |= {
            "pos_err_mm_at_9s": float(err[89]),
            "pos_err_mm_max_first_9s": float(err[:90].max()),
            "first_crash_cycle": first_crash[0] if first_crash else None,
            "crashes": len(r["crash_cycles"]),
        }
        rows.append(row)
        print(
            f"{hz:>4} Hz: no-contact substeps {row['wheel_no_contact_substeps']}, zero-force "
            f"{row['wheel_zero_force_substeps_driving']}/{row['wheel_substeps_driving']} "
            "in the 9 s script, "
            f"wheel force ±{row['wheel_force_rel_std']:.1%}, "
            f"base z ±{row['base_z_std_mm']:.3f} mm, "
            f"slip {row['slip_mm_s']:.1f} mm/s, v(1 s) {row['speed_1s_mm_s']:.0f}, "
            f"v(3 s) {row['speed_3s_mm_s']:.0f} mm/s, spin {row['spin_rad_s']:.3f} rad/s, "
            f"error vs {args.reference} Hz at 9 s {row['pos_err_mm_at_9s']:.1f} mm "
            f"(max {row['pos_err_mm_max_first_9s']:.1f}), first crash {row['first_crash_cycle']}, "
            f"{row['crashes']} crashes, {row['distance_m']:.2f} m, "
            f"{row['wall_ms_per_cycle']:.3f} ms/cycle"
        )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
