"""Test images with texture at every scale (what optical flow and SSIM need to see)."""

from __future__ import annotations

import cv2
import numpy as np


def textured(h: int, w: int, seed: int = 0) -> np.ndarray:
    """(h, w, 3) float32 in [0, 1]: noise summed over several scales (texture at every size)."""
    rng = np.random.default_rng(seed)
    img = np.zeros((h, w, 3), np.float32)
    for s in (2, 4, 8, 16, 32):
        noise = rng.random((h // s + 2, w // s + 2, 3)).astype(np.float32)
        img += cv2.resize(noise, (w, h), interpolation=cv2.INTER_CUBIC)[:h, :w] / 5
    return np.clip(img, 0, 1)
