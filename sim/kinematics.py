"""Kinematic drive of N PeopleBots against static walls and boxes (numpy only, no pybullet).

The MobileSim model (docs/sim.md, "Kinematic physics"): every physics substep the PeopleBot's
speed controller ramps (v, ω) toward the commanded targets (the arithmetic of
:func:`sim.robot.VelocityRamp.step`, over arrays), the pose follows the exact arc of constant
(v, ω) over the substep, and a substep whose end pose would make the footprint octagon overlap a
wall or box is cut back, by bisection of its time, to the last free pose: the robot stops *at*
the obstacle, never in it. A bumper (front / rear half of the octagon) is pressed while an
obstacle is within :data:`sim.robot.BUMPER_TRAVEL_M` of that half.

Every operation is elementwise over robots (no reduction across robots, sines and cosines
from :mod:`math`), so a robot's trajectory does not depend on the other robots of its batch.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from . import robot as rb
from .geometry import footprint, world_boxes
from .worlds import World

__all__ = [
    "CONTACT_SPLITS",
    "FOOTPRINT_HALVES",
    "ContactModel",
    "DriveArrays",
    "arc_pose",
    "cos_sin",
    "drive_cycle",
]

#: A blocked substep's time is searched on a grid of ``CONTACT_SPLITS``² = 64 equal parts, in
#: two rounds of ``CONTACT_SPLITS`` points: the robot stops within 1/64 of a substep's travel
#: of the obstacle (no footprint point moves more than 0.4 mm in 1/64 of a 20 ms substep), far
#: inside the bumper's 3 mm switch travel.
CONTACT_SPLITS = 8


def _halves() -> np.ndarray:
    """Front and rear half of the footprint octagon, (2, 6, 2), each counter-clockwise."""
    o = footprint()
    hy = rb.WIDTH_M / 2
    front = np.array([o[7], o[0], o[1], (0.0, hy), (0.0, -hy), o[6]])
    rear = np.array([(0.0, hy), o[2], o[3], o[4], o[5], (0.0, -hy)])
    return np.stack([front, rear])


#: The bumper shells in the robot frame: index 0 the front half, 1 the rear half.
FOOTPRINT_HALVES = _halves()


def _half_axes() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Unit outward edge normals (x, y) of each half, (2, 6) each, and the half's extent
    along them (lo, hi)."""
    edges = np.roll(FOOTPRINT_HALVES, -1, axis=-2) - FOOTPRINT_HALVES
    nx, ny = edges[..., 1], -edges[..., 0]
    norm = np.sqrt(nx * nx + ny * ny)
    nx, ny = nx / norm, ny / norm
    proj = (
        FOOTPRINT_HALVES[:, None, :, 0] * nx[..., None]
        + FOOTPRINT_HALVES[:, None, :, 1] * ny[..., None]
    )
    return nx, ny, proj.min(-1), proj.max(-1)


_NX, _NY, _LO, _HI = _half_axes()
_VX, _VY = FOOTPRINT_HALVES[..., 0], FOOTPRINT_HALVES[..., 1]


