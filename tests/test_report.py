"""The benchmark report: its tables against figures computed here from the raw rows, and the page in Chromium."""

from __future__ import annotations

import os
import re
import shutil
import sqlite3
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import pytest
from report_db import FAILURES, TASKS, make_db
from scipy.stats import binomtest

from mjredund import failures, report, resultsdb
from mjredund.failures import FailureKind
from mjredund.report_cli import main

CAUSE_HEADERS = [c for c in report.CAUSES if c != report.OTHER]


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """A small database, its rows as made (with the cause each failure was made for), and its report."""
    tmp = tmp_path_factory.mktemp("report")
    runs = make_db(tmp / "runs.db", seed=3)
    assert main([str(tmp / "runs.db"), "--out", str(tmp / "out"), "--quiet"]) == 0
    return runs, tmp / "out"


# ---------------------------------------------------------------------------------------------
# What the tables must say, computed from the rows alone (no SQL of the report's, no classifier)


def _groups(runs, *keys):
    out = defaultdict(list)
    for r in runs:
        out[tuple(r[k] for k in keys)].append(r)
    return out


def _ok(rs):
    return [r for r in rs if r["status"] == "ok"]


def expected_tables(runs) -> dict[str, dict[tuple, dict[str, object]]]:
    """table id -> row key (its first cells) -> header -> value (number, (lo, hi) or text)."""
    out: dict[str, dict[tuple, dict[str, object]]] = {}
    summary = {}
    for g, rs in _groups(runs, "method", "mode").items():
        k, n = len(_ok(rs)), len(rs)
        ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        causes = Counter(r["cause"] for r in rs if r["cause"])
        summary[g] = {"runs": n, "succeeded": k, "success rate [%]": 100 * k / n,
                      "95 % Wilson interval [%]": (100 * ci.low, 100 * ci.high),
                      **{c: causes[c] for c in CAUSE_HEADERS}}
    out["summary"] = summary

    optimum = {(name, "ccp"): o_ccp for name, _, o_ccp, _, _ in TASKS} | {
        (name, "links"): o_links for name, _, _, o_links, _ in TASKS}
    best = {g: min(r["total_joint_displacement"] for r in _ok(rs)) for g, rs in _groups(runs, "task", "mode").items()
            if _ok(rs)}
    gap = {}
    for g, rs in _groups(runs, "method", "mode").items():
        known = [r["total_joint_displacement"] / optimum[(r["task"], r["mode"])] for r in _ok(rs)
                 if optimum[(r["task"], r["mode"])] is not None]
        other = [r["total_joint_displacement"] / best[(r["task"], r["mode"])] for r in _ok(rs)
                 if optimum[(r["task"], r["mode"])] is None]
        gap[g] = {"runs (optimum known)": len(known), "median gap": _median(known), "max gap": _max(known),
                  "runs (optimum unknown)": len(other), "median gap to best": _median(other),
                  "max gap to best": _max(other)}
    out["gap"] = gap

    seeds = {}
    for g, rs in _groups([r for r in runs if r["method"] == "ga"], "method", "mode", "task").items():
        tot = np.array([r["total_joint_displacement"] for r in _ok(rs)])
        seeds[g] = {"seeds": len(rs), "succeeded": len(tot), "mean Σ|Δθ| [rad]": tot.mean() if len(tot) else None,
                    "sd [rad]": tot.std(ddof=1) if len(tot) > 1 else None, "min [rad]": _min(tot),
                    "max [rad]": _max(tot)}
    out["seeds"] = seeds

    step = {}
    for g, rs in _groups(runs, "method", "mode").items():
        timed = [r for r in rs if r["step_time_median"] is not None]
        step[g] = {"runs": len(timed),
                   "median step [ms]": 1e3 * np.median([r["step_time_median"] for r in timed]),
                   "p95 step [ms]": 1e3 * np.percentile([r["step_time_p95"] for r in timed], 95)}
    out["steptime"] = step

    cells = _groups(runs, "task", "method", "mode")
    success = {}
    for (task,), rs in _groups(runs, "task").items():
        row = {f"{m} {d}": f"{len(_ok(cells[(task, m, d)]))}/{len(cells[(task, m, d)])}" if (task, m, d) in cells
               else "–" for m in report.METHOD_ORDER for d in ("ccp", "links")}
        success[(task,)] = {**row, "all": f"{len(_ok(rs))}/{len(rs)}"}
    out["successmap"] = success

    per = {g: np.mean([r["total_joint_displacement"] for r in _ok(rs)])
           for g, rs in _groups(runs, "task", "mode", "method").items() if _ok(rs)}
    for mode in ("ccp", "links"):
        table = {}
        for a in report.METHOD_ORDER:
            row = {}
            for b in report.METHOD_ORDER:
                both = [t for t, d, m in per if d == mode and m == a and (t, mode, b) in per]
                wins = sum(per[(t, mode, a)] < per[(t, mode, b)] - 1e-9 * per[(t, mode, a)] for t in both)
                row[b] = "–" if a == b or not both else f"{wins}/{len(both)}"
            table[(a,)] = row
        out[f"h2h-{mode}"] = table

    sweep = {}
    for (mode, params), rs in _groups([r for r in runs if r["method"] == "gpm-rpf"], "mode", "params").items():
        eta = float(re.search(r'"eta": ([0-9.]+)', params).group(1))
        tot = [r["total_joint_displacement"] for r in _ok(rs)]
        sweep[(mode, f"{eta:g}")] = {"runs": len(rs), "success rate [%]": 100 * len(tot) / len(rs),
                                     "mean Σ|Δθ| [rad]": np.mean(tot) if tot else None}
    out["sweep-gpm_rpf-eta"] = sweep
    return out


