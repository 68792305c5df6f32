"""Random Patchwork Module (RPM, SpikeFET): two templates and a search crop on one canvas.

The canvas is built in pixel space so that one conv backbone runs on all three crops; the
placement is randomised in training so the network cannot learn a positional bias from
zero padding (what SpikeFET calls "translation-invariance degradation"). Placements, with
u = template side (search side = 2u):

    0: left/right canvas 2u x 3u, search left,  templates stacked on the right
    1: left/right canvas 2u x 3u, search right, templates stacked on the left
    2: top/bottom canvas 3u x 2u, search top,   templates side by side below
    3: top/bottom canvas 3u x 2u, search bottom, templates side by side above

The same region table serves pixels (u = template px) and stride-16 features (u = template px / 16).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

Region = tuple[int, int, int, int]  # row0, col0, height, width

LEFT_RIGHT = (0, 1)
TOP_BOTTOM = (2, 3)


def regions(placement: int, u: int) -> dict[str, Region]:
    """Where search ('x'), template 1 ('z0') and template 2 ('z1') sit for a placement."""
    s = 2 * u
    table: dict[int, dict[str, Region]] = {
        0: {"x": (0, 0, s, s), "z0": (0, s, u, u), "z1": (u, s, u, u)},
        1: {"x": (0, u, s, s), "z0": (0, 0, u, u), "z1": (u, 0, u, u)},
        2: {"x": (0, 0, s, s), "z0": (s, 0, u, u), "z1": (s, u, u, u)},
        3: {"x": (u, 0, s, s), "z0": (0, 0, u, u), "z1": (0, u, u, u)},
    }
    try:
        return table[int(placement)]
    except KeyError:
        raise ValueError(f"RPM placement must be 0..3, got {placement}") from None


def canvas_shape(placement: int, u: int) -> tuple[int, int]:
    return (2 * u, 3 * u) if int(placement) in LEFT_RIGHT else (3 * u, 2 * u)


def _check_orientation(placements: Tensor) -> int:
    values = placements.tolist()
    orientation = {p in LEFT_RIGHT for p in values}
    if len(orientation) != 1:
        raise ValueError(f"all placements of a batch must share one orientation, got {values}")
    return int(values[0])


def _slices(region: Region) -> tuple[slice, slice]:
    r0, c0, h, w = region
    return slice(r0, r0 + h), slice(c0, c0 + w)


def compose(z0: Tensor, z1: Tensor, x: Tensor, placements: Tensor) -> Tensor:
    """[B,C,u,u] x2 and [B,C,2u,2u] -> canvas [B,C,2u,3u] or [B,C,3u,2u], fully covered."""
    u = z0.shape[-1]
    if z1.shape != z0.shape or x.shape[-2:] != (2 * u, 2 * u) or x.shape[:2] != z0.shape[:2]:
        raise ValueError(f"RPM needs templates [B,C,u,u] and search [B,C,2u,2u]; got {tuple(z0.shape)}, "
                         f"{tuple(z1.shape)}, {tuple(x.shape)}")
    first = _check_orientation(placements)
    height, width = canvas_shape(first, u)
    canvas = x.new_zeros(x.shape[0], x.shape[1], height, width)
    for placement in placements.unique().tolist():
        idx = (placements == placement).nonzero(as_tuple=True)[0]
        for name, crop in (("x", x), ("z0", z0), ("z1", z1)):
            rows, cols = _slices(regions(placement, u)[name])
            canvas[idx, :, rows, cols] = crop[idx]
    return canvas


def split(feat: Tensor, placements: Tensor, u: int) -> tuple[Tensor, Tensor, Tensor]:
    """Stride-16 canvas features -> (search [B,C,2u,2u], template1 [B,C,u,u], template2 [B,C,u,u])."""
    _check_orientation(placements)
    b, c = feat.shape[:2]
    outs = [feat.new_empty(b, c, 2 * u, 2 * u), feat.new_empty(b, c, u, u), feat.new_empty(b, c, u, u)]
    for placement in placements.unique().tolist():
        idx = (placements == placement).nonzero(as_tuple=True)[0]
        for out, name in zip(outs, ("x", "z0", "z1")):
            rows, cols = _slices(regions(placement, u)[name])
            out[idx] = feat[idx][:, :, rows, cols]
    return outs[0], outs[1], outs[2]


class RPMEncoding(nn.Module):
    """Learnable position encodings (search grid, and one template grid shared by both templates)
    and type encodings (0 = search, 1 = template 1, 2 = template 2), added at stride 16 onto the
    real-valued output of downsample3."""

    def __init__(self, dim: int, template_feat: int, num_types: int = 3) -> None:
        super().__init__()
        self.template_feat = template_feat
        self.pos_embed_x = nn.Parameter(torch.zeros(1, dim, 2 * template_feat, 2 * template_feat))
        self.pos_embed_z = nn.Parameter(torch.zeros(1, dim, template_feat, template_feat))
        self.type_embed = nn.Embedding(num_types, dim)
        nn.init.trunc_normal_(self.pos_embed_x, std=0.02)
        nn.init.trunc_normal_(self.pos_embed_z, std=0.02)
        nn.init.trunc_normal_(self.type_embed.weight, std=0.02)

    def forward(self, feat: Tensor, placements: Tensor) -> Tensor:
        u = self.template_feat
        _check_orientation(placements)
        enc = torch.zeros_like(feat)
        types = self.type_embed.weight[:3, :, None, None]
        for placement in placements.unique().tolist():
            idx = (placements == placement).nonzero(as_tuple=True)[0]
            reg = regions(placement, u)
            for type_id, (name, pos) in enumerate((("x", self.pos_embed_x), ("z0", self.pos_embed_z),
                                                   ("z1", self.pos_embed_z))):
                rows, cols = _slices(reg[name])
                enc[idx, :, rows, cols] = (pos + types[type_id]).to(feat.dtype)
        return feat + enc
