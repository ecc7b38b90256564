"""The dataset's layout: a data root holds scene folders, each with ``images/`` and ``sparse/0``.

Scenes may sit at any depth (e.g. ``corn/plant02/2024-07-12/``); a folder is a scene when it
holds ``images/`` and a COLMAP model in ``sparse/0`` (or directly in ``sparse/``).
"""

from __future__ import annotations

from pathlib import Path

from plantbench.core.scene import Scene, View
from plantbench.data import card as cards
from plantbench.errors import UserError
from plantbench.io.colmap import MODEL_FILES, read_model

IMAGE_EXTENSIONS = {".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp"}
_LAYOUT_FIX = "each scene needs images/ and sparse/0 with cameras, images, points3D (.bin or .txt)"


def sparse_dir(scene_dir: Path) -> Path | None:
    """The model folder of a scene (``sparse/0`` or ``sparse``), or None."""
    for cand in (scene_dir / "sparse" / "0", scene_dir / "sparse"):
        if any((cand / f"{MODEL_FILES[0]}.{e}").is_file() for e in ("bin", "txt")):
            return cand
    return None


def is_scene_dir(path: Path) -> bool:
    return (path / "images").is_dir() and sparse_dir(path) is not None


def discover_scenes(root: str | Path) -> list[Path]:
    """All scene folders under ``root`` (``root`` itself if it is one), sorted."""
    root = Path(root)
    if not root.is_dir():
        raise UserError("no such folder", path=root, fix="give the data root or a scene folder")
    if is_scene_dir(root):
        return [root]
    found = sorted(p.parent for p in root.rglob("images") if p.is_dir() and is_scene_dir(p.parent))
    # a scene folder inside another is that scene's data (a synthetic scene's gt/novel)
    found = [p for p in found if not any(o in p.parents for o in found)]
    if not found:
        raise UserError("no scenes found", path=root, fix=_LAYOUT_FIX)
    return found


def list_images(scene_dir: Path) -> list[Path]:
    """Image files under ``images/`` (recursively), sorted."""
    return sorted(p for p in (scene_dir / "images").rglob("*")
                  if p.suffix.lower() in IMAGE_EXTENSIONS and p.is_file())


def load_scene(scene_dir: str | Path, root: str | Path | None = None,
               check_images: bool = True) -> Scene:
    """Read a scene folder -> Scene (model, card, per-view metadata).

    ``check_images`` verifies that every registered view's image exists and that its size
    matches its camera (reading image headers only).
    """
    from plantbench.core.image import image_size

    scene_dir = Path(scene_dir)
    if not scene_dir.is_dir():
        raise UserError("no such scene folder", path=scene_dir, fix=_LAYOUT_FIX)
    sdir = sparse_dir(scene_dir)
    if sdir is None or not (scene_dir / "images").is_dir():
        missing = "sparse/0" if sdir is None else "images/"
        raise UserError(f"not a scene folder (no {missing})", path=scene_dir, fix=_LAYOUT_FIX)
    cameras, views, points = read_model(sdir)
    if not views:
        raise UserError("the model has no registered images", path=sdir,
                        fix="run COLMAP's mapper to register images first")
    card = cards.read_card(scene_dir)
    rel = scene_dir.relative_to(root) if root is not None and Path(root) in scene_dir.parents \
        else Path(scene_dir.name)
    inferred = cards.infer_from_path(rel)
    per_view = cards.read_views_csv(scene_dir)
    if per_view:
        views = [View(**{**v.__dict__, **per_view.get(v.name, {})}) for v in views]
    meta = {**inferred, **card}
    known = ("id", "crop", "plant", "date")
    scene = Scene(
        root=scene_dir,
        cameras=cameras,
        views=views,
        points=points,
        scene_id=str(meta.get("id", rel.as_posix())),
        crop=meta.get("crop"),
        plant=None if meta.get("plant") is None else str(meta["plant"]),
        date=None if meta.get("date") is None else str(meta["date"]),
        extra={k: v for k, v in card.items() if k not in known},
    )
    if check_images:
        for v in scene.views:
            path = scene.image_path(v)
            if not path.is_file():
                raise UserError(f"image of registered view {v.name!r} is missing", path=path,
                                fix="restore the image or remove the view from the model")
            cam = scene.camera(v)
            try:
                w, h = image_size(path)
            except Exception as exc:
                raise UserError(f"unreadable image ({exc})", path=path,
                                fix="restore the image file") from exc
            if (w, h) != (cam.width, cam.height):
                raise UserError(
                    f"image is {w}x{h} but camera {v.camera_id} in the model is "
                    f"{cam.width}x{cam.height}", path=path,
                    fix="use the images the model was made from, or rescale the model to match")
    return scene