def _median(v):
    return float(np.median(v)) if len(v) else None


def _max(v):
    return float(np.max(v)) if len(v) else None


def _min(v):
    return float(np.min(v)) if len(v) else None


KEY_COLUMNS = {"summary": 2, "gap": 2, "seeds": 3, "steptime": 2, "successmap": 1, "h2h-ccp": 1, "h2h-links": 1,
               "sweep-gpm_rpf-eta": 2}


def check_tables(shown: dict[str, tuple[list[str], list[list[str]]]], runs) -> int:
    """Every expected row and cell in the tables ``shown`` (id -> headers, rows of cell text); returns
    the number of cells compared."""
    compared = 0
    for tid, rows in expected_tables(runs).items():
        headers, cells = shown[tid]
        k = KEY_COLUMNS[tid]
        got = {tuple(c[:k]): dict(zip(headers, c, strict=True)) for c in cells}
        if tid == "successmap":  # methods that are not in the database have no column
            rows = {key: {h: v for h, v in row.items() if h in headers} for key, row in rows.items()}
        if tid.startswith("h2h"):
            rows = {key: {h: v for h, v in row.items() if h in headers} for key, row in rows.items()
                    if key[0] in {c[0] for c in cells}}
        assert set(got) == set(rows), tid
        for key, want in rows.items():
            for header, value in want.items():
                _same(got[key][header], value, f"{tid} {key} {header}")
                compared += 1
    return compared


def _same(text: str, want, where: str) -> None:
    if want is None:
        assert text == "–", where
    elif isinstance(want, tuple):
        lo, hi = (float(x) for x in text.split("–"))
        assert abs(lo - want[0]) <= 0.05 + 1e-9 and abs(hi - want[1]) <= 0.05 + 1e-9, where
    elif isinstance(want, str):
        assert text == want, where
    elif isinstance(want, int | np.integer):
        assert int(text) == want, where
    else:
        value = float(text)
        decimals = len(text.split(".")[1]) if "." in text else 0
        if "e" in text or decimals == 0 and abs(want) >= 1e4:
            assert value == pytest.approx(want, rel=5e-4), where
        else:  # shown rounded to the digits printed: within half a unit of the last one
            assert abs(value - want) <= 0.5 * 10**-decimals * (1 + 1e-9) + 1e-12, f"{where}: {text} vs {want}"


