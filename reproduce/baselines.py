"""Baseline controllers in the same world, for scale: random driving and a Braitenberg avoider.

Every controller of this package has one call per control cycle,
``step(observation, reward) -> action`` (six sonar ranges in metres → two wheel commands in
[-1, 1]), and a ``network`` attribute: the grown network, or None for a baseline.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from growsnn_torch import Network


class Controller(Protocol):
    """What the runner drives: one ``step`` per 100 ms control cycle."""

    network: Network | None

    def step(self, observation: np.ndarray, reward: float) -> np.ndarray: ...


class RandomController:
    """Uniform random wheel commands in [-1, 1], each held for ``hold_cycles`` cycles.

    Holding a command (1 s by default) lets the robot's acceleration ramps reach a real speed;
    a new command every 100 ms would average out to jitter on the spot.
    """

    network: Network | None = None

    def __init__(self, seed: int = 0, hold_cycles: int = 10) -> None:
        if hold_cycles < 1:
            raise ValueError(f"hold_cycles={hold_cycles}: expected at least 1")
        self.rng = np.random.default_rng(seed)
        self.hold_cycles = hold_cycles
        self._left = 0
        self._action = np.zeros(2, dtype=np.float32)

    def step(self, observation: np.ndarray, reward: float) -> np.ndarray:
        if self._left == 0:
            self._action = self.rng.uniform(-1.0, 1.0, 2).astype(np.float32)
            self._left = self.hold_cycles
        self._left -= 1
        return self._action.copy()


class BraitenbergController:
    """A hand-wired obstacle avoider (no learning): steer away from the nearer side, slow down
    as the front gets close, turn on the spot when anything in front is nearer than 0.45 m.

    Observation order (sim/env.py): front-left 50°, 10°, -10°, front-right -50°, rear-right,
    rear-left. In the default office with the run3 reward it averages about 0.5 reward, no
    crash and ~450 mm/s over 6000 cycles.
    """

    network: Network | None = None

    def __init__(self, stop_m: float = 0.45, slow_span_m: float = 1.2) -> None:
        self.stop_m = stop_m
        self.slow_span_m = slow_span_m

    def step(self, observation: np.ndarray, reward: float) -> np.ndarray:
        o = observation
        front = min(o[1], o[2])
        turn = float(np.clip(0.4 * (o[0] - o[3]) + 0.2 * (o[1] - o[2]), -0.5, 0.5))
        if min(front, o[0], o[3]) < self.stop_m:
            spin = [-0.5, 0.5] if o[0] + o[1] > o[2] + o[3] else [0.5, -0.5]
            return np.array(spin, dtype=np.float32)
        v = float(np.clip((front - self.stop_m) / self.slow_span_m, 0.0, 1.0))
        return np.array([v - turn, v + turn], dtype=np.float32)


__all__ = ["BraitenbergController", "Controller", "RandomController"]
