"""Random Gaussian scenes for tests and benchmarks: Gaussians in a box 2-5 m in front of a camera."""

from __future__ import annotations

import math

import torch
from torch import Tensor


def look_camera(width: int, height: int, hfov_deg: float = 60.0, dtype: torch.dtype = torch.float32
                ) -> tuple[Tensor, Tensor]:
    """Identity world-to-camera (4, 4) and intrinsics K (3, 3) with the given horizontal FoV, centred
    principal point (COLMAP pixel convention)."""
    f = 0.5 * width / math.tan(math.radians(hfov_deg) / 2)
    K = torch.tensor([[f, 0.0, width / 2], [0.0, f, height / 2], [0.0, 0.0, 1.0]], dtype=dtype)
    return torch.eye(4, dtype=dtype), K


def random_box_scene(n: int, sh_degree: int = 3, seed: int = 0, dtype: torch.dtype = torch.float32,
                     scale_range: tuple[float, float] = (0.01, 0.04), hfov_deg: float = 60.0,
                     aspect: float = 0.75) -> dict[str, Tensor]:
    """``n`` random Gaussians filling the view frustum of a ``hfov_deg`` camera for z in 2..5 m.

    Scales log-uniform in ``scale_range`` metres per axis, random rotations, opacities uniform in
    (0.05, 0.95), SH coefficients ~ N(0, 0.3) with the DC term around grey. Returns the keyword
    arguments of ``rasterize`` that describe the Gaussians (means, quats, scales, opacities, sh).
    """
    g = torch.Generator().manual_seed(seed)
    z = 2.0 + 3.0 * torch.rand(n, generator=g, dtype=torch.float64)
    tx = math.tan(math.radians(hfov_deg) / 2)
    x = (2 * torch.rand(n, generator=g, dtype=torch.float64) - 1) * tx * z * 1.1
    y = (2 * torch.rand(n, generator=g, dtype=torch.float64) - 1) * tx * aspect * z * 1.1
    lo, hi = math.log(scale_range[0]), math.log(scale_range[1])
    scales = torch.exp(lo + (hi - lo) * torch.rand(n, 3, generator=g, dtype=torch.float64))
    quats = torch.randn(n, 4, generator=g, dtype=torch.float64)
    opacities = 0.05 + 0.9 * torch.rand(n, generator=g, dtype=torch.float64)
    sh = 0.3 * torch.randn(n, (sh_degree + 1) ** 2, 3, generator=g, dtype=torch.float64)
    sh[:, 0] += 0.5
    out = {"means": torch.stack([x, y, z], dim=-1), "quats": quats, "scales": scales,
           "opacities": opacities, "sh": sh}
    return {k: v.to(dtype) for k, v in out.items()}
