"""The network's cost per run-cycle in a population, against one network stepped alone.

    python bench/population.py [--quick]

Prints, for populations of N = 1, 10, 25 and 50 networks, the median µs of one
``Population.step`` divided by N, next to the median µs of ``Network.step`` of one of the
same networks alone, and their ratio (alone / per run-cycle), all measured in this run
(blocks interleaved: alone, then each N, repeated), and the mean µs per run-cycle with
the slowest cycles in (growth, re-packs). Two sizes:

- ``robot``: the robot experiment's network (``reproduce.config.robot_network``), grown
  live for some cycles from a reward like the robot's (mostly small and positive, a −1
  collision now and then), then timed with growth, pruning and class axons still on (the
  structural events, and the slot rewrites and re-packs they cause, are in the figure);
- ``paper``: networks grown fast (low θ_R) to the paper's size (~40 neurons, ~300 axons,
  ``bench/numpy_reference.grow_network``), then timed frozen (the cycle alone).

Single-threaded torch, as in a worker. Nothing here asserts a speed.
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

from numpy_reference import grow_network  # noqa: E402

from growsnn_torch import Network, NetworkConfig, Population, warm_up  # noqa: E402
from growsnn_torch import checkpoint as ck  # noqa: E402
from reproduce.config import robot_network  # noqa: E402

SIZES = (1, 10, 25, 50)


def _copy(net: Network) -> Network:
    """An independent copy of ``net`` (through its checkpoint)."""
    return ck.from_bytes(ck.to_bytes(net))


def robot_rewards(out: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    """A reward like the robot's (docs/sim.md): mostly small and positive while the outputs
    drive forward, −1 for a collision now and then (one in 500 cycles)."""
    n = out.shape[0]
    drive = out[:, 0] + out[:, 2] - out[:, 1] - out[:, 3]
    reward = (0.1 + 0.1 * drive + 0.1 * (torch.rand(n, generator=gen) - 0.5)).clamp(-1, 1)
    reward[torch.rand(n, generator=gen) < 0.002] = -1.0
    return reward


def grown_robot_networks(count: int, cycles: int) -> list[Network]:
    """``count`` robot networks grown live for ``cycles`` cycles (inputs held for 7 cycles,
    :func:`robot_rewards`)."""
    nets = [Network.initial(robot_network(), seed=s) for s in range(count)]
    pop = Population(nets)
    gen = torch.Generator().manual_seed(1)
    x = torch.rand(count, 12, generator=gen)
    reward = torch.zeros(count)
    for t in range(cycles):
        if t % 7 == 0:
            x = torch.rand(count, 12, generator=gen)
        reward = robot_rewards(pop.step(x, reward.tolist()), gen)
    return [_copy(pop.network(i)) for i in range(count)]


def paper_networks(count: int) -> list[Network]:
    return [grow_network(seed=s, config=NetworkConfig(theta_R_positive=2.0, theta_R_negative=2.0))
            for s in range(count)]  # fmt: skip


def _inputs(n: int, cycles: int, seed: int) -> list[torch.Tensor]:
    """Input currents held for 7 cycles."""
    gen = torch.Generator().manual_seed(seed)
    held = [torch.rand(n, 12, generator=gen) for _ in range(cycles // 7 + 1)]
    return [held[t // 7] for t in range(cycles)]


def measure(templates: list[Network], cycles: int, repeats: int) -> dict:
    """µs per run-cycle of populations of each size (members: copies of ``templates`` in
    turn), and µs per cycle of one template stepped alone, blocks interleaved."""
    clock = time.perf_counter
    pops = {n: Population([_copy(templates[i % len(templates)]) for i in range(n)]) for n in SIZES}
    alone = _copy(templates[0])
    times: dict[object, list[float]] = {n: [] for n in SIZES}
    times["alone"] = []
    structure = {n: 0 for n in SIZES}
    out_repacks: dict[int, tuple[int, int]] = {}
    gen = torch.Generator().manual_seed(2)
    for rep in range(repeats):
        currents, reward = _inputs(1, cycles, rep), 0.0
        for t in range(cycles):
            t0 = clock()
            out = alone.step(currents[t][0], reward)
            times["alone"].append(clock() - t0)
            reward = float(robot_rewards(out.view(1, -1), gen)[0])
        for n, pop in pops.items():
            currents, rewards = _inputs(n, cycles, rep), [0.0] * n
            events = sum(pop.network(i).events.total for i in range(n))
            for t in range(cycles):
                t0 = clock()
                out = pop.step(currents[t], rewards)
                times[n].append(clock() - t0)
                rewards = robot_rewards(out, gen).tolist()
            structure[n] += sum(pop.network(i).events.total for i in range(n)) - events
    for n, pop in pops.items():
        out_repacks[n] = (pop.repacks - 1, pop.slot_writes)
    warm = cycles // 10
    out = {"alone": statistics.median(times["alone"][warm:]) * 1e6}
    out["mean_alone"] = statistics.fmean(times["alone"][warm:]) * 1e6
    for n in SIZES:
        out[n] = statistics.median(times[n][warm:]) * 1e6 / n
        out[f"mean_{n}"] = statistics.fmean(times[n][warm:]) * 1e6 / n
        out[f"events_{n}"] = structure[n] / (cycles * repeats)
        out[f"repacks_{n}"] = out_repacks[n]
    summary = templates[0].summary()
    out["neurons"] = summary.neurons
    out["axons"] = summary.excitatory_axons + summary.inhibitory_axons
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="few cycles (a smoke run)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    warm_up(robot_network())
    cycles, repeats, grow = (60, 2, 100) if args.quick else (400, 5, 600)
    rows = {
        "robot (live growth)": measure(grown_robot_networks(10, grow), cycles, repeats),
        "paper (frozen, ~40 neurons)": measure(paper_networks(3 if args.quick else 10), cycles,
                                               repeats),
    }  # fmt: skip
    print(f"µs per run-cycle; {cycles} cycles × {repeats} blocks, medians, 1 torch thread")
    head = "size".ljust(30) + "alone".rjust(9)
    head += "".join(f"  N={n}".rjust(9) + "ratio".rjust(7) for n in SIZES)
    print(head)
    for name, r in rows.items():
        line = name.ljust(30) + f"{r['alone']:9.1f}"
        line += "".join(f"{r[n]:9.1f}{r['alone'] / r[n]:6.1f}x" for n in SIZES)
        print(line)
        means = "".join(
            f"{r[f'mean_{n}']:9.1f}{r['mean_alone'] / r[f'mean_{n}']:6.1f}x" for n in SIZES
        )
        print("  mean".ljust(30) + f"{r['mean_alone']:9.1f}" + means)
        events = ", ".join(
            f"N={n}: {r[f'events_{n}']:.2f} ({r[f'repacks_{n}'][0]} re-packs,"
            f" {r[f'repacks_{n}'][1]} slot writes)"
            for n in SIZES
        )
        print(
            f"  (template: {r['neurons']} neurons, {r['axons']} axons;"
            f" events per batch cycle {events})"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
