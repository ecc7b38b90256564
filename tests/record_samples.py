"""Run records made by hand for the records and report tests (values chosen by the test)."""

from __future__ import annotations

import hashlib

KEYS = ("psnr", "ssim", "lpips")
MODES = ("direct", "warped", "warped_masked", "canonical")


def sample_record(label: str = "GS", scene: str = "corn/plant01", seed: int = 0, iteration: int | None = None,
                  views: list[dict] | None = None, fid: float | None = 5.0, skipped: dict | None = None,
                  novel: bool = False) -> dict:
    """A schema-valid record. ``views``: per-view metric dicts (keys like 'psnr_warped'); the
    split means are their means; 'fid_direct' is ``fid`` (None: skipped, reason in ``skipped``)."""
    if views is None:
        views = [{f"{k}_{m}": base + 0.01 * i for k, base in zip(KEYS, (24.0, 0.8, 0.2), strict=True)
                  for m in MODES} for i in range(3)]
    views = [{"name": f"img_{i:03d}.png", **v} for i, v in enumerate(views)]
    keys = sorted({k for v in views for k in v if k != "name"})
    mean = {}
    for k in keys:
        vals = [v.get(k) for v in views]
        mean[k] = None if any(x is None for x in vals) else sum(vals) / len(vals)
    set_metrics = {"fid_direct": fid, "fid_warped": None if fid is None else fid + 1,
                   "fid_canonical": None if fid is None else fid + 2}
    skipped = dict(skipped or {})
    split = {"n_views": len(views), "views": views, "mean": mean, "set_metrics": set_metrics,
             "skipped": skipped, "flow": {"backend": "dis", "params": {"preset": "medium"}}}
    splits = {"input": split}
    if novel:
        splits["novel"] = {**split, "flow": None}
    return {
        "schema": "plantbench/run-record", "schema_version": 1, "status": "complete", "label": label,
        "method": {"name": label.lower(), "version": "1", "config": {"preset": "tiny"},
                   "config_hash": "0123456789abcdef", "preset": "tiny"},
        "scene": {"id": scene, "checksum": "sha256:" + hashlib.sha256(scene.encode()).hexdigest(),
                  "n_views": len(views), "n_files": len(views) + 3, "crop": "corn", "plant": "plant01",
                  "date": None},
        "seed": seed, "iteration": iteration,
        "fit": {"steps": 10, "seconds": 1.5, "reused": False, "stats": {}},
        "splits": splits, "skipped": skipped, "flow": split["flow"],
        "timings": {"fit_s": 1.5, "render_s": 0.2, "score_s": 0.3, "checksum_s": 0.01},
        "environment": {"versions": {"plantbench": "0.1.0", "python": "3.11"}, "hardware": {"cpus": 2},
                        "git": {"revision": None, "dirty": None}},
        "command": ["plantbench", "eval", label.lower()],
        "created": "2025-01-01T00:00:00+00:00",
    }
