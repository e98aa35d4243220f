"""The cost of a population's slot bookkeeping: one run's slot write, and a re-pack of all runs.

    python bench/slots.py [--quick]

Grows 50 robot-size networks live (``bench/population.grown_robot_networks``, 2000 cycles),
steps them once as a population, then times, interleaved and repeated, a re-pack
(``slots.build_slots`` of every run's current topology: new capacities, new slots and a
write of each run into fresh padding) and a rewrite of every run's slots in turn
(``PopulationSlots.write`` of an unchanged topology). Prints the medians: ms per re-pack and
µs per write. A re-pack is a batch's slowest kind of cycle (its p99.9 at N = 50) and a
write follows every structural change of a run. Single-threaded torch. Nothing here asserts
a speed.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(1, str(HERE.parent))  # reproduce/ when not installed

from population import grown_robot_networks  # noqa: E402

from growsnn_torch import Population  # noqa: E402
from growsnn_torch.slots import PopulationSlots, build_slots  # noqa: E402


def measure(pop: Population, repeats: int) -> tuple[float, float]:
    """Median ms of one re-pack of ``pop``'s runs, and median µs of one run's slot write."""
    n = len(pop)
    topologies = [m.compiled_topology() for m in pop.members]
    starts = [pop._starts_of(r) for r in range(n)]
    capacities = [m.neurons.capacity for m in pop.members]
    storage = pop.storage

    def repack() -> PopulationSlots:
        return build_slots(topologies, starts, capacities, pop.config, pop.constants,
                           storage["neurons"], storage["dendrites"], storage["axons"],
                           pop._caps)  # fmt: skip

    packs, writes = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        slots = repack()
        packs.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for r in range(n):
            slots.write(r, topologies[r], starts[r], capacities[r], storage["neurons"])
        writes.append((time.perf_counter() - t0) / n)
    return statistics.median(packs) * 1e3, statistics.median(writes) * 1e6


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="few runs and cycles (a smoke run)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    runs, cycles, repeats = (5, 100, 3) if args.quick else (50, 2000, 15)
    pop = Population(grown_robot_networks(runs, cycles))
    pop.step(torch.zeros(runs, pop.config.n_inputs), [0.0] * runs)
    layers = max(m.compiled_topology().arrays.counts.shape[1] for m in pop.members)
    pack_ms, write_us = measure(pop, repeats)
    print(f"{runs} runs grown {cycles} cycles (up to {layers} non-input layers), "
          f"{repeats} repeats, medians, 1 torch thread")  # fmt: skip
    print(f"re-pack {pack_ms:.2f} ms  slot write {write_us:.1f} µs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
