"""The names of the tracker's compute paths, in a module without torch so that the CLI can
offer them as choices without importing it."""

from __future__ import annotations

# torch paths: the model as trained, its inference transforms (tracker/fast.py), and those
# through torch.compile
COMPUTE_PATHS = ("reference", "fast-fp32", "fast-bf16", "compiled-fp32", "compiled-bf16")
# every path a user can name: the torch ones and the ONNX export on onnxruntime
PATHS = COMPUTE_PATHS + ("onnxruntime", "onnxruntime-int8")
