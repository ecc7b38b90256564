"""Dataset folders (``images/`` + ``sparse/0``) handed to external methods.

``training_dataset``: the scene with some images replaced. The COLMAP files are copied (the
method may write beside them: graphdeco writes ``sparse/0/points3D.ply``), unchanged images
are symbolic links to the originals (copies where links are impossible), replacements are
copied, or re-encoded when their format differs from the view's file name.

``render_dataset``: the cameras to render, as a COLMAP model with black placeholder images of
the right sizes (a 3DGS render script loads an image per camera) and the training points.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from plantbench.bench.method import CameraSpec
from plantbench.core.scene import Points3D, Scene, View
from plantbench.errors import UserError


def _link_or_copy(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.symlink(src.resolve(), dst)
    except OSError:
        shutil.copy2(src, dst)


def _copy_image(src: Path, dst: Path) -> None:
    """Copy ``src`` to ``dst``, re-encoding when the suffixes name different formats."""
    from plantbench.core.image import read_image, write_image

    dst.parent.mkdir(parents=True, exist_ok=True)
    norm = {".jpeg": ".jpg", ".tiff": ".tif"}
    a, b = (norm.get(s.lower(), s.lower()) for s in (src.suffix, dst.suffix))
    if a == b:
        shutil.copy2(src, dst)
    else:
        write_image(dst, read_image(src), jpeg_quality=100)


def _write_sparse(scene: Scene, dest: Path) -> None:
    """The scene's COLMAP model into ``dest``: its own files when they describe exactly these
    views, else written from the Scene object."""
    from plantbench.data.layout import sparse_dir
    from plantbench.io.colmap import read_model, write_model

    dest.mkdir(parents=True, exist_ok=True)
    src = sparse_dir(scene.root) if scene.root is not None else None
    if src is not None:
        try:
            _, views, _ = read_model(src)
            same = sorted(v.name for v in views) == sorted(v.name for v in scene.views)
        except UserError:
            same = False
        if same:
            for f in src.iterdir():
                if f.is_file():
                    shutil.copy2(f, dest / f.name)
            return
    write_model(dest, scene.cameras, scene.views, scene.points)


def training_dataset(scene: Scene, dest: Path, images: Mapping[str, Path] | None = None) -> Path:
    """Build ``dest/images`` and ``dest/sparse/0`` for training (``dest`` is replaced)."""
    from plantbench.bench.method import replacement_images

    images = replacement_images(scene, images)
    if dest.exists():
        shutil.rmtree(dest)
    _write_sparse(scene, dest / "sparse" / "0")
    for v in scene.views:
        target = dest / "images" / v.name
        if v.name in images:
            if not images[v.name].is_file():
                raise UserError("replacement image does not exist", path=images[v.name],
                                fix="write the replacement images before calling fit")
            _copy_image(images[v.name], target)
        else:
            _link_or_copy(scene.image_path(v), target)
    return dest


def render_dataset(cameras: Sequence[CameraSpec], dest: Path, points_from: Path | None = None) -> Path:
    """Build a dataset of ``cameras`` with black placeholder images (``dest`` is replaced).
    Sparse points are read from the COLMAP model ``points_from`` when given."""
    from plantbench.core.image import write_image
    from plantbench.io.colmap import read_model, write_model

    if dest.exists():
        shutil.rmtree(dest)
    cams, views = {}, []
    ids: dict = {}
    for i, spec in enumerate(cameras):
        key = spec.camera
        if key not in ids:
            ids[key] = len(ids) + 1
            cams[ids[key]] = spec.camera
        views.append(View(spec.name, ids[key], spec.pose, image_id=i + 1))
        write_image(dest / "images" / spec.name, np.zeros((spec.camera.height, spec.camera.width, 3), np.uint8))
    points = Points3D.empty()
    if points_from is not None:
        try:
            _, _, points = read_model(points_from)
        except UserError:
            points = Points3D.empty()
    write_model(dest / "sparse" / "0", cams, views, points)
    return dest
