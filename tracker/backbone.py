"""E-SpikeFormer (SDT-V3 "Model_Base"), the spiking backbone of STATrack.

Zhou et al., "Scaling Spike-driven Transformer with Efficient Spike Firing Approximation
Training" (E-SpikeFormer / SDT-V3). Architecture as in its public code (BICLab's
Spike-Driven-Transformer-V3, `Model_Base/models.py`): pre-activation blocks
(MultiSpike -> conv -> BN, residual add after BN), conv blocks at strides 2-8, spike-driven
linear-attention transformer blocks at stride 16, final stride 16.

Shapes use B = batch, C = channels, H x W = map size, N = H*W tokens.
"""

from __future__ import annotations

from torch import Tensor, nn

from .spiking import MultiSpike, SpikeConsumer, SpikeConv, fold_steps, unfold_spikes


class DownSampling(nn.Module):
    """[MultiSpike] -> Conv(k, s, bias) -> BN. The first layer sees RGB pixels and has no neuron."""

    def __init__(self, in_ch: int, out_ch: int, kernel: int, stride: int, padding: int,
                 first_layer: bool = False, levels: int = 4) -> None:
        super().__init__()
        if first_layer:
            self.conv: nn.Module = nn.Conv2d(in_ch, out_ch, kernel, stride=stride, padding=padding, bias=True)
        else:
            self.conv = SpikeConv(in_ch, out_ch, kernel, stride=stride, padding=padding, bias=True, levels=levels)
        self.bn = nn.BatchNorm2d(out_ch)

    def forward(self, x: Tensor) -> Tensor:
        return self.bn(self.conv(x))


