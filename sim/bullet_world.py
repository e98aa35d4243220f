"""The static pybullet world: floor and one triangle-mesh body for all walls and boxes.

Shared by the dynamic env and the kinematic fleet (which keeps only this static world in
pybullet, for the sonar rays).
"""

from __future__ import annotations

import math
import os

import numpy as np

from ._pybullet import import_pybullet_quietly
from .geometry import world_boxes
from .worlds import World

p = import_pybullet_quietly()

__all__ = ["build_static_world", "connect", "has_display"]


def has_display() -> bool:
    """Whether a GUI window can open here (``DISPLAY`` or ``WAYLAND_DISPLAY`` is set)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def connect(gui: bool = False) -> int:
    """A new pybullet client: ``p.DIRECT``, or the ``p.GUI`` window if ``gui``.

    pybullet's GUI without a display prints "cannot connect to X server" and ends the whole
    process; this raises a Python error instead.
    """
    if not gui:
        return p.connect(p.DIRECT)
    if not has_display():
        raise RuntimeError(
            "render_mode='human' needs a display (DISPLAY is not set); "
            "use 'rgb_array' or 'top_down'"
        )
    return p.connect(p.GUI)


#: The 12 triangles of a box whose 8 corners are indexed (ix, iy, iz) → 4·ix + 2·iy + iz.
_BOX_FACES = (
    (0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
    (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3),
)  # fmt: skip


def build_static_world(client: int, world: World) -> list[int]:
    """The floor plane and ONE static triangle-mesh body holding every wall and box.

    A single concave mesh (Bullet's BVH triangle mesh) keeps the cost of a step and of a ray
    independent of the number of wall segments (pybullet's compound shapes silently keep only
    16 children, and hundreds of separate bodies make rays 3x slower). Returns the body ids.
    """
    floor = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
    bodies = [p.createMultiBody(0, floor, physicsClientId=client)]
    rows = world_boxes(world)
    signs = np.array([[sx, sy] for sx in (-1, 1) for sy in (-1, 1)], np.float64)
    verts: list[list[float]] = []
    idx: list[int] = []
    for cx, cy, hx, hy, yaw, h in rows:
        c, s = math.cos(yaw), math.sin(yaw)
        base = len(verts)
        for dx, dy in signs * (hx, hy):
            x, y = cx + c * dx - s * dy, cy + s * dx + c * dy
            verts.append([x, y, 0.0])
            verts.append([x, y, h])
        idx.extend(base + i for f in _BOX_FACES for i in f)
    shape = p.createCollisionShape(p.GEOM_MESH, vertices=verts, indices=idx, physicsClientId=client)
    # Visual twins for pybullet's TinyRenderer (render_mode="rgb_array"); physics ignores them.
    look = p.createVisualShape(
        p.GEOM_MESH,
        vertices=verts,
        indices=idx,
        rgbaColor=[0.55, 0.55, 0.6, 1.0],
        physicsClientId=client,
    )
    bodies.append(p.createMultiBody(0, shape, look, physicsClientId=client))
    (x0, y0, x1, y1) = world.bounds
    floor_look = p.createVisualShape(
        p.GEOM_BOX,
        halfExtents=[(x1 - x0) / 2 + 1, (y1 - y0) / 2 + 1, 0.001],
        rgbaColor=[0.93, 0.92, 0.88, 1.0],
        physicsClientId=client,
    )
    p.createMultiBody(
        0,
        -1,
        floor_look,
        basePosition=[(x0 + x1) / 2, (y0 + y1) / 2, -0.001],
        physicsClientId=client,
    )
    return bodies
