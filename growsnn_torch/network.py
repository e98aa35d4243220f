"""The constructive spiking network: its tables, one control cycle, and when to grow.

State lives in three :mod:`growsnn_torch.tables` (neurons, dendrites, axons). A control
cycle is :mod:`growsnn_torch.cycle`'s batched tensor ops for a population of one
(:class:`~growsnn_torch.population.Population`), over a
:class:`~growsnn_torch.compile.Topology` compiled from the tables; growth and pruning
(:mod:`growsnn_torch.growth`, making the row edits of :mod:`growsnn_torch.edit`) are rare
events, the only code that walks rows in Python. :class:`Network` owns the state and
decides when: the topology is recompiled exactly when the event log changed since the
last compile (every structural change is an event).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor

from . import edit, growth
from .compile import Topology, compile_topology
from .config import NetworkConfig
from .events import EventLog
from .population import Population
from .tables import HIDDEN, INPUT, OUTPUT, AxonTable, DendriteTable, NeuronTable

#: The :class:`NetworkConfig` keys a network's structure is built on: a network keeps them
#: for life (:meth:`Network.reconfigure`).
STRUCTURE_KEYS = ("n_inputs", "n_outputs", "output_pairs")


@dataclass
class NetworkSummary:
    """Topology counts as in Table 1 of the paper, with inhibition split by kind."""

    neurons: int
    hidden_neurons: int
    layers: int
    excitatory_axons: int
    excitatory_dendrites: int
    inhibitory_axons: int
    local_inhibitory_axons: int
    learned_inhibitory_axons: int


@dataclass
class Network:
    """The network of Sections 3–5 of the paper, starting as the initial network of Sect. 6.

    Build with :meth:`Network.initial`; drive with :meth:`step` once per control cycle.

    The compiled topology is stale when ``events.total`` differs from what it was at the
    last compile. A structural change found in a cycle's checks is prepared at once
    (inputless neurons connected, tables compacted if worth it) and compiled at the start
    of the next cycle, so that a growth and its recompile land in two control cycles.
    """

    config: NetworkConfig
    neurons: NeuronTable
    dendrites: DendriteTable
    axons: AxonTable
    generator: torch.Generator
    cycle: int = 0
    events: EventLog = field(default_factory=EventLog)
    next_class_axon_cycle: int = 0
    ceiling_logged: bool = False
    reward_baseline: float = 0.0
    reward_mean: float = 0.0  # running mean reward (EMA) of config.class_axons_where_punished
    population: Population | None = field(default=None, repr=False, compare=False)
    """The population whose storage holds this network's tables: its own population of one
    once it has stepped alone, or the population it is a run of."""
    _topology: Topology | None = None
    _compiled_at_event: int = -1  # events.total when _topology was compiled
    _prepared_at_event: int = -1  # events.total when _prepare_structure ran, until compiled

    # ------------------------------------------------------------------ building
    @classmethod
    def initial(cls, config: NetworkConfig | None = None, seed: int = 0) -> Network:
        """Sect. 6: inputs in layer 0, outputs in layer 1, no excitatory connection, and local
        inhibition between the two outputs of each motor (``config.output_pairs``)."""
        config = config or NetworkConfig()
        gen = torch.Generator().manual_seed(int(seed))
        net = cls(
            config,
            NeuronTable(),
            DendriteTable(),
            AxonTable(),
            gen,
            events=EventLog(config.max_events),
        )
        for kind, count, positions in (
            (INPUT, config.n_inputs, config.input_positions),
            (OUTPUT, config.n_outputs, config.output_positions),
        ):
            for k in range(count):
                position = _position(positions, k, count)
                edit.add_neuron(net, layer=int(kind == OUTPUT), kind=kind, position=position)
        if config.local_inhibition:
            for a, b in config.output_pairs:
                for src, dst in ((a, b), (b, a)):
                    edit.add_inhibitory_axon(
                        net,
                        config.n_inputs + src,
                        config.n_inputs + dst,
                        local=True,
                        reason="initial_local_inhibition",
                    )
        net.next_class_axon_cycle = net._draw_next_class_axon()
        return net

    @property
    def input_rows(self) -> slice:
        """Input neurons are always rows ``[0, n_inputs)`` (they are never removed)."""
        return slice(0, self.config.n_inputs)

    @property
    def output_rows(self) -> slice:
        """Output neurons are always the rows right after the inputs."""
        n_in = self.config.n_inputs
        return slice(n_in, n_in + self.config.n_outputs)

    def add_class(self, owner: int, sources: Sequence[int], weight: float = 1.0) -> int:
        """Wire by hand: a new dendrite (one class, Eqs. 2–3) on neuron row ``owner`` with one
        excitatory axon of ``weight`` from each row in ``sources``; returns the dendrite row.

        For hand-wired networks (a baseline with the paper's neurons but no growth, or a start
        for learning); the grown network never needs it. The owner's dendrite weights are
        renormalised to sum to 1 (Sect. 3). Sources must be live neurons of earlier layers.
        """
        nt = self.neurons
        alive, layer, kind = nt.view("alive"), nt.view("layer"), nt.view("kind")
        if not (0 <= owner < nt.n and alive[owner]) or kind[owner] == INPUT:
            raise ValueError(f"owner={owner}: expected the row of a live non-input neuron")
        if not sources:
            raise ValueError("sources=[]: expected at least one presynaptic neuron row")
        for s in sources:
            if not (0 <= s < nt.n and alive[s] and layer[s] < layer[owner]):
                raise ValueError(
                    f"source {s}: expected a live neuron row in a layer before {owner}'s"
                )
        if len(set(sources)) != len(sources):
            raise ValueError(f"sources={list(sources)}: expected each row once")
        if not 0.0 <= weight <= 1.0:
            raise ValueError(f"weight={weight!r}: expected a value in [0, 1]")
        den = edit.add_dendrite(self, owner, 1.0, "hand_wired")
        for s in sources:
            edit.add_excitatory_axon(self, int(s), den, float(weight), "hand_wired")
        edit.renormalise(self, owner)
        return den

    def reconfigure(self, config: NetworkConfig) -> None:
        """Run on under ``config`` from the next cycle: a network grown under one
        configuration continued under another (say with every adaptation off).

        The keys that define the structure (:data:`STRUCTURE_KEYS`: how many inputs and
        outputs, which outputs are paired) must be the same. Tables, counters, traces, the
        random generator and the event log are kept. When ``class_axon_rate`` changes, the
        cycle of the next occasional class axon (Sect. 5) is drawn again at the new rate (at
        rate 0: never, and no random number drawn), so that the old schedule adds no class
        axon the new rate would not; under an equal config nothing changes at all."""
        if self.population is not None and len(self.population) > 1:
            raise ValueError("this network is a run of a population: reconfigure it alone")
        for key in STRUCTURE_KEYS:
            old, new = getattr(self.config, key), getattr(config, key)
            if old != new:
                raise ValueError(
                    f"config.{key}={new!r}: the network was built with {key}={old!r}; "
                    "expected the same"
                )
        if config == self.config:
            return
        rate_changed = config.class_axon_rate != self.config.class_axon_rate
        self.config = config
        if rate_changed:
            self.next_class_axon_cycle = self.cycle + self._draw_next_class_axon()

    # ------------------------------------------------------------------ one cycle
    def step(self, input_current: Tensor, reward: float) -> Tensor:
        """One control cycle: propagate spikes (Eqs. 2–5), then learn from the global
        ``reward`` in [-1, 1] (Eqs. 6–10) and grow or prune (Sect. 5).

        ``input_current`` (shape ``[n_inputs]``) drives the input neurons through Eq. 5.
        Returns the output neurons' spikes (0/1 floats) as a view valid until the next step.
        The cycle is the batched cycle of :class:`~growsnn_torch.population.Population`,
        for a population of one.
        """
        if input_current.shape != (self.config.n_inputs,):
            raise ValueError(
                f"input_current has shape {tuple(input_current.shape)}; "
                f"expected ({self.config.n_inputs},)"
            )
        if not -1.0 <= reward <= 1.0:
            raise ValueError(f"reward={reward!r}: expected a value in [-1, 1]")
        current = input_current
        if current.dtype != torch.float32:  # (.to returns the tensor itself, after a dispatch)
            current = current.to(torch.float32)
        # A NaN or ±inf makes the sum non-finite; float32 values summed as Python floats
        # (doubles) cannot overflow. For the robot's dozen inputs tolist + sum costs ~0.6 µs,
        # a torch reduction and its float() ~2.7 µs.
        if not math.isfinite(sum(current.tolist())):
            # a NaN would stay in the input's potential forever (and fail check_invariants)
            raise ValueError(f"input_current {current.tolist()}: expected finite values")
        pop = self.population
        if pop is None or pop.config is not self.config:
            pop = Population([self])  # (a replaced config: its constants, compiled anew)
        elif len(pop) != 1:
            raise ValueError(
                f"this network is a run of a population of {len(pop)}: step the population"
            )
        pop.mark_changed(0)  # (hand edits between steps record events: checked each step)
        spikes = pop.step_validated(current, np.array((float(reward),)))
        pop.network(0)  # its counters, written back
        return spikes[0]

    def topology(self) -> Topology:
        """The compiled topology of the tables, compiled now if it is stale (for inspection
        and references; :meth:`step` keeps it current itself)."""
        if self.topology_is_stale:
            self._topology = self._compile()
            self._prepared_at_event = -1  # (as in update_structure)
        return self._topology

    def compiled_topology(self) -> Topology | None:
        """The topology as last compiled (``None`` before the first compile), stale or not."""
        return self._topology

    @property
    def topology_is_stale(self) -> bool:
        """Whether the tables changed structurally since the last compile (an event since)."""
        return self._topology is None or self._compiled_at_event != self.events.total

    def _compile(self) -> Topology:
        topo = compile_topology(self.neurons, self.dendrites, self.axons, self.config)
        self._compiled_at_event = self.events.total
        return topo

    # ------------------------------------------------------------------ structure
    def structural_checks(self, prune: bool, grow_rows: Sequence[int]) -> bool:
        """The rare structural changes of Sect. 5 that a cycle's tests found due: pruning
        (``prune``: a synapse fell below its threshold), growth from the reward potential of
        each of ``grow_rows`` (|R_j| reached θ_R), and the next occasional class axon when
        its cycle has come. Returns whether the structure changed; the change is then
        prepared at once and compiled at the start of the next cycle, so that a growth and
        its recompile land in two control cycles (the same work and results, a shorter
        slowest cycle: bench/RESULTS.md). An evaluation that stored nothing (it only reset
        R_j) records no event and leaves the topology current. With
        ``class_axon_probation_cycles``, the class axons whose probation is over are judged
        after the prune (:func:`growth.end_probation`)."""
        events = self.events.total
        if prune:
            growth.prune(self)
        if self.config.class_axon_probation_cycles > 0:
            growth.end_probation(self)
        for row in grow_rows:
            growth.grow_from_reward_potential(self, row)
        if self.cycle >= self.next_class_axon_cycle:
            growth.add_class_axon(self)
            self.next_class_axon_cycle = self.cycle + self._draw_next_class_axon()
        if self.events.total == events:
            return False
        self._prepare_structure()
        return True

    def _prepare_structure(self) -> None:
        """After a change: connect neurons without input, compact if worth it; the topology
        is left to be compiled."""
        growth.connect_inputless(self)
        edit.compact(self)
        self._prepared_at_event = self.events.total

    def update_structure(self) -> None:
        """After a change: :meth:`_prepare_structure` (unless the cycle before ran it after
        the last structural change: every change is an event), then recompile."""
        if self._prepared_at_event != self.events.total:
            self._prepare_structure()
        self._topology = self._compile()
        self._prepared_at_event = -1  # (a later invalidation prepares again)

    def next_probation_end(self) -> int:
        """The cycle at which the next class axon's probation ends (a far cycle when none is
        on probation; ``class_axon_probation_cycles``). Derived from the tables."""
        if self.config.class_axon_probation_cycles <= 0:
            return growth.NEVER
        return growth.probation_end(self)

    def _draw_next_class_axon(self) -> int:
        """Cycles until the next occasional class axon (geometric, from the seeded generator)."""
        p = self.config.class_axon_rate
        if p <= 0.0:
            return 2**62
        if p >= 1.0:
            return 1
        u = float(torch.rand((), generator=self.generator))
        # a tiny rate makes the ratio overflow: cap at "never" like p = 0
        return 1 + int(min(math.log(max(u, 1e-300)) / math.log1p(-p), 2.0**62))

    # ------------------------------------------------------------------ inspection
    def summary(self) -> NetworkSummary:
        """Counts of live neurons and connections (Table 1's topology rows)."""
        nt, dt, at = self.neurons, self.dendrites, self.axons
        alive_n = nt.alive[: nt.n]
        alive_a = at.alive[: at.n]
        inh = at.inhibitory[: at.n] & alive_a
        local = inh & at.local[: at.n]
        return NetworkSummary(
            neurons=int(alive_n.sum()),
            hidden_neurons=int((alive_n & (nt.kind[: nt.n] == HIDDEN)).sum()),
            layers=int(torch.unique(nt.layer[: nt.n][alive_n]).numel()),
            excitatory_axons=int((alive_a & ~at.inhibitory[: at.n]).sum()),
            excitatory_dendrites=int(dt.alive[: dt.n].sum()),
            inhibitory_axons=int(inh.sum()),
            local_inhibitory_axons=int(local.sum()),
            learned_inhibitory_axons=int((inh & ~local).sum()),
        )

    def output_spikes(self) -> Tensor:
        return self.neurons.spike[self.output_rows]


def warm_up(config: NetworkConfig | None = None) -> None:
    """Pay torch's one-off initialisations before a timed or real-time loop.

    Runs a throwaway network of ``config`` through a few cycles, a growth and a pruning:
    torch initialises each operation on its first call (several ms in all), which would
    otherwise land in the first control cycles of the real network. It has its own
    generator and touches no other state, so results never depend on whether it ran.
    """
    config = config or NetworkConfig()
    net = Network.initial(config, seed=0)
    current = torch.full((config.n_inputs,), 0.6)
    for _ in range(3):
        net.step(current, 0.5)
    net.neurons.reward_potential[net.output_rows] = 1e30  # every output evaluates (growth)
    net.step(current, 0.5)
    net.axons.weight[: net.axons.n] = 0.0  # every learned axon is weak (pruning)
    net.step(current, -0.5)


def _position(positions: tuple[float, ...] | None, k: int, count: int) -> float:
    """Relative position of neuron k of `count` in its layer: the configured one, else evenly
    spread over [0, 1] in index order."""
    if positions is not None:
        return positions[k]
    return 0.5 if count == 1 else k / (count - 1)


__all__ = [
    "HIDDEN",
    "INPUT",
    "OUTPUT",
    "Network",
    "NetworkSummary",
    "STRUCTURE_KEYS",
    "Topology",
    "warm_up",
]
