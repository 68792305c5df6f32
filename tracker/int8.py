"""The int8 path: every spike-fed conv of a grid checkpoint (`tracker.grid`) as a oneDNN int8
convolution on uint8 spike counts with int8 weight codes and int32 sums, bit for bit the fp32
reference's results.

Why it is exact: on the grid, the reference's fp32 sum k/T * q * 2^e + bias is an exact
multiple of the unit 2^e / T, and oneDNN's output acc_int32 * (1/T * 2^e) + bias is that same
number (both scales are powers of two). Where a conv's BatchNorm output feeds only the next
neuron (inside SepConv and ConvBlock, attention's Q/K/V, MLP fc1, the head's inner layers), the
conv writes that neuron's uint8 counts itself (`Int8CountConv`, `tracker.spike_thresholds`):
the count is a step function of the integer sum, and a fitted per-channel line reproduces the
reference's thresholds with a margin far above fp32 rounding. Everything else runs exactly as
the reference runs it: the stem conv (RGB input) and the head's last 1x1 convs (BatchNorm
input) stay fp32 on contiguous tensors, the BatchNorms before residual adds stay a separate
`F.batch_norm` (same bits in channels-last and contiguous memory, checked in
tests/test_int8_path.py), the attention products Q·(Kᵀ·V) of spike tensors are exact in fp32
whatever the kernel (multiples of 1/16 and 1/64, far below 2^24 units at these token counts),
and the sigmoids run on contiguous maps like the reference's.

Under torch.compile (the compiled-int8 path) inductor fuses the neuron passes and residual adds,
which are exact float ops, but would replace BatchNorm, sigmoid and the float convs with its own
arithmetic; those run as opaque custom ops (`statrack::*`) that call the same ATen kernels.

Why it is fast: AMX / VNNI int8 units do the convs; on this 2-core Xeon a 3x3 conv of the full
model runs an order of magnitude faster than in fp32 (`benchmarks/bench_int8_conv.py`). The
count-writing convs remove a BatchNorm pass, three neuron passes and an fp32 map per fused
layer. Activations stay in channels-last memory, the layout oneDNN's int8 kernels want.
"""

from __future__ import annotations

import copy
import logging

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .backbone import ConvBlock, DownSampling, SepConv, SpikeLinearAttention, SpikeMLP
from .grid import GridError, grid_codes, is_on_grid, snap_to_grid_, spike_fed_convs
from .head import CenterHead
from .model import STATrack
from .spike_thresholds import CountLine, fit_count_line
from .spiking import SpikeConv

log = logging.getLogger(__name__)

CHANNELS_LAST = torch.channels_last


def int8_available() -> bool:
    """True when this torch build has oneDNN's int8 convolution ops (x86 CPUs with mkldnn)."""
    try:
        return torch.backends.mkldnn.is_available() and hasattr(torch.ops.onednn, "qconv2d_pointwise")
    except (AttributeError, RuntimeError):
        return False


def spike_counts(x: Tensor, levels: int) -> Tensor:
    """The neuron's integer output round(clip(x, 0, T)) (half up, as `MultiSpike`) as uint8 in
    channels-last memory: what the int8 convs read. The reference emits the same count / T.

    floor(clip(x, 0, T) + 0.5) == trunc(clip(x + 0.5, 0, T + 0.5)): the same rounded sum x + 0.5
    on [0, T], and the float -> uint8 cast truncates; one pass fewer than the reference's. The
    cast is a copy_ into a channels-last uint8 tensor: `.to(torch.uint8)` of a channels-last
    tensor measured 2x slower, and copy_ also converts a contiguous input in the same pass."""
    counts = (x + 0.5).clamp_(0.0, levels + 0.5)
    out = torch.empty(counts.shape, dtype=torch.uint8, memory_format=CHANNELS_LAST)
    return out.copy_(counts)


@torch.library.custom_op("statrack::batch_norm_eval", mutates_args=())
def _batch_norm_op(x: Tensor, mean: Tensor, var: Tensor, weight: Tensor, bias: Tensor, eps: float) -> Tensor:
    # channels-last, whatever strides inductor chose: ATen's kernel for other strides rounds differently
    x = x.contiguous(memory_format=CHANNELS_LAST)
    return F.batch_norm(x, mean, var, weight, bias, False, 0.0, eps)


