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
# below lost_score, one network pass a frame. "damped-flip": the same, with the network's maps
# averaged over the crops and their mirror images, at twice the network time. "ostrack" takes
# the network's box as is, as OSTrack's tracker does. Chosen on held-out synthetic seeds, the
# harder real split and the closed loop, not on the reported benchmarks.
POSTPROCESS: dict[str, dict[str, float | bool | None]] = {
    "damped": {"size_lr": 0.2, "lost_score": 0.4, "flip_average": False},
    "damped-flip": {"size_lr": 0.2, "lost_score": 0.4, "flip_average": True},
    "ostrack": {"size_lr": None, "lost_score": 0.0, "flip_average": False},
}
# The one default of RuntimeConfig(), `statrack fly`, `statrack eval` and the commands beside
# them, so that the Python API, the flight and the benchmark give the same boxes: what is
# measured is what flies. One pass: in the closed loop the mirror average halves the frame rate,
# and at the look-alike's second pass it gave the track away in 11 of 25 replayed template
# phases where one pass, on the same frames, gave it away in none (2026-12-17).
DEFAULT_POSTPROCESS = "damped"
# auto: the fastest path whose boxes are the fp32 reference's bit for bit (tracker.runtime.resolve_path)
DEFAULT_PATH = "auto"
# Fast paths that give the reference's score maps bit for bit on a checkpoint on the int8 weight
# grid (tracker/int8.py); every other fast path rounds differently and drifts over a sequence.
EXACT_PATHS = ("int8", "compiled-int8")
