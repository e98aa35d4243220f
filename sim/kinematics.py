"""Kinematic drive of N PeopleBots against static walls and boxes (numpy only, no pybullet).

The MobileSim model (docs/sim.md, "Kinematic physics"): every physics substep the PeopleBot's
speed controller ramps (v, ω) toward the commanded targets (:func:`sim.robot.ramp_speed`, the
rule of :meth:`sim.robot.VelocityRamp.step`), the pose follows the exact arc of constant (v, ω)
over the substep, and a substep whose end pose would make the footprint octagon overlap a wall
or box is cut back, by a grid search of its time, to the last free pose: the robot stops *at*
the obstacle, never in it. A bumper (front / rear half of the octagon) is pressed while an
obstacle is within :data:`sim.robot.BUMPER_TRAVEL_M` of that half.

Every operation is elementwise over robots (no reduction across robots, sines and cosines
from :mod:`math`), so a robot's trajectory does not depend on the other robots of its batch;
and each substep is the same floating-point operations however :func:`drive_cycle` groups
the substeps and robots (so the trajectories are those of stepping one substep at a time).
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
    "PairRows",
    "arc_pose",
    "cos_sin",
    "drive_cycle",
    "pair_separations",
    "ramp_sequence",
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

    def targets(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """(2, N): (v m/s, ω rad/s) wanted for wheel commands in [-1, 1], as
        ``VelocityRamp.targets``."""
        vl, vr = left * self.max_wheel, right * self.max_wheel
        out = np.empty((2, len(vl)))
        np.minimum(np.maximum((vl + vr) / 2, -self.max_lin), self.max_lin, out=out[0])
        np.minimum(np.maximum((vr - vl) / self.track, -self.max_rot), self.max_rot, out=out[1])
        return out


def cos_sin(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of each element, from :mod:`math` one element at a time: the same bits
    whatever the array's length or alignment (numpy's SIMD loops need not promise that)."""
    vals = a.tolist()
    n = len(vals)
    return (
        np.fromiter(map(math.cos, vals), np.float64, n),
        np.fromiter(map(math.sin, vals), np.float64, n),
    )


def _sinc(h: np.ndarray) -> np.ndarray:
    """sin(h)/h, 1 at h = 0: :func:`math.sin` per element, then an IEEE division (the bits of
    ``math.sin(t) / t``)."""
    sin = np.fromiter(map(math.sin, h.tolist()), np.float64, len(h))
    zero = h == 0.0
    if not zero.any():
        return sin / h
    return np.where(zero, 1.0, sin / np.where(zero, 1.0, h))