def markdown_tables(text: str) -> dict[str, tuple[list[str], list[list[str]]]]:
    out = {}
    for m in re.finditer(r"<!-- table (\S+) -->\n((?:\|.*\|\n?)+)", text):
        lines = [ln for ln in m.group(2).strip().split("\n") if not re.fullmatch(r"\|[-:|]+\|", ln)]
        rows = [[c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", ln)[1:-1]] for ln in lines]
        out[m.group(1)] = (rows[0], rows[1:])
    return out


# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("cause", "status", "kind", "message"), FAILURES)
def test_failure_causes_from_the_kind(cause, status, kind, message):
    assert report.failure_cause(kind) == cause


def test_every_kind_has_a_cause_and_an_unknown_one_is_other():
    assert set(report.CAUSE_OF) == set(FailureKind)
    assert set(report.CAUSE_OF.values()) == set(report.CAUSES) - {report.OTHER}
    assert {k for k, c in report.CAUSE_OF.items() if c == report.SIMULATION} == failures.SIMULATION_KINDS
    assert report.failure_cause(None) is None
    assert report.failure_cause("a kind of a later version") == report.OTHER


def test_the_causes_come_from_the_kind_not_the_message(tmp_path):
    """Rows whose messages name another cause (the words the report once searched for) are counted by their
    failure_kind: a dead end that names the 10° bound, a jump whose message says "touches"."""
    make_db(tmp_path / "runs.db")
    con = sqlite3.connect(tmp_path / "runs.db")
    with con:
        con.execute("DELETE FROM runs WHERE method != 'ejm' OR mode != 'ccp'")
        keys = [r[0] for r in con.execute("SELECT run_key FROM runs ORDER BY run_key")]
        assert len(keys) >= 3
        rows = [("failed", "jump", "step 3: link 2 touches the obstacle (-0.10 mm)", keys[0]),
                ("failed", "dead_end", "step 4: a joint jumps 14.2° (at most 10° between references)", keys[1]),
                ("timeout", "timeout", "step 5: pose error (1.200 mm, 0.100 mm, 0.010°) exceeds ε_d", keys[2])]
        con.executemany("UPDATE runs SET status = ?, success = 0, failure_kind = ?, message = ? WHERE run_key = ?",
                        rows)
        con.execute("UPDATE runs SET status = 'ok', success = 1, failure_kind = NULL, message = 'ok' "
                    "WHERE run_key NOT IN (?, ?, ?)", keys[:3])
    con.close()
    con = resultsdb.open_existing(tmp_path / "runs.db")
    try:
        (row,) = report.collect(con, "runs.db").summary
    finally:
        con.close()
    assert {c: n for c, n in row["causes"].items() if n} == {report.JUMP: 1, report.NO_STEP: 1, report.TIMEOUT: 1}


def test_a_failed_row_needs_a_kind_and_a_successful_one_none(tmp_path):
    make_db(tmp_path / "runs.db")
    con = sqlite3.connect(tmp_path / "runs.db")
    try:
        for sql in ("UPDATE runs SET failure_kind = NULL WHERE status = 'failed'",
                    "UPDATE runs SET failure_kind = 'pose' WHERE status = 'ok'"):
            with pytest.raises(sqlite3.IntegrityError, match="CHECK"):
                con.execute(sql)
    finally:
        con.close()


def test_wilson_interval_against_known_and_independent_values():
    lo, hi = report.wilson_interval(8, 10)
    assert (round(float(lo), 4), round(float(hi), 4)) == (0.4902, 0.9433)  # Newcombe (1998), table I
    k = np.array([0, 1, 17, 50, 99, 100])
    n = np.array([10, 40, 23, 100, 100, 100])
    lo, hi = report.wilson_interval(k, n)
    for i in range(len(k)):
        ci = binomtest(int(k[i]), int(n[i])).proportion_ci(confidence_level=0.95, method="wilson")
        assert lo[i] == pytest.approx(ci.low, abs=1e-12) and hi[i] == pytest.approx(ci.high, abs=1e-12)
    assert np.isnan(report.wilson_interval(0, 0)[0])


def test_markdown_tables_hold_the_database_figures(built):
    runs, out = built
    shown = markdown_tables((out / "report.md").read_text())
    assert check_tables(shown, runs) > 300
    # every cause of the test database occurs, so each column is exercised
    headers, rows = shown["summary"]
    for c in CAUSE_HEADERS:
        assert sum(int(r[headers.index(c)]) for r in rows) > 0, c
    assert "impossible" in (out / "report.md").read_text().split("every run failed:")[1].split("\n")[0]


def test_figures_are_written_and_referenced(built):
    _, out = built
    page = (out / "index.html").read_text()
    names = re.findall(r'<img src="([^"]+)"', page)
    assert {"outcome.png", "gap.png", "seeds.png", "steptime.png", "successmap.png", "h2h.png",
            "sweep-gpm_rpf-eta.png"} <= set(names)
    for name in names:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not re.search(r'(src|href)="(https?:)?//', page)  # nothing from the network


def test_page_in_chromium(built, tmp_path):
    runs, out = built
    sync_playwright = _browser_or_skip()
    args = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync"]
    errors = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=_chromium(), args=args)
        try:
            page = browser.new_page(viewport={"width": 1250, "height": 900})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto((out / "index.html").resolve().as_uri(), wait_until="load")
            images = page.evaluate("() => [...document.images].map(i => [i.getAttribute('src'), i.complete, "
                                   "i.naturalWidth, i.naturalHeight])")
            tables = page.evaluate("""() => Object.fromEntries([...document.querySelectorAll('table')].map(t =>
                [t.id, [[...t.querySelectorAll('thead th')].map(c => c.textContent.trim()),
                        [...t.querySelectorAll('tbody tr')].map(r => [...r.children].map(
                            c => c.textContent.trim()))]]))""")
            page.screenshot(path=str(tmp_path / "report.png"), full_page=True)
        finally:
            browser.close()
    assert len(images) >= 7
    for src, complete, width, height in images:
        assert complete and width > 0 and height > 0, src
    assert errors == []
    assert check_tables({k: (v[0], v[1]) for k, v in tables.items()}, runs) > 300
    assert (tmp_path / "report.png").stat().st_size > 10_000


def _chromium() -> str:
    return shutil.which("chromium") or "/usr/bin/chromium"


def _browser_or_skip():
    """Playwright's sync API; skipped without a browser, except in CI (CI=true), where it must run."""
    ci = os.environ.get("CI", "").lower() == "true"
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        if ci:
            raise
        pytest.skip("playwright is not installed")
    if not Path(_chromium()).exists():
        if ci:
            pytest.fail("CI=true but there is no chromium to open the report in")
        pytest.skip("no chromium installed")
    return sync_playwright


# ---------------------------------------------------------------------------------------------
# Bad input: one line on stderr, exit 2, nothing created


def _refused(argv, capsys, out: Path) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("report.py: error: "), err
    assert not out.exists()
    return err


def test_missing_file(tmp_path, capsys):
    err = _refused([str(tmp_path / "nope.db"), "--out", str(tmp_path / "out")], capsys, tmp_path / "out")
    assert "not found" in err


def test_empty_database(tmp_path, capsys):
    resultsdb.create(tmp_path / "empty.db").close()
    err = _refused([str(tmp_path / "empty.db"), "--out", str(tmp_path / "out")], capsys, tmp_path / "out")
    assert "no runs" in err


def test_other_schema_version(tmp_path, capsys):
    make_db(tmp_path / "old.db")
    con = sqlite3.connect(tmp_path / "old.db")
    con.execute(f"PRAGMA user_version = {resultsdb.SCHEMA_VERSION + 1}")
    con.close()
    err = _refused([str(tmp_path / "old.db"), "--out", str(tmp_path / "out")], capsys, tmp_path / "out")
    assert f"schema version {resultsdb.SCHEMA_VERSION + 1}," in err and "update mjredund" in err


def test_not_a_database(tmp_path, capsys):
    (tmp_path / "notes.db").write_text("not sqlite " * 100)
    err = _refused([str(tmp_path / "notes.db"), "--out", str(tmp_path / "out")], capsys, tmp_path / "out")
    assert "not a results database" in err


def test_output_is_a_file(tmp_path, capsys):
    make_db(tmp_path / "runs.db")
    (tmp_path / "out").write_text("")
    assert main([str(tmp_path / "runs.db"), "--out", str(tmp_path / "out")]) == 2
    assert "is a file" in capsys.readouterr().err


def test_interval_covers_the_rate(built):
    runs, out = built
    headers, rows = markdown_tables((out / "report.md").read_text())["summary"]
    for r in rows:
        rate = float(r[headers.index("success rate [%]")])
        lo, hi = (float(x) for x in r[headers.index("95 % Wilson interval [%]")].split("–"))
        assert lo <= rate <= hi and (lo > 0 or rate == 0) and (hi < 100 or rate == 100)


def test_swept_values_read_as_json_and_single_values_are_not_swept(tmp_path):
    make_db(tmp_path / "runs.db")
    con = sqlite3.connect(tmp_path / "runs.db")
    with con:  # ejm: refine true on half its runs, false on the others; ga keeps one population
        con.execute("UPDATE runs SET params = CASE WHEN rowid % 2 THEN '{\"refine\": true}' "
                    "ELSE '{\"refine\": false, \"box\": [1, 2]}' END WHERE method = 'ejm'")
    con.close()
    con = resultsdb.open_existing(tmp_path / "runs.db")
    data = report.collect(con, "runs.db")
    con.close()
    swept = {(s["method"], s["key"]): s for s in data.sweeps}
    assert set(swept) == {("gpm-rpf", "eta"), ("ejm", "refine")}
    assert {r["value"] for r in swept[("ejm", "refine")]["rows"]} == {"true", "false"}
    assert sum(r["runs"] for r in swept[("ejm", "refine")]["rows"]) == 8


def test_a_database_of_one_errored_run_still_reports(tmp_path):
    """No success anywhere, one method, one mode: every section says so instead of failing."""
    make_db(tmp_path / "runs.db")
    con = sqlite3.connect(tmp_path / "runs.db")
    with con:
        con.execute("DELETE FROM runs WHERE rowid != (SELECT min(rowid) FROM runs WHERE status = 'error')")
        con.execute("UPDATE runs SET seed = NULL")  # whichever method it was, a deterministic one's run
    con.close()
    assert main([str(tmp_path / "runs.db"), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    shown = markdown_tables((tmp_path / "out" / "report.md").read_text())
    headers, rows = shown["summary"]
    assert len(rows) == 1 and rows[0][headers.index("succeeded")] == "0" and rows[0][headers.index("error")] == "1"
    assert "No stochastic method" in (tmp_path / "out" / "report.md").read_text()


def test_the_failure_classification_names_each_cause_once(built):
    _, out = built
    headers, rows = markdown_tables((out / "report.md").read_text())["causes"]
    causes = [r[0] for r in rows]
    assert sorted(causes) == sorted(report.CAUSES)  # each once, tracking in simulation too
    rule = rows[causes.index(report.SIMULATION)][1]
    assert all(f"{k.value}: {k.meaning}" in rule for k in failures.SIMULATION_KINDS)
    named = " ".join(r[1] for r in rows)
    assert all(named.count(f"{k.value}: ") == 1 for k in FailureKind)  # each kind in one cause


def _collected(tmp_path):
    make_db(tmp_path / "runs.db")
    con = resultsdb.open_existing(tmp_path / "runs.db")
    try:
        return report.collect(con, "runs.db")
    finally:
        con.close()


def _with_tasks(data, failed: int, mixed: int):
    """``data`` with its tasks on which every run failed and those with a success each repeated to
    ``failed`` and ``mixed`` tasks, names numbered, hardest first as collect orders them."""
    import dataclasses

    none = next(t for t in data.tasks if t["ok"] == 0)
    some = next(t for t in data.tasks if 0 < t["ok"])
    tasks = ([{**none, "name": f"all-failed-{i:03d}"} for i in range(failed)]
             + [{**some, "name": f"mixed-{i:03d}"} for i in range(mixed)])
    return dataclasses.replace(data, tasks=tasks)


@pytest.mark.parametrize(("failed", "mixed"), [(3, 4), (55, 45)])
def test_the_success_map_folds_the_tasks_on_which_every_run_failed_into_one_row(tmp_path, failed, mixed):
    from mjredund import report_figures

    data = _with_tasks(_collected(tmp_path), failed, mixed)
    fig = report_figures.success_map(data, report_figures.method_colours(data.methods))
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_yticklabels()]
    assert labels == [f"{failed} tasks: every run failed (listed above)"] + [f"mixed-{i:03d}" for i in range(mixed)]
    grid = ax.images[0].get_array()
    assert grid.shape == (1 + mixed, len(data.groups))
    assert np.all(grid[0] == 0) and np.any(grid[1:] > 0)


def test_a_single_task_on_which_every_run_failed_keeps_its_name_in_the_map(tmp_path):
    from mjredund import report_figures

    data = _with_tasks(_collected(tmp_path), 1, 2)
    ax = report_figures.success_map(data, report_figures.method_colours(data.methods)).axes[0]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["all-failed-000", "mixed-000", "mixed-001"]


def test_success_map_labels_are_at_least_8_px_at_the_page_width(tmp_path):
    from matplotlib.text import Text
    from PIL import Image

    from mjredund import report_figures

    # The page's content column: its CSS max-width less the padding on either side.
    css = re.search(r"font: (\d+)px.*?max-width: (\d+)px; padding: ([\d.]+)em", report._CSS, re.S)
    font_px, max_px, pad_em = int(css[1]), int(css[2]), float(css[3])
    assert report_figures.PAGE_PX <= max_px - 2 * pad_em * font_px
    collected = _collected(tmp_path)
    for failed, mixed in [(1, 3), (55, 45), (5, 300)]:  # cell labels, none, and more rows than fit labels
        data = _with_tasks(collected, failed, mixed)
        fig = report_figures.success_map(data, report_figures.method_colours(data.methods))
        png = tmp_path / f"map-{mixed}.png"
        fig.savefig(png, dpi=report_figures.DPI)
        width_px = Image.open(png).size[0]
        assert width_px == round(fig.get_figwidth() * report_figures.DPI)
        shown = min(1.0, report_figures.PAGE_PX / width_px)  # the page scales a wider figure down
        texts = [t for t in fig.findobj(Text) if t.get_visible() and t.get_text().strip()]
        assert fig.axes[0].get_yticklabels()[0] in texts
        for t in texts:
            px = t.get_fontsize() / 72 * report_figures.DPI * shown
            assert px >= 8, (t.get_text(), px)
        # Row labels do not overprint one another.
        boxes = [t.get_window_extent() for t in fig.axes[0].get_yticklabels() if t.get_visible()]
        assert all(a.y0 >= b.y1 or b.y0 >= a.y1 for a, b in zip(boxes, boxes[1:], strict=False))


def test_a_low_success_rate_label_keeps_clear_of_its_interval(tmp_path):
    import dataclasses

    from mjredund import report_figures

    data = _collected(tmp_path)
    lo, hi = report.wilson_interval(1, 50)  # 2 %: a bar too short to hold its label
    summary = [{**data.summary[0], "rate": 0.02, "lo": float(lo), "hi": float(hi)}, *data.summary[1:]]
    data = dataclasses.replace(data, summary=summary)
    fig = report_figures.outcome_figure(data, report_figures.method_colours(data.methods))
    fig.draw_without_rendering()
    checked = 0
    for ax in fig.axes:
        labels = [t for t in ax.texts if t.get_text().endswith(" %")]
        for bar in ax.containers:
            if not hasattr(bar, "has_xerr"):
                continue
            (seg,) = bar.lines[2][0].get_segments()
            (x0, y), (x1, _) = ax.transData.transform(seg)
            for t in labels:
                box = t.get_window_extent()
                if box.y0 <= y <= box.y1:  # the label on the same bar
                    assert box.x1 < x0 or box.x0 > x1, (t.get_text(), box, x0, x1)
                    checked += 1
    assert checked == len(data.summary)
