"""reproduce.runner and reproduce.baselines: the closed loop, its records, Table 1 values."""

from __future__ import annotations

import contextlib
import gc
import math

import numpy as np
import pytest

from growsnn_torch import SpikingController
from growsnn_torch.checkpoint import to_bytes
from growsnn_torch.draw import to_graph_dict
from reproduce.baselines import BraitenbergController, HandWiredController, RandomController
from reproduce.config import ExperimentConfig
from reproduce.runner import (
    NUM_SONARS,
    SIZE_COLUMNS,
    TABLE1_ROWS,
    Reporter,
    RunRecords,
    loop_gc,
    replay,
    run_one,
    seed_independent,
    table1_values,
)
from sim import PeoplebotWanderEnv, WanderConfig

CYCLES = 300


@pytest.fixture(scope="module")
def grown():
    return run_one(ExperimentConfig(cycles=CYCLES), seed=3)


def test_records_are_filled_for_every_cycle(grown):
    rec = grown.records
    assert len(rec) == CYCLES
    c = rec.cycle
    assert np.all(np.isfinite(c["reward"])) and np.all(np.abs(c["reward"]) <= 1.0)
    assert np.all(np.abs(c["action_left"]) <= 1.0) and np.all(np.abs(c["action_right"]) <= 1.0)
    assert np.abs(c["speed_mm_s"]).max() > 0.0  # it moved
    # the pose changes continuously from the start pose
    steps = np.hypot(*np.diff(rec.poses()[:, :2], axis=0).T)
    assert steps.max() < 0.1
    assert rec.size["size_cycle"].tolist() == list(range(1, CYCLES + 1))
    assert rec.size["neurons"].min() >= 16


def test_table1_values_have_the_nine_rows_and_match_the_records(grown):
    t = grown.table1
    assert [k for k in t if k != "extra"] == list(TABLE1_ROWS)
    c = grown.records.cycle
    assert t["total_reward"] == pytest.approx(c["reward"].sum())
    assert t["average_reward"] == pytest.approx(c["reward"].mean())
    assert t["average_speed"] == pytest.approx(np.abs(c["speed_mm_s"]).mean())
    assert t["crashes"] == int(c["crash"].sum())
    s = grown.network.summary()
    assert t["neurons"] == s.neurons and t["inhibitory_axons"] == s.inhibitory_axons
    e = t["extra"]
    assert e["inhibitory_axons_local"] + e["inhibitory_axons_learned"] == t["inhibitory_axons"]
    for key in ("reward_first_quarter", "reward_last_quarter", "crashes_per_1000_first_quarter"):
        assert np.isfinite(e[key])
    assert e["reward_improved"] == (e["reward_last_quarter"] > e["reward_first_quarter"])
    # the last size sample is the final network
    for col, value in zip(SIZE_COLUMNS[1:], (s.neurons, s.excitatory_axons), strict=False):
        assert grown.records.size[col][-1] == value


def test_same_seed_same_run_and_the_loop_is_the_plain_gym_loop(grown):
    again = run_one(ExperimentConfig(cycles=CYCLES), seed=3)
    assert again.table1 == grown.table1
    for k, v in grown.records.to_arrays().items():  # per-cycle records and size samples
        assert np.array_equal(v, again.records.to_arrays()[k]), k
    assert to_bytes(again.network) == to_bytes(grown.network)  # tables, generator, events
    # a hand-written Gymnasium loop with the same seed gives the same rewards and sizes
    config = ExperimentConfig(cycles=CYCLES)
    env = PeoplebotWanderEnv(config.env)
    ctrl = SpikingController(config.network, config.coding, seed=3)
    obs, _ = env.reset(seed=3)
    reward, rewards, neurons, seen = 0.0, [], [], []
    for _ in range(CYCLES):
        seen.append(obs)  # what the controller acts on in this cycle
        obs, reward, *_ = env.step(ctrl.step(obs, reward))
        rewards.append(reward)
        neurons.append(ctrl.network.summary().neurons)  # summary every cycle
    env.close()
    assert np.array_equal(np.array(rewards), grown.records.cycle["reward"])
    recorded = np.column_stack([grown.records.cycle[f"sonar_{k}"] for k in range(NUM_SONARS)])
    assert np.array_equal(np.array(seen, dtype=np.float32), recorded)
    assert np.array_equal(np.array(neurons), grown.records.size["neurons"])
    assert run_one(ExperimentConfig(cycles=CYCLES), seed=4).table1 != grown.table1


