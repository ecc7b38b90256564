"""Flow-warped comparison of a prediction with its ground truth (the paper's evaluation).

Which image is warped into which, and why:

- The paper (Quantitative Results): "we use optical flow to deform the generated images into
  the viewpoint of the ground truth, and evaluate the deformed predictions". So the ground
  truth stays untouched and the *prediction* is deformed onto the ground truth.
- The authors' training loop does the mirror image: RAFT(render, original), then
  ``cv2.remap(original, grid + flow)`` moves the original onto the render's pixel grid.
  Backward warping with remap always needs the flow on the grid of the image being produced.
- Hence for scoring: ``flow = F(gt, pred)`` is estimated with the ground truth as the first
  image, so gt(x) ~ pred(x + flow(x)) on the ground truth's grid (RAFT's wording: each pixel
  of the ground truth is mapped to its location in the prediction), and
  ``warped(x) = pred(x + flow(x))`` (cv2.remap, bilinear; samples that fall outside keep the
  identity mapping, as the authors' remap does) is the prediction deformed into the ground
  truth, scored against the unmodified ground truth.

Validity (the masked variant): a ground-truth pixel counts when x + flow(x) lies inside the
prediction and the forward-backward check against ``F(pred, gt)`` passes (REFERENCE 6).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plantbench.flow import FlowEstimator, estimate_flow, sample_positions, warp
from plantbench.flow.warp import consistency_mask


@dataclass
class WarpedPrediction:
    """warped: (H, W, 3) prediction on the ground truth's grid; valid: (H, W) bool (None when
    not computed); flow: (H, W, 2) gt->pred flow; flow_back: (H, W, 2) pred->gt flow or None."""

    warped: np.ndarray
    flow: np.ndarray
    valid: np.ndarray | None = None
    flow_back: np.ndarray | None = None

    @property
    def valid_fraction(self) -> float:
        return float("nan") if self.valid is None else float(self.valid.mean())


def warp_prediction(pred: np.ndarray, gt: np.ndarray, estimator: FlowEstimator, *, downsample: int = 1,
                    with_mask: bool = True) -> WarpedPrediction:
    """Deform ``pred`` onto ``gt`` (see the module docstring). ``with_mask`` also estimates the
    backward flow and the validity mask (twice the flow cost)."""
    flow = estimate_flow(estimator, gt, pred, downsample)
    positions = sample_positions(flow)
    warped = warp(pred, flow, positions=positions)
    if not with_mask:
        return WarpedPrediction(warped=warped, flow=flow)
    flow_back = estimate_flow(estimator, pred, gt, downsample)
    valid = positions[2] & consistency_mask(flow, flow_back, positions=positions)
    return WarpedPrediction(warped=warped, flow=flow, valid=valid, flow_back=flow_back)
