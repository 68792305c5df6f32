"""Hard negatives for real footage: another real object pasted into the search crop.

On real aerial video the spiking tracker often loses its target to something like it: a car
beside the car, a person in the same group, a boat's wake. The real clip folders annotate only
the target, so the other objects of their frames cannot be cut out; the targets of the other
sequences can. A distractor is the target box of another sequence of the same dataset (another
video: a different instance, often of the same class, since aerial targets are mostly people,
cars and boats), scaled to about the target's size and pasted beside it, away from it, with soft
edges so that its outline is no cue. The target's box and heatmap stay as they were: the network
is taught to answer the template's instance, not whatever is most object-like near the centre.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from .datasets.base import SequenceDataset

# the smallest donor box worth pasting, in pixels of its frame: below it a patch is noise
MIN_DONOR_PX = 6
PLACEMENT_TRIES = 20


def donor_patch(dataset: SequenceDataset, sequence: int, rng: np.random.Generator) -> np.ndarray | None:
    """The target of a random other sequence of `dataset` in one of its visible frames (RGB), or
    None when the dataset has no other sequence or the drawn box is too small to use."""
    if len(dataset) < 2 or dataset.is_image_dataset:
        return None
    other = int(rng.integers(len(dataset) - 1))
    other += other >= sequence  # any sequence but the sample's own
    anno = dataset.annotation(other)
    visible = np.flatnonzero(anno.visible)
    if visible.size == 0:
        return None
    frame_id = int(rng.choice(visible))
    x, y, w, h = (float(v) for v in anno.boxes[frame_id])
    frame = dataset.frame(other, frame_id)
    x0, y0 = max(0, int(math.floor(x))), max(0, int(math.floor(y)))
    x1, y1 = min(frame.shape[1], int(math.ceil(x + w))), min(frame.shape[0], int(math.ceil(y + h)))
    if x1 - x0 < MIN_DONOR_PX or y1 - y0 < MIN_DONOR_PX:
        return None
    return np.ascontiguousarray(frame[y0:y1, x0:x1])


def paste_distractor(crop: np.ndarray, target_norm: np.ndarray, patch: np.ndarray, rng: np.random.Generator,
                     scale_range: tuple[float, float]) -> np.ndarray:
    """`crop` with `patch` pasted where it does not touch the target's box (crop-normalised
    x, y, w, h). The patch keeps its aspect; its area is the target's times a factor drawn
    log-uniformly from `scale_range`. Edges are feathered over about a tenth of the patch. A crop
    with no room for the patch beside the target is returned unchanged."""
    size = crop.shape[0]
    tx, ty, tw, th = (float(v) * size for v in target_norm)
    low, high = sorted(float(s) for s in scale_range)
    area = max(tw * th, 16.0) * math.exp(rng.uniform(math.log(low), math.log(high)))
    aspect = patch.shape[1] / patch.shape[0]
    pw, ph = int(round(math.sqrt(area * aspect))), int(round(math.sqrt(area / aspect)))
    if pw < 4 or ph < 4 or pw >= size or ph >= size:
        return crop
    for _ in range(PLACEMENT_TRIES):
        px, py = int(rng.integers(0, size - pw + 1)), int(rng.integers(0, size - ph + 1))
        apart = px >= tx + tw or px + pw <= tx or py >= ty + th or py + ph <= ty
        if apart:
            break
    else:
        return crop
    resized = cv2.resize(patch, (pw, ph), interpolation=cv2.INTER_AREA if pw < patch.shape[1] else cv2.INTER_LINEAR)
    feather = max(1, min(pw, ph) // 10)
    mask = np.zeros((ph, pw), dtype=np.float32)
    mask[feather:ph - feather, feather:pw - feather] = 1.0
    kernel = 2 * feather + 1
    mask = cv2.GaussianBlur(mask, (kernel, kernel), 0)[..., None]
    out = crop.copy()
    region = out[py:py + ph, px:px + pw].astype(np.float32)
    out[py:py + ph, px:px + pw] = np.clip(region * (1.0 - mask) + resized.astype(np.float32) * mask, 0, 255).astype(np.uint8)
    return out