def test_records_stored_before_the_sonar_columns_load_with_them_nan(grown):
    arrays = {k: v for k, v in grown.records.to_arrays().items() if ".sonar_" not in k}
    old = RunRecords.from_arrays(arrays)
    for k, v in grown.records.cycle.items():
        if k.startswith("sonar_"):
            assert old.cycle[k].dtype == v.dtype and np.isnan(old.cycle[k]).all()
        else:
            assert np.array_equal(old.cycle[k], v), k
    with pytest.raises(KeyError):  # any other missing column is still an error
        RunRecords.from_arrays({k: v for k, v in arrays.items() if k != "cycle.crash"})


def test_record_every_thins_the_size_samples_only():
    r = run_one(ExperimentConfig(cycles=100, record_every=30, controller="braitenberg"), 0)
    assert r.records.size["size_cycle"].tolist() == [30, 60, 90]
    assert len(r.records) == 100


class Recorder(Reporter):
    def __init__(self):
        self.calls = []

    def on_run_start(self, config, seed):
        self.calls.append(("start", seed))

    def on_cycle_block(self, records, start, end):
        assert np.all(records.cycle["x"][start:end] != 0.0)  # the block is filled in
        self.calls.append(("block", start, end))

    def on_run_end(self, result):
        self.calls.append(("end", result.seed))


def test_reporters_are_called_per_block_and_replay_repeats_them():
    live = Recorder()
    result = run_one(
        ExperimentConfig(cycles=250, controller="braitenberg"), 1, reporters=[live], block=100
    )
    expected = [("start", 1), ("block", 0, 100), ("block", 100, 200), ("block", 200, 250)]
    assert live.calls == expected + [("end", 1)]
    again = Recorder()
    replay(result, [again], block=100)
    assert again.calls == live.calls


def test_braitenberg_wanders_without_crashing():
    r = run_one(ExperimentConfig(cycles=1500, controller="braitenberg"), 0)
    assert r.network is None and r.events == []
    assert r.table1["neurons"] is None and r.table1["extra"]["inhibitory_axons_local"] is None
    assert r.table1["crashes"] == 0
    assert r.table1["average_speed"] > 250.0
    assert r.table1["average_reward"] > 0.2


def test_braitenberg_turns_away_from_a_wall_it_faces_squarely(tmp_path):
    # a wall across x = 2 m (face at 1.975 m), the robot facing it with its middle sonars
    # 0.40 m from it: all four front sonars read alike, and the turn on the spot must still
    # start at once, keep one direction until the front is clear, and end in driving away
    path = tmp_path / "wall.map"
    path.write_text('2D-Map\nCairn: RobotHome 0 0 0 "" ICON "h"\nLINES\n2000 -9000 2000 9000\n')
    env = PeoplebotWanderEnv(WanderConfig(world=str(path), start_pose=(1.41, 0.0, 0.0)))
    obs, _ = env.reset(seed=0)
    assert max(obs[:4]) - min(obs[:4]) < 0.1 and max(obs[:4]) < 0.45
    ctrl = BraitenbergController()
    spins, crashes = [], 0
    for _ in range(150):
        obs, _, _, _, info = env.step(ctrl.step(obs, 0.0))
        spins.append(ctrl.spin)
        crashes += info["crash"]
    env.close()
    turn = [i for i, s in enumerate(spins) if s != 0]
    assert crashes == 0 and turn and turn[0] == 0
    assert len({spins[i] for i in turn}) == 1  # one direction, no dithering
    assert turn == list(range(turn[-1] + 1))  # one turn, then driving again
    assert spins[-1] == 0 and abs(info["pose"][2]) > math.radians(60)
    assert info["pose"][0] < 1.0  # it left the wall


