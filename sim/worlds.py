"""World geometry: wall segments and boxes in metres, plus the built-in office.

A :class:`World` is plain data (no pybullet); :mod:`sim.env` turns it into merged static bodies.
The built-in office (``"office"``) is the project's own design, about 20 m x 12 m: a corridor
across the middle, three rooms below it, three above, 1.4 m doorways, furniture-like boxes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "Box",
    "Segment",
    "World",
    "office_world",
    "resolve_world",
]


@dataclass(frozen=True)
class Segment:
    """A wall from (x1, y1) to (x2, y2), metres. Walls get thickness and height from the World."""

    x1: float
    y1: float
    x2: float
    y2: float

    @property
    def length(self) -> float:
        return math.hypot(self.x2 - self.x1, self.y2 - self.y1)


@dataclass(frozen=True)
class Box:
    """A furniture-like box: centre (cx, cy), full sizes (sx, sy), yaw (rad), height (m)."""

    cx: float
    cy: float
    sx: float
    sy: float
    yaw: float = 0.0
    height: float = 0.75

    def corners(self) -> tuple[tuple[float, float], ...]:
        """The four footprint corners, counter-clockwise."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        hx, hy = self.sx / 2, self.sy / 2
        return tuple(
            (self.cx + c * dx - s * dy, self.cy + s * dx + c * dy)
            for dx, dy in ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy))
        )


@dataclass(frozen=True)
class World:
    """Static geometry of an environment and the robot's default start pose (x m, y m, yaw rad)."""

    name: str
    walls: tuple[Segment, ...]
    boxes: tuple[Box, ...]
    start_pose: tuple[float, float, float]
    wall_thickness: float = 0.1
    wall_height: float = 1.0

    def __post_init__(self) -> None:
        if not self.walls and not self.boxes:
            raise ValueError(f"world {self.name!r} has no walls and no boxes; expected geometry")
        if not (self.wall_thickness > 0 and self.wall_height > 0):
            raise ValueError(
                f"world {self.name!r}: wall_thickness={self.wall_thickness}, "
                f"wall_height={self.wall_height}; expected both > 0"
            )

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) over all walls and boxes, metres."""
        xs: list[float] = []
        ys: list[float] = []
        for w in self.walls:
            xs += [w.x1, w.x2]
            ys += [w.y1, w.y2]
        for b in self.boxes:
            for x, y in b.corners():
                xs.append(x)
                ys.append(y)
        return min(xs), min(ys), max(xs), max(ys)


def _wall(
    x1: float, y1: float, x2: float, y2: float, doors: tuple[tuple[float, float], ...] = ()
) -> list[Segment]:
    """An axis-aligned wall split by doorways given as (centre along the wall, width)."""
    horizontal = y1 == y2
    if not horizontal and x1 != x2:
        raise ValueError(f"wall ({x1},{y1})-({x2},{y2}) is not axis-aligned; expected one")
    a, b = (min(x1, x2), max(x1, x2)) if horizontal else (min(y1, y2), max(y1, y2))
    cuts = sorted((c - w / 2, c + w / 2) for c, w in doors)
    pieces: list[tuple[float, float]] = []
    start = a
    for lo, hi in cuts:
        if lo > start:
            pieces.append((start, lo))
        start = hi
    if start < b:
        pieces.append((start, b))
    if horizontal:
        return [Segment(p, y1, q, y1) for p, q in pieces]
    return [Segment(x1, p, x1, q) for p, q in pieces]


def office_world() -> World:
    """The built-in closed office, 20 m x 12 m (origin at the south-west outer corner).

    Corridor y in [5, 7] along the whole width; rooms A/B/C south of it (x split at 7 and 14),
    rooms D/E/F north of it (x split at 8 and 14); every room opens on the corridor through a
    1.4 m doorway and D/E are also joined by an inner 1.2 m door. Start: corridor, facing east.
    """
    d = 1.4
    walls: list[Segment] = []
    walls += _wall(0, 0, 20, 0)
    walls += _wall(20, 0, 20, 12)
    walls += _wall(0, 12, 20, 12)
    walls += _wall(0, 0, 0, 12)
    walls += _wall(0, 5, 20, 5, doors=((3.5, d), (10.5, d), (17.0, d)))
    walls += _wall(0, 7, 20, 7, doors=((4.0, d), (11.0, d), (17.0, d)))
    walls += _wall(7, 0, 7, 5)
    walls += _wall(14, 0, 14, 5)
    walls += _wall(8, 7, 8, 12, doors=((10.0, 1.2),))
    walls += _wall(14, 7, 14, 12)
    boxes = (
        # room A: two desks and a cabinet
        Box(1.6, 1.2, 1.6, 0.8),
        Box(5.0, 2.6, 0.8, 1.6),
        Box(0.4, 4.0, 0.5, 1.2, height=1.8),
        # room B: meeting table and a pillar
        Box(10.5, 2.2, 2.4, 1.1),
        Box(8.0, 0.6, 0.6, 0.6, height=1.0),
        # room C: desk rotated, shelf
        Box(17.5, 2.0, 1.6, 0.8, yaw=math.radians(30)),
        Box(19.6, 3.8, 0.5, 1.6, height=1.8),
        # corridor: a plant pot against the north wall
        Box(13.0, 6.6, 0.5, 0.5, height=1.0),
        # room D: open office with four desks
        Box(2.0, 9.0, 1.6, 0.8),
        Box(2.0, 10.8, 1.6, 0.8),
        Box(5.5, 9.0, 1.6, 0.8),
        Box(5.5, 10.8, 1.6, 0.8),
        # room E: sofa and table
        Box(11.0, 11.3, 2.0, 0.8),
        Box(12.5, 9.0, 1.0, 1.0),
        # room F: cabinets
        Box(19.6, 9.5, 0.5, 2.0, height=1.8),
        Box(16.0, 11.6, 1.2, 0.5, height=1.8),
    )
    return World(name="office", walls=tuple(walls), boxes=boxes, start_pose=(2.0, 6.0, 0.0))


def resolve_world(spec: str) -> World:
    """``"office"`` → the built-in office; anything else is a path to a MobileRobots ``.map``."""
    if spec == "office":
        return office_world()
    path = Path(spec)
    if path.suffix.lower() != ".map":
        raise ValueError(f"world={spec!r}; expected 'office' or a path to a .map file")
    if not path.is_file():
        raise ValueError(f"world={spec!r}: no such .map file")
    from .mapfile import load_map

    return load_map(path).to_world()
