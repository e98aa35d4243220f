"""Input and output coding of Sect. 6: sensor values to input currents, spikes to motor commands.

Knows nothing of a particular robot: a sensor is a number in ``[low, high]``; a motor is a
command in [-1, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor


@dataclass(frozen=True)
class PairedRateEncoder:
    """Each sensor feeds two input neurons (Sect. 6): the current of the first grows with
    the value, that of the second shrinks with it. Currents lie in [0, 1]; with input
    neurons that integrate perfectly (δ = 1, θ = 1, Eq. 5) the firing rate equals the current.

    ``saturation`` is the value at and above which the first neuron's current is 1 (sonar
    readings far beyond the robot's reach carry little information for avoiding walls).
    Input neuron ``2k`` is the "value grows" neuron of sensor ``k``, ``2k+1`` its partner.
    """

    num_sensors: int
    low: float = 0.0
    saturation: float = 5.0
    near_range: float | None = None
    """If set, the second neuron's current is ``(near_range - value) / (near_range - low)``
    clipped to [0, 1] — it fires only for values below ``near_range`` — instead of the
    complement of the first neuron's."""

    def __post_init__(self) -> None:
        if self.num_sensors < 1:
            raise ValueError(f"num_sensors={self.num_sensors}: expected at least 1")
        if not self.saturation > self.low:
            raise ValueError(f"saturation={self.saturation}: expected a value above low={self.low}")
        if self.near_range is not None and not self.near_range > self.low:
            raise ValueError(f"near_range={self.near_range}: expected a value above low={self.low}")
        # encode_array's float32 constants, made once (the fields are frozen)
        f32 = np.float32
        # (without near_range, encode_array does not read the two near constants: any value)
        near = self.low + 1.0 if self.near_range is None else self.near_range
        object.__setattr__(
            self,
            "_constants",
            (
                f32(self.low),
                f32(self.saturation - self.low),
                f32(near),
                f32(near - self.low),
                f32(0.0),
                f32(1.0),
            ),
        )

    @property
    def num_inputs(self) -> int:
        return 2 * self.num_sensors

    def encode(self, values: Tensor, out: Tensor | None = None) -> Tensor:
        """Sensor values (shape ``[num_sensors]``) → input currents (shape ``[2 num_sensors]``)."""
        if values.shape != (self.num_sensors,):
            raise ValueError(
                f"sensor values have shape {tuple(values.shape)}; expected ({self.num_sensors},)"
            )
        grows = ((values - self.low) / (self.saturation - self.low)).clamp(0.0, 1.0)
        if out is None:
            out = torch.empty(self.num_inputs, dtype=torch.float32)
        out[0::2] = grows
        if self.near_range is None:
            out[1::2] = 1.0 - grows
        else:
            out[1::2] = ((self.near_range - values) / (self.near_range - self.low)).clamp(0.0, 1.0)
        return out

    def encode_array(self, values: np.ndarray, out: np.ndarray) -> np.ndarray:
        """:meth:`encode` for float32 numpy arrays, into ``out`` (float32, ``[2 num_sensors]``):
        the controller's per-cycle path. The same IEEE single-precision operations on the
        same float32 constants as :meth:`encode` on a float32 tensor, so the currents are
        bit-identical (tests/test_coding.py; checked for every float32 in [0, 5.5]). Each
        operation writes into ``out``'s halves.

        A batch of runs: ``values`` ``[N, num_sensors]`` into ``out`` ``[N, 2 num_sensors]``,
        row by row the same bits (the operations are elementwise)."""
        if values.ndim not in (1, 2) or values.shape[-1] != self.num_sensors:
            raise ValueError(
                f"sensor values have shape {values.shape}; expected ({self.num_sensors},) "
                f"or (N, {self.num_sensors})"
            )
        low, span, near, near_span, zero, one = self._constants
        grows, shrinks = out[..., 0::2], out[..., 1::2]
        np.subtract(values, low, out=grows)
        grows /= span
        grows.clip(zero, one, out=grows)
        if self.near_range is None:
            np.subtract(one, grows, out=shrinks)
        else:
            np.subtract(near, values, out=shrinks)
            shrinks /= near_span
            shrinks.clip(zero, one, out=shrinks)
        return out


@dataclass(frozen=True)
class DifferenceRateDecoder:
    """Per motor, one output neuron drives it forward and one backward; the command follows
    the difference of their recent firing rates (Sect. 6), scaled by ``gain`` into [-1, 1].

    Rates are exponential moving averages of the spikes with factor ``rate_decay``.
    ``pairs[m] = (forward_output, backward_output)`` for motor ``m``. The fields are frozen;
    the rates are the decoder's state (:attr:`rates`, :meth:`reset`).
    """

    pairs: tuple[tuple[int, int], ...] = ((0, 1), (2, 3))
    rate_decay: float = 0.8
    gain: float = 1.5

    def __post_init__(self) -> None:
        if not 0.0 <= self.rate_decay < 1.0:
            raise ValueError(f"rate_decay={self.rate_decay}: expected a value in [0, 1)")
        n = 1 + max(max(p) for p in self.pairs)
        fwd = torch.tensor([p[0] for p in self.pairs])
        back = torch.tensor([p[1] for p in self.pairs])
        rate = torch.zeros(n, dtype=torch.float32)
        f32 = np.float32
        for name, value in (
            ("_rate", rate),
            ("_fwd", fwd),
            ("_back", back),
            # decode_array's indices and float32 constants, made once
            ("_fwd_np", fwd.numpy()),
            ("_back_np", back.numpy()),
            (
                "_constants",
                (
                    f32(self.rate_decay),
                    f32(1.0 - self.rate_decay),
                    f32(self.gain),
                    f32(-1.0),
                    f32(1.0),
                ),
            ),
        ):
            object.__setattr__(self, name, value)

    def reset(self) -> None:
        self._rate.zero_()

    @property
    def rates(self) -> Tensor:
        return self._rate

    def decode(self, output_spikes: Tensor) -> Tensor:
        """Output spikes (0/1) → motor commands in [-1, 1], one per pair."""
        self._rate.mul_(self.rate_decay).add_(output_spikes, alpha=1.0 - self.rate_decay)
        diff = self._rate[self._fwd] - self._rate[self._back]
        return (diff * self.gain).clamp_(-1.0, 1.0)

    def decode_array(self, output_spikes: np.ndarray) -> np.ndarray:
        """:meth:`decode` in numpy on the same rate tensor (shared memory): the controller's
        per-cycle path. Same float32 operations, so bit-identical for 0/1 spikes (the rate
        update ``rate·decay + (1 − decay)·spike`` has an exact product, with or without a
        fused multiply-add in torch). Returns a new float32 array."""
        rate = self._rate.numpy()  # (a view made per call: a cached one would not survive a copy)
        return self.decode_rates(output_spikes, rate)

    def decode_rates(self, output_spikes: np.ndarray, rates: np.ndarray) -> np.ndarray:
        """:meth:`decode_array` on rates held by the caller, updated in place: ``rates``
        float32 ``[n]`` or, for a batch of runs, ``[N, n]`` with ``output_spikes`` of the
        same shape (returns ``[N, pairs]``). Elementwise, so row by row the same bits as
        :meth:`decode_array`."""
        decay, complement, gain, low, high = self._constants
        rates *= decay
        rates += complement * output_spikes
        diff = rates[..., self._fwd_np] - rates[..., self._back_np]
        diff *= gain
        return diff.clip(low, high, out=diff)


__all__ = ["DifferenceRateDecoder", "PairedRateEncoder"]
