"""Test data: known cameras and 3D points projected into synthetic textured images, written as a
COLMAP model (binary or text), so that conversions can be checked against exact geometry."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from plantbench.core import Camera, Points3D, Pose, View
from plantbench.io.colmap import write_model

DISTORTED = {
    "SIMPLE_RADIAL": lambda f, cx, cy: (f, cx, cy, -0.08),
    "RADIAL": lambda f, cx, cy: (f, cx, cy, -0.06, 0.02),
    "OPENCV": lambda f, cx, cy: (f, f * 1.01, cx, cy, 0.1142 / 4, -0.2623 / 8, -0.0046, 0.0026),
}


def make_camera(model: str, width: int, height: int) -> Camera:
    f, cx, cy = 0.7 * width, width / 2 + 3.3, height / 2 - 2.1
    if model == "SIMPLE_PINHOLE":
        return Camera(model, width, height, (f, cx, cy))
    if model == "PINHOLE":
        return Camera(model, width, height, (f, f * 1.02, cx, cy))
    return Camera(model, width, height, DISTORTED[model](f, cx, cy))


def textured_image(camera: Camera, pose: Pose, rng: np.random.Generator, points_uv: np.ndarray) -> np.ndarray:
    """A smooth random texture with a dot at each projected point (uint8 BGR)."""
    h, w = camera.height, camera.width
    base = rng.uniform(0, 255, (max(h // 16, 2), max(w // 16, 2), 3)).astype(np.uint8)
    img = cv2.resize(base, (w, h), interpolation=cv2.INTER_CUBIC)
    for u, v in points_uv:
        cv2.circle(img, (int(u), int(v)), 2, (255, 255, 255), -1)
    return img


def make_scene(root: Path, model: str = "OPENCV", n_views: int = 6, size: tuple[int, int] = (320, 240),
               text: bool = False, ext: str = ".jpg", n_points: int = 120, noise_px: float = 0.3,
               seed: int = 0) -> Path:
    """Write ``root/images`` and ``root/sparse/0``; keypoints = projections + Gaussian noise."""
    rng = np.random.default_rng(seed)
    root = Path(root)
    (root / "images").mkdir(parents=True, exist_ok=True)
    cam = make_camera(model, *size)
    xyz = rng.uniform(-0.25, 0.25, (n_points, 3)) + np.array([0, 0, 0.2])
    points = Points3D(np.arange(1, n_points + 1), xyz, rng.integers(0, 255, (n_points, 3)).astype(np.uint8),
                      np.full(n_points, noise_px))
    views = []
    for i in range(n_views):
        a = 2 * np.pi * i / n_views
        pose = Pose.look_at([1.5 * np.cos(a), 1.5 * np.sin(a), 1.0], [0, 0, 0.2])
        uv = cam.project(pose.apply(xyz))
        inside = (uv[:, 0] > 0) & (uv[:, 0] < size[0]) & (uv[:, 1] > 0) & (uv[:, 1] < size[1])
        kp = uv[inside] + rng.normal(0, noise_px, (int(inside.sum()), 2))
        name = f"img_{i:03d}{ext}"
        cv2.imwrite(str(root / "images" / name), textured_image(cam, pose, rng, uv[inside]))
        views.append(View(name, 1, pose, image_id=i + 1, keypoints=kp, point3d_ids=points.ids[inside]))
    write_model(root / "sparse" / "0", {1: cam}, views, points, text=text)
    return root
