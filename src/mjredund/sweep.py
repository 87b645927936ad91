"""Sweeps: tasks × methods × modes × seeds × parameters, run on local processes or a Dask cluster.

The driver is the one writer of the results database (:mod:`mjredund.resultsdb`): one transaction per
finished run, keyed by a hash of what defines the case, so a rerun skips what is done and nothing is
written twice. Workers only compute: :func:`execute` turns a job (a plain dict) into a row (a plain dict),
the same function in-process, in a spawned local worker and on a Dask worker, so the figures are the same
bit for bit wherever a case runs. A case that raises, crashes its worker or outlives ``case_timeout``
becomes a row with status ``error`` or ``timeout``.
"""

from __future__ import annotations

import asyncio
import atexit
import collections
import contextlib
import functools
import hashlib
import importlib
import json
import logging
import multiprocessing as mp
import multiprocessing.connection
import shutil
import signal
import socket
import sys
import tempfile
import threading
import time
import traceback
import urllib.parse
import weakref
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from importlib import metadata
from multiprocessing import resource_tracker
from pathlib import Path
from typing import Any

import numpy as np

from mjredund import process, resultsdb
from mjredund.cli_support import one_line
from mjredund.errors import MjRedundError
from mjredund.failures import STATUS_KINDS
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
    """The product of the sweep, tasks outermost; a method that cannot run on a task (``Task.why_not``,
    :func:`mjredund.arms.why_not`: written for another redundancy, or for the planar arm only) is left out
    on it, and a deterministic method runs once per task, mode and parameter set."""
    size = sum(len(modes) * (len(seeds) if is_stochastic(m) else 1) * len(grids.get(m, [{}]))
               for t in tasks for m in methods if t.why_not(m) is None)
    if size > MAX_CASES:
        raise MjRedundError(f"the sweep has {size} cases, above the {MAX_CASES} one sweep may run; split it")
    cases = []
    for task in tasks:
        for method in methods:
            if task.why_not(method) is not None:
                continue
            for mode in modes:
                for seed in (seeds if is_stochastic(method) else [None]):
                    for overrides in grids.get(method, [{}]):
                        cases.append(Case(task.task_id, method, mode, seed, canonical_params(overrides)))
    return cases


def select_split(tasks: Sequence, split: str) -> list:
    """The tasks of ``split`` ("train", "test", or "all" for every task), in their order
    (:func:`mjredund.suites.split_of` of each task's id and its suite's training fraction)."""
    from mjredund.suites import SPLITS

    if split not in (*SPLITS, "all"):
        raise MjRedundError(f"--split takes {', '.join(SPLITS)} or all, not '{split}'")
    return [t for t in tasks if split in ("all", t.split)]


def left_out(tasks: Sequence, methods: Sequence[str]) -> dict[str, list[str]]:
    """Per method that cannot run on some of the tasks: why, once per task it is left out on
    (:func:`plan_cases`)."""
    out: dict[str, list[str]] = {}
    for method in methods:
        if whys := [w for t in tasks if (w := t.why_not(method)) is not None]:
            out[method] = whys
    return out


# ------------------------------------------------------------------------------------------ worker side

class WorkerCache:
    """What a worker keeps from one job to the next, and removes when it ends: the compiled models of the
    last ``_ARM_CACHE_SIZE`` tasks, and the tasks' MJCF text as files (a method may read the model file, as
    mink does to build its planning copy), in a folder of its own made when first needed, inside
    ``parent`` when given. :meth:`close`, or the cache's collection, or the process's exit removes it."""

    def __init__(self, parent: str | Path | None = None):
        self._parent = parent
        self._arms: collections.OrderedDict = collections.OrderedDict()
        self._folder: Path | None = None
        self._remove: weakref.finalize | None = None
        self._lock = threading.Lock()  # a Dask worker's threads share their worker's cache

    def arm(self, task_id: str, name: str, model: str):
        """The task's arm, planar or spatial (:func:`mjredund.arms.load_any`), loaded once while it is among
        the last used."""
        from mjredund.arms import load_any

        with self._lock:
            arm = self._arms.get(task_id)
            if arm is None:
                arm = self._arms[task_id] = load_any(self._task_file(task_id, name, model))
                while len(self._arms) > _ARM_CACHE_SIZE:
                    self._arms.popitem(last=False)
            else:
                self._arms.move_to_end(task_id)
            return arm

    def _task_file(self, task_id: str, name: str, model: str) -> Path:
        """``<folder>/<task_id>/<name>.xml``, so that the arm keeps the task's name."""
        if self._folder is None:
            self._folder = Path(tempfile.mkdtemp(prefix="mjredund-tasks-", dir=self._parent))
            self._remove = weakref.finalize(self, shutil.rmtree, self._folder, True)
        path = self._folder / task_id / f"{name}.xml"
        if not path.is_file():
            path.parent.mkdir(exist_ok=True)
            path.write_text(model)
        return path

    def close(self) -> None:
        """Forget the models and remove the folder."""
        with self._lock:
            self._arms.clear()
            if self._remove is not None:
                self._remove()
            self._folder = self._remove = None

    def __enter__(self) -> WorkerCache:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def import_plugins(modules: Iterable[str]) -> None:
    """Import modules that register extra methods in ``mjredund.solvers.METHODS``."""
    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError as exc:
            raise MjRedundError(f"--plugin: cannot import module '{name}': {exc}") from None


