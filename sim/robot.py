"""PeopleBot constants (MobileRobots' robot parameters) and the velocity ramp of its controller.

Everything here is plain Python: no pybullet, so the ramp can be unit-tested exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = [
    "ALL_SONARS",
    "SONAR_INDICES",
    "SONARS",
    "DriveLimits",
    "VelocityRamp",
    "ramp_speed",
]

#: Footprint (m): 513 x 425 mm octagon; the URDF's bumper shells reproduce it.
LENGTH_M = 0.513
WIDTH_M = 0.425
#: Drive geometry (m): effective track and the (assumed, Pioneer-size) wheel radius.
TRACK_M = 0.333
WHEEL_RADIUS_M = 0.095
#: Height of the base frame above the floor (the URDF's chassis origin, = centre of mass).
BASE_HEIGHT_M = 0.15
#: Height of the sonar plane above the floor: above the bumper shells (top at 0.30 m) so the
#: rays never start inside the robot's own collision shapes.
SONAR_HEIGHT_M = 0.35
SONAR_MIN_M = 0.1
SONAR_MAX_M = 5.0
SONAR_BEAM_DEG = 30.0
#: A bumper counts as pressed when an obstacle is within this distance of it (switch travel).
BUMPER_TRAVEL_M = 0.003
#: Bottom and top of the bumper shells above the floor (m): obstacles lower than the bottom
#: pass under the robot.
BUMPER_BOTTOM_M = 0.06
BUMPER_TOP_M = 0.30

#: The 16 sonars of the lower rings: (x mm, y mm, heading deg), +x forward, +y left.
ALL_SONARS: tuple[tuple[float, float, float], ...] = (
    (69, 136, 90),
    (114, 119, 50),
    (148, 78, 30),
    (166, 27, 10),
    (166, -27, -10),
    (148, -78, -30),
    (114, -119, -50),
    (69, -136, -90),
    (-157, -136, -90),
    (-203, -119, -130),
    (-237, -78, -150),
    (-255, -27, -170),
    (-255, 27, 170),
    (-237, 78, 150),
    (-203, 119, 130),
    (-157, 136, 90),
)
#: The six used by default (``WanderConfig.sonars``), in observation order: front-left 30°,
#: front 10°, front -10°, front-right -30°, then rear-right -150° and rear-left 150°. The four
#: 30° front cones cover -45°..+45° without a gap, so a wall the robot drives at is in all four;
#: the two rear cones cover ±(135..165)° (docs/sim.md has the choice, and the ±50° set
#: ``(1, 3, 4, 6, 10, 13)`` of the experiments before it).
SONAR_INDICES: tuple[int, ...] = (2, 3, 4, 5, 10, 13)
SONARS: tuple[tuple[float, float, float], ...] = tuple(ALL_SONARS[i] for i in SONAR_INDICES)


@dataclass(frozen=True)
class DriveLimits:
    """MobileSim PeopleBot limits; rotational accel/decel are ARIA's default 100 deg/s²."""

    max_wheel_m_s: float = 0.75
    max_lin_m_s: float = 0.75
    max_rot_rad_s: float = 1.74
    lin_accel: float = 0.3
    lin_decel: float = 0.6
    rot_accel: float = math.radians(100.0)
    rot_decel: float = math.radians(100.0)
    track_m: float = TRACK_M

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            if not (isinstance(v, float | int) and math.isfinite(v) and v > 0):
                raise ValueError(f"DriveLimits.{name}={v!r}; expected a finite number > 0")


def ramp_speed(current: float, target: float, accel: float, decel: float, dt: float) -> float:
    """Move ``current`` toward ``target``: |speed| grows at most ``accel``·dt, shrinks ``decel``·dt.

    Crossing zero first decelerates to 0 (at ``decel``), then accelerates the other way.
    """
    if current == target:
        return current
    if current * target < 0 or abs(target) < abs(current):
        # slowing down (possibly through zero)
        step = decel * dt
        if current * target < 0:
            nxt = current - math.copysign(step, current)
            if nxt * current <= 0:  # reached zero within this step
                return 0.0
            return nxt
        return max(target, current - step) if current > 0 else min(target, current + step)
    step = accel * dt
    return min(target, current + step) if target > current else max(target, current - step)


class VelocityRamp:
    """The robot's speed controller: wheel commands → capped, ramped (v, ω) → wheel speeds."""

    __slots__ = ("limits", "v", "w")

    def __init__(self, limits: DriveLimits) -> None:
        self.limits = limits
        self.v = 0.0
        self.w = 0.0

    def reset(self) -> None:
        self.v = 0.0
        self.w = 0.0

    def targets(self, left: float, right: float) -> tuple[float, float]:
        """(v m/s, ω rad/s) wanted for wheel commands in [-1, 1] (fractions of max wheel speed)."""
        lim = self.limits
        vl, vr = left * lim.max_wheel_m_s, right * lim.max_wheel_m_s
        v = min(max((vl + vr) / 2, -lim.max_lin_m_s), lim.max_lin_m_s)
        w = min(max((vr - vl) / lim.track_m, -lim.max_rot_rad_s), lim.max_rot_rad_s)
        return v, w

    def step(self, v_target: float, w_target: float, dt: float) -> tuple[float, float]:
        """Advance the ramp by ``dt``; returns the (left, right) wheel surface speeds, m/s."""
        lim = self.limits
        self.v = ramp_speed(self.v, v_target, lim.lin_accel, lim.lin_decel, dt)
        self.w = ramp_speed(self.w, w_target, lim.rot_accel, lim.rot_decel, dt)
        half = self.w * lim.track_m / 2
        return self.v - half, self.v + half
