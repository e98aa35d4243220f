"""The floor under the kinematic world's geometry: its rays and footprint checks, no Python.

    python bench/c_floor.py [--robots 50] [--cycles 200] [--repeats 3]

Two floors, each in µs per robot-cycle of N robots in one static world, on the poses that N
learning runs drove to (the default Table 1 config, kinematic, seeds 0..N-1, stepped together:
``batch_loop.batched``; a cycle's substep poses are interpolated between its start and end
pose, as straight lines):

- ``pybullet``: pybullet's C calls through its Python binding, with no other Python around
  them (the arguments are built before the clock starts, the clock covers the calls and the
  loop that makes them): one ``rayTestBatch`` per cycle of every robot's sonar rays at the
  cycle's end pose (30 a robot; this is the one pybullet call a kinematic cycle makes
  today), and per robot and substep one ``getClosestPoints`` of the footprint (the octagon
  as a convex shape from the bumper's bottom to its top) against the walls' mesh within the
  bumper's switch travel. A kinematic cycle today tests its footprint in numpy instead
  (``sim.kinematics``): this part is the cost of keeping pybullet for that geometry too.
- ``c``: the same rays and footprint checks written in C (``c_floor.c``, compiled with
  ``cc -O2`` when the bench runs; absent without a C compiler), one ctypes call per cycle for
  all robots: each robot's rays at its end pose against every rectangle taller than the
  sonar plane (a slab test), and at each substep pose both bumper halves against the
  rectangles within the footprint's reach (the separating-axis test of
  ``sim.kinematics.ContactModel.separations``).

Neither counts what else a kinematic cycle does: the ramp and the arcs, the contact search of
a blocked robot, the sonar cones' minimum, noise and faults, the rewards and the infos. Each
timing is the median over ``repeats`` blocks of the mean per cycle. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import ctypes
import math
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(1, str(HERE.parent))  # sim/ when not installed

from batch_loop import batched, config_of  # noqa: E402

import sim.robot as rb  # noqa: E402
from sim import WanderConfig  # noqa: E402
from sim.bullet_world import build_static_world, connect  # noqa: E402
from sim.geometry import footprint, sonar_rays, world_boxes, wrap_angle  # noqa: E402
from sim.kinematics import FOOTPRINT_HALVES, ContactModel  # noqa: E402
from sim.resolve import resolve_world  # noqa: E402

SOURCE = HERE / "c_floor.c"
_DOUBLES = np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS")


@dataclass(frozen=True)
class Scene:
    """N robots' poses over some cycles in one world, and the world's geometry as the
    floors take it."""

    world: str
    poses: np.ndarray
    """(cycles, N, substeps, 3): each cycle's substep end poses (x, y, yaw), the last one
    the cycle's end pose."""
    rays: np.ndarray
    """(R, 4): the sonar rays' start (x, y) and end (x, y) in the robot frame."""
    ray_rects: np.ndarray
    """(m, 6): the rectangles taller than the sonar plane as (cx, cy, hx, hy, cos, sin)."""
    foot_rects: np.ndarray
    """The rectangles taller than the bumper's bottom (the ones the footprint can touch)."""
    reach: float
    """How far from a robot's centre a rectangle is tested against its footprint (m)."""


def _rects(rows: np.ndarray) -> np.ndarray:
    cos = [math.cos(a) for a in rows[:, 4].tolist()]
    sin = [math.sin(a) for a in rows[:, 4].tolist()]
    return np.ascontiguousarray(np.column_stack([rows[:, :4], cos, sin]))


def scene(path: np.ndarray, config: WanderConfig) -> Scene:
    """The floors' inputs for robots that drove ``path`` (``[cycles + 1, N, 3]``: the start
    poses, then the pose after each cycle) in ``config``'s world: each cycle's substep end
    poses on the straight line from its start to its end pose (the heading turning evenly)."""
    substeps = config.physics_hz // 10
    turn = np.vectorize(wrap_angle)(path[1:, :, 2] - path[:-1, :, 2])
    f = np.arange(1, substeps + 1) / substeps  # the substeps' ends, as fractions of the cycle
    start, step = path[:-1, :, None, :], path[1:, :, None, :] - path[:-1, :, None, :]
    poses = start + f[:, None] * step
    poses[..., 2] = path[:-1, :, None, 2] + f * turn[..., None]
    sonars = tuple(rb.ALL_SONARS[i] for i in config.sonars)
    starts, stops = sonar_rays(config.rays_per_sonar, sonars)
    world = resolve_world(config.world)
    rows = world_boxes(world)
    contact = ContactModel([world], np.zeros(path.shape[1], int))
    return Scene(
        world=config.world,
        poses=np.ascontiguousarray(poses),
        rays=np.ascontiguousarray(np.column_stack([starts[:, :2], stops[:, :2]])),
        ray_rects=_rects(rows[rows[:, 5] > rb.SONAR_HEIGHT_M]),
        foot_rects=_rects(rows[rows[:, 5] > rb.BUMPER_BOTTOM_M]),
        reach=contact.radius + rb.BUMPER_TRAVEL_M,
    )


