"""Driving, bumpers, sonar and sensor faults of the pybullet PeopleBot, measured in pybullet."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sim import PeoplebotWanderEnv, SensorFault, WanderConfig
from sim.robot import ALL_SONARS, SONAR_INDICES, SONARS, DriveLimits, VelocityRamp

# Test arena (mm): a wall across x = 3000 (face at 2.975 m, map walls are 50 mm thick),
# a wall across x = -6000, nothing else; a small box 2 m ahead of the origin, 12° to the left
# of sonar 1's axis when the robot faces yaw = -10° (see test_cone_sees_off_axis_obstacle).
# Two parallel walls, 40 m long so that the sides the map's enclosure adds (y = ±40 m) lie far
# beyond the sonars' 5 m range: the tests see only the walls at x = -6 and x = 3.
ARENA = """2D-Map
MinPos: -6000 -40000
MaxPos: 3000 40000
NumLines: 2
LineMinPos: -6000 -40000
LineMaxPos: 3000 40000
Cairn: RobotHome -2000 0 0 "" ICON "home"
LINES
3000 -40000 3000 40000
-6000 -40000 -6000 40000
"""
WALL_FACE_X = 2.975
FRONT_X = 0.2565  # bumper shell reaches 513/2 mm ahead of the base frame


@pytest.fixture(scope="module")
def arena(tmp_path_factory: pytest.TempPathFactory) -> str:
    path = tmp_path_factory.mktemp("arena") / "arena.map"
    path.write_text(ARENA)
    return str(path)


def make(arena: str, pose: tuple[float, float, float], **kw: object) -> PeoplebotWanderEnv:
    env = PeoplebotWanderEnv(WanderConfig(world=arena, start_pose=pose, **kw))
    env.reset(seed=0)
    return env


def drive(env: PeoplebotWanderEnv, left: float, right: float, cycles: int) -> list[dict]:
    a = np.array([left, right], np.float32)
    return [env.step(a)[4] for _ in range(cycles)]


# ---------------------------------------------------------------- ramp (pure python)
def test_ramp_rates_and_caps() -> None:
    lim = DriveLimits()
    ramp = VelocityRamp(lim)
    v_t, w_t = ramp.targets(1.0, 1.0)
    assert (v_t, w_t) == (0.75, 0.0)
    assert ramp.targets(-1.0, 1.0)[1] == pytest.approx(1.74)  # 4.5 rad/s capped
    for _ in range(100):  # 1 s at 100 Hz
        ramp.step(v_t, w_t, 0.01)
    assert ramp.v == pytest.approx(0.3, abs=1e-9)
    for _ in range(300):
        ramp.step(v_t, w_t, 0.01)
    assert ramp.v == 0.75
    for _ in range(50):  # decelerates twice as fast
        ramp.step(0.0, 0.0, 0.01)
    assert ramp.v == pytest.approx(0.45, abs=1e-9)
    ramp.reset()
    ramp.v = 0.1
    ramp.step(-0.75, 0.0, 0.5)  # through zero: first stops at the decel rate, never overshoots
    assert ramp.v == 0.0


# ---------------------------------------------------------------- driving
def test_straight_line_speed_and_ramp(arena: str) -> None:
    env = make(arena, (-4.0, 0.0, 0.0))
    infos = drive(env, 1.0, 1.0, 35)
    # cycle k's speed is the mean over t in [(k-1)/10, k/10]; ramp 0.3 m/s² → 315 mm/s at k=11
    assert infos[10]["speed_mm_s"] == pytest.approx(315, abs=25)
    assert infos[19]["speed_mm_s"] == pytest.approx(585, abs=30)
    for info in infos[30:]:
        assert info["speed_mm_s"] == pytest.approx(750, rel=0.03)
        for w in info["wheel_speeds_mm_s"]:
            assert w == pytest.approx(750, rel=0.03)
    x, y, yaw = infos[-1]["pose"]
    assert abs(y) < 0.15 and abs(yaw) < 0.1  # straight, little drift
    assert infos[-1]["distance_m"] == pytest.approx(x + 4.0, abs=0.01)
    # braking at 0.6 m/s²: from 750 mm/s to 0 in 1.25 s
    stop = drive(env, 0.0, 0.0, 16)
    assert stop[6]["speed_mm_s"] == pytest.approx(750 - 600 * 0.65, abs=40)
    assert abs(stop[-1]["speed_mm_s"]) < 15
    env.close()


@pytest.mark.parametrize(("cmd", "expected"), [(1.0, 1.74), (0.2, 0.15 * 2 / 0.333)])
def test_turning_on_the_spot(arena: str, cmd: float, expected: float) -> None:
    env = make(arena, (-2.0, 0.0, 0.0))
    infos = drive(env, -cmd, cmd, 25)
    yaws = np.unwrap([i["pose"][2] for i in infos])
    rate = np.diff(yaws[-6:]).mean() / 0.1
    assert rate == pytest.approx(expected, rel=0.04)
    x, y, _ = infos[-1]["pose"]
    assert math.hypot(x + 2.0, y) < 0.06  # turns about its centre (a few cm of wander)
    assert abs(infos[-1]["speed_mm_s"]) < 40
    env.close()


def test_front_bumper_crash_counted_once_and_no_teleport(arena: str) -> None:
    env = make(arena, (1.8, 0.0, 0.0))
    infos = drive(env, 1.0, 1.0, 50)  # reaches the wall after ~2.5 s, then keeps pushing
    crash_cycles = [i["cycle"] for i in infos if i["crash"]]
    assert len(crash_cycles) == 1 and infos[-1]["crashes"] == 1
    assert all(i["bumper_front"] for i in infos if i["cycle"] >= crash_cycles[0])
    assert not any(i["bumper_rear"] for i in infos)
    assert infos[crash_cycles[0] - 1]["reward_terms"]["crash"] == -1.0
    x, y, _ = infos[-1]["pose"]
    assert x == pytest.approx(WALL_FACE_X - FRONT_X, abs=0.02)  # stays at the wall
    steps = np.diff([[i["pose"][0], i["pose"][1]] for i in infos], axis=0)
    assert np.hypot(steps[:, 0], steps[:, 1]).max() < 0.08  # never jumps
    assert abs(infos[-1]["speed_mm_s"]) < 20
    # backing out releases the bumper without a new crash
    back = drive(env, -0.5, -0.5, 15)
    assert not back[-1]["bumper_front"] and back[-1]["crashes"] == 1
    assert back[-1]["pose"][0] < x - 0.1
    env.close()


def test_rear_bumper_when_reversing_into_a_wall(arena: str) -> None:
    env = make(arena, (2.0, 0.0, math.pi))
    infos = drive(env, -0.6, -0.6, 40)
    assert sum(i["crash"] for i in infos) == 1
    assert infos[-1]["bumper_rear"] and not infos[-1]["bumper_front"]
    assert infos[-1]["pose"][0] == pytest.approx(WALL_FACE_X - FRONT_X, abs=0.02)
    env.close()


# ---------------------------------------------------------------- sonar
def _sonar_world_xy(
    i: int,
    pose: tuple[float, float, float],
    sonars: tuple[tuple[float, float, float], ...] = SONARS,
) -> tuple[float, float, float]:
    sx, sy, sh = sonars[i]
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    return (
        x + c * sx / 1000 - s * sy / 1000,
        y + s * sx / 1000 + c * sy / 1000,
        yaw + math.radians(sh),
    )


@pytest.mark.parametrize(("sonar", "x0"), [(1, 0.0), (2, 1.5), (1, -1.9)])
def test_sonar_reads_wall_at_known_distance(arena: str, sonar: int, x0: float) -> None:
    heading = SONARS[sonar][2]
    pose = (x0, 0.0, -math.radians(heading))  # this sonar's axis perpendicular to the wall
    env = make(arena, pose)
    obs, *_ = env.step(np.zeros(2, np.float32))
    sx, _, _ = _sonar_world_xy(sonar, env.unwrapped._pose)
    expected = WALL_FACE_X - sx
    assert obs[sonar] == pytest.approx(expected, abs=0.01)
    assert obs.dtype == np.float32 and obs.shape == (6,)
    env.close()


def test_sonar_beyond_range_reads_max_and_rear_sees_wall(arena: str) -> None:
    env = make(arena, (-2.0, 0.0, math.pi))  # facing the wall at x = -6, 3.8 m ahead
    obs, *_ = env.step(np.zeros(2, np.float32))
    assert np.all(obs[:4] < 5.0)
    assert obs[1] == pytest.approx(3.809 / math.cos(math.radians(2.5)), abs=0.01)
    env.close()
    env = make(arena, (-0.5, 0.0, math.pi))  # front wall 5.5 m away → beyond range
    obs, *_ = env.step(np.zeros(2, np.float32))
    assert np.all(obs[:4] == 5.0)
    rear = WALL_FACE_X - (-0.5 + 0.237)  # rear sonars at x = -237 mm → behind = +x here
    assert obs[4] == pytest.approx(rear / math.cos(math.radians(15)), abs=0.05)
    assert np.all((obs >= 0.1) & (obs <= 5.0))
    env.close()


def test_cone_sees_off_axis_obstacle(tmp_path: Path) -> None:
    # box of 0.3 m at 2 m from the sonar, centred 11° off the sonar's axis
    i = 3  # front-right sonar (148, -78, -30°)
    sx, sy, sh = SONARS[i]
    ang = math.radians(sh - 11)
    bx, by = sx / 1000 + 2 * math.cos(ang), sy / 1000 + 2 * math.sin(ang)
    text = (
        '2D-Map\nCairn: RobotHome 0 0 0 "" ICON "h"\n'
        f'Cairn: Sim.BoxObstacle 0 0 0 "" ICON "" {bx * 1000 - 150:.0f} {by * 1000 - 150:.0f} '
        f"{bx * 1000 + 150:.0f} {by * 1000 + 150:.0f}\n"
        "LINES\n-9000 -9000 -9000 9000\n"
    )
    path = tmp_path / "cone.map"
    path.write_text(text)
    cone = make(str(path), (0.0, 0.0, 0.0))
    obs_cone, *_ = cone.step(np.zeros(2, np.float32))
    axis = make(str(path), (0.0, 0.0, 0.0), rays_per_sonar=1)
    obs_axis, *_ = axis.step(np.zeros(2, np.float32))
    assert obs_axis[i] == 5.0  # on-axis ray passes beside the box
    assert 1.6 < obs_cone[i] < 2.1  # the cone's edge rays see it
    cone.close()
    axis.close()


def test_sonar_set_is_configurable(arena: str) -> None:
    # the ±50° front pair of the earlier experiments: observation 0 is then the 50° sonar
    old = (1, 3, 4, 6, 10, 13)
    geometry = tuple(ALL_SONARS[i] for i in old)
    pose = (0.0, 0.0, -math.radians(50.0))  # the 50° sonar's axis perpendicular to the wall
    env = make(arena, pose, sonars=old)
    assert env.unwrapped.sonars == geometry
    obs, *_ = env.step(np.zeros(2, np.float32))
    sx, _, _ = _sonar_world_xy(0, env.unwrapped._pose, geometry)
    assert obs[0] == pytest.approx(WALL_FACE_X - sx, abs=0.01)
    env.close()
    # the default set's observation 0, the 30° sonar, looks 20° off the wall's normal: its
    # cone's nearest ray (15° to the side) 5° off, so it reads the wall 1/cos 5° farther
    default = make(arena, pose)
    obs_default, *_ = default.step(np.zeros(2, np.float32))
    assert default.unwrapped.sonars == SONARS == tuple(ALL_SONARS[i] for i in SONAR_INDICES)
    sx, _, _ = _sonar_world_xy(0, default.unwrapped._pose)
    assert obs_default[0] == pytest.approx((WALL_FACE_X - sx) / math.cos(math.radians(5)), abs=0.01)
    default.close()


@pytest.mark.parametrize(
    "sonars",
    [
        (1, 2),
        (1, 1, 2, 3, 4, 5),
        (0, 1, 2, 3, 4, 16),
        [2, 3, 4, 5, 10, 13],
        (True, 3, 4, 5, 10, 13),
    ],
)
def test_bad_sonar_set_refused(sonars: object) -> None:
    with pytest.raises(ValueError, match="WanderConfig.sonars="):
        WanderConfig(sonars=sonars)  # type: ignore[arg-type]


def test_sonar_noise_is_seeded(arena: str) -> None:
    def readings(seed: int) -> np.ndarray:
        env = PeoplebotWanderEnv(
            WanderConfig(world=arena, start_pose=(0.0, 0.0, 0.0), sonar_noise_std_m=0.02)
        )
        out = [env.reset(seed=seed)[0]]
        out += [env.step(np.zeros(2, np.float32))[0] for _ in range(20)]
        env.close()
        return np.array(out)

    a, b, c = readings(1), readings(1), readings(2)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    # noise is around the true reading: std of a static reading ~ 0.02
    assert 0.01 < a[:, 1].std() < 0.04
    assert np.all(a[:, 4:] == 5.0)  # no echo (wall 5.8 m behind) → max range, never noised


def test_dead_and_stuck_faults(arena: str) -> None:
    faults = (SensorFault(1, "dead", 5), SensorFault(2, "stuck", 8))
    env = make(arena, (0.0, 0.0, 0.0), faults=faults)
    rows = [env.step(np.array([0.3, 0.3], np.float32))[0] for _ in range(25)]
    rows = np.array(rows)  # rows[k] is cycle k + 1
    assert np.all(rows[:4, 1] < 5.0) and np.all(rows[4:, 1] == 5.0)  # dead from cycle 5
    assert len(set(rows[:7, 2].tolist())) > 1  # moving: sonar 2 reading changes ...
    assert np.all(rows[7:, 2] == rows[7, 2])  # ... until stuck at its cycle-8 value
    assert rows[-1, 3] < rows[7, 3]  # a healthy sonar keeps seeing the wall come closer
    env.close()
    env = make(arena, (0.0, 0.0, 0.0), faults=(SensorFault(0, "stuck", 0, value_m=1.25),))
    obs, *_ = env.step(np.zeros(2, np.float32))
    assert obs[0] == np.float32(1.25)
    env.close()


@pytest.mark.parametrize(
    ("kw", "msg"),
    [
        ({"sonar": 6, "kind": "dead", "from_cycle": 0}, "sonar=6"),
        ({"sonar": 0, "kind": "broken", "from_cycle": 0}, "kind='broken'"),
        ({"sonar": 0, "kind": "dead", "from_cycle": -1}, "from_cycle=-1"),
        ({"sonar": 0, "kind": "stuck", "from_cycle": 0, "value_m": 9.0}, "value_m=9.0"),
    ],
)
def test_bad_fault_refused(kw: dict, msg: str) -> None:
    with pytest.raises(ValueError, match=msg):
        SensorFault(**kw)
