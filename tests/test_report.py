"""Tables (markdown, LaTeX, CSV) and curves from run records, beside the paper's reported rows."""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import pandas as pd
import pytest
from record_samples import sample_record

from plantbench.bench import records
from plantbench.cli import main
from plantbench.errors import UserError
from plantbench.report import make_report
from plantbench.report.reported import reported_curves, reported_rows
from plantbench.report.tables import build_table


def views(psnr: float, lpips: float, ssim: float, n: int = 2, **extra) -> list[dict]:
    out = []
    for i in range(n):
        v = {}
        for mode, off in (("warped", 0.0), ("direct", -1.0), ("warped_masked", 0.5), ("canonical", 2.0)):
            v.update({f"psnr_{mode}": psnr + off + i, f"lpips_{mode}": lpips + 0.01 * off,
                      f"ssim_{mode}": ssim + 0.001 * off})
        v.update(extra)
        out.append(v)
    return out


@pytest.fixture
def records_dir(tmp_path):
    """GS on 2 scenes x 2 seeds, GS+Ours iterations 0..3 on the same runs."""
    out = tmp_path / "run"
    for s, scene in enumerate(("corn/plant01", "bean/plant02")):
        for seed in (0, 1):
            rec = sample_record("GS", scene, seed, views=views(20 + s + seed, 0.3, 0.7), fid=6.0 + s)
            records.write_record(rec, records.record_path(out, "GS", scene, seed))
            for it in range(4):
                rec = sample_record("GS+Ours", scene, seed, it,
                                    views=views(20 + s + seed + it, 0.3 - 0.02 * it, 0.7 + 0.01 * it),
                                    fid=6.0 + s - it)
                records.write_record(rec, records.record_path(out, "GS+Ours", scene, seed, it))
    return out


def test_written_records_tabulate_to_the_same_numbers(records_dir):
    table, _ = make_report([records_dir], with_reported=False)
    df = pd.read_csv(io.StringIO(table.to_csv()))
    gs = df[df.method == "GS"].iloc[0]
    # per run: mean over 2 views of psnr = base + 0.5; runs have base 20, 21, 21, 22
    assert gs.psnr == pytest.approx((20.5 + 21.5 + 21.5 + 22.5) / 4, abs=1e-12)
    assert gs.lpips == pytest.approx(0.3) and gs.ssim == pytest.approx(0.7) and gs.fid == pytest.approx(6.5)
    assert (gs.scenes, gs.runs, gs.source) == (2, 4, "measured")
    last = df[df.method == "GS+Ours-3"].iloc[0]
    assert last.psnr == pytest.approx(21.5 + 3) and last.fid == pytest.approx(3.5)
    assert list(df.method) == ["GS", "GS+Ours-3"]
    # numbers read straight from the record files agree with the table
    recs = records.read_records([records_dir / "records" / "GS"])
    assert gs.psnr == pytest.approx(sum(r["splits"]["input"]["mean"]["psnr_warped"] for r in recs) / len(recs))


def test_modes_pick_their_keys(records_dir):
    recs = records.read_records([records_dir])
    direct = build_table(recs, mode="direct", iterations="0").rows
    canon = build_table(recs, mode="canonical", iterations="0").rows
    warped = build_table(recs, mode="warped", iterations="0").rows
    assert [r.method for r in warped] == ["GS", "GS+Ours-0"]
    assert direct[0].values["psnr"] == pytest.approx(warped[0].values["psnr"] - 1)
    assert canon[0].values["psnr"] == pytest.approx(warped[0].values["psnr"] + 2)
    assert canon[0].values["fid"] == pytest.approx(warped[0].values["fid"] + 2)  # fid_canonical
    assert direct[0].values["fid"] == warped[0].values["fid"]  # FID is direct in the paper's mode


def test_reported_rows_sit_beside_ours_marked_reported(records_dir):
    table, _ = make_report([records_dir])
    names = [(r.method, r.source) for r in table.rows]
    assert names == [("DGS", "reported"), ("DGS+Ours-10", "reported"), ("GS", "reported"), ("GS", "measured"),
                     ("GS+Ours-3", "measured"), ("GS+Ours-100", "reported")]
    paper = {r.method: r.values for r in reported_rows()}
    assert paper["GS+Ours-100"] == {"psnr": 25.37, "lpips": 0.1505, "ssim": 0.8502, "fid": 3.6547}
    assert paper["DGS"] == {"psnr": 24.15, "lpips": 0.1670, "ssim": 0.8160, "fid": 3.8830}
    md = table.to_markdown()
    assert "| GS+Ours-100 | reported | 11 |  | 25.37 | 0.1505 | 0.8502 | 3.6547 |" in md
    assert "PSNR↑ | LPIPS↓ | SSIM↑ | FID↓" in md
    assert "flow-warped" in table.caption or "warped onto them by optical flow" in table.caption
    assert "FID compares input images and renders directly" in table.caption
    assert "not measured here" in table.caption


