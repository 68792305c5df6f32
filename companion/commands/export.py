"""`statrack export`: the spiking network as ONNX for companion computers (onnxruntime, TensorRT...),
or a checkpoint with its spike-fed conv weights rounded onto the int8 grid (the int8 path's input)."""

from __future__ import annotations

import argparse

from .common import CommandError, emit_json


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="export the network (integer mode) to ONNX, or round it onto the int8 grid",
                       description="--onnx: writes the eval-mode network (three crops in; score, size and offset maps "
                                   "out) as ONNX with the model config in its metadata, then runs it in onnxruntime "
                                   "against torch and reports the largest difference. Use the file with "
                                   "`--tracker FILE.onnx` or `--backend onnxruntime`. --grid: writes a checkpoint "
                                   "whose spike-fed conv weights are rounded onto the per-channel power-of-two int8 "
                                   "grid, which `--path int8` runs bit for bit like the fp32 reference.")
    p.add_argument("--checkpoint", help="trained weights (default: the shipped demo model)")
    p.add_argument("--model", help="a named model with fresh weights instead of a checkpoint (for testing)")
    p.add_argument("--onnx", help="output .onnx path")
    p.add_argument("--grid", help="output checkpoint path for the weights rounded onto the int8 grid")
    p.add_argument("--tolerance", type=float, default=1e-3, help="fail if onnxruntime differs from torch by more")
    p.add_argument("--json", action="store_true", help="print the export report as JSON")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from tracker.checkpoint import load_checkpoint
    from tracker.factory import default_checkpoint
    from tracker.model import build_model

    if args.model and args.checkpoint:
        raise CommandError("give --checkpoint or --model, not both")
    if not args.onnx and not args.grid:
        raise CommandError("give --onnx FILE, --grid FILE or both")
    meta: dict = {}
    if args.model:
        model, name, path = build_model(args.model), args.model, None
    else:
        path = args.checkpoint or default_checkpoint()
        if path is None:
            raise CommandError("no --checkpoint given and no shipped demo model found")
        model, meta = load_checkpoint(path)
        name = str(meta.get("name", model.config.name))
    if args.grid:
        _export_grid(model, meta, path, args.grid, args.json)
    if args.onnx:
        _export_onnx(model, name, args)
    return 0


def _export_grid(model, meta: dict, source, out: str, as_json: bool) -> None:
    import hashlib
    from pathlib import Path

    from tracker.checkpoint import save_checkpoint
    from tracker.grid import snap_to_grid_, spike_fed_convs

    before = {name: conv.weight.detach().clone() for name, conv in spike_fed_convs(model)}
    snap_to_grid_(model, model.config.spike_levels)
    change = max(float((conv.weight.detach() - before[name]).abs().max() / before[name].abs().max().clamp_min(1e-12))
                 for name, conv in spike_fed_convs(model))
    digest = hashlib.sha256(Path(source).read_bytes()).hexdigest() if source else None
    grid_meta = {**meta, "weight_grid": True,
                 "grid_from": {"path": str(source) if source else None, "sha256": digest}}
    save_checkpoint(out, model, grid_meta)
    report = {"path": out, "convs_rounded": len(before), "max_relative_weight_change": change}
    if as_json:
        emit_json(report, None, True)
    else:
        print(f"wrote {out}: {len(before)} spike-fed convs on the int8 grid (largest change "
              f"{100 * change:.2f}% of a channel's largest weight)")


def _export_onnx(model, name: str, args: argparse.Namespace) -> None:
    from tracker.onnx_backend import export_onnx

    report = export_onnx(model, args.onnx, name=name)
    if args.json:
        emit_json(report, None, True)
    else:
        print(f"wrote {report['path']} ({report['bytes'] / 1e6:.1f} MB, opset {report['opset']}); onnxruntime vs "
              f"torch max |diff| {report['max_abs_diff']:.2e}")
    if report["max_abs_diff"] > args.tolerance:
        raise CommandError(f"onnxruntime differs from torch by {report['max_abs_diff']:.3g} > {args.tolerance}")
