"""Input and output coding of Sect. 6 (growsnn_torch.coding, growsnn_torch.controller)."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
import torch

from growsnn_torch import (
    ControllerConfig,
    DifferenceRateDecoder,
    NetworkConfig,
    PairedRateEncoder,
    SpikingController,
)


def test_paired_encoder_one_neuron_grows_with_the_value_the_other_shrinks() -> None:
    enc = PairedRateEncoder(3, low=0.1, saturation=2.5, near_range=1.0)
    out = enc.encode(torch.tensor([0.1, 1.3, 5.0]))
    assert out.shape == (6,)
    grows, shrinks = out[0::2], out[1::2]
    assert torch.allclose(grows, torch.tensor([0.0, 0.5, 1.0]))
    assert torch.allclose(shrinks, torch.tensor([1.0, 0.0, 0.0]))  # only below 1 m
    values = torch.linspace(0.0, 5.0, 51)
    g = [float(enc.encode(torch.full((3,), float(v)))[0]) for v in values]
    s = [float(enc.encode(torch.full((3,), float(v)))[1]) for v in values]
    assert all(b >= a for a, b in zip(g, g[1:], strict=False))
    assert all(b <= a for a, b in zip(s, s[1:], strict=False))


def test_complementary_coding_without_near_range() -> None:
    out = PairedRateEncoder(2, low=0.0, saturation=5.0).encode(torch.tensor([1.0, 4.0]))
    assert torch.allclose(out, torch.tensor([0.2, 0.8, 0.8, 0.2]))


def test_encoder_refuses_bad_shapes_and_ranges() -> None:
    with pytest.raises(ValueError, match=r"shape \(2,\); expected \(3,\)"):
        PairedRateEncoder(3).encode(torch.zeros(2))
    with pytest.raises(ValueError, match="saturation=0.1"):
        PairedRateEncoder(3, low=0.5, saturation=0.1)
    with pytest.raises(ValueError, match="near_range=0.2"):
        PairedRateEncoder(3, low=0.5, near_range=0.2)


def test_decoder_speed_follows_the_difference_of_forward_and_backward_rates() -> None:
    dec = DifferenceRateDecoder(pairs=((0, 1), (2, 3)), rate_decay=0.5, gain=1.0)
    forward_left = torch.tensor([1.0, 0.0, 0.0, 1.0])  # left forward, right backward
    for _ in range(20):
        cmd = dec.decode(forward_left)
    assert torch.allclose(cmd, torch.tensor([1.0, -1.0]), atol=1e-5)
    for _ in range(20):
        cmd = dec.decode(torch.tensor([1.0, 1.0, 0.0, 0.0]))  # both neurons of the left motor
    assert torch.allclose(cmd, torch.tensor([0.0, 0.0]), atol=1e-5)
    dec.reset()
    assert float(dec.rates.abs().sum()) == 0.0


def test_controller_steps_from_no_connections_and_refuses_a_mismatched_network() -> None:
    ctrl = SpikingController(seed=0)
    assert ctrl.network.summary().excitatory_axons == 0
    action = ctrl.step(np.full(6, 3.0, dtype=np.float32), 0.0)
    assert action.shape == (2,) and np.all(np.abs(action) <= 1.0)
    assert ctrl.network.summary().excitatory_axons == 4  # each output got its first predecessor
    with pytest.raises(ValueError, match="n_inputs=10: expected 2 per sensor = 12"):
        SpikingController(NetworkConfig(n_inputs=10), ControllerConfig(num_sensors=6))


def test_numpy_coding_paths_give_the_same_bits_as_the_torch_ones() -> None:
    """The controller encodes and decodes in numpy (encode_array / decode_array); over sonar
    values across and beyond the range and random 0/1 spikes, the bits equal encode / decode."""
    rng = np.random.default_rng(0)
    edges = np.array([0.0, 0.1, 1.0, 2.5, 5.0, 5.5, -1.0, 1e-8], np.float32)
    for near in (1.0, None):
        enc = PairedRateEncoder(6, low=0.1, saturation=2.5, near_range=near)
        out = np.empty(12, np.float32)
        values = np.concatenate([edges, rng.uniform(-0.5, 6.0, 5992).astype(np.float32)])
        for row in values.reshape(-1, 6):
            want = enc.encode(torch.from_numpy(row)).numpy()
            assert enc.encode_array(row, out).tobytes() == want.tobytes()
    a, b = DifferenceRateDecoder(), DifferenceRateDecoder()
    for spikes in rng.integers(0, 2, (3000, 4)).astype(np.float32):
        want = a.decode(torch.from_numpy(spikes)).numpy()
        assert b.decode_array(spikes).tobytes() == want.tobytes()
    assert a.rates.numpy().tobytes() == b.rates.numpy().tobytes()


def test_a_batch_of_runs_codes_row_by_row_as_each_run_alone() -> None:
    """encode_array on ``[N, sensors]`` and decode_rates on ``[N, outputs]`` rates give each
    row the bits of that run's own encode_array / decode_array (a batch of 7 runs)."""
    rng = np.random.default_rng(1)
    enc = PairedRateEncoder(6, low=0.1, saturation=5.0, near_range=1.0)
    values = rng.uniform(-0.5, 6.0, (7, 6)).astype(np.float32)
    batch = enc.encode_array(values, np.empty((7, 12), np.float32))
    for row, got in zip(values, batch, strict=True):
        assert got.tobytes() == enc.encode_array(row, np.empty(12, np.float32)).tobytes()
    alone = [DifferenceRateDecoder() for _ in range(7)]
    shared = DifferenceRateDecoder()
    rates = np.zeros((7, 4), np.float32)
    for spikes in rng.integers(0, 2, (500, 7, 4)).astype(np.float32):
        got = shared.decode_rates(spikes, rates)
        want = np.stack([d.decode_array(s) for d, s in zip(alone, spikes, strict=True)])
        assert got.shape == (7, 2) and got.tobytes() == want.tobytes()
    assert rates.tobytes() == np.stack([d.rates.numpy() for d in alone]).tobytes()
    with pytest.raises(ValueError, match=r"shape \(7, 5\); expected \(6,\) or \(N, 6\)"):
        enc.encode_array(np.zeros((7, 5), np.float32), np.empty((7, 12), np.float32))


