"""Growth and pruning rules (Sect. 5 of the paper): which row edit to make, and when.

These functions run only when a per-cycle tensor test in :meth:`Network.step` finds
something to do (a weak connection, a reward potential over θ_R, the next occasional class
axon), so they may walk rows in Python. The edits themselves, each recorded in
``net.events``, are :mod:`growsnn_torch.edit`'s.

Their row queries (which rows are alive, in a layer, on a dendrite) read the table columns
through numpy views (:meth:`Table.view`), and so do some float tests (numpy compares a
float32 column with a float in float32, as torch does); every random draw stays a torch
operation (the same draws from the generator).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
import torch
from torch import Tensor

from . import dynamics as eq
from .edit import (
    Editable,
    add_dendrite,
    add_excitatory_axon,
    add_inhibitory_axon,
    add_neuron,
    insert_layer,
    remove_axons,
    remove_dendrites,
    remove_neurons,
)
from .tables import HIDDEN, INPUT


class Growing(Editable, Protocol):
    """What the rules read besides the tables: the seeded generator of every random draw,
    whether the size ceiling was logged, and the running mean reward of
    ``class_axons_where_punished``."""

    generator: torch.Generator
    ceiling_logged: bool
    reward_mean: float


# ---------------------------------------------------------------------- helpers
def _prefer_position(net: Growing, candidates: Tensor, position: float) -> int:
    """Sample a candidate row, preferring a similar relative position (Sect. 5)."""
    pos = net.neurons.position[candidates]
    # exp(−|pos − position| / spread), in place on the one new tensor
    weight = torch.sub(pos, position).abs_().neg_().div_(net.config.position_spread).exp_()
    pick = torch.multinomial(weight, 1, generator=net.generator)
    return int(candidates[pick])


def _at_ceiling(net: Growing, new_neurons: int, new_axons: int) -> bool:
    c = net.config
    full = (
        net.neurons.num_alive + new_neurons > c.max_neurons
        or net.axons.num_alive + new_axons > c.max_axons
    )
    if full and not net.ceiling_logged:
        net.ceiling_logged = True
        net.events.record(
            net.cycle,
            "ceiling_reached",
            f"max_neurons={c.max_neurons}, max_axons={c.max_axons}",
            (),
        )
    return full


def _predecessor_candidates(net: Growing, row: int, previous_only: bool) -> Tensor:
    """Live neurons in the layer before ``row``'s (or in all earlier layers)."""
    nt = net.neurons
    alive = nt.view("alive")
    layer = nt.view("layer")
    earlier = alive & (layer < layer[row])
    if previous_only and earlier.any():
        earlier = alive & (layer == layer[earlier].max())
    return torch.from_numpy(np.flatnonzero(earlier))


# ---------------------------------------------------------------------- growth rules
def connect_inputless(net: Growing) -> int:
    """Sect. 5: a neuron with no input connects to a predecessor in the previous layer with a
    similar relative position — one new excitatory axon on one new dendrite (a new class).

    Returns the number of neurons connected.
    """
    nt, dt = net.neurons, net.dendrites
    has_input = np.zeros(nt.n, dtype=bool)
    has_input[dt.view("owner")[dt.view("alive")]] = True
    needy = np.flatnonzero(nt.view("alive") & (nt.view("kind") != INPUT) & ~has_input)
    done = 0
    for row in needy.tolist():
        candidates = _predecessor_candidates(net, row, previous_only=True)
        if candidates.numel() == 0 or _at_ceiling(net, 0, 1):
            continue
        src = _prefer_position(net, candidates, nt.item("position", row))
        den = add_dendrite(net, row, 1.0, "no_input")
        add_excitatory_axon(net, src, den, net.config.new_connection_weight, "no_input")
        done += 1
    return done


