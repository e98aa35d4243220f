"""``growsnn/PeoplebotWander-v0``: a pybullet PeopleBot wandering in an office (paper Sect. 6).

One ``step`` is one 100 ms control cycle of the robot: the wheel commands go through the
PeopleBot's speed limits and acceleration ramps (:class:`sim.robot.VelocityRamp`, updated every
physics substep), the wheels drive the robot through real wheel–floor contact, bumper contacts
are polled after every substep (so no crash inside a cycle is missed), then one
``rayTestBatch`` reads the six sonars and the configured reward is computed. That is the
default ``WanderConfig(physics="dynamic")``; with ``physics="kinematic"`` the env runs a
:class:`sim.fleet.KinematicFleet` of one robot instead (MobileSim-like kinematics, docs/sim.md).
"""

from __future__ import annotations

import math
import os
import tempfile
from importlib import resources
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import robot as rb
from ._pybullet import import_pybullet_quietly
from .bullet_world import build_static_world, connect, has_display
from .config import SensorFault, WanderConfig
from .fleet import KinematicFleet
from .geometry import sonar_rays, wrap_angle, yaw_of_quaternion
from .resolve import resolve_world
from .rewards import RewardFunction, make_reward
from .worlds import World

p = import_pybullet_quietly()

__all__ = ["PeoplebotWanderEnv", "SensorFault", "WanderConfig", "wander_spaces"]

#: A bumper counts as pressed when an obstacle is within this distance of it (switch travel).
BUMPER_TRAVEL_M = rb.BUMPER_TRAVEL_M
#: Torque limit of each wheel motor (N·m): 26 N at the rim, ~4x what the 0.6 m/s² ramp needs
#: for the 19 kg robot but below the wheels' traction, so against a wall the wheels stall
#: instead of spinning on the floor (as a PeopleBot's do).
WHEEL_TORQUE_NM = 2.5
#: A wheel whose measured speed is this far (m/s) from the ramp's set-point is stalled; the
#: ramp then restarts from the measured speeds (no 1.25 s of "braking" a blocked wheel).
STALL_TOLERANCE_M_S = 0.1
#: Physics steps with zero wheel speed after a reset, to let the robot settle on the floor.
SETTLE_STEPS = 20


def wander_spaces(config: WanderConfig) -> tuple[spaces.Box, spaces.Box]:
    """(observation space, action space) of one robot: ``len(config.sonars)`` sonar ranges in
    [0, 5] m (float32), and (left, right) wheel commands in [-1, 1] (float32)."""
    obs = spaces.Box(0.0, rb.SONAR_MAX_M, (len(config.sonars),), np.float32)
    return obs, spaces.Box(-1.0, 1.0, (2,), np.float32)


