"""Sweep throughput: one fixed small sweep on 1 and 2 local workers and on a two-worker Dask cluster.

The sweep: 8 generated paper-like tasks (the standard suite's first family) × {gpm-rpf, ga} × both
modes × seeds 0-1 (48 cases; the task feasibility is left out, it is not a case). Each backend starts,
runs two warm-up cases, then the timed sweep into a fresh database, best of ``--repeat``. Prints cases
per second, the speed-ups against the goals, the median case's wall time (it grows when other processes
take the cores), how many cores the cases kept busy, and the driver's overhead per case (wall time less
the worker's busy time, per case, with one worker) against the median case's solve time. Asserts nothing.

``--tasks T`` sweeps other tasks instead (a suite file, a folder of models or one model, as sweep.py's
``--tasks``; ``suites/arms.toml`` for the seven-joint arms), with ``--methods`` (default gpm-rpf,ga).

    python scripts/bench_sweep.py [--tasks T] [--methods LIST] [--no-dask] [--repeat N]
"""

from __future__ import annotations

import argparse
import sqlite3
import statistics
import tempfile
import time
from pathlib import Path

import mjredund

mjredund.setup_process()  # before MuJoCo and numba load: they read MUJOCO_GL and NUMBA_CACHE_DIR then

from mjredund import suites, sweep  # noqa: E402
from mjredund.cli_support import run_main  # noqa: E402
from mjredund.solvers import get_method  # noqa: E402
from mjredund.table import text_table  # noqa: E402

SUITE = """
name = "bench"
seed = 2026
count = 8
contour_start_deg = {uniform = [-15, 35]}
link_length = {uniform = [0.10, 0.13]}
obstacle_radius = {uniform = [0.025, 0.035]}
obstacle_distance = {uniform = [0.55, 0.62]}
"""

# Dask's sampling profiler (every 10 ms) and GIL monitor (every 1 ms) share each worker's GIL with the cases.
DASK_QUIET = {"distributed.worker.profile.enabled": False, "distributed.admin.system-monitor.gil.enabled": False}


def timed(pool, tasks, cases, folder: Path, label: str, repeat: int) -> dict:
    """Warm the pool up, then run the sweep into a fresh database ``repeat`` times; the fastest run."""
    warm = [(f"warm{i}", sweep._job(c, next(t for t in tasks if t.task_id == c.task_id), False, 0.05))
            for i, c in enumerate(cases[:2])]
    list(pool.run(warm))
    best = None
    for i in range(repeat):
        db = folder / f"{label.replace(' ', '_')}-{i}.sqlite"
        t0 = time.perf_counter()
        sweep.run_sweep(db, tasks, cases, pool, progress=False, feasibility=False)
        elapsed = time.perf_counter() - t0
        if best is None or elapsed < best[0]:
            best = (elapsed, db)
    elapsed, db = best
    con = sqlite3.connect(db)
    walls = [r[0] for r in con.execute("SELECT wall_s FROM runs")]
    solves = [r[0] for r in con.execute("SELECT solve_time FROM runs WHERE solve_time IS NOT NULL")]
    status = dict(con.execute("SELECT status, count(*) FROM runs GROUP BY status"))
    con.close()
    return {"label": label, "elapsed": elapsed, "rate": len(cases) / elapsed, "busy": sum(walls),
            "median_wall": statistics.median(walls), "median_solve": statistics.median(solves), "status": status}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--no-dask", action="store_true", help="skip the Dask cluster")
    parser.add_argument("--repeat", type=int, default=3, help="runs per backend; the fastest counts (default: 3)")
    parser.add_argument("--tasks", metavar="T", help="sweep these tasks instead (as sweep.py's --tasks)")
    parser.add_argument("--methods", default="gpm-rpf,ga", metavar="LIST",
                        help="comma-separated (default: %(default)s)")
    args = parser.parse_args(argv)
    methods = [get_method(m).name for m in args.methods.split(",")]  # an unknown name: one line, exit 2

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "bench.toml").write_text(SUITE)
        tasks, _ = suites.load_tasks(args.tasks or folder / "bench.toml")
        cases = sweep.plan_cases(tasks, methods, ["ccp", "links"], [0, 1], {})
        results = []
        for workers in (1, 2):
            pool = sweep.LocalPool(workers)
            try:
                results.append(timed(pool, tasks, cases, folder, f"{workers} local", args.repeat))
            finally:
                pool.close()
        if not args.no_dask:
            import dask
            from distributed import LocalCluster

            with dask.config.set(DASK_QUIET), LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                                           host="127.0.0.1", dashboard_address=None) as cluster:
                pool = sweep.DaskPool(cluster.scheduler_address)
                try:
                    results.append(timed(pool, tasks, cases, folder, "dask 2 workers", args.repeat))
                finally:
                    pool.close()

    one = results[0]
    rows = [[r["label"], len(cases), round(r["elapsed"], 2), round(r["rate"], 2), round(r["rate"] / one["rate"], 2),
             round(r["median_wall"] * 1e3, 1), round(r["busy"] / r["elapsed"], 2),
             ", ".join(f"{k} {v}" for k, v in sorted(r["status"].items()))] for r in results]
    # "busy": the workers' summed case time over the wall time, how many cores the cases really had.
    print(text_table(["backend", "cases", "wall s", "cases/s", "× 1 local", "median case ms", "busy", "rows"], rows))
    two = results[1]
    overhead = (one["elapsed"] - one["busy"]) / len(cases)
    print(f"\n2 local workers: {two['rate'] / one['rate']:.2f}× one (goal ≥ 1.8)")
    if len(results) > 2:
        print(f"Dask 2 workers: {results[2]['rate'] / two['rate']:.2f}× the 2-worker local pool (goal ≥ 0.85)")
    print(f"driver overhead per case (1 worker): {overhead * 1e3:.2f} ms = "
          f"{overhead / one['median_solve']:.1%} of the median case's solve time "
          f"({one['median_solve'] * 1e3:.1f} ms; goal ≤ 5 %); median case wall {one['median_wall'] * 1e3:.1f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main("bench_sweep.py", main))
