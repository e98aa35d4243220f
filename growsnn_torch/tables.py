"""Growable columnar tables: one 1-D torch tensor per attribute, no Python object per row.

A table holds ``n`` rows in tensors of ``capacity`` entries; appending beyond capacity
doubles it (amortised O(1) per row). Each row carries a stable ``uid`` that never changes
and is never reused; rows themselves may move when :meth:`Table.compact` drops dead rows,
which returns the old-row → new-row map so that referencing tables can be remapped and no
index dangles. Rows ``[n, capacity)`` are spare.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, fields

import numpy as np
import torch
from torch import Tensor

_MIN_CAPACITY = 16


@dataclass
class Table:
    """Base of the neuron, dendrite and axon tables (see the subclasses for columns)."""

    capacity: int = _MIN_CAPACITY
    n: int = 0
    next_uid: int = 0
    uid: Tensor = field(default_factory=lambda: torch.empty(0, dtype=torch.int64))
    alive: Tensor = field(default_factory=lambda: torch.empty(0, dtype=torch.bool))
    # per column: (the column tensor, its numpy array over the whole capacity); see _array
    _arrays: dict[str, tuple[Tensor, np.ndarray]] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        if self.uid.numel() == 0:
            for name, dtype in self.column_dtypes().items():
                setattr(self, name, torch.zeros(self.capacity, dtype=dtype))

    def __getstate__(self) -> dict:
        # A copy (copy.deepcopy, pickle) makes new column tensors; arrays cached for the old
        # ones would not share their memory, so the copy starts without any.
        return {**self.__dict__, "_arrays": {}}

    def __setstate__(self, state: dict) -> None:
        # (a table pickled before the cache existed has no "_arrays")
        self.__dict__.update({"_arrays": {}, **state})

    @classmethod
    def column_dtypes(cls) -> dict[str, torch.dtype]:
        """Name → dtype of every per-row column, in declaration order."""
        out: dict[str, torch.dtype] = {"uid": torch.int64, "alive": torch.bool}
        for f in fields(cls):
            if f.name in ("capacity", "n", "next_uid", "uid", "alive", "_arrays"):
                continue
            out[f.name] = _COLUMN_DTYPES[f.name]
        return out

    def columns(self) -> dict[str, Tensor]:
        """The live part (rows ``[0, n)``) of every column, as views."""
        return {name: getattr(self, name)[: self.n] for name in self.column_dtypes()}

    @property
    def num_alive(self) -> int:
        return int(np.count_nonzero(self.view("alive")))

    def view(self, name: str) -> np.ndarray:
        """The live part (rows ``[0, n)``) of column ``name`` as a numpy array sharing its
        memory: for row queries in Python."""
        return self._array(name)[: self.n]

    def item(self, name: str, row: int) -> int | float | bool:
        """Column ``name`` at ``row`` as a Python number, read through the cached numpy
        array."""
        return self._array(name)[row].item()

    def _array(self, name: str) -> np.ndarray:
        """Column ``name`` over its whole capacity as a numpy array sharing its memory.

        The array is kept with the tensor it was made from and made again only when the
        column is another tensor (``_reserve`` replaces the columns when the table grows;
        nothing resizes a column in place)."""
        column = getattr(self, name)
        cached = self._arrays.get(name)
        if cached is None or cached[0] is not column:
            cached = (column, column.numpy())
            self._arrays[name] = cached
        return cached[1]

    def alive_rows(self) -> Tensor:
        """Row indices of the live rows, ascending."""
        return torch.nonzero(self.alive[: self.n]).flatten()

    def _reserve(self, extra: int) -> None:
        needed = self.n + extra
        if needed <= self.capacity:
            return
        new_capacity = self.capacity
        while new_capacity < needed:
            new_capacity *= 2
        for name, dtype in self.column_dtypes().items():
            old = getattr(self, name)
            grown = torch.zeros(new_capacity, dtype=dtype)
            grown[: self.n] = old[: self.n]
            setattr(self, name, grown)
        self.capacity = new_capacity

    def _new_rows(self, count: int) -> Tensor:
        """Append ``count`` zero-initialised live rows; returns their row indices."""
        self._reserve(count)
        rows = torch.arange(self.n, self.n + count, dtype=torch.int64)
        for name in self.column_dtypes():
            getattr(self, name)[rows] = 0
        self.uid[rows] = torch.arange(self.next_uid, self.next_uid + count, dtype=torch.int64)
        self.alive[rows] = True
        self.n += count
        self.next_uid += count
        return rows

    def _append(self, **values: float | int | bool) -> int:
        """Append one live row holding ``values`` (0 in the columns not named); returns its
        row. Each column's element is written through its numpy view (the tensor's own
        memory). The values are cast to the column's dtype as torch casts them (a float is
        rounded to float32 once), so the bits are the same."""
        self._reserve(1)
        row = self.n
        values = {"uid": self.next_uid, "alive": True, **values}
        for name in _column_names(type(self)):
            self._array(name)[row] = values.get(name, 0)
        self.n += 1
        self.next_uid += 1
        return row

    def kill(self, rows: Tensor) -> None:
        """Mark rows dead (they stay until :meth:`compact`)."""
        self.alive[rows] = False

    def compact(self) -> Tensor:
        """Drop dead rows; returns ``old_row → new_row`` (``-1`` for dropped rows)."""
        keep = self.alive[: self.n]
        mapping = torch.full((self.n,), -1, dtype=torch.int64)
        kept = torch.nonzero(keep).flatten()
        mapping[kept] = torch.arange(kept.numel(), dtype=torch.int64)
        for name in self.column_dtypes():
            col = getattr(self, name)
            col[: kept.numel()] = col[kept].clone()
            col[kept.numel() : self.n] = 0
        self.n = kept.numel()
        return mapping

    def rows_of_uids(self, uids: Tensor) -> Tensor:
        """Row index of each uid (``-1`` if it is not a live row)."""
        live = self.alive_rows()
        table_uids = self.uid[live]
        order = torch.argsort(table_uids)
        sorted_uids = table_uids[order]
        pos = torch.searchsorted(sorted_uids, uids).clamp(max=max(sorted_uids.numel() - 1, 0))
        found = sorted_uids.numel() > 0
        out = torch.full_like(uids, -1)
        if found:
            hit = sorted_uids[pos] == uids
            out[hit] = live[order[pos[hit]]]
        return out


@functools.cache
def _column_names(cls: type[Table]) -> tuple[str, ...]:
    """:meth:`Table.column_dtypes`'s names, computed once per table class."""
    return tuple(cls.column_dtypes())


