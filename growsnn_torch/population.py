"""A population of networks stepped together: one batched cycle of Eqs. 2–10 for N runs.

A :class:`Population` holds N networks (:class:`~growsnn_torch.network.Network`, each with
its own tables, event log, random generator and counters) and steps them all with one
batched cycle (:mod:`growsnn_torch.cycle`), whose ~150 tensor ops per cycle do not depend
on N. Every run's table columns are views of one storage table per kind (neurons,
dendrites, axons), so that the growth and pruning rules (:mod:`growsnn_torch.growth`,
:mod:`growsnn_torch.edit`) run on one run's tables exactly as they do on a lone network,
and the cycle reads and writes all runs' rows through population-wide index tensors
(:mod:`growsnn_torch.slots`). A single ``Network.step`` is this cycle for a population of one:
one implementation of the rule.

The contract: a run's results are the same bits whether it runs alone or in any population,
at any position (``tests/test_population.py``). The per-run state that is not in the tables
(cycle counter, reward baseline, running mean reward, class-axon schedule, and the next end
of a class axon's probation, derived from the tables) is kept here in numpy arrays during
the steps and written back to the run's network whenever its rules run
or it is read (:meth:`network`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

import numpy as np
import torch
from torch import Tensor

from . import cycle
from .compile import Constants, Topology
from .config import NetworkConfig
from .events import EventLog
from .slots import DUMMY_ROW, PopulationSlots, build_slots
from .tables import AxonTable, DendriteTable, NeuronTable, Table


class Member(Protocol):
    """What a population steps: a network's tables, counters and structural rules (a
    :class:`~growsnn_torch.network.Network` is one)."""

    config: NetworkConfig
    neurons: NeuronTable
    dendrites: DendriteTable
    axons: AxonTable
    generator: torch.Generator
    events: EventLog
    cycle: int
    next_class_axon_cycle: int
    reward_baseline: float
    reward_mean: float
    population: Population | None

    @property
    def topology_is_stale(self) -> bool: ...

    def compiled_topology(self) -> Topology | None: ...

    def update_structure(self) -> None: ...

    def structural_checks(self, prune: bool, grow_rows: Sequence[int]) -> bool: ...

    def next_probation_end(self) -> int: ...


_KINDS = ("neurons", "dendrites", "axons")
_TABLES: dict[str, type[Table]] = {
    "neurons": NeuronTable,
    "dendrites": DendriteTable,
    "axons": AxonTable,
}


class Population:
    """N networks of one configuration, stepped as one batched cycle.

    Build from networks (``Population([Network.initial(config, seed=s) for s in seeds])``),
    then call :meth:`step` once per control cycle with every run's inputs and reward. A
    member's structural changes (growth, pruning, class axons, compaction) touch only its
    own rows and its own slots; the population re-packs its slots only when a run outgrows
    its capacity, and its storage only when a table outgrows its rows there.
    """

    def __init__(self, networks: Sequence[Member]) -> None:
        if not networks:
            raise ValueError("networks=[]: expected at least one network")
        config = networks[0].config
        for i, net in enumerate(networks):
            if net.config != config:
                raise ValueError(f"network {i}: its config differs from network 0's; expected one")
            if net.population is not None and len(net.population) > 1:
                raise ValueError(f"network {i} is already a run of another population")
        if len({id(n) for n in networks}) != len(networks):
            raise ValueError("networks: expected each network once")
        self.config = config
        self.constants = Constants.of(config)
        self.members: list[Member] = list(networks)
        self._configs = [m.config for m in networks]  # each run's config, found equal
        n = len(networks)
        self.cycle = np.array([m.cycle for m in networks], dtype=np.int64)
        self.next_class_axon_cycle = np.array(
            [m.next_class_axon_cycle for m in networks], dtype=np.int64
        )
        self.reward_baseline = np.array([m.reward_baseline for m in networks], dtype=np.float64)
        self.reward_mean = np.array([m.reward_mean for m in networks], dtype=np.float64)
        # the cycle of each run's next end of a class axon's probation (derived from its tables)
        self.probation_end = np.array([m.next_probation_end() for m in networks], dtype=np.int64)
        # storage: one table per kind, row 0 the dummy row; run r's rows start at starts[k][r]
        self.storage: dict[str, Table] = {}
        self.starts: dict[str, list[int]] = {k: [0] * n for k in _KINDS}
        self._views: list[dict[str, Tensor | None]] = [dict.fromkeys(_KINDS) for _ in range(n)]
        self._used: dict[str, int] = {}
        for kind in _KINDS:
            rows = 1 + sum(getattr(m, kind).capacity for m in networks)
            self._new_storage(kind, 2 * rows)
            for r in range(n):
                self._place(kind, r)
        self._written: list[Topology | None] = [None] * n
        self.repacks = 0  # slots built for all runs (the first build included)
        self.slot_writes = 0  # one run's slots rewritten after its structural change
        self._slots: PopulationSlots | None = None
        self._caps: dict[str, np.ndarray] | None = None  # the slots' capacities, kept across
        # re-packs (and storage growth, which drops the slots): none shrinks
        self._check: set[int] = set(range(n))
        self._count_down()
        for m in networks:
            m.population = self

    def __len__(self) -> int:
        return len(self.members)

    # ------------------------------------------------------------------ storage
    def _new_storage(self, kind: str, rows: int) -> None:
        table = _TABLES[kind](capacity=rows)
        table.n = rows
        self.storage[kind] = table
        self._used[kind] = 1  # row 0: DUMMY_ROW
        assert DUMMY_ROW == 0

    def _place(self, kind: str, r: int) -> None:
        """Copy run ``r``'s table ``kind`` into the next free rows of the storage and make
        its columns views of them."""
        table = getattr(self.members[r], kind)
        store = self.storage[kind]
        start, size = self._used[kind], table.capacity
        for name in table.column_dtypes():
            column = getattr(store, name)
            column[start : start + size] = getattr(table, name)
            setattr(table, name, column[start : start + size])
        self._used[kind] = start + size
        self.starts[kind][r] = start
        self._views[r][kind] = table.uid

    def _home(self, r: int) -> bool:
        """After run ``r``'s structure changed: if a table of it outgrew its rows (the
        table replaced its columns), give it new rows in the storage, growing the storage
        (and re-placing every run) when full. Returns whether run ``r``'s rows moved; a grown
        storage drops the slots (they are built again)."""
        moved = False
        net = self.members[r]
        for kind in _KINDS:
            table = getattr(net, kind)
            if table.uid is self._views[r][kind]:
                continue
            moved = True
            if self._used[kind] + table.capacity <= self.storage[kind].n:
                self._place(kind, r)  # (its old rows are left unread until the next re-pack)
                continue
            # full: a storage twice the rows of every run now, every run placed again
            rows = 1 + sum(getattr(m, kind).capacity for m in self.members)
            old_store = self.storage[kind]
            self._new_storage(kind, 2 * rows)
            for q in range(len(self.members)):
                self._place(kind, q)
            del old_store
            self._slots = None
        return moved

    # ------------------------------------------------------------------ members
    def network(self, i: int) -> Member:
        """Run ``i``'s network, its counters brought up to date (for inspection, a
        checkpoint, or a hand edit: the population checks its structure at the next step)."""
        self._sync_out(i)
        self._check.add(i)
        return self.members[i]

    def replace(self, i: int, net: Member) -> None:
        """Make ``net`` run ``i`` (resume one run from its checkpoint, say); the network it
        replaces keeps copies of its tables and leaves the population."""
        if net.config != self.config:
            raise ValueError(f"network for run {i}: its config differs from the population's")
        if any(m is net for m in self.members):
            raise ValueError(f"network for run {i} is already a run of this population")
        old = self.members[i]
        self._sync_out(i)
        for kind in _KINDS:
            table = getattr(old, kind)
            for name in table.column_dtypes():
                setattr(table, name, getattr(table, name).clone())
        old.population = None
        self.members[i] = net
        self._configs[i] = net.config
        self.cycle[i] = net.cycle
        self.next_class_axon_cycle[i] = net.next_class_axon_cycle
        self.reward_baseline[i] = net.reward_baseline
        self.reward_mean[i] = net.reward_mean
        self.probation_end[i] = net.next_probation_end()
        self._count_down()
        for kind in _KINDS:
            self._views[i][kind] = None
        self._written[i] = None
        net.population = self
        self._check.add(i)

    def mark_changed(self, i: int) -> None:
        """Run ``i``'s tables may have been edited outside a step: check its structure (and
        recompile it if its event log changed) at the start of the next step."""
        self._check.add(i)

    def _sync_out(self, r: int) -> None:
        """Write the population's per-run counters of run ``r`` to its network."""
        m = self.members[r]
        m.cycle = int(self.cycle[r])
        m.next_class_axon_cycle = int(self.next_class_axon_cycle[r])
        m.reward_baseline = float(self.reward_baseline[r])
        m.reward_mean = float(self.reward_mean[r])

    def _sync_in(self, r: int) -> None:
        m = self.members[r]
        self.next_class_axon_cycle[r] = m.next_class_axon_cycle
        if self.config.class_axon_probation_cycles > 0:
            self.probation_end[r] = m.next_probation_end()

    def _count_down(self) -> None:
        """Cycles until some run's next class axon, or the end of some class axon's probation,
        is due (a per-cycle test of one int)."""
        due = np.minimum(self.next_class_axon_cycle, self.probation_end)
        self._class_axon_in = int((due - self.cycle).min())

    # ------------------------------------------------------------------ structure
    def _update_structures(self) -> None:
        """Compile the runs whose structure changed and write them into their slots; build
        new slots when a run does not fit its own (or there are none yet)."""
        rebuild = self._slots is None
        for r in sorted(self._check):
            net = self.members[r]
            if net.config is not self._configs[r]:  # (an equal config is compared once)
                if net.config != self.config:
                    raise ValueError(f"run {r}: its config was replaced; expected the population's")
                self._configs[r] = net.config
            first = self.cycle[r] == 0
            if not (first or net.topology_is_stale or self._written[r] is None):
                if (
                    net.compiled_topology() is self._written[r]
                    and net.neurons.uid is (self._views[r]["neurons"])
                ):
                    continue  # (unchanged: the common case of a lone network's step)
            self._sync_out(r)
            if first or net.topology_is_stale:
                net.update_structure()
                if self.config.class_axon_probation_cycles > 0:  # (a hand edit, say)
                    self.probation_end[r] = net.next_probation_end()
                    self._count_down()
            moved = self._home(r)
            rebuild = rebuild or self._slots is None
            topo = net.compiled_topology()
            if rebuild or (topo is self._written[r] and not moved):
                continue
            if not self._slots.fits(r, topo):
                rebuild = True
                continue
            self._write(r, topo)
        self._check.clear()
        if rebuild:
            topologies = [m.compiled_topology() for m in self.members]
            self._slots = build_slots(
                topologies,
                [self._starts_of(r) for r in range(len(self))],
                [m.neurons.capacity for m in self.members],
                self.config,
                self.constants,
                self.storage["neurons"],
                self.storage["dendrites"],
                self.storage["axons"],
                self._caps,
            )
            self._caps = self._slots.caps
            self._written = topologies
            self.repacks += 1

    def _starts_of(self, r: int) -> tuple[int, int, int]:
        return (self.starts["neurons"][r], self.starts["dendrites"][r], self.starts["axons"][r])

    def _write(self, r: int, topo: Topology) -> None:
        self._slots.write(
            r, topo, self._starts_of(r), self.members[r].neurons.capacity, self.storage["neurons"]
        )
        self._written[r] = topo
        self.slot_writes += 1

    def _structural_checks(self) -> None:
        """The per-cycle tests that trigger the rare structural changes of Sect. 5, for every
        run at once; the rules run, in Python, only for runs where one is due."""
        s = self._slots
        weak_runs: set[int] = set()
        grow_rows: dict[int, list[int]] = {}
        if np.count_nonzero(s.due_array):
            weak_runs, grow_rows = s.runs_due()
        class_due: list[int] = []
        if self._class_axon_in <= 0:  # (the cycles until the next class axon of any run)
            due = np.minimum(self.next_class_axon_cycle, self.probation_end)
            class_due = np.flatnonzero(self.cycle >= due).tolist()
        if not (weak_runs or grow_rows or class_due):
            return
        for r in sorted(weak_runs | grow_rows.keys() | set(class_due)):
            self._sync_out(r)
            if self.members[r].structural_checks(r in weak_runs, grow_rows.get(r, ())):
                self._check.add(r)  # compiled at the start of the next cycle
            self._sync_in(r)
        self._count_down()

    # ------------------------------------------------------------------ one cycle
    def step(self, input_current: Tensor, reward: np.ndarray | Sequence[float]) -> Tensor:
        """One control cycle of every run: propagate spikes (Eqs. 2–5), learn from each run's
        global reward in [-1, 1] (Eqs. 6–10), grow or prune (Sect. 5).

        ``input_current``: ``[N, n_inputs]`` float32, run ``i``'s inputs in row ``i``;
        ``reward``: ``[N]``. Returns the output neurons' spikes ``[N, n_outputs]`` (0/1
        floats), a buffer valid until the next step.
        """
        n, c = len(self), self.config
        if input_current.shape != (n, c.n_inputs):
            raise ValueError(
                f"input_current has shape {tuple(input_current.shape)}; "
                f"expected ({n}, {c.n_inputs})"
            )
        rewards = np.asarray(reward, dtype=np.float64)
        if rewards.shape != (n,):
            raise ValueError(f"reward has shape {rewards.shape}; expected ({n},)")
        if not np.maximum.reduce(np.abs(rewards)) <= 1.0:  # (False for a NaN)
            bad = int(np.flatnonzero(~((rewards >= -1.0) & (rewards <= 1.0)))[0])
            raise ValueError(f"reward[{bad}]={float(rewards[bad])!r}: expected a value in [-1, 1]")
        current = input_current
        if current.dtype != torch.float32:
            current = current.to(torch.float32)
        values = current.numpy()  # (numpy: a fraction of a torch test's cost)
        # A NaN or ±inf makes the sum non-finite; float32 values summed as doubles cannot
        # overflow.
        if not math.isfinite(np.add.reduce(values, axis=None, dtype=np.float64)):
            bad = int(np.flatnonzero(~np.isfinite(values).all(axis=1))[0])
            raise ValueError(
                f"input_current[{bad}] {current[bad].tolist()}: expected finite values"
            )
        return self.step_validated(current.reshape(-1), rewards)

    def step_validated(self, input_current: Tensor, reward: np.ndarray) -> Tensor:
        """:meth:`step` for arguments the caller has validated: ``input_current`` finite
        float32 ``[N · n_inputs]`` (run by run), ``reward`` float64 ``[N]`` in [-1, 1]."""
        c, rewards = self.config, reward
        self._update_structures()  # (may give the storage new tables)
        storage = self.storage
        nt, dt, at = storage["neurons"], storage["dendrites"], storage["axons"]
        s = self._slots
        with torch.inference_mode():
            if c.neuron_noise_std > 0.0:
                s.noise_rows.zero_()
                for r, m in enumerate(self.members):
                    start, count = self.starts["neurons"][r], m.neurons.n
                    drawn = torch.randn(count, generator=m.generator)
                    s.noise_rows[start : start + count] = drawn
                s.noise_rows.mul_(c.neuron_noise_std)
            cycle.propagate(s, nt, dt, at, input_current, c)
            learning, self.reward_baseline = cycle.baseline_corrected_reward(
                c, rewards, self.reward_baseline
            )
            # (through numpy views: float64 → float32 rounds to nearest, as torch's copy)
            s.learning_reward_np[:] = learning
            if c.reward_baseline_decay > 0.0 and not c.baseline_for_growth:
                s.growth_reward_run_np[:] = rewards
            punished = learning <= c.punishment_level if c.punishment_trace_decay > 0.0 else None
            cycle.learn(s, nt, dt, at, c, punished)
            if c.class_axons_where_punished:
                d = c.class_axon_reward_decay  # (d · mean + (1 − d) · reward, in place)
                np.multiply(self.reward_mean, d, out=self.reward_mean)
                self.reward_mean += (1.0 - d) * rewards
            self._structural_checks()
            self.cycle += 1
            self._class_axon_in -= 1
        return s.output_spikes


__all__ = ["Member", "Population"]
