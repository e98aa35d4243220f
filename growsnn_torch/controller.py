"""A controller with one call per control cycle: ``step(observation, reward) -> action``.

Joins the paired rate encoder, the network and the difference decoder (Sect. 6). It takes
numpy arrays, so it plugs into any Gymnasium loop, and knows nothing of the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .coding import DifferenceRateDecoder, PairedRateEncoder
from .config import NetworkConfig
from .network import Network


@dataclass(frozen=True)
class ControllerConfig:
    """Coding parameters of Sect. 6 (the network's own parameters are in NetworkConfig)."""

    num_sensors: int = 6
    sensor_low: float = 0.1
    """Sensor value of a current 0 for the "value grows" neuron (sonar: metres)."""
    sensor_saturation: float = 5.0
    """Sensor value at which the "value grows" neuron's current reaches 1."""
    sensor_near_range: float | None = 1.0
    """If set, the "value shrinks" neuron fires only below this value (see PairedRateEncoder)."""
    rate_decay: float = 0.8
    """EMA factor of the output firing rates that set the motor commands."""
    motor_gain: float = 1.5
    """Command = gain × (forward rate − backward rate), clipped to [-1, 1]."""

    def encoder(self) -> PairedRateEncoder:
        """The paired rate encoder of these sensors (Sect. 6)."""
        return PairedRateEncoder(
            self.num_sensors, self.sensor_low, self.sensor_saturation, self.sensor_near_range
        )

    def decoder(self, output_pairs: tuple[tuple[int, int], ...]) -> DifferenceRateDecoder:
        """The difference rate decoder of the motors, ``output_pairs[m]`` = (forward,
        backward) output of motor ``m`` (Sect. 6)."""
        return DifferenceRateDecoder(output_pairs, self.rate_decay, self.motor_gain)


class SpikingController:
    """The paper's controller: a network grown from reward while it acts.

    ``step(observation, reward)`` feeds the reward for the previous action and the new
    observation, runs one network cycle, and returns the motor commands for this cycle.
    """

    def __init__(
        self,
        network_config: NetworkConfig | None = None,
        controller_config: ControllerConfig | None = None,
        seed: int = 0,
    ) -> None:
        self.controller_config = controller_config or ControllerConfig()
        cc = self.controller_config
        nc = network_config or NetworkConfig(n_inputs=2 * cc.num_sensors)
        if nc.n_inputs != 2 * cc.num_sensors:
            raise ValueError(
                f"n_inputs={nc.n_inputs}: expected 2 per sensor = {2 * cc.num_sensors}"
            )
        self.encoder = cc.encoder()
        self.decoder = cc.decoder(nc.output_pairs)
        self.network = Network.initial(nc, seed=seed)
        self._current = torch.empty(self.encoder.num_inputs, dtype=torch.float32)
        self._current_np = self._current.numpy()  # the same memory

    def step(self, observation: np.ndarray, reward: float) -> np.ndarray:
        """One control cycle. ``observation``: sensor values; ``reward`` in [-1, 1].

        Encoding and decoding run in numpy on buffers that share memory with the network's
        tensors (the same float32 operations as the torch versions, so the same bits); only
        the network cycle runs in torch."""
        values = np.asarray(observation, dtype=np.float32)
        self.encoder.encode_array(values, self._current_np)
        spikes = self.network.step(self._current, float(reward))
        return self.decoder.decode_array(spikes.numpy())


__all__ = ["ControllerConfig", "SpikingController"]
