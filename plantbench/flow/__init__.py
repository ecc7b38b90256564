"""Optical flow: backends behind one convention, the paper's F, warping and validity masks.

Convention for every backend: ``flow = estimate_flow(est, a, b)`` is (H, W, 2) float32 in
pixels with a(x) ~ b(x + flow(x)); ``warp(b, flow)`` then looks like ``a``.
"""

from plantbench.flow.backends import (
    BACKENDS,
    DEFAULT_BACKEND,
    DISFlow,
    FarnebackFlow,
    FlowEstimator,
    RAFTFlow,
    make_estimator,
    pad_to_multiple,
)
from plantbench.flow.estimate import estimate_flow
from plantbench.flow.visualize import color_wheel, flow_to_color
from plantbench.flow.warp import consistency_mask, pixel_grid, sample_positions, valid_mask, warp

__all__ = [
    "BACKENDS", "DEFAULT_BACKEND", "DISFlow", "FarnebackFlow", "FlowEstimator", "RAFTFlow", "make_estimator",
    "pad_to_multiple", "estimate_flow", "color_wheel", "flow_to_color", "consistency_mask", "pixel_grid",
    "sample_positions", "valid_mask", "warp",
]
