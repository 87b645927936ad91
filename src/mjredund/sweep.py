"""Sweeps: tasks × methods × modes × seeds × parameters, run on local processes or a Dask cluster.

The driver is the one writer of the results database (:mod:`mjredund.resultsdb`): one transaction per
finished run, keyed by a hash of what defines the case, so a rerun skips what is done and nothing is
written twice. Workers only compute: :func:`execute` turns a job (a plain dict) into a row (a plain dict),
the same function in-process, in a spawned local worker and on a Dask worker, so the figures are the same
bit for bit wherever a case runs. A case that raises, crashes its worker or outlives ``case_timeout``
becomes a row with status ``error`` or ``timeout``.
"""

from __future__ import annotations

import atexit
import collections
import hashlib
import importlib
import json
import multiprocessing as mp
import multiprocessing.connection
import shutil
import signal
import socket
import tempfile
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from mjredund import resultsdb
from mjredund.errors import MjRedundError
from mjredund.task import CLEARANCE_MODES

try:
    VERSION = metadata.version("mjredund")
except metadata.PackageNotFoundError:  # run from a source tree that was never installed
    VERSION = "0.0.0"

_ARM_CACHE_SIZE = 64  # compiled models a worker keeps, by task_id
_START_FAILURES = 3  # consecutive worker processes dying before they are ready: give up
_CLOSE_WAIT = 2.0  # [s] for a worker to exit when asked, before it is killed


# ------------------------------------------------------------------------------------------------ cases

