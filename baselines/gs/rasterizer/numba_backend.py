"""Fast CPU backend: numba projection and compositing kernels wrapped in torch.autograd.Functions."""

from __future__ import annotations

import numba
import numpy as np
import torch
from torch import Tensor

from baselines.gs.rasterizer import numba_kernels as nk
from baselines.gs.rasterizer import numba_projection as npj
from baselines.gs.rasterizer.projection import TILE, Projected
from baselines.gs.rasterizer.reference import ALPHA_MAX, ALPHA_MIN, T_MIN


def _np(t: Tensor, dtype) -> np.ndarray:
    """Contiguous numpy view (or converted copy) of a tensor."""
    return np.ascontiguousarray(t.detach().cpu().numpy(), dtype=dtype)


def _own(t: Tensor, dtype) -> np.ndarray:
    """Contiguous numpy copy: arrays kept for the backward pass must not alias parameters that an optimiser
    may update in place (autograd's version check does not see numpy views)."""
    return np.array(t.detach().cpu().numpy(), dtype=dtype, order="C", copy=True)


class _Project(torch.autograd.Function):
    @staticmethod
    def forward(ctx, means, quats, scales, sh, viewmat, K, width, height, sh_degree, near):
        dtype = np.float64 if means.dtype == torch.float64 else np.float32
        n = means.shape[0]
        arrs = [_own(t, dtype) for t in (means, quats, scales, sh)]
        view = _np(viewmat, np.float64)
        kk = _np(K, np.float64)
        intr = np.array([kk[0, 0], kk[1, 1], kk[0, 2], kk[1, 2]])
        campos = -view[:3, :3].T @ view[:3, 3]
        means2d = np.empty((n, 2), dtype=dtype)
        conics = np.empty((n, 3), dtype=dtype)
        colors = np.empty((n, 3), dtype=dtype)
        depths = np.empty(n, dtype=dtype)
        radii = np.empty(n, dtype=np.int32)
        rect = np.empty((n, 4), dtype=np.int32)
        npj.project_forward(*arrs, sh_degree, view, intr, width, height, near, campos,
                            means2d, conics, colors, depths, radii, rect)
        ctx.saved = (arrs, sh_degree, view, intr, width, height, campos, radii)
        ctx.device = means.device
        out = [torch.from_numpy(a) for a in (means2d, conics, colors, depths, radii, rect)]
        ctx.mark_non_differentiable(out[4], out[5])
        return tuple(out)

    @staticmethod
    def backward(ctx, g_means2d, g_conics, g_colors, g_depths, _g_radii, _g_rect):
        arrs, sh_degree, view, intr, width, height, campos, radii = ctx.saved
        dtype = arrs[0].dtype
        grads = [np.empty_like(a) for a in arrs]  # every entry is written by the kernel
        gin = []
        for g, shape in ((g_means2d, (radii.shape[0], 2)), (g_conics, (radii.shape[0], 3)),
                         (g_colors, (radii.shape[0], 3)), (g_depths, (radii.shape[0],))):
            gin.append(np.zeros(shape, dtype=dtype) if g is None else _np(g, dtype))
        npj.project_backward(*arrs, sh_degree, view, intr, width, height, campos, radii, *gin, *grads)
        return (*(torch.from_numpy(g).to(ctx.device) for g in grads), None, None, None, None, None, None)


def project_numba(means: Tensor, quats: Tensor, scales: Tensor, sh: Tensor, viewmat: Tensor, K: Tensor,
                  width: int, height: int, sh_degree: int, near: float) -> tuple[Projected, Tensor]:
    """Numba twin of ``projection.project`` + ``sh.eval_sh``: returns the projection and colours (N, 3)."""
    means2d, conics, colors, depths, radii, rect = _Project.apply(
        means, quats, scales, sh, viewmat.detach(), K.detach(), width, height, sh_degree, near)
    r = radii.numpy()
    vis = np.flatnonzero(r > 0)
    order = torch.from_numpy(vis[np.argsort(depths.detach().numpy()[vis], kind="stable")])
    return Projected(means2d=means2d, conics=conics, depths=depths, radii=radii, tile_rect=rect, order=order), colors


