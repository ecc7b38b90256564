"""Numba kernels of the fast CPU compositor (forward front to back, backward back to front).

Structured like the CUDA kernels of 3DGS: Gaussians are binned into depth-sorted lists and the
lists run in parallel (balanced over workers by list length). The per-pixel rules are exactly the
reference's, with its 16x16 tiles: a Gaussian reaches only the pixels of the tiles its 3-sigma box
overlaps. What differs is how little work finds the contributing pairs:

- Work units are 64x16 pixels (four tiles side by side), so a Gaussian spanning tiles horizontally
  is set up once per unit row instead of once per tile row.
- Inside a unit the loop runs over the list (Gaussian-major) and visits only the pixels inside
  each Gaussian's alpha >= 1/255 ellipse: each pixel row's span is solved in closed form from
  per-Gaussian constants (widened by a safety margin, so it is a superset) and clipped to the
  Gaussian's tiles. Pixel tests are then almost only contributing pairs, instead of every pixel
  of the tile testing the whole list.
- G = exp(power) is evaluated by exact float64 recurrences: along a row G(x+1) = G(x) R(x),
  R(x+1) = R(x) exp(-a), and from row to row through an anchor that follows the span starts, so
  ``exp`` runs about once per Gaussian and work unit instead of once per pixel. G is clamped to 1
  against rounding (the reference's "power > 0" skip cannot trigger for the dilated, positive
  definite conic) and rounded to the input dtype before alpha = min(0.99, o G) is formed.
- The forward pass stores each row's span and (G, R) at its start; the backward pass replays them,
  so it repeats no span solving and no ``exp``, and forward and backward agree on every decision.
- The 1/255 alpha threshold, the 0.99 clamp and the 1e-4 transmittance stop are applied per pixel.
  A Gaussian's gradient is summed over its pixels in registers and written once per list entry;
  entries are reduced per Gaussian afterwards, so no atomics are needed.

Per-Gaussian feature rows ``feat`` (N, 4) hold colour (3) and camera depth; the kernels add a
fifth constant-1 channel that yields the accumulated alpha. ``consts`` carries the constants in
the input dtype, so float32 inputs run in float32 arithmetic in the compositing.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

TILE = 16
UNIT = 64   # work units are UNIT x TILE pixels (four tiles side by side): fewer row set-ups per Gaussian
UPIX = UNIT * TILE
NCH = 5  # r, g, b, depth, alpha
NGRAD = 10  # per entry: d mean (2), d conic (3), d opacity, d colour (3), d depth
# consts layout
C_HALF, C_AMAX, C_AMIN, C_TMIN, C_ONE, C_ZERO = range(6)
TAU_MARGIN = 1e-3   # added to the log threshold when solving spans (float64, conservative)
PIX_MARGIN = 1e-3   # pixels added on each side of a solved span


@njit(cache=True)
def bin_tiles(order, rect, nunits, nux):
    """Depth-sorted per-unit lists (CSR): offsets (nunits + 1,), ids (E,) of Gaussians in depth order.

    A Gaussian is listed in every work unit (UNIT x TILE pixels) that holds one of its tiles."""
    per = UNIT // TILE
    counts = np.zeros(nunits + 1, dtype=np.int64)
    for k in range(order.shape[0]):
        g = order[k]
        for ty in range(rect[g, 1], rect[g, 3]):
            for ux in range(rect[g, 0] // per, (rect[g, 2] - 1) // per + 1):
                counts[ty * nux + ux + 1] += 1
    offsets = np.cumsum(counts)
    fill = offsets[:-1].copy()
    ids = np.empty(offsets[-1], dtype=np.int64)
    for k in range(order.shape[0]):
        g = order[k]
        for ty in range(rect[g, 1], rect[g, 3]):
            for ux in range(rect[g, 0] // per, (rect[g, 2] - 1) // per + 1):
                t = ty * nux + ux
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


@njit(cache=True)
def span_params(conics, opac, visible):
    """Per-Gaussian constants (N, 10) float64 of the alpha >= 1/255 ellipse a dx^2 + 2b dx dy + c dy^2 <= 2 tau:
    tau = log(255 opacity) (<= 0: never reaches 1/255), row half-extent ry, slope b/a, and sa, sb with
    row half-width sqrt(sa - sb dy^2) (tau widened by TAU_MARGIN); then exp(-a), exp(a), exp(-b), exp(b),
    exp(-c) for the recurrences that evaluate G = exp(power) pixel by pixel."""
    n = conics.shape[0]
    out = np.zeros((n, 10), dtype=np.float64)
    for g in range(n):  # serial on purpose: cheap, and every parallel region costs a barrier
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
        out[g, 5] = math.exp(-a)   # ratios of the row/column recurrences of G (see _forward_tile)
        out[g, 6] = math.exp(a)
        out[g, 7] = math.exp(-b)
        out[g, 8] = math.exp(b)
        out[g, 9] = math.exp(-c)
    return out


@njit(cache=True, inline="always")
def _cast(x, like):
    """x converted to the type of ``like``."""
    return type(like)(x)


@njit(cache=True, inline="always")
def _ceil(x):
    i = int(x)
    return i + 1 if i < x else i


@njit(cache=True, inline="always")
def _floor(x):
    i = int(x)
    return i - 1 if i > x else i


@njit(cache=True, inline="always")
def _row_range(my, ry, y0, y1):
    """Pixel rows [r0, r1) of the tile rows [y0, y1) that the ellipse (row half-extent ry) can reach."""
    return max(y0, _ceil(my - ry - 0.5)), min(y1, _floor(my + ry - 0.5) + 1)


@njit(cache=True)
def entry_rows(offsets, ids, means2d, span, nux, height):
    """Number of pixel rows each list entry visits (E,): the size of its row records."""
    out = np.zeros(ids.shape[0], dtype=np.int64)
    for t in range(offsets.shape[0] - 1):
        y0 = (t // nux) * TILE
        y1 = min(y0 + TILE, height)
        for k in range(offsets[t], offsets[t + 1]):
            g = ids[k]
            if span[g, 0] > 0.0:
                r0, r1 = _row_range(means2d[g, 1], span[g, 1], y0, y1)
                out[k] = max(r1 - r0, 0)
    return out


@njit(cache=True)
def _forward_tile(t, width, height, nux, offsets, ids, rect, means2d, conics, opac, span, feat, bg, centres, consts,
                  row_off, rows_q, rows_g, out, t_final, n_contrib):
    amax = consts[C_AMAX]
    amin = consts[C_AMIN]
    tmin = consts[C_TMIN]
    one = consts[C_ONE]
    zero = consts[C_ZERO]
    x0 = (t % nux) * UNIT
    y0 = (t // nux) * TILE
    x1 = min(x0 + UNIT, width)
    y1 = min(y0 + TILE, height)
    trans = np.empty(UPIX, dtype=feat.dtype)   # transmittance; negated once the pixel is done
    acc = np.empty((UPIX, NCH), dtype=feat.dtype)
    last = np.zeros(UPIX, dtype=np.int32)
    for p in range(UPIX):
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
        ad = np.float64(a)
        bd = np.float64(b)
        cd = np.float64(c)
        qa, iqa, qb, iqb, qc = span[g, 5], span[g, 6], span[g, 7], span[g, 8], span[g, 9]
        slope = span[g, 2]
        sa = span[g, 3]
        sb = span[g, 4]
        gx0 = max(x0, rect[g, 0] * TILE)   # the Gaussian reaches only the pixels of its own tiles
        gx1 = min(x1, rect[g, 2] * TILE)
        r0, r1 = _row_range(my, span[g, 1], y0, y1)
        j = row_off[k]
        # Anchor: G = exp(P) at pixel (ax, py) with its ratios to the right (rx, irx = 1 / rx) and below (ry),
        # where P(dx, dy) = -(a dx^2 + 2 b dx dy + c dy^2) / 2. Stepping right multiplies G by rx, rx by
        # exp(-a) and ry by exp(-b); stepping down multiplies G by ry, ry by exp(-c) and rx by exp(-b). The
        # anchor follows the span starts, so ``exp`` runs only at the first row and where the anchor would
        # have to travel far (or G became tiny), not twice per row.
        anchored = False
        ax = 0
        ga = 0.0
        rx = 0.0
        irx = 0.0
        ry = 0.0
        for py in range(r0, r1):
            dy = my - centres[py]
            ddy = np.float64(dy)
            if anchored:
                ga *= ry
                rx *= qb
                irx *= iqb
                ry *= qc
            hw = math.sqrt(max(sa - sb * ddy * ddy, 0.0)) + PIX_MARGIN
            cx = mx + slope * ddy - 0.5
            q0 = max(gx0, _ceil(cx - hw))
            q1 = min(gx1, _floor(cx + hw) + 1)
            if q1 <= q0:
                q1 = q0
            rows_q[j, 0] = q0
            rows_q[j, 1] = q1
            if q1 == q0:
                j += 1
                continue
            if anchored and abs(q0 - ax) <= 8 and ga > 1e-30:
                while ax < q0:
                    ga *= rx
                    rx *= qa
                    irx *= iqa
                    ry *= qb
                    ax += 1
                while ax > q0:
                    rx *= iqa
                    irx *= qa
                    ga *= irx
                    ry *= iqb
                    ax -= 1
            else:
                dx0 = np.float64(mx) - (q0 + 0.5)
                ga = math.exp(-0.5 * (ad * dx0 * dx0 + cd * ddy * ddy) - bd * dx0 * ddy)
                rx = math.exp(ad * dx0 - 0.5 * ad + bd * ddy)
                irx = 1.0 / rx
                ry = math.exp(cd * ddy - 0.5 * cd + bd * dx0)
                ax = q0
                anchored = True
            gd = ga
            rd = rx
            rows_g[j, 0] = gd
            rows_g[j, 1] = rd
            j += 1
            row = (py - y0) * UNIT - x0
            for px in range(q0, q1):
                p = row + px
                gauss = gd
                gd *= rd
                rd *= qa
                tp = trans[p]
                if tp < zero:
                    continue
                al = min(amax, o * _cast(min(gauss, 1.0), one))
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
            p = (py - y0) * UNIT + (px - x0)
            tp = abs(trans[p])
            out[py, px, 0] = acc[p, 0] + tp * bg[0]
            out[py, px, 1] = acc[p, 1] + tp * bg[1]
            out[py, px, 2] = acc[p, 2] + tp * bg[2]
            out[py, px, 3] = acc[p, 3]
            out[py, px, 4] = acc[p, 4]
            t_final[py, px] = tp
            n_contrib[py, px] = last[p]


@njit(parallel=True, cache=True)
def forward_kernel(width, height, nux, offsets, ids, work_starts, work_tiles, rect, means2d, conics, opac, span,
                   feat, bg, centres, consts, row_off, rows_q, rows_g, out, t_final, n_contrib):
    """Composite front to back, work units split over workers by ``work_starts``/``work_tiles``.

    out (H, W, 5) receives colour over ``bg`` (3), depth, alpha; t_final (H, W) the final
    transmittance; n_contrib (H, W) int32 one past the tile-list position of the last Gaussian
    a pixel used (0 = none). Row records (span start and end ``rows_q`` (R, 2), G and its ratio at the
    span start ``rows_g`` (R, 2)) are written from ``row_off`` (E,) on, for the backward pass.
    """
    for w in prange(work_starts.shape[0] - 1):
        for j in range(work_starts[w], work_starts[w + 1]):
            _forward_tile(work_tiles[j], width, height, nux, offsets, ids, rect, means2d, conics, opac, span, feat,
                          bg, centres, consts, row_off, rows_q, rows_g, out, t_final, n_contrib)


@njit(cache=True)
def _backward_tile(t, width, height, nux, offsets, ids, rect, means2d, conics, opac, span, feat, bg, centres,
                   consts, row_off, rows_q, rows_g, t_final, n_contrib, grad_out, grad_entries):
    half = consts[C_HALF]
    amax = consts[C_AMAX]
    amin = consts[C_AMIN]
    one = consts[C_ONE]
    zero = consts[C_ZERO]
    x0 = (t % nux) * UNIT
    y0 = (t // nux) * TILE
    x1 = min(x0 + UNIT, width)
    y1 = min(y0 + TILE, height)
    start = offsets[t]
    trans = np.ones(UPIX, dtype=feat.dtype)
    suffix = np.zeros(UPIX, dtype=feat.dtype)   # sum over later Gaussians of (f . g) w
    bgterm = np.zeros(UPIX, dtype=feat.dtype)   # T_final (bg . g)
    gpix = np.zeros((UPIX, NCH), dtype=feat.dtype)
    last = np.zeros(UPIX, dtype=np.int32)
    max_last = 0
    for py in range(y0, y1):
        for px in range(x0, x1):
            p = (py - y0) * UNIT + (px - x0)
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
        qa = span[g, 5]
        r0, r1 = _row_range(my, span[g, 1], y0, y1)
        for py in range(r0, r1):
            j = row_off[k] + py - r0
            q0 = rows_q[j, 0]
            q1 = rows_q[j, 1]
            if q1 == q0:
                continue
            gd = rows_g[j, 0]
            rd = rows_g[j, 1]
            dy = my - centres[py]
            row = (py - y0) * UNIT - x0
            for px in range(q0, q1):
                p = row + px
                g64 = gd
                gd *= rd
                rd *= qa
                if kk >= last[p]:
                    continue
                dx = mx - centres[px]
                gauss = _cast(min(g64, 1.0), one)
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
def backward_kernel(width, height, nux, offsets, ids, work_starts, work_tiles, rect, means2d, conics, opac, span,
                    feat, bg, centres, consts, row_off, rows_q, rows_g, t_final, n_contrib, grad_out, grad_entries):
    """Back-to-front gradients per tile-list entry.

    grad_out (H, W, 5): dL/d(colour, depth, alpha). grad_entries (E, 10), zero-initialised, receives
    per entry dL/d(mean u, mean v, conic a, b, c, opacity, r, g, b, depth) summed over the entry's tile.
    """
    for w in prange(work_starts.shape[0] - 1):
        for j in range(work_starts[w], work_starts[w + 1]):
            _backward_tile(work_tiles[j], width, height, nux, offsets, ids, rect, means2d, conics, opac, span, feat,
                           bg, centres, consts, row_off, rows_q, rows_g, t_final, n_contrib, grad_out, grad_entries)


@njit(cache=True)
def reduce_entries(ids, grad_entries, n):
    """Sum per-entry gradients (E, 10) into per-Gaussian gradients (n, 10)."""
    out = np.zeros((n, grad_entries.shape[1]), dtype=grad_entries.dtype)
    for k in range(ids.shape[0]):
        g = ids[k]
        for j in range(grad_entries.shape[1]):
            out[g, j] += grad_entries[k, j]
    return out
