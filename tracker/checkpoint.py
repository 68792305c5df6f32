"""Checkpoints: one file with the weights, the `ModelConfig` and metadata.

The file alone rebuilds the network: it holds the whole config beside the weights, and loading
needs no code outside tracker/. Writes go to a temporary file that is renamed into place, so
an interrupted save never leaves a half-written checkpoint. Loading uses
`torch.load(weights_only=True)`: a checkpoint cannot run code.
"""

from __future__ import annotations

import datetime as _dt
import os
import tempfile
from pathlib import Path
from typing import Any, Mapping

import torch

from .config import ConfigError, ModelConfig
from .errors import StatrackError
from .model import STATrack

FORMAT = "statrack-checkpoint"
VERSION = 1


class CheckpointError(StatrackError, RuntimeError):
    """A checkpoint that is missing, corrupt, foreign or does not match its config."""


def save_checkpoint(path: str | Path, model: STATrack, metadata: Mapping[str, Any] | None = None,
                    extra: Mapping[str, Any] | None = None) -> Path:
    """Write atomically. `extra` (e.g. optimizer state for resuming training) is stored under
    'training' and ignored by `load_checkpoint`, so one file serves both the runtime and resume."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {"saved_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "name": model.config.name}
    meta.update(dict(metadata or {}))
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "config": model.config.to_dict(),
        "metadata": meta,
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
    }
    if extra is not None:
        payload["training"] = dict(extra)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        torch.save(payload, tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def read_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """The raw payload, checked for format and version; raises CheckpointError with the reason."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises many types for truncated/corrupt/foreign files
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
        why = f"{type(exc).__name__}: {lines[-1]}" if lines else type(exc).__name__  # torch's last line says what
        raise CheckpointError(f"{path} is not a readable checkpoint (corrupt, truncated, or not a STATrack "
                              f"checkpoint; {why})") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a STATrack checkpoint (no '{FORMAT}' format marker)")
    version = payload.get("version")
    if isinstance(version, int) and version > VERSION:
        raise CheckpointError(f"{path} was written by a newer statrack (checkpoint version {version}; this one "
                              f"reads version {VERSION}): upgrade statrack to use it")
    if version != VERSION:
        raise CheckpointError(f"{path} has checkpoint version {version}, this code reads {VERSION}")
    for key in ("config", "state_dict", "metadata"):
        if key not in payload:
            raise CheckpointError(f"{path} lacks the '{key}' entry")
    return payload


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu",
                    expect: ModelConfig | str | None = None) -> tuple[STATrack, dict[str, Any]]:
    """Rebuild the model from the file. `expect` (a config or a variant name) must match if given."""
    payload = read_checkpoint(path, map_location)
    try:
        config = ModelConfig.from_dict(payload["config"])
    except ConfigError as exc:
        raise CheckpointError(f"{path}: invalid model config: {exc}") from None
    if expect is not None:
        expected_name = expect if isinstance(expect, str) else expect.name
        if isinstance(expect, ModelConfig) and expect != config:
            diff = {k: (v, config.to_dict()[k]) for k, v in expect.to_dict().items() if config.to_dict()[k] != v}
            raise CheckpointError(f"{path}: config differs from the expected one (expected, found): {diff}")
        if isinstance(expect, str) and config.name != expected_name:
            raise CheckpointError(f"{path} holds model '{config.name}', expected '{expected_name}'")
    model = STATrack(config)
    state = payload["state_dict"]
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    if missing or unexpected:
        raise CheckpointError(f"{path}: weights do not match config '{config.name}': "
                              f"{len(missing)} missing (e.g. {missing[:3]}), {len(unexpected)} unexpected "
                              f"(e.g. {unexpected[:3]})")
    bad = [(k, tuple(state[k].shape), tuple(own[k].shape)) for k in own if tuple(state[k].shape) != tuple(own[k].shape)]
    if bad:
        raise CheckpointError(f"{path}: {len(bad)} tensors have the wrong shape (name, file, model): {bad[:3]}")
    nonfinite = [k for k, v in state.items() if v.is_floating_point() and not torch.isfinite(v).all()]
    if nonfinite:
        raise CheckpointError(f"{path}: non-finite values in {nonfinite[:3]}")
    model.load_state_dict(state)
    return model.to(map_location).eval(), dict(payload["metadata"])