@_batch_norm_op.register_fake
def _(x: Tensor, mean: Tensor, var: Tensor, weight: Tensor, bias: Tensor, eps: float) -> Tensor:
    return torch.empty_like(x, memory_format=CHANNELS_LAST)


@torch.library.custom_op("statrack::sigmoid", mutates_args=())
def _sigmoid_op(x: Tensor) -> Tensor:
    return torch.sigmoid(x)


@_sigmoid_op.register_fake
def _(x: Tensor) -> Tensor:
    return torch.empty_like(x)


@torch.library.custom_op("statrack::conv2d_float", mutates_args=())
def _conv2d_op(x: Tensor, weight: Tensor, bias: Tensor | None, stride: list[int], padding: list[int],
               dilation: list[int], groups: int) -> Tensor:
    return F.conv2d(x, weight, bias, stride, padding, dilation, groups)


@_conv2d_op.register_fake
def _(x: Tensor, weight: Tensor, bias: Tensor | None, stride: list[int], padding: list[int],
      dilation: list[int], groups: int) -> Tensor:
    h = (x.shape[2] + 2 * padding[0] - dilation[0] * (weight.shape[2] - 1) - 1) // stride[0] + 1
    w = (x.shape[3] + 2 * padding[1] - dilation[1] * (weight.shape[3] - 1) - 1) // stride[1] + 1
    return x.new_empty(x.shape[0], weight.shape[0], h, w)


def float_conv(x: Tensor, conv: nn.Conv2d) -> Tensor:
    """`conv` on a real-valued contiguous input as the reference runs it; opaque under
    torch.compile, whose own conv lowering (prepacked weights) sums in another order."""
    if torch.compiler.is_compiling():
        return _conv2d_op(x, conv.weight, conv.bias, list(conv.stride), list(conv.padding),
                          list(conv.dilation), int(conv.groups))
    return conv(x)


def batch_norm(x: Tensor, bn: nn.modules.batchnorm._BatchNorm) -> Tensor:
    """Eval-mode BatchNorm with `bn`'s statistics on any rank (a BatchNorm1d applied to 4-D
    channels-last maps gives the bits the reference's 3-D contiguous call gives).

    Under torch.compile it is an opaque op: inductor would otherwise decompose it into its own
    arithmetic, which differs from ATen's in the last bit and flips spike counts."""
    args = (x, bn.running_mean, bn.running_var, bn.weight, bn.bias)
    if torch.compiler.is_compiling():
        return _batch_norm_op(*args, float(bn.eps))
    return F.batch_norm(*args, False, 0.0, bn.eps)


def sigmoid(x: Tensor) -> Tensor:
    """torch.sigmoid, opaque under torch.compile for the same reason as `batch_norm`."""
    return _sigmoid_op(x) if torch.compiler.is_compiling() else torch.sigmoid(x)


def _pack(codes: Tensor, w_scale: Tensor, x_scale: float, params: tuple, input_shape: list[int] | None) -> Tensor:
    stride, padding, dilation, groups = params
    return torch.ops.onednn.qconv_prepack(codes, w_scale, x_scale, 0, stride, padding, dilation, groups, input_shape)


def _conv_params(conv: nn.Module, codes: Tensor) -> tuple[Tensor, tuple]:
    """(4-D codes, (stride, padding, dilation, groups)): a 1-D conv of kernel 1 runs as 1x1."""
    if codes.dim() == 3:
        if codes.shape[-1] != 1 or conv.stride != (1,) or conv.padding != (0,):
            raise GridError("the int8 path runs 1-D convs of kernel 1 only")
        return codes.unsqueeze(-1), ([1, 1], [0, 0], [1, 1], int(conv.groups))
    return codes, (list(conv.stride), list(conv.padding), list(conv.dilation), int(conv.groups))


