"""Report tables: a caption and a DataFrame, written as Markdown, LaTeX and CSV.

A cell that is an estimate holds a CI: Markdown and LaTeX show it as '0.512 [0.401, 0.633]', and the CSV
spreads it over numeric columns (<column>, <column>_ci_low, <column>_ci_high and, when known, <column>_n),
so a table can be read back as numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

_LATEX_SPECIAL = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
}


@dataclass
class Table:
    stem: str  # file name without extension
    title: str
    caption: str  # how it was computed
    frame: pd.DataFrame


@dataclass(frozen=True)
class CI:
    """A point estimate with its 95% interval and, where it matters, the number of runs behind it."""

    value: float
    low: float
    high: float
    n: int | None = None
    digits: int = 3

    def __str__(self) -> str:
        text = fmt_ci(self.value, self.low, self.high, self.digits)
        return text if self.n is None or text == "n/a" else f"{text} (n={self.n})"


def fmt_ci(point: float, low: float, high: float, digits: int = 3) -> str:
    """'0.512 [0.401, 0.633]', or 'n/a' when the estimate is undefined."""
    if not np.isfinite(point):
        return "n/a"
    return f"{point:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def _part(value: object, name: str) -> float:
    """One number of a CI cell; NaN for any other cell."""
    return float(getattr(value, name)) if isinstance(value, CI) else np.nan


def numeric(frame: pd.DataFrame) -> pd.DataFrame:
    """The frame with every CI column spread over value, ci_low, ci_high (and n) columns of numbers; a
    column's other cells ('n/a', 'n/a (0/3 finished)') become NaN there."""
    out = {}
    for column in frame.columns:
        values = list(frame[column])
        cis = [v for v in values if isinstance(v, CI)]
        if not cis:
            out[column] = values
            continue
        out[column] = [_part(v, "value") for v in values]
        out[f"{column}_ci_low"] = [_part(v, "low") for v in values]
        out[f"{column}_ci_high"] = [_part(v, "high") for v in values]
        if any(ci.n is not None for ci in cis):
            out[f"{column}_n"] = pd.array([v.n if isinstance(v, CI) else None for v in values], dtype="Int64")
    return pd.DataFrame(out)


def fmt_duration(seconds: float) -> str:
    """The paper's Table 5 format: '1h17m'."""
    if not np.isfinite(seconds):
        return "n/a"
    minutes = int(round(seconds / 60.0))
    return f"{minutes // 60}h{minutes % 60}m"


def _cell(value: object) -> str:
    if isinstance(value, float | np.floating):
        return "n/a" if not np.isfinite(value) else f"{value:.4g}"
    return str(value)


def to_markdown(frame: pd.DataFrame) -> str:
    header = [str(c) for c in frame.columns]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for row in frame.itertuples(index=False):
        lines.append("| " + " | ".join(_cell(v).replace("|", "\\|") for v in row) + " |")
    return "\n".join(lines) + "\n"


def _latex_escape(text: str) -> str:
    return "".join(_LATEX_SPECIAL.get(ch, ch) for ch in text)


def to_latex(frame: pd.DataFrame, caption: str, label: str) -> str:
    columns = "l" * len(frame.columns)
    lines = [
        r"\begin{table}[t]",
        r"\centering",
        rf"\caption{{{_latex_escape(caption)}}}",
        rf"\label{{tab:{_latex_escape(label)}}}",
        rf"\begin{{tabular}}{{{columns}}}",
        r"\toprule",
        " & ".join(_latex_escape(str(c)) for c in frame.columns) + r" \\",
        r"\midrule",
    ]
    for row in frame.itertuples(index=False):
        lines.append(" & ".join(_latex_escape(_cell(v)) for v in row) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    return "\n".join(lines) + "\n"


def write(table: Table, directory: Path) -> list[str]:
    """Write <stem>.md, <stem>.tex and <stem>.csv; returns the file names."""
    (directory / f"{table.stem}.md").write_text(
        f"**{table.title}.** {table.caption}\n\n{to_markdown(table.frame)}"
    )
    (directory / f"{table.stem}.tex").write_text(
        to_latex(table.frame, f"{table.title}. {table.caption}", table.stem)
    )
    numeric(table.frame).to_csv(directory / f"{table.stem}.csv", index=False)
    return [f"{table.stem}.md", f"{table.stem}.tex", f"{table.stem}.csv"]
