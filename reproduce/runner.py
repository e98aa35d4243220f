"""The closed loop of Sect. 6: one run = (config, seed) → per-cycle records, final network, Table 1.

The loop is the Gymnasium loop anyone would write (``action = controller.step(obs, reward)``,
``obs, reward, ... = env.step(action)``, reward 0.0 before the first action) plus writes into
preallocated numpy arrays. Network size is sampled every ``config.record_every`` cycles but
only recomputed when the growth event log has grown (the size changes only through logged
events), so sampling every cycle is nearly free. Logging lives in reporters
(``on_run_start`` / ``on_cycle_block`` / ``on_run_end``), called between blocks of cycles,
never inside one cycle.
"""

from __future__ import annotations

import random
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from growsnn_torch import Network, SpikingController
from sim import PeoplebotWanderEnv

from .baselines import BraitenbergController, Controller, RandomController
from .config import ExperimentConfig

#: Table 1's nine rows (paper order), as snake_case keys.
TABLE1_ROWS = (
    "total_reward",
    "average_reward",
    "max_speed",
    "average_speed",
    "crashes",
    "neurons",
    "excitatory_axons",
    "excitatory_dendrites",
    "inhibitory_axons",
)
#: Per-cycle record columns and their dtypes.
CYCLE_COLUMNS: dict[str, Any] = {
    "reward": np.float64,
    "speed_mm_s": np.float64,
    "crash": np.bool_,
    "bumper_front": np.bool_,
    "bumper_rear": np.bool_,
    "x": np.float64,
    "y": np.float64,
    "yaw": np.float64,
    "action_left": np.float32,
    "action_right": np.float32,
}
#: Network-size columns, one row every ``record_every`` cycles (``size_cycle`` = cycles done).
SIZE_COLUMNS = (
    "size_cycle",
    "neurons",
    "excitatory_axons",
    "excitatory_dendrites",
    "inhibitory_axons_local",
    "inhibitory_axons_learned",
)
#: Cycles between two reporter calls.
DEFAULT_BLOCK = 1000


