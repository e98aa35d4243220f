"""One experiment's full configuration: controller, world, reward, network, coding and sim.

``ExperimentConfig`` is the single object a run depends on (with the seed). Its JSON form
(:meth:`ExperimentConfig.to_dict`) resolves every default of every section, so a stored run says
exactly what it ran; :meth:`ExperimentConfig.config_hash` (SHA-256 of the canonical JSON) names a
run's files, so that a restarted sweep recognises the runs it has already finished.

Nested keys are set from strings, as on the command line::

    config = ExperimentConfig().with_overrides(["network.eta_a=0.02", "coding.motor_gain=1.0"])

Every key and value is validated; a mistake raises :class:`ConfigError` with one line naming
the key.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import types
import typing
from collections.abc import Iterable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from growsnn_torch import ControllerConfig, DifferenceRateDecoder, NetworkConfig, PairedRateEncoder
from growsnn_torch import config as netconfig
from growsnn_torch.config import ConfigError
from sim import DriveLimits, RewardConfig, SensorFault, WanderConfig, resolve_world
from sim.robot import SONAR_INDICES

CONTROLLERS = ("growsnn", "random", "braitenberg", "handwired", "handwired_learning")
REWARDS = ("run1", "run2", "run3")
NUM_SONARS = 6

#: Nested sections: key prefix → dataclass. ``network`` goes through growsnn_torch's own
#: validated ``from_dict``; the others are coerced field by field from their type hints.
SECTIONS: dict[str, type] = {
    "network": NetworkConfig,
    "coding": ControllerConfig,
    "reward_config": RewardConfig,
    "drive": DriveLimits,
}


#: Output positions of the robot's network (left forward, left backward, right forward, right
#: backward): the two forward neurons' places swapped against the even spread, so that "similar
#: relative position" (Sect. 5) offers a left-side "far" input to the right wheel's forward
#: neuron first. 2/3 and 1/3 to four places, the values the stored runs were measured with.
CROSSED_OUTPUT_POSITIONS = (0.6667, 0.3333, 0.0, 1.0)


def robot_network() -> NetworkConfig:
    """The network of the robot experiment: the library's defaults (the paper's rule) plus
    delayed punishment (docs/model.md, deviation 27), which lets a collision's −1 reach the
    approach to it (117 → 38.7 crashes per Table 1 run), class axons where punished
    (deviation 28), which stops the occasional class axons from rewiring what earns reward
    (38.7 → 25.5; docs/results.md), and two of the paper's open constants chosen for the
    robot (twelfth session, docs/results.md "Learning rate and layout"): the crossed output
    layout (:data:`CROSSED_OUTPUT_POSITIONS`) and η_a = 0.04, which together took the crashes
    from 16.6 to 12.6 per run on Table 1's seeds and from 21.3 to 11.8 on seeds 50–99. The
    library keeps its own defaults: delayed punishment is meant for rare strong punishment,
    and where punishment lasts for many cycles (the small tasks of tests/test_learning.py) it
    multiplies it; the class-axon rule is ours, not the paper's; the layout and the rate are
    this robot's."""
    return NetworkConfig(
        punishment_trace_decay=0.95,
        punishment_trace_gain=2.0,
        class_axons_where_punished=True,
        eta_a=0.04,
        output_positions=CROSSED_OUTPUT_POSITIONS,
    )


