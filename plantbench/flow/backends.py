"""Optical flow estimators behind one convention.

Every backend returns the flow from image ``a`` to image ``b`` in pixels, an (H, W, 2)
float32 array (``[..., 0]`` = dx along columns, ``[..., 1]`` = dy along rows), such that
``a(x) ~ b(x + flow(x))``. That is OpenCV's convention (``calc(prev, next)``) and RAFT's
(``model(image1, image2)``), so ``plantbench.flow.warp(b, flow)`` looks like ``a``.

Backends: ``dis-ultrafast``, ``dis-fast``, ``dis-medium`` (OpenCV DIS presets),
``farneback`` (OpenCV), all weight-free; ``raft-large`` (torchvision, needs weights).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from plantbench.errors import UserError

# Measured on 1008x756 pairs, 2 cores (benchmarks/bench_flow.py): DIS-medium is within
# 0.01 px end-point error of Farneback on smooth warps at less than half its cost.
DEFAULT_BACKEND = "dis-medium"

DIS_PRESETS = {"dis-ultrafast": "ULTRAFAST", "dis-fast": "FAST", "dis-medium": "MEDIUM"}
BACKENDS = (*DIS_PRESETS, "farneback", "raft-large")


def _gray_uint8(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) float RGB in [0, 1] -> (H, W) uint8 luma, as the OpenCV estimators want."""
    import cv2

    grey = cv2.cvtColor(np.ascontiguousarray(image, dtype=np.float32), cv2.COLOR_RGB2GRAY)
    return cv2.convertScaleAbs(grey, alpha=255.0)  # rounds and saturates to [0, 255]


@dataclass
class FlowEstimator:
    """Base: ``estimator(a, b)`` -> (H, W, 2) float32 flow a->b. ``params`` is recorded."""

    name: str = "flow"
    params: dict = field(default_factory=dict)

    def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def describe(self) -> dict:
        return {"backend": self.name, **self.params}


class DISFlow(FlowEstimator):
    """OpenCV Dense Inverse Search on grey uint8 images (Kroeger et al. 2016)."""

    def __init__(self, preset: str = "dis-medium"):
        import cv2

        if preset not in DIS_PRESETS:
            raise UserError(f"unknown DIS preset {preset!r}", fix=f"use one of {', '.join(DIS_PRESETS)}")
        super().__init__(name=preset, params={"preset": DIS_PRESETS[preset].lower()})
        self._dis = cv2.DISOpticalFlow_create(getattr(cv2, f"DISOPTICAL_FLOW_PRESET_{DIS_PRESETS[preset]}"))

    def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        flow = self._dis.calc(_gray_uint8(a), _gray_uint8(b), None)
        return np.ascontiguousarray(flow, dtype=np.float32)


class FarnebackFlow(FlowEstimator):
    """OpenCV Farneback polynomial-expansion flow on grey uint8 images."""

    def __init__(self, pyr_scale: float = 0.5, levels: int = 5, winsize: int = 15, iterations: int = 3,
                 poly_n: int = 5, poly_sigma: float = 1.2):
        super().__init__(name="farneback", params=dict(pyr_scale=pyr_scale, levels=levels, winsize=winsize,
                                                       iterations=iterations, poly_n=poly_n, poly_sigma=poly_sigma))

    def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        import cv2

        p = self.params
        flow = cv2.calcOpticalFlowFarneback(_gray_uint8(a), _gray_uint8(b), None, p["pyr_scale"], p["levels"],
                                            p["winsize"], p["iterations"], p["poly_n"], p["poly_sigma"], 0)
        return np.ascontiguousarray(flow, dtype=np.float32)


def pad_to_multiple(h: int, w: int, multiple: int = 8) -> tuple[int, int, int, int]:
    """(left, right, top, bottom) replicate padding that makes (h, w) multiples of ``multiple``,
    split evenly on both sides like RAFT's InputPadder in its default ('sintel') mode."""
    ph, pw = (-h) % multiple, (-w) % multiple
    return pw // 2, pw - pw // 2, ph // 2, ph - ph // 2


class RAFTFlow(FlowEstimator):
    """torchvision ``raft_large`` with the C_T_V1 weights (the port of princeton-vl's
    raft-things the paper used), 20 flow updates as the authors ran it. Inputs are scaled
    to [-1, 1] (RAFT's own 2 * x/255 - 1) and padded to multiples of 8.

    ``weights_path``: an explicit checkpoint; else ``raft_large_C_T_V1-22a6c225.pth`` in
    ``weights_dir`` or ``$TORCH_HOME/hub/checkpoints`` (MissingWeightsError when absent).
    ``random_weights=True`` skips loading (for timing only; the flow is meaningless).
    """

    def __init__(self, *, weights_path: str | Path | None = None, weights_dir: str | Path | None = None,
                 iters: int = 20, device: str = "auto", random_weights: bool = False):
        from plantbench.metrics.weights import entry_of, require, verify

        if random_weights:
            source = "random (timing only)"
            state = None
        elif weights_path is not None:
            path = Path(weights_path)
            if not path.is_file():
                raise UserError("RAFT weights file not found", path=path,
                                fix=f"download {entry_of('raft-large').url} there or fix the path")
            if path.name == entry_of("raft-large").filename and not verify("raft-large", path):
                raise UserError("RAFT weights fail their SHA-256 prefix check", path=path, fix="download them again")
            source = str(path)
            state = path
        else:
            state = require("raft-large", weights_dir)
            source = state.name
        import torch
        from torchvision.models.optical_flow import raft_large

        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        model = raft_large(weights=None, progress=False)
        if state is not None:
            model.load_state_dict(torch.load(state, map_location="cpu", weights_only=True))
        self._model = model.eval().to(device)
        self._device = device
        super().__init__(name="raft-large", params={"weights": source if random_weights else Path(source).name,
                                                    "iters": iters, "pad_multiple": 8})

    def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        import torch
        import torch.nn.functional as F

        from plantbench.core.image import to_tensor

        h, w = a.shape[:2]
        left, right, top, bottom = pad_to_multiple(h, w, 8)
        if h + top + bottom < 128 or w + left + right < 128:
            raise UserError(f"RAFT needs images of at least 128x128 pixels, got {w}x{h}",
                            fix="use a smaller flow downsample factor or a DIS backend")
        pair = torch.stack([to_tensor(a), to_tensor(b)]).to(self._device) * 2.0 - 1.0
        pair = F.pad(pair, (left, right, top, bottom), mode="replicate")
        with torch.inference_mode():
            flows = self._model(pair[:1], pair[1:], num_flow_updates=self.params["iters"])
        flow = flows[-1][0, :, top:top + h, left:left + w]
        return np.ascontiguousarray(flow.permute(1, 2, 0).float().cpu().numpy())


def make_estimator(name: str = DEFAULT_BACKEND, *, weights_dir: str | Path | None = None, **params) -> FlowEstimator:
    """Build the estimator called ``name`` (see ``BACKENDS``); ``params`` go to its constructor."""
    if name in DIS_PRESETS:
        return DISFlow(name, **params)
    if name == "farneback":
        return FarnebackFlow(**params)
    if name == "raft-large":
        return RAFTFlow(weights_dir=weights_dir, **params)
    raise UserError(f"unknown flow backend {name!r}", fix=f"use one of {', '.join(BACKENDS)}")