@dataclass(frozen=True)
class Case:
    """One run: a task, a method with parameter overrides, a clearance mode and (stochastic) a seed."""

    task_id: str
    method: str
    mode: str
    seed: int | None  # None for deterministic methods
    params: str  # canonical JSON object of the overrides

    @property
    def run_key(self) -> str:
        text = json.dumps([self.task_id, self.method, self.mode, self.seed, json.loads(self.params), VERSION],
                          sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def canonical_params(overrides: dict[str, Any]) -> str:
    """Overrides as JSON with sorted keys: one text for one set of overrides (tuples become lists)."""
    return json.dumps(overrides, sort_keys=True, separators=(",", ":"))


def is_stochastic(method: str) -> bool:
    """Whether the method draws from its random generator (then each seed is its own case)."""
    from mjredund.solvers import get_method

    return get_method(method).stochastic


def plan_cases(tasks: Sequence, methods: Sequence[str], modes: Sequence[str], seeds: Sequence[int],
               grids: dict[str, list[dict[str, Any]]]) -> list[Case]:
    """The product of the sweep, tasks outermost; a method that needs four joints (the optimum) is left
    out on other arms, and a deterministic method runs once per task, mode and parameter set."""
    size = sum(len(modes) * (len(seeds) if is_stochastic(m) else 1) * len(grids.get(m, [{}]))
               for t in tasks for m in methods if m != "optimal" or t.n_joints == 4)
    if size > MAX_CASES:
        raise MjRedundError(f"the sweep has {size} cases, above the {MAX_CASES} one sweep may run; split it")
    cases = []
    for task in tasks:
        for method in methods:
            if method == "optimal" and task.n_joints != 4:
                continue
            for mode in modes:
                for seed in (seeds if is_stochastic(method) else [None]):
                    for overrides in grids.get(method, [{}]):
                        cases.append(Case(task.task_id, method, mode, seed, canonical_params(overrides)))
    return cases


# ------------------------------------------------------------------------------------------ worker side

_ARMS: collections.OrderedDict = collections.OrderedDict()


_TASK_DIR: list[Path] = []  # this process's folder of task model files, made when first needed


def _task_file(task_id: str, name: str, model: str) -> Path:
    """The task's MJCF text as a file of this worker process (a method may read the model file, as mink
    does to build its planning copy): ``<tmp>/<task_id>/<name>.xml``, so the arm keeps the task's name."""
    if not _TASK_DIR:
        _TASK_DIR.append(Path(tempfile.mkdtemp(prefix="mjredund-tasks-")))
        atexit.register(shutil.rmtree, _TASK_DIR[0], True)
    path = _TASK_DIR[0] / task_id / f"{name}.xml"
    if not path.is_file():
        path.parent.mkdir(exist_ok=True)
        path.write_text(model)
    return path


def _arm(task_id: str, name: str, model: str):
    """The task's compiled model, loaded once per worker process."""
    from mjredund.model import load_arm

    arm = _ARMS.get(task_id)
    if arm is None:
        arm = _ARMS[task_id] = load_arm(_task_file(task_id, name, model))
        while len(_ARMS) > _ARM_CACHE_SIZE:
            _ARMS.popitem(last=False)
    else:
        _ARMS.move_to_end(task_id)
    return arm


def import_plugins(modules: Iterable[str]) -> None:
    """Import modules that register extra methods in ``mjredund.solvers.METHODS``."""
    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError as exc:
            raise MjRedundError(f"--plugin: cannot import module '{name}': {exc}") from None


def _problem(arm, mode: str):
    from mjredund.task import Problem

    return Problem(arm, mode)


def _params(method: str, overrides: dict[str, Any]):
    """The method's parameters from overrides read back from JSON (which has lists for tuples)."""
    from mjredund.solvers import make_params

    if not overrides:
        return None
    return make_params(method, {k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items()})


def feasibility_of(arm, modes: Sequence[str] = CLEARANCE_MODES) -> dict[str, tuple[bool, float | None]]:
    """Per clearance mode: whether a path meets the mode's requirement, and the least Σ|Δθ| [rad] of one
    (the optimal method, its figures recomputed like any method's). Four-joint arms only."""
    from mjredund.results import run_method

    out = {}
    for mode in modes:
        record, _ = run_method(_problem(arm, mode), "optimal")
        ok = bool(record["success"])
        out[mode] = (ok, record["total_joint_displacement"] if ok else None)
    return out


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def figures_of(record: dict[str, Any]) -> dict[str, Any]:
    """The database columns of a result record (``resultsdb.RUN_FIGURES``, ``SIM_COLUMNS``)."""
    row = {k: record[k] for k, _ in resultsdb.RUN_FIGURES}
    row.update({
        "success": int(bool(record["success"])),
        "joint_references": json.dumps(record["joint_references"]),
    })
    sim = record.get("sim")
    if sim is not None:
        for key in ("max_position_error", "max_orientation_error", "min_link_clearance", "min_tool_clearance",
                    "contacts", "realtime_factor", "ok", "message"):
            value = sim[key]
            row[f"sim_{key}"] = int(value) if isinstance(value, bool) else value
    return row


def execute(job: dict[str, Any]) -> dict[str, Any]:
    """Run one job where it lands: ``kind`` "case" gives a runs row, "feasibility" a tasks update.
    An exception becomes status ``error`` with its text; nothing escapes."""
    started, t0 = _now(), time.perf_counter()
    try:
        import_plugins(job.get("plugins", ()))
        arm = _arm(job["task_id"], job["name"], job["model"])
        if job["kind"] == "feasibility":
            out = {"status": "ok", "feasibility": feasibility_of(arm, [job["mode"]])}
        else:
            from mjredund.results import run_method

            seed = 0 if job["seed"] is None else job["seed"]
            record, _ = run_method(_problem(arm, job["mode"]), job["method"], _params(job["method"],
                                   json.loads(job["params"])), seed, job["simulate"], job["step_time"])
            out = figures_of(record)
            out["status"] = "ok" if record["success"] else "failed"
    except Exception as exc:  # noqa: BLE001 — a broken case is a result of the sweep, not its end
        last = traceback.extract_tb(exc.__traceback__)[-1]
        out = {"status": "error",
               "error": f"{type(exc).__name__}: {exc} ({last.filename.rsplit('/', 1)[-1]}:{last.lineno})"}
    out.update(host=socket.gethostname(), started_at=started, wall_s=time.perf_counter() - t0)
    return out


# --------------------------------------------------------------------------------------------- backends

class InlinePool:
    """Every job in the driver's own process, one after the other (no timeouts, no isolation)."""

    description = "in-process"

    def __init__(self, plugins: Sequence[str] = ()):
        import_plugins(plugins)

    def run(self, jobs: Iterable[tuple[str, dict]]) -> Iterator[tuple[str, dict]]:
        for key, job in jobs:
            yield key, execute(job)

    def close(self) -> None:
        pass


def _worker_main(conn, plugins: Sequence[str]) -> None:
    """A local worker: jobs in, rows out, over one pipe, until told to stop (None) or the pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the driver's to handle
    import mjredund.results  # noqa: F401 — before "ready", so that no case's clock pays for imports
    import mjredund.solvers  # noqa: F401

    import_plugins(plugins)
    conn.send(("ready", None))
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        if msg is None:
            return
        key, job = msg
        conn.send((key, execute(job)))


class _Worker:
    """One spawned worker process, its pipe, and the jobs sent to it in order (the first is running)."""

    def __init__(self, ctx, plugins):
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=_worker_main, args=(child, tuple(plugins)), daemon=True)
        self.process.start()
        child.close()
        self.ready = False
        self.jobs: collections.deque[tuple[str, dict]] = collections.deque()
        self.started = 0.0  # [s] monotonic, when jobs[0] started (as far as the driver can tell)
        self.started_at = ""

    def begin(self) -> None:
        self.started, self.started_at = time.monotonic(), _now()

    def stop(self, kill: bool = False) -> None:
        if not kill and self.process.is_alive():
            try:
                self.conn.send(None)
            except OSError:
                pass
            self.process.join(_CLOSE_WAIT)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.conn.close()


class LocalPool:
    """``workers`` spawned processes (MuJoCo does not survive a fork), each with its own pipe, so that
    the driver can kill and replace one whose case outlives ``case_timeout`` [s] or that dies.

    Each worker holds the next job in its pipe while it runs one (``_DEPTH``), so it never waits for the
    driver between cases; a job's clock starts when the previous result arrives.
    """

    _DEPTH = 2

    def __init__(self, workers: int, plugins: Sequence[str] = (), case_timeout: float | None = None):
        self.description = f"{workers} local worker{'s' if workers != 1 else ''}"
        self._ctx = mp.get_context("spawn")
        self._plugins = tuple(plugins)
        self._timeout = case_timeout
        self._failed_starts = 0
        self._size = workers
        self._workers: list[_Worker] = []  # started by the first run that has jobs

    def _replace(self, w: _Worker, queue: collections.deque) -> None:
        """Kill ``w`` and start another; the jobs queued behind its running one go back to the queue."""
        rest = list(w.jobs)[1:]
        queue.extendleft(reversed(rest))
        w.stop(kill=True)
        self._workers[self._workers.index(w)] = _Worker(self._ctx, self._plugins)

    def run(self, jobs: Iterable[tuple[str, dict]]) -> Iterator[tuple[str, dict]]:
        queue = collections.deque(jobs)
        if queue and not self._workers:
            self._workers = [_Worker(self._ctx, self._plugins) for _ in range(min(self._size, len(queue)))]
        while queue or any(w.jobs for w in self._workers):
            for w in list(self._workers):
                while w.ready and len(w.jobs) < self._DEPTH and queue:
                    job = queue.popleft()
                    try:
                        w.conn.send(job)
                    except OSError:  # died: this job never reached it
                        queue.appendleft(job)
                        break
                    if not w.jobs:
                        w.begin()
                    w.jobs.append(job)
            waitables = {}
            for w in self._workers:
                waitables[w.conn] = w
                waitables[w.process.sentinel] = w
            wait = None
            if self._timeout is not None and any(w.jobs for w in self._workers):
                first = min(w.started for w in self._workers if w.jobs)
                wait = max(0.0, first + self._timeout - time.monotonic())
            done: list[tuple[str, dict]] = []
            for obj in mp.connection.wait(list(waitables), wait):
                w = waitables[obj]
                if w not in self._workers:
                    continue  # replaced earlier in this round
                message = None
                if w.conn.poll():
                    try:
                        message = w.conn.recv()
                    except (EOFError, OSError):
                        message = None
                if message is not None and message[0] == "ready":
                    w.ready, self._failed_starts = True, 0
                elif message is not None:
                    done.append(message)
                    w.jobs.popleft()
                    if w.jobs:
                        w.begin()
                elif not w.process.is_alive():
                    w.process.join()
                    if w.jobs:
                        done.append((w.jobs[0][0], self._lost(
                            w, f"worker process died (exit code {w.process.exitcode})", "error")))
                    elif not w.ready:
                        self._failed_starts += 1
                        if self._failed_starts >= _START_FAILURES:
                            raise MjRedundError(f"local worker processes die before they start (exit code "
                                                f"{w.process.exitcode})")
                    self._replace(w, queue)
            if self._timeout is not None:
                now = time.monotonic()
                for w in list(self._workers):
                    if w.jobs and now - w.started >= self._timeout:
                        done.append((w.jobs[0][0], self._lost(
                            w, f"case ran past --case-timeout {self._timeout:g} s", "timeout")))
                        self._replace(w, queue)
            yield from done

    def _lost(self, w: _Worker, text: str, status: str) -> dict:
        return {"status": status, "error": text, "host": socket.gethostname(), "started_at": w.started_at,
                "wall_s": time.monotonic() - w.started}

    def close(self) -> None:
        for w in self._workers:
            w.stop(kill=bool(w.jobs))


class DaskPool:
    """The same jobs on a running Dask cluster. Dask retries a job whose worker is lost; the driver keeps
    at most one job per worker thread in flight, so a job's clock starts about when it does, and restarts
    the worker of a job past ``case_timeout`` [s] (a running task cannot be stopped otherwise)."""

    def __init__(self, address: str, plugins: Sequence[str] = (), case_timeout: float | None = None,
                 connect_timeout: float = 10.0):
        import_plugins(plugins)  # fail here, not on every worker
        try:
            from distributed import Client
        except ImportError:
            raise MjRedundError("--scheduler needs the 'distributed' package (pip install distributed)") from None
        try:
            self.client = Client(address, timeout=connect_timeout, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise MjRedundError(f"--scheduler: cannot reach a Dask scheduler at {address}: {exc}") from None
        self.description = f"Dask scheduler {address}"
        self._plugins = tuple(plugins)
        self._timeout = case_timeout
        self._serial = 0

    def _slots(self) -> int:
        threads = sum(self.client.nthreads().values())
        return max(1, threads) * (1 if self._timeout is not None else 2)

    def run(self, jobs: Iterable[tuple[str, dict]]) -> Iterator[tuple[str, dict]]:
        from distributed import wait

        queue = collections.deque(jobs)
        running: dict[Any, tuple[str, float, str]] = {}  # future -> (key, start, started_at)
        try:
            while queue or running:
                slots = self._slots()
                while queue and len(running) < slots:
                    key, job = queue.popleft()
                    self._serial += 1
                    fut = self.client.submit(execute, {**job, "plugins": self._plugins},
                                             key=f"mjredund-{job['kind']}-{key[:16]}-{self._serial}", pure=False)
                    running[fut] = (key, time.monotonic(), _now())
                wait_s = None
                if self._timeout is not None:
                    wait_s = max(0.01, min(t for _, t, _ in running.values()) + self._timeout - time.monotonic())
                try:
                    with self.client.as_current():
                        finished, _ = wait(list(running), timeout=wait_s, return_when="FIRST_COMPLETED")
                except TimeoutError:
                    finished = set()
                for fut in finished:
                    key, start, started_at = running.pop(fut)
                    if fut.status == "finished":
                        yield key, fut.result()
                    else:
                        exc = fut.exception() if fut.status == "error" else fut.status
                        yield key, {"status": "error", "error": f"dask: {type(exc).__name__}: {exc}",
                                    "started_at": started_at, "wall_s": time.monotonic() - start}
                if self._timeout is not None:
                    now = time.monotonic()
                    for fut, (key, start, started_at) in list(running.items()):
                        if now - start >= self._timeout:
                            running.pop(fut)
                            self._stop(fut)
                            yield key, {"status": "timeout", "started_at": started_at, "wall_s": now - start,
                                        "error": f"case ran past --case-timeout {self._timeout:g} s"}
        finally:
            for fut in running:
                fut.cancel()

    def _stop(self, fut) -> None:
        """Cancel a running task and restart the worker that runs it."""
        where = [w for w, keys in self.client.processing().items() if fut.key in keys]
        fut.cancel()
        if where:
            try:
                self.client.restart_workers(where, raise_for_error=False)
            except Exception:  # noqa: BLE001 — a worker without a nanny: it finishes the task and goes on
                pass

    def close(self) -> None:
        self.client.close()


# ----------------------------------------------------------------------------------------------- driver

@dataclass
class Outcome:
    """What one sweep did: rows written this time, by status, and the planned cases' totals."""

    planned: int  # cases of the sweep
    skipped: int  # already in the database
    written: collections.Counter  # status -> rows written now
    feasibility_done: int = 0  # (task, mode) feasibilities filled in now


def _open(path) -> Any:
    con = resultsdb.create(path)
    # WAL with NORMAL sync: a committed row survives any crash of this process; only a power cut could
    # lose the last few, and each commit costs no fsync.
    con.execute("PRAGMA synchronous=NORMAL")
    return con


def _store_tasks(con, tasks: Sequence) -> None:
    with con:
        for t in tasks:
            con.execute("INSERT OR IGNORE INTO tasks (task_id, name, suite, n_joints, model) VALUES (?, ?, ?, ?, ?)",
                        (t.task_id, t.name, t.suite, t.n_joints, t.model))
            if t.feasible:
                _store_feasibility(con, t.task_id, {m: (t.feasible[m], t.optimum.get(m)) for m in t.feasible})


def _store_feasibility(con, task_id: str, feas: dict[str, tuple[bool, float | None]]) -> None:
    for mode, (ok, best) in feas.items():
        con.execute(f"UPDATE tasks SET feasible_{mode} = ?, optimum_{mode} = ? WHERE task_id = ?",
                    (int(ok), best, task_id))


_RUN_COLUMNS = ("run_key", "task_id", "method", "mode", "seed", "params", "status",
                *(name for name, _ in resultsdb.RUN_FIGURES + resultsdb.SIM_COLUMNS),
                "joint_references", "error", "host", "version", "started_at", "wall_s")
_INSERT = (f"INSERT OR IGNORE INTO runs ({', '.join(_RUN_COLUMNS)}) "
           f"VALUES ({', '.join('?' for _ in _RUN_COLUMNS)})")


def _job(case: Case, task, simulate: bool, step_time: float) -> dict[str, Any]:
    return {"kind": "case", "task_id": task.task_id, "name": task.name, "model": task.model,
            "method": case.method, "mode": case.mode, "seed": case.seed, "params": case.params,
            "simulate": simulate, "step_time": step_time}


def run_sweep(db_path, tasks: Sequence, cases: Sequence[Case], pool, *, simulate: bool = False,
              step_time: float = 0.05, retry_errors: bool = False, progress: bool = True,
              feasibility: bool = True, on_row: Callable[[dict], None] | None = None) -> Outcome:
    """Run every case not yet in the database at ``db_path`` on ``pool`` and write one row each.

    Then the feasibility of every four-joint task not yet known (``feasibility=False`` skips it): read
    from the task's optimal runs where the sweep has them, else computed on the pool, once per task.
    ``on_row`` sees each row after its commit. KeyboardInterrupt propagates; every committed row stays.
    """
    from tqdm import tqdm

    by_id = {t.task_id: t for t in tasks}
    con = _open(db_path)
    try:
        _store_tasks(con, tasks)
        keys = {c.run_key: c for c in cases}
        if retry_errors:
            with con:
                con.executemany("DELETE FROM runs WHERE run_key = ? AND status IN ('error', 'timeout')",
                                [(k,) for k in keys])
        done = {r[0] for r in con.execute("SELECT run_key FROM runs")}
        todo = [c for c in cases if c.run_key not in done]
        written: collections.Counter = collections.Counter()
        jobs = [(c.run_key, _job(c, by_id[c.task_id], simulate, step_time)) for c in todo]
        with tqdm(total=len(keys), initial=len(keys) - len(todo), desc="sweep", unit="case",
                  disable=not progress, dynamic_ncols=True) as bar:
            for key, out in pool.run(jobs):
                case = keys[key]
                row = {"run_key": key, "task_id": case.task_id, "method": case.method, "mode": case.mode,
                       "seed": case.seed, "params": case.params, "version": VERSION, **out}
                with con:
                    con.execute(_INSERT, [row.get(c) for c in _RUN_COLUMNS])
                written[row["status"]] += 1
                bar.update()
                bar.set_postfix_str(f"ok {written['ok']} failed {written['failed']} "
                                    f"error {written['error'] + written['timeout']}", refresh=False)
                if on_row is not None:
                    on_row(row)
        feas_done = _fill_feasibility(con, by_id, pool, progress) if feasibility else 0
        return Outcome(len(keys), len(keys) - len(todo), written, feas_done)
    finally:
        con.close()


def _fill_feasibility(con, by_id: dict, pool, progress: bool) -> int:
    """Feasibility and optimum of the four-joint tasks that lack them, per mode; how many were filled."""
    from tqdm import tqdm

    unknown = [(tid, mode) for mode in CLEARANCE_MODES
               for (tid,) in con.execute(f"SELECT task_id FROM tasks WHERE n_joints = 4 AND feasible_{mode} IS NULL")
               if tid in by_id]
    if not unknown:
        return 0
    # The optimal method's own runs answer it: defaults, no simulation (whose verdict is the motion's), this
    # version — the same record feasibility_of makes.
    found = {(tid, mode): (bool(ok), tjd if ok else None) for tid, mode, ok, tjd in con.execute(
        "SELECT task_id, mode, success, total_joint_displacement FROM runs WHERE method = 'optimal' "
        "AND params = '{}' AND status IN ('ok', 'failed') AND sim_ok IS NULL AND version = ?", (VERSION,))}
    filled = 0
    with con:
        for tid, mode in unknown:
            if (tid, mode) in found:
                _store_feasibility(con, tid, {mode: found[tid, mode]})
                filled += 1
    jobs = [(f"{tid}:{mode}", {"kind": "feasibility", "task_id": tid, "mode": mode, "name": by_id[tid].name,
                               "model": by_id[tid].model}) for tid, mode in unknown if (tid, mode) not in found]
    with tqdm(total=len(jobs), desc="feasibility", unit="task·mode", disable=not progress or not jobs,
              leave=False) as bar:
        for key, out in pool.run(jobs):
            tid, _, mode = key.partition(":")
            if out["status"] == "ok":
                with con:
                    _store_feasibility(con, tid, out["feasibility"])
                filled += 1
            else:
                bar.write(f"feasibility of {by_id[tid].name} ({mode}): {out['status']}: {out.get('error')}")
            bar.update()
    return filled


def summary_rows(db_path, cases: Sequence[Case]) -> tuple[list[str], list[list[Any]]]:
    """Per method and mode over the planned cases: counts by status, median Σ|Δθ| of the ok runs [rad]
    and median wall time per run [s]."""
    keys = {c.run_key for c in cases}
    con = _open(db_path)  # read-write: the last connection to close folds the WAL back into the file
    try:
        groups: dict[tuple[str, str], list] = collections.defaultdict(list)
        for row in con.execute("SELECT run_key, method, mode, status, total_joint_displacement, wall_s FROM runs"):
            if row[0] in keys:
                groups[(row[1], row[2])].append(row[3:])
    finally:
        con.close()
    headers = ["method", "mode", "runs", "ok", "failed", "error", "timeout", "median Σ|Δθ| rad", "median s"]
    rows = []
    for (method, mode), items in sorted(groups.items()):
        status = collections.Counter(s for s, _, _ in items)
        tjd = [t for s, t, _ in items if s == "ok" and t is not None]
        wall = [w for _, _, w in items if w is not None]
        rows.append([method, mode, len(items), status["ok"], status["failed"], status["error"], status["timeout"],
                     round(float(np.median(tjd)), 3) if tjd else None,
                     round(float(np.median(wall)), 3) if wall else None])
    return headers, rows


MAX_SEED = 2**63 - 1  # a seed fits the database's signed 64-bit INTEGER
MAX_SEEDS = 100_000  # distinct seeds of one sweep
MAX_CASES = 1_000_000  # cases of one sweep: ~1 kB each in the driver's memory while it runs


def parse_seeds(text: str) -> list[int]:
    """``"0-9"``, ``"3"``, ``"0,2,5-7"`` → sorted distinct seeds in [0, MAX_SEED], at most MAX_SEEDS."""
    seeds: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        lo, sep, hi = part.partition("-")
        try:
            a = int(lo)
            b = int(hi) if sep else a
        except ValueError:
            raise MjRedundError(f"--seeds takes whole numbers and ranges like 0-9 or 0,3,5-7, not '{text}'") from None
        if a < 0 or b < a or b > MAX_SEED:
            raise MjRedundError(f"--seeds: '{part}' is not a range of seeds in [0, {MAX_SEED}] (low-high)")
        if b - a + 1 + len(seeds) > MAX_SEEDS:
            raise MjRedundError(f"--seeds: more than {MAX_SEEDS} seeds")
        seeds.update(range(a, b + 1))
    return sorted(seeds)


def split_values(text: str) -> list[str]:
    """Split ``V1,V2,…`` at the commas outside brackets and quotes, so a tuple value stays whole."""
    parts, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
            continue
        cur.append(ch)
    parts.append("".join(cur))
    return [p.strip() for p in parts]


def default_workers() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
