"""Spatial task suites: contour tasks on the seven-joint arms generated from a TOML suite file, for sweeps.

The interface, for a sweep's loader::

    tasks = spatial_suites.generate("suites/spatial.toml")   # list[SpatialTask], in the suite's order
    task.name, task.family, task.arm_name, task.model        # the MJCF text, a self-contained model
    task.task_id                                             # suites.Task's id: the sha256 of the text
    task.arm()                                               # its SpatialArm (mjredund.spatial_task)
    spatial_suites.write_models(tasks, folder)               # folder/<name>.xml, suites.write_models

A task is a sweep's :class:`mjredund.suites.Task` as ``Task(t.name, t.model, 7, t.suite)`` (the same
text, so the same id); ``t.model`` loads with :func:`mjredund.arms.load_any` once written to a file.
:func:`run` returns the :class:`Generation` as well (draws, rejections by reason, seconds). A suite file
(``docs/spatial-suites.md``) gives a seed, a count and families; each family draws every key from a
distribution (a number, ``{uniform = [low, high]}`` or ``{choice = [v1, …]}``): the arm (``"panda"`` or
``"iiwa"``, the arm of models/panda.xml or models/iiwa.xml unchanged), the post's place, size and axis
tilt, the contour's height, stand-off, start, step, length and roll, and up to two distractor
obstacles (spheres, boxes, a second post) besides the table. Every task is drawn in order from
``numpy.random.default_rng(seed)`` and written by text edits of the arm's model file with fixed
formatting, so the same file gives the same models byte for byte.

The home: every configuration of the self-motion set of reference 0 (selfmotion7's closed form, inside
the joint ranges) is measured in both clearance modes; those with both modes' margin (as suites.py's:
the least of each requirement's margin at its d0) of at least ``home_margin`` are the candidates, and the
rule ``random`` draws one uniformly from the suite's stream, ``widest`` takes the clearest, and
``lookahead`` keeps the candidates that :func:`followed` carries through every reference of the contour
inside the joint ranges (the nearest configuration of each next reference's self-motion set, within
:data:`JUMP`) and draws one of those uniformly: the joint ranges, not clearance, end most generated
contours, and a home drawn on clearance alone usually starts where the contour drives a joint out of
range. A draw is thrown away, and redrawn, when the tool at some reference comes within ``home_margin`` of
the table or a distractor, when no home is found (for ``lookahead``: none follows the whole contour), or
when the written model does not load (the loader's reach check);
a family that keeps fewer than one draw in ``suites._MAX_DRAWS_PER_TASK`` is refused. Lengths [m];
angles in the suite file in degrees, in the models in [rad].
"""

from __future__ import annotations

import math
import re
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from scipy.spatial import cKDTree

from mjredund import core_kernels as ck
from mjredund import obstacles, suites
from mjredund import selfmotion7 as s7
from mjredund.core import core_of
from mjredund.errors import MjRedundError, ModelError
from mjredund.model import MAX_CONTOUR_STEPS
from mjredund.requirements import REQUIREMENTS
from mjredund.solvers import optimal7
from mjredund.spatial_task import SpatialArm, SpatialProblem, spatial_arm, tilted_frame
from mjredund.suites import (
    _MAX_DRAWS_PER_TASK,
    MAX_SEED,
    MAX_TASKS,
    Task,
    _apportion,
    _draw,
    _f,
    _integer,
    _name,
    read_spec,
    read_toml,
    write_models,
)
from mjredund.suites import _family as suites_family

MODELS = Path(__file__).resolve().parents[2] / "models"
ARMS = ("panda", "iiwa")  # models/<arm>.xml
HOME_RULES = ("random", "widest", "lookahead")
DISTRACTOR_KINDS = ("sphere", "box", "post")
MAX_DISTRACTORS = 2  # "two at a time": besides the post and the table
SAMPLES = 180  # parameter values (ψ or q7) of the self-motion set searched for a home, 2° apart
_STILL = 1e-9  # [m] a guard whose distance varies less along the self-motion does not move with it
# [rad] the largest joint change from one reference's configuration to the nearest of the next one's
# that still counts as following it: neighbouring samples are ~0.03 rad apart and a 3°
# step moves a joint ~0.1 rad, while the nearest sample of another piece of the set (the followed piece
# left the joint ranges) is usually radians away.
JUMP = 0.5
_LOOKAHEAD_CHUNK = 64  # references whose sets are sampled at once (~5 MB)

