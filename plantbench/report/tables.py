"""Table II of the paper from run records: markdown, LaTeX and CSV.

Columns: Method, Source ('measured' or 'reported'), Scenes, Runs, PSNR, LPIPS, SSIM, FID.
A missing metric is shown as an em dash with a footnote that says why, never as a number.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from plantbench.report.collect import (
    COLUMNS,
    DIGITS,
    HEADERS,
    HIGHER_IS_BETTER,
    PAPER_MODE,
    Row,
    aggregate,
    select_iterations,
    sort_key,
    to_runs,
)
from plantbench.report.reported import PROTOCOL

DASH = "\u2014"
ARROWS = {True: "\u2191", False: "\u2193"}
MODE_TEXT = {
    "warped": "PSNR, SSIM and LPIPS compare the input images with the renders warped onto them by optical flow; "
              "FID compares input images and renders directly (the paper's protocol)",
    "warped_masked": "PSNR, SSIM and LPIPS compare the input images with the flow-warped renders on the pixels "
                     "where the flow is valid; FID compares input images and renders directly",
    "direct": "PSNR, SSIM, LPIPS and FID compare the renders directly with the ground-truth images",
    "canonical": "PSNR, SSIM, LPIPS and FID compare the renders with the canonical (motion-free) ground truth "
                 "of synthetic scenes",
}
SPLIT_TEXT = {"input": "input views", "novel": "novel views"}
_SUPERSCRIPTS = str.maketrans("0123456789", "\u2070\u00b9\u00b2\u00b3\u2074\u2075\u2076\u2077\u2078\u2079")


@dataclass
class Table:
    """Rows in display order, a caption, and footnotes; ``marks[(row, col)]`` numbers a note."""

    rows: list[Row]
    caption: str
    mode: str
    split: str
    notes: list[str] = field(default_factory=list)
    marks: dict[tuple[int, str], int] = field(default_factory=dict)
    remarks: list[str] = field(default_factory=list)

    def _note(self, row: int, col: str, text: str) -> None:
        if text not in self.notes:
            self.notes.append(text)
        self.marks[(row, col)] = self.notes.index(text) + 1

    def number(self, row: Row, col: str) -> str:
        v = row.values.get(col)
        return DASH if v is None else f"{v:.{DIGITS[col]}f}"

    # -- renderers ----------------------------------------------------------------------------
    def cells(self, mark, esc=lambda t: t) -> list[list[str]]:
        """Display cells per row: text through ``esc``, then ``mark(text, n)`` for footnote n."""
        out = []
        for i, r in enumerate(self.rows):
            def cell(col: str, text: str, i: int = i) -> str:
                n = self.marks.get((i, col))
                return mark(esc(text), n) if n is not None else esc(text)

            out.append([esc(r.method), cell("source", r.source), str(r.scenes), "" if r.runs is None else str(r.runs),
                        *(cell(c, self.number(r, c)) for c in COLUMNS)])
        return out

    def headers(self, arrow: Mapping[bool, str] = ARROWS) -> list[str]:
        return ["Method", "Source", "Scenes", "Runs",
                *(HEADERS[c] + arrow[HIGHER_IS_BETTER[c]] for c in COLUMNS)]

    def to_markdown(self) -> str:
        def mark(text: str, n: int) -> str:
            return text + str(n).translate(_SUPERSCRIPTS)

        lines = ["| " + " | ".join(self.headers()) + " |",
                 "|" + "|".join(["---", "---", "---:", "---:"] + ["---:"] * len(COLUMNS)) + "|"]
        lines += ["| " + " | ".join(c.replace("|", "\\|") for c in row) + " |" for row in self.cells(mark)]
        lines += ["", self.caption]
        if self.notes:
            lines += [""] + [f"{str(i).translate(_SUPERSCRIPTS)} {t}  " for i, t in enumerate(self.notes, 1)]
        lines += [f"Note: {t}  " for t in self.remarks]
        return "\n".join(lines) + "\n"

    def to_latex(self, label: str = "tab:plantbench") -> str:
        import pandas as pd

        def mark(text: str, n: int) -> str:
            return text + rf"\textsuperscript{{{n}}}"

        body = self.cells(mark, _tex)
        headers = self.headers({True: r"$\uparrow$", False: r"$\downarrow$"})
        df = pd.DataFrame(body, columns=headers)
        tabular = df.to_latex(index=False, escape=False, column_format="ll" + "r" * (len(headers) - 2))
        notes = "".join(rf"\textsuperscript{{{i}}}\,{_tex(t)}\\" + "\n" for i, t in enumerate(self.notes, 1))
        notes += "".join(rf"{_tex(t)}\\" + "\n" for t in self.remarks)
        parts = [r"\begin{table}[t]", r"\centering", tabular.rstrip()]
        if notes:
            parts += [r"\par\smallskip", r"\begin{minipage}{\linewidth}\footnotesize", notes.rstrip(),
                      r"\end{minipage}"]
        parts += [rf"\caption{{{_tex(self.caption)}}}", rf"\label{{{label}}}", r"\end{table}"]
        return "\n".join(parts) + "\n"

    def to_frame(self):
        """pandas DataFrame: numbers unrounded, missing values empty, notes in a column."""
        import pandas as pd

        records = []
        for i, r in enumerate(self.rows):
            rec = {"method": r.method, "source": r.source, "scenes": r.scenes, "runs": r.runs}
            rec.update({c: r.values.get(c) for c in COLUMNS})
            rec["mode"] = self.mode if r.source != "reported" else PAPER_MODE
            rec["split"] = self.split if r.source != "reported" else "input"
            rec["notes"] = " | ".join(self.notes[n - 1] for (j, _c), n in sorted(self.marks.items()) if j == i)
            records.append(rec)
        df = pd.DataFrame.from_records(records)
        df["runs"] = df["runs"].astype("Int64")
        return df

    def to_csv(self) -> str:
        buf = io.StringIO()
        self.to_frame().to_csv(buf, index=False, lineterminator="\n")
        return buf.getvalue()

    def render(self, fmt: str) -> str:
        return {"md": self.to_markdown, "latex": self.to_latex, "csv": self.to_csv}[fmt]()


FORMATS = {"md": "md", "latex": "tex", "csv": "csv"}


def _tex(text: str) -> str:
    """Escape LaTeX's special characters in plain text."""
    repl = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
            "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
            DASH: "---", "\u2191": r"$\uparrow$", "\u2193": r"$\downarrow$", "\u00d7": r"$\times$"}
    return "".join(repl.get(ch, ch) for ch in text)


