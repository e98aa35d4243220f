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

import contextlib
import gc
import os
import random
import signal
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from growsnn_torch import Network, SpikingController, warm_up
from sim import PeoplebotWanderEnv

from . import resume as resume_
from .baselines import (
    BraitenbergController,
    Controller,
    HandWiredController,
    RandomController,
    frozen,
)
from .config import NUM_SONARS, ExperimentConfig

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
    **{f"sonar_{k}": np.float32 for k in range(NUM_SONARS)},
}
"""``sonar_k``: the reading (m) of the k-th sonar of ``sonars`` that the controller acted on in
this cycle (the observation before its step). Results stored before these columns existed
load with them NaN."""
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
#: After SIGINT/SIGTERM, cycles a run may go on to reach one without robot contact (where a
#: checkpoint is exact); past that it stops with its last periodic checkpoint.
SIGNAL_GRACE_CYCLES = 300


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
        n = len(arrays["cycle.reward"])
        return cls(
            cycle={k: _column(arrays, k, n) for k in CYCLE_COLUMNS},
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


def _column(arrays: Any, name: str, n: int) -> np.ndarray:
    """A stored per-cycle column; the sonar columns of records older than them are NaN."""
    key = f"cycle.{name}"
    if key not in arrays and name.startswith("sonar_"):
        return np.full(n, np.nan, dtype=CYCLE_COLUMNS[name])
    return np.asarray(arrays[key])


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

    def on_checkpoint(self, path: Path, cycle: int) -> None:
        """After the run checkpoint at ``path`` was written, ``cycle`` cycles done (runs
        given a ``checkpoint`` path only)."""

    def on_run_end(self, result: RunResult) -> None:
        """After the last cycle, with the finished result."""


def seed_everything(seed: int) -> None:
    """The fixed seeding block: Python, numpy and torch global generators."""
    random.seed(seed)
    np.random.seed(seed % 2**32)  # noqa: NPY002 - the legacy global generator, for any user code
    torch.manual_seed(seed)


#: Controllers that draw no random numbers (the hand-wired network with learning off uses its
#: generator for nothing): in a world without sonar noise, the only seeded part of the
#: environment, every seed gives the same run.
DETERMINISTIC_CONTROLLERS = ("braitenberg", "handwired")


def seed_independent(config: ExperimentConfig) -> bool:
    """Whether every seed gives the same run of ``config`` (a deterministic controller in a
    noise-free world), so that one seed stands for all of them."""
    return config.controller in DETERMINISTIC_CONTROLLERS and config.env.sonar_noise_std_m == 0.0


def make_controller(
    config: ExperimentConfig,
    seed: int,
    start_network: Network | None = None,
    *,
    restoring: bool = False,
) -> Controller:
    """The controller named by ``config.controller``, seeded. A run that continues another
    (``config.continues``) drives ``start_network``, the final network of that run with
    this seed, taken over (it changes as the run goes) and reconfigured to
    ``config.network`` (:func:`reproduce.baselines.frozen` of it if not ``learning``).
    With ``restoring``, the controller is one a run checkpoint is restored into
    (:func:`reproduce.resume.load` replaces its network by the checkpoint's, which holds
    the continued network whole), so ``start_network`` is neither needed nor used."""
    if config.continues is None and start_network is not None:
        raise ValueError("start_network: expected None for a run that continues no other run")
    if config.continues is not None and start_network is None and not restoring:
        before = config.continues.run.config_hash()[:12]
        raise ValueError(
            f"config.continues: this run continues the network of run {before}, seed "
            f"{seed}; expected it as start_network"
        )
    if start_network is not None and not restoring:
        assert config.continues is not None
        controller = SpikingController(config.network, config.coding, seed=seed)
        network_config = config.network if config.continues.learning else frozen(config.network)
        start_network.reconfigure(network_config)
        controller.network = start_network
        return controller
    if config.controller == "growsnn":
        return SpikingController(config.network, config.coding, seed=seed)
    if config.controller == "random":
        return RandomController(seed)
    if config.controller in ("handwired", "handwired_learning"):
        learning = config.controller == "handwired_learning"
        return HandWiredController(config.network, config.coding, seed, learning=learning)
    return BraitenbergController()


def run_one(
    config: ExperimentConfig,
    seed: int,
    reporters: tuple[Reporter, ...] | list[Reporter] = (),
    block: int = DEFAULT_BLOCK,
    *,
    checkpoint: str | os.PathLike[str] | None = None,
    checkpoint_every: int = 0,
    resume: bool = False,
    start_network: Network | None = None,
) -> RunResult:
    """One closed-loop run of ``config.cycles`` cycles with ``seed``; a run that continues
    another (``config.continues``) starts from ``start_network``, that run's final network
    (:func:`make_controller`; :func:`reproduce.store.start_network` reads it), unless it
    resumes from its checkpoint, which holds its network whole (then None will do).

    With ``checkpoint`` (a path), the run's whole state is appended there to its checkpoint
    log every ``checkpoint_every`` cycles (0: never) and when SIGINT or SIGTERM arrives (the
    run then stops after the current cycle and raises
    :class:`reproduce.resume.RunInterrupted`); with
    ``resume`` and an existing file there, the run continues from it and ends bit-identical to
    one that never stopped (see reproduce/resume.py). The file is left in place: the caller
    removes it once the result is stored. Results never depend on these options.
    """
    seed_everything(seed)
    env = PeoplebotWanderEnv(config.env)
    try:
        warm_up(config.network)  # torch's one-off costs, before the real-time loop
        restoring = checkpoint is not None and resume and Path(checkpoint).is_file()
        controller = make_controller(config, seed, start_network, restoring=restoring)
        for r in reporters:
            r.on_run_start(config, seed)
        records = RunRecords.empty(config.cycles, config.record_every)
        t0 = time.perf_counter()
        obs, info = env.reset(seed=seed)
        records.start_pose = np.array(info["pose"], dtype=np.float64)
        state = resume_.LoopState(env, controller, 0, obs, 0.0, {}, 0.0)
        if checkpoint is not None and restoring:
            state = resume_.load(checkpoint, config, seed, env, controller)
            controller = state.controller
            restore_records(records, state)
            for r in reporters:  # the cycles before the checkpoint, in one block
                r.on_cycle_block(records, 0, state.cycle)
        t0 -= state.wall_s
        saver = None
        if checkpoint is not None:
            saver = CheckpointWriter(
                Path(checkpoint), config, seed, checkpoint_every, records, t0, state.log
            )
        with stop_on_signals(saver is not None) as stop, loop_gc():
            run_cycles(env, controller, state, records, config.record_every, block,
                       reporters, saver, stop)  # fmt: skip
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


def restore_records(records: RunRecords, state: resume_.LoopState) -> None:
    """Write the records of the cycles a checkpoint holds into ``records`` (in place)."""
    done = state.cycle
    for k, col in records.cycle.items():
        col[:done] = _column(state.arrays, k, done)
    for k, col in records.size.items():
        saved = state.arrays[f"size.{k}"]
        col[: len(saved)] = saved
    records.start_pose[:] = state.arrays["start_pose"]


def exact_in_contact(config: ExperimentConfig) -> bool:
    """Whether a checkpoint written while the robot touches something resumes exactly: in
    kinematic physics the robot's whole state is what ``get_state`` holds (pose, ramp,
    counters); pybullet's ``restoreState`` drops the contact solver's state, so a dynamic
    run's checkpoint waits for a cycle without contact (docs/reliability.md)."""
    return config.env.physics == "kinematic"


class CheckpointWriter:
    """Writes one run's checkpoint (every ``every`` cycles, and on a signal) from its
    ``records``: each checkpoint appends a frame to the run's checkpoint log ``log`` (the
    empty log of a fresh run, or where the log it resumed from ends) with the run's state and
    the records of the cycles since the frame before (reproduce/resume.py)."""

    def __init__(
        self,
        path: Path,
        config: ExperimentConfig,
        seed: int,
        every: int,
        records: RunRecords,
        t0: float,
        log: resume_.LogEnd | None = None,
    ) -> None:
        self.path, self.config, self.seed, self.every = path, config, seed, every
        self.records, self.t0 = records, t0
        self.log = log if log is not None else resume_.LogEnd()
        self.saved_at = 0
        """Cycles done at the last checkpoint written (0: none yet)."""

    def save(
        self, env: resume_.Resumable, controller: Controller, done: int, obs: Any, reward: float
    ) -> None:
        rec = self.records
        arrays = {f"cycle.{k}": v[:done] for k, v in rec.cycle.items()}
        n_size = done // self.config.record_every
        arrays |= {f"size.{k}": v[:n_size] for k, v in rec.size.items()}
        arrays["start_pose"] = rec.start_pose
        wall = time.perf_counter() - self.t0
        state = resume_.LoopState(env, controller, done, obs, reward, arrays, wall, self.log)
        self.log = resume_.save(self.path, self.config, self.seed, state)
        self.saved_at = done


#: The garbage collector's first threshold while a closed loop runs (:func:`loop_gc`;
#: Python's default is 700).
LOOP_GC_THRESHOLD = 10_000


@contextlib.contextmanager
def loop_gc(threshold: int = LOOP_GC_THRESHOLD) -> Iterator[None]:
    """Python's garbage collector set for a closed loop while the block runs, put back
    afterwards. The objects alive when the loop starts (the interpreter's, torch's,
    pybullet's, the runs' own: ~200 000) are frozen out of its reach (``gc.freeze``), so that
    a full collection in the loop visits only the objects made since (a few ms, against
    100-250 ms with every object: bench/RESULTS.md), and a young collection comes after
    ``threshold`` allocations instead of 700 (a cycle of a batch makes and frees hundreds of
    tensors and tuples, and each young collection costs ~0.5 ms). The collector still runs:
    cyclic garbage made in the loop is collected, frozen objects are freed by reference
    counting as ever, and only cyclic garbage among them waits for the end of the block. If
    objects are frozen already (a loop inside a loop), the outer block's settings stay."""
    if gc.get_freeze_count():
        yield
        return
    before = gc.get_threshold()
    gc.freeze()
    gc.set_threshold(threshold, *before[1:])
    try:
        yield
    finally:
        gc.set_threshold(*before)
        gc.unfreeze()


@contextlib.contextmanager
def stop_on_signals(active: bool) -> Iterator[list[int]]:
    """While active (and in the main thread), SIGINT/SIGTERM only append to the yielded list;
    the loop checks it after every cycle. The previous handlers come back afterwards."""
    stop: list[int] = []
    if not active or threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    for s in previous:
        signal.signal(s, lambda signum, frame: stop.append(signum))
    try:
        yield stop
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def run_cycles(
    env: PeoplebotWanderEnv,
    controller: Controller,
    state: resume_.LoopState,
    records: RunRecords,
    every: int,
    block: int,
    reporters: tuple[Reporter, ...] | list[Reporter],
    saver: CheckpointWriter | None = None,
    stop: list[int] | None = None,
) -> None:
    """The closed loop itself: cycles ``state.cycle .. len(records)`` of ``controller`` in
    ``env``, each written into ``records`` (sizes every ``every`` cycles), the reporters called
    after every ``block`` cycles; with ``saver``, checkpoints on its stride and when ``stop``
    (signal numbers appended by a handler) is not empty. :func:`run_one` builds all of this;
    bench and overhead code call it with stubs to time the loop alone."""
    c, s = records.cycle, records.size
    rew, spd, crash = c["reward"], c["speed_mm_s"], c["crash"]
    bf, br, px, py, pyaw = c["bumper_front"], c["bumper_rear"], c["x"], c["y"], c["yaw"]
    al, ar = c["action_left"], c["action_right"]
    sonar = [c[f"sonar_{k}"] for k in range(NUM_SONARS)]
    sizes = [s[k] for k in SIZE_COLUMNS]
    network = controller.network
    events = network.events if network is not None else None
    seen_events = -1
    row = (0, 0, 0, 0, 0)
    cycles = len(records)
    obs, reward, start = state.obs, state.reward, state.cycle
    ckpt_every = saver.every if saver is not None and saver.every > 0 else 0
    next_ckpt = (start // ckpt_every + 1) * ckpt_every if ckpt_every else cycles + 1
    stop = stop if stop is not None else []
    stop_seen = -1  # cycle at which a stop signal was first seen
    anywhere = saver is not None and exact_in_contact(saver.config)
    while start < cycles:
        end = min((start // block + 1) * block, cycles)
        for t in range(start, end):
            for col, reading in zip(sonar, obs, strict=True):
                col[t] = reading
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
                if events is not None and events.total != seen_events:
                    seen_events = events.total
                    row = size_row(network)
                k = t // every
                sizes[0][k] = t + 1
                for col, value in zip(sizes[1:], row, strict=True):
                    col[k] = value
            if stop or next_ckpt <= t + 1 < cycles:
                assert saver is not None
                # pybullet's restoreState is exact only for a world without robot contact
                # (docs/reliability.md): a dynamic run's checkpoint due during a contact
                # waits for the first cycle without one
                safe = anywhere or not (bf[t] or br[t])
                if safe:
                    saver.save(env, controller, t + 1, obs, reward)
                    for r in reporters:
                        r.on_checkpoint(saver.path, t + 1)
                    if ckpt_every:
                        next_ckpt = (t + 1 + ckpt_every) // ckpt_every * ckpt_every
                else:
                    next_ckpt = t + 2
                if stop:
                    stop_seen = t if stop_seen < 0 else stop_seen
                    if safe or t - stop_seen >= SIGNAL_GRACE_CYCLES:
                        raise resume_.RunInterrupted(stop[0], {saver.path: saver.saved_at})
        for r in reporters:
            r.on_cycle_block(records, start, end)
        start = end


def size_row(network: Network) -> tuple[int, int, int, int, int]:
    """The network-size columns of :data:`SIZE_COLUMNS` after ``size_cycle``."""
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
    "DETERMINISTIC_CONTROLLERS",
    "LOOP_GC_THRESHOLD",
    "NUM_SONARS",
    "SIZE_COLUMNS",
    "TABLE1_ROWS",
    "CheckpointWriter",
    "Reporter",
    "RunRecords",
    "RunResult",
    "exact_in_contact",
    "loop_gc",
    "make_controller",
    "replay",
    "restore_records",
    "run_cycles",
    "run_one",
    "seed_everything",
    "seed_independent",
    "size_row",
    "stop_on_signals",
    "table1_row",
    "table1_values",
]
