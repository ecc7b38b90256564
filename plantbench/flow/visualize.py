"""Flow pictures in the Middlebury colour coding (Baker et al., IJCV 2011): hue is the
direction, saturation the magnitude (white = no motion)."""

from __future__ import annotations

import numpy as np


def color_wheel() -> np.ndarray:
    """(55, 3) float32 RGB in [0, 1]: the Middlebury wheel, red-yellow-green-cyan-blue-magenta
    with 15, 6, 4, 11, 13, 6 steps between the primaries."""
    segments = [(15, (1, 0, 0), (1, 1, 0)), (6, (1, 1, 0), (0, 1, 0)), (4, (0, 1, 0), (0, 1, 1)),
                (11, (0, 1, 1), (0, 0, 1)), (13, (0, 0, 1), (1, 0, 1)), (6, (1, 0, 1), (1, 0, 0))]
    rows = []
    for n, start, end in segments:
        t = np.arange(n, dtype=np.float32)[:, None] / n
        rows.append((1 - t) * np.asarray(start, np.float32) + t * np.asarray(end, np.float32))
    return np.concatenate(rows).astype(np.float32)


def flow_to_color(flow: np.ndarray, max_magnitude: float | None = None) -> np.ndarray:
    """(H, W, 2) flow in pixels -> (H, W, 3) float32 RGB in [0, 1]. Magnitudes are divided by
    ``max_magnitude`` (default: the largest finite magnitude in ``flow``) and clipped at 1;
    non-finite vectors are drawn black."""
    u = np.asarray(flow[..., 0], np.float64)
    v = np.asarray(flow[..., 1], np.float64)
    finite = np.isfinite(u) & np.isfinite(v)
    u = np.where(finite, u, 0.0)
    v = np.where(finite, v, 0.0)
    mag = np.hypot(u, v)
    scale = max_magnitude if max_magnitude is not None else float(mag.max(initial=0.0))
    rad = mag / scale if scale > 0 else np.zeros_like(mag)
    wheel = color_wheel()
    ncols = len(wheel)
    angle = np.arctan2(-v, -u) / np.pi  # in [-1, 1]
    fk = (angle + 1) / 2 * (ncols - 1)
    k0 = np.floor(fk).astype(int) % ncols
    k1 = (k0 + 1) % ncols
    f = (fk - np.floor(fk))[..., None]
    col = (1 - f) * wheel[k0] + f * wheel[k1]
    rad = rad[..., None]
    inside = rad <= 1
    col = np.where(inside, 1 - rad * (1 - col), col * 0.75)
    col[~finite] = 0
    return col.astype(np.float32)
