"""growsnn_torch: the constructive spiking network of Huemer, Elizondo & Gongora."""

from .checkpoint import CheckpointError, load, save
from .coding import DifferenceRateDecoder, PairedRateEncoder
from .config import ConfigError, NetworkConfig
from .controller import ControllerConfig, SpikingController
from .draw import plot_network, to_graph_dict, to_networkx
from .events import EventLog, GrowthEvent
from .invariants import InvariantError, check_invariants
from .network import Network, NetworkSummary, warm_up
from .population import Population

__all__ = [
    "CheckpointError",
    "ConfigError",
    "ControllerConfig",
    "DifferenceRateDecoder",
    "EventLog",
    "GrowthEvent",
    "InvariantError",
    "Network",
    "NetworkConfig",
    "NetworkSummary",
    "PairedRateEncoder",
    "Population",
    "SpikingController",
    "check_invariants",
    "load",
    "plot_network",
    "save",
    "to_graph_dict",
    "to_networkx",
    "warm_up",
]
