"""Structural invariants of a network; tests and long runs call :func:`check_invariants`."""

from __future__ import annotations

import torch

from .network import Network
from .tables import HIDDEN, INPUT, OUTPUT


class InvariantError(AssertionError):
    """A network broke one of the invariants listed in :func:`check_invariants`."""


def check_invariants(net: Network) -> None:
    """Raise :class:`InvariantError` naming the first broken invariant.

    1. Every live axon's source and target neuron are live, and an excitatory axon's target
       dendrite is live and owned by its target neuron (no dangling index).
    2. Every live dendrite's owner is live and is not an input neuron.
    3. Feed-forward: excitatory and learned inhibitory axons go to a later layer; local
       inhibition stays within one layer; only excitatory axons are on probation.
    4. All weights lie in [0, 1] and are finite; each neuron's dendrite weights add up to 1.
    5. Inputs are rows [0, n_inputs) in layer 0, outputs the next rows, all in the last layer.
    6. Uids are unique among live rows; all state is finite.
    """
    nt, dt, at = net.neurons, net.dendrites, net.axons
    c = net.config
    n_alive = nt.alive[: nt.n]
    a = at.alive_rows()
    d = dt.alive_rows()
    src, tgt = at.source[a], at.target_neuron[a]
    in_range = ((src >= 0) & (src < nt.n) & (tgt >= 0) & (tgt < nt.n)).all()
    _require(bool(in_range), "axon index out of range")
    _require(bool(n_alive[src].all()), "axon from a removed neuron")
    _require(bool(n_alive[tgt].all()), "axon onto a removed neuron")
    inh = at.inhibitory[a]
    exc_d = at.target_dendrite[a][~inh]
    _require(bool((at.target_dendrite[a][inh] == -1).all()), "inhibitory axon onto a dendrite")
    _require(bool(((exc_d >= 0) & (exc_d < dt.n)).all()), "excitatory axon without dendrite")
    _require(bool(dt.alive[exc_d].all()), "axon onto a removed dendrite")
    _require(bool((dt.owner[exc_d] == tgt[~inh]).all()), "axon target neuron != dendrite owner")
    owner = dt.owner[d]
    _require(bool(((owner >= 0) & (owner < nt.n)).all()), "dendrite owner out of range")
    _require(bool(n_alive[owner].all()), "dendrite on a removed neuron")
    _require(bool((nt.kind[owner] != INPUT).all()), "dendrite on an input neuron")
    layer = nt.layer
    local = at.local[a]
    forward = layer[src] < layer[tgt]
    _require(bool(forward[~local].all()), "connection that is not feed-forward")
    _require(bool((layer[src] == layer[tgt])[local].all()), "local inhibition across layers")
    _require(bool((inh | ~local).all()), "local flag on an excitatory axon")
    _require(not bool((at.on_probation[a] & inh).any()), "an inhibitory axon on probation")
    for name, w in (("axon", at.weight[a]), ("dendrite", dt.weight[d])):
        _require(bool(torch.isfinite(w).all()), f"non-finite {name} weight")
        _require(bool(((w >= 0) & (w <= 1)).all()), f"{name} weight outside [0, 1]")
    if d.numel():
        sums = torch.zeros(nt.n, dtype=torch.float64).index_add_(0, owner, dt.weight[d].double())
        has = torch.zeros(nt.n, dtype=torch.bool)
        has[owner] = True
        _require(
            bool(torch.allclose(sums[has], torch.ones_like(sums[has]), atol=1e-4)),
            "dendrite weights of a neuron do not add up to 1",
        )
    ins, outs = net.input_rows, net.output_rows
    _require(bool((nt.kind[ins] == INPUT).all() and (layer[ins] == 0).all()), "input rows moved")
    _require(bool((nt.kind[outs] == OUTPUT).all()), "output rows moved")
    _require(bool(n_alive[ins].all() and n_alive[outs].all()), "an input or output was removed")
    top = int(layer[: nt.n][n_alive].max())
    _require(bool((layer[outs] == top).all()), "outputs are not all in the last layer")
    hidden = n_alive & (nt.kind[: nt.n] == HIDDEN)
    _require(bool((layer[: nt.n][hidden] > 0).all()), "hidden neuron in the input layer")
    for table, name in ((nt, "neuron"), (dt, "dendrite"), (at, "axon")):
        uids = table.uid[table.alive_rows()]
        _require(uids.unique().numel() == uids.numel(), f"duplicate {name} uid")
    for col in ("potential", "activity", "reward", "reward_potential"):
        _require(bool(torch.isfinite(getattr(nt, col)[: nt.n]).all()), f"non-finite {col}")
    _require(net.summary().neurons <= c.max_neurons, "neuron ceiling exceeded")


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise InvariantError(message)


__all__ = ["InvariantError", "check_invariants"]
