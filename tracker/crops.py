"""Square context crops around a box (OSTrack `sample_target`), as one affine warp.

crop side = ceil(sqrt(w*h) * factor) pixels of the frame, centred on the box, zero outside the
frame, resized to the network's input size. A single `cv2.warpAffine` does the crop, the
zero padding and the resize, so a huge box never allocates a huge padded image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

MIN_CROP_PX = 4.0  # a crop never shrinks below this many frame pixels (tiny boxes)


@dataclass(frozen=True)
class CropWindow:
    """Where a crop came from: centre and side in frame pixels, and the output size."""

    cx: float
    cy: float
    side: float
    out_size: int

    @property
    def scale(self) -> float:
        """Output pixels per frame pixel."""
        return self.out_size / self.side

    def to_frame(self, box_crop_norm: np.ndarray) -> np.ndarray:
        """(cx, cy, w, h) normalised to the crop -> (x, y, w, h) in frame pixels."""
        cx_n, cy_n, w_n, h_n = (float(v) for v in box_crop_norm)
        w, h = w_n * self.side, h_n * self.side
        cx = self.cx + (cx_n - 0.5) * self.side
        cy = self.cy + (cy_n - 0.5) * self.side
        return np.array([cx - w / 2, cy - h / 2, w, h], dtype=np.float64)

    def box_to_crop_norm(self, box_xywh: np.ndarray) -> np.ndarray:
        """(x, y, w, h) in frame pixels -> (x, y, w, h) normalised to the crop (for training targets)."""
        x, y, w, h = (float(v) for v in box_xywh)
        x0 = self.cx - self.side / 2
        y0 = self.cy - self.side / 2
        return np.array([(x - x0) / self.side, (y - y0) / self.side, w / self.side, h / self.side])


def crop_window(box_xywh: np.ndarray, factor: float, out_size: int) -> CropWindow:
    x, y, w, h = (float(v) for v in box_xywh)
    side = max(math.ceil(math.sqrt(w * h) * factor), MIN_CROP_PX)
    return CropWindow(cx=x + w / 2, cy=y + h / 2, side=float(side), out_size=int(out_size))


def crop(frame: np.ndarray, window: CropWindow) -> np.ndarray:
    """[H, W, 3] uint8 frame -> [out, out, 3] uint8 crop; pixels outside the frame are 0."""
    s = window.scale
    x0 = window.cx - window.side / 2
    y0 = window.cy - window.side / 2
    # Only the part of the frame under the window is touched (blurred, warped).
    blur = int(round(1.0 / s)) if s < 1.0 else 1
    height, width = frame.shape[:2]
    rx0 = max(int(math.floor(x0)) - blur, 0)
    ry0 = max(int(math.floor(y0)) - blur, 0)
    rx1 = min(int(math.ceil(x0 + window.side)) + blur + 1, width)
    ry1 = min(int(math.ceil(y0 + window.side)) + blur + 1, height)
    if rx1 <= rx0 or ry1 <= ry0:
        return np.zeros((window.out_size, window.out_size, 3), dtype=np.uint8)
    region = frame[ry0:ry1, rx0:rx1]
    if blur >= 2:
        # warpAffine has no area filter: a box blur first keeps strong downscaling from aliasing.
        region = cv2.blur(region, (blur, blur))
    # Pixel-centre convention: output pixel u samples frame x = x0 + (u + 0.5)/s - 0.5.
    ox, oy = x0 - rx0, y0 - ry0
    matrix = np.array([[s, 0.0, -s * ox + 0.5 * s - 0.5],
                       [0.0, s, -s * oy + 0.5 * s - 0.5]], dtype=np.float64)
    return cv2.warpAffine(np.ascontiguousarray(region), matrix, (window.out_size, window.out_size),
                          flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
