"""Growable columnar tables: capacity doubling, stable uids, compaction without dangling ids."""

from __future__ import annotations

import copy
import math
import pickle

import torch
from netkit import many_hidden

from growsnn_torch import check_invariants
from growsnn_torch.tables import AxonTable, DendriteTable, NeuronTable


def test_capacity_doubles_so_appends_reallocate_only_logarithmically_often() -> None:
    table = DendriteTable()
    reallocations = 0
    storage = table.weight.data_ptr()
    capacities = [table.capacity]
    for k in range(10_000):
        table.add(owner=k % 7, weight=0.5, born=k)
        if table.weight.data_ptr() != storage:
            reallocations += 1
            storage = table.weight.data_ptr()
            capacities.append(table.capacity)
    assert table.n == 10_000 and table.capacity >= 10_000
    # 16 → 16384 is 10 doublings: O(log n), not one per append
    assert reallocations == math.ceil(math.log2(10_000 / 16))
    assert all(b == 2 * a for a, b in zip(capacities, capacities[1:], strict=False))
    assert table.capacity < 2 * 10_000
    # every row kept its values through the reallocations
    assert torch.equal(table.owner[: table.n], torch.arange(10_000) % 7)
    assert torch.equal(table.uid[: table.n], torch.arange(10_000))


def test_uids_are_stable_and_never_reused_after_kill_and_compact() -> None:
    table = NeuronTable()
    for k in range(40):
        table.add(layer=1, kind=1, threshold=0.9, decay=0.5, position=k / 40, born=0)
    table.kill(torch.arange(0, 40, 2))
    survivors = table.uid[table.alive_rows()].clone()
    positions = table.position[table.alive_rows()].clone()
    mapping = table.compact()
    assert table.n == 20 and table.num_alive == 20
    assert torch.equal(table.uid[:20], survivors)  # the same uid on the same neuron
    assert torch.equal(table.position[:20], positions)
    assert mapping[0::2].eq(-1).all() and torch.equal(mapping[1::2], torch.arange(20))
    new = [table.add(layer=1, kind=1, threshold=0.9, decay=0.5, position=0, born=1)]
    assert int(table.uid[new[0]]) == 40  # not a reused 0, 2, ...
    assert table.uid[: table.n].unique().numel() == table.n


def test_compaction_zeroes_the_spare_rows() -> None:
    table = AxonTable()
    for k in range(20):
        table.add(
            source=k,
            target_neuron=k + 1,
            target_dendrite=k,
            weight=0.7,
            inhibitory=False,
            local=False,
            born=0,
        )
    table.kill(torch.arange(10))
    table.compact()
    assert table.n == 10
    for name in table.column_dtypes():
        assert not getattr(table, name)[10:].any(), name


def test_rows_of_uids_finds_live_rows_and_refuses_dead_or_unknown_uids() -> None:
    table = DendriteTable()
    assert table.rows_of_uids(torch.tensor([0, 3])).tolist() == [-1, -1]  # empty table
    for k in range(8):
        table.add(owner=0, weight=0.1, born=k)
    table.kill(torch.tensor([2, 5]))
    table.compact()  # rows 0 1 3 4 6 7 -> 0..5
    query = torch.tensor([7, 0, 2, 5, 99, 3])
    assert table.rows_of_uids(query).tolist() == [5, 0, -1, -1, -1, 2]
    assert torch.equal(
        table.uid[table.rows_of_uids(torch.tensor([1, 4, 6]))], torch.tensor([1, 4, 6])
    )


def test_network_compaction_after_many_prunes_remaps_every_reference() -> None:
    """Grow 40 hidden neurons, prune most of them, compact: no index dangles."""
    net, hidden = many_hidden(40)
    net.step(torch.zeros(2), 0.0)
    check_invariants(net)
    keep = hidden[::5]
    keep_uids = net.neurons.uid[keep].clone()
    keep_pos = net.neurons.position[keep].clone()
    rows_before = {t: getattr(net, t).n for t in ("neurons", "dendrites", "axons")}
    # weaken the axons out of every other hidden neuron below the prune threshold
    a = net.axons
    rows = a.alive_rows()
    doomed = torch.tensor([h for h in hidden if h not in keep])
    out_of = rows[torch.isin(a.source[rows], doomed) & ~a.local[rows]]
    a.weight[out_of] = 0.0
    net.step(torch.zeros(2), 0.0)
    assert net.events.count("neuron_removed", "no_output") == len(doomed)
    for name, before in rows_before.items():
        assert getattr(net, name).n < before, f"{name} table was not compacted"
    check_invariants(net)
    rows = net.neurons.rows_of_uids(keep_uids)
    assert (rows >= 0).all()
    assert torch.equal(net.neurons.position[rows], keep_pos)
    # the survivors still feed the outputs through their axons, and the run goes on
    for r in rows.tolist():
        live = net.axons.alive_rows()
        out = live[(net.axons.source[live] == r) & ~net.axons.inhibitory[live]]
        assert out.numel() == 1 and int(net.axons.target_neuron[out]) in (2, 3)
    for _ in range(50):
        net.step(torch.rand(2), 0.5)
    check_invariants(net)


def test_numpy_views_share_the_columns_memory_after_growth_and_in_copies() -> None:
    """Table.view keeps each column's numpy array: it must follow the column when the table
    grows (new tensors) and not leak into a copy (whose columns are other tensors)."""
    t = AxonTable()
    row = {"target_neuron": 2, "target_dendrite": 0, "weight": 0.5, "inhibitory": False}
    t.add(source=1, local=False, born=0, **row)
    assert t.view("source").tolist() == [1]
    for k in range(40):  # past the first capacity: the columns are replaced
        t.add(source=k, local=False, born=0, **row)
    assert t.capacity > 16
    t.view("source")[0] = 7  # writes the column itself
    assert int(t.source[0]) == 7 and t.view("source").tolist() == t.source[: t.n].tolist()
    clone = copy.deepcopy(t)
    clone.view("source")[0] = 9
    assert int(clone.source[0]) == 9 and int(t.source[0]) == 7
    assert pickle.loads(pickle.dumps(t)).view("source").tolist() == t.source[: t.n].tolist()
    unpickled = AxonTable.__new__(AxonTable)  # a table pickled before the cache existed
    unpickled.__setstate__({k: v for k, v in t.__dict__.items() if k != "_arrays"})
    assert unpickled.view("source").tolist() == t.source[: t.n].tolist()
    assert "_arrays" not in repr(t)
