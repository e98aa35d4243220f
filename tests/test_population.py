"""A population steps N networks as one batched cycle, and a run's results are the same bits
whether it runs alone or in any population, at any position — growth, pruning, class axons,
compaction, slot rewrites and re-packs included — and a run leaves and joins a population
through its checkpoint."""

from __future__ import annotations

import math
import random
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from growsnn_torch import Network, NetworkConfig, Population, check_invariants, edit
from growsnn_torch import checkpoint as ck
from growsnn_torch import dynamics as eq
from growsnn_torch import population as population_module
from growsnn_torch.slots import Needs, capacities

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from reproduce.config import robot_network  # noqa: E402

CYCLES = 400


class Driver:
    """Run ``seed``'s inputs and rewards: inputs held for a few cycles from the run's own
    generator, a reward that follows its output spikes (so a run whose bits differed would
    also be driven differently), with a bias and noise that make it grow, prune, and now
    and then punish hard (delayed punishment of the robot's config)."""

    def __init__(self, seed: int, n_inputs: int) -> None:
        self.seed = seed
        self.gen = torch.Generator().manual_seed(1000 + seed)
        self.n_inputs = n_inputs
        self.bias = (seed % 5 - 2) * 0.3
        self.punish = 0.03 if seed % 2 else 0.0  # (hard punishment stops the robot's growth)
        self.current = torch.rand(n_inputs, generator=self.gen)
        self.reward = 0.0

    def nudge(self, t: int, net: Network) -> None:
        """Every 80 cycles, a hand edit (as a test or a warm-up may make): one output's
        reward potential set past ±θ_R, so that it is evaluated at the end of the cycle.
        Random rewards alone seldom grow the robot's network within a few hundred cycles."""
        if self.due(t):
            row = net.config.n_inputs + (t // 80) % net.config.n_outputs
            net.neurons.reward_potential[row] = 25.0 if self.seed % 3 else -25.0

    def due(self, t: int) -> bool:
        return t % 80 == 40 and self.seed % 3 != 2

    def inputs(self, t: int) -> torch.Tensor:
        if t % 7 == 0:
            self.current = torch.rand(self.n_inputs, generator=self.gen)
        return self.current

    def feedback(self, spikes: torch.Tensor) -> float:
        s = spikes.tolist()
        noise = float(torch.rand((), generator=self.gen)) - 0.5
        r = self.bias + 0.6 * (s[0] + s[2] - s[1] - s[3]) + noise
        if self.seed % 2 == 0:  # gentle: connections live long enough to be evaluated
            r = 0.3 + 0.2 * noise
        if float(torch.rand((), generator=self.gen)) < self.punish:
            r = -1.0
        self.reward = min(1.0, max(-1.0, r))
        return self.reward


def _drive(net: Network, driver: Driver, start: int, stop: int) -> list[torch.Tensor]:
    """Cycles ``[start, stop)`` of a run stepped alone; returns its output spikes."""
    spikes = []
    for t in range(start, stop):
        driver.nudge(t, net)
        s = net.step(driver.inputs(t), driver.reward).clone()
        driver.feedback(s)
        spikes.append(s)
    return spikes


def _alone(config: NetworkConfig, seed: int, cycles: int = CYCLES):
    net = Network.initial(config, seed=seed)
    return torch.stack(_drive(net, Driver(seed, config.n_inputs), 0, cycles)), net


def _batched(config: NetworkConfig, seeds: list[int], cycles: int = CYCLES):
    nets = [Network.initial(config, seed=s) for s in seeds]
    pop = Population(nets)
    drivers = [Driver(s, config.n_inputs) for s in seeds]
    spikes = [_step(pop, drivers, [t] * len(drivers)) for t in range(cycles)]
    return torch.stack(spikes, dim=1), pop  # [N, cycles, n_outputs]


def _step(pop: Population, drivers: list[Driver], times: list[int]) -> torch.Tensor:
    """One population cycle, run ``i`` at its cycle ``times[i]``: the hand edits due, the
    inputs, the step, the feedback; returns the output spikes."""
    for i, (d, t) in enumerate(zip(drivers, times, strict=True)):
        if d.due(t):
            d.nudge(t, pop.network(i))
    x = torch.stack([d.inputs(t) for d, t in zip(drivers, times, strict=True)])
    out = pop.step(x, [d.reward for d in drivers]).clone()
    for d, s in zip(drivers, out, strict=True):
        d.feedback(s)
    return out


def _bits(t: torch.Tensor) -> torch.Tensor:
    """The bits of a column (tells -0.0 from 0.0 and compares NaNs, unlike torch.equal)."""
    if t.dtype == torch.float32:
        return t.view(torch.int32)
    return t


def assert_same_run(net_a: Network, net_b: Network) -> None:
    """Two networks are the same run: every table column bit for bit, events, counters and
    the random generator's state."""
    for name in ("neurons", "dendrites", "axons"):
        a, b = getattr(net_a, name), getattr(net_b, name)
        assert (a.n, a.next_uid) == (b.n, b.next_uid), name
        for col, values in a.columns().items():
            assert torch.equal(_bits(values), _bits(b.columns()[col])), (name, col)
    assert net_a.events.to_records() == net_b.events.to_records()
    assert net_a.events.total == net_b.events.total
    for attr in ("cycle", "next_class_axon_cycle", "ceiling_logged"):
        assert getattr(net_a, attr) == getattr(net_b, attr), attr
    for attr in ("reward_baseline", "reward_mean"):
        assert (
            np.float64(getattr(net_a, attr)).tobytes() == np.float64(getattr(net_b, attr)).tobytes()
        ), attr
    assert torch.equal(net_a.generator.get_state(), net_b.generator.get_state())


def _compacted(net: Network) -> bool:
    """Whether some table was ever compacted: rows are appended in uid order and only a
    compaction renumbers them."""
    return any(
        not torch.equal(t.uid[: t.n], torch.arange(t.n)) for t in (net.neurons, net.dendrites)
    ) or not torch.equal(net.axons.uid[: net.axons.n], torch.arange(net.axons.n))


# ---------------------------------------------------------------------- the numerics
def test_the_dendrite_output_has_the_same_bits_at_every_position_and_length() -> None:
    """Eq. 3 as written (exp and reciprocal) gives an element the same bits wherever it lies
    in a tensor (the vectorised body or the tail), at every length; torch's sigmoid_ does
    not, which is why the cycle does not use it."""
    gen = torch.Generator().manual_seed(0)
    x = (torch.rand(600, generator=gen) - 0.5) * 3.0
    one = [eq.dendrite_output(x[i : i + 1], 0.15, 20.0)[0] for i in range(x.numel())]
    alone = torch.stack(one)
    sigmoid_differs = False
    before = torch.get_num_threads()
    for threads in (1, 2):
        torch.set_num_threads(threads)
        for offset in range(0, 40):
            for length in (1, 3, 8, 17, 33, 100, 500):
                part = x[offset : offset + length].clone()
                got = eq.dendrite_output(part, 0.15, 20.0)
                assert torch.equal(_bits(got), _bits(alone[offset : offset + length]))
                y = (x[offset : offset + length] - 0.15) * 20.0
                ref = torch.stack([torch.sigmoid(v.reshape(1))[0] for v in y])
                sigmoid_differs |= not torch.equal(_bits(torch.sigmoid(y)), _bits(ref))
    torch.set_num_threads(before)
    assert sigmoid_differs  # the pitfall is real on this torch: the test above matters


def test_index_add_adds_in_index_order_at_any_offset() -> None:
    """Eqs. 2, 4 and 8's sums (index_add_) add each target's terms in index order, so a
    target's sum does not depend on other targets' terms around it."""
    gen = torch.Generator().manual_seed(1)
    values = torch.randn(300, generator=gen)
    target = torch.randint(0, 5, (300,), generator=gen)
    before = torch.get_num_threads()
    for threads in (1, 2):
        torch.set_num_threads(threads)
        for pad in (0, 1, 13, 64):
            padded_v = torch.cat([torch.randn(pad, generator=gen), values])
            padded_t = torch.cat([torch.full((pad,), 5), target])
            got = torch.zeros(6).index_add_(0, padded_t, padded_v)[:5]
            want = torch.zeros(5)
            for v, t in zip(values.tolist(), target.tolist(), strict=True):
                want[t] = want[t] + torch.tensor(v)
            assert torch.equal(_bits(got), _bits(want))
    torch.set_num_threads(before)


# ---------------------------------------------------------------------- the contract
CONFIGS = {"default": NetworkConfig(), "robot": robot_network()}


@pytest.fixture(scope="module", autouse=True)
def frequent_compaction():
    """Compact from 16 rows instead of 64, so that 400 cycles compact some runs' tables
    (alone and in populations alike)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(edit, "COMPACT_MIN_ROWS", 16)
        yield


@pytest.fixture(scope="module", params=sorted(CONFIGS))
def alone_runs(request):
    """50 runs, each stepped alone (its own ``Network.step``)."""
    config = CONFIGS[request.param]
    return config, {seed: _alone(config, seed) for seed in range(50)}


def test_a_run_is_the_same_alone_and_in_populations_of_1_7_and_50(alone_runs, monkeypatch):
    config, alone = alone_runs
    builds = []
    original = population_module.build_slots
    monkeypatch.setattr(
        population_module,
        "build_slots",
        lambda *a, **k: builds.append(1) or original(*a, **k),
    )
    writes = []
    original_write = population_module.PopulationSlots.write
    monkeypatch.setattr(
        population_module.PopulationSlots,
        "write",
        lambda self, *a, **k: writes.append(1) or original_write(self, *a, **k),
    )
    layouts = {
        "one": [17],
        "seven": [44, 3, 17, 0, 29, 8, 49],  # 17 at position 2, 0 at 3, 49 at 6
        "fifty": list(range(49, -1, -1)),  # every run, in reverse: each at another position
    }
    for name, seeds in layouts.items():
        builds.clear()
        writes.clear()
        spikes, pop = _batched(config, seeds)
        for i, seed in enumerate(seeds):
            want_spikes, want_net = alone[seed]
            assert torch.equal(spikes[i], want_spikes), (name, seed, i)
            net = pop.network(i)
            assert_same_run(net, want_net)
            check_invariants(net)
        if name == "fifty":
            # slots were rewritten for one run at a time, and re-packed when outgrown
            assert len(builds) >= 2 and len(writes) > 10 * len(builds)
    nets = [net for _, net in alone.values()]
    counts = {
        "neurons grown": sum(n.events.count("neuron_created") for n in nets),
        "layers inserted": sum(n.events.count("layer_created") for n in nets),
        "axons pruned": sum(n.events.count("axon_removed", "weak_weight") for n in nets),
        "class axons": sum(n.events.count("axon_created", "class_axon") for n in nets),
        "runs compacted": sum(_compacted(n) for n in nets),
    }
    if config == CONFIGS["default"]:
        # the library's η_a prunes too little in 400 cycles to leave a table half dead:
        # the robot's configuration covers compaction
        del counts["runs compacted"]
    assert min(counts.values()) >= 3, counts


def test_a_run_leaves_a_population_by_its_checkpoint_and_resumes_alone_or_elsewhere(
    alone_runs,
) -> None:
    """Run 3 of 7 is saved at cycle 150 and continued alone, and in another population at
    another position: both continue as the run that never stopped."""
    config, alone = alone_runs
    seeds = [5, 6, 7, 9, 8, 10, 11]  # (seed 9 is nudged by hand edits)
    nets = [Network.initial(config, seed=s) for s in seeds]
    pop = Population(nets)
    drivers = [Driver(s, config.n_inputs) for s in seeds]
    for t in range(150):
        _step(pop, drivers, [t] * len(drivers))
    data = ck.to_bytes(pop.network(3))
    # alone
    resumed = ck.from_bytes(data)
    driver = drivers[3]
    state = driver.gen.get_state(), driver.current.clone(), driver.reward
    _drive(resumed, driver, 150, CYCLES)
    assert_same_run(resumed, alone[9][1])
    # in another population (position 0 of 2, next to a fresh run), put in by replace
    driver.gen.set_state(state[0])
    driver.current, driver.reward = state[1], state[2]
    other = Population([Network.initial(config, seed=s) for s in (30, 31)])
    other.replace(0, ck.from_bytes(data))
    with pytest.raises(ValueError, match="already a run"):
        other.replace(1, other.network(0))
    fresh = Driver(31, config.n_inputs)
    for t in range(150, CYCLES):
        _step(other, [driver, fresh], [t, t - 150])
    assert_same_run(other.network(0), alone[9][1])


# ---------------------------------------------------------------------- the API
def test_a_population_refuses_bad_input_with_one_line_naming_it() -> None:
    pop = Population([Network.initial(seed=s) for s in range(3)])
    with pytest.raises(ValueError, match=r"expected \(3, 12\)"):
        pop.step(torch.zeros(2, 12), [0.0, 0.0])
    with pytest.raises(ValueError, match=r"reward\[1\]=2.0"):
        pop.step(torch.zeros(3, 12), [0.0, 2.0, 0.0])
    bad = torch.zeros(3, 12)
    bad[2, 4] = float("nan")
    with pytest.raises(ValueError, match=r"input_current\[2\]"):
        pop.step(bad, [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="config differs"):
        Population([Network.initial(seed=0), Network.initial(NetworkConfig(eta_a=0.5), seed=1)])
    member = pop.network(0)
    with pytest.raises(ValueError, match="population of 3"):
        member.step(torch.zeros(12), 0.0)
    with pytest.raises(ValueError, match="already a run of another population"):
        Population([member])


@pytest.mark.parametrize(
    "changes", [{}, {"prune_unfireable": True}, {"class_axon_probation_cycles": 200}]
)
def test_a_population_steps_in_one_call_the_ops_of_a_network_alone(changes) -> None:
    """The batched cycle's tensor ops do not grow with the number of runs (nor do the test
    of ``prune_unfireable``, 10 ops more, and the credit of class axons on probation)."""
    from torch.utils._python_dispatch import TorchDispatchMode

    class Count(TorchDispatchMode):
        def __init__(self) -> None:
            super().__init__()
            self.ops = 0

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            self.ops += 1
            return func(*args, **(kwargs or {}))

    counts = []
    # (no structural event in these cycles)
    config = NetworkConfig(class_axon_rate=0.0, **changes)
    for n in (1, 10):
        pop = Population([Network.initial(config, seed=s) for s in range(n)])
        x = torch.full((n, 12), 0.6)
        for _ in range(3):
            pop.step(x, [0.1] * n)
        with Count() as count:
            pop.step(x, [0.1] * n)
        counts.append(count.ops)
    assert counts[0] == counts[1] and counts[0] < 200


def test_runs_of_different_depths_and_ages_share_a_population_bit_for_bit() -> None:
    """A deep, old run (grown 600 cycles with a low θ_R) joins a population next to fresh
    runs; each continues as it does alone."""
    config = NetworkConfig(
        theta_R_positive=1.0, theta_R_negative=1.0, young_cycles=20, class_axon_rate=0.05
    )
    old = Network.initial(config, seed=2)
    driver = Driver(2, config.n_inputs)
    _drive(old, driver, 0, 600)
    assert old.summary().layers >= 5
    data, state = ck.to_bytes(old), (driver.gen.get_state(), driver.current, driver.reward)
    _drive(old, driver, 600, 800)
    fresh_alone = [_alone(config, seed, cycles=200)[1] for seed in (3, 4)]
    pop = Population(
        [Network.initial(config, seed=3), ck.from_bytes(data), Network.initial(config, seed=4)]
    )
    drivers = [Driver(3, config.n_inputs), Driver(2, config.n_inputs), Driver(4, config.n_inputs)]
    drivers[1].gen.set_state(state[0])
    drivers[1].current, drivers[1].reward = state[1], state[2]
    for t in range(200):
        _step(pop, drivers, [t, 600 + t, t])
    assert_same_run(pop.network(0), fresh_alone[0])
    assert_same_run(pop.network(1), old)
    assert_same_run(pop.network(2), fresh_alone[1])


@pytest.mark.parametrize(
    "changes",
    [
        {"neuron_noise_std": 0.3},  # each run's noise from its own generator
        {"reward_baseline_decay": 0.9},  # Eq. 10 from the raw reward, Eqs. 7–9 corrected
        {"reward_baseline_decay": 0.9, "baseline_for_growth": True},
        {"local_inhibition": False, "class_axon_rate": 0.05},
    ],
)
def test_the_options_that_change_the_cycle_keep_a_run_the_same_in_a_population(changes):
    config = NetworkConfig(theta_R_positive=1.0, theta_R_negative=1.0, young_cycles=20, **changes)
    seeds = [4, 0, 3, 1, 2]
    spikes, pop = _batched(config, seeds, cycles=150)
    for i, seed in enumerate(seeds):
        want_spikes, want = _alone(config, seed, cycles=150)
        assert torch.equal(spikes[i], want_spikes), seed
        assert_same_run(pop.network(i), want)
    assert sum(pop.network(i).events.count("neuron_created") for i in range(5)) >= 1


def test_pruning_the_axons_of_a_neuron_they_cannot_fire_keeps_a_run_the_same_in_a_population():
    """``prune_unfireable`` (an added test and rule in the batched cycle) in the robot's
    configuration: each run alone and in a population of five at other positions, with
    neurons pruned because their inputs could not fire them."""
    config = robot_network().replace(prune_unfireable=True)
    seeds = [5, 0, 3, 1, 7]  # (the odd seeds are punished hard now and then)
    spikes, pop = _batched(config, seeds)
    pruned = 0
    for i, seed in enumerate(seeds):
        want_spikes, want = _alone(config, seed)
        assert torch.equal(spikes[i], want_spikes), seed
        assert_same_run(pop.network(i), want)
        pruned += want.events.count("axon_removed", "neuron_cannot_fire")
    assert pruned >= 3


def _class_axons_kept(net: Network) -> int:
    """Class axons alive after their probation's end (judged and kept)."""
    at = net.axons
    uids = [e.uids[0] for e in net.events if (e.kind, e.reason) == ("axon_created", "class_axon")]
    rows = at.rows_of_uids(torch.tensor(uids, dtype=torch.int64))
    rows = rows[rows >= 0]
    return int((~at.on_probation[rows]).sum())


