"""The report's figures as PNG: outcomes, optimality gap, seeds, step time, success map, head to head, sweeps.

Drawn with matplotlib's object API on the Agg canvas (no pyplot, no display), from the aggregates of
:func:`mjredund.report.collect` only; every method keeps one colour across all figures.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from matplotlib.ticker import FuncFormatter, PercentFormatter

from mjredund.errors import MjRedundError
from mjredund.files import write_atomically
from mjredund.report import (
    CAUSES,
    ENTERED,
    EPS_D,
    ERROR,
    JUMP,
    METHOD_ORDER,
    MODE_ORDER,
    NO_STEP,
    OTHER,
    RANGE,
    SEEDS_TASKS_SHOWN,
    SIMULATION,
    TIMEOUT,
    ReportData,
    has_gaps,
    ordered,
    sweep_png,
)

# One colour per method, the same in every figure; methods not listed take the next free colours.
_METHOD_COLOURS = {"gpm-mxdc": "#1f77b4", "gpm-rpf": "#ff7f0e", "ejm": "#2ca02c", "ga": "#d62728",
                   "optimal": "#404040"}
_SPARE_COLOURS = ("#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf", "#7f7f7f")
# Failures in pale, hatched colours so that the saturated method colour always means "succeeded".
_CAUSE_COLOURS = {ENTERED: "#fbb4ae", NO_STEP: "#decbe4", EPS_D: "#fed9a6", JUMP: "#ffffcc", RANGE: "#ccebc5",
                  SIMULATION: "#b3cde3", ERROR: "#bdbdbd", TIMEOUT: "#e5e5e5", OTHER: "#e5d8bd"}
_CAUSE_HATCH = "///"
_MODE_TITLES = {"ccp": "ccp mode (control points, the paper's)", "links": "links mode (whole link geometry)"}
DPI = 100
_MAP_ANNOTATE = 40  # the success map prints k/n in its cells up to this many rows
_MAP_MAX_HEIGHT = 30  # [in]
_MAP_LABEL_IN = 0.14  # [in] the height a row needs for its 8 pt label
# The report page's content width [px] (report's CSS: max-width 1150px less 1.5em of padding each side);
# a figure wider than this is shown scaled down, and so are its labels.
PAGE_PX = 1100


def write_figures(data: ReportData, out: Path, progress: Callable[[str], None] = lambda _: None) -> list[Path]:
    """Every figure of the page as a PNG in ``out``; returns their paths."""
    colours = method_colours(data.methods)
    jobs: list[tuple[str, Callable[[Path], None]]] = [
        ("outcome.png", lambda p: _outcome_figure(data, colours, p)),
        *([("gap.png", lambda p: _gap_figure(data, colours, p))] if has_gaps(data) else []),
        ("steptime.png", lambda p: _step_figure(data, colours, p)),
        ("successmap.png", lambda p: _map_figure(data, colours, p)),
        ("h2h.png", lambda p: _h2h_figure(data, p)),
    ]
    if data.seeds:
        jobs.append(("seeds.png", lambda p: _seeds_figure(data, colours, p)))
    for s in data.sweeps:
        jobs.append((sweep_png(s), lambda p, s=s: _sweep_figure(s, colours[s["method"]], p)))
    paths = []
    for name, job in jobs:
        progress(f"figure {name}")
        job(out / name)
        paths.append(out / name)
    return paths




def write_thumbnails(data: ReportData, out: Path,
                     progress: Callable[[str], None] = lambda _: None) -> tuple[dict[str, str], str | None]:
    """Each spatial task's thumbnail (:func:`mjredund.render.thumbnail`) as a PNG in ``out``, at the file
    :func:`~mjredund.report.thumbnail_files` names; returns task_id -> file of those drawn, and the one line
    that says why none was (no off-screen GL here), else None. A task whose model cannot be drawn is left
    without one."""
    if not data.spatial_tasks:
        return {}, None
    from PIL import Image

    from mjredund import render
    from mjredund.report import thumbnail_files
    from mjredund.suites import arm_from_text

    try:
        render.check_gl()
    except MjRedundError as exc:
        return {}, str(exc).rstrip(".")
    files, drawn = thumbnail_files(data), {}
    (out / "thumbs").mkdir(exist_ok=True)
    start = time.perf_counter()
    for t in data.spatial_tasks:
        try:
            image = render.thumbnail(arm_from_text(t["model"], t["name"]))
        except MjRedundError:
            continue
        file = files[t["task_id"]]
        write_atomically(out / file, lambda tmp, image=image: Image.fromarray(image).save(tmp, format="PNG"))
        drawn[t["task_id"]] = file
    progress(f"{len(drawn)} of {len(files)} thumbnails of the spatial tasks in {time.perf_counter() - start:.1f} s")
    return drawn, None


def method_colours(methods: Sequence[str]) -> dict[str, str]:
    """The colour of each method: fixed for the known ones, the spare palette in order for the rest."""
    spare = iter(_SPARE_COLOURS * (1 + len(methods) // len(_SPARE_COLOURS)))
    return {m: _METHOD_COLOURS.get(m) or next(spare) for m in methods}


def _figure(width: float, height: float) -> Figure:
    return Figure(figsize=(width, height), dpi=DPI, layout="constrained")


def _save(fig: Figure, path: Path) -> None:
    write_atomically(path, lambda tmp: fig.savefig(tmp, format="png", dpi=DPI))


def _panels(fig, modes: Sequence[str], **kw):
    axes = fig.subplots(1, len(modes), squeeze=False, **kw)[0]
    for ax, mode in zip(axes, modes, strict=True):
        ax.set_title(_MODE_TITLES.get(mode, f"{mode} mode"), fontsize=11)
    return axes


def _outcome_figure(data: ReportData, colours, path: Path) -> None:
    _save(outcome_figure(data, colours), path)


def outcome_figure(data: ReportData, colours) -> Figure:
    """Stacked bars per method and mode: the successful share and each failure cause, with the Wilson CI."""
    fig = _figure(11, 1.2 + 0.45 * len(data.methods))
    axes = _panels(fig, data.modes, sharey=True)
    by = {(r["method"], r["mode"]): r for r in data.summary}
    used = [c for c in CAUSES if any(r["causes"][c] for r in data.summary)]
    y = np.arange(len(data.methods))
    bars = []
    for ax, mode in zip(axes, data.modes, strict=True):
        for i, m in enumerate(data.methods):
            r = by.get((m, mode))
            if r is None:
                ax.text(1, i, "no runs ", va="center", ha="right", fontsize=9, color="0.4")
                continue
            left = r["rate"]
            ax.barh(i, left, color=colours[m], height=0.7)
            for c in used:
                share = r["causes"][c] / r["runs"]
                ax.barh(i, share, left=left, facecolor=_CAUSE_COLOURS[c], height=0.7, edgecolor="0.55", lw=0,
                        hatch=_CAUSE_HATCH)
                left += share
            ax.errorbar(r["rate"], i, xerr=[[r["rate"] - r["lo"]], [r["hi"] - r["rate"]]], fmt="none",
                        ecolor="black", capsize=3, lw=1)
            bars.append((ax, i, r))
        ax.set_xlim(0, 1)
        ax.xaxis.set_major_formatter(_percent_formatter())
        ax.set_xlabel("share of runs")
        ax.set_yticks(y, data.methods)
        ax.set_ylim(len(y) - 0.5, -0.5)  # the first method on top (the axes are shared: no invert per panel)
        ax.grid(axis="x", alpha=0.3)
    handles = [Patch(color="0.55", label="succeeded (method colour), 95 % Wilson interval")] + [
        Patch(facecolor=_CAUSE_COLOURS[c], edgecolor="0.55", hatch=_CAUSE_HATCH, lw=0, label=c) for c in used]
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 4), fontsize=9, frameon=False)
    fig.suptitle("Outcome of every run: success rate and why the others failed", fontsize=13)
    _rate_labels(fig, bars)
    return fig


def _rate_labels(fig, bars: list[tuple[Any, int, dict[str, Any]]]) -> None:
    """Each success rate as text on its bar ``(axes, row, summary)``: white inside the bar where it ends
    before the interval starts, else in black just past the interval's upper end (a short bar has no
    room for it)."""
    fig.draw_without_rendering()  # the panels' widths are known once the layout is
    pad = 0.01
    for ax, i, r in bars:
        label = ax.text(0, i, f"{100 * r['rate']:.0f} %", va="center", ha="left", fontsize=9, fontweight="bold")
        width = label.get_window_extent().width / ax.get_window_extent().width  # in axes units: x from 0 to 1
        if pad + width + pad <= r["lo"]:
            label.set_position((pad, i))
            label.set_color("white")
        elif r["hi"] + pad + width <= 1:
            label.set_position((r["hi"] + pad, i))
        else:  # a wide interval from near 0 to near 1: the only room left is inside the bar
            label.set_position((pad, i))
            label.set_color("white")


def _percent_formatter() -> PercentFormatter:
    return PercentFormatter(1.0)


def _plain_formatter() -> FuncFormatter:
    return FuncFormatter(lambda v, _: f"{v:g}")


def _boxes(ax, values: list[np.ndarray], colours: list[str], labels: list[str], *, vert: bool,
           points: bool = True) -> None:
    """Box plots (whiskers 5–95 %) with the runs as dots where there are few; empty entries are skipped."""
    pos = [i for i, v in enumerate(values) if len(v)]
    if pos:
        bp = ax.boxplot([values[i] for i in pos], positions=pos, orientation="vertical" if vert else "horizontal",
                        whis=(5, 95), showfliers=False, widths=0.6, patch_artist=True,
                        medianprops={"color": "black", "lw": 1.5})
        for patch, i in zip(bp["boxes"], pos, strict=True):
            patch.set_facecolor(colours[i])
            patch.set_alpha(0.55)
        rng = np.random.default_rng(0)  # jitter only; the figure is the same on every run
        for i in pos:
            v = values[i]
            if points and len(v) <= 400:
                jit = i + rng.uniform(-0.18, 0.18, len(v))
                xy = (jit, v) if vert else (v, jit)
                ax.plot(*xy, "o", ms=3, color=colours[i], alpha=0.7, mec="none")
    ticks = range(len(labels))
    if vert:
        ax.set_xticks(ticks, labels)
        ax.set_xlim(-0.6, len(labels) - 0.4)
    else:
        ax.set_yticks(ticks, labels)
        ax.set_ylim(len(labels) - 0.4, -0.6)
    for i, v in enumerate(values):
        if not len(v):
            xy = (i, 0.5) if vert else (0.5, i)
            ax.text(*xy, "no successful run on these tasks", ha="center", va="center", fontsize=8, color="0.5",
                    transform=ax.get_xaxis_transform() if vert else ax.get_yaxis_transform())


def _gap_figure(data: ReportData, colours, path: Path) -> None:
    kinds = [k for k in (True, False) if any(len(data.gap_values[(m, d, k)]) for m, d in data.groups)]
    fig = _figure(11, 0.6 + len(kinds) * (0.9 + 0.4 * len(data.methods)))
    axes = fig.subplots(len(kinds), len(data.modes), squeeze=False, sharex=True)
    for row, known in zip(axes, kinds, strict=True):
        for ax, mode in zip(row, data.modes, strict=True):
            vals = [data.gap_values.get((m, mode, known), np.empty(0)) for m in data.methods]
            _boxes(ax, vals, [colours[m] for m in data.methods], data.methods, vert=False)
            ax.axvline(1.0, color="0.3", ls="--", lw=1)
            ax.grid(axis="x", alpha=0.3)
            what = "the task's optimum" if known else "the best total any method reached"
            ax.set_title(f"{_MODE_TITLES.get(mode, mode)}\nΣ|Δθ| ÷ {what}", fontsize=10)
    for ax in axes[-1]:
        ax.set_xlabel("optimality gap (1 = optimal) [–]")
    fig.suptitle("How far from the optimum: total joint displacement over the least possible (successful runs)",
                 fontsize=13)
    _save(fig, path)


def _seeds_figure(data: ReportData, colours, path: Path) -> None:
    groups = list(data.seed_totals)
    stoch = ordered(sorted({m for m, _ in groups}), METHOD_ORDER)
    fig = _figure(11, 4.4)
    axes = _panels(fig, data.modes, sharey=True)
    for ax, mode in zip(axes, data.modes, strict=True):
        per = {m: data.seed_totals.get((m, mode), {}) for m in stoch}
        names = sorted({t for d in per.values() for t in d}, key=lambda t: (-max(len(d.get(t, ())) for d in
                                                                                   per.values()), t))
        names = sorted(names[:SEEDS_TASKS_SHOWN])
        width = 0.8 / max(len(stoch), 1)
        for j, m in enumerate(stoch):
            vals = [per[m].get(t, np.empty(0)) for t in names]
            pos = [i for i, v in enumerate(vals) if len(v)]
            if not pos:
                continue
            off = -0.4 + width * (j + 0.5)
            bp = ax.boxplot([vals[i] for i in pos], positions=[i + off for i in pos], widths=width * 0.8,
                            whis=(0, 100), showfliers=False, patch_artist=True,
                            medianprops={"color": "black", "lw": 1.5})
            for patch in bp["boxes"]:
                patch.set_facecolor(colours[m])
                patch.set_alpha(0.55)
            rng = np.random.default_rng(0)
            for i in pos:
                if len(vals[i]) <= 400:
                    ax.plot(i + off + rng.uniform(-width * 0.3, width * 0.3, len(vals[i])), vals[i], "o", ms=2.5,
                            color=colours[m], alpha=0.7, mec="none")
            ax.plot([], [], "s", color=colours[m], alpha=0.55, label=m)
        ax.set_xticks(range(len(names)), names, rotation=30 if len(names) > 4 else 0, ha="right"
                      if len(names) > 4 else "center", fontsize=9)
        ax.set_xlim(-0.6, max(len(names), 1) - 0.4)
        ax.set_ylabel("total joint displacement Σ|Δθ| [rad]")
        ax.grid(axis="y", alpha=0.3)
        if stoch:
            ax.legend(fontsize=8, loc="best")
    fig.suptitle("Stochastic methods over seeds: total joint displacement per task (box: quartiles, "
                 "whiskers: min–max)", fontsize=12)
    _save(fig, path)


def _step_figure(data: ReportData, colours, path: Path) -> None:
    fig = _figure(11, 4.2)
    axes = _panels(fig, data.modes, sharey=True)
    for ax, mode in zip(axes, data.modes, strict=True):
        vals = [data.step_values.get((m, mode), np.empty(0)) * 1e3 for m in data.methods]
        vals = [v[v > 0] for v in vals]
        _boxes(ax, vals, [colours[m] for m in data.methods], data.methods, vert=True)
        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(_plain_formatter())
        ax.set_ylabel("median step time of a run [ms] (log scale)")
        ax.grid(axis="y", which="both", alpha=0.3)
    fig.suptitle("Time per reference step (one dot per run; box: quartiles, whiskers: 5–95 %)", fontsize=13)
    _save(fig, path)


def _map_figure(data: ReportData, colours, path: Path) -> None:
    _save(success_map(data, colours), path)


def success_map(data: ReportData, colours) -> Figure:
    """The task × group heat map of success rates, the tasks on which every run failed folded into one row
    (the page names them), at most the page's width so that no label is shown scaled down."""
    cols = data.groups
    failed = [t for t in data.tasks if t["ok"] == 0]
    fold = len(failed) >= 2
    rows = [(t["name"], t["cells"]) for t in data.tasks if not (fold and t["ok"] == 0)]
    if fold:
        runs: dict[tuple[str, str], int] = {}
        for t in failed:
            for g, (_, n) in t["cells"].items():
                runs[g] = runs.get(g, 0) + n
        rows.insert(0, (f"{len(failed)} tasks: every run failed (listed above)", {g: (0, n) for g, n in runs.items()}))
    n_rows = len(rows)
    annotate = n_rows <= _MAP_ANNOTATE
    per_row = 0.28 if annotate else 0.18  # [in]; an 8 pt label is 0.11 in tall
    fig = _figure(min(3 + 1.0 * len(cols), PAGE_PX / DPI), min(1.8 + per_row * n_rows, _MAP_MAX_HEIGHT))
    ax = fig.subplots()
    grid = np.full((n_rows, len(cols)), np.nan)
    for i, (_, cells) in enumerate(rows):
        for j, g in enumerate(cols):
            if g in cells:
                ok, n = cells[g]
                grid[i, j] = ok / n
    cmap = colormaps["RdYlGn"].with_extremes(bad="0.85")
    im = ax.imshow(np.ma.masked_invalid(grid), cmap=cmap, vmin=0, vmax=1, aspect="auto", interpolation="nearest")
    if annotate:
        for i, (_, cells) in enumerate(rows):
            for j, g in enumerate(cols):
                if g in cells:
                    ok, n = cells[g]
                    ax.text(j, i, f"{ok}/{n}", ha="center", va="center", fontsize=10 if n_rows <= 12 else 8,
                            color="white" if grid[i, j] < 0.2 or grid[i, j] > 0.85 else "black")
    if fold:
        ax.axhline(0.5, color="white", lw=3)
    ax.xaxis.tick_top()  # before styling: the labels on top are other Text objects than those below
    ax.set_xticks(range(len(cols)), [d for _, d in cols], fontsize=9)
    for lab, (m, _) in zip(ax.get_xticklabels(), cols, strict=True):
        lab.set_color(colours[m])
    # Each method's name once, over its adjacent columns (one per mode): twice as wide as one column.
    names = []
    for m, run in itertools.groupby(enumerate(cols), key=lambda jc: jc[1][0]):
        js = [j for j, _ in run]
        names.append((ax.annotate(m, xy=((js[0] + js[-1]) / 2, 1), xycoords=("data", "axes fraction"),
                                  xytext=(0, 19), textcoords="offset points", ha="center", va="bottom", fontsize=9,
                                  fontweight="bold", color=colours[m]), len(js)))
    # Past the height cap rows get thinner than a label: label every few rows rather than overprint.
    every = max(1, math.ceil(n_rows * _MAP_LABEL_IN / max(fig.get_figheight() - 1.8, 0.1)))
    ax.set_yticks(range(0, n_rows, every), [rows[i][0] for i in range(0, n_rows, every)], fontsize=8)
    ax.set_ylabel("task (hardest first)")
    # Below the map, not beside it: the columns keep the width for their labels.
    fig.colorbar(im, ax=ax, label="success rate", format=_percent_formatter(), location="bottom", shrink=0.5,
                 aspect=30, pad=0.01)
    fig.suptitle("Success per task and method (grey: not run)", fontsize=13)
    fig.draw_without_rendering()
    column = ax.get_window_extent().width / len(cols)
    if any(name.get_window_extent().width > 0.95 * span * column for name, span in names):
        # Too many columns for the names side by side: upright, on a figure taller by their length.
        longest = max(name.get_window_extent().width for name, _ in names) / DPI
        for name, _ in names:
            name.set_rotation(90)
        fig.set_figheight(fig.get_figheight() + longest)
    return fig


