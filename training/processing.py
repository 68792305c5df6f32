"""Turning sampled frames into network inputs and targets (OSTrack/STARK processing).

jitter -> square crop (tracker.crops, the same crop the runtime uses) -> joint grayscale and
flip -> per-set flip, search rotation, motion blur and JPEG (training/degrade.py, off unless
configured) and brightness -> ImageNet normalisation; targets are the search box
normalised to the crop and the CenterNet Gaussian heatmap on the stride-16 grid.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import torch

from tracker.crops import crop, crop_window
from tracker.runtime import IMAGENET_MEAN, IMAGENET_STD

from .config import DataConfig
from .degrade import jpeg, motion_blur, rotate
from .distractors import paste_distractor


def jitter_box(box: np.ndarray, rng: np.random.Generator, center_jitter: float, scale_jitter: float) -> np.ndarray:
    """size' = size * exp(N(0,1) * s_j); centre' = centre + sqrt(w'h') * c_j * (U - 0.5) per axis."""
    x, y, w, h = box
    size = np.array([w, h]) * np.exp(rng.standard_normal(2) * scale_jitter)
    max_offset = math.sqrt(size[0] * size[1]) * center_jitter
    centre = np.array([x + w / 2, y + h / 2]) + max_offset * (rng.uniform(size=2) - 0.5)
    return np.array([centre[0] - size[0] / 2, centre[1] - size[1] / 2, size[0], size[1]])


def gaussian_radius(height: float, width: float, min_overlap: float = 0.7) -> float:
    """CornerNet's radius as CenterNet/OSTrack compute it (the "bug version": each root is
    divided by 2 rather than 2a), kept for fidelity to the published training."""
    b1 = height + width
    c1 = width * height * (1 - min_overlap) / (1 + min_overlap)
    r1 = (b1 + math.sqrt(max(b1 ** 2 - 4 * c1, 0.0))) / 2
    b2 = 2 * (height + width)
    c2 = (1 - min_overlap) * width * height
    r2 = (b2 + math.sqrt(max(b2 ** 2 - 16 * c2, 0.0))) / 2
    a3 = 4 * min_overlap
    b3 = -2 * min_overlap * (height + width)
    c3 = (min_overlap - 1) * width * height
    r3 = (b3 + math.sqrt(max(b3 ** 2 - 4 * a3 * c3, 0.0))) / 2
    return min(r1, r2, r3)


def gaussian_heatmap(box_norm: np.ndarray, feat_size: int) -> np.ndarray:
    """[F, F] heatmap with a 1 at round(centre * F) and sigma = (2r + 1) / 6 (OSTrack's CenterNet GT heatmap)."""
    x, y, w, h = box_norm
    cx = int(round((x + w / 2) * feat_size))
    cy = int(round((y + h / 2) * feat_size))
    cx, cy = min(max(cx, 0), feat_size - 1), min(max(cy, 0), feat_size - 1)
    radius = max(0, int(gaussian_radius(h * feat_size, w * feat_size)))
    sigma = (2 * radius + 1) / 6
    ys, xs = np.mgrid[0:feat_size, 0:feat_size]
    heat = np.exp(-((xs - cx) ** 2 + (ys - cy) ** 2) / (2 * sigma ** 2))
    heat[heat < np.finfo(np.float64).eps * heat.max()] = 0
    heat[cy, cx] = 1.0
    return heat.astype(np.float32)


def normalise(image: np.ndarray) -> torch.Tensor:
    arr = (image.astype(np.float32) / 255.0 - IMAGENET_MEAN) / IMAGENET_STD
    return torch.from_numpy(np.ascontiguousarray(arr.transpose(2, 0, 1)))


def _gray(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(cv2.cvtColor(image, cv2.COLOR_RGB2GRAY), cv2.COLOR_GRAY2RGB)


def _flip(image: np.ndarray, box_norm: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    flipped = image[:, ::-1].copy()
    if box_norm is None:
        return flipped, None
    x, y, w, h = box_norm
    return flipped, np.array([1.0 - x - w, y, w, h])


class Processing:
    """Two template crops and one search crop with targets, or None when the sample is unusable."""

    def __init__(self, cfg: DataConfig, template_size: int, search_size: int, stride: int = 16) -> None:
        self.cfg = cfg
        self.template_size, self.search_size, self.stride = template_size, search_size, stride

    def __call__(self, templates: list[np.ndarray], template_boxes: list[np.ndarray], search: np.ndarray,
                 search_box: np.ndarray, rng: np.random.Generator,
                 distractor: np.ndarray | None = None) -> dict[str, torch.Tensor] | None:
        """`distractor`, an RGB patch of another object, is pasted into the search crop beside the
        target (training/distractors.py); the target's box and heatmap are unchanged."""
        cfg = self.cfg
        images = [*templates, search]
        boxes = [np.array(b, dtype=np.float64) for b in (*template_boxes, search_box)]  # copies: flips write into them
        if rng.uniform() < cfg.grayscale_prob:
            images = [_gray(im) for im in images]
            if distractor is not None:  # a colour patch in a grey crop would give itself away
                distractor = _gray(distractor)
        if rng.uniform() < cfg.joint_flip_prob:
            flipped = []
            for im, b in zip(images, boxes):
                flipped.append(im[:, ::-1].copy())
                b[0] = im.shape[1] - b[0] - b[2]
            images = flipped

        crops, norms = [], []
        for k, (im, b) in enumerate(zip(images, boxes)):
            is_search = k == len(images) - 1
            size = self.search_size if is_search else self.template_size
            factor = cfg.search_factor if is_search else cfg.template_factor
            cj = cfg.search_center_jitter if is_search else cfg.template_center_jitter
            sj = cfg.search_scale_jitter if is_search else cfg.template_scale_jitter
            jittered = jitter_box(b, rng, cj, sj) if (cj or sj) else b
            window = crop_window(jittered, factor, size)
            norm = window.box_to_crop_norm(b)
            if is_search and not self._usable(window, im.shape, norm):
                return None
            crops.append(crop(im, window))
            norms.append(norm)

        # Per-set photometric jitter and flip: the template set and the search set each draw once.
        out_templates, out_search = crops[:-1], crops[-1]
        search_norm = norms[-1]
        if rng.uniform() < cfg.image_flip_prob:
            out_templates = [c[:, ::-1].copy() for c in out_templates]
        if rng.uniform() < cfg.image_flip_prob:
            out_search, search_norm = _flip(out_search, search_norm)
        if cfg.search_rotation_prob > 0 and rng.uniform() < cfg.search_rotation_prob:
            out_search, search_norm = rotate(out_search, search_norm, rng, cfg.search_rotation_deg)
        if distractor is not None:
            out_search = paste_distractor(out_search, search_norm, distractor, rng, cfg.distractor_paste_scale)
        out_templates, out_search = self._degrade(out_templates, rng), self._degrade([out_search], rng)[0]
        b = cfg.brightness_jitter

        def bright(image: np.ndarray) -> np.ndarray:
            factor = rng.uniform(max(0.0, 1.0 - b), 1.0 + b)
            return np.clip(image.astype(np.float32) * factor, 0, 255).astype(np.uint8)

        out_templates = [bright(c) for c in out_templates]
        out_search = bright(out_search)
        search_norm = np.asarray(search_norm, dtype=np.float64)
        feat = self.search_size // self.stride
        return {
            "template1": normalise(out_templates[0]),
            "template2": normalise(out_templates[1]),
            "search": normalise(out_search),
            "search_box": torch.tensor(search_norm, dtype=torch.float32),
            "heatmap": torch.from_numpy(gaussian_heatmap(search_norm, feat)),
        }

    def _degrade(self, crops: list[np.ndarray], rng: np.random.Generator) -> list[np.ndarray]:
        """One crop set through the camera degradations that the configuration turns on."""
        cfg = self.cfg
        if cfg.motion_blur_prob > 0 and rng.uniform() < cfg.motion_blur_prob:
            crops = [motion_blur(c, rng, cfg.motion_blur_max_px) for c in crops]
        if cfg.jpeg_prob > 0 and rng.uniform() < cfg.jpeg_prob:
            crops = [jpeg(c, rng, cfg.jpeg_quality) for c in crops]
        return crops

    def _usable(self, window, frame_shape: tuple[int, ...], norm: np.ndarray) -> bool:
        """Reject a search crop whose target centre falls outside it, or that is all padding at stride 16."""
        cx, cy = norm[0] + norm[2] / 2, norm[1] + norm[3] / 2
        if not (0.0 <= cx < 1.0 and 0.0 <= cy < 1.0) or norm[2] <= 0 or norm[3] <= 0:
            return False
        height, width = frame_shape[:2]
        cell = window.side / (self.search_size // self.stride)
        x0, y0 = window.cx - window.side / 2, window.cy - window.side / 2
        overlap_x = min(x0 + window.side, width) - max(x0, 0.0)
        overlap_y = min(y0 + window.side, height) - max(y0, 0.0)
        return overlap_x >= cell / 2 and overlap_y >= cell / 2
