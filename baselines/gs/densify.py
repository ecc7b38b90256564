"""graphdeco's adaptive density control: clone, split, prune, opacity reset; plus a cap.

Statistics are gathered after every backward pass: for each Gaussian visible in the view
(radius > 0) the norm of its screen-space position gradient in NDC units (pixel gradient
times (W/2, H/2), as graphdeco's rasteriser reports it) is summed, and its largest screen
radius is kept. At a densification step the mean gradient decides:
- clone: mean gradient >= threshold and largest scale <= percent_dense x extent;
- split: mean gradient >= threshold and largest scale > percent_dense x extent: two samples
  drawn from the Gaussian, scales / (0.8 x 2) = / 1.6, the original removed;
- prune: opacity < prune_opacity, and once the first opacity reset has passed, largest scale
  > prune_world_size x extent (and screen radius > prune_screen_size px when that is > 0).
  graphdeco's screen-radius test reads radii it has just reset to zero, so it never fires,
  and gsplat disables it by default; it is therefore off by default here too.
A cap (``max_gaussians`` > 0, not in graphdeco) keeps the candidates with the largest
gradients when cloning and splitting all of them would exceed it.
"""

from __future__ import annotations

import torch
from torch import Tensor

from baselines.gs.model import Gaussians
from baselines.gs.rasterizer.projection import quat_to_rotmat


class DensityStats:
    """Per-Gaussian accumulators since the last densification: grad_sum (N,), count (N,),
    max_radius (N,) pixels."""

    def __init__(self, n: int):
        self.grad_sum = torch.zeros(n)
        self.count = torch.zeros(n)
        self.max_radius = torch.zeros(n)

    def add(self, means2d_grad: Tensor, radii: Tensor, width: int, height: int) -> None:
        """Accumulate one view: means2d_grad (N, 2) dL/d(pixel), radii (N,) int (0 = not visible)."""
        vis = radii > 0
        g = means2d_grad[vis] * torch.tensor([width / 2.0, height / 2.0], device=means2d_grad.device)
        self.grad_sum[vis] += g.norm(dim=-1)
        self.count[vis] += 1
        self.max_radius[vis] = torch.maximum(self.max_radius[vis], radii[vis].float())

    def state(self) -> dict:
        return {"grad_sum": self.grad_sum, "count": self.count, "max_radius": self.max_radius}

    @classmethod
    def from_state(cls, state: dict) -> DensityStats:
        s = cls(0)
        s.grad_sum, s.count, s.max_radius = state["grad_sum"], state["count"], state["max_radius"]
        return s


def densify_and_prune(g: Gaussians, stats: DensityStats, *, grad_threshold: float, percent_dense: float,
                      extent: float, prune_opacity: float, prune_big: bool, screen_size: float,
                      world_size: float,
                      max_gaussians: int, generator: torch.Generator) -> dict[str, int]:
    """One densification step (graphdeco's densify_and_prune); returns counts of what changed.
    Leaves ``stats`` reset to zeros for the new set of Gaussians."""
    n0 = len(g)
    grads = stats.grad_sum / stats.count.clamp_min(1)
    grads[stats.count == 0] = 0
    with torch.no_grad():
        max_scale = g.scales.max(dim=1).values
        big = max_scale > percent_dense * extent
        hot = grads >= grad_threshold
        clone = hot & ~big
        split = hot & big
        if max_gaussians > 0:
            room = max(max_gaussians - n0, 0)  # a clone adds 1, a split adds 1 (2 new, 1 removed)
            n_want = int(clone.sum() + split.sum())
            if n_want > room:
                cand = torch.nonzero(clone | split).squeeze(1)
                top = cand[torch.argsort(grads[cand], descending=True, stable=True)[:room]]
                chosen = torch.zeros(n0, dtype=torch.bool)
                chosen[top] = True
                clone &= chosen
                split &= chosen
        new = {k: v.detach()[clone] for k, v in g.p.items()}
        # split: 2 samples ~ N(mean, R diag(s) ...) with std = scale per axis, then shrink by 1.6
        idx = torch.nonzero(split).squeeze(1)
        if len(idx):
            s = g.scales[idx].repeat(2, 1)
            samples = torch.normal(torch.zeros_like(s), s, generator=generator)
            rots = quat_to_rotmat(g.p["quats"].detach()[idx]).repeat(2, 1, 1)
            means = torch.bmm(rots, samples[..., None])[..., 0] + g.p["means"].detach()[idx].repeat(2, 1)
            split_new = {k: v.detach()[idx].repeat(2, *([1] * (v.dim() - 1))) for k, v in g.p.items()}
            split_new["means"] = means
            split_new["log_scales"] = torch.log(s / 1.6)
            new = {k: torch.cat([new[k], split_new[k]]) for k in new}
        n_clone, n_split = int(clone.sum()), len(idx)
        g.append(new)
        n1 = len(g)
        # prune: the split originals, and the weak or oversized among the rest (new ones included)
        remove = torch.zeros(n1, dtype=torch.bool)
        remove[:n0] = split
        remove |= g.opacities < prune_opacity
        if prune_big:
            remove |= g.scales.max(dim=1).values > world_size * extent
            if screen_size > 0:
                radius = torch.cat([stats.max_radius, torch.zeros(n1 - n0)])
                remove |= radius > screen_size
        n_pruned = int(remove.sum()) - n_split
        g.keep(~remove)
    fresh = DensityStats(len(g))
    stats.grad_sum, stats.count, stats.max_radius = fresh.grad_sum, fresh.count, fresh.max_radius
    return {"cloned": n_clone, "split": n_split, "pruned": n_pruned, "gaussians": len(g)}


def reset_opacity(g: Gaussians, value: float) -> None:
    """Opacities -> min(opacity, value), their Adam moments zeroed (graphdeco's reset_opacity)."""
    with torch.no_grad():
        o = torch.clamp(g.opacities, max=value)
        g.overwrite("opacity", torch.log(o / (1 - o)))


def prune_mask(g: Gaussians, mask: Tensor, stats: DensityStats) -> int:
    """Remove the Gaussians where ``mask`` is true (keeping ``stats`` aligned); returns how many."""
    n = int(mask.sum())
    if n:
        g.keep(~mask)
        stats.grad_sum, stats.count, stats.max_radius = stats.grad_sum[~mask], stats.count[~mask], \
            stats.max_radius[~mask]
    return n
