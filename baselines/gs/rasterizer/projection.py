"""EWA projection of 3D Gaussians to screen space (torch, differentiable), shared by all backends.

Follows 3DGS (graphdeco): the camera-space position is clamped to 1.3x the field of view before
the Jacobian of the perspective map is taken, 0.3 px^2 is added to the 2D covariance (low-pass
dilation), the screen radius is 3 sigma of the major axis, and a Gaussian touches the 16x16
tiles its radius box overlaps. Pixel coordinates follow COLMAP: u = fx x / z + cx, and pixel
(i, j) (column i, row j) is sampled at (i + 0.5, j + 0.5).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

TILE = 16
"""Tile edge in pixels."""


@dataclass
class Projected:
    """Screen-space Gaussians; rows of invisible Gaussians hold harmless finite values.

    means2d: (N, 2) pixel position (u, v); conics: (N, 3) inverse 2D covariance (a, b, c) with
    power = -0.5 (a dx^2 + c dy^2) - b dx dy; depths: (N,) camera z in metres; radii: (N,) int32
    3-sigma radius in pixels, 0 = culled; tile_rect: (N, 4) int32 tile range (tx0, ty0, tx1, ty1),
    end exclusive, empty when culled; order: (M,) int64 ids of the visible Gaussians sorted by depth.
    """

    means2d: Tensor
    conics: Tensor
    depths: Tensor
    radii: Tensor
    tile_rect: Tensor
    order: Tensor


def quat_to_rotmat(quats: Tensor) -> Tensor:
    """(N, 4) wxyz quaternions (any norm) -> (N, 3, 3) rotation matrices."""
    q = quats / quats.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    w, x, y, z = q.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], dim=-1).reshape(-1, 3, 3)


def project(means: Tensor, quats: Tensor, scales: Tensor, viewmat: Tensor, K: Tensor,
            width: int, height: int, near: float = 0.01) -> Projected:
    """Project Gaussians (world metres) through a pinhole camera (viewmat world-to-camera, OpenCV axes;
    K (3, 3) in pixels). Gaussians with z <= near, or whose radius box misses the image, are culled."""
    R = viewmat[:3, :3]
    t = viewmat[:3, 3]
    p = means @ R.T + t
    z = p[:, 2]
    in_front = z > near
    zs = torch.where(in_front, z, torch.ones_like(z))
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    xz, yz = p[:, 0] / zs, p[:, 1] / zs
    u = fx * xz + cx
    v = fy * yz + cy

    # Jacobian at the position clamped to 1.3x the FoV (graphdeco; here with the limits taken from
    # the principal point so an off-centre cx, cy is handled, identical to graphdeco when centred).
    tan_fovx = 0.5 * width / fx
    tan_fovy = 0.5 * height / fy
    txz = torch.minimum(torch.maximum(xz, -cx / fx - 0.3 * tan_fovx), (width - cx) / fx + 0.3 * tan_fovx)
    tyz = torch.minimum(torch.maximum(yz, -cy / fy - 0.3 * tan_fovy), (height - cy) / fy + 0.3 * tan_fovy)
    # 2D covariance J W Sigma W^T J^T with Sigma = (R_q S)(R_q S)^T, written without per-Gaussian
    # matrix products (tiny bmm calls are slow on CPU): T = W R_q S is one (3, 3) x (3, 3N) GEMM.
    M = quat_to_rotmat(quats) * scales[:, None, :]                    # (N, 3, 3) R_q diag(s)
    T = (R @ M.permute(1, 0, 2).reshape(3, -1)).reshape(3, -1, 3)    # (3, N, 3): row i of W R_q S
    j00, j02 = fx / zs, -fx * txz / zs
    j11, j12 = fy / zs, -fy * tyz / zs
    g0 = j00[:, None] * T[0] + j02[:, None] * T[2]                   # (N, 3) rows of J T
    g1 = j11[:, None] * T[1] + j12[:, None] * T[2]
    a = (g0 * g0).sum(-1) + 0.3
    b = (g0 * g1).sum(-1)
    c = (g1 * g1).sum(-1) + 0.3
    det = a * c - b * b
    ok = in_front & (det > 0)
    dets = torch.where(ok, det, torch.ones_like(det))
    conics = torch.stack([c / dets, -b / dets, a / dets], dim=-1)

    with torch.no_grad():
        mid = 0.5 * (a + c)
        lam = mid + torch.sqrt(torch.clamp_min(mid * mid - det, 0.1))
        radius = torch.ceil(3.0 * torch.sqrt(lam))
        radius = torch.where(ok, radius, torch.zeros_like(radius))
        ntx = (width + TILE - 1) // TILE
        nty = (height + TILE - 1) // TILE
        uc = u.clamp(-1e7, 1e7)
        vc = v.clamp(-1e7, 1e7)
        tx0 = torch.floor((uc - radius) / TILE).clamp(0, ntx)
        tx1 = torch.ceil((uc + radius) / TILE).clamp(0, ntx)
        ty0 = torch.floor((vc - radius) / TILE).clamp(0, nty)
        ty1 = torch.ceil((vc + radius) / TILE).clamp(0, nty)
        vis = ok & (tx1 > tx0) & (ty1 > ty0)
        radii = torch.where(vis, radius, torch.zeros_like(radius)).to(torch.int32)
        rect = torch.stack([tx0, ty0, tx1, ty1], dim=-1).to(torch.int32)
        rect[~vis] = 0
        ids = torch.nonzero(vis).squeeze(1)
        order = ids[torch.argsort(z[ids], stable=True)]

    means2d = torch.stack([u, v], dim=-1)
    return Projected(means2d=means2d, conics=conics, depths=zs, radii=radii, tile_rect=rect, order=order)


def camera_center(viewmat: Tensor) -> Tensor:
    """(3,) camera centre in world coordinates of a (4, 4) world-to-camera matrix."""
    R = viewmat[:3, :3]
    return -R.T @ viewmat[:3, 3]
