"""STATrack: the fully spiking tracker, its runtime, checkpoints and energy estimate.

Knows nothing of MAVLink or training loops: training/ and companion/ import tracker/, never the
reverse. Names are imported lazily so that
light users (the CLI's argument parsing, `tracker.errors`) do not pay for importing torch.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Tracker": "base", "TrackerInputError": "base", "TrackResult": "base", "iou": "base",
    "ConfigError": "config", "ModelConfig": "config", "get_config": "config", "named_configs": "config",
    "STATrack": "model", "STATrackOutput": "model", "build_model": "model",
    "RuntimeConfig": "runtime", "SpikingTracker": "runtime",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module 'tracker' has no attribute {name!r}")
