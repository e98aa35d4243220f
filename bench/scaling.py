"""Scaling of ``Network.step`` with the number of connections (issue 5), for ``bench/run.py``.

:func:`build_network` writes a network of a given number of *synapses* (weights the learning
rule updates: excitatory axons, learned inhibitory axons and dendrites, 10 per neuron)
straight into the tables, vectorised: growing 10^6 synapses through the growth rules would
take hours. Layout: the 12 inputs, three hidden layers of equal size, the 4 outputs; every
non-input neuron has 3 dendrites with 2 excitatory axons each from random neurons of the
layer before, and 1 learned inhibitory axon from there (3 + 6 + 1 = 10). Growth and pruning
are off (``numpy_reference.frozen_config``), so the structure stays as built; the per-cycle
growth and pruning *tests* still run.

:class:`DenseReference` is the dense-weight-matrix design (BindsNET's) on as many neurons,
for scale: one N × N weight matrix, a matrix-vector product per cycle and a reward-modulated
outer-product update of the whole matrix (O(N²) per cycle, where ours is O(synapses)).
"""

from __future__ import annotations

import math
import time

import numpy as np
import torch
from numpy_reference import NumpyReference, frozen_config

from growsnn_torch import Network, NetworkConfig
from growsnn_torch.tables import HIDDEN, INPUT, OUTPUT, AxonTable, DendriteTable, NeuronTable

SYNAPSES_PER_NEURON = 10
HIDDEN_LAYERS = 3