def test_coders_are_frozen_so_their_precomputed_constants_cannot_go_stale() -> None:
    """encode_array / decode_array use float32 constants made at construction; changing a
    field afterwards would leave them stale, so the fields refuse it (a new coder, e.g. with
    ``dataclasses.replace``, recomputes them)."""
    enc = PairedRateEncoder(6, low=0.1, saturation=5.0, near_range=1.0)
    dec = DifferenceRateDecoder(rate_decay=0.8, gain=1.5)
    with pytest.raises(dataclasses.FrozenInstanceError):
        enc.saturation = 2.5  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        dec.gain = 1.0  # type: ignore[misc]
    values = np.array([0.1, 1.3, 2.5, 3.0, 0.5, 5.0], np.float32)
    out = np.empty(12, np.float32)
    replaced = dataclasses.replace(enc, saturation=2.5)
    want = replaced.encode(torch.from_numpy(values)).numpy()
    assert replaced.encode_array(values, out).tobytes() == want.tobytes()
    half = dataclasses.replace(dec, gain=1.0)
    spikes = np.array([1.0, 0.0, 0.0, 1.0], np.float32)
    assert half.decode_array(spikes).tolist() == pytest.approx([0.2, -0.2])
    assert dec.decode_array(spikes).tolist() == pytest.approx([0.3, -0.3])
    # a copy's rates (what a checkpoint stores) follow its own decode_array
    copied = copy.deepcopy(dec)
    copied.decode_array(spikes)
    assert copied.rates.tolist() == pytest.approx([0.36, 0.0, 0.0, 0.36])
    assert dec.rates.tolist() == pytest.approx([0.2, 0.0, 0.0, 0.2])