def _problem(arm, mode: str):
    from mjredund.arms import problem_for  # run.py's task on either arm

    return problem_for(arm, mode)


def _params(method: str, overrides: dict[str, Any]):
    """The method's parameters from overrides read back from JSON (which has lists for tuples)."""
    from mjredund.solvers import make_params

    if not overrides:
        return None
    return make_params(method, {k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items()})


def optimum_method():
    """The registered method that scores the others (``Method.scores_others``): the optimum."""
    from mjredund.solvers import METHODS

    return next(m for m in METHODS.values() if m.scores_others)


def optimum_applies(task) -> bool:
    """Whether the optimum runs on ``task`` (a :class:`mjredund.suites.Task`, its ``why_not``): one degree of
    redundancy, on an arm it is written for."""
    return task.why_not(optimum_method().name) is None


def feasibility_of(arm, modes: Sequence[str] = CLEARANCE_MODES) -> dict[str, tuple[bool, float | None]]:
    """Per clearance mode: whether a path meets the mode's requirement, and the least Σ|Δθ| [rad] of one
    (the optimum's, :func:`optimum_method`, its figures recomputed like any method's). Only for the arms of
    the tasks :func:`optimum_applies` to."""
    from mjredund.results import run_method

    out = {}
    for mode in modes:
        record, _ = run_method(_problem(arm, mode), optimum_method().name)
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
        for column, _ in resultsdb.SIM_COLUMNS:
            value = sim[column.removeprefix("sim_")]
            row[column] = int(value) if isinstance(value, bool) else value
    return row


def execute(job: dict[str, Any], cache: WorkerCache | None = None) -> dict[str, Any]:
    """Run one job where it lands: ``kind`` "case" gives a runs row, "feasibility" a tasks update.
    ``cache``: the worker's, which keeps the task's model for its next jobs (None: one for this job only).
    An exception becomes status ``error`` with its text; nothing escapes."""
    if cache is None:
        with WorkerCache() as cache:
            return execute(job, cache)
    started, t0 = _now(), time.perf_counter()
    try:
        import_plugins(job.get("plugins", ()))
        arm = cache.arm(job["task_id"], job["name"], job["model"])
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
        self._cache = WorkerCache()

    def run(self, jobs: Iterable[tuple[str, dict]]) -> Iterator[tuple[str, dict]]:
        for key, job in jobs:
            yield key, execute(job, self._cache)

    def close(self, at_once: bool = False) -> None:
        self._cache.close()


def _worker_main(conn, plugins: Sequence[str], folder: str) -> None:
    """A local worker: jobs in, rows out, over one pipe, until told to stop (None) or the pipe closes.

    It was started with the driver's signals blocked (:func:`_signals_held`), so that a Ctrl-C to the whole
    process group never reaches it, not even while it imports: the driver handles it and kills its workers.
    SIGTERM has its default action back, which ends it without a word. A driver gone (killed) is the end of
    the pipe.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM, signal.SIGALRM})
    cache = WorkerCache(folder)  # inside the pool's folder, which the driver removes also after a kill
    import mjredund.results  # noqa: F401 — before "ready", so that no case's clock pays for imports
    import mjredund.solvers  # noqa: F401

    import_plugins(plugins)
    try:
        conn.send(("ready", None))
        while True:
            msg = conn.recv()
            if msg is None:
                return
            key, job = msg
            conn.send((key, execute(job, cache)))
    except (EOFError, OSError):  # the driver closed the pipe or died
        return
    finally:
        cache.close()


def _on_dask_worker(job: dict[str, Any]) -> dict[str, Any]:
    """:func:`execute` on a Dask worker, with a cache that the worker owns: made by its first job, kept
    among the worker's extensions, and closed with the worker."""
    from distributed import get_worker

    extensions = get_worker().extensions
    cache = extensions.get("mjredund") or extensions.setdefault("mjredund", WorkerCache())
    return execute(job, cache)


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """The signals whose handlers may interrupt the driver (mjredund.cli_support) blocked in this thread: a
    process started meanwhile inherits the block (through exec), and is started whole (cut short, it would
    find no instructions in its pipe and print a traceback); a signal meanwhile waits for the end."""
    before = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM, signal.SIGALRM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, before)


