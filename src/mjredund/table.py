"""Plain-text and Markdown tables for the summaries the scripts print."""

from __future__ import annotations

import html
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np


def text_table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """Columns padded to their widest cell, numbers right-aligned."""
    cells = [[str(h) for h in headers]] + [[_cell(v) for v in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    numeric = [all(_is_number(row[i]) for row in rows) for i in range(len(headers))]

    def line(row):
        return "  ".join(c.rjust(w) if num else c.ljust(w)
                         for c, w, num in zip(row, widths, numeric, strict=True)).rstrip()

    return "\n".join([line(cells[0]), "  ".join("-" * w for w in widths)] + [line(r) for r in cells[1:]])


def optimum_record(records: Sequence[dict[str, Any]]) -> dict[str, Any] | None:
    """The first successful record among ``records`` of a method that scores the others (an optimum)."""
    from mjredund.solvers import METHODS  # here, not above: the report reads this module's tables, not MuJoCo

    def scores_others(name: str) -> bool:  # a record of a method no longer registered scores nothing
        method = METHODS.get(name)
        return method is not None and method.scores_others

    return next((r for r in records if r["success"] and scores_others(r["method"])), None)


def optimum_total(records: Sequence[dict[str, Any]]) -> float | None:
    """The optimum's total joint displacement among result records, when one ran and succeeded."""
    best = optimum_record(records)
    return None if best is None else best["total_joint_displacement"]


def summary_table(records: Sequence[dict[str, Any]]) -> str:
    """The one summary of result records that run.py and verify.py print: figures, gap, simulation, verdict."""
    optimum = optimum_total(records)
    headers = ["method", "Σ|Δθ| rad", "pos err mm", "ori err °", "min CCP mm", "min link mm",
               "ms/step"]
    if optimum:
        headers.insert(2, "gap")
    sim = any("sim" in r for r in records)
    if sim:
        headers += ["sim pos mm", "sim ori °", "sim link mm", "contacts", "× realtime"]
    headers.append("ok")
    rows = []
    for r in records:
        row: list[Any] = [r["method"], round(r["total_joint_displacement"], 3),
                          round(r["max_position_error"] * 1e3, 4),
                          round(np.degrees(r["max_orientation_error"]), 4),
                          round(r["min_ccp_clearance"] * 1e3, 2), round(r["min_link_clearance"] * 1e3, 2),
                          round(float(np.median(r["step_times"])) * 1e3, 3) if r["step_times"] else None]
        if optimum:  # a method that stopped part-way has no gap to the optimum's whole circle
            row.insert(2, round(r["total_joint_displacement"] / optimum, 3) if r["success"] else None)
        if sim:
            s = r.get("sim")
            row += ([round(s["max_position_error"] * 1e3, 3), round(np.degrees(s["max_orientation_error"]), 3),
                     round(s["min_link_clearance"] * 1e3, 2), s["contacts"], round(s["realtime_factor"], 1)]
                    if s else [None] * 5)
        row.append(bool(r["success"]))
        rows.append(row)
    return text_table(headers, rows)


def markdown_text(text: object) -> str:
    """``text`` as one line of markdown: line breaks as spaces and HTML markup as entities, so that a name
    can neither split the line (or a table row) nor run as HTML in a viewer."""
    return html.escape(" ".join(str(text).splitlines()), quote=False)


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    def esc(text: str) -> str:  # a bare | would end the cell
        return markdown_text(text).replace("|", "\\|")

    head = "| " + " | ".join(esc(h) for h in headers) + " |"
    rule = "|" + "|".join("---:" if all(_is_number(r[i]) for r in rows) else "---"
                          for i in range(len(headers))) + "|"
    body = ["| " + " | ".join(esc(_cell(v)) for v in row) + " |" for row in rows]
    return "\n".join([head, rule, *body])


def _is_number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _cell(v: object) -> str:
    if isinstance(v, bool):
        return "yes" if v else "NO"
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    return "–" if v is None else str(v)


def write_readme_block(readme: str | Path, name: str, body: str) -> None:
    """Replace the text between ``<!-- name:start -->`` and ``<!-- name:end -->`` in ``readme``
    (appended at the end when the markers are missing)."""
    readme = Path(readme)
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    text = readme.read_text()
    block = f"{start}\n{body}\n{end}"
    if start in text and end in text:
        text = re.sub(re.escape(start) + ".*?" + re.escape(end), lambda _: block, text, flags=re.S)
    else:
        text = text.rstrip("\n") + f"\n\n{block}\n"
    readme.write_text(text)