def test_random_controller_holds_commands_and_moves():
    ctrl = RandomController(seed=5, hold_cycles=4)
    obs = np.full(6, 2.0, dtype=np.float32)
    actions = [ctrl.step(obs, 0.0) for _ in range(12)]
    assert all(np.array_equal(actions[0], a) for a in actions[:4])
    assert not np.array_equal(actions[3], actions[4])
    assert all(np.all(np.abs(a) <= 1.0) for a in actions)
    assert np.array_equal(RandomController(seed=5, hold_cycles=4).step(obs, 0.0), actions[0])
    r = run_one(ExperimentConfig(cycles=200, controller="random"), 0)
    assert r.table1["average_speed"] > 20.0


def test_braitenberg_turns_away_from_the_nearer_side():
    b = BraitenbergController()
    free = np.full(6, 5.0, dtype=np.float32)
    assert np.allclose(b.step(free, 0.0), [1.0, 1.0])
    left_wall = free.copy()
    left_wall[0] = 0.8  # something at the front-left: turn right (left wheel faster)
    act = b.step(left_wall, 0.0)
    assert act[0] > act[1]
    blocked = free.copy()
    blocked[1] = blocked[2] = 0.3
    assert np.allclose(np.abs(b.step(blocked, 0.0)), [0.5, 0.5])


def test_hand_wired_network_turns_away_from_the_nearer_side_and_stays_fixed():
    ctrl = HandWiredController(seed=0)
    s = ctrl.network.summary()
    assert (s.neurons, s.excitatory_axons, s.excitatory_dendrites, s.inhibitory_axons) == (
        16,
        8,
        4,
        4,
    )

    def drive(obs: np.ndarray, cycles: int = 60) -> np.ndarray:
        c = HandWiredController(seed=0)
        for _ in range(cycles):
            act = c.step(obs, 0.5)
        assert c.network.summary() == s  # frozen: no growth, no pruning
        return act

    free = np.full(6, 5.0, dtype=np.float32)
    assert np.all(drive(free) > 0.9)  # both wheels forward at full command
    left_wall = free.copy()
    left_wall[0] = left_wall[1] = 0.3  # obstacle at the front-left: left wheel faster
    act = drive(left_wall)
    assert act[0] > 0.5 and act[1] < 0.0
    right_wall = free.copy()
    right_wall[2] = right_wall[3] = 0.3
    act = drive(right_wall)
    assert act[1] > 0.5 and act[0] < 0.0
    weights = sorted(a["weight"] for a in to_graph_dict(ctrl.network)["axons"])
    ctrl.step(left_wall, -1.0)
    assert sorted(a["weight"] for a in to_graph_dict(ctrl.network)["axons"]) == weights


def test_hand_wired_network_avoids_walls_in_the_closed_loop():
    """The paper's neurons and coding can avoid walls when the wiring is right: the bar the
    grown network is measured against (docs/results.md)."""
    r = run_one(ExperimentConfig(cycles=1500, controller="handwired"), 0)
    assert r.table1["crashes"] <= 1
    assert r.table1["average_speed"] > 300.0
    assert r.table1["average_reward"] > 0.4
    assert r.table1["neurons"] == 16 and r.table1["excitatory_axons"] == 8


def test_hand_wired_learning_starts_wired_and_learns():
    r = run_one(ExperimentConfig(cycles=600, controller="handwired_learning"), 0)
    wired = [e for e in r.events if e["reason"] == "hand_wired"]
    assert len(wired) == 4 + 8 and all(e["cycle"] == 0 for e in wired)
    excitatory = [a for a in to_graph_dict(r.network)["axons"] if not a["inhibitory"]]
    assert any(a["weight"] != 1.0 for a in excitatory)  # Eq. 7 has moved the hand weights


