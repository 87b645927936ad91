"""Joint paths and executed motions as files: read anyone's path for the verifier, write and re-read a rollout.

A joint path is one configuration per reference k = 0 … K, ``(K + 1, n)`` [rad], in any of

- CSV: a header ``joint1,…,jointN`` (the model's joints, in order), then one row per reference;
- ``.npy``: the array itself; ``.npz``: the array ``joint_references``;
- ``.json``: a result record of this project (``joint_references``).

:func:`read_path` refuses, with one line naming the row and column, a wrong header or column count, a cell
that is not a finite number, a row count other than the model's K + 1, and a row 0 other than the home pose.

The executed motion (``run.py --trajectory``): an ``.npz`` holding every physics step's ``time``, ``qpos``,
``qvel``, ``ctrl``, the ``tool_pose``, the ``link_distances`` and link–obstacle ``contacts`` of every link,
and per step the ``min_link_distance`` (links 1 … n−1) and ``contact_count``; with them the tracked
``q_refs``, ``step_time`` [s], ``timestep`` [s], ``interpolation``, ``clearance_mode`` and the model's
``model_sha256``. :func:`read_executed` refuses a file for another model and recomputes, with MuJoCo, the
tool pose, distances and contacts from the recorded ``qpos``: a file whose figures do not follow from its
motion is refused, so the verdict on it is MuJoCo's, not the file's.
"""

from __future__ import annotations

import csv
import json
import math
import time
import zipfile
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from mjredund import simulate
from mjredund.clearance import MujocoProbe
from mjredund.errors import MjRedundError
from mjredund.files import write_atomically
from mjredund.model import Arm
from mjredund.results import model_sha256
from mjredund.task import CLEARANCE_MODES

HOME_TOL = 1e-6  # [rad] row 0 against the model's home pose (a path printed with 7 digits passes)
FIGURE_TOL = 1e-9  # [m, rad] recorded figures against MuJoCo's recomputation
FORMAT = "mjredund-executed-1"
SUFFIXES = (".csv", ".npy", ".npz", ".json")


def joint_names(arm: Arm) -> list[str]:
    return [f"joint{i + 1}" for i in range(arm.n)]


