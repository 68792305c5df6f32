"""Grid-aware training: steps see grid weights, the optimizer keeps float weights, the exported
model is on the grid; a fine-tune starts from a checkpoint of the same model config."""

import dataclasses

import pytest
import torch

from tests.test_trainer import tiny_config
from tracker.checkpoint import CheckpointError, load_checkpoint, read_checkpoint, save_checkpoint
from tracker.grid import is_on_grid, snap_weight, spike_fed_convs
from tracker.model import build_model
from training.grid_qat import grid_weights
from training.trainer import Trainer


def test_weights_are_on_the_grid_inside_and_restored_after_with_gradients():
    torch.manual_seed(0)
    model = build_model("statrack_tiny").train()
    conv = spike_fed_convs(model)[3][1]
    latent = conv.weight.detach().clone()
    assert not torch.equal(snap_weight(latent), latent)
    t = model.config.template_size
    crops = [torch.randn(2, 3, s, s) for s in (t, t, 2 * t)]
    with grid_weights(model):
        assert torch.equal(conv.weight, snap_weight(latent))
        out = model(*crops)
        (out.score.sum() + out.size.sum()).backward()
    assert torch.equal(conv.weight, latent), "the float weights are back for the optimizer"
    assert conv.weight.grad is not None and float(conv.weight.grad.abs().sum()) > 0
    with grid_weights(model, enabled=False):
        assert torch.equal(conv.weight, latent)


def test_fine_tune_on_the_grid_exports_a_grid_model(tmp_path):
    torch.manual_seed(0)
    start = build_model("statrack_tiny")
    grandparent = {"path": "stage0.pt", "steps": 3, "commit": "000"}
    save_checkpoint(tmp_path / "start.pt", start, {"steps": 7, "commit": "abc", "seed": 5,
                                                    "train_config": {"seed": 5}, "initialised_from": grandparent})
    cfg = tiny_config(tmp_path / "run", steps=3)
    cfg = dataclasses.replace(cfg, init_from=str(tmp_path / "start.pt"),
                              optim=dataclasses.replace(cfg.optim, weight_grid=True))
    trainer = Trainer(cfg)
    first = spike_fed_convs(trainer.model)[0][1].weight.detach().clone()
    assert torch.equal(first, spike_fed_convs(start)[0][1].weight), "starts from the checkpoint"
    final = trainer.fit()
    model, meta = load_checkpoint(final)
    assert is_on_grid(model, 4)
    assert meta["weight_grid"] is True
    assert meta["initialised_from"]["steps"] == 7 and meta["initialised_from"]["commit"] == "abc"
    # the whole chain of stages, each with its recipe: every stage can be traced and rerun
    assert meta["initialised_from"]["train_config"] == {"seed": 5} and meta["initialised_from"]["seed"] == 5
    assert meta["initialised_from"]["initialised_from"] == grandparent
    resumable = read_checkpoint(tmp_path / "run" / "last.pt")
    latent = build_model("statrack_tiny")
    latent.load_state_dict(resumable["state_dict"])
    assert not is_on_grid(latent, 4), "last.pt keeps the float weights for resuming"


def test_fine_tune_from_another_model_config_is_refused(tmp_path):
    save_checkpoint(tmp_path / "other.pt", build_model("statrack_s"))
    cfg = dataclasses.replace(tiny_config(tmp_path / "run"), init_from=str(tmp_path / "other.pt"))
    with pytest.raises(CheckpointError, match="statrack_s"):
        Trainer(cfg)
