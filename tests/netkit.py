"""Helpers shared by the network-library tests: small configs and hand-built wiring.

Wiring goes through the same row edits the library's growth uses, so every hand-built network
is one the library itself could have produced (and ``check_invariants`` holds).
"""

from __future__ import annotations

import torch

from growsnn_torch import Network, NetworkConfig
from growsnn_torch.edit import add_dendrite, add_excitatory_axon, renormalise
from growsnn_torch.growth import create_combination_neuron

MECH = {
    # Eqs. 2-5
    "dendrite_threshold": 0.25,
    "dendrite_steepness": 20.0,
    "neuron_threshold": 0.9,
    "potential_decay": 0.5,
    "input_threshold": 1.0,
    "input_decay": 1.0,
    "neuron_noise_std": 0.0,
    # recent activity φ
    "activity_decay": 0.8,
    "activity_pivot": 0.1,
    # Eqs. 7-9 and pruning
    "eta_a": 0.05,
    "eta_d": 0.05,
    "prune_threshold": 0.05,
    "dendrite_prune_threshold": 0.02,
    "reward_baseline_decay": 0.0,
    "baseline_for_growth": False,
    "punishment_trace_decay": 0.0,
    # growth, Eq. 10
    "reward_potential_decay": 0.99,
    "theta_R_positive": 4.0,
    "theta_R_negative": 4.0,
    "young_cycles": 200,
    "dendrite_active_threshold": 0.3,
    "new_connection_weight": 0.5,
    "class_axon_weight": 0.3,
    "inhibitory_weight": 0.5,
    # local inhibition
    "local_inhibition_weight": 0.5,
}
"""The constants that the hand computations of the mechanism tests assume (θ_d = .25,
φ decay .8, η = .05, θ_R = 4, local inhibition .5, ...), given explicitly so that those tests
keep checking their equation or growth rule whatever the library's defaults are. Tests of
the defaults themselves build ``NetworkConfig()`` and read its fields."""


def small_config(**changes) -> NetworkConfig:
    """Two inputs, two outputs joined by local inhibition, no occasional class axons, and
    the mechanism constants :data:`MECH` (``changes`` override any of them)."""
    base = {"n_inputs": 2, "n_outputs": 2, "output_pairs": ((0, 1),), "class_axon_rate": 0.0}
    return NetworkConfig(**(base | MECH | changes))


def small_net(seed: int = 0, **changes) -> Network:
    return Network.initial(small_config(**changes), seed=seed)


def wire(net: Network, src: int, dst: int, weight: float = 0.5, dendrite: int | None = None):
    """An excitatory axon ``src → dst`` into ``dendrite`` (a new one if None); dendrite
    weights of ``dst`` renormalised. Returns ``(dendrite_row, axon_row)``."""
    if dendrite is None:
        dendrite = add_dendrite(net, dst, 1.0, "test")
        renormalise(net, dst)
    axon = add_excitatory_axon(net, src, dendrite, weight, "test")
    return dendrite, axon


def combination_neuron(net: Network, evaluated: int, sources: list[int], weight: float = 0.5):
    """A hidden neuron storing ``sources`` (one dendrite each), placed as growth places it."""
    src = torch.tensor(sources, dtype=torch.int64)
    return create_combination_neuron(net, evaluated, src, torch.full((len(sources),), weight))


def many_hidden(count: int = 40) -> tuple[Network, list[int]]:
    """A :func:`small_net` (local inhibition on) with input k wired to output 2 + k and
    ``count`` hidden neurons, each from input ``k % 2`` into output ``2 + k % 2``: a network
    to prune. Returns it and the hidden rows."""
    net = small_net(local_inhibition=True)
    wire(net, 0, 2)
    wire(net, 1, 3)
    hidden = []
    for k in range(count):
        h = combination_neuron(net, 2 + k % 2, [k % 2])
        wire(net, h, 2 + k % 2, dendrite=dendrites_of(net, 2 + k % 2)[0])
        hidden.append(h)
    return net, hidden


def dendrites_of(net: Network, neuron: int) -> list[int]:
    d = net.dendrites
    rows = d.alive_rows()
    return rows[d.owner[rows] == neuron].tolist()


def axons_into(net: Network, dendrite: int) -> list[int]:
    a = net.axons
    rows = a.alive_rows()
    return rows[a.target_dendrite[rows] == dendrite].tolist()


def axons_between(net: Network, src: int, dst: int, inhibitory: bool | None = None) -> list[int]:
    a = net.axons
    rows = a.alive_rows()
    sel = (a.source[rows] == src) & (a.target_neuron[rows] == dst)
    if inhibitory is not None:
        sel &= a.inhibitory[rows] == inhibitory
    return rows[sel].tolist()


def run(net: Network, current, reward: float, cycles: int) -> torch.Tensor:
    """Step ``cycles`` times with a fixed input and reward; returns the output spike counts."""
    x = torch.as_tensor(current, dtype=torch.float32)
    count = torch.zeros(net.config.n_outputs)
    for _ in range(cycles):
        count += net.step(x, reward)
    return count
