"""The paper's F: downsample a pair, estimate flow, upsample the flow and rescale it."""

from __future__ import annotations

import numpy as np

from plantbench.errors import UserError
from plantbench.flow.backends import FlowEstimator


def estimate_flow(estimator: FlowEstimator, a: np.ndarray, b: np.ndarray, downsample: int = 1,
                  upsample: int = 1) -> np.ndarray:
    """Flow from ``a`` to ``b`` at full resolution, (H, W, 2) float32 pixels, a(x) ~ b(x + flow(x)).

    With ``downsample`` r > 1 both (H, W, 3) images are shrunk by r (area averaging), the flow
    is estimated there, resized back to (H, W) bilinearly and multiplied per axis by the size
    ratio (r when H and W divide by r), as F in the paper's Eq. (1).

    ``upsample`` u > 1 does the opposite for small images (DIS and Farneback resolve motions of
    a few pixels poorly below ~512 px width): both images are enlarged u times (bicubic), the
    flow is estimated there, area-averaged back to (H, W) and divided by u.
    """
    import cv2

    if a.shape != b.shape or a.ndim != 3:
        raise UserError(f"flow needs two images of one shape (H, W, 3), got {a.shape} and {b.shape}",
                        fix="render the prediction at the ground-truth size")
    r, u = int(downsample), int(upsample)
    if r < 1 or u < 1 or (r > 1 and u > 1):
        raise UserError(f"flow downsample {downsample} / upsample {upsample}: positive integers, one of them 1",
                        fix="use e.g. downsample 4 for 2016x1512 images or upsample 4 for 128x96 ones")
    if u > 1:
        h, w = a.shape[:2]
        big = [np.clip(cv2.resize(x, (w * u, h * u), interpolation=cv2.INTER_CUBIC), 0.0, 1.0) for x in (a, b)]
        flow = cv2.resize(estimator(*big), (w, h), interpolation=cv2.INTER_AREA) / u
        return flow.astype(np.float32, copy=False)
    if r == 1:
        return estimator(a, b)
    h, w = a.shape[:2]
    hs, ws = max(1, h // r), max(1, w // r)
    small = estimator(cv2.resize(a, (ws, hs), interpolation=cv2.INTER_AREA),
                      cv2.resize(b, (ws, hs), interpolation=cv2.INTER_AREA))
    flow = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
    flow[..., 0] *= w / ws
    flow[..., 1] *= h / hs
    return flow.astype(np.float32, copy=False)
