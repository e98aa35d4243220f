"""The growth and pruning event log: every structural change, with cycle, kind, reason, ids."""

from __future__ import annotations

import json
from collections import Counter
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
    """Append-only list of :class:`GrowthEvent` with counters per kind.

    With ``max_events`` set, the log keeps the first ``max_events`` events (the history of how
    the network was built) and from then on only counts the others per (kind, reason), so
    that a run of millions of cycles with structural churn has bounded memory. A
    ``ceiling_reached`` event is always kept. :attr:`total` counts every event ever recorded
    (kept or not) and :meth:`count` stays exact.
    """

    def __init__(self, max_events: int | None = None) -> None:
        if max_events is not None and (isinstance(max_events, bool) or max_events < 0):
            raise ValueError(f"max_events={max_events!r}; expected None or an integer >= 0")
        self.max_events = max_events
        self._events: list[GrowthEvent] = []
        self._dropped: Counter[tuple[str, str]] = Counter()
        self.total = 0

    def record(self, cycle: int, kind: EventKind, reason: str, uids: tuple[int, ...]) -> None:
        self.total += 1
        full = self.max_events is not None and len(self._events) >= self.max_events
        if full and kind != "ceiling_reached":
            self._dropped[(kind, reason)] += 1
            return
        self._events.append(GrowthEvent(cycle, kind, reason, uids))

    def __len__(self) -> int:
        """Events kept (see :attr:`total` for all recorded)."""
        return len(self._events)

    def __iter__(self):
        return iter(self._events)

    def __getitem__(self, index: int) -> GrowthEvent:
        return self._events[index]

    @property
    def dropped(self) -> int:
        """Events counted but not kept because the log was full."""
        return self.total - len(self._events)

    def dropped_counts(self) -> list[list]:
        """``[[kind, reason, n], ...]`` of the events not kept (for checkpoints)."""
        return [[k, r, n] for (k, r), n in sorted(self._dropped.items())]

    def count(self, kind: EventKind, reason: str | None = None) -> int:
        kept = sum(
            1 for e in self._events if e.kind == kind and (reason is None or e.reason == reason)
        )
        return kept + sum(
            n for (k, r), n in self._dropped.items() if k == kind and reason in (None, r)
        )

    def to_records(self) -> list[dict]:
        return [asdict(e) | {"uids": list(e.uids)} for e in self._events]

    @classmethod
    def from_records(
        cls,
        records: list[dict],
        max_events: int | None = None,
        dropped: list[list] | None = None,
    ) -> EventLog:
        """Rebuild a log from :meth:`to_records` (and :meth:`dropped_counts`)."""
        log = cls(max_events)
        # the kept events are restored as they were, whatever the limit
        log._events = [
            GrowthEvent(
                int(r["cycle"]), r["kind"], str(r["reason"]), tuple(int(u) for u in r["uids"])
            )
            for r in records
        ]
        log.total = len(log._events)
        for kind, reason, n in dropped or ():
            log._dropped[(str(kind), str(reason))] += int(n)
            log.total += int(n)
        return log

    def write_jsonl(self, path: str | Path) -> None:
        """One JSON object per line (the tracking layer stores this as an artifact)."""
        with open(path, "w", encoding="utf-8") as fh:
            for rec in self.to_records():
                fh.write(json.dumps(rec) + "\n")


__all__ = ["EventKind", "EventLog", "GrowthEvent"]
