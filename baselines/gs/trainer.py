"""The 3DGS training loop (graphdeco's recipe), with periodic checkpoints, resume and warm start.

One step: pick the next view of a seeded random permutation (a new one every epoch, like
graphdeco's shuffled camera stack), render it, loss = 0.8 L1 + 0.2 D-SSIM, backward, gather
densification statistics, Adam step; then at the scheduled steps densify/prune, remove floaters
near the cameras, reset opacities and raise the SH degree. Step numbers run 1..steps like
graphdeco's iterations; events fire on ``step % interval == 0``. A warm start with
``warm_refine`` (default) starts from the given model and skips densification and opacity
resets (see baselines.gs.config).

Files in ``model_dir``: ``method.json`` (method and config, written first), ``checkpoint.pt``
(every ``checkpoint_every`` steps: parameters, Adam state, statistics, step, RNG states;
deleted when the fit completes), ``point_cloud/iteration_N/point_cloud.ply`` (graphdeco's
layout) and ``fit.json`` (written last: the fit is complete).
"""

from __future__ import annotations

import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
import torch

from baselines.gs.config import GSConfig
from baselines.gs.densify import DensityStats, densify_and_prune, prune_mask, reset_opacity
from baselines.gs.floaters import near_camera_mask
from baselines.gs.loss import photometric_loss, psnr
from baselines.gs.model import PARAMS, Gaussians
from baselines.gs.ply import latest_ply, ply_path, read_ply, write_ply
from baselines.gs.views import TrainView, load_views
from plantbench.core.scene import Scene
from plantbench.errors import UserError

CHECKPOINT = "checkpoint.pt"
FIT_JSON = "fit.json"
METHOD_JSON = "method.json"

StepCallback = Callable[[int, dict], None]
"""Called after every completed step (and after its checkpoint) with (step, info)."""


def position_lr(step: int, cfg: GSConfig, extent: float, refine: bool = False) -> float:
    """graphdeco's log-linear position learning rate at ``step`` of ``cfg.steps``, times extent;
    ``refine`` (a warm refit): the second half of that range over the ``cfg.steps`` steps."""
    t = min(max(step / cfg.steps, 0.0), 1.0)
    if refine:
        t = 0.5 + 0.5 * t
    return extent * math.exp(math.log(cfg.lr_position_init) * (1 - t) + math.log(cfg.lr_position_final) * t)


def learning_rates(cfg: GSConfig, extent: float, refine: bool = False) -> dict[str, float]:
    return {"means": position_lr(0, cfg, extent, refine), "sh_dc": cfg.lr_sh_dc, "sh_rest": cfg.lr_sh_rest,
            "opacity": cfg.lr_opacity, "log_scales": cfg.lr_scaling, "quats": cfg.lr_rotation}


def resolve_backend(backend: str) -> str:
    """``auto``: gsplat with CUDA, else the numba backend if it is installed, else the torch reference."""
    if backend != "auto":
        return backend
    from baselines.gs.rasterizer import gsplat_available

    if gsplat_available():
        return "gsplat"
    try:
        import baselines.gs.rasterizer.numba_backend  # noqa: F401
    except ImportError:
        return "torch"
    return "numba"


def render_view(g: Gaussians, view: TrainView, sh_degree: int, background: torch.Tensor, backend: str):
    """Rasterise ``g`` from ``view`` (see baselines.gs.rasterizer.rasterize)."""
    from baselines.gs.rasterizer import rasterize

    return rasterize(g.p["means"], g.quats, g.scales, g.opacities, g.sh, view.viewmat, view.K,
                     view.width, view.height, sh_degree, background, backend=resolve_backend(backend))


def _atomic_torch_save(obj, path: Path) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path: Path, data: dict) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    with os.fdopen(fd, "w") as f:
        json.dump(data, f, indent=1, sort_keys=True)
        f.write("\n")
    os.replace(tmp, path)