class Int8Conv(nn.Module):
    """A grid conv (2-D, or 1-D with kernel 1 run as 1x1) on uint8 spike counts, fp32 out."""

    def __init__(self, conv: nn.Module, levels: int, input_shape: list[int] | None = None) -> None:
        """`input_shape` [B, C, H, W] lets oneDNN pack the weights for the shape it will see
        (measured: a 3x3 conv 3.4x faster than with a shape-agnostic packing)."""
        super().__init__()
        codes, step, _ = grid_codes(conv, levels)
        codes, self.params = _conv_params(conv, codes)
        self.x_scale = 1.0 / levels
        self.register_buffer("w_scale", step.contiguous())
        self.register_buffer("w_zero_point", torch.zeros(step.numel(), dtype=torch.int64))
        bias = conv.bias.detach().float().clone() if conv.bias is not None else None
        self.register_buffer("bias", bias)
        self.register_buffer("packed", _pack(codes, step, self.x_scale, self.params, input_shape))

    def forward(self, counts: Tensor) -> Tensor:
        stride, padding, dilation, groups = self.params
        return torch.ops.onednn.qconv2d_pointwise(
            counts, self.x_scale, 0, self.packed, self.w_scale, self.w_zero_point, self.bias,
            stride, padding, dilation, groups, 1.0, 0, torch.float32, "none", [], "")


class Int8CountConv(nn.Module):
    """conv -> BatchNorm -> neuron in one oneDNN int8 conv that writes the next layer's uint8
    spike counts (`tracker.spike_thresholds`): rne(clip(acc * S + B, 0, T)) with S, B fitted
    to the reference's per-channel thresholds. No fp32 map, BatchNorm or neuron pass.

    Several such layers on the same input (attention's Q, K and V) can be one conv: each
    output channel has its own line, so their codes and lines are simply concatenated."""

    def __init__(self, conv: nn.Module, lines: list[CountLine], levels: int, input_shape: list[int] | None) -> None:
        """`conv` gives stride, padding and groups (shared by every layer merged)."""
        super().__init__()
        self.layers = len(lines)
        codes, self.params = _conv_params(conv, torch.cat([line.codes for line in lines]))
        self.x_scale = 1.0 / levels
        self.clip = [0.0, float(levels)]
        w_scale = (torch.cat([line.slope for line in lines]) * levels).contiguous()  # oneDNN's scale x_scale * w_scale = S
        self.register_buffer("w_scale", w_scale)
        self.register_buffer("w_zero_point", torch.zeros(w_scale.numel(), dtype=torch.int64))
        self.register_buffer("offset", torch.cat([line.offset for line in lines]).contiguous())
        self.register_buffer("packed", _pack(codes, w_scale, self.x_scale, self.params, input_shape))

    def forward(self, counts: Tensor) -> Tensor:
        stride, padding, dilation, groups = self.params
        return torch.ops.onednn.qconv2d_pointwise(
            counts, self.x_scale, 0, self.packed, self.w_scale, self.w_zero_point, self.offset,
            stride, padding, dilation, groups, 1.0, 0, torch.uint8, "hardtanh", self.clip, "")


class Int8ConvBnCounts(nn.Module):
    """uint8 counts -> spike-fed conv -> BatchNorm -> neuron -> uint8 counts: one fused int8 conv
    where a safe line exists (nearly always), else the int8 conv, ATen's BatchNorm and the neuron."""

    def __init__(self, conv: nn.Module, bn: nn.modules.batchnorm._BatchNorm, levels: int,
                 input_shape: list[int] | None) -> None:
        super().__init__()
        self.levels = levels
        line = fit_count_line(conv, bn, levels)
        self.fused = line is not None
        if line is not None:
            self.conv: nn.Module = Int8CountConv(conv, [line], levels, input_shape)
        else:
            log.debug("int8 path: %s runs unfused (no fp32 threshold line with a safe margin)", conv)
            self.conv = Int8Conv(conv, levels, input_shape)
            self.bn = bn

    def forward(self, counts: Tensor) -> Tensor:
        if self.fused:
            return self.conv(counts)
        return spike_counts(batch_norm(self.conv(counts), self.bn), self.levels)


def counts_to_spikes(counts: Tensor, levels: int) -> Tensor:
    """uint8 counts -> the reference neuron's fp32 output count / T, by the same division."""
    return counts.to(torch.float32).div_(levels)


