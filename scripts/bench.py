#!/usr/bin/env python
"""Benchmark table on one core: per-step solve time of every method, full-circle time of ga and optimal,
batch-FK throughput, rollout realtime factor and render frame rate, and the spatial core's kernels (FK +
Jacobian of the seven-joint test chain, six capsules against three obstacles, timed by the functions of
scripts/bench_spatial.py and bench_obstacle_kernels.py), measured side by side in one run.

Every step time is also given as a multiple of one MuJoCo call (``mj_kinematics`` + ``mj_comPos`` +
``mj_jacSite`` on the same model, timed in the same run), a unit that travels between machines. Prints
the figures against the goals and asserts nothing; `--json PATH` writes them.

`--against REV` also times REV's code on this machine in the same run: REV is checked out into a temporary
git worktree (removed afterwards) and its own scripts/bench.py runs on its own sources (``PYTHONPATH`` its
src/, this Python), one clearance mode at a time, each just before the current tree's run of that mode; a
table then gives per method and mode the step medians of both and their ratio, against the goal of being at
least as fast as REV.

    python scripts/bench.py [--clearance MODE] [--repeats N] [--seed N] [--no-render] [--against REV]
"""

import os

# One core, one thread: the goals are per core, and BLAS threads only add noise to 4×4 algebra.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import mjredund  # noqa: E402

mjredund.setup_process()  # before MuJoCo and numba load: they read MUJOCO_GL and NUMBA_CACHE_DIR then

import numpy as np  # noqa: E402

from mjredund import arms, simulate  # noqa: E402
from mjredund.clearance import pose_form  # noqa: E402
from mjredund.cli_support import check_output_file, one_line, run_main  # noqa: E402
from mjredund.errors import MjRedundError, ParameterError  # noqa: E402
from mjredund.files import write_json  # noqa: E402
from mjredund.model import DEFAULT_MODEL, Arm  # noqa: E402
from mjredund.solvers import METHODS, get_solver  # noqa: E402
from mjredund.solvers.ejm import EjmParams  # noqa: E402
from mjredund.table import markdown_table, text_table, write_readme_block  # noqa: E402
from mjredund.task import CLEARANCE_MODES  # noqa: E402
from mjredund.verify import verify_rollout  # noqa: E402

# The goals on these machines [s], per step (median) and per full circle, on the planar arm's task; and the
# rollout + verification's realtime factor.
STEP_GOAL = {"gpm-mxdc": 10e-6, "gpm-rpf": 10e-6, "ejm": 20e-6, "ejm/newton": 40e-6, "ga": 1e-3}
CIRCLE_GOAL = {"ga": 0.5, "optimal": 0.3}
REALTIME_GOAL = 50
# On a spatial arm's task (the Panda's flagship task): per step, per path, and the factor by which GPM and the
# EJM must beat each peer's step (mink's and pink's, timed in the same run; medians against medians).
SPATIAL_STEP_GOAL = {"gpm-mxdc": 15e-6, "gpm-rpf": 15e-6, "ejm": 40e-6, "ga": 2e-3}
SPATIAL_CIRCLE_GOAL = {"optimal": 10.0}
SPATIAL_REALTIME_GOAL = 20
PEERS = ("mink", "pink")
PEER_FACTOR = 5  # GPM and the EJM at least this many times faster a step than each peer
PEER_BEATERS = ("gpm-mxdc", "gpm-rpf", "ejm")