@dataclass
class RunRecords:
    """Per-cycle arrays (row t = control cycle t+1) and network-size samples of one run."""

    cycle: dict[str, np.ndarray]
    size: dict[str, np.ndarray]
    start_pose: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @classmethod
    def empty(cls, cycles: int, record_every: int = 1) -> RunRecords:
        n_size = cycles // record_every
        return cls(
            cycle={k: np.zeros(cycles, dtype=t) for k, t in CYCLE_COLUMNS.items()},
            size={k: np.zeros(n_size, dtype=np.int64) for k in SIZE_COLUMNS},
        )

    def __len__(self) -> int:
        return len(self.cycle["reward"])

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Flat name → array (``size.*`` for the size samples), e.g. for ``np.savez``."""
        out = {f"cycle.{k}": v for k, v in self.cycle.items()}
        out |= {f"size.{k}": v for k, v in self.size.items()}
        out["start_pose"] = self.start_pose
        return out

    @classmethod
    def from_arrays(cls, arrays: Any) -> RunRecords:
        return cls(
            cycle={k: np.asarray(arrays[f"cycle.{k}"]) for k in CYCLE_COLUMNS},
            size={k: np.asarray(arrays[f"size.{k}"]) for k in SIZE_COLUMNS},
            start_pose=np.asarray(arrays["start_pose"]),
        )

    def poses(self) -> np.ndarray:
        """(cycles + 1, 3) x, y, yaw from the start pose on."""
        c = self.cycle
        return np.vstack([self.start_pose[None, :], np.column_stack([c["x"], c["y"], c["yaw"]])])

    def crash_xy(self) -> np.ndarray:
        c = self.cycle
        return np.column_stack([c["x"][c["crash"]], c["y"][c["crash"]]])


@dataclass
class RunResult:
    """Everything one run produced (``network`` is None for a baseline)."""

    config: ExperimentConfig
    seed: int
    records: RunRecords
    table1: dict[str, Any]
    network: Network | None
    events: list[dict[str, Any]]
    wall_s: float = 0.0
    files: dict[str, Path] = field(default_factory=dict)
    """Where the result is stored (set by :func:`reproduce.parallel.save_result` / load)."""


class Reporter:
    """Hooks called by :func:`run_one` (or :func:`replay`); override what you need."""

    def on_run_start(self, config: ExperimentConfig, seed: int) -> None:
        """Before the first cycle."""

    def on_cycle_block(self, records: RunRecords, start: int, end: int) -> None:
        """After cycles ``[start, end)`` (0-based rows of ``records.cycle``) are filled in."""

    def on_run_end(self, result: RunResult) -> None:
        """After the last cycle, with the finished result."""


def seed_everything(seed: int) -> None:
    """The fixed seeding block: Python, numpy and torch global generators."""
    random.seed(seed)
    np.random.seed(seed % 2**32)  # noqa: NPY002 - the legacy global generator, for any user code
    torch.manual_seed(seed)


def make_controller(config: ExperimentConfig, seed: int) -> Controller:
    """The controller named by ``config.controller``, seeded."""
    if config.controller == "growsnn":
        return SpikingController(config.network, config.coding, seed=seed)
    if config.controller == "random":
        return RandomController(seed)
    return BraitenbergController()


def run_one(
    config: ExperimentConfig,
    seed: int,
    reporters: tuple[Reporter, ...] | list[Reporter] = (),
    block: int = DEFAULT_BLOCK,
) -> RunResult:
    """One closed-loop run of ``config.cycles`` cycles with ``seed``."""
    seed_everything(seed)
    env = PeoplebotWanderEnv(config.wander_config())
    try:
        controller = make_controller(config, seed)
        for r in reporters:
            r.on_run_start(config, seed)
        records = RunRecords.empty(config.cycles, config.record_every)
        t0 = time.perf_counter()
        obs, info = env.reset(seed=seed)
        records.start_pose = np.array(info["pose"], dtype=np.float64)
        _loop(env, controller, obs, records, config.record_every, block, reporters)
        wall_s = time.perf_counter() - t0
    finally:
        env.close()
    network = controller.network
    result = RunResult(
        config=config,
        seed=seed,
        records=records,
        table1=table1_values(records, network),
        network=network,
        events=network.events.to_records() if network is not None else [],
        wall_s=wall_s,
    )
    for r in reporters:
        r.on_run_end(result)
    return result


def _loop(
    env: PeoplebotWanderEnv,
    controller: Controller,
    obs: np.ndarray,
    records: RunRecords,
    every: int,
    block: int,
    reporters: tuple[Reporter, ...] | list[Reporter],
) -> None:
    c, s = records.cycle, records.size
    rew, spd, crash = c["reward"], c["speed_mm_s"], c["crash"]
    bf, br, px, py, pyaw = c["bumper_front"], c["bumper_rear"], c["x"], c["y"], c["yaw"]
    al, ar = c["action_left"], c["action_right"]
    sizes = [s[k] for k in SIZE_COLUMNS]
    network = controller.network
    events = network.events if network is not None else None
    seen_events = -1
    size_row = (0, 0, 0, 0, 0)
    cycles = len(records)
    reward = 0.0
    for start in range(0, cycles, block):
        end = min(start + block, cycles)
        for t in range(start, end):
            action = controller.step(obs, reward)
            obs, reward, _, _, info = env.step(action)
            rew[t] = reward
            spd[t] = info["speed_mm_s"]
            crash[t] = info["crash"]
            bf[t] = info["bumper_front"]
            br[t] = info["bumper_rear"]
            px[t], py[t], pyaw[t] = info["pose"]
            al[t], ar[t] = action[0], action[1]
            if (t + 1) % every == 0:
                if events is not None and len(events) != seen_events:
                    seen_events = len(events)
                    size_row = _size_row(network)
                k = t // every
                sizes[0][k] = t + 1
                for col, value in zip(sizes[1:], size_row, strict=True):
                    col[k] = value
        for r in reporters:
            r.on_cycle_block(records, start, end)


def _size_row(network: Network) -> tuple[int, int, int, int, int]:
    s = network.summary()
    return (
        s.neurons,
        s.excitatory_axons,
        s.excitatory_dendrites,
        s.local_inhibitory_axons,
        s.learned_inhibitory_axons,
    )


def table1_values(records: RunRecords, network: Network | None) -> dict[str, Any]:
    """Table 1's nine rows for one run, plus ``extra``: inhibitory axons split into local and
    learned, and the learning indicators (first vs last quarter of the run).

    Speeds are mm/s of the measured linear speed: ``max_speed`` = max |v|, ``average_speed`` =
    mean |v|. Topology rows are None for a controller without a network.
    """
    c = records.cycle
    reward = c["reward"]
    speed = np.abs(c["speed_mm_s"])
    n = len(reward)
    q = max(1, n // 4)
    first, last = slice(0, q), slice(n - q, n)
    crash = c["crash"]
    out: dict[str, Any] = {
        "total_reward": float(reward.sum()),
        "average_reward": float(reward.mean()) if n else 0.0,
        "max_speed": float(speed.max()) if n else 0.0,
        "average_speed": float(speed.mean()) if n else 0.0,
        "crashes": int(crash.sum()),
    }
    extra: dict[str, Any] = {}
    if network is not None:
        s = network.summary()
        out |= {
            "neurons": s.neurons,
            "excitatory_axons": s.excitatory_axons,
            "excitatory_dendrites": s.excitatory_dendrites,
            "inhibitory_axons": s.inhibitory_axons,
        }
        extra |= {
            "inhibitory_axons_local": s.local_inhibitory_axons,
            "inhibitory_axons_learned": s.learned_inhibitory_axons,
            "hidden_neurons": s.hidden_neurons,
            "layers": s.layers,
        }
    else:
        out |= dict.fromkeys(TABLE1_ROWS[5:])
        extra |= dict.fromkeys(
            ("inhibitory_axons_local", "inhibitory_axons_learned", "hidden_neurons", "layers")
        )
    r_first, r_last = float(reward[first].mean()), float(reward[last].mean())
    c_first = 1000.0 * float(crash[first].sum()) / q
    c_last = 1000.0 * float(crash[last].sum()) / q
    poses = records.poses()
    extra |= {
        "reward_first_quarter": r_first,
        "reward_last_quarter": r_last,
        "reward_improved": r_last > r_first,
        "crashes_per_1000_first_quarter": c_first,
        "crashes_per_1000_last_quarter": c_last,
        "crashes_fell": c_last < c_first,
        "distance_m": float(np.hypot(*np.diff(poses[:, :2], axis=0).T).sum()),
    }
    out["extra"] = extra
    return out


def table1_row(result: RunResult) -> dict[str, Any]:
    """One run as a row of ``table1.json``'s ``runs``: seed, the nine values, ``extra``."""
    t = result.table1
    return {"seed": result.seed, **{k: t[k] for k in TABLE1_ROWS}, "extra": t["extra"]}


def replay(
    result: RunResult,
    reporters: tuple[Reporter, ...] | list[Reporter],
    block: int = DEFAULT_BLOCK,
) -> None:
    """Call the reporters' hooks on a finished result as :func:`run_one` would have."""
    for r in reporters:
        r.on_run_start(result.config, result.seed)
    cycles = len(result.records)
    for start in range(0, cycles, block):
        for r in reporters:
            r.on_cycle_block(result.records, start, min(start + block, cycles))
    for r in reporters:
        r.on_run_end(result)


__all__ = [
    "CYCLE_COLUMNS",
    "DEFAULT_BLOCK",
    "SIZE_COLUMNS",
    "TABLE1_ROWS",
    "Reporter",
    "RunRecords",
    "RunResult",
    "make_controller",
    "replay",
    "run_one",
    "seed_everything",
    "table1_row",
    "table1_values",
]