class _Worker:
    """One spawned worker process, its pipe, and the jobs sent to it in order (the first is running)."""

    def __init__(self, ctx, plugins, folder: str):
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(target=process.call, args=("mjredund.sweep:_worker_main", child, tuple(plugins),
                                                              folder), daemon=True)
        resource_tracker.ensure_running()  # when it starts, it unblocks SIGINT: not inside the block below
        with _signals_held():
            self.process.start()
        child.close()
        self.ready = False
        self.jobs: collections.deque[tuple[str, dict]] = collections.deque()
        self.started = 0.0  # [s] monotonic, when jobs[0] started (as far as the driver can tell)
        self.started_at = ""

    def begin(self) -> None:
        self.started, self.started_at = time.monotonic(), _now()

    def ask_to_stop(self) -> None:
        with contextlib.suppress(OSError):
            self.conn.send(None)

    def stop(self, wait: float = 0.0) -> None:
        """End the process: it had ``wait`` seconds to exit when asked, then it is killed."""
        self.process.join(wait)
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
        self._folder = ""  # the workers' task model files, removed by close()

    def _start(self) -> _Worker:
        if not self._folder:
            self._folder = tempfile.mkdtemp(prefix="mjredund-tasks-")
            # Also at exit, for a close() that a Ctrl-C cut short.
            self._remove_folder = functools.partial(shutil.rmtree, self._folder, True)
            atexit.register(self._remove_folder)
        return _Worker(self._ctx, self._plugins, self._folder)

    def _replace(self, w: _Worker, queue: collections.deque) -> None:
        """Kill ``w`` and start another; the jobs queued behind its running one go back to the queue."""
        rest = list(w.jobs)[1:]
        queue.extendleft(reversed(rest))
        w.stop()
        self._workers[self._workers.index(w)] = self._start()

    def run(self, jobs: Iterable[tuple[str, dict]]) -> Iterator[tuple[str, dict]]:
        queue = collections.deque(jobs)
        if queue and not self._workers:
            for _ in range(min(self._size, len(queue))):
                self._workers.append(self._start())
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

    def close(self, at_once: bool = False) -> None:
        """Stop the workers: idle ones are asked to exit, busy ones (and all, ``at_once``) are killed."""
        idle = [] if at_once else [w for w in self._workers if not w.jobs]
        for w in idle:
            w.ask_to_stop()
        for w in self._workers:
            w.stop(_CLOSE_WAIT if w in idle else 0.0)
        self._workers = []
        if self._folder:
            self._remove_folder()
            atexit.unregister(self._remove_folder)
            self._folder = ""


SCHEDULER_TIMEOUT = 10.0  # [s] for a Dask scheduler to answer --scheduler, else it is refused
_SCHEMES = ("tcp", "tls", "ws", "wss")  # the networks distributed speaks (inproc:// is its own process's)


def scheduler_address(text: str) -> tuple[str, str, int]:
    """``--scheduler`` ``[SCHEME://]HOST:PORT`` as (address, host, port); MjRedundError for anything else."""
    scheme, sep, rest = text.strip().partition("://")
    if not sep:
        scheme, rest = "tcp", text.strip()
    bad = MjRedundError(f"--scheduler takes a Dask scheduler's address, [tcp://]HOST:PORT, not '{one_line(text)}'")
    if scheme not in _SCHEMES:
        raise bad
    try:
        parts = urllib.parse.urlsplit(f"{scheme}://{rest}")
        host, port = parts.hostname, parts.port
    except ValueError:  # an unclosed [ of an IPv6 host, a port that is no number or above 65535
        raise bad from None
    if not host or not port or parts.path or parts.query or parts.fragment or parts.username is not None:
        raise bad
    return f"{scheme}://{rest}", host, port


async def _identity(address: str, host: str, port: int) -> Any:
    _, writer = await asyncio.open_connection(host, port)  # a closed port or an unknown host: at once
    writer.close()
    from distributed.core import rpc

    async with rpc(address, timeout=SCHEDULER_TIMEOUT) as remote:
        return await remote.identity()


