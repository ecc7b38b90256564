"""Configs of external methods: the authors' PhenoIMC3D JSON fields plus a few of ours.

Fields (JSON object; ``preset`` names a shipped config in ``configs/``, ``config`` a JSON file;
other keys override):

- ``train_cmd`` (required): the training command line.
- ``render_cmd`` (required): the rendering command line.
- ``img_predictions`` (required): the folder where the render command leaves its images.
- ``model_weights`` (optional): the file training must produce (checked after training).
- ``match``: ``stem`` (default) pairs a prediction with the view whose image has the same
  file stem; ``index`` reads the trailing number of a prediction's stem as the position of
  the view among the rendered views sorted by image name (graphdeco's ``00000.png``...).
- ``repo``: value of ``${repo}`` (the method's checkout); ``steps``: default of ``${steps}``;
  ``cwd``: working folder of the commands (default: the current one); ``timeout_s``: per
  command (default: none); ``name``, ``description``: free text.

Placeholders, replaced inside each argument after ``shlex.split``: ``${dataset_path}``,
``${model_path}``, ``${repo}``, ``${steps}``, ``${seed}``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from plantbench.errors import UserError

CONFIG_DIR = Path(__file__).with_name("configs")
PLACEHOLDERS = ("dataset_path", "model_path", "repo", "steps", "seed")


def shipped() -> dict[str, Path]:
    """Shipped config names -> files."""
    return {p.stem: p for p in sorted(CONFIG_DIR.glob("*.json"))}


@dataclass(frozen=True)
class ExternalConfig:
    train_cmd: str
    render_cmd: str
    img_predictions: str
    model_weights: str | None = None
    match: str = "stem"
    repo: str | None = None
    steps: int | None = None
    cwd: str | None = None
    timeout_s: float | None = None
    name: str = "external"
    description: str = ""

    def to_dict(self) -> dict:
        return asdict(self)


def _read_json(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"cannot read external-method config ({exc})", path=path,
                        fix="give a JSON file with train_cmd, render_cmd and img_predictions") from exc
    if not isinstance(data, dict):
        raise UserError("external-method config is not a JSON object", path=path,
                        fix="give a JSON object with train_cmd, render_cmd and img_predictions")
    return data


def make_config(settings: Mapping | None) -> ExternalConfig:
    """An ExternalConfig from ``preset`` (shipped name) and/or ``config`` (a JSON file), then the
    remaining keys as overrides."""
    settings = dict(settings or {})
    base: dict = {}
    where: Path | None = None
    preset = settings.pop("preset", None)
    if preset is not None:
        files = shipped()
        if preset not in files:
            raise UserError(f"unknown external-method preset {preset!r}",
                            fix=f"use one of {', '.join(files)} or give --set config=FILE.json")
        where = files[preset]
        base.update(_read_json(where))
    file = settings.pop("config", None)
    if file is not None:
        where = Path(file)
        base.update(_read_json(where))
    base.update(settings)
    known = {f.name for f in fields(ExternalConfig)}
    unknown = sorted(set(base) - known)
    if unknown:
        raise UserError(f"unknown external-method setting(s) {', '.join(unknown)}", path=where,
                        fix=f"known settings: {', '.join(sorted(known))}, plus preset and config")
    missing = [k for k in ("train_cmd", "render_cmd", "img_predictions") if not base.get(k)]
    if missing:
        raise UserError(f"external-method config lacks {', '.join(missing)}", path=where,
                        fix="pick a shipped config (--preset graphdeco-gs) or give --set config=FILE.json")
    if base.get("match", "stem") not in ("stem", "index"):
        raise UserError(f"match must be 'stem' or 'index', got {base['match']!r}", path=where,
                        fix="set match to stem or index")
    for key in ("steps",):
        if base.get(key) is not None:
            base[key] = int(base[key])
    if base.get("timeout_s") is not None:
        base["timeout_s"] = float(base["timeout_s"])
    return ExternalConfig(**base)