def arc_pose(
    x: np.ndarray, y: np.ndarray, yaw: np.ndarray, v: np.ndarray, w: np.ndarray, dt: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pose after driving at constant (v, ω) for ``dt``: the exact circular arc.

    Chord length v·dt·sin(h)/h along the heading yaw + h, h = ω·dt/2 (a straight line for
    ω = 0); yaw advances by ω·dt and is not wrapped (no rounding of a standing robot's yaw).
    """
    turn = w * dt
    h = turn * 0.5
    chord = v * dt * _sinc(h)
    c, s = cos_sin(yaw + h)
    return x + chord * c, y + chord * s, yaw + turn


def arc_sequence(
    x: np.ndarray, y: np.ndarray, yaw: np.ndarray, v: np.ndarray, w: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The poses of :func:`arc_pose` chained over substeps: (v, ω) are (n, m), one column per
    substep of ``dt``; returns x, y, yaw as (n, m + 1), column 0 the start pose and column j
    the pose after substep j. The sums along a row are numpy's sequential ``cumsum``: the
    bits of applying :func:`arc_pose` m times."""
    turn = w * dt
    h = turn * 0.5
    chord = v * dt * _sinc(h.reshape(-1)).reshape(h.shape)
    xs, ys, yaws = np.empty((3, len(x), h.shape[1] + 1))
    yaws[:, 0], yaws[:, 1:] = yaw, turn
    np.cumsum(yaws, axis=1, out=yaws)
    c, s = cos_sin((yaws[:, :-1] + h).reshape(-1))
    xs[:, 0], ys[:, 0] = x, y
    np.multiply(chord, c.reshape(h.shape), out=xs[:, 1:])
    np.multiply(chord, s.reshape(h.shape), out=ys[:, 1:])
    np.cumsum(xs, axis=1, out=xs)
    np.cumsum(ys, axis=1, out=ys)
    return xs, ys, yaws


def _robot_axes() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The footprint halves' constants of :meth:`ContactModel.separations`, flattened over
    (half, edge) = 12 columns: the outward edge normals and the halves' vertices (x, y) side
    by side as (2, 24) weights of the obstacle axis (a_x, a_y) in the robot frame — row 0
    gives a_x·n_x + a_y·n_y (and a_x·v_x + a_y·v_y), row 1 a_x·n_y − a_y·n_x (a_x·v_y −
    a_y·v_x) — the normals (2, 12), and each half's extent along its normals (lo, hi)."""
    nx, ny = _NX.reshape(-1), _NY.reshape(-1)
    vx, vy = _VX.reshape(-1), _VY.reshape(-1)
    by_ax = np.stack([np.concatenate([nx, vx]), np.concatenate([ny, vy])])
    by_ay = np.stack([np.concatenate([ny, vy]), np.concatenate([-nx, -vx])])
    return by_ax, by_ay, np.stack([nx, ny]), _LO.reshape(-1), _HI.reshape(-1)


_BY_AX, _BY_AY, _NORMALS, _LO12, _HI12 = _robot_axes()
#: the obstacle's y axis is (−a_y, a_x): its x axis (a_x, a_y) with these signs, swapped
_FLIP = np.array([1.0, -1.0])


@dataclass(frozen=True)
class PairRows:
    """The obstacle side of (robot, obstacle) pairs, gathered once for many separation
    tests: centre (x, y) and half extents, (P, 2) each, and (cos, sin, sin, −cos) of its yaw,
    (P, 4)."""

    centre: np.ndarray
    cos_sin: np.ndarray
    half: np.ndarray

    def take(self, sel: np.ndarray) -> PairRows:
        return PairRows(self.centre[sel], self.cos_sin[sel], self.half[sel])

    def repeat(self, k: int) -> PairRows:
        """Each pair ``k`` times in a row."""
        return PairRows(*(np.repeat(a, k, axis=0) for a in (self.centre, self.cos_sin, self.half)))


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
        # (cos, sin, sin, -cos) of each obstacle's yaw: the second half of the (c, s)-weights
        # that give its centre and x axis in a robot's frame
        self._axes = np.stack([self._cos, self._sin, self._sin, -self._cos], axis=1)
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

    def pair_rows(self, pb: np.ndarray) -> PairRows:
        """The obstacles ``pb`` of a set of pairs, for :meth:`pair_separations`."""
        return PairRows(self.rows[pb, 0:2], self._axes[pb], self.rows[pb, 2:4])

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
        return pair_separations(self.pair_rows(pb), pr, x, y, c, s)

    def blocked(
        self, pr: np.ndarray, pb: np.ndarray, x: np.ndarray, y: np.ndarray, yaw: np.ndarray
    ) -> np.ndarray:
        """(len(x),) bool: the footprint of robot i at (x, y, yaw)[i] overlaps one of its
        obstacles (pairs ``pr``, ``pb``)."""
        hit = (self.separations(pr, pb, x, y, yaw) < 0).any(axis=1)
        out = np.zeros(len(x), bool)
        out[pr[hit]] = True
        return out


def pair_separations(
    rows: PairRows, pr: np.ndarray, x: np.ndarray, y: np.ndarray, c: np.ndarray, s: np.ndarray
) -> np.ndarray:
    """:meth:`ContactModel.separations` of the pairs (``pr``, ``rows``), the robots' yaw
    given as its (cos, sin) ``c``, ``s``. Robot frame: x forward; (rx, ry) is the obstacle
    centre, (ax, ay) its x axis and (−ay, ax) its y axis; each value is the one expression of
    the separating-axis test, evaluated for many axes at once."""
    cp, sp = c[pr, None], s[pr, None]
    # (dx, dy, cos b, sin b) and (dy, −dx, sin b, −cos b): c·first + s·second is
    # (rx, ry, ax, ay) = (c·dx + s·dy, c·dy − s·dx, c·cb + s·sb, c·sb − s·cb)
    first = np.empty((len(pr), 4))
    second = np.empty((len(pr), 4))
    np.subtract(rows.centre[:, 0], x[pr], out=first[:, 0])
    np.subtract(rows.centre[:, 1], y[pr], out=first[:, 1])
    first[:, 2:] = rows.cos_sin[:, :2]
    second[:, 0] = first[:, 1]
    np.negative(first[:, 0], out=second[:, 1])
    second[:, 2:] = rows.cos_sin[:, 2:]
    m = cp * first + sp * second
    rxy, axy = m[:, :2], m[:, 2:]
    # on the robot's 12 edge normals: the obstacle centre ± its radius there
    centre = m[:, 0:1] * _NORMALS[0] + m[:, 1:2] * _NORMALS[1]
    by = m[:, 2, None, None] * _BY_AX + m[:, 3, None, None] * _BY_AY  # (P, 2, 24)
    radius = np.abs(by[:, :, :12])
    radius *= rows.half[:, :, None]
    half = radius[:, 0] + radius[:, 1]
    below = centre - half
    below -= _HI12
    above = _LO12 - centre
    above -= half
    sep = np.maximum(below, above).reshape(-1, 2, 6).max(-1)
    # on the obstacle's two axes: the halves' vertex extents against the obstacle's
    proj = by[:, :, 12:].reshape(-1, 2, 2, 6)
    ux, uy = axy * _FLIP, axy[:, ::-1]
    mid = rxy[:, 0:1] * ux + rxy[:, 1:2] * uy
    lo, hi = mid - rows.half, mid + rows.half
    gap = np.maximum(proj.min(-1) - hi[:, :, None], lo[:, :, None] - proj.max(-1))
    return np.maximum(sep, gap.max(axis=1))


#: The contact search's grid: the substep's time in ``CONTACT_SPLITS``² parts.
_GRID = CONTACT_SPLITS**2


@dataclass(frozen=True)
class _Movers:
    """Robots driving one substep ``dt`` from ``pose`` at (v, ω), each (n,), and their pairs
    (``pr`` positions into those robots, ``rows`` the obstacles)."""

    rows: PairRows
    pr: np.ndarray
    pose: tuple[np.ndarray, np.ndarray, np.ndarray]
    v: np.ndarray
    w: np.ndarray
    dt: float

    def take(self, robots: np.ndarray, pairs: np.ndarray) -> _Movers:
        """The robots ``robots`` (sorted positions) and their pairs (bool mask)."""
        local = np.full(len(self.v), -1)
        local[robots] = np.arange(len(robots))
        return _Movers(
            self.rows.take(pairs),
            local[self.pr[pairs]],
            tuple(a[robots] for a in self.pose),  # type: ignore[arg-type]
            self.v[robots],
            self.w[robots],
            self.dt,
        )

    def at(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
        """Each robot i driven for the fractions ``points[i] / _GRID`` of the substep, (n, q)
        whole numbers: whether each pose overlaps an obstacle (n, q), the pairs' separations
        there (P, q, 2), and the poses (n, q) each. A fraction j/k² is exact in binary, and
        the pose is :func:`arc_pose` of ``dt * fraction``: the same bits whichever set of
        points it is computed in."""
        n, q = points.shape
        rep = np.repeat(np.arange(n), q)
        x, y, yaw = self.pose
        t = points.reshape(-1) / _GRID
        px, py, pyaw = arc_pose(x[rep], y[rep], yaw[rep], self.v[rep], self.w[rep], self.dt * t)
        poses = (px.reshape(n, q), py.reshape(n, q), pyaw.reshape(n, q))
        sep = _pairs_at(self.rows, self.pr, *poses)
        bad = np.zeros((n, q), bool)
        pair, point = np.nonzero((sep < 0).any(axis=2))
        bad[self.pr[pair], point] = True
        return bad, sep, poses


def _first_bad(bad: np.ndarray) -> np.ndarray:
    """The first True of each row of ``bad``, or the row's length if none."""
    return np.where(bad.any(axis=1), bad.argmax(axis=1), bad.shape[1])


def _first_contact(movers: _Movers) -> tuple[np.ndarray, np.ndarray]:
    """The substep fraction to stop at, and the pairs' separations there.

    Searched on the grid of 1/``CONTACT_SPLITS``² of the substep, in two rounds of
    ``CONTACT_SPLITS`` points: the points lo, lo + (hi - lo)/k, ... of [lo, hi] (k =
    ``CONTACT_SPLITS``; lo free, hi overlapping: at first the robot's pose now and the
    substep's end, which the caller found overlapping), each round keeping the cell before its
    first overlapping point. The robot stops at the last free point, so it never passes
    through an obstacle.
    """
    n, k = len(movers.v), CONTACT_SPLITS
    robots, steps = np.arange(n), np.arange(k)
    first = _first_bad(movers.at(np.broadcast_to(steps * k, (n, k)))[0])
    # round 2 inside [lo, hi]: the cell before the first overlapping point (t = 0 is free:
    # first >= 1), or the last cell if none overlaps; [0, 0] if the start itself overlaps
    lo = k * np.maximum(first - 1, 0)
    hi = np.where(first < k, k * first, _GRID)
    points = lo[:, None] + (hi - lo)[:, None] // k * steps
    bad, sep, _ = movers.at(points)
    stop = np.maximum(_first_bad(bad) - 1, 0)
    return points[robots, stop] / _GRID, sep[np.arange(len(movers.pr)), stop[movers.pr]]


def ramp_sequence(
    speeds: np.ndarray, targets: np.ndarray, limits: DriveArrays, m: int, dt: float
) -> np.ndarray:
    """(2, n, m + 1): the robots' ramped (v, ω) ``speeds`` (2, n), then after each of ``m``
    steps of ``dt`` toward ``targets`` (2, n): the speed controller's own rule,
    :func:`sim.robot.ramp_speed`, one robot and step at a time (a few scalar operations per
    step cost less than numpy's per-call overhead on arrays of tens of robots)."""
    lin, rot = [], []
    for v, w, v_t, w_t, lin_up, lin_down, rot_up, rot_down in zip(
        *(a.tolist() for a in (speeds[0], speeds[1], targets[0], targets[1])),
        *(a.tolist() for a in (limits.lin_accel, limits.lin_decel)),
        *(a.tolist() for a in (limits.rot_accel, limits.rot_decel)),
        strict=True,
    ):
        vs, ws = [v], [w]
        for _ in range(m):
            v = rb.ramp_speed(v, v_t, lin_up, lin_down, dt)
            w = rb.ramp_speed(w, w_t, rot_up, rot_down, dt)
            vs.append(v)
            ws.append(w)
        lin.append(vs)
        rot.append(ws)
    return np.array([lin, rot], np.float64).reshape(2, len(lin), m + 1)


def _pairs_at(
    rows: PairRows, pr: np.ndarray, x: np.ndarray, y: np.ndarray, yaw: np.ndarray
) -> np.ndarray:
    """(P, q, 2): the separations of pairs (``pr``, ``rows``) at each of q poses of their
    robots, (n, q) arrays ``x``, ``y``, ``yaw``."""
    q = x.shape[1]
    cell = (pr[:, None] * q + np.arange(q)).reshape(-1)
    sep = pair_separations(
        rows.repeat(q), cell, x.reshape(-1), y.reshape(-1), *cos_sin(yaw.reshape(-1))
    )
    return sep.reshape(len(pr), q, 2)


def drive_cycle(
    contact: ContactModel,
    idx: np.ndarray,
    pose: tuple[np.ndarray, np.ndarray, np.ndarray],
    speeds: np.ndarray,
    targets: np.ndarray,
    limits: DriveArrays,
    substeps: int,
    dt: float,
) -> tuple[tuple[np.ndarray, ...], np.ndarray, np.ndarray, np.ndarray]:
    """One control cycle of the robots ``idx``: ``substeps`` ramp steps of ``dt``, each
    moving to contact.

    ``pose`` (x, y, yaw) are (n,) arrays of those robots, ``speeds`` and ``targets`` (2, n)
    arrays of their ramped and wanted (v, ω), ``limits`` their drive limits: the speed
    controller of the dynamic mode (:func:`sim.robot.ramp_speed`). A blocked substep leaves the
    ramp at the speeds the robot achieved (the fraction it moved), as the dynamic mode
    restarts the ramp of a stalled wheel from its measured speed. Returns (pose, speeds,
    bumper_front, bumper_rear); a bumper is pressed if after any substep its separation from
    an obstacle is at most the switch travel.

    Only obstacles a robot can come within the switch travel of during the cycle are checked:
    no footprint point moves faster than max(|v|, |v_target|) + radius · max(|ω|, |ω_target|)
    while the ramp runs toward its targets. Every robot's substeps are first driven as if
    nothing were in its way (all substeps in a few array operations); only the robots that
    this finds blocked in some substep drive again, substep by substep from their first
    blocked one, each blocked substep cut back to contact. Each substep of each robot is
    computed with the same operations either way.
    """
    x0, y0, yaw0 = pose
    n = len(x0)
    fastest = np.maximum(np.abs(speeds), np.abs(targets))
    travel = (fastest[0] + contact.radius * fastest[1]) * (dt * substeps)
    # The separation underestimates the distance by at most a factor cos(45°) (a half's edge
    # normals are at most 90° apart, the side and the cut): an obstacle farther than this can
    # neither be touched nor come within the switch travel, by distance or by separation.
    reach = (travel + rb.BUMPER_TRAVEL_M) * math.sqrt(2.0)
    vws = ramp_sequence(speeds, targets, limits, substeps, dt)
    xs, ys, yaws = arc_sequence(x0, y0, yaw0, vws[0, :, 1:], vws[1, :, 1:], dt)
    out_pose, out_vw = (xs[:, -1], ys[:, -1], yaws[:, -1]), vws[..., -1]
    front = np.zeros(n, bool)
    rear = np.zeros(n, bool)
    pr, pb = contact.near_pairs(idx, x0, y0, reach + 1e-6)
    if not len(pr):
        return out_pose, out_vw, front, rear
    rows = contact.pair_rows(pb)
    sep = _pairs_at(rows, pr, xs, ys, yaws)  # (P, substeps + 1, 2); column 0: now
    close = sep[:, 0].min(axis=1) <= reach[pr] + 1e-6
    pr, rows, sep = pr[close], rows.take(close), sep[close, 1:]
    # each robot's first blocked substep (substeps: none)
    over = (sep < 0).any(axis=2)
    blocked = np.zeros((n, substeps), bool)
    pair_of, when = np.nonzero(over)
    blocked[pr[pair_of], when] = True
    hit = blocked.any(axis=1)
    if not hit.any():
        nearest = sep.min(axis=1)
    else:
        j0 = int(blocked.argmax(axis=1)[hit].min())
        free = np.arange(substeps)[None, :] < np.where(hit, j0, substeps)[pr][:, None]
        nearest = np.where(free[:, :, None], sep, np.inf).min(axis=1)
        robots = np.flatnonzero(hit)
        mine = hit[pr]
        state = (xs[robots, j0], ys[robots, j0], yaws[robots, j0])
        (hx, hy, hyaw), hvw, nearest[mine] = _substeps(
            rows.take(mine),
            (np.cumsum(hit) - 1)[pr[mine]],
            state,
            vws[:, robots, j0],
            targets[:, robots],
            limits.take(robots),
            substeps - j0,
            dt,
            nearest[mine],
        )
        out_pose[0][robots], out_pose[1][robots], out_pose[2][robots] = hx, hy, hyaw
        out_vw[:, robots] = hvw
    pressed = nearest <= rb.BUMPER_TRAVEL_M
    front[pr[pressed[:, 0]]] = True
    rear[pr[pressed[:, 1]]] = True
    return out_pose, out_vw, front, rear


#: The points :func:`_substeps` tests first, as fractions j/k² of the substep: its end, and
#: the three that decide a search that stops at once (the start free, 1/k² and 1/k overlapping:
#: the first round's first overlap is its second point, the second round's too).
_END_AND_STOP_AT_ONCE = np.array([_GRID, 0, 1, CONTACT_SPLITS])


def _same(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Elementwise: the two float64 arrays hold the same bits (signed zeros apart)."""
    return a.view(np.int64) == b.view(np.int64)


def _substeps(
    rows: PairRows,
    pr: np.ndarray,
    pose: tuple[np.ndarray, np.ndarray, np.ndarray],
    vw: np.ndarray,
    targets: np.ndarray,
    limits: DriveArrays,
    count: int,
    dt: float,
    nearest: np.ndarray,
) -> tuple[tuple[np.ndarray, ...], np.ndarray, np.ndarray]:
    """``count`` substeps of robots that may be blocked, one at a time: ramp, arc, and where
    the arc's end overlaps an obstacle the cut back to contact (:func:`_first_contact`).
    Returns (pose, speeds, each pair's least separation after a substep, ``nearest``
    included).

    A robot pushing an obstacle stops at once in nearly every substep; so each substep tests
    the end of the arc together with the points that decide such a stop, and runs the
    search only for the blocked robots those do not decide. A substep is a function of the
    robot's pose and speeds alone (its targets and obstacles hold for the cycle): a robot
    that a substep leaves with the very same bits is left so by every later one, and drops
    out (a pushing robot, from its second or third substep on)."""
    x, y, yaw = pose
    n = len(x)
    out_x, out_y, out_yaw, out_vw = np.empty(n), np.empty(n), np.empty(n), np.empty((2, n))
    ids, pair_ids = np.arange(n), np.arange(len(pr))
    for _ in range(count):
        m = len(ids)
        robots, pairs = np.arange(m), np.arange(len(pr))
        first = np.broadcast_to(_END_AND_STOP_AT_ONCE, (m, len(_END_AND_STOP_AT_ONCE)))
        now = ramp_sequence(vw, targets, limits, 1, dt)[..., 1]
        movers = _Movers(rows, pr, (x, y, yaw), now[0], now[1], dt)
        bad, seps, (px, py, pyaw) = movers.at(first)
        blocked = bad[:, 0]
        at_once = blocked & ~bad[:, 1] & bad[:, 2] & bad[:, 3]
        col = np.where(at_once, 1, 0)  # the pose and separations to keep: start or end
        nx, ny, nyaw = px[robots, col], py[robots, col], pyaw[robots, col]
        sep = seps[pairs, col[pr]]
        frac = np.where(at_once, 0.0, 1.0)
        search = blocked & ~at_once
        if search.any():
            hit, sel = np.flatnonzero(search), search[pr]
            stuck = movers.take(hit, sel)
            frac[hit], sep[sel] = _first_contact(stuck)
            # the same expression as the grid point's pose: the same bits
            nx[hit], ny[hit], nyaw[hit] = arc_pose(*stuck.pose, stuck.v, stuck.w, dt * frac[hit])
        if blocked.any():
            now[:, blocked] *= frac[blocked]
        nearest[pair_ids] = np.minimum(nearest[pair_ids], sep)
        still = _same(nx, x) & _same(ny, y) & _same(nyaw, yaw)
        still &= _same(now[0], vw[0]) & _same(now[1], vw[1])
        x, y, yaw, vw = nx, ny, nyaw, now
        if still.any():
            done = ids[still]
            out_x[done], out_y[done], out_yaw[done] = x[still], y[still], yaw[still]
            out_vw[:, done] = vw[:, still]
            moving = ~still
            if not moving.any():
                return (out_x, out_y, out_yaw), out_vw, nearest
            ids = ids[moving]
            x, y, yaw, vw = x[moving], y[moving], yaw[moving], vw[:, moving]
            targets, limits = targets[:, moving], limits.take(moving)
            mine = moving[pr]
            rows, pr, pair_ids = rows.take(mine), (np.cumsum(moving) - 1)[pr[mine]], pair_ids[mine]
    out_x[ids], out_y[ids], out_yaw[ids], out_vw[:, ids] = x, y, yaw, vw
    return (out_x, out_y, out_yaw), out_vw, nearest
