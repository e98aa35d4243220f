"""Procedural offices: the ``"gen:SEED"`` worlds (docs/sim.md, "Generated offices").

A closed rectangular building, about as large as the built-in office and AMROffice (18-26 m by
13-22 m): a corridor along its length, sometimes a cross corridor, rooms off the corridors
behind doorways, sometimes an open hall, and free-standing desks, cabinets, pillars, plants and
boxes, as many as the ``clutter`` parameter asks. Every wall is axis-aligned and every obstacle
an oriented rectangle: the geometry both physics modes handle (:func:`sim.geometry.world_boxes`).

Deterministic per (seed, clutter): the layout comes from ``numpy.random.default_rng([seed, 0])``,
the furniture from ``[seed, 1]``, the start pose from ``[seed, 2]`` (no global random state),
so a seed's rooms and doorways are the same at every clutter. The free space is checked on an
occupancy grid: the set of positions where the robot can turn on the spot is one connected
region (an obstacle that would cut a pocket off is taken out again), and the start pose lies
in it, with its footprint at least :data:`START_CLEARANCE_M` from every wall and obstacle.

Seeds are split into :data:`TRAINING_WORLDS`, on which constants may be chosen, and
:data:`VALIDATION_WORLDS`, which never choose anything (:func:`training_worlds`,
:func:`validation_worlds`, :func:`require_training_world`).

    python -m sim.plot --world gen:3 --out world3.png   # a drawing of one
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np
from scipy import ndimage

from .geometry import footprint, world_boxes
from .worlds import Box, Segment, World, split_wall

__all__ = [
    "DEFAULT_CLUTTER",
    "SPEC_GRAMMAR",
    "START_CLEARANCE_M",
    "TRAINING_WORLDS",
    "VALIDATION_WORLDS",
    "OfficeSpec",
    "free_space",
    "generate_office",
    "require_training_world",
    "training_worlds",
    "validation_worlds",
    "world_split",
]

#: Seeds of the generated worlds on which constants may be chosen (searches, tuning).
TRAINING_WORLDS = range(0, 1000)
#: Seeds of the generated worlds that only report: nothing is ever chosen on them.
VALIDATION_WORLDS = range(1000, 2000)
#: Obstacle density at ``clutter=0.3``: about the built-in office's (10 boxes in 392 m²).
DEFAULT_CLUTTER = 0.3
#: The spec strings :meth:`OfficeSpec.parse` accepts.
SPEC_GRAMMAR = "gen:SEED or gen:SEED:clutter=C (SEED an int >= 0, C in [0, 1])"

#: Clear width of a room's doorway (m): the 425 mm robot passes with >= 0.29 m to spare.
DOOR_WIDTH_M = (1.0, 1.6)
#: Clear width of each of a hall's (two) doorways onto a corridor (m).
HALL_DOOR_WIDTH_M = (1.6, 2.4)
CORRIDOR_WIDTH_M = (1.8, 2.6)
ROOM_WIDTH_M = (3.0, 6.0)
#: Obstacles per m² of floor at ``clutter=1`` (rooms; halls 0.8 and corridors 0.25 of it).
OBSTACLES_PER_M2 = 0.1
#: Least gap (m) between a free-standing obstacle and any other obstacle or wall: wide enough
#: for the robot to turn on the spot in it (2 × (0.289 + 0.05 + 0.05) m, the free-space test's
#: own criterion), so that obstacles seldom cut a pocket off.
PASSAGE_M = 0.9
#: No obstacle within this distance (m) of a doorway, on either side of its wall.
DOOR_KEEPOUT_M = 1.2
#: Cell size (m) of the occupancy grid the free space is checked on.
GRID_M = 0.05
#: Radius (m) of the circle the footprint sweeps turning on the spot.
TURN_RADIUS_M = float(np.sqrt((footprint() ** 2).sum(axis=1)).max())
#: Extra clearance (m) a free-space cell needs beyond :data:`TURN_RADIUS_M`.
FREE_MARGIN_M = 0.05
#: Least distance (m) of the start footprint's turning circle from any wall or obstacle.
START_CLEARANCE_M = 0.4

Kind = Literal["room", "hall", "corridor"]


@dataclass(frozen=True)
class OfficeSpec:
    """A generated office: ``seed`` (int >= 0) and ``clutter`` in [0, 1] (0: empty rooms)."""

    seed: int
    clutter: float = DEFAULT_CLUTTER

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"OfficeSpec.seed={self.seed!r}; expected an int >= 0")
        if not (math.isfinite(self.clutter) and 0.0 <= self.clutter <= 1.0):
            raise ValueError(f"OfficeSpec.clutter={self.clutter!r}; expected in [0, 1]")

    @staticmethod
    def is_spec(spec: str) -> bool:
        """Whether ``spec`` names a generated office (starts with ``gen:``)."""
        return spec.startswith("gen:")

    @classmethod
    def parse(cls, spec: str) -> OfficeSpec:
        """``"gen:3"`` or ``"gen:3:clutter=0.5"`` → the spec; anything else a one-line
        ``ValueError`` naming the bad part."""
        parts = spec.split(":")
        if parts[0] != "gen" or len(parts) not in (2, 3):
            raise ValueError(f"world={spec!r}; expected {SPEC_GRAMMAR}")
        seed_text = parts[1]
        if not (seed_text.isascii() and seed_text.isdigit()):
            raise ValueError(f"world={spec!r}: seed {seed_text!r}; expected {SPEC_GRAMMAR}")
        clutter = DEFAULT_CLUTTER
        if len(parts) == 3:
            key, eq, value = parts[2].partition("=")
            if key != "clutter" or not eq:
                raise ValueError(f"world={spec!r}: {parts[2]!r}; expected {SPEC_GRAMMAR}")
            try:
                clutter = float(value)
            except ValueError:
                clutter = math.nan
            if not (0.0 <= clutter <= 1.0):
                raise ValueError(f"world={spec!r}: clutter {value!r}; expected {SPEC_GRAMMAR}")
        return cls(int(seed_text), clutter)

    def __str__(self) -> str:
        """The canonical spec string (the default clutter left out)."""
        if self.clutter == DEFAULT_CLUTTER:
            return f"gen:{self.seed}"
        return f"gen:{self.seed}:clutter={self.clutter:g}"


# ---------------------------------------------------------------------- seed ranges
def _specs(seeds: range, count: int, name: str, clutter: float) -> list[str]:
    if isinstance(count, bool) or not isinstance(count, int) or not 0 <= count <= len(seeds):
        raise ValueError(f"count={count!r}; expected an int in 0..{len(seeds)} ({name} worlds)")
    return [str(OfficeSpec(s, clutter)) for s in seeds[:count]]


def training_worlds(count: int, clutter: float = DEFAULT_CLUTTER) -> list[str]:
    """The first ``count`` training-world specs (``gen:0``, ``gen:1``, ...): constants may
    be chosen on these."""
    return _specs(TRAINING_WORLDS, count, "training", clutter)


def validation_worlds(count: int, clutter: float = DEFAULT_CLUTTER) -> list[str]:
    """The first ``count`` validation-world specs (``gen:1000``, ...): report only, never
    choose anything on them."""
    return _specs(VALIDATION_WORLDS, count, "validation", clutter)


def world_split(spec: str) -> Literal["training", "validation"] | None:
    """Which seed range the world ``spec`` belongs to; None for any other world (the
    built-in office, a ``.map``, a generated seed outside both ranges)."""
    if not OfficeSpec.is_spec(spec):
        return None
    seed = OfficeSpec.parse(spec).seed
    if seed in TRAINING_WORLDS:
        return "training"
    if seed in VALIDATION_WORLDS:
        return "validation"
    return None


def require_training_world(spec: str) -> None:
    """Refuse (``ValueError``) a validation world: call it wherever something is chosen."""
    if world_split(spec) == "validation":
        raise ValueError(
            f"world={spec!r} is a validation world (seeds {VALIDATION_WORLDS.start}.."
            f"{VALIDATION_WORLDS.stop - 1}); choose constants on training worlds only"
        )


# ---------------------------------------------------------------------- layout
@dataclass(frozen=True)
class _Space:
    x0: float
    y0: float
    x1: float
    y1: float
    kind: Kind

    @property
    def area(self) -> float:
        return (self.x1 - self.x0) * (self.y1 - self.y0)


@dataclass(frozen=True)
class _Door:
    x: float
    y: float
    along_x: bool  # the doorway lies in a wall parallel to x
    width: float

    def keepout(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1): no obstacle here, on either side of the wall."""
        a, b = self.width / 2 + 0.3, DOOR_KEEPOUT_M
        if self.along_x:
            return self.x - a, self.y - b, self.x + a, self.y + b
        return self.x - b, self.y - a, self.x + b, self.y + a


