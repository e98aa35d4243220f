"""Checkpoints without pickle: table columns in safetensors, everything else as JSON metadata.

A checkpoint restores a network bit-exactly (tables, counters, random generator, event log),
so that a resumed run continues exactly as one that never stopped. The metadata carries a
SHA-256 of the tensor payload and of the rest of the metadata: a truncated, corrupted or
tampered file, or one from a newer format version, is refused with :class:`CheckpointError`.
Loading never executes code.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

import torch
from safetensors import SafetensorError
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save

from .config import ConfigError, from_dict, to_dict
from .events import EventLog
from .invariants import InvariantError, check_invariants
from .network import Network
from .tables import AxonTable, DendriteTable, NeuronTable, Table

FORMAT = "growsnn-torch-network"
FORMAT_VERSION = 7
"""2 added the eligibility column of dendrites and axons and the ``punishment_*`` config keys;
a version-1 checkpoint loads with zero eligibility and those keys off (its code had neither).
3 added the ``class_axon*`` keys of ``class_axons_where_punished`` and the running mean reward;
a version-2 checkpoint loads with that rule off and a zero mean. 4 added
``class_axon_prefers_position`` and ``class_axon_anneal_cycles``; a version-3 checkpoint loads
with the preference on and no annealing, as its code ran. 5 added ``prune_unfireable``; a
version-4 checkpoint loads with it off. 6 added ``class_axon_probation_cycles`` and the axons'
probation columns; a version-5 checkpoint loads with the rule off and no axon on probation.
7 added ``local_inhibition_radius``; a version-6 checkpoint loads with 1 (the whole layer)."""

#: What a version-1 checkpoint lacks, and the values that continue it as its code ran.
_V1_COLUMNS = ("eligibility",)
_V1_CONFIG = {"punishment_trace_decay": 0.0, "punishment_trace_gain": 1.0, "punishment_level": -0.5}
#: What a version-2 checkpoint lacks (and so does version 1).
_V2_CONFIG = {"class_axons_where_punished": False, "class_axon_reward_decay": 0.99}
#: What a version-3 checkpoint lacks (and so do versions 1 and 2).
_V3_CONFIG = {"class_axon_prefers_position": True, "class_axon_anneal_cycles": 0.0}
#: What a version-4 checkpoint lacks (and so do versions 1 to 3).
_V4_CONFIG = {"prune_unfireable": False}
#: What a version-5 checkpoint lacks (and so do versions 1 to 4).
_V5_CONFIG = {"class_axon_probation_cycles": 0}
_V5_COLUMNS = ("on_probation", "probation_trace", "probation_credit")
#: What a version-6 checkpoint lacks (and so do versions 1 to 5).
_V6_CONFIG = {"local_inhibition_radius": 1.0}


class CheckpointError(ValueError):
    """A checkpoint that cannot be trusted or read."""


def digest(tensors: dict[str, torch.Tensor], meta: dict) -> str:
    """SHA-256 of the metadata (all but its own ``sha256`` entry, as canonical JSON) and of
    every tensor's name, dtype, shape and bytes: any change to either is detected."""
    h = hashlib.sha256()
    unsigned = {k: v for k, v in meta.items() if k != "sha256"}
    h.update(json.dumps(unsigned, sort_keys=True, separators=(",", ":")).encode())
    for name in sorted(tensors):
        t = tensors[name].contiguous()
        h.update(name.encode())
        h.update(str(t.dtype).encode())
        h.update(str(tuple(t.shape)).encode())
        h.update(t.view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


_digest = digest  # the name tests and older callers use


def to_bytes(net: Network) -> bytes:
    """Serialise ``net`` to the checkpoint format (safetensors bytes)."""
    tensors: dict[str, torch.Tensor] = {}
    for prefix, table in (
        ("neurons", net.neurons),
        ("dendrites", net.dendrites),
        ("axons", net.axons),
    ):
        for name, col in table.columns().items():
            tensors[f"{prefix}.{name}"] = col.clone()
    tensors["generator_state"] = net.generator.get_state().clone()
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "config": to_dict(net.config),
        "cycle": net.cycle,
        "next_class_axon_cycle": net.next_class_axon_cycle,
        "ceiling_logged": net.ceiling_logged,
        "reward_baseline": net.reward_baseline,
        "reward_mean": net.reward_mean,
        "next_uid": {
            "neurons": net.neurons.next_uid,
            "dendrites": net.dendrites.next_uid,
            "axons": net.axons.next_uid,
        },
        "events": net.events.to_records(),
        "events_dropped": net.events.dropped_counts(),
    }
    meta["sha256"] = digest(tensors, meta)
    return st_save(tensors, metadata={"growsnn": json.dumps(meta)})