@dataclass(frozen=True)
class DriveArrays:
    """Per-robot :class:`sim.robot.DriveLimits` as (N,) float64 arrays."""

    max_wheel: np.ndarray
    max_lin: np.ndarray
    max_rot: np.ndarray
    lin_accel: np.ndarray
    lin_decel: np.ndarray
    rot_accel: np.ndarray
    rot_decel: np.ndarray
    track: np.ndarray

    @classmethod
    def of(cls, limits: Sequence[rb.DriveLimits]) -> DriveArrays:
        def col(name: str) -> np.ndarray:
            return np.array([float(getattr(lim, name)) for lim in limits], np.float64)

        return cls(
            col("max_wheel_m_s"),
            col("max_lin_m_s"),
            col("max_rot_rad_s"),
            col("lin_accel"),
            col("lin_decel"),
            col("rot_accel"),
            col("rot_decel"),
            col("track_m"),
        )

    def take(self, idx: np.ndarray) -> DriveArrays:
        return DriveArrays(*(getattr(self, f)[idx] for f in self.__dataclass_fields__))

    def targets(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(v m/s, ω rad/s) wanted for wheel commands in [-1, 1], as ``VelocityRamp.targets``."""
        vl, vr = left * self.max_wheel, right * self.max_wheel
        v = np.minimum(np.maximum((vl + vr) / 2, -self.max_lin), self.max_lin)
        w = np.minimum(np.maximum((vr - vl) / self.track, -self.max_rot), self.max_rot)
        return v, w


def cos_sin(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of each element, from :mod:`math` one element at a time: the same bits
    whatever the array's length or alignment (numpy's SIMD loops need not promise that)."""
    vals = a.tolist()
    return (
        np.array([math.cos(t) for t in vals], np.float64),
        np.array([math.sin(t) for t in vals], np.float64),
    )


def arc_pose(
    x: np.ndarray, y: np.ndarray, yaw: np.ndarray, v: np.ndarray, w: np.ndarray, dt: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pose after driving at constant (v, ω) for ``dt``: the exact circular arc.

    Chord length v·dt·sin(h)/h along the heading yaw + h, h = ω·dt/2 (a straight line for
    ω = 0); yaw advances by ω·dt and is not wrapped (no rounding of a standing robot's yaw).
    """
    h = w * dt * 0.5
    sinc = np.array([math.sin(t) / t if t != 0.0 else 1.0 for t in h.tolist()], np.float64)
    chord = v * dt * sinc
    c, s = cos_sin(yaw + h)
    return x + chord * c, y + chord * s, yaw + w * dt


class ContactModel:
    """The obstacles the footprint can touch: the walls and boxes of one or more worlds, as
    oriented rectangles (:func:`sim.geometry.world_boxes`).

    Obstacles lower than the bumper shells (:data:`sim.robot.BUMPER_BOTTOM_M`) pass under the
    robot, as in the dynamic mode. Robot i belongs to world ``world_of[i]``.
    """

    def __init__(self, worlds: Sequence[World], world_of: np.ndarray) -> None:
        rows, owner = [], []
        for k, world in enumerate(worlds):
            r = world_boxes(world)
            r = r[r[:, 5] > rb.BUMPER_BOTTOM_M]
            rows.append(r)
            owner.append(np.full(len(r), k))
        self.rows = np.concatenate(rows)
        self.owner = np.concatenate(owner)
        self.world_of = np.asarray(world_of)
        self._cos, self._sin = cos_sin(self.rows[:, 4])
        #: farthest footprint point from the base frame (m)
        self.radius = float(np.sqrt((FOOTPRINT_HALVES**2).sum(axis=-1)).max())

    def near_pairs(
        self, idx: np.ndarray, x: np.ndarray, y: np.ndarray, reach: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(positions into ``idx``, obstacle ids) of the obstacles within ``radius + reach``
        of the base frame at (x, y) of robot ``idx[j]``: the only ones its footprint can touch
        while no point of it moves more than ``reach`` (m)."""
        dx = x[:, None] - self.rows[None, :, 0]
        dy = y[:, None] - self.rows[None, :, 1]
        lx = np.maximum(np.abs(self._cos * dx + self._sin * dy) - self.rows[:, 2], 0.0)
        ly = np.maximum(np.abs(self._cos * dy - self._sin * dx) - self.rows[:, 3], 0.0)
        lim = self.radius + reach
        near = (lx * lx + ly * ly <= (lim * lim)[:, None]) & (
            self.owner[None, :] == self.world_of[idx][:, None]
        )
        return np.nonzero(near)

    def separations(
        self, pr: np.ndarray, pb: np.ndarray, x: np.ndarray, y: np.ndarray, yaw: np.ndarray
    ) -> np.ndarray:
        """(P, 2): signed separation (m) of the front / rear bumper half of the robot at pose
        (x, y, yaw)[pr[k]] from obstacle ``pb[k]``: the largest gap between their projections
        on any edge normal of either polygon (separating-axis theorem).

        Negative: the polygons overlap. Zero: they touch. Positive: they are apart, by at least
        this much (it is a lower bound of the Euclidean distance, equal to it when the nearest
        features are an edge and a vertex or two parallel edges).
        """
        c, s = cos_sin(yaw)
        c, s = c[pr, None], s[pr, None]
        dx, dy = self.rows[pb, 0, None] - x[pr, None], self.rows[pb, 1, None] - y[pr, None]
        # obstacle centre, and its x and y axes, in the robot frame: (P, 1) each
        rx, ry = c * dx + s * dy, c * dy - s * dx
        bc, bs = self._cos[pb, None], self._sin[pb, None]
        ax, ay = c * bc + s * bs, c * bs - s * bc
        # the obstacle's axes as (P, 2) rows (x axis, y axis) and its half extents along them
        ux = np.concatenate([ax, -ay], axis=1)
        uy = np.concatenate([ay, ax], axis=1)
        h = self.rows[pb, 2:4]
        # on the robot's edge normals (P, 2 halves, 6): obstacle centre ± its radius there
        centre = rx[:, :, None] * _NX + ry[:, :, None] * _NY
        half = h[:, 0, None, None] * np.abs(ax[:, :, None] * _NX + ay[:, :, None] * _NY)
        half += h[:, 1, None, None] * np.abs(ax[:, :, None] * _NY - ay[:, :, None] * _NX)
        sep = np.maximum(centre - half - _HI, _LO - centre - half).max(-1)
        # on the obstacle's axes (P, 2 axes, 2 halves): the halves' vertex extents
        proj = ux[:, :, None, None] * _VX + uy[:, :, None, None] * _VY
        mid = (rx * ux + ry * uy)[:, :, None]
        gap = np.maximum(proj.min(-1) - (mid + h[:, :, None]), (mid - h[:, :, None]) - proj.max(-1))
        return np.maximum(sep, gap.max(axis=1))

    def blocked(
        self, pr: np.ndarray, pb: np.ndarray, x: np.ndarray, y: np.ndarray, yaw: np.ndarray
    ) -> np.ndarray:
        """(len(x),) bool: the footprint of robot i at (x, y, yaw)[i] overlaps one of its
        obstacles (pairs ``pr``, ``pb``)."""
        hit = (self.separations(pr, pb, x, y, yaw) < 0).any(axis=1)
        out = np.zeros(len(x), bool)
        out[pr[hit]] = True
        return out


def _first_contact(
    contact: ContactModel,
    pr: np.ndarray,
    pb: np.ndarray,
    pose: tuple[np.ndarray, np.ndarray, np.ndarray],
    v: np.ndarray,
    w: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The substep fraction to stop at, and the pairs' separations there.

    Searched on the grid of 1/``CONTACT_SPLITS``² of the substep, in ``CONTACT_SPLITS`` × 2
    evaluations: the points lo, lo + (hi - lo)/k, ... of [lo, hi] (k = ``CONTACT_SPLITS``; lo
    free, hi overlapping: at first the robot's pose now and the substep's end, which the caller
    found overlapping), twice, each time keeping the cell before the first overlapping point.
    The robot stops at the last free point, so it never passes through an obstacle.
    """
    n = len(v)
    k = CONTACT_SPLITS
    grid = np.arange(k) / k
    rep = np.repeat(np.arange(n), k)
    # pair (robot j, obstacle b) once for each grid point g of robot j: cell j·k + g
    cell = (pr[:, None] * k + np.arange(k)).reshape(-1)
    cell_b = np.repeat(pb, k)
    x, y, yaw = (a[rep] for a in pose)
    vv, ww = v[rep], w[rep]
    rows, pairs = np.arange(n), np.arange(len(pr))
    lo, hi = np.zeros(n), np.ones(n)
    for _ in range(2):
        t = lo[:, None] + (hi - lo)[:, None] * grid  # (n, k); t[:, 0] = lo is free
        px, py, pyaw = arc_pose(x, y, yaw, vv, ww, dt * t.reshape(-1))
        sep = contact.separations(cell, cell_b, px, py, pyaw)  # (P·k, 2)
        bad = np.zeros(n * k, bool)
        bad[cell[(sep < 0).any(axis=1)]] = True
        bad = bad.reshape(n, k)
        first = np.where(bad.any(axis=1), bad.argmax(axis=1), k)  # k: the interval's end
        stop = np.maximum(first - 1, 0)  # t[:, 0] is free: first >= 1
        hi = np.where(first < k, t[rows, np.minimum(first, k - 1)], hi)
        lo = t[rows, stop]
    return lo, sep.reshape(len(pr), k, 2)[pairs, stop[pr]]


def drive_cycle(
    contact: ContactModel,
    idx: np.ndarray,
    pose: tuple[np.ndarray, np.ndarray, np.ndarray],
    ramps: Sequence[rb.VelocityRamp],
    targets: tuple[np.ndarray, np.ndarray],
    limits: DriveArrays,
    substeps: int,
    dt: float,
) -> tuple[tuple[np.ndarray, ...], np.ndarray, np.ndarray]:
    """One control cycle of the robots ``idx``: ``substeps`` ramp steps of ``dt``, each
    moving to contact.

    ``pose`` (x, y, yaw) and ``targets`` (v, ω) are (n,) arrays of those robots, ``ramps``
    their speed controllers (the dynamic mode's :class:`sim.robot.VelocityRamp`, stepped in
    place). A blocked substep leaves the ramp at the speeds the robot achieved (the fraction it
    moved), as the dynamic mode restarts the ramp of a stalled wheel from its measured speed.
    Returns (pose, bumper_front, bumper_rear); a bumper is pressed if after any substep its
    separation from an obstacle is at most the switch travel.

    Only obstacles a robot can come within the switch travel of during the cycle are checked
    per substep: no footprint point moves faster than max(|v|, |v_target|) +
    radius · max(|ω|, |ω_target|) while the ramp runs toward its targets.
    """
    x, y, yaw = pose
    v_t, w_t = targets
    v = np.array([r.v for r in ramps])
    w = np.array([r.w for r in ramps])
    n = len(x)
    span = dt * substeps
    travel = (
        np.maximum(np.abs(v), np.abs(v_t)) + contact.radius * np.maximum(np.abs(w), np.abs(w_t))
    ) * span
    # The separation underestimates the distance by at most a factor cos(45°) (a half's edge
    # normals are at most 90° apart, the side and the cut): an obstacle farther than this can
    # neither be touched nor come within the switch travel, by distance or by separation.
    reach = (travel + rb.BUMPER_TRAVEL_M) * math.sqrt(2.0)
    front = np.zeros(n, bool)
    rear = np.zeros(n, bool)
    pr, pb = contact.near_pairs(idx, x, y, reach + 1e-6)
    if len(pr):
        close = contact.separations(pr, pb, x, y, yaw).min(axis=1) <= reach[pr] + 1e-6
        pr, pb = pr[close], pb[close]
    dts = np.full(n, dt)
    goals = list(zip(v_t.tolist(), w_t.tolist(), strict=True))
    for _ in range(substeps):
        for r, (gv, gw) in zip(ramps, goals, strict=True):
            r.step(gv, gw, dt)
        v = np.array([r.v for r in ramps])
        w = np.array([r.w for r in ramps])
        nx, ny, nyaw = arc_pose(x, y, yaw, v, w, dts)
        if len(pr):
            sep = contact.separations(pr, pb, nx, ny, nyaw)
            hit = np.unique(pr[(sep < 0).any(axis=1)])
            if len(hit):
                sel = np.isin(pr, hit)
                local = np.searchsorted(hit, pr[sel])
                frac, sep[sel] = _first_contact(
                    contact, local, pb[sel], (x[hit], y[hit], yaw[hit]), v[hit], w[hit], dt
                )
                # the same expression as the grid point's pose: the same bits
                hx, hy, hyaw = arc_pose(x[hit], y[hit], yaw[hit], v[hit], w[hit], dt * frac)
                nx[hit], ny[hit], nyaw[hit] = hx, hy, hyaw
                for j, f in zip(hit.tolist(), frac.tolist(), strict=True):
                    ramps[j].v *= f
                    ramps[j].w *= f
            pressed = sep <= rb.BUMPER_TRAVEL_M
            front[pr[pressed[:, 0]]] = True
            rear[pr[pressed[:, 1]]] = True
        x, y, yaw = nx, ny, nyaw
    return (x, y, yaw), front, rear
