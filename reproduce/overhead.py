"""What the runner's loop costs beyond ``env.step`` + ``controller.step``.

    python reproduce/overhead.py --cycles 3000 --repeats 3

Times the same seeded run twice: a bare Gymnasium loop (controller step, env step, nothing
else) and :func:`reproduce.runner.run_one` (records, network-size samples, reporter blocks),
each the best of ``--repeats``, and prints the difference per cycle.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from reproduce.config import ExperimentConfig
from reproduce.resume import LoopState
from reproduce.runner import (
    DEFAULT_BLOCK,
    RunRecords,
    make_controller,
    run_cycles,
    run_one,
    seed_everything,
)
from sim import PeoplebotWanderEnv


def bare_loop(config: ExperimentConfig, seed: int) -> float:
    """Seconds for the loop with nothing but the two step calls."""
    seed_everything(seed)
    env = PeoplebotWanderEnv(config.env)
    controller = make_controller(config, seed)
    try:
        t0 = time.perf_counter()
        obs, _ = env.reset(seed=seed)
        reward = 0.0
        for _ in range(config.cycles):
            action = controller.step(obs, reward)
            obs, reward, _, _, _ = env.step(action)
        return time.perf_counter() - t0
    finally:
        env.close()


class _StubEnv:
    """Returns a fixed observation and info at once: leaves only the loop's own cost."""

    def __init__(self) -> None:
        self.obs = np.full(6, 2.0, dtype=np.float32)
        self.info = {
            "speed_mm_s": 300.0,
            "crash": False,
            "bumper_front": False,
            "bumper_rear": False,
            "pose": (1.0, 2.0, 0.5),
        }

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        return self.obs, 0.1, False, False, self.info


class _StubController:
    network = None

    def __init__(self) -> None:
        self.action = np.zeros(2, dtype=np.float32)

    def step(self, observation: np.ndarray, reward: float) -> np.ndarray:
        return self.action


def loop_cost(cycles: int = 100_000) -> dict[str, float]:
    """The runner loop's own cost per cycle (µs), with a stub env and controller that cost
    nothing: runner loop minus a bare loop over the same stubs."""
    env, ctrl = _StubEnv(), _StubController()
    t0 = time.perf_counter()
    obs, reward = env.obs, 0.0
    for _ in range(cycles):
        action = ctrl.step(obs, reward)
        obs, reward, _, _, _ = env.step(action)
    bare = time.perf_counter() - t0
    records = RunRecords.empty(cycles)
    t0 = time.perf_counter()
    state = LoopState(env, ctrl, 0, env.obs, 0.0, {}, 0.0)  # type: ignore[arg-type]
    run_cycles(env, ctrl, state, records, 1, DEFAULT_BLOCK, ())  # type: ignore[arg-type]
    loop = time.perf_counter() - t0
    return {
        "bare_us": 1e6 * bare / cycles,
        "runner_us": 1e6 * loop / cycles,
        "overhead_us_per_cycle": 1e6 * (loop - bare) / cycles,
    }


def measure(config: ExperimentConfig, seed: int = 0, repeats: int = 3) -> dict[str, Any]:
    """Best-of-``repeats`` times (s) of the bare loop and of run_one, and the overhead."""
    bare = min(bare_loop(config, seed) for _ in range(repeats))
    runner = min(run_one(config, seed).wall_s for _ in range(repeats))
    return {
        "controller": config.controller,
        "cycles": config.cycles,
        "bare_ms_per_cycle": 1000 * bare / config.cycles,
        "runner_ms_per_cycle": 1000 * runner / config.cycles,
        "overhead_us_per_cycle": 1e6 * (runner - bare) / config.cycles,
        "overhead_fraction": (runner - bare) / bare,
    }


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    parser = argparse.ArgumentParser(prog="overhead.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--cycles", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    cost = loop_cost()
    print(
        f"loop alone (stub env and controller): {cost['overhead_us_per_cycle']:.2f} µs/cycle "
        f"(bare {cost['bare_us']:.2f}, runner {cost['runner_us']:.2f})"
    )
    rows = []
    for controller in ("braitenberg", "growsnn"):
        row = measure(ExperimentConfig(cycles=args.cycles, controller=controller), 0, args.repeats)
        rows.append(row)
        print(
            f"{controller:>12}: bare {row['bare_ms_per_cycle']:.3f} ms/cycle, runner "
            f"{row['runner_ms_per_cycle']:.3f} ms/cycle, overhead "
            f"{row['overhead_us_per_cycle']:+.1f} µs/cycle ({row['overhead_fraction']:+.1%})"
        )
    return rows


if __name__ == "__main__":
    main()
