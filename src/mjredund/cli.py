"""Solve the contour task with one method or all, simulate it in MuJoCo, verify, render.

Exit status: 0 when every method met its requirements, 1 when a method ran but broke one (the
message names the step and the requirement), 2 for bad input.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from mjredund.errors import MjRedundError, ParameterError
from mjredund.model import DEFAULT_MODEL, load_arm
from mjredund.solvers import METHODS, get_method
from mjredund.table import text_table
from mjredund.task import CLEARANCE_MODES, Problem

DEFAULT_OUT = Path("videos")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, not the usage block
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    from mjredund.simulate import DEFAULT_STEP_TIME

    p = _Parser(prog="run.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--method", required=True, metavar="M",
                   help=f"one of {', '.join(METHODS)}, or all")
    p.add_argument("--model", default=str(DEFAULT_MODEL), help="MJCF model (default: %(default)s)")
    p.add_argument("--clearance", choices=CLEARANCE_MODES, default="ccp",
                   help="ccp: the paper's control points; links: the whole link geometry (default: ccp)")
    p.add_argument("--seed", type=int, default=0, help="seed of the GA's random generator (default: 0)")
    p.add_argument("--no-sim", action="store_true", help="solve only; skip the MuJoCo rollout")
    p.add_argument("--step-time", type=float, default=DEFAULT_STEP_TIME,
                   help="simulated seconds per reference step (default: %(default)s)")
    p.add_argument("--render", action="store_true", help="write videos and figures of the executed motion")
    p.add_argument("--out", default=str(DEFAULT_OUT), help="folder for videos and figures (default: videos/)")
    p.add_argument("--json", metavar="PATH", help="write the result record(s) as JSON")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="override a parameter of the method (repeatable), e.g. psi_max=0.2 or iteration=newton; "
                        "the names are the fields of the method's params dataclass")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return _run(args)
    except MjRedundError as exc:
        print(f"run.py: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("run.py: interrupted", file=sys.stderr)
        return 130


def _progress(args: argparse.Namespace, text: str) -> None:
    if not args.quiet:
        print(text, file=sys.stderr, flush=True)


def _run(args: argparse.Namespace) -> int:
    methods = list(METHODS) if args.method == "all" else [args.method]
    for m in methods:
        get_method(m)
    if not np.isfinite(args.step_time) or args.step_time <= 0:
        raise ParameterError(f"--step-time must be a positive number of seconds, it is {args.step_time:g}")
    overrides = _parse_params(args.param)
    if overrides and len(methods) > 1:
        raise ParameterError("--param applies to one method; name it with --method")
    params = get_method(methods[0]).parse_params(overrides) if overrides else None
    if args.render and args.no_sim:
        raise ParameterError("--render shows the simulated motion; drop --no-sim")
    if args.seed < 0:
        raise ParameterError(f"--seed must be a whole number ≥ 0, it is {args.seed}")
    if args.render:
        from mjredund import render

        render.check_gl()
    _check_outputs(args)
    arm = load_arm(args.model)
    if not args.no_sim:
        from mjredund.simulate import check_step_time

        check_step_time(args.step_time, arm.model.opt.timestep)
    problem = Problem(arm, args.clearance)
    if args.method == "all":
        from mjredund.selfmotion import check_one_redundancy

        try:
            check_one_redundancy(arm)
        except MjRedundError as exc:  # the four strategies still apply; only the optimum cannot be scored
            methods.remove("optimal")
            _progress(args, f"optimal: skipped: {exc}")

    records, rollouts = [], {}
    for m in methods:
        rec, ro = _solve_one(args, problem, m, params)
        records.append(rec)
        if ro is not None:
            rollouts[m] = ro
    _print_summary(records)
    if args.json:
        from mjredund.files import write_json

        path = write_json(args.json, records if args.method == "all" else records[0])
        print(f"wrote {path}")
    if args.render:
        _render(args, arm, problem, records, rollouts)
    failed = [r for r in records if not r["success"]]
    for r in failed:
        print(f"{r['method']}: FAILED: {r['message']}", file=sys.stderr)
    return 1 if failed else 0


def _check_outputs(args: argparse.Namespace) -> None:
    """Refuse, before any work, output places that cannot be written."""
    if args.json:
        target = Path(args.json)
        if target.is_dir():
            raise ParameterError(f"--json must name a file, '{args.json}' is a folder")
        _check_folder(target.parent, "--json")
    if args.render:
        _check_folder(Path(args.out), "--out")


def _check_folder(folder: Path, option: str) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ParameterError(f"{option}: cannot create folder '{folder}': {exc.strerror}") from None
    if not os.access(folder, os.W_OK):
        raise ParameterError(f"{option}: folder '{folder}' is not writable")


def _parse_params(items: list[str]) -> dict[str, str]:
    """``NAME=VALUE`` pairs as text; each VALUE is typed by its field (see mjredund.params.parse_text)."""
    out: dict[str, str] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name.strip():
            raise ParameterError(f"--param takes NAME=VALUE, not '{item}'")
        out[name.strip()] = text
    return out


def _solve_one(args: argparse.Namespace, problem: Problem, method: str, params=None) -> tuple[dict[str, Any], Any]:
    from mjredund.results import run_method

    verb = "solving and simulating" if not args.no_sim else "solving"
    _progress(args, f"{method}: {verb} {problem.steps} steps ({problem.clearance} mode)…")
    t0 = time.perf_counter()
    record, rollout = run_method(problem, method, params, seed=args.seed, simulate=not args.no_sim,
                                 step_time=args.step_time)
    _progress(args, f"{method}: done in {time.perf_counter() - t0:.2f} s: {record['message']}")
    return record, rollout


def _optimum(records: list[dict[str, Any]]) -> float | None:
    """The optimal method's total joint displacement, when it ran and succeeded."""
    return next((r["total_joint_displacement"] for r in records if r["method"] == "optimal" and r["success"]),
                None)


