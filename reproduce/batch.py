"""Several runs of one config stepped together: :func:`run_batch` (config, seeds) → results.

The runs of one :class:`~reproduce.config.ExperimentConfig` that differ only in their seed
share one :class:`sim.PeoplebotWanderVectorEnv` (one robot per run), so that the kinematic
world's ray test is paid once for all of them. The network controllers' networks step as one
:class:`growsnn_torch.Population` (one network per run), so that each cycle's tensor ops are
paid once too, with coding on ``[N, ...]`` arrays with the elementwise float32 operations of
the single controller; the baselines without a network (random, Braitenberg) step one
controller per run on its own row of the batch's observations.

The contract: each run's :class:`~reproduce.runner.RunResult` (records, Table 1 values, final
network, event log) is the one :func:`reproduce.runner.run_one` gives for that (config, seed)
alone, whatever the batch and the run's position in it (``tests/test_batch.py``): the robots of
a vector env are their solo envs, a run in a population is that network alone, a baseline
steps on its own robot's observations only, every run draws its random numbers from its own
generators (its network's torch generator or the random baseline's numpy generator, its
robot's numpy generator), and nothing in a run draws from the global generators that
:func:`~reproduce.runner.seed_everything` seeds (which is why seeding them once per batch,
with the first seed, is enough).

Checkpoints are per run, as alone (reproduce/resume.py): given a ``checkpoints`` folder, each
run of a batch appends its own frames to its own file there
(``<config_hash>_<seed>.ckpt.safetensors``, the one file a lone run writes), the same frames
at the cycles it would write them alone — every ``checkpoint_every``
cycles, a dynamic run's at the first cycle after that without robot contact — and on SIGINT/
SIGTERM, after which the batch stops once every run has written one (or after
:data:`~reproduce.runner.SIGNAL_GRACE_CYCLES`) and raises
:class:`~reproduce.resume.RunInterrupted`. With ``resume``, each run continues from its own
file: a batch steps runs that stand at one cycle, so the runs are grouped by the cycle they
continue from and the groups run one after another, each a batch. A file written alone
resumes in a batch and one written in a batch resumes alone (``tests/test_batch_resume.py``).

Every controller of :data:`reproduce.config.CONTROLLERS` is batched
(:data:`BATCHED_CONTROLLERS`); a config of a controller not in it would run its seeds one
after another with :func:`~reproduce.runner.run_one`.
"""

from __future__ import annotations

import heapq
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from growsnn_torch import Network, Population, SpikingController, warm_up
from growsnn_torch import checkpoint as net_ckpt
from sim import PeoplebotWanderVectorEnv

from . import resume as resume_
from .baselines import Controller
from .config import NETWORK_CONTROLLERS, NUM_SONARS, ExperimentConfig
from .runner import (
    CYCLE_COLUMNS,
    DEFAULT_BLOCK,
    SIGNAL_GRACE_CYCLES,
    SIZE_COLUMNS,
    CheckpointWriter,
    Reporter,
    RunRecords,
    RunResult,
    exact_in_contact,
    loop_gc,
    make_controller,
    restore_records,
    run_one,
    seed_everything,
    size_row,
    stop_on_signals,
    table1_values,
)
from .store import Job

#: Controllers whose runs :func:`run_batch` steps together (any other would run one at a time).
BATCHED_CONTROLLERS = ("growsnn", "handwired", "handwired_learning", "random", "braitenberg")


#: One worker's task: a config and the seeds of its runs (more than one: one batch).
Task = tuple[ExperimentConfig, list[int]]

#: The most runs of a dynamic-physics config in one batch: each robot of a dynamic world is a
#: pybullet client of its own that holds the whole world (~34 MB for the office, 28 MB of it
#: the bare client's). A worker's peak over 20000 cycles: 456 MB with 5, 494 MB with 6, ~570 MB
#: with 8, at the same CPU time per robot-cycle (the physics' ~400 µs outweighs what a larger
#: batch saves of the network's); 5 keeps a margin under 500 MB. Kinematic robots share one
#: static world (a batch of 50 adds ~60 MB).
MAX_DYNAMIC_BATCH = 5


