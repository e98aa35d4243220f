"""Typed, validated parameters of the constructive network (paper symbols in comments).

Every constant the paper leaves open is a field here with a documented default; see
``docs/model.md`` for the mapping paper equation → code → config key → test.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, fields
from typing import Any


class ConfigError(ValueError):
    """A configuration key or value that is unknown, mistyped or out of range."""


@dataclass(frozen=True)
class NetworkConfig:
    """Parameters of Sections 3–5 of the paper.

    Field names are the config keys; the paper symbol is given in each comment.
    """

    # --- initial network (Sect. 6) -------------------------------------------------
    n_inputs: int = 12
    """Input neurons (2 per sonar in the paper)."""
    n_outputs: int = 4
    """Output neurons (2 per motor in the paper)."""
    output_pairs: tuple[tuple[int, int], ...] = ((0, 1), (2, 3))
    """Output neurons joined by local inhibition at start (each motor's forward/backward pair)."""

    # --- neuron and dendrite dynamics (Eqs. 2–5) -----------------------------------
    dendrite_threshold: float = 0.15
    """θ_d of Eq. 3: low, so one presynaptic spike (or a few) activates a dendrite."""
    dendrite_steepness: float = 20.0
    """b of Eq. 3: abruptness of dendrite activation."""
    neuron_threshold: float = 0.9
    """θ_j of Eq. 5 for hidden and output neurons."""
    potential_decay: float = 0.5
    """δ of Eq. 5 for hidden and output neurons (decay towards the resting potential 0)."""
    neuron_noise_std: float = 0.0
    """Deviation (off at 0): std of a Gaussian noise current added to I_j of hidden and output
    neurons each cycle (seeded generator) — spontaneous activity that explores actions."""
    input_threshold: float = 1.0
    """θ_j of Eq. 5 for input neurons, which integrate the external input current."""
    input_decay: float = 1.0
    """δ of Eq. 5 for input neurons; 1.0 makes the firing rate equal the input current."""

    # --- recent activity φ (Sect. 4.2) ---------------------------------------------
    activity_decay: float = 0.9
    """Per-cycle decay of the recent-activity traces φ_j and φ_d (exponential moving average)."""
    activity_pivot: float = 0.1
    """Trace level mapped to φ_i = 0 for presynaptic neurons; below it φ_i ∈ [phi_i_silent, 0)."""
    phi_i_silent: float = -1.0
    """φ_i of Eqs. 7 and 9 at a silent presynaptic neuron (trace 0): how hard "little
    presynaptic activity weakens the axon weight". The paper's range is [-1, 0)."""

    # --- plasticity (Eqs. 7–9) -----------------------------------------------------
    eta_a: float = 0.02
    """η_a of Eqs. 7 and 9: learning factor of axon weights."""
    eta_d: float = 0.02
    """η_d of Eq. 8: learning factor of dendrite weights."""
    prune_threshold: float = 0.13
    """Axon weights below this are removed ("weaken and finally remove", Sect. 5)."""
    dendrite_prune_threshold: float = 0.02
    """Dendrite weights (after normalisation) below this are removed."""
    prune_unfireable: bool = False
    """Deviation (off: the rule before it, which leaves a dead zone). On: a neuron that its
    excitatory axons cannot fire — not even all of them firing every cycle with no inhibition:
    Σ_d w_d · O_d(Σ_a w_a+) ≤ θ_j (1 − δ), the most Eq. 4 can give it against what Eq. 5
    needs — loses those axons ("weaken and finally remove", Sect. 5) and, as a neuron
    without input, connects to a new predecessor. A lone axon is then pruned below
    θ_d + logit(θ_j (1 − δ)) / b ≈ 0.13997 (the defaults), not only below
    ``prune_threshold``."""

    reward_baseline_decay: float = 0.0
    """Deviation (off at 0): learn from the reward minus its running mean (EMA with this factor),
    clipped to [-1, 1], instead of the raw reward. A covariance form of Eqs. 7–9."""
    baseline_for_growth: bool = False
    """Whether the reward potential (Eq. 10) also uses the baseline-corrected reward."""

    # --- delayed punishment (Sect. 4.3), a deviation -------------------------------
    punishment_trace_decay: float = 0.0
    """Deviation (off at 0, the paper's rule; the robot experiment uses 0.95): λ_p of a
    per-synapse eligibility trace e ← λ_p · e + pre · φ_j (pre = φ_i for axons, φ_d for
    dendrites). At a reward ≤ ``punishment_level`` Eqs. 7–9
    use ``punishment_trace_gain · e`` in place of pre · φ_j: a strong punishment (a
    collision) is credited to the activity of the last ~1/(1 − λ_p) cycles, the approach,
    not only to the moment it arrives (the paper's delayed feedback, Sect. 4.3). Meant for
    rare punishment: punishment in many consecutive cycles is multiplied ~g_p/(1 − λ_p)."""
    punishment_trace_gain: float = 1.0
    """g_p (the robot experiment uses 2): scale of the eligibility trace in a punished
    cycle's Eqs. 7–9."""
    punishment_level: float = -0.5
    """ρ_p: rewards at or below this count as strong punishment (the paper's crash is −1)."""

    # --- growth (Sect. 5, Eq. 10) --------------------------------------------------
    reward_potential_decay: float = 0.99
    """δ_R of Eq. 10."""
    theta_R_positive: float = 20.0
    """θ_R for positive reward potential (growth of a neuron joined by an excitatory axon)."""
    theta_R_negative: float = 20.0
    """θ_R for negative reward potential (growth of a neuron joined by an inhibitory axon)."""
    young_cycles: int = 200
    """Dendrites younger than this are ignored by growth ("not yet proved themselves")."""
    dendrite_active_threshold: float = 0.3
    """φ_d above which a dendrite counts as recently active when it is evaluated."""
    new_connection_weight: float = 0.5
    """Weight of the first axon of a neuron without input, and of the axon joining a new neuron."""
    class_axon_weight: float = 0.3
    """Weight of an axon added occasionally to an existing class (dendrite)."""
    class_axon_rate: float = 0.005
    """Probability per cycle that a new axon joins an existing class."""
    class_axons_where_punished: bool = False
    """A deviation for Sect. 5's occasional class axons (off: the paper, any class at any
    time). On: while the running mean of the global reward is ≥ 0, a class axon only joins a
    class of a neuron whose reward potential R_j (Eq. 10) is negative; while it is < 0, any
    class. A controller that earns reward is not perturbed where it works."""
    class_axon_reward_decay: float = 0.99
    """EMA factor of the running mean reward ``class_axons_where_punished`` looks at
    (0.99: a time constant of 100 cycles)."""
    class_axon_prefers_position: bool = True
    """Whether a class axon's source is drawn preferring a similar relative position (True,
    as for a neuron without input) or uniformly among the candidates (False). The paper
    asks for the preference only for a neuron without input (Sect. 5)."""
    class_axon_anneal_cycles: float = 0.0
    """Deviation (off at 0: the paper's constant "occasionally"): a class axon that is due at
    cycle t is made with probability e^(−t/T), T this many cycles; otherwise none is made."""
    class_axon_probation_cycles: int = 0
    """Deviation (off at 0: the paper, a class axon stays until Eq. 7 weakens it below the
    prune threshold). P > 0: a new class axon is on probation for its first P cycles, and
    at its end it is removed unless its own credit is positive: Σ ρ_j · m · φ_j over those
    cycles, m what its spikes added to its dendrite's output (Eqs. 2–3:
    O_d(I_d) − O_d(I_d − O_a w_a)), and with delayed punishment ρ_j · g_p · e in punished
    cycles (e ← λ_p e + m · φ_j). What its class did without it earns it nothing."""
    inhibitory_weight: float = 0.5
    """Initial weight of a learned (non-local) inhibitory axon."""
    position_spread: float = 0.15
    """Scale of the preference for predecessors with similar relative position."""
    input_positions: tuple[float, ...] | None = None
    """Relative positions in [0, 1] of the input neurons in their layer, by index — what
    "similar relative positions" (Sect. 5) compares. None: evenly spread in index order."""
    output_positions: tuple[float, ...] | None = None
    """Relative positions in [0, 1] of the output neurons in their layer, by index. None:
    evenly spread in index order."""

    # --- local inhibition (Sect. 5 and 6) ------------------------------------------
    local_inhibition: bool = True
    """Create local inhibition at start and around every new neuron (off for Fig. 6, Run 1)."""
    local_inhibition_weight: float = 1.0
    """Fixed weight of local-inhibition axons (Eq. 9: they are not adapted)."""
    local_inhibition_radius: float = 1.0
    """Interpretation (1: the whole layer, as the paper's experiments did): the local
    inhibition generated around a new neuron joins it only to the neurons of its layer whose
    relative position is within this distance of its own (Sect. 5: the web "should perhaps
    be limited to certain areas within a layer"). Positions lie in [0, 1], so 1 is every
    neuron of the layer."""

    # --- ceilings ------------------------------------------------------------------
    max_neurons: int = 2000
    """Size ceiling: growth stops (logged once) when reached; the run goes on."""
    max_axons: int = 200_000
    """Ceiling on live axons (excitatory and inhibitory)."""
    max_events: int = 100_000
    """Growth events kept in the event log; later ones are only counted (bounded memory)."""

    def __post_init__(self) -> None:
        # An int given for a float field (eta_a=1) is stored as a float, so that equal
        # configs serialise identically (checkpoints are compared byte for byte).
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(getattr(NetworkConfig, f.name), float) and type(value) is int:
                object.__setattr__(self, f.name, float(value))
        for name in _POSITION_KEYS:  # lists and integers, as from_dict takes them
            object.__setattr__(self, name, _coerce(name, getattr(self, name), None))
        _validate(self)

    def replace(self, **changes: Any) -> NetworkConfig:
        """A copy with some fields changed (validated; unknown keys are refused)."""
        return from_dict({**to_dict(self), **changes})


def to_dict(config: NetworkConfig) -> dict[str, Any]:
    """The config as plain JSON-serialisable data (tuples become lists)."""
    out: dict[str, Any] = {}
    for f in fields(config):
        value = getattr(config, f.name)
        if f.name == "output_pairs":
            value = [list(p) for p in value]
        elif f.name in _POSITION_KEYS and value is not None:
            value = list(value)
        out[f.name] = value
    return out


def from_dict(data: dict[str, Any]) -> NetworkConfig:
    """Build a config from plain data, refusing unknown keys and mistyped values."""
    known = {f.name: f for f in fields(NetworkConfig)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(
            f"unknown network config key {unknown[0]!r}; expected one of {sorted(known)}"
        )
    values: dict[str, Any] = {}
    for name, value in data.items():
        default = getattr(NetworkConfig, name, None)
        values[name] = _coerce(name, value, default)
    return NetworkConfig(**values)


def _coerce(name: str, value: Any, default: Any) -> Any:
    if name == "output_pairs":
        try:
            return tuple((int(a), int(b)) for a, b in value)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{name}={value!r}: expected a list of [int, int] pairs") from exc
    if name in _POSITION_KEYS:
        if value is None:
            return None
        if not isinstance(value, list | tuple) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value
        ):
            raise ConfigError(f"{name}={value!r}: expected null or a list of numbers in [0, 1]")
        return tuple(float(v) for v in value)
    if isinstance(default, bool | int | float):
        # a checkpoint of a network that never grows holds infinite thresholds
        return coerce(name, value, type(default), finite=False)
    return value


def coerce(key: str, value: Any, hint: Any, *, finite: bool = True) -> Any:
    """``value`` (plain JSON data, or already typed) as type ``hint``: bool, int (an integral
    float is taken), float (an int is taken; finite unless ``finite=False``), str,
    ``X | None``, ``tuple[X, ...]``, ``tuple[X, Y]``, or a dataclass, built from an object of
    its fields (or from an instance, re-typed) with each field coerced by its own type hint
    and unknown keys refused. Any mismatch raises :class:`ConfigError` with one line naming
    ``key`` (``key.field`` inside a dataclass; the bare field names when ``key`` is empty).
    The one coercer of plain data into typed configs, here because the library must not
    import the layers that use it too."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return coerce(key, value, inner, finite=finite)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{key}={value!r}: expected a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(coerce(key, v, args[0], finite=finite) for v in value)
        if len(value) != len(args):
            raise ConfigError(f"{key}={value!r}: expected a list of {len(args)} values")
        return tuple(coerce(key, v, a, finite=finite) for v, a in zip(value, args, strict=True))
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        return _coerce_dataclass(key, value, hint, finite)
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
        if finite and not math.isfinite(value):
            raise ConfigError(f"{key}={value!r}: expected a finite number")
        return float(value)
    if hint is str and not isinstance(value, str):
        raise ConfigError(f"{key}={value!r}: expected a string")
    return value


def _coerce_dataclass(key: str, value: Any, cls: type, finite: bool) -> Any:
    """A ``cls`` built by :func:`coerce` (see there)."""
    names = [f.name for f in fields(cls)]
    if isinstance(value, cls):
        value = {n: getattr(value, n) for n in names}
    if not isinstance(value, dict):
        raise ConfigError(f"{key}={value!r}: expected an object of {cls.__name__} fields")
    prefix = f"{key}." if key else ""
    unknown = [k for k in value if k not in names]
    if unknown:
        raise ConfigError(f"unknown config key '{prefix}{unknown[0]}'; expected one of {names}")
    hints = typing.get_type_hints(cls)
    typed = {k: coerce(f"{prefix}{k}", v, hints[k], finite=finite) for k, v in value.items()}
    try:
        return cls(**typed)
    except (TypeError, ValueError) as exc:
        text = " ".join(str(exc).split()).removeprefix(f"{cls.__name__}.")
        raise ConfigError(text if text.startswith(prefix) else f"{prefix}{text}") from None


#: Keys whose value is null or one relative position per neuron of a layer.
_POSITION_KEYS = ("input_positions", "output_positions")

_UNIT = (0.0, 1.0)
_RANGES: dict[str, tuple[float, float]] = {
    "dendrite_threshold": (0.0, math.inf),
    "dendrite_steepness": (1e-6, math.inf),
    "neuron_threshold": (1e-6, math.inf),
    "potential_decay": _UNIT,
    "input_threshold": (1e-6, math.inf),
    "input_decay": _UNIT,
    "neuron_noise_std": (0.0, 10.0),
    "activity_decay": (0.0, 0.999999),
    "activity_pivot": (1e-6, 0.999999),
    "phi_i_silent": (-1.0, -1e-6),
    "eta_a": (0.0, 1.0),
    "eta_d": (0.0, 1.0),
    "prune_threshold": _UNIT,
    "dendrite_prune_threshold": _UNIT,
    "reward_potential_decay": _UNIT,
    "reward_baseline_decay": (0.0, 0.999999),
    "punishment_trace_decay": (0.0, 0.999),
    "punishment_trace_gain": (0.0, 100.0),
    "punishment_level": (-1.0, 0.0),
    "theta_R_positive": (1e-6, math.inf),
    "theta_R_negative": (1e-6, math.inf),
    "dendrite_active_threshold": _UNIT,
    "new_connection_weight": _UNIT,
    "class_axon_weight": _UNIT,
    "class_axon_rate": _UNIT,
    "class_axon_reward_decay": (0.0, 0.999999),
    "class_axon_anneal_cycles": (0.0, math.inf),
    "inhibitory_weight": _UNIT,
    "position_spread": (1e-6, math.inf),
    "local_inhibition_weight": _UNIT,
    "local_inhibition_radius": _UNIT,
}


def _validate(c: NetworkConfig) -> None:
    for name, (lo, hi) in _RANGES.items():
        value = getattr(c, name)
        if not isinstance(value, int | float) or isinstance(value, bool):
            raise ConfigError(f"{name}={value!r}: expected a number in [{lo}, {hi}]")
        if not (lo <= value <= hi) or math.isnan(value):
            raise ConfigError(f"{name}={value!r}: expected a value in [{lo}, {hi}]")
    for name in (
        "n_inputs",
        "n_outputs",
        "young_cycles",
        "class_axon_probation_cycles",
        "max_neurons",
        "max_axons",
        "max_events",
    ):
        value = getattr(c, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ConfigError(f"{name}={value!r}: expected a non-negative integer")
    if c.n_inputs < 1 or c.n_outputs < 1:
        raise ConfigError(
            f"n_inputs={c.n_inputs}, n_outputs={c.n_outputs}: expected at least one of each"
        )
    if c.max_neurons < c.n_inputs + c.n_outputs:
        raise ConfigError(
            f"max_neurons={c.max_neurons}: expected at least n_inputs + n_outputs "
            f"= {c.n_inputs + c.n_outputs}"
        )
    for name in (
        "local_inhibition",
        "class_axons_where_punished",
        "class_axon_prefers_position",
        "prune_unfireable",
    ):
        if not isinstance(getattr(c, name), bool):
            raise ConfigError(f"{name}={getattr(c, name)!r}: expected true or false")
    for name, count in (("input_positions", c.n_inputs), ("output_positions", c.n_outputs)):
        positions = getattr(c, name)
        if positions is None:
            continue
        if (
            not isinstance(positions, tuple)
            or len(positions) != count
            or not all(
                isinstance(v, float) and math.isfinite(v) and 0.0 <= v <= 1.0 for v in positions
            )
        ):
            raise ConfigError(
                f"{name}={positions!r}: expected null or {count} numbers in [0, 1], one per neuron"
            )
    for pair in c.output_pairs:
        if (
            not isinstance(pair, tuple | list)
            or len(pair) != 2
            or not all(isinstance(k, int) and not isinstance(k, bool) for k in pair)
            or not all(0 <= k < c.n_outputs for k in pair)
            or pair[0] == pair[1]
        ):
            raise ConfigError(
                f"output_pairs entry {pair!r}: expected two different output indices "
                f"in [0, {c.n_outputs})"
            )


__all__ = ["ConfigError", "NetworkConfig", "from_dict", "to_dict"]
