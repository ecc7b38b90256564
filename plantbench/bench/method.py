"""The Method protocol: every score on the leaderboard comes from a method behind it.

A method is built from a config dict, fits a scene into a model folder (its checkpoint),
and renders given cameras from a model folder. The +Ours loop needs two extras of ``fit``:
a replacement set of training images and a warm start from an earlier model.
"""

from __future__ import annotations

import platform
from abc import ABC, abstractmethod
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np

from plantbench.core.camera import Camera
from plantbench.core.geometry import Pose
from plantbench.core.scene import Scene


@dataclass(frozen=True)
class CameraSpec:
    """One camera to render: intrinsics, world-to-camera pose, a name (used to match files),
    and for dynamic methods a time in [0, 1] (None: the method's canonical time)."""

    name: str
    camera: Camera
    pose: Pose
    time: float | None = None


@dataclass
class Rendering:
    """color (H, W, 3) float32 in [0, 1]; depth (H, W) float32 metres along z (0 where empty,
    None if the method cannot tell); alpha (H, W) float32 in [0, 1] (None if unknown)."""

    name: str
    color: np.ndarray
    depth: np.ndarray | None = None
    alpha: np.ndarray | None = None


@dataclass
class FitResult:
    """What ``fit`` produced: the model folder, optimisation steps run, wall seconds."""

    model_dir: Path
    steps: int
    seconds: float
    stats: dict = field(default_factory=dict)


class Method(ABC):
    """Base class of all methods. Subclasses set ``name`` and ``version`` and implement
    ``fit``, ``render``. Register them under the entry-point group ``plantbench.methods``."""

    name: ClassVar[str] = "method"
    version: ClassVar[str] = "0"
    supports_warm_start: ClassVar[bool] = False
    is_dynamic: ClassVar[bool] = False

    def __init__(self, config: Mapping | None = None):
        self.config: dict = dict(config or {})

    @abstractmethod
    def fit(
        self,
        scene: Scene,
        model_dir: Path,
        *,
        images: Mapping[str, Path] | None = None,
        warm_start: Path | None = None,
        steps: int | None = None,
        seed: int = 0,
    ) -> FitResult:
        """Fit ``scene`` and write the model into ``model_dir`` (resuming a killed fit there).

        ``images`` maps view names to replacement training images (same size); views not in
        it use the scene's own. ``warm_start`` is a model folder to continue from (only when
        ``supports_warm_start``). ``steps`` overrides the config's step budget.
        """

    @abstractmethod
    def render(self, model_dir: Path, cameras: Sequence[CameraSpec]) -> Iterator[Rendering]:
        """Render each camera from the model in ``model_dir``, in order."""

    def describe(self) -> dict:
        """Name, version, config and hardware, for run records."""
        return {"name": self.name, "version": self.version, "config": self.config,
                "hardware": hardware()}


def cameras_of(scene: Scene, names: Sequence[str] | None = None) -> list[CameraSpec]:
    """CameraSpecs of a scene's views (all, or those named), times = view index / (n - 1)."""
    n = len(scene.views)
    out = []
    for i, v in enumerate(scene.views):
        if names is None or v.name in names:
            out.append(CameraSpec(v.name, scene.camera(v), v.pose, i / max(n - 1, 1)))
    return out


def hardware() -> dict:
    """CPU, thread count and GPU (if torch sees one) of this machine."""
    import os

    info = {"machine": platform.machine(), "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(), "python": platform.python_version()}
    try:
        import torch

        info["torch_threads"] = torch.get_num_threads()
        if torch.cuda.is_available():
            info["gpu"] = torch.cuda.get_device_name(0)
    except ImportError:
        pass
    return info


def replacement_images(scene: Scene, images: Mapping[str, Path] | None) -> dict[str, Path]:
    """Check ``fit``'s ``images`` argument: keys must be view names of ``scene`` -> {name: Path}."""
    from plantbench.errors import UserError

    images = {str(k): Path(v) for k, v in (images or {}).items()}
    unknown = sorted(set(images) - {v.name for v in scene.views})
    if unknown:
        raise UserError(f"replacement image for unknown view {unknown[0]!r} ({len(unknown)} unknown)",
                        path=images[unknown[0]], fix="key the replacement images by the scene's view names")
    return images