class Int8SpikeConv(nn.Module):
    """`SpikeConv` (neuron -> conv) on the int8 path."""

    def __init__(self, spike_conv: SpikeConv, shapes: dict[nn.Module, list[int]]) -> None:
        super().__init__()
        self.levels = spike_conv.levels
        self.conv = Int8Conv(spike_conv.conv, self.levels, shapes.get(spike_conv.conv))

    def forward(self, x: Tensor) -> Tensor:
        return self.conv(spike_counts(x, self.levels))


class Int8SepConv(nn.Module):
    """`SepConv`: pw1 and the depthwise conv write spike counts directly; pw2 -> bn3 in fp32."""

    def __init__(self, sep: SepConv, shapes: dict[nn.Module, list[int]]) -> None:
        super().__init__()
        self.levels = sep.pw1.levels
        self.pw1 = Int8ConvBnCounts(sep.pw1.conv, sep.bn1, self.levels, shapes.get(sep.pw1.conv))
        self.dw = Int8ConvBnCounts(sep.dw.conv, sep.bn2, self.levels, shapes.get(sep.dw.conv))
        self.pw2 = Int8Conv(sep.pw2.conv, self.levels, shapes.get(sep.pw2.conv))
        self.bn3 = sep.bn3

    def forward(self, x: Tensor) -> Tensor:
        return batch_norm(self.pw2(self.dw(self.pw1(spike_counts(x, self.levels)))), self.bn3)


class Int8ConvBlock(nn.Module):
    """`ConvBlock`: x + SepConv(x), then x + BN(conv2(counts of conv1 -> BN -> neuron))."""

    def __init__(self, block: ConvBlock, shapes: dict[nn.Module, list[int]]) -> None:
        super().__init__()
        self.levels = block.conv1.levels
        self.sep = Int8SepConv(block.sep, shapes)
        self.conv1 = Int8ConvBnCounts(block.conv1.conv, block.bn1, self.levels, shapes.get(block.conv1.conv))
        self.conv2 = Int8Conv(block.conv2.conv, self.levels, shapes.get(block.conv2.conv))
        self.bn2 = block.bn2

    def forward(self, x: Tensor) -> Tensor:
        x = x + self.sep(x)
        return x + batch_norm(self.conv2(self.conv1(spike_counts(x, self.levels))), self.bn2)


class Int8SpikeMLP(nn.Module):
    """`SpikeMLP` as 1x1 int8 convs on the 4-D map (the reference flattens tokens to 1-D); fc1
    writes fc2's spike counts directly."""

    def __init__(self, mlp: SpikeMLP, shapes: dict[nn.Module, list[int]]) -> None:
        super().__init__()
        self.levels = mlp.fc1.levels
        self.fc1 = Int8ConvBnCounts(mlp.fc1.conv, mlp.bn1, self.levels, shapes.get(mlp.fc1.conv))
        self.fc2 = Int8Conv(mlp.fc2.conv, self.levels, shapes.get(mlp.fc2.conv))
        self.bn2 = mlp.bn2

    def forward(self, x: Tensor) -> Tensor:
        return batch_norm(self.fc2(self.fc1(spike_counts(x, self.levels))), self.bn2)