class _State:
    """Everything a checkpoint restores."""

    def __init__(self, gaussians: Gaussians, stats: DensityStats, step: int, sh_active: int,
                 rng: np.random.Generator, torch_gen: torch.Generator, order: np.ndarray, pos: int,
                 totals: dict):
        self.g, self.stats, self.step, self.sh_active = gaussians, stats, step, sh_active
        self.rng, self.torch_gen, self.order, self.pos, self.totals = rng, torch_gen, order, pos, totals

    def next_view(self, n: int) -> int:
        if self.pos >= len(self.order):
            self.order, self.pos = self.rng.permutation(n), 0
        i = int(self.order[self.pos])
        self.pos += 1
        return i

    def save(self, path: Path, fingerprint: dict) -> None:
        _atomic_torch_save({
            "fingerprint": fingerprint, "step": self.step, "sh_active": self.sh_active,
            "params": {k: v.detach().clone() for k, v in self.g.p.items()},
            "optimizer": self.g.optimizer.state_dict(), "stats": self.stats.state(),
            "rng": self.rng.bit_generator.state, "torch_rng": self.torch_gen.get_state(),
            "order": self.order, "pos": self.pos, "totals": self.totals}, path)

    @classmethod
    def load(cls, path: Path, lrs: dict, eps: float) -> tuple[_State, dict]:
        try:
            ck = torch.load(path, weights_only=False)
        except Exception as exc:
            raise UserError(f"unreadable checkpoint ({exc})", path=path,
                            fix="delete it to start the fit again from scratch") from exc
        g = Gaussians(ck["params"], lrs, eps)
        g.optimizer.load_state_dict(ck["optimizer"])
        rng = np.random.default_rng()
        rng.bit_generator.state = ck["rng"]
        gen = torch.Generator()
        gen.set_state(ck["torch_rng"])
        state = cls(g, DensityStats.from_state(ck["stats"]), ck["step"], ck["sh_active"], rng, gen,
                    np.asarray(ck["order"]), ck["pos"], ck["totals"])
        return state, ck["fingerprint"]


def _initial_gaussians(scene: Scene, cfg: GSConfig, warm_start: Path | None, lrs: dict, seed: int) -> tuple:
    """(Gaussians, active SH degree, source description) from a warm start or the sparse points."""
    if warm_start is not None:
        found = latest_ply(warm_start)
        if found is None:
            raise UserError("warm start folder holds no point_cloud/iteration_N/point_cloud.ply", path=warm_start,
                            fix="give the model folder of a finished GS fit")
        cloud = read_ply(found[0])
        params = Gaussians.params_from_cloud(cloud, cfg.sh_degree)
        return Gaussians(params, lrs, cfg.adam_eps), min(cloud.sh_degree, cfg.sh_degree), str(found[0])
    pts = scene.points
    if len(pts) >= 1:
        xyz, rgb = np.asarray(pts.xyz, np.float64), np.asarray(pts.rgb, np.float64) / 255.0
        source = f"{len(pts)} sparse points"
    elif cfg.init_random_points > 0:
        centre, extent = scene.center_and_extent()
        rng = np.random.default_rng(seed)
        xyz = centre + rng.uniform(-1, 1, (cfg.init_random_points, 3)) * extent / 1.1
        rgb = rng.uniform(0, 1, (cfg.init_random_points, 3))
        source = f"{cfg.init_random_points} random points"
    else:
        raise UserError("scene has no sparse points to initialise the Gaussians from", path=scene.root / "sparse",
                        fix="triangulate points with COLMAP, or --set init_random_points=100000")
    return Gaussians(Gaussians.init_params(xyz, rgb, cfg.sh_degree, cfg.init_opacity), lrs, cfg.adam_eps), 0, source


