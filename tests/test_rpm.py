"""RPM: composition, encodings at each crop's place, and the split back."""

import pytest
import torch

from tracker import rpm
from tracker.config import get_config
from tracker.model import STATrack


def _crops(u: int, batch: int = 2):
    z0 = torch.full((batch, 3, u, u), 1.0)
    z1 = torch.full((batch, 3, u, u), 2.0)
    x = torch.full((batch, 3, 2 * u, 2 * u), 3.0)
    return z0, z1, x


@pytest.mark.parametrize("placement", [0, 1, 2, 3])
def test_compose_covers_canvas_and_split_recovers_each_crop(placement):
    u = 8
    z0, z1, x = _crops(u)
    placements = torch.full((2,), placement)
    canvas = rpm.compose(z0, z1, x, placements)
    assert canvas.shape[-2:] == rpm.canvas_shape(placement, u)
    assert bool((canvas != 0).all()), "the canvas must end fully covered"
    xs, a, b = rpm.split(canvas, placements, u)
    assert torch.equal(xs, x) and torch.equal(a, z0) and torch.equal(b, z1)


def test_published_layout_table():
    # SpikeFET's `batch_combine_img`: placement 0 puts the search in cols 0-255 and the templates
    # at cols 256-383.
    assert rpm.regions(0, 128) == {"x": (0, 0, 256, 256), "z0": (0, 256, 128, 128), "z1": (128, 256, 128, 128)}
    assert rpm.regions(3, 128)["x"] == (128, 0, 256, 256)


def test_mixed_sides_in_one_batch_and_mixed_orientations_rejected():
    u = 4
    z0, z1, x = _crops(u)
    canvas = rpm.compose(z0, z1, x, torch.tensor([0, 1]))
    assert torch.equal(canvas[0, :, :, :2 * u], x[0]) and torch.equal(canvas[1, :, :, u:], x[1])
    with pytest.raises(ValueError, match="one orientation"):
        rpm.compose(z0, z1, x, torch.tensor([0, 2]))


def test_encodings_land_on_their_crops():
    enc = rpm.RPMEncoding(dim=4, template_feat=2)
    feat = torch.zeros(1, 4, 4, 6)
    out = enc(feat, torch.tensor([0]))
    x_part, z0_part, z1_part = rpm.split(out, torch.tensor([0]), 2)
    types = enc.type_embed.weight[:, :, None, None]
    assert torch.allclose(x_part[0], enc.pos_embed_x[0] + types[0])
    assert torch.allclose(z0_part[0], enc.pos_embed_z[0] + types[1])
    assert torch.allclose(z1_part[0], enc.pos_embed_z[0] + types[2])  # one template grid, shared


def test_training_draws_placements_and_eval_is_fixed():
    model = STATrack(get_config("statrack_tiny"))
    torch.manual_seed(0)
    drawn = torch.stack([model.train().draw_placements(8) for _ in range(20)])
    assert set(drawn.unique().tolist()) == {0, 1, 2, 3}
    for row in drawn:  # one orientation per batch
        assert len({int(p) in rpm.LEFT_RIGHT for p in row}) == 1
    assert model.eval().fixed_placements(3).tolist() == [0, 0, 0]
