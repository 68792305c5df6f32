"""Checkpoints: one file rebuilds the model; bad files fail with a message naming the problem."""

import pytest
import torch

from tracker.checkpoint import CheckpointError, load_checkpoint, read_checkpoint, save_checkpoint
from tracker.model import build_model
from tracker.runtime import SpikingTracker


def _inputs(model, seed=0):
    gen = torch.Generator().manual_seed(seed)
    t = model.config.template_size
    return tuple(torch.randn(1, 3, s, s, generator=gen) for s in (t, t, 2 * t))


def test_round_trip_rebuilds_identical_model_and_metadata(tmp_path):
    torch.manual_seed(0)
    model = build_model("statrack_tiny").eval()
    path = save_checkpoint(tmp_path / "m.pt", model, {"seed": 7, "steps": 12})
    loaded, meta = load_checkpoint(path)
    assert meta["seed"] == 7 and meta["steps"] == 12 and meta["name"] == "statrack_tiny" and "saved_at" in meta
    assert loaded.config == model.config
    with torch.inference_mode():
        a, b = model(*_inputs(model)), loaded(*_inputs(model))
    assert torch.equal(a.score, b.score) and torch.equal(a.size, b.size)
    assert not list(tmp_path.glob("*.tmp")), "the temporary file must be renamed away"
    assert SpikingTracker.from_checkpoint(path).name == "statrack_tiny"


def test_missing_truncated_and_foreign_files(tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nope.pt")
    good = save_checkpoint(tmp_path / "m.pt", build_model("statrack_tiny"))
    truncated = tmp_path / "cut.pt"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="corrupt, truncated"):
        load_checkpoint(truncated)
    text = tmp_path / "notes.pt"
    text.write_text("hello")
    with pytest.raises(CheckpointError, match="corrupt, truncated") as caught:
        load_checkpoint(text)
    assert "\n" not in str(caught.value), "one line, not torch's page of advice"
    foreign = tmp_path / "foreign.pt"
    torch.save({"model": {"w": torch.zeros(2)}}, foreign)
    with pytest.raises(CheckpointError, match="not a STATrack checkpoint"):
        load_checkpoint(foreign)


def _rewrite(path, out, edit):
    payload = read_checkpoint(path)
    edit(payload)
    torch.save(payload, out)
    return out


def test_config_and_weights_that_do_not_match(tmp_path):
    good = save_checkpoint(tmp_path / "m.pt", build_model("statrack_tiny"))
    wider = _rewrite(good, tmp_path / "wider.pt", lambda p: p["config"].update(embed_dims=[16, 32, 48, 96]))
    with pytest.raises(CheckpointError, match="wrong shape"):
        load_checkpoint(wider)
    typo = _rewrite(good, tmp_path / "typo.pt", lambda p: p["config"].update(embed_dim=[1]))
    with pytest.raises(CheckpointError, match="unknown model config keys: embed_dim"):
        load_checkpoint(typo)
    missing = _rewrite(good, tmp_path / "missing.pt", lambda p: p["state_dict"].pop("head.score_branch.4.bias"))
    with pytest.raises(CheckpointError, match="1 missing"):
        load_checkpoint(missing)
    poisoned = _rewrite(good, tmp_path / "nan.pt", lambda p: p["state_dict"]["head.score_branch.4.bias"].fill_(float("nan")))
    with pytest.raises(CheckpointError, match="non-finite"):
        load_checkpoint(poisoned)
    newer = _rewrite(good, tmp_path / "v9.pt", lambda p: p.update(version=9))
    with pytest.raises(CheckpointError, match="written by a newer statrack .*version 9.*upgrade"):
        load_checkpoint(newer)
    older = _rewrite(good, tmp_path / "v0.pt", lambda p: p.update(version=0))
    with pytest.raises(CheckpointError, match="version 0, this code reads"):
        load_checkpoint(older)
    with pytest.raises(CheckpointError, match="expected 'statrack'"):
        load_checkpoint(good, expect="statrack")
