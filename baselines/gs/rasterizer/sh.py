"""Real spherical harmonics up to degree 3, graphdeco convention (colour = SH(dir) + 0.5, clamped at 0)."""

from __future__ import annotations

import torch
from torch import Tensor

C0 = 0.28209479177387814
C1 = 0.4886025119029199
C2 = (1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792, 0.5462742152960396)
C3 = (-0.5900435899266435, 2.890611442640554, -0.4570457994644658, 0.3731763325901154,
      -0.4570457994644658, 1.445305721320277, -0.5900435899266435)


def num_sh_bases(degree: int) -> int:
    """Number of SH coefficients per channel for ``degree`` (0..3): (degree + 1)^2."""
    return (degree + 1) ** 2


def eval_sh(sh: Tensor, dirs: Tensor, degree: int) -> Tensor:
    """Evaluate SH colours.

    sh: (N, B, 3) coefficients with B >= (degree+1)^2 (only the first (degree+1)^2 are used);
    dirs: (N, 3) unit view directions (camera centre -> Gaussian), world frame.
    Returns (N, 3) colours = max(SH(dirs) + 0.5, 0).
    """
    if not 0 <= degree <= 3:
        raise ValueError(f"sh_degree must be 0..3, got {degree}")
    if sh.shape[1] < num_sh_bases(degree):
        raise ValueError(f"sh has {sh.shape[1]} coefficients per channel, degree {degree} needs "
                         f"{num_sh_bases(degree)}")
    basis = [torch.full_like(dirs[:, 0], C0)]
    if degree > 0:
        x, y, z = dirs.unbind(1)
        basis += [-C1 * y, C1 * z, -C1 * x]
        if degree > 1:
            xx, yy, zz = x * x, y * y, z * z
            xy, yz, xz = x * y, y * z, x * z
            basis += [C2[0] * xy, C2[1] * yz, C2[2] * (2.0 * zz - xx - yy), C2[3] * xz, C2[4] * (xx - yy)]
            if degree > 2:
                basis += [C3[0] * y * (3.0 * xx - yy), C3[1] * xy * z, C3[2] * y * (4.0 * zz - xx - yy),
                          C3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy), C3[4] * x * (4.0 * zz - xx - yy),
                          C3[5] * z * (xx - yy), C3[6] * x * (xx - 3.0 * yy)]
    basis = torch.stack(basis, dim=1)  # (N, B)
    res = (basis[:, :, None] * sh[:, :basis.shape[1]]).sum(1)
    return torch.clamp_min(res + 0.5, 0.0)