def _q(v: float) -> float:
    """Round to 0.1 m: walls of neighbouring spaces then meet on exactly equal coordinates."""
    return round(float(v), 1)


def _partition(rng: np.random.Generator, x0: float, x1: float) -> list[tuple[float, float]]:
    """[x0, x1] cut into room widths within :data:`ROOM_WIDTH_M`."""
    lo, hi = ROOM_WIDTH_M
    edges = [x0]
    while x1 - edges[-1] > hi:
        rest = x1 - edges[-1]
        width = _q(rng.uniform(lo, hi))
        if rest - width < lo:
            width = _q(rest / 2)
        edges.append(_q(edges[-1] + width))
    edges.append(x1)
    return list(zip(edges[:-1], edges[1:], strict=True))


def _layout(rng: np.random.Generator) -> tuple[float, float, list[_Space]]:
    """(width, depth, spaces): a corridor along x, rooms in the strips on both sides of it,
    sometimes (p = 0.6) a cross corridor through one or both strips, and sometimes (p = 0.6)
    the largest strip piece left open as a hall."""
    w, h = _q(rng.uniform(18.0, 26.0)), _q(rng.uniform(13.0, 22.0))
    cw = _q(rng.uniform(*CORRIDOR_WIDTH_M))
    south = min(max(_q(rng.uniform(0.35, 0.65) * (h - cw)), 4.0), _q(h - cw - 4.0))
    north = _q(south + cw)
    spaces = [_Space(0.0, south, w, north, "corridor")]
    strips = [(0.0, south), (north, h)]
    pieces: list[tuple[float, float, float, float]] = []
    if rng.random() < 0.6:
        cross = _q(rng.uniform(*CORRIDOR_WIDTH_M) - 0.2)
        xc = _q(rng.uniform(0.3, 0.7) * w)
        through = int(rng.integers(3))  # 0: south strip, 1: north strip, 2: both
        for k, (ya, yb) in enumerate(strips):
            if through in (k, 2):
                spaces.append(_Space(xc, ya, _q(xc + cross), yb, "corridor"))
                pieces += [(0.0, xc, ya, yb), (_q(xc + cross), w, ya, yb)]
            else:
                pieces.append((0.0, w, ya, yb))
    else:
        pieces = [(0.0, w, ya, yb) for ya, yb in strips]
    hall = -1
    if rng.random() < 0.6:
        hall = int(np.argmax([(b - a) * (yb - ya) for a, b, ya, yb in pieces]))
    for k, (a, b, ya, yb) in enumerate(pieces):
        if k == hall:
            spaces.append(_Space(a, ya, b, yb, "hall"))
        else:
            spaces += [_Space(u, ya, v, yb, "room") for u, v in _partition(rng, a, b)]
    return w, h, spaces


