"""Numba kernels of the fast CPU compositor (forward front to back, backward back to front).

Structured like the CUDA kernels of 3DGS: Gaussians are binned into depth-sorted per-tile lists
and tiles run in parallel. Inside a tile the loop runs over the list (Gaussian-major) and visits
only the pixels inside each Gaussian's alpha >= 1/255 ellipse: for every pixel row the ellipse's
span is solved in closed form from per-Gaussian constants (widened by a safety margin), so the
per-pixel test and ``exp`` run almost only on contributing pairs instead of on every pixel of the
tile. The per-pixel semantics are exactly those of the reference (the span is a superset; the
3DGS alpha threshold, the 0.99 clamp and the 1e-4 transmittance stop are applied per pixel in the
same float operations). A Gaussian's gradient is summed over its pixels in registers and written
once per list entry; entries are reduced per Gaussian afterwards, so no atomics are needed.

Per-Gaussian feature rows ``feat`` (N, 4) hold colour (3) and camera depth; the kernels add a
fifth constant-1 channel that yields the accumulated alpha. ``consts`` carries the constants in
the input dtype, so float32 inputs run in float32 arithmetic throughout the pixel loops.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

TILE = 16
NCH = 5  # r, g, b, depth, alpha
NGRAD = 10  # per entry: d mean (2), d conic (3), d opacity, d colour (3), d depth
# consts layout
C_HALF, C_AMAX, C_AMIN, C_TMIN, C_ONE, C_ZERO = range(6)
TAU_MARGIN = 1e-3   # added to the log threshold when solving spans (float64, conservative)
PIX_MARGIN = 1e-3   # pixels added on each side of a solved span


@njit(cache=True)
def bin_tiles(order, rect, ntiles, ntx):
    """Depth-sorted per-tile lists (CSR): offsets (ntiles + 1,), ids (E,) of Gaussians in depth order."""
    counts = np.zeros(ntiles + 1, dtype=np.int64)
    for k in range(order.shape[0]):
        g = order[k]
        for ty in range(rect[g, 1], rect[g, 3]):
            for tx in range(rect[g, 0], rect[g, 2]):
                counts[ty * ntx + tx + 1] += 1
    offsets = np.cumsum(counts)
    fill = offsets[:-1].copy()
    ids = np.empty(offsets[-1], dtype=np.int64)
    for k in range(order.shape[0]):
        g = order[k]
        for ty in range(rect[g, 1], rect[g, 3]):
            for tx in range(rect[g, 0], rect[g, 2]):
                t = ty * ntx + tx
                ids[fill[t]] = g
                fill[t] += 1
    return offsets, ids


@njit(cache=True)
def assign_tiles(cost, nwork):
    """Longest-processing-time assignment of tiles to ``nwork`` workers: CSR (starts (nwork + 1,), tiles)."""
    n = cost.shape[0]
    by_cost = np.argsort(-cost, kind="mergesort")
    owner = np.empty(n, dtype=np.int64)
    load = np.zeros(nwork, dtype=np.float64)
    counts = np.zeros(nwork + 1, dtype=np.int64)
    for j in range(n):
        w = np.argmin(load)
        owner[by_cost[j]] = w
        load[w] += cost[by_cost[j]] + 1.0
        counts[w + 1] += 1
    starts = np.cumsum(counts)
    fill = starts[:-1].copy()
    tiles = np.empty(n, dtype=np.int64)
    for t in range(n):  # each worker's tiles in raster order
        w = owner[t]
        tiles[fill[w]] = t
        fill[w] += 1
    return starts, tiles


@njit(parallel=True, cache=True)
def span_params(conics, opac, visible):
    """Per-Gaussian constants (N, 5) float64 of the alpha >= 1/255 ellipse a dx^2 + 2b dx dy + c dy^2 <= 2 tau:
    tau = log(255 opacity) (<= 0: never reaches 1/255), row half-extent ry, slope b/a, and sa, sb with
    row half-width sqrt(sa - sb dy^2) (tau widened by TAU_MARGIN)."""
    n = conics.shape[0]
    out = np.zeros((n, 5), dtype=np.float64)
    for g in prange(n):
        o = np.float64(opac[g])
        if not visible[g] or o * 255.0 <= 1.0:
            continue
        a = np.float64(conics[g, 0])
        b = np.float64(conics[g, 1])
        c = np.float64(conics[g, 2])
        det = a * c - b * b
        if a <= 0.0 or det <= 0.0:
            continue
        tau = math.log(255.0 * o)
        ts = tau + TAU_MARGIN
        out[g, 0] = tau
        out[g, 1] = math.sqrt(2.0 * ts * a / det) + PIX_MARGIN
        out[g, 2] = b / a
        out[g, 3] = 2.0 * ts / a
        out[g, 4] = det / (a * a)
    return out


@njit(cache=True, inline="always")
def _ceil(x):
    i = int(x)
    return i + 1 if i < x else i


@njit(cache=True, inline="always")
def _floor(x):
    i = int(x)
    return i - 1 if i > x else i


@njit(cache=True)
def _forward_tile(t, width, height, ntx, offsets, ids, means2d, conics, opac, span, feat, bg, centres, consts,
                  out, t_final, n_contrib):
    half = consts[C_HALF]
    amax = consts[C_AMAX]
    amin = consts[C_AMIN]
    tmin = consts[C_TMIN]
    one = consts[C_ONE]
    zero = consts[C_ZERO]
    tx = t % ntx
    ty = t // ntx
    x0 = tx * TILE
    y0 = ty * TILE
    x1 = min(x0 + TILE, width)
    y1 = min(y0 + TILE, height)
    trans = np.empty(TILE * TILE, dtype=feat.dtype)   # transmittance; negated once the pixel is done
    acc = np.empty((TILE * TILE, NCH), dtype=feat.dtype)
    last = np.zeros(TILE * TILE, dtype=np.int32)
    for p in range(TILE * TILE):
        trans[p] = one
        for ch in range(NCH):
            acc[p, ch] = zero
    active = (x1 - x0) * (y1 - y0)
    start = offsets[t]
    for k in range(start, offsets[t + 1]):
        if active == 0:
            break
        g = ids[k]
        tau = span[g, 0]
        if tau <= 0.0:
            continue
        mx = means2d[g, 0]
        my = means2d[g, 1]
        a = conics[g, 0]
        b = conics[g, 1]
        c = conics[g, 2]
        o = opac[g]
        f0 = feat[g, 0]
        f1 = feat[g, 1]
        f2 = feat[g, 2]
        f3 = feat[g, 3]
        pmin = -(tau + TAU_MARGIN)  # power below this cannot reach alpha 1/255: skip exp
        ry = span[g, 1]
        slope = span[g, 2]
        sa = span[g, 3]
        sb = span[g, 4]
        r0 = max(y0, _ceil(my - ry - 0.5))
        r1 = min(y1, _floor(my + ry - 0.5) + 1)
        for py in range(r0, r1):
            dy = my - centres[py]
            ddy = np.float64(dy)
            hw = math.sqrt(max(sa - sb * ddy * ddy, 0.0)) + PIX_MARGIN
            cx = mx + slope * ddy - 0.5
            q0 = max(x0, _ceil(cx - hw))
            q1 = min(x1, _floor(cx + hw) + 1)
            row = (py - y0) * TILE - x0
            for px in range(q0, q1):
                p = row + px
                tp = trans[p]
                if tp < zero:
                    continue
                dx = mx - centres[px]
                power = -half * (a * dx * dx + c * dy * dy) - b * dx * dy
                if power > zero or power < pmin:
                    continue
                al = min(amax, o * math.exp(power))
                if al < amin:
                    continue
                test_t = tp * (one - al)
                if test_t < tmin:
                    trans[p] = -tp
                    active -= 1
                    continue
                w = al * tp
                acc[p, 0] += f0 * w
                acc[p, 1] += f1 * w
                acc[p, 2] += f2 * w
                acc[p, 3] += f3 * w
                acc[p, 4] += w
                trans[p] = test_t
                last[p] = k - start + 1
    for py in range(y0, y1):
        for px in range(x0, x1):
            p = (py - y0) * TILE + (px - x0)
            tp = abs(trans[p])
            out[py, px, 0] = acc[p, 0] + tp * bg[0]
            out[py, px, 1] = acc[p, 1] + tp * bg[1]
            out[py, px, 2] = acc[p, 2] + tp * bg[2]
            out[py, px, 3] = acc[p, 3]
            out[py, px, 4] = acc[p, 4]
            t_final[py, px] = tp
            n_contrib[py, px] = last[p]


@njit(parallel=True, cache=True)
def forward_kernel(width, height, ntx, offsets, ids, work_starts, work_tiles, means2d, conics, opac, span, feat,
                   bg, centres, consts, out, t_final, n_contrib):
    """Composite front to back, tiles split over workers by ``work_starts``/``work_tiles``.

    out (H, W, 5) receives colour over ``bg`` (3), depth, alpha; t_final (H, W) the final
    transmittance; n_contrib (H, W) int32 one past the tile-list position of the last Gaussian
    a pixel used (0 = none).
    """
    for w in prange(work_starts.shape[0] - 1):
        for j in range(work_starts[w], work_starts[w + 1]):
            _forward_tile(work_tiles[j], width, height, ntx, offsets, ids, means2d, conics, opac, span, feat, bg,
                          centres, consts, out, t_final, n_contrib)


@njit(cache=True)
def _backward_tile(t, width, height, ntx, offsets, ids, means2d, conics, opac, span, feat, bg, centres, consts,
                   t_final, n_contrib, grad_out, grad_entries):
    half = consts[C_HALF]
    amax = consts[C_AMAX]
    amin = consts[C_AMIN]
    one = consts[C_ONE]
    zero = consts[C_ZERO]
    tx = t % ntx
    ty = t // ntx
    x0 = tx * TILE
    y0 = ty * TILE
    x1 = min(x0 + TILE, width)
    y1 = min(y0 + TILE, height)
    start = offsets[t]
    trans = np.ones(TILE * TILE, dtype=feat.dtype)
    suffix = np.zeros(TILE * TILE, dtype=feat.dtype)   # sum over later Gaussians of (f . g) w
    bgterm = np.zeros(TILE * TILE, dtype=feat.dtype)   # T_final (bg . g)
    gpix = np.zeros((TILE * TILE, NCH), dtype=feat.dtype)
    last = np.zeros(TILE * TILE, dtype=np.int32)
    max_last = 0
    for py in range(y0, y1):
        for px in range(x0, x1):
            p = (py - y0) * TILE + (px - x0)
            trans[p] = t_final[py, px]
            for ch in range(NCH):
                gpix[p, ch] = grad_out[py, px, ch]
            bgterm[p] = t_final[py, px] * (bg[0] * gpix[p, 0] + bg[1] * gpix[p, 1] + bg[2] * gpix[p, 2])
            last[p] = n_contrib[py, px]
            max_last = max(max_last, last[p])
    for kk in range(max_last - 1, -1, -1):
        k = start + kk
        g = ids[k]
        tau = span[g, 0]
        if tau <= 0.0:
            continue
        mx = means2d[g, 0]
        my = means2d[g, 1]
        a = conics[g, 0]
        b = conics[g, 1]
        c = conics[g, 2]
        o = opac[g]
        f0 = feat[g, 0]
        f1 = feat[g, 1]
        f2 = feat[g, 2]
        f3 = feat[g, 3]
        d_mx = zero
        d_my = zero
        d_a = zero
        d_b = zero
        d_c = zero
        d_o = zero
        d_f0 = zero
        d_f1 = zero
        d_f2 = zero
        d_f3 = zero
        pmin = -(tau + TAU_MARGIN)
        ry = span[g, 1]
        slope = span[g, 2]
        sa = span[g, 3]
        sb = span[g, 4]
        r0 = max(y0, _ceil(my - ry - 0.5))
        r1 = min(y1, _floor(my + ry - 0.5) + 1)
        for py in range(r0, r1):
            dy = my - centres[py]
            ddy = np.float64(dy)
            hw = math.sqrt(max(sa - sb * ddy * ddy, 0.0)) + PIX_MARGIN
            cx = mx + slope * ddy - 0.5
            q0 = max(x0, _ceil(cx - hw))
            q1 = min(x1, _floor(cx + hw) + 1)
            row = (py - y0) * TILE - x0
            for px in range(q0, q1):
                p = row + px
                if kk >= last[p]:
                    continue
                dx = mx - centres[px]
                power = -half * (a * dx * dx + c * dy * dy) - b * dx * dy
                if power > zero or power < pmin:
                    continue
                gauss = math.exp(power)
                raw = o * gauss
                al = min(amax, raw)
                if al < amin:
                    continue
                inv = one / (one - al)
                ti = trans[p] * inv
                trans[p] = ti
                w = al * ti
                g0 = gpix[p, 0]
                g1 = gpix[p, 1]
                g2 = gpix[p, 2]
                g3 = gpix[p, 3]
                fdot = f0 * g0 + f1 * g1 + f2 * g2 + f3 * g3 + gpix[p, 4]
                d_f0 += w * g0
                d_f1 += w * g1
                d_f2 += w * g2
                d_f3 += w * g3
                d_al = ti * fdot - (suffix[p] + bgterm[p]) * inv
                suffix[p] += fdot * w
                if raw <= amax:
                    d_o += gauss * d_al
                    d_pow = al * d_al
                    d_a -= half * dx * dx * d_pow
                    d_c -= half * dy * dy * d_pow
                    d_b -= dx * dy * d_pow
                    d_mx -= (a * dx + b * dy) * d_pow
                    d_my -= (c * dy + b * dx) * d_pow
        grad_entries[k, 0] = d_mx
        grad_entries[k, 1] = d_my
        grad_entries[k, 2] = d_a
        grad_entries[k, 3] = d_b
        grad_entries[k, 4] = d_c
        grad_entries[k, 5] = d_o
        grad_entries[k, 6] = d_f0
        grad_entries[k, 7] = d_f1
        grad_entries[k, 8] = d_f2
        grad_entries[k, 9] = d_f3


@njit(parallel=True, cache=True)
def backward_kernel(width, height, ntx, offsets, ids, work_starts, work_tiles, means2d, conics, opac, span, feat,
                    bg, centres, consts, t_final, n_contrib, grad_out, grad_entries):
    """Back-to-front gradients per tile-list entry.

    grad_out (H, W, 5): dL/d(colour, depth, alpha). grad_entries (E, 10), zero-initialised, receives
    per entry dL/d(mean u, mean v, conic a, b, c, opacity, r, g, b, depth) summed over the entry's tile.
    """
    for w in prange(work_starts.shape[0] - 1):
        for j in range(work_starts[w], work_starts[w + 1]):
            _backward_tile(work_tiles[j], width, height, ntx, offsets, ids, means2d, conics, opac, span, feat, bg,
                           centres, consts, t_final, n_contrib, grad_out, grad_entries)


@njit(cache=True)
def reduce_entries(ids, grad_entries, n):
    """Sum per-entry gradients (E, 10) into per-Gaussian gradients (n, 10)."""
    out = np.zeros((n, grad_entries.shape[1]), dtype=grad_entries.dtype)
    for k in range(ids.shape[0]):
        g = ids[k]
        for j in range(grad_entries.shape[1]):
            out[g, j] += grad_entries[k, j]
    return out