#: Rough CPU µs of one cycle of a batch of n runs, as (fixed, per run): the world's, by
#: physics mode (one kinematic world serves all robots; each dynamic robot is a pybullet
#: world of its own), and the networks' population, for the controllers with a network
#: (~112 tensor ops per cycle whatever n): CPU time of :func:`step_batch` on a 2-core machine,
#: robot-size networks. Only their ratios matter: they size and order the tasks
#: (:func:`tasks_of`), never a result.
WORLD_CYCLE_US = {"kinematic": (440.0, 60.0), "dynamic": (70.0, 440.0)}
NETWORK_CYCLE_US = (450.0, 20.0)
#: A split into more batches is taken only if it ends the tasks this much sooner (estimated):
#: each batch more costs its fixed part again.
SPLIT_GAIN = 0.01


def batch_cost(config: ExperimentConfig, runs: int, cycles: int | None = None) -> float:
    """The estimated CPU seconds of a batch of ``runs`` runs of ``config`` stepping
    ``cycles`` cycles (default: all of them): :data:`WORLD_CYCLE_US`, plus
    :data:`NETWORK_CYCLE_US` for a controller with a network."""
    fixed, per_run = WORLD_CYCLE_US[config.env.physics]
    if config.controller in NETWORK_CONTROLLERS or config.continues is not None:
        fixed, per_run = fixed + NETWORK_CYCLE_US[0], per_run + NETWORK_CYCLE_US[1]
    return 1e-6 * (config.cycles if cycles is None else cycles) * (fixed + per_run * runs)


def max_batch(config: ExperimentConfig) -> int | None:
    """The most runs of ``config`` that one batch should hold (None: no limit)."""
    return MAX_DYNAMIC_BATCH if config.env.physics == "dynamic" else None


def batchable(config: ExperimentConfig) -> bool:
    """Whether :func:`run_batch` steps runs of ``config`` together."""
    return config.controller in BATCHED_CONTROLLERS


def split(seeds: Sequence[int], batches: int) -> list[list[int]]:
    """``seeds`` in at most ``batches`` batches of sizes differing by at most one, in order."""
    if batches < 1:
        raise ValueError(f"batches={batches}: expected at least 1")
    k = min(batches, len(seeds))
    size, extra = divmod(len(seeds), k) if k else (0, 0)
    out, start = [], 0
    for b in range(k):
        end = start + size + (b < extra)
        out.append(list(seeds[start:end]))
        start = end
    return out


def tasks_of(
    todo: Sequence[Job], workers: int, batch: bool, start: Sequence[int] | None = None
) -> list[Task]:
    """The jobs as worker tasks: without ``batch``, one run each in job order. With
    ``batch``, the costliest first (:func:`batch_cost`), and the runs of each batchable
    config that continue from one cycle (``start[i]``: job i's, from its checkpoint; default
    0) split into batches of sizes differing by at most one (none above the config's
    :func:`max_batch`): of the splits that keep every batch's estimated cost under one
    bound, the one that ``workers`` workers, each taking the next task when free, are
    estimated to end soonest (more batches only if they end :data:`SPLIT_GAIN` sooner than
    the best of fewer). So a big config is split about once per worker, while small ones
    (Table 1's baselines) stay whole and fill the workers' ends. Results do not depend on
    it: each run of a batch is its lone run."""
    if not batch:
        return [(config, [seed]) for config, seed in todo]
    groups: dict[tuple[str, int], tuple[ExperimentConfig, int, list[int]]] = {}
    for i, (config, seed) in enumerate(todo):
        cycle = start[i] if start is not None else 0
        groups.setdefault((config.config_hash(), cycle), (config, cycle, []))[2].append(seed)
    plans = [
        _Plan(config, seeds, config.cycles - cycle) for config, cycle, seeds in groups.values()
    ]
    best: list[tuple[float, Task]] = []
    best_end = float("inf")
    for bound in sorted({c for plan in plans for c in plan.costs.values()}, reverse=True):
        tasks = [t for plan in plans for t in plan.tasks(bound)]
        end = _end(sorted((c for c, _ in tasks), reverse=True), workers)
        if end < best_end * (1 - SPLIT_GAIN):
            best, best_end = tasks, end
    return [task for _, task in sorted(best, key=lambda ct: -ct[0])]


