"""Dataset statistics in the layout of the paper's Table I."""

from __future__ import annotations

from pathlib import Path

from plantbench.core.scene import CROPS
from plantbench.data.layout import discover_scenes, list_images, load_scene

# The paper's Table I (reported), for comparison.
REPORTED_TABLE_I = {
    "bean": (2, 3, 280), "corn": (5, 16, 1574), "soybean_green": (3, 17, 1699),
    "soybean_yellow": (2, 14, 1421), "sugar_beet": (7, 36, 3570),
}


def dataset_stats(root: str | Path) -> dict:
    """Per crop: plants, scenes, image files, registered views; plus totals and per-scene rows."""
    root = Path(root)
    rows = []
    for sdir in discover_scenes(root):
        scene = load_scene(sdir, root=root, check_images=False)
        rows.append({"scene": scene.scene_id, "crop": scene.crop or "unknown", "plant": scene.plant,
                     "date": scene.date, "images": len(list_images(sdir)), "registered": len(scene.views)})
    crops = [c for c in CROPS if any(r["crop"] == c for r in rows)]
    crops += sorted({r["crop"] for r in rows} - set(crops))
    per_crop = {}
    for c in crops:
        rs = [r for r in rows if r["crop"] == c]
        per_crop[c] = {"plants": len({r["plant"] for r in rs if r["plant"]}), "scenes": len(rs),
                       "images": sum(r["images"] for r in rs), "registered": sum(r["registered"] for r in rs)}
    total = {k: sum(v[k] for v in per_crop.values()) for k in ("plants", "scenes", "images", "registered")}
    return {"root": str(root), "crops": per_crop, "total": total, "scenes": rows}


def format_table(stats: dict) -> str:
    """Table I layout: crops as columns, plants/scenes/images as rows, plus Total."""
    cols = list(stats["crops"])
    names = [CROPS.get(c, c) for c in cols] + ["Total"]
    lines = []
    header = ["Plant type", *names]
    body = []
    for key, label in (("plants", "Plants"), ("scenes", "Scenes"), ("images", "Images"),
                       ("registered", "Registered")):
        body.append([label, *[str(stats["crops"][c][key]) for c in cols], str(stats["total"][key])])
    widths = [max(len(r[i]) for r in [header, *body]) for i in range(len(header))]

    def fmt(row: list[str]) -> str:
        return "  ".join(x.rjust(w) if i else x.ljust(w) for i, (x, w) in enumerate(zip(row, widths, strict=True)))

    lines.append(fmt(header))
    lines.append("  ".join("-" * w for w in widths))
    lines.extend(fmt(r) for r in body)
    return "\n".join(lines)
