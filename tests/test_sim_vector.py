"""PeoplebotWanderVectorEnv: each robot of a batch is its own solo run, bit for bit."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from kinkit import POSES, plain, robot_info

import sim
from sim import PeoplebotWanderEnv, PeoplebotWanderVectorEnv, SensorFault, WanderConfig

ROOT = Path(__file__).resolve().parents[1]
# a 6 x 4 m room (a second world in one batch)
ROOM = """2D-Map
NumLines: 4
LINES
0 0 6000 0
6000 0 6000 4000
6000 4000 0 4000
0 4000 0 0
"""


def actions(n: int, robots: int, seed: int) -> np.ndarray:
    """(n, robots, 2) random wheel commands held for 10 cycles each, one stream per robot."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-1, 1, (n // 10 + 1, robots, 2))
    return np.repeat(a, 10, axis=0)[:n].astype(np.float32)


def solo(cfg: WanderConfig, seed: int, acts: np.ndarray) -> list:
    env = PeoplebotWanderEnv(cfg)
    obs, info = env.reset(seed=seed)
    out = [plain((obs, info))]
    out += [plain(env.step(a)) for a in acts]
    env.close()
    return out


def batched(cfgs: list[WanderConfig], seeds: list[int], acts: np.ndarray) -> list[list]:
    venv = PeoplebotWanderVectorEnv(cfgs)
    obs, infos = venv.reset(seed=seeds)
    runs = [[plain((obs[i], robot_info(infos, i)))] for i in range(len(cfgs))]
    for a in acts:
        obs, rew, term, trunc, infos = venv.step(a)
        for i, run in enumerate(runs):
            run.append(plain((obs[i], rew[i], term[i], trunc[i], robot_info(infos, i))))
    venv.close()
    return runs


@pytest.mark.parametrize("n", [1, 3, 7])
def test_each_robot_of_a_kinematic_batch_is_bit_identical_to_its_solo_run(
    n: int, tmp_path: Path
) -> None:
    room = tmp_path / "room.map"
    room.write_text(ROOM)
    cfgs = []
    for i in range(n):
        kw: dict[str, Any] = {"physics": "kinematic", "start_pose": POSES[(i + n - 1) % len(POSES)]}
        if i == 1:  # a second world in the batch
            kw.update(world=str(room), start_pose=(3.0, 2.0, 0.5))
        if i % 2 == 0:
            kw.update(sonar_noise_std_m=0.01)
        if i == 2:
            kw.update(faults=(SensorFault(0, "stuck", 300), SensorFault(4, "dead", 500)))
        cfgs.append(WanderConfig(**kw))
    seeds = [100 + 7 * i + n for i in range(n)]
    acts = actions(1000, n, seed=n)
    runs = batched(cfgs, seeds, acts)
    crashes = 0
    for i in range(n):
        alone = solo(cfgs[i], seeds[i], acts[:, i])
        assert pickle.dumps(runs[i]) == pickle.dumps(alone), f"robot {i} of {n}"
        crashes += alone[-1][4]["crashes"]
    assert crashes > 0  # the runs include contacts


def test_vector_env_matches_gymnasiums_sync_vector_env_with_autoreset() -> None:
    # The reference semantics: SyncVectorEnv over single envs (next-step autoreset). Robot 1
    # truncates at 25 cycles and robot 0 at 40, so both are reset within the 60 steps.
    for physics in ("kinematic", "dynamic"):
        cfgs = [
            WanderConfig(physics=physics, max_cycles=40, start_pose=POSES[0]),
            WanderConfig(physics=physics, max_cycles=25, sonar_noise_std_m=0.01),
        ]
        ours = PeoplebotWanderVectorEnv(cfgs)
        ref = gym.vector.SyncVectorEnv([lambda c=c: PeoplebotWanderEnv(c) for c in cfgs])
        assert ours.metadata["autoreset_mode"] == ref.metadata["autoreset_mode"]
        assert ours.observation_space == ref.observation_space
        assert ours.action_space == ref.action_space
        a = ours.reset(seed=3)
        b = ref.reset(seed=3)
        assert pickle.dumps(plain(a[0])) == pickle.dumps(plain(b[0]))
        truncs = 0
        for act in actions(60, 2, seed=5):
            a, b = ours.step(act), ref.step(act)
            assert a[0].dtype == np.float32 and a[1].dtype == np.float64 and a[3].dtype == bool
            assert pickle.dumps(plain(a[:4])) == pickle.dumps(plain(b[:4]))
            for i in range(2):
                assert pickle.dumps(robot_info(a[4], i)) == pickle.dumps(robot_info(b[4], i))
            truncs += int(a[3].sum())
        assert truncs >= 3
        assert a[4]["pose"].shape == (2, 3) and a[4]["crashes"].dtype == np.int64
        ours.close()
        ref.close()


