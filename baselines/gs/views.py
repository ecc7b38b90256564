"""Training views for the GS trainer: camera matrices as tensors and the images to fit."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from plantbench.bench.method import CameraSpec
from plantbench.core.camera import Camera
from plantbench.core.geometry import Pose
from plantbench.core.scene import Scene
from plantbench.errors import UserError


@dataclass
class TrainView:
    """One view: viewmat (4, 4) world-to-camera, K (3, 3) pixels, image (H, W, 3) float32 in [0, 1]."""

    name: str
    viewmat: Tensor
    K: Tensor
    width: int
    height: int
    image: Tensor | None = None


def camera_tensors(camera: Camera, pose: Pose, where: Path | None = None, name: str = "") -> tuple[Tensor, Tensor]:
    """(viewmat (4, 4), K (3, 3)) float32 of a pinhole camera; distorted cameras are refused."""
    if camera.is_distorted:
        raise UserError(f"{camera.model} camera of {name!r} has distortion; the GS rasteriser renders pinhole "
                        "cameras", path=where, fix="undistort the scene first: plantbench convert SRC DST --factor 1")
    return torch.tensor(pose.matrix, dtype=torch.float32), torch.tensor(camera.K, dtype=torch.float32)


def spec_view(spec: CameraSpec) -> TrainView:
    """A render-only view from a CameraSpec."""
    viewmat, K = camera_tensors(spec.camera, spec.pose, name=spec.name)
    return TrainView(spec.name, viewmat, K, spec.camera.width, spec.camera.height)


def load_views(scene: Scene, images: Mapping[str, Path] | None = None) -> list[TrainView]:
    """The scene's views with their images; ``images`` replaces some by name (same size)."""
    from plantbench.bench.method import replacement_images
    from plantbench.core.image import read_image

    images = replacement_images(scene, images)
    sparse = scene.root / "sparse"
    out = []
    for v in scene.views:
        cam = scene.camera(v)
        viewmat, K = camera_tensors(cam, v.pose, sparse, v.name)
        path = images.get(v.name, scene.image_path(v))
        img = read_image(path)
        if img.shape[:2] != (cam.height, cam.width):
            raise UserError(f"image is {img.shape[1]}x{img.shape[0]} but view {v.name!r} has a "
                            f"{cam.width}x{cam.height} camera", path=path,
                            fix="give images of the size of the scene's cameras")
        out.append(TrainView(v.name, viewmat, K, cam.width, cam.height, torch.from_numpy(np.ascontiguousarray(img))))
    if not out:
        raise UserError("scene has no views", path=scene.root, fix="give a scene with registered images")
    return out