def learning_path(robots: int, cycles: int) -> tuple[np.ndarray, WanderConfig]:
    """The path of ``robots`` learning runs (seeds 0..N-1 of the default config, kinematic)
    stepped together for ``cycles`` cycles (:func:`batch_loop.batched`), and their world."""
    return batched("kinematic", robots, cycles)["path"], config_of("kinematic", cycles).env


# ---------------------------------------------------------------------- pybullet's calls
def ray_points(s: Scene, t: int) -> tuple[np.ndarray, np.ndarray]:
    """The world points (N·R, 3) where every robot's rays start and end at its pose after
    cycle ``t``, robot by robot (as ``rayTestBatch`` takes them)."""
    end = s.poses[t, :, -1]
    c, si = np.cos(end[:, 2])[:, None], np.sin(end[:, 2])[:, None]
    points = []
    for a, b in ((0, 1), (2, 3)):
        x = end[:, 0, None] + c * s.rays[:, a] - si * s.rays[:, b]
        y = end[:, 1, None] + si * s.rays[:, a] + c * s.rays[:, b]
        points.append(np.stack([x, y, np.full_like(x, rb.SONAR_HEIGHT_M)], -1).reshape(-1, 3))
    return points[0], points[1]


def pybullet_floor(s: Scene, repeats: int) -> dict[str, float]:
    """µs per robot-cycle of the rays (``rayTestBatch``) and of the footprint checks
    (``getClosestPoints``, one per robot and substep), and their sum."""
    import pybullet as p  # (after sim, which imports it without its banner)

    client = connect()
    try:
        walls = build_static_world(client, resolve_world(s.world))[1]
        octagon = [[x, y, z] for x, y in footprint() for z in (rb.BUMPER_BOTTOM_M, rb.BUMPER_TOP_M)]
        shape = p.createCollisionShape(p.GEOM_MESH, vertices=octagon, physicsClientId=client)
        cycles, n, q, _ = s.poses.shape
        ray_args, foot_args = [], []
        for t in range(cycles):
            ray_args.append(ray_points(s, t))
            foot_args.append(
                [
                    ([x, y, 0.0], list(p.getQuaternionFromEuler((0.0, 0.0, yaw))))
                    for x, y, yaw in s.poses[t].reshape(-1, 3).tolist()
                ]
            )
        rays_s, foot_s = [], []
        clock = time.perf_counter
        travel = rb.BUMPER_TRAVEL_M
        for _ in range(repeats):
            t0 = clock()
            for starts, stops in ray_args:
                p.rayTestBatch(starts, stops, physicsClientId=client)
            t1 = clock()
            for checks in foot_args:
                for position, orientation in checks:
                    p.getClosestPoints(
                        -1,
                        walls,
                        travel,
                        collisionShapeA=shape,
                        collisionShapePositionA=position,
                        collisionShapeOrientationA=orientation,
                        physicsClientId=client,
                    )
            t2 = clock()
            rays_s.append(t1 - t0)
            foot_s.append(t2 - t1)
    finally:
        p.disconnect(physicsClientId=client)
    per = 1e6 / (cycles * n)
    rays_us = statistics.median(rays_s) * per
    foot_us = statistics.median(foot_s) * per
    return {
        "rays_us": rays_us,
        "footprint_us": foot_us,
        "footprint_check_us": foot_us / q,
        "us": rays_us + foot_us,
    }


