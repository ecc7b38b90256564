"""LPIPS (Zhang et al. 2018) through torchmetrics' network, with weights that never download.

torchmetrics ships LPIPS's linear layers but fetches the backbone (AlexNet / VGG16 /
SqueezeNet ImageNet weights) from torchvision on first use. Here the network is built with a
random backbone (no download) and the backbone is loaded from the verified hub file
(``plantbench.metrics.weights``); a missing file raises MissingWeightsError.

Inputs are (H, W, 3) float32 in [0, 1], scaled to [-1, 1] (torchmetrics ``normalize=True``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from plantbench.metrics.weights import LPIPS_KEYS, require

LPIPS_NETS = tuple(LPIPS_KEYS)


def _load_backbone(lpips_net, weight_file: Path) -> None:
    """Copy torchvision ``features.N.*`` tensors into torchmetrics' ``sliceK.N.*`` modules."""
    import torch

    state = torch.load(weight_file, map_location="cpu", weights_only=True)
    features = {k[len("features."):]: v for k, v in state.items() if k.startswith("features.")}
    target = {key: features[key.split(".", 1)[1]] for key in lpips_net.state_dict()}
    lpips_net.load_state_dict(target, strict=True)


class LPIPS:
    """``LPIPS(net)(pred, gt)`` -> float; ``.masked(pred, gt, mask)`` -> float.

    ``random_backbone=True`` builds the network without ImageNet weights (tests and timing
    only: its values are not LPIPS).
    """

    def __init__(self, net: str = "alex", *, weights_dir: str | Path | None = None, device: str = "auto",
                 random_backbone: bool = False):
        if net not in LPIPS_KEYS:
            raise ValueError(f"LPIPS net {net!r} is not one of {LPIPS_NETS}")
        weight_file = None if random_backbone else require(LPIPS_KEYS[net], weights_dir)  # before torch loads
        import torch
        from torchmetrics.functional.image.lpips import _NoTrainLpips

        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        model = _NoTrainLpips(net=net, pretrained=True, pnet_rand=True)  # linear layers from torchmetrics
        if weight_file is not None:
            _load_backbone(model.net, weight_file)
        self.model = model.eval().to(device)
        self.net = net
        self.device = device
        self.weights = "random" if weight_file is None else weight_file.name

    def layer_maps(self, pred: np.ndarray, gt: np.ndarray) -> list:
        """Per-layer LPIPS maps, each a (1, 1, h_l, w_l) tensor (torchmetrics' forward, unreduced)."""
        import torch
        from torchmetrics.functional.image.lpips import _normalize_tensor

        from plantbench.core.image import to_tensor

        m = self.model
        with torch.inference_mode():
            x0 = to_tensor(pred)[None].to(self.device) * 2 - 1
            x1 = to_tensor(gt)[None].to(self.device) * 2 - 1
            outs0, outs1 = m.net(m.scaling_layer(x0)), m.net(m.scaling_layer(x1))
            maps = []
            for kk in range(m.L):
                d = (_normalize_tensor(outs0[kk]) - _normalize_tensor(outs1[kk])) ** 2
                maps.append(m.lins[kk](d))
        return maps

    def __call__(self, pred: np.ndarray, gt: np.ndarray) -> float:
        """LPIPS distance of two (H, W, 3) images in [0, 1] (sum over layers of spatial means)."""
        return float(sum(mp.mean() for mp in self.layer_maps(pred, gt)))

    def spatial(self, pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
        """(H, W) float32 LPIPS map: each layer's map upsampled bilinearly to (H, W), summed
        (LPIPS ``spatial=True``)."""
        import torch
        from torchmetrics.functional.image.lpips import _upsample

        h, w = pred.shape[:2]
        with torch.inference_mode():
            total = sum(_upsample(mp, out_hw=(h, w)) for mp in self.layer_maps(pred, gt))
        return total[0, 0].float().cpu().numpy()

    def masked(self, pred: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> float:
        """DyCheck's masked LPIPS: both images multiplied by the (H, W) mask, the spatial map
        averaged over the masked pixels. NaN for an empty mask."""
        m = np.asarray(mask, bool)
        if not m.any():
            return float("nan")
        mf = m[..., None].astype(np.float32)
        return float(self.spatial(pred * mf, gt * mf)[m].mean(dtype=np.float64))
