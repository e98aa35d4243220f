"""The Gymnasium contract of growsnn/PeoplebotWander-v0: check_env, determinism, resume, render."""

from __future__ import annotations

import importlib.util
import math
import pickle
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim
from sim import PeoplebotWanderEnv, WanderConfig
from sim.plot import plot_trajectory

ROOT = Path(__file__).resolve().parents[1]
INFO_KEYS = {
    "bumper_front", "bumper_rear", "crash", "crashes", "speed_mm_s", "wheel_speeds_mm_s",
    "pose", "distance_m", "cycle", "reward_terms",
}  # fmt: skip


def actions(n: int, seed: int = 7) -> np.ndarray:
    """Random wheel commands held for 10 cycles each: drives, turns and crashes."""
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(-1, 1, (n // 10 + 1, 2)), 10, axis=0)[:n].astype(np.float32)


def rollout(env: gym.Env, acts: np.ndarray, seed: int | None = 0) -> list:
    out = [env.reset(seed=seed)] if seed is not None else []
    out += [env.step(a) for a in acts]
    return out


def same(a: list, b: list) -> bool:
    return pickle.dumps(a) == pickle.dumps(b)  # bit-for-bit, including floats in infos


def test_check_env_passes() -> None:
    env = PeoplebotWanderEnv(WanderConfig(max_cycles=50), render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)
    env.close()


def test_registered_and_make_passes_kwargs() -> None:
    assert sim.ENV_ID == "growsnn/PeoplebotWander-v0"
    env = gym.make(sim.ENV_ID, config=WanderConfig(max_cycles=3, reward="run1"))
    assert isinstance(env.unwrapped, PeoplebotWanderEnv)
    assert env.unwrapped.config.reward == "run1"
    obs, info = env.reset(seed=1)
    assert set(info) == INFO_KEYS and env.observation_space.contains(obs)
    assert env.action_space.shape == (2,) and env.action_space.low.min() == -1.0
    results = [env.step(env.action_space.sample()) for _ in range(3)]
    assert [r[3] for r in results] == [False, False, True]  # truncated at max_cycles
    assert not any(r[2] for r in results)  # never terminates
    env.close()


def test_info_contents_while_driving() -> None:
    # start 1.2 m in front of the hall's south wall, drive at it, then drive randomly
    env = PeoplebotWanderEnv(WanderConfig(start_pose=(8.0, 8.2, -math.pi / 2)))
    acts = np.concatenate([np.ones((100, 2), dtype=np.float32), actions(200)])
    rolled = rollout(env, acts)
    infos = [r[4] for r in rolled[1:]]
    assert all(set(i) == INFO_KEYS for i in infos)
    assert [i["cycle"] for i in infos] == list(range(1, 301))
    assert infos[-1]["crashes"] == sum(i["crash"] for i in infos) > 0  # the wall was hit
    assert all(np.diff([i["distance_m"] for i in infos]) >= 0)
    assert max(abs(i["speed_mm_s"]) for i in infos) <= 760
    assert len({r[1] for r in rolled[1:]}) > 20  # reward has contrast
    env.close()


def test_same_seed_same_trajectory_different_seed_different_noise() -> None:
    cfg = WanderConfig(sonar_noise_std_m=0.01)
    a = rollout(PeoplebotWanderEnv(cfg), actions(200), seed=3)
    b = rollout(PeoplebotWanderEnv(cfg), actions(200), seed=3)
    env = PeoplebotWanderEnv(cfg)
    rollout(env, actions(50), seed=9)  # a reused env, reset again: same as fresh
    c = rollout(env, actions(200), seed=3)
    d = rollout(PeoplebotWanderEnv(cfg), actions(200), seed=4)
    assert same(a, b) and same(a, c)
    assert not np.array_equal(a[5][0], d[5][0])


SCRIPT = """
import pickle, sys
import numpy as np
sys.path.insert(0, {tests!r})
from test_sim_env import actions
from sim import PeoplebotWanderEnv, WanderConfig
env = PeoplebotWanderEnv(WanderConfig(sonar_noise_std_m=0.01))
out = [env.reset(seed=3)] + [env.step(a) for a in actions(200)]
sys.stdout.buffer.write(pickle.dumps(out))
"""


def test_determinism_across_processes() -> None:
    here = rollout(PeoplebotWanderEnv(WanderConfig(sonar_noise_std_m=0.01)), actions(200), 3)
    code = SCRIPT.format(tests=str(ROOT / "tests"))
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, check=True, cwd=ROOT, timeout=120
    )
    assert res.stdout == pickle.dumps(here)


def test_get_set_state_resumes_exactly() -> None:
    cfg = WanderConfig(sonar_noise_std_m=0.01, faults=(sim.SensorFault(2, "stuck", 150),))
    acts = actions(400)
    ref_env = PeoplebotWanderEnv(cfg)
    ref = rollout(ref_env, acts)
    env = PeoplebotWanderEnv(cfg)
    rollout(env, acts[:120])
    state = pickle.loads(pickle.dumps(env.get_state()))  # must survive pickling
    first = [env.step(a) for a in acts[120:]]
    fresh = PeoplebotWanderEnv(cfg)  # another env (own pybullet client) restored from the dict
    fresh.set_state(state)
    second = [fresh.step(a) for a in acts[120:]]
    assert same(first, ref[121:]) and same(second, ref[121:])


def test_render_rgb_array_is_a_tiny_renderer_camera_view() -> None:
    env = PeoplebotWanderEnv(render_mode="rgb_array")
    env.reset(seed=0)
    img0 = env.render()
    for a in np.ones((30, 2), dtype=np.float32):
        env.step(a)
    img1 = env.render()
    assert img0.dtype == np.uint8 and img0.shape == (240, 320, 3)
    assert img0.std() > 5  # not a blank frame: floor, walls and robot are drawn
    assert not np.array_equal(img0, img1)  # the camera follows the moving robot
    env.close()


def test_render_top_down_and_plot(tmp_path: Path) -> None:
    env = PeoplebotWanderEnv(render_mode="top_down")
    env.reset(seed=0)
    img0 = env.render()
    poses = []
    for a in actions(40):
        info = env.step(a)[4]
        poses.append(info["pose"])
    img1 = env.render()
    assert img0.dtype == np.uint8 and img0.ndim == 3 and img0.shape[2] == 3
    assert img0.shape[0] > 200 and img0.shape[1] > 300
    assert not np.array_equal(img0, img1)  # the robot moved
    assert (img0 == [200, 30, 30]).all(axis=2).sum() > 20  # the robot is drawn
    out = tmp_path / "traj.png"
    ax = plot_trajectory(env.world, poses, crashes_xy=[poses[-1][:2]], path=out)
    assert out.stat().st_size > 5000 and len(ax.lines) >= 3
    with pytest.raises(ValueError, match="poses has shape"):
        plot_trajectory(env.world, [1.0, 2.0])
    assert PeoplebotWanderEnv().render() is None  # no render mode
    env.close()


@pytest.mark.parametrize(
    ("kw", "msg"),
    [
        ({"max_cycles": 0}, "max_cycles=0"),
        ({"reward": "run9"}, "reward='run9'"),
        ({"sonar_noise_std_m": -1.0}, "sonar_noise_std_m=-1.0"),
        ({"physics_hz": 55}, "physics_hz=55"),
        ({"rays_per_sonar": 0}, "rays_per_sonar=0"),
        ({"start_pose": (1.0, 2.0)}, "start_pose="),
        ({"faults": ("dead",)}, "faults="),
    ],
)
def test_config_validation(kw: dict, msg: str) -> None:
    with pytest.raises(ValueError, match=msg):
        WanderConfig(**kw)


def test_bad_actions_and_modes_refused() -> None:
    env = PeoplebotWanderEnv()
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(np.zeros(2, np.float32))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="expected 2 finite"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="expected 2 finite"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="render_mode='video'"):
        PeoplebotWanderEnv(render_mode="video")
    env.close()