def add_class_axon(net: Growing) -> bool:
    """Sect. 5: "other neurons can be added to the class by creating new axons occasionally".

    Picks a random live class dendrite (not one that records a combination) and joins a new
    excitatory axon from an earlier-layer neuron not yet in that class (preferring a similar
    relative position unless ``class_axon_prefers_position`` is off). With
    ``class_axon_anneal_cycles`` T > 0, the axon is made only with probability e^(−t/T) (a
    deviation). With ``class_axons_where_punished`` and a running mean reward ≥ 0, only
    classes of neurons whose reward potential R_j is negative qualify (a deviation).
    Returns whether an axon was added.
    """
    c = net.config
    if c.class_axon_anneal_cycles > 0.0:
        keep = math.exp(-net.cycle / c.class_axon_anneal_cycles)
        if float(torch.rand((), generator=net.generator)) > keep:
            return False
    dt, at = net.dendrites, net.axons
    dens = np.flatnonzero(dt.view("alive") & ~dt.view("combination"))
    if c.class_axons_where_punished and net.reward_mean >= 0.0:
        owners = dt.view("owner")[dens]
        dens = dens[net.neurons.view("reward_potential")[owners] < 0.0]
    if dens.size == 0 or _at_ceiling(net, 0, 1):
        return False
    pick = int(torch.randint(dens.size, (), generator=net.generator))
    den = int(dens[pick])
    owner = dt.item("owner", den)
    candidates = _predecessor_candidates(net, owner, previous_only=False).numpy()
    in_class = at.view("source")[at.view("alive") & (at.view("target_dendrite") == den)]
    # (a candidate × member comparison: on a few dozen rows ~3 µs, torch.isin ~25 µs)
    candidates = torch.from_numpy(candidates[(candidates[:, None] != in_class).all(axis=1)])
    if candidates.numel() == 0:
        return False
    if c.class_axon_prefers_position:
        src = _prefer_position(net, candidates, net.neurons.item("position", owner))
    else:
        src = int(candidates[int(torch.randint(candidates.numel(), (), generator=net.generator))])
    probation = c.class_axon_probation_cycles > 0
    add_excitatory_axon(net, src, den, c.class_axon_weight, "class_axon", on_probation=probation)
    return True


#: The cycle of a probation's end when no class axon is on probation.
NEVER = 2**62


def probation_end(net: Growing) -> int:
    """The cycle at which the next class axon's probation ends
    (``class_axon_probation_cycles`` after its birth), or :data:`NEVER`."""
    at = net.axons
    on = at.view("alive") & at.view("on_probation")
    if not on.any():
        return NEVER
    return int(at.view("born")[on].min()) + net.config.class_axon_probation_cycles


def end_probation(net: Growing) -> int:
    """A deviation for Sect. 5's class axons (``class_axon_probation_cycles`` P > 0): each
    class axon whose probation is over (P cycles old) leaves it, and is removed, with what
    that leaves useless (as :func:`prune`), unless its own credit is positive — the reward
    that went with what its own spikes added to its dendrite (``cycle.probation``), not
    with its class. Returns the number removed."""
    at = net.axons
    born = at.view("born")
    over = at.view("alive") & at.view("on_probation")
    over &= (net.cycle - born) >= net.config.class_axon_probation_cycles
    rows = np.flatnonzero(over)
    if rows.size == 0:
        return 0
    at.view("on_probation")[rows] = False
    failed = rows[at.view("probation_credit")[rows] <= 0.0]
    if failed.size:
        remove_axons(net, torch.from_numpy(failed), "probation_failed")
        _remove_what_is_left_useless(net)
    return int(failed.size)


def _stored_combinations(net: Growing) -> dict[frozenset[int], int]:
    """Neurons that store an activation combination: every dendrite has exactly one axon.

    Maps the set of source rows to the neuron row (Sect. 5: "if this combination is not yet
    stored in an existing preceding neuron").
    """
    at, nt, dt = net.axons, net.neurons, net.dendrites
    exc = np.flatnonzero(at.view("alive") & ~at.view("inhibitory"))
    per_dendrite: dict[int, list[int]] = {}
    owner_of: dict[int, int] = {}
    for d, s, o in zip(
        at.view("target_dendrite")[exc].tolist(),
        at.view("source")[exc].tolist(),
        at.view("target_neuron")[exc].tolist(),
        strict=True,
    ):
        per_dendrite.setdefault(d, []).append(s)
        owner_of[d] = o
    per_neuron: dict[int, list[list[int]]] = {}
    for d, sources in per_dendrite.items():
        per_neuron.setdefault(owner_of[d], []).append(sources)
    out: dict[frozenset[int], int] = {}
    kind = nt.view("kind")
    # neurons with a live dendrite that records no combination
    has_plain = np.zeros(nt.n, dtype=bool)
    has_plain[dt.view("owner")[dt.view("alive") & ~dt.view("combination")]] = True
    for neuron, dens in per_neuron.items():
        if kind[neuron] != HIDDEN or has_plain[neuron] or any(len(s) != 1 for s in dens):
            continue
        out.setdefault(frozenset(s[0] for s in dens), neuron)
    return out


def _reduce(combo: frozenset[int], stored_by_neuron: dict[int, frozenset[int]]) -> frozenset[int]:
    """Drop sources that are themselves combination neurons of a subset of ``combo``.

    After a positive growth the new neuron feeds the evaluated dendrite next to the axons it
    copied; without this the next evaluation would see "copies + new neuron" as a new
    combination and grow a chain of ever larger copies. A neuron that stores a part of the
    combination already represents that part, so the combination is the rest.
    """
    return frozenset(
        s for s in combo if not (s in stored_by_neuron and stored_by_neuron[s] <= combo - {s})
    )


