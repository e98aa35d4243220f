"""Several runs of one config stepped together: :func:`run_batch` (config, seeds) → results.

The runs of one :class:`~reproduce.config.ExperimentConfig` that differ only in their seed
share one :class:`sim.PeoplebotWanderVectorEnv` (one robot per run) and one
:class:`growsnn_torch.Population` (one network per run), so that each cycle's tensor ops and
the kinematic world's ray test are paid once for all of them. Coding runs on ``[N, ...]``
arrays with the elementwise float32 operations of the single controller.

The contract: each run's :class:`~reproduce.runner.RunResult` (records, Table 1 values, final
network, event log) is the one :func:`reproduce.runner.run_one` gives for that (config, seed)
alone, whatever the batch and the run's position in it (``tests/test_batch.py``): the robots of
a vector env are their solo envs, a run in a population is that network alone, every run draws
its random numbers from its own generators (its network's torch generator, its robot's numpy
generator), and nothing in a run draws from the global generators that
:func:`~reproduce.runner.seed_everything` seeds (which is why seeding them once per batch,
with the first seed, is enough).

Only the network controllers are batched (:data:`BATCHED_CONTROLLERS`); a batch of another
controller runs its seeds one after another with :func:`~reproduce.runner.run_one`. A batch
writes no checkpoint: an interrupted batch runs again from the start (``--resume`` runs one at
a time, reproduce/executors.py).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from growsnn_torch import Network, Population, SpikingController, warm_up
from growsnn_torch import checkpoint as net_ckpt
from sim import PeoplebotWanderVectorEnv

from .config import NUM_SONARS, ExperimentConfig
from .runner import (
    CYCLE_COLUMNS,
    SIZE_COLUMNS,
    RunRecords,
    RunResult,
    make_controller,
    run_one,
    seed_everything,
    size_row,
    table1_values,
)

#: Controllers whose runs :func:`run_batch` steps together (the others run one at a time).
BATCHED_CONTROLLERS = ("growsnn", "handwired", "handwired_learning")


#: The most runs of a dynamic-physics config in one batch: each robot of a dynamic world is a
#: pybullet client of its own that holds the whole world (~36 MB for the office), so a batch
#: of 8 keeps a worker near 500 MB; kinematic robots share one static world (a batch of 50
#: adds ~60 MB).
MAX_DYNAMIC_BATCH = 8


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


def run_batch(
    config: ExperimentConfig,
    seeds: Sequence[int],
    start_networks: Sequence[Network] | None = None,
) -> list[RunResult]:
    """The runs (config, seed) for every seed of ``seeds``, stepped together; results in the
    order of ``seeds``, each identical to ``run_one(config, seed)`` (with
    ``start_network=start_networks[i]`` for a config that continues another run's networks,
    ``config.continues``). ``wall_s`` is the whole batch's time (all its runs end together)."""
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds=[]: expected at least one seed")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds={seeds}: expected each seed once")
    starts = _start_networks(seeds, start_networks)
    if not batchable(config):
        return [run_one(config, s, start_network=n) for s, n in zip(seeds, starts, strict=True)]
    seed_everything(seeds[0])
    t0 = time.perf_counter()
    batch = start_batch(config, seeds, start_networks)
    try:
        step_batch(batch)
    finally:
        batch.env.close()
    wall_s = time.perf_counter() - t0
    population = batch.population
    results = []
    for i, seed in enumerate(seeds):
        # a network of its own (tables no longer views of the batch's storage), the same bytes
        network = net_ckpt.from_bytes(net_ckpt.to_bytes(population.network(i)))
        records = batch.records.run(i)
        results.append(
            RunResult(
                config=config,
                seed=seed,
                records=records,
                table1=table1_values(records, network),
                network=network,
                events=network.events.to_records(),
                wall_s=wall_s,
            )
        )
    return results


def _start_networks(
    seeds: Sequence[int], start_networks: Sequence[Network] | None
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
        records = RunRecords(
            cycle={k: cycle[k] for k in CYCLE_COLUMNS},
            size={k: self.size[j, i] for j, k in enumerate(SIZE_COLUMNS)},
            start_pose=self.start_pose[i].copy(),
        )
        return records


@dataclass
class Batch:
    """Runs of one config ready to step together (:func:`start_batch`)."""

    env: PeoplebotWanderVectorEnv
    """Robot i is run i's."""
    controllers: list[SpikingController]
    """Run i's coding and network (its network is run i of :attr:`population`)."""
    population: Population
    obs: np.ndarray
    """``[N, sonars]``: the observations of the first cycle (after ``reset``)."""
    records: BatchRecords


def start_batch(
    config: ExperimentConfig,
    seeds: Sequence[int],
    start_networks: Sequence[Network] | None = None,
) -> Batch:
    """The env reset with ``seeds`` (robot i with seeds[i], as ``run_one`` resets its env),
    the controllers made as ``run_one`` makes them (run i from ``start_networks[i]`` when
    the config continues other runs), their networks in one population."""
    if not batchable(config):
        raise ValueError(
            f"controller={config.controller!r}: expected one of {BATCHED_CONTROLLERS} in a batch"
        )
    env = PeoplebotWanderVectorEnv.of(config.env, len(seeds))
    try:
        warm_up(config.network)  # torch's one-off costs, before the loop
        starts = _start_networks(seeds, start_networks)
        controllers = [make_controller(config, s, n) for s, n in zip(seeds, starts, strict=True)]
        obs, info = env.reset(seed=list(seeds))
    except BaseException:
        env.close()
        raise
    records = BatchRecords(len(seeds), config.cycles, config.record_every)
    records.start_pose[:] = info["pose"]
    population = Population([c.network for c in controllers])  # type: ignore[union-attr]
    return Batch(env, controllers, population, obs, records)  # type: ignore[arg-type]


def step_batch(batch: Batch) -> None:
    """The closed loop of :func:`reproduce.runner.run_cycles` for every run at once, from
    cycle 0 to the end of the records: robot i driven by run i's coding and network, every
    cycle written into ``batch.records`` (bench code calls this to time the loop alone)."""
    env, controllers, population, obs = batch.env, batch.controllers, batch.population, batch.obs
    n = len(controllers)
    encoder, decoder = controllers[0].encoder, controllers[0].decoder
    current = torch.zeros((n, encoder.num_inputs), dtype=torch.float32)
    current_np = current.numpy()  # (the same memory)
    rates = np.stack([c.decoder.rates.numpy() for c in controllers])
    reward = np.zeros(n)
    c, sonar = batch.records.cycle, batch.records.sonar
    rew, spd, crash = c["reward"], c["speed_mm_s"], c["crash"]
    bf, br, px, py, pyaw = c["bumper_front"], c["bumper_rear"], c["x"], c["y"], c["yaw"]
    al, ar = c["action_left"], c["action_right"]
    every, sizes = batch.records.every, batch.records.size
    networks = population.members
    seen = [-1] * n
    rows = [(0, 0, 0, 0, 0)] * n
    for t in range(rew.shape[1]):
        sonar[:, :, t] = obs
        encoder.encode_array(obs, current_np)
        spikes = population.step(current, reward)
        action = decoder.decode_rates(spikes.numpy(), rates)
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
    for i, ctl in enumerate(controllers):  # the decoders' state, as a lone run leaves it
        ctl.decoder.rates.copy_(torch.from_numpy(rates[i]))


__all__ = [
    "BATCHED_CONTROLLERS",
    "MAX_DYNAMIC_BATCH",
    "Batch",
    "BatchRecords",
    "batchable",
    "max_batch",
    "run_batch",
    "split",
    "start_batch",
    "step_batch",
]
