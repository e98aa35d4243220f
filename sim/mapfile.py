"""Reader for MobileRobots ``2D-Map`` text files (MobileSim / ARIA / MobileEyes maps).

Format handled (one record a line, coordinates in mm, headings in degrees)::

    2D-Map                                   (or 2D-Map-Ex, 2D-Map-Ex2, ...)
    MinPos: -11676 -4389                     header: "Key: value" lines, kept as text
    NumLines: 243                            NumLines / NumPoints are checked against the data
    Cairn: Dock -2822 -2937 -91.9 "" ICON "Dock"
    Cairn: Sim.BoxObstacle 0 0 0 "" ICON "" -5925 13406 -5425 13906
    LINES                                    then "x1 y1 x2 y2" per line
    DATA                                     then "x y" per line

``Cairn: <type> <x> <y> <theta> "<desc>" <icon> "<name>" [extra numbers]``: the fields are
shell-quoted. Sector cairns (``Sim.BoxObstacle``, ``ForbiddenArea``, ...) carry their rectangle
as four extra numbers x1 y1 x2 y2, relative to the cairn pose (the pose is 0 0 0 in practice);
line cairns (``ForbiddenLine``) carry their two end points the same way. Anything that does not
fit is refused with :class:`MapFormatError` naming the file and line.
"""

from __future__ import annotations

import math
import shlex
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .worlds import Box, Segment, World

__all__ = ["Cairn", "MapFile", "MapFormatError", "load_map", "parse_map"]

#: Coordinates beyond this (mm) are refused as absurd (10 km).
MAX_ABS_MM = 1e7
#: Boxes given by a Sim.BoxObstacle cairn without a rectangle get this size (mm).
DEFAULT_BOX_MM = 500.0
#: Height of Sim.BoxObstacle boxes in the pybullet world (m).
BOX_HEIGHT_M = 0.75


class MapFormatError(ValueError):
    """A ``.map`` file that is not a well-formed 2D-Map; the message names file and line."""


@dataclass(frozen=True)
class Cairn:
    """One ``Cairn:`` object: type, pose (mm, degrees), desc, icon, name, trailing numbers."""

    kind: str
    x: float
    y: float
    theta_deg: float
    desc: str
    icon: str
    name: str
    extra: tuple[float, ...]
    line: int


@dataclass(frozen=True)
class MapFile:
    """A parsed map. ``lines`` is (N, 4) x1 y1 x2 y2 mm; ``points`` is (M, 2) x y mm."""

    path: str
    version: str
    header: tuple[tuple[str, str], ...]
    cairns: tuple[Cairn, ...]
    lines: np.ndarray
    points: np.ndarray

    def header_value(self, key: str) -> str | None:
        """The first header value for ``key`` (without the colon), or None."""
        for k, v in self.header:
            if k == key:
                return v
        return None

    def start_pose_m(self) -> tuple[float, float, float]:
        """RobotHome (first), else Dock, else the centre of the line bounds; (x m, y m, yaw rad)."""
        for kind in ("RobotHome", "Dock"):
            for c in self.cairns:
                if c.kind == kind:
                    return (c.x / 1000.0, c.y / 1000.0, math.radians(c.theta_deg))
        lo = self.lines[:, :2].min(axis=0) if len(self.lines) else np.zeros(2)
        hi = self.lines[:, 2:].max(axis=0) if len(self.lines) else np.zeros(2)
        cx, cy = (lo + hi) / 2000.0
        return (float(cx), float(cy), 0.0)

    def boxes_m(self) -> tuple[Box, ...]:
        """``Sim.BoxObstacle`` cairns as boxes (metres); a cairn without a rectangle gets 0.5 m."""
        out: list[Box] = []
        for c in self.cairns:
            if c.kind != "Sim.BoxObstacle":
                continue
            th = math.radians(c.theta_deg)
            if len(c.extra) >= 4:
                x1, y1, x2, y2 = c.extra[:4]
                # rectangle corners are given in the cairn's frame (pose 0 0 0 in real files)
                lx, ly = (x1 + x2) / 2, (y1 + y2) / 2
                sx, sy = abs(x2 - x1), abs(y2 - y1)
                cx = c.x + math.cos(th) * lx - math.sin(th) * ly
                cy = c.y + math.sin(th) * lx + math.cos(th) * ly
            else:
                cx, cy, sx, sy = c.x, c.y, DEFAULT_BOX_MM, DEFAULT_BOX_MM
            if sx <= 0 or sy <= 0:
                continue
            out.append(Box(cx / 1000, cy / 1000, sx / 1000, sy / 1000, th, BOX_HEIGHT_M))
        return tuple(out)

    def to_world(self, wall_thickness: float = 0.05, enclose: bool = True) -> World:
        """Walls from LINES (DATA points are not used for physics), boxes from Sim.BoxObstacle.

        With ``enclose`` (the default) the four sides of the lines' bounding box are walls too,
        unless a line already is that side: a building map has doorways to the outside
        (AMROffice has several), and through one the robot would drive off into free space
        that never ends — in a 50-run Table 1 34 runs did, and then "learned" to drive
        straight at top speed with no crash. Enclosed, the robot stays in the building or in
        the pockets between its outer walls and the box.
        """
        walls = [
            Segment(float(a) / 1000, float(b) / 1000, float(c) / 1000, float(d) / 1000)
            for a, b, c, d in self.lines
            if (a, b) != (c, d)
        ]
        if enclose and walls:
            walls += _enclosure(walls)
        return World(
            name=Path(self.path).name,
            walls=tuple(walls),
            boxes=self.boxes_m(),
            start_pose=self.start_pose_m(),
            wall_thickness=wall_thickness,
        )


