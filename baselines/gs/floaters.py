"""The paper's floater removal: wind makes 3DGS explain per-view motion with Gaussians right in
front of the cameras, so Gaussians near any training camera are deleted during optimisation.

Rule (our reading of "remove all Gaussian primitives with a z-value less than 30 cm within a
radius of 60 cm around the camera"): a Gaussian with mean x is removed when, for at least one
training camera with world-to-camera (R, t) and centre C,

    ||x - C|| < radius (0.60 m)   and   z = (R x + t)_z < depth (0.30 m),

z being the depth along the camera's optical axis. z < depth includes negative z: a Gaussian
within the radius but behind a camera is near the flight path, where no plant can be, and is
seen as a floater by the neighbouring cameras. Gaussians between 0.30 and 0.60 m straight in
front of a camera are kept. Units are metres, so the scene must be metric (the dataset's
scenes are scaled with the markers; the synthetic ones are metric by construction). The
trainer applies the rule at every densification interval for the whole fit and once more
before saving.
"""

from __future__ import annotations

import torch
from torch import Tensor


def near_camera_mask(means: Tensor, viewmats: Tensor, depth: float = 0.30, radius: float = 0.60) -> Tensor:
    """(N, 3) Gaussian means (m), (C, 4, 4) world-to-camera matrices -> (N,) bool, true for the
    Gaussians to remove. ``depth`` or ``radius`` <= 0 disables the rule (all false)."""
    n = means.shape[0]
    if depth <= 0 or radius <= 0 or n == 0 or len(viewmats) == 0:
        return torch.zeros(n, dtype=torch.bool, device=means.device)
    R = viewmats[:, :3, :3].to(means.dtype)
    t = viewmats[:, :3, 3].to(means.dtype)
    centres = -torch.einsum("cji,cj->ci", R, t)  # C = -R^T t
    out = torch.zeros(n, dtype=torch.bool, device=means.device)
    for start in range(0, len(viewmats), 64):  # bounded memory: N x 64 at a time
        sl = slice(start, start + 64)
        near = torch.cdist(means, centres[sl]) < radius  # (N, c)
        z = means @ R[sl, 2, :].T + t[sl, 2]  # (N, c): third row of R . x + t_z
        out |= (near & (z < depth)).any(dim=1)
    return out
