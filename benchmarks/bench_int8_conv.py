"""One spike-fed conv on the int8 path against fp32, side by side: speed ratio and exactness.

    python benchmarks/bench_int8_conv.py [--repeats 30]

Each shape is a conv of the full STATrack at 128/256 inputs (canvas 256 x 384). Weights are on
the int8 power-of-two grid (tracker/grid.py), inputs are spike counts 0..4; the fp32 conv sees
counts / 4 as the reference does. Figures are medians; the int8 output must equal the fp32 one
bit for bit (max |diff| 0).

The second table times the whole layer the int8 path fuses, conv -> BatchNorm -> neuron (the
next layer's spike counts): fp32 as the reference runs it, the int8 conv followed by ATen's
BatchNorm and the neuron, and the count-writing int8 conv (tracker/spike_thresholds.py). Its
counts must equal the reference's exactly (mismatches 0).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tracker.grid import snap_to_grid_  # noqa: E402
from tracker.int8 import Int8Conv, Int8ConvBnCounts, batch_norm, spike_counts  # noqa: E402
from tracker.spiking import quantize_spikes  # noqa: E402

# (name, in channels, out channels, kernel, stride, groups, input height, input width)
SHAPES = [  # statrack: widths 48/96/192/240, stem 24
    ("stage1 SepConv pw 1x1", 24, 48, 1, 1, 1, 128, 192),
    ("stage1 SepConv dw 7x7", 48, 48, 7, 1, 48, 128, 192),
    ("stage1 ConvBlock 3x3 C->4C", 24, 96, 3, 1, 1, 128, 192),
    ("stage2 ConvBlock 3x3 4C->C", 384, 96, 3, 1, 1, 32, 48),
    ("stage3 attention v 1x1", 192, 768, 1, 1, 1, 16, 24),
    ("head 3x3", 240, 256, 3, 1, 1, 16, 16),
]


def median_ms(fn, repeats: int) -> float:
    for _ in range(3):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return float(np.median(times))


def grid_conv(cin: int, cout: int, k: int, stride: int, groups: int) -> torch.nn.Conv2d:
    """A spike-fed conv of this shape with its weights on the int8 grid."""
    conv = torch.nn.Conv2d(cin, cout, k, stride=stride, padding=k // 2, groups=groups, bias=False)
    conv.spike_input = True
    snap_to_grid_(torch.nn.Sequential(conv), 4)
    return conv


def spike_inputs(cin: int, h: int, w: int, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Random counts 0..4 as the reference sees them (counts / 4) and as the int8 path does
    (uint8, channels-last)."""
    counts = torch.randint(0, 5, (1, cin, h, w), generator=gen)
    return counts.float() / 4, counts.to(torch.uint8).contiguous(memory_format=torch.channels_last)


def conv_table(gen: torch.Generator, repeats: int) -> None:
    print(f"{'conv':26s} {'fp32 ms':>9s} {'int8 ms':>9s} {'ratio':>7s}  max|diff|")
    ratios = []
    for name, cin, cout, k, stride, groups, h, w in SHAPES:
        conv = grid_conv(cin, cout, k, stride, groups)
        spikes, counts_u8 = spike_inputs(cin, h, w, gen)
        fast = Int8Conv(conv, 4, [1, cin, h, w])
        with torch.inference_mode():
            diff = float((fast(counts_u8) - conv(spikes)).abs().max())
            fp32 = median_ms(lambda: conv(spikes), repeats)
            int8 = median_ms(lambda: fast(counts_u8), repeats)
        ratios.append(fp32 / int8)
        print(f"{name:26s} {fp32:9.3f} {int8:9.3f} {fp32 / int8:6.1f}x  {diff:.1e}")
    print(f"median speed ratio int8 / fp32: {np.median(ratios):.1f}x ({torch.get_num_threads()} threads)")


def layer_table(gen: torch.Generator, repeats: int) -> None:
    print(f"{'conv -> BN -> neuron':26s} {'fp32 ms':>9s} {'int8+BN ms':>11s} {'fused ms':>9s} "
          f"{'x fp32':>7s} {'x int8+BN':>9s}  mismatches")
    fused_ratios = []
    for name, cin, cout, k, stride, groups, h, w in SHAPES:
        conv = grid_conv(cin, cout, k, stride, groups)
        bn = firing_batchnorm(conv, gen)
        spikes, counts_u8 = spike_inputs(cin, h, w, gen)
        unfused = Int8Conv(conv, 4, [1, cin, h, w])
        fused = Int8ConvBnCounts(conv, bn, 4, [1, cin, h, w])
        with torch.inference_mode():
            reference = lambda: quantize_spikes(bn(conv(spikes)), 4)  # noqa: E731
            separate = lambda: spike_counts(batch_norm(unfused(counts_u8), bn), 4)  # noqa: E731
            mismatches = int((fused(counts_u8).float() != torch.round(reference() * 4)).sum())
            times = [median_ms(fn, repeats) for fn in (reference, separate, lambda: fused(counts_u8))]
        fused_ratios.append(times[1] / times[2])
        print(f"{name:26s} {times[0]:9.3f} {times[1]:11.3f} {times[2]:9.3f} {times[0] / times[2]:6.1f}x "
              f"{times[1] / times[2]:8.1f}x  {mismatches}{'' if fused.fused else ' (unfused)'}")
    print(f"median speed ratio count-writing / int8 conv + BN + neuron: {np.median(fused_ratios):.1f}x")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args(argv)
    gen = torch.Generator().manual_seed(0)
    conv_table(gen, args.repeats)
    print()
    layer_table(gen, args.repeats)
    return 0


def firing_batchnorm(conv: torch.nn.Conv2d, gen: torch.Generator) -> torch.nn.BatchNorm2d:
    """A BatchNorm whose statistics match the conv's output, so that the neuron after it fires
    at all four counts (a default BatchNorm would leave most counts 0 or 4)."""
    with torch.inference_mode():
        sample = conv(torch.randint(0, 5, (1, conv.in_channels, 24, 24), generator=gen).float() / 4)
    bn = torch.nn.BatchNorm2d(conv.out_channels).eval()
    with torch.no_grad():
        bn.running_mean.copy_(sample.mean((0, 2, 3)))
        bn.running_var.copy_(sample.var((0, 2, 3)) + 1e-3)
        bn.weight.copy_(torch.rand(conv.out_channels, generator=gen) + 0.5)
        bn.bias.copy_(torch.rand(conv.out_channels, generator=gen) * 2 + 0.5)
    return bn


if __name__ == "__main__":
    raise SystemExit(main())
