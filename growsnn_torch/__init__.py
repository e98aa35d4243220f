"""growsnn_torch: the constructive spiking network of Huemer, Elizondo & Gongora."""

from .checkpoint import CheckpointError, load, save
from .coding import DifferenceRateDecoder, PairedRateEncoder
from .config import ConfigError, NetworkConfig
from .controller import ControllerConfig, SpikingController
from .draw import io_labels, plot_network, plot_raster, to_graph_dict, to_networkx
from .events import EventLog, GrowthEvent
from .invariants import InvariantError, check_invariants
from .monitors import RateMonitor, SpikeMonitor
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
    "RateMonitor",
    "SpikeMonitor",
    "SpikingController",
    "check_invariants",
    "io_labels",
    "load",
    "plot_network",
    "plot_raster",
    "save",
    "to_graph_dict",
    "to_networkx",
    "warm_up",
]
