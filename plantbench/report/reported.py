"""The paper's reported numbers, kept as data in ``leaderboard/reported/`` (see its README).

``table2.csv``: the rows of Table II (method, psnr, lpips, ssim, fid, source, n_scenes, split).
``fig_plot_gs_ours_curves.csv``: the per-iteration LPIPS and FID of GS+Ours (fig:plot).
"""

from __future__ import annotations

import csv
from pathlib import Path

from plantbench.errors import UserError
from plantbench.report.collect import COLUMNS, Row

TABLE_FILE = "table2.csv"
CURVES_FILE = "fig_plot_gs_ours_curves.csv"
PROTOCOL = ("the paper's protocol: mean over all input images of 11 scenes, PSNR/SSIM/LPIPS on "
            "RAFT-warped renders, FID directly between input images and renders")


def default_dir() -> Path:
    """``leaderboard/reported`` of the source tree this package was imported from."""
    return Path(__file__).resolve().parents[2] / "leaderboard" / "reported"


def _rows(path: Path) -> list[dict]:
    if not path.is_file():
        raise UserError("reported data not found", path=path,
                        fix="pass --reported with the leaderboard/reported folder, or --no-reported")
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def reported_rows(folder: str | Path | None = None) -> list[Row]:
    """Table II of the paper as Rows with source 'reported'."""
    path = Path(folder or default_dir()) / TABLE_FILE
    rows = []
    for i, r in enumerate(_rows(path), start=2):
        try:
            values = {c: float(r[c]) for c in COLUMNS}
            rows.append(Row(r["method"], r.get("source") or "reported", int(r["n_scenes"]), None, values))
        except (KeyError, ValueError) as exc:
            raise UserError(f"bad row on line {i} ({exc})", path=path,
                            fix="columns: method,psnr,lpips,ssim,fid,source,n_scenes,split") from exc
    return rows


def reported_curves(folder: str | Path | None = None) -> dict[str, dict[str, list[tuple[int, float]]]]:
    """fig:plot of the paper: {method: {'lpips': [(iteration, value)], 'fid': [...]}}."""
    path = Path(folder or default_dir()) / CURVES_FILE
    out: dict[str, dict[str, list[tuple[int, float]]]] = {}
    for i, r in enumerate(_rows(path), start=2):
        try:
            it = int(r["iteration"])
            cur = out.setdefault(r["method"], {"lpips": [], "fid": []})
            for col in ("lpips", "fid"):
                cur[col].append((it, float(r[col])))
        except (KeyError, ValueError) as exc:
            raise UserError(f"bad row on line {i} ({exc})", path=path,
                            fix="columns: method,iteration,lpips,fid,source,n_scenes") from exc
    return out