def test_vector_env_seeding_state_and_bad_input() -> None:
    cfg = WanderConfig(physics="kinematic", sonar_noise_std_m=0.02)
    venv = PeoplebotWanderVectorEnv.of(cfg, 3)
    obs0, _ = venv.reset(seed=10)
    obs1, _ = venv.reset(seed=[10, 11, 12])
    assert np.array_equal(obs0, obs1) and not np.array_equal(obs0[0], obs0[1])
    acts = actions(80, 3, seed=1)
    for a in acts[:30]:
        venv.step(a)
    state = pickle.loads(pickle.dumps(venv.get_state(1)))
    rest = [venv.step(a) for a in acts[30:]]
    single = PeoplebotWanderEnv(cfg)
    single.set_state(state)  # a robot's state resumes in a single env
    again = [single.step(a[1]) for a in acts[30:]]
    assert pickle.dumps([plain(r[0][1]) for r in rest]) == pickle.dumps(
        [plain(r[0]) for r in again]
    )
    with pytest.raises(ValueError, match=r"expected \(3, 2\) finite"):
        venv.step(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="expected an int or 3 seeds"):
        venv.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="physics differs"):
        PeoplebotWanderVectorEnv([cfg, WanderConfig()])
    with pytest.raises(ValueError, match="num_envs=0"):
        PeoplebotWanderVectorEnv.of(cfg, 0)
    venv.close()


HEADLESS = """
import gymnasium as gym
from gymnasium.utils.env_checker import check_env
import sim
env = gym.make(sim.ENV_ID)
assert env.spec.max_episode_steps == sim.WanderConfig().max_cycles
check_env(env.unwrapped)
check_env(gym.make(sim.ENV_ID, config=sim.WanderConfig(physics="kinematic")).unwrapped)
try:
    gym.make(sim.ENV_ID, render_mode="human")
except RuntimeError as e:
    assert "needs a display" in str(e), e
else:
    raise SystemExit("human mode without a display did not raise")
print("headless ok")
"""


def test_checker_on_the_registered_env_in_a_headless_process() -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    res = subprocess.run(
        [sys.executable, "-c", HEADLESS],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert "headless ok" in res.stdout


def test_registered_time_limit_agrees_with_max_cycles() -> None:
    env = gym.make(sim.ENV_ID, config=WanderConfig(max_cycles=5))
    assert env.spec.max_episode_steps == WanderConfig().max_cycles
    env.reset(seed=0)
    truncs = [env.step(np.zeros(2, np.float32))[3] for _ in range(5)]
    assert truncs == [False] * 4 + [True]  # the env's own truncation, not the wrapper's
    env.close()
    long = gym.make(
        sim.ENV_ID, config=WanderConfig(physics="kinematic", max_cycles=30), max_episode_steps=30
    )
    assert long.spec.max_episode_steps == 30
    long.close()


def test_kinematic_bench_runs_at_tiny_size() -> None:
    res = subprocess.run(
        [
            sys.executable,
            str(ROOT / "bench" / "kinematic.py"),
            "--cycles",
            "10",
            "--sizes",
            "2",
            "--repeats",
            "1",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    lines = [ln for ln in res.stdout.splitlines() if "robot-cycles/s" in ln]
    assert len(lines) == 3 and "x 1.00" in lines[0] and "N=2" in lines[2]
    bad = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "kinematic.py"), "--sizes", "a"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert bad.returncode == 2 and "--sizes='a'" in bad.stderr