def _shared(a: _Space, b: _Space) -> tuple[float, float, float, float] | None:
    """The wall segment two spaces share, if they touch along more than 0.1 m."""
    for u, v in ((a.x1, b.x0), (b.x1, a.x0)):
        lo, hi = max(a.y0, b.y0), min(a.y1, b.y1)
        if u == v and hi - lo > 0.1:
            return (u, lo, u, hi)
    for u, v in ((a.y1, b.y0), (b.y1, a.y0)):
        lo, hi = max(a.x0, b.x0), min(a.x1, b.x1)
        if u == v and hi - lo > 0.1:
            return (lo, u, hi, u)
    return None


def _place_door(
    rng: np.random.Generator,
    seg: tuple[float, float, float, float],
    width_range: tuple[float, float],
    taken: list[tuple[float, float]],
) -> tuple[float, float] | None:
    """(centre along the wall, width) of a new doorway in ``seg`` clear of the doorways
    ``taken`` and 0.4 m from the wall's ends; None if it does not fit."""
    x1, y1, x2, y2 = seg
    lo, hi = (x1, x2) if y1 == y2 else (y1, y2)
    width = _q(rng.uniform(*width_range))
    a, b = lo + 0.4 + width / 2, hi - 0.4 - width / 2
    for _ in range(20):
        if a > b:
            return None
        c = _q(rng.uniform(a, b))
        if all(abs(c - tc) >= (width + tw) / 2 + 0.5 for tc, tw in taken):
            return c, width
    return None


