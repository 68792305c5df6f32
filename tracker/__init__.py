"""STATrack: the fully spiking tracker, its runtime, checkpoints and energy estimate.

Knows nothing of MAVLink or training loops (DESIGN.md).
"""

from .base import Tracker, TrackerInputError, TrackResult, iou
from .config import ConfigError, ModelConfig, get_config, named_configs
from .model import STATrack, STATrackOutput, build_model
from .runtime import RuntimeConfig, SpikingTracker

__all__ = [
    "ConfigError", "ModelConfig", "STATrack", "STATrackOutput", "RuntimeConfig", "SpikingTracker",
    "Tracker", "TrackerInputError", "TrackResult", "build_model", "get_config", "iou", "named_configs",
]
