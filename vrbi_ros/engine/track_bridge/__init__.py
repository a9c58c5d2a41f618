"""The railway-bridge subsystem: configuration, assembly and natural modes."""

from .config import TrackBridgeConfig, load_track_bridge_config
from .system import TrackBridgeSystem, RayleighDamping, girder_bending_frequencies

__all__ = ["TrackBridgeConfig", "load_track_bridge_config", "TrackBridgeSystem", "RayleighDamping",
           "girder_bending_frequencies"]
