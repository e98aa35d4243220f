"""Pure 2-D/3-D geometry of the robot and its world (numpy only, no pybullet).

Below :mod:`sim.env` and :mod:`sim.render`: the walls and boxes of a :class:`World` as
oriented rectangles, the robot's octagonal footprint, the sonar rays in the robot frame and
the angle helpers the env needs.
"""

from __future__ import annotations

import math

import numpy as np

from . import robot as rb
from .worlds import World

__all__ = [
    "FOOTPRINT_CHAMFER_M",
    "box_corners",
    "footprint",
    "sonar_rays",
    "world_boxes",
    "wrap_angle",
    "yaw_of_quaternion",
]

#: The footprint octagon's corners are chamfered by this much (m) along both sides.
FOOTPRINT_CHAMFER_M = 0.08


def footprint() -> np.ndarray:
    """The PeopleBot's 513 x 425 mm octagon in the robot frame, (8, 2) counter-clockwise."""
    hx, hy, c = rb.LENGTH_M / 2, rb.WIDTH_M / 2, FOOTPRINT_CHAMFER_M
    return np.array(
        [(hx, hy - c), (hx - c, hy), (-hx + c, hy), (-hx, hy - c)]
        + [(-hx, -hy + c), (-hx + c, -hy), (hx - c, -hy), (hx, -hy + c)]
    )


def yaw_of_quaternion(q: tuple[float, float, float, float]) -> float:
    """Rotation about z (rad) of the unit quaternion ``q`` = (x, y, z, w)."""
    x, y, z, w = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def wrap_angle(a: float) -> float:
    """``a`` wrapped into [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def sonar_rays(
    rays_per_sonar: int, sonars: tuple[tuple[float, float, float], ...] = rb.SONARS
) -> tuple[np.ndarray, np.ndarray]:
    """Ray start/end points (x, y, z) in the robot frame for the sonars' 30° cones
    (``sonars``: (x mm, y mm, heading deg) each, as in ``sim.robot.ALL_SONARS``).

    Rays are spread evenly over the cone, both edges included (one ray: the axis only); z is
    the sonar plane's height above the floor. Returned as (n, 3) float64 arrays.
    """
    z = rb.SONAR_HEIGHT_M
    half = math.radians(rb.SONAR_BEAM_DEG) / 2
    offsets = (
        [0.0]
        if rays_per_sonar == 1
        else [-half + 2 * half * i / (rays_per_sonar - 1) for i in range(rays_per_sonar)]
    )
    starts, ends = [], []
    for x_mm, y_mm, h_deg in sonars:
        x, y, h = x_mm / 1000, y_mm / 1000, math.radians(h_deg)
        for o in offsets:
            starts.append([x, y, z])
            ends.append(
                [x + rb.SONAR_MAX_M * math.cos(h + o), y + rb.SONAR_MAX_M * math.sin(h + o), z]
            )
    return np.array(starts, np.float64), np.array(ends, np.float64)


def world_boxes(world: World) -> np.ndarray:
    """All walls and boxes as (n, 6) rows: centre x, y, half length, half width, yaw, height.

    Each wall is extended by half its thickness at both ends so that corners close.
    """
    rows = []
    t = world.wall_thickness
    for s in world.walls:
        yaw = math.atan2(s.y2 - s.y1, s.x2 - s.x1)
        cx, cy = (s.x1 + s.x2) / 2, (s.y1 + s.y2) / 2
        rows.append((cx, cy, s.length / 2 + t / 2, t / 2, yaw, world.wall_height))
    for b in world.boxes:
        rows.append((b.cx, b.cy, b.sx / 2, b.sy / 2, b.yaw, b.height))
    return np.array(rows, np.float64).reshape(-1, 6)


def box_corners(rows: np.ndarray) -> np.ndarray:
    """The footprint corners of :func:`world_boxes` rows, (n, 4, 2) counter-clockwise."""
    cx, cy, hx, hy, yaw = (rows[:, i, None] for i in range(5))
    c, s = np.cos(yaw), np.sin(yaw)
    dx = np.array([1.0, -1.0, -1.0, 1.0]) * hx
    dy = np.array([1.0, 1.0, -1.0, -1.0]) * hy
    return np.stack([cx + c * dx - s * dy, cy + s * dx + c * dy], axis=-1)