def _walls(
    rng: np.random.Generator, w: float, h: float, spaces: list[_Space]
) -> tuple[list[Segment], list[_Door]]:
    """The building's outer walls and the walls between spaces, with doorways: every room
    one onto a corridor or hall it touches, a hall two onto each corridor, and a quarter of
    the walls between neighbouring rooms one more. Corridors meet without a wall (an opening
    as long as the junction)."""
    shared = {}
    for i in range(len(spaces)):
        for j in range(i + 1, len(spaces)):
            seg = _shared(spaces[i], spaces[j])
            if seg is not None:
                shared[(i, j)] = seg
    doors: dict[tuple[int, int], list[tuple[float, float]]] = {key: [] for key in shared}

    def add(key: tuple[int, int], widths: tuple[float, float]) -> None:
        door = _place_door(rng, shared[key], widths, doors[key])
        if door is not None:
            doors[key].append(door)

    for i, space in enumerate(spaces):
        mine = [key for key in shared if i in key]
        if space.kind == "room":
            onto = [k for k in mine if spaces[k[0] + k[1] - i].kind != "room"] or mine
            add(onto[int(rng.integers(len(onto)))], DOOR_WIDTH_M)
        elif space.kind == "hall":
            for key in mine:
                if spaces[key[0] + key[1] - i].kind == "corridor":
                    add(key, HALL_DOOR_WIDTH_M)
                    add(key, HALL_DOOR_WIDTH_M)
    for i, j in shared:
        if spaces[i].kind == spaces[j].kind == "room" and rng.random() < 0.25:
            add((i, j), DOOR_WIDTH_M)
    walls: list[Segment] = []
    for x1, y1, x2, y2 in ((0.0, 0.0, w, 0.0), (w, 0.0, w, h), (0.0, h, w, h), (0.0, 0.0, 0.0, h)):
        walls += split_wall(x1, y1, x2, y2)
    openings: list[_Door] = []
    for key, (x1, y1, x2, y2) in shared.items():
        along_x = y1 == y2
        if spaces[key[0]].kind == spaces[key[1]].kind == "corridor":
            # no wall where corridors meet: one opening as long as the junction, kept clear
            c, width = ((x1 + x2) / 2, x2 - x1) if along_x else ((y1 + y2) / 2, y2 - y1)
            openings.append(_Door(c if along_x else x1, y1 if along_x else c, along_x, width))
            continue
        walls += split_wall(x1, y1, x2, y2, doors=tuple(doors[key]))
        for c, width in doors[key]:
            openings.append(_Door(c if along_x else x1, y1 if along_x else c, along_x, width))
    return walls, openings


# ---------------------------------------------------------------------- furniture
#: Obstacle types per kind of space, with their probabilities.
_FURNITURE: dict[Kind, tuple[tuple[str, ...], tuple[float, ...]]] = {
    "room": (("desk", "cabinet", "box"), (0.5, 0.2, 0.3)),
    "hall": (("pillar", "desk", "plant", "box"), (0.3, 0.3, 0.2, 0.2)),
    "corridor": (("cabinet", "pillar", "box"), (0.4, 0.3, 0.3)),
}
_DENSITY: dict[Kind, float] = {"room": 1.0, "hall": 0.8, "corridor": 0.25}


def _aabb(box: Box) -> tuple[float, float, float, float]:
    xs, ys = zip(*box.corners(), strict=True)
    return min(xs), min(ys), max(xs), max(ys)