def atomic_write(path: str | os.PathLike[str], write: Callable[[BinaryIO], None]) -> Path:
    """Write a file through ``write(fh)`` atomically: into a temporary file in the same folder,
    fsynced, then renamed over ``path`` — a crash mid-write never leaves a half-written file."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def save(net: Network, path: str | os.PathLike[str]) -> Path:
    """Write a checkpoint atomically (see :func:`atomic_write`)."""
    data = to_bytes(net)
    return atomic_write(path, lambda fh: fh.write(data))


def from_bytes(data: bytes, source: str = "<bytes>") -> Network:
    """Rebuild a network from checkpoint bytes; refuses anything it cannot verify."""
    try:
        tensors = st_load(data)
        header_len = int.from_bytes(data[:8], "little")
        header = json.loads(data[8 : 8 + header_len])
        meta = json.loads(header["__metadata__"]["growsnn"])
    except (
        SafetensorError,
        ValueError,
        KeyError,
        TypeError,
        json.JSONDecodeError,
        OverflowError,
    ) as exc:
        raise CheckpointError(f"{source}: not a readable growsnn-torch checkpoint ({exc})") from exc
    if not isinstance(meta, dict):
        raise CheckpointError(f"{source}: metadata is not a JSON object")
    if meta.get("format") != FORMAT:
        raise CheckpointError(f"{source}: format {meta.get('format')!r}, expected {FORMAT!r}")
    version = meta.get("format_version")
    if not isinstance(version, int) or version > FORMAT_VERSION or version < 1:
        raise CheckpointError(
            f"{source}: format version {version!r}; this code reads versions 1..{FORMAT_VERSION}"
        )
    if meta.get("sha256") != digest(tensors, meta):
        raise CheckpointError(f"{source}: checksum mismatch (corrupted or tampered checkpoint)")
    try:
        missing = {
            **(_V1_CONFIG if version == 1 else {}),
            **(_V2_CONFIG if version <= 2 else {}),
            **(_V3_CONFIG if version <= 3 else {}),
            **(_V4_CONFIG if version <= 4 else {}),
            **(_V5_CONFIG if version <= 5 else {}),
            **(_V6_CONFIG if version <= 6 else {}),
        }
        config = from_dict({**missing, **meta["config"]})
        tables: list[Table] = []
        for prefix, cls in (
            ("neurons", NeuronTable),
            ("dendrites", DendriteTable),
            ("axons", AxonTable),
        ):
            optional = (
                *(_V1_COLUMNS if version == 1 else ()),
                *(_V5_COLUMNS if version <= 5 else ()),
            )
            tables.append(_table(cls, prefix, tensors, int(meta["next_uid"][prefix]), optional))
        gen = torch.Generator()
        gen.set_state(tensors["generator_state"])
        net = Network(config, tables[0], tables[1], tables[2], gen)  # type: ignore[arg-type]
        net.cycle = int(meta["cycle"])
        net.next_class_axon_cycle = int(meta["next_class_axon_cycle"])
        net.ceiling_logged = bool(meta["ceiling_logged"])
        net.reward_baseline = float(meta["reward_baseline"])
        net.reward_mean = float(meta["reward_mean"]) if version >= 3 else 0.0
        net.events = EventLog.from_records(
            meta["events"], config.max_events, meta.get("events_dropped", [])
        )
        check_invariants(net)
    except (
        ConfigError,
        InvariantError,
        KeyError,
        TypeError,
        ValueError,
        RuntimeError,
        IndexError,
    ) as exc:
        raise CheckpointError(f"{source}: inconsistent checkpoint ({exc})") from exc
    return net


def load(path: str | os.PathLike[str]) -> Network:
    """Read a checkpoint written by :func:`save`."""
    path = Path(path)
    return from_bytes(path.read_bytes(), str(path))


def _table(
    cls: type[Table],
    prefix: str,
    tensors: dict[str, torch.Tensor],
    next_uid: int,
    optional: tuple[str, ...] = (),
) -> Table:
    """The table ``cls`` from its columns; a column named in ``optional`` may be missing
    (it stays zero: an older format without it)."""
    dtypes = cls.column_dtypes()
    cols = {}
    n = None
    for name, dtype in dtypes.items():
        key = f"{prefix}.{name}"
        if key not in tensors and name in optional:
            continue
        if key not in tensors:
            raise KeyError(f"missing column {key}")
        col = tensors[key]
        if col.dtype != dtype or col.dim() != 1:
            raise TypeError(
                f"column {key} has dtype {col.dtype}/{col.dim()}-D, expected {dtype}/1-D"
            )
        if n is None:
            n = col.numel()
        elif col.numel() != n:
            raise ValueError(f"column {key} has {col.numel()} rows, expected {n}")
        cols[name] = col
    assert n is not None
    capacity = 16
    while capacity < n:
        capacity *= 2
    table = cls(capacity=capacity)
    for name, col in cols.items():
        getattr(table, name)[:n] = col
    table.n = n
    table.next_uid = next_uid
    return table


__all__ = [
    "CheckpointError",
    "atomic_write",
    "digest",
    "FORMAT_VERSION",
    "from_bytes",
    "load",
    "save",
    "to_bytes",
]
