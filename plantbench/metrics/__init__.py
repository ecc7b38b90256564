"""Metrics: per-image PSNR/SSIM/LPIPS (direct, flow-warped, masked, canonical), set metrics
FID/KID, geometry (Chamfer, F-score), and the weight files they need.

``score_views`` (plantbench.metrics.evaluate) is the one entry point the harness uses.
Importing this package is light; torch, cv2 and open3d load inside the functions.
"""

from plantbench.metrics.evaluate import DEFAULT_METRICS, METRICS, ScoreResult, score_views
from plantbench.metrics.geometry import GeometryScore, geometry_score
from plantbench.metrics.image import SSIM_MODES, masked_ssim, psnr, ssim, ssim_map
from plantbench.metrics.weights import WEIGHTS, MissingWeightsError

__all__ = [
    "DEFAULT_METRICS", "METRICS", "ScoreResult", "score_views", "GeometryScore", "geometry_score", "SSIM_MODES",
    "masked_ssim", "psnr", "ssim", "ssim_map", "WEIGHTS", "MissingWeightsError",
]