def test_physics_floor_bench_function() -> None:
    spec = importlib.util.spec_from_file_location("sim_floor", ROOT / "bench" / "sim_floor.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    r = mod.measure_sim_cycle(200)
    assert len(r["per_cycle_s"]) == 200 and r["physics_hz"] == 50
    assert 0 < r["median_ms"] < 20 and r["distance_m"] > 1.0


@pytest.mark.slow
def test_full_episode_stays_upright_inside_the_office() -> None:
    env = PeoplebotWanderEnv()
    env.reset(seed=0)
    xmin, ymin, xmax, ymax = env.world.bounds
    acts = actions(20000, seed=0)
    truncs = []
    for i, a in enumerate(acts):
        _, r, term, trunc, info = env.step(a)
        truncs.append(trunc)
        assert -1.0 <= r <= 1.0 and not term
        if i % 500 == 0:
            x, y, _ = info["pose"]
            assert xmin < x < xmax and ymin < y < ymax  # never escapes through a wall
            z = sim.env.p.getBasePositionAndOrientation(env.robot, physicsClientId=env._client)
            assert abs(z[0][2] - 0.15) < 0.01  # never tips over or sinks
    assert truncs[-1] and not any(truncs[:-1])
    assert info["cycle"] == 20000 and info["crashes"] > 0
    env.close()
