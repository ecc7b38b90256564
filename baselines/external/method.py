"""ExternalMethod: a command-line reconstruction method behind the Method protocol.

Model folder layout: ``method.json`` (the resolved config), ``dataset/`` (what the train
command reads: ``${dataset_path}``), ``model/`` (what it writes: ``${model_path}``),
``logs/`` (stdout/stderr of every command), ``render_input/`` (the cameras of the last
render, when the render command takes ``${dataset_path}``), ``fit.json`` (written last).

Every fit is a cold restart (the authors' loop retrains from scratch each iteration), so
``supports_warm_start`` is False and a killed fit starts again from the beginning.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import ClassVar

from baselines.external import commands
from baselines.external.config import ExternalConfig, make_config
from plantbench.bench.method import CameraSpec, FitResult, Method, Rendering
from plantbench.core.scene import Scene
from plantbench.errors import UserError

VERSION = "0.1.0"
IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".exr"}


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    tmp.replace(path)


def image_name(name: str) -> str:
    """graphdeco's image_name of a view: the base name up to its first dot."""
    return Path(name).name.split(".")[0]


class ExternalMethod(Method):
    """Runs a method's own train and render commands (see baselines.external.config)."""

    name: ClassVar[str] = "external"
    version: ClassVar[str] = VERSION
    supports_warm_start: ClassVar[bool] = False
    is_dynamic: ClassVar[bool] = False

    def __init__(self, config: Mapping | None = None):
        super().__init__(config)
        self.cfg: ExternalConfig = make_config(self.config)

    def describe(self) -> dict:
        d = super().describe()
        d["config"] = self.cfg.to_dict()
        d["preset"] = self.cfg.name
        return d

    def _values(self, dataset: Path, model: Path, steps: int | None, seed: int | None) -> dict:
        return {"dataset_path": str(dataset), "model_path": str(model), "repo": self.cfg.repo,
                "steps": steps if steps is not None else self.cfg.steps, "seed": seed}

    # -- fit ---------------------------------------------------------------------------------
    def fit(self, scene: Scene, model_dir: Path, *, images: Mapping[str, Path] | None = None,
            warm_start: Path | None = None, steps: int | None = None, seed: int = 0) -> FitResult:
        """Build ``model_dir/dataset`` (with the replacement ``images``), run the train command
        into ``model_dir/model``, check ``model_weights``. ``steps`` needs ``${steps}`` in the
        train command; ``seed`` is passed only where the command has ``${seed}``."""
        from baselines.external.dataset import training_dataset

        if warm_start is not None:
            raise UserError(f"external method {self.cfg.name!r} cannot warm-start; every fit trains from scratch",
                            path=warm_start, fix="call fit without warm_start (cold restart)")
        if steps is not None and "steps" not in commands.placeholders(self.cfg.train_cmd):
            raise UserError(f"--steps given but the train command of {self.cfg.name!r} has no ${{steps}}",
                            fix="add ${steps} to train_cmd or leave out --steps")
        model_dir = Path(model_dir)
        model_dir.mkdir(parents=True, exist_ok=True)
        fingerprint = json.loads(json.dumps({
            "config": self.cfg.to_dict(), "steps": steps, "seed": seed, "scene": str(scene.root),
            "views": [v.name for v in scene.views],
            "images": {str(k): str(v) for k, v in sorted((images or {}).items())}}))
        done = model_dir / "fit.json"
        if done.is_file():
            summary = json.loads(done.read_text())
            if summary.get("fingerprint") == fingerprint:
                return FitResult(model_dir, summary["steps"], summary["seconds"], {**summary["stats"], "reused": True})
        done.unlink(missing_ok=True)
        _write_json(model_dir / "method.json", {"method": self.name, "version": self.version,
                                                "config": self.cfg.to_dict()})
        t0 = time.perf_counter()
        dataset = training_dataset(scene, model_dir / "dataset", images)
        model = model_dir / "model"
        if model.exists():
            shutil.rmtree(model)  # cold restart: nothing of an earlier (killed) fit survives
        model.mkdir()
        values = self._values(dataset, model, steps, seed)
        args = commands.argv(self.cfg.train_cmd, values, "train_cmd")
        commands.run(args, model_dir / "logs", "train", cwd=self.cfg.cwd, timeout_s=self.cfg.timeout_s)
        stats: dict = {"train_argv": args, "seed_passed": "seed" in commands.placeholders(self.cfg.train_cmd),
                       "replaced_images": len(images or {})}
        if self.cfg.model_weights:
            weights = Path(commands.substitute(self.cfg.model_weights, values, "model_weights"))
            if not weights.is_file():
                raise UserError("the train command finished but wrote no model weights there", path=weights,
                                fix="check model_weights in the config against what the method writes")
            stats["model_weights"] = str(weights)
            stats["model_weights_sha256"] = hashlib.sha256(weights.read_bytes()).hexdigest()
        seconds = time.perf_counter() - t0
        n_steps = values["steps"] if isinstance(values["steps"], int) else 0
        _write_json(done, {"steps": n_steps, "seconds": seconds, "stats": stats, "fingerprint": fingerprint})
        return FitResult(model_dir, n_steps, seconds, {**stats, "reused": False})

    # -- render ------------------------------------------------------------------------------
    def render(self, model_dir: Path, cameras: Sequence[CameraSpec]) -> Iterator[Rendering]:
        """Run the render command and yield its images matched to ``cameras`` by name.

        With ``${dataset_path}`` in the render command the method gets a dataset of exactly
        these cameras (any poses); without it, it renders its training views, and every camera
        must be one of them."""
        from baselines.external.dataset import render_dataset
        from plantbench.core.image import read_image

        model_dir = Path(model_dir)
        model = model_dir / "model"
        if not (model_dir / "fit.json").is_file():
            raise UserError("no finished external-method fit in this folder (no fit.json)", path=model_dir,
                            fix="run plantbench fit external ... into it first")
        cameras = list(cameras)
        train_set = model_dir / "dataset"
        if "dataset_path" in commands.placeholders(self.cfg.render_cmd):
            names = [c.name for c in cameras]
            if len(set(names)) != len(names):
                raise UserError("camera names repeat", fix="give every camera its own name")
            dataset = render_dataset(cameras, model_dir / "render_input", points_from=train_set / "sparse" / "0")
            rendered = names
        else:
            dataset = train_set
            rendered = sorted(str(p.relative_to(train_set / "images")) for p in (train_set / "images").rglob("*")
                              if p.suffix.lower() in IMAGE_SUFFIXES)
        fit = json.loads((model_dir / "fit.json").read_text())
        values = self._values(dataset, model, fit["fingerprint"].get("steps"), fit["fingerprint"].get("seed"))
        out_dir = Path(commands.substitute(self.cfg.img_predictions, values, "img_predictions"))
        if out_dir.exists():
            shutil.rmtree(out_dir)  # stale renders must not be read as new ones
        args = commands.argv(self.cfg.render_cmd, values, "render_cmd")
        commands.run(args, model_dir / "logs", "render", cwd=self.cfg.cwd, timeout_s=self.cfg.timeout_s)
        files = self._match(out_dir, rendered)
        for cam in cameras:
            path = files.get(cam.name)
            if path is None:
                raise UserError(f"the render command wrote no image for view {cam.name!r}", path=out_dir,
                                fix="check img_predictions and match in the config")
            color = read_image(path)
            if color.shape[:2] != (cam.camera.height, cam.camera.width):
                raise UserError(f"render is {color.shape[1]}x{color.shape[0]}, camera {cam.name!r} is "
                                f"{cam.camera.width}x{cam.camera.height}", path=path,
                                fix="make the method render at full resolution (e.g. -r 1)")
            yield Rendering(cam.name, color)

    def _match(self, out_dir: Path, rendered: list[str]) -> dict[str, Path]:
        """View name -> prediction file, by stem or by index into ``rendered`` sorted by image name."""
        if not out_dir.is_dir():
            raise UserError("the render command left no predictions folder", path=out_dir,
                            fix="check img_predictions in the config against what the method writes")
        preds = sorted(p for p in out_dir.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
        out: dict[str, Path] = {}
        if self.cfg.match == "stem":
            by_stem: dict[str, str] = {}
            for name in rendered:
                stem = Path(name).stem
                if stem in by_stem:
                    raise UserError(f"views {by_stem[stem]!r} and {name!r} share the file stem {stem!r}",
                                    fix="rename the images, or use match = index")
                by_stem[stem] = name
            for p in preds:
                if p.stem in by_stem:
                    out[by_stem[p.stem]] = p
            return out
        order = sorted(rendered, key=image_name)
        for p in preds:
            m = re.search(r"(\d+)$", p.stem)
            if m is None:
                continue
            i = int(m.group(1))
            if i >= len(order):
                raise UserError(f"prediction index {i} but only {len(order)} views were rendered", path=p,
                                fix="use match = stem, or check the render command")
            out[order[i]] = p
        return out
