"""Per-image PSNR and SSIM on (H, W, 3) float32 images in [0, 1], with optional masks.

Both are computed with OpenCV (separable Gaussian filters, ``cv2.norm``) and fused numba
kernels because torchmetrics' SSIM costs ~0.4 s at 1008x756 on 2 cores (see the README's
benchmarks); tests check that the numbers equal torchmetrics' (1e-6, against its float64
result) and scikit-image's, so each metric stays what its name says. ``ssim_map`` is the
plain numpy version of the same map.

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
import threading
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
    import cv2

    _check_pair(pred, gt)
    m = _as_mask(mask, pred.shape)
    a = np.ascontiguousarray(pred, np.float32)
    b = np.ascontiguousarray(gt, np.float32)
    channels = a.shape[2] if a.ndim == 3 else 1
    if m is None:
        n = a.size
        sse = cv2.norm(a, b, cv2.NORM_L2SQR)  # accumulated in double
    else:
        n = int(m.sum()) * channels
        if n == 0:
            return float("nan")
        sse = cv2.norm(a, b, cv2.NORM_L2SQR, mask=m.astype(np.uint8))
    mse = sse / n
    return float("inf") if mse == 0 else float(10.0 * math.log10(data_range ** 2 / mse))


_LOCAL = threading.local()


def _workspace(shape: tuple[int, ...], n: int) -> list[np.ndarray]:
    """``n`` float32 arrays of ``shape``, reused between calls of one thread (allocating and
    first-touching 8 fresh 9 MB arrays per 1008x756 image costs as much as a filter pass)."""
    cache = getattr(_LOCAL, "cache", None)
    if cache is None or cache[0] != (shape, n):
        cache = ((shape, n), [np.empty(shape, np.float32) for _ in range(n)])
        _LOCAL.cache = cache
    return cache[1]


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
    """Structural similarity of two (H, W, 3) images: the mean of ``ssim_map`` (see ``mode``),
    computed by fused kernels. With an (H, W) bool ``mask``: ``masked_ssim`` (DyCheck)."""
    import cv2

    from plantbench.metrics import _ssim_kernels as K

    if mask is not None:
        return masked_ssim(pred, gt, mask, data_range=data_range)
    _check_pair(pred, gt)
    if mode not in SSIM_MODES:
        raise ValueError(f"SSIM mode {mode!r} is not one of {SSIM_MODES}")
    a = np.ascontiguousarray(pred, np.float32)
    b = np.ascontiguousarray(gt, np.float32)
    if a.ndim == 2:
        a, b = a[..., None], b[..., None]
    buf = _workspace(a.shape, 8)  # a*a, b*b, a*b and the five filtered maps
    aa, bb, ab = buf[0], buf[1], buf[2]
    K.products(a, b, aa, bb, ab)
    kernel = cv2.getGaussianKernel(_KSIZE, _SIGMA, cv2.CV_32F)
    border = cv2.BORDER_CONSTANT if mode == "3dgs" else cv2.BORDER_REFLECT_101
    stats = []
    for src, dst in zip((a, b, aa, bb, ab), buf[3:], strict=True):
        cv2.sepFilter2D(src, cv2.CV_32F, kernel, kernel, dst=dst.reshape(src.shape[:2] + src.shape[2:]),
                        borderType=border)
        stats.append(dst)
    crop = (_KSIZE - 1) // 2 if mode == "valid" else 0
    return float(K.ssim_mean(*stats, (_K1 * data_range) ** 2, (_K2 * data_range) ** 2, mode != "3dgs", crop))


def masked_ssim(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray, *, data_range: float = 1.0,
                reduce: Literal["mask", "all"] = "mask") -> float:
    """SSIM restricted to ``mask`` as DyCheck computes it (Liu et al. partial convolution): each
    Gaussian-weighted local mean is taken over the masked pixels of its 11x11 window only,
    ``sum(g * z * m) * 11 / sum(m)`` per separable pass (rows, then columns), 'valid'
    windows; variances clamped at 0, covariance clamped to sqrt(var_a var_b).

    ``reduce="mask"`` (default) averages the map over the masked pixels of the valid region.
    ``reduce="all"`` is DyCheck's own mean over every valid window, in which a window without
    any masked pixel scores exactly 1, so a smaller mask inflates it; we avoid that by default.
    Returns NaN when no masked pixel remains.
    """
    import cv2

    from plantbench.metrics import _ssim_kernels as K

    _check_pair(pred, gt)
    m = _as_mask(mask, pred.shape)
    mf = m.astype(np.float32)
    a = np.ascontiguousarray(pred, np.float32)
    b = np.ascontiguousarray(gt, np.float32)
    g = cv2.getGaussianKernel(_KSIZE, _SIGMA, cv2.CV_32F)
    box = np.ones((_KSIZE, 1), np.float32)
    one = np.ones((1, 1), np.float32)
    zero_pad = cv2.BORDER_CONSTANT
    count_rows = cv2.sepFilter2D(mf, cv2.CV_32F, box, one, borderType=zero_pad)
    count_cols = cv2.sepFilter2D((count_rows > 0.5).astype(np.float32), cv2.CV_32F, one, box, borderType=zero_pad)
    z = np.empty((*a.shape[:2], 5 * a.shape[2]), np.float32)
    K.masked_stack(a, b, mf, z)
    rows = cv2.sepFilter2D(z, cv2.CV_32F, g, one, borderType=zero_pad).reshape(z.shape)
    K.scale_by_count(rows, count_rows, _KSIZE)
    stats = cv2.sepFilter2D(rows, cv2.CV_32F, one, g, borderType=zero_pad).reshape(z.shape)
    K.scale_by_count(stats, count_cols, _KSIZE)
    weight = mf if reduce == "mask" else np.zeros((0, 0), np.float32)
    total, n = K.masked_ssim_mean(np.ascontiguousarray(stats), weight, (_K1 * data_range) ** 2,
                                  (_K2 * data_range) ** 2, _KSIZE // 2)
    return float(total / n) if n > 0 else float("nan")