def read_path(path: str | Path, arm: Arm) -> np.ndarray:
    """The joint path in file ``path`` for ``arm``, ``(K + 1, n)`` [rad], checked (module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise MjRedundError(f"trajectory file not found: {path}")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        q = _read_csv(path, arm)
    elif suffix in (".npy", ".npz"):
        q = _read_numpy(path, arm)
    elif suffix == ".json":
        q = _read_record(path, arm)
    else:
        raise MjRedundError(f"{path}: unknown trajectory format '{path.suffix}'; use one of {', '.join(SUFFIXES)}")
    return check_path(q, arm, str(path), whole=True)


def check_path(q: np.ndarray, arm: Arm, source: str, whole: bool) -> np.ndarray:
    """``q`` as a float array for ``arm``: shape, finite cells, row 0 at home and (``whole``) K + 1 rows."""
    names = joint_names(arm)
    if q.ndim != 2 or q.shape[1] != arm.n:
        raise MjRedundError(f"{source}: a path must have shape (K + 1, {arm.n}) for this model, it has {q.shape}")
    bad = ~np.isfinite(q)
    if bad.any():
        k, j = (int(v) for v in np.argwhere(bad)[0])
        raise MjRedundError(f"{source}: row {k}, column {names[j]}: {q[k, j]} is not a finite angle")
    big_k = arm.contour_steps
    if whole and len(q) != big_k + 1:
        more = "missing" if len(q) < big_k + 1 else "extra"
        raise MjRedundError(f"{source}: {len(q)} rows, the model's contour needs {big_k + 1} (k = 0 … {big_k}): "
                            f"{abs(len(q) - big_k - 1)} {more}")
    if not whole and not 2 <= len(q) <= big_k + 1:
        raise MjRedundError(f"{source}: {len(q)} references; the model's contour has 2 … {big_k + 1}")
    off = np.abs(q[0] - arm.home)
    if off.max() > HOME_TOL:
        j = int(np.argmax(off))
        raise MjRedundError(f"{source}: row 0, column {names[j]}: {q[0, j]:.9g} rad is not the model's home pose "
                            f"({arm.home[j]:.9g} rad)")
    return q


def _read_csv(path: Path, arm: Arm) -> np.ndarray:
    names = joint_names(arm)
    rows: list[list[float]] = []
    try:
        with path.open(newline="", encoding="utf-8-sig") as f:  # a spreadsheet may write a BOM
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None:
                raise MjRedundError(f"{path}: empty file; line 1 must be the header {','.join(names)}")
            header = [h.strip() for h in header]
            if header != names:
                raise MjRedundError(f"{path}: line 1 must be the header {','.join(names)}, it is {','.join(header)}")
            for line in reader:
                k = len(rows)
                where = f"{path}: line {reader.line_num} (row {k})"
                if not line or all(not c.strip() for c in line):
                    raise MjRedundError(f"{where}: empty row")
                if len(line) != arm.n:
                    raise MjRedundError(f"{where}: {len(line)} columns, the header has {arm.n}")
                if k > arm.contour_steps:  # more than K + 1 rows: stop reading, whatever the file's size
                    raise MjRedundError(f"{path}: more than {arm.contour_steps + 1} rows, the model's contour "
                                        f"needs {arm.contour_steps + 1} (k = 0 … {arm.contour_steps})")
                rows.append([_cell(c, f"{where}, column {names[j]}") for j, c in enumerate(line)])
    except UnicodeDecodeError:
        raise MjRedundError(f"{path}: not a text file") from None
    except csv.Error as exc:
        raise MjRedundError(f"{path}: not a CSV file ({exc})") from None
    return np.array(rows, dtype=float).reshape(len(rows), arm.n)


def _cell(text: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise MjRedundError(f"{where}: '{text.strip()}' is not a number") from None
    if not math.isfinite(value):
        raise MjRedundError(f"{where}: {text.strip()} is not a finite angle")
    return value


def _numeric(value: Any, source: str) -> np.ndarray:
    arr = np.asarray(value)
    if arr.dtype.kind not in "iuf":
        raise MjRedundError(f"{source}: the path must be an array of numbers, it holds {arr.dtype}")
    return arr.astype(float)


def _read_numpy(path: Path, arm: Arm) -> np.ndarray:
    try:
        loaded = np.load(path, allow_pickle=False)
        if isinstance(loaded, np.ndarray):
            return _numeric(loaded, str(path))
        with loaded:  # an .npz is read lazily: its arrays load (and may fail) in here
            if "joint_references" not in loaded.files:
                raise MjRedundError(f"{path}: no array 'joint_references' (it holds "
                                    f"{', '.join(loaded.files) or 'none'})")
            return _numeric(loaded["joint_references"], f"{path}: joint_references")
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        if isinstance(exc, MjRedundError):
            raise
        raise MjRedundError(f"{path}: not a numpy file ({_first_line(exc)})") from None


def _first_line(exc: BaseException) -> str:
    return str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__


def _read_record(path: Path, arm: Arm) -> np.ndarray:
    try:
        record = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MjRedundError(f"{path}: not a JSON file ({exc})") from None
    if isinstance(record, list):
        raise MjRedundError(f"{path}: holds {len(record)} records; verify one record at a time")
    if not isinstance(record, dict) or "joint_references" not in record:
        raise MjRedundError(f"{path}: not a result record (no 'joint_references')")
    sha = record.get("model_sha256")
    if sha is not None and sha != model_sha256(arm):
        raise MjRedundError(f"{path}: the record was made with another model (sha256 {str(sha)[:12]}…, "
                            f"{arm.path} has {str(model_sha256(arm))[:12]}…)")
    rows = record["joint_references"]
    if not isinstance(rows, list) or not all(isinstance(r, list) for r in rows):
        raise MjRedundError(f"{path}: joint_references must be a list of rows")
    names = joint_names(arm)
    for k, row in enumerate(rows):
        if len(row) != arm.n:
            raise MjRedundError(f"{path}: row {k} has {len(row)} columns, the model has {arm.n} joints")
        for j, v in enumerate(row):
            if not isinstance(v, int | float) or isinstance(v, bool):
                raise MjRedundError(f"{path}: row {k}, column {names[j]}: {v!r} is not a number")
    return np.array(rows, dtype=float).reshape(len(rows), arm.n)


def recorded_clearance(path: str | Path) -> str | None:
    """The clearance mode a JSON record or an executed-motion ``.npz`` was made in; None for other files
    or when it cannot be read (reading the file proper reports why)."""
    path = Path(path)
    try:
        if path.suffix.lower() == ".json":
            record = json.loads(path.read_text())
            mode = record.get("clearance_mode") if isinstance(record, dict) else None
        elif path.suffix.lower() == ".npz":
            with np.load(path, allow_pickle=False) as f:
                mode = str(f["clearance_mode"]) if "clearance_mode" in f.files else None
        else:
            return None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile):
        return None
    return mode if mode in CLEARANCE_MODES else None


def write_path_csv(path: str | Path, arm: Arm, q: np.ndarray) -> Path:
    """Write the path ``q`` ``(K + 1, n)`` as CSV with the header, every angle to the last bit."""
    lines = [",".join(joint_names(arm))] + [",".join(repr(float(v)) for v in row) for row in np.asarray(q)]
    text = "\n".join(lines) + "\n"
    return write_atomically(path, lambda tmp: tmp.write_text(text))


def write_executed(path: str | Path, arm: Arm, rollout: simulate.Rollout, clearance_mode: str) -> Path:
    """Write the executed motion of ``rollout`` as an ``.npz`` (module docstring), whole or not at all."""
    n = arm.n
    arrays = {
        "format": np.array(FORMAT),
        "time": rollout.time, "qpos": rollout.qpos, "qvel": rollout.qvel, "ctrl": rollout.ctrl,
        "tool_pose": rollout.tool_pose, "link_distances": rollout.link_distances, "contacts": rollout.contacts,
        "min_link_distance": rollout.link_distances[:, : n - 1].min(axis=1),
        "contact_count": rollout.contacts[:, : n - 1].sum(axis=1),
        "q_refs": rollout.q_refs, "step_time": np.array(rollout.step_time), "timestep": np.array(rollout.timestep),
        "interpolation": np.array(simulate.INTERPOLATION), "clearance_mode": np.array(clearance_mode),
        "model_sha256": np.array(model_sha256(arm) or ""),
    }

    def write(tmp: Path) -> None:
        with tmp.open("wb") as f:  # a file object: np.savez would append .npz to a name
            np.savez_compressed(f, **arrays)

    return write_atomically(path, write)


_KEYS = {"time": 1, "qpos": 2, "qvel": 2, "ctrl": 2, "tool_pose": 2, "link_distances": 2, "contacts": 2,
         "min_link_distance": 1, "contact_count": 1, "q_refs": 2, "step_time": 0, "timestep": 0,
         "interpolation": 0, "model_sha256": 0, "format": 0}


def read_executed(path: str | Path, arm: Arm) -> simulate.Rollout:
    """The executed motion in ``path`` as a Rollout for ``arm``, its figures recomputed by MuJoCo.

    Refuses (MjRedundError) a file that is not one, is for another model (sha256), uses another
    interpolation, has inconsistent shapes or times, or whose recorded figures differ from MuJoCo's.
    """
    path = Path(path)
    if not path.is_file():
        raise MjRedundError(f"executed-motion file not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as f:
            missing = [k for k in _KEYS if k not in f.files]
            if missing:
                raise MjRedundError(f"{path}: not an executed motion of this project (no {', '.join(missing)})")
            data = {k: f[k] for k in _KEYS}
    except (OSError, ValueError, EOFError, AttributeError, zipfile.BadZipFile) as exc:
        if isinstance(exc, MjRedundError):
            raise
        raise MjRedundError(f"{path}: not an executed-motion .npz ({_first_line(exc)})") from None
    for key, ndim in _KEYS.items():
        if data[key].ndim != ndim:
            raise MjRedundError(f"{path}: '{key}' must have {ndim} dimension(s), it has {data[key].ndim}")
    if str(data["format"]) != FORMAT:
        raise MjRedundError(f"{path}: format '{data['format']}', this verifier reads '{FORMAT}'")
    sha = model_sha256(arm)
    if str(data["model_sha256"]) != (sha or ""):
        raise MjRedundError(f"{path} was recorded with another model (sha256 {str(data['model_sha256'])[:12]}…, "
                            f"{arm.path} has {(sha or 'none')[:12]}…)")
    if str(data["interpolation"]) != simulate.INTERPOLATION:
        raise MjRedundError(f"{path}: interpolation '{data['interpolation']}', this verifier grades "
                            f"'{simulate.INTERPOLATION}'")
    q_refs = check_path(_numeric(data["q_refs"], f"{path}: q_refs"), arm, f"{path}: q_refs", whole=False)
    h = float(arm.model.opt.timestep)
    step_time = simulate.check_step_time(float(data["step_time"]), h)
    if float(data["timestep"]) != h:
        raise MjRedundError(f"{path}: recorded at a {float(data['timestep']):g} s timestep, the model's is {h:g} s")
    t = data["time"].astype(float)
    n_steps = max(1, round((len(q_refs) - 1) * step_time / h))
    if len(t) != n_steps + 1 or not np.allclose(t, np.arange(n_steps + 1) * h, rtol=0, atol=1e-9):
        raise MjRedundError(f"{path}: 'time' must be the {n_steps + 1} physics steps 0, {h:g}, … s of "
                            f"{len(q_refs) - 1} references at {step_time:g} s")
    shapes = {"qpos": arm.n, "qvel": arm.n, "ctrl": arm.n, "tool_pose": 3, "link_distances": arm.n, "contacts": arm.n}
    for key, cols in shapes.items():
        if data[key].shape != (len(t), cols):
            raise MjRedundError(f"{path}: '{key}' must have shape ({len(t)}, {cols}), it has {data[key].shape}")
    for key in ("min_link_distance", "contact_count"):
        if data[key].shape != (len(t),):
            raise MjRedundError(f"{path}: '{key}' must have shape ({len(t)},), it has {data[key].shape}")
    qpos = _numeric(data["qpos"], f"{path}: qpos")
    if not np.all(np.isfinite(qpos)):
        raise MjRedundError(f"{path}: qpos has a value that is not finite at sample "
                            f"{int(np.argmax(~np.all(np.isfinite(qpos), axis=1)))}")
    if np.abs(qpos[0] - q_refs[0]).max() > 0:
        raise MjRedundError(f"{path}: qpos at t = 0 is not q_refs[0] (the rollout starts at rest there)")

    start = time.perf_counter()
    pose, dist, contacts = replay(arm, qpos)
    n = arm.n
    recorded = {"tool_pose": (pose, data["tool_pose"]), "link_distances": (dist, data["link_distances"]),
                "contacts": (contacts, data["contacts"]),
                "min_link_distance": (dist[:, : n - 1].min(axis=1), data["min_link_distance"]),
                "contact_count": (contacts[:, : n - 1].sum(axis=1), data["contact_count"])}
    for key, (mine, theirs) in recorded.items():
        diff = np.abs(np.asarray(theirs, dtype=float) - mine)
        if not np.all(diff <= FIGURE_TOL):  # NaN in the file counts as a mismatch
            i = int(np.argmax(~(diff <= FIGURE_TOL).reshape(len(t), -1).all(axis=1)))
            raise MjRedundError(f"{path}: recorded '{key}' at t = {t[i]:.3f} s is not what MuJoCo computes from "
                                f"its qpos ({np.asarray(theirs)[i].tolist()} against {mine[i].tolist()})")
    return simulate.Rollout(
        q_refs=q_refs, step_time=step_time, time=t, qpos=qpos, ctrl=data["ctrl"].astype(float), tool_pose=pose,
        link_distances=dist, contacts=contacts, wall_time=time.perf_counter() - start,
        qvel=data["qvel"].astype(float),
    )


def replay(arm: Arm, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """MuJoCo's tool pose ``(T, 3)``, link distances ``(T, n)`` and link contacts ``(T, n)`` at each ``qpos``
    ``(T, n)``: kinematics and collision detection (``mj_fwdPosition``), as the rollout's forward pass."""
    probe = MujocoProbe(arm)
    data = mujoco.MjData(arm.model)
    pose = np.empty((len(qpos), 3))
    dist = np.empty((len(qpos), arm.n))
    contacts = np.zeros((len(qpos), arm.n), dtype=int)
    for i, q in enumerate(qpos):
        data.qpos[arm.qpos_adr] = q
        mujoco.mj_fwdPosition(arm.model, data)
        pose[i], dist[i], contacts[i] = simulate.sample_figures(probe, data)
    return pose, dist, contacts
