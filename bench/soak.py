"""Long-run health of the network: 10^6 cycles of random inputs and rewards.

    python bench/soak.py                        # 3 modes x 10^6 cycles (~0.5 ms/cycle each)
    python bench/soak.py --cycles 20000 --modes random --out bench/out

Modes: ``random`` (held random input patterns, a random reward held for 1-50 cycles),
``plus`` (reward stuck at +1), ``minus`` (reward stuck at -1). Each mode drives one network
built from ``NetworkConfig`` (defaults, except the size ceiling given by ``--max-neurons`` /
``--max-axons``) and checks, while it runs:

- every cycle: the output spikes are 0 or 1 (a NaN or Inf in a potential shows up here);
- every ``--check-every`` cycles and at the end: ``growsnn_torch.check_invariants`` (no dangling
  index, feed-forward, weights finite and in [0, 1], all state finite, neuron ceiling held);
- the live size never exceeds the ceiling, ``ceiling_reached`` is logged at most once, and
  the run goes on after it; table capacities and the resident memory are sampled.

Prints one JSON document per mode and writes them to ``OUT/soak.json``. The numbers recorded
in docs/reliability.md come from this script; tests/test_soak.py runs the same code small.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # growsnn_torch when not installed

from growsnn_torch import Network, NetworkConfig, check_invariants  # noqa: E402

MODES = ("random", "plus", "minus")


def rss_mb() -> float:
    """Current resident memory of this process in MB (Linux /proc; nan elsewhere)."""
    try:
        with open("/proc/self/statm") as fh:
            pages = int(fh.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 1e6
    except (OSError, ValueError, IndexError):
        return math.nan


def soak(
    mode: str,
    cycles: int,
    seed: int = 0,
    max_neurons: int = 200,
    max_axons: int = 20_000,
    check_every: int = 10_000,
    samples: int = 20,
) -> dict:
    """Drive one network for ``cycles`` cycles in ``mode``; raise on any broken promise.

    Returns the figures: wall time, sizes, ceiling event, capacities, memory samples."""
    if mode not in MODES:
        raise ValueError(f"mode={mode!r}: expected one of {MODES}")
    config = NetworkConfig(max_neurons=max_neurons, max_axons=max_axons)
    net = Network.initial(config, seed=seed)
    gen = torch.Generator().manual_seed(seed + 1)
    n = config.n_inputs
    fixed = {"plus": 1.0, "minus": -1.0}.get(mode)
    reward = fixed if fixed is not None else 0.0
    hold = 0
    pattern = torch.zeros(n)
    peak = {"neurons": 0, "axons": 0, "dendrites": 0}
    sample_every = max(1, cycles // samples)
    memory: list[tuple[int, float]] = [(0, rss_mb())]
    checks = 0
    t0 = time.perf_counter()
    for t in range(cycles):
        if t % 37 == 0:
            pattern = torch.rand(n, generator=gen) * (torch.rand(n, generator=gen) < 0.6)
        if fixed is None:
            if hold == 0:
                reward = float(torch.rand((), generator=gen)) * 2.0 - 1.0
                hold = int(torch.randint(1, 51, (), generator=gen))
            hold -= 1
        spikes = net.step(pattern, reward)
        if not bool(((spikes == 0) | (spikes == 1)).all()):
            raise AssertionError(f"cycle {t}: output spikes {spikes.tolist()} are not 0/1")
        if (t + 1) % check_every == 0 or t == cycles - 1:
            check_invariants(net)
            checks += 1
            s = net.summary()
            peak["neurons"] = max(peak["neurons"], s.neurons)
            peak["axons"] = max(peak["axons"], s.excitatory_axons + s.inhibitory_axons)
            peak["dendrites"] = max(peak["dendrites"], s.excitatory_dendrites)
            if s.neurons > max_neurons or net.axons.num_alive > max_axons:
                raise AssertionError(f"cycle {t}: size {s} above the ceiling")
        if (t + 1) % sample_every == 0:
            memory.append((t + 1, rss_mb()))
    wall = time.perf_counter() - t0
    ceiling = [e for e in net.events if e.kind == "ceiling_reached"]
    if len(ceiling) > 1:
        raise AssertionError(f"ceiling_reached logged {len(ceiling)} times")
    s = net.summary()
    return {
        "mode": mode,
        "cycles": cycles,
        "seed": seed,
        "max_neurons": max_neurons,
        "max_axons": max_axons,
        "wall_s": wall,
        "ms_per_cycle": 1000.0 * wall / cycles,
        "invariant_checks": checks,
        "final": {
            "neurons": s.neurons,
            "hidden_neurons": s.hidden_neurons,
            "layers": s.layers,
            "excitatory_axons": s.excitatory_axons,
            "inhibitory_axons": s.inhibitory_axons,
            "dendrites": s.excitatory_dendrites,
        },
        "peak": peak,
        "ceiling_reached_at": ceiling[0].cycle if ceiling else None,
        "ceiling_events": len(ceiling),
        "capacity": {
            "neurons": net.neurons.capacity,
            "dendrites": net.dendrites.capacity,
            "axons": net.axons.capacity,
        },
        "events": len(net.events),
        "events_total": net.events.total,
        "rss_mb": memory,
    }


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cycles", type=int, default=1_000_000)
    ap.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-neurons", type=int, default=200)
    ap.add_argument("--max-axons", type=int, default=20_000)
    ap.add_argument("--check-every", type=int, default=10_000)
    ap.add_argument("--out", type=Path, default=HERE / "out")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    docs = []
    for mode in args.modes:
        doc = soak(
            mode,
            args.cycles,
            args.seed,
            args.max_neurons,
            args.max_axons,
            args.check_every,
        )
        print(json.dumps(doc), flush=True)
        docs.append(doc)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "soak.json").write_text(json.dumps(docs, indent=1) + "\n", encoding="utf-8")
    return docs


if __name__ == "__main__":
    main()