def _print_summary(records: list[dict[str, Any]]) -> None:
    optimum = _optimum(records)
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
        if optimum:
            row.insert(2, round(r["total_joint_displacement"] / optimum, 3))
        if sim:
            s = r.get("sim")
            row += ([round(s["max_position_error"] * 1e3, 3), round(np.degrees(s["max_orientation_error"]), 3),
                     round(s["min_link_clearance"] * 1e3, 2), s["contacts"], round(s["realtime_factor"], 1)]
                    if s else [None] * 5)
        row.append(bool(r["success"]))
        rows.append(row)
    print(text_table(headers, rows))


def _render(args, arm, problem: Problem, records, rollouts) -> None:
    from mjredund import figures, render

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    optimum = _optimum(records)
    captions = {}
    for r in records:
        m = r["method"]
        if m not in rollouts:
            continue
        label = f"{m} ({problem.clearance})"
        gap = f" (×{r['total_joint_displacement'] / optimum:.2f})" if optimum else ""
        captions[m] = (f"{m}: Σ|Δθ| {r['total_joint_displacement']:.2f} rad{gap}, "
                       f"min link {r['sim']['min_link_clearance'] * 1e3:.1f} mm, "
                       f"{'ok' if r['success'] else 'FAILED'}")
        _progress(args, f"{m}: rendering video…")
        video = render.render_rollout(arm, rollouts[m], out / f"{m}.mp4", label=label)
        print(f"wrote {video}")
        fig = figures.plot_arm_sequence(arm, np.asarray(r["joint_references"]), out / f"{m}.png", title=label)
        print(f"wrote {fig}")
    if len(rollouts) > 1:
        _progress(args, "rendering the side-by-side comparison…")
        print(f"wrote {render.render_comparison(arm, rollouts, out / 'compare.mp4', captions=captions)}")
        q_by = {r["method"]: np.asarray(r["joint_references"]) for r in records if r["method"] in rollouts}
        fig = figures.plot_comparison(arm, q_by, out / "compare.png", clearance_mode=problem.clearance)
        print(f"wrote {fig}")


if __name__ == "__main__":
    sys.exit(main())
