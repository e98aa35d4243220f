"""Monitors: what the network's neurons fired, cycle by cycle, kept outside the network.

Like the spike and rate monitors of other spiking libraries (Brian2's ``SpikeMonitor``,
BindsNET's ``Monitor``), but fed explicitly: call :meth:`SpikeMonitor.record` (or
:meth:`RateMonitor.record`) with the network after each :meth:`Network.step`. Nothing hooks
into the network, so a monitor never changes what a run computes.

Neurons are named by their stable uid (``network.neurons.uid``), never by table row: rows move
when the tables are compacted after pruning and new neurons are appended as the network
grows, while a uid stays with its neuron for good and is never reused. A monitor's record of a
neuron that was pruned is therefore kept, and a neuron born during the recording simply starts
to appear.
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Iterator

import numpy as np

from .network import Network


class SpikeMonitor:
    """The uids of the neurons that fired (Eq. 5's spike of 1) in each recorded cycle.

    ``capacity``: how many of the latest recorded cycles to keep (a ring buffer); None keeps
    them all. A recorded cycle is ``network.cycle`` after the step, the number of cycles done.
    """

    def __init__(self, capacity: int | None = None) -> None:
        if capacity is not None and not (isinstance(capacity, int) and capacity >= 1):
            raise ValueError(f"capacity={capacity!r}: expected an int >= 1 or None (keep all)")
        self.capacity = capacity
        self._cycles: deque[int] = deque(maxlen=capacity)
        self._uids: deque[np.ndarray] = deque(maxlen=capacity)

    def record(self, network: Network) -> np.ndarray:
        """Store which live neurons spiked in the network's last cycle; returns their uids
        (ascending). Call once after each step: a cycle recorded twice, or an earlier cycle
        after a later one, raises ``ValueError``."""
        cycle = int(network.cycle)
        if self._cycles and cycle <= self._cycles[-1]:
            raise ValueError(
                f"network cycle {cycle}: expected one after the last recorded, {self._cycles[-1]}"
            )
        nt = network.neurons
        fired = (nt.view("spike") > 0) & nt.view("alive")
        uids = np.sort(nt.view("uid")[fired])  # (a copy: the table's memory changes next step)
        self._cycles.append(cycle)
        self._uids.append(uids)
        return uids

    def __len__(self) -> int:
        """Recorded cycles kept."""
        return len(self._cycles)

    def __iter__(self) -> Iterator[tuple[int, np.ndarray]]:
        """``(cycle, uids that fired)`` per kept cycle, oldest first."""
        return zip(self._cycles, self._uids, strict=True)

    @property
    def cycles(self) -> np.ndarray:
        """The kept cycles, oldest first."""
        return np.fromiter(self._cycles, dtype=np.int64, count=len(self._cycles))

    def events(self, since: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """All kept spikes as two equal-length arrays ``(cycle, uid)``, in time order; with
        ``since``, only those of cycles ``>= since``."""
        kept = [(c, u) for c, u in self if since is None or c >= since]
        if not kept:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        cycles = np.concatenate([np.full(len(u), c, np.int64) for c, u in kept])
        uids = np.concatenate([u for _, u in kept]).astype(np.int64, copy=False)
        return cycles, uids

    def spike_counts(self) -> Counter[int]:
        """uid → number of kept cycles in which it fired."""
        counts: Counter[int] = Counter()
        for _, uids in self:
            counts.update(uids.tolist())
        return counts

    def clear(self) -> None:
        self._cycles.clear()
        self._uids.clear()


class RateMonitor:
    """Each neuron's firing rate over the last ``window`` recorded cycles: spikes per cycle,
    ``count / recorded``, where ``recorded`` is the number of cycles in the window so far
    (``min(window, cycles recorded)``). A neuron born inside the window counts as silent
    before its birth; rates are given for the neurons alive at the last record.

    (The network's own activity trace φ_j is an exponential average; this is the plain
    windowed count that a raster shows.)"""

    def __init__(self, window: int) -> None:
        if not (isinstance(window, int) and window >= 1):
            raise ValueError(f"window={window!r}: expected an int >= 1 (cycles)")
        self.window = window
        self.spikes = SpikeMonitor(capacity=window)
        self._counts: Counter[int] = Counter()
        self._alive = np.zeros(0, np.int64)

    def record(self, network: Network) -> None:
        """Add the network's last cycle (call once after each step)."""
        if len(self.spikes) == self.window:  # the oldest cycle leaves the window
            _, leaving = next(iter(self.spikes))
            self._counts.subtract(leaving.tolist())
        self._counts.update(self.spikes.record(network).tolist())
        nt = network.neurons
        self._alive = np.sort(nt.view("uid")[nt.view("alive")])

    @property
    def recorded(self) -> int:
        """Cycles in the window so far."""
        return len(self.spikes)

    def rates(self) -> dict[int, float]:
        """uid → spikes per cycle over the window, for every neuron alive at the last record
        (an empty dict before the first record)."""
        n = self.recorded
        return {int(u): self._counts[int(u)] / n for u in self._alive} if n else {}

    def rate(self, uid: int) -> float:
        """One neuron's rate (a pruned or unknown uid: ``KeyError``)."""
        rates = self.rates()
        if uid not in rates:
            raise KeyError(f"uid {uid}: not a neuron alive at the last record")
        return rates[uid]


__all__ = ["RateMonitor", "SpikeMonitor"]
