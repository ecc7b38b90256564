"""The one data model every source produces: a Scene of posed views plus sparse points."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from plantbench.core.camera import Camera
from plantbench.core.geometry import Pose

CROPS: dict[str, str] = {  # canonical crop id -> Table I name
    "bean": "Bean",
    "corn": "Corn",
    "soybean_green": "Soy bean (green)",
    "soybean_yellow": "Soy bean (yellow)",
    "sugar_beet": "Sugar beet",
}


@dataclass(frozen=True)
class View:
    """One registered image.

    ``name`` is the image path relative to the scene's image folder. ``keypoints`` (K, 2) are
    pixel positions of 2D observations, ``point3d_ids`` (K,) the observed 3D point id or -1.
    ``gimbal_tilt`` is in radians below the horizon, ``capture_time`` in seconds.
    """

    name: str
    camera_id: int
    pose: Pose
    image_id: int = 0
    circle: int | None = None
    gimbal_tilt: float | None = None
    capture_time: float | None = None
    keypoints: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    point3d_ids: np.ndarray = field(default_factory=lambda: np.zeros((0,), dtype=np.int64))


@dataclass(frozen=True)
class Points3D:
    """Sparse points: ids (N,) int64, xyz (N, 3) metres, rgb (N, 3) uint8, error (N,) pixels."""

    ids: np.ndarray
    xyz: np.ndarray
    rgb: np.ndarray
    error: np.ndarray

    @classmethod
    def empty(cls) -> Points3D:
        return cls(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3), np.uint8), np.zeros(0))

    def __len__(self) -> int:
        return len(self.ids)


@dataclass(frozen=True)
class Scene:
    """A scene: cameras by id, views, sparse points, and where its images live.

    Metadata from the scene card: ``scene_id``, ``crop`` (a key of ``CROPS`` or free text),
    ``plant``, ``date`` (ISO string), ``extra`` (any other card fields).
    """

    root: Path
    cameras: dict[int, Camera]
    views: list[View]
    points: Points3D
    image_dir: Path | None = None
    scene_id: str = ""
    crop: str | None = None
    plant: str | None = None
    date: str | None = None
    extra: dict = field(default_factory=dict)

    @property
    def images_path(self) -> Path:
        return self.image_dir if self.image_dir is not None else self.root / "images"

    def image_path(self, view: View) -> Path:
        return self.images_path / view.name

    def camera(self, view: View) -> Camera:
        return self.cameras[view.camera_id]

    def view(self, name: str) -> View:
        for v in self.views:
            if v.name == name:
                return v
        raise KeyError(name)

    def replace(self, **changes) -> Scene:
        return replace(self, **changes)

    def reprojection_errors(self) -> np.ndarray:
        """Pixel distance between each 2D observation and its 3D point's projection, (M,)."""
        if len(self.points) == 0:
            return np.zeros(0)
        index = {int(i): k for k, i in enumerate(self.points.ids)}
        errs = []
        for v in self.views:
            mask = v.point3d_ids >= 0
            if not mask.any():
                continue
            rows = np.array([index[int(i)] for i in v.point3d_ids[mask]])
            pc = v.pose.apply(self.points.xyz[rows])
            front = pc[:, 2] > 1e-9
            uv = self.camera(v).project(pc[front])
            errs.append(np.linalg.norm(uv - v.keypoints[mask][front], axis=1))
        return np.concatenate(errs) if errs else np.zeros(0)

    def center_and_extent(self) -> tuple[np.ndarray, float]:
        """Mean camera centre and 1.1 x the largest camera distance from it (3DGS's extent)."""
        c = np.stack([v.pose.center for v in self.views])
        mean = c.mean(axis=0)
        return mean, 1.1 * float(np.linalg.norm(c - mean, axis=1).max())
