"""Deterministic, atomic file writers for synthetic scenes (byte-identical for equal inputs)."""

from __future__ import annotations

import io
import json
import os
import zipfile
from pathlib import Path

import numpy as np

DEPTH_SCALE = 1000.0  # depth PNGs hold uint16 millimetres; 0 = no surface


def atomic_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary name in the same folder."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.part")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def write_json(path: Path, obj) -> None:
    atomic_bytes(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of an (H, W) uint8/uint16 or (H, W, 3) uint8 RGB array."""
    import cv2

    img = image
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def write_png(path: Path, image: np.ndarray) -> None:
    atomic_bytes(path, encode_png(image))


def quantise_depth(depth: np.ndarray) -> np.ndarray:
    """(H, W) float metres -> uint16 millimetres (rounded, clipped to 65.535 m)."""
    return np.clip(np.rint(np.asarray(depth) * DEPTH_SCALE), 0, 65535).astype(np.uint16)


def read_png(path: Path) -> np.ndarray:
    """An 8/16-bit PNG as written by ``write_png`` (RGB order for colour images)."""
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FileNotFoundError(path)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB) if img.ndim == 3 else img


def save_npz(path: Path, **arrays) -> None:
    """Like ``np.savez_compressed`` but with fixed zip timestamps, so equal arrays give equal bytes."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(arrays):
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            arr = io.BytesIO()
            np.lib.format.write_array(arr, np.asarray(arrays[name]), allow_pickle=False)
            zf.writestr(info, arr.getvalue())
    atomic_bytes(path, buf.getvalue())