@dataclass(frozen=True)
class ExperimentConfig:
    """Everything one closed-loop run depends on, apart from its seed."""

    cycles: int = 20000
    """Control cycles per run (100 ms each); the paper stops every run after 20000."""
    controller: str = "growsnn"
    """``growsnn`` (the paper's network), or a baseline: ``random``, ``braitenberg``,
    ``handwired`` (the paper's network wired by hand as an avoider, no learning) or
    ``handwired_learning`` (the same wiring as the start of the paper's learning and growth)."""
    world: str = "office"
    """``office`` (the built-in office) or a path to a MobileRobots ``.map`` file."""
    reward: str = "run3"
    """Reward variant of Fig. 5: ``run1``, ``run2`` or ``run3`` (the paper's final one)."""
    network: NetworkConfig = field(default_factory=robot_network)
    """Parameters of the constructive network (Sects. 3–5), keys ``network.<field>``:
    :func:`robot_network`, the library's defaults with delayed punishment and class axons
    where punished on."""
    coding: ControllerConfig = field(default_factory=ControllerConfig)
    """Input/output coding of Sect. 6, keys ``coding.<field>``."""
    reward_config: RewardConfig = field(default_factory=RewardConfig)
    """Constants of the reward formulas (docs/sim.md), keys ``reward_config.<field>``."""
    sonar_noise_std_m: float = 0.0
    """Gaussian sonar noise (m) on readings with an echo."""
    faults: tuple[SensorFault, ...] = ()
    """Broken sonars: JSON list of ``{"sonar", "kind", "from_cycle", "value_m"}``."""
    physics_hz: int = 50
    """Physics rate of the simulator (a multiple of 10)."""
    solver_iterations: int = 10
    """Bullet solver iterations per physics step."""
    rays_per_sonar: int = 5
    """Rays per 30° sonar cone."""
    sonars: tuple[int, ...] = SONAR_INDICES
    """The six sonars used, as indices into ``sim.robot.ALL_SONARS`` in observation order
    (front-left, front, front, front-right, rear-right, rear-left; docs/sim.md)."""
    start_pose: tuple[float, float, float] | None = None
    """Start (x m, y m, yaw rad); None: the world's own start pose."""
    drive: DriveLimits = field(default_factory=DriveLimits)
    """Speed limits and ramps of the PeopleBot, keys ``drive.<field>``."""
    record_every: int = 1
    """Stride (cycles) of the network-size samples in the run records."""

    def __post_init__(self) -> None:
        self._normalise()
        _check_int("cycles", self.cycles, 1)
        _check_int("record_every", self.record_every, 1)
        if self.controller not in CONTROLLERS:
            raise ConfigError(f"controller={self.controller!r}: expected one of {CONTROLLERS}")
        if self.reward not in REWARDS:
            raise ConfigError(f"reward={self.reward!r}: expected one of {REWARDS}")
        if not isinstance(self.world, str) or not (
            self.world == "office" or self.world[-4:].lower() == ".map" or self.world[:4] == "gen:"
        ):
            raise ConfigError(f"world={self.world!r}: expected 'office' or a path to a .map file")
        for name, cls in SECTIONS.items():
            if not isinstance(getattr(self, name), cls):
                raise ConfigError(f"{name}={getattr(self, name)!r}: expected a {cls.__name__}")
        if self.coding.num_sensors != NUM_SONARS:
            raise ConfigError(
                f"coding.num_sensors={self.coding.num_sensors}: the robot has {NUM_SONARS} sonars"
            )
        if self.network.n_inputs != 2 * self.coding.num_sensors:
            raise ConfigError(
                f"network.n_inputs={self.network.n_inputs}: expected 2 per sonar "
                f"= {2 * self.coding.num_sensors}"
            )
        if self.network.n_outputs != 4 or len(self.network.output_pairs) != 2:
            raise ConfigError(
                f"network.n_outputs={self.network.n_outputs}, output_pairs="
                f"{self.network.output_pairs}: expected 4 outputs in 2 pairs (2 per motor)"
            )
        try:  # the coding's own checks (the controller would raise them at its start)
            PairedRateEncoder(
                self.coding.num_sensors,
                self.coding.sensor_low,
                self.coding.sensor_saturation,
                self.coding.sensor_near_range,
            )
            DifferenceRateDecoder(
                self.network.output_pairs, self.coding.rate_decay, self.coding.motor_gain
            )
        except ValueError as exc:
            raise ConfigError(f"coding.{_one_line(exc)}") from None
        if any(f.sonar >= NUM_SONARS for f in self.faults):
            raise ConfigError(f"faults={self.faults!r}: sonar index expected in 0..5")
        try:
            self.wander_config()
        except ValueError as exc:
            raise ConfigError(_one_line(exc)) from None

    def _normalise(self) -> None:
        """Give every value its declared type (1 → 1.0 for a float, lists → tuples), so that
        equal configs have one JSON form and one hash however they were built."""
        hints = typing.get_type_hints(type(self))
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in SECTIONS:
                cls = SECTIONS[f.name]
                if isinstance(value, cls):
                    value = _section(f.name, _section_dict(value))
            elif f.name == "faults":
                value = _faults(value)
            else:
                value = _coerce(f.name, value, hints[f.name])
            object.__setattr__(self, f.name, value)

    # ------------------------------------------------------------------ derived objects
    def wander_config(self) -> WanderConfig:
        """The simulator's configuration for this experiment."""
        return WanderConfig(
            world=self.world,
            max_cycles=self.cycles,
            reward=self.reward,
            reward_config=self.reward_config,
            sonar_noise_std_m=self.sonar_noise_std_m,
            faults=self.faults,
            physics_hz=self.physics_hz,
            solver_iterations=self.solver_iterations,
            rays_per_sonar=self.rays_per_sonar,
            sonars=self.sonars,
            start_pose=self.start_pose,
            drive=self.drive,
        )

    # ------------------------------------------------------------------ plain data
    def to_dict(self) -> dict[str, Any]:
        """The full resolved configuration as JSON-serialisable data (every section's fields)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in SECTIONS:
                value = _section_dict(value)
            elif f.name == "faults":
                value = [dataclasses.asdict(x) for x in value]
            else:
                value = _plain(value)
            out[f.name] = value
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ExperimentConfig:
        """Build from plain data (missing keys take their defaults); unknown keys are refused."""
        if not isinstance(data, dict):
            raise ConfigError(f"config={data!r}: expected a JSON object")
        hints = typing.get_type_hints(cls)
        known = [f.name for f in fields(cls)]
        values: dict[str, Any] = {}
        for key, value in data.items():
            if key not in known:
                raise ConfigError(f"unknown config key {key!r}; expected one of {known}")
            if key in SECTIONS:
                values[key] = _section(key, value)
            elif key == "faults":
                values[key] = _faults(value)
            else:
                values[key] = _coerce(key, value, hints[key])
        return cls(**values)

    def config_hash(self) -> str:
        """SHA-256 (hex) of the canonical JSON of :meth:`to_dict`: equal configs, equal hash."""
        return hashlib.sha256(canonical_json(self.to_dict()).encode()).hexdigest()

    def replace(self, **changes: Any) -> ExperimentConfig:
        """A copy with some top-level fields changed (validated)."""
        return dataclasses.replace(self, **changes)

    def with_overrides(self, assignments: Iterable[str]) -> ExperimentConfig:
        """A copy with ``KEY=VALUE`` strings applied, e.g. ``network.eta_a=0.02``.

        VALUE is read as JSON (``0.02``, ``true``, ``null``, ``[1, 2]``, ``"text"``); Python's
        ``True``/``False``/``None`` are accepted too; anything else is taken as a string.
        """
        data = self.to_dict()
        for text in assignments:
            key, value = parse_assignment(text)
            head, _, tail = key.partition(".")
            if head not in data:
                raise ConfigError(f"unknown config key {key!r}; expected one of {list(data)}")
            if tail:
                if head not in SECTIONS:
                    raise ConfigError(f"unknown config key {key!r}: {head!r} has no sub-keys")
                if tail not in data[head]:
                    raise ConfigError(
                        f"unknown config key {key!r}; {head} has {sorted(data[head])}"
                    )
                data[head][tail] = value
            elif head in SECTIONS:
                raise ConfigError(f"config key {key!r} is a section; set {head}.<field>=VALUE")
            else:
                data[head] = value
        return ExperimentConfig.from_dict(data)


def parse_assignment(text: str) -> tuple[str, Any]:
    """``"a.b=VALUE"`` → ``("a.b", value)`` (see :meth:`ExperimentConfig.with_overrides`)."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"--set {text!r}: expected KEY=VALUE, e.g. network.eta_a=0.02")
    raw = raw.strip()
    python_words = {"True": True, "False": False, "None": None}
    if raw in python_words:
        return key, python_words[raw]
    try:
        return key, json.loads(raw)
    except json.JSONDecodeError:
        return key, raw