def build_table(records: Sequence[Mapping], *, mode: str = PAPER_MODE, split: str = "input",
                iterations: str = "last", average: str = "scenes", reported: Sequence[Row] | None = None) -> Table:
    """Table II from run records (means over scenes x seeds) beside the paper's ``reported`` rows."""
    runs = select_iterations(to_runs(records, mode=mode, split=split), iterations)
    rows = aggregate(runs, average=average) + list(reported or [])
    rows.sort(key=sort_key)
    measured = [r for r in rows if r.source != "reported"]
    flows = sorted({r.flow for r in runs if r.flow})
    scenes = sorted({s for r in measured for s in r.scene_ids})
    views = [v for r in measured if r.n_views for v in r.n_views]
    what = "mean over scenes and seeds of each run's mean over views" if average == "scenes" \
        else "mean over all views of all runs (FID: mean over runs)"
    cap = [f"{SPLIT_TEXT[split].capitalize()}, {what}; {len(scenes)} scene(s)"]
    if views:
        cap[-1] += f", {min(views)}-{max(views)} views per run" if min(views) != max(views) \
            else f", {views[0]} views per run"
    cap.append(MODE_TEXT[mode])
    if flows and mode in ("warped", "warped_masked"):
        cap.append(f"Flow backend: {', '.join(flows)}")
    text = ". ".join(cap) + "."
    if reported:
        text += f" Rows marked 'reported' are copied from the paper's Table II ({PROTOCOL}), not measured here."
    table = Table(rows, text, mode, split)
    for i, r in enumerate(rows):
        for col in COLUMNS:
            if col in r.notes:
                table._note(i, col, r.notes[col])
        if r.source == "reported" and (mode != PAPER_MODE or split != "input"):
            table._note(i, "source", f"reported rows follow {PROTOCOL}; the measured rows use the {mode} mode "
                                     f"on {SPLIT_TEXT[split]} and are not comparable with them")
    if len({r.scene_ids for r in measured}) > 1:
        table.remarks.append("measured rows cover different sets of scenes; compare them with care")
    return table
