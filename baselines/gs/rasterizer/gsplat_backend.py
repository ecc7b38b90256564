"""Adapter to gsplat's CUDA rasterizer (gsplat >= 1.5; CUDA only, gsplat has no CPU rasterizer).

Conventions: gsplat projects u = fx x / z + cx and samples pixel (i, j) at (j + 0.5, i + 0.5), which is
the COLMAP convention used here, so K is passed unchanged (graphdeco instead samples at integer
coordinates with the principal point at W/2, a 0.5 px shift that we do not copy). Differences to
our torch/numba backends: gsplat clamps alpha at 0.999 instead of 0.99, and its tile ranges come
from its own per-axis radii, so results agree to about 1e-3, not bit for bit.
"""

from __future__ import annotations

import torch
from torch import Tensor


def rasterize_gsplat(means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor, sh: Tensor, viewmat: Tensor,
                     K: Tensor, width: int, height: int, sh_degree: int, background: Tensor, near: float
                     ) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """Same arguments as ``rasterize``; returns color (H, W, 3), depth (H, W), alpha (H, W), means2d (N, 2),
    radii (N,) int32. Inputs are moved to CUDA; outputs stay there."""
    from gsplat import rasterization

    dev = torch.device("cuda")
    colors, alphas, meta = rasterization(
        means.to(dev), quats.to(dev), scales.to(dev), opacities.to(dev), sh.to(dev),
        viewmat.to(dev, means.dtype)[None], K.to(dev, means.dtype)[None], width, height,
        near_plane=near, eps2d=0.3, sh_degree=sh_degree, packed=False, tile_size=16,
        backgrounds=background.to(dev, means.dtype)[None], render_mode="RGB+D")
    # "RGB+D" accumulates sum_i w_i z_i, the same depth our other backends return ("RGB+ED" would divide by alpha).
    m2d = meta["means2d"]                    # (1, N, 2), in the autograd graph
    means2d = m2d[0].detach().requires_grad_(m2d.requires_grad)
    if m2d.requires_grad:
        # expose the screen-space gradient on an (N, 2) tensor, as .retain_grad() would on our own means2d
        def _copy_grad(grad: Tensor) -> None:
            means2d.grad = grad[0].clone() if means2d.grad is None else means2d.grad + grad[0]

        m2d.register_hook(_copy_grad)
    radii = meta["radii"][0]
    if radii.dim() == 2:                      # gsplat >= 1.5 returns per-axis radii (N, 2)
        radii = radii.max(dim=-1).values
    return colors[0, ..., :3], colors[0, ..., 3], alphas[0, ..., 0], means2d, radii.to(torch.int32)
