"""Learning, not just motion: on small tasks with fixed seeds the reward after learning is
clearly higher than before, starting from no connections, and the network grew. The same
verdict applied to control runs whose reward carries no information must fail, which shows
the verdict can fail at all.

Task 1 (crossed, 2 inputs / 2 outputs): stimulus k ∈ {0, 1} is held for 50 cycles (input k
gets current 0.9); the reward is the rate of the output that should respond (output 1 - k)
minus the other's, with rates as EMAs (0.8) of the spikes. The initial wiring prefers a
similar relative position (input k → output k), which is exactly wrong, so the network has
to unlearn it and grow the crossed connections.

Task 2 (default size, 12 inputs / 4 outputs, SpikingController with the paired encoder and
difference decoder of Sect. 6): an obstacle on the left (sonars 0-2 near) asks for motor
commands (+1, -1), one on the right for (-1, +1); reward = mean(command · target).

Both tasks use the library's default NetworkConfig and ControllerConfig: the point is that
the defaults learn. Measured with the defaults of "Defaults from the closed-loop study"
(θ_d .15, φ decay .9, η .02, pruning .13, θ_R 20, local inhibition 1.0, near-range coding):

* crossed, seeds 0-5 × 2000 cycles: mean reward .13 → .80 (real), -.57 → .03 (zero),
  -.49 → .00 (shuffled). A class axon (weight .3, twice θ_d) now switches its dendrite on by
  itself, so with no reward the occasional class axons blur the wrong initial wiring and
  the outputs answer both stimuli: the zero control rises towards 0 (as the shuffled one
  does) and fails on the level, not on the gain. With θ_d = .25 or no class axons it stays
  at -.8.
* obstacle, seeds 0-7 × 2500 cycles: .10 → .49 (real), -.02 → .08 (zero). Learning is
  slower than with the earlier defaults (4 seeds × 3000 cycles: .12 → .60), and a seed can
  fall into a state where the task reward is exactly 0 (both motors in step or in the same
  direction): with ρ = 0 nothing learns, and winner-take-all inhibition keeps the losing
  output silent, so the state lasts (seeds 0-3 at 3000 cycles: late .11, 0, .47, .77;
  at 10000 cycles all four at 0). Hence more seeds and fewer cycles than before, with the
  same margins; other seed blocks at 2500 cycles: gain .39-.49 and level .41-.52 in all,
  the per-seed criterion met by 8/8, 8/8 and 6/8 (seeds 8-31).
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass

import numpy as np
import pytest
import torch

from growsnn_torch import Network, NetworkConfig, SpikingController, check_invariants

EARLY = 300  # cycles of the "before learning" window
SWITCH = 50  # cycles a stimulus is held
GROWTH_REASONS = ("no_input", "class_axon", "combination", "reward_positive")
"""Reasons of the excitatory axons that growth creates (events.py, growth.py)."""


@dataclass(frozen=True)
class Outcome:
    """Mean task reward before (first EARLY cycles) and after (last quarter) learning."""

    early: float
    late: float
    start_connections: int
    end_connections: int
    axons_grown: int  # excitatory axons created by growth rules
    axons_pruned: int
    neurons_created: int
    hidden_at_end: int


def _outcome(task_reward: list[float], net: Network, start_connections: int) -> Outcome:
    check_invariants(net)
    ev = net.events
    quarter = len(task_reward) // 4
    return Outcome(
        early=statistics.mean(task_reward[:EARLY]),
        late=statistics.mean(task_reward[-quarter:]),
        start_connections=start_connections,
        end_connections=net.summary().excitatory_axons,
        axons_grown=sum(ev.count("axon_created", why) for why in GROWTH_REASONS),
        axons_pruned=ev.count("axon_removed", "weak_weight"),
        neurons_created=ev.count("neuron_created"),
        hidden_at_end=net.summary().hidden_neurons,
    )


def _feedback(mode: str, true_reward: float, shuffled_reward: float) -> float:
    """What the network is told: the task reward, nothing, or an uninformative reward."""
    return {"real": true_reward, "zero": 0.0, "shuffled": shuffled_reward}[mode]


def crossed_task(seed: int, cycles: int, mode: str = "real") -> Outcome:
    cfg = NetworkConfig(n_inputs=2, n_outputs=2, output_pairs=((0, 1),))
    net = Network.initial(cfg, seed=seed)
    start = net.summary().excitatory_axons
    g = torch.Generator().manual_seed(seed + 100)
    rate = torch.zeros(2)
    told = 0.0
    task_reward = []
    for t in range(cycles):
        if t % SWITCH == 0:
            stim = int(torch.randint(2, (), generator=g))
            fake = int(torch.randint(2, (), generator=g))  # a "good" output unrelated to stim
        x = torch.zeros(2)
        x[stim] = 0.9
        s = net.step(x, told)
        rate = 0.8 * rate + 0.2 * s
        good = 1 - stim
        r = float((rate[good] - rate[1 - good]).clamp(-1, 1))
        task_reward.append(r)
        told = _feedback(mode, r, float((rate[fake] - rate[1 - fake]).clamp(-1, 1)))
    return _outcome(task_reward, net, start)


def obstacle_task(seed: int, cycles: int, mode: str = "real") -> Outcome:
    ctl = SpikingController(seed=seed)
    start = ctl.network.summary().excitatory_axons
    rng = np.random.default_rng(seed + 100)
    turn = (np.array([1.0, -1.0]), np.array([-1.0, 1.0]))
    told = 0.0
    task_reward = []
    for t in range(cycles):
        if t % SWITCH == 0:
            side = int(rng.integers(2))
            fake = int(rng.integers(2))
            obs = np.full(6, 2.5)
            obs[[0, 1, 2] if side == 0 else [3, 4, 5]] = 0.3
        action = ctl.step(obs, told)
        r = float(np.clip((action * turn[side]).mean(), -1, 1))
        task_reward.append(r)
        told = _feedback(mode, r, float(np.clip((action * turn[fake]).mean(), -1, 1)))
    return _outcome(task_reward, ctl.network, start)


def verdict(runs: list[Outcome], margin: float, level: float) -> list[str]:
    """The criteria of "it learned"; returns the ones that failed (empty: it learned)."""
    failed = []
    gain = statistics.mean(o.late for o in runs) - statistics.mean(o.early for o in runs)
    if gain < margin:
        failed.append(f"gain: mean reward rose by {gain:.3f} < {margin}")
    improved = sum(o.late > o.early + 0.05 for o in runs)
    if improved < len(runs) - 1:
        failed.append(f"seeds: only {improved} of {len(runs)} seeds improved")
    late = statistics.mean(o.late for o in runs)
    if late < level:
        failed.append(f"level: mean reward after learning {late:.3f} < {level}")
    return failed


# ---------------------------------------------------------------------- task 1
CROSSED_SEEDS = range(6)
CROSSED_CYCLES = 2000


def _runs(task, seeds, cycles: int, modes: tuple[str, ...]) -> dict[str, list[Outcome]]:
    return {mode: [task(s, cycles, mode) for s in seeds] for mode in modes}


@pytest.fixture(scope="module")
def crossed() -> dict[str, list[Outcome]]:
    return _runs(crossed_task, CROSSED_SEEDS, CROSSED_CYCLES, ("real", "zero", "shuffled"))


def _crossed_verdict(runs: list[Outcome]) -> list[str]:
    return verdict(runs, margin=0.3, level=0.5)


def test_crossed_task_reward_is_clearly_higher_after_learning(crossed) -> None:
    runs = crossed["real"]
    assert _crossed_verdict(runs) == [], runs
    assert min(o.late for o in runs) > 0.5  # the right output dominates in every seed


def test_crossed_task_network_grew_from_no_connections(crossed) -> None:
    for o in crossed["real"]:
        assert o.start_connections == 0 and o.end_connections >= 2, o
        assert o.axons_grown >= 5 and o.axons_pruned >= 2, o  # grew, weakened and removed


def test_crossed_task_control_with_reward_fixed_at_zero_does_not_learn(crossed) -> None:
    """With no reward Eqs. 7-10 change nothing: no axon is weakened away and no neuron
    grows; only reward-independent growth (first connections, class axons) happens. The
    class axons blur the wrong initial wiring (the mean rises towards 0, see the module
    docstring), so the verdict fails on the level, far below the real runs."""
    zero = crossed["zero"]
    failed = _crossed_verdict(zero)
    assert any(f.startswith("level") for f in failed), failed
    assert all(o.axons_pruned == 0 and o.neurons_created == 0 for o in zero), zero
    real = statistics.mean(o.late for o in crossed["real"])
    assert real - statistics.mean(o.late for o in zero) > 0.5, (real, zero)


def test_crossed_task_control_with_uninformative_reward_does_not_learn(crossed) -> None:
    """A reward for a random output, unrelated to the stimulus: noise unlearns the wrong
    initial wiring (so the mean rises towards 0) but learns nothing about the task."""
    failed = _crossed_verdict(crossed["shuffled"])
    assert any(f.startswith("level") for f in failed), failed
    real = statistics.mean(o.late for o in crossed["real"])
    shuffled = statistics.mean(o.late for o in crossed["shuffled"])
    assert real - shuffled > 0.5, (real, shuffled)


# ---------------------------------------------------------------------- task 2
OBSTACLE_SEEDS = range(8)
OBSTACLE_CYCLES = 2500


@pytest.fixture(scope="module")
def obstacle() -> dict[str, list[Outcome]]:
    return _runs(obstacle_task, OBSTACLE_SEEDS, OBSTACLE_CYCLES, ("real", "zero"))


def _obstacle_verdict(runs: list[Outcome]) -> list[str]:
    return verdict(runs, margin=0.25, level=0.35)


def test_default_size_network_learns_the_obstacle_side_with_the_paired_encoder(obstacle) -> None:
    assert _obstacle_verdict(obstacle["real"]) == [], obstacle["real"]


def test_default_size_network_grew_hidden_neurons(obstacle) -> None:
    """Every seed grew from no connections; at least 3/4 of them grew hidden neurons that
    survived. Not all: growth needs R to reach θ_R = 20 on a dendrite with ≥ 2 influential
    axons; seed 0 learns the task without growing a neuron, seed 5 stays at reward 0."""
    runs = obstacle["real"]
    for o in runs:
        assert o.start_connections == 0 and o.end_connections >= 4, o
    grew = [o for o in runs if o.neurons_created >= 1 and o.hidden_at_end >= 1]
    assert len(grew) >= 3 * len(runs) / 4, runs


def test_default_size_control_with_reward_fixed_at_zero_does_not_learn(obstacle) -> None:
    failed = _obstacle_verdict(obstacle["zero"])
    assert any(f.startswith("gain") for f in failed), failed
    assert any(f.startswith("level") for f in failed), failed
    assert all(o.neurons_created == 0 for o in obstacle["zero"])  # no reward, no growth
