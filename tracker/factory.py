"""Build a `Tracker` from the words users type: `demo` (the shipped trained model), a model name
(fresh weights), a model-config YAML, a checkpoint file, an exported .onnx file, or `opencv-<kind>`. Shared by the CLI, evaluation and the companion."""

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


DEMO = "demo"  # the shipped, trained statrack_demo checkpoint
DEMO_CHECKPOINT = Path(__file__).resolve().parent / "weights" / "statrack_demo.pt"


def default_checkpoint() -> Path | None:
    """The demo model trained by this project (configs/train/demo.yaml), if this install ships it."""
    return DEMO_CHECKPOINT if DEMO_CHECKPOINT.is_file() else None


def weights_file(spec: str, checkpoint: str | None = None) -> Path | None:
    """The file whose contents decide what `create_tracker(spec, checkpoint)` builds (a checkpoint,
    the shipped demo model, an .onnx or model-config file), or None for OpenCV trackers and named
    models with fresh weights. Evaluation fingerprints results with it."""
    if checkpoint:
        return Path(checkpoint)
    if spec == DEMO:
        return DEMO_CHECKPOINT
    if spec.startswith("opencv-"):
        return None
    return Path(spec) if Path(spec).is_file() else None


def create_tracker(spec: str, checkpoint: str | None = None, runtime: RuntimeConfig | None = None,
                   device: str = "cpu") -> Tracker:
    runtime = runtime or RuntimeConfig()
    if spec == DEMO:
        if checkpoint is None:
            checkpoint = default_checkpoint()
            if checkpoint is None:
                raise TrackerSpecError(f"the shipped demo model is missing ({DEMO_CHECKPOINT}); train it with "
                                       "`statrack train --config configs/train/demo.yaml` or pass --checkpoint")
        return SpikingTracker.from_checkpoint(checkpoint, runtime, device)
    if spec.startswith("opencv-"):
        try:
            return OpenCVTracker(spec)
        except ValueError as exc:
            raise TrackerSpecError(str(exc)) from None
    if not checkpoint and Path(spec).suffix == ".onnx":
        from dataclasses import replace

        from .onnx_backend import OnnxNetwork

        try:
            onnx_runtime = replace(runtime, backend="onnxruntime", path="reference")
        except ValueError as exc:
            raise TrackerSpecError(f"{spec}: {exc}") from None
        return SpikingTracker(OnnxNetwork(spec), onnx_runtime, device)
    if not checkpoint and Path(spec).suffix in {".yaml", ".yml"}:
        return SpikingTracker(build_model(load_model_config(spec)), runtime, device)
    path = checkpoint or (spec if Path(spec).suffix in {".pt", ".pth", ".ckpt"} or Path(spec).is_file() else None)
    if path:
        return SpikingTracker.from_checkpoint(path, runtime, device)
    if spec not in named_configs():
        raise TrackerSpecError(f"unknown tracker {spec!r}: use a model ({', '.join(named_configs())}), a model-config "
                               "YAML, a checkpoint file, or opencv-mil")
    return SpikingTracker(build_model(spec), runtime, device)


def is_untrained(spec: str, checkpoint: str | None = None) -> bool:
    """True when `create_tracker(spec, checkpoint)` would build a model with fresh (random)
    weights: a named model or a model-config YAML without a checkpoint."""
    if checkpoint or spec == DEMO or spec.startswith("opencv-"):
        return False
    return spec in named_configs() or Path(spec).suffix in {".yaml", ".yml"}
