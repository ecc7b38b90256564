"""Reading a synthetic scene's ground truth (``gt/``) back.

    gt = load_ground_truth("out/sugar_beet-low")
    gt.canonical_images["c1_00.png"]     # (H, W, 3) float32 RGB in [0, 1], rest pose
    gt.canonical_depths["c1_00.png"]     # (H, W) float32 z-depth, metres (0 = no surface)
    gt.canonical_masks["c1_00.png"]      # (H, W) bool, plant pixels
    gt.canonical_labels["c1_00.png"]     # (H, W) uint8: 0 soil/sky, 1 plant, 2 marker
    gt.observed_depths / observed_masks / observed_labels   # the same for images/ (posed leaves)
    gt.novel                             # Scene of the held-out views (cameras, poses, points)
    gt.novel_images / novel_depths / novel_masks / novel_labels
    gt.mesh_path                         # rest-pose plant mesh (PLY)
    gt.motion                            # per view x leaf angles and per-leaf parameters
    gt.posed_plant_vertices("c1_00.png") # (N, 3) plant vertices as observed in that view

Image mappings load lazily (a file is read on each access; wrap in ``dict(...)`` to keep all).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from plantbench.core.scene import Scene
from plantbench.errors import UserError
from plantbench.synth.files import DEPTH_SCALE, read_png

GT = "gt"
LABEL_PLANT = 1


class LazyImages(Mapping):
    """Read-only mapping view name -> array, loaded from ``folder/name`` on access."""

    def __init__(self, folder: Path, names: list[str], load: Callable[[Path], np.ndarray]):
        self.folder, self._names, self._load = folder, list(names), load

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self._names:
            raise KeyError(name)
        path = self.folder / name
        if not path.is_file():
            raise UserError("ground-truth image missing", path=path, fix="re-render the scene with plantbench synth")
        return self._load(path)

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)


def _rgb(path: Path) -> np.ndarray:
    from plantbench.core.image import read_image

    return read_image(path)


def _depth(path: Path) -> np.ndarray:
    return read_png(path).astype(np.float32) / DEPTH_SCALE


def _labels(path: Path) -> np.ndarray:
    return read_png(path)


def _mask(path: Path) -> np.ndarray:
    return read_png(path) == LABEL_PLANT


@dataclass(frozen=True)
class Motion:
    """Leaf motion per view: ``angles`` (V, L, 4) = pitch, yaw, twist, bend (rad) by ``view_names``.

    Per leaf: ``origin`` (L, 3) attachment (m), ``frame`` (L, 3, 3) axes as columns, ``length``
    (L,) m, ``kind`` (L,), ``compliance`` (L,), ``moving`` (L,) bool. Per view: ``capture_time``
    (V,) s and ``uav_position`` (V, 3) m. ``wind_direction`` (3,).
    """

    view_names: tuple[str, ...]
    angles: np.ndarray
    origin: np.ndarray
    frame: np.ndarray
    length: np.ndarray
    kind: tuple[str, ...]
    compliance: np.ndarray
    moving: np.ndarray
    capture_time: np.ndarray
    uav_position: np.ndarray
    wind_direction: np.ndarray

    def for_view(self, name: str) -> np.ndarray:
        """(L, 4) angles of the leaves in view ``name``."""
        return self.angles[self.view_names.index(name)]

    def displaced_leaves(self, name: str) -> np.ndarray:
        """Indices of the leaves not at rest in view ``name``."""
        return np.flatnonzero(np.any(self.for_view(name) != 0.0, axis=1))


@dataclass(frozen=True)
class GroundTruth:
    root: Path
    config: dict  # the scene's SceneConfig as a dict (see plantbench.synth.config)
    seed: int
    variant: str  # Mitsuba variant that rendered it
    view_names: tuple[str, ...]
    novel_names: tuple[str, ...]
    markers: dict  # gt/markers.json: layout, dictionary, markers[id, size_m, centre, rotation, corners]

    @property
    def gt_dir(self) -> Path:
        return self.root / GT

    @property
    def mesh_path(self) -> Path:
        return self.gt_dir / "mesh" / "plant.ply"

    def _images(self, sub: str, kind: str, names) -> LazyImages:
        load = {"images": _rgb, "depth": _depth, "mask": _mask, "labels": _labels}[kind]
        folder = "mask" if kind == "labels" else kind
        return LazyImages(self.gt_dir / sub / folder, list(names), load)

    @property
    def canonical_images(self) -> LazyImages:
        return self._images("canonical", "images", self.view_names)

    @property
    def canonical_depths(self) -> LazyImages:
        return self._images("canonical", "depth", self.view_names)

    @property
    def canonical_masks(self) -> LazyImages:
        return self._images("canonical", "mask", self.view_names)

    @property
    def canonical_labels(self) -> LazyImages:
        return self._images("canonical", "labels", self.view_names)

    @property
    def observed_depths(self) -> LazyImages:
        return self._images("observed", "depth", self.view_names)

    @property
    def observed_masks(self) -> LazyImages:
        return self._images("observed", "mask", self.view_names)

    @property
    def observed_labels(self) -> LazyImages:
        return self._images("observed", "labels", self.view_names)

    @property
    def novel_images(self) -> LazyImages:
        return self._images("novel", "images", self.novel_names)

    @property
    def novel_depths(self) -> LazyImages:
        return self._images("novel", "depth", self.novel_names)

    @property
    def novel_masks(self) -> LazyImages:
        return self._images("novel", "mask", self.novel_names)

    @property
    def novel_labels(self) -> LazyImages:
        return self._images("novel", "labels", self.novel_names)

    @cached_property
    def novel(self) -> Scene | None:
        """The held-out views as a Scene (``gt/novel`` is a scene folder); None if there are none."""
        from plantbench.data.layout import load_scene

        if not self.novel_names:
            return None
        return load_scene(self.gt_dir / "novel", check_images=False)

    @cached_property
    def motion(self) -> Motion:
        with np.load(self.gt_dir / "motion.npz") as z:
            return Motion(tuple(str(n) for n in z["view_names"]), z["angles"], z["leaf_origin"], z["leaf_frame"],
                          z["leaf_length"], tuple(str(k) for k in z["leaf_kind"]), z["compliance"], z["moving"],
                          z["capture_time"], z["uav_position"], z["wind_direction"])

    @cached_property
    def plant_mesh(self) -> dict[str, np.ndarray]:
        """Rest mesh arrays: vertices (N, 3) m, faces (F, 3), uv (N, 2), vertex_leaf (N,) (-1 = stem),
        local_vertices (N, 3) (unit frame of each vertex's leaf; world for the stem), atlas."""
        with np.load(self.gt_dir / "plant.npz") as z:
            return {k: z[k] for k in z.files}

    @cached_property
    def points(self) -> dict[str, np.ndarray]:
        """Sparse-point ground truth by point id: ids (P,), label (P,) 0 soil / 1 plant / 2 marker,
        leaf (P,) leaf index or -1."""
        with np.load(self.gt_dir / "points.npz") as z:
            return {k: z[k] for k in z.files}

    def posed_plant_vertices(self, view_name: str) -> np.ndarray:
        """(N, 3) plant vertices with the leaves as in the observed image ``view_name``."""
        from plantbench.synth.plants import pose_unit

        mesh, motion = self.plant_mesh, self.motion
        out = mesh["vertices"].copy()
        for leaf, angles in enumerate(motion.for_view(view_name)):
            if not angles.any():
                continue
            sel = mesh["vertex_leaf"] == leaf
            out[sel] = pose_unit(mesh["local_vertices"][sel], motion.origin[leaf], motion.frame[leaf],
                                 float(motion.length[leaf]), angles)
        return out


def moving_region(observed: np.ndarray, canonical: np.ndarray, threshold: float = 2 / 255,
                  grow_px: int = 2) -> np.ndarray:
    """(H, W) bool: where the observed and canonical (H, W, 3) images in [0, 1] differ by more
    than ``threshold`` in any channel, grown by ``grow_px`` pixels (the moved parts and their
    shadows)."""
    import cv2

    diff = (np.abs(observed - canonical).max(-1) > threshold).astype(np.uint8)
    size = 2 * grow_px + 1
    return cv2.dilate(diff, np.ones((size, size), np.uint8)) > 0


def is_synthetic(scene_dir: str | Path) -> bool:
    """Whether a scene folder carries synthetic ground truth."""
    return (Path(scene_dir) / GT / "config.json").is_file()


def load_ground_truth(scene_dir: str | Path) -> GroundTruth:
    """The ground truth of a scene written by ``plantbench synth``."""
    root = Path(scene_dir)
    path = root / GT / "config.json"
    if not path.is_file():
        raise UserError("no synthetic ground truth (gt/config.json)", path=root,
                        fix="use a scene written by plantbench synth")
    try:
        meta = json.loads(path.read_text())
        markers = json.loads((root / GT / "markers.json").read_text())
        return GroundTruth(root, meta["config"], int(meta["seed"]), str(meta["variant"]), tuple(meta["views"]),
                           tuple(meta["novel_views"]), markers)
    except (OSError, ValueError, KeyError) as exc:
        raise UserError(f"unreadable ground truth ({exc})", path=path,
                        fix="re-render the scene with plantbench synth") from exc
