"""Test scenes for the GS trainer: random coloured Gaussians rendered with the reference
rasteriser from cameras on a circle, written as a COLMAP scene (images/ + sparse/0)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from plantbench.core import Camera, Points3D, Pose, View
from plantbench.core.image import write_image
from plantbench.io.colmap import write_model


def ground_truth(n: int = 300, seed: int = 0) -> dict[str, torch.Tensor]:
    """n Gaussians in a ball of radius 0.3 m around (0, 0, 0.3): activated parameters."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    xyz = d / np.linalg.norm(d, axis=1, keepdims=True) * 0.3 * rng.uniform(0.2, 1, (n, 1)) ** (1 / 3)
    xyz[:, 2] += 0.3
    q = rng.normal(size=(n, 4))
    rgb = rng.uniform(0.1, 0.9, (n, 3))
    sh = np.zeros((n, 16, 3))
    sh[:, 0] = (rgb - 0.5) / 0.28209479177387814
    return {"means": torch.tensor(xyz, dtype=torch.float32), "quats": torch.tensor(q, dtype=torch.float32),
            "scales": torch.tensor(rng.uniform(0.02, 0.06, (n, 3)), dtype=torch.float32),
            "opacities": torch.tensor(rng.uniform(0.6, 0.95, n), dtype=torch.float32),
            "sh": torch.tensor(sh, dtype=torch.float32), "rgb": rgb}


def circle_poses(n_views: int, radius: float = 1.4, height: float = 0.9, target=(0, 0, 0.3),
                 offset: float = 0.0) -> list[Pose]:
    """Cameras on a circle looking at ``target``; ``offset`` 0.5 gives the poses halfway between."""
    out = []
    for i in range(n_views):
        a = 2 * np.pi * (i + offset) / n_views
        out.append(Pose.look_at([radius * np.cos(a), radius * np.sin(a), height], target))
    return out


def render_gt(gt: dict, camera: Camera, pose: Pose) -> np.ndarray:
    from baselines.gs.rasterizer import rasterize

    with torch.no_grad():
        out = rasterize(gt["means"], gt["quats"], gt["scales"], gt["opacities"], gt["sh"],
                        torch.tensor(pose.matrix, dtype=torch.float32), torch.tensor(camera.K, dtype=torch.float32),
                        camera.width, camera.height, 0, torch.zeros(3), backend="torch")
    return out.color.clamp(0, 1).numpy()


def make_gs_scene(root: Path, n_views: int = 8, size: tuple[int, int] = (64, 48), n: int = 300,
                  point_noise: float = 0.01, seed: int = 0, extra_points: np.ndarray | None = None) -> Path:
    """Write a scene; sparse points = the Gaussians' centres + noise (m), their colours, plus
    ``extra_points`` (M, 3) in grey."""
    root = Path(root)
    gt = ground_truth(n, seed)
    w, h = size
    cam = Camera.pinhole(0.9 * w, 0.9 * w, w / 2, h / 2, w, h)
    rng = np.random.default_rng(seed + 1)
    xyz = gt["means"].numpy().astype(np.float64) + rng.normal(0, point_noise, (n, 3))
    rgb = np.round(gt["rgb"] * 255).astype(np.uint8)
    if extra_points is not None:
        xyz = np.concatenate([xyz, extra_points])
        rgb = np.concatenate([rgb, np.full((len(extra_points), 3), 128, np.uint8)])
    points = Points3D(np.arange(1, len(xyz) + 1), xyz, rgb, np.full(len(xyz), 0.5))
    views = []
    for i, pose in enumerate(circle_poses(n_views)):
        name = f"view_{i:03d}.png"
        write_image(root / "images" / name, render_gt(gt, cam, pose))
        views.append(View(name, 1, pose, image_id=i + 1))
    write_model(root / "sparse" / "0", {1: cam}, views, points)
    return root