# Keys of a family (also valid at the top level, as every family's defaults) and their defaults: the
# Panda's flagship post and contour (models/panda.xml) but 0.45 m straight ahead, the circle 0.4 m up and a
# shorter arc, which the Panda can follow inside its joint ranges (at 0.55 m and 0.3 m it cannot: no home
# gets through), and the home rule that makes tasks feasible.
FAMILY_KEYS: dict[str, Any] = {
    "arm": "panda",
    "post_distance": 0.45,      # [m] from the base's axis to the post's foot, horizontally
    "post_bearing_deg": 0.0,    # direction of the post's foot from the base, from world x
    "post_radius": 0.04,        # [m]
    "post_length": 0.8,         # [m], standing on the table
    "tilt_deg": 0.0,            # the post's (and the circle's) axis from vertical
    "tilt_azimuth_deg": 0.0,    # the way it leans, from the bearing: 0 away from the base, 180 towards it
    "contour_height": 0.4,      # [m] z of the circle's centre
    "standoff": 0.005,          # [m] the tip off the post's surface
    "start_deg": 15.0,          # reference 0's polar angle from the side facing the base
    "step_deg": -3.0,           # polar angle a step (the sign the sense)
    "steps": 40,                # K
    "roll_deg": 0.0,            # the tool's turn about its axis
    "distractors": 0,           # obstacles besides the post and the table, at most MAX_DISTRACTORS
    "distractor_kind": "sphere",
    "distractor_size": 0.04,    # [m] a sphere's radius, a box's half side, a post's radius
    "distractor_gap": 0.06,     # [m] its surface from the tool tip at a drawn reference, about
    "home_margin": 0.005,       # [m] home's clearance beyond both modes' d0; the tool's from the table
    "home": "lookahead",
}
SUITE_KEYS = {"name", "seed", "count", "family"}
# Valid values: (low, high) both inclusive, or the names a key takes.
_RANGES: dict[str, Any] = {
    "arm": ARMS,
    "post_distance": (0.1, 1.5),
    "post_bearing_deg": (-360.0, 360.0),
    "post_radius": (0.005, 0.3),
    "post_length": (0.1, 2.0),
    "tilt_deg": (0.0, 60.0),
    "tilt_azimuth_deg": (-360.0, 360.0),
    "contour_height": (0.0, 2.0),
    "standoff": (0.0, 0.1),
    "start_deg": (-360.0, 360.0),
    "step_deg": (-10.0, 10.0),
    "steps": (1, MAX_CONTOUR_STEPS),
    "roll_deg": (-180.0, 180.0),
    "distractors": (0, MAX_DISTRACTORS),
    "distractor_kind": DISTRACTOR_KINDS,
    "distractor_size": (0.005, 0.3),
    "distractor_gap": (0.0, 0.5),
    "home_margin": (0.0, 0.1),
    "home": HOME_RULES,
}
_WHOLE = {"steps", "distractors"}


@dataclass
class SpatialTask:
    """One generated task: its MJCF text (a self-contained model of ``arm_name``'s arm)."""

    name: str
    family: str
    arm_name: str  # "panda" or "iiwa"; also the model's own name (<mujoco model=…>)
    model: str  # MJCF text
    suite: str
    params: dict[str, Any] = field(default_factory=dict)  # the drawn numbers (suite-file units)

    task_id = Task.task_id  # the same id as a planar task's: the text's hash

    def arm(self) -> SpatialArm:
        return spatial_arm(mujoco.MjModel.from_xml_string(self.model), self.name)


@dataclass(frozen=True)
class Suite:
    """A parsed suite file."""

    name: str
    seed: int
    count: int
    families: tuple[dict[str, Any], ...]  # each with "name", "weight" and every FAMILY_KEYS entry


@dataclass
class Generation(suites.Generation):
    """The tasks of a suite (:class:`SpatialTask` here), how many candidates were drawn and thrown away
    (by reason), per family, and the time."""

    family_draws: Counter = field(default_factory=Counter)  # family name -> its draws, kept or not
    seconds: float = 0.0


