"""Verbs ``fit`` (fit one method on one scene into a model folder) and ``render`` (render every
view of a scene from a model folder). Both write ``run.json`` into their output folder."""

from __future__ import annotations

import json
import time
from pathlib import Path

import click

from plantbench.errors import UserError


def _settings(pairs: tuple[str, ...]) -> dict:
    """``k=v`` strings -> dict; values read as JSON where they parse (1, 0.5, true, [0,0,0]), else text."""
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise UserError(f"bad --set {pair!r}", fix="write --set key=value")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out


def _config_file(path: Path) -> dict:
    """A method config file: JSON (e.g. the authors' PhenoIMC3D configs) or TOML."""
    import tomllib

    try:
        text = path.read_text()
        data = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise UserError(f"cannot read config ({exc})", path=path, fix="give a JSON or TOML file of settings") from exc
    if not isinstance(data, dict):
        raise UserError("config is not a table of settings", path=path, fix="give a JSON object or TOML table")
    return data


def _run_json(out: Path, verb: str, method, scene, seed: int | None, result: dict, timings: dict) -> Path:
    """Write ``out/run.json``: command, versions, method (name, version, config, hardware), scene
    (id, checksum), seed, result and timings."""
    from plantbench import __version__
    from plantbench.bench.provenance import command_line, git_state, library_versions, scene_checksum
    from plantbench.bench.records import jsonable, write_json_atomic

    t = time.perf_counter()
    checksum, n_files = scene_checksum(scene)
    timings = {**timings, "checksum_s": time.perf_counter() - t}
    data = {"verb": verb, "command": command_line(), "plantbench": __version__, "created": time.time(),
            "method": method.describe(), "scene": {"id": scene.scene_id, "root": str(scene.root),
                                                  "n_views": len(scene.views), "checksum": checksum,
                                                  "n_files": n_files},
            "seed": seed, "result": result, "timings": timings,
            "environment": {"versions": library_versions(), "git": git_state()}}
    return write_json_atomic(out / "run.json", jsonable(data))


@click.command("fit")
@click.argument("method")
@click.argument("scene", type=click.Path(path_type=Path))
@click.argument("out", type=click.Path(path_type=Path))
@click.option("--preset", help="Config preset (gs: tiny, small, paper; external: graphdeco-gs, beta-splatting).")
@click.option("--steps", type=int, help="Step budget (gs: rescales the preset's schedule).")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help="Override one config field (repeatable).")
@click.option("--config", "config_file", type=click.Path(path_type=Path),
              help="JSON or TOML file of settings (e.g. an authors' PhenoIMC3D config).")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--images", "images_dir", type=click.Path(path_type=Path),
              help="Folder of replacement training images, named like the scene's views.")
@click.option("--warm-start", type=click.Path(path_type=Path), help="Model folder to continue from (gs only).")
def fit(method: str, scene: Path, out: Path, preset: str | None, steps: int | None, sets: tuple[str, ...],
        config_file: Path | None, seed: int, images_dir: Path | None, warm_start: Path | None) -> None:
    """Fit METHOD on the scene folder SCENE; the model goes into OUT (a killed fit resumes there).

    Example: plantbench fit gs scenes/tiny/plant00 models/gs-plant00 --preset tiny
    """
    from plantbench.bench.registry import get_method
    from plantbench.data.layout import load_scene

    config = _config_file(config_file) if config_file is not None else {}
    if preset is not None:
        config["preset"] = preset
    config.update(_settings(sets))
    cls = get_method(method)
    m = cls(config)
    s = load_scene(scene)
    images = None
    if images_dir is not None:
        images = {v.name: images_dir / v.name for v in s.views if (images_dir / v.name).is_file()}
        if not images:
            raise UserError("no image in this folder is named like a view of the scene", path=images_dir,
                            fix="name the replacement images like the scene's views (their paths under images/)")
    if warm_start is not None and not cls.supports_warm_start:
        raise UserError(f"method {method!r} cannot warm-start", path=warm_start, fix="leave out --warm-start")
    out.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    result = m.fit(s, out, images=images, warm_start=warm_start, steps=steps, seed=seed)
    fit_s = time.perf_counter() - t
    summary = {"model_dir": str(result.model_dir), "steps": result.steps, "seconds": result.seconds,
               "stats": result.stats, "replaced_images": len(images or {}),
               "warm_start": None if warm_start is None else str(warm_start)}
    _run_json(out, "fit", m, s, seed, summary, {"fit_s": fit_s})
    psnr = result.stats.get("train_psnr")
    extra = f", training-view PSNR {psnr:.2f} dB" if isinstance(psnr, float) else ""
    click.echo(f"{method}: {result.steps} steps in {result.seconds:.1f} s{extra} -> {out}")


