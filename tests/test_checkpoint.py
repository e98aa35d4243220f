"""Checkpoints: bit-exact round trip and resume, atomic save, refusal of anything untrusted."""

from __future__ import annotations

import json
import os
import pickle
from pathlib import Path

import pytest
import torch
from fuzzkit import MUTATION, fuzz_settings, mutate
from hypothesis import given
from hypothesis import strategies as st
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save

from growsnn_torch import CheckpointError, Network, NetworkConfig, check_invariants, load, save
from growsnn_torch import checkpoint as ck

GROWTHY = NetworkConfig(
    theta_R_positive=1.0, theta_R_negative=1.0, young_cycles=20, class_axon_rate=0.05
)


#: The config keys a version-3 checkpoint lacks.
V3_KEYS = ("class_axon_prefers_position", "class_axon_anneal_cycles")


def _drive(net: Network, cycles: int, seed: int) -> torch.Tensor:
    """Random held inputs and a reward that follows the outputs; returns all output spikes."""
    gen = torch.Generator().manual_seed(seed)
    out, reward = [], 0.0
    for t in range(cycles):
        if t % 25 == 0:
            x = torch.rand(net.config.n_inputs, generator=gen)
        s = net.step(x, reward).clone()
        out.append(s)
        reward = float((s[0] + s[2] - s[1] - s[3]).clamp(-1, 1)) * 0.5
    return torch.stack(out)


@pytest.fixture(scope="module")
def grown() -> bytes:
    """Checkpoint bytes of a network that grew, pruned and has a non-trivial event log."""
    net = Network.initial(GROWTHY, seed=4)
    _drive(net, 400, seed=1)
    assert net.summary().hidden_neurons >= 1 and net.events.count("axon_removed") >= 1
    return ck.to_bytes(net)


def _parts(data: bytes) -> tuple[dict[str, torch.Tensor], dict]:
    n = int.from_bytes(data[:8], "little")
    meta = json.loads(json.loads(data[8 : 8 + n])["__metadata__"]["growsnn"])
    return st_load(data), meta


def _rebuild(tensors: dict[str, torch.Tensor], meta: dict, resign: bool) -> bytes:
    if resign:
        meta = {**meta, "sha256": ck._digest(tensors, meta)}
    return st_save(tensors, metadata={"growsnn": json.dumps(meta)})


def _payload_start(data: bytes) -> int:
    return 8 + int.from_bytes(data[:8], "little")


# ---------------------------------------------------------------------- round trip
def test_round_trip_is_bit_exact(grown: bytes, tmp_path: Path) -> None:
    net = ck.from_bytes(grown)
    check_invariants(net)
    assert ck.to_bytes(net) == grown
    path = save(net, tmp_path / "net.safetensors")
    assert path.read_bytes() == grown
    assert ck.to_bytes(load(path)) == grown


@pytest.mark.parametrize(
    "config",
    [GROWTHY, GROWTHY.replace(reward_baseline_decay=0.95, neuron_noise_std=0.1)],
    ids=["default-deviations-off", "baseline-and-noise"],
)
def test_resume_continues_exactly_as_a_run_that_never_stopped(
    config: NetworkConfig, tmp_path: Path
) -> None:
    never_stopped = Network.initial(config, seed=4)
    _drive(never_stopped, 400, seed=1)
    path = save(never_stopped, tmp_path / "net.safetensors")
    resumed = load(path)
    a = _drive(never_stopped, 500, seed=2)
    b = _drive(resumed, 500, seed=2)
    assert torch.equal(a, b)
    assert ck.to_bytes(never_stopped) == ck.to_bytes(resumed)
    grew = [e for e in never_stopped.events if e.cycle >= 400]
    assert len(grew) > 0  # the 500 resumed cycles changed the structure too


