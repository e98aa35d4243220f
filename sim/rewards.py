"""Reward functions of Sect. 6 of the paper and the three variants of its Fig. 5.

Each cycle the environment measures a :class:`RewardInput`; a :class:`RewardFunction` turns it
into a :class:`RewardOutput` (value in [-1, 1] and its named terms). Formulas (all constants are
fields of :class:`RewardConfig`; docs/sim.md has the same text):

* crash (new bumper contact this cycle): value = -1, and a *recovery* window opens.
* recovering: from a crash until no bumper is pressed AND (the robot has moved
  ``recover_distance_m`` since the crash OR ``recover_max_cycles`` have passed).
* a bumper held pressed (after the crash cycle), not recovering away from it:
  value = ``pressed_value``.
* forward (v > 0): ``v · g(d) · (1 - k(t)·|ω|)`` with g(d) = g0 + (1 - g0)·min(1, d / d_sat),
  d = distance driven since the last crash (reward grows with distance travelled), and
  k(t) = k_max·min(1, t / k_ramp_cycles) (linear forward movement rewarded more as time goes on).
* optional (``punish_recovering``, off by default): while recovering, a cycle that does not
  back away (v >= 0) earns ``recovering_value`` instead of the forward reward — the collision
  stays punished until the robot has backed off (the crash study of docs/results.md).
* backward (v < 0): while recovering ``+backward_recover_gain·|v|``, else
  ``-backward_penalty·|v|``.
* run2/run3 "activity reward": when the mean reward value over the last ``activity_window``
  cycles is below ``activity_threshold`` ("bad feedback for a while"), an activity burst of
  ``activity_duration`` cycles starts, during which backward movement outside recovery earns
  ``+activity_gain·|v|``; after a burst, ``activity_cooldown`` cycles pass before the next one.
  (A burst, not a permanent switch: rewarding backing whenever the mean was low taught the
  robot to spin backwards for good, since backing kept the forward-based mean low.)
* run3: no or small forward movement (0 <= v < ``slow_speed``, or a net displacement below
  ``progress_min_m`` over the last ``progress_window`` cycles; not recovering, no contact)
  earns ``-slow_penalty``.

v and ω are the measured linear and angular speeds normalised by 0.75 m/s and 1.74 rad/s.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections import deque
from dataclasses import dataclass, fields
from typing import Any


@dataclass(frozen=True)
class RewardInput:
    """What the environment measured during one control cycle."""

    crash: bool
    bumper_front: bool
    bumper_rear: bool
    v_norm: float  # linear speed / 0.75 m/s, forward positive, in [-1, 1]
    w_norm: float  # angular speed / 1.74 rad/s, in [-1, 1]
    distance_step_m: float
    distance_total_m: float
    cycle: int
    dt: float
    x_m: float = 0.0  # robot position (for the net displacement of run3's progress check)
    y_m: float = 0.0


@dataclass(frozen=True)
class RewardOutput:
    """The reward value (in [-1, 1]) and its named components."""

    value: float
    terms: dict[str, float]


@dataclass(frozen=True)
class RewardConfig:
    """Constants of the reward formulas (see the module docstring and docs/sim.md)."""

    crash_value: float = -1.0
    pressed_value: float = -0.2
    recover_distance_m: float = 0.15
    recover_max_cycles: int = 30
    distance_gain0: float = 0.5
    distance_saturation_m: float = 10.0
    circling_k_max: float = 1.0
    circling_ramp_cycles: int = 5000
    backward_penalty: float = 0.5
    backward_recover_gain: float = 0.5
    activity_window: int = 50
    activity_threshold: float = -0.05
    activity_duration: int = 30
    activity_cooldown: int = 100
    activity_gain: float = 0.3
    slow_speed: float = 0.1
    slow_penalty: float = 0.05
    progress_window: int = 30
    progress_min_m: float = 0.3
    punish_recovering: bool = False
    """Punish every recovery cycle that does not back away (off: the paper's single -1)."""
    recovering_value: float = -1.0
    away_speed: float = 0.05
    """|v| (normalised) a pressed robot must reach moving away from the pressed side for the
    contact to count as recovery rather than held; with both bumpers pressed nothing is away."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not math.isfinite(v):
                raise ValueError(f"RewardConfig.{f.name}={v!r}; expected a finite number")
        for name in (
            "recover_max_cycles",
            "circling_ramp_cycles",
            "activity_window",
            "activity_duration",
        ):
            if getattr(self, name) < 1:
                raise ValueError(f"RewardConfig.{name}={getattr(self, name)}; expected >= 1")
        for name in ("distance_gain0", "circling_k_max"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"RewardConfig.{name}={getattr(self, name)}; expected in [0, 1]")


class RewardFunction(ABC):
    """A stateful per-cycle reward; ``reset()`` at the start of every episode."""

    @abstractmethod
    def reset(self) -> None: ...

    @abstractmethod
    def __call__(self, inp: RewardInput) -> RewardOutput: ...

    def step(
        self,
        crash: bool,
        bumper_front: bool,
        bumper_rear: bool,
        v_norm: float,
        w_norm: float,
        distance_step_m: float,
        distance_total_m: float,
        cycle: int,
        dt: float,
        x_m: float,
        y_m: float,
    ) -> tuple[float, dict[str, float]]:
        """:meth:`__call__` of the :class:`RewardInput` with these fields, as (value, terms):
        what an environment of many robots calls for each, without building the input."""
        out = self(
            RewardInput(
                crash, bumper_front, bumper_rear, v_norm, w_norm, distance_step_m,
                distance_total_m, cycle, dt, x_m, y_m,
            )
        )  # fmt: skip
        return out.value, out.terms

    def get_state(self) -> dict[str, Any]:
        """Internal state, for exact resume (see ``PeoplebotWanderEnv.get_state``)."""
        return {}

    def set_state(self, state: dict[str, Any]) -> None:  # noqa: B027 - optional hook
        """Restore what :meth:`get_state` returned (stateless rewards: nothing to do)."""


def _clip(x: float) -> float:
    return -1.0 if x < -1.0 else (1.0 if x > 1.0 else x)


class Run1Reward(RewardFunction):
    """Fig. 5 Run 1: only forward movement rewarded (standing still gives 0)."""

    activity = False
    punish_slow = False

    def __init__(self, config: RewardConfig | None = None) -> None:
        self.config = config or RewardConfig()
        self.reset()

    def reset(self) -> None:
        self.recovering = False
        self.since_crash_cycles = 0
        self.since_crash_m = 0.0
        self.history: deque[float] = deque(maxlen=self.config.activity_window)
        self.history_sum = 0.0
        self.activity_left = 0
        self.cooldown_left = 0
        self.positions: deque[tuple[float, float]] = deque(maxlen=self.config.progress_window)

    def get_state(self) -> dict[str, Any]:
        return {
            "recovering": self.recovering,
            "since_crash_cycles": self.since_crash_cycles,
            "since_crash_m": self.since_crash_m,
            "history": list(self.history),
            "history_sum": self.history_sum,
            "activity_left": self.activity_left,
            "cooldown_left": self.cooldown_left,
            "positions": [list(xy) for xy in self.positions],
        }

    def set_state(self, state: dict[str, Any]) -> None:
        self.recovering = bool(state["recovering"])
        self.since_crash_cycles = int(state["since_crash_cycles"])
        self.since_crash_m = float(state["since_crash_m"])
        self.history = deque(state["history"], maxlen=self.config.activity_window)
        self.history_sum = float(state["history_sum"])
        self.activity_left = int(state["activity_left"])
        self.cooldown_left = int(state["cooldown_left"])
        self.positions = deque(
            (tuple(xy) for xy in state["positions"]), maxlen=self.config.progress_window
        )

    def __call__(self, inp: RewardInput) -> RewardOutput:
        return RewardOutput(
            *self.step(
                inp.crash, inp.bumper_front, inp.bumper_rear, inp.v_norm, inp.w_norm,
                inp.distance_step_m, inp.distance_total_m, inp.cycle, inp.dt, inp.x_m, inp.y_m,
            )
        )  # fmt: skip

    def step(
        self,
        crash: bool,
        bumper_front: bool,
        bumper_rear: bool,
        v_norm: float,
        w_norm: float,
        distance_step_m: float,
        distance_total_m: float,
        cycle: int,
        dt: float,
        x_m: float,
        y_m: float,
    ) -> tuple[float, dict[str, float]]:
        """The formulas of the module docstring, on one cycle's measurements."""
        c = self.config
        pressed = bumper_front or bumper_rear
        if crash:
            self.recovering = True
            self.since_crash_cycles = 0
            self.since_crash_m = 0.0
        else:
            self.since_crash_cycles += 1
            self.since_crash_m += distance_step_m
            if (
                self.recovering
                and not pressed
                and (
                    self.since_crash_m >= c.recover_distance_m
                    or self.since_crash_cycles >= c.recover_max_cycles
                )
            ):
                self.recovering = False
        v, w = v_norm, w_norm
        gain = c.distance_gain0 + (1.0 - c.distance_gain0) * min(
            1.0, self.since_crash_m / c.distance_saturation_m
        )
        k = c.circling_k_max * min(1.0, cycle / c.circling_ramp_cycles)
        forward = max(v, 0.0) * gain * max(0.0, 1.0 - k * abs(w))
        backward = 0.0
        if v < 0:
            backward = c.backward_recover_gain * -v if self.recovering else -c.backward_penalty * -v
        # moving away from the pressed side counts as recovery, otherwise a held bumper is bad
        away = (bumper_front and not bumper_rear and v <= -c.away_speed) or (
            bumper_rear and not bumper_front and v >= c.away_speed
        )
        held = pressed and not crash and not away
        if crash:
            base = c.crash_value
        elif held:
            base = c.pressed_value
        elif c.punish_recovering and self.recovering and v >= 0:
            base = c.recovering_value
        else:
            base = forward + backward
        base = _clip(base)

        full = len(self.history) == self.history.maxlen
        mean = self.history_sum / len(self.history) if self.history else 0.0
        if (
            self.activity
            and self.activity_left == 0
            and self.cooldown_left == 0
            and full
            and mean < c.activity_threshold
        ):
            self.activity_left = c.activity_duration
        activity_on = self.activity_left > 0
        value = base
        activity = slow = 0.0
        if not crash and not held and not self.recovering:
            if activity_on and v < 0:
                activity = c.activity_gain * -v
                value = activity  # replaces the backward punishment
            if self.punish_slow and (0.0 <= v < c.slow_speed or self._no_progress(x_m, y_m)):
                slow = -c.slow_penalty
                value = slow
        value = _clip(value)
        if self.activity_left > 0:
            self.activity_left -= 1
            if self.activity_left == 0:
                self.cooldown_left = c.activity_cooldown
        elif self.cooldown_left > 0:
            self.cooldown_left -= 1
        self.positions.append((x_m, y_m))
        if full:
            self.history_sum -= self.history[0]
        self.history.append(value)
        self.history_sum += value
        terms = {
            "crash": c.crash_value if crash else 0.0,
            "held": c.pressed_value if held else 0.0,
            "forward": forward,
            "backward": backward,
            "activity": activity,
            "slow": slow,
            "distance_gain": gain,
            "circling_k": k,
            "recovering": float(self.recovering),
            "activity_on": float(activity_on),
            "mean_reward": mean,
        }
        return value, terms

    def _no_progress(self, x_m: float, y_m: float) -> bool:
        """Run 3's "no or only small forward movement" also over a window: the robot moved
        less than ``progress_min_m`` (net displacement) in the last ``progress_window`` cycles
        — circling on the spot is small forward movement however fast the wheels turn."""
        if len(self.positions) < self.positions.maxlen:
            return False
        x0, y0 = self.positions[0]
        return math.hypot(x_m - x0, y_m - y0) < self.config.progress_min_m


class Run2Reward(Run1Reward):
    """Fig. 5 Run 2: Run 1 plus the activity reward (backward rewarded after bad feedback)."""

    activity = True


class Run3Reward(Run2Reward):
    """Fig. 5 Run 3 (the paper's main one): Run 2 plus punishing no or small forward movement."""

    punish_slow = True


REWARDS: dict[str, type[Run1Reward]] = {"run1": Run1Reward, "run2": Run2Reward, "run3": Run3Reward}


def make_reward(name: str, config: RewardConfig | None = None) -> RewardFunction:
    """The reward named ``name`` ("run1", "run2" or "run3")."""
    try:
        cls = REWARDS[name]
    except KeyError:
        raise ValueError(f"reward={name!r}; expected one of {sorted(REWARDS)}") from None
    return cls(config)
