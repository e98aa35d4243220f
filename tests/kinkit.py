"""Recorded kinematic trajectories: the scenarios, how a run is recorded, and the fixture.

A scenario is a few robots in one world, each with its own config, seed and random wheel
commands held for 10 cycles (as ``bench/kinematic.py`` drives them: they cruise, turn, crash,
push and back off). :func:`record_solo` drives each robot in its own
:class:`sim.PeoplebotWanderEnv`, :func:`record_vector` drives any set of robots, of any
scenarios and in any order, as one :class:`sim.PeoplebotWanderVectorEnv`; both give, per robot
and cycle, the pose, sonar readings, reward, crash flag and a 64-bit digest of everything the
env returned (observation, reward, flags and the whole info dict, bit for bit), and a digest
of the robot's exact-resume state at the end. A robot's truncation is followed by the vector
env's next-step autoreset, which the solo recording repeats with ``reset()``.

``tests/fixtures/kinematic_trajectories.npz`` holds these records as the kinematic simulator
made them when the fixture was written; ``tests/test_sim_kinematic_identity.py`` checks that
the simulator still makes them, solo and batched. Write it again (only when a change of the
simulator's results is intended) with ``python tests/kinkit.py``.
"""

from __future__ import annotations

import hashlib
import math
import os
import pickle
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim import PeoplebotWanderEnv, PeoplebotWanderVectorEnv, SensorFault, WanderConfig
from sim.robot import DriveLimits

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "kinematic_trajectories.npz"
CYCLES = 300
HOLD = 10


def shared_map() -> Path:
    """The GPL office map, read from the shared data folder (never copied into the repo)."""
    root = os.environ.get("GROWSNN_SHARED")
    base = Path(root) if root else Path(__file__).resolve().parents[2] / "shared"
    return base / "maps" / "AMROffice.map"


#: start poses in the office (x, y, yaw): near walls, boxes and in the open hall
POSES = (
    (3.6, 7.6, math.pi),
    (10.0, 10.0, math.pi / 2),
    (6.0, 12.3, 0.4),
    (16.4, 24.4, 2.0),
    (7.0, 16.4, -1.0),
    (12.3, 3.0, 1.2),
    (2.5, 3.0, -2.5),
)


@dataclass(frozen=True)
class Robot:
    """One recorded robot: scenario name, index in it, config and seed."""

    scenario: str
    index: int
    config: WanderConfig
    seed: int

    @property
    def key(self) -> str:
        return f"{self.scenario}.{self.index}"


def _kin(**kw: Any) -> WanderConfig:
    return WanderConfig(physics="kinematic", **kw)


def _mixed() -> list[WanderConfig]:
    """Office robots that differ: start poses, rewards, noise, faults, drive limits, and
    episodes short enough to autoreset within the recording."""
    return [
        _kin(start_pose=POSES[0], sonar_noise_std_m=0.01, max_cycles=150),
        _kin(
            start_pose=POSES[1],
            reward="run1",
            faults=(SensorFault(0, "stuck", 100), SensorFault(4, "dead", 200)),
        ),
        _kin(start_pose=POSES[2], reward="run2", sonar_noise_std_m=0.02, max_cycles=120),
        _kin(start_pose=POSES[3], drive=DriveLimits(lin_accel=0.5, rot_decel=2.5)),
    ]


def scenarios() -> dict[str, list[WanderConfig]]:
    """Every scenario's configs (the shared map's only if it is present)."""
    out = {
        "office": [_kin(start_pose=p) for p in POSES[:6]],
        "gen3": [_kin(world="gen:3")] * 6,
        "mixed": _mixed(),
    }
    if shared_map().is_file():
        out["amroffice"] = [_kin(world=str(shared_map()))] * 6
    return out