# Column dtypes of all tables (one place, so that checkpoints and tables agree).
_COLUMN_DTYPES: dict[str, torch.dtype] = {
    # neurons
    "layer": torch.int64,
    "kind": torch.int8,
    "potential": torch.float32,
    "threshold": torch.float32,
    "decay": torch.float32,
    "spike": torch.float32,
    "activity": torch.float32,
    "reward": torch.float32,
    "reward_potential": torch.float32,
    "position": torch.float32,
    "born": torch.int64,
    # dendrites
    "owner": torch.int64,
    "weight": torch.float32,
    "output": torch.float32,
    # axons
    "source": torch.int64,
    "target_dendrite": torch.int64,
    "target_neuron": torch.int64,
    "inhibitory": torch.bool,
    "local": torch.bool,
    "combination": torch.bool,
    "joins": torch.bool,
    # dendrites and axons: the eligibility trace of NetworkConfig.punishment_trace_decay
    "eligibility": torch.float32,
    # axons: NetworkConfig.class_axon_probation_cycles
    "on_probation": torch.bool,
    "probation_trace": torch.float32,
    "probation_credit": torch.float32,
}

INPUT, HIDDEN, OUTPUT = 0, 1, 2
"""Values of the neuron ``kind`` column."""


@dataclass
class NeuronTable(Table):
    """Neurons: layer, potential P_j, threshold θ_j, decay δ, spike, recent activity φ_j,
    reward ρ_j, reward potential R_j, relative position in the layer, birth cycle."""

    layer: Tensor = field(default_factory=lambda: torch.empty(0))
    kind: Tensor = field(default_factory=lambda: torch.empty(0))
    potential: Tensor = field(default_factory=lambda: torch.empty(0))
    threshold: Tensor = field(default_factory=lambda: torch.empty(0))
    decay: Tensor = field(default_factory=lambda: torch.empty(0))
    spike: Tensor = field(default_factory=lambda: torch.empty(0))
    activity: Tensor = field(default_factory=lambda: torch.empty(0))
    reward: Tensor = field(default_factory=lambda: torch.empty(0))
    reward_potential: Tensor = field(default_factory=lambda: torch.empty(0))
    position: Tensor = field(default_factory=lambda: torch.empty(0))
    born: Tensor = field(default_factory=lambda: torch.empty(0))

    def add(
        self,
        *,
        layer: int,
        kind: int,
        threshold: float,
        decay: float,
        position: float,
        born: int,
    ) -> int:
        """Append one neuron at rest; returns its row."""
        return self._append(
            layer=layer,
            kind=kind,
            threshold=threshold,
            decay=decay,
            position=position,
            born=born,
        )


