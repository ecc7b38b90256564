"""Fused SSIM kernels (numba): one pass over the Gaussian-filtered statistics instead of a
dozen numpy temporaries. float32 arithmetic as torchmetrics does it, float64 accumulation
of the mean. Serial with the GIL released: on a 2-core machine shared with other work the
``parallel=True`` versions ran 2-3x slower than these (one straggling thread stalls each
loop), and serial kernels leave room for parallelism over views. Imported lazily."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(nogil=True, cache=True)
def products(a, b, aa, bb, ab):  # pragma: no cover - compiled
    """aa = a*a, bb = b*b, ab = a*b for (H, W, C) float32 arrays."""
    h, w, c = a.shape
    for i in range(h):
        for j in range(w):
            for k in range(c):
                x = a[i, j, k]
                y = b[i, j, k]
                aa[i, j, k] = x * x
                bb[i, j, k] = y * y
                ab[i, j, k] = x * y


@njit(nogil=True, cache=True)
def ssim_mean(mu_a, mu_b, e_aa, e_bb, e_ab, c1, c2, clamp, crop):  # pragma: no cover - compiled
    """Mean SSIM over the map cropped by ``crop`` pixels per side, from Gaussian-weighted
    means of a, b, a^2, b^2, ab ((H, W, C) float32). ``clamp``: variances at >= 0."""
    h, w, c = mu_a.shape
    c1f = np.float32(c1)
    c2f = np.float32(c2)
    two = np.float32(2.0)
    zero = np.float32(0.0)
    rows = np.zeros(h)
    for i in range(crop, h - crop):
        s = 0.0
        for j in range(crop, w - crop):
            for k in range(c):
                ma = mu_a[i, j, k]
                mb = mu_b[i, j, k]
                maa = ma * ma
                mbb = mb * mb
                mab = ma * mb
                va = e_aa[i, j, k] - maa
                vb = e_bb[i, j, k] - mbb
                cv = e_ab[i, j, k] - mab
                if clamp:
                    va = max(va, zero)
                    vb = max(vb, zero)
                s += ((two * mab + c1f) * (two * cv + c2f)) / ((maa + mbb + c1f) * (va + vb + c2f))
        rows[i] = s
    return rows.sum() / ((h - 2 * crop) * (w - 2 * crop) * c)


@njit(nogil=True, cache=True)
def masked_ssim_mean(stats, weight, c1, c2, crop):  # pragma: no cover - compiled
    """DyCheck's clamped SSIM map from partial-convolution statistics ``stats`` (H, W, 5C):
    channels [mu_a | mu_b | E a^2 | E b^2 | E ab], each C wide; returns (sum of map * weight,
    sum of weight) over the region cropped by ``crop``; weight (H, W) float32 (0 or 1), or a
    zero-size array for 'every window counts' (DyCheck's own mean)."""
    h, w, c5 = stats.shape
    c = c5 // 5
    use_weight = weight.size > 0
    c1f = np.float32(c1)
    c2f = np.float32(c2)
    two = np.float32(2.0)
    zero = np.float32(0.0)
    sums = np.zeros(h)
    counts = np.zeros(h)
    for i in range(crop, h - crop):
        s = 0.0
        n = 0.0
        for j in range(crop, w - crop):
            wt = weight[i, j] if use_weight else np.float32(1.0)
            if wt == 0:
                continue
            for k in range(c):
                ma = stats[i, j, k]
                mb = stats[i, j, c + k]
                maa = ma * ma
                mbb = mb * mb
                mab = ma * mb
                va = max(stats[i, j, 2 * c + k] - maa, zero)
                vb = max(stats[i, j, 3 * c + k] - mbb, zero)
                cv = stats[i, j, 4 * c + k] - mab
                lim = np.sqrt(va * vb)
                if cv > lim:
                    cv = lim
                elif cv < -lim:
                    cv = -lim
                s += wt * ((two * mab + c1f) * (two * cv + c2f)) / ((maa + mbb + c1f) * (va + vb + c2f))
                n += wt
        sums[i] = s
        counts[i] = n
    return sums.sum(), counts.sum()


@njit(nogil=True, cache=True)
def masked_stack(a, b, m, z):  # pragma: no cover - compiled
    """z[..., :] = [a | b | a^2 | b^2 | ab] * m for (H, W, C) a, b, (H, W) m; z is (H, W, 5C)."""
    h, w, c = a.shape
    for i in range(h):
        for j in range(w):
            mm = m[i, j]
            for k in range(c):
                x = a[i, j, k] * mm
                y = b[i, j, k] * mm
                z[i, j, k] = x
                z[i, j, c + k] = y
                z[i, j, 2 * c + k] = x * a[i, j, k]
                z[i, j, 3 * c + k] = y * b[i, j, k]
                z[i, j, 4 * c + k] = x * b[i, j, k]


@njit(nogil=True, cache=True)
def scale_by_count(x, count, ksize):  # pragma: no cover - compiled
    """In place: x[i, j, :] *= ksize / count[i, j] where count > 0.5, else 0 (partial convolution)."""
    h, w, c = x.shape
    for i in range(h):
        for j in range(w):
            n = count[i, j]
            s = np.float32(ksize) / n if n > 0.5 else np.float32(0.0)
            for k in range(c):
                x[i, j, k] *= s