def grow_from_reward_potential(net: Growing, row: int) -> int:
    """Sect. 5 / Eq. 10: neuron ``row`` has |R_j| ≥ θ_R. Evaluate its recently active, not
    young dendrites; store each influential axon combination in a (new) preceding neuron and
    join it to ``row`` — by an excitatory axon into the evaluated dendrite when R_j > 0, by an
    inhibitory axon when R_j < 0. R_j is reset to 0. Returns the number of new neurons.
    """
    c = net.config
    nt, dt, at = net.neurons, net.dendrites, net.axons
    potential = nt.view("reward_potential")
    positive = float(potential[row]) > 0
    potential[row] = 0.0
    dens = np.flatnonzero(dt.view("alive") & (dt.view("owner") == row))
    active = dt.view("activity")[dens] >= c.dendrite_active_threshold
    mature = (net.cycle - dt.view("born")[dens]) >= c.young_cycles
    dens = dens[active & mature]
    if dens.size == 0:
        return 0
    stored: dict[frozenset[int], int] | None = None  # (found once some dendrite needs it)
    stored_by_neuron: dict[int, frozenset[int]] = {}
    activity = nt.view("activity")
    created = 0
    for den in dens.tolist():
        # The class members of the dendrite; axons that join earlier combination neurons to
        # it are its memory of what was already stored, not members.
        member = at.view("alive") & ~at.view("joins") & (at.view("target_dendrite") == den)
        ax = np.flatnonzero(member)
        src = at.view("source")[ax]
        influential = activity[src] > c.activity_pivot
        ax, src = ax[influential], src[influential]
        if src.size < (2 if positive else 1):
            continue  # (as below: the reduced combination is a subset of these sources)
        if stored is None:
            stored = _stored_combinations(net)
            stored_by_neuron = {neuron: combo for combo, neuron in stored.items()}
        combo = _reduce(frozenset(src.tolist()), stored_by_neuron)
        keep = np.array([s in combo for s in src.tolist()], dtype=bool)
        ax, src = ax[keep], src[keep]
        # A single axon is only worth remembering after bad feedback (Sect. 5).
        if src.size < (2 if positive else 1):
            continue
        existing = stored.get(combo)
        if existing is not None and int(nt.layer[existing]) >= int(nt.layer[row]):
            continue
        if existing is None:
            if _at_ceiling(net, 1, 2 * src.size + 1):
                return created
            weights = at.weight[torch.from_numpy(ax)]
            existing = create_combination_neuron(net, row, torch.from_numpy(src), weights)
            stored[combo] = existing
            stored_by_neuron[existing] = combo
            created += 1
        _join(net, existing, row, den if positive else -1)
    return created


def _join(net: Growing, src: int, dst: int, dendrite: int) -> None:
    """Connect a combination neuron to the evaluated neuron unless already connected."""
    at = net.axons
    same = at.view("alive") & (at.view("source") == src) & (at.view("target_neuron") == dst)
    if dendrite >= 0:
        if (same & (at.view("target_dendrite") == dendrite)).any():
            return
        add_excitatory_axon(
            net, src, dendrite, net.config.new_connection_weight, "reward_positive", joins=True
        )
    else:
        if (same & at.view("inhibitory")).any():
            return
        add_inhibitory_axon(net, src, dst, local=False, reason="reward_negative")


def create_combination_neuron(
    net: Growing, evaluated: int, sources: Tensor, weights: Tensor
) -> int:
    """A new hidden neuron with one dendrite per source axon (copied), in the layer before
    ``evaluated`` — or in a new layer created in front of it when a source lies in that layer
    or that layer is the input layer (Fig. 3.b) — with local inhibition to and from each
    neuron of its layer within ``local_inhibition_radius`` of its relative position.
    """
    c = net.config
    nt = net.neurons
    layer, alive = nt.view("layer"), nt.view("alive")
    mine = int(layer[evaluated])
    previous = int(layer[alive & (layer < mine)].max())
    if previous == 0 or (layer[sources.numpy()] == previous).any():
        target = mine
        insert_layer(net, target, "source_in_previous_layer")
    else:
        target = previous
    jitter = float(torch.randn((), generator=net.generator)) * 0.02
    position = min(1.0, max(0.0, float(nt.position[evaluated]) + jitter))
    row = add_neuron(
        net,
        layer=target,
        kind=HIDDEN,
        position=position,
        reason="reward_potential",
        evaluated=evaluated,
    )
    k = sources.numel()
    for s, w in zip(sources.tolist(), weights.tolist(), strict=True):
        den = add_dendrite(net, row, 1.0 / k, "combination", combination=True)
        add_excitatory_axon(net, s, den, float(w), "combination")
    if c.local_inhibition:
        # (within local_inhibition_radius of its relative position; 1: the whole layer)
        near = np.abs(nt.view("position") - nt.view("position")[row]) <= c.local_inhibition_radius
        peers = np.flatnonzero(nt.view("alive") & (nt.view("layer") == target) & near)
        for peer in peers.tolist():
            if peer == row:
                continue
            add_inhibitory_axon(net, row, peer, local=True, reason="local_inhibition")
            add_inhibitory_axon(net, peer, row, local=True, reason="local_inhibition")
    return row


