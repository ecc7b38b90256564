"""Set metrics: FID (Heusel et al. 2017) and KID (Binkowski et al. 2018) through torchmetrics.

Features are extracted once per image (torch-fidelity's Inception-v3 pool features, 2048-d,
the network torchmetrics' FID uses) and the distances are computed by torchmetrics'
``FrechetInceptionDistance`` / ``KernelInceptionDistance`` fed through a pass-through
feature module, so the math is torchmetrics' own. Images go in as torchmetrics'
``normalize=True`` makes them: uint8 ``(x * 255)`` truncated.

FID on fewer images than feature dimensions (2048) uses a rank-deficient covariance and is
biased upwards; compare FIDs only at equal N (the paper's FID is over all input views).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from plantbench.metrics.weights import require


def image_batch_uint8(images: Sequence[np.ndarray]):
    """(H, W, 3) float32 [0, 1] images -> (N, 3, H, W) uint8 tensor, as torchmetrics
    ``normalize=True`` converts them ((x * 255).byte())."""
    import torch

    from plantbench.core.image import to_tensor

    return torch.stack([(to_tensor(im) * 255).to(torch.uint8) for im in images])


class InceptionFeatures:
    """torch-fidelity's FID Inception-v3 (``weights-inception-2015-12-05-6726825d.pth``) as
    torchmetrics builds it; ``__call__`` maps (N, 3, H, W) uint8 tensors to (N, 2048) features.
    Raises MissingWeightsError instead of downloading."""

    def __init__(self, *, weights_dir: str | Path | None = None, device: str = "auto"):
        path = require("inception", weights_dir)  # before torch loads
        import torch
        from torchmetrics.image.fid import NoTrainInceptionV3

        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        self.device = device
        self.model = NoTrainInceptionV3(name="inception-v3-compat", features_list=["2048"],
                                        feature_extractor_weights_path=str(path)).to(device)
        self.num_features = 2048

    def __call__(self, batch):
        import torch

        with torch.inference_mode():
            return self.model(batch.to(self.device)).double().cpu()


def _passthrough(num_features: int):
    import torch

    class Passthrough(torch.nn.Module):
        """Feature 'extractor' for precomputed (N, D) features."""

        def __init__(self, d: int):
            super().__init__()
            self.num_features = d

        def forward(self, x):
            return x

    return Passthrough(num_features)


def extract_features(images: Sequence[np.ndarray], feature, batch_size: int = 16):
    """(N, D) float64 features of (H, W, 3) float32 images through ``feature`` (InceptionFeatures
    or any nn.Module taking (N, 3, H, W) uint8 tensors)."""
    import torch

    out = []
    with torch.inference_mode():
        for i in range(0, len(images), batch_size):
            out.append(feature(image_batch_uint8(images[i:i + batch_size])).double().cpu())
    return torch.cat(out) if out else torch.zeros((0, getattr(feature, "num_features", 0)), dtype=torch.float64)


def fid_from_features(real, fake) -> float:
    """Fréchet distance between (N, D) real and (M, D) fake features (torchmetrics' math)."""
    from torchmetrics.image.fid import FrechetInceptionDistance

    if len(real) < 2 or len(fake) < 2:
        raise ValueError("FID needs at least 2 images in each set")
    metric = FrechetInceptionDistance(feature=_passthrough(real.shape[1]), reset_real_features=True)
    metric.update(real, real=True)
    metric.update(fake, real=False)
    return float(metric.compute())


def kid_from_features(real, fake, *, subset_size: int | None = None, subsets: int = 100,
                      seed: int = 0) -> tuple[float, float]:
    """(mean, std) of KID over ``subsets`` random subsets of ``subset_size`` (default
    min(1000, N, M); must be <= both set sizes). Seeded, so reproducible."""
    import torch
    from torchmetrics.image.kid import KernelInceptionDistance

    n = min(len(real), len(fake))
    size = min(1000, n) if subset_size is None else int(subset_size)
    if size < 2 or size > n:
        raise ValueError(f"KID subset size {size} must be in [2, {n}] (the smaller set's size)")
    with warnings.catch_warnings():  # "will save all extracted features": they are precomputed anyway
        warnings.filterwarnings("ignore", message=".*will save all extracted features.*")
        metric = KernelInceptionDistance(feature=_passthrough(real.shape[1]), subsets=subsets, subset_size=size)
    metric.update(real, real=True)
    metric.update(fake, real=False)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        mean, std = metric.compute()
    return float(mean), float(std)


def fid(real_images: Sequence[np.ndarray], fake_images: Sequence[np.ndarray], *, feature=None,
        weights_dir: str | Path | None = None, batch_size: int = 16) -> float:
    """FID between two sets of (H, W, 3) float32 images, torchmetrics' ``FrechetInceptionDistance``
    with ``feature`` as its feature module: an nn.Module mapping (N, 3, H, W) uint8 tensors to
    (N, D) features (default: the FID Inception, 2048-d, from the verified weight file)."""
    from torchmetrics.image.fid import FrechetInceptionDistance

    module = feature if feature is not None else InceptionFeatures(weights_dir=weights_dir).model
    if len(real_images) < 2 or len(fake_images) < 2:
        raise ValueError("FID needs at least 2 images in each set")
    metric = FrechetInceptionDistance(feature=module, input_img_size=(3, *real_images[0].shape[:2]))
    for images, real in ((real_images, True), (fake_images, False)):
        for i in range(0, len(images), batch_size):
            metric.update(image_batch_uint8(images[i:i + batch_size]), real=real)
    return float(metric.compute())


def kid(real_images: Sequence[np.ndarray], fake_images: Sequence[np.ndarray], *, feature=None,
        weights_dir: str | Path | None = None, subset_size: int | None = None, subsets: int = 100,
        seed: int = 0) -> tuple[float, float]:
    """(mean, std) KID between two image sets; see ``kid_from_features``."""
    feature = feature if feature is not None else InceptionFeatures(weights_dir=weights_dir)
    return kid_from_features(extract_features(real_images, feature), extract_features(fake_images, feature),
                             subset_size=subset_size, subsets=subsets, seed=seed)