def best_of(fn, repeats: int) -> float:
    """Shortest wall time of ``repeats`` calls [s]: the least disturbed by the rest of the machine."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def mj_call_time(arm, calls: int = 2000, repeats: int = 7) -> float:
    """One ``mj_kinematics`` + ``mj_comPos`` + ``mj_jacSite`` (the tool site) call on the arm's model [s],
    the best of ``repeats`` batches of ``calls``."""
    import mujoco  # after setup_process, which chooses MuJoCo's GL backend before MuJoCo starts

    model, data = arm.model, arm.make_data()
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    site = arm.ee_site_id

    def batch():
        for _ in range(calls):
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            mujoco.mj_jacSite(model, data, jacp, jacr, site)

    return best_of(batch, repeats) / calls


# Variants worth timing beside the defaults: (label, method, params).
VARIANTS = [("ejm/newton", "ejm", EjmParams(iteration="newton"))]


def bench_methods(problem, repeats: int, seed: int) -> tuple[dict, dict]:
    """Per method that applies to the task: median and p95 step time over all repeats, and the fastest full
    circle (the whole path of a spatial task)."""
    out, paths = {}, {}
    for m, method, params in [(m, m, None) for m in METHODS] + VARIANTS:
        if arms.why_not(method, problem) is not None:
            continue
        solver = get_solver(method)
        steps, circles = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            result = solver(problem, params, np.random.default_rng(seed))
            circles.append(time.perf_counter() - t0)
            steps.extend(result.step_times)
        out[m] = {"step_median_s": float(np.median(steps)), "step_p95_s": float(np.percentile(steps, 95)),
                  "circle_s": float(min(circles)), "success": bool(result.success)}
        paths[m] = result.q
        print(f"  {m}: {out[m]['step_median_s'] * 1e6:.0f} µs per step, circle {out[m]['circle_s']:.3f} s",
              file=sys.stderr, flush=True)
    return out, paths


# The kernel figures, timed as bench_spatial.py and bench_obstacle_kernels.py time them, against their goals.
KERNEL_LOOPS = 10  # timed loops per kernel figure, the median taken (those scripts take 30 by default)
KERNEL_CALLS = 20_000  # kernel calls per loop, as in those scripts


def kernel_figures() -> tuple[list[list], dict]:
    """Rows for the figures table, and their values for --json: FK + Jacobian of the seven-joint test chain
    and its ratio to one MuJoCo ``mj_kinematics`` + ``mj_comPos`` + ``mj_jacSite`` call on the same chain,
    and six capsules against three obstacles with normals, each scene of bench_obstacle_kernels.py, timed
    by those scripts' own functions (fewer loops). No rows where those scripts cannot be imported."""
    scripts = str(Path(__file__).resolve().parent)
    if scripts not in sys.path:  # run as a script it is; bench_obstacle_kernels imports bench_spatial from it
        sys.path.insert(0, scripts)
    try:
        import bench_obstacle_kernels as bok
        import bench_spatial as bsp
    except ImportError as exc:
        print(f"kernel figures skipped: {one_line(exc)}", file=sys.stderr)
        return [], {}
    print("timing the spatial kernels…", file=sys.stderr, flush=True)
    lib = bsp._mujoco_library()
    seven = bsp.bench_chain(bsp.SEVEN, KERNEL_CALLS, KERNEL_LOOPS, None if lib is None else bsp._mujoco_loop(lib))
    unit = "mujoco_c" if "mujoco_c" in seven else "mujoco_python"  # as bench_spatial.py: MuJoCo from C where it can
    ratio = seven["kernel"] / seven[unit]
    rows = [[f"FK + Jacobian, {seven['n']}-joint chain [ns]", round(seven["kernel"] * 1e9),
             round(bsp.KERNEL_GOAL * 1e9), seven["kernel"] <= bsp.KERNEL_GOAL],
            [f"  … over mj_kinematics + mj_comPos + mj_jacSite ({'C' if unit == 'mujoco_c' else 'Python'}) [×]",
             round(ratio, 2), bsp.RATIO_GOAL, ratio <= bsp.RATIO_GOAL]]
    values = {"seven_fk_jacobian_s": seven["kernel"], "seven_mujoco_call_s": seven[unit],
              "seven_ratio_to_mujoco": ratio, "capsules_6x3_s": {}}
    segments = bok.placements(256)
    for name, names in bok.SCENES.items():
        scene = bok.bench_scene(names, segments, KERNEL_CALLS, KERNEL_LOOPS, None)
        rows.append([f"6 capsules × 3 obstacles with normals ({name}) [ns]", round(scene["kernel"] * 1e9),
                     round(bok.GOAL * 1e9), scene["kernel"] <= bok.GOAL])
        values["capsules_6x3_s"][name] = scene["kernel"]
    return rows, values


def peer_rows(by_mode: dict) -> list[list]:
    """Per mode, how many times faster a step GPM and the EJM are than each peer's (medians of the same run),
    against PEER_FACTOR; no row where either was not timed."""
    rows = []
    for mode, methods in by_mode.items():
        for m in PEER_BEATERS:
            for peer in PEERS:
                if m in methods and peer in methods:
                    ratio = methods[peer]["step_median_s"] / methods[m]["step_median_s"]
                    rows.append([f"{m} step over {peer}'s ({mode}) [× faster]", round(ratio, 1), PEER_FACTOR,
                                 ratio >= PEER_FACTOR])
    return rows