@pytest.mark.parametrize("controller", ["braitenberg", "handwired"])
def test_seed_independent_controllers_give_the_same_run_for_every_seed(controller):
    """Why Table 1 runs the deterministic baselines once: without sonar noise (the only seeded
    part of the world) their runs do not depend on the seed; with it they do."""
    quiet = ExperimentConfig(cycles=400, controller=controller)
    assert seed_independent(quiet)
    a, b = run_one(quiet, 0).records.cycle, run_one(quiet, 7).records.cycle
    assert all(np.array_equal(a[k], b[k]) for k in a)
    noisy = quiet.replace(sonar_noise_std_m=0.05)
    assert not seed_independent(noisy)
    a, b = run_one(noisy, 0).records.cycle, run_one(noisy, 7).records.cycle
    assert not np.array_equal(a["x"], b["x"])
    for other in ("growsnn", "random", "handwired_learning"):
        assert not seed_independent(quiet.replace(controller=other))


def test_add_class_rejects_bad_wiring():
    net = HandWiredController(seed=0).network
    with pytest.raises(ValueError, match="owner=0"):
        net.add_class(0, [1])
    with pytest.raises(ValueError, match="source 13"):
        net.add_class(12, [13])
    with pytest.raises(ValueError, match="each row once"):
        net.add_class(12, [1, 1])
    with pytest.raises(ValueError, match="weight=1.5"):
        net.add_class(12, [1], weight=1.5)


def test_table1_values_without_network_and_quarters():
    r = run_one(ExperimentConfig(cycles=40, controller="braitenberg"), 0)
    t = table1_values(r.records, None)
    assert t["excitatory_axons"] is None
    q = 10
    assert t["extra"]["reward_first_quarter"] == pytest.approx(r.records.cycle["reward"][:q].mean())
    assert t["extra"]["reward_last_quarter"] == pytest.approx(r.records.cycle["reward"][-q:].mean())


def test_loop_cost_times_the_runner_loop_against_a_bare_loop():
    """`python -m reproduce.overhead` reports the loop's own cost (stub env and controller);
    how small it is is a figure for that tool and bench/, not a timed assertion here (shared,
    noisy machines: this test used to assert < 15 µs and failed under load)."""
    from reproduce.overhead import loop_cost

    cost = loop_cost(2_000)
    assert set(cost) == {"bare_us", "runner_us", "overhead_us_per_cycle"}
    assert cost["bare_us"] > 0 and cost["runner_us"] > 0
    assert cost["overhead_us_per_cycle"] == pytest.approx(cost["runner_us"] - cost["bare_us"])


class _Node:
    """A reference cycle's member, counted when the collector frees it."""

    freed = 0

    def __init__(self) -> None:
        self.other = self

    def __del__(self) -> None:
        _Node.freed += 1


def test_the_loop_gc_freezes_what_exists_collects_what_the_loop_makes_and_restores():
    before, enabled = gc.get_threshold(), gc.isenabled()
    gc.disable()  # (no automatic collection in between: only the test's own)
    try:
        _Node.freed = 0
        old = _Node()  # cyclic garbage made before the loop: frozen, freed after it
        del old
        with loop_gc(threshold=5000):
            assert gc.get_freeze_count() > 0 and gc.get_threshold() == (5000, *before[1:])
            with loop_gc(threshold=123):  # a loop inside a loop keeps the outer settings
                assert gc.get_threshold()[0] == 5000 and gc.get_freeze_count() > 0
            assert gc.get_threshold()[0] == 5000 and gc.get_freeze_count() > 0  # still frozen
            made = _Node()
            del made
            gc.collect()
            assert _Node.freed == 1  # the loop's own cyclic garbage is collected
        assert gc.get_freeze_count() == 0 and gc.get_threshold() == before
        gc.collect()
        assert _Node.freed == 2  # the frozen garbage once the loop is done
    finally:
        if enabled:
            gc.enable()


def test_a_run_is_the_same_with_the_default_collector(grown, monkeypatch):
    """The collector's settings change when garbage is freed, never a result."""
    import reproduce.runner as runner

    monkeypatch.setattr(runner, "loop_gc", contextlib.nullcontext)
    again = run_one(ExperimentConfig(cycles=CYCLES), seed=3)
    assert again.table1 == grown.table1 and to_bytes(again.network) == to_bytes(grown.network)
