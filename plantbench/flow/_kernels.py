"""Fused per-pixel kernels for warping (numba, serial, GIL released). Imported lazily."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(nogil=True, cache=True)
def sample_maps(flow, map_x, map_y, inside):  # pragma: no cover - compiled
    """map = x + flow(x) where that lies in [0, W-1] x [0, H-1] (inside = True), else x itself."""
    h, w, _ = flow.shape
    for i in range(h):
        for j in range(w):
            x = np.float32(j) + flow[i, j, 0]
            y = np.float32(i) + flow[i, j, 1]
            ok = x >= 0 and x <= w - 1 and y >= 0 and y <= h - 1
            inside[i, j] = ok
            map_x[i, j] = x if ok else np.float32(j)
            map_y[i, j] = y if ok else np.float32(i)


@njit(nogil=True, cache=True)
def forward_backward_ok(fw, bw_at, alpha, beta, out):  # pragma: no cover - compiled
    """out = |fw + bw_at|^2 <= alpha (|fw|^2 + |bw_at|^2) + beta, per pixel."""
    h, w, _ = fw.shape
    for i in range(h):
        for j in range(w):
            u, v = fw[i, j, 0], fw[i, j, 1]
            p, q = bw_at[i, j, 0], bw_at[i, j, 1]
            lhs = (u + p) * (u + p) + (v + q) * (v + q)
            out[i, j] = lhs <= alpha * (u * u + v * v + p * p + q * q) + beta