def method_of_model(model: Path) -> tuple[str, dict]:
    """(method name, config) of a model folder: its method.json, or ``gs`` for a bare
    graphdeco-style folder with point_cloud/iteration_N/point_cloud.ply."""
    meta = model / "method.json"
    if meta.is_file():
        try:
            data = json.loads(meta.read_text())
            return str(data["method"]), dict(data.get("config") or {})
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise UserError(f"unreadable method.json ({exc})", path=meta,
                            fix="refit the model with plantbench fit") from exc
    if any(model.glob("point_cloud/iteration_*/point_cloud.ply")):
        return "gs", {}
    raise UserError("not a model folder (no method.json, no point_cloud/iteration_N/point_cloud.ply)", path=model,
                    fix="give the OUT folder of plantbench fit, or a 3DGS output folder")


@click.command("render")
@click.argument("model", type=click.Path(path_type=Path))
@click.argument("scene", type=click.Path(path_type=Path))
@click.argument("out", type=click.Path(path_type=Path))
@click.option("--depth", is_flag=True, help="Also write OUT/depth/<view>.npy (metres, float32; 0 where empty).")
@click.option("--alpha", is_flag=True, help="Also write OUT/alpha/<view>.npy (float32 in [0, 1]).")
@click.option("--views", "view_names", multiple=True, help="Only these views (repeatable; default: all).")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help="Override a config field (e.g. backend).")
def render(model: Path, scene: Path, out: Path, depth: bool, alpha: bool, view_names: tuple[str, ...],
           sets: tuple[str, ...]) -> None:
    """Render the views of SCENE from the model folder MODEL into OUT/renders/<view>.png.

    Example: plantbench render models/gs-plant00 scenes/tiny/plant00 renders/gs-plant00 --depth
    """
    import os

    import numpy as np

    from plantbench.bench.method import cameras_of
    from plantbench.bench.registry import get_method
    from plantbench.core.image import write_image
    from plantbench.data.layout import load_scene

    name, config = method_of_model(model)
    config.update(_settings(sets))
    m = get_method(name)(config)
    s = load_scene(scene, check_images=False)
    names = list(view_names) or None
    if names:
        missing = sorted(set(names) - {v.name for v in s.views})
        if missing:
            raise UserError(f"scene has no view {missing[0]!r}", path=scene, fix="pass names of the scene's views")
    cameras = cameras_of(s, names)
    targets = {c.name: Path(c.name).with_suffix(".png") for c in cameras}
    if len(set(targets.values())) != len(targets):
        raise UserError("two views map to the same PNG name", path=scene, fix="render them with --views separately")
    t = time.perf_counter()
    count = 0
    for r in m.render(model, cameras):
        rel = targets[r.name]
        dest = out / "renders" / rel
        tmp = dest.with_name(f".{dest.stem}.tmp.png")
        write_image(tmp, r.color)
        os.replace(tmp, dest)
        for flag, arr, sub in ((depth, r.depth, "depth"), (alpha, r.alpha, "alpha")):
            if flag and arr is not None:
                path = out / sub / rel.with_suffix(".npy")
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp_npy = path.with_name(f".{path.stem}.tmp.npy")
                np.save(tmp_npy, arr.astype(np.float32))
                os.replace(tmp_npy, path)
        count += 1
    render_s = time.perf_counter() - t
    _run_json(out, "render", m, s, None, {"model_dir": str(model), "views": count,
                                          "depth": depth, "alpha": alpha}, {"render_s": render_s})
    click.echo(f"{name}: rendered {count} views in {render_s:.1f} s -> {out / 'renders'}")