# ---------------------------------------------------------------------- pruning
def input_ceiling(net: Growing) -> Tensor:
    """:func:`dynamics.input_ceiling` of every neuron row (0 for a row without a dendrite):
    the most Eq. 4 can give it, every excitatory axon firing and no inhibition. The sums run
    over the live rows in ascending order, the order of the batched cycle's copy
    (``cycle.unfireable``), so both give the same bits."""
    c = net.config
    nt, dt, at = net.neurons, net.dendrites, net.axons
    dens = np.flatnonzero(dt.view("alive"))
    exc = np.flatnonzero(at.view("alive") & ~at.view("inhibitory"))
    position = np.full(dt.n, -1, dtype=np.int64)  # dendrite row -> index into dens
    position[dens] = np.arange(dens.size)
    t = torch.from_numpy
    return eq.input_ceiling(
        at.weight[t(exc)],
        t(position[at.view("target_dendrite")[exc]]),
        dt.weight[t(dens)],
        t(dt.view("owner")[dens]),
        nt.n,
        c.dendrite_threshold,
        c.dendrite_steepness,
    )


def unfireable_neurons(net: Growing) -> np.ndarray:
    """The rows of the neurons that their inputs cannot fire, ascending: neurons with a
    dendrite whose :func:`input_ceiling` is at most :func:`dynamics.firing_input` (Eq. 5's
    θ_j (1 − δ)), :func:`dynamics.cannot_fire`."""
    nt, dt = net.neurons, net.dendrites
    rows = torch.from_numpy(np.unique(dt.view("owner")[dt.view("alive")]))
    firing = eq.firing_input(nt.threshold[rows], nt.decay[rows])
    return rows.numpy()[eq.cannot_fire(input_ceiling(net)[rows], firing).numpy()]


def prune(net: Growing) -> None:
    """Sect. 5: remove connections that learning weakened below the thresholds, then what
    they leave useless (dendrites without axons, hidden neurons without any output), so that
    no index dangles. With ``prune_unfireable``, also the other excitatory axons of every
    neuron that its inputs could not fire after learning (:func:`unfireable_neurons`).
    Neurons left without input reconnect in ``connect_inputless``."""
    c = net.config
    dt, at = net.dendrites, net.axons
    # (found on the weights learning left, as the batched cycle's test found them)
    dead = unfireable_neurons(net) if c.prune_unfireable else None
    a_alive = at.alive[: at.n]
    weak = a_alive & ~at.local[: at.n] & (at.weight[: at.n] < c.prune_threshold)
    remove_axons(net, torch.nonzero(weak).flatten(), "weak_weight")
    weak_d = dt.alive[: dt.n] & (dt.weight[: dt.n] < c.dendrite_prune_threshold)
    remove_dendrites(net, torch.nonzero(weak_d).flatten(), "weak_weight")
    if dead is not None and dead.size:  # the axons of those neurons that are not weak
        into = at.view("alive") & ~at.view("inhibitory") & np.isin(at.view("target_neuron"), dead)
        remove_axons(net, torch.from_numpy(np.flatnonzero(into)), "neuron_cannot_fire")
    _remove_what_is_left_useless(net)


def _remove_what_is_left_useless(net: Growing) -> None:
    """After axons were removed: dendrites without any axon, then hidden neurons without any
    outgoing (non-local) axon, until none is left, so that no index dangles."""
    nt, dt, at = net.neurons, net.dendrites, net.axons
    while True:  # (row logic on numpy views, as in the growth rules)
        # dendrites that lost all axons
        fed = np.zeros(dt.n, dtype=bool)
        exc = at.view("alive") & ~at.view("inhibitory")
        fed[at.view("target_dendrite")[exc]] = True
        empty = np.flatnonzero(dt.view("alive") & ~fed)
        remove_dendrites(net, torch.from_numpy(empty), "no_axons")
        # hidden neurons whose every outgoing (non-local) axon is gone
        live = at.view("alive") & ~at.view("local")
        has_out = np.zeros(nt.n, dtype=bool)
        has_out[at.view("source")[live]] = True
        useless = np.flatnonzero(nt.view("alive") & (nt.view("kind") == HIDDEN) & ~has_out)
        if useless.size == 0:
            break
        remove_neurons(net, torch.from_numpy(useless), "no_output")


__all__ = [
    "Growing",
    "NEVER",
    "add_class_axon",
    "connect_inputless",
    "create_combination_neuron",
    "end_probation",
    "grow_from_reward_potential",
    "input_ceiling",
    "probation_end",
    "prune",
    "unfireable_neurons",
]