def fingerprint_of(scene: Scene, cfg: GSConfig, images: Mapping | None, warm_start: Path | None, seed: int) -> dict:
    """What must match for a checkpoint or a finished fit in model_dir to count as this fit."""
    fp = {"config": cfg.to_dict(), "seed": int(seed), "views": [v.name for v in scene.views],
          "scene": str(scene.root), "images": {str(k): str(v) for k, v in sorted((images or {}).items())},
          "warm_start": None if warm_start is None else str(warm_start)}
    return json.loads(json.dumps(fp))  # tuples -> lists, as stored


def train(scene: Scene, model_dir: str | Path, cfg: GSConfig, *, images: Mapping[str, Path] | None = None,
          warm_start: str | Path | None = None, seed: int = 0, on_step: StepCallback | None = None,
          method_info: dict | None = None) -> dict:
    """Fit ``scene`` into ``model_dir``; resume from its checkpoint if one of the same fit is
    there; return the fit summary (also written to ``fit.json``)."""
    from tqdm import tqdm

    model_dir = Path(model_dir)
    warm = None if warm_start is None else Path(warm_start)
    model_dir.mkdir(parents=True, exist_ok=True)
    fp = fingerprint_of(scene, cfg, images, warm, seed)
    done = model_dir / FIT_JSON
    if done.is_file():
        summary = json.loads(done.read_text())
        if summary.get("fingerprint") == fp and latest_ply(model_dir) is not None:
            return {**summary, "reused": True}
        raise UserError("model folder holds a finished fit with another config, scene or seed", path=model_dir,
                        fix="use a new output folder or delete this one")
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    t0 = time.perf_counter()
    write_json(model_dir / METHOD_JSON, {**(method_info or {}), "config": cfg.to_dict()})
    views = load_views(scene, images)
    viewmats = torch.stack([v.viewmat for v in views])
    _, extent = scene.center_and_extent()
    extent = max(extent, 1e-6)
    refine = warm is not None and cfg.warm_refine
    lrs = learning_rates(cfg, extent, refine)
    ckpt = model_dir / CHECKPOINT
    resumed_from = None
    if ckpt.is_file():
        state, old = _State.load(ckpt, lrs, cfg.adam_eps)
        if old != fp:
            raise UserError("checkpoint belongs to a fit with another config, scene or seed", path=ckpt,
                            fix="use a new output folder, or delete the checkpoint to start again")
        resumed_from = state.step
        source = f"checkpoint at step {state.step}"
    else:
        torch.manual_seed(seed)
        g, sh_active, source = _initial_gaussians(scene, cfg, warm, lrs, seed)
        gen = torch.Generator().manual_seed(seed)
        rng = np.random.default_rng(seed)
        state = _State(g, DensityStats(len(g)), 0, sh_active, rng, gen, np.zeros(0, np.int64), 0,
                       {"cloned": 0, "split": 0, "pruned": 0, "floaters": 0, "opacity_resets": 0,
                        "loss_ema": None, "init": source, "n_init": len(g)})
    bg_fixed = torch.tensor(cfg.background, dtype=torch.float32)
    prune_big_after = cfg.opacity_reset_interval if cfg.opacity_reset_interval > 0 else cfg.densify_from
    bar = tqdm(total=cfg.steps, initial=state.step, desc="GS fit", unit="step", leave=False,
               disable=not sys.stderr.isatty(), dynamic_ncols=True)
    try:
        while state.step < cfg.steps:
            step = state.step + 1
            g = state.g
            g.set_lr("means", position_lr(step, cfg, extent, refine))
            if cfg.sh_interval > 0 and step % cfg.sh_interval == 0:
                state.sh_active = min(state.sh_active + 1, cfg.sh_degree)
            view = views[state.next_view(len(views))]
            bg = torch.rand(3, generator=state.torch_gen) if cfg.random_background else bg_fixed
            out = render_view(g, view, state.sh_active, bg, cfg.backend)
            loss, _ = photometric_loss(out.color, view.image, cfg.lambda_dssim)
            loss.backward()
            with torch.no_grad():
                structure = not refine and step < cfg.densify_until  # densify / reset opacities
                if structure and out.means2d.grad is not None:
                    state.stats.add(out.means2d.grad, out.radii, view.width, view.height)
                g.optimizer.step()
                g.optimizer.zero_grad(set_to_none=True)
                lv = float(loss)
                ema = state.totals["loss_ema"]
                state.totals["loss_ema"] = lv if ema is None else 0.4 * lv + 0.6 * ema
                if structure and step > cfg.densify_from and step % cfg.densify_interval == 0:
                    counts = densify_and_prune(
                        g, state.stats, grad_threshold=cfg.densify_grad_threshold, percent_dense=cfg.percent_dense,
                        extent=extent, prune_opacity=cfg.prune_opacity, prune_big=step > prune_big_after,
                        screen_size=cfg.prune_screen_size, world_size=cfg.prune_world_size,
                        max_gaussians=cfg.max_gaussians, generator=state.torch_gen)
                    for k in ("cloned", "split", "pruned"):
                        state.totals[k] += counts[k]
                if step % cfg.densify_interval == 0:
                    mask = near_camera_mask(g.p["means"].detach(), viewmats, cfg.floater_depth, cfg.floater_radius)
                    state.totals["floaters"] += prune_mask(g, mask, state.stats)
                if structure and cfg.opacity_reset_interval > 0 and step % cfg.opacity_reset_interval == 0:
                    reset_opacity(g, cfg.opacity_reset_value)
                    state.totals["opacity_resets"] += 1
            state.step = step
            if cfg.checkpoint_every > 0 and step % cfg.checkpoint_every == 0 and step < cfg.steps:
                state.save(ckpt, fp)
            bar.update(1)
            if step % 10 == 0:
                bar.set_postfix(loss=f"{state.totals['loss_ema']:.4f}", n=len(g))
            if on_step is not None:
                on_step(step, {"loss": lv, "gaussians": len(g)})
    finally:
        bar.close()
    g = state.g
    with torch.no_grad():
        mask = near_camera_mask(g.p["means"].detach(), viewmats, cfg.floater_depth, cfg.floater_radius)
        state.totals["floaters"] += prune_mask(g, mask, state.stats)
    fit_seconds = time.perf_counter() - t0
    scores = [float("nan")]
    if cfg.final_psnr:
        with torch.no_grad():
            scores = [psnr(render_view(g, v, state.sh_active, bg_fixed, cfg.backend).color, v.image) for v in views]
    write_ply(ply_path(model_dir, cfg.steps), g.to_cloud())
    summary = {"steps": cfg.steps, "seconds": fit_seconds, "resumed_from": resumed_from, "fingerprint": fp,
               "stats": {**state.totals, "gaussians": len(g), "sh_degree": state.sh_active,
                         "train_psnr": float(np.mean(scores)), "extent": extent,
                         "steps_per_second": (cfg.steps - (resumed_from or 0)) / max(fit_seconds, 1e-9)}}
    write_json(done, summary)
    ckpt.unlink(missing_ok=True)
    return {**summary, "reused": False}


def load_gaussians(model_dir: str | Path, sh_degree: int | None = None) -> tuple[Gaussians, int]:
    """(Gaussians, SH degree) of the latest PLY in ``model_dir`` (ours or graphdeco's)."""
    found = latest_ply(model_dir)
    if found is None:
        raise UserError("no point_cloud/iteration_N/point_cloud.ply in the model folder", path=model_dir,
                        fix="give the output folder of a finished GS fit (plantbench fit gs ...)")
    cloud = read_ply(found[0])
    deg = cloud.sh_degree if sh_degree is None else sh_degree
    params = Gaussians.params_from_cloud(cloud, deg)
    return Gaussians(params, {k: 0.0 for k in PARAMS}), deg
