"""Validation while training: the model tracks held-out generated sequences with the runtime's
default tracker (`RuntimeConfig()`: what `statrack fly` flies and `statrack eval` measures, one
network pass a frame on an exact path) and is scored with the benchmark metrics.

Training loss says how well the network fits crops; it does not say whether the tracker tracks.
A curve of success AUC over steps does, on a 2-hour CPU budget it tells whether a longer
schedule would pay, and `best.pt` keeps the best model without looking at the benchmarks.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import torch

from tracker.config import ConfigError
from tracker.model import STATrack
from tracker.runtime import RuntimeConfig, SpikingTracker

from .config import TrainConfig, ValidationConfig
from .datasets.benchmarks import BenchmarkSequence, rendered_sequences, synthetic_sequences
from .evaluate import first_valid_frame, track_sequence
from .metrics import aggregate, score_sequence

VALIDATION_FIELDS = ["step", "auc", "precision", "norm_precision", "sequences", "seconds"]


@dataclass(frozen=True)
class ValidationResult:
    auc: float
    precision: float
    norm_precision: float
    sequences: int
    seconds: float

    def row(self, step: int) -> dict[str, float | int]:
        return {"step": step, "auc": self.auc, "precision": self.precision, "norm_precision": self.norm_precision,
                "sequences": self.sequences, "seconds": round(self.seconds, 2)}


def check_held_out(cfg: TrainConfig) -> None:
    """Refuse validation seeds that a training dataset of the same kind also generates."""
    v = cfg.validation
    if v.every < 0 or v.count < 1 or v.frames < 2:
        raise ConfigError(f"validation: every must be >= 0, count >= 1 and frames >= 2 "
                          f"(got every={v.every}, count={v.count}, frames={v.frames})")
    lo, hi = v.first_seed, v.first_seed + v.count
    for i, spec in enumerate(cfg.data.datasets):
        if spec.kind == v.kind and spec.first_seed < hi and lo < spec.first_seed + spec.count:
            raise ConfigError(
                f"validation seeds {lo}-{hi - 1} overlap data.datasets.{i} ({spec.kind} seeds "
                f"{spec.first_seed}-{spec.first_seed + spec.count - 1}): validate on sequences the model "
                f"does not train on")


def validation_sequences(v: ValidationConfig) -> list[BenchmarkSequence]:
    seeds = list(range(v.first_seed, v.first_seed + v.count))
    return synthetic_sequences(seeds, v.frames) if v.kind == "synthetic" else rendered_sequences(seeds, v.frames)


def validation_sequences_checked(v: ValidationConfig) -> list[BenchmarkSequence]:
    """The sequences, each with a frame to start on, or a ConfigError saying which has none (so a
    bad validation set stops the run at start-up, not hours in)."""
    sequences = validation_sequences(v)
    for seq in sequences:
        try:
            first_valid_frame(seq.ground_truth)
        except ValueError:
            raise ConfigError(f"validation: {seq.name} has no frame where the target is visible; "
                              f"choose other seeds (validation.first_seed)") from None
    return sequences


def validate(model: STATrack, sequences: list[BenchmarkSequence], device: str | torch.device = "cpu") -> ValidationResult:
    """Track every sequence from its first annotated frame. The tracker puts `model` in eval mode
    and on `device`: pass a copy of a model that is being trained."""
    started = time.perf_counter()
    tracker = SpikingTracker(model, RuntimeConfig(), device=device)
    scores = [score_sequence(track_sequence(tracker, seq)[1], seq.ground_truth) for seq in sequences]
    total = aggregate(scores)
    return ValidationResult(float(total.auc), float(total.precision), float(total.norm_precision), len(scores),
                            time.perf_counter() - started)
