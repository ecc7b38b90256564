"""``score_views``: every image metric of a set of predicted views, in one call.

Variants per view (keys ``<metric>_<variant>``, metric in psnr, ssim, lpips):
- ``direct``: prediction against the ground truth as they are.
- ``warped``: the prediction deformed onto the ground truth by optical flow
  (``plantbench.metrics.warped``: flow gt->pred, prediction remapped), against the ground truth.
- ``warped_masked``: the same, scored on valid pixels only (in bounds and forward-backward
  consistent); ``valid_fraction`` is their share of the image.
- ``canonical`` (synthetic scenes): prediction against the canonical render, no warping.
Set metrics (``set_metrics``): ``fid_<direct|warped|canonical>`` and, when asked for,
``kid_<...>`` with ``kid_<...>_std``. A metric that cannot run (weights missing, too few
views) is absent from the numbers and listed in ``skipped`` with the reason.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from plantbench.errors import UserError
from plantbench.flow import DEFAULT_BACKEND, FlowEstimator, make_estimator
from plantbench.metrics.image import SSIM_MODES, psnr, ssim
from plantbench.metrics.weights import MissingWeightsError

IMAGE_METRICS = ("psnr", "ssim", "lpips")
SET_METRICS = ("fid", "kid")
METRICS = IMAGE_METRICS + SET_METRICS
DEFAULT_METRICS = ("psnr", "ssim", "lpips", "fid")


@dataclass
class ScoreResult:
    """per_view: one dict per view; mean: NaN-ignoring mean over views of each per-view key;
    set_metrics: FID/KID values; skipped: metric -> reason; flow: backend and parameters."""

    per_view: list[dict[str, float]] = field(default_factory=list)
    mean: dict[str, float] = field(default_factory=dict)
    set_metrics: dict[str, float] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    flow: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-ready copy: non-finite numbers become None."""
        def clean(v):
            if isinstance(v, float) and not math.isfinite(v):
                return None
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            if isinstance(v, list):
                return [clean(x) for x in v]
            return v
        return clean(asdict(self))


_MODEL_CACHE: dict[tuple, object] = {}


def _cached(key: tuple, build):
    if key not in _MODEL_CACHE:
        _MODEL_CACHE[key] = build()
    return _MODEL_CACHE[key]


def _check_image(image: np.ndarray, what: str, index: int, shape: tuple | None) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise UserError(f"{what} {index} has shape {img.shape}, expected (H, W, 3)",
                        fix="pass RGB images as plantbench.core.image.read_image returns them")
    if shape is not None and img.shape != shape:
        raise UserError(f"{what} {index} has shape {img.shape}, its ground truth {shape}",
                        fix="render predictions at the ground-truth resolution")
    img = img.astype(np.float32, copy=False)
    lo, hi = float(img.min()), float(img.max())
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo < -1e-3 or hi > 1 + 1e-3:
        raise UserError(f"{what} {index} has values in [{lo:.4g}, {hi:.4g}], expected [0, 1]",
                        fix="pass float32 images in [0, 1] (plantbench.core.image conventions)")
    return np.clip(img, 0.0, 1.0) if (lo < 0 or hi > 1) else img