class Int8SpikeLinearAttention(nn.Module):
    """`SpikeLinearAttention` with Q, K and V as one int8 conv that writes their spike counts
    (three when a layer has no safe threshold line), an int8 projection conv, and heads taken
    as views of the channels-last count maps instead of copies."""

    def __init__(self, attn: SpikeLinearAttention, shapes: dict[nn.Module, list[int]]) -> None:
        super().__init__()
        self.levels, self.num_heads, self.scale = attn.levels, attn.num_heads, attn.scale
        pairs = [(attn.q_conv, attn.q_bn), (attn.k_conv, attn.k_bn), (attn.v_conv, attn.v_bn)]
        self.widths = [conv.out_channels for conv, _ in pairs]
        lines = [fit_count_line(conv, bn, self.levels) for conv, bn in pairs]
        if all(line is not None for line in lines):
            self.qkv: nn.ModuleList = nn.ModuleList([Int8CountConv(attn.q_conv, lines, self.levels, shapes.get(attn.q_conv))])
        else:
            self.qkv = nn.ModuleList([Int8ConvBnCounts(conv, bn, self.levels, shapes.get(conv)) for conv, bn in pairs])
        self.proj_conv = Int8Conv(attn.proj_conv, self.levels, shapes.get(attn.proj_conv))
        self.proj_bn = attn.proj_bn

    def _heads(self, counts: Tensor) -> Tensor:
        """[B, C', H, W] channels-last uint8 counts (possibly a channel slice) -> [B, heads, N,
        C'/heads] fp32 spikes."""
        b, c, h, w = counts.shape
        t = counts.permute(0, 2, 3, 1).reshape(b, h * w, self.num_heads, c // self.num_heads).transpose(1, 2)
        return counts_to_spikes(t, self.levels)

    def forward(self, x: Tensor) -> Tensor:
        b, _, h, w = x.shape
        s = spike_counts(x, self.levels)
        if len(self.qkv) == 1:
            maps = torch.split(self.qkv[0](s), self.widths, dim=1)
        else:
            maps = [conv(s) for conv in self.qkv]
        q, k, v = (self._heads(m) for m in maps)
        out = (q @ (k.transpose(-1, -2) @ v)) * self.scale  # [B, heads, N, 4C/heads], exact
        out = out.transpose(1, 2).reshape(b, h, w, -1).permute(0, 3, 1, 2)  # [B, 4C, H, W] channels-last
        return batch_norm(self.proj_conv(spike_counts(out, self.levels)), self.proj_bn)


class AtenBatchNorm(nn.Module):
    """A BatchNorm layer of the blocks the int8 path keeps (SepConv, ConvBlock, DownSampling,
    the head's conv layers), run through `batch_norm` so that torch.compile keeps ATen's bits."""

    def __init__(self, bn: nn.modules.batchnorm._BatchNorm) -> None:
        super().__init__()
        self.bn = bn

    def forward(self, x: Tensor) -> Tensor:
        return batch_norm(x, self.bn)


class Int8HeadBranch(nn.Module):
    """One head branch on the counts of the head's input: its spiking layers but the last
    write the next layer's counts directly, the last gives BatchNorm output in fp32, and the
    final 1x1 conv (real-valued input) runs on contiguous memory as the reference runs it."""

    def __init__(self, branch: nn.Sequential, shapes: dict[nn.Module, list[int]]) -> None:
        super().__init__()
        *spiking, final = list(branch)
        *inner, last = spiking
        self.levels = last[0].levels
        self.inner = nn.Sequential(*(Int8ConvBnCounts(layer[0].conv, layer[1], self.levels, shapes.get(layer[0].conv))
                                     for layer in inner))
        self.last_conv = Int8Conv(last[0].conv, self.levels, shapes.get(last[0].conv))
        self.last_bn = last[1]
        self.final = final

    def forward(self, counts: Tensor) -> Tensor:
        x = batch_norm(self.last_conv(self.inner(counts)), self.last_bn)
        return float_conv(x.contiguous(), self.final)


class Int8CenterHead(nn.Module):
    """`CenterHead.forward` on the int8 path: the head input's spike counts are computed once
    for the three branches, and ATen's sigmoid is kept under torch.compile."""

    def __init__(self, head: CenterHead, shapes: dict[nn.Module, list[int]]) -> None:
        super().__init__()
        self.levels = head.score_branch[0][0].levels
        self.score_branch = Int8HeadBranch(head.score_branch, shapes)
        self.offset_branch = Int8HeadBranch(head.offset_branch, shapes)
        self.size_branch = Int8HeadBranch(head.size_branch, shapes)

    def forward(self, feat: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        counts = spike_counts(feat, self.levels)
        score = sigmoid(self.score_branch(counts)).clamp(1e-4, 1 - 1e-4)
        size = sigmoid(self.size_branch(counts)).clamp(1e-4, 1 - 1e-4)
        return score, size, self.offset_branch(counts)


class Int8Stem(nn.Module):
    """The stem (RGB conv -> BN) run as the reference runs it, its output handed on in
    channels-last memory."""

    def __init__(self, stem: DownSampling) -> None:
        super().__init__()
        self.conv, self.bn = stem.conv, stem.bn

    def forward(self, x: Tensor) -> Tensor:
        return batch_norm(float_conv(x.contiguous(), self.conv), self.bn).contiguous(memory_format=CHANNELS_LAST)


# Reference module -> its int8 stand-in, built from it and the conv input shapes. A block is
# swapped whole (so that its inner layers can write counts) before its parts would be.
_SWAPS: tuple[tuple[type, type], ...] = (
    (CenterHead, Int8CenterHead), (ConvBlock, Int8ConvBlock), (SepConv, Int8SepConv),
    (SpikeLinearAttention, Int8SpikeLinearAttention), (SpikeMLP, Int8SpikeMLP), (SpikeConv, Int8SpikeConv),
)


def _replacement(child: nn.Module, shapes: dict[nn.Module, list[int]]) -> nn.Module | None:
    """The int8 module that stands in for `child`, or None to look inside it."""
    for reference, stand_in in _SWAPS:
        if isinstance(child, reference):
            return stand_in(child, shapes)
    if isinstance(child, DownSampling) and not isinstance(child.conv, SpikeConv):
        return Int8Stem(child)
    if isinstance(child, nn.modules.batchnorm._BatchNorm):
        return AtenBatchNorm(child)
    return None


def prepare_int8(model: STATrack, snap: bool = False) -> STATrack:
    """A copy of `model` (eval mode, integer mode) on the int8 path.

    The model must be on the grid (`statrack export --grid`, or training with
    `optim.weight_grid`); `snap=True` rounds the copy onto it first, which changes the weights
    (for benchmarks on random weights, not to run a trained model). Raises GridError for a model
    off the grid."""
    if not int8_available():
        raise GridError("this torch build has no oneDNN int8 convolution (torch.ops.onednn.qconv2d_pointwise)")
    levels = model.config.spike_levels
    fast = copy.deepcopy(model).eval().set_spike_mode(False)
    if snap:
        snap_to_grid_(fast, levels)
    if not is_on_grid(fast, levels):
        raise GridError("the int8 path needs weights on the int8 grid: round the checkpoint with "
                        "`statrack export --grid`, train with optim.weight_grid, or run the reference path")
    _swap_all(fast, _conv_input_shapes(fast))
    fused = sum(m.layers for m in fast.modules() if isinstance(m, Int8CountConv))
    unfused = sum(not m.fused for m in fast.modules() if isinstance(m, Int8ConvBnCounts))
    log.info("int8 path: %d conv -> BatchNorm -> neuron layers write spike counts directly, %d unfused",
             fused, unfused)
    return fast


def _conv_input_shapes(model: STATrack) -> dict[nn.Module, list[int]]:
    """The input shape (4-D, batch 1) each spike-fed conv has on the int8 path at the model's
    inference sizes. The MLP's 1-D convs run as 1x1 convs on its 4-D input there."""
    shapes: dict[nn.Module, list[int]] = {}

    def conv_hook(module: nn.Module, inputs: tuple[Tensor, ...]) -> None:
        shape = list(inputs[0].shape)
        shapes.setdefault(module, shape + [1] if len(shape) == 3 else shape)

    def mlp_hook(module: SpikeMLP, inputs: tuple[Tensor, ...]) -> None:
        b, c, h, w = inputs[0].shape
        shapes[module.fc1.conv] = [b, c, h, w]
        shapes[module.fc2.conv] = [b, module.fc2.conv.in_channels, h, w]

    handles = [conv.register_forward_pre_hook(conv_hook) for _, conv in spike_fed_convs(model)]
    handles += [m.register_forward_pre_hook(mlp_hook) for m in model.modules() if isinstance(m, SpikeMLP)]
    t = model.config.template_size
    try:
        with torch.inference_mode():
            model(*(torch.zeros(1, 3, s, s) for s in (t, t, 2 * t)))
    finally:
        for handle in handles:
            handle.remove()
    return shapes


def _swap_all(module: nn.Module, shapes: dict[nn.Module, list[int]]) -> None:
    for name, child in list(module._modules.items()):
        replacement = _replacement(child, shapes)
        if replacement is not None:
            module._modules[name] = replacement
        else:
            _swap_all(child, shapes)