class PeoplebotWanderEnv(gym.Env[np.ndarray, np.ndarray]):
    """The wandering task: observations are 6 sonar ranges (m), actions 2 wheel commands."""

    metadata = {"render_modes": ["rgb_array", "top_down", "human"], "render_fps": 10}

    def __init__(self, config: WanderConfig | None = None, render_mode: str | None = None) -> None:
        if config is None:
            config = WanderConfig()
        if not isinstance(config, WanderConfig):
            raise ValueError(f"config={config!r}; expected a WanderConfig or None")
        modes = type(self).metadata["render_modes"]
        if render_mode is not None and render_mode not in modes:
            raise ValueError(
                f"render_mode={render_mode!r}; expected None, 'rgb_array', 'top_down' or 'human'"
            )
        if not has_display():
            # what this machine can show: Gymnasium's checker tries every listed mode
            self.metadata = {**self.metadata, "render_modes": [m for m in modes if m != "human"]}
        self.config = config
        self.render_mode = render_mode
        self.world: World = resolve_world(config.world)
        #: (x mm, y mm, heading deg) of the sonars in observation order
        self.sonars = tuple(rb.ALL_SONARS[i] for i in config.sonars)
        self.observation_space, self.action_space = wander_spaces(config)
        self.reward_fn: RewardFunction = make_reward(config.reward, config.reward_config)
        self.ramp = rb.VelocityRamp(config.drive)
        self._substeps = config.physics_hz // 10
        self._dt_sub = 1.0 / config.physics_hz
        # all ray starts then all ray ends, as one array: two numpy expressions per cycle
        ray_from, ray_to = sonar_rays(config.rays_per_sonar, self.sonars)
        self._n_rays = len(ray_from)
        local = np.concatenate([ray_from, ray_to])
        self._ray_local_x = local[:, 0].copy()
        self._ray_local_y = local[:, 1].copy()
        self._ray_buf = np.full_like(local, rb.SONAR_HEIGHT_M)
        self._urdf = str(resources.files("sim") / "peoplebot.urdf")
        self._client = connect(gui=render_mode == "human")
        self._renderer: Any = None
        self._built = False
        #: kinematic mode: the robot's engine (a fleet of one in this env's client)
        self._fleet = (
            KinematicFleet([config], self._client) if config.physics == "kinematic" else None
        )
        self._render_body: int | None = None
        self._faults = tuple(sorted(config.faults, key=lambda f: f.from_cycle))
        self._init_counters()

    # ------------------------------------------------------------------ world construction
    def _init_counters(self) -> None:
        self.cycle = 0
        self.crashes = 0
        self.distance_m = 0.0
        self._pressed_prev = False
        self._stuck: dict[int, float] = {}
        self._last_obs = np.full(len(self.sonars), rb.SONAR_MAX_M, np.float32)
        self._pose = (0.0, 0.0, 0.0)

    def _build(self) -> None:
        c = self._client
        cfg = self.config
        p.resetSimulation(physicsClientId=c)
        p.setPhysicsEngineParameter(
            fixedTimeStep=self._dt_sub,
            numSubSteps=0,
            numSolverIterations=cfg.solver_iterations,
            deterministicOverlappingPairs=1,
            physicsClientId=c,
        )
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        self._static = build_static_world(c, self.world)
        self._obstacles = self._static[1:]
        x, y, yaw = cfg.start_pose if cfg.start_pose is not None else self.world.start_pose
        self.robot = p.loadURDF(
            self._urdf,
            [x, y, rb.BASE_HEIGHT_M + 0.002],
            p.getQuaternionFromEuler([0, 0, yaw]),
            physicsClientId=c,
        )
        names = {
            p.getJointInfo(self.robot, j, physicsClientId=c)[12].decode(): j
            for j in range(p.getNumJoints(self.robot, physicsClientId=c))
        }
        self._wheels = [names["left_wheel"], names["right_wheel"]]
        self._front = names["front_bumper"]
        self._rear = names["rear_bumper"]
        for w in self._wheels:
            p.changeDynamics(self.robot, w, lateralFriction=1.0, physicsClientId=c)
        # the chassis link's only collision shapes are the two caster spheres
        p.changeDynamics(
            self.robot,
            -1,
            lateralFriction=0.0,
            spinningFriction=0.0,
            rollingFriction=0.0,
            physicsClientId=c,
        )
        for link in (self._front, self._rear):
            p.changeDynamics(
                self.robot, link, lateralFriction=0.3, restitution=0.0, physicsClientId=c
            )
        # settle on the floor with the wheels held
        for _ in range(SETTLE_STEPS):
            self._set_wheels(0.0, 0.0)
            p.stepSimulation(physicsClientId=c)
        self._built = True

    def _set_wheels(self, vl: float, vr: float) -> None:
        r = rb.WHEEL_RADIUS_M
        p.setJointMotorControlArray(
            self.robot,
            self._wheels,
            p.VELOCITY_CONTROL,
            targetVelocities=[vl / r, vr / r],
            forces=[WHEEL_TORQUE_NM, WHEEL_TORQUE_NM],
            physicsClientId=self._client,
        )

    def _bumpers(self) -> tuple[bool, bool]:
        """(front, rear) pressed now: contacts of the bumper links with walls and boxes."""
        front = rear = False
        for body in self._obstacles:
            for cp in p.getContactPoints(
                bodyA=self.robot, bodyB=body, physicsClientId=self._client
            ):
                if cp[8] <= BUMPER_TRAVEL_M:
                    if cp[3] == self._front:
                        front = True
                    elif cp[3] == self._rear:
                        rear = True
        return front, rear

    def _read_pose(self) -> tuple[float, float, float]:
        pos, orn = p.getBasePositionAndOrientation(self.robot, physicsClientId=self._client)
        return (pos[0], pos[1], yaw_of_quaternion(orn))

    # ------------------------------------------------------------------ sensing
    def _sonar(self) -> np.ndarray:
        x, y, yaw = self._pose
        cs, sn = math.cos(yaw), math.sin(yaw)
        lx, ly, buf = self._ray_local_x, self._ray_local_y, self._ray_buf
        buf[:, 0] = x + cs * lx - sn * ly
        buf[:, 1] = y + sn * lx + cs * ly
        points = buf.tolist()
        n = self._n_rays
        hits = p.rayTestBatch(points[:n], points[n:], physicsClientId=self._client)
        # per-sonar post-processing on six Python floats (numpy's per-call cost on 6 values
        # was more than the arithmetic); the same float64 operations as array code
        k = self.config.rays_per_sonar
        out = []
        for s in range(len(self.sonars)):
            best = 1.0
            for h in hits[s * k : (s + 1) * k]:
                if h[0] >= 0 and h[2] < best:
                    best = h[2]
            out.append(best * rb.SONAR_MAX_M)
        if self.config.sonar_noise_std_m > 0:
            noise = self.np_random.normal(0.0, self.config.sonar_noise_std_m, len(out)).tolist()
            out = [v + n if v < rb.SONAR_MAX_M else v for v, n in zip(out, noise, strict=True)]
        lo, hi = rb.SONAR_MIN_M, rb.SONAR_MAX_M
        out = [min(max(v, lo), hi) for v in out]
        for f in self._faults:
            if self.cycle < f.from_cycle:
                break
            if f.kind == "dead":
                out[f.sonar] = rb.SONAR_MAX_M
            else:
                if f.sonar not in self._stuck:
                    self._stuck[f.sonar] = out[f.sonar] if f.value_m is None else f.value_m
                out[f.sonar] = self._stuck[f.sonar]
        return np.array(out, np.float32)

    # ------------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if self._fleet is not None:
            return self._reset_kinematic()
        self._build()
        self.ramp.reset()
        self.reward_fn.reset()
        self._init_counters()
        self._pose = self._read_pose()
        obs = self._sonar()
        self._last_obs = obs
        info = self._info(False, False, False, 0.0, (0.0, 0.0), {})
        return obs, info

    def _reset_kinematic(self) -> tuple[np.ndarray, dict[str, Any]]:
        fleet = self._fleet
        self._init_counters()
        obs = fleet.reset(0, self.np_random)
        self._built = True
        self._last_obs = obs
        self._pose = fleet.pose(0)
        if self.render_mode == "human":
            self.render()
        return obs, fleet.reset_info(0)

    def _step_kinematic(
        self, left: float, right: float
    ) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        fleet = self._fleet
        out = fleet.step(np.zeros(1, np.int64), np.array([[left, right]]))
        self.cycle = int(out.cycle[0])
        self.crashes = int(out.crashes[0])
        self.distance_m = float(out.distance_m[0])
        self._last_obs = obs = out.obs[0]
        info = out.info(0)
        self._pose = info["pose"]
        if self.render_mode == "human":
            self.render()
        return obs, float(out.reward[0]), False, bool(out.truncated[0]), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self._built:
            raise RuntimeError("step() before reset(); call reset(seed=...) first")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,):
            raise ValueError(f"action={action!r}; expected 2 finite wheel commands in [-1, 1]")
        left, right = a.tolist()
        if not (math.isfinite(left) and math.isfinite(right)):
            raise ValueError(f"action={action!r}; expected 2 finite wheel commands in [-1, 1]")
        if self._fleet is not None:
            return self._step_kinematic(left, right)
        left = min(max(left, -1.0), 1.0)
        right = min(max(right, -1.0), 1.0)
        v_t, w_t = self.ramp.targets(left, right)
        c = self._client
        front = rear = False
        for _ in range(self._substeps):
            vl, vr = self.ramp.step(v_t, w_t, self._dt_sub)
            self._set_wheels(vl, vr)
            p.stepSimulation(physicsClientId=c)
            f, r = self._bumpers()
            front = front or f
            rear = rear or r
        self.cycle += 1
        x0, y0, yaw0 = self._pose
        self._pose = x, y, yaw = self._read_pose()
        dx, dy = x - x0, y - y0
        dyaw = wrap_angle(yaw - yaw0)
        mid = yaw0 + dyaw / 2
        dt = self.config.cycle_s
        v = (dx * math.cos(mid) + dy * math.sin(mid)) / dt
        w = dyaw / dt
        step_m = math.hypot(dx, dy)
        self.distance_m += step_m
        pressed = front or rear
        crash = pressed and not self._pressed_prev
        self._pressed_prev = pressed
        self.crashes += int(crash)
        js = p.getJointStates(self.robot, self._wheels, physicsClientId=c)
        wl, wr = js[0][1] * rb.WHEEL_RADIUS_M, js[1][1] * rb.WHEEL_RADIUS_M
        wheels = (wl * 1000.0, wr * 1000.0)
        self._stall_reset(wl, wr)
        obs = self._sonar()
        self._last_obs = obs
        lim = self.config.drive
        value, terms = self.reward_fn.step(
            crash,
            front,
            rear,
            min(max(v / lim.max_lin_m_s, -1.0), 1.0),
            min(max(w / lim.max_rot_rad_s, -1.0), 1.0),
            step_m,
            self.distance_m,
            self.cycle,
            dt,
            self._pose[0],
            self._pose[1],
        )
        info = self._info(front, rear, crash, v * 1000.0, wheels, terms)
        truncated = self.cycle >= self.config.max_cycles
        if self.render_mode == "human":
            self.render()
        return obs, float(value), False, truncated, info

    def _stall_reset(self, wl: float, wr: float) -> None:
        """Restart the speed profile from the measured wheel speeds if a wheel is blocked."""
        half = self.ramp.w * self.config.drive.track_m / 2
        if (
            abs(self.ramp.v - half - wl) > STALL_TOLERANCE_M_S
            or abs(self.ramp.v + half - wr) > STALL_TOLERANCE_M_S
        ):
            self.ramp.v = (wl + wr) / 2
            self.ramp.w = (wr - wl) / self.config.drive.track_m

    def _info(
        self,
        front: bool,
        rear: bool,
        crash: bool,
        speed_mm_s: float,
        wheels: tuple[float, float],
        terms: dict[str, float],
    ) -> dict[str, Any]:
        return {
            "bumper_front": front,
            "bumper_rear": rear,
            "crash": crash,
            "crashes": self.crashes,
            "speed_mm_s": speed_mm_s,
            "wheel_speeds_mm_s": wheels,
            "pose": self._pose,
            "distance_m": self.distance_m,
            "cycle": self.cycle,
            "reward_terms": terms,
        }

    def render(self) -> np.ndarray | None:
        """``"rgb_array"``: a chase-camera view from pybullet's TinyRenderer (headless);
        ``"top_down"``: a map view of walls, robot and sonar beams (numpy raster)."""
        if self.render_mode == "rgb_array":
            return self._tiny_render()
        if self.render_mode == "human" and self._fleet is not None:
            self._show_kinematic_robot()
        if self.render_mode != "top_down":
            return None
        if self._renderer is None:
            from .render import TopDownRenderer

            self._renderer = TopDownRenderer(self.world, sonars=self.sonars)
        return self._renderer.draw(self._pose, self._last_obs)

    def _show_kinematic_robot(self) -> None:
        """Kinematic mode: a visual PeopleBot at the pose, outside every collision group (so
        no ray ever sees it) and only for pictures."""
        c = self._client
        if self._render_body is None:
            self._render_body = p.loadURDF(self._urdf, physicsClientId=c)
            for link in range(-1, p.getNumJoints(self._render_body, physicsClientId=c)):
                p.setCollisionFilterGroupMask(self._render_body, link, 0, 0, physicsClientId=c)
        x, y, yaw = self._pose
        p.resetBasePositionAndOrientation(
            self._render_body,
            [x, y, rb.BASE_HEIGHT_M],
            p.getQuaternionFromEuler([0, 0, yaw]),
            physicsClientId=c,
        )

    def _tiny_render(self, width: int = 320, height: int = 240) -> np.ndarray:
        if self._fleet is not None:
            self._show_kinematic_robot()
        x, y, yaw = self._pose
        eye = [x - 2.5 * math.cos(yaw), y - 2.5 * math.sin(yaw), 2.2]
        view = p.computeViewMatrix(eye, [x + math.cos(yaw), y + math.sin(yaw), 0.3], [0, 0, 1])
        proj = p.computeProjectionMatrixFOV(60.0, width / height, 0.05, 40.0)
        _, _, rgba, _, _ = p.getCameraImage(
            width, height, view, proj, renderer=p.ER_TINY_RENDERER, physicsClientId=self._client
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()

    def close(self) -> None:
        if self._client is not None and self._client >= 0:
            try:
                p.disconnect(physicsClientId=self._client)
            except p.error:
                pass
            self._client = -1
            self._built = False

    # ------------------------------------------------------------------ exact resume
    def get_state(self) -> dict[str, Any]:
        """Everything needed to continue this episode exactly (see docs/sim.md).

        ``"bullet"`` holds pybullet's serialized world (``saveBullet``) as bytes, so the dict
        can be pickled and restored in another process into an env with the same config.
        """
        if not self._built:
            raise RuntimeError("get_state() before reset()")
        if self._fleet is not None:
            return self._fleet.get_state(0)
        fd, path = tempfile.mkstemp(suffix=".bullet")
        os.close(fd)
        try:
            p.saveBullet(path, physicsClientId=self._client)
            with open(path, "rb") as fh:
                blob = fh.read()
        finally:
            os.unlink(path)
        return {
            "bullet": blob,
            "cycle": self.cycle,
            "crashes": self.crashes,
            "distance_m": self.distance_m,
            "pressed_prev": self._pressed_prev,
            "stuck": dict(self._stuck),
            "last_obs": self._last_obs.copy(),
            "pose": self._pose,
            "ramp": (self.ramp.v, self.ramp.w),
            "rng": self.np_random.bit_generator.state,
            "reward": self.reward_fn.get_state(),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`get_state` returned (world must be the same config's)."""
        if not self._built:
            self.reset()
        if self._fleet is not None:
            self._fleet.set_state(0, state, self.np_random)
            self.cycle = int(state["cycle"])
            self.crashes = int(state["crashes"])
            self.distance_m = float(state["distance_m"])
            self._last_obs = self._fleet.last_obs[0].copy()
            self._pose = self._fleet.pose(0)
            return
        if "bullet" not in state:
            raise ValueError(
                f"state of physics={state.get('physics')!r}; expected a dynamic env's state"
            )
        fd, path = tempfile.mkstemp(suffix=".bullet")
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(state["bullet"])
            p.restoreState(fileName=path, physicsClientId=self._client)
        finally:
            os.unlink(path)
        self.cycle = int(state["cycle"])
        self.crashes = int(state["crashes"])
        self.distance_m = float(state["distance_m"])
        self._pressed_prev = bool(state["pressed_prev"])
        self._stuck = dict(state["stuck"])
        self._last_obs = np.array(state["last_obs"], np.float32)
        self._pose = tuple(state["pose"])
        self.ramp.v, self.ramp.w = state["ramp"]
        self.np_random.bit_generator.state = state["rng"]
        self.reward_fn.set_state(state["reward"])