def robots() -> list[Robot]:
    """Every robot of every scenario; seeds differ across all of them."""
    out = []
    for k, (name, cfgs) in enumerate(scenarios().items()):
        out += [Robot(name, i, c, 100 * k + i) for i, c in enumerate(cfgs)]
    return out


def held_commands(robot: Robot) -> np.ndarray:
    """(CYCLES // HOLD, 2) random wheel commands in [-1, 1], one stream per robot: mostly
    forward, so that the robots reach walls and push them within the recording."""
    rng = np.random.default_rng(robot.seed)
    base = rng.uniform(-0.4, 1.0, CYCLES // HOLD)
    turn = rng.uniform(-0.6, 0.6, CYCLES // HOLD)
    return np.clip(np.stack([base - turn, base + turn], axis=1), -1, 1).astype(np.float32)


def commands(held: np.ndarray) -> np.ndarray:
    """(CYCLES, 2): each held command for HOLD cycles."""
    return np.repeat(held, HOLD, axis=0)


def plain(x: Any) -> Any:
    """Arrays, numpy scalars and tuples → Python lists and scalars (pickled bit for bit)."""
    if isinstance(x, dict):
        return {k: plain(v) for k, v in x.items()}
    if isinstance(x, np.ndarray | np.generic):
        return x.tolist()
    if isinstance(x, tuple | list):
        return [plain(v) for v in x]
    return x


def digest(x: Any) -> int:
    """64 bits of BLAKE2b over the pickled plain form of ``x``."""
    h = hashlib.blake2b(pickle.dumps(plain(x), protocol=4), digest_size=8)
    return int.from_bytes(h.digest(), "little")


class Recording:
    """Per robot: pose (CYCLES + 1, 3), obs (CYCLES + 1, 6) float32, reward, crash, digest
    (row 0: the first reset), and the digest of the final exact-resume state."""

    def __init__(self, keys: list[str]) -> None:
        n = CYCLES + 1
        self.keys = keys
        self.pose = {k: np.zeros((n, 3)) for k in keys}
        self.obs = {k: np.zeros((n, 6), np.float32) for k in keys}
        self.reward = {k: np.zeros(n) for k in keys}
        self.crash = {k: np.zeros(n, bool) for k in keys}
        self.digest = {k: np.zeros(n, np.uint64) for k in keys}
        self.state = {k: np.uint64(0) for k in keys}

    def put(
        self, key: str, t: int, obs: Any, reward: float, info: dict[str, Any], out: Any
    ) -> None:
        self.pose[key][t] = info["pose"]
        self.obs[key][t] = obs
        self.reward[key][t] = reward
        self.crash[key][t] = info["crash"]
        self.digest[key][t] = digest(out)

    def save(self, path: Path, held: dict[str, np.ndarray]) -> None:
        arrays = {f"{k}/held": held[k] for k in self.keys}
        for k in self.keys:
            arrays |= {f"{k}/pose": self.pose[k], f"{k}/obs": self.obs[k]}
            arrays |= {f"{k}/reward": self.reward[k], f"{k}/crash": self.crash[k]}
            arrays |= {f"{k}/digest": self.digest[k], f"{k}/state": np.array(self.state[k])}
        np.savez_compressed(path, **arrays)

    @classmethod
    def load(cls, path: Path, held: dict[str, np.ndarray] | None = None) -> Recording:
        with np.load(path) as z:
            keys = list(dict.fromkeys(f.split("/")[0] for f in z.files if "/" in f))
            rec = cls(keys)
            for k in keys:
                rec.pose[k], rec.obs[k] = z[f"{k}/pose"], z[f"{k}/obs"]
                rec.reward[k], rec.crash[k] = z[f"{k}/reward"], z[f"{k}/crash"]
                rec.digest[k], rec.state[k] = z[f"{k}/digest"], z[f"{k}/state"][()]
                if held is not None:
                    held[k] = z[f"{k}/held"]
        return rec


def record_solo(group: list[Robot], held: dict[str, np.ndarray], into: Recording) -> None:
    """Each robot of ``group`` alone in a single env, with next-step autoreset."""
    for r in group:
        env = PeoplebotWanderEnv(r.config)
        obs, info = env.reset(seed=r.seed)
        into.put(r.key, 0, obs, 0.0, info, (obs, info))
        truncated = False
        for t, a in enumerate(commands(held[r.key]), start=1):
            if truncated:
                obs, info = env.reset()
                out: Any = (obs, info)
                reward, truncated = 0.0, False
            else:
                out = env.step(a)
                obs, reward, _, truncated, info = out
            into.put(r.key, t, obs, reward, info, out)
        into.state[r.key] = np.uint64(digest(env.get_state()))
        env.close()


def robot_info(infos: dict[str, Any], i: int) -> dict[str, Any]:
    """Robot i's info dict out of a vector env's dict of arrays (its ``_key`` masks set)."""
    return {
        k: robot_info(v, i) if isinstance(v, dict) else plain(v[i])
        for k, v in infos.items()
        if not k.startswith("_") and infos[f"_{k}"][i]
    }


def record_vector(group: list[Robot], held: dict[str, np.ndarray], into: Recording) -> None:
    """The robots of ``group`` as one vector env, robot i of the env being ``group[i]``."""
    venv = PeoplebotWanderVectorEnv([r.config for r in group])
    obs, infos = venv.reset(seed=[r.seed for r in group])
    acts = np.stack([commands(held[r.key]) for r in group], axis=1)
    resetting = np.zeros(len(group), bool)
    for i, r in enumerate(group):
        info = robot_info(infos, i)
        into.put(r.key, 0, obs[i], 0.0, info, (obs[i], info))
    for t, a in enumerate(acts, start=1):
        obs, rew, term, trunc, infos = venv.step(a)
        for i, r in enumerate(group):
            info = robot_info(infos, i)
            if resetting[i]:  # the single env's reset() returns (obs, info) only
                out: Any = (obs[i], info)
            else:
                out = (obs[i], rew[i], term[i], trunc[i], info)
            into.put(r.key, t, obs[i], rew[i], info, out)
        resetting = trunc.copy()
    for i, r in enumerate(group):
        into.state[r.key] = np.uint64(digest(venv.get_state(i)))
    venv.close()


def differences(got: Recording, want: Recording, keys: list[str]) -> list[str]:
    """One line per robot whose recording is not bit-identical: the first cycle that differs."""
    out = []
    for k in keys:
        bad = np.flatnonzero(got.digest[k] != want.digest[k])
        if len(bad):
            t = int(bad[0])
            out.append(
                f"{k}: {len(bad)} cycles differ from cycle {t}: pose {got.pose[k][t].tolist()} "
                f"vs {want.pose[k][t].tolist()}, obs {got.obs[k][t].tolist()} vs "
                f"{want.obs[k][t].tolist()}, reward {float(got.reward[k][t])!r} vs "
                f"{float(want.reward[k][t])!r}"
            )
        elif got.state[k] != want.state[k]:
            out.append(f"{k}: the final exact-resume state differs")
    return out


def write_fixture(path: Path = FIXTURE) -> None:
    """Record every robot solo and as one vector env; both must agree; save with the
    held commands."""
    group = robots()
    held = {r.key: held_commands(r) for r in group}
    keys = [r.key for r in group]
    solo, vec = Recording(keys), Recording(keys)
    record_solo(group, held, solo)
    record_vector(group, held, vec)
    bad = differences(vec, solo, keys)
    if bad:
        raise SystemExit("solo and vector recordings differ:\n" + "\n".join(bad))
    solo.save(path, held)
    crashes = {k: int(solo.crash[k].sum()) for k in keys}
    print(f"wrote {path.name}: {len(keys)} robots x {CYCLES} cycles, crashes {crashes}")


if __name__ == "__main__":
    sys.exit(write_fixture())
