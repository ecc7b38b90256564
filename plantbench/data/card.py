"""Scene cards: ``scene.toml`` beside ``images/`` and ``sparse/``, plus optional ``views.csv``.

``scene.toml``::

    [scene]
    id = "sugar_beet/plant03/2024-07-12"   # optional; default: path relative to the data root
    crop = "sugar_beet"                     # bean | corn | soybean_green | soybean_yellow | sugar_beet
    plant = "plant03"
    date = "2024-07-12"                     # capture date, ISO 8601
    # any further keys are kept in Scene.extra (e.g. source, notes, synthetic = true)

``views.csv`` (optional), one row per image: ``name,circle,gimbal_tilt_deg,capture_time_s``.

Without a card, crop, plant and date are read from the folder names (see ``infer_from_path``).
"""

from __future__ import annotations

import csv
import math
import re
import tomllib
from pathlib import Path

from plantbench.core.scene import CROPS
from plantbench.errors import UserError

CARD = "scene.toml"
VIEWS = "views.csv"
_ALIASES = {
    "bean": "bean", "beans": "bean", "corn": "corn", "maize": "corn",
    "soybean_green": "soybean_green", "soy_green": "soybean_green", "soybeangreen": "soybean_green",
    "green_soybean": "soybean_green", "soybean_yellow": "soybean_yellow",
    "soy_yellow": "soybean_yellow", "soybeanyellow": "soybean_yellow",
    "yellow_soybean": "soybean_yellow", "sugar_beet": "sugar_beet", "sugarbeet": "sugar_beet",
    "beet": "sugar_beet",
}


def normalise_crop(name: str) -> str | None:
    """A folder or card spelling of a crop -> its id in ``CROPS`` (None if not recognised)."""
    key = re.sub(r"[\s\-]+", "_", name.strip().lower()).replace("soy_bean", "soybean")
    return _ALIASES.get(key) or _ALIASES.get(key.replace("_", ""))


def infer_from_path(rel: Path) -> dict[str, str]:
    """Crop, plant and date from the folder names of a scene path relative to the data root.

    A component naming a crop (``corn``, ``Sugar beet``, ``soybean_yellow``...), one like
    ``plant3``/``plant_03``/``p03``, and a date ``2024-07-12``/``20240712`` are recognised.
    """
    out: dict[str, str] = {}
    for part in rel.parts:
        norm = "_" + re.sub(r"[^a-z0-9]+", "_", part.lower()).replace("soy_bean", "soybean") + "_"
        for alias in sorted(_ALIASES, key=len, reverse=True):  # longest first: soybean_green before bean
            if f"_{alias}_" in norm and "crop" not in out:
                out["crop"] = _ALIASES[alias]
        m = re.search(r"(?:^|[_\-\s])(?:plant|p)[_\-]?(\d+)(?:$|[_\-\s])", part, re.I)
        if m and "plant" not in out:
            out["plant"] = f"plant{int(m.group(1)):02d}"
        m = re.search(r"(20\d\d)-?([01]\d)-?([0-3]\d)", part)
        if m and "date" not in out:
            out["date"] = f"{m.group(1)}-{m.group(2)}-{m.group(3)}"
    return out


def read_card(scene_dir: Path) -> dict:
    """The ``[scene]`` table of ``scene.toml`` ({} when there is no card)."""
    path = scene_dir / CARD
    if not path.is_file():
        return {}
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"invalid TOML ({exc})", path=path, fix="fix the syntax (see README, Scene cards)") from exc
    card = dict(data.get("scene", {}))
    if "crop" in card:
        crop = normalise_crop(str(card["crop"]))
        if crop is None:
            raise UserError(f"unknown crop {card['crop']!r}", path=path,
                            fix=f"use one of {', '.join(CROPS)}")
        card["crop"] = crop
    return card


def write_card(scene_dir: Path, card: dict) -> None:
    """Write ``scene.toml`` from a flat dict of str/int/float/bool values."""
    lines = ["[scene]"]
    for key, value in card.items():
        if value is None:
            continue
        lines.append(f"{key} = {_toml_value(value)}")
    (scene_dir / CARD).write_text("\n".join(lines) + "\n")


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    s = str(value).replace("\\", "\\\\").replace('"', '\\"')
    return f'"{s}"'


def read_views_csv(scene_dir: Path) -> dict[str, dict]:
    """Per-view metadata by image name: circle (int), gimbal_tilt (rad), capture_time (s)."""
    path = scene_dir / VIEWS
    if not path.is_file():
        return {}
    out = {}
    with path.open(newline="") as f:
        for row in csv.DictReader(f):
            try:
                out[row["name"]] = {
                    "circle": int(row["circle"]) if row.get("circle") else None,
                    "gimbal_tilt": math.radians(float(row["gimbal_tilt_deg"]))
                    if row.get("gimbal_tilt_deg") else None,
                    "capture_time": float(row["capture_time_s"]) if row.get("capture_time_s") else None,
                }
            except (KeyError, ValueError) as exc:
                raise UserError(f"bad row {row} ({exc})", path=path,
                                fix="columns: name,circle,gimbal_tilt_deg,capture_time_s") from exc
    return out


def write_views_csv(scene_dir: Path, views) -> None:
    """Write ``views.csv`` for views that carry any per-view metadata."""
    rows = [v for v in views if v.circle is not None or v.gimbal_tilt is not None
            or v.capture_time is not None]
    if not rows:
        return
    with (scene_dir / VIEWS).open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["name", "circle", "gimbal_tilt_deg", "capture_time_s"])
        for v in rows:
            w.writerow([v.name, "" if v.circle is None else v.circle,
                        "" if v.gimbal_tilt is None else f"{math.degrees(v.gimbal_tilt):.6g}",
                        "" if v.capture_time is None else f"{v.capture_time:.6f}"])
