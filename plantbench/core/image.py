"""Image I/O. Images are float32 RGB in [0, 1], shape (H, W, 3). This module and
``to_tensor``/``from_tensor`` are the one place where other representations are converted."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from plantbench.errors import UserError


def read_image(path: str | Path) -> np.ndarray:
    """Read an 8- or 16-bit image file -> (H, W, 3) float32 RGB in [0, 1]."""
    import cv2

    path = Path(path)
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise UserError("cannot read image (missing or corrupt)", path=path,
                        fix="restore the file or remove its view from the model")
    return decoded_to_float(raw)


def decoded_to_float(raw: np.ndarray) -> np.ndarray:
    """OpenCV's BGR(A)/grey uint8/uint16 array -> (H, W, 3) float32 RGB in [0, 1]."""
    import cv2

    scale = 65535.0 if raw.dtype == np.uint16 else 255.0
    if raw.ndim == 2:
        raw = cv2.cvtColor(raw, cv2.COLOR_GRAY2RGB)
    elif raw.shape[2] == 4:
        raw = cv2.cvtColor(raw, cv2.COLOR_BGRA2RGB)
    else:
        raw = cv2.cvtColor(raw, cv2.COLOR_BGR2RGB)
    return raw.astype(np.float32) / scale


def to_uint8(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) float in [0, 1] -> uint8 RGB, rounded."""
    return np.clip(np.rint(np.asarray(image) * 255.0), 0, 255).astype(np.uint8)


def write_image(path: str | Path, image: np.ndarray, jpeg_quality: int = 95) -> None:
    """Write (H, W, 3) float32 RGB in [0, 1] (or uint8 RGB) to PNG/JPEG by extension."""
    import cv2

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    img = image if image.dtype == np.uint8 else to_uint8(image)
    params = [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality] if path.suffix.lower() in (".jpg", ".jpeg") else []
    if not cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR), params):
        raise UserError("cannot write image", path=path, fix="check the folder is writable")


def image_size(path: str | Path) -> tuple[int, int]:
    """(width, height) of an image file, read from its header (no full decode)."""
    from PIL import Image

    with Image.open(path) as im:
        return im.size


def to_tensor(image: np.ndarray):
    """(H, W, 3) float32 numpy -> (3, H, W) float32 torch tensor."""
    import torch

    return torch.from_numpy(np.ascontiguousarray(image, dtype=np.float32)).permute(2, 0, 1)


def from_tensor(tensor) -> np.ndarray:
    """(3, H, W) torch tensor -> (H, W, 3) float32 numpy in [0, 1] (clamped)."""
    return tensor.detach().clamp(0, 1).permute(1, 2, 0).cpu().numpy().astype(np.float32)
