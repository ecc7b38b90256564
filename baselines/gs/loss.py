"""The 3DGS photometric loss: (1 - lambda) L1 + lambda (1 - SSIM), SSIM with an 11x11 Gaussian
window (sigma 1.5), zero padding and C1 = 0.01^2, C2 = 0.03^2 like graphdeco's ``ssim``."""

from __future__ import annotations

import math
from functools import cache

import torch
import torch.nn.functional as F
from torch import Tensor


@cache
def _window(size: int = 11, sigma: float = 1.5) -> Tensor:
    g = torch.tensor([math.exp(-((x - size // 2) ** 2) / (2 * sigma**2)) for x in range(size)])
    g = g / g.sum()
    return (g[:, None] @ g[None, :]).expand(3, 1, size, size).contiguous()


def ssim(a: Tensor, b: Tensor, size: int = 11) -> Tensor:
    """Mean SSIM of two (H, W, 3) images in [0, 1] (graphdeco's zero-padded variant)."""
    x = a.permute(2, 0, 1)[None]
    y = b.permute(2, 0, 1)[None]
    w = _window(size).to(x.dtype)
    pad = size // 2
    mu_x = F.conv2d(x, w, padding=pad, groups=3)
    mu_y = F.conv2d(y, w, padding=pad, groups=3)
    sxx = F.conv2d(x * x, w, padding=pad, groups=3) - mu_x**2
    syy = F.conv2d(y * y, w, padding=pad, groups=3) - mu_y**2
    sxy = F.conv2d(x * y, w, padding=pad, groups=3) - mu_x * mu_y
    c1, c2 = 0.01**2, 0.03**2
    s = ((2 * mu_x * mu_y + c1) * (2 * sxy + c2)) / ((mu_x**2 + mu_y**2 + c1) * (sxx + syy + c2))
    return s.mean()


def photometric_loss(render: Tensor, target: Tensor, lambda_dssim: float = 0.2) -> tuple[Tensor, Tensor]:
    """(H, W, 3) render and target -> (loss, L1), loss = (1 - lambda) L1 + lambda (1 - SSIM)."""
    l1 = (render - target).abs().mean()
    return (1.0 - lambda_dssim) * l1 + lambda_dssim * (1.0 - ssim(render, target)), l1


def psnr(a: Tensor, b: Tensor) -> float:
    """PSNR in dB of two images in [0, 1] (data range 1)."""
    mse = float(((a.clamp(0, 1) - b.clamp(0, 1)) ** 2).mean())
    return float("inf") if mse == 0 else -10.0 * math.log10(mse)