# ---------------------------------------------------------------------------------------------- parsing

def read_suite(path: str | Path) -> Suite:
    """Parse and validate a suite file; MjRedundError (one line) naming the file and the key otherwise."""
    path = Path(path)
    doc = read_toml(path)
    where = str(path)
    unknown = set(doc) - SUITE_KEYS - set(FAMILY_KEYS)
    if unknown:
        raise MjRedundError(f"{where}: unknown key '{sorted(unknown)[0]}'; valid: "
                            f"{', '.join(sorted(SUITE_KEYS | set(FAMILY_KEYS)))}")
    name = _name(doc.get("name", path.stem), "'name'", where)
    seed = _integer(doc.get("seed", 0), "seed", where, low=0, high=MAX_SEED)
    count = _integer(doc.get("count", 1), "count", where, low=1, high=MAX_TASKS)
    tables = doc.get("family", [{}])
    if not isinstance(tables, list) or not tables or not all(isinstance(t, dict) for t in tables):
        raise MjRedundError(f"{where}: 'family' must be a non-empty array of tables ([[family]])")
    defaults = {k: doc[k] for k in FAMILY_KEYS if k in doc}
    return Suite(name, seed, count, tuple(_family(i, {**defaults, **t}, where) for i, t in enumerate(tables)))


def _family(index: int, table: dict[str, Any], where: str) -> dict[str, Any]:
    return suites_family(index, table, where, FAMILY_KEYS, _distribution)


def _distribution(spec, key: str, where: str) -> tuple:
    """``("fixed", v)``, ``("uniform", lo, hi)`` or ``("choice", v1, …)``, every value valid for ``key``."""
    valid = _RANGES[key]
    names = isinstance(valid[0], str)

    def check(v):
        if names:
            if v not in valid:
                raise MjRedundError(f"{where}: '{key}' must be one of {', '.join(valid)}, it is {v!r}")
            return v
        whole = key in _WHOLE
        ok = (isinstance(v, int) if whole else isinstance(v, int | float) and math.isfinite(v)) \
            and not isinstance(v, bool)
        if not ok or not valid[0] <= v <= valid[1]:
            kind = "a whole number" if whole else "a number"
            raise MjRedundError(f"{where}: '{key}' must be {kind} in [{valid[0]:g}, {valid[1]:g}], it is {v!r}")
        if key == "step_deg" and v == 0:
            raise MjRedundError(f"{where}: 'step_deg' must not be 0")
        return v if whole else float(v)

    kind, values = read_spec(spec, key, where, check, "a value")
    if kind == "fixed":
        return ("fixed", *values)
    if kind == "uniform":
        if names or key in _WHOLE or len(values) != 2 or values[0] > values[1]:
            raise MjRedundError(f"{where}: '{key}': uniform takes [low, high] with low ≤ high"
                                + (" (use choice for a name or a whole number)" if names or key in _WHOLE else ""))
        if key == "step_deg" and values[0] <= 0 <= values[1]:
            raise MjRedundError(f"{where}: 'step_deg': uniform [low, high] must not contain 0")
        return ("uniform", *values)
    return ("choice", *values)


# ------------------------------------------------------------------------------------------- generation

@dataclass(frozen=True)
class Obstacle:
    """A drawn obstacle geom: its MJCF type, centre [m], MuJoCo size [m] and orientation (quat)."""

    kind: str  # MJCF type: sphere, box or cylinder
    pos: tuple[float, float, float]
    size: tuple[float, ...]
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)


