"""The names of the tracker's compute paths, in a module without torch so that the CLI can
offer them as choices without importing it."""

from __future__ import annotations

# torch paths: the model as trained, its inference transforms (tracker/fast.py), those through
# torch.compile, and the int8 path of grid checkpoints (tracker/int8.py)
COMPUTE_PATHS = ("reference", "fast-fp32", "fast-bf16", "compiled-fp32", "compiled-bf16", "int8",
                 "compiled-int8")
# every path a user can name: the torch ones and the ONNX export on onnxruntime
PATHS = COMPUTE_PATHS + ("onnxruntime", "onnxruntime-int8")

# Box post-processing presets (RuntimeConfig.size_lr, .lost_score, .flip_average). "damped":
# size moved toward the network's by size_lr x score per frame, the box held when the score is
# below lost_score; the default of `statrack fly` (LIVE_POSTPROCESS). "damped-flip", the default
# of `statrack eval` (DEFAULT_POSTPROCESS): the same, with the network's maps averaged over the
# crops and their mirror images, at twice the network time. "ostrack" takes the network's box as
# is, as OSTrack's tracker (and SPEC 4.4) does. Chosen on held-out synthetic seeds, the harder
# real split and the closed loop, not on the reported benchmarks (docs/demo-model-experiments.md).
POSTPROCESS: dict[str, dict[str, float | bool | None]] = {
    "damped": {"size_lr": 0.2, "lost_score": 0.4},
    "damped-flip": {"size_lr": 0.2, "lost_score": 0.4, "flip_average": True},
    "ostrack": {"size_lr": None, "lost_score": 0.0},
}
# Offline (statrack eval), where a frame may take as long as it needs: the mirror average.
DEFAULT_POSTPROCESS = "damped-flip"
# Live (statrack fly, make run): one pass. In the closed loop the mirror average halves the frame
# rate, and at the look-alike's second pass it gave the track away in 11 of 25 replayed
# template phases where one pass, on the same frames, gave it away in none (2026-12-17).
LIVE_POSTPROCESS = "damped"
