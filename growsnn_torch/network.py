"""The constructive spiking network: tensor tables, one control cycle, learning and growth.

State lives in three :mod:`growsnn_torch.tables` (neurons, dendrites, axons). A compiled
:class:`Topology` of index tensors (rebuilt only when the structure changes) lets one cycle
run as batched tensor ops, layer by layer in feed-forward order, so that a spike at an input
can reach an output in the same cycle. Growth and pruning are rare events; they are the only
code that walks individual rows in Python.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from torch import Tensor

from . import dynamics as eq
from . import growth
from .config import NetworkConfig
from .events import EventLog
from .tables import HIDDEN, INPUT, OUTPUT, AxonTable, DendriteTable, NeuronTable

_COMPACT_MIN_ROWS = 64


@dataclass
class LayerIndex:
    """Index tensors of one non-input layer for the forward pass (Eqs. 2–5)."""

    neurons: Tensor  # neuron rows of this layer
    exc_axons: Tensor  # rows of excitatory axons into this layer's dendrites
    exc_source: Tensor  # their presynaptic neuron rows
    exc_dendrite_local: Tensor  # their target dendrite, as index into `dendrites`
    dendrites: Tensor  # dendrite rows of this layer's neurons
    dendrite_owner_local: Tensor  # their owner, as index into `neurons`
    inh_axons: Tensor  # rows of inhibitory axons onto this layer's neurons
    inh_source: Tensor
    inh_target_local: Tensor  # their target, as index into `neurons`


@dataclass
class RewardEdges:
    """Unique (presynaptic, postsynaptic) neuron pairs whose source lies in one layer (Eq. 6)."""

    sources: Tensor  # distinct source rows in this layer
    edge_source_local: Tensor  # per edge: index into `sources`
    edge_post: Tensor  # per edge: postsynaptic neuron row
    edge_sign: Tensor  # +1 excitatory, -1 inhibitory


@dataclass
class Topology:
    """Everything one cycle needs, compiled from the tables after each structural change."""

    layers: list[LayerIndex]
    reward_layers: list[RewardEdges]  # from the layer before the outputs back to the inputs
    exc_axons: Tensor
    exc_source: Tensor
    exc_post: Tensor
    learned_inh_axons: Tensor
    learned_inh_source: Tensor
    learned_inh_post: Tensor
    dendrites: Tensor
    dendrite_owner: Tensor
    non_input_neurons: Tensor
    reward_gain: Tensor  # ρ_i / global reward for every neuron row (Eq. 6 is linear)
    owner_count: int  # neuron rows spanned (for normalisation buffers)
    dendrite_equal_share: Tensor  # 1 / dendrites of the owner, per dendrite (Eq. 8 fallback)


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
    _topology: Topology | None = None
    _prune_due: bool = False
    _growth_due: Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.bool))

    # ------------------------------------------------------------------ building
    @classmethod
    def initial(cls, config: NetworkConfig | None = None, seed: int = 0) -> Network:
        """Sect. 6: inputs in layer 0, outputs in layer 1, no excitatory connection, and local
        inhibition between the two outputs of each motor (``config.output_pairs``)."""
        config = config or NetworkConfig()
        gen = torch.Generator().manual_seed(int(seed))
        net = cls(config, NeuronTable(), DendriteTable(), AxonTable(), gen)
        for k in range(config.n_inputs):
            net.neurons.add(
                layer=0,
                kind=INPUT,
                threshold=config.input_threshold,
                decay=config.input_decay,
                position=_spread(k, config.n_inputs),
                born=0,
            )
        for k in range(config.n_outputs):
            net.neurons.add(
                layer=1,
                kind=OUTPUT,
                threshold=config.neuron_threshold,
                decay=config.potential_decay,
                position=_spread(k, config.n_outputs),
                born=0,
            )
        if config.local_inhibition:
            for a, b in config.output_pairs:
                for src, dst in ((a, b), (b, a)):
                    net._add_inhibitory(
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

    # ------------------------------------------------------------------ one cycle
    def step(self, input_current: Tensor, reward: float) -> Tensor:
        """One control cycle: propagate spikes (Eqs. 2–5), then learn from the global
        ``reward`` in [-1, 1] (Eqs. 6–10) and grow or prune (Sect. 5).

        ``input_current`` (shape ``[n_inputs]``) drives the input neurons through Eq. 5.
        Returns the output neurons' spikes (0/1 floats) as a view valid until the next step.
        """
        if input_current.shape != (self.config.n_inputs,):
            raise ValueError(
                f"input_current has shape {tuple(input_current.shape)}; "
                f"expected ({self.config.n_inputs},)"
            )
        if not -1.0 <= reward <= 1.0:
            raise ValueError(f"reward={reward!r}: expected a value in [-1, 1]")
        current = input_current.to(torch.float32)
        if not bool(torch.isfinite(current).all()):
            # a NaN would stay in the input's potential forever (and fail check_invariants)
            raise ValueError(f"input_current {current.tolist()}: expected finite values")
        with torch.inference_mode():
            if self.cycle == 0 or self._topology is None:
                self._structural_update()
            self._propagate(current)
            self._learn(float(reward))
            self._structural_checks()
            self.cycle += 1
        return self.neurons.spike[self.output_rows]

    def _topo(self) -> Topology:
        if self._topology is None:
            self._topology = self._compile()
        return self._topology

    def _propagate(self, input_current: Tensor) -> None:
        c = self.config
        nt, dt, at = self.neurons, self.dendrites, self.axons
        spike, potential = nt.spike, nt.potential
        ins = self.input_rows
        potential[ins], spike[ins] = eq.integrate_and_fire_input(
            potential[ins], input_current, nt.decay[ins], nt.threshold[ins]
        )
        noise = None
        if c.neuron_noise_std > 0.0:
            noise = torch.randn(nt.n, generator=self.generator).mul_(c.neuron_noise_std)
        for li in self._topo().layers:
            i_d = eq.dendrite_input(
                spike[li.exc_source],
                at.weight[li.exc_axons],
                li.exc_dendrite_local,
                li.dendrites.numel(),
            )
            o_d = eq.dendrite_output(i_d, c.dendrite_threshold, c.dendrite_steepness)
            dt.output[li.dendrites] = o_d
            i_j = eq.neuron_input(
                o_d,
                dt.weight[li.dendrites],
                li.dendrite_owner_local,
                spike[li.inh_source],
                at.weight[li.inh_axons],
                li.inh_target_local,
                li.neurons.numel(),
            )
            if noise is not None:
                i_j += noise[li.neurons]
            p, s = eq.integrate_and_fire(
                potential[li.neurons], i_j, nt.decay[li.neurons], nt.threshold[li.neurons]
            )
            potential[li.neurons] = p
            spike[li.neurons] = s
        n, d = nt.n, dt.n
        nt.activity[:n] = eq.trace(nt.activity[:n], spike[:n], c.activity_decay)
        dt.activity[:d] = eq.trace(dt.activity[:d], dt.output[:d], c.activity_decay)

    def _learn(self, reward: float) -> None:
        c = self.config
        nt, dt, at = self.neurons, self.dendrites, self.axons
        topo = self._topo()
        learning_reward = reward
        if c.reward_baseline_decay > 0.0:
            learning_reward = min(1.0, max(-1.0, reward - self.reward_baseline))
            d = c.reward_baseline_decay
            self.reward_baseline = d * self.reward_baseline + (1.0 - d) * reward
        # Eq. 6 is linear in the global reward: ρ = gain · reward, gain compiled once.
        rho = nt.reward
        torch.mul(topo.reward_gain, learning_reward, out=rho[: nt.n])
        growth_reward = (
            reward
            if c.reward_baseline_decay > 0.0 and not c.baseline_for_growth
            else learning_reward
        )
        act = nt.activity
        phi_pre = eq.presynaptic_activity(act[: nt.n], c.activity_pivot)
        # Eq. 7: excitatory axons.
        post = topo.exc_post
        w = at.weight[topo.exc_axons] + eq.excitatory_axon_change(
            c.eta_a, rho[post], phi_pre[topo.exc_source], act[post]
        )
        at.weight[topo.exc_axons] = w.clamp_(0.0, 1.0)
        weak = (w < c.prune_threshold).any()
        # Eq. 9: learned inhibitory axons (local inhibition stays fixed).
        post = topo.learned_inh_post
        w = at.weight[topo.learned_inh_axons] + eq.inhibitory_axon_change(
            c.eta_a, rho[post], phi_pre[topo.learned_inh_source], act[post]
        )
        at.weight[topo.learned_inh_axons] = w.clamp_(0.0, 1.0)
        weak = weak | (w < c.prune_threshold).any()
        # Eq. 8: dendrite weights, then renormalised per neuron.
        owner = topo.dendrite_owner
        wd = dt.weight[topo.dendrites] + eq.dendrite_change(
            c.eta_d, rho[owner], dt.activity[topo.dendrites], act[owner]
        )
        wd = eq.normalise_per_owner(
            wd.clamp_(0.0, 1.0), owner, topo.owner_count, topo.dendrite_equal_share
        )
        dt.weight[topo.dendrites] = wd
        self._prune_due = bool(weak | (wd < c.dendrite_prune_threshold).any())
        # Eq. 10: reward potential.
        rows = topo.non_input_neurons
        r = eq.reward_potential(
            nt.reward_potential[rows],
            c.reward_potential_decay,
            act[rows],
            topo.reward_gain[rows] * growth_reward,
        )
        nt.reward_potential[rows] = r
        self._growth_due = (r >= c.theta_R_positive) | (r <= -c.theta_R_negative)

    def _reward_gain(self, reward_layers: list[RewardEdges]) -> Tensor:
        """Eq. 6 with a global reward of 1: outputs take it, every other neuron averages its
        successors' (minus for inhibitory connections), from the layer before the outputs back
        to the input layer. Eq. 6 is linear, so each cycle's ρ is this gain times the reward."""
        gain = torch.zeros(self.neurons.n, dtype=torch.float32)
        gain[self.output_rows] = 1.0
        for edges in reward_layers:
            value, _ = eq.backpropagate_reward(
                gain[edges.edge_post],
                edges.edge_sign,
                edges.edge_source_local,
                edges.sources.numel(),
            )
            gain[edges.sources] = value
        return gain

    # ------------------------------------------------------------------ structure
    def _structural_checks(self) -> None:
        """Cheap per-cycle tests that trigger the rare structural changes of Sect. 5."""
        topo = self._topo()
        changed = False
        # The trigger tests were computed by _learn from the values it had just written.
        if self._prune_due:
            growth.prune(self)
            changed = True
        due = self._growth_due
        if due.any():
            for row in topo.non_input_neurons[due].tolist():
                growth.grow_from_reward_potential(self, row)
            changed = True
        if self.cycle >= self.next_class_axon_cycle:
            changed = growth.add_class_axon(self) or changed
            self.next_class_axon_cycle = self.cycle + self._draw_next_class_axon()
        if changed:
            self._structural_update()

    def _structural_update(self) -> None:
        """After a change: connect neurons without input, compact if worth it, recompile."""
        self._topology = None
        growth.connect_inputless(self)
        self._maybe_compact()
        self._topology = self._compile()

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

    def _add_inhibitory(self, src: int, dst: int, *, local: bool, reason: str) -> int:
        c = self.config
        w = c.local_inhibition_weight if local else c.inhibitory_weight
        row = self.axons.add(
            source=src,
            target_neuron=dst,
            target_dendrite=-1,
            weight=w,
            inhibitory=True,
            local=local,
            born=self.cycle,
        )
        self.events.record(
            self.cycle,
            "axon_created",
            reason,
            (int(self.axons.uid[row]), int(self.neurons.uid[src]), int(self.neurons.uid[dst])),
        )
        self._topology = None
        return row

    def _maybe_compact(self) -> None:
        tables = (self.neurons, self.dendrites, self.axons)
        if not any(t.n >= _COMPACT_MIN_ROWS and t.num_alive * 2 < t.n for t in tables):
            return
        nmap = self.neurons.compact()
        d = self.dendrites
        d.owner[: d.n] = nmap[d.owner[: d.n]].clamp(min=0)
        dmap = d.compact()
        a = self.axons
        a.source[: a.n] = nmap[a.source[: a.n]].clamp(min=0)
        a.target_neuron[: a.n] = nmap[a.target_neuron[: a.n]].clamp(min=0)
        td = a.target_dendrite[: a.n]
        a.target_dendrite[: a.n] = torch.where(td >= 0, dmap[td.clamp(min=0)], td)
        a.compact()

    def _compile(self) -> Topology:
        nt, dt, at = self.neurons, self.dendrites, self.axons
        n = nt.n
        alive_n = nt.alive[:n]
        layer = nt.layer[:n]
        local_index = torch.full((n,), -1, dtype=torch.int64)
        den_alive = dt.alive[: dt.n]
        den_rows_all = torch.nonzero(den_alive).flatten()
        den_owner_all = dt.owner[den_rows_all]
        den_layer = torch.full((dt.n,), -1, dtype=torch.int64)
        den_layer[den_rows_all] = layer[den_owner_all]
        den_local = torch.full((dt.n,), -1, dtype=torch.int64)
        ax_alive = at.alive[: at.n]
        inh = at.inhibitory[: at.n]
        exc_rows_all = torch.nonzero(ax_alive & ~inh).flatten()
        inh_rows_all = torch.nonzero(ax_alive & inh).flatten()
        exc_layer = layer[at.target_neuron[exc_rows_all]]
        inh_layer = layer[at.target_neuron[inh_rows_all]]
        layer_values = torch.unique(layer[alive_n]).tolist()
        layers: list[LayerIndex] = []
        for value in layer_values:
            neurons = torch.nonzero(alive_n & (layer == value)).flatten()
            local_index[neurons] = torch.arange(neurons.numel())
            if value == 0:
                continue
            dens = den_rows_all[den_layer[den_rows_all] == value]
            den_local[dens] = torch.arange(dens.numel())
            ex = exc_rows_all[exc_layer == value]
            ih = inh_rows_all[inh_layer == value]
            layers.append(
                LayerIndex(
                    neurons=neurons,
                    exc_axons=ex,
                    exc_source=at.source[ex].clone(),
                    exc_dendrite_local=den_local[at.target_dendrite[ex]],
                    dendrites=dens,
                    dendrite_owner_local=local_index[dt.owner[dens]],
                    inh_axons=ih,
                    inh_source=at.source[ih].clone(),
                    inh_target_local=local_index[at.target_neuron[ih]],
                )
            )
        learned_inh = inh_rows_all[~at.local[inh_rows_all]]
        reward_layers = self._compile_reward_edges(exc_rows_all, learned_inh, layer, layer_values)
        non_input = torch.nonzero(alive_n & (nt.kind[:n] != INPUT)).flatten()
        return Topology(
            layers=layers,
            reward_layers=reward_layers,
            exc_axons=exc_rows_all,
            exc_source=at.source[exc_rows_all].clone(),
            exc_post=at.target_neuron[exc_rows_all].clone(),
            learned_inh_axons=learned_inh,
            learned_inh_source=at.source[learned_inh].clone(),
            learned_inh_post=at.target_neuron[learned_inh].clone(),
            dendrites=den_rows_all,
            dendrite_owner=den_owner_all.clone(),
            non_input_neurons=non_input,
            reward_gain=self._reward_gain(reward_layers),
            owner_count=n,
            dendrite_equal_share=eq.equal_shares(den_owner_all, n),
        )

    def _compile_reward_edges(
        self, exc_rows: Tensor, inh_rows: Tensor, layer: Tensor, layer_values: list[int]
    ) -> list[RewardEdges]:
        at = self.axons
        n = max(self.neurons.n, 1)
        src = torch.cat([at.source[exc_rows], at.source[inh_rows]])
        post = torch.cat([at.target_neuron[exc_rows], at.target_neuron[inh_rows]])
        neg = torch.cat(
            [
                torch.zeros(exc_rows.numel(), dtype=torch.int64),
                torch.ones(inh_rows.numel(), dtype=torch.int64),
            ]
        )
        # Eq. 6 counts postsynaptic *neurons*: one edge per (source, post, sign).
        key = torch.unique((src * n + post) * 2 + neg)
        neg_u = key % 2
        post_u = (key // 2) % n
        src_u = (key // 2) // n
        out: list[RewardEdges] = []
        output_layer = int(self.neurons.layer[self.output_rows].max())
        for value in sorted(layer_values, reverse=True):
            if value >= output_layer:
                continue
            sel = layer[src_u] == value
            s = src_u[sel]
            sources, inverse = torch.unique(s, return_inverse=True)
            out.append(
                RewardEdges(
                    sources=sources,
                    edge_source_local=inverse,
                    edge_post=post_u[sel],
                    edge_sign=1.0 - 2.0 * neg_u[sel].to(torch.float32),
                )
            )
        return out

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


def _spread(k: int, count: int) -> float:
    """Relative position of neuron k of `count` in its layer, evenly spread over [0, 1]."""
    return 0.5 if count == 1 else k / (count - 1)


__all__ = ["INPUT", "HIDDEN", "OUTPUT", "Network", "NetworkSummary", "Topology"]