def test_reported_curves_match_the_paper():
    curves = reported_curves()["GS+Ours"]
    lp, fid = dict(curves["lpips"]), dict(curves["fid"])
    assert sorted(lp) == list(range(101))
    assert round(lp[0], 4) == 0.2060 and round(lp[100], 4) == 0.1505  # = Table II, GS and GS+Ours-100
    assert round(fid[0], 4) == 6.0689 and round(fid[100], 4) == 3.6547
    assert round(lp[1], 4) == 0.1679 and round(lp[10], 4) == 0.1539


def test_skipped_metric_is_a_dash_with_a_footnote(tmp_path):
    for seed in (0, 1):
        v = [{k: val for k, val in d.items() if not k.startswith("lpips")} for d in views(20, 0.3, 0.7)]
        rec = sample_record("GS", "a", seed, views=v, fid=None if seed == 0 else 4.0,
                            skipped={"lpips": "LPIPS weights not found (see plantbench weights)",
                                     "fid": "needs 2 images at least"} if seed == 0 else
                            {"lpips": "LPIPS weights not found (see plantbench weights)"})
        records.write_record(rec, records.record_path(tmp_path, "GS", "a", seed))
    table, _ = make_report([tmp_path], with_reported=False)
    md = table.to_markdown()
    row = next(line for line in md.splitlines() if line.startswith("| GS |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[4] == "20.50" and cells[5] == "—¹" and cells[7] == "—²", cells
    assert "¹ LPIPS missing in 2 of 2 runs: LPIPS weights not found (see plantbench weights)" in md
    assert "² FID missing in 1 of 2 runs: needs 2 images at least" in md  # no mean over the other run
    df = pd.read_csv(io.StringIO(table.to_csv()))
    assert pd.isna(df.lpips[0]) and pd.isna(df.fid[0]) and "LPIPS missing" in df.notes[0]
    tex = table.to_latex()
    assert r"---\textsuperscript{1}" in tex and r"---\textsuperscript{2}" in tex


def test_latex_parses(records_dir):
    table, _ = make_report([records_dir], mode="canonical")
    tex = table.to_latex()
    assert tex.count(r"\begin{table}") == tex.count(r"\end{table}") == 1
    body = tex[tex.index(r"\midrule") + len(r"\midrule"):tex.index(r"\bottomrule")]
    rows = [line for line in body.strip().splitlines() if line.strip()]
    assert len(rows) == len(table.rows)
    for line in rows:
        assert line.rstrip().endswith(r"\\") and line.count("&") == 7
    header = tex[tex.index(r"\toprule"):tex.index(r"\midrule")]
    assert header.count("&") == 7 and r"PSNR$\uparrow$" in header and r"FID$\downarrow$" in header
    depth = 0
    for ch in tex.replace(r"\{", "").replace(r"\}", ""):
        depth += {"{": 1, "}": -1}.get(ch, 0)
        assert depth >= 0
    assert depth == 0
    assert not re.search(r"(?<!\\)[_%#&](?![^\n]*\\\\)", tex.split(r"\caption")[1].split("\n")[0])
    # canonical mode: the reported rows carry a note that they follow another protocol
    assert r"reported\textsuperscript{1}" in tex and "not comparable" in tex


def test_csv_parses_and_keeps_full_precision(records_dir):
    table, _ = make_report([records_dir], iterations="all")
    df = pd.read_csv(io.StringIO(table.to_csv()))
    assert list(df.columns) == ["method", "source", "scenes", "runs", "psnr", "lpips", "ssim", "fid", "mode",
                                "split", "notes"]
    ours = df[df.source == "measured"]
    assert list(ours.method) == ["GS", "GS+Ours-0", "GS+Ours-1", "GS+Ours-2", "GS+Ours-3"]
    assert ours.lpips.iloc[2] == pytest.approx(0.28, abs=1e-12)
    assert set(df[df.source == "reported"].method) == {"DGS", "DGS+Ours-10", "GS", "GS+Ours-100"}


def test_average_over_views_pools_all_views(tmp_path):
    records.write_record(sample_record("GS", "a", views=views(20, 0.3, 0.7, n=1)),
                         records.record_path(tmp_path, "GS", "a", 0))
    records.write_record(sample_record("GS", "b", views=views(30, 0.3, 0.7, n=3)),
                         records.record_path(tmp_path, "GS", "b", 0))
    recs = records.read_records([tmp_path])
    by_scene = build_table(recs).rows[0].values["psnr"]
    by_view = build_table(recs, average="views").rows[0].values["psnr"]
    assert by_scene == pytest.approx((20 + 31) / 2)
    assert by_view == pytest.approx((20 + 30 + 31 + 32) / 4)


def test_rows_over_different_scenes_are_flagged(tmp_path):
    records.write_record(sample_record("GS", "a"), records.record_path(tmp_path, "GS", "a", 0))
    records.write_record(sample_record("DGS", "b"), records.record_path(tmp_path, "DGS", "b", 0))
    table = build_table(records.read_records([tmp_path]))
    assert "different sets of scenes" in table.to_markdown()


def test_curves_are_written(records_dir, tmp_path):
    out = tmp_path / "report"
    table, written = make_report([records_dir], out=out, formats=("md", "latex", "csv"))
    names = sorted(p.name for p in written)
    assert names == ["curves.csv", "curves.png", "curves.svg", "table.csv", "table.md", "table.tex"]
    assert (out / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    svg = (out / "curves.svg").read_text()
    assert "<svg" in svg and "reported" in svg
    curve = pd.read_csv(out / "curves.csv")
    gs_ours = curve[curve.method == "GS+Ours"]
    assert list(gs_ours.iteration) == [0, 1, 2, 3] and list(gs_ours.runs) == [4, 4, 4, 4]
    assert list(gs_ours.fid) == pytest.approx([6.5, 5.5, 4.5, 3.5])
    assert list(gs_ours.lpips) == pytest.approx([0.3, 0.28, 0.26, 0.24])
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def test_cli_report(records_dir, tmp_path, capsys):
    main(["report", str(records_dir), "--format", "md", "--iterations", "0,3"])
    md = capsys.readouterr().out
    assert "| GS+Ours-0 | measured |" in md and "| GS+Ours-3 | measured |" in md and "| GS | reported |" in md
    main(["report", str(records_dir), "--format", "csv", "--format", "latex", "--out", str(tmp_path / "o"),
          "--no-reported", "--no-curves"])
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["table.csv", "table.tex"]
    assert "reported" not in (tmp_path / "o" / "table.csv").read_text()


def test_report_errors(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(UserError, match="no run records found"):
        make_report([tmp_path / "empty"])
    records.write_record(sample_record(), records.record_path(tmp_path / "r", "GS", "a", 0))
    with pytest.raises(UserError, match="has the split 'novel'"):
        make_report([tmp_path / "r"], split="novel")
    with pytest.raises(UserError, match="bad --iterations"):
        make_report([tmp_path / "r"], iterations="last10")
    with pytest.raises(UserError, match="reported data not found"):
        make_report([tmp_path / "r"], reported_dir=tmp_path / "empty")


def test_missing_variant_takes_the_reason_of_its_cause(tmp_path):
    v = [{k: val for k, val in d.items() if "warped" not in k and "canonical" not in k} for d in views(20, 0.3, 0.7)]
    rec = sample_record("GS", "a", views=v, skipped={"flow": "warped metrics skipped: RAFT weights missing",
                                                      "canonical": "the scene has no canonical ground truth"})
    records.write_record(rec, records.record_path(tmp_path, "GS", "a", 0))
    recs = records.read_records([tmp_path])
    warped = build_table(recs).rows[0]
    assert warped.values["psnr"] is None and "RAFT weights missing" in warped.notes["psnr"]
    assert warped.values["fid"] == 5.0
    canon = build_table(recs, mode="canonical").rows[0]
    assert "no canonical ground truth" in canon.notes["ssim"]


LEADERBOARD = Path(__file__).resolve().parents[1] / "leaderboard"


def test_committed_leaderboard_records_validate_and_name_no_scratch_paths():
    recs = records.read_records([LEADERBOARD])
    assert len(recs) > 100
    assert not any("/tmp" in json.dumps(r) for r in recs)


def test_committed_imc_small_records_cover_the_suite():
    """leaderboard/imc-small holds what its README says: warm + control on the 15 small scenes,
    cold on 4, iterations 0..2, scored against the canonical truth."""
    root = LEADERBOARD / "imc-small" / "records"
    recs = records.read_records([root])
    runs = {(r["label"], r["scene"]["id"]) for r in recs}
    scenes = {sid for label, sid in runs if label == "GS+Ours"}
    assert len(scenes) == 15 and {sid for label, sid in runs if label == "GS refit (no warp)"} == scenes
    assert len({sid for label, sid in runs if label == "GS+Ours (cold)"}) == 4
    assert sorted({r["iteration"] for r in recs}) == [0, 1, 2]
    table, _ = make_report([root], mode="canonical", with_reported=False)
    assert "| GS+Ours-2 | measured | 15 | 15 |" in table.to_markdown()
