"""Headless top-down rendering (numpy only): walls, boxes, the robot and its sonar readings."""

from __future__ import annotations

import math

import numpy as np

from . import robot as rb
from .geometry import box_corners, footprint, world_boxes
from .worlds import World

__all__ = ["TopDownRenderer"]

_WALL = np.array([40, 40, 40], np.uint8)
_FLOOR = np.array([245, 245, 240], np.uint8)
_ROBOT = np.array([200, 30, 30], np.uint8)
_RAY = np.array([30, 120, 220], np.uint8)
_HIT = np.array([0, 160, 0], np.uint8)


def _fill_polygon(img: np.ndarray, poly_px: np.ndarray, color: np.ndarray) -> None:
    """Fill a convex polygon given in pixel coordinates (col, row), counter-clockwise or not."""
    h, w = img.shape[:2]
    c0, r0 = np.floor(poly_px.min(axis=0)).astype(int)
    c1, r1 = np.ceil(poly_px.max(axis=0)).astype(int)
    c0, r0, c1, r1 = max(c0, 0), max(r0, 0), min(c1, w - 1), min(r1, h - 1)
    if c0 > c1 or r0 > r1:
        return
    cc, rr = np.meshgrid(np.arange(c0, c1 + 1) + 0.5, np.arange(r0, r1 + 1) + 0.5)
    inside_pos = np.ones(cc.shape, bool)
    inside_neg = np.ones(cc.shape, bool)
    n = len(poly_px)
    for i in range(n):
        (x0, y0), (x1, y1) = poly_px[i], poly_px[(i + 1) % n]
        cross = (x1 - x0) * (rr - y0) - (y1 - y0) * (cc - x0)
        inside_pos &= cross >= 0
        inside_neg &= cross <= 0
    mask = inside_pos | inside_neg
    img[r0 : r1 + 1, c0 : c1 + 1][mask] = color


class TopDownRenderer:
    """Rasterises a :class:`World` once; :meth:`draw` adds the robot and rays per frame."""

    def __init__(
        self,
        world: World,
        px_per_m: float = 25.0,
        margin_m: float = 0.5,
        sonars: tuple[tuple[float, float, float], ...] = rb.SONARS,
    ) -> None:
        if not (px_per_m > 0):
            raise ValueError(f"px_per_m={px_per_m!r}; expected > 0")
        self.world = world
        self.sonars = sonars
        self.scale = float(px_per_m)
        xmin, ymin, xmax, ymax = world.bounds
        self.x0, self.y1 = xmin - margin_m, ymax + margin_m
        self.width = int(math.ceil((xmax - xmin + 2 * margin_m) * self.scale))
        self.height = int(math.ceil((ymax - ymin + 2 * margin_m) * self.scale))
        bg = np.empty((self.height, self.width, 3), np.uint8)
        bg[:] = _FLOOR
        for corners in box_corners(world_boxes(world)):
            pts = self.to_px(corners)
            # keep walls at least ~1.5 px thick so thin map lines stay visible
            centre = pts.mean(axis=0)
            d = pts - centre
            norm = np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
            pts = centre + d + d / norm * 0.75
            _fill_polygon(bg, pts, _WALL)
        self.background = bg

    def to_px(self, xy: np.ndarray) -> np.ndarray:
        """World metres (n, 2) → pixel (col, row) floats."""
        xy = np.asarray(xy, np.float64)
        return np.stack(
            [(xy[:, 0] - self.x0) * self.scale, (self.y1 - xy[:, 1]) * self.scale], axis=1
        )

    def _line(self, img: np.ndarray, a: np.ndarray, b: np.ndarray, color: np.ndarray) -> None:
        n = int(max(abs(b - a).max(), 1.0) * 2) + 1
        t = np.linspace(0.0, 1.0, n)[:, None]
        pts = np.floor(a + (b - a) * t).astype(int)
        ok = (pts[:, 0] >= 0) & (pts[:, 0] < self.width) & (pts[:, 1] >= 0)
        ok &= pts[:, 1] < self.height
        img[pts[ok, 1], pts[ok, 0]] = color

    def draw(self, pose: tuple[float, float, float], sonar_m: np.ndarray) -> np.ndarray:
        """An (H, W, 3) uint8 image: world, robot octagon, one ray per sonar to its reading."""
        img = self.background.copy()
        x, y, yaw = pose
        c, s = math.cos(yaw), math.sin(yaw)
        rot = np.array([[c, -s], [s, c]])
        body = footprint() @ rot.T + (x, y)
        _fill_polygon(img, self.to_px(body), _ROBOT)
        for (sx, sy, sh), r in zip(self.sonars, sonar_m, strict=True):
            p0 = np.array([sx / 1000, sy / 1000]) @ rot.T + (x, y)
            h = yaw + math.radians(sh)
            p1 = p0 + float(r) * np.array([math.cos(h), math.sin(h)])
            a, b = self.to_px(np.array([p0, p1]))
            self._line(img, a, b, _RAY)
            if r < rb.SONAR_MAX_M:
                hit = np.floor(b).astype(int)
                r0, c0 = max(hit[1] - 1, 0), max(hit[0] - 1, 0)
                img[r0 : hit[1] + 2, c0 : hit[0] + 2] = _HIT
        return img
