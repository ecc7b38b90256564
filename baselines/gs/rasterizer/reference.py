"""Pure-PyTorch reference compositor: one tile at a time, dense over the tile's depth-sorted list.

Slow and plain on purpose; gradients come from autograd. Semantics (shared by every backend):
for each pixel, the Gaussians whose tile range holds the pixel's tile are visited front to back;
alpha = min(0.99, opacity * exp(power)); a Gaussian with power > 0 or alpha < 1/255 is skipped;
the pixel stops before the first Gaussian that would take the transmittance below 1e-4.
"""

from __future__ import annotations

import torch
from torch import Tensor

from baselines.gs.rasterizer.projection import TILE, Projected

ALPHA_MIN = 1.0 / 255.0
ALPHA_MAX = 0.99
T_MIN = 1e-4


def composite_torch(proj: Projected, colors: Tensor, opacities: Tensor, background: Tensor,
                    width: int, height: int) -> tuple[Tensor, Tensor, Tensor]:
    """colors (N, 3), opacities (N,), background (3,) -> color (H, W, 3), depth (H, W), alpha (H, W)."""
    dtype = proj.means2d.dtype
    device = proj.means2d.device
    ntx = (width + TILE - 1) // TILE
    nty = (height + TILE - 1) // TILE
    rect = proj.tile_rect[proj.order].long()
    feats = torch.cat([colors, proj.depths[:, None], torch.ones_like(proj.depths)[:, None]], dim=1)
    bg = torch.cat([background.to(dtype), background.new_zeros(2, dtype=dtype)])
    loc = torch.arange(TILE, device=device, dtype=dtype) + 0.5
    tiles = []
    for ty in range(nty):
        for tx in range(ntx):
            sel = (rect[:, 0] <= tx) & (tx < rect[:, 2]) & (rect[:, 1] <= ty) & (ty < rect[:, 3])
            ids = proj.order[sel]
            py, px = torch.meshgrid(ty * TILE + loc, tx * TILE + loc, indexing="ij")
            px, py = px.reshape(-1, 1), py.reshape(-1, 1)
            if ids.numel() == 0:
                tiles.append(bg.expand(TILE * TILE, 5))
                continue
            m = proj.means2d[ids]
            con = proj.conics[ids]
            dx = m[None, :, 0] - px
            dy = m[None, :, 1] - py
            power = -0.5 * (con[None, :, 0] * dx * dx + con[None, :, 2] * dy * dy) - con[None, :, 1] * dx * dy
            alpha = torch.clamp(opacities[ids][None] * torch.exp(power), max=ALPHA_MAX)
            alpha = torch.where((power > 0) | (alpha < ALPHA_MIN), torch.zeros_like(alpha), alpha)
            with torch.no_grad():
                keep = torch.cumprod(1 - alpha, dim=1) >= T_MIN
            alpha = alpha * keep
            trans = torch.cumprod(1 - alpha, dim=1)
            t_before = torch.cat([torch.ones_like(trans[:, :1]), trans[:, :-1]], dim=1)
            out = (alpha * t_before) @ feats[ids] + trans[:, -1:] * bg
            tiles.append(out)
    img = torch.stack(tiles).reshape(nty, ntx, TILE, TILE, 5).permute(0, 2, 1, 3, 4)
    img = img.reshape(nty * TILE, ntx * TILE, 5)[:height, :width]
    if not img.requires_grad:  # nothing visible: keep the graph connected so backward() yields zero gradients
        inputs = (proj.means2d, proj.conics, colors, opacities, proj.depths)
        if any(t.requires_grad for t in inputs):
            img = img + 0.0 * sum(t.sum() for t in inputs)
    return img[..., :3], img[..., 3], img[..., 4]
