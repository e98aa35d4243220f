"""Row edits of the network's tables: every creation and removal of a neuron, dendrite or axon.

Each edit that the growth and pruning rules (:mod:`growsnn_torch.growth`) or a hand wiring
make records its event in ``net.events``: the compiled topology is stale exactly when the
event log changed since it was compiled (see :class:`growsnn_torch.network.Network`). Two
edits record none: the initial network's neurons (Sect. 6, not growth) and
:func:`compact`, which only renumbers rows and runs only in the preparation that precedes
a compile.

The functions take any object with the tables, the event log, the configuration and the
current cycle (:class:`Editable`; a :class:`~growsnn_torch.network.Network` is one).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import torch
from torch import Tensor

from .config import NetworkConfig
from .events import EventLog
from .tables import INPUT, AxonTable, DendriteTable, NeuronTable

COMPACT_MIN_ROWS = 64
"""A table is compacted only once it has at least this many rows (and is less than half alive)."""


class Editable(Protocol):
    """What a row edit reads and changes: the three tables, the event log, the configuration
    (the weights and constants of new rows) and the cycle (rows' birth, events' time)."""

    config: NetworkConfig
    neurons: NeuronTable
    dendrites: DendriteTable
    axons: AxonTable
    events: EventLog
    cycle: int


def neuron_uid(net: Editable, row: int) -> int:
    """The stable id of neuron ``row`` (as the event log names it)."""
    return net.neurons.item("uid", row)


# ---------------------------------------------------------------------- creating rows
def add_neuron(
    net: Editable,
    *,
    layer: int,
    kind: int,
    position: float,
    reason: str | None = None,
    evaluated: int | None = None,
) -> int:
    """A new neuron of ``kind`` in ``layer`` at the relative ``position``, with θ_j and δ of
    its kind (Eq. 5). With a ``reason``, records ``neuron_created`` with the uid of the
    ``evaluated`` neuron that made it grow; the initial network's neurons pass none."""
    c = net.config
    is_input = kind == INPUT
    row = net.neurons.add(
        layer=layer,
        kind=kind,
        threshold=c.input_threshold if is_input else c.neuron_threshold,
        decay=c.input_decay if is_input else c.potential_decay,
        position=position,
        born=net.cycle,
    )
    if reason is not None:
        cause = () if evaluated is None else (neuron_uid(net, evaluated),)
        uids = (neuron_uid(net, row), *cause)
        net.events.record(net.cycle, "neuron_created", reason, uids)
    return row


def insert_layer(net: Editable, layer: int, reason: str) -> None:
    """A new, empty layer ``layer``: every live neuron in it or above moves one layer up
    (Fig. 3.b); records ``layer_created``."""
    nt = net.neurons
    number, alive = nt.view("layer"), nt.view("alive")
    number[alive & (number >= layer)] += 1  # through the view: the table's column
    net.events.record(net.cycle, "layer_created", reason, (layer,))


def add_dendrite(
    net: Editable, owner: int, weight: float, reason: str, combination: bool = False
) -> int:
    """A new dendrite (a class, Eqs. 2–3) on neuron ``owner``; records ``dendrite_created``.
    The owner's dendrite weights are not renormalised (see :func:`renormalise`)."""
    row = net.dendrites.add(owner=owner, weight=weight, born=net.cycle, combination=combination)
    net.events.record(
        net.cycle,
        "dendrite_created",
        reason,
        (net.dendrites.item("uid", row), neuron_uid(net, owner)),
    )
    return row


def add_excitatory_axon(
    net: Editable,
    src: int,
    dendrite: int,
    weight: float,
    reason: str,
    joins: bool = False,
    on_probation: bool = False,
) -> int:
    """A new excitatory axon from neuron ``src`` into ``dendrite`` (Eq. 2); records
    ``axon_created``. ``joins``: it joins a combination neuron to the evaluated dendrite
    (Sect. 5), a memory of what is stored, not a class member. ``on_probation``: a class
    axon that is removed at the end of its probation unless its own credit is positive
    (``NetworkConfig.class_axon_probation_cycles``)."""
    owner = net.dendrites.item("owner", dendrite)
    return _add_axon(
        net,
        src,
        owner,
        dendrite,
        weight,
        reason,
        local=False,
        joins=joins,
        on_probation=on_probation,
    )


def add_inhibitory_axon(net: Editable, src: int, dst: int, *, local: bool, reason: str) -> int:
    """A new inhibitory axon from neuron ``src`` onto neuron ``dst`` (Eq. 4): local
    inhibition (fixed, ``local_inhibition_weight``) or learned (``inhibitory_weight``,
    Eq. 9); records ``axon_created``."""
    c = net.config
    w = c.local_inhibition_weight if local else c.inhibitory_weight
    return _add_axon(net, src, dst, -1, w, reason, local=local, joins=False)


