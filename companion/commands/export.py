"""`statrack export`: the spiking network as ONNX for companion computers (onnxruntime, TensorRT...)."""

from __future__ import annotations

import argparse

from .common import CommandError, emit_json


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="export the network (integer mode) to ONNX",
                       description="Writes the eval-mode network (three crops in; score, size and offset maps out) "
                                   "as ONNX with the model config in its metadata, then runs it in onnxruntime "
                                   "against torch and reports the largest difference. Use the file with "
                                   "`--tracker FILE.onnx` or `--backend onnxruntime`.")
    p.add_argument("--checkpoint", help="trained weights (default: the shipped demo model)")
    p.add_argument("--model", help="a named model with fresh weights instead of a checkpoint (for testing)")
    p.add_argument("--onnx", required=True, help="output .onnx path")
    p.add_argument("--tolerance", type=float, default=1e-3, help="fail if onnxruntime differs from torch by more")
    p.add_argument("--json", action="store_true", help="print the export report as JSON")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from tracker.checkpoint import load_checkpoint
    from tracker.factory import default_checkpoint
    from tracker.model import build_model
    from tracker.onnx_backend import export_onnx

    if args.model and args.checkpoint:
        raise CommandError("give --checkpoint or --model, not both")
    if args.model:
        model, name = build_model(args.model), args.model
    else:
        path = args.checkpoint or default_checkpoint()
        if path is None:
            raise CommandError("no --checkpoint given and no shipped demo model found")
        model, meta = load_checkpoint(path)
        name = str(meta.get("name", model.config.name))
    report = export_onnx(model, args.onnx, name=name)
    if args.json:
        emit_json(report, None, True)
    else:
        print(f"wrote {report['path']} ({report['bytes'] / 1e6:.1f} MB, opset {report['opset']}); onnxruntime vs "
              f"torch max |diff| {report['max_abs_diff']:.2e}")
    if report["max_abs_diff"] > args.tolerance:
        raise CommandError(f"onnxruntime differs from torch by {report['max_abs_diff']:.3g} > {args.tolerance}")
    return 0
