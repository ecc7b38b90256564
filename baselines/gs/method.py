"""GaussianSplatting: the reference 3DGS method behind the plantbench Method protocol.

Registered as ``gs`` in the ``plantbench.methods`` entry-point group. Config: a preset name
(``tiny``, ``small``, ``paper``; see baselines.gs.config) plus field overrides, e.g.
``GaussianSplatting({"preset": "tiny", "densify_interval": 10})``.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import ClassVar

from plantbench.bench.method import CameraSpec, FitResult, Method, Rendering
from plantbench.core.scene import Scene

VERSION = "0.1.0"


class GaussianSplatting(Method):
    """3D Gaussian splatting (Kerbl et al. 2023, graphdeco's recipe) on the plantbench rasteriser,
    with the paper's removal of floaters near the cameras."""

    name: ClassVar[str] = "gs"
    version: ClassVar[str] = VERSION
    supports_warm_start: ClassVar[bool] = True
    is_dynamic: ClassVar[bool] = False

    def __init__(self, config: Mapping | None = None):
        from baselines.gs.config import make_config

        super().__init__(config)
        self.cfg = make_config(self.config)  # validates early (UserError on unknown keys)

    def describe(self) -> dict:
        d = super().describe()
        d["config"] = self.cfg.to_dict()
        d["preset"] = self.cfg.preset
        return d

    def fit(self, scene: Scene, model_dir: Path, *, images: Mapping[str, Path] | None = None,
            warm_start: Path | None = None, steps: int | None = None, seed: int = 0,
            on_step=None) -> FitResult:
        """Fit ``scene`` (optionally on replacement ``images`` and from the Gaussians of the model
        folder ``warm_start``) with ``steps`` steps (default: the preset's). ``on_step(step, info)``
        is called after every step. Resumes a killed fit from ``model_dir/checkpoint.pt``."""
        from baselines.gs.config import make_config
        from baselines.gs.trainer import train

        cfg = make_config(self.config, steps=steps)
        info = {"method": self.name, "version": self.version}
        summary = train(scene, model_dir, cfg, images=images, warm_start=warm_start, seed=seed,
                        on_step=on_step, method_info=info)
        return FitResult(Path(model_dir), summary["steps"], summary["seconds"],
                         {**summary["stats"], "reused": summary["reused"], "resumed_from": summary["resumed_from"]})

    def render(self, model_dir: Path, cameras: Sequence[CameraSpec]) -> Iterator[Rendering]:
        """Render ``cameras`` from the latest PLY in ``model_dir`` (ours or graphdeco's).

        Depth is the alpha-normalised expected camera z (metres; 0 where alpha < 1e-6), alpha the
        accumulated opacity. Background and backend come from the fit's method.json if present.
        """
        import torch

        from baselines.gs.trainer import METHOD_JSON, load_gaussians, render_view
        from baselines.gs.views import spec_view

        model_dir = Path(model_dir)
        cfg = self.cfg
        meta = model_dir / METHOD_JSON
        background = cfg.background
        if meta.is_file() and "background" not in self.config:
            background = tuple(json.loads(meta.read_text()).get("config", {}).get("background", background))
        g, degree = load_gaussians(model_dir)
        bg = torch.tensor(background, dtype=torch.float32)
        for spec in cameras:
            view = spec_view(spec)
            with torch.no_grad():
                out = render_view(g, view, degree, bg, cfg.backend)
            alpha = out.alpha.clamp(0, 1)
            depth = torch.where(alpha > 1e-6, out.depth / alpha.clamp_min(1e-6), torch.zeros_like(out.depth))
            yield Rendering(spec.name, out.color.clamp(0, 1).numpy().astype("float32"),
                            depth.numpy().astype("float32"), alpha.numpy().astype("float32"))
