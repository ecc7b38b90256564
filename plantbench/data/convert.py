"""``plantbench convert``: downscale a scene by an integer factor, undistort it, crop both sides
to multiples of 8, and export COLMAP (binary/text), a 3DGS-ready folder and transforms.json.

Geometry is exact under COLMAP's pixel convention: the image is first cropped at the top-left
to a multiple of R (no intrinsics change), then shrunk by exactly R, so f and c scale by 1/R;
distortion is removed with pycolmap's undistorter (camera and image), 2D observations follow
through the same camera models; the final crop to multiples of 8 is centred and shifts the
principal point.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from plantbench import __version__
from plantbench.core.camera import Camera
from plantbench.core.scene import Scene
from plantbench.data import card as cards
from plantbench.data.layout import load_scene, sparse_dir
from plantbench.errors import UserError

RECORD = "convert.json"
_JPEG = {".jpg", ".jpeg"}
_REDUCED_FLAGS = {2: "IMREAD_REDUCED_COLOR_2", 4: "IMREAD_REDUCED_COLOR_4", 8: "IMREAD_REDUCED_COLOR_8"}
REDUCED_MIN_PSNR = 40.0  # dB against area resizing, below which reduced decoding is not used


@dataclass(frozen=True)
class ConvertOptions:
    factor: int = 4
    undistort: bool = True
    model_format: str = "bin"  # bin | txt | both
    nerfstudio: bool = True
    decode: str = "auto"  # auto | reduced | area
    workers: int = 0  # 0 = one per core
    jpeg_quality: int = 95
    multiple: int = 8


def parse_factor(value: object) -> int:
    """The CLI's --factor: a positive integer, or a UserError saying so."""
    try:
        f = int(str(value))
        ok = str(f) == str(value).strip() and f >= 1
    except ValueError:
        ok = False
    if not ok:
        raise UserError(f"--factor {value!r} is not a positive integer", fix="use e.g. --factor 4")
    return f


# -- image decoding -----------------------------------------------------------------------------
def decode_area(path: Path, factor: int) -> np.ndarray:
    """Full decode, crop to a multiple of ``factor``, exact block average (INTER_AREA)."""
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_COLOR | cv2.IMREAD_ANYDEPTH)
    if img is None:
        raise UserError("cannot decode image", path=path, fix="restore the file")
    h, w = img.shape[0] // factor, img.shape[1] // factor
    if factor == 1:
        return img
    return cv2.resize(img[: h * factor, : w * factor], (w, h), interpolation=cv2.INTER_AREA)


def decode_reduced(path: Path, factor: int, size: tuple[int, int]) -> np.ndarray:
    """libjpeg's DCT-domain reduced decode (1/2, 1/4, 1/8), cut to ``size`` = (w, h)."""
    import cv2

    img = cv2.imread(str(path), getattr(cv2, _REDUCED_FLAGS[factor]))
    if img is None:
        raise UserError("cannot decode image", path=path, fix="restore the file")
    w, h = size
    return img[:h, :w]


def psnr_uint(a: np.ndarray, b: np.ndarray) -> float:
    peak = 65535.0 if a.dtype == np.uint16 else 255.0
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return float("inf") if mse == 0 else 10.0 * np.log10(peak * peak / mse)


