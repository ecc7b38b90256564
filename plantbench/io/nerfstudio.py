"""nerfstudio ``transforms.json``: the one place where OpenCV world-to-camera poses become
OpenGL camera-to-world matrices (+x right, +y up, -z forward)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from plantbench.core.camera import Camera
from plantbench.core.scene import Scene

_OPENCV_TO_OPENGL = np.diag([1.0, -1.0, -1.0, 1.0])
_NS_MODEL = {"SIMPLE_PINHOLE": "OPENCV", "PINHOLE": "OPENCV", "SIMPLE_RADIAL": "OPENCV",
             "RADIAL": "OPENCV", "OPENCV": "OPENCV", "FULL_OPENCV": "OPENCV"}


def camera_to_world_gl(w2c: np.ndarray) -> np.ndarray:
    """4x4 OpenCV world-to-camera -> 4x4 OpenGL camera-to-world."""
    return np.linalg.inv(w2c) @ _OPENCV_TO_OPENGL


def _intrinsics(cam: Camera) -> dict:
    if cam.model == "FULL_OPENCV":
        raise ValueError("nerfstudio's OPENCV model has no k4-k6; undistort first")
    d = cam.distortion
    k1 = d.get("k1", d.get("k", 0.0))
    return {"camera_model": _NS_MODEL[cam.model], "fl_x": cam.fx, "fl_y": cam.fy, "cx": cam.cx,
            "cy": cam.cy, "w": cam.width, "h": cam.height, "k1": k1, "k2": d.get("k2", 0.0),
            "p1": d.get("p1", 0.0), "p2": d.get("p2", 0.0)}


def write_transforms(scene: Scene, path: str | Path, image_prefix: str = "images") -> None:
    """Write ``transforms.json`` for ``scene``; intrinsics global if one camera, else per frame."""
    single = len(scene.cameras) == 1
    out: dict = dict(_intrinsics(next(iter(scene.cameras.values())))) if single else {}
    frames = []
    for v in scene.views:
        frame = {"file_path": f"{image_prefix}/{v.name}",
                 "transform_matrix": camera_to_world_gl(v.pose.matrix).tolist()}
        if not single:
            frame.update(_intrinsics(scene.camera(v)))
        frames.append(frame)
    out["frames"] = frames
    Path(path).write_text(json.dumps(out, indent=2))
