"""Build a `Tracker` from the words users type: a model name, a model-config YAML, a checkpoint
file, or `opencv-<kind>`. Shared by the CLI, evaluation and the companion."""

from __future__ import annotations

from pathlib import Path

from .base import Tracker
from .baselines import OpenCVTracker
from .config import load_model_config, named_configs
from .errors import StatrackError
from .model import build_model
from .runtime import RuntimeConfig, SpikingTracker


class TrackerSpecError(StatrackError, ValueError):
    """A tracker name that names nothing we can build."""


def create_tracker(spec: str, checkpoint: str | None = None, runtime: RuntimeConfig | None = None,
                   device: str = "cpu") -> Tracker:
    runtime = runtime or RuntimeConfig()
    if spec.startswith("opencv-"):
        try:
            return OpenCVTracker(spec)
        except ValueError as exc:
            raise TrackerSpecError(str(exc)) from None
    if not checkpoint and Path(spec).suffix in {".yaml", ".yml"}:
        return SpikingTracker(build_model(load_model_config(spec)), runtime, device)
    path = checkpoint or (spec if Path(spec).suffix in {".pt", ".pth", ".ckpt"} or Path(spec).is_file() else None)
    if path:
        return SpikingTracker.from_checkpoint(path, runtime, device)
    if spec not in named_configs():
        raise TrackerSpecError(f"unknown tracker {spec!r}: use a model ({', '.join(named_configs())}), a model-config "
                               "YAML, a checkpoint file, or opencv-mil")
    return SpikingTracker(build_model(spec), runtime, device)