def draw(family: dict[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    """One candidate's numbers (suite-file units), lengths to 0.1 mm and angles to 0.01°, in a fixed order."""
    out = {}
    for key in FAMILY_KEYS:
        value = _draw(family[key], rng)
        if isinstance(value, float):
            value = round(value, 2 if key.endswith("_deg") else 4)
        out[key] = value
    if out["step_deg"] == 0:
        out["step_deg"] = 0.01  # a uniform draw rounded onto 0 goes the positive way
    return out


def _post(d: dict[str, Any]) -> Obstacle:
    """The post standing on the table, its foot at the drawn place, leaning along the tilt."""
    bearing = math.radians(d["post_bearing_deg"])
    foot = np.array([d["post_distance"] * math.cos(bearing), d["post_distance"] * math.sin(bearing), 0.0])
    tilt, azimuth = math.radians(d["tilt_deg"]), bearing + math.radians(d["tilt_azimuth_deg"])
    axis = tilted_frame(tilt, azimuth)[:, 2]
    centre = foot + 0.5 * d["post_length"] * axis
    return Obstacle("cylinder", tuple(centre), (d["post_radius"], 0.5 * d["post_length"]), _quat(tilt, azimuth))


def _quat(tilt: float, azimuth: float) -> tuple[float, float, float, float]:
    """The unit quaternion of tilted_frame(tilt, azimuth), so that MuJoCo's geom frame is the contour's."""
    s = math.sin(0.5 * tilt)
    return (math.cos(0.5 * tilt), -s * math.sin(azimuth), s * math.cos(azimuth), 0.0)


def _numerics(d: dict[str, Any]) -> dict[str, float]:
    """The contour's custom numerics (spatial_task.CONTOUR_NUMBERS) of a draw [m, rad]."""
    bearing = math.radians(d["post_bearing_deg"])
    azimuth = bearing + math.radians(d["tilt_azimuth_deg"])
    # Reference 0 faces the base at start 0: the polar angle (about the tilted axis, from its turned x) of
    # the base's direction from the post.
    towards = np.array([-math.cos(bearing), -math.sin(bearing), 0.0])
    frame = tilted_frame(math.radians(d["tilt_deg"]), azimuth)
    facing = math.atan2(towards @ frame[:, 1], towards @ frame[:, 0])
    out = {"contour_height": d["contour_height"], "contour_alpha0": facing + math.radians(d["start_deg"]),
           "contour_step": math.radians(d["step_deg"]), "contour_steps": d["steps"],
           "contour_standoff": d["standoff"], "contour_roll": math.radians(d["roll_deg"])}
    if d["tilt_deg"]:
        out["contour_tilt"] = math.radians(d["tilt_deg"])
        out["contour_tilt_azimuth"] = azimuth
    return out


def _distractors(d: dict[str, Any], refs: np.ndarray, rng: np.random.Generator) -> list[Obstacle]:
    """``distractors`` obstacles, each near the tool tip at a reference drawn uniformly: its centre
    ``distractor_gap`` + its half extent from the tip in a uniform direction across the tool's axis (a
    second post, standing on the table with the first's length, in a uniform horizontal one)."""
    out = []
    size, gap = d["distractor_size"], d["distractor_gap"]
    for _ in range(d["distractors"]):
        k = int(rng.integers(len(refs)))
        tip = refs[k, :3]
        if d["distractor_kind"] == "post":
            angle = float(rng.uniform(-math.pi, math.pi))
            x, y = tip[:2] + (size + gap) * np.array([math.cos(angle), math.sin(angle)])
            out.append(Obstacle("cylinder", (round(x, 4), round(y, 4), 0.5 * d["post_length"]),
                                (size, 0.5 * d["post_length"])))
            continue
        z = refs[k, 3:].reshape(3, 3)[:, 2]
        u = rng.normal(size=3)
        u -= (u @ z) * z  # beside the tip: not into the post nor onto the tool behind it
        u /= np.linalg.norm(u)
        yaw = float(rng.uniform(-math.pi, math.pi))
        if d["distractor_kind"] == "sphere":
            centre, geom_size, quat = tip + (size + gap) * u, (size,), (1.0, 0.0, 0.0, 0.0)
        else:
            centre, geom_size = tip + (math.sqrt(3.0) * size + gap) * u, (size, size, size)
            quat = (round(math.cos(0.5 * yaw), 6), 0.0, 0.0, round(math.sin(0.5 * yaw), 6))
        out.append(Obstacle("sphere" if d["distractor_kind"] == "sphere" else "box",
                            tuple(round(float(c), 4) for c in centre), geom_size, quat))
    return out


# The arm's model file, cut where a task's parts go (each pattern must match once).
_POST = re.compile(r'[ \t]*<geom name="obstacle"[^>]*/>\n', re.S)
_CUSTOM = re.compile(r"[ \t]*<custom>.*?</custom>\n", re.S)
_KEYFRAME = re.compile(r"[ \t]*<keyframe>.*?</keyframe>\n", re.S)
_COMMENT = re.compile(r"[ \t]*<!--.*?-->[ \t]*\n?", re.S)


@cache
def _template(arm: str) -> str:
    """models/<arm>.xml without its comments (they describe its flagship task), with ``{post}``,
    ``{custom}`` and ``{keyframe}`` where the task's parts go."""
    text = (MODELS / f"{arm}.xml").read_text()
    for pattern, slot in ((_POST, "{post}"), (_CUSTOM, "{custom}"), (_KEYFRAME, "{keyframe}")):
        if len(pattern.findall(text)) != 1:
            raise ModelError(f"models/{arm}.xml: the generator expects one {slot[1:-1]} element")
        text = pattern.sub(slot, text)
    text = _COMMENT.sub("", text.replace("{", "{{").replace("}", "}}"))
    for slot in ("post", "custom", "keyframe"):
        text = text.replace("{{" + slot + "}}", "{" + slot + "}")
    return re.sub(r"\n{3,}", "\n\n", text)


def _geom(name: str, o: Obstacle, rgba: str) -> str:
    quat = "" if o.quat == (1.0, 0.0, 0.0, 0.0) else f' quat="{" ".join(_f(v) for v in o.quat)}"'
    return (f'    <geom name="{name}" type="{o.kind}" pos="{" ".join(_f(v) for v in o.pos)}"{quat} '
            f'size="{" ".join(_f(v) for v in o.size)}" contype="0" conaffinity="1" rgba="{rgba}"/>\n')


def mjcf(name: str, d: dict[str, Any], home: np.ndarray, post: Obstacle, extra: list[Obstacle]) -> str:
    """The task's MJCF text: the arm's model with the drawn post, distractors, contour and home."""
    geoms = _geom("obstacle", post, "0.55 0.55 0.55 1") + "".join(
        _geom(f"obstacle{i}", o, "0.6 0.45 0.35 1") for i, o in enumerate(extra, start=1))
    names = " ".join(["obstacle", *(f"obstacle{i}" for i in range(1, len(extra) + 1)), "table"])
    custom = "".join(f'    <numeric name="{k}" data="{_f(v)}"/>\n' for k, v in _numerics(d).items())
    custom = f'  <custom>\n{custom}    <text name="obstacles" data="{names}"/>\n  </custom>\n'
    q = " ".join(_f(v) for v in home)
    keyframe = f'  <keyframe>\n    <key name="home" qpos="{q}" ctrl="{q}"/>\n  </keyframe>\n'
    head = (f"<!-- {name}: generated by mjredund.spatial_suites from models/{d['arm']}.xml; "
            f"conventions: models/README.md. -->\n")
    return head + _template(d["arm"]).format(post=geoms, custom=custom, keyframe=keyframe)


@cache
def _solver(arm: str):
    """The closed form of the arm's self-motion (its chain is the model file's in every task)."""
    model = mujoco.MjModel.from_xml_path(str(MODELS / f"{arm}.xml"))
    return s7.solver_for(model, "ee")


def _tool_blocked(arm: SpatialArm, refs: np.ndarray, margin: float) -> bool:
    """Whether the tool capsule, where each reference puts it, comes within ``margin`` of an obstacle
    other than the post it rides on."""
    model = arm.model
    g, site = arm.tool_geom_id, arm.ee_site_id
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, model.geom_quat[g])
    half = model.geom_size[g, 1] * rot.reshape(3, 3)[:, 2]
    site_rot = np.empty(9)
    mujoco.mju_quat2Mat(site_rot, model.site_quat[site])
    # The capsule's ends in the tool's (site ee's) frame: both are on the last body.
    ends = [site_rot.reshape(3, 3).T @ (model.geom_pos[g] + s * half - model.site_pos[site]) for s in (-1.0, 1.0)]
    post = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "obstacle")
    others = [o for o in arm.obstacles if o.geom_id != post]
    for ref in refs:
        r = ref[3:].reshape(3, 3)
        a, b = (ref[:3] + r @ e for e in ends)
        if any(obstacles.segment_distance(o, a, b, float(model.geom_size[g, 0]))[0] < margin for o in others):
            return True
    return False


