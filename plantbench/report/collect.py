"""Run records -> table rows: pick the metric of a mode, select iterations, average.

Table II of the paper has columns PSNR, LPIPS, SSIM, FID; its PSNR/SSIM/LPIPS compare the
flow-warped renders with the input images and its FID compares renders and input images
directly. ``MODES`` maps each reporting mode to the record keys of the four columns.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from plantbench.errors import UserError

COLUMNS = ("psnr", "lpips", "ssim", "fid")
HEADERS = {"psnr": "PSNR", "lpips": "LPIPS", "ssim": "SSIM", "fid": "FID"}
HIGHER_IS_BETTER = {"psnr": True, "lpips": False, "ssim": True, "fid": False}
DIGITS = {"psnr": 2, "lpips": 4, "ssim": 4, "fid": 4}  # as in the paper's Table II
MODES: dict[str, dict[str, str]] = {
    "warped": {"psnr": "psnr_warped", "lpips": "lpips_warped", "ssim": "ssim_warped", "fid": "fid_direct"},
    "warped_masked": {"psnr": "psnr_warped_masked", "lpips": "lpips_warped_masked",
                      "ssim": "ssim_warped_masked", "fid": "fid_direct"},
    "direct": {"psnr": "psnr_direct", "lpips": "lpips_direct", "ssim": "ssim_direct", "fid": "fid_direct"},
    "canonical": {"psnr": "psnr_canonical", "lpips": "lpips_canonical", "ssim": "ssim_canonical",
                  "fid": "fid_canonical"},
}
PAPER_MODE = "warped"
AVERAGES = ("scenes", "views")


@dataclass
class Run:
    """One record reduced to what a table needs: the four column values of one mode/split,
    why each missing value is missing, and the per-view values (for pooled averages)."""

    label: str
    iteration: int | None
    scene: str
    seed: int
    n_views: int
    flow: str | None
    values: dict[str, float | None]
    reasons: dict[str, str]
    per_view: dict[str, list[float | None]]

    @property
    def row_name(self) -> str:
        return row_name(self.label, self.iteration)


@dataclass
class Row:
    """One table row. ``values[col]`` is None when the metric is missing; ``notes[col]`` says why.
    ``runs`` is None for reported rows (the paper does not say)."""

    method: str
    source: str
    scenes: int
    runs: int | None
    values: dict[str, float | None]
    notes: dict[str, str] = field(default_factory=dict)
    scene_ids: frozenset[str] = frozenset()
    n_views: tuple[int, int] | None = None


def row_name(label: str, iteration: int | None) -> str:
    """'GS' for a plain run, 'GS+Ours-100' for iteration 100 of label 'GS+Ours'."""
    return label if iteration is None else f"{label}-{iteration}"


def _number(v) -> float | None:
    if v is None or isinstance(v, bool):
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _reason(skipped: Mapping[str, str], key: str, col: str) -> str:
    """Why ``key`` (e.g. 'lpips_warped') is missing: the metric's own reason, else its variant's
    ('flow' for warped variants, 'canonical' for canonical ones)."""
    variant = key.split("_", 1)[-1]
    candidates = [key, col]
    if variant.startswith("warped"):
        candidates.append("flow")
    if variant == "canonical":
        candidates.append("canonical")
    for k in candidates:
        if k in skipped:
            return str(skipped[k])
    return f"{key} is not in the record"


def to_run(record: Mapping, *, mode: str = PAPER_MODE, split: str = "input") -> Run | None:
    """The Run of ``record`` for ``mode`` and ``split`` (None if the record lacks the split)."""
    if mode not in MODES:
        raise UserError(f"unknown mode {mode!r}", fix=f"use one of {', '.join(MODES)}")
    sp = record["splits"].get(split)
    if sp is None:
        return None
    values, reasons, per_view = {}, {}, {}
    for col, key in MODES[mode].items():
        source = sp["set_metrics"] if col == "fid" else sp["mean"]
        v = _number(source.get(key))
        values[col] = v
        if v is None:
            reasons[col] = _reason(sp.get("skipped", {}), key, col)
        if col != "fid":
            per_view[col] = [_number(view.get(key)) for view in sp["views"]]
    flow = (sp.get("flow") or record.get("flow") or {}).get("backend")
    return Run(record["label"], record["iteration"], record["scene"]["id"], int(record["seed"]),
               int(sp["n_views"]), flow, values, reasons, per_view)


def to_runs(records: Sequence[Mapping], *, mode: str = PAPER_MODE, split: str = "input") -> list[Run]:
    runs = [r for r in (to_run(rec, mode=mode, split=split) for rec in records) if r is not None]
    if records and not runs:
        raise UserError(f"none of the {len(records)} records has the split {split!r}",
                        fix="pick --split input, or evaluate scenes with novel views")
    return runs


def select_iterations(runs: Sequence[Run], which: str = "last") -> list[Run]:
    """Keep, per label, the iterations asked for: 'last' (the largest iteration that has a
    record), 'all', or a comma list like '0,10,100'. Plain runs (no iteration) are always kept."""
    if which == "all":
        return list(runs)
    if which == "last":
        last: dict[str, int] = {}
        for r in runs:
            if r.iteration is not None:
                last[r.label] = max(last.get(r.label, -1), r.iteration)
        return [r for r in runs if r.iteration is None or r.iteration == last[r.label]]
    try:
        wanted = {int(x) for x in which.split(",") if x.strip()}
    except ValueError:
        raise UserError(f"bad --iterations {which!r}", fix="use last, all, or numbers like 0,10,100") from None
    return [r for r in runs if r.iteration is None or r.iteration in wanted]


def aggregate(runs: Sequence[Run], *, average: str = "scenes") -> list[Row]:
    """One Row per row name: the mean over runs (scenes x seeds) of each run's mean
    (``average='scenes'``), or the mean over all views of all runs (``'views'``; FID, a set
    metric, is still the mean over runs). A value missing from any run leaves the cell empty
    with a note saying in how many runs and why: no mean over a subset is ever shown."""
    if average not in AVERAGES:
        raise UserError(f"unknown average {average!r}", fix=f"use one of {', '.join(AVERAGES)}")
    groups: dict[str, list[Run]] = {}
    for r in runs:
        groups.setdefault(r.row_name, []).append(r)
    rows = []
    for name, group in groups.items():
        values: dict[str, float | None] = {}
        notes: dict[str, str] = {}
        for col in COLUMNS:
            missing = [r for r in group if r.values[col] is None]
            if missing:
                why = sorted({r.reasons.get(col, "not computed") for r in missing})
                notes[col] = f"{HEADERS[col]} missing in {len(missing)} of {len(group)} runs: {'; '.join(why)}"
                values[col] = None
            elif average == "views" and col != "fid":
                pooled = [v for r in group for v in r.per_view[col]]
                got = [v for v in pooled if v is not None]
                if len(got) < len(pooled):
                    notes[col] = f"{HEADERS[col]}: {len(pooled) - len(got)} of {len(pooled)} views had no value"
                values[col] = sum(got) / len(got) if got else None
            else:
                values[col] = sum(r.values[col] for r in group) / len(group)
        views = [r.n_views for r in group]
        rows.append(Row(name, "measured", len({r.scene for r in group}), len(group), values, notes,
                        frozenset(r.scene for r in group), (min(views), max(views))))
    return rows


def sort_key(row: Row) -> tuple:
    """Rows grouped by base method ('GS', then 'GS+Ours-k' by k), reported before measured."""
    base, _, variant = row.method.partition("+")
    m = re.fullmatch(r"(.*?)-(\d+)", variant)
    suffix, it = (m.group(1), int(m.group(2))) if m else (variant, -1)
    return (base.lower(), bool(variant), suffix.lower(), it, 0 if row.source == "reported" else 1, row.method)


def curve_points(runs: Sequence[Run], col: str) -> dict[str, list[tuple[int, float]]]:
    """Per label: (iteration, mean over runs of ``col``) for every iteration all of whose runs
    have a value; labels without iterations are left out."""
    by: dict[str, dict[int, list[float | None]]] = {}
    for r in runs:
        if r.iteration is not None:
            by.setdefault(r.label, {}).setdefault(r.iteration, []).append(r.values[col])
    out = {}
    for label, its in by.items():
        pts = [(i, sum(vs) / len(vs)) for i, vs in sorted(its.items()) if all(v is not None for v in vs)]
        out[label] = pts
    return out
