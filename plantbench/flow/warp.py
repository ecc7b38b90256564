"""Backward warping by a flow field, and the validity of each warped pixel.

``warp(image, flow)(x) = image(x + flow(x))`` (bilinear, ``cv2.remap``). With ``flow`` the
flow from ``a`` to ``image`` (a(x) ~ image(x + flow(x))), the result is ``image`` moved onto
``a``'s pixel grid. Where ``x + flow(x)`` falls outside the image the identity mapping is kept
(the output there is ``image(x)``), as in the authors' loop.
"""

from __future__ import annotations

import numpy as np

_GRID_CACHE: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}


def pixel_grid(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """(xs, ys): two (H, W) float32 arrays of pixel column and row indices (read-only, cached)."""
    key = (h, w)
    if key not in _GRID_CACHE:
        xs, ys = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        xs.flags.writeable = False
        ys.flags.writeable = False
        _GRID_CACHE[key] = (xs, ys)
    return _GRID_CACHE[key]


def sample_positions(flow: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(map_x, map_y, in_bounds) for an (H, W, 2) flow: the sample position x + flow(x) and
    whether it lies inside [0, W-1] x [0, H-1]."""
    h, w = flow.shape[:2]
    xs, ys = pixel_grid(h, w)
    map_x = xs + flow[..., 0]
    map_y = ys + flow[..., 1]
    inside = (map_x >= 0) & (map_x <= w - 1) & (map_y >= 0) & (map_y <= h - 1)
    return map_x, map_y, inside


def warp(image: np.ndarray, flow: np.ndarray, *, positions=None) -> np.ndarray:
    """(H, W, C) or (H, W) ``image`` sampled at x + flow(x) -> same shape float32. Samples
    falling outside the image keep the identity mapping. ``positions``: a precomputed
    ``sample_positions(flow)``."""
    import cv2

    h, w = flow.shape[:2]
    if image.shape[:2] != (h, w):
        raise ValueError(f"image {image.shape[:2]} and flow {flow.shape[:2]} differ in size")
    map_x, map_y, inside = positions if positions is not None else sample_positions(flow)
    xs, ys = pixel_grid(h, w)
    map_x = np.where(inside, map_x, xs)
    map_y = np.where(inside, map_y, ys)
    src = np.ascontiguousarray(image, dtype=np.float32)
    return cv2.remap(src, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def consistency_mask(flow_fw: np.ndarray, flow_bw: np.ndarray, *, alpha: float = 0.01, beta: float = 0.5,
                     positions=None) -> np.ndarray:
    """(H, W) bool, True where the forward-backward check passes (Brox/Sundaram; DyCheck):
    occluded where |f_fw + f_bw(x + f_fw)|^2 > alpha (|f_fw|^2 + |f_bw(x + f_fw)|^2) + beta,
    with f_bw sampled bilinearly at x + f_fw (pixels^2 units for beta)."""
    import cv2

    map_x, map_y, _ = positions if positions is not None else sample_positions(flow_fw)
    bw_at = cv2.remap(np.ascontiguousarray(flow_bw, dtype=np.float32), map_x, map_y, cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_REPLICATE)
    total = flow_fw + bw_at
    lhs = np.einsum("hwc,hwc->hw", total, total)
    rhs = alpha * (np.einsum("hwc,hwc->hw", flow_fw, flow_fw) + np.einsum("hwc,hwc->hw", bw_at, bw_at)) + beta
    return lhs <= rhs


def valid_mask(flow_fw: np.ndarray, flow_bw: np.ndarray, **kwargs) -> np.ndarray:
    """(H, W) bool: x + f_fw(x) lies inside the other image and passes the forward-backward check."""
    positions = sample_positions(flow_fw)
    return positions[2] & consistency_mask(flow_fw, flow_bw, positions=positions, **kwargs)
