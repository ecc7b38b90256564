"""Differentiable 3D Gaussian rasterizer with interchangeable backends.

``rasterize`` projects Gaussians (EWA, 3DGS conventions) and composites them front to back over
16x16 tiles. Backends differ only in the 2D compositing step:

- ``"torch"``: plain PyTorch reference (per tile, dense; slow, for tests);
- ``"numba"``: the fast CPU backend (parallel numba kernels, hand-written backward);
- ``"gsplat"``: gsplat's CUDA kernels (needs CUDA and gsplat);
- ``"auto"``: gsplat when CUDA and gsplat are importable, else numba.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from baselines.gs.rasterizer.projection import TILE, Projected, camera_center, project
from baselines.gs.rasterizer.sh import eval_sh, num_sh_bases

__all__ = ["BACKENDS", "RasterOutput", "rasterize", "TILE", "Projected", "project", "eval_sh", "num_sh_bases",
           "gsplat_available"]

BACKENDS = ("auto", "torch", "numba", "gsplat")


@dataclass
class RasterOutput:
    """One rendered view.

    color: (H, W, 3) float32, composited over the background; depth: (H, W) alpha-composited camera
    z in metres, sum_i w_i z_i (0 where empty; divide by ``alpha`` for the expected depth);
    alpha: (H, W) accumulated opacity; means2d: (N, 2) pixel positions, after backward its ``.grad``
    is dL/d(pixel position) (multiply by (W/2, H/2) for graphdeco's NDC gradient); radii: (N,) int32
    3-sigma screen radius in pixels, 0 = culled.
    """

    color: Tensor
    depth: Tensor
    alpha: Tensor
    means2d: Tensor
    radii: Tensor


def gsplat_available() -> bool:
    """True when CUDA and gsplat are both importable."""
    if not torch.cuda.is_available():
        return False
    try:
        import gsplat  # noqa: F401
    except ImportError:
        return False
    return True


def _check(means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor, sh: Tensor, viewmat: Tensor,
           K: Tensor, width: int, height: int, sh_degree: int, background: Tensor) -> None:
    n = means.shape[0]
    expect = {"means": (means, (n, 3)), "quats": (quats, (n, 4)), "scales": (scales, (n, 3)),
              "opacities": (opacities, (n,)), "viewmat": (viewmat, (4, 4)), "K": (K, (3, 3)),
              "background": (background, (3,))}
    for name, (t, shape) in expect.items():
        if tuple(t.shape) != shape:
            raise ValueError(f"{name} must have shape {shape}, got {tuple(t.shape)}")
    if sh.ndim != 3 or sh.shape[0] != n or sh.shape[2] != 3:
        raise ValueError(f"sh must have shape ({n}, B, 3), got {tuple(sh.shape)}")
    if not 0 <= sh_degree <= 3 or sh.shape[1] < num_sh_bases(sh_degree):
        raise ValueError(f"sh_degree {sh_degree} needs 0..3 and {num_sh_bases(sh_degree)} SH coefficients, "
                         f"sh has {sh.shape[1]}")
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive, got {width}x{height}")


def rasterize(means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor, sh: Tensor, viewmat: Tensor,
              K: Tensor, width: int, height: int, sh_degree: int, background: Tensor, backend: str = "auto",
              near: float = 0.01) -> RasterOutput:
    """Render Gaussians into one pinhole view; differentiable w.r.t. means, quats, scales, opacities, sh.

    means (N, 3) world metres; quats (N, 4) wxyz, any norm; scales (N, 3) activated (metres);
    opacities (N,) activated, in (0, 1); sh (N, (max_degree+1)^2, 3) graphdeco SH (colour = SH over
    the view direction + 0.5, clamped at 0; the first (sh_degree+1)^2 coefficients are used);
    viewmat (4, 4) world-to-camera, OpenCV axes; K (3, 3) pixels, COLMAP convention (top-left pixel
    centre at (0.5, 0.5)); background (3,). Gaussians closer than ``near`` (metres) are culled.
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown rasterizer backend {backend!r}; pick one of {', '.join(BACKENDS)}")
    _check(means, quats, scales, opacities, sh, viewmat, K, width, height, sh_degree, background)
    if backend == "auto":
        backend = "gsplat" if gsplat_available() else "numba"
    if backend == "gsplat":
        from baselines.gs.rasterizer.gsplat_backend import rasterize_gsplat

        color, depth, alpha, means2d, radii = rasterize_gsplat(
            means, quats, scales, opacities, sh, viewmat, K, width, height, sh_degree, background, near)
        return RasterOutput(color=color, depth=depth, alpha=alpha, means2d=means2d, radii=radii)

    background = background.to(means.dtype)
    if backend == "torch":
        from baselines.gs.rasterizer.reference import composite_torch

        proj = project(means, quats, scales, viewmat, K, width, height, near)
        dirs = means - camera_center(viewmat)
        dirs = dirs / dirs.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        colors = eval_sh(sh, dirs, sh_degree)
        composite = composite_torch
    else:
        from baselines.gs.rasterizer.numba_backend import composite_numba, project_numba

        proj, colors = project_numba(means, quats, scales, sh, viewmat, K, width, height, sh_degree, near)
        composite = composite_numba
    if proj.means2d.requires_grad:
        proj.means2d.retain_grad()
    color, depth, alpha = composite(proj, colors, opacities, background, width, height)
    if color.device != means.device:  # the numba backend computes on the CPU
        color, depth, alpha = color.to(means.device), depth.to(means.device), alpha.to(means.device)
    return RasterOutput(color=color, depth=depth, alpha=alpha, means2d=proj.means2d, radii=proj.radii)
