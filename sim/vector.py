"""``PeoplebotWanderVectorEnv``: N wandering PeopleBots as one Gymnasium vector env.

Kinematic configs (``WanderConfig(physics="kinematic")``) run as one
:class:`sim.fleet.KinematicFleet`: one pybullet client per distinct world holds that static
world once, and one ``rayTestBatch`` per world and cycle reads every robot's sonars. Dynamic
configs run N separate :class:`sim.env.PeoplebotWanderEnv` (one pybullet client each: robots in
one dynamic world would push each other). Either way robot i's observations, rewards and infos
are bit-identical to a single env with configs[i] run alone with the same seed and actions.

Autoreset: Gymnasium's default ``NEXT_STEP`` mode. The step after robot i's truncation (at its
``max_cycles``; wandering never terminates) resets robot i instead of stepping it (its action
is ignored, reward 0, not truncated, its info that of ``reset``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .config import WanderConfig
from .env import PeoplebotWanderEnv, wander_spaces
from .fleet import CycleBatch, KinematicFleet

__all__ = ["PeoplebotWanderVectorEnv"]


#: Each info key of a fleet cycle: the :class:`~sim.fleet.CycleBatch` field it comes from,
#: its dtype and its shape per robot.
_INFO_COLUMNS: dict[str, tuple[str, type, tuple[int, ...]]] = {
    "bumper_front": ("front", bool, ()),
    "bumper_rear": ("rear", bool, ()),
    "crash": ("crash", bool, ()),
    "crashes": ("crashes", np.int64, ()),
    "speed_mm_s": ("speed_mm_s", np.float64, ()),
    "wheel_speeds_mm_s": ("wheels_mm_s", np.float64, (2,)),
    "pose": ("pose", np.float64, (3,)),
    "distance_m": ("distance_m", np.float64, ()),
    "cycle": ("cycle", np.int64, ()),
}


class PeoplebotWanderVectorEnv(VectorEnv):
    """N robots, robot i configured by ``configs[i]`` (all of one ``physics`` mode; worlds,
    seeds, start poses, rewards, noise and faults may differ).

    ``reset(seed=s)``: an int seeds robot i with s + i, a sequence gives one seed (or None) per
    robot. ``step(actions)``: (N, 2) wheel commands in [-1, 1]. ``infos``: each key of the
    single env's info as an array over robots (``pose`` (N, 3), ``wheel_speeds_mm_s`` (N, 2),
    ``reward_terms`` a dict of arrays), with Gymnasium's ``_key`` masks.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, configs: Sequence[WanderConfig]) -> None:
        configs = list(configs)
        if not configs or not all(isinstance(c, WanderConfig) for c in configs):
            raise ValueError(f"configs={configs!r}; expected one or more WanderConfig")
        modes = sorted({c.physics for c in configs})
        if len(modes) > 1:
            raise ValueError(f"WanderConfig.physics differs in one vector env: {modes}")
        self.configs = configs
        self.num_envs = len(configs)
        self.physics = modes[0]
        self.render_mode = None
        self._envs: list[PeoplebotWanderEnv] = []
        self._fleet: KinematicFleet | None = None
        if self.physics == "kinematic":
            self._fleet = KinematicFleet(configs)
        else:
            self._envs = [PeoplebotWanderEnv(c) for c in configs]
        self.single_observation_space, self.single_action_space = wander_spaces(configs[0])
        if any(wander_spaces(c)[0] != self.single_observation_space for c in configs):
            raise ValueError("every robot of one vector env needs the same number of sonars")
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._autoreset = np.zeros(self.num_envs, bool)
        self._started = False
        self._obs = np.zeros((self.num_envs, *self.single_observation_space.shape), np.float32)

    @classmethod
    def of(cls, config: WanderConfig, num_envs: int) -> PeoplebotWanderVectorEnv:
        """``num_envs`` robots with the same config (seed them apart with ``reset(seed=...)``)."""
        if not (isinstance(num_envs, int) and num_envs >= 1):
            raise ValueError(f"num_envs={num_envs!r}; expected an int >= 1")
        return cls([config] * num_envs)

    # ------------------------------------------------------------------ seeding and reset
    def _seeds(self, seed: int | Sequence[int | None] | None) -> list[int | None]:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, int | np.integer):
            return [int(seed) + i for i in range(self.num_envs)]
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed={seed!r}; expected an int or {self.num_envs} seeds")
        return seeds

    def _reset_robot(self, i: int, seed: int | None) -> tuple[np.ndarray, dict[str, Any]]:
        if self._fleet is None:
            return self._envs[i].reset(seed=seed)
        if seed is not None or self._rngs[i] is None:
            self._rngs[i], _ = seeding.np_random(seed)
        obs = self._fleet.reset(i, self._rngs[i])
        return obs, self._fleet.reset_info(i)

    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every robot (``options["reset_mask"]``: only those marked True)."""
        seeds = self._seeds(seed)
        mask = np.ones(self.num_envs, bool)
        if options is not None and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"])
            if mask.shape != (self.num_envs,) or mask.dtype != np.bool_:
                raise ValueError(
                    f"options['reset_mask']={options['reset_mask']!r}; expected "
                    f"{self.num_envs} bools"
                )
        if not self._started and not mask.all():
            raise ValueError("the first reset must reset every robot (no reset_mask)")
        self._started = True
        infos: list[dict[str, Any] | None] = [None] * self.num_envs
        for i in np.flatnonzero(mask).tolist():
            self._obs[i], infos[i] = self._reset_robot(i, seeds[i])
        self._autoreset[mask] = False
        return self._obs.copy(), self._stack(infos)

    # ------------------------------------------------------------------ step
    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("step() before reset(); call reset(seed=...) first")
        a = np.asarray(actions, np.float64)
        if a.shape != (self.num_envs, 2) or not np.isfinite(a).all():
            raise ValueError(
                f"actions of shape {a.shape}; expected ({self.num_envs}, 2) finite wheel "
                "commands in [-1, 1]"
            )
        rewards = np.zeros(self.num_envs)
        truncated = np.zeros(self.num_envs, bool)
        infos: list[dict[str, Any] | None] = [None] * self.num_envs
        for i in np.flatnonzero(self._autoreset).tolist():
            self._obs[i], infos[i] = self._reset_robot(i, None)
        idx = np.flatnonzero(~self._autoreset)
        terminated = np.zeros(self.num_envs, bool)
        if self._fleet is not None:
            out = self._fleet.step(idx, a[idx]) if len(idx) else None
            if out is not None:
                self._obs[idx] = out.obs
                rewards[idx] = out.reward
                truncated[idx] = out.truncated
            stacked = self._fleet_infos(out, infos)
        else:
            for i in idx.tolist():
                self._obs[i], rewards[i], _, truncated[i], infos[i] = self._envs[i].step(a[i])
            stacked = self._stack(infos)
        self._autoreset = truncated.copy()
        return self._obs.copy(), rewards, terminated, truncated, stacked

    def _fleet_infos(
        self, out: CycleBatch | None, reset: list[dict[str, Any] | None]
    ) -> dict[str, Any]:
        """The infos of a fleet cycle as arrays, built over robots at once: what
        :meth:`_stack` makes of the per-robot dicts (robots in ``reset`` were reset)."""
        n = self.num_envs
        if out is not None and len(out.idx) == n:  # every robot stepped: the batch's arrays
            infos: dict[str, Any] = {k: getattr(out, c[0]) for k, c in _INFO_COLUMNS.items()}
        else:
            infos = {k: np.zeros((n, *c[2]), c[1]) for k, c in _INFO_COLUMNS.items()}
            for i, info in enumerate(reset):
                if info is not None:
                    infos["pose"][i] = info["pose"]
            if out is not None:
                for key, (field, _, _) in _INFO_COLUMNS.items():
                    infos[key][out.idx] = getattr(out, field)
        infos["reward_terms"] = _terms(out, n)
        masks = np.ones((len(infos), n), bool)  # one block, a row per key
        for row, key in enumerate(list(infos)):
            infos[f"_{key}"] = masks[row]
        return infos

    def _stack(self, infos: list[dict[str, Any] | None]) -> dict[str, Any]:
        """Per-robot info dicts → Gymnasium's dict of arrays with ``_key`` masks."""
        out: dict[str, Any] = {}
        for i, info in enumerate(infos):
            if info is not None:
                out = self._add_info(out, _as_arrays(info), i)
        return out

    # ------------------------------------------------------------------ state and close
    def get_state(self, i: int) -> dict[str, Any]:
        """Robot ``i``'s exact-resume state (as the single env's ``get_state``)."""
        if self._fleet is None:
            return self._envs[i].get_state()
        return self._fleet.get_state(i)

    def set_state(self, i: int, state: dict[str, Any]) -> None:
        """Restore robot ``i`` from :meth:`get_state` (or a single env's of the same config)."""
        if self._fleet is None:
            self._envs[i].set_state(state)
            return
        if self._rngs[i] is None:
            self._rngs[i], _ = seeding.np_random(None)
        self._fleet.set_state(i, state, self._rngs[i])
        self._obs[i] = self._fleet.last_obs[i]

    def close_extras(self, **kwargs: Any) -> None:
        if self._fleet is not None:
            self._fleet.close()
        for env in self._envs:
            env.close()