def canonical_json(data: Any) -> str:
    """Sorted keys, no spaces: the form that is hashed."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)


def flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"network": {"eta_a": 0.05}}`` → ``{"network.eta_a": 0.05}`` (lists stay values)."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


def check_world(world: str) -> None:
    """Load the world now (a .map is parsed in full), so that a bad path fails before any run."""
    if world != "office" and world[:4] != "gen:" and not Path(world).is_file():
        raise ConfigError(f"world={world!r}: no such .map file")
    try:
        resolve_world(world)
    except ValueError as exc:
        raise ConfigError(f"world={world!r}: {_one_line(exc)}") from None


# ---------------------------------------------------------------------- coercion helpers
def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def _check_int(name: str, value: Any, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ConfigError(f"{name}={value!r}: expected an integer >= {low}")


def _plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"value {value!r} is not finite; JSON cannot hold it")
    return value


def _section_dict(value: Any) -> dict[str, Any]:
    if isinstance(value, NetworkConfig):
        return netconfig.to_dict(value)
    return {g.name: _plain(getattr(value, g.name)) for g in fields(value)}


def _section(name: str, value: Any) -> Any:
    cls = SECTIONS[name]
    if not isinstance(value, dict):
        raise ConfigError(f"{name}={value!r}: expected an object of {cls.__name__} fields")
    known = [f.name for f in fields(cls)]
    for key in value:
        if key not in known:
            raise ConfigError(f"unknown config key '{name}.{key}'; {name} has {sorted(known)}")
    try:
        if cls is NetworkConfig:
            return netconfig.from_dict(value)
        hints = typing.get_type_hints(cls)
        return cls(**{k: _coerce(f"{name}.{k}", v, hints[k]) for k, v in value.items()})
    except ConfigError as exc:
        text = _one_line(exc)
        raise ConfigError(text if text.startswith(f"{name}.") else f"{name}.{text}") from None
    except (TypeError, ValueError) as exc:
        text = _one_line(exc).removeprefix(f"{cls.__name__}.")
        raise ConfigError(f"{name}.{text}") from None


def _faults(value: Any) -> tuple[SensorFault, ...]:
    if not isinstance(value, list | tuple):
        raise ConfigError(f"faults={value!r}: expected a list of sensor-fault objects")
    out = []
    for item in value:
        if isinstance(item, SensorFault):
            out.append(item)
            continue
        if not isinstance(item, dict):
            raise ConfigError(f"faults entry {item!r}: expected an object")
        unknown = sorted(set(item) - {f.name for f in fields(SensorFault)})
        if unknown:
            raise ConfigError(f"unknown config key 'faults.{unknown[0]}' in {item!r}")
        try:
            out.append(SensorFault(**item))
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"faults: {_one_line(exc)}") from None
    return tuple(out)


def _coerce(key: str, value: Any, hint: Any) -> Any:
    """``value`` as type ``hint`` (bool, int, float, str, X | None, tuple[...])."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _coerce(key, value, inner)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{key}={value!r}: expected a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(key, v, args[0]) for v in value)
        if len(value) != len(args):
            raise ConfigError(f"{key}={value!r}: expected a list of {len(args)} values")
        return tuple(_coerce(key, v, a) for v, a in zip(value, args, strict=True))
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}={value!r}: expected true or false")
        return value
    if hint is int:
        if isinstance(value, float) and value.is_integer():
            return int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}={value!r}: expected an integer")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{key}={value!r}: expected a number")
        if not math.isfinite(value):
            raise ConfigError(f"{key}={value!r}: expected a finite number")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}={value!r}: expected a string")
        return value
    return value


__all__ = [
    "CONTROLLERS",
    "REWARDS",
    "SECTIONS",
    "ConfigError",
    "ExperimentConfig",
    "canonical_json",
    "check_world",
    "flatten",
    "parse_assignment",
    "robot_network",
]