def _git(repo: Path, *args: str) -> subprocess.CompletedProcess:
    try:
        return subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True)
    except FileNotFoundError:
        raise ParameterError("--against needs git, which is not on PATH") from None


@contextlib.contextmanager
def revision_tree(rev: str):
    """``rev`` checked out, detached, into a git worktree in a new temporary folder: yields (worktree, commit).
    The worktree and the folder are removed afterwards, also on an error or an interruption."""
    repo = Path(__file__).resolve().parents[1]
    found = None if rev.startswith("-") else _git(repo, "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}")
    if found is None or found.returncode != 0:
        raise ParameterError(f"--against: unknown revision {rev!r} (no commit of the repository at {repo})")
    sha = found.stdout.strip()
    if _git(repo, "cat-file", "-e", f"{sha}:scripts/bench.py").returncode != 0:
        raise ParameterError(f"--against: revision {rev!r} ({sha[:7]}) has no scripts/bench.py")
    folder = Path(tempfile.mkdtemp(prefix="mjredund-against-"))
    tree = folder / f"bench-{sha[:12]}"
    try:
        added = _git(repo, "worktree", "add", "--detach", "--quiet", str(tree), sha)
        if added.returncode != 0:
            raise MjRedundError(f"--against: git worktree add {rev} failed: {one_line(added.stderr)}")
        yield tree, sha
    finally:
        removed = _git(repo, "worktree", "remove", "--force", str(tree))
        shutil.rmtree(folder, ignore_errors=True)
        if removed.returncode != 0 and str(tree) in _git(repo, "worktree", "list", "--porcelain").stdout:
            _git(repo, "worktree", "prune")  # its folder is gone: git forgets it


def revision_env(tree: Path) -> dict[str, str]:
    """The environment of a run on ``tree``'s sources: its src/ first on the path, numba's cache beside it (not
    this tree's folder, which ``setup_process`` put in the environment). Checks that mjredund loads from it."""
    env = {**os.environ, "PYTHONPATH": str(tree / "src"), "NUMBA_CACHE_DIR": str(tree.parent / "numba-cache")}
    origin = subprocess.run([sys.executable, "-c", "import importlib.util as u; print(u.find_spec('mjredund').origin)"],
                            env=env, cwd=tree, capture_output=True, text=True).stdout.strip()
    if not origin or not Path(origin).resolve().is_relative_to(tree.resolve()):
        raise MjRedundError(f"--against: mjredund would load from {origin or 'nowhere'}, not from {tree}/src")
    return env


def run_revision(tree: Path, env: dict[str, str], label: str, args, mode: str) -> dict:
    """The --json of the revision's own scripts/bench.py, run on its sources for one clearance mode, its progress
    lines passed on with ``label``."""
    out = tree.parent / f"{mode}.json"
    cmd = [sys.executable, str(tree / "scripts" / "bench.py"), "--json", str(out), "--no-render", "--clearance", mode,
           "--repeats", str(args.repeats), "--seed", str(args.seed)]
    if Path(args.model).resolve() != DEFAULT_MODEL.resolve():  # the revision's own task model by default
        cmd += ["--model", str(Path(args.model).resolve())]
    print(f"solving every method {args.repeats}× ({mode} mode) with {label}'s code…", file=sys.stderr, flush=True)
    last = ""
    # A session of its own: a Ctrl-C is this process's to report; the child is killed without a line.
    with subprocess.Popen(cmd, cwd=tree, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                          start_new_session=True) as proc:
        try:
            for line in proc.stderr:
                if line.strip():
                    last = line.strip()
                    print(f"  [{label}] {line.rstrip()}", file=sys.stderr, flush=True)
            proc.wait()
        except BaseException:
            proc.kill()
            raise
    if proc.returncode != 0 or not out.is_file():
        raise MjRedundError(f"--against: {label}'s scripts/bench.py failed (exit {proc.returncode}): {last}")
    return json.loads(out.read_text())


def step_medians(data: dict, mode: str) -> dict[str, float]:
    """Median step time [s] per method of one mode from a bench.py --json: ``methods_by_mode[mode]``, or, from a
    bench.py of one mode at a time, ``methods``."""
    methods = data.get("methods_by_mode", {}).get(mode) or data.get("methods", {})
    return {m: f["step_median_s"] for m, f in methods.items() if "step_median_s" in f}


