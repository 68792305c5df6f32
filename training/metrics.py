"""One-pass evaluation metrics as the OTB/UAV toolkits compute them (OSTrack's pytracking
analysis and TATrack's UAV toolkit, which STATrack's group uses).

- success curve: fraction of frames with IoU > t for t in linspace(0, 1, 21); AUC = its mean
- precision: fraction of frames with centre error <= 20 px (curve over 0..50 px)
- normalised precision: centre error divided by the GT size, curve over 0..0.5, value at 0.2
- frames whose ground truth is missing (NaN) or has no area are excluded; the first frame's
  prediction is the ground truth it was initialised with
- a benchmark's figure is the mean over sequences of the per-sequence figures
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracker.base import iou_per_frame, valid_boxes

IOU_THRESHOLDS = np.linspace(0.0, 1.0, 21)
CENTRE_THRESHOLDS = np.arange(0, 51, dtype=np.float64)
NORM_THRESHOLDS = np.arange(0, 51, dtype=np.float64) / 100.0
PRECISION_PX = 20
NORM_PRECISION_AT = 20  # index of 0.20


def centre_errors(pred: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(pixel distance between centres, distance normalised by the GT width and height)."""
    pred = np.where(np.isfinite(pred), pred, 0.0)
    dp = (pred[:, :2] + pred[:, 2:] / 2) - (gt[:, :2] + gt[:, 2:] / 2)
    norm = dp / np.where(gt[:, 2:] > 0, gt[:, 2:], 1.0)
    return np.linalg.norm(dp, axis=1), np.linalg.norm(norm, axis=1)


class _Curves:
    """The figures read off the success, precision and normalised-precision curves."""

    success_curve: np.ndarray  # [21]
    precision_curve: np.ndarray  # [51]
    norm_precision_curve: np.ndarray  # [51]

    @property
    def auc(self) -> float:
        return float(self.success_curve.mean())

    @property
    def precision(self) -> float:
        return float(self.precision_curve[PRECISION_PX])

    @property
    def norm_precision(self) -> float:
        return float(self.norm_precision_curve[NORM_PRECISION_AT])


@dataclass
class SequenceScore(_Curves):
    success_curve: np.ndarray
    precision_curve: np.ndarray
    norm_precision_curve: np.ndarray
    frames_scored: int
    mean_iou: float

    def to_dict(self) -> dict:
        return {"auc": self.auc, "precision": self.precision, "norm_precision": self.norm_precision,
                "mean_iou": self.mean_iou, "frames_scored": self.frames_scored}


def score_sequence(pred: np.ndarray, gt: np.ndarray) -> SequenceScore:
    pred = np.asarray(pred, dtype=np.float64).reshape(-1, 4)
    gt = np.asarray(gt, dtype=np.float64).reshape(-1, 4)
    if pred.shape != gt.shape:
        raise ValueError(f"{len(pred)} predictions for {len(gt)} ground-truth frames")
    pred = pred.copy()
    if valid_boxes(gt[:1])[0]:
        pred[0] = gt[0]  # the toolkits count the initialisation frame as given
    mask = valid_boxes(gt)
    if not mask.any():
        empty = np.zeros(21)
        return SequenceScore(empty, np.zeros(51), np.zeros(51), 0, 0.0)
    iou = iou_per_frame(pred[mask], gt[mask])
    err, norm_err = centre_errors(pred[mask], gt[mask])
    success = (iou[None, :] > IOU_THRESHOLDS[:, None]).mean(axis=1)
    precision = (err[None, :] <= CENTRE_THRESHOLDS[:, None]).mean(axis=1)
    norm_precision = (norm_err[None, :] <= NORM_THRESHOLDS[:, None]).mean(axis=1)
    return SequenceScore(success, precision, norm_precision, int(mask.sum()), float(iou.mean()))


@dataclass
class AggregateScore(_Curves):
    success_curve: np.ndarray
    precision_curve: np.ndarray
    norm_precision_curve: np.ndarray
    sequences: int


def aggregate(scores: list[SequenceScore]) -> AggregateScore:
    """Mean over sequences of the per-sequence curves (sequences with no scored frame left out)."""
    kept = [s for s in scores if s.frames_scored > 0]
    if not kept:
        return AggregateScore(np.zeros(21), np.zeros(51), np.zeros(51), 0)
    return AggregateScore(np.mean([s.success_curve for s in kept], axis=0),
                          np.mean([s.precision_curve for s in kept], axis=0),
                          np.mean([s.norm_precision_curve for s in kept], axis=0), len(kept))