def _h2h_figure(data: ReportData, path: Path) -> None:
    fig = _figure(5.5 * len(data.modes), 1.6 + 0.75 * len(data.methods))
    axes = _panels(fig, data.modes)
    im = None
    for ax, mode in zip(axes, data.modes, strict=True):
        ms = data.methods
        grid = np.full((len(ms), len(ms)), np.nan)
        for i, a in enumerate(ms):
            for j, b in enumerate(ms):
                w, t, n = data.head_to_head[mode].get((a, b), (0, 0, 0))
                if a == b:
                    ax.text(j, i, "—", ha="center", va="center", fontsize=9, color="0.5")
                elif n:
                    grid[i, j] = w / n
                    ax.text(j, i, f"{w}/{n}", ha="center", va="center", fontsize=9,
                            color="white" if abs(grid[i, j] - 0.5) > 0.35 else "black")
        cmap = colormaps["PuOr"].with_extremes(bad="0.92")
        im = ax.imshow(np.ma.masked_invalid(grid), cmap=cmap, vmin=0, vmax=1)
        ax.set_xticks(range(len(ms)), ms, rotation=30, ha="right", fontsize=9)
        ax.set_yticks(range(len(ms)), ms, fontsize=9)
        ax.set_xlabel("… than this method (column)")
        ax.set_ylabel("this method (row) has the smaller total …")
    fig.colorbar(im, ax=list(axes), label="share of the tasks both solved", format=_percent_formatter(),
                 shrink=0.8)
    fig.suptitle("Head to head: on the tasks both solved, how often the row beats the column", fontsize=12)
    _save(fig, path)


