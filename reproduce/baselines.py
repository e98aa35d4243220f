"""Baseline controllers in the same world, for scale: random driving, a Braitenberg avoider, and
the paper's own spiking network wired by hand as one (what the neurons and the coding can do
when the wiring is right, with or without the paper's learning).

Every controller of this package has one call per control cycle,
``step(observation, reward) -> action`` (six sonar ranges in metres → two wheel commands in
[-1, 1]), and a ``network`` attribute: the grown network, or None for a baseline.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Protocol

import numpy as np

from growsnn_torch import ControllerConfig, Network, NetworkConfig, SpikingController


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
    as the front gets close, and turn on the spot when anything in front is nearer than
    ``stop_m``, until the two middle sonars read ``clear_m`` more than that and the outer two
    more than ``stop_m``.

    Observation order (sim/env.py): front-left (30°), front-left inner (10°), front-right inner
    (-10°), front-right (-30°), rear-right, rear-left. The turn keeps the direction it started
    with (towards the side that was more open): a robot squarely facing a wall sees the same on
    both sides and would otherwise dither between the two. The approach never drops below
    ``min_speed``, so that the robot does reach ``stop_m`` instead of creeping towards it for
    ever. In the default office with the run3 reward it averages about 0.7 reward, no crash
    and ~620 mm/s over 20000 cycles (``reproduce/reference/table1.json``).
    """

    network: Network | None = None

    def __init__(
        self,
        stop_m: float = 0.45,
        slow_span_m: float = 1.2,
        clear_m: float = 0.25,
        min_speed: float = 0.15,
    ) -> None:
        self.stop_m = stop_m
        self.slow_span_m = slow_span_m
        self.clear_m = clear_m
        self.min_speed = min_speed
        self.spin = 0
        """0 while driving; +1 / −1 while turning on the spot to the left / right."""

    def step(self, observation: np.ndarray, reward: float) -> np.ndarray:
        o = observation
        front = min(o[1], o[2])
        nearest = min(front, o[0], o[3])
        if self.spin == 0 and nearest < self.stop_m:
            self.spin = 1 if o[0] + o[1] > o[2] + o[3] else -1
        elif self.spin != 0 and front > self.stop_m + self.clear_m and nearest > self.stop_m:
            self.spin = 0
        if self.spin:
            return np.array([-0.5 * self.spin, 0.5 * self.spin], dtype=np.float32)
        turn = float(np.clip(0.4 * (o[0] - o[3]) + 0.2 * (o[1] - o[2]), -0.5, 0.5))
        v = float(np.clip((front - self.stop_m) / self.slow_span_m, self.min_speed, 1.0))
        return np.array([v - turn, v + turn], dtype=np.float32)


#: Observation order of sim/env.py: the sonar index of each name.
FRONT_LEFT, FRONT_LEFT_INNER, FRONT_RIGHT_INNER, FRONT_RIGHT, REAR_RIGHT, REAR_LEFT = range(6)


def frozen(config: NetworkConfig) -> NetworkConfig:
    """``config`` with every adaptation of Sects. 4–5 off: no weight change (η_a = η_d = 0),
    no growth (θ_R = ∞), no class axons, no pruning. Eqs. 2–5 run as before."""
    return dataclasses.replace(
        config,
        eta_a=0.0,
        eta_d=0.0,
        theta_R_positive=math.inf,
        theta_R_negative=math.inf,
        class_axon_rate=0.0,
        prune_threshold=0.0,
        dendrite_prune_threshold=0.0,
    )


class HandWiredController(SpikingController):
    """The paper's controller (neurons, coding, local inhibition) with its four output neurons
    wired by hand as a crossed Braitenberg avoider, one class dendrite each:

    * left forward ← "far" of the two right front sonars (−10°, −30°); right forward ← "far"
      of the two left ones (10°, 30°): free space on one side drives the opposite wheel, so
      the robot turns away from the nearer side and slows when both are near;
    * left backward ← "near" of the right front sonars; right backward ← "near" of the left
      ones: an obstacle close on one side backs the opposite wheel, turning on the spot.

    With the default ``network_config`` passed through :func:`frozen` (``learning=False``)
    nothing changes during a run: what the representation can do. With ``learning=True`` the
    network starts from this wiring and learns and grows as the paper's does — whether the
    learning rule keeps a good controller good. Eight axons of weight 1; the rest of the
    network (12 inputs, 4 outputs, the initial local inhibition) is the paper's.
    """

    def __init__(
        self,
        network_config: NetworkConfig | None = None,
        controller_config: ControllerConfig | None = None,
        seed: int = 0,
        *,
        learning: bool = False,
    ) -> None:
        cc = controller_config or ControllerConfig()
        nc = network_config or NetworkConfig(n_inputs=2 * cc.num_sensors)
        if (
            cc.num_sensors != 6
            or nc.n_outputs != 4
            or tuple(map(tuple, nc.output_pairs)) != ((0, 1), (2, 3))
        ):
            raise ValueError(
                f"num_sensors={cc.num_sensors}, n_outputs={nc.n_outputs}, output_pairs="
                f"{nc.output_pairs}: the hand wiring expects the paper's 6 sonars and 4 outputs "
                "((0, 1), (2, 3))"
            )
        super().__init__(nc if learning else frozen(nc), cc, seed)
        net = self.network
        out = net.output_rows.start
        left_forward, left_backward, right_forward, right_backward = range(out, out + 4)

        def far(sonar: int) -> int:
            return 2 * sonar

        def near(sonar: int) -> int:
            return 2 * sonar + 1

        right_side, left_side = (FRONT_RIGHT_INNER, FRONT_RIGHT), (FRONT_LEFT, FRONT_LEFT_INNER)
        net.add_class(left_forward, [far(s) for s in right_side])
        net.add_class(right_forward, [far(s) for s in left_side])
        net.add_class(left_backward, [near(s) for s in right_side])
        net.add_class(right_backward, [near(s) for s in left_side])


__all__ = [
    "BraitenbergController",
    "Controller",
    "HandWiredController",
    "RandomController",
    "frozen",
]
