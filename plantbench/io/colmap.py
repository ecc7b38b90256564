"""COLMAP models through pycolmap: binary and text, COLMAP 4 rigs/frames tolerated.

The model folder (``sparse/0``) holds cameras, images and points3D as ``.bin`` or ``.txt``;
COLMAP 4 adds rigs and frames, which are read when present and written as trivial rigs.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from plantbench.core.camera import CAMERA_MODELS, Camera
from plantbench.core.geometry import Pose
from plantbench.core.scene import Points3D, View
from plantbench.errors import UserError

MODEL_FILES = ("cameras", "images", "points3D")
_MODEL_IDS = {0: "SIMPLE_PINHOLE", 1: "PINHOLE", 2: "SIMPLE_RADIAL", 3: "RADIAL", 4: "OPENCV",
              5: "OPENCV_FISHEYE", 6: "FULL_OPENCV", 7: "FOV", 8: "SIMPLE_RADIAL_FISHEYE",
              9: "RADIAL_FISHEYE", 10: "THIN_PRISM_FISHEYE", 11: "RAD_TAN_THIN_PRISM_FISHEYE"}
_NUM_PARAMS = {0: 3, 1: 4, 2: 4, 3: 5, 4: 8, 5: 8, 6: 12, 7: 5, 8: 4, 9: 5, 10: 12, 11: 16}


def model_format(sparse_dir: Path) -> str:
    """'bin' or 'txt', whichever complete set of model files the folder holds."""
    for ext in ("bin", "txt"):
        if all((sparse_dir / f"{n}.{ext}").is_file() for n in MODEL_FILES):
            return ext
    present = sorted(p.name for p in sparse_dir.glob("*")) if sparse_dir.is_dir() else []
    raise UserError(
        f"no COLMAP model (cameras, images, points3D as .bin or .txt); found {present or 'nothing'}",
        path=sparse_dir,
        fix="point to a scene folder with sparse/0 written by COLMAP",
    )


def read_model(sparse_dir: str | Path) -> tuple[dict[int, Camera], list[View], Points3D]:
    """Read a COLMAP model folder -> (cameras by id, views sorted by name, points)."""
    import pycolmap

    sparse_dir = Path(sparse_dir)
    ext = model_format(sparse_dir)
    _check_camera_models(sparse_dir, ext)
    try:
        rec = pycolmap.Reconstruction(str(sparse_dir))
    except Exception as exc:  # pycolmap raises ValueError/RuntimeError on bad files
        bad = _find_corrupt_binary(sparse_dir) if ext == "bin" else None
        raise UserError(
            f"truncated or corrupt COLMAP model file ({str(exc).strip()[:160]})",
            path=bad or sparse_dir,
            fix="re-export the model from COLMAP (colmap model_converter) or restore the file",
        ) from exc

    cameras = {}
    for cid, cam in rec.cameras.items():
        name = cam.model.name
        if name not in CAMERA_MODELS:
            raise _unknown_model(sparse_dir / f"cameras.{ext}", name)
        cameras[int(cid)] = from_pycolmap_camera(cam)

    views = []
    for iid, img in rec.images.items():
        if not img.has_pose:
            continue  # not registered
        pose = img.cam_from_world()
        pts2d = img.points2D
        kp = np.array([p.xy for p in pts2d], dtype=np.float64).reshape(-1, 2)
        ids = np.array([p.point3D_id if p.has_point3D() else -1 for p in pts2d], dtype=np.int64)
        views.append(View(name=img.name, camera_id=int(img.camera_id), image_id=int(iid),
                          pose=Pose(pose.rotation.matrix(), pose.translation),
                          keypoints=kp, point3d_ids=ids))
    views.sort(key=lambda v: v.name)

    pids = sorted(rec.points3D.keys())
    if pids:
        pts = [rec.points3D[i] for i in pids]
        points = Points3D(np.array(pids, dtype=np.int64), np.array([p.xyz for p in pts]),
                          np.array([p.color for p in pts], dtype=np.uint8),
                          np.array([p.error for p in pts], dtype=np.float64))
    else:
        points = Points3D.empty()
    return cameras, views, points


def write_model(sparse_dir: str | Path, cameras: dict[int, Camera], views: list[View],
                points: Points3D, text: bool = False) -> None:
    """Write a COLMAP model (binary by default) with one trivial rig per camera."""
    import pycolmap

    sparse_dir = Path(sparse_dir)
    if text and any(any(ch.isspace() for ch in v.name) for v in views):
        bad = next(v.name for v in views if any(ch.isspace() for ch in v.name))
        raise UserError(f"image name {bad!r} has whitespace, which COLMAP's text format cannot hold",
                        path=sparse_dir, fix="write the binary model or rename the images")
    sparse_dir.mkdir(parents=True, exist_ok=True)
    rec = pycolmap.Reconstruction()
    for cid, cam in cameras.items():
        rec.add_camera_with_trivial_rig(to_pycolmap_camera(cam, cid))
    point_index = {int(i): k for k, i in enumerate(points.ids)}
    observations: dict[int, list[tuple[int, int]]] = {}
    for k, v in enumerate(views):
        iid = v.image_id or k + 1
        img = pycolmap.Image(name=v.name, camera_id=int(v.camera_id), image_id=int(iid))
        img.points2D = pycolmap.Point2DList([pycolmap.Point2D(np.asarray(xy)) for xy in v.keypoints])
        rec.add_image_with_trivial_frame(
            img, pycolmap.Rigid3d(pycolmap.Rotation3d(v.pose.R), v.pose.t))
        for idx, pid in enumerate(v.point3d_ids):
            if pid >= 0:
                observations.setdefault(int(pid), []).append((int(iid), idx))
    for pid, k in point_index.items():
        track = pycolmap.Track()
        for iid, idx in observations.get(pid, []):
            track.add_element(iid, idx)
        p3 = pycolmap.Point3D()
        p3.xyz = points.xyz[k]
        p3.color = points.rgb[k].astype(np.uint8)
        p3.error = float(points.error[k])
        p3.track = track
        rec.add_point3D_with_id(pid, p3)
    if text:
        rec.write_text(str(sparse_dir))
    else:
        rec.write_binary(str(sparse_dir))


def _unknown_model(path: Path, name: str) -> UserError:
    return UserError(
        f"unknown camera model {name!r}",
        path=path,
        fix=f"use one of {', '.join(CAMERA_MODELS)} (re-run COLMAP with --ImageReader.camera_model)",
    )


def _check_camera_models(sparse_dir: Path, ext: str) -> None:
    """Fail early, naming cameras.* , if a camera model is one we do not support."""
    path = sparse_dir / f"cameras.{ext}"
    if ext == "txt":
        for line in path.read_text(errors="replace").splitlines():
            fields = line.split()
            if fields and not line.lstrip().startswith("#") and len(fields) >= 2:
                if fields[1] not in CAMERA_MODELS:
                    raise _unknown_model(path, fields[1])
        return
    data = path.read_bytes()
    try:
        (n,) = struct.unpack_from("<Q", data, 0)
        off = 8
        for _ in range(n):
            _, model_id = struct.unpack_from("<ii", data, off)
            name = _MODEL_IDS.get(model_id, f"model id {model_id}")
            if name not in CAMERA_MODELS:
                raise _unknown_model(path, name)
            off += 8 + 16 + 8 * _NUM_PARAMS[model_id]
    except struct.error:
        pass  # truncation is reported by the full read


def _find_corrupt_binary(sparse_dir: Path) -> Path | None:
    """Walk the binary files' record structure; return the first that does not add up."""
    def walk(path: Path, record) -> bool:
        data = path.read_bytes()
        try:
            (n,) = struct.unpack_from("<Q", data, 0)
            off = 8
            for _ in range(n):
                off = record(data, off)
            return off == len(data)
        except (struct.error, KeyError, ValueError):
            return False

    def camera(data: bytes, off: int) -> int:
        _, mid = struct.unpack_from("<ii", data, off)
        return off + 8 + 16 + 8 * _NUM_PARAMS[mid]

    def image(data: bytes, off: int) -> int:
        off += 4 + 56 + 4
        end = data.index(b"\0", off)
        (m,) = struct.unpack_from("<Q", data, end + 1)
        off = end + 1 + 8 + 24 * m
        if off > len(data):
            raise ValueError
        return off

    def point(data: bytes, off: int) -> int:
        off += 8 + 24 + 3 + 8
        (m,) = struct.unpack_from("<Q", data, off)
        off += 8 + 8 * m
        if off > len(data):
            raise ValueError
        return off

    for name, rec in (("cameras", camera), ("images", image), ("points3D", point)):
        p = sparse_dir / f"{name}.bin"
        if not walk(p, rec):
            return p
    return None


def to_pycolmap_camera(cam: Camera, camera_id: int = 1):
    """Our Camera -> pycolmap.Camera (same model and parameters)."""
    import pycolmap

    pc = pycolmap.Camera.create_from_model_name(int(camera_id), cam.model, cam.fx, cam.width, cam.height)
    pc.params = list(cam.params)
    return pc


def from_pycolmap_camera(pc) -> Camera:
    """pycolmap.Camera -> our Camera."""
    return Camera(pc.model.name, pc.width, pc.height, tuple(np.asarray(pc.params)))