def _gap(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    """Euclidean gap between two axis-aligned boxes (x0, y0, x1, y1); 0 if they overlap."""
    dx = max(a[0] - b[2], b[0] - a[2], 0.0)
    dy = max(a[1] - b[3], b[1] - a[3], 0.0)
    return math.hypot(dx, dy)


def _spot(rng: np.random.Generator, lo: float, hi: float) -> float:
    """A uniform coordinate in [lo, hi]; NaN if the interval is empty (the obstacle does not
    fit; a draw is made either way, so the stream does not depend on the outcome)."""
    v = float(rng.uniform(0.0, 1.0))
    return lo + v * (hi - lo) if hi >= lo else math.nan


def _candidate(rng: np.random.Generator, space: _Space, t: float) -> Box:
    """A random obstacle for ``space``: against one of its walls (cabinets, most desks) or
    free-standing at least :data:`PASSAGE_M` from them (its centre NaN if it cannot be)."""
    names, probs = _FURNITURE[space.kind]
    kind = names[int(rng.choice(len(names), p=probs))]
    if kind in ("desk", "cabinet"):
        long, deep, height = (
            (rng.uniform(1.2, 1.8), rng.uniform(0.6, 0.8), 0.75)
            if kind == "desk"
            else (rng.uniform(0.8, 1.6), rng.uniform(0.4, 0.6), 1.8)
        )
        long, deep = _q(long), _q(deep)
        if kind == "cabinet" or rng.random() < 0.7:
            side = int(rng.integers(4))  # 0 south, 1 east, 2 north, 3 west
            off = t / 2 + 0.02 + deep / 2
            if side in (0, 2):
                x = _spot(rng, space.x0 + long / 2, space.x1 - long / 2)
                y = space.y0 + off if side == 0 else space.y1 - off
                return Box(_q(x), y, long, deep, height=height)
            y = _spot(rng, space.y0 + long / 2, space.y1 - long / 2)
            x = space.x0 + off if side == 3 else space.x1 - off
            return Box(x, _q(y), deep, long, height=height)
        sx, sy = (long, deep) if rng.random() < 0.5 else (deep, long)
        yaw, height = 0.0, height
    elif kind == "pillar":
        sx = sy = _q(rng.uniform(0.3, 0.6))
        yaw, height = 0.0, 2.5
    elif kind == "plant":
        sx = sy = _q(rng.uniform(0.4, 0.6))
        yaw, height = 0.0, 1.0
    else:  # a box, at any angle
        sx, sy = _q(rng.uniform(0.4, 0.9)), _q(rng.uniform(0.4, 0.9))
        yaw, height = round(float(rng.uniform(0.0, math.pi / 2)), 3), _q(rng.uniform(0.5, 1.0))
    r = math.hypot(sx, sy) / 2 + t / 2 + PASSAGE_M
    x, y = _spot(rng, space.x0 + r, space.x1 - r), _spot(rng, space.y0 + r, space.y1 - r)
    return Box(_q(x), _q(y), sx, sy, yaw, height)


def _furnish(
    rng: np.random.Generator, spaces: list[_Space], doors: list[_Door], clutter: float, t: float
) -> list[Box]:
    """Obstacles per space, Poisson-many for its area and ``clutter``, each clear of the
    doorways and :data:`PASSAGE_M` from the others (30 tries each, else left out)."""
    keepouts = [d.keepout() for d in doors]
    placed: list[Box] = []
    boxes: list[tuple[float, float, float, float]] = []
    for space in spaces:
        n = int(rng.poisson(clutter * OBSTACLES_PER_M2 * _DENSITY[space.kind] * space.area))
        inner = (space.x0 + t / 2, space.y0 + t / 2, space.x1 - t / 2, space.y1 - t / 2)
        for _ in range(n):
            for _ in range(30):
                box = _candidate(rng, space, t)
                if math.isnan(box.cx) or math.isnan(box.cy):
                    continue
                bb = _aabb(box)
                if min(bb[0] - inner[0], bb[1] - inner[1], inner[2] - bb[2], inner[3] - bb[3]) < 0:
                    continue
                if any(_gap(bb, k) == 0.0 for k in keepouts):
                    continue
                if any(_gap(bb, o) < PASSAGE_M for o in boxes):
                    continue
                placed.append(box)
                boxes.append(bb)
                break
    return placed


# ---------------------------------------------------------------------- free space
def _occupancy(rows: np.ndarray, bounds: tuple[float, float, float, float]) -> np.ndarray:
    """(ny, nx) bool grid of :data:`GRID_M` cells over ``bounds``: True where a cell's centre
    lies within half a cell of one of the rectangles ``rows`` (:func:`world_boxes`)."""
    x0, y0, x1, y1 = bounds
    nx, ny = int(math.ceil((x1 - x0) / GRID_M)), int(math.ceil((y1 - y0) / GRID_M))
    occ = np.zeros((ny, nx), bool)
    pad = GRID_M / 2
    for cx, cy, hx, hy, yaw, _h in rows:
        c, s = math.cos(yaw), math.sin(yaw)
        ex = abs(c) * hx + abs(s) * hy + pad
        ey = abs(s) * hx + abs(c) * hy + pad
        i0, i1 = max(int((cx - ex - x0) / GRID_M), 0), min(int((cx + ex - x0) / GRID_M) + 1, nx)
        j0, j1 = max(int((cy - ey - y0) / GRID_M), 0), min(int((cy + ey - y0) / GRID_M) + 1, ny)
        if i0 >= i1 or j0 >= j1:
            continue
        px = x0 + (np.arange(i0, i1) + 0.5) * GRID_M - cx
        py = y0 + (np.arange(j0, j1) + 0.5) * GRID_M - cy
        dx, dy = px[None, :], py[:, None]
        inside = (np.abs(c * dx + s * dy) <= hx + pad) & (np.abs(c * dy - s * dx) <= hy + pad)
        occ[j0:j1, i0:i1] |= inside
    return occ


def free_space(world: World, clearance_m: float = FREE_MARGIN_M) -> tuple[np.ndarray, np.ndarray]:
    """(clearance, labels) on a :data:`GRID_M` grid over ``world.bounds`` (row j, column i is
    the cell centred at (xmin + (i + ½)·GRID_M, ymin + (j + ½)·GRID_M)).

    ``clearance``: each cell's distance (m) to the nearest wall or obstacle cell (0 inside
    one). ``labels``: the 4-connected components (1, 2, ...; 0 elsewhere) of the cells where
    the robot can turn on the spot, those farther than :data:`TURN_RADIUS_M` + ``clearance_m``
    (+ one cell, for the rasterisation) from every wall and obstacle.
    """
    occ = _occupancy(world_boxes(world), world.bounds)
    clearance = ndimage.distance_transform_edt(~occ) * GRID_M
    labels, _ = ndimage.label(clearance > TURN_RADIUS_M + clearance_m + GRID_M)
    return clearance, labels


def _cell(world: World, x: float, y: float) -> tuple[int, int]:
    x0, y0, _, _ = world.bounds
    return int((y - y0) / GRID_M), int((x - x0) / GRID_M)


def _connect(world: World, boxes: list[Box]) -> tuple[World, np.ndarray, np.ndarray]:
    """``world`` with its free space in one component: while there are more, the latest
    obstacle next to a cut-off component is taken out. Returns (world, clearance, mask of the
    component)."""
    while True:
        clearance, labels = free_space(world)
        sizes = np.bincount(labels.ravel())
        sizes[0] = 0
        main = int(sizes.argmax())
        stray = (labels > 0) & (labels != main)
        if not stray.any() or not boxes:
            return world, clearance, labels == main
        x0, y0, _, _ = world.bounds
        js, is_ = np.nonzero(stray)
        px, py = x0 + (is_ + 0.5) * GRID_M, y0 + (js + 0.5) * GRID_M
        reach = TURN_RADIUS_M + FREE_MARGIN_M + 2 * GRID_M
        drop = len(boxes) - 1
        for k in range(len(boxes) - 1, -1, -1):
            bx0, by0, bx1, by1 = _aabb(boxes[k])
            near = (px > bx0 - reach) & (px < bx1 + reach) & (py > by0 - reach) & (py < by1 + reach)
            if near.any():
                drop = k
                break
        del boxes[drop]
        world = World(world.name, world.walls, tuple(boxes), world.start_pose)


def _start(rng: np.random.Generator, world: World, clearance: np.ndarray, free: np.ndarray):
    """A start pose in the connected free space, its turning circle at least
    :data:`START_CLEARANCE_M` from everything, facing any way."""
    ok = free & (clearance > TURN_RADIUS_M + START_CLEARANCE_M + GRID_M)
    js, is_ = np.nonzero(ok if ok.any() else free)
    k = int(rng.integers(len(js)))
    x0, y0, _, _ = world.bounds
    x = round(x0 + (int(is_[k]) + 0.5) * GRID_M, 3)
    y = round(y0 + (int(js[k]) + 0.5) * GRID_M, 3)
    return (x, y, round(float(rng.uniform(-math.pi, math.pi)), 4))


@lru_cache(maxsize=64)
def generate_office(seed: int, clutter: float = DEFAULT_CLUTTER) -> World:
    """The generated office of ``seed`` and ``clutter`` (see the module's docstring); its
    name is the canonical spec string (``str(OfficeSpec(seed, clutter))``)."""
    spec = OfficeSpec(seed, clutter)
    t = World.wall_thickness
    layout_rng, furniture_rng, start_rng = (np.random.default_rng([seed, k]) for k in range(3))
    w, h, spaces = _layout(layout_rng)
    walls, doors = _walls(layout_rng, w, h, spaces)
    boxes = _furnish(furniture_rng, spaces, doors, clutter, t)
    # a provisional start pose: World needs one; the real one is chosen on the free space
    world = World(str(spec), tuple(walls), tuple(boxes), (w / 2, h / 2, 0.0))
    world, clearance, free = _connect(world, boxes)
    return World(world.name, world.walls, world.boxes, _start(start_rng, world, clearance, free))