def _guard_distances(arm: SpatialArm, q: np.ndarray) -> dict[str, np.ndarray]:
    """Each guard's distance to each obstacle [m] at configurations ``q (N, 7)``, ``(N, G)``, by guard noun
    ("CCP", "link"), by the solvers' compiled kernels (core_of): the numpy reference is ~100× slower."""
    out = {}
    for r in REQUIREMENTS.values():
        core = core_of(SpatialProblem(arm, clearance=r))
        w = ck.core_work(core)
        rows = []
        for qi in q:
            ck.pose_into(core, np.ascontiguousarray(qi), w)
            ck.guard_distances_into(core, w)
            rows.append(np.array(w.d))
        out[r.guard.noun] = np.array(rows).reshape(len(q), -1)
    return out


def _margins(d: dict[str, np.ndarray], keep: dict[str, np.ndarray] | None = None) -> np.ndarray:
    """Both modes' least margin at their d0 [m] (Requirement.margin) from :func:`_guard_distances`,
    ``(N,)``; with ``keep`` (noun → column mask) over those columns only."""
    least = {noun: (v if keep is None else v[:, keep[noun]]).min(axis=1, initial=np.inf) for noun, v in d.items()}
    margins = []
    for r in REQUIREMENTS.values():
        links = least["link"] - r.link_need(r.d0).value
        margins.append(links if r.guards_links else np.minimum(least["CCP"] - r.d0, links))
    return np.minimum.reduce(margins)


