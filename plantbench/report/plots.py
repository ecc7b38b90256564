"""Per-iteration curves like the paper's fig:plot: LPIPS and FID after each outer iteration.

Our records' curves (mean over scenes x seeds per iteration) are drawn as solid lines with
markers, the paper's reported GS+Ours curve as a dashed line beside them.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from plantbench.bench.records import write_text_atomic
from plantbench.report.collect import PAPER_MODE, Run, curve_points

PANELS = ("lpips", "fid")
TITLES = {"lpips": "LPIPS", "fid": "FID"}


def curve_table(runs: Sequence[Run]) -> list[dict]:
    """Rows (label, iteration, lpips, fid, runs) of the measured curves; a missing value is None."""
    rows: dict[tuple[str, int], dict] = {}
    for col in PANELS:
        for label, pts in curve_points(runs, col).items():
            for it, v in pts:
                rows.setdefault((label, it), {"method": label, "iteration": it, "lpips": None, "fid": None})[col] = v
    counts: dict[tuple[str, int], int] = {}
    for r in runs:
        if r.iteration is not None:
            counts[(r.label, r.iteration)] = counts.get((r.label, r.iteration), 0) + 1
    for key, n in counts.items():
        rows.setdefault(key, {"method": key[0], "iteration": key[1], "lpips": None, "fid": None})["runs"] = n
    return [rows[k] for k in sorted(rows)]


def plot_curves(runs: Sequence[Run], out_dir: str | Path, *, reported: Mapping | None = None,
                mode: str = PAPER_MODE, stem: str = "curves") -> list[Path]:
    """Write ``STEM.png``, ``STEM.svg`` and ``STEM.csv`` (measured points) into ``out_dir``.

    Returns the written paths; nothing is written when there are no iteration records and no
    reported curves.
    """
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    table = curve_table(runs)
    reported = dict(reported or {})
    if not table and not reported:
        return []
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, len(PANELS), figsize=(9, 3.2), constrained_layout=True)
    labels = sorted({r["method"] for r in table})
    for ax, col in zip(axes, PANELS, strict=True):
        for name, curves in reported.items():
            pts = curves.get(col) or []
            if pts:
                ax.plot([p[0] for p in pts], [p[1] for p in pts], "--", color="0.45", lw=1.5,
                        label=f"{name} (reported)")
        for label in labels:
            pts = [(r["iteration"], r[col]) for r in table if r["method"] == label and r[col] is not None]
            if pts:
                ax.plot([p[0] for p in pts], [p[1] for p in pts], "-o", ms=3, lw=1.8, label=f"{label} (measured)")
            else:
                ax.text(0.5, 0.5, f"{TITLES[col]} missing\nin the records of {label}", transform=ax.transAxes,
                        ha="center", va="center", fontsize=8, color="0.3")
        mode_note = f" ({mode})" if col != "fid" else (" (canonical)" if mode == "canonical" else " (direct)")
        ax.set_title(TITLES[col] + mode_note)
        ax.set_xlabel("iteration")
        ax.grid(True, alpha=0.4)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    written = []
    for ext in ("png", "svg"):
        path = out_dir / f"{stem}.{ext}"
        tmp = path.with_name(f".{path.name}.tmp")
        fig.savefig(tmp, dpi=150, format=ext)
        os.replace(tmp, path)
        written.append(path)
    plt.close(fig)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=["method", "iteration", "lpips", "fid", "runs"], lineterminator="\n")
    w.writeheader()
    for r in table:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in w.fieldnames})
    written.append(write_text_atomic(out_dir / f"{stem}.csv", buf.getvalue()))
    return written