@dataclass
class DendriteTable(Table):
    """Dendrites: owner neuron row, weight w_d, last output O_d, recent activity φ_d, birth,
    eligibility trace (``NetworkConfig.punishment_trace_decay``), and whether the dendrite
    records a combination (Sect. 5: "each of the new axons is connected to its own dendrite
    to record the combination")."""

    owner: Tensor = field(default_factory=lambda: torch.empty(0))
    weight: Tensor = field(default_factory=lambda: torch.empty(0))
    output: Tensor = field(default_factory=lambda: torch.empty(0))
    activity: Tensor = field(default_factory=lambda: torch.empty(0))
    born: Tensor = field(default_factory=lambda: torch.empty(0))
    combination: Tensor = field(default_factory=lambda: torch.empty(0))
    eligibility: Tensor = field(default_factory=lambda: torch.empty(0))

    def add(self, *, owner: int, weight: float, born: int, combination: bool = False) -> int:
        """Append one dendrite on neuron row ``owner``; returns its row. ``combination``
        marks a dendrite that records one source of a stored activation combination."""
        return self._append(owner=owner, weight=weight, born=born, combination=combination)


@dataclass
class AxonTable(Table):
    """Axons: source neuron row, target dendrite row (-1 for inhibitory axons), target
    neuron row, weight w_a, sign, local-inhibition flag, birth cycle, joining flag,
    eligibility trace (``NetworkConfig.punishment_trace_decay``), and for
    ``NetworkConfig.class_axon_probation_cycles`` whether it is a class axon still on
    probation, the trace of its own activity and its own credit since it was made (both
    kept for every excitatory axon while the rule is on; only a probation's end reads
    the credit)."""

    source: Tensor = field(default_factory=lambda: torch.empty(0))
    target_dendrite: Tensor = field(default_factory=lambda: torch.empty(0))
    target_neuron: Tensor = field(default_factory=lambda: torch.empty(0))
    weight: Tensor = field(default_factory=lambda: torch.empty(0))
    inhibitory: Tensor = field(default_factory=lambda: torch.empty(0))
    local: Tensor = field(default_factory=lambda: torch.empty(0))
    born: Tensor = field(default_factory=lambda: torch.empty(0))
    joins: Tensor = field(default_factory=lambda: torch.empty(0))
    eligibility: Tensor = field(default_factory=lambda: torch.empty(0))
    on_probation: Tensor = field(default_factory=lambda: torch.empty(0))
    probation_trace: Tensor = field(default_factory=lambda: torch.empty(0))
    probation_credit: Tensor = field(default_factory=lambda: torch.empty(0))

    def add(
        self,
        *,
        source: int,
        target_neuron: int,
        target_dendrite: int,
        weight: float,
        inhibitory: bool,
        local: bool,
        born: int,
        joins: bool = False,
        on_probation: bool = False,
    ) -> int:
        """Append one axon; ``target_dendrite`` is -1 for an inhibitory axon. ``joins`` marks
        the axon that joins a new combination neuron to the dendrite it was grown from,
        ``on_probation`` a class axon that must earn its place."""
        return self._append(
            source=source,
            target_neuron=target_neuron,
            target_dendrite=target_dendrite,
            weight=weight,
            inhibitory=inhibitory,
            local=local,
            born=born,
            joins=joins,
            on_probation=on_probation,
        )


__all__ = ["AxonTable", "DendriteTable", "HIDDEN", "INPUT", "NeuronTable", "OUTPUT", "Table"]