def _terms(out: CycleBatch | None, n: int) -> dict[str, np.ndarray]:
    """The reward terms of a fleet cycle over all ``n`` robots, each with its ``_key`` mask
    (the robots that stepped)."""
    terms: dict[str, np.ndarray] = {}
    if out is None:
        return terms
    idx = out.idx
    keys = tuple(out.terms[0]) if out.terms else ()
    if all(tuple(t) == keys for t in out.terms):  # one reward's terms: a table
        table = np.array([list(t.values()) for t in out.terms], np.float64).reshape(-1, len(keys))
        values = np.zeros((len(keys), n))
        values[:, idx] = table.T
        have = np.zeros((len(keys), n), bool)
        have[:, idx] = True
        for col, key in enumerate(keys):
            terms[key], terms[f"_{key}"] = values[col], have[col]
        return terms
    for key in dict.fromkeys(k for t in out.terms for k in t):
        have = np.zeros(n, bool)
        have[idx] = [key in t for t in out.terms]
        column = np.zeros(n)
        column[idx] = [t.get(key, 0.0) for t in out.terms]
        terms[key], terms[f"_{key}"] = column, have
    return terms


def _as_arrays(info: dict[str, Any]) -> dict[str, Any]:
    # tuples (pose, wheel speeds) become arrays, so that they stack into (N, k) arrays
    return {k: np.asarray(v, np.float64) if isinstance(v, tuple) else v for k, v in info.items()}