def against_rows(old: dict[str, dict[str, float]], by_mode: dict) -> list[list]:
    """Per mode and method (the current ones, then any only the old revision had): old and new step median
    [µs], their ratio and whether the new is at least as fast."""
    rows = []
    for mode, methods in by_mode.items():
        for m in [*methods, *(m for m in old[mode] if m not in methods)]:
            o, n = old[mode].get(m), methods.get(m, {}).get("step_median_s")
            ratio = None if o is None or n is None else n / o
            rows.append([m, mode, None if o is None else round(o * 1e6, 1), None if n is None else round(n * 1e6, 1),
                         None if ratio is None else round(ratio, 2),
                         None if ratio is None else "met" if ratio <= 1 else "not met"])
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default=str(DEFAULT_MODEL))
    p.add_argument("--clearance", choices=(*CLEARANCE_MODES, "both"), default="both",
                   help="clearance mode(s) to time the methods in (default: both)")
    p.add_argument("--repeats", type=int, default=3, help="full circles per method (default: 3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-render", action="store_true", help="skip the render frame rate")
    p.add_argument("--json", metavar="PATH")
    p.add_argument("--readme", action="store_true", help="also write the tables into README.md")
    p.add_argument("--against", metavar="REV",
                   help="also time the methods with the code of git revision REV (its own scripts/bench.py, in a "
                        "temporary worktree) and compare the step medians")
    args = p.parse_args(argv)
    if not 1 <= args.repeats <= 100:
        raise ParameterError(f"--repeats must be a whole number in [1, 100], it is {args.repeats}")
    if args.json is not None:
        check_output_file(args.json, "--json")
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    arm = arms.load_any(args.model)
    spatial = not isinstance(arm, Arm)
    step_goals, circle_goals = (SPATIAL_STEP_GOAL, SPATIAL_CIRCLE_GOAL) if spatial else (STEP_GOAL, CIRCLE_GOAL)
    realtime_goal = SPATIAL_REALTIME_GOAL if spatial else REALTIME_GOAL
    modes = CLEARANCE_MODES if args.clearance == "both" else (args.clearance,)
    by_mode, paths = {}, {}
    old, old_mj_calls = {}, []
    with contextlib.ExitStack() as stack:
        if args.against is not None:
            tree, sha = stack.enter_context(revision_tree(args.against))
            label = sha[:7] if sha.startswith(args.against.lower()) else f"{args.against} ({sha[:7]})"
            env = revision_env(tree)
        for mode in modes:  # the old revision's run of a mode just before the current tree's
            if args.against is not None:
                data = run_revision(tree, env, label, args, mode)
                old[mode] = step_medians(data, mode)
                if data.get("mj_call_s"):
                    old_mj_calls.append(data["mj_call_s"])
            print(f"solving every method {args.repeats}× ({mode} mode)…", file=sys.stderr, flush=True)
            by_mode[mode], paths[mode] = bench_methods(arms.problem_for(arm, mode), args.repeats, args.seed)
    mj_call = mj_call_time(arm)
    for methods in by_mode.values():
        for f in methods.values():
            f["step_median_mj_calls"] = f["step_median_s"] / mj_call
    q = np.random.default_rng(0).uniform(-np.pi, np.pi, (10_000, arm.n))
    form = pose_form(arm)
    fk = best_of(lambda: form.at(arm, q), 50)

    mode = modes[0]
    # The GA's path, or on a task where it stops early the first whole one: a rollout of the full task.
    whole = [m for m in ("ga", *by_mode[mode]) if m in by_mode[mode] and by_mode[mode][m]["success"]]
    path = paths[mode][whole[0] if whole else "ga"]
    references = arms.task_poses(arms.problem_for(arm, mode))[:len(path)]
    rollouts = []
    for _ in range(args.repeats):
        ro = simulate.rollout(arm, path)
        rollouts.append((verify_rollout(arm, ro, mode, references).realtime_factor, ro))
    rtf, ro = max(rollouts, key=lambda r: r[0])
    fps = None
    if not args.no_render:
        from mjredund import render

        try:
            fps = render.frame_rate(arm, ro)
        except MjRedundError as exc:
            print(f"render frame rate skipped: {exc}", file=sys.stderr)

    rows = []
    for mode, methods in by_mode.items():
        for m, f in methods.items():
            goal_step = step_goals.get(m)
            goal_circle = circle_goals.get(m)
            rows.append([m, mode, round(f["step_median_s"] * 1e6, 1), round(f["step_median_mj_calls"], 1),
                         round(f["step_p95_s"] * 1e6, 1), round(goal_step * 1e6) if goal_step else None,
                         round(f["circle_s"], 3), goal_circle, f["success"],
                         None if goal_step is None and goal_circle is None else
                         (goal_step is None or f["step_median_s"] <= goal_step)
                         and (goal_circle is None or f["circle_s"] <= goal_circle)])
    method_headers = ["method", "mode", "step median µs", "× mj call", "step p95 µs", "goal µs", "circle s",
                      "goal s", "whole circle", "meets"]
    figure_headers = ["figure", "value", "goal", "meets"]
    kernel_rows, kernels = kernel_figures()
    figures = [
        ["batch FK, 10 000 configurations [ms]", round(fk * 1e3, 3), None if spatial else 2,
         None if spatial else fk <= 2e-3],
        [f"rollout + verification ({whole[0] if whole else 'ga'}'s path) [× realtime]", round(rtf, 1),
         realtime_goal, rtf >= realtime_goal],
        ["render, 640×480 complete frames [fps]", None if fps is None else round(fps, 1), 60,
         None if fps is None else fps >= 60],
        *kernel_rows,
        *(peer_rows(by_mode) if spatial else []),
    ]
    print(f"one mj_kinematics + mj_comPos + mj_jacSite call: {mj_call * 1e6:.2f} µs")
    print(text_table(method_headers, rows))
    print()
    print(text_table(figure_headers, figures))
    if kernel_rows:
        print(f"(kernels: median of {KERNEL_LOOPS} loops of {KERNEL_CALLS} calls; MuJoCo's call on the same "
              f"seven-joint chain, as scripts/bench_spatial.py times it)")
    if args.against is not None:
        against_headers = ["method", "mode", "old step median µs", "new step median µs", "new/old",
                           f"at least as fast as {args.against} (≤ 1)"]
        compared = against_rows(old, by_mode)
        print()
        print(f"old: {label} = {sha}, its own scripts/bench.py in a temporary git worktree; new: this tree "
              f"({Path(__file__).resolve().parents[1]}, uncommitted changes included). Order: per mode, the "
              f"old run, then the new; {args.repeats} circle(s) per method each, on one core.")
        if old_mj_calls:
            print(f"one MuJoCo call (mj_kinematics + mj_comPos + mj_jacSite) in the old run(s): "
                  f"{', '.join(f'{t * 1e6:.2f}' for t in old_mj_calls)} µs; in the new: {mj_call * 1e6:.2f} µs")
        print(text_table(against_headers, compared))
        print(f"goal: at least as fast as {label} (new/old ≤ 1): met in "
              f"{sum(r[-1] == 'met' for r in compared)} of {sum(r[-1] is not None for r in compared)} rows")
    if args.readme:
        body = (f"{markdown_table(method_headers, rows)}\n\n{markdown_table(figure_headers, figures)}\n\n"
                f"(One core, median step over {args.repeats} circles per method and mode, circle time the "
                f"fastest; one MuJoCo kinematics + Jacobian call took {mj_call * 1e6:.2f} µs in the same run. "
                f"'whole circle': the method completed the task (a method that stops early is timed over the "
                f"steps it made). `python scripts/bench.py --readme` rewrites this.)")
        write_readme_block(Path(__file__).resolve().parents[1] / "README.md",
                           f"bench-{arm.name}" if spatial else "bench", body)
    if args.json:
        write_json(args.json, {"methods": by_mode[modes[0]], "methods_by_mode": by_mode, "mj_call_s": mj_call,
                               "fk_batch_10000_s": fk, "rollout_realtime_factor": rtf, "render_fps": fps,
                               "clearance_mode": args.clearance, "repeats": args.repeats, "kernels": kernels,
                               **({} if args.against is None else {"against": {
                                   "rev": args.against, "commit": sha, "order": "per mode, old then new",
                                   "mj_call_s": old_mj_calls, "step_median_s_by_mode": old}})})
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(run_main("bench.py", main))