class _Plan:
    """The runs of one config that continue from one cycle, and the batch sizes their splits
    into k = 1..n batches may give (none above :func:`max_batch`) with their costs."""

    def __init__(self, config: ExperimentConfig, seeds: list[int], cycles: int) -> None:
        self.config, self.seeds, self.cycles = config, seeds, cycles
        n = len(seeds)
        limit = max_batch(config) or n
        sizes = sorted({-(-n // k) for k in range(-(-n // limit), n + 1)})
        self.costs = {m: batch_cost(config, m, cycles) for m in sizes}
        """The largest batch of each split → its estimated cost (each run ``cycles`` left)."""

    def tasks(self, bound: float) -> list[tuple[float, Task]]:
        """(cost, task) of the fewest batches whose costs stay under ``bound`` (one run each
        for a config that is not batchable, or if one run costs more)."""
        fits = [m for m, cost in self.costs.items() if cost <= bound]
        chunks = split(self.seeds, -(-len(self.seeds) // max(fits, default=1)))
        if not batchable(self.config):
            chunks = [[s] for s in self.seeds]
        return [(batch_cost(self.config, len(c), self.cycles), (self.config, c)) for c in chunks]


def _end(costs: Sequence[float], workers: int) -> float:
    """When ``workers`` workers end tasks of these costs, each taking the next when free."""
    free = [0.0] * max(1, workers)
    for cost in costs:
        heapq.heapreplace(free, free[0] + cost)
    return max(free)


def start_cycles(todo: Sequence[Job], runs_dir: str | os.PathLike[str]) -> list[int]:
    """The cycle each job continues from with ``resume``: its checkpoint's in ``runs_dir``
    (verified, :func:`reproduce.resume.start_cycle`), 0 without one."""
    return [resume_.start_cycle(resume_.checkpoint_path(runs_dir, c, s), c, s) for c, s in todo]


def run_batch(
    config: ExperimentConfig,
    seeds: Sequence[int],
    reporters: Sequence[Reporter] = (),
    block: int = DEFAULT_BLOCK,
    *,
    start_networks: Sequence[Network | None] | None = None,
    checkpoints: str | os.PathLike[str] | None = None,
    checkpoint_every: int = 0,
    resume: bool = False,
) -> list[RunResult]:
    """The runs (config, seed) for every seed of ``seeds``, stepped together; results in the
    order of ``seeds``, each identical to ``run_one(config, seed)`` (with
    ``start_network=start_networks[i]`` for a config that continues another run's networks,
    ``config.continues``; None for a run that resumes from its checkpoint, which holds its
    whole network).

    ``checkpoints`` (a folder), ``checkpoint_every`` and ``resume``: each run's checkpoint
    file there, as :func:`~reproduce.runner.run_one` keeps it (see the module docstring); the
    files are left in place, the caller removes each once its result is stored. The
    reporters' hooks are called for each run as ``run_one`` calls them, ``on_run_end`` as each
    group of runs at one cycle ends. ``wall_s``: a run's time before its checkpoint plus its
    batch's time (the runs of a batch end together)."""
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds=[]: expected at least one seed")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds={seeds}: expected each seed once")
    starts = dict(zip(seeds, _start_networks(seeds, start_networks), strict=True))
    paths = {}
    if checkpoints is not None:
        paths = {s: resume_.checkpoint_path(checkpoints, config, s) for s in seeds}
    if not batchable(config):
        return [
            run_one(config, s, reporters, block, checkpoint=paths.get(s),
                    checkpoint_every=checkpoint_every, resume=resume, start_network=starts[s])
            for s in seeds
        ]  # fmt: skip
    groups: dict[int, list[int]] = {}
    for s in seeds:
        cycle = resume_.start_cycle(paths[s], config, s) if resume and paths else 0
        groups.setdefault(cycle, []).append(s)
    results: dict[int, RunResult] = {}
    for cycle in sorted(groups, reverse=True):  # the runs nearest their end first
        group = groups[cycle]
        files = [paths[s] for s in group] if paths else None
        for result in _run_group(
            config, group, reporters, block, files, checkpoint_every, resumed=cycle > 0,
            start_networks=None if cycle > 0 else [starts[s] for s in group],
        ):  # fmt: skip
            results[result.seed] = result
    return [results[s] for s in seeds]


def run_seeds(
    config: ExperimentConfig,
    seeds: Sequence[int],
    reporters: Sequence[Reporter] = (),
    *,
    start_networks: Sequence[Network | None] | None = None,
    checkpoints: str | os.PathLike[str] | None = None,
    checkpoint_every: int = 0,
    resume: bool = False,
) -> list[RunResult]:
    """One seed: :func:`~reproduce.runner.run_one` (its checkpoint in the ``checkpoints``
    folder); more: :func:`run_batch`. The same results either way."""
    if len(seeds) != 1:
        return run_batch(config, seeds, reporters, start_networks=start_networks,
                         checkpoints=checkpoints, checkpoint_every=checkpoint_every,
                         resume=resume)  # fmt: skip
    seed = int(seeds[0])
    (start,) = _start_networks(seeds, start_networks)
    path = None if checkpoints is None else resume_.checkpoint_path(checkpoints, config, seed)
    run = run_one(config, seed, reporters, checkpoint=path, checkpoint_every=checkpoint_every,
                  resume=resume, start_network=start)  # fmt: skip
    return [run]


def _run_group(
    config: ExperimentConfig,
    seeds: list[int],
    reporters: Sequence[Reporter],
    block: int,
    files: list[Path] | None,
    checkpoint_every: int,
    resumed: bool,
    start_networks: Sequence[Network | None] | None,
) -> list[RunResult]:
    """One batch of runs that stand at one cycle; with ``files``, run i keeps its checkpoint
    in ``files[i]`` (and continues from it if ``resumed``); run i starts from
    ``start_networks[i]`` if it continues another run (:func:`start_batch`)."""
    seed_everything(seeds[0])
    t0 = time.perf_counter()
    batch = start_batch(config, seeds, files if resumed else None, start_networks)
    try:
        runs = [batch.records.run(i) for i in range(len(seeds))]
        for i, seed in enumerate(seeds):
            for r in reporters:
                r.on_run_start(config, seed)
                if batch.cycle:  # the cycles before the checkpoint, in one block
                    r.on_cycle_block(runs[i], 0, batch.cycle)
        writers = None
        if files is not None:
            writers = [
                CheckpointWriter(
                    f, config, s, checkpoint_every, runs[i], t0 - batch.wall_s[i], batch.logs[i]
                )
                for i, (f, s) in enumerate(zip(files, seeds, strict=True))
            ]
        with stop_on_signals(writers is not None) as stop, loop_gc():
            step_batch(batch, reporters, block, writers, stop)
    finally:
        batch.env.close()
    elapsed = time.perf_counter() - t0
    population = batch.population
    results = []
    for i, seed in enumerate(seeds):
        network = None
        if population is not None:
            # a network of its own (no views of the batch's storage), the same bytes
            network = net_ckpt.from_bytes(net_ckpt.to_bytes(population.network(i)))
        results.append(
            RunResult(
                config=config,
                seed=seed,
                records=runs[i],
                table1=table1_values(runs[i], network),
                network=network,
                events=network.events.to_records() if network is not None else [],
                wall_s=float(batch.wall_s[i]) + elapsed,
            )
        )
    for result in results:
        for r in reporters:
            r.on_run_end(result)
    return results


def _start_networks(
    seeds: Sequence[int], start_networks: Sequence[Network | None] | None
) -> list[Network | None]:
    """One start network (or None) per seed."""
    if start_networks is None:
        return [None] * len(seeds)
    if len(start_networks) != len(seeds):
        raise ValueError(
            f"start_networks: {len(start_networks)} networks for {len(seeds)} seeds; "
            "expected one per seed"
        )
    return list(start_networks)


class BatchRecords:
    """Every run's records as ``[N, cycles]`` arrays, so that one cycle of all runs is one
    write per column; :meth:`run` gives run i's :class:`RunRecords` as row views."""

    def __init__(self, n: int, cycles: int, every: int) -> None:
        cols = {k: t for k, t in CYCLE_COLUMNS.items() if not k.startswith("sonar_")}
        self.cycle = {k: np.zeros((n, cycles), dtype=t) for k, t in cols.items()}
        self.sonar = np.zeros((n, NUM_SONARS, cycles), dtype=CYCLE_COLUMNS["sonar_0"])
        self.size = np.zeros((len(SIZE_COLUMNS), n, cycles // every), dtype=np.int64)
        self.start_pose = np.zeros((n, 3))
        self.every = every

    def run(self, i: int) -> RunRecords:
        cycle = {k: v[i] for k, v in self.cycle.items()}
        cycle |= {f"sonar_{k}": self.sonar[i, k] for k in range(NUM_SONARS)}
        return RunRecords(
            cycle={k: cycle[k] for k in CYCLE_COLUMNS},
            size={k: self.size[j, i] for j, k in enumerate(SIZE_COLUMNS)},
            start_pose=self.start_pose[i],
        )


class Robot:
    """Robot ``i`` of a vector env as a run checkpoint sees a single env (its
    ``get_state`` / ``set_state``)."""

    def __init__(self, env: PeoplebotWanderVectorEnv, i: int) -> None:
        self.env, self.i = env, i

    def get_state(self) -> dict[str, Any]:
        return self.env.get_state(self.i)

    def set_state(self, state: dict[str, Any]) -> None:
        self.env.set_state(self.i, state)


@dataclass
class Batch:
    """Runs of one config ready to step together (:func:`start_batch`), all at one cycle."""

    config: ExperimentConfig
    env: PeoplebotWanderVectorEnv
    """Robot i is run i's."""
    controllers: list[Controller]
    """Run i's controller: coding and network (its network is run i of :attr:`population`),
    or a baseline."""
    population: Population | None
    """The runs' networks (None for the baselines without one)."""
    obs: np.ndarray
    """``[N, sonars]``: the observations the next cycle acts on."""
    reward: np.ndarray
    """``[N]``: the rewards of the last cycle (0 before the first)."""
    records: BatchRecords
    cycle: int = 0
    """Cycles every run has done."""
    wall_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """``[N]``: each run's wall time before this batch (from its checkpoint; 0 if fresh)."""
    logs: list[resume_.LogEnd] = field(default_factory=list)
    """Where run i's checkpoint log ends (the one it continues from; empty if fresh)."""


def start_batch(
    config: ExperimentConfig,
    seeds: Sequence[int],
    checkpoints: Sequence[str | os.PathLike[str] | None] | None = None,
    start_networks: Sequence[Network | None] | None = None,
) -> Batch:
    """The env reset with ``seeds`` (robot i with seeds[i], as ``run_one`` resets its env),
    the controllers made as ``run_one`` makes them, their networks (if any) in one
    population; with ``checkpoints``, run i continued from the run checkpoint file
    ``checkpoints[i]`` (None: from the start). Every run must stand at the same cycle. A run
    from the start of a config that continues other runs (``config.continues``) starts from
    ``start_networks[i]``; one continued from its checkpoint needs none (the checkpoint holds
    its whole network)."""
    if not batchable(config):
        raise ValueError(
            f"controller={config.controller!r}: expected one of {BATCHED_CONTROLLERS} in a batch"
        )
    n = len(seeds)
    files = list(checkpoints) if checkpoints is not None else [None] * n
    if len(files) != n:
        raise ValueError(f"{len(files)} checkpoints for {n} seeds: expected one (or None) each")
    env = PeoplebotWanderVectorEnv.of(config.env, n)
    records = BatchRecords(n, config.cycles, config.record_every)
    reward, wall, cycles = np.zeros(n), np.zeros(n), [0] * n
    logs = [resume_.LogEnd()] * n
    try:
        warm_up(config.network)  # torch's one-off costs, before the loop
        starts = _start_networks(seeds, start_networks)
        controllers = [
            make_controller(config, s, start, restoring=path is not None)
            for s, start, path in zip(seeds, starts, files, strict=True)
        ]
        obs, info = env.reset(seed=list(seeds))
        records.start_pose[:] = info["pose"]
        for i, path in enumerate(files):
            if path is None:
                continue
            state = resume_.load(path, config, int(seeds[i]), Robot(env, i), controllers[i])
            restore_records(records.run(i), state)
            obs[i], reward[i], wall[i], cycles[i] = (
                state.obs,
                state.reward,
                state.wall_s,
                state.cycle,
            )
            logs[i] = state.log
        if len(set(cycles)) > 1:
            raise ValueError(f"runs at cycles {cycles}: a batch steps runs at one cycle")
    except BaseException:
        env.close()
        raise
    networks = [c.network for c in controllers]
    population = None if networks[0] is None else Population(networks)  # type: ignore[arg-type]
    return Batch(config, env, controllers, population, obs, reward, records, cycles[0], wall, logs)


def step_batch(
    batch: Batch,
    reporters: Sequence[Reporter] = (),
    block: int = DEFAULT_BLOCK,
    writers: Sequence[CheckpointWriter] | None = None,
    stop: list[int] | None = None,
) -> None:
    """The closed loop of :func:`reproduce.runner.run_cycles` for every run at once, from
    ``batch.cycle`` to the end of the records: robot i driven by run i's controller, every
    cycle written into ``batch.records``, the reporters' ``on_cycle_block`` called for
    each run after every ``block`` cycles. With ``writers`` (run i's in ``writers[i]``), each
    run checkpoints as it would alone, and when ``stop`` (signal numbers appended by a
    handler) is not empty (bench code calls this with the defaults to time the loop alone)."""
    env, obs, n = batch.env, batch.obs, len(batch.controllers)
    act = _NetworkActions(batch) if batch.population is not None else _BaselineActions(batch)
    reward = batch.reward.copy()
    c, sonar = batch.records.cycle, batch.records.sonar
    rew, spd, crash = c["reward"], c["speed_mm_s"], c["crash"]
    bf, br, px, py, pyaw = c["bumper_front"], c["bumper_rear"], c["x"], c["y"], c["yaw"]
    al, ar = c["action_left"], c["action_right"]
    every, sizes = batch.records.every, batch.records.size
    networks = batch.population.members if batch.population is not None else []
    runs = [batch.records.run(i) for i in range(n)] if reporters else []
    seen = [-1] * n
    rows = [(0, 0, 0, 0, 0)] * n
    cycles, start = rew.shape[1], batch.cycle
    due = _Due(batch, writers, stop, act)
    while start < cycles:
        end = min((start // block + 1) * block, cycles)
        for t in range(start, end):
            sonar[:, :, t] = obs
            action = act(obs, reward)
            obs, reward, _, _, info = env.step(action)
            rew[:, t] = reward
            spd[:, t] = info["speed_mm_s"]
            crash[:, t] = info["crash"]
            bf[:, t] = info["bumper_front"]
            br[:, t] = info["bumper_rear"]
            pose = info["pose"]
            px[:, t], py[:, t], pyaw[:, t] = pose[:, 0], pose[:, 1], pose[:, 2]
            al[:, t], ar[:, t] = action[:, 0], action[:, 1]
            if (t + 1) % every == 0:
                k = t // every
                for i, net in enumerate(networks):
                    if net.events.total != seen[i]:
                        seen[i] = net.events.total
                        rows[i] = size_row(net)  # type: ignore[arg-type]
                sizes[0, :, k] = t + 1
                sizes[1:, :, k] = np.array(rows).T
            if due.now(t + 1):
                due.checkpoint(t + 1, obs, reward, reporters)
        for r in reporters:
            for i in range(n):
                r.on_cycle_block(runs[i], start, end)
        start = end
    for i in range(n):  # each controller's state, as a lone run leaves it
        act.write_back(i)


class _NetworkActions:
    """One cycle of the network runs' controllers as one call: coding on ``[N, ...]`` arrays,
    the population's step, decoding. The decoders' rates live in one ``[N, ...]`` array
    meanwhile; :meth:`write_back` puts run i's into its controller."""

    def __init__(self, batch: Batch) -> None:
        assert batch.population is not None
        self.controllers: list[SpikingController] = batch.controllers  # type: ignore[assignment]
        self.population = batch.population
        self.encoder, self.decoder = self.controllers[0].encoder, self.controllers[0].decoder
        n = len(self.controllers)
        self.current = torch.zeros((n, self.encoder.num_inputs), dtype=torch.float32)
        self.current_np = self.current.numpy()  # (the same memory)
        self.rates = np.stack([c.decoder.rates.numpy() for c in self.controllers])

    def __call__(self, obs: np.ndarray, reward: np.ndarray) -> np.ndarray:
        self.encoder.encode_array(obs, self.current_np)
        spikes = self.population.step(self.current, reward)
        return self.decoder.decode_rates(spikes.numpy(), self.rates)

    def write_back(self, i: int) -> None:
        """Run i's controller as its lone run holds it: its decoder's rates, its network's
        counters."""
        self.population.network(i)  # (its counters written back into its network)
        self.controllers[i].decoder.rates.copy_(torch.from_numpy(self.rates[i]))


class _BaselineActions:
    """One cycle of baseline controllers: each steps on its own run's observation and
    reward, as in its lone run, and holds its own state (a random controller's generator
    and held command, a Braitenberg controller's turn)."""

    def __init__(self, batch: Batch) -> None:
        self.controllers = batch.controllers
        self.action = np.zeros((len(self.controllers), 2), np.float32)

    def __call__(self, obs: np.ndarray, reward: np.ndarray) -> np.ndarray:
        for i, (ctl, r) in enumerate(zip(self.controllers, reward.tolist(), strict=True)):
            self.action[i] = ctl.step(obs[i], r)
        return self.action.copy()

    def write_back(self, i: int) -> None:
        """(Nothing to write: each controller stepped itself.)"""


class _Due:
    """The checkpoints of a batch's runs: when each is due, and writing them (the rules of
    :func:`reproduce.runner.run_cycles`, run by run)."""

    def __init__(
        self,
        batch: Batch,
        writers: Sequence[CheckpointWriter] | None,
        stop: list[int] | None,
        act: _NetworkActions | _BaselineActions,
    ) -> None:
        n, cycles = len(batch.controllers), batch.records.cycle["reward"].shape[1]
        self.batch, self.writers, self.act = batch, writers, act
        self.stop = stop if stop is not None else []
        self.every = writers[0].every if writers and writers[0].every > 0 else 0
        first = (batch.cycle // self.every + 1) * self.every if self.every else cycles + 1
        self.next = np.full(n, first, dtype=np.int64)
        """Run i's next periodic checkpoint is due after ``next[i]`` cycles."""
        self.soonest = first
        self.cycles = cycles
        self.anywhere = exact_in_contact(batch.config)
        self.saved = np.zeros(n, dtype=bool)
        """Runs that wrote a checkpoint since the stop signal."""
        self.stop_seen = -1
        """Cycles done when the stop signal was first seen."""

    def now(self, done: int) -> bool:
        """Whether some run's checkpoint may be due after ``done`` cycles."""
        return self.writers is not None and (bool(self.stop) or self.soonest <= done < self.cycles)

    def checkpoint(
        self, done: int, obs: np.ndarray, reward: np.ndarray, reporters: Sequence[Reporter]
    ) -> None:
        """Write the due checkpoints of the runs that may write one now (a dynamic run in
        contact waits a cycle); after a signal, stop once every run wrote one since."""
        assert self.writers is not None
        records = self.batch.records.cycle
        due = self.next <= done if done < self.cycles else np.zeros(len(self.next), bool)
        if self.stop:
            due |= ~self.saved
        safe = due
        if not self.anywhere:
            safe = due & ~(
                records["bumper_front"][:, done - 1] | records["bumper_rear"][:, done - 1]
            )
        for i in np.flatnonzero(safe).tolist():
            self._save(i, done, obs[i], float(reward[i]))
            for r in reporters:
                r.on_checkpoint(self.writers[i].path, done)
        if self.every:
            self.next[safe] = (done + self.every) // self.every * self.every
        self.next[due & ~safe] = done + 1
        self.soonest = int(self.next.min())
        if self.stop:
            self.saved |= safe
            self.stop_seen = done if self.stop_seen < 0 else self.stop_seen
            if self.saved.all() or done - self.stop_seen >= SIGNAL_GRACE_CYCLES:
                saved = {w.path: w.saved_at for w in self.writers}
                raise resume_.RunInterrupted(self.stop[0], saved)

    def _save(self, i: int, done: int, obs: np.ndarray, reward: float) -> None:
        self.act.write_back(i)
        batch = self.batch
        self.writers[i].save(Robot(batch.env, i), batch.controllers[i], done, obs, reward)  # type: ignore[index]


__all__ = [
    "BATCHED_CONTROLLERS",
    "MAX_DYNAMIC_BATCH",
    "NETWORK_CYCLE_US",
    "SPLIT_GAIN",
    "WORLD_CYCLE_US",
    "Batch",
    "BatchRecords",
    "Robot",
    "Task",
    "batch_cost",
    "batchable",
    "max_batch",
    "run_batch",
    "run_seeds",
    "split",
    "start_batch",
    "start_cycles",
    "step_batch",
    "tasks_of",
]
