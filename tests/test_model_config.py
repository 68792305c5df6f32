"""Named STATrack variants: parameter counts, shapes, and strict configuration."""

import pytest
import torch

from tracker.config import ConfigError, ModelConfig, get_config, named_configs
from tracker.model import build_model


@pytest.mark.parametrize("name,reported,analytic", [("statrack", 12.6e6, 12.67e6), ("statrack_s", 7.4e6, 7.45e6)])
def test_parameter_counts_match_the_paper_and_the_analytic_count(name, reported, analytic):
    params = build_model(name).num_parameters()
    assert abs(params - reported) / reported <= 0.015
    assert abs(params - analytic) / analytic <= 0.001


def test_component_counts_match_the_analytic_breakdown():
    model = build_model("statrack")
    count = lambda m: sum(p.numel() for p in m.parameters())  # noqa: E731
    assert count(model.backbone.downsample1_1) == 3600
    assert count(model.backbone.ConvBlock1_1) == 46608
    assert count(model.backbone.block3[0]) == 821952
    assert abs(count(model.head) - 2.825e6) < 1e3
    assert count(model.encoding) == 192 * (64 + 256) + 3 * 192


@pytest.mark.parametrize("name", ["statrack_tiny", "statrack_demo"])
def test_small_variants_are_the_same_model_with_other_numbers(name):
    model = build_model(name).eval()
    cfg = model.config
    t = cfg.template_size
    with torch.inference_mode():
        out = model(torch.randn(2, 3, t, t), torch.randn(2, 3, t, t), torch.randn(2, 3, 2 * t, 2 * t))
    f = cfg.search_feat
    assert out.score.shape == (2, 1, f, f) and out.size.shape == (2, 2, f, f) and out.offset.shape == (2, 2, f, f)
    assert out.search_tokens.shape == (2, cfg.embed_dims[3], f * f)
    assert out.template1_tokens.shape == (2, cfg.embed_dims[3], cfg.template_feat ** 2)
    assert type(model) is type(build_model("statrack"))
    assert float(out.score.min()) >= 1e-4 and float(out.score.max()) <= 1 - 1e-4


def test_feature_shapes_of_full_model_at_paper_resolution():
    model = build_model("statrack").eval()
    canvas = torch.randn(1, 3, 256, 384)
    with torch.inference_mode():
        feat = model.backbone.forward_conv_stages(canvas)
        assert feat.shape == (1, 192, 16, 24)
        assert model.backbone.forward_transformer_stages(feat).shape == (1, 240, 16, 24)


def test_unknown_name_and_bad_fields_are_rejected_clearly():
    with pytest.raises(ConfigError, match="unknown model 'statrak'"):
        get_config("statrak")
    with pytest.raises(ConfigError, match="twice template_size"):
        get_config("statrack", search_size=300)
    with pytest.raises(ConfigError, match="multiple of 16"):
        get_config("statrack", template_size=100, search_size=200)
    with pytest.raises(ConfigError, match="unknown model config keys: embed_dim"):
        ModelConfig.from_dict({"embed_dim": [1, 2, 3, 4]})
    with pytest.raises(ConfigError, match="divisible by num_heads"):
        ModelConfig(embed_dims=(16, 32, 60, 64))


def test_config_round_trips_through_a_dict():
    for name in named_configs():
        cfg = get_config(name)
        assert ModelConfig.from_dict(cfg.to_dict()) == cfg


def test_yaml_config_files_load_strictly(tmp_path):
    from pathlib import Path

    from tracker.config import load_model_config

    shipped = load_model_config(Path(__file__).parent.parent / "configs/model/statrack_demo.yaml")
    assert shipped == get_config("statrack_demo")
    good = tmp_path / "m.yaml"
    good.write_text("base: statrack_tiny\nhead_channels: [32, 16, 16, 8]\n")
    assert load_model_config(good).head_channels == (32, 16, 16, 8)
    typo = tmp_path / "typo.yaml"
    typo.write_text("model:\n  base: statrack\n  embed_dimz: [1, 2, 3, 4]\n")
    with pytest.raises(ConfigError, match="typo.yaml.*embed_dimz"):
        load_model_config(typo)
    broken = tmp_path / "broken.yaml"
    broken.write_text("model: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_model_config(broken)