# ---------------------------------------------------------------------- the same in C
def compile_library(into: Path) -> tuple[Any | None, str]:
    """``c_floor.c`` compiled into ``into`` and loaded, with the compiler's version; (None,
    why) where there is no C compiler or the compile fails."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return None, "no C compiler (cc, gcc) on PATH"
    lib = into / "c_floor.so"
    build = subprocess.run(
        [cc, "-O2", "-shared", "-fPIC", "-o", str(lib), str(SOURCE), "-lm"],
        capture_output=True,
        text=True,
    )
    if build.returncode != 0:
        return None, f"{cc} failed: {build.stderr.strip().splitlines()[-1:]}"
    version = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout
    so = ctypes.CDLL(str(lib))
    so.setup_footprint.argtypes = [_DOUBLES]
    so.setup_footprint.restype = None
    i, d = ctypes.c_int, ctypes.c_double
    a = _DOUBLES
    so.cycle.argtypes = [i, i, a, i, a, i, a, i, a, d, a, a]
    so.cycle.restype = None
    so.setup_footprint(np.ascontiguousarray(FOOTPRINT_HALVES, np.float64))
    return so, version.splitlines()[0] if version else cc


class CGeometry:
    """The C rays and footprint checks of one scene, cycle by cycle."""

    def __init__(self, so: Any, s: Scene) -> None:
        self.so, self.s = so, s
        _, n, _, _ = s.poses.shape
        self.frac = np.empty((n, len(s.rays)))
        self.sep = np.empty((n, 2))

    def cycle(self, t: int) -> tuple[np.ndarray, np.ndarray]:
        """Cycle ``t``: every robot's ray fractions (N, R) at its end pose, and each bumper
        half's least separation (N, 2) over its substep poses (inf: nothing within reach)."""
        s = self.s
        _, n, q, _ = s.poses.shape
        self.so.cycle(
            n, q, s.poses[t], len(s.rays), s.rays, len(s.ray_rects), s.ray_rects,
            len(s.foot_rects), s.foot_rects, s.reach, self.frac, self.sep,
        )  # fmt: skip
        return self.frac, self.sep


def c_floor(s: Scene, repeats: int) -> tuple[dict[str, float] | None, str]:
    """µs per robot-cycle of the C rays and footprint checks (one call per cycle), and the
    compiler used; (None, why) without one."""
    with tempfile.TemporaryDirectory() as tmp:
        so, compiler = compile_library(Path(tmp))
        if so is None:
            return None, compiler
        geometry = CGeometry(so, s)
        cycles, n, _, _ = s.poses.shape
        clock = time.perf_counter
        per_block = []
        for _ in range(repeats):
            t0 = clock()
            for t in range(cycles):
                geometry.cycle(t)
            per_block.append(clock() - t0)
    return {"us": statistics.median(per_block) * 1e6 / (cycles * n)}, compiler


def measure_floors(path: np.ndarray, config: WanderConfig, repeats: int) -> dict[str, Any]:
    """Both floors on the robots that drove ``path`` in ``config``'s world (:func:`scene`):
    ``{"pybullet": {...}, "c": {...} or None, "compiler", "robots", "cycles", "substeps",
    "rays_per_robot", "world"}``."""
    s = scene(path, config)
    pybullet = pybullet_floor(s, repeats)
    compiled, compiler = c_floor(s, repeats)
    cycles, robots, substeps, _ = s.poses.shape
    return {
        "pybullet": pybullet,
        "c": compiled,
        "compiler": compiler,
        "robots": robots,
        "cycles": cycles,
        "substeps": substeps,
        "rays_per_robot": len(s.rays),
        "world": s.world,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=50)
    ap.add_argument("--cycles", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    for name in ("robots", "cycles", "repeats"):
        if getattr(args, name) < 1:
            ap.error(f"--{name}={getattr(args, name)}; expected >= 1")
    torch.set_num_threads(1)
    r = measure_floors(*learning_path(args.robots, args.cycles), args.repeats)
    pb = r["pybullet"]
    print(
        f"{r['robots']} robots x {r['cycles']} cycles in {r['world']}, {r['rays_per_robot']} rays "
        f"and {r['substeps']} footprint checks per robot-cycle; µs per robot-cycle:"
    )
    print(
        f"  pybullet calls: {pb['us']:.2f} (rayTestBatch {pb['rays_us']:.2f}, getClosestPoints "
        f"{pb['footprint_us']:.2f} = {pb['footprint_check_us']:.2f} a check)"
    )
    c = f"{r['c']['us']:.3f}" if r["c"] else "none"
    print(f"  C: {c} ({r['compiler']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
