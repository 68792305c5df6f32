"""ONNX export of the STATrack network (integer mode) and an onnxruntime backend for the tracker.

The exported graph is the eval-mode network: three crops in, the score, size and offset maps
out, with the fixed inference placement of the RPM canvas baked in. It uses the TorchScript
exporter (`dynamo=False`): the RPM composition is data-dependent Python (placements), which
torch.export refuses, while tracing records exactly the eval-mode graph. The model config
travels in the ONNX metadata, so an .onnx file alone rebuilds the tracker around it.

Only integer mode is exported: spike mode computes the same maps with T binary passes and
exists to make the energy estimate honest, not to be fast.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .config import ModelConfig
from .errors import StatrackError
from .model import STATrack

log = logging.getLogger(__name__)

INPUTS = ("template1", "template2", "search")
OUTPUTS = ("score", "size", "offset")
OPSET = 17
EXPORT_RECIPE = 1  # bump when the export (wrapper, options) changes: cached exports are then rebuilt


class OnnxError(StatrackError, RuntimeError):
    """An ONNX file that cannot be written, read or run."""


class _Maps(nn.Module):
    def __init__(self, model: STATrack) -> None:
        super().__init__()
        self.model = model

    def forward(self, template1: torch.Tensor, template2: torch.Tensor, search: torch.Tensor):
        out = self.model(template1, template2, search)
        return out.score, out.size, out.offset


def _example_inputs(config: ModelConfig, seed: int = 0) -> tuple[torch.Tensor, ...]:
    gen = torch.Generator().manual_seed(seed)
    t, s = config.template_size, config.search_size
    return (torch.randn(1, 3, t, t, generator=gen), torch.randn(1, 3, t, t, generator=gen),
            torch.randn(1, 3, s, s, generator=gen))


def export_onnx(model: STATrack, path: str | Path, name: str | None = None, verify: bool = True) -> dict:
    """Write `model` (eval, integer mode) to `path`; with `verify`, run it in onnxruntime on random
    crops and return the max |onnxruntime - torch| over the three maps."""
    import onnx

    path = Path(path)
    model = model.eval().set_spike_mode(False)
    wrapper = _Maps(model).eval()
    example = _example_inputs(model.config)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with warnings.catch_warnings(), torch.inference_mode():
            warnings.simplefilter("ignore")  # tracer warnings about the (constant) eval placements
            torch.onnx.export(wrapper, example, str(path), input_names=list(INPUTS), output_names=list(OUTPUTS),
                              opset_version=OPSET, dynamo=False, do_constant_folding=True)
    except Exception as exc:  # the exporter raises many types
        raise OnnxError(f"ONNX export to {path} failed: {type(exc).__name__}: {exc}") from None
    proto = onnx.load(str(path))
    meta = {"statrack_config": json.dumps(model.config.to_dict()), "statrack_name": name or model.config.name}
    for key, value in meta.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(proto)
    onnx.save(proto, str(path))
    report = {"path": str(path), "bytes": path.stat().st_size, "opset": OPSET, "name": meta["statrack_name"]}
    if verify:
        net = OnnxNetwork(path)
        check = _example_inputs(model.config, seed=1)
        with torch.inference_mode():
            ref = wrapper(*check)
        got = net(*check)
        report["max_abs_diff"] = float(max((getattr(got, k) - r).abs().max() for k, r in zip(OUTPUTS, ref)))
    return report


@dataclass
class _Output:
    score: torch.Tensor
    size: torch.Tensor
    offset: torch.Tensor


class OnnxNetwork:
    """The network behind `SpikingTracker` when the backend is onnxruntime: same call, same maps."""

    def __init__(self, path: str | Path, threads: int | None = None) -> None:
        import onnxruntime as ort

        self.path = Path(path)
        if not self.path.is_file():
            raise OnnxError(f"ONNX model not found: {self.path}")
        options = ort.SessionOptions()
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        # as many threads as torch uses, and no spin-waiting between runs: on a companion computer
        # the setpoint loop and the link threads need the cores between frames
        options.intra_op_num_threads = threads or torch.get_num_threads()
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
        try:
            self.session = ort.InferenceSession(str(self.path), options, providers=["CPUExecutionProvider"])
        except Exception as exc:
            raise OnnxError(f"onnxruntime cannot load {self.path}: {exc}") from None
        meta = self.session.get_modelmeta().custom_metadata_map
        if "statrack_config" not in meta:
            raise OnnxError(f"{self.path} is an ONNX model but not a statrack export (no statrack_config metadata)")
        self.config = ModelConfig.from_dict(json.loads(meta["statrack_config"]))
        self.name = meta.get("statrack_name", self.config.name)
        names = [i.name for i in self.session.get_inputs()]
        if names != list(INPUTS):
            raise OnnxError(f"{self.path} has inputs {names}, expected {list(INPUTS)}")

    # the parts of the nn.Module interface SpikingTracker uses
    def to(self, device) -> "OnnxNetwork":
        if torch.device(device).type != "cpu":
            raise OnnxError("the onnxruntime backend runs on the CPU only")
        return self

    def eval(self) -> "OnnxNetwork":
        return self

    def set_spike_mode(self, enabled: bool) -> "OnnxNetwork":
        if enabled:
            raise OnnxError("the ONNX export runs integer mode only (spike mode exists for the energy estimate)")
        return self

    def __call__(self, template1: torch.Tensor, template2: torch.Tensor, search: torch.Tensor) -> _Output:
        feeds = {k: np.ascontiguousarray(v.detach().cpu().numpy(), dtype=np.float32)
                 for k, v in zip(INPUTS, (template1, template2, search))}
        score, size, offset = self.session.run(list(OUTPUTS), feeds)
        return _Output(torch.from_numpy(score), torch.from_numpy(size), torch.from_numpy(offset))


def cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "statrack" / "onnx"


def weights_key(model: STATrack) -> str:
    """sha256 of the config and every tensor of the state dict (BatchNorm statistics included)."""
    digest = hashlib.sha256(json.dumps(model.config.to_dict(), sort_keys=True).encode())
    for name, tensor in sorted(model.state_dict().items()):
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    import onnx

    # and what shapes the graph: exporter, opset, onnx version, this module's export recipe
    digest.update(f"{torch.__version__}|{OPSET}|{onnx.__version__}|{EXPORT_RECIPE}".encode())
    return digest.hexdigest()[:32]


def quantize_int8(source: str | Path, target: str | Path) -> Path:
    """onnxruntime dynamic quantisation: int8 weights (per channel), activations quantised to uint8
    per tensor at run time. Spike counts k/T are not all on that grid, so this path is measured,
    not assumed exact."""
    import onnx
    from onnxruntime.quantization import QuantType, quantize_dynamic

    try:
        quantize_dynamic(str(source), str(target), per_channel=True, weight_type=QuantType.QInt8)
    except Exception as exc:  # the quantiser raises many types
        raise OnnxError(f"int8 quantisation of {source} failed: {type(exc).__name__}: {exc}") from None
    proto = onnx.load(str(target))  # carry the statrack metadata over
    del proto.metadata_props[:]
    proto.metadata_props.extend(onnx.load(str(source)).metadata_props)
    onnx.save(proto, str(target))
    return Path(target)


def onnx_network_for(model: STATrack, int8: bool = False) -> OnnxNetwork:
    """The onnxruntime network of `model` (the runtime's `backend: onnxruntime` with torch weights),
    exported once per set of weights into the user's cache; `statrack export` writes one explicitly."""
    path = cache_dir() / f"{model.config.name}-{weights_key(model)}.onnx"
    if int8:
        quantized = path.with_name(path.stem + "-int8.onnx")
        if not quantized.is_file():
            source = onnx_network_for(model).path
            tmp = quantized.with_suffix(f".{os.getpid()}.tmp")
            try:
                quantize_int8(source, tmp)
                os.replace(tmp, quantized)
            finally:
                tmp.unlink(missing_ok=True)
        return OnnxNetwork(quantized)
    if not path.is_file():
        log.info("exporting %s to ONNX for onnxruntime (cached at %s)", model.config.name, path)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        try:
            export_onnx(model, tmp, verify=False)
            os.replace(tmp, path)  # atomic: a concurrent run never sees half a file
        except OSError as exc:
            raise OnnxError(f"cannot write the ONNX cache {path}: {exc}") from None
        finally:
            tmp.unlink(missing_ok=True)
    return OnnxNetwork(path)