def _tick(value: Any) -> str:
    """A swept value as a tick label: a tuple of one number for every joint (the GA's box on a spatial
    arm) as that number and the count, which a row of seven would not fit."""
    if isinstance(value, list | tuple) and len(value) > 1 and len(set(value)) == 1:
        return f"{value[0]:.4g} ×{len(value)}"
    return str(value)


def _sweep_figure(sweep: dict[str, Any], colour: str, path: Path) -> None:
    rows = sweep["rows"]
    modes = ordered(sorted({r["mode"] for r in rows}), MODE_ORDER)
    numeric = all(r["numeric"] for r in rows)
    cats = list(dict.fromkeys(_tick(r["value"]) for r in rows)) if not numeric else []
    fig = _figure(11, 3.8)
    axes = fig.subplots(1, 2)
    styles = {"ccp": ("-", "o"), "links": ("--", "s")}
    for mode in modes:
        sel = [r for r in rows if r["mode"] == mode]
        x = [r["value"] for r in sel] if numeric else [cats.index(_tick(r["value"])) for r in sel]
        ls, mk = styles.get(mode, (":", "^"))
        mk = mk if len(sel) <= 25 else None  # a dense sweep reads better as a line
        axes[0].plot(x, [r["rate"] for r in sel], ls=ls, marker=mk, color=colour, label=f"{mode} mode")
        tot = [np.nan if r["mean"] is None else r["mean"] for r in sel]
        axes[1].plot(x, tot, ls=ls, marker=mk, color=colour, label=f"{mode} mode")
    for ax in axes:
        ax.set_xlabel(f"{sweep['key']}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        if not numeric:
            long = max(map(len, cats)) > 10
            ax.set_xticks(range(len(cats)), cats, rotation=30 if long else 0, fontsize=7 if long else None,
                          ha="right" if long else "center")
        else:
            xs = np.array([r["value"] for r in rows], dtype=float)
            if xs.min() > 0 and xs.max() / xs.min() >= 50:
                ax.set_xscale("log")
                ax.xaxis.set_major_formatter(_plain_formatter())
    axes[0].set_ylim(-0.03, 1.03)
    axes[0].yaxis.set_major_formatter(_percent_formatter())
    axes[0].set_ylabel("success rate")
    axes[0].set_title("share of runs that succeeded", fontsize=10)
    axes[1].set_ylabel("mean Σ|Δθ| of successful runs [rad]")
    axes[1].set_title("total joint displacement", fontsize=10)
    fig.suptitle(f"{sweep['method']}: effect of {sweep['key']}", fontsize=13, color=colour)
    _save(fig, path)