# -- the conversion -----------------------------------------------------------------------------
def _scene_checksum(scene_dir: Path) -> str:
    h = hashlib.sha256()
    sdir = sparse_dir(scene_dir)
    for p in sorted(sdir.iterdir()):
        if p.is_file():
            h.update(p.name.encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def _centred_crop(cam: Camera, multiple: int) -> tuple[int, int, int, int]:
    w, h = cam.width - cam.width % multiple, cam.height - cam.height % multiple
    if w == 0 or h == 0:
        raise UserError(f"image {cam.width}x{cam.height} is smaller than {multiple} px after scaling",
                        fix="use a smaller --factor")
    return (cam.width - w) // 2, (cam.height - h) // 2, w, h


def convert_scene(src: str | Path, dst: str | Path, options: ConvertOptions = ConvertOptions(),
                  progress: bool = False) -> dict:
    """Convert the scene at ``src`` into the new folder ``dst``; returns the conversion record.

    ``dst`` appears only when complete (written under a temporary name, then renamed). A
    ``dst`` already holding the same conversion is left as it is (no-op); a ``src`` that is
    itself a plantbench conversion is refused for factor > 1 (no silent double scaling).
    """
    import cv2
    import pycolmap

    from plantbench.io.colmap import from_pycolmap_camera, to_pycolmap_camera, write_model
    from plantbench.io.nerfstudio import write_transforms

    t0 = time.perf_counter()
    src, dst = Path(src), Path(dst)
    factor = parse_factor(options.factor)
    if options.model_format not in ("bin", "txt", "both"):
        raise UserError(f"unknown model format {options.model_format!r}", fix="use bin, txt or both")
    if (src / RECORD).is_file() and factor > 1:
        prev = json.loads((src / RECORD).read_text())
        raise UserError(
            f"already converted by plantbench (factor {prev.get('factor')} from {prev.get('source')})",
            path=src, fix=f"convert the original scene with --factor {factor * int(prev.get('factor', 1))}")
    scene = load_scene(src, check_images=True)
    checksum = _scene_checksum(src)
    wanted = {"source": str(src.resolve()), "source_checksum": checksum, "factor": factor,
              "undistort": options.undistort, "multiple": options.multiple}
    if dst.exists():
        rec_path = dst / RECORD
        if rec_path.is_file():
            prev = json.loads(rec_path.read_text())
            if all(prev.get(k) == v for k, v in wanted.items()):
                return {**prev, "status": "up to date"}
        raise UserError("output folder already exists", path=dst,
                        fix="choose a new output folder or delete this one")

    # cameras after scaling, undistortion, crop
    undistort_opts = pycolmap.UndistortCameraOptions()
    scaled = {cid: cam.downscaled(factor) for cid, cam in scene.cameras.items()}
    undist = {}
    for cid, cam in scaled.items():
        undist[cid] = (from_pycolmap_camera(pycolmap.undistort_camera(undistort_opts, to_pycolmap_camera(cam)))
                       if options.undistort and cam.is_distorted else cam)
    crops = {cid: _centred_crop(cam, options.multiple) for cid, cam in undist.items()}
    final = {}
    for cid, cam in undist.items():
        c = cam.cropped(*crops[cid])
        final[cid] = c.as_pinhole() if not c.is_distorted else c

    # decoding method: reduced JPEG decoding where it matches area resizing within 40 dB
    first = scene.image_path(scene.views[0])
    all_jpeg = all(scene.image_path(v).suffix.lower() in _JPEG for v in scene.views)
    method, probe_psnr = "area", None
    if options.decode == "reduced" and not (all_jpeg and factor in _REDUCED_FLAGS):
        raise UserError("reduced decoding needs JPEG images and --factor 2, 4 or 8", path=first,
                        fix="use --decode area or auto")
    if options.decode in ("auto", "reduced") and all_jpeg and factor in _REDUCED_FLAGS:
        a = decode_area(first, factor)
        r = decode_reduced(first, factor, (a.shape[1], a.shape[0]))
        probe_psnr = psnr_uint(a, r)
        method = "reduced" if options.decode == "reduced" or probe_psnr >= REDUCED_MIN_PSNR else "area"

    tmp = dst.parent / f".{dst.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "images").mkdir(parents=True)
    try:
        def convert_one(view):
            cid = view.camera_id
            path = scene.image_path(view)
            size = (scaled[cid].width, scaled[cid].height)
            img = decode_reduced(path, factor, size) if method == "reduced" else decode_area(path, factor)
            if img.shape[1] != size[0] or img.shape[0] != size[1]:
                raise UserError(f"decoded size {img.shape[1]}x{img.shape[0]} differs from {size}", path=path,
                                fix="the file may be corrupt; restore it")
            if undist[cid] is not scaled[cid]:
                rgb = cv2.cvtColor(img if img.dtype == np.uint8 else (img >> 8).astype(np.uint8),
                                   cv2.COLOR_BGR2RGB)
                bmp, _ = pycolmap.undistort_image(undistort_opts, pycolmap.Bitmap.from_array(rgb),
                                                  to_pycolmap_camera(scaled[cid]))
                img = cv2.cvtColor(bmp.to_array(), cv2.COLOR_RGB2BGR)
            x0, y0, w, h = crops[cid]
            img = img[y0: y0 + h, x0: x0 + w]
            out = tmp / "images" / view.name
            out.parent.mkdir(parents=True, exist_ok=True)
            params = [cv2.IMWRITE_JPEG_QUALITY, options.jpeg_quality] if out.suffix.lower() in _JPEG else []
            if not cv2.imwrite(str(out), img, params):
                raise UserError("cannot write image", path=out, fix="check disk space and permissions")
            # 2D observations through the same chain of cameras
            kp = view.keypoints
            if len(kp):
                kp = kp / factor
                if undist[cid] is not scaled[cid]:
                    kp = undist[cid].project(scaled[cid].unproject(kp))
                kp = kp - np.array([x0, y0], dtype=np.float64)
            return replace(view, keypoints=kp)

        workers = options.workers or os.cpu_count() or 1
        cv2.setNumThreads(1)
        with ThreadPoolExecutor(max_workers=workers) as pool:
            iterator = pool.map(convert_one, scene.views)
            if progress:
                from tqdm import tqdm

                iterator = tqdm(iterator, total=len(scene.views), desc="convert", unit="img")
            views = list(iterator)

        out_scene = Scene(root=dst, cameras=final, views=views, points=scene.points, scene_id=scene.scene_id,
                          crop=scene.crop, plant=scene.plant, date=scene.date, extra=dict(scene.extra))
        model = tmp / "sparse" / "0"
        if options.model_format in ("bin", "both"):
            write_model(model, final, views, scene.points, text=False)
        if options.model_format in ("txt", "both"):
            write_model(model, final, views, scene.points, text=True)
        if options.nerfstudio:
            write_transforms(out_scene, tmp / "transforms.json")
        card = {"id": scene.scene_id, "crop": scene.crop, "plant": scene.plant, "date": scene.date,
                **scene.extra}
        cards.write_card(tmp, card)
        cards.write_views_csv(tmp, views)
        record = {**wanted, "plantbench": __version__, "decode": method,
                  "reduced_decode_psnr_db": probe_psnr, "images": len(views),
                  "cameras": {str(c): {"model": cam.model, "width": cam.width, "height": cam.height,
                                       "params": list(cam.params)} for c, cam in final.items()},
                  "model_format": options.model_format, "nerfstudio": options.nerfstudio,
                  "seconds": round(time.perf_counter() - t0, 3)}
        (tmp / RECORD).write_text(json.dumps(record, indent=2))
        tmp.rename(dst)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return {**record, "status": "converted"}
