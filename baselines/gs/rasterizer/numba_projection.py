"""Numba kernels for the EWA projection and SH colours (forward and hand-written backward), one Gaussian per
iteration, float64 arithmetic inside. Same mathematics as ``projection.project`` and ``sh.eval_sh`` (the torch
versions are the reference these are tested against); the per-Gaussian loop avoids the many small tensor ops
that make the torch version cost more than the rasterization itself at 10^4 Gaussians.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from baselines.gs.rasterizer.sh import C0, C1, C2, C3

TILE = 16


@njit(cache=True, inline="always")
def _basis(x, y, z):
    xx, yy, zz = x * x, y * y, z * z
    return (C0, -C1 * y, C1 * z, -C1 * x,
            C2[0] * x * y, C2[1] * y * z, C2[2] * (2.0 * zz - xx - yy), C2[3] * x * z, C2[4] * (xx - yy),
            C3[0] * y * (3.0 * xx - yy), C3[1] * x * y * z, C3[2] * y * (4.0 * zz - xx - yy),
            C3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy), C3[4] * x * (4.0 * zz - xx - yy),
            C3[5] * z * (xx - yy), C3[6] * x * (xx - 3.0 * yy))


@njit(cache=True, inline="always")
def _db(sh, i, k, nb, gc0, gc1, gc2):
    """dL/d(basis k) = sum over channels of coefficient * colour gradient (0 beyond the active degree)."""
    if k >= nb:
        return 0.0
    return np.float64(sh[i, k, 0]) * gc0 + np.float64(sh[i, k, 1]) * gc1 + np.float64(sh[i, k, 2]) * gc2


@njit(cache=True, inline="always")
def _dir_grad(sh, i, nb, gc0, gc1, gc2, x, y, z):
    """dL/d(view direction) through the SH basis functions (written out, no per-k branching)."""
    xx, yy, zz = x * x, y * y, z * z
    d1, d2, d3 = _db(sh, i, 1, nb, gc0, gc1, gc2), _db(sh, i, 2, nb, gc0, gc1, gc2), _db(sh, i, 3, nb, gc0, gc1, gc2)
    d4, d5, d6 = _db(sh, i, 4, nb, gc0, gc1, gc2), _db(sh, i, 5, nb, gc0, gc1, gc2), _db(sh, i, 6, nb, gc0, gc1, gc2)
    d7, d8, d9 = _db(sh, i, 7, nb, gc0, gc1, gc2), _db(sh, i, 8, nb, gc0, gc1, gc2), _db(sh, i, 9, nb, gc0, gc1, gc2)
    d10, d11 = _db(sh, i, 10, nb, gc0, gc1, gc2), _db(sh, i, 11, nb, gc0, gc1, gc2)
    d12, d13 = _db(sh, i, 12, nb, gc0, gc1, gc2), _db(sh, i, 13, nb, gc0, gc1, gc2)
    d14, d15 = _db(sh, i, 14, nb, gc0, gc1, gc2), _db(sh, i, 15, nb, gc0, gc1, gc2)
    gx = (-C1 * d3 + C2[0] * y * d4 - 2.0 * C2[2] * x * d6 + C2[3] * z * d7 + 2.0 * C2[4] * x * d8
          + C3[0] * 6.0 * x * y * d9 + C3[1] * y * z * d10 - 2.0 * C3[2] * x * y * d11 - 6.0 * C3[3] * x * z * d12
          + C3[4] * (4.0 * zz - 3.0 * xx - yy) * d13 + 2.0 * C3[5] * x * z * d14 + C3[6] * (3.0 * xx - 3.0 * yy) * d15)
    gy = (-C1 * d1 + C2[0] * x * d4 + C2[1] * z * d5 - 2.0 * C2[2] * y * d6 - 2.0 * C2[4] * y * d8
          + C3[0] * (3.0 * xx - 3.0 * yy) * d9 + C3[1] * x * z * d10 + C3[2] * (4.0 * zz - xx - 3.0 * yy) * d11
          - 6.0 * C3[3] * y * z * d12 - 2.0 * C3[4] * x * y * d13 - 2.0 * C3[5] * y * z * d14
          - 6.0 * C3[6] * x * y * d15)
    gz = (C1 * d2 + C2[1] * y * d5 + 4.0 * C2[2] * z * d6 + C2[3] * x * d7
          + C3[1] * x * y * d10 + 8.0 * C3[2] * y * z * d11 + C3[3] * (6.0 * zz - 3.0 * xx - 3.0 * yy) * d12
          + 8.0 * C3[4] * x * z * d13 + C3[5] * (xx - yy) * d14)
    return gx, gy, gz


@njit(cache=True, inline="always")
def _rotmat(w, x, y, z):
    return (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
            2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
            2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y))


@njit(cache=True, inline="always")
def _camera_point(i, means, view):
    """Camera-frame position of Gaussian i."""
    m0, m1, m2 = np.float64(means[i, 0]), np.float64(means[i, 1]), np.float64(means[i, 2])
    p0 = view[0, 0] * m0 + view[0, 1] * m1 + view[0, 2] * m2 + view[0, 3]
    p1 = view[1, 0] * m0 + view[1, 1] * m1 + view[1, 2] * m2 + view[1, 3]
    p2 = view[2, 0] * m0 + view[2, 1] * m1 + view[2, 2] * m2 + view[2, 3]
    return p0, p1, p2


@njit(cache=True, inline="always")
def _tcol(view, rq, sc, j):
    """Column j of T = W R_q diag(s)."""
    m0, m1, m2 = rq[j] * sc[j], rq[3 + j] * sc[j], rq[6 + j] * sc[j]
    return (view[0, 0] * m0 + view[0, 1] * m1 + view[0, 2] * m2,
            view[1, 0] * m0 + view[1, 1] * m1 + view[1, 2] * m2,
            view[2, 0] * m0 + view[2, 1] * m1 + view[2, 2] * m2)


@njit(cache=True, inline="always")
def _col_back(view, rq, sc, j, tc, g0, g1, ga, gb, gc, j00, j02, j11, j12):
    """Backward through column j: returns (dRq[0, j], dRq[1, j], dRq[2, j], d s_j, dj00, dj02, dj11, dj12)."""
    dg0 = 2.0 * ga * g0 + gb * g1
    dg1 = 2.0 * gc * g1 + gb * g0
    dt0 = j00 * dg0
    dt1 = j11 * dg1
    dt2 = j02 * dg0 + j12 * dg1
    dm0 = view[0, 0] * dt0 + view[1, 0] * dt1 + view[2, 0] * dt2
    dm1 = view[0, 1] * dt0 + view[1, 1] * dt1 + view[2, 1] * dt2
    dm2 = view[0, 2] * dt0 + view[1, 2] * dt1 + view[2, 2] * dt2
    ds = dm0 * rq[j] + dm1 * rq[3 + j] + dm2 * rq[6 + j]
    return (dm0 * sc[j], dm1 * sc[j], dm2 * sc[j], ds,
            dg0 * tc[0], dg0 * tc[2], dg1 * tc[1], dg1 * tc[2])


@njit(cache=True, inline="always")
def _color_grad(sh, i, nb, bas, ch, g_colors):
    """dL/d(raw SH colour) of channel ch: the incoming gradient where the 0-clamp is inactive."""
    acc = 0.0
    for k in range(nb):
        acc += bas[k] * sh[i, k, ch]
    return np.float64(g_colors[i, ch]) if acc + 0.5 >= 0.0 else 0.0


@njit(cache=True)
def _project_forward_one(i, means, quats, scales, sh, nb, view, fx, fy, cx, cy, lxn, lxp, lyn, lyp, ntx, nty, near,
                         campos, means2d, conics, colors, depths, radii, rect):
    """Body of ``project_forward`` for Gaussian i (a plain function keeps the parallel loop quick to compile)."""
    radii[i] = 0
    for j in range(4):
        rect[i, j] = 0
    p0, p1, z = _camera_point(i, means, view)
    depths[i] = z
    if not z > near:
        for j in range(3):
            conics[i, j] = 0.0
            colors[i, j] = 0.0
        means2d[i, 0] = 0.0
        means2d[i, 1] = 0.0
        return
    xz, yz = p0 / z, p1 / z
    u, v = fx * xz + cx, fy * yz + cy
    means2d[i, 0] = u
    means2d[i, 1] = v
    txz = min(max(xz, lxn), lxp)
    tyz = min(max(yz, lyn), lyp)
    j00, j02 = fx / z, -fx * txz / z
    j11, j12 = fy / z, -fy * tyz / z
    qw, qx, qy, qz = (np.float64(quats[i, 0]), np.float64(quats[i, 1]), np.float64(quats[i, 2]),
                      np.float64(quats[i, 3]))
    qn = max(math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz), 1e-12)
    rq = _rotmat(qw / qn, qx / qn, qy / qn, qz / qn)
    s0, s1, s2 = np.float64(scales[i, 0]), np.float64(scales[i, 1]), np.float64(scales[i, 2])
    a = 0.3
    b = 0.0
    c = 0.3
    for j in range(3):
        sj = s0 if j == 0 else (s1 if j == 1 else s2)
        mj0, mj1, mj2 = rq[j] * sj, rq[3 + j] * sj, rq[6 + j] * sj          # column j of R_q S
        t0 = view[0, 0] * mj0 + view[0, 1] * mj1 + view[0, 2] * mj2
        t1 = view[1, 0] * mj0 + view[1, 1] * mj1 + view[1, 2] * mj2
        t2 = view[2, 0] * mj0 + view[2, 1] * mj1 + view[2, 2] * mj2
        g0 = j00 * t0 + j02 * t2
        g1 = j11 * t1 + j12 * t2
        a += g0 * g0
        b += g0 * g1
        c += g1 * g1
    det = a * c - b * b
    if not det > 0.0:
        for j in range(3):
            conics[i, j] = 0.0
        return
    conics[i, 0] = c / det
    conics[i, 1] = -b / det
    conics[i, 2] = a / det
    mid = 0.5 * (a + c)
    lam = mid + math.sqrt(max(mid * mid - det, 0.1))
    r = math.ceil(3.0 * math.sqrt(lam))
    uc = min(max(u, -1e7), 1e7)
    vc = min(max(v, -1e7), 1e7)
    tx0 = min(max(math.floor((uc - r) / TILE), 0), ntx)
    tx1 = min(max(math.ceil((uc + r) / TILE), 0), ntx)
    ty0 = min(max(math.floor((vc - r) / TILE), 0), nty)
    ty1 = min(max(math.ceil((vc + r) / TILE), 0), nty)
    if tx1 > tx0 and ty1 > ty0:
        radii[i] = int(r)
        rect[i, 0] = tx0
        rect[i, 1] = ty0
        rect[i, 2] = tx1
        rect[i, 3] = ty1
    d0 = np.float64(means[i, 0]) - campos[0]
    d1 = np.float64(means[i, 1]) - campos[1]
    d2 = np.float64(means[i, 2]) - campos[2]
    dn = max(math.sqrt(d0 * d0 + d1 * d1 + d2 * d2), 1e-12)
    bas = _basis(d0 / dn, d1 / dn, d2 / dn)
    for ch in range(3):
        acc = 0.0
        for k in range(nb):
            acc += bas[k] * sh[i, k, ch]
        colors[i, ch] = max(acc + 0.5, 0.0)


@njit(parallel=True, cache=True)
def project_forward(means, quats, scales, sh, degree, view, intr, width, height, near, campos,
                    means2d, conics, colors, depths, radii, rect):
    """Project N Gaussians; writes means2d (N, 2), conics (N, 3), colors (N, 3), depths (N,), radii (N,) int32,
    rect (N, 4) int32 tile range (end exclusive; zeros when culled). intr = (fx, fy, cx, cy)."""
    n = means.shape[0]
    fx, fy, cx, cy = intr[0], intr[1], intr[2], intr[3]
    tan_fovx = 0.5 * width / fx
    tan_fovy = 0.5 * height / fy
    lxn, lxp = -cx / fx - 0.3 * tan_fovx, (width - cx) / fx + 0.3 * tan_fovx
    lyn, lyp = -cy / fy - 0.3 * tan_fovy, (height - cy) / fy + 0.3 * tan_fovy
    ntx = (width + TILE - 1) // TILE
    nty = (height + TILE - 1) // TILE
    nb = (degree + 1) * (degree + 1)
    for i in prange(n):
        _project_forward_one(i, means, quats, scales, sh, nb, view, fx, fy, cx, cy, lxn, lxp, lyn, lyp, ntx, nty, near,
                             campos, means2d, conics, colors, depths, radii, rect)


@njit(cache=True)
def _project_backward_one(i, means, quats, scales, sh, nb, view, fx, fy, lxn, lxp, lyn, lyp, campos, radii, g_means2d,
                          g_conics, g_colors, g_depths, d_means, d_quats, d_scales, d_sh):
    """Body of ``project_backward`` for Gaussian i."""
    if radii[i] <= 0:
        for j in range(3):
            d_means[i, j] = 0.0
            d_scales[i, j] = 0.0
        for j in range(4):
            d_quats[i, j] = 0.0
        for k in range(d_sh.shape[1]):
            for j in range(3):
                d_sh[i, k, j] = 0.0
        return
    for k in range(nb, d_sh.shape[1]):
        for j in range(3):
            d_sh[i, k, j] = 0.0
    p0, p1, z = _camera_point(i, means, view)
    xz, yz = p0 / z, p1 / z
    txz = min(max(xz, lxn), lxp)
    tyz = min(max(yz, lyn), lyp)
    j00, j02 = fx / z, -fx * txz / z
    j11, j12 = fy / z, -fy * tyz / z
    qw, qx, qy, qz = (np.float64(quats[i, 0]), np.float64(quats[i, 1]), np.float64(quats[i, 2]),
                      np.float64(quats[i, 3]))
    qn = max(math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz), 1e-12)
    w_, x_, y_, z_ = qw / qn, qx / qn, qy / qn, qz / qn
    rq = _rotmat(w_, x_, y_, z_)
    sc = (np.float64(scales[i, 0]), np.float64(scales[i, 1]), np.float64(scales[i, 2]))
    # forward again: columns of T = W R_q S and of the rows g0, g1 of J T
    tc0 = _tcol(view, rq, sc, 0)
    tc1 = _tcol(view, rq, sc, 1)
    tc2 = _tcol(view, rq, sc, 2)
    g00, g10 = j00 * tc0[0] + j02 * tc0[2], j11 * tc0[1] + j12 * tc0[2]
    g01, g11 = j00 * tc1[0] + j02 * tc1[2], j11 * tc1[1] + j12 * tc1[2]
    g02, g12 = j00 * tc2[0] + j02 * tc2[2], j11 * tc2[1] + j12 * tc2[2]
    a = g00 * g00 + g01 * g01 + g02 * g02 + 0.3
    b = g00 * g10 + g01 * g11 + g02 * g12
    c = g10 * g10 + g11 * g11 + g12 * g12 + 0.3
    det = a * c - b * b
    # conic = (c, -b, a) / det
    gA, gB, gC = np.float64(g_conics[i, 0]), np.float64(g_conics[i, 1]), np.float64(g_conics[i, 2])
    id2 = 1.0 / (det * det)
    ga = (-c * c * gA + b * c * gB - b * b * gC) * id2
    gb = (2.0 * b * c * gA - (a * c + b * b) * gB + 2.0 * a * b * gC) * id2
    gc = (-b * b * gA + a * b * gB - a * a * gC) * id2
    # per column j: d(g0_j, g1_j) -> dT column -> dM column = W^T dT -> d R_q column, d s_j, d J
    c0 = _col_back(view, rq, sc, 0, tc0, g00, g10, ga, gb, gc, j00, j02, j11, j12)
    c1 = _col_back(view, rq, sc, 1, tc1, g01, g11, ga, gb, gc, j00, j02, j11, j12)
    c2 = _col_back(view, rq, sc, 2, tc2, g02, g12, ga, gb, gc, j00, j02, j11, j12)
    d_scales[i, 0] = c0[3]
    d_scales[i, 1] = c1[3]
    d_scales[i, 2] = c2[3]
    dj00 = c0[4] + c1[4] + c2[4]
    dj02 = c0[5] + c1[5] + c2[5]
    dj11 = c0[6] + c1[6] + c2[6]
    dj12 = c0[7] + c1[7] + c2[7]
    # d R_q, row-major: drq[3k + j] = column j entry k
    drq = (c0[0], c1[0], c2[0], c0[1], c1[1], c2[1], c0[2], c1[2], c2[2])
    dw = 2.0 * (x_ * (drq[7] - drq[5]) + y_ * (drq[2] - drq[6]) + z_ * (drq[3] - drq[1]))
    dx = 2.0 * (-2.0 * x_ * (drq[4] + drq[8]) + y_ * (drq[3] + drq[1]) + z_ * (drq[6] + drq[2])
                + w_ * (drq[7] - drq[5]))
    dy = 2.0 * (x_ * (drq[3] + drq[1]) - 2.0 * y_ * (drq[0] + drq[8]) + z_ * (drq[7] + drq[5])
                + w_ * (drq[2] - drq[6]))
    dz = 2.0 * (x_ * (drq[6] + drq[2]) + y_ * (drq[7] + drq[5]) - 2.0 * z_ * (drq[0] + drq[4])
                + w_ * (drq[3] - drq[1]))
    dot = w_ * dw + x_ * dx + y_ * dy + z_ * dz
    d_quats[i, 0] = (dw - w_ * dot) / qn
    d_quats[i, 1] = (dx - x_ * dot) / qn
    d_quats[i, 2] = (dy - y_ * dot) / qn
    d_quats[i, 3] = (dz - z_ * dot) / qn
    # Jacobian and pixel position -> camera-frame position
    dpz = np.float64(g_depths[i]) - dj00 * fx / (z * z) - dj11 * fy / (z * z)
    dpz += dj02 * fx * txz / (z * z) + dj12 * fy * tyz / (z * z)
    dxz = fx * np.float64(g_means2d[i, 0])
    dyz = fy * np.float64(g_means2d[i, 1])
    if lxn < xz < lxp:
        dxz += -dj02 * fx / z
    if lyn < yz < lyp:
        dyz += -dj12 * fy / z
    dp0 = dxz / z
    dp1 = dyz / z
    dpz -= (dxz * xz + dyz * yz) / z
    dm0 = view[0, 0] * dp0 + view[1, 0] * dp1 + view[2, 0] * dpz
    dm1 = view[0, 1] * dp0 + view[1, 1] * dp1 + view[2, 1] * dpz
    dm2 = view[0, 2] * dp0 + view[1, 2] * dp1 + view[2, 2] * dpz
    # SH colour -> coefficients and view direction
    v0 = np.float64(means[i, 0]) - campos[0]
    v1 = np.float64(means[i, 1]) - campos[1]
    v2 = np.float64(means[i, 2]) - campos[2]
    vn = max(math.sqrt(v0 * v0 + v1 * v1 + v2 * v2), 1e-12)
    e0, e1, e2 = v0 / vn, v1 / vn, v2 / vn
    bas = _basis(e0, e1, e2)
    gc0 = _color_grad(sh, i, nb, bas, 0, g_colors)
    gc1 = _color_grad(sh, i, nb, bas, 1, g_colors)
    gc2 = _color_grad(sh, i, nb, bas, 2, g_colors)
    for k in range(nb):
        d_sh[i, k, 0] = bas[k] * gc0
        d_sh[i, k, 1] = bas[k] * gc1
        d_sh[i, k, 2] = bas[k] * gc2
    de0, de1, de2 = _dir_grad(sh, i, nb, gc0, gc1, gc2, e0, e1, e2)
    edot = e0 * de0 + e1 * de1 + e2 * de2
    d_means[i, 0] = dm0 + (de0 - e0 * edot) / vn
    d_means[i, 1] = dm1 + (de1 - e1 * edot) / vn
    d_means[i, 2] = dm2 + (de2 - e2 * edot) / vn


@njit(parallel=True, cache=True)
def project_backward(means, quats, scales, sh, degree, view, intr, width, height, campos, radii,
                     g_means2d, g_conics, g_colors, g_depths, d_means, d_quats, d_scales, d_sh):
    """Gradients of ``project_forward`` (zero for culled Gaussians, radii == 0); writes every output entry."""
    n = means.shape[0]
    fx, fy, cx, cy = intr[0], intr[1], intr[2], intr[3]
    tan_fovx = 0.5 * width / fx
    tan_fovy = 0.5 * height / fy
    lxn, lxp = -cx / fx - 0.3 * tan_fovx, (width - cx) / fx + 0.3 * tan_fovx
    lyn, lyp = -cy / fy - 0.3 * tan_fovy, (height - cy) / fy + 0.3 * tan_fovy
    nb = (degree + 1) * (degree + 1)
    for i in prange(n):
        _project_backward_one(i, means, quats, scales, sh, nb, view, fx, fy, lxn, lxp, lyn, lyp, campos, radii,
                              g_means2d, g_conics, g_colors, g_depths, d_means, d_quats, d_scales, d_sh)
