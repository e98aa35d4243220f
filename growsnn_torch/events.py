"""The growth and pruning event log: every structural change, with cycle, kind, reason, ids."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

EventKind = Literal[
    "neuron_created",
    "neuron_removed",
    "dendrite_created",
    "dendrite_removed",
    "axon_created",
    "axon_removed",
    "layer_created",
    "ceiling_reached",
]


@dataclass(frozen=True)
class GrowthEvent:
    """One structural change. ``uids`` are stable ids of the rows involved (see tables.py):
    for axons ``(axon, source neuron, target neuron)``, for dendrites ``(dendrite, owner)``,
    for neurons ``(neuron,)``, for layers ``(new layer index,)``."""

    cycle: int
    kind: EventKind
    reason: str
    uids: tuple[int, ...]


class EventLog:
    """Append-only list of :class:`GrowthEvent` with counters per kind."""

    def __init__(self) -> None:
        self._events: list[GrowthEvent] = []

    def record(self, cycle: int, kind: EventKind, reason: str, uids: tuple[int, ...]) -> None:
        self._events.append(GrowthEvent(cycle, kind, reason, uids))

    def __len__(self) -> int:
        return len(self._events)

    def __iter__(self):
        return iter(self._events)

    def __getitem__(self, index: int) -> GrowthEvent:
        return self._events[index]

    def count(self, kind: EventKind, reason: str | None = None) -> int:
        return sum(
            1 for e in self._events if e.kind == kind and (reason is None or e.reason == reason)
        )

    def to_records(self) -> list[dict]:
        return [asdict(e) | {"uids": list(e.uids)} for e in self._events]

    @classmethod
    def from_records(cls, records: list[dict]) -> EventLog:
        log = cls()
        for r in records:
            log.record(
                int(r["cycle"]), r["kind"], str(r["reason"]), tuple(int(u) for u in r["uids"])
            )
        return log

    def write_jsonl(self, path: str | Path) -> None:
        """One JSON object per line (the tracking layer stores this as an artifact)."""
        with open(path, "w", encoding="utf-8") as fh:
            for rec in self.to_records():
                fh.write(json.dumps(rec) + "\n")


__all__ = ["EventKind", "EventLog", "GrowthEvent"]