def test_a_run_resumed_in_the_middle_of_probations_continues_as_if_it_never_stopped() -> None:
    """Saved with class axons on probation (their flags, own traces and credits in the
    file), resumed: the same verdicts at the same cycles."""
    config = GROWTHY.replace(class_axon_probation_cycles=150, punishment_trace_decay=0.9)
    never_stopped = Network.initial(config, seed=4)
    _drive(never_stopped, 400, seed=1)
    assert never_stopped.axons.on_probation.any()
    resumed = ck.from_bytes(ck.to_bytes(never_stopped))
    assert torch.equal(_drive(never_stopped, 500, seed=2), _drive(resumed, 500, seed=2))
    assert ck.to_bytes(never_stopped) == ck.to_bytes(resumed)
    verdicts = [
        e for e in never_stopped.events if e.cycle >= 400 and e.reason == "probation_failed"
    ]
    assert verdicts and resumed.events.to_records() == never_stopped.events.to_records()


def test_round_trip_is_bit_exact_for_a_config_given_integers() -> None:
    """NetworkConfig(eta_a=0) is stored as 0.0, so saving the loaded network again yields
    the same metadata and checksum (an int 0 used to come back as 0.0)."""
    cfg = NetworkConfig(eta_a=0, neuron_noise_std=0, theta_R_positive=4, class_axon_rate=0)
    net = Network.initial(cfg, seed=0)
    net.step(torch.ones(12), 1.0)
    data = ck.to_bytes(net)
    assert ck.to_bytes(ck.from_bytes(data)) == data


def test_restored_state_is_complete(grown: bytes) -> None:
    net = ck.from_bytes(grown)
    tensors, meta = _parts(grown)
    assert net.cycle == meta["cycle"] == 400
    assert net.events.to_records() == meta["events"]
    assert torch.equal(net.generator.get_state(), tensors["generator_state"])
    for name in ("neurons", "dendrites", "axons"):
        table = getattr(net, name)
        assert table.next_uid == meta["next_uid"][name]
        for col, value in table.columns().items():
            assert torch.equal(value, tensors[f"{name}.{col}"])


