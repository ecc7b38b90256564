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
    """(map_x, map_y, inside) for an (H, W, 2) flow: (H, W) float32 sample positions
    x + flow(x), replaced by x itself where x + flow(x) leaves [0, W-1] x [0, H-1], and the
    (H, W) bool ``inside`` telling which positions were kept."""
    from plantbench.flow import _kernels

    f = np.ascontiguousarray(flow, dtype=np.float32)
    h, w = f.shape[:2]
    map_x = np.empty((h, w), np.float32)
    map_y = np.empty((h, w), np.float32)
    inside = np.empty((h, w), np.bool_)
    _kernels.sample_maps(f, map_x, map_y, inside)
    return map_x, map_y, inside


def warp(image: np.ndarray, flow: np.ndarray, *, positions=None) -> np.ndarray:
    """(H, W, C) or (H, W) ``image`` sampled at x + flow(x) -> same shape float32. Samples
    falling outside the image keep the identity mapping. ``positions``: a precomputed
    ``sample_positions(flow)``."""
    import cv2

    h, w = flow.shape[:2]
    if image.shape[:2] != (h, w):
        raise ValueError(f"image {image.shape[:2]} and flow {flow.shape[:2]} differ in size")
    map_x, map_y, _ = positions if positions is not None else sample_positions(flow)
    src = np.ascontiguousarray(image, dtype=np.float32)
    return cv2.remap(src, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def consistency_mask(flow_fw: np.ndarray, flow_bw: np.ndarray, *, alpha: float = 0.01, beta: float = 0.5,
                     positions=None) -> np.ndarray:
    """(H, W) bool, True where the forward-backward check passes (Brox/Sundaram; DyCheck):
    occluded where |f_fw + f_bw(x + f_fw)|^2 > alpha (|f_fw|^2 + |f_bw(x + f_fw)|^2) + beta,
    with f_bw sampled bilinearly at x + f_fw (beta in pixels^2). Where x + f_fw leaves the
    image, f_bw is read at x (``valid_mask`` rejects those pixels anyway)."""
    import cv2

    from plantbench.flow import _kernels

    map_x, map_y, _ = positions if positions is not None else sample_positions(flow_fw)
    bw_at = cv2.remap(np.ascontiguousarray(flow_bw, dtype=np.float32), map_x, map_y, cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_REPLICATE)
    out = np.empty(flow_fw.shape[:2], np.bool_)
    _kernels.forward_backward_ok(np.ascontiguousarray(flow_fw, dtype=np.float32), bw_at, np.float32(alpha),
                                 np.float32(beta), out)
    return out


def valid_mask(flow_fw: np.ndarray, flow_bw: np.ndarray, **kwargs) -> np.ndarray:
    """(H, W) bool: x + f_fw(x) lies inside the other image and passes the forward-backward check."""
    positions = sample_positions(flow_fw)
    return positions[2] & consistency_mask(flow_fw, flow_bw, positions=positions, **kwargs)
