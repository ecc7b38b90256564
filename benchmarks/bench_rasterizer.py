"""Forward + backward time of the Gaussian rasterizer backends on random scenes (CPU).

Scene: N random Gaussians in a box 2-5 m in front of a 60 degree camera (``random_box_scene``: scales
1-4 cm, opacities 0.05-0.95, SH degree 3). Timed per call: ``rasterize`` (projection, SH, compositing)
plus ``backward()`` of a fixed random weighting of colour, depth and alpha down to the leaf tensors.
Compared in the same run:

- ``numba``: the fast CPU backend;
- ``pairs+compile``: the fastest pure-PyTorch formulation we know (defined below, benchmark only):
  enumerate just the pixel-Gaussian pairs inside each alpha >= 1/255 ellipse, sort them by pixel and
  depth, composite with a segmented cumulative sum of log(1 - alpha), autograd backward; the
  differentiable part is ``torch.compile``d (its first-call compile time is reported separately);
- ``reference``: the plain per-tile torch reference (``backend="torch"``).

Every baseline's outputs are checked against the reference. Median of ``--repeats`` calls after one
warm-up call.

    .venv/bin/python benchmarks/bench_rasterizer.py [--threads 2] [--repeats 7] [--no-compile]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time

import numba
import torch

from baselines.gs.rasterizer import eval_sh, project, rasterize
from baselines.gs.rasterizer.projection import TILE, camera_center
from baselines.gs.rasterizer.scenes import look_camera, random_box_scene

SIZES = ((128, 96, 5000), (256, 192, 20000), (512, 384, 50000))


def _pairs_composite(means2d, conics, colors, opacities, depths, gid, px, py, pix, seg_first, background, npix: int):
    """Differentiable part of the pixel-pair rasterizer; pairs sorted by pixel, then depth."""
    m = means2d[gid]
    con = conics[gid]
    dx = m[:, 0] - (px + 0.5)
    dy = m[:, 1] - (py + 0.5)
    power = -0.5 * (con[:, 0] * dx * dx + con[:, 2] * dy * dy) - con[:, 1] * dx * dy
    alpha = torch.clamp(opacities[gid] * torch.exp(power), max=0.99)
    log1m = torch.log1p(-alpha)
    excl = torch.cumsum(log1m.double(), 0) - log1m.double()     # float64: the running sum spans all pairs
    log_t = (excl - excl[seg_first]).to(alpha.dtype)              # log transmittance before the pair
    keep = ((log_t + log1m) >= math.log(1e-4)).to(alpha.dtype).detach()   # the 3DGS T < 1e-4 stop
    w = alpha * torch.exp(log_t) * keep
    feats = torch.cat([colors[gid], depths[gid, None], torch.ones_like(depths[gid, None])], dim=1)
    out = torch.zeros(npix, 5, dtype=alpha.dtype).index_add(0, pix, w[:, None] * feats)
    t_final = torch.exp(torch.zeros(npix, dtype=alpha.dtype).index_add(0, pix, log1m * keep))
    color = out[:, :3] + t_final[:, None] * background
    return color, out[:, 3], out[:, 4]


def _pairs(proj, opacities, width: int, height: int):
    """Pixel-Gaussian pairs with alpha >= 1/255 (within each Gaussian's 3DGS tile range), sorted by (pixel, depth)."""
    ids = proj.order
    m = proj.means2d.detach()[ids]
    con = proj.conics.detach()[ids]
    o = opacities.detach()[ids]
    rect = proj.tile_rect[ids].long()
    tau = torch.log(255.0 * o).clamp_min(0)
    detc = con[:, 0] * con[:, 2] - con[:, 1] ** 2
    rx = torch.sqrt(2 * tau * con[:, 2] / detc) + 1e-3
    ry = torch.sqrt(2 * tau * con[:, 0] / detc) + 1e-3
    x0 = torch.maximum(torch.ceil(m[:, 0] - rx - 0.5).long(), rect[:, 0] * TILE).clamp_min(0)
    x1 = torch.minimum(torch.floor(m[:, 0] + rx - 0.5).long() + 1, (rect[:, 2] * TILE).clamp_max(width))
    y0 = torch.maximum(torch.ceil(m[:, 1] - ry - 0.5).long(), rect[:, 1] * TILE).clamp_min(0)
    y1 = torch.minimum(torch.floor(m[:, 1] + ry - 0.5).long() + 1, (rect[:, 3] * TILE).clamp_max(height))
    bw = (x1 - x0).clamp_min(0)
    counts = bw * (y1 - y0).clamp_min(0)
    local_g = torch.repeat_interleave(torch.arange(ids.numel()), counts)
    start = torch.cumsum(counts, 0) - counts
    j = torch.arange(local_g.numel()) - start[local_g]
    px = x0[local_g] + j % bw[local_g]
    py = y0[local_g] + j // bw[local_g]
    dx = m[local_g, 0] - (px + 0.5)
    dy = m[local_g, 1] - (py + 0.5)
    c = con[local_g]
    power = -0.5 * (c[:, 0] * dx * dx + c[:, 2] * dy * dy) - c[:, 1] * dx * dy
    ok = (power <= 0) & (torch.clamp(o[local_g] * torch.exp(power), max=0.99) >= 1.0 / 255.0)
    gid, px, py = ids[local_g[ok]], px[ok], py[ok]
    pix = py * width + px
    pix, perm = torch.sort(pix, stable=True)                     # stable: keeps depth order within a pixel
    gid, px, py = gid[perm], px[perm], py[perm]
    first = torch.ones_like(pix, dtype=torch.bool)
    first[1:] = pix[1:] != pix[:-1]
    seg_first = torch.cummax(torch.where(first, torch.arange(pix.numel()), 0), 0).values
    return gid, px.to(m.dtype), py.to(m.dtype), pix, seg_first


def rasterize_pairs(composite, means, quats, scales, opacities, sh, viewmat, K, width, height, sh_degree, background):
    """Pure-PyTorch pixel-pair rasterizer (same semantics as the reference): color (H, W, 3), depth, alpha."""
    proj = project(means, quats, scales, viewmat, K, width, height)
    dirs = means - camera_center(viewmat)
    colors = eval_sh(sh, dirs / dirs.norm(dim=-1, keepdim=True), sh_degree)
    with torch.no_grad():
        gid, px, py, pix, seg_first = _pairs(proj, opacities, width, height)
    color, depth, alpha = composite(proj.means2d, proj.conics, colors, opacities, proj.depths, gid, px, py, pix,
                                    seg_first, background, width * height)
    return color.reshape(height, width, 3), depth.reshape(height, width), alpha.reshape(height, width), gid.numel()


def _timed(fn, repeats: int) -> tuple[float, float, float, object]:
    """(first-call seconds, median wall seconds and median CPU seconds (all threads) of the next ``repeats``
    calls, last result)."""
    t = time.perf_counter()
    res = fn()
    first = time.perf_counter() - t
    wall, cpu = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        res = fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return first, statistics.median(wall), statistics.median(cpu), res


def _max_rel_dev(got, ref) -> float:
    return max((a - b).abs().max().item() / max(b.abs().max().item(), 1e-12) for a, b in zip(got, ref, strict=True))


def measure(width: int, height: int, n: int, composite, repeats: int, reference_repeats: int) -> tuple:
    """Time the three rasterizers on one random scene; returns the table row and the deviations."""
    scene = {k: v.requires_grad_() for k, v in random_box_scene(n, seed=0).items()}
    vm, K = look_camera(width, height)
    bg = torch.tensor([0.2, 0.3, 0.4])
    g = torch.Generator().manual_seed(1)
    wc, wd, wa = (torch.randn(height, width, 3, generator=g), torch.randn(height, width, generator=g),
                  torch.randn(height, width, generator=g))

    def step(render):
        for v in scene.values():
            v.grad = None
        color, depth, alpha, *extra = render()
        ((color * wc).sum() + (depth * wd).sum() + (alpha * wa).sum()).backward()
        return (color.detach(), depth.detach(), alpha.detach(), scene["means"].grad.clone(), *extra)

    def ours(backend):
        def render():
            out = rasterize(**scene, viewmat=vm, K=K, width=width, height=height, sh_degree=3, background=bg,
                            backend=backend)
            return out.color, out.depth, out.alpha
        return render

    def pairs():
        return rasterize_pairs(composite, **scene, viewmat=vm, K=K, width=width, height=height, sh_degree=3,
                               background=bg)

    first_nb, t_nb, c_nb, r_nb = _timed(lambda: step(ours("numba")), repeats)
    first_pp, t_pp, c_pp, r_pp = _timed(lambda: step(pairs), repeats)
    _, t_ref, c_ref, r_ref = _timed(lambda: step(ours("torch")), reference_repeats)
    return {"size": f"{width}x{height}", "n": n, "pairs": r_pp[4], "wall": (t_ref, t_pp, t_nb),
            "cpu": (c_ref, c_pp, c_nb), "first": (first_pp, first_nb),
            "dev": (_max_rel_dev(r_nb, r_ref), _max_rel_dev(r_pp[:4], r_ref))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--reference-repeats", type=int, default=3)
    ap.add_argument("--no-compile", action="store_true", help="run the pixel-pair baseline eagerly")
    ap.add_argument("--sizes", default="0,1,2", help="indices into the sizes 128x96/5k, 256x192/20k, 512x384/50k")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    numba.set_num_threads(args.threads)
    composite = _pairs_composite if args.no_compile else torch.compile(_pairs_composite, dynamic=False)
    pairs_name = "pairs" if args.no_compile else "pairs+compile"
    rows = []
    for idx in (int(i) for i in args.sizes.split(",")):
        r = measure(*SIZES[idx], composite, args.repeats, args.reference_repeats)
        rows.append(r)
        (t_ref, t_pp, t_nb), (c_ref, c_pp, c_nb) = r["wall"], r["cpu"]
        print(f"{r['size']}/{r['n']}: wall (CPU) reference {t_ref:.3f}s ({c_ref:.3f}), {pairs_name} {t_pp:.4f}s "
              f"({c_pp:.4f}), numba {t_nb:.4f}s ({c_nb:.4f}); first calls: {pairs_name} {r['first'][0]:.1f}s, "
              f"numba {r['first'][1]:.2f}s; max rel. deviation from the reference: numba {r['dev'][0]:.1e}, "
              f"{pairs_name} {r['dev'][1]:.1e}; load average {os.getloadavg()[0]:.1f}", flush=True)

    print(f"\nforward+backward per view, median wall time ({args.threads} threads; CPU seconds of all threads in "
          f"brackets), torch {torch.__version__}, numba {numba.__version__}\n")
    print(f"| image / Gaussians | pairs | reference (torch) | {pairs_name} | numba | reference / numba "
          f"| {pairs_name} / numba |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        (t_ref, t_pp, t_nb), (c_ref, c_pp, c_nb) = r["wall"], r["cpu"]
        print(f"| {r['size']} / {r['n'] // 1000}k | {r['pairs'] / 1e6:.2f} M | {t_ref:.2f} s ({c_ref:.2f}) | "
              f"{t_pp * 1e3:.0f} ms ({c_pp * 1e3:.0f}) | {t_nb * 1e3:.1f} ms ({c_nb * 1e3:.1f}) | "
              f"{t_ref / t_nb:.0f}x | {t_pp / t_nb:.1f}x |")

if __name__ == "__main__":
    main()