class SepConv(nn.Module):
    """Inverted separable conv: pw (C -> 2C), depthwise k x k, pw (2C -> C), each spike-fed with BN."""

    def __init__(self, dim: int, kernel: int, levels: int = 4) -> None:
        super().__init__()
        mid = 2 * dim
        self.pw1 = SpikeConv(dim, mid, 1, levels=levels)
        self.bn1 = nn.BatchNorm2d(mid)
        self.dw = SpikeConv(mid, mid, kernel, padding=kernel // 2, groups=mid, levels=levels)
        self.bn2 = nn.BatchNorm2d(mid)
        self.pw2 = SpikeConv(mid, dim, 1, levels=levels)
        self.bn3 = nn.BatchNorm2d(dim)

    def forward(self, x: Tensor) -> Tensor:
        x = self.bn1(self.pw1(x))
        x = self.bn2(self.dw(x))
        return self.bn3(self.pw2(x))


class ConvBlock(nn.Module):
    """Conv-based SNN block: x += SepConv_k7(x); x += BN(Conv3x3(4C -> C)(spike(BN(Conv3x3(C -> 4C)(spike(x))))))."""

    def __init__(self, dim: int, mlp_ratio: int = 4, levels: int = 4) -> None:
        super().__init__()
        hidden = mlp_ratio * dim
        self.sep = SepConv(dim, kernel=7, levels=levels)
        self.conv1 = SpikeConv(dim, hidden, 3, padding=1, levels=levels)
        self.bn1 = nn.BatchNorm2d(hidden)
        self.conv2 = SpikeConv(hidden, dim, 3, padding=1, levels=levels)
        self.bn2 = nn.BatchNorm2d(dim)

    def forward(self, x: Tensor) -> Tensor:
        x = x + self.sep(x)
        return x + self.bn2(self.conv2(self.bn1(self.conv1(x))))


class SpikeLinearAttention(SpikeConsumer):
    """Spike-driven linear self-attention (SDT-V3 `MS_Attention_linear`), no softmax.

    Q, K: [B, heads, N, C/heads]; V is expanded 4x: [B, heads, N, 4C/heads].
    Out = Q·(Kᵀ·V) · 2/sqrt(C/heads), which equals (Q·Kᵀ)·V without softmax and costs
    O(N·d²) instead of O(N²·d) (our choice: SDT-V3's code takes Q·Kᵀ first). In spike mode
    the left operand of both products is a binary spike step, so each product is a sum of
    selected rows (an accumulate).
    """

    def __init__(self, dim: int, num_heads: int = 8, v_ratio: int = 4, levels: int = 4) -> None:
        super().__init__()
        self.dim, self.num_heads, self.levels = dim, num_heads, levels
        self.scale = 2.0 * (dim // num_heads) ** -0.5
        self.head_spike = MultiSpike(levels)
        self.q_conv = nn.Conv2d(dim, dim, 1, bias=False)
        self.k_conv = nn.Conv2d(dim, dim, 1, bias=False)
        self.v_conv = nn.Conv2d(dim, v_ratio * dim, 1, bias=False)
        for conv in (self.q_conv, self.k_conv, self.v_conv):
            conv.spike_input = True
        self.q_bn = nn.BatchNorm2d(dim)
        self.k_bn = nn.BatchNorm2d(dim)
        self.v_bn = nn.BatchNorm2d(v_ratio * dim)
        self.q_spike = MultiSpike(levels)
        self.k_spike = MultiSpike(levels)
        self.v_spike = MultiSpike(levels)
        self.attn_spike = MultiSpike(levels)
        self.proj_conv = nn.Conv2d(v_ratio * dim, dim, 1, bias=False)
        self.proj_conv.spike_input = True
        self.proj_bn = nn.BatchNorm2d(dim)

    def _heads(self, t: Tensor) -> Tensor:
        """[B, C', H, W] -> [B, heads, N, C'/heads]."""
        b, c, h, w = t.shape
        return t.reshape(b, self.num_heads, c // self.num_heads, h * w).transpose(-1, -2)

    def forward(self, x: Tensor) -> Tensor:
        b, _, h, w = x.shape
        s = self.head_spike(x)
        if self.unfold:
            steps = unfold_spikes(s, self.levels)
            q_pre = fold_steps(self.q_conv(steps), self.levels)
            k_pre = fold_steps(self.k_conv(steps), self.levels)
            v_pre = fold_steps(self.v_conv(steps), self.levels)
        else:
            q_pre, k_pre, v_pre = self.q_conv(s), self.k_conv(s), self.v_conv(s)
        q = self._heads(self.q_spike(self.q_bn(q_pre)))
        k = self._heads(self.k_spike(self.k_bn(k_pre)))
        v = self._heads(self.v_spike(self.v_bn(v_pre)))
        if self.unfold:
            levels = self.levels
            k_steps = unfold_spikes(k, levels).unflatten(0, (levels, b))  # [T, B, h, N, d] binary
            q_steps = unfold_spikes(q, levels).unflatten(0, (levels, b))
            kv = (k_steps.transpose(-1, -2) @ v.unsqueeze(0)).mean(0)  # [B, h, d, 4d]
            out = (q_steps @ kv.unsqueeze(0)).mean(0)
        else:
            out = q @ (k.transpose(-1, -2) @ v)
        out = (out * self.scale).transpose(-1, -2).reshape(b, -1, h, w)  # [B, 4C, H, W]
        return self.proj_bn(self.spike_layer(self.proj_conv, self.attn_spike(out), self.levels))


class SpikeMLP(nn.Module):
    """Token MLP with 1-D convs (bias) and BatchNorm1d: C -> 4C -> C."""

    def __init__(self, dim: int, ratio: int = 4, levels: int = 4) -> None:
        super().__init__()
        hidden = ratio * dim
        self.fc1 = SpikeConv(dim, hidden, 1, bias=True, levels=levels, dims=1)
        self.bn1 = nn.BatchNorm1d(hidden)
        self.fc2 = SpikeConv(hidden, dim, 1, bias=True, levels=levels, dims=1)
        self.bn2 = nn.BatchNorm1d(dim)

    def forward(self, x: Tensor) -> Tensor:
        b, c, h, w = x.shape
        t = self.bn2(self.fc2(self.bn1(self.fc1(x.flatten(2)))))
        return t.reshape(b, c, h, w)


class TransformerBlock(nn.Module):
    """Transformer-based SNN block: SepConv k3, spike-driven attention, MLP, each residual.

    `drop_path` of the original is built but never applied in its forward, so it is left out.
    """

    def __init__(self, dim: int, num_heads: int = 8, levels: int = 4) -> None:
        super().__init__()
        self.sep = SepConv(dim, kernel=3, levels=levels)
        self.attn = SpikeLinearAttention(dim, num_heads, levels=levels)
        self.mlp = SpikeMLP(dim, levels=levels)

    def forward(self, x: Tensor) -> Tensor:
        x = x + self.sep(x)
        x = x + self.attn(x)
        return x + self.mlp(x)


class ESpikeFormer(nn.Module):
    """E-SpikeFormer without classifier, split at stride 16 so the RPM encodings fit between.

    forward_conv_stages:   [B, 3, H, W] -> [B, e2, H/16, W/16] (stages 1-2 + downsample3)
    forward_transformer_stages: [B, e2, h, w] -> [B, e3, h, w] (block3 x6, downsample4, block4 x2)
    """

    def __init__(self, embed_dims: tuple[int, int, int, int], num_heads: int = 8, levels: int = 4) -> None:
        super().__init__()
        e0, e1, e2, e3 = embed_dims
        self.embed_dims = tuple(embed_dims)
        self.downsample1_1 = DownSampling(3, e0 // 2, 7, 2, 3, first_layer=True, levels=levels)
        self.ConvBlock1_1 = nn.Sequential(ConvBlock(e0 // 2, levels=levels))
        self.downsample1_2 = DownSampling(e0 // 2, e0, 3, 2, 1, levels=levels)
        self.ConvBlock1_2 = nn.Sequential(ConvBlock(e0, levels=levels))
        self.downsample2 = DownSampling(e0, e1, 3, 2, 1, levels=levels)
        self.ConvBlock2_1 = nn.Sequential(ConvBlock(e1, levels=levels))
        self.ConvBlock2_2 = nn.Sequential(ConvBlock(e1, levels=levels))
        self.downsample3 = DownSampling(e1, e2, 3, 2, 1, levels=levels)
        self.block3 = nn.Sequential(*[TransformerBlock(e2, num_heads, levels) for _ in range(6)])
        self.downsample4 = DownSampling(e2, e3, 3, 1, 1, levels=levels)
        self.block4 = nn.Sequential(*[TransformerBlock(e3, num_heads, levels) for _ in range(2)])

    def forward_conv_stages(self, img: Tensor) -> Tensor:
        x = self.ConvBlock1_1(self.downsample1_1(img))
        x = self.ConvBlock1_2(self.downsample1_2(x))
        x = self.downsample2(x)
        x = self.ConvBlock2_2(self.ConvBlock2_1(x))
        return self.downsample3(x)

    def forward_transformer_stages(self, feat: Tensor) -> Tensor:
        x = self.block3(feat)
        return self.block4(self.downsample4(x))

    def forward(self, img: Tensor) -> Tensor:
        return self.forward_transformer_stages(self.forward_conv_stages(img))


def count_parameters(module: nn.Module) -> int:
    """Trainable weights plus BN affine terms; BN running statistics are buffers and not counted."""
    return sum(p.numel() for p in module.parameters())

