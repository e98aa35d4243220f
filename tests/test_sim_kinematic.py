"""The kinematic physics mode: move to contact, bumpers, exact resume, the Gymnasium contract."""

from __future__ import annotations

import math
import pickle
from pathlib import Path

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim
from sim import PeoplebotWanderEnv, SensorFault, WanderConfig
from sim.bullet_world import connect
from sim.geometry import world_boxes
from sim.kinematics import ContactModel, DriveArrays, arc_pose, arc_sequence, ramp_sequence

p = sim.env.p
ROOT = Path(__file__).resolve().parents[1]
# the hall's south wall is the line y = 7 (0.1 m thick: face at y = 7.05)
SOUTH_FACE_Y = 7.05
FRONT_X = 0.2565  # the footprint reaches 513/2 mm ahead of the base frame


def kin(**kw: object) -> WanderConfig:
    return WanderConfig(physics="kinematic", **kw)


def actions(n: int, seed: int = 7) -> np.ndarray:
    """Random wheel commands held for 10 cycles each: drives, turns and crashes."""
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(-1, 1, (n // 10 + 1, 2)), 10, axis=0)[:n].astype(np.float32)


def drive(env: PeoplebotWanderEnv, left: float, right: float, cycles: int) -> list[dict]:
    a = np.array([left, right], np.float32)
    return [env.step(a)[4] for _ in range(cycles)]


class Probe:
    """The PeopleBot URDF among the world's walls and boxes as separate pybullet boxes (Bullet's
    box-box distance is exact; its triangle mesh carries a 1 mm margin): Bullet's own
    ``getClosestPoints`` between the bumper shells and every obstacle at a given pose."""

    def __init__(self, env: PeoplebotWanderEnv) -> None:
        self.client = c = connect()
        self.boxes = []
        for cx, cy, hx, hy, yaw, h in world_boxes(env.world):
            shape = p.createCollisionShape(
                p.GEOM_BOX, halfExtents=[hx, hy, h / 2], physicsClientId=c
            )
            orn = p.getQuaternionFromEuler([0, 0, yaw])
            self.boxes.append(
                p.createMultiBody(0, shape, -1, [cx, cy, h / 2], orn, physicsClientId=c)
            )
        self.body = p.loadURDF(env._urdf, physicsClientId=c)

    def distance(self, pose: tuple[float, float, float]) -> float:
        x, y, yaw = pose
        c = self.client
        p.resetBasePositionAndOrientation(
            self.body, [x, y, sim.robot.BASE_HEIGHT_M], p.getQuaternionFromEuler([0, 0, yaw]), c
        )
        near = []
        for box in self.boxes:
            near += [cp[8] for cp in p.getClosestPoints(self.body, box, 0.05, physicsClientId=c)]
        return min(near, default=0.05)

    def close(self) -> None:
        p.disconnect(physicsClientId=self.client)


def test_check_env_passes_in_kinematic_mode() -> None:
    env = PeoplebotWanderEnv(kin(max_cycles=50), render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)
    env.close()


def test_physics_mode_validated() -> None:
    with pytest.raises(ValueError, match="physics='magic'"):
        WanderConfig(physics="magic")


def test_never_interpenetrates_walls_over_a_random_run() -> None:
    # start 0.5 m north of the hall's south wall, next to the west wall: many contacts
    env = PeoplebotWanderEnv(kin(start_pose=(3.6, 7.6, math.pi)))
    env.reset(seed=0)
    probe = Probe(env)
    contact = ContactModel([env.world], np.zeros(1, int))
    worst = math.inf
    pressed = 0
    for a in actions(1500, seed=3):
        info = env.step(a)[4]
        x, y, yaw = (np.array([v]) for v in info["pose"])
        pr, pb = contact.near_pairs(np.zeros(1, int), x, y, np.ones(1))
        if len(pr):
            assert contact.separations(pr, pb, x, y, yaw).min() >= 0.0  # exact: never overlaps
        d = probe.distance(info["pose"])
        worst = min(worst, d)
        pressed += info["bumper_front"] or info["bumper_rear"]
    probe.close()
    assert info["crashes"] >= 3 and pressed > 20  # the run did hit walls
    assert worst >= -1e-6, worst  # Bullet agrees: the shells never enter a wall
    env.close()


def test_pushing_keeps_the_bumper_pressed_and_counts_one_crash_backing_frees() -> None:
    # 1.0 m north of the south wall's face, facing it
    env = PeoplebotWanderEnv(kin(start_pose=(8.0, SOUTH_FACE_Y + FRONT_X + 1.0, -math.pi / 2)))
    env.reset(seed=0)
    infos = drive(env, 1.0, 1.0, 60)  # reaches the wall after ~2.5 s, then pushes 3 s
    first = next(i for i, info in enumerate(infos) if info["bumper_front"])
    assert 15 < first < 35
    assert all(info["bumper_front"] and not info["bumper_rear"] for info in infos[first:])
    assert [info["crash"] for info in infos].count(True) == 1 and infos[-1]["crashes"] == 1
    front_y = infos[-1]["pose"][1] - FRONT_X
    assert 0.0 <= front_y - SOUTH_FACE_Y < 1e-3  # stopped at the wall, not in it
    assert {info["pose"] for info in infos[first + 1 :]} == {infos[-1]["pose"]}  # no creeping
    assert all(info["speed_mm_s"] == 0.0 for info in infos[first + 1 :])
    back = drive(env, -0.5, -0.5, 20)
    assert not back[-1]["bumper_front"] and back[-1]["speed_mm_s"] < -100
    assert back[-1]["pose"][1] - FRONT_X - SOUTH_FACE_Y > 0.2  # backing out freed it at once
    again = drive(env, 1.0, 1.0, 40)
    assert again[-1]["crashes"] == 2  # hit again: a second rising edge
    env.close()


def test_rear_bumper_and_turning_in_contact() -> None:
    # backing into the south wall from 0.6 m
    env = PeoplebotWanderEnv(kin(start_pose=(8.0, SOUTH_FACE_Y + FRONT_X + 0.6, math.pi / 2)))
    env.reset(seed=0)
    infos = drive(env, -0.6, -0.6, 40)
    assert infos[-1]["bumper_rear"] and not infos[-1]["bumper_front"]
    assert infos[-1]["crashes"] == 1
    # turning on the spot against the wall: the corner may not swing into it, and the robot
    # stays free of the wall whatever it does
    probe = Probe(env)
    for info in drive(env, -1.0, 1.0, 20) + drive(env, 1.0, 1.0, 10):
        assert probe.distance(info["pose"]) >= -1e-6
    assert not env.step(np.array([1.0, 1.0], np.float32))[4]["bumper_rear"]  # drove away
    probe.close()
    env.close()


def test_start_pose_inside_a_wall_is_refused() -> None:
    env = PeoplebotWanderEnv(kin(start_pose=(8.0, 7.0, 0.0)))
    with pytest.raises(ValueError, match="overlaps a wall or box"):
        env.reset(seed=0)
    env.close()


def test_get_set_state_resumes_exactly_in_kinematic_mode() -> None:
    cfg = kin(
        start_pose=(4.0, 8.0, 0.0),
        sonar_noise_std_m=0.01,
        faults=(SensorFault(2, "stuck", 150),),
    )
    acts = actions(600, seed=11)
    ref_env = PeoplebotWanderEnv(cfg)
    ref = [ref_env.reset(seed=4)] + [ref_env.step(a) for a in acts]
    env = PeoplebotWanderEnv(cfg)
    env.reset(seed=4)
    for a in acts[:220]:
        env.step(a)
    state = pickle.loads(pickle.dumps(env.get_state()))
    first = [env.step(a) for a in acts[220:]]
    fresh = PeoplebotWanderEnv(cfg)  # another env (own pybullet client), never reset
    fresh.set_state(state)
    second = [fresh.step(a) for a in acts[220:]]
    assert pickle.dumps(first) == pickle.dumps(ref[221:]) == pickle.dumps(second)
    assert ref[-1][4]["crashes"] > 0
    with pytest.raises(ValueError, match="expected 'kinematic'"):
        fresh.set_state({**state, "physics": "dynamic"})
    dynamic = PeoplebotWanderEnv(WanderConfig())
    with pytest.raises(ValueError, match="expected a dynamic env's state"):
        dynamic.set_state(state)
    dynamic.close()


def test_same_seed_same_run_and_speed_limits() -> None:
    cfg = kin(sonar_noise_std_m=0.02)
    runs = []
    for _ in range(2):
        env = PeoplebotWanderEnv(cfg)
        runs.append([env.reset(seed=9)] + [env.step(a) for a in actions(300)])
        env.close()
    assert pickle.dumps(runs[0]) == pickle.dumps(runs[1])
    infos = [r[4] for r in runs[0][1:]]
    assert max(abs(i["speed_mm_s"]) for i in infos) <= 750 + 1e-9
    # the ramp as in the dynamic mode, 0.3 m/s² from rest, 6 mm/s per 20 ms substep: the 11th
    # cycle's substeps run at 306..330 mm/s, 318 mm/s on average
    env = PeoplebotWanderEnv(kin(start_pose=(10.0, 10.0, math.pi / 2)))
    env.reset(seed=0)
    straight = drive(env, 1.0, 1.0, 30)
    assert straight[10]["speed_mm_s"] == pytest.approx(318, abs=1e-6)
    assert straight[29]["speed_mm_s"] == pytest.approx(750, abs=1e-6)
    turn = drive(env, -1.0, 1.0, 30)  # 1.74 rad/s after the ramp
    assert turn[-1]["speed_mm_s"] == pytest.approx(0.0, abs=1e-6)
    dyaw = (turn[-1]["pose"][2] - turn[-2]["pose"][2] + math.pi) % (2 * math.pi) - math.pi
    assert dyaw / 0.1 == pytest.approx(1.74, abs=1e-9)
    env.close()


def test_arc_pose_is_the_scalar_arc_for_any_array_length() -> None:
    # math's sine per element: no SIMD loop decides a robot's bits by its place in the batch
    rng = np.random.default_rng(4)
    for n in (1, 2, 3, 4, 5, 8, 9, 17, 64, 333):
        x, y, yaw = rng.uniform(-20, 20, n), rng.uniform(-20, 20, n), rng.uniform(-9, 9, n)
        v, w, dt = rng.uniform(-0.75, 0.75, n), rng.uniform(-1.74, 1.74, n), np.full(n, 0.02)
        w[rng.random(n) < 0.2] = 0.0
        got = np.stack(arc_pose(x, y, yaw, v, w, dt))
        want = []
        for xi, yi, ti, vi, wi, di in zip(
            *(a.tolist() for a in (x, y, yaw, v, w, dt)), strict=True
        ):
            h = wi * di * 0.5
            chord = vi * di * (math.sin(h) / h if h != 0.0 else 1.0)
            want.append(
                (xi + chord * math.cos(ti + h), yi + chord * math.sin(ti + h), ti + wi * di)
            )
        assert got.tobytes() == np.array(want).T.tobytes(), f"n={n}"


def test_ramp_and_arc_sequences_are_the_substeps_one_at_a_time() -> None:
    # a cycle's substeps computed at once: the speed controller's ramp stepped m times, and
    # the arcs the same bits as chaining arc_pose
    rng = np.random.default_rng(5)
    m = 5
    for n in (1, 4, 25):
        vw, targets = rng.uniform(-1, 1, (2, n)), rng.uniform(-1, 1, (2, n))
        targets[:, ::3] = 0.0
        drives = [
            sim.robot.DriveLimits(lin_accel=a, rot_decel=d)
            for a, d in rng.uniform(0.1, 3.0, (n, 2)).tolist()
        ]
        got = ramp_sequence(vw, targets, DriveArrays.of(drives), m, 0.02)
        for i, drive in enumerate(drives):
            ramp = sim.robot.VelocityRamp(drive)
            ramp.v, ramp.w = vw[:, i].tolist()
            want = [(ramp.v, ramp.w)]
            for _ in range(m):
                ramp.step(*targets[:, i].tolist(), 0.02)
                want.append((ramp.v, ramp.w))
            assert got[:, i].T.tobytes() == np.array(want).tobytes(), f"robot {i} of {n}"
        x, y, yaw = rng.uniform(-20, 20, n), rng.uniform(-20, 20, n), rng.uniform(-9, 9, n)
        poses = arc_sequence(x, y, yaw, got[0, :, 1:], got[1, :, 1:], 0.02)
        chain = [(x, y, yaw)]
        for j in range(1, m + 1):
            chain.append(arc_pose(*chain[-1], got[0, :, j], got[1, :, j], np.full(n, 0.02)))
        for k in range(3):
            assert poses[k].tobytes() == np.stack([c[k] for c in chain], axis=1).tobytes()