# ---------------------------------------------------------------------- atomic save
def test_save_writes_a_temp_file_in_the_same_folder_then_replaces(
    grown: bytes, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target = tmp_path / "net.safetensors"
    calls = []
    real_replace = os.replace

    def spy(src, dst):
        calls.append((Path(src), Path(dst), Path(src).read_bytes()))
        real_replace(src, dst)

    monkeypatch.setattr(ck.os, "replace", spy)
    save(ck.from_bytes(grown), target)
    ((src, dst, content),) = calls
    assert dst == target and src.parent == tmp_path and src != target
    assert content == grown and not src.exists()


def test_a_crash_mid_write_leaves_the_old_checkpoint_and_no_temp_file(
    grown: bytes, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target = tmp_path / "net.safetensors"
    target.write_bytes(b"old checkpoint")

    def crash(fd):
        raise OSError("disk full")

    monkeypatch.setattr(ck.os, "fsync", crash)
    with pytest.raises(OSError, match="disk full"):
        save(ck.from_bytes(grown), target)
    assert target.read_bytes() == b"old checkpoint"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["net.safetensors"]


# ---------------------------------------------------------------------- refusals
@pytest.mark.parametrize("keep", [0, 4, 8, 100, -1, -1000])
def test_a_truncated_file_is_refused(grown: bytes, keep: int) -> None:
    with pytest.raises(CheckpointError, match="<bytes>"):
        ck.from_bytes(grown[:keep])


def test_a_flipped_byte_in_the_tensor_payload_is_refused(grown: bytes) -> None:
    start = _payload_start(grown)
    for offset in (start, (start + len(grown)) // 2, len(grown) - 1):
        bad = bytearray(grown)
        bad[offset] ^= 0x01
        with pytest.raises(CheckpointError, match="checksum mismatch"):
            ck.from_bytes(bytes(bad))


@pytest.mark.parametrize(
    "tamper",
    [
        lambda m: m.update(cycle=m["cycle"] + 1),
        lambda m: m["config"].update(eta_a=0.9),
        lambda m: m["events"].pop(),
        lambda m: m.update(next_class_axon_cycle=0),
        lambda m: m["next_uid"].update(neurons=0),
    ],
    ids=["cycle", "config", "events", "class-axon-clock", "next-uid"],
)
def test_tampered_metadata_is_refused_by_the_checksum(grown: bytes, tamper) -> None:
    tensors, meta = _parts(grown)
    tamper(meta)
    with pytest.raises(CheckpointError, match="checksum mismatch"):
        ck.from_bytes(_rebuild(tensors, meta, resign=False))


def test_a_newer_format_version_is_refused(grown: bytes, tmp_path: Path) -> None:
    tensors, meta = _parts(grown)
    meta["format_version"] = ck.FORMAT_VERSION + 1
    path = tmp_path / "future.safetensors"
    path.write_bytes(_rebuild(tensors, meta, resign=True))
    with pytest.raises(
        CheckpointError, match=rf"future\.safetensors: format version {ck.FORMAT_VERSION + 1}"
    ):
        load(path)


def _assert_steps_alike(old: Network, new: Network, cycles: int) -> None:
    """The two networks fire the same outputs for ``cycles`` cycles of a fixed input and a
    reward that punishes every 7th cycle."""
    for cycle in range(cycles):
        current = torch.full((new.config.n_inputs,), 0.5)
        reward = -1.0 if cycle % 7 == 0 else 0.3
        assert torch.equal(old.step(current, reward), new.step(current, reward))


def test_a_version_1_checkpoint_loads_and_continues_as_its_code_ran() -> None:
    """Version 1 had no eligibility column and no punishment_* keys: it loads with zero
    eligibility and delayed punishment off, and steps like the network it was saved from."""
    net = Network.initial(GROWTHY.replace(punishment_trace_decay=0.0), seed=4)
    _drive(net, 400, seed=1)  # what version-1 code ran: no delayed punishment
    grown = ck.to_bytes(net)
    tensors, meta = _parts(grown)
    for key in [k for k in tensors if k.endswith(".eligibility")]:
        assert not tensors[key].any()
        del tensors[key]
    meta["format_version"] = 1
    for key in ("punishment_trace_decay", "punishment_trace_gain", "punishment_level", *V3_KEYS):
        del meta["config"][key]
    old = ck.from_bytes(_rebuild(tensors, meta, resign=True))
    assert old.config.punishment_trace_decay == 0.0
    new = ck.from_bytes(grown)
    _assert_steps_alike(old, new, 30)
    assert torch.equal(old.axons.weight, new.axons.weight)


def test_a_version_2_checkpoint_loads_with_class_axons_anywhere_and_continues() -> None:
    """Version 2 had no class_axon* keys and no running mean reward: it loads with the
    paper's class axons (any class) and steps like the network it was saved from."""
    net = Network.initial(GROWTHY, seed=4)
    _drive(net, 400, seed=2)
    grown = ck.to_bytes(net)
    tensors, meta = _parts(grown)
    meta["format_version"] = 2
    del meta["reward_mean"]
    for key in ("class_axons_where_punished", "class_axon_reward_decay", *V3_KEYS):
        del meta["config"][key]
    old = ck.from_bytes(_rebuild(tensors, meta, resign=True))
    assert old.config.class_axons_where_punished is False and old.reward_mean == 0.0
    new = ck.from_bytes(grown)
    _assert_steps_alike(old, new, 300)
    assert old.events.total == new.events.total


def test_a_version_3_checkpoint_loads_with_the_position_preference_and_no_annealing() -> None:
    """Version 3 had neither class-axon option: it loads with the relative-position preference
    on and no annealing, as its code ran, and steps like the network it was saved from."""
    net = Network.initial(GROWTHY, seed=4)
    _drive(net, 400, seed=5)
    grown = ck.to_bytes(net)
    tensors, meta = _parts(grown)
    meta["format_version"] = 3
    for key in V3_KEYS:
        del meta["config"][key]
    old = ck.from_bytes(_rebuild(tensors, meta, resign=True))
    assert old.config.class_axon_prefers_position is True
    assert old.config.class_axon_anneal_cycles == 0.0
    new = ck.from_bytes(grown)
    _assert_steps_alike(old, new, 300)
    assert old.events.total == new.events.total
    assert old.events.count("axon_created") == new.events.count("axon_created")


def _saved_as_version(version: int, key: str, seed: int) -> tuple[Network, Network]:
    """A grown network's checkpoint written as format ``version``, which lacked the config
    ``key``, and loaded; and the same checkpoint loaded as written."""
    net = Network.initial(GROWTHY, seed=4)
    _drive(net, 400, seed=seed)
    grown = ck.to_bytes(net)
    tensors, meta = _parts(grown)
    meta["format_version"] = version
    del meta["config"][key]
    return ck.from_bytes(_rebuild(tensors, meta, resign=True)), ck.from_bytes(grown)


def test_a_version_4_checkpoint_loads_without_pruning_unfireable_neurons() -> None:
    """Version 4 had no ``prune_unfireable``: it loads with the rule off, as its code ran,
    and steps like the network it was saved from."""
    old, new = _saved_as_version(4, "prune_unfireable", seed=6)
    assert old.config.prune_unfireable is False and old.config == new.config
    _assert_steps_alike(old, new, 300)
    assert old.events.total == new.events.total


def test_a_version_5_checkpoint_loads_without_class_axons_on_probation() -> None:
    """Version 5 had no ``class_axon_probation_cycles`` and no probation columns: it loads
    with the rule off and no axon on probation, and steps like the network it was saved
    from."""
    net = Network.initial(GROWTHY, seed=4)
    _drive(net, 400, seed=7)
    grown = ck.to_bytes(net)
    tensors, meta = _parts(grown)
    for column in ("on_probation", "probation_trace", "probation_credit"):
        assert not tensors[f"axons.{column}"].any()  # (the rule was off)
        del tensors[f"axons.{column}"]
    meta["format_version"] = 5
    del meta["config"]["class_axon_probation_cycles"]
    old = ck.from_bytes(_rebuild(tensors, meta, resign=True))
    assert old.config.class_axon_probation_cycles == 0 and old.config == net.config
    assert not old.axons.on_probation.any()
    new = ck.from_bytes(grown)
    _assert_steps_alike(old, new, 300)
    assert old.events.total == new.events.total


def test_a_version_6_checkpoint_loads_with_local_inhibition_over_the_whole_layer() -> None:
    """Version 6 had no ``local_inhibition_radius``: it loads with 1 (the whole layer), as
    its code ran, and steps like the network it was saved from."""
    old, new = _saved_as_version(6, "local_inhibition_radius", seed=8)
    assert old.config.local_inhibition_radius == 1.0 and old.config == new.config
    _assert_steps_alike(old, new, 300)
    assert old.events.total == new.events.total


def test_the_running_mean_reward_survives_a_checkpoint() -> None:
    net = Network.initial(GROWTHY.replace(class_axons_where_punished=True), seed=4)
    _drive(net, 300, seed=3)
    assert net.reward_mean != 0.0
    back = ck.from_bytes(ck.to_bytes(net))
    assert back.reward_mean == net.reward_mean and back.config == net.config


def test_a_foreign_safetensors_file_is_refused(grown: bytes) -> None:
    plain = st_save({"weight": torch.zeros(3)})
    with pytest.raises(CheckpointError, match="not a readable growsnn-torch checkpoint"):
        ck.from_bytes(plain)
    tensors, meta = _parts(grown)
    meta["format"] = "someone-elses-network"
    with pytest.raises(CheckpointError, match="format 'someone-elses-network'"):
        ck.from_bytes(_rebuild(tensors, meta, resign=True))
    not_an_object = st_save({"w": torch.zeros(1)}, metadata={"growsnn": "[1, 2]"})
    with pytest.raises(CheckpointError, match="metadata is not a JSON object"):
        ck.from_bytes(not_an_object)


def test_a_signed_but_inconsistent_checkpoint_is_refused(grown: bytes) -> None:
    """A checksum only proves integrity; the tables are still checked for dangling ids."""
    tensors, meta = _parts(grown)
    tensors["axons.source"] = tensors["axons.source"].clone().fill_(10_000)
    with pytest.raises(CheckpointError, match="inconsistent checkpoint"):
        ck.from_bytes(_rebuild(tensors, meta, resign=True))
    tensors, meta = _parts(grown)
    del tensors["dendrites.weight"]
    with pytest.raises(CheckpointError, match="missing column dendrites.weight"):
        ck.from_bytes(_rebuild(tensors, meta, resign=True))


@pytest.mark.parametrize("column", ["axons.source", "axons.target_neuron"])
def test_a_signed_checkpoint_with_a_negative_index_is_refused(column: str) -> None:
    """The default network fills its neuron table exactly (16 of 16 rows), so a negative
    index would silently wrap onto a real neuron."""
    net = Network.initial(NetworkConfig(), seed=0)
    net.step(torch.zeros(12), 0.0)
    assert net.neurons.n == net.neurons.capacity == 16
    tensors, meta = _parts(ck.to_bytes(net))
    col = tensors[column].clone()
    col[0] -= 16  # the same neuron, written as a negative row
    tensors[column] = col
    with pytest.raises(CheckpointError, match="axon index out of range"):
        ck.from_bytes(_rebuild(tensors, meta, resign=True))


@pytest.mark.parametrize(
    "content",
    [b"", b"not a checkpoint at all", b"\x00" * 64, b"\xff" * 64, b"PK\x03\x04" + b"\x00" * 40],
)
def test_a_non_safetensors_file_is_refused(content: bytes, tmp_path: Path) -> None:
    path = tmp_path / "junk.safetensors"
    path.write_bytes(content)
    with pytest.raises(CheckpointError, match="junk.safetensors"):
        load(path)


class _Exploit:
    """Unpickling this would run ``open(marker, 'w')``: proof that code executed."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_a_pickle_is_refused_without_executing_any_code(tmp_path: Path) -> None:
    marker = tmp_path / "code-ran"
    payload = pickle.dumps({"network": _Exploit(str(marker))})
    # sanity: unpickling really would create the marker
    pickle.loads(payload).get("network").close()
    assert marker.exists()
    marker.unlink()
    path = tmp_path / "net.pt"
    path.write_bytes(payload)
    with pytest.raises(CheckpointError):
        load(path)
    torch_file = tmp_path / "torch.pt"
    torch.save({"network": _Exploit(str(marker))}, torch_file)
    marker.unlink(missing_ok=True)
    with pytest.raises(CheckpointError):
        load(torch_file)
    assert not marker.exists()


# ---------------------------------------------------------------------- fuzzing
@pytest.fixture(scope="module")
def small() -> bytes:
    net = Network.initial(
        NetworkConfig(
            n_inputs=2, n_outputs=2, output_pairs=((0, 1),), theta_R_positive=1.0, young_cycles=5
        ),
        seed=2,
    )
    gen = torch.Generator().manual_seed(0)
    for _ in range(150):
        net.step(torch.rand(2, generator=gen), 0.5)
    return ck.to_bytes(net)


@fuzz_settings(300)
@given(mutations=st.lists(MUTATION, min_size=1, max_size=6), header_only=st.booleans())
def test_random_byte_mutations_load_cleanly_or_raise_checkpoint_error(
    small: bytes, mutations, header_only: bool
) -> None:
    data = mutate(small, mutations, _payload_start(small) if header_only else None)
    try:
        net = ck.from_bytes(data)
    except CheckpointError:
        return
    check_invariants(net)  # whatever loads is a valid network
    net.step(torch.zeros(2), 0.0)