def _spare(arm: SpatialArm, q: np.ndarray) -> np.ndarray:
    """Both modes' least margin at their d0 [m] at configurations ``q (N, 7)``, ``(N,)``."""
    return _margins(_guard_distances(arm, q))


def choose_home(arm: SpatialArm, d: dict[str, Any], rng: np.random.Generator) -> tuple[np.ndarray | None, str | None]:
    """(The home, None) by the module docstring's rule on the self-motion set of reference 0, or (None, why
    there is none). ``widest`` ranks by the guards the self-motion moves: the hand's distances are the same
    all along it (the tool's pose fixes them) and would tie every configuration."""
    refs = arm.contour.references()
    solver = _solver(d["arm"])
    motion = solver.self_motion(refs[0, :3], refs[0, 3:].reshape(3, 3), SAMPLES)
    if not len(motion.q):
        return None, "no clear home"
    dist = _guard_distances(arm, motion.q)
    clear = np.flatnonzero(_margins(dist) >= d["home_margin"])
    if not len(clear):
        return None, "no clear home"
    if d["home"] == "lookahead":
        clear = clear[followed(solver, refs, motion, clear) == len(refs) - 1]
        if not len(clear):
            return None, "no home through the contour"
    if d["home"] in ("random", "lookahead"):
        return motion.q[int(clear[int(rng.integers(len(clear)))])], None
    moving = {noun: np.ptp(v, axis=0) > _STILL for noun, v in dist.items()}
    return motion.q[int(clear[int(np.argmax(_margins(dist, moving)[clear]))])], None


def followed(solver, refs: np.ndarray, motion: s7.SelfMotion, start: np.ndarray) -> np.ndarray:
    """How many steps of the contour each configuration ``motion.q[start]`` (of reference 0's set) follows
    inside the joint ranges, ``(len(start),)``: at each step the nearest configuration (largest joint
    change) of the next reference's set, on any branch (the Panda's shoulder and wrist signs flip along
    ordinary motions, where its branches meet), while that change is at most :data:`JUMP`.
    Clearance is not asked: the joint ranges are what ends most generated contours."""
    q = motion.q[start]
    reached = np.zeros(len(start), dtype=int)
    alive = np.ones(len(start), dtype=bool)
    grid = solver.grid(SAMPLES)
    for first in range(1, len(refs), _LOOKAHEAD_CHUNK):
        chunk = refs[first:first + _LOOKAHEAD_CHUNK]
        sets, inside = optimal7.sampled_sets(solver, chunk[:, :3], chunk[:, 3:].reshape(-1, 3, 3), grid)
        for k, (states, ok) in enumerate(zip(sets, inside, strict=True), start=first):
            there = states[ok]
            if not len(there):
                return reached
            rows = np.flatnonzero(alive)
            change, nearest = cKDTree(there).query(q[rows], p=np.inf)  # the largest joint change
            near = change <= JUMP
            q[rows[near]] = there[nearest[near]]
            alive[rows[~near]] = False
            if not alive.any():
                return reached
            reached[alive] = k
    return reached


