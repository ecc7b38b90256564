"""Per-image PSNR and SSIM on (H, W, 3) float32 images in [0, 1], with optional masks.

Both are computed with numpy/OpenCV (separable Gaussian) because torchmetrics' SSIM costs
0.38 s at 1008x756 on 2 cores against ~0.04 s here; tests check that the numbers equal
torchmetrics' (1e-6) and scikit-image's (1e-4), so each metric stays what its name says.

SSIM ``mode``:
- ``"torchmetrics"`` (default): torchmetrics 1.9 ``structural_similarity_index_measure(data_range=1)``:
  11x11 Gaussian (sigma 1.5), reflect-101 padding, mean over the full map, variances clamped at 0.
- ``"valid"``: the same map cropped by 5 pixels per side before the mean (scikit-image with
  ``gaussian_weights=True, use_sample_covariance=False``, dm_pix, DyCheck).
- ``"3dgs"``: 3D Gaussian Splatting's ``ssim`` (zero padding, full-map mean, no clamp); it
  reads higher than the other two on real images.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

SSIMMode = Literal["torchmetrics", "valid", "3dgs"]
SSIM_MODES = ("torchmetrics", "valid", "3dgs")
_K1, _K2, _SIGMA, _KSIZE = 0.01, 0.03, 1.5, 11


def _check_pair(pred: np.ndarray, gt: np.ndarray) -> None:
    if pred.shape != gt.shape:
        raise ValueError(f"prediction {pred.shape} and ground truth {gt.shape} differ in shape")


def _as_mask(mask: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray | None:
    if mask is None:
        return None
    m = np.asarray(mask)
    if m.ndim == 3:
        m = m[..., 0]
    if m.shape != shape[:2]:
        raise ValueError(f"mask {m.shape} does not match image {shape[:2]}")
    return m.astype(bool)


def psnr(pred: np.ndarray, gt: np.ndarray, *, data_range: float = 1.0, mask: np.ndarray | None = None) -> float:
    """Peak signal-to-noise ratio in dB: 10 log10(data_range^2 / MSE), MSE over all pixels and
    channels (torchmetrics' ``peak_signal_noise_ratio(data_range=...)``), or with an (H, W) bool
    ``mask`` over the masked pixels only (DyCheck's masked mean of squared error).
    An empty mask gives NaN; identical images give +inf."""
    _check_pair(pred, gt)
    m = _as_mask(mask, pred.shape)
    diff = np.asarray(pred, np.float64) - np.asarray(gt, np.float64)
    sq = np.einsum("hwc,hwc->hw", diff, diff)
    if m is None:
        mse = sq.sum() / diff.size
    else:
        n = int(m.sum())
        if n == 0:
            return float("nan")
        mse = sq[m].sum() / (n * diff.shape[2])
    return float("inf") if mse == 0 else float(10.0 * math.log10(data_range ** 2 / mse))


def _gauss(x: np.ndarray, kernel: np.ndarray, border: int) -> np.ndarray:
    import cv2

    return cv2.sepFilter2D(x, cv2.CV_32F, kernel, kernel, borderType=border)


def ssim_map(pred: np.ndarray, gt: np.ndarray, *, data_range: float = 1.0, mode: SSIMMode = "torchmetrics"
             ) -> np.ndarray:
    """(H', W', 3) float32 SSIM map; (H, W) for the padded modes, cropped by 5 px per side for
    ``"valid"``."""
    import cv2

    _check_pair(pred, gt)
    if mode not in SSIM_MODES:
        raise ValueError(f"SSIM mode {mode!r} is not one of {SSIM_MODES}")
    a = np.ascontiguousarray(pred, np.float32)
    b = np.ascontiguousarray(gt, np.float32)
    kernel = cv2.getGaussianKernel(_KSIZE, _SIGMA, cv2.CV_32F)
    if mode == "3dgs":
        border = cv2.BORDER_CONSTANT  # zero padding, like F.conv2d(padding=5)
    else:
        border = cv2.BORDER_REFLECT_101  # torch.nn.functional.pad(mode="reflect")
    c1 = (_K1 * data_range) ** 2
    c2 = (_K2 * data_range) ** 2
    mu_a = _gauss(a, kernel, border)
    mu_b = _gauss(b, kernel, border)
    mu_ab = mu_a * mu_b
    mu_aa = mu_a * mu_a
    mu_bb = mu_b * mu_b
    var_a = _gauss(a * a, kernel, border) - mu_aa
    var_b = _gauss(b * b, kernel, border) - mu_bb
    cov = _gauss(a * b, kernel, border) - mu_ab
    if mode != "3dgs":
        np.maximum(var_a, 0, out=var_a)
        np.maximum(var_b, 0, out=var_b)
    num = (2 * mu_ab + c1) * (2 * cov + c2)
    den = (mu_aa + mu_bb + c1) * (var_a + var_b + c2)
    out = num / den
    if mode == "valid":
        p = (_KSIZE - 1) // 2
        out = out[p:-p, p:-p]
    return out


def ssim(pred: np.ndarray, gt: np.ndarray, *, data_range: float = 1.0, mode: SSIMMode = "torchmetrics",
         mask: np.ndarray | None = None) -> float:
    """Structural similarity of two (H, W, 3) images (mean of the SSIM map, see ``mode``).
    With an (H, W) bool ``mask``: ``masked_ssim`` (DyCheck's partial-convolution SSIM)."""
    if mask is not None:
        return masked_ssim(pred, gt, mask, data_range=data_range)
    return float(ssim_map(pred, gt, data_range=data_range, mode=mode).mean(dtype=np.float64))


def masked_ssim(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray, *, data_range: float = 1.0,
                reduce: Literal["mask", "all"] = "mask") -> float:
    """SSIM restricted to ``mask`` as DyCheck computes it (Liu et al. partial convolution): each
    Gaussian-weighted local mean is taken over the masked pixels of its 11x11 window only,
    ``sum(g * z * m) * 11 / sum(box * m)`` per separable pass, 'valid' windows; variances
    clamped at 0, covariance clamped to sqrt(var_a var_b).

    ``reduce="mask"`` (default) averages the map over the masked pixels of the valid region.
    ``reduce="all"`` is DyCheck's own mean over every valid window, in which a window without
    any masked pixel scores exactly 1, so a smaller mask inflates it; we avoid that by default.
    Returns NaN when no masked pixel remains.
    """
    import cv2

    _check_pair(pred, gt)
    m = _as_mask(mask, pred.shape).astype(np.float32)
    a = np.asarray(pred, np.float32)
    b = np.asarray(gt, np.float32)
    g = cv2.getGaussianKernel(_KSIZE, _SIGMA, cv2.CV_64F).ravel()
    hw = _KSIZE // 2

    def filt(z: np.ndarray) -> np.ndarray:
        # separable partial convolution, rows then columns; each pass divides by its mask count
        out = np.asarray(z, np.float64)
        mm = m.astype(np.float64)
        passes = (((1, _KSIZE), (slice(None), slice(hw, -hw))), ((_KSIZE, 1), (slice(hw, -hw), slice(None))))
        for kshape, crop in passes:
            num = cv2.filter2D(out * mm[..., None], cv2.CV_64F, g.reshape(kshape), borderType=cv2.BORDER_CONSTANT)
            cnt = cv2.filter2D(mm, cv2.CV_64F, np.ones(kshape), borderType=cv2.BORDER_CONSTANT)
            num, cnt = num[crop], cnt[crop]
            nonzero = cnt > 0.5  # counts are whole numbers
            out = np.where(nonzero[..., None], num * _KSIZE / np.maximum(cnt, 1.0)[..., None], 0.0)
            mm = nonzero.astype(np.float64)
        return out

    mu_a, mu_b = filt(a), filt(b)
    var_a = np.maximum(filt(a * a) - mu_a * mu_a, 0.0)
    var_b = np.maximum(filt(b * b) - mu_b * mu_b, 0.0)
    cov = filt(a * b) - mu_a * mu_b
    cov = np.sign(cov) * np.minimum(np.sqrt(var_a * var_b), np.abs(cov))
    c1 = (_K1 * data_range) ** 2
    c2 = (_K2 * data_range) ** 2
    smap = ((2 * mu_a * mu_b + c1) * (2 * cov + c2)) / ((mu_a ** 2 + mu_b ** 2 + c1) * (var_a + var_b + c2))
    if reduce == "all":
        return float(smap.mean())
    inner = _as_mask(mask, pred.shape)[hw:-hw, hw:-hw]
    if not inner.any():
        return float("nan")
    return float(smap[inner].mean())
