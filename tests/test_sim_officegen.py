"""Generated offices ("gen:SEED"): deterministic, closed, free and connected, drivable in both
physics modes, with their seed ranges and one-line errors."""

from __future__ import annotations

import math
import random
import subprocess
import sys
from collections import deque
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim
from sim import (
    ENV_ID,
    TRAINING_WORLDS,
    VALIDATION_WORLDS,
    OfficeSpec,
    PeoplebotWanderEnv,
    PeoplebotWanderVectorEnv,
    SensorFault,
    WanderConfig,
    generate_office,
    resolve_world,
)
from sim import robot as rb
from sim.geometry import world_boxes
from sim.kinematics import ContactModel
from sim.plot import plot_world

ROOT = Path(__file__).resolve().parents[1]
GRAMMAR = "expected gen:SEED or gen:SEED:clutter=C"


def fresh(seed: int, clutter: float = sim.officegen.DEFAULT_CLUTTER) -> sim.World:
    """A newly generated world (not the cached one)."""
    return generate_office.__wrapped__(seed, clutter)


def random_actions(n: int, seed: int) -> np.ndarray:
    """Random wheel commands held for 10 cycles each: drives, turns and crashes."""
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(-1, 1, (n // 10 + 1, 2)), 10, axis=0)[:n].astype(np.float32)


# ---------------------------------------------------------------------- determinism
def test_same_seed_same_world_whatever_the_global_random_state() -> None:
    # the generator must not read the global random state: disturb it between two runs
    np.random.seed(1)  # noqa: NPY002
    random.seed(1)
    a = fresh(3)
    np.random.seed(2)  # noqa: NPY002
    random.seed(2)
    np.random.random(100)  # noqa: NPY002
    b = fresh(3)
    assert a == b and a is not b
    assert resolve_world("gen:3") == a == resolve_world("gen:3:clutter=0.3")
    assert a.name == "gen:3"


def test_same_world_in_a_fresh_process() -> None:
    code = "import sim; w = sim.generate_office(11, 0.6); print(repr((w.walls, w.boxes,"
    code += " w.start_pose)))"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    ).stdout.strip()
    w = generate_office(11, 0.6)
    assert out == repr((w.walls, w.boxes, w.start_pose))


def test_different_seeds_give_different_worlds() -> None:
    worlds = [fresh(s) for s in range(8)]
    assert len({w.walls for w in worlds}) == 8
    assert len({w.boxes for w in worlds}) == 8
    assert len({w.start_pose for w in worlds}) == 8


def test_clutter_changes_the_furniture_not_the_building() -> None:
    empty, some, full = fresh(4, 0.0), fresh(4, 0.3), fresh(4, 1.0)
    assert empty.walls == some.walls == full.walls
    assert len(empty.boxes) == 0 < len(some.boxes) < len(full.boxes)
    counts = [(len(fresh(s, 0.3).boxes), len(fresh(s, 1.0).boxes)) for s in range(10)]
    assert all(lo < hi for lo, hi in counts)


# ---------------------------------------------------------------------- the buildings
@pytest.mark.parametrize("seed", range(0, 40))
def test_office_shape(seed: int) -> None:
    w = resolve_world(f"gen:{seed}")
    x0, y0, x1, y1 = w.bounds
    assert (x0, y0) == (0.0, 0.0) and 18.0 <= x1 <= 26.0 and 13.0 <= y1 <= 22.0  # office-sized
    # closed: the four outer walls are whole (no doorway to the outside)
    outer = {(s.x1, s.y1, s.x2, s.y2) for s in w.walls}
    assert {(0.0, 0.0, x1, 0.0), (x1, 0.0, x1, y1), (0.0, y1, x1, y1), (0.0, 0.0, 0.0, y1)} <= outer
    # axis-aligned walls; obstacles inside, tall enough for the sonar plane to see them
    assert all(s.x1 == s.x2 or s.y1 == s.y2 for s in w.walls)
    assert len(w.walls) >= 12  # rooms, not one hall
    for b in w.boxes:
        assert b.height > rb.SONAR_HEIGHT_M
        assert all(0.0 < x < x1 and 0.0 < y < y1 for x, y in b.corners())


def footprint_free_cells(world: sim.World, cell: float = 0.1) -> tuple[np.ndarray, float, float]:
    """(ny, nx) bool: the kinematic contact code finds the footprint free at 4 headings
    (0°, 45°, 90°, 135°; the octagon is symmetric) with its centre at the cell's centre."""
    x0, y0, x1, y1 = world.bounds
    xs = np.arange(x0 + cell / 2, x1, cell)
    ys = np.arange(y0 + cell / 2, y1, cell)
    gx, gy = (a.ravel() for a in np.meshgrid(xs, ys))
    contact = ContactModel([world], np.zeros(len(gx), int))
    free = np.ones(len(gx), bool)
    for yaw in (0.0, math.pi / 4, math.pi / 2, 3 * math.pi / 4):
        for lo in range(0, len(gx), 4000):
            idx = np.arange(lo, min(lo + 4000, len(gx)))
            x, y, th = gx[idx], gy[idx], np.full(len(idx), yaw)
            pr, pb = contact.near_pairs(idx, x, y, np.zeros(len(idx)))
            free[idx] &= ~contact.blocked(pr, pb, x, y, th)
    return free.reshape(len(ys), len(xs)), x0, y0


@pytest.mark.parametrize(("seed", "clutter"), [(0, 0.3), (1, 1.0), (1000, 0.3), (7, 1.0)])
def test_start_is_free_and_reaches_the_free_space(seed: int, clutter: float) -> None:
    world = generate_office(seed, clutter)
    free, x0, y0 = footprint_free_cells(world)
    sx, sy, syaw = world.start_pose
    start = (int((sy - y0) / 0.1), int((sx - x0) / 0.1))
    assert free[start]
    seen = np.zeros_like(free)
    seen[start] = True
    todo = deque([start])
    while todo:
        j, i = todo.popleft()
        for jj, ii in ((j + 1, i), (j - 1, i), (j, i + 1), (j, i - 1)):
            if 0 <= jj < free.shape[0] and 0 <= ii < free.shape[1]:
                if free[jj, ii] and not seen[jj, ii]:
                    seen[jj, ii] = True
                    todo.append((jj, ii))
    assert seen.sum() >= 0.99 * free.sum(), (seen.sum(), free.sum())
    # the start footprint is clear of every wall and obstacle by the margin
    contact = ContactModel([world], np.zeros(1, int))
    x, y, yaw = (np.array([v]) for v in (sx, sy, syaw))
    pr, pb = contact.near_pairs(np.zeros(1, int), x, y, np.full(1, 100.0))  # all of them
    assert contact.separations(pr, pb, x, y, yaw).min() >= sim.officegen.START_CLEARANCE_M


@pytest.mark.parametrize("seed", range(0, 300, 3))
def test_free_space_is_one_component(seed: int) -> None:
    for clutter in (0.3, 1.0):
        _, labels = sim.officegen.free_space(generate_office(seed, clutter))
        assert labels.max() == 1


# ---------------------------------------------------------------------- specs and seed ranges
@pytest.mark.parametrize(
    ("spec", "needle"),
    [
        ("gen:", "seed ''"),
        ("gen:x", "seed 'x'"),
        ("gen:-1", "seed '-1'"),
        ("gen:1.5", "seed '1.5'"),
        ("gen:3:clutter=2", "clutter '2'"),
        ("gen:3:clutter=abc", "clutter 'abc'"),
        ("gen:3:clutter=nan", "clutter 'nan'"),
        ("gen:3:density=0.1", "'density=0.1'"),
        ("gen:3:clutter=0.1:x", "'gen:3:clutter=0.1:x'"),
    ],
)
def test_bad_spec_is_a_one_line_error(spec: str, needle: str) -> None:
    for build in (resolve_world, lambda s: WanderConfig(world=s), OfficeSpec.parse):
        with pytest.raises(ValueError) as err:
            build(spec)
        text = str(err.value)
        assert "\n" not in text and needle in text and GRAMMAR in text


def test_spec_round_trip() -> None:
    assert str(OfficeSpec.parse("gen:12")) == "gen:12"
    assert str(OfficeSpec.parse("gen:12:clutter=0.50")) == "gen:12:clutter=0.5"
    assert OfficeSpec.parse("gen:12:clutter=0.3") == OfficeSpec(12)
    with pytest.raises(ValueError, match="clutter=1.5"):
        OfficeSpec(1, 1.5)


def test_seed_ranges_are_disjoint_and_named_by_the_helpers() -> None:
    assert not set(TRAINING_WORLDS) & set(VALIDATION_WORLDS)
    train, valid = sim.training_worlds(20), sim.validation_worlds(20)
    assert train[0] == "gen:0" and valid[0] == f"gen:{VALIDATION_WORLDS.start}"
    assert {sim.world_split(s) for s in train} == {"training"}
    assert {sim.world_split(s) for s in valid} == {"validation"}
    assert not set(train) & set(valid)
    assert sim.validation_worlds(2, clutter=0.6) == ["gen:1000:clutter=0.6", "gen:1001:clutter=0.6"]
    assert sim.world_split("office") is None and sim.world_split("gen:5000") is None
    for spec in [*train, "office", "gen:5000"]:
        sim.require_training_world(spec)
    with pytest.raises(ValueError, match="'gen:1003' is a validation world"):
        sim.require_training_world("gen:1003")
    with pytest.raises(ValueError, match="count=1001"):
        sim.validation_worlds(1001)
    with pytest.raises(ValueError, match="count=-1"):
        sim.training_worlds(-1)


# ---------------------------------------------------------------------- driving in them
@pytest.mark.parametrize(("spec", "seed"), [("gen:2", 0), ("gen:9:clutter=1", 1), ("gen:1001", 2)])
def test_enclosed_random_robot_never_leaves_the_building(spec: str, seed: int) -> None:
    env = PeoplebotWanderEnv(WanderConfig(world=spec, physics="kinematic", max_cycles=2001))
    env.reset(seed=seed)
    x0, y0, x1, y1 = env.world.bounds
    t = env.world.wall_thickness / 2
    poses = np.array([env.step(a)[4]["pose"] for a in random_actions(2000, seed)])
    env.close()
    assert poses[:, 0].min() > x0 + t and poses[:, 0].max() < x1 - t
    assert poses[:, 1].min() > y0 + t and poses[:, 1].max() < y1 - t
    assert np.hypot(*(poses[-1, :2] - poses[0, :2])) > 0.5  # it did drive somewhere


def test_check_env_in_a_generated_world_kinematic() -> None:
    env = gym.make(ENV_ID, config=WanderConfig(world="gen:5", physics="kinematic", max_cycles=50))
    check_env(env.unwrapped)
    obs, info = env.reset(seed=0)
    assert info["pose"] == pytest.approx(resolve_world("gen:5").start_pose)
    env.close()


def test_dynamic_mode_drives_in_a_generated_world() -> None:
    env = PeoplebotWanderEnv(WanderConfig(world="gen:5", max_cycles=400))
    obs, info = env.reset(seed=0)
    x, y, _ = env.world.start_pose
    assert info["pose"][:2] == pytest.approx((x, y), abs=0.01)
    x0, y0, x1, y1 = env.world.bounds
    seen = []
    for a in random_actions(300, 4):
        obs, _, _, _, info = env.step(a)
        seen.append(obs)
        px, py, _ = info["pose"]
        assert x0 < px < x1 and y0 < py < y1
    env.close()
    assert np.array(seen).min() < rb.SONAR_MAX_M  # the walls are there for the sonars


def test_vector_env_of_several_generated_worlds_matches_solo_runs() -> None:
    specs = ["gen:0", "gen:1:clutter=0.8", "gen:1000"]
    cfgs = [WanderConfig(world=s, physics="kinematic", max_cycles=500) for s in specs for _ in "ab"]
    acts = np.stack([random_actions(150, k) for k in range(len(cfgs))], axis=1)
    venv = PeoplebotWanderVectorEnv(cfgs)
    venv.reset(seed=list(range(len(cfgs))))
    rows = [venv.step(a) for a in acts]
    venv.close()
    for i, cfg in enumerate(cfgs):
        env = PeoplebotWanderEnv(cfg)
        env.reset(seed=i)
        for k, a in enumerate(acts[:, i]):
            obs, reward, _, _, info = env.step(a)
            assert np.array_equal(obs, rows[k][0][i]) and reward == rows[k][1][i]
            assert info["pose"] == tuple(rows[k][4]["pose"][i])
        env.close()


# ---------------------------------------------------------------------- hooks for adaptation
@pytest.mark.parametrize("physics", ["dynamic", "kinematic"])
def test_each_sonar_dead_or_stuck_from_its_cycle(physics: str) -> None:
    def run(faults: tuple[SensorFault, ...]) -> np.ndarray:
        cfg = WanderConfig(world="gen:6", physics=physics, faults=faults, max_cycles=100)
        env = PeoplebotWanderEnv(cfg)
        rows = [env.reset(seed=0)[0]]
        rows += [env.step(a)[0] for a in random_actions(40, 5)]
        env.close()
        return np.array(rows)  # rows[k]: cycle k

    healthy = run(())
    for kinds in (("dead", "stuck"), ("stuck", "dead")):
        faults = tuple(SensorFault(s, kinds[s % 2], 5 + 3 * s) for s in range(6))
        broken = run(faults)
        for f in faults:
            s, k = f.sonar, f.from_cycle
            assert np.array_equal(broken[:k, s], healthy[:k, s])  # intact before its cycle
            want = rb.SONAR_MAX_M if f.kind == "dead" else healthy[k, s]
            assert np.all(broken[k:, s] == np.float32(want)), (f, broken[k:, s])
            assert len(set(healthy[k:, s].tolist())) > 1  # the intact sonar's reading moves


@pytest.mark.parametrize("physics", ["dynamic", "kinematic"])
def test_a_new_world_with_a_given_start_pose(physics: str) -> None:
    world_b = resolve_world("gen:8")
    x, y, _ = world_b.start_pose
    pose = (x, y, 1.0)
    env = PeoplebotWanderEnv(WanderConfig(world="gen:8", physics=physics, start_pose=pose))
    obs, info = env.reset(seed=3)
    assert info["pose"][:2] == pytest.approx(pose[:2], abs=0.01)
    assert info["pose"][2] == pytest.approx(1.0, abs=0.01)
    assert env.step(np.array([0.5, 0.5], np.float32))[4]["cycle"] == 1
    env.close()


def test_kinematic_start_inside_an_obstacle_of_the_new_world_is_refused() -> None:
    world_b = resolve_world("gen:1:clutter=1")
    b = world_b.boxes[0]
    env = PeoplebotWanderEnv(
        WanderConfig(world="gen:1:clutter=1", physics="kinematic", start_pose=(b.cx, b.cy, 0.0))
    )
    with pytest.raises(ValueError, match="world 'gen:1:clutter=1': the footprint overlaps"):
        env.reset(seed=0)
    env.close()


# ---------------------------------------------------------------------- drawings
def test_drawing_of_a_world(tmp_path: Path) -> None:
    world = resolve_world("gen:3")
    ax = plot_world(world, path=tmp_path / "w.png")
    assert (tmp_path / "w.png").stat().st_size > 10_000
    assert len(ax.patches) == len(world.boxes) + 1 and ax.get_title() == "gen:3"  # + the arrow
    assert all(type(v) is float for v in world.start_pose)
    out = subprocess.run(
        [sys.executable, "-m", "sim.plot", "--world", "gen:3", "--out", str(tmp_path / "c.png")],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert out.returncode == 0 and (tmp_path / "c.png").exists(), out.stderr
    bad = subprocess.run(
        [sys.executable, "-m", "sim.plot", "--world", "gen:3:clutter=9", "--out", "x.png"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert bad.returncode == 2 and "clutter '9'" in bad.stderr.strip().splitlines()[-1]
    assert not (tmp_path / "x.png").exists()


def test_generated_geometry_is_what_both_modes_build() -> None:
    # walls and boxes as oriented rectangles: the rows the kinematic contacts and the
    # dynamic mode's mesh are both made of
    world = resolve_world("gen:9:clutter=1")
    rows = world_boxes(world)
    assert len(rows) == len(world.walls) + len(world.boxes)
    assert np.all(rows[:, 2:4] > 0) and np.all(rows[:, 5] > rb.BUMPER_BOTTOM_M)
    assert any(b.yaw != 0.0 for b in world.boxes)  # rotated boxes included
