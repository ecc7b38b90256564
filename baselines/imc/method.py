"""Iterative motion compensation ("+Ours", Rochow et al.) wrapped around any Method.

Iteration 0 fits the inner method on the original images. Each next iteration k renders every
training view from model k-1, estimates optical flow rendering -> ORIGINAL image (the paper's
F: optionally downsampled, estimated, upsampled and rescaled), warps the original image into
the rendering (``warped(x) = original(x + flow(x))``, identity where the sample leaves the image;
never the previous warped set), and refits on the warped images; cameras stay unchanged.

Beyond the paper: with ``warm_start`` (default) each refit continues from model k-1 with a
reduced step budget; cold restart (``warm_start = false``) retrains from scratch with the full
budget each iteration, the authors' procedure. Methods that cannot warm start (external
commands) always restart cold.

Folder of a run (``model_dir``)::

    iter_0000/identity.json     what the iteration is made from (written before it starts): the
                                inner config, budget, seed and images, plus the loop settings
                                from iteration 1 on; a folder without it or with another one is
                                removed with every later iteration, never resumed
    iter_0000/model/            the inner method's model folder (its own checkpoints)
    iter_0000/fit.json          written when the iteration is complete
    iter_0001/warped/*.png      the warped training images (complete when warped.json exists)
    iter_0001/viz/              rendering, warped image and flow colour of a few views
    ...

A killed run started again continues from the last completed step: complete iterations are
read back, an incomplete warped set is recomputed (it is deterministic), an interrupted fit is
resumed by the inner method from its own checkpoint.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import ClassVar

import numpy as np

from plantbench.bench.method import CameraSpec, FitResult, Method, Rendering, cameras_of
from plantbench.core.scene import Scene
from plantbench.errors import UserError

VERSION = "0.1.0"
FIT_MARKER = "fit.json"
IDENTITY = "identity.json"
WARP_MARKER = "warped.json"


@dataclass(frozen=True)
class IMCConfig:
    """iterations: M outer iterations after iteration 0; warm_start: refit from the previous
    model; warm_steps: steps of each warm refit (None: warm_fraction x the first fit's steps);
    imc_flow: flow backend of the loop; imc_flow_downsample: the paper's F downsample factor;
    imc_flow_upsample: enlarge both images before the flow (0: ``auto_upsample``);
    imc_min_flow (px) and imc_consistency (beyond the paper, off by default): keep the flow
    only where it is at least that long / passes the forward-backward check (a second flow,
    original -> rendering), identity elsewhere; viz_views: views whose rendering/warp/flow
    images are kept per iteration."""

    iterations: int = 3
    warm_start: bool = True
    warm_steps: int | None = None
    warm_fraction: float = 0.25
    imc_flow: str = "dis-medium"
    imc_flow_downsample: int = 1
    imc_flow_upsample: int = 0
    imc_min_flow: float = 0.0
    imc_consistency: bool = False
    viz_views: int = 3

    @classmethod
    def split(cls, config: Mapping) -> tuple[IMCConfig, dict]:
        """(loop config, the inner method's config) from one flat dict."""
        names = {f.name for f in fields(cls)}
        ours = {k: v for k, v in config.items() if k in names}
        inner = {k: v for k, v in config.items() if k not in names}
        try:
            cfg = cls(**ours)
        except TypeError as exc:
            raise UserError(f"bad motion-compensation config {ours} ({exc})", fix="see README, +Ours") from exc
        if (cfg.iterations < 0 or cfg.imc_flow_downsample < 1 or cfg.imc_flow_upsample < 0
                or not 0 < cfg.warm_fraction <= 1 or cfg.imc_min_flow < 0):
            raise UserError(f"bad motion-compensation config {asdict(cfg)}",
                            fix="iterations >= 0, imc_flow_downsample >= 1, imc_flow_upsample >= 0, "
                                "0 < warm_fraction <= 1, imc_min_flow >= 0")
        return cfg, inner


class MotionCompensation(Method):
    """+Ours around ``inner_cls`` (set by ``wrap``; the registry resolves ``NAME+imc``)."""

    name: ClassVar[str] = "imc"
    version: ClassVar[str] = VERSION
    label: ClassVar[str] = "+Ours"
    inner_cls: ClassVar[type[Method] | None] = None

    @classmethod
    def wrap(cls, inner: type[Method]) -> type[MotionCompensation]:
        base_label = getattr(inner, "label", None) or inner.name.upper()
        return type(f"{inner.__name__}MotionCompensation", (cls,),
                    {"inner_cls": inner, "name": f"{inner.name}+imc", "label": f"{base_label}+Ours",
                     "supports_warm_start": False, "is_dynamic": inner.is_dynamic, "__module__": cls.__module__})

    def __init__(self, config: Mapping | None = None):
        super().__init__(config)
        if self.inner_cls is None:
            raise UserError("the motion compensation needs a method to wrap", fix="use e.g. gs+imc")
        self.cfg, inner_config = IMCConfig.split(self.config)
        self.inner = self.inner_cls(inner_config)
        self.warm = self.cfg.warm_start and self.inner.supports_warm_start

    def describe(self) -> dict:
        d = super().describe()
        d["config"] = {**asdict(self.cfg), "warm_start_effective": self.warm, "inner": self.inner.describe()}
        return d

    def planned_iterations(self) -> list[int]:
        return list(range(self.cfg.iterations + 1))

    # -- the loop ---------------------------------------------------------------------------------
    def fit_iterations(self, scene: Scene, model_dir: Path, *, seed: int = 0, steps: int | None = None,
                       images: Mapping[str, Path] | None = None) -> Iterator[tuple[int, Path, FitResult]]:
        """Run (or resume) the loop; yields (iteration, model folder of it, its FitResult).

        ``steps`` is the budget of iteration 0 and of every cold refit; ``images`` replaces the
        originals (e.g. a scene's own replacement set), views not in it use the scene's files.
        """
        model_dir = Path(model_dir)
        originals = {v.name: Path(images[v.name]) if images and v.name in images else scene.image_path(v)
                     for v in scene.views}
        first = {"inner": self.inner.describe()["config"], "steps": steps, "seed": seed,
                 "images": {k: str(v) for k, v in sorted((images or {}).items())}}
        loop = {k: v for k, v in asdict(self.cfg).items() if k not in ("iterations", "viz_views")}
        first_steps = None
        for k in self.planned_iterations():
            it_dir = model_dir / f"iter_{k:04d}"
            marker = it_dir / FIT_MARKER
            self._claim(model_dir, k, {**first, "iteration": k, "loop": loop if k > 0 else None,
                                       "warm": self.warm if k > 0 else None})
            if marker.is_file():
                fit = _read_fit(marker)
            else:
                train_images = dict(originals)
                warm_start, budget = None, steps
                if k > 0:
                    prev = model_dir / f"iter_{k - 1:04d}" / "model"
                    train_images = self._warped_set(scene, prev, it_dir, originals)
                    if self.warm:
                        warm_start = prev
                        budget = self.cfg.warm_steps or max(1, round(self.cfg.warm_fraction * (first_steps or 0)))
                t = time.perf_counter()
                fit = self.inner.fit(scene, it_dir / "model", images=train_images, warm_start=warm_start,
                                     steps=budget, seed=seed)
                fit = FitResult(fit.model_dir, fit.steps, fit.seconds or time.perf_counter() - t,
                                {**fit.stats, "iteration": k, "warm_start": warm_start is not None})
                _write_fit(marker, fit)
            if k == 0:
                first_steps = fit.steps
            yield k, Path(fit.model_dir), fit

    @staticmethod
    def _claim(model_dir: Path, k: int, identity: dict) -> None:
        """Make ``iter_k`` an iteration of ``identity``: a folder left by another run (another
        identity, or none) is removed with every later iteration; then ``IDENTITY`` is written."""
        from plantbench.bench.records import jsonable, write_json_atomic

        identity = json.loads(json.dumps(jsonable(identity)))
        it_dir = model_dir / f"iter_{k:04d}"
        path = it_dir / IDENTITY
        if path.is_file() and json.loads(path.read_text()) == identity:
            return
        for old in model_dir.glob("iter_*"):
            if old.name >= it_dir.name:
                shutil.rmtree(old)
        write_json_atomic(path, identity)

    def fit(self, scene: Scene, model_dir: Path, *, images: Mapping[str, Path] | None = None,
            warm_start: Path | None = None, steps: int | None = None, seed: int = 0) -> FitResult:
        """The whole loop; the result's model folder is the last iteration's."""
        total_steps, total_s, last = 0, 0.0, None
        for _, _, fit in self.fit_iterations(scene, model_dir, seed=seed, steps=steps, images=images):
            total_steps += fit.steps
            total_s += fit.seconds
            last = fit
        assert last is not None
        return FitResult(last.model_dir, total_steps, total_s, {"iterations": self.cfg.iterations})

    def render(self, model_dir: Path, cameras: Sequence[CameraSpec]) -> Iterator[Rendering]:
        """Render from an iteration's model folder (as yielded), or from a loop folder's last."""
        model_dir = Path(model_dir)
        iters = sorted(model_dir.glob("iter_*/" + FIT_MARKER))
        if iters:
            model_dir = Path(_read_fit(iters[-1]).model_dir)
        return self.inner.render(model_dir, cameras)

    def _warped_set(self, scene: Scene, prev_model: Path, it_dir: Path, originals: Mapping[str, Path]) -> dict:
        """Render every training view from ``prev_model``, warp each original into its rendering."""
        from plantbench.core.image import read_image, write_image
        from plantbench.flow import consistency_mask, estimate_flow, flow_to_color, make_estimator, warp

        out = it_dir / "warped"
        files = {v.name: out / (Path(v.name).with_suffix(".png")) for v in scene.views}
        if (it_dir / WARP_MARKER).is_file() and all(p.is_file() for p in files.values()):
            return files
        shutil.rmtree(out, ignore_errors=True)
        estimator = make_estimator(self.cfg.imc_flow)
        up = self._upsample(scene.cameras[scene.views[0].camera_id].width)
        viz = it_dir / "viz"
        stats = []
        cams = cameras_of(scene)
        canonical_time = 0.0 if self.inner.is_dynamic else None  # DGS variant: render at the first frame's time
        cams = [CameraSpec(c.name, c.camera, c.pose, canonical_time) for c in cams]
        for i, rendering in enumerate(self.inner.render(prev_model, cams)):
            original = read_image(originals[rendering.name])
            pred = rendering.color
            if pred.shape != original.shape:
                raise UserError(f"rendering {pred.shape} and image {original.shape} differ in size",
                                path=originals[rendering.name], fix="render at the training image size")
            flow = estimate_flow(estimator, pred, original, downsample=self.cfg.imc_flow_downsample, upsample=up)
            mag = (flow ** 2).sum(-1) ** 0.5
            keep = mag >= self.cfg.imc_min_flow
            if self.cfg.imc_consistency:
                back = estimate_flow(estimator, original, pred, downsample=self.cfg.imc_flow_downsample, upsample=up)
                keep &= consistency_mask(flow, back)
            if not keep.all():
                flow = np.where(keep[..., None], flow, np.float32(0))
            warped = warp(original, flow)
            write_image(files[rendering.name], warped)
            stats.append({"view": rendering.name, "mean_flow_px": float(mag.mean()), "max_flow_px": float(mag.max()),
                          "kept_fraction": float(keep.mean())})
            if i < self.cfg.viz_views:
                stem = Path(rendering.name).stem
                write_image(viz / f"{stem}_render.png", pred)
                write_image(viz / f"{stem}_warped.png", warped)
                write_image(viz / f"{stem}_flow.png", flow_to_color(flow))
        (it_dir / WARP_MARKER).write_text(json.dumps({"flow": self.cfg.imc_flow,
                                                      "downsample": self.cfg.imc_flow_downsample,
                                                      "upsample": up, "min_flow_px": self.cfg.imc_min_flow,
                                                      "consistency": self.cfg.imc_consistency,
                                                      "views": stats}, indent=1))
        return files


    def _upsample(self, width: int) -> int:
        if self.cfg.imc_flow_downsample > 1:
            return 1
        return self.cfg.imc_flow_upsample or auto_upsample(width)


def auto_upsample(width: int, target: int = 512) -> int:
    """The power of two that enlarges an image ``width`` px wide to at least ``target`` px
    before DIS/Farneback (they resolve motions of a few pixels poorly on small images)."""
    u = 1
    while width * u < target:
        u *= 2
    return u


def _write_fit(path: Path, fit: FitResult) -> None:
    """The iteration's marker; its model folder is stored relative to the marker's folder when
    inside it, so a run folder can be moved or an iteration copied into another run."""
    from plantbench.bench.records import jsonable, write_json_atomic

    model_dir = Path(fit.model_dir)
    if model_dir.is_relative_to(path.parent):
        model_dir = model_dir.relative_to(path.parent)
    write_json_atomic(path, jsonable({"model_dir": str(model_dir), "steps": fit.steps,
                                      "seconds": fit.seconds, "stats": fit.stats}))


def _read_fit(path: Path) -> FitResult:
    d = json.loads(path.read_text())
    model_dir = Path(d["model_dir"])
    if not model_dir.is_absolute():
        model_dir = path.parent / model_dir
    return FitResult(model_dir, int(d["steps"]), float(d["seconds"]), dict(d.get("stats", {})))
