"""Camera degradations for training crops: motion blur, JPEG compression and a small rotation.

Real aerial footage reaches a tracker blurred by the vehicle's motion, compressed by the video
link or the recorder, and turned as the vehicle rolls and yaws between the template and the
search frame; the clip folders at hand hold too few sequences to show the network all of that.
Each degradation is drawn per crop set (the templates together, the search on its own), and
draws nothing from the generator when its probability is 0, so a configuration without them
samples exactly what it did before they existed.
"""

from __future__ import annotations

import math

import cv2
import numpy as np


def motion_blur(image: np.ndarray, rng: np.random.Generator, max_length: int) -> np.ndarray:
    """A linear motion blur of 3..max_length pixels in a random direction (what a moving camera's
    exposure does), as one filter2D with a normalised line kernel."""
    length = int(rng.integers(3, max(3, max_length) + 1))
    angle = float(rng.uniform(0.0, math.pi))
    kernel = np.zeros((length, length), dtype=np.float32)
    c = (length - 1) / 2.0
    dx, dy = math.cos(angle) * c, math.sin(angle) * c
    cv2.line(kernel, (int(round(c - dx)), int(round(c - dy))), (int(round(c + dx)), int(round(c + dy))), 1.0, 1)
    kernel /= kernel.sum()
    return cv2.filter2D(image, -1, kernel, borderType=cv2.BORDER_REFLECT)


def jpeg(image: np.ndarray, rng: np.random.Generator, quality_range: tuple[int, int]) -> np.ndarray:
    """The image through a JPEG encoder at a quality drawn from quality_range (RGB in and out)."""
    low, high = sorted(int(q) for q in quality_range)
    quality = int(rng.integers(low, high + 1))
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:  # an encoder that refuses a crop leaves it as it was
        return image
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def rotate(image: np.ndarray, box_norm: np.ndarray, rng: np.random.Generator,
           max_degrees: float) -> tuple[np.ndarray, np.ndarray]:
    """The crop turned about its centre by U(-max, max) degrees (corners filled with the crop
    padding's black) and the target box as the axis-aligned box of its turned corners, clipped
    to the crop: a few degrees grow it little, which is why the range should stay small."""
    angle = float(rng.uniform(-max_degrees, max_degrees))
    height, width = image.shape[:2]
    matrix = cv2.getRotationMatrix2D(((width - 1) / 2.0, (height - 1) / 2.0), angle, 1.0)
    turned = cv2.warpAffine(image, matrix, (width, height), flags=cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
    x, y, w, h = (float(v) for v in box_norm)
    corners = np.array([[x, y], [x + w, y], [x, y + h], [x + w, y + h]]) * (width, height)
    moved = corners @ matrix[:, :2].T + matrix[:, 2]
    x0, y0 = np.clip(moved.min(axis=0) / (width, height), 0.0, 1.0)
    x1, y1 = np.clip(moved.max(axis=0) / (width, height), 0.0, 1.0)
    return turned, np.array([x0, y0, x1 - x0, y1 - y0])