def _enclosure(walls: list[Segment]) -> list[Segment]:
    """The sides of the walls' bounding box that are not walls already."""
    xs = [v for w in walls for v in (w.x1, w.x2)]
    ys = [v for w in walls for v in (w.y1, w.y2)]
    x0, x1, y0, y1 = min(xs), max(xs), min(ys), max(ys)
    sides = [Segment(x0, y0, x1, y0), Segment(x1, y0, x1, y1), Segment(x1, y1, x0, y1),
             Segment(x0, y1, x0, y0)]  # fmt: skip
    have = {frozenset({(w.x1, w.y1), (w.x2, w.y2)}) for w in walls}
    return [s for s in sides if frozenset({(s.x1, s.y1), (s.x2, s.y2)}) not in have]


def _num(tok: str, where: str) -> float:
    try:
        v = float(tok)
    except ValueError:
        raise MapFormatError(f"{where}: {tok!r} is not a number") from None
    if not math.isfinite(v) or abs(v) > MAX_ABS_MM:
        raise MapFormatError(f"{where}: {tok!r} is not a finite coordinate within ±{MAX_ABS_MM:g}")
    return v


def _nums(fields: list[str], count: int, where: str) -> list[float]:
    if len(fields) != count:
        raise MapFormatError(f"{where}: expected {count} numbers, got {len(fields)} fields")
    return [_num(t, where) for t in fields]


def _cairn(rest: str, where: str, lineno: int) -> Cairn:
    try:
        toks = shlex.split(rest, posix=True)
    except ValueError as e:
        raise MapFormatError(f"{where}: bad Cairn quoting ({e})") from None
    if len(toks) < 7:
        raise MapFormatError(
            f"{where}: Cairn needs 'type x y theta desc icon name', got {len(toks)} fields"
        )
    x, y, th = (_num(t, where) for t in toks[1:4])
    extra = tuple(_num(t, where) for t in toks[7:])
    return Cairn(toks[0], x, y, th, toks[4], toks[5], toks[6], extra, lineno)


def _expected_count(header: list[tuple[str, str, int]], key: str, name: str) -> int | None:
    for k, v, lineno in header:
        if k == key:
            try:
                n = int(v.split()[0])
            except (ValueError, IndexError):
                raise MapFormatError(f"{name}:{lineno}: {key}: {v!r} is not an integer") from None
            if n < 0:
                raise MapFormatError(f"{name}:{lineno}: {key}: {n} is negative")
            return n
    return None


def parse_map(data: bytes | str, name: str = "<map>") -> MapFile:
    """Parse the text of a 2D-Map; ``name`` is used in error messages."""
    if isinstance(data, bytes):
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as e:
            lineno = data[: e.start].count(b"\n") + 1
            raise MapFormatError(f"{name}:{lineno}: not UTF-8 text (binary content?)") from None
    else:
        text = data
    raw = text.splitlines()
    if not raw:
        raise MapFormatError(f"{name}:1: empty file; expected a '2D-Map' first line")
    version = raw[0].strip()
    if not version.startswith("2D-Map"):
        raise MapFormatError(f"{name}:1: first line {raw[0][:40]!r}; expected '2D-Map...'")

    header: list[tuple[str, str, int]] = []
    cairns: list[Cairn] = []
    lines: list[list[float]] = []
    points: list[list[float]] = []
    section = "header"
    for i, line in enumerate(raw[1:], start=2):
        where = f"{name}:{i}"
        if any(ord(ch) < 32 and ch != "\t" for ch in line) or "\x7f" in line:
            raise MapFormatError(f"{where}: control characters (binary content?)")
        s = line.strip()
        if not s:
            continue
        if s == "LINES" or s == "DATA":
            section = s
            continue
        if section == "LINES":
            lines.append(_nums(s.split(), 4, where))
        elif section == "DATA":
            points.append(_nums(s.split(), 2, where))
        else:
            key, sep, value = s.partition(":")
            if not sep or not key or " " in key:
                raise MapFormatError(f"{where}: {s[:40]!r} is not a 'Key: value' header line")
            if key == "Cairn":
                cairns.append(_cairn(value, where, i))
            else:
                header.append((key, value.strip(), i))

    for key, got, what in (("NumLines", len(lines), "LINES"), ("NumPoints", len(points), "DATA")):
        want = _expected_count(header, key, name)
        if want is not None and want != got:
            raise MapFormatError(
                f"{name}:{len(raw)}: {what} section has {got} entries but header {key}: {want}"
                " (truncated or corrupt file?)"
            )
    if not lines and not any(c.kind == "Sim.BoxObstacle" for c in cairns):
        raise MapFormatError(f"{name}:{len(raw)}: no LINES and no Sim.BoxObstacle; nothing to map")
    return MapFile(
        path=name,
        version=version,
        header=tuple((k, v) for k, v, _ in header),
        cairns=tuple(cairns),
        lines=np.asarray(lines, dtype=np.float64).reshape(-1, 4),
        points=np.asarray(points, dtype=np.float64).reshape(-1, 2),
    )


def load_map(path: str | Path) -> MapFile:
    """Read and parse a ``.map`` file; :class:`MapFormatError` on malformed content."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise MapFormatError(f"{p}: cannot read ({e.strerror})") from None
    return parse_map(data, name=str(p))