def _add_axon(
    net: Editable,
    src: int,
    dst: int,
    dendrite: int,
    weight: float,
    reason: str,
    *,
    local: bool,
    joins: bool,
    on_probation: bool = False,
) -> int:
    """An axon row (inhibitory when ``dendrite`` is -1) and its ``axon_created`` event."""
    row = net.axons.add(
        source=src,
        target_neuron=dst,
        target_dendrite=dendrite,
        weight=weight,
        inhibitory=dendrite < 0,
        local=local,
        born=net.cycle,
        joins=joins,
        on_probation=on_probation,
    )
    net.events.record(
        net.cycle,
        "axon_created",
        reason,
        (net.axons.item("uid", row), neuron_uid(net, src), neuron_uid(net, dst)),
    )
    return row


def renormalise(net: Editable, owner: int) -> None:
    """Scale neuron ``owner``'s dendrite weights to sum to 1 (Sect. 3), or give them equal
    shares when they sum to 0."""
    d = net.dendrites
    rows = torch.nonzero(d.alive[: d.n] & (d.owner[: d.n] == owner)).flatten()
    if rows.numel() == 0:
        return
    total = d.weight[rows].sum()
    if float(total) > 0:
        d.weight[rows] = d.weight[rows] / total
    else:
        d.weight[rows] = 1.0 / rows.numel()


# ---------------------------------------------------------------------- removing rows
def remove_axons(net: Editable, rows: Tensor, reason: str) -> None:
    """Remove axon ``rows``; records ``axon_removed`` for each."""
    at = net.axons
    if rows.numel() == 0:
        return
    for r, s, t in zip(
        rows.tolist(), at.source[rows].tolist(), at.target_neuron[rows].tolist(), strict=True
    ):
        net.events.record(
            net.cycle,
            "axon_removed",
            reason,
            (at.item("uid", r), neuron_uid(net, s), neuron_uid(net, t)),
        )
    at.kill(rows)


def remove_dendrites(net: Editable, rows: Tensor, reason: str) -> None:
    """Remove dendrite ``rows`` and the axons into them; renormalise their owners."""
    dt, at = net.dendrites, net.axons
    if rows.numel() == 0:
        return
    owners = sorted(set(dt.owner[rows].tolist()))
    for r, o in zip(rows.tolist(), dt.owner[rows].tolist(), strict=True):
        net.events.record(
            net.cycle, "dendrite_removed", reason, (dt.item("uid", r), neuron_uid(net, o))
        )
    dt.kill(rows)
    # removed[d]: dendrite row d is one of `rows`; the extra last entry is what the -1 of
    # an inhibitory axon's target_dendrite reads (False)
    removed = np.zeros(dt.n + 1, dtype=bool)
    removed[rows.numpy()] = True
    into = at.view("alive") & removed[at.view("target_dendrite")]
    remove_axons(net, torch.from_numpy(np.flatnonzero(into)), "dendrite_removed")
    for o in owners:
        renormalise(net, o)


def remove_neurons(net: Editable, rows: Tensor, reason: str) -> None:
    """Remove neuron ``rows``, every axon from or to them and their dendrites."""
    nt, dt, at = net.neurons, net.dendrites, net.axons
    for r in rows.tolist():
        net.events.record(net.cycle, "neuron_removed", reason, (neuron_uid(net, r),))
    nt.kill(rows)
    gone = np.zeros(nt.n, dtype=bool)
    gone[rows.numpy()] = True
    touching = at.view("alive") & (gone[at.view("source")] | gone[at.view("target_neuron")])
    remove_axons(net, torch.from_numpy(np.flatnonzero(touching)), "neuron_removed")
    dens = torch.from_numpy(np.flatnonzero(dt.view("alive") & gone[dt.view("owner")]))
    for r, o in zip(dens.tolist(), dt.owner[dens].tolist(), strict=True):
        net.events.record(
            net.cycle, "dendrite_removed", reason, (dt.item("uid", r), neuron_uid(net, o))
        )
    dt.kill(dens)


# ---------------------------------------------------------------------- compaction
def compact(net: Editable) -> bool:
    """Drop the dead rows of all three tables and remap every reference, if some table has
    at least :data:`COMPACT_MIN_ROWS` rows and is less than half alive; returns whether it
    did. Renumbers rows only: no event (it runs only before a compile)."""
    tables = (net.neurons, net.dendrites, net.axons)
    if not any(t.n >= COMPACT_MIN_ROWS and t.num_alive * 2 < t.n for t in tables):
        return False
    nmap = net.neurons.compact()
    d = net.dendrites
    d.owner[: d.n] = nmap[d.owner[: d.n]].clamp(min=0)
    dmap = d.compact()
    a = net.axons
    a.source[: a.n] = nmap[a.source[: a.n]].clamp(min=0)
    a.target_neuron[: a.n] = nmap[a.target_neuron[: a.n]].clamp(min=0)
    td = a.target_dendrite[: a.n]
    a.target_dendrite[: a.n] = torch.where(td >= 0, dmap[td.clamp(min=0)], td)
    a.compact()
    return True


__all__ = [
    "COMPACT_MIN_ROWS",
    "Editable",
    "add_dendrite",
    "add_excitatory_axon",
    "add_inhibitory_axon",
    "add_neuron",
    "compact",
    "insert_layer",
    "neuron_uid",
    "remove_axons",
    "remove_dendrites",
    "remove_neurons",
    "renormalise",
]