def home_violation(arm: SpatialArm, home: np.ndarray) -> str | None:
    """Why ``home`` does not start the arm's contour in some clearance mode (spatial_task's check of the
    task at reference 0: pose, range, clearance at the mode's d0), or None."""
    for name in REQUIREMENTS:
        found = SpatialProblem(arm, clearance=name).first_violation(np.stack([home, home]), first_step=0,
                                                                    partial=True)
        if found is not None:
            return f"{name}: {found.message}"
    return None


def _candidate(name: str, d: dict[str, Any], rng: np.random.Generator) -> tuple[str | None, str | None]:
    """(The task's MJCF text, None), or (None, why it was thrown away)."""
    post = _post(d)
    placeholder = _flagship_home(d["arm"])
    # The contour and the tool's clearance depend on the geometry only: measured before the home.
    try:
        draft = spatial_arm(mujoco.MjModel.from_xml_string(mjcf(name, d, placeholder, post, [])),
                            name, check_home=False)
    except ModelError:
        return None, "post or contour out of shape"
    refs = draft.contour.references()
    extra = _distractors(d, refs, rng)
    arm = spatial_arm(mujoco.MjModel.from_xml_string(mjcf(name, d, placeholder, post, extra)), name,
                      check_home=False) if extra else draft
    if _tool_blocked(arm, refs, d["home_margin"]):
        return None, "tool blocked by the table or a distractor"
    home, why = choose_home(arm, d, rng)
    if home is None:
        return None, why
    text = mjcf(name, d, home, post, extra)
    try:
        final = spatial_arm(mujoco.MjModel.from_xml_string(text), name)
    except ModelError:
        return None, "out of reach"
    if home_violation(final, final.home) is not None:
        return None, "no clear home"
    return text, None


@cache
def _flagship_home(arm: str) -> np.ndarray:
    """The model file's home: inside the joint ranges, a placeholder until the task's home is chosen."""
    model = mujoco.MjModel.from_xml_path(str(MODELS / f"{arm}.xml"))
    return model.key_qpos[0].copy()


def run(path: str | Path, progress: Callable[[str], None] | None = None) -> Generation:
    """The suite's tasks and how they were drawn (:class:`Generation`); MjRedundError for a bad file or a
    family that almost never yields a task. ``progress`` gets a line now and then (suites.Progress)."""
    suite = read_suite(path)
    start = time.perf_counter()
    gen = Generation([])
    rng = np.random.default_rng(suite.seed)
    counts = _apportion(suite.count, [f["weight"] for f in suite.families])
    tell = suites.Progress(progress, suite.name, suite.count)
    for fam, want in zip(suite.families, counts, strict=True):
        kept = 0
        while kept < want:
            tell(gen)
            gen.draws += 1
            gen.family_draws[fam["name"]] += 1
            if gen.draws > _MAX_DRAWS_PER_TASK * (len(gen.tasks) + 1):
                raise MjRedundError(f"suite '{suite.name}': family '{fam['name']}' yields almost no usable "
                                    f"task ({dict(gen.rejected)} of {gen.draws} draws thrown away)")
            d = draw(fam, rng)
            name = f"{suite.name}-{len(gen.tasks) + 1:03d}-{fam['name']}"
            text, why = _candidate(name, d, rng)
            if text is None:
                gen.rejected[why] += 1
                continue
            gen.tasks.append(SpatialTask(name, fam["name"], d["arm"], text, suite.name, d))
            kept += 1
    gen.seconds = time.perf_counter() - start
    return gen


def generate(path: str | Path) -> list[SpatialTask]:
    """The tasks of the suite file ``path``, in order (:func:`run` for the counts and the time)."""
    return run(path).tasks


__all__ = ["ARMS", "FAMILY_KEYS", "Generation", "SpatialTask", "Suite", "generate", "read_suite", "run",
           "write_models"]
