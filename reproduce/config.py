"""One experiment's full configuration: the controller, the network, its coding and the
simulated world, each section a configuration of the package it belongs to.

``ExperimentConfig`` is the single object a run depends on (with the seed): ``network`` is a
:class:`growsnn_torch.NetworkConfig`, ``coding`` a :class:`growsnn_torch.ControllerConfig`,
``env`` the :class:`sim.WanderConfig` the run's environment is built from (its
``max_cycles`` is always the run's ``cycles``).

Its JSON form (:meth:`ExperimentConfig.to_dict`) resolves every default of every section, so a
stored run says exactly what it ran. That form is the stored one: the env's fields stand at
the top level beside ``cycles``, ``controller`` and ``record_every`` (``world``, ``reward``,
``reward_config``, ``faults``, ...), as in every run stored so far, and
:meth:`ExperimentConfig.config_hash` (SHA-256 of its canonical JSON) names a run's files, so
that a restarted sweep recognises the runs it has already finished. Keys are set from strings
in that form, as on the command line::

    config = ExperimentConfig().with_overrides(["network.eta_a=0.02", "world=x.map"])

Every key and value is validated (by :func:`growsnn_torch.config.coerce` from the sections'
type hints, then by each section's own checks); a mistake raises :class:`ConfigError` with
one line naming the key.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import typing
from collections.abc import Iterable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import sim
from growsnn_torch import ControllerConfig, NetworkConfig
from growsnn_torch import config as netconfig
from growsnn_torch.config import ConfigError, coerce
from growsnn_torch.network import STRUCTURE_KEYS
from sim import WanderConfig, resolve_world
from sim.robot import SONAR_INDICES

CONTROLLERS = ("growsnn", "random", "braitenberg", "handwired", "handwired_learning")
#: Controllers whose runs end with a network (stored, and one another run may continue).
NETWORK_CONTROLLERS = ("growsnn", "handwired", "handwired_learning")
#: Reward variants of Fig. 5, as the simulator names them.
REWARDS = tuple(sim.REWARDS)
#: The built-in world; any other world is a generated office or a MobileRobots ``.map`` file.
OFFICE = "office"
#: The prefix of a generated office's spec (``sim.officegen``).
GENERATED = "gen:"
NUM_SONARS = len(SONAR_INDICES)
#: Fields of the env section that the stored form keeps at its top level (all but the run
#: length, which is ``cycles``).
ENV_KEYS = tuple(f.name for f in fields(WanderConfig) if f.name != "max_cycles")
#: Keys of the stored form whose value is an object of fields (``section.field=VALUE``).
SECTIONS = ("network", "coding", "reward_config", "drive")
#: Keys added to the stored form after runs had been stored without them (``section.field``
#: inside a section), each with the value its absence means. A key at that value is left out
#: of the stored form, so that every run stored before the key existed keeps its configuration
#: hash and is still found; any other value is written. Reading a stored form, a missing key
#: takes this value, not today's default.
ADDED_KEYS: dict[str, Any] = {
    "physics": "dynamic",
    "network.prune_unfireable": False,
    "network.class_axon_probation_cycles": 0,
    "network.local_inhibition_radius": 1.0,
    "continues": None,
}


#: Output positions of the robot's network (left forward, left backward, right forward, right
#: backward): the two forward neurons' places swapped against the even spread, so that "similar
#: relative position" (Sect. 5) offers a left-side "far" input to the right wheel's forward
#: neuron first. 2/3 and 1/3 to four places, the values the stored runs were measured with.
CROSSED_OUTPUT_POSITIONS = (0.6667, 0.3333, 0.0, 1.0)


def robot_world() -> WanderConfig:
    """The world of the robot experiment: :class:`sim.WanderConfig`'s defaults with MobileSim-like
    kinematic physics (``physics="kinematic"``; docs/sim.md), as the paper's simulator
    moved its robot. Table 1 under it lies in the same bands as under pybullet's dynamics
    (docs/results.md), and a batch of its robots shares one world, so a reproduction is several
    times faster. The simulator keeps its own default, the dynamic mode."""
    return WanderConfig(physics="kinematic")


def robot_network() -> NetworkConfig:
    """The network of the robot experiment: the library's defaults (the paper's rule) plus
    delayed punishment (docs/model.md, deviation 27), which lets a collision's −1 reach the
    approach to it; class axons where punished (deviation 28), which keeps the occasional
    class axons from rewiring what earns reward; and two of the paper's open constants chosen
    for this robot (deviation 30): the crossed output layout
    (:data:`CROSSED_OUTPUT_POSITIONS`) and η_a = 0.04. The library keeps its own defaults:
    delayed punishment is meant for rare strong punishment, and where punishment lasts for
    many cycles (the small tasks of tests/test_learning.py) it multiplies it; the class-axon
    rule is ours, not the paper's; the layout and the rate are this robot's."""
    return NetworkConfig(
        punishment_trace_decay=0.95,
        punishment_trace_gain=2.0,
        class_axons_where_punished=True,
        eta_a=0.04,
        output_positions=CROSSED_OUTPUT_POSITIONS,
    )


@dataclass(frozen=True)
class Continuation:
    """Where a run's network comes from when it is not the initial one: the final network of
    the run ``run`` with the same seed (a run of a controller with a network,
    :data:`NETWORK_CONTROLLERS`) — a network trained in one world that drives on in another.

    From the first cycle the network runs under the new run's own ``network`` section
    (:meth:`growsnn_torch.Network.reconfigure`; the structure keys must be the same), with
    every adaptation of Sects. 4–5 off if not ``learning`` (:func:`reproduce.baselines.frozen`
    of that section: the weights and the structure stay as they are). The world, reward and
    coding are the new run's; the robot starts afresh at its start pose."""

    run: ExperimentConfig
    learning: bool = True

    def to_dict(self) -> dict[str, Any]:
        return {"run": self.run.to_dict(), "learning": self.learning}