def score_views(preds: Sequence[np.ndarray], gts: Sequence[np.ndarray], *,
                canonical: Sequence[np.ndarray] | None = None,
                flow: str | FlowEstimator = DEFAULT_BACKEND, flow_downsample: int = 1,
                metrics: Sequence[str] = DEFAULT_METRICS,
                weights_dir: Path | None = None,
                lpips_net: str = "alex", ssim_mode: str = "torchmetrics",
                kid_subset_size: int | None = None, device: str = "auto") -> ScoreResult:
    """Score predicted views against ground truth (and canonical renders where given).

    preds, gts, canonical: equal-length sequences of (H, W, 3) float32 images in [0, 1]; pair
    i shares one shape. ``flow``: a backend name (``plantbench.flow.BACKENDS``) or an
    estimator; ``flow_downsample``: the paper's F factor. ``metrics``: any of psnr, ssim,
    lpips, fid, kid. ``weights_dir``: where LPIPS/Inception/RAFT files are (default
    ``$TORCH_HOME/hub/checkpoints``); nothing is downloaded.
    """
    wanted = list(dict.fromkeys(metrics))
    unknown = [m for m in wanted if m not in METRICS]
    if unknown:
        raise UserError(f"unknown metrics {unknown}", fix=f"choose from {', '.join(METRICS)}")
    if ssim_mode not in SSIM_MODES:
        raise UserError(f"unknown SSIM mode {ssim_mode!r}", fix=f"choose from {', '.join(SSIM_MODES)}")
    if len(preds) != len(gts):
        raise UserError(f"{len(preds)} predictions for {len(gts)} ground-truth views",
                        fix="render exactly one prediction per ground-truth view")
    if canonical is not None and len(canonical) != len(gts):
        raise UserError(f"{len(canonical)} canonical renders for {len(gts)} views", fix="pass one per view")
    result = ScoreResult()
    n = len(gts)

    # the flow estimator
    estimator = None
    if isinstance(flow, FlowEstimator):
        estimator = flow
    else:
        try:
            estimator = make_estimator(flow, weights_dir=weights_dir)
        except MissingWeightsError as err:
            result.skipped["flow"] = f"warped metrics skipped: {err.reason}"
    if estimator is not None:
        result.flow = {**estimator.describe(), "downsample": int(flow_downsample),
                       "direction": "gt->pred; prediction warped onto the ground truth",
                       "mask": "in bounds and forward-backward consistent (alpha 0.01, beta 0.5 px^2)"}

    # LPIPS and the set-metric features
    lpips_model = None
    if "lpips" in wanted:
        try:
            from plantbench.metrics.lpips import LPIPS

            lpips_model = _cached(("lpips", lpips_net, str(weights_dir), device),
                                  lambda: LPIPS(lpips_net, weights_dir=weights_dir, device=device))
        except MissingWeightsError as err:
            result.skipped["lpips"] = err.reason
    feature = None
    set_wanted = [m for m in SET_METRICS if m in wanted]
    if set_wanted and n < 2:
        for m in set_wanted:
            result.skipped[m] = f"needs at least 2 views, got {n}"
        set_wanted = []
    if set_wanted:
        try:
            from plantbench.metrics.distribution import InceptionFeatures

            feature = _cached(("inception", str(weights_dir), device),
                              lambda: InceptionFeatures(weights_dir=weights_dir, device=device))
        except MissingWeightsError as err:
            for m in set_wanted:
                result.skipped[m] = err.reason
            set_wanted = []
    feats: dict[str, list] = {"gt": [], "direct": [], "warped": [], "canonical": []}

    def add_features(name: str, image: np.ndarray) -> None:
        if feature is not None:
            from plantbench.metrics.distribution import image_batch_uint8

            feats[name].append(feature(image_batch_uint8([image])))

    def image_scores(row: dict, variant: str, pred: np.ndarray, ref: np.ndarray,
                     mask: np.ndarray | None = None) -> None:
        if "psnr" in wanted:
            row[f"psnr_{variant}"] = psnr(pred, ref, mask=mask)
        if "ssim" in wanted:
            row[f"ssim_{variant}"] = ssim(pred, ref, mode=ssim_mode, mask=mask)
        if lpips_model is not None:
            row[f"lpips_{variant}"] = lpips_model(pred, ref) if mask is None else lpips_model.masked(pred, ref, mask)

    want_images = any(m in wanted for m in IMAGE_METRICS)
    for i in range(n):
        gt = _check_image(gts[i], "ground-truth view", i, None)
        pred = _check_image(preds[i], "prediction", i, gt.shape)
        row: dict[str, float] = {}
        image_scores(row, "direct", pred, gt)
        add_features("gt", gt)
        add_features("direct", pred)
        if estimator is not None and (want_images or set_wanted):
            from plantbench.metrics.warped import warp_prediction

            wp = warp_prediction(pred, gt, estimator, downsample=flow_downsample, with_mask=want_images)
            image_scores(row, "warped", wp.warped, gt)
            if want_images:
                image_scores(row, "warped_masked", wp.warped, gt, mask=wp.valid)
                row["valid_fraction"] = wp.valid_fraction
            add_features("warped", wp.warped)
        if canonical is not None:
            can = _check_image(canonical[i], "canonical render", i, gt.shape)
            image_scores(row, "canonical", pred, can)
            add_features("canonical", can)
        result.per_view.append(row)

    keys = list(dict.fromkeys(k for row in result.per_view for k in row))
    for k in keys:
        vals = np.array([row.get(k, np.nan) for row in result.per_view], dtype=np.float64)
        finite = vals[np.isfinite(vals)]
        result.mean[k] = float(finite.mean()) if len(finite) else float("nan")

    if set_wanted:
        import torch

        from plantbench.metrics.distribution import fid_from_features, kid_from_features

        real = torch.cat(feats["gt"])
        pairs = {"direct": (real, feats["direct"]), "warped": (real, feats["warped"])}
        if canonical is not None:
            pairs["canonical"] = (torch.cat(feats["canonical"]), feats["direct"])
        for variant, (ref, fake_list) in pairs.items():
            if not fake_list:
                continue
            fake = torch.cat(fake_list)
            if "fid" in set_wanted:
                result.set_metrics[f"fid_{variant}"] = fid_from_features(ref, fake)
            if "kid" in set_wanted:
                try:
                    mean, std = kid_from_features(ref, fake, subset_size=kid_subset_size)
                except ValueError as err:
                    result.skipped["kid"] = str(err)
                    continue
                result.set_metrics[f"kid_{variant}"] = mean
                result.set_metrics[f"kid_{variant}_std"] = std
    return result
