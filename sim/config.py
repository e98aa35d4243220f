"""The configuration of the wandering task: :class:`WanderConfig` and :class:`SensorFault`.

Plain frozen dataclasses (no pybullet), below the single env, the kinematic fleet and the
vector env that all read them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from . import robot as rb
from .officegen import OfficeSpec
from .rewards import RewardConfig

__all__ = ["PHYSICS_MODES", "SensorFault", "WanderConfig"]

#: ``WanderConfig.physics``: pybullet rigid-body dynamics, or MobileSim-like kinematics.
PHYSICS_MODES = ("dynamic", "kinematic")


@dataclass(frozen=True)
class SensorFault:
    """Sonar ``sonar`` (0..5, observation order) fails from control cycle ``from_cycle`` on.

    ``dead``: no echo any more, reads the maximum range 5.0 m. ``stuck``: keeps the reading it
    had at ``from_cycle`` (or ``value_m`` if given).
    """

    sonar: int
    kind: Literal["dead", "stuck"]
    from_cycle: int
    value_m: float | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.sonar, int) and 0 <= self.sonar < len(rb.SONARS)):
            raise ValueError(f"SensorFault.sonar={self.sonar!r}; expected an int in 0..5")
        if self.kind not in ("dead", "stuck"):
            raise ValueError(f"SensorFault.kind={self.kind!r}; expected 'dead' or 'stuck'")
        if not (isinstance(self.from_cycle, int) and self.from_cycle >= 0):
            raise ValueError(f"SensorFault.from_cycle={self.from_cycle!r}; expected an int >= 0")
        if self.value_m is not None:
            if self.kind != "stuck":
                raise ValueError(f"SensorFault.value_m={self.value_m!r}; only for kind='stuck'")
            if not (rb.SONAR_MIN_M <= self.value_m <= rb.SONAR_MAX_M):
                raise ValueError(f"SensorFault.value_m={self.value_m!r}; expected in [0.1, 5.0]")


@dataclass(frozen=True)
class WanderConfig:
    """Configuration of :class:`PeoplebotWanderEnv` (see docs/sim.md for each choice)."""

    world: str = "office"
    """``"office"``, a generated office ``"gen:SEED[:clutter=C]"`` (docs/sim.md) or a ``.map``
    path."""
    max_cycles: int = 20000
    reward: str = "run3"
    reward_config: RewardConfig = field(default_factory=RewardConfig)
    sonar_noise_std_m: float = 0.0
    faults: tuple[SensorFault, ...] = ()
    physics_hz: int = 50
    solver_iterations: int = 10
    rays_per_sonar: int = 5
    sonars: tuple[int, ...] = rb.SONAR_INDICES
    """Which six of the 16 lower-ring sonars (indices into ``sim.robot.ALL_SONARS``) feed the
    observation, in observation order: front-left, two front, front-right, rear-right,
    rear-left (docs/sim.md)."""
    start_pose: tuple[float, float, float] | None = None
    drive: rb.DriveLimits = field(default_factory=rb.DriveLimits)
    physics: Literal["dynamic", "kinematic"] = "dynamic"
    """``"dynamic"``: pybullet rigid bodies, wheels driving through floor contact.
    ``"kinematic"``: MobileSim-like, the ramped (v, ω) integrated exactly and the robot stopped
    at the first contact (docs/sim.md, "Kinematic physics"). ``physics_hz`` sets the substeps
    in both modes; ``solver_iterations`` matters to the dynamic mode only."""

    #: Robot time per control cycle (s); fixed by MobileSim/ARIA's 100 ms cycle.
    cycle_s = 0.1

    def __post_init__(self) -> None:
        if self.physics not in PHYSICS_MODES:
            raise ValueError(
                f"WanderConfig.physics={self.physics!r}; expected 'dynamic' or 'kinematic'"
            )
        if not isinstance(self.world, str) or not self.world:
            raise ValueError(
                f"WanderConfig.world={self.world!r}; expected 'office', gen:SEED or a .map path"
            )
        if OfficeSpec.is_spec(self.world):
            OfficeSpec.parse(self.world)  # the spec's grammar now; the world is built later
        if not (isinstance(self.max_cycles, int) and self.max_cycles >= 1):
            raise ValueError(f"WanderConfig.max_cycles={self.max_cycles!r}; expected an int >= 1")
        if self.reward not in ("run1", "run2", "run3"):
            raise ValueError(f"WanderConfig.reward={self.reward!r}; expected run1, run2 or run3")
        if not (math.isfinite(self.sonar_noise_std_m) and self.sonar_noise_std_m >= 0):
            raise ValueError(
                f"WanderConfig.sonar_noise_std_m={self.sonar_noise_std_m!r}; expected >= 0"
            )
        if not all(isinstance(f, SensorFault) for f in self.faults):
            raise ValueError(f"WanderConfig.faults={self.faults!r}; expected SensorFault items")
        if not (isinstance(self.physics_hz, int) and self.physics_hz >= 10):
            raise ValueError(f"WanderConfig.physics_hz={self.physics_hz!r}; expected an int >= 10")
        if self.physics_hz % 10:
            raise ValueError(
                f"WanderConfig.physics_hz={self.physics_hz}; expected a multiple of 10 "
                "(whole substeps per 100 ms cycle)"
            )
        if not (isinstance(self.solver_iterations, int) and self.solver_iterations >= 1):
            raise ValueError(
                f"WanderConfig.solver_iterations={self.solver_iterations!r}; expected >= 1"
            )
        if not (isinstance(self.rays_per_sonar, int) and self.rays_per_sonar >= 1):
            raise ValueError(f"WanderConfig.rays_per_sonar={self.rays_per_sonar!r}; expected >= 1")
        n_all = len(rb.ALL_SONARS)
        if not (
            isinstance(self.sonars, tuple)
            and len(self.sonars) == len(rb.SONAR_INDICES)
            and all(type(i) is int and 0 <= i < n_all for i in self.sonars)
            and len(set(self.sonars)) == len(self.sonars)
        ):
            raise ValueError(
                f"WanderConfig.sonars={self.sonars!r}; expected {len(rb.SONAR_INDICES)} distinct "
                f"indices in 0..{n_all - 1} (sim.robot.ALL_SONARS)"
            )
        if self.start_pose is not None and (
            len(self.start_pose) != 3 or not all(math.isfinite(v) for v in self.start_pose)
        ):
            raise ValueError(
                f"WanderConfig.start_pose={self.start_pose!r}; expected (x m, y m, yaw rad)"
            )
