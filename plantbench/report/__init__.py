"""Reports from run records: the paper's Table II layout (markdown, LaTeX, CSV) and the
per-iteration LPIPS/FID curves, with the paper's reported numbers beside ours."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from plantbench.report.collect import PAPER_MODE
from plantbench.report.tables import FORMATS, Table, build_table


def make_report(record_paths: Sequence[str | Path], *, out: str | Path | None = None,
                formats: Sequence[str] = ("md",), mode: str = PAPER_MODE, split: str = "input",
                iterations: str = "last", average: str = "scenes", reported_dir: str | Path | None = None,
                with_reported: bool = True, curves: bool = True) -> tuple[Table, list[Path]]:
    """Read the records under ``record_paths``, build the table and, with ``out``, write
    ``table.md``/``table.tex``/``table.csv`` (per ``formats``) and the curves into ``out``.

    Returns the table and the written files.
    """
    from plantbench.bench.records import read_records, write_text_atomic
    from plantbench.errors import UserError
    from plantbench.report.collect import select_iterations, to_runs
    from plantbench.report.reported import reported_curves, reported_rows

    records = read_records(record_paths)
    if not records:
        raise UserError("no run records found", path=record_paths[0] if record_paths else None,
                        fix="pass folders written by `plantbench eval` (they hold records/)")
    reported = reported_rows(reported_dir) if with_reported else None
    table = build_table(records, mode=mode, split=split, iterations=iterations, average=average, reported=reported)
    written: list[Path] = []
    if out is not None:
        out = Path(out)
        for fmt in formats:
            written.append(write_text_atomic(out / f"table.{FORMATS[fmt]}", table.render(fmt)))
        if curves:
            from plantbench.report.plots import plot_curves

            runs = select_iterations(to_runs(records, mode=mode, split=split), "all")
            if any(r.iteration is not None for r in runs):
                ref = reported_curves(reported_dir) if with_reported else None
                written += plot_curves(runs, out, reported=ref, mode=mode)
    return table, written
