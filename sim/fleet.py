"""N kinematic PeopleBots, each in its own copy of a static world, stepped together.

The engine of ``WanderConfig(physics="kinematic")``: :class:`sim.env.PeoplebotWanderEnv` runs a
fleet of one, :class:`sim.vector.PeoplebotWanderVectorEnv` a fleet of N. pybullet holds only
the static worlds (one client per distinct world, built once); the robots are no pybullet
bodies at all: their motion and contacts are :mod:`sim.kinematics` (numpy, against the
worlds' rectangles), and one ``rayTestBatch`` per world and cycle reads every robot's sonars
(the rays, 0.35 m above the floor, could not hit a robot's 0.30 m high bumper shells anyway).
So no robot can see, touch or push another, and a robot's run is bit-identical to its run
alone (tested).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import robot as rb
from ._pybullet import import_pybullet_quietly
from .bullet_world import build_static_world, connect
from .config import WanderConfig
from .geometry import sonar_rays, wrap_angle
from .kinematics import ContactModel, DriveArrays, cos_sin, drive_cycle
from .resolve import resolve_world
from .rewards import RewardFunction, make_reward

p = import_pybullet_quietly()

__all__ = ["CycleBatch", "KinematicFleet"]

#: pybullet's limit of rays per ``rayTestBatch`` call.
MAX_RAYS_PER_BATCH = 16384


@dataclass(frozen=True)
class CycleBatch:
    """One control cycle of the robots ``idx`` of a fleet, as arrays over those robots."""

    idx: np.ndarray
    obs: np.ndarray  # (n, 6) float32
    reward: np.ndarray  # (n,) float64
    truncated: np.ndarray  # (n,) bool
    front: np.ndarray
    rear: np.ndarray
    crash: np.ndarray
    crashes: np.ndarray  # (n,) int64
    speed_mm_s: np.ndarray
    wheels_mm_s: np.ndarray  # (n, 2)
    pose: np.ndarray  # (n, 3), yaw wrapped into [-pi, pi)
    distance_m: np.ndarray
    cycle: np.ndarray  # (n,) int64
    terms: list[dict[str, float]]

    def info(self, j: int) -> dict[str, Any]:
        """Row ``j`` as the single env's info dict (Python scalars, as the dynamic mode's)."""
        return {
            "bumper_front": bool(self.front[j]),
            "bumper_rear": bool(self.rear[j]),
            "crash": bool(self.crash[j]),
            "crashes": int(self.crashes[j]),
            "speed_mm_s": float(self.speed_mm_s[j]),
            "wheel_speeds_mm_s": tuple(self.wheels_mm_s[j].tolist()),
            "pose": tuple(self.pose[j].tolist()),
            "distance_m": float(self.distance_m[j]),
            "cycle": int(self.cycle[j]),
            "reward_terms": self.terms[j],
        }


def _wrap(a: np.ndarray) -> np.ndarray:
    # one element at a time, as the dynamic mode wraps its yaw differences
    return np.fromiter(map(wrap_angle, a.tolist()), np.float64, len(a))


class KinematicFleet:
    """Robots ``0..N-1`` with configs ``configs`` (all ``physics="kinematic"``, one physics
    rate and one ``rays_per_sonar``; worlds, seeds, rewards, sonars, faults and drive limits
    may differ). ``client``: build the (single) world into this pybullet client instead of a
    new ``DIRECT`` one (the single env's, which may be a GUI)."""

    def __init__(self, configs: Sequence[WanderConfig], client: int | None = None) -> None:
        configs = list(configs)
        if not configs or not all(isinstance(c, WanderConfig) for c in configs):
            raise ValueError(f"configs={configs!r}; expected one or more WanderConfig")
        for name in ("physics_hz", "rays_per_sonar"):
            values = sorted({getattr(c, name) for c in configs})
            if len(values) > 1:
                raise ValueError(f"WanderConfig.{name} differs in one fleet: {values}")
        if any(c.physics != "kinematic" for c in configs):
            raise ValueError("KinematicFleet: every WanderConfig needs physics='kinematic'")
        self.configs = configs
        n = len(configs)
        specs = list(dict.fromkeys(c.world for c in configs))
        if client is not None and len(specs) > 1:
            raise ValueError("KinematicFleet: a given client holds one world only")
        self.worlds = [resolve_world(s) for s in specs]
        self.world_of = np.array([specs.index(c.world) for c in configs])
        self.clients: list[int] = []
        self._owns_clients = client is None
        for world in self.worlds:
            c = connect() if client is None else client
            p.resetSimulation(physicsClientId=c)
            build_static_world(c, world)
            self.clients.append(c)
        self.contact = ContactModel(self.worlds, self.world_of)
        self.limits = DriveArrays.of([c.drive for c in configs])
        self.substeps = configs[0].physics_hz // 10
        self.dt_sub = 1.0 / configs[0].physics_hz
        self.cycle_s = WanderConfig.cycle_s
        self.rays_per_sonar = configs[0].rays_per_sonar
        # (2, N, R): the rays' starts, then their ends, in each robot's frame
        local = np.stack(
            [
                np.stack(sonar_rays(c.rays_per_sonar, tuple(rb.ALL_SONARS[i] for i in c.sonars)))
                for c in configs
            ],
            axis=1,
        )
        self._ray_x, self._ray_y = local[..., 0].copy(), local[..., 1].copy()
        self._ray_points = np.full((*self._ray_x.shape, 3), rb.SONAR_HEIGHT_M)
        self.reward_fns: list[RewardFunction] = [
            make_reward(c.reward, c.reward_config) for c in configs
        ]
        self._faults = [tuple(sorted(c.faults, key=lambda f: f.from_cycle)) for c in configs]
        self._noise = np.array([c.sonar_noise_std_m for c in configs])
        self._noisy = self._noise > 0
        self._faulty = np.array([bool(f) for f in self._faults])
        self._any_noisy, self._any_faulty = bool(self._noisy.any()), bool(self._faulty.any())
        self._max_cycles = np.array([c.max_cycles for c in configs])
        self.rngs: list[np.random.Generator | None] = [None] * n
        self.x, self.y, self.yaw = np.zeros(n), np.zeros(n), np.zeros(n)
        #: the speed controllers' ramped (v m/s, ω rad/s), (2, N)
        self.speeds = np.zeros((2, n))
        self.cycle = np.zeros(n, np.int64)
        self.crashes = np.zeros(n, np.int64)
        self.distance_m = np.zeros(n)
        self.pressed_prev = np.zeros(n, bool)
        self.stuck: list[dict[int, float]] = [{} for _ in range(n)]
        self.last_obs = np.full((n, len(rb.SONAR_INDICES)), rb.SONAR_MAX_M, np.float32)

    def __len__(self) -> int:
        return len(self.configs)

    # ------------------------------------------------------------------ episodes
    def reset(self, i: int, rng: np.random.Generator) -> np.ndarray:
        """Start robot ``i``'s episode at its start pose, sonar noise from ``rng``; its
        first observation. A start pose whose footprint overlaps an obstacle is refused."""
        cfg = self.configs[i]
        pose = (
            cfg.start_pose
            if cfg.start_pose is not None
            else self.worlds[self.world_of[i]].start_pose
        )
        x, y, yaw = (np.array([float(v)]) for v in pose)
        pr, pb = self.contact.near_pairs(np.array([i]), x, y, np.zeros(1))
        if len(pr) and (self.contact.separations(pr, pb, x, y, yaw) < 0).any():
            raise ValueError(
                f"start pose {tuple(pose)!r} of world {cfg.world!r}: the footprint overlaps a "
                "wall or box; expected a free pose"
            )
        self.x[i], self.y[i], self.yaw[i] = x[0], y[0], yaw[0]
        self.speeds[:, i] = 0.0
        self.cycle[i] = self.crashes[i] = 0
        self.distance_m[i] = 0.0
        self.pressed_prev[i] = False
        self.stuck[i] = {}
        self.rngs[i] = rng
        self.reward_fns[i].reset()
        obs = self.sonar(np.array([i]))[0]
        self.last_obs[i] = obs
        return obs

    def reset_info(self, i: int) -> dict[str, Any]:
        """The info dict of robot ``i`` right after :meth:`reset` (as the dynamic mode's)."""
        return {
            "bumper_front": False,
            "bumper_rear": False,
            "crash": False,
            "crashes": 0,
            "speed_mm_s": 0.0,
            "wheel_speeds_mm_s": (0.0, 0.0),
            "pose": self.pose(i),
            "distance_m": 0.0,
            "cycle": 0,
            "reward_terms": {},
        }

    def pose(self, i: int) -> tuple[float, float, float]:
        """(x m, y m, yaw rad in [-pi, pi)) of robot ``i``."""
        return (float(self.x[i]), float(self.y[i]), float(_wrap(self.yaw[i : i + 1])[0]))

    # ------------------------------------------------------------------ sensing
    def sonar(self, idx: np.ndarray) -> np.ndarray:
        """(n, 6) float32 sonar readings of robots ``idx`` (cones, noise, faults as the
        dynamic mode's; docs/sim.md "Sonar")."""
        sel = self._rows(idx)
        n = len(idx)
        c, s = cos_sin(self.yaw[sel])
        c, s = c[:, None], s[:, None]
        lx, ly = self._ray_x[:, sel], self._ray_y[:, sel]
        points = self._ray_points[:, sel]  # (2, n, R, 3): starts, ends; z preset
        points[..., 0] = self.x[sel, None] + c * lx - s * ly
        points[..., 1] = self.y[sel, None] + s * lx + c * ly
        rays = lx.shape[2]
        if len(self.clients) == 1:  # one world: its rays' fractions are every robot's
            frac = np.array(self._ray_fractions(self.clients[0], points)).reshape(n, rays)
        else:
            frac = np.ones((n, rays))
            for k, client in enumerate(self.clients):
                rows = self.world_of[idx] == k
                got = self._ray_fractions(client, points[:, rows])
                if got:
                    frac[rows] = np.array(got).reshape(-1, rays)
        n_sonars = rays // self.rays_per_sonar
        out = frac.reshape(n, n_sonars, self.rays_per_sonar).min(axis=2) * rb.SONAR_MAX_M
        noisy = np.flatnonzero(self._noisy[sel]).tolist() if self._any_noisy else []
        for j in noisy:
            i = int(idx[j])
            noise = self.rngs[i].normal(0.0, self._noise[i], n_sonars)
            out[j] = np.where(out[j] < rb.SONAR_MAX_M, out[j] + noise, out[j])
        out = np.minimum(np.maximum(out, rb.SONAR_MIN_M), rb.SONAR_MAX_M)
        faulty = np.flatnonzero(self._faulty[sel]).tolist() if self._any_faulty else []
        for j in faulty:
            i = int(idx[j])
            for f in self._faults[i]:
                if self.cycle[i] < f.from_cycle:
                    break
                if f.kind == "dead":
                    out[j, f.sonar] = rb.SONAR_MAX_M
                else:
                    if f.sonar not in self.stuck[i]:
                        self.stuck[i][f.sonar] = (
                            float(out[j, f.sonar]) if f.value_m is None else f.value_m
                        )
                    out[j, f.sonar] = self.stuck[i][f.sonar]
        return out.astype(np.float32)

    @staticmethod
    def _ray_fractions(client: int, points: np.ndarray) -> list[float]:
        """The hit fraction (1: nothing hit) of each ray of ``points``, shape (2, ..., 3):
        the starts, then the ends; one ``rayTestBatch`` per :data:`MAX_RAYS_PER_BATCH` rays."""
        starts, ends = points[0].reshape(-1, 3), points[1].reshape(-1, 3)
        got: list[float] = []
        for j in range(0, len(starts), MAX_RAYS_PER_BATCH):
            hits = p.rayTestBatch(  # takes the float64 arrays as they are
                starts[j : j + MAX_RAYS_PER_BATCH],
                ends[j : j + MAX_RAYS_PER_BATCH],
                physicsClientId=client,
            )
            got += [h[2] if h[0] >= 0 else 1.0 for h in hits]
        return got

    def _rows(self, idx: np.ndarray) -> slice | np.ndarray:
        """``idx`` as an index: every robot's as a slice (views, not copies)."""
        return slice(None) if len(idx) == len(self) else idx

    # ------------------------------------------------------------------ one cycle
    def step(self, idx: np.ndarray, actions: np.ndarray) -> CycleBatch:
        """One control cycle of robots ``idx`` (sorted, distinct) with wheel commands
        ``actions`` (n, 2), clipped to [-1, 1]; the others do not move."""
        sel = self._rows(idx)
        a = np.minimum(np.maximum(np.asarray(actions, np.float64), -1.0), 1.0)
        lim = self.limits if len(idx) == len(self) else self.limits.take(idx)
        targets = lim.targets(a[:, 0], a[:, 1])
        x0, y0, yaw0 = self.x[sel].copy(), self.y[sel].copy(), self.yaw[sel].copy()
        (x, y, yaw), speeds, front, rear = drive_cycle(
            self.contact,
            idx,
            (x0, y0, yaw0),
            self.speeds[:, sel],
            targets,
            lim,
            self.substeps,
            self.dt_sub,
        )
        self.x[sel], self.y[sel], self.yaw[sel] = x, y, yaw
        self.speeds[:, sel] = speeds
        v, w = speeds
        self.cycle[sel] += 1
        dx, dy, dyaw = x - x0, y - y0, yaw - yaw0  # yaw is not wrapped: dyaw is the turn
        cm, sm = cos_sin(yaw0 + dyaw / 2)
        dt = self.cycle_s
        v_meas = (dx * cm + dy * sm) / dt
        w_meas = dyaw / dt
        step_m = np.sqrt(dx * dx + dy * dy)
        self.distance_m[sel] += step_m
        pressed = front | rear
        crash = pressed & ~self.pressed_prev[sel]
        self.pressed_prev[sel] = pressed
        self.crashes[sel] += crash
        half = w * lim.track / 2
        wheels = np.empty((len(idx), 2))
        np.subtract(v, half, out=wheels[:, 0])
        np.add(v, half, out=wheels[:, 1])
        wheels *= 1000.0
        obs = self.sonar(idx)
        self.last_obs[sel] = obs
        v_norm = np.minimum(np.maximum(v_meas / lim.max_lin, -1.0), 1.0).tolist()
        w_norm = np.minimum(np.maximum(w_meas / lim.max_rot, -1.0), 1.0).tolist()
        cycle, distance = self.cycle[sel].copy(), self.distance_m[sel].copy()
        values, terms = [], []
        fns = self.reward_fns if len(idx) == len(self) else [self.reward_fns[i] for i in idx]
        measured = zip(
            crash.tolist(),
            front.tolist(),
            rear.tolist(),
            v_norm,
            w_norm,
            step_m.tolist(),
            distance.tolist(),
            cycle.tolist(),
            x.tolist(),
            y.tolist(),
            strict=True,
        )
        for fn, (crashed, front_on, rear_on, v_n, w_n, step, total, cyc, x_m, y_m) in zip(
            fns, measured, strict=True
        ):
            value, terms_of_robot = fn.step(
                crashed, front_on, rear_on, v_n, w_n, step, total, cyc, dt, x_m, y_m
            )
            values.append(value)
            terms.append(terms_of_robot)
        pose = np.empty((len(idx), 3))
        pose[:, 0], pose[:, 1], pose[:, 2] = x, y, _wrap(yaw)
        return CycleBatch(
            idx=idx,
            obs=obs,
            reward=np.array(values, np.float64),
            truncated=cycle >= self._max_cycles[sel],
            front=front,
            rear=rear,
            crash=crash,
            crashes=self.crashes[sel].copy(),
            speed_mm_s=v_meas * 1000.0,
            wheels_mm_s=wheels,
            pose=pose,
            distance_m=distance,
            cycle=cycle,
            terms=terms,
        )

    # ------------------------------------------------------------------ exact resume
    def get_state(self, i: int) -> dict[str, Any]:
        """Everything robot ``i`` needs to continue exactly (picklable)."""
        return {
            "physics": "kinematic",
            "pose": (float(self.x[i]), float(self.y[i]), float(self.yaw[i])),
            "ramp": (float(self.speeds[0, i]), float(self.speeds[1, i])),
            "cycle": int(self.cycle[i]),
            "crashes": int(self.crashes[i]),
            "distance_m": float(self.distance_m[i]),
            "pressed_prev": bool(self.pressed_prev[i]),
            "stuck": dict(self.stuck[i]),
            "last_obs": self.last_obs[i].copy(),
            "rng": self.rngs[i].bit_generator.state,
            "reward": self.reward_fns[i].get_state(),
        }

    def set_state(self, i: int, state: dict[str, Any], rng: np.random.Generator) -> None:
        """Restore what :meth:`get_state` returned into robot ``i`` (same config); ``rng``
        receives the saved generator state."""
        if state.get("physics") != "kinematic":
            raise ValueError(f"state of physics={state.get('physics')!r}; expected 'kinematic'")
        self.x[i], self.y[i], self.yaw[i] = state["pose"]
        self.speeds[:, i] = state["ramp"]
        self.cycle[i] = int(state["cycle"])
        self.crashes[i] = int(state["crashes"])
        self.distance_m[i] = float(state["distance_m"])
        self.pressed_prev[i] = bool(state["pressed_prev"])
        self.stuck[i] = dict(state["stuck"])
        self.last_obs[i] = np.array(state["last_obs"], np.float32)
        rng.bit_generator.state = state["rng"]
        self.rngs[i] = rng
        self.reward_fns[i].set_state(state["reward"])

    def close(self) -> None:
        """Disconnect the pybullet clients the fleet opened (not a given one)."""
        for c in self.clients if self._owns_clients else []:
            try:
                p.disconnect(physicsClientId=c)
            except p.error:
                pass
        self.clients = []
