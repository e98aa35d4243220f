"""World geometry: wall segments and boxes in metres, plus the built-in office.

A :class:`World` is plain data (no pybullet); :mod:`sim.env` turns it into merged static bodies,
:mod:`sim.resolve` picks a World by name, ``gen:SEED`` spec or ``.map`` path.
The built-in office (``"office"``) is the project's own design, 20 m x 25 m: an office block of
two rooms below a large hall, 1.6 m doorways, furniture-like boxes (:func:`office_world`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = [
    "Box",
    "Segment",
    "World",
    "office_world",
    "split_wall",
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


def split_wall(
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
    """The built-in closed office (origin at the south-west outer corner), laid out after the
    paper's Fig. 4 world (MobileRobots' AMROffice): a large open hall with an office block.

    Office block: x in [0, 20], y in [0, 7], two rooms (split at x = 10), each with desks and a
    cabinet and a 1.6 m doorway north into the hall. Hall: x in [3, 17], y in [7, 25], with a
    long table, a pillar, a plant and two cabinets standing free. Start: hall, facing north.
    """
    d = 1.6
    walls: list[Segment] = []
    walls += split_wall(0, 0, 20, 0)
    walls += split_wall(20, 0, 20, 7)
    walls += split_wall(0, 0, 0, 7)
    walls += split_wall(0, 7, 20, 7, doors=((6.0, d), (14.0, d)))
    walls += split_wall(10, 0, 10, 7)
    walls += split_wall(3, 7, 3, 25)
    walls += split_wall(17, 7, 17, 25)
    walls += split_wall(3, 25, 17, 25)
    boxes = (
        # west room: two desks and a cabinet
        Box(2.5, 2.0, 1.6, 0.8),
        Box(6.5, 3.5, 0.8, 1.6),
        Box(0.4, 5.0, 0.5, 1.2, height=1.8),
        # east room: meeting table and a shelf
        Box(15.0, 3.0, 2.4, 1.1),
        Box(19.6, 1.5, 0.5, 1.6, height=1.8),
        # hall: long table, pillar, plant, two cabinets
        Box(7.0, 17.0, 2.0, 0.6),
        Box(11.5, 19.0, 0.5, 0.5, height=2.5),
        Box(13.0, 13.0, 0.6, 0.6, height=1.0),
        Box(6.0, 11.5, 0.8, 0.8, height=1.8),
        Box(14.0, 22.0, 1.2, 0.6, height=1.8),
    )
    return World(
        name="office", walls=tuple(walls), boxes=boxes, start_pose=(10.0, 10.0, math.pi / 2)
    )