@dataclass(frozen=True)
class ExperimentConfig:
    """Everything one closed-loop run depends on, apart from its seed."""

    cycles: int = 20000
    """Control cycles per run (100 ms each); the paper stops every run after 20000."""
    controller: str = "growsnn"
    """``growsnn`` (the paper's network), or a baseline: ``random``, ``braitenberg``,
    ``handwired`` (the paper's network wired by hand as an avoider, no learning) or
    ``handwired_learning`` (the same wiring as the start of the paper's learning and growth)."""
    env: WanderConfig = field(default_factory=robot_world)
    """The simulated world, robot and reward: the :class:`sim.WanderConfig` the run's
    environment is built from (docs/sim.md); its ``max_cycles`` is always ``cycles``. Its
    fields are top-level keys of the stored form (``world=…``, ``reward_config.<field>=…``)."""
    network: NetworkConfig = field(default_factory=robot_network)
    """Parameters of the constructive network (Sects. 3–5), keys ``network.<field>``:
    :func:`robot_network`."""
    coding: ControllerConfig = field(default_factory=ControllerConfig)
    """Input/output coding of Sect. 6, keys ``coding.<field>``."""
    record_every: int = 1
    """Stride (cycles) of the network-size samples in the run records."""
    continues: Continuation | None = None
    """None: the run starts from the initial network of Sect. 6. Otherwise the run whose
    final network this run starts from (:class:`Continuation`). Key ``continues`` of the
    stored form (``{"run": <that run's stored form>, "learning": true}``, left out when
    None), so that this run's hash names the run it continues and its configuration alone
    repeats both."""

    def __post_init__(self) -> None:
        # every value as its declared type (1 -> 1.0 for a float, lists -> tuples), so that
        # equal configs have one JSON form and one hash however they were built
        hints = typing.get_type_hints(type(self))
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "network":  # through the library's own from_dict, as checkpoints
                if isinstance(value, NetworkConfig):
                    value = netconfig.to_dict(value)
                object.__setattr__(self, f.name, _network(value))
            elif f.name == "continues":
                object.__setattr__(self, f.name, _continuation(value))
            elif f.name != "env":
                object.__setattr__(self, f.name, coerce(f.name, value, hints[f.name]))
        _check_int("cycles", self.cycles, 1)
        _check_int("record_every", self.record_every, 1)
        env = self.env
        if isinstance(env, WanderConfig):
            env = {**_plain_fields(env), "max_cycles": self.cycles}
        elif isinstance(env, dict):
            env = {**env, "max_cycles": self.cycles}
        object.__setattr__(self, "env", coerce("", env, WanderConfig))
        if self.controller not in CONTROLLERS:
            raise ConfigError(f"controller={self.controller!r}: expected one of {CONTROLLERS}")
        check_world_name(self.env.world)
        self._check_robot()
        self._check_continuation()

    def _check_robot(self) -> None:
        """The sections fit the robot: six sonars, two inputs per sonar, two outputs per wheel."""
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
            self.coding.encoder()
            self.coding.decoder(self.network.output_pairs)
        except ValueError as exc:
            raise ConfigError(f"coding.{_one_line(exc)}") from None
        if any(f.sonar >= NUM_SONARS for f in self.env.faults):
            raise ConfigError(
                f"faults={self.env.faults!r}: sonar index expected in 0..{NUM_SONARS - 1}"
            )

    def _check_continuation(self) -> None:
        """A run that continues another's network is a growsnn run on the same structure."""
        if self.continues is None:
            return
        before = self.continues.run
        if self.controller != "growsnn":
            raise ConfigError(
                f"continues: controller={self.controller!r} cannot continue another run's "
                "network; expected controller 'growsnn'"
            )
        if before.controller not in NETWORK_CONTROLLERS:
            raise ConfigError(
                f"continues.run.controller={before.controller!r} ends without a network; "
                f"expected one of {NETWORK_CONTROLLERS}"
            )
        for key in STRUCTURE_KEYS:
            ours, theirs = getattr(self.network, key), getattr(before.network, key)
            if ours != theirs:
                raise ConfigError(
                    f"network.{key}={_plain(ours)!r}: the network it continues has "
                    f"{_plain(theirs)!r}; expected the same"
                )

    # ------------------------------------------------------------------ plain data
    def to_dict(self) -> dict[str, Any]:
        """The full resolved configuration in its stored form (see the module doc): every
        key, except an added key at the value its absence means (:data:`ADDED_KEYS`)."""
        data = self._all_keys()
        for key, absent in ADDED_KEYS.items():
            head, _, tail = key.partition(".")
            holder = data[head] if tail else data
            name = tail or head
            if holder.get(name) == absent:
                del holder[name]
        return data

    def _all_keys(self) -> dict[str, Any]:
        """The stored form with every key, as overrides address them."""
        env = {k: v for k, v in _plain_fields(self.env).items() if k in ENV_KEYS}
        world_and_reward = {k: env.pop(k) for k in ("world", "reward")}
        # the key order of every result document written so far (the hash sorts the keys)
        return {
            "cycles": self.cycles,
            "controller": self.controller,
            **world_and_reward,
            "network": netconfig.to_dict(self.network),
            "coding": _plain_fields(self.coding),
            **env,
            "record_every": self.record_every,
            "continues": None if self.continues is None else self.continues.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ExperimentConfig:
        """Build from the stored form (missing keys take their defaults); unknown keys are
        refused."""
        if not isinstance(data, dict):
            raise ConfigError(f"config={data!r}: expected a JSON object")
        own = [f.name for f in fields(cls) if f.name != "env"]
        known = own[:2] + list(ENV_KEYS) + own[2:]
        for key in data:
            if key not in known:
                raise ConfigError(f"unknown config key {key!r}; expected one of {known}")
        values: dict[str, Any] = {k: v for k, v in data.items() if k in own}
        defaults = _plain_fields(robot_world())
        absent = {k: v for k, v in ADDED_KEYS.items() if "." not in k}
        values["env"] = {k: data.get(k, absent.get(k, defaults.get(k))) for k in ENV_KEYS}
        for key, value in ADDED_KEYS.items():
            head, _, tail = key.partition(".")
            if tail and isinstance(values.get(head), dict) and tail not in values[head]:
                values[head] = {**values[head], tail: value}
        return cls(**values)

    def config_hash(self) -> str:
        """SHA-256 (hex) of the canonical JSON of :meth:`to_dict`: equal configs, equal hash."""
        return hashlib.sha256(canonical_json(self.to_dict()).encode()).hexdigest()

    def replace(self, **changes: Any) -> ExperimentConfig:
        """A copy with some keys of the stored form changed (validated): ``cycles``,
        ``controller``, ``record_every``, a section (``env``, ``network``, ``coding``) or a
        field of the env (``reward="run1"``, ``sonar_noise_std_m=0.05``)."""
        data = self._all_keys()
        env = changes.pop("env", None)
        if env is not None:
            if not isinstance(env, WanderConfig):
                raise ConfigError(f"env={env!r}: expected a WanderConfig")
            data |= {k: v for k, v in _plain_fields(env).items() if k in ENV_KEYS}
        for key, value in changes.items():
            if key not in data:
                raise ConfigError(f"unknown config key {key!r}; expected one of {list(data)}")
            data[key] = _plain(value)
        return ExperimentConfig.from_dict(data)

    def with_overrides(self, assignments: Iterable[str]) -> ExperimentConfig:
        """A copy with ``KEY=VALUE`` strings applied, e.g. ``network.eta_a=0.02``.

        VALUE is read as JSON (``0.02``, ``true``, ``null``, ``[1, 2]``, ``"text"``); Python's
        ``True``/``False``/``None`` are accepted too; anything else is taken as a string.
        """
        data = self._all_keys()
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


def check_world_name(world: Any) -> None:
    """``world`` names a world: :data:`OFFICE`, a generated office ``gen:SEED[:clutter=C]``
    (docs/sim.md) or a path ending in ``.map`` (not loaded)."""
    if not isinstance(world, str) or not (
        world == OFFICE or world.startswith(GENERATED) or world.lower().endswith(".map")
    ):
        raise ConfigError(
            f"world={world!r}: expected {OFFICE!r}, {GENERATED}SEED[:clutter=C] "
            "or a path to a .map file"
        )


def check_world(world: str) -> None:
    """Load the world now (a .map is parsed in full), so that a bad path fails before any run."""
    check_world_name(world)
    if world != OFFICE and not world.startswith(GENERATED) and not Path(world).is_file():
        raise ConfigError(f"world={world!r}: no such .map file")
    try:
        resolve_world(world)
    except ValueError as exc:
        raise ConfigError(f"world={world!r}: {_one_line(exc)}") from None


# ---------------------------------------------------------------------- helpers
def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def _check_int(name: str, value: Any, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ConfigError(f"{name}={value!r}: expected an integer >= {low}")


def _plain(value: Any) -> Any:
    """Typed config data as JSON data: dataclasses as objects, tuples as lists, a whole
    config (and a :class:`Continuation`) in its stored form."""
    if isinstance(value, ExperimentConfig | Continuation):
        return value.to_dict()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _plain_fields(value)
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"value {value!r} is not finite; JSON cannot hold it")
    return value


def _plain_fields(value: Any) -> dict[str, Any]:
    return {f.name: _plain(getattr(value, f.name)) for f in fields(value)}


def _continuation(value: Any) -> Continuation | None:
    """The ``continues`` key: None, a :class:`Continuation`, or its stored form (errors
    name the key)."""
    if value is None or isinstance(value, Continuation):
        return value
    expected = 'expected null or {"run": <a run\'s stored config>, "learning": true|false}'
    if not isinstance(value, dict) or "run" not in value or set(value) - {"run", "learning"}:
        raise ConfigError(f"continues={value!r}: {expected}")
    learning = value.get("learning", True)
    if not isinstance(learning, bool):
        raise ConfigError(f"continues.learning={learning!r}: expected true or false")
    run = value["run"]
    if isinstance(run, ExperimentConfig):
        return Continuation(run, learning)
    try:
        return Continuation(ExperimentConfig.from_dict(run), learning)
    except ConfigError as exc:
        raise ConfigError(f"continues.run: {_one_line(exc)}") from None


def _network(value: Any) -> NetworkConfig:
    """The network section through the library's own validated ``from_dict``."""
    if not isinstance(value, dict):
        raise ConfigError(f"network={value!r}: expected an object of NetworkConfig fields")
    known = sorted(f.name for f in fields(NetworkConfig))
    for key in value:
        if key not in known:
            raise ConfigError(f"unknown config key 'network.{key}'; network has {known}")
    try:
        return netconfig.from_dict(value)
    except ConfigError as exc:
        text = _one_line(exc)
        raise ConfigError(text if text.startswith("network.") else f"network.{text}") from None


__all__ = [
    "CONTROLLERS",
    "ADDED_KEYS",
    "NETWORK_CONTROLLERS",
    "ENV_KEYS",
    "NUM_SONARS",
    "OFFICE",
    "REWARDS",
    "SECTIONS",
    "ConfigError",
    "ExperimentConfig",
    "Continuation",
    "canonical_json",
    "check_world",
    "check_world_name",
    "flatten",
    "parse_assignment",
    "robot_network",
]