def test_class_axons_on_probation_keep_a_run_the_same_in_a_population():
    """``class_axon_probation_cycles`` (a credit per axon in the batched cycle, a verdict per
    run at its cycle) in the robot's configuration: each run alone and in a population of
    five at other positions, with class axons removed and kept at their probation's end."""
    config = robot_network().replace(
        class_axon_probation_cycles=30, class_axon_rate=0.05, class_axons_where_punished=False
    )
    seeds = [5, 0, 3, 1, 7]
    spikes, pop = _batched(config, seeds)
    failed = kept = 0
    for i, seed in enumerate(seeds):
        want_spikes, want = _alone(config, seed)
        assert torch.equal(spikes[i], want_spikes), seed
        assert_same_run(pop.network(i), want)
        check_invariants(want)
        failed += want.events.count("axon_removed", "probation_failed")
        kept += _class_axons_kept(want)
    assert failed >= 3 and kept >= 3, (failed, kept)


def test_slot_capacities_cover_each_layer_and_its_neighbours_with_headroom() -> None:
    """capacities against its rule written out per run and layer: ``need + max(2, ⌈need/2⌉)``
    of the largest need of the layer and its two neighbours, at least the previous ones."""

    def headroom(need: int) -> int:
        return need + max(2, math.ceil(need / 2))

    rng = random.Random(3)
    for _ in range(300):
        layers = rng.randint(0, 5)
        needs = []
        for _ in range(rng.randint(1, 6)):
            count = rng.randint(0, layers)
            lists = [[rng.randint(0, 40) for _ in range(count)] for _ in range(4)]
            needs.append(Needs(*lists, learned=rng.randint(0, 300), non_input=rng.randint(0, 50)))
        previous = None
        if rng.random() < 0.5:
            previous = {k: v + rng.randint(0, 3) for k, v in capacities(needs).items()}
        caps = capacities(needs, previous)
        n_layers = max(len(n.neurons) for n in needs) + 1
        assert caps["neurons"].shape == (n_layers, len(needs))
        for name in ("neurons", "dendrites", "inh", "exc"):
            for r, need in enumerate(needs):
                per_layer = getattr(need, name) + [0] * (n_layers + 1)
                for k in range(n_layers):
                    want = headroom(max(per_layer[max(k - 1, 0) : k + 2]))
                    if previous is not None:
                        want = max(want, int(previous[name][k, r]))
                    assert caps[name][k, r] == want
        for name in ("learned", "non_input"):
            for r, need in enumerate(needs):
                want = headroom(getattr(need, name))
                if previous is not None:
                    want = max(want, int(previous[name][r]))
                assert caps[name][r] == want