def check_scheduler(address: str, host: str, port: int) -> None:
    """MjRedundError unless a Dask scheduler answers at ``address`` within SCHEDULER_TIMEOUT.

    Asked here, under one deadline, rather than by ``Client``: whatever else listens on the port (a web
    server, a port that sends random bytes, one that never answers) would keep a Client waiting for good,
    or fail with a misleading allocation error, and a Client that failed to start prints a traceback when
    it is collected.
    """
    try:
        info = asyncio.run(asyncio.wait_for(_identity(address, host, port), SCHEDULER_TIMEOUT))
    except TimeoutError:
        raise MjRedundError(f"--scheduler: no Dask scheduler answered at {address} within "
                            f"{SCHEDULER_TIMEOUT:g} s") from None
    except ConnectionRefusedError:
        raise MjRedundError(f"--scheduler: nothing listens at {address}") from None
    except OSError as exc:
        raise MjRedundError(f"--scheduler: cannot reach {address}: {exc.strerror or exc}") from None
    except Exception:  # noqa: BLE001 — whatever a stranger's bytes make distributed raise
        info = None
    kind = info.get("type") if isinstance(info, dict) else None
    if kind != "Scheduler":
        what = f"a Dask {one_line(kind)}, not a scheduler" if isinstance(kind, str) else "not a Dask scheduler"
        raise MjRedundError(f"--scheduler: what answers at {address} is {what}")