def build_network(synapses: int, seed: int = 0) -> Network:
    """A frozen network with about ``synapses`` synapses (10 per non-input neuron)."""
    cfg = frozen_config(NetworkConfig(max_neurons=10**9, max_axons=10**9))
    gen = torch.Generator().manual_seed(seed)
    n_in, n_out = cfg.n_inputs, cfg.n_outputs
    per_layer = max(1, (synapses // SYNAPSES_PER_NEURON - n_out) // HIDDEN_LAYERS)
    nt, dt, at = NeuronTable(), DendriteTable(), AxonTable()
    n = n_in + n_out + HIDDEN_LAYERS * per_layer
    rows = nt._new_rows(n)
    layer = torch.cat(
        [
            torch.zeros(n_in, dtype=torch.int64),
            torch.full((n_out,), HIDDEN_LAYERS + 1, dtype=torch.int64),
            torch.arange(1, HIDDEN_LAYERS + 1).repeat_interleave(per_layer),
        ]
    )
    nt.layer[rows] = layer
    kinds = [INPUT] * n_in + [OUTPUT] * n_out + [HIDDEN] * (n - n_in - n_out)
    nt.kind[rows] = torch.tensor(kinds, dtype=torch.int8)
    is_input = layer == 0
    nt.threshold[rows] = torch.where(is_input, cfg.input_threshold, cfg.neuron_threshold)
    nt.decay[rows] = torch.where(is_input, cfg.input_decay, cfg.potential_decay)
    nt.position[rows] = torch.rand(n, generator=gen)
    # the rows of each layer, to draw sources from the layer before
    by_layer = [torch.nonzero(layer == v).flatten() for v in range(HIDDEN_LAYERS + 2)]
    owners = torch.nonzero(~is_input).flatten()
    previous = [by_layer[int(v) - 1] for v in layer[owners].tolist()]
    sizes = torch.tensor([p.numel() for p in previous])
    starts = torch.tensor([int(p[0]) for p in previous])  # each layer's rows are contiguous

    def sources(count_per_owner: int) -> torch.Tensor:
        pick = torch.rand(owners.numel(), count_per_owner, generator=gen)
        return (starts[:, None] + (pick * sizes[:, None]).long()).flatten()

    dens = dt._new_rows(3 * owners.numel())
    dt.owner[dens] = owners.repeat_interleave(3)
    dt.weight[dens] = 1.0 / 3.0
    exc = at._new_rows(6 * owners.numel())
    at.source[exc] = sources(6)
    at.target_neuron[exc] = owners.repeat_interleave(6)
    at.target_dendrite[exc] = dens.repeat_interleave(2)
    at.weight[exc] = 0.2 + 0.6 * torch.rand(exc.numel(), generator=gen)
    inh = at._new_rows(owners.numel())
    at.source[inh] = sources(1)
    at.target_neuron[inh] = owners
    at.target_dendrite[inh] = -1
    at.weight[inh] = 0.3
    at.inhibitory[inh] = True
    net = Network(cfg, nt, dt, at, gen)
    net.next_class_axon_cycle = 2**62
    return net


def synapse_count(net: Network) -> int:
    s = net.summary()
    return s.excitatory_axons + s.learned_inhibitory_axons + s.excitatory_dendrites


class DenseReference:
    """A dense-weight-matrix cycle on ``n`` neurons (numpy, float32): I = W s, sigmoid,
    integrate and fire, traces, and a reward-modulated outer-product update of all of W."""

    def __init__(self, n: int, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self.w = (rng.random((n, n), dtype=np.float32) * 0.01).astype(np.float32)
        self.p = np.zeros(n, np.float32)
        self.s = np.zeros(n, np.float32)
        self.act = np.zeros(n, np.float32)
        self.update = np.empty((n, n), np.float32)

    def step(self, current: np.ndarray, reward: float) -> None:
        i = self.w @ self.s
        i[: current.size] += current
        o = 1.0 / (1.0 + np.exp(-20.0 * (i - 0.15)))
        self.p = 0.5 * self.p + o
        fired = self.p >= 0.9
        self.p[fired] = 0.0
        self.s = fired.astype(np.float32)
        self.act = 0.9 * self.act + 0.1 * self.s
        np.multiply.outer(self.act, self.act - 0.1, out=self.update)
        self.update *= np.float32(0.05 * reward)
        self.w += self.update
        np.clip(self.w, 0.0, 1.0, out=self.w)


def _median_ms(step, args: tuple, cycles: int) -> float:
    times = []
    for _ in range(cycles):
        t0 = time.perf_counter()
        step(*args)
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e3


def measure_scaling(
    sizes: list[int], cycles: int, dense_up_to: int, seed: int = 0
) -> tuple[list[dict], dict]:
    """Per size: median ms per cycle of ``Network.step`` and of the numpy reference on the
    same network (interleaved halves), and of :class:`DenseReference` on as many neurons for
    sizes up to ``dense_up_to`` synapses. Returns the rows and the log–log fit."""
    rng = np.random.default_rng(seed)
    rows = []
    for size in sizes:
        net = build_network(size, seed)
        current = torch.from_numpy(rng.random(net.config.n_inputs, dtype=np.float32))
        net.step(current, 0.1)  # compiles the topology
        ref = NumpyReference(net)
        cur_np = current.numpy()
        n_cycles = max(6, min(cycles, int(cycles * 1e4 / size)))
        half = max(2, n_cycles // 2)
        ours = _median_ms(net.step, (current, 0.1), half)
        theirs = _median_ms(ref.step, (cur_np, 0.1), half)
        ours = min(ours, _median_ms(net.step, (current, 0.1), half))
        theirs = min(theirs, _median_ms(ref.step, (cur_np, 0.1), half))
        neurons = net.summary().neurons
        row = {
            "synapses": synapse_count(net),
            "neurons": neurons,
            "ours_ms": ours,
            "numpy_ms": theirs,
            "dense_ms": None,
            "cycles": 2 * half,
        }
        if size <= dense_up_to:
            dense = DenseReference(neurons, seed)
            row["dense_ms"] = _median_ms(dense.step, (cur_np, 0.1), max(3, half))
        rows.append(row)
    x = np.log10([r["synapses"] for r in rows])
    y = np.log10([r["ours_ms"] for r in rows])
    slope = float(np.polyfit(x, y, 1)[0]) if len(rows) > 1 else math.nan
    # the slope of the upper half, where the per-operation overhead no longer dominates
    upper = float(np.polyfit(x[-2:], y[-2:], 1)[0]) if len(rows) > 1 else math.nan
    return rows, {"slope": slope, "slope_last_two": upper}