class _Composite(torch.autograd.Function):
    @staticmethod
    def forward(ctx, means2d, conics, colors, opacities, depths, order, rect, background, width, height):
        dtype = np.float64 if means2d.dtype == torch.float64 else np.float32
        nux = (width + nk.UNIT - 1) // nk.UNIT
        nty = (height + TILE - 1) // TILE
        m2 = _np(means2d, dtype)
        con = _np(conics, dtype)
        op = _own(opacities, dtype)
        feat = np.ascontiguousarray(np.concatenate([_np(colors, dtype), _np(depths, dtype)[:, None]], axis=1))
        bg = _np(background, dtype)
        visible = np.zeros(m2.shape[0], dtype=np.bool_)
        order_np = _np(order, np.int64)
        visible[order_np] = True
        span = nk.span_params(con, op, visible)
        centres = np.arange(max(width, height), dtype=dtype) + dtype(0.5)
        consts = np.array([0.5, ALPHA_MAX, ALPHA_MIN, T_MIN, 1.0, 0.0], dtype=dtype)
        rect_np = _np(rect, np.int32)
        offsets, ids = nk.bin_tiles(order_np, rect_np, nux * nty, nux)
        nwork = numba.get_num_threads()
        work = nk.assign_tiles(np.diff(offsets).astype(np.float64), nwork) if nwork > 1 else (
            np.array([0, nux * nty], dtype=np.int64), np.arange(nux * nty, dtype=np.int64))
        out = np.empty((height, width, nk.NCH), dtype=dtype)
        t_final = np.empty((height, width), dtype=dtype)
        n_contrib = np.empty((height, width), dtype=np.int32)
        nrows = nk.entry_rows(offsets, ids, m2, span, nux, height)
        row_off = np.cumsum(nrows) - nrows
        rows = (row_off, np.empty((int(nrows.sum()), 2), dtype=np.int32), np.empty((int(nrows.sum()), 2)))
        nk.forward_kernel(width, height, nux, offsets, ids, *work, rect_np, m2, con, op, span, feat, bg, centres,
                          consts, *rows, out, t_final, n_contrib)
        ctx.saved = (width, height, nux, offsets, ids, work, rect_np, m2, con, op, span, feat, bg, centres, consts,
                     rows, t_final, n_contrib)
        ctx.n = means2d.shape[0]
        ctx.device = means2d.device
        res = torch.from_numpy(out).to(means2d.device)
        return res[..., :3], res[..., 3], res[..., 4]

    @staticmethod
    def backward(ctx, g_color, g_depth, g_alpha):
        (width, height, nux, offsets, ids, work, rect_np, m2, con, op, span, feat, bg, centres, consts, rows, t_final,
         n_contrib) = ctx.saved
        dtype = m2.dtype
        grad_out = np.empty((height, width, nk.NCH), dtype=dtype)
        grad_out[..., :3] = 0.0 if g_color is None else g_color.detach().cpu().numpy()
        grad_out[..., 3] = 0.0 if g_depth is None else g_depth.detach().cpu().numpy()
        grad_out[..., 4] = 0.0 if g_alpha is None else g_alpha.detach().cpu().numpy()
        grad_entries = np.zeros((ids.shape[0], nk.NGRAD), dtype=dtype)
        nk.backward_kernel(width, height, nux, offsets, ids, *work, rect_np, m2, con, op, span, feat, bg, centres,
                           consts, *rows, t_final, n_contrib, grad_out, grad_entries)
        g = torch.from_numpy(nk.reduce_entries(ids, grad_entries, ctx.n)).to(ctx.device)
        return g[:, 0:2], g[:, 2:5], g[:, 6:9], g[:, 5], g[:, 9], None, None, None, None, None


def composite_numba(proj: Projected, colors: Tensor, opacities: Tensor, background: Tensor,
                    width: int, height: int) -> tuple[Tensor, Tensor, Tensor]:
    """colors (N, 3), opacities (N,), background (3,) -> color (H, W, 3), depth (H, W), alpha (H, W)."""
    return _Composite.apply(proj.means2d, proj.conics, colors, opacities, proj.depths, proj.order,
                            proj.tile_rect, background.detach(), width, height)