def _quiet_distributed() -> None:
    """distributed logs multi-line reports (and tracebacks) to stderr; the sweep reports in its own lines
    and rows."""
    for name in ("distributed", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


class DaskPool:
    """The same jobs on a running Dask cluster. Dask retries a job whose worker is lost; the driver keeps
    at most one job per worker thread in flight, so a job's clock starts about when it does, and restarts
    the worker of a job past ``case_timeout`` [s] (a running task cannot be stopped otherwise)."""

    def __init__(self, address: str, plugins: Sequence[str] = (), case_timeout: float | None = None):
        address, host, port = scheduler_address(address)
        import_plugins(plugins)  # fail here, not on every worker
        try:
            from distributed import Client
        except ImportError:
            raise MjRedundError("--scheduler needs the 'distributed' package (pip install distributed)") from None
        _quiet_distributed()
        check_scheduler(address, host, port)
        try:
            self.client = Client(address, timeout=SCHEDULER_TIMEOUT, set_as_default=False)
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
                    fut = self.client.submit(process.call, "mjredund.sweep:_on_dask_worker",
                                             {**job, "plugins": self._plugins},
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
            if running:
                with contextlib.suppress(Exception):  # a scheduler gone: nothing is left to cancel
                    self.client.cancel(list(running))

    def _stop(self, fut) -> None:
        """Cancel a running task and restart the worker that runs it."""
        where = [w for w, keys in self.client.processing().items() if fut.key in keys]
        fut.cancel()
        if where:
            try:
                self.client.restart_workers(where, raise_for_error=False)
            except Exception:  # noqa: BLE001 — a worker without a nanny: it finishes the task and goes on
                pass

    def close(self, at_once: bool = False) -> None:
        with contextlib.suppress(Exception):  # a scheduler gone away: the client is closed all the same
            self.client.close(timeout=_CLOSE_WAIT)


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
            con.execute("INSERT OR IGNORE INTO tasks (task_id, name, suite, n_joints, model, arm, split) "
                        "VALUES (?, ?, ?, ?, ?, ?, ?)",
                        (t.task_id, t.name, t.suite, t.n_joints, t.model, t.spatial_arm, t.split))
            # A task stored before splits (schema 3) gets its split now; a stored one is never changed.
            con.execute("UPDATE tasks SET split = ? WHERE task_id = ? AND split IS NULL", (t.split, t.task_id))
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


def _values(row: dict[str, Any]) -> list:
    """The insert's values of ``row``; a case that did not finish (status error, timeout) has no record,
    and its status is its failure kind."""
    kind = row["status"] if row["status"] in STATUS_KINDS else row.get("failure_kind")
    return [kind if c == "failure_kind" else row.get(c) for c in _RUN_COLUMNS]


def _job(case: Case, task, simulate: bool, step_time: float) -> dict[str, Any]:
    return {"kind": "case", "task_id": task.task_id, "name": task.name, "model": task.model,
            "method": case.method, "mode": case.mode, "seed": case.seed, "params": case.params,
            "simulate": simulate, "step_time": step_time}


PROGRESS_EVERY = 5.0  # [s] between the progress lines of a sweep whose stderr is not a terminal


class _Progress:
    """A phase's progress on stderr: tqdm's bar on a terminal; elsewhere (a log file, a pipe) a plain line
    every PROGRESS_EVERY seconds, since the bar's carriage-return updates would fill the log."""

    def __init__(self, desc: str, unit: str, total: int, initial: int, enabled: bool, leave: bool = True):
        self.desc, self.unit, self.total, self.n = desc, unit, total, initial
        self.enabled = enabled
        self.start = self.last = time.monotonic()
        self.bar = None
        if enabled and sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, desc=desc, unit=unit, dynamic_ncols=True, leave=leave)

    def __enter__(self) -> _Progress:
        return self

    def __exit__(self, *exc) -> None:
        if self.bar is not None:
            self.bar.close()

    def update(self, written: collections.Counter | None = None) -> None:
        """One more done; ``written``: the rows by status so far."""
        self.n += 1
        counts = "" if written is None else ", ".join(f"{s} {written[s]}" for s in resultsdb.STATUSES)
        if self.bar is not None:
            self.bar.update()
            if counts:
                self.bar.set_postfix_str(counts, refresh=False)
        elif self.enabled and time.monotonic() - self.last >= PROGRESS_EVERY:
            self.last = time.monotonic()
            done = f"{self.desc}: {self.n}/{self.total} {self.unit}s" + (f" ({counts})" if counts else "")
            print(f"{done}, {self.last - self.start:.0f} s", file=sys.stderr, flush=True)

    def write(self, text: str) -> None:
        if self.bar is not None:
            self.bar.write(text, file=sys.stderr)
        else:
            print(text, file=sys.stderr, flush=True)


def run_sweep(db_path, tasks: Sequence, cases: Sequence[Case], pool, *, simulate: bool = False,
              step_time: float = 0.05, retry_errors: bool = False, progress: bool = True,
              feasibility: bool = True, on_row: Callable[[dict], None] | None = None) -> Outcome:
    """Run every case not yet in the database at ``db_path`` on ``pool`` and write one row each.

    Then the feasibility of every task the optimum applies to (:func:`optimum_applies`) not yet known
    (``feasibility=False`` skips it): read from the task's optimal runs where the sweep has them, else
    computed on the pool, once per task.
    ``on_row`` sees each row after its commit. KeyboardInterrupt propagates; every committed row stays.
    """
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
        with _Progress("sweep", "case", len(keys), len(keys) - len(todo), progress) as bar:
            for key, out in pool.run(jobs):
                case = keys[key]
                row = {"run_key": key, "task_id": case.task_id, "method": case.method, "mode": case.mode,
                       "seed": case.seed, "params": case.params, "version": VERSION, **out}
                with con:
                    con.execute(_INSERT, _values(row))
                written[row["status"]] += 1
                bar.update(written)
                if on_row is not None:
                    on_row(row)
        feas_done = _fill_feasibility(con, by_id, pool, progress) if feasibility else 0
        return Outcome(len(keys), len(keys) - len(todo), written, feas_done)
    finally:
        con.close()


def _fill_feasibility(con, by_id: dict, pool, progress: bool) -> int:
    """Feasibility and optimum of the tasks the optimum applies to that lack them, per mode; how many were
    filled."""
    unknown = [(tid, mode) for mode in CLEARANCE_MODES
               for (tid,) in con.execute(f"SELECT task_id FROM tasks WHERE feasible_{mode} IS NULL")
               if tid in by_id and optimum_applies(by_id[tid])]
    if not unknown:
        return 0
    # The optimum's own runs answer it: defaults, no simulation (whose verdict is the motion's), this
    # version — the same record feasibility_of makes.
    found = {(tid, mode): (bool(ok), tjd if ok else None) for tid, mode, ok, tjd in con.execute(
        "SELECT task_id, mode, success, total_joint_displacement FROM runs WHERE method = ? "
        "AND params = '{}' AND status IN ('ok', 'failed') AND sim_ok IS NULL AND version = ?",
        (optimum_method().name, VERSION))}
    filled = 0
    with con:
        for tid, mode in unknown:
            if (tid, mode) in found:
                _store_feasibility(con, tid, {mode: found[tid, mode]})
                filled += 1
    jobs = [(f"{tid}:{mode}", {"kind": "feasibility", "task_id": tid, "mode": mode, "name": by_id[tid].name,
                               "model": by_id[tid].model}) for tid, mode in unknown if (tid, mode) not in found]
    with _Progress("feasibility", "task·mode", len(jobs), 0, progress and bool(jobs), leave=False) as bar:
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
MAX_GRID = 10_000  # --param combinations of one method: each is checked by its parameter dataclass first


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


def max_workers() -> int:
    """The most local workers a sweep starts: one per core (a solver holds its core, so more would only
    share them, at ~200 MB each), and two on any machine, so that a command runs the same everywhere."""
    return max(2, default_workers())
