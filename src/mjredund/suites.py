"""Task suites: contour tasks generated from a TOML suite file, or read from MJCF files, for sweeps.

A suite file (``docs/suites.md``) gives a seed, a count and distributions for the arm, the obstacle and
the contour; :func:`generate` draws the tasks in order from ``numpy.random.default_rng(seed)`` and writes
each as MJCF text with fixed formatting, so the same file gives the same models byte for byte. Every
model follows ``models/README.md`` and is validated by the loader. Lengths in [m]; angles in the suite
file in degrees, in the models in [rad].
"""

from __future__ import annotations

import hashlib
import math
import time
import tomllib
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mjredund import kinematics, selfmotion
from mjredund.cli_support import one_line
from mjredund.errors import MjRedundError, ModelError
from mjredund.files import read_text
from mjredund.model import MAX_CONTOUR_STEPS, Arm, load_arm_from_string
from mjredund.requirements import REQUIREMENTS
from mjredund.task import pose_error, references, wrap_angle

LINK_RADIUS = 0.005  # [m] capsule radius of every link (models/README.md)
OBSTACLE_HALF_HEIGHT = 0.1  # [m]
_HOME_GRID = 720  # θ1 samples over a full turn on each elbow branch (n = 4)
_HOME_STARTS = 200  # random starts of the Gauss–Newton home search (n > 4)
_HOME_ITERATIONS = 30
_HOME_POSE_TOL = 1e-12  # [m, rad] the home meets the start pose to rounding
_MAX_DRAWS_PER_TASK = 1000  # a family that yields fewer than 1 task in this many draws is refused
_PROGRESS_FIRST, _PROGRESS_EVERY = 1.0, 5.0  # [s] to the first progress line of a generation, then between

# Keys of a family (also valid at the top level of a suite file, as every family's defaults).
FAMILY_KEYS = {
    "joints": 4,                       # number of joints n ≥ 4
    "link_length": 0.11,               # [m] each of links 1 … n−1
    "tool_length": 0.05,               # [m] link n, joint n to the tool tip
    "obstacle_radius": 0.03,           # [m]
    "obstacle_distance": 0.6,          # obstacle centre from the base, in units of links 1 … n−1's reach
    "obstacle_bearing_deg": 0.0,       # direction of the obstacle centre from the base
    "contour_start_deg": 0.0,          # α0: where on the contour the tool starts
    "tool_angle_deg": 0.0,             # tool direction less the inward normal of the contour (0: radial)
    "ccp_position": 0.5,               # CCP place along its link, as a fraction of the link's length
    "home_margin": 0.005,              # [m] home's clearance beyond both modes' d0
    "home": "random",                  # random: any clear configuration; widest: the clearest one
}
HOME_RULES = ("random", "widest")
SUITE_KEYS = {"name", "seed", "count", "feasible_only", "models", "contour_steps", "contour_step_deg",
              "family", "train_fraction"}
MIN_JOINTS = 4
MAX_NAME = 64  # characters of a suite's or a family's name
_NOT_IN_NAMES = "/\\\"<>&|`"  # path separators, markup and table cells: a name is also a file and a label
MAX_SEED = 2**63 - 1  # fits the results database
MAX_TASKS = 10_000  # generated tasks of one suite: ~10 kB of MJCF each, kept in memory and in the database
SPLITS = ("train", "test")
DEFAULT_TRAIN_FRACTION = 0.5


def split_of(task_id: str, train_fraction: float = DEFAULT_TRAIN_FRACTION) -> str:
    """"train" or "test": the task's split, from its id alone (the first 16 hex digits as a number below
    ``train_fraction``·2⁶⁴ is "train"), so a task keeps its split whatever other tasks a sweep holds, on
    every machine."""
    return SPLITS[0] if int(task_id[:16], 16) < train_fraction * 2**64 else SPLITS[1]


@dataclass
class Task:
    """One contour task: its MJCF text and, where known, its feasibility in each clearance mode."""

    name: str
    model: str  # MJCF text
    n_joints: int
    suite: str | None = None
    # Per mode: whether any path meets the mode's requirement, and the least Σ|Δθ| [rad] of one.
    feasible: dict[str, bool] = field(default_factory=dict)
    optimum: dict[str, float | None] = field(default_factory=dict)
    spatial_arm: str | None = None  # a spatial arm's model name (<mujoco model=…>); None: the planar arm
    train_fraction: float = DEFAULT_TRAIN_FRACTION  # its suite file's, which decides its split
    # method -> why it cannot run on the task (None: it can); asked once, the model is compiled for it.
    _why_not: dict[str, str | None] = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def task_id(self) -> str:
        return hashlib.sha256(self.model.encode()).hexdigest()

    @property
    def split(self) -> str:
        """"train" or "test" (:func:`split_of`)."""
        return split_of(self.task_id, self.train_fraction)

    def arm(self):
        """The task's planar :class:`~mjredund.model.Arm` or :class:`~mjredund.spatial_task.SpatialArm`."""
        return arm_from_text(self.model, self.name)

    def why_not(self, method: str) -> str | None:
        """Why ``method`` cannot run on the task (:func:`mjredund.arms.why_not`), in words; None where it can."""
        if method not in self._why_not:
            from mjredund.arms import problem_for, why_not

            self._why_not[method] = why_not(method, problem_for(self.arm()))
        return self._why_not[method]


@dataclass(frozen=True)
class Suite:
    """A parsed suite file."""

    name: str
    seed: int
    count: int
    feasible_only: bool
    models: tuple[Path, ...]
    contour_steps: int
    contour_step: float  # [rad]
    families: tuple[dict[str, Any], ...]  # each with "name", "weight" and every FAMILY_KEYS entry
    train_fraction: float = DEFAULT_TRAIN_FRACTION  # of its tasks' ids in the training split (split_of)


@dataclass
class Generation:
    """The tasks of a suite and how many candidates were thrown away, by reason."""

    tasks: list[Task]
    draws: int = 0
    rejected: Counter = field(default_factory=Counter)

    @property
    def rejected_fraction(self) -> float:
        return sum(self.rejected.values()) / self.draws if self.draws else 0.0


# ---------------------------------------------------------------------------------------------- parsing

def read_toml(path: Path) -> dict[str, Any]:
    """A suite file's TOML document; MjRedundError (one line) for a file that cannot be read or parsed."""
    text = read_text(path, "suite file")
    try:
        return tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError, or an integer tomllib cannot convert
        raise MjRedundError(f"{path}: not valid TOML: {one_line(exc)}") from None


def read_suite(path: str | Path) -> Suite:
    """Parse and validate a suite file; MjRedundError naming the file and the key otherwise."""
    path = Path(path)
    doc = read_toml(path)
    where = str(path)
    unknown = set(doc) - SUITE_KEYS - set(FAMILY_KEYS)
    if unknown:
        raise MjRedundError(f"{where}: unknown key '{sorted(unknown)[0]}'; valid: "
                            f"{', '.join(sorted(SUITE_KEYS | set(FAMILY_KEYS)))}")
    name = _name(doc.get("name", path.stem), "'name'", where)
    seed = _integer(doc.get("seed", 0), "seed", where, low=0, high=MAX_SEED)
    models = doc.get("models", [])
    if not isinstance(models, list) or not all(isinstance(m, str) for m in models):
        raise MjRedundError(f"{where}: 'models' must be a list of MJCF file paths (relative to the suite file)")
    has_families = "family" in doc or any(k in doc for k in FAMILY_KEYS)
    count = _integer(doc.get("count", 1 if has_families else 0), "count", where, low=0)
    if count > MAX_TASKS:
        raise MjRedundError(f"{where}: 'count' = {count} is above the {MAX_TASKS} tasks a suite may generate")
    if count == 0 and not models:
        raise MjRedundError(f"{where}: the suite has no tasks: give 'count' ≥ 1 or 'models'")
    feasible_only = doc.get("feasible_only", False)
    if not isinstance(feasible_only, bool):
        raise MjRedundError(f"{where}: 'feasible_only' must be true or false, it is {feasible_only!r}")
    steps = _integer(doc.get("contour_steps", 120), "contour_steps", where, low=1, high=MAX_CONTOUR_STEPS)
    step_deg = _number(doc.get("contour_step_deg", 3.0), "contour_step_deg", where)
    if step_deg == 0 or abs(step_deg) > 10:
        raise MjRedundError(f"{where}: 'contour_step_deg' must be a non-zero angle of at most 10°, "
                            f"it is {step_deg!r}")
    defaults = {k: doc[k] for k in FAMILY_KEYS if k in doc}
    tables = doc.get("family", [{}] if count else [])
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise MjRedundError(f"{where}: 'family' must be an array of tables ([[family]])")
    families = tuple(_family(i, {**defaults, **t}, where) for i, t in enumerate(tables))
    if count and not families:
        raise MjRedundError(f"{where}: 'count' = {count} needs at least one [[family]]")
    paths = tuple((path.parent / m).resolve() for m in models)
    for m in paths:
        if not m.is_file():
            raise MjRedundError(f"{where}: model file not found: {m}")
    fraction = _number(doc.get("train_fraction", DEFAULT_TRAIN_FRACTION), "train_fraction", where)
    if not 0 < fraction < 1:
        raise MjRedundError(f"{where}: 'train_fraction' must be in (0, 1), it is {fraction!r}")
    return Suite(name, seed, count, feasible_only, paths, steps, math.radians(step_deg), families, fraction)


def _integer(value, key, where, low, high=None) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < low or (high is not None and value > high):
        bound = f"≥ {low}" if high is None else f"in [{low}, {high}]"
        raise MjRedundError(f"{where}: '{key}' must be a whole number {bound}, it is {value!r}")
    return value


def _name(value, key: str, where: str) -> str:
    """A suite's or a family's name, which goes into every task's name, its model file and the report."""
    if (not isinstance(value, str) or not 1 <= len(value) <= MAX_NAME
            or any(c in _NOT_IN_NAMES or not c.isprintable() for c in value)):
        raise MjRedundError(f"{where}: {key} must be a plain name of 1 to {MAX_NAME} printable characters "
                            f"without any of {' '.join(_NOT_IN_NAMES)}, it is {str(value)[:80]!r}")
    return value


def _number(value, key, where) -> float:
    if not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(value):
        raise MjRedundError(f"{where}: '{key}' must be a number, it is {value!r}")
    return float(value)


# Valid range of every family key: (low, high), both inclusive.
_RANGES = {
    "joints": (MIN_JOINTS, 12),
    "link_length": (0.01, 2.0),
    "tool_length": (0.011, 1.0),
    "obstacle_radius": (0.005, 1.0),
    "obstacle_distance": (0.05, 1.0),
    "obstacle_bearing_deg": (-360.0, 360.0),
    "contour_start_deg": (-360.0, 360.0),
    "tool_angle_deg": (-80.0, 80.0),
    "ccp_position": (0.0, 1.0),
    "home_margin": (0.0, 0.1),
}


def _family(index: int, table: dict[str, Any], where: str, keys: dict[str, Any] | None = None,
            distribution: Callable[[Any, str, str], tuple] | None = None) -> dict[str, Any]:
    """Family ``index`` of a suite file: its name, weight and each of ``keys`` (default FAMILY_KEYS, with
    their defaults) read by ``distribution`` (default :func:`_distribution`); the spatial generator passes
    its own keys and reader."""
    keys = FAMILY_KEYS if keys is None else keys
    distribution = _distribution if distribution is None else distribution
    fam = {"name": _name(table.pop("name", f"family{index + 1}"), f"family {index + 1}'s 'name'", where),
           "weight": table.pop("weight", 1.0)}
    here = f"{where}: family '{fam['name']}'"
    unknown = set(table) - set(keys)
    if unknown:
        raise MjRedundError(f"{here}: unknown key '{sorted(unknown)[0]}'; valid: name, weight, "
                            f"{', '.join(keys)}")
    if _number(fam["weight"], "weight", here) <= 0:
        raise MjRedundError(f"{here}: 'weight' must be > 0, it is {fam['weight']!r}")
    for key, default in keys.items():
        fam[key] = distribution(table.get(key, default), key, here)
    return fam


def read_spec(spec, key: str, where: str, check: Callable[[Any], Any], what: str) -> tuple[str, list]:
    """A suite key's ``spec`` as (kind, values checked by ``check``): "fixed" (one value, ``what``),
    "uniform" or "choice"; MjRedundError (one line) for any other form. Each generator then checks what a
    uniform may take."""
    if not isinstance(spec, dict):
        return "fixed", [check(spec)]
    if len(spec) != 1 or next(iter(spec)) not in ("uniform", "choice"):
        raise MjRedundError(f"{where}: '{key}' must be {what}, {{uniform = [low, high]}} or "
                            f"{{choice = [v1, v2, …]}}, it is {spec!r}")
    kind, values = next(iter(spec.items()))
    if not isinstance(values, list) or not values:
        raise MjRedundError(f"{where}: '{key}': {kind} takes a non-empty list")
    return kind, [check(v) for v in values]


def _distribution(spec, key: str, where: str) -> tuple:
    """``("fixed", v)``, ``("uniform", lo, hi)`` or ``("choice", v1, …)``, every value in range."""
    if key == "home":
        low, high = None, None
    else:
        low, high = _RANGES[key]
    integral = key == "joints"

    def check(v):
        if key == "home":
            if v not in HOME_RULES:
                raise MjRedundError(f"{where}: 'home' must be one of {', '.join(HOME_RULES)}, it is {v!r}")
            return v
        ok = isinstance(v, int) and not isinstance(v, bool) if integral else (
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v))
        if not ok or not low <= v <= high:
            kind = "a whole number" if integral else "a number"
            raise MjRedundError(f"{where}: '{key}' must be {kind} in [{low:g}, {high:g}], it is {v!r}")
        return v if integral else float(v)

    kind, values = read_spec(spec, key, where, check, "a number")
    if kind == "fixed":
        return ("fixed", *values)
    if kind == "uniform":
        if integral or key == "home" or len(values) != 2 or values[0] > values[1]:
            raise MjRedundError(f"{where}: '{key}': uniform takes [low, high] with low ≤ high"
                                + (" (use choice for a whole number)" if integral else ""))
        return ("uniform", *values)
    return ("choice", *values)


def _draw(dist: tuple, rng: np.random.Generator):
    if dist[0] == "fixed":
        return dist[1]  # no draw: a fixed value does not shift the stream
    if dist[0] == "uniform":
        return float(rng.uniform(dist[1], dist[2]))
    return dist[1 + int(rng.integers(len(dist) - 1))]


def _apportion(count: int, weights: list[float]) -> list[int]:
    """``count`` split in proportion to ``weights`` by the largest remainder (ties: the first family)."""
    total = sum(weights)
    exact = [count * w / total for w in weights]
    out = [math.floor(e) for e in exact]
    order = sorted(range(len(weights)), key=lambda i: (-(exact[i] - out[i]), i))
    for i in order[: count - sum(out)]:
        out[i] += 1
    return out


# ------------------------------------------------------------------------------------------- generation

@dataclass(frozen=True)
class Draw:
    """The drawn numbers of one candidate task, rounded as the model will print them."""

    lengths: tuple[float, ...]  # (n,) [m], the tool last
    obstacle_centre: tuple[float, float]  # [m]
    obstacle_radius: float  # [m]
    alpha0: float  # [rad]
    phi0: float  # [rad]
    ccp_offsets: tuple[float, ...]  # (n − 2,) [m] from joint i of links 2 … n−1
    home_margin: float  # [m]
    home_rule: str  # one of HOME_RULES


def draw(family: dict[str, Any], rng: np.random.Generator) -> Draw:
    """One candidate of ``family``. Lengths to 0.1 mm and angles to 0.01° so the models read easily."""
    n = _draw(family["joints"], rng)
    inner = tuple(round(_draw(family["link_length"], rng), 4) for _ in range(n - 1))
    tool = round(_draw(family["tool_length"], rng), 4)
    radius = round(_draw(family["obstacle_radius"], rng), 4)
    distance = _draw(family["obstacle_distance"], rng) * sum(inner)
    bearing = math.radians(round(_draw(family["obstacle_bearing_deg"], rng), 2))
    centre = (round(distance * math.cos(bearing), 4) + 0.0, round(distance * math.sin(bearing), 4) + 0.0)
    alpha0 = math.radians(round(_draw(family["contour_start_deg"], rng), 2))
    # Tool direction: the inward normal at the start (α0 + π), turned by the tool angle.
    phi0 = alpha0 + math.pi + math.radians(round(_draw(family["tool_angle_deg"], rng), 2))
    where = _draw(family["ccp_position"], rng)
    ccp = tuple(round(where * length, 6) for length in inner[1:])
    return Draw(inner + (tool,), centre, radius, alpha0, phi0, ccp, _draw(family["home_margin"], rng),
                _draw(family["home"], rng))


def geometry(d: Draw, name: str = "candidate") -> Arm:
    """An Arm of the drawn numbers without a compiled model: the closed-form kinematics and clearances
    need only the geometry, and the home pose must be chosen before the model can be written."""
    n = len(d.lengths)
    lengths = np.array(d.lengths)
    ccp_links = np.arange(1, n - 1)
    ends = lengths.copy()
    ends[-1] = _tool_capsule(lengths[-1])
    none = np.zeros(0, dtype=int)
    return Arm(path=name, model=None, lengths=lengths, base=np.zeros(2), base_yaw=0.0, joint_ids=none,
               qpos_adr=none, dof_adr=none, actuator_ids=none, body_ids=none, link_geom_ids=none,
               capsule_start=np.zeros(n), capsule_end=ends, capsule_radius=np.full(n, LINK_RADIUS),
               ee_site_id=-1, ccp_site_ids=none, ccp_links=ccp_links,
               ccp_offsets=np.array(d.ccp_offsets), obstacle_geom_id=-1,
               obstacle_centre=np.array(d.obstacle_centre), obstacle_radius=d.obstacle_radius,
               home=np.zeros(n), joint_ranges=np.tile([-np.inf, np.inf], (n, 1)), contour_alpha0=d.alpha0,
               contour_phi0=d.phi0, contour_step=0.0, contour_steps=0)


def _spare(arm: Arm, q: np.ndarray) -> np.ndarray:
    """Clearance beyond every mode's requirement at its d0 [m], the least of their margins, ``(...)``."""
    return np.minimum.reduce([r.margin(arm, q, r.d0) for r in REQUIREMENTS.values()])


def choose_home(arm: Arm, margin: float, rng: np.random.Generator, rule: str = "random") -> np.ndarray | None:
    """A configuration on the self-motion of the start pose with both modes' clearance plus ``margin``:
    ``random`` draws it uniformly among those, ``widest`` takes the clearest (n = 4: a θ1 grid on both
    elbow branches; n > 4: seeded Gauss–Newton from random starts). None if there is none."""
    pose = references(arm)[0]  # k = 0 of eq. 25: the contour's start
    if arm.n == MIN_JOINTS:
        theta1 = np.linspace(-math.pi, math.pi, _HOME_GRID, endpoint=False)
        qs, ok = [], []
        for elbow in selfmotion.BRANCHES:
            q, reach = selfmotion.configurations(arm, pose, theta1, np.full(_HOME_GRID, elbow))
            qs.append(q)
            ok.append(reach)
        q = np.concatenate(qs)
        reach = np.concatenate(ok)
        q = q[reach]
    else:
        q = _gauss_newton_homes(arm, pose, rng)
    if not len(q):
        return None
    spare = _spare(arm, q)
    clear = spare >= margin
    if not clear.any():
        return None
    home = q[int(np.argmax(spare))] if rule == "widest" else q[clear][int(rng.integers(int(clear.sum())))]
    return wrap_angle(home)  # joint angles in [−π, π)


def _gauss_newton_homes(arm: Arm, pose: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Configurations meeting ``pose`` from ``_HOME_STARTS`` uniform random starts, by batched
    Gauss–Newton with the pseudo-inverse (each start drifts to its nearest point of the self-motion)."""
    q = rng.uniform(-math.pi, math.pi, size=(_HOME_STARTS, arm.n))
    for _ in range(_HOME_ITERATIONS):
        err = pose_error(kinematics.tool_pose(arm, q), pose)
        q = q - np.einsum("pnk,pk->pn", np.linalg.pinv(kinematics.pose_jacobian(arm, q)), err)
    err = pose_error(kinematics.tool_pose(arm, q), pose)
    return q[np.all(np.abs(err) <= _HOME_POSE_TOL, axis=1)]


def _f(x: float) -> str:
    """A float as the shortest text that reads back to the same float (repr), no trailing '.0'."""
    text = repr(float(x))
    return text[:-2] if text.endswith(".0") else text


def _tool_capsule(length: float) -> float:
    """Where the tool's capsule segment ends [m]: one radius short of the tip, so it reaches the tip."""
    return round(length - LINK_RADIUS, 6)


def mjcf(name: str, d: Draw, home: np.ndarray, steps: int, step: float) -> str:
    """The model's MJCF text, formatted the same way for the same numbers."""
    n = len(d.lengths)
    lines = [
        f'<mujoco model="{name}">',
        "  <!-- Generated by mjredund.suites; conventions: models/README.md. -->",
        '  <compiler angle="radian" autolimits="true"/>',
        '  <option timestep="0.002" integrator="implicitfast"/>',
        "  <visual>",
        '    <global offwidth="1920" offheight="1080"/>',
        '    <quality offsamples="0" shadowsize="0"/>',
        '    <headlight ambient="0.3 0.3 0.3" diffuse="0.3 0.3 0.3" specular="0.05 0.05 0.05"/>',
        "  </visual>",
        "  <default>",
        '    <default class="arm">',
        '      <joint type="hinge" axis="0 0 1" damping="0.01" armature="0.002"/>',
        '      <position kp="400" dampratio="2.5"/>',
        '      <site type="sphere" size="0.004" group="3"/>',
        '      <default class="link">',
        f'        <geom type="capsule" size="{_f(LINK_RADIUS)}" contype="1" conaffinity="0" density="2700"'
        ' rgba="0.25 0.45 0.8 1"/>',
        "      </default>",
        '      <default class="tool">',
        f'        <geom type="capsule" size="{_f(LINK_RADIUS)}" contype="0" conaffinity="0" density="2700"'
        ' rgba="0.9 0.5 0.1 1"/>',
        "      </default>",
        '      <default class="ccp">',
        '        <site rgba="0.9 0.1 0.1 1" group="2"/>',
        "      </default>",
        "    </default>",
        "  </default>",
        "  <worldbody>",
        '    <light name="sun" pos="0 0 2" dir="0 0 -1" directional="true" castshadow="false"'
        ' diffuse="0.3 0.3 0.3" specular="0.1 0.1 0.1"/>',
        '    <geom name="table" type="plane" pos="0 0 -0.02" size="2 2 0.01" rgba="0.93 0.93 0.9 1"'
        ' contype="0" conaffinity="0"/>',
        f'    <geom name="obstacle" type="cylinder" pos="{_f(d.obstacle_centre[0])} {_f(d.obstacle_centre[1])} 0"'
        f' size="{_f(d.obstacle_radius)} {_f(OBSTACLE_HALF_HEIGHT)}" contype="0" conaffinity="1"'
        ' rgba="0.55 0.55 0.55 0.8"/>',
    ]
    for i, length in enumerate(d.lengths):
        pad = "    " + "  " * i
        pos = "" if i == 0 else f' pos="{_f(d.lengths[i - 1])} 0 0"'
        cls = ' childclass="arm"' if i == 0 else ""
        lines.append(f'{pad}<body name="link{i + 1}"{pos}{cls}>')
        lines.append(f'{pad}  <joint name="joint{i + 1}"/>')
        if i < n - 1:
            lines.append(f'{pad}  <geom name="link{i + 1}" class="link" fromto="0 0 0 {_f(length)} 0 0"/>')
            if i > 0:
                lines.append(f'{pad}  <site name="ccp{i}" class="ccp" pos="{_f(d.ccp_offsets[i - 1])} 0 0"/>')
        else:
            end = _f(_tool_capsule(length))
            lines.append(f'{pad}  <geom name="link{i + 1}" class="tool" fromto="0 0 0 {end} 0 0"/>')
            lines.append(f'{pad}  <site name="ee" pos="{_f(length)} 0 0"/>')
    for i in reversed(range(n)):
        lines.append("    " + "  " * i + "</body>")
    lines.append("  </worldbody>")
    lines.append("  <actuator>")
    lines += [f'    <position name="joint{i}" joint="joint{i}" class="arm"/>' for i in range(1, n + 1)]
    lines.append("  </actuator>")
    lines.append("  <custom>")
    for key, value in (("contour_alpha0", d.alpha0), ("contour_phi0", d.phi0), ("contour_step", step),
                       ("contour_steps", steps)):
        lines.append(f'    <numeric name="{key}" data="{_f(value)}"/>')
    lines.append("  </custom>")
    q = " ".join(_f(v) for v in home)
    lines += ["  <keyframe>", f'    <key name="home" qpos="{q}" ctrl="{q}"/>', "  </keyframe>", "</mujoco>", ""]
    return "\n".join(lines)


class Progress:
    """A generation's progress lines: one after ``_PROGRESS_FIRST`` seconds, then one every
    ``_PROGRESS_EVERY``, each with the tasks kept, the draws and the time; none without ``progress``."""

    def __init__(self, progress: Callable[[str], None] | None, name: str, total: int):
        self.progress, self.name, self.total = progress, name, total
        self.start, self.wait = time.monotonic(), _PROGRESS_FIRST

    def __call__(self, gen: Generation) -> None:
        elapsed = time.monotonic() - self.start
        if self.progress is not None and elapsed >= self.wait:
            self.progress(f"suite {self.name}: {len(gen.tasks)} of {self.total} tasks from {gen.draws} draws, "
                          f"{elapsed:.0f} s")
            self.wait = elapsed + _PROGRESS_EVERY


def generate(suite: Suite, feasibility: Callable[[Task], None] | None = None,
             progress: Callable[[str], None] | None = None) -> Generation:
    """The suite's tasks: its model files first, then ``count`` generated ones, family by family.

    With ``feasible_only`` a candidate is kept only if ``feasibility`` (default :func:`task_feasibility`)
    finds a path in at least one mode; the candidates thrown away are counted by reason. ``progress``
    gets a line after ``_PROGRESS_FIRST`` seconds and then every ``_PROGRESS_EVERY`` (the feasibility of
    a candidate takes about a second).
    """
    gen = Generation([task_from_file(p, suite.name) for p in suite.models])
    for t in gen.tasks:
        t.train_fraction = suite.train_fraction
    rng = np.random.default_rng(suite.seed)
    feasibility = task_feasibility if feasibility is None else feasibility
    counts = _apportion(suite.count, [f["weight"] for f in suite.families]) if suite.count else []
    index = 0
    tell = Progress(progress, suite.name, len(suite.models) + suite.count)
    for fam, want in zip(suite.families, counts, strict=True):
        kept = 0
        while kept < want:
            tell(gen)
            gen.draws += 1
            if gen.draws > _MAX_DRAWS_PER_TASK * (len(gen.tasks) + 1):
                raise MjRedundError(f"suite '{suite.name}': family '{fam['name']}' yields almost no usable "
                                    f"task ({dict(gen.rejected)} of {gen.draws} draws thrown away)")
            d = draw(fam, rng)
            name = f"{suite.name}-{index + 1:03d}-{fam['name']}"
            home = choose_home(geometry(d, name), d.home_margin, rng, d.home_rule)
            if home is None:
                gen.rejected["no clear home"] += 1
                continue
            text = mjcf(name, d, home, suite.contour_steps, suite.contour_step)
            try:
                load_arm_from_string(text, name)
            except ModelError:  # the contour leaves the arm's reach somewhere
                gen.rejected["out of reach"] += 1
                continue
            task = Task(name, text, len(d.lengths), suite.name, train_fraction=suite.train_fraction)
            if suite.feasible_only:
                feasibility(task)
                if task.feasible and not any(task.feasible.values()):
                    gen.rejected["infeasible in both modes"] += 1
                    continue
            gen.tasks.append(task)
            kept += 1
            index += 1
    return gen


def task_feasibility(task: Task) -> None:
    """Fill ``task.feasible`` and ``task.optimum`` for both modes where the optimum applies."""
    from mjredund.sweep import feasibility_of, optimum_applies  # the sweep's one path from a method to its figures

    if not optimum_applies(task):
        return
    arm = task.arm()
    for mode, (ok, best) in feasibility_of(arm).items():
        task.feasible[mode] = ok
        task.optimum[mode] = best


# ------------------------------------------------------------------------------------------------ input

def arm_from_text(xml: str, name: str = "<string>"):
    """:func:`mjredund.arms.load_any` of MJCF text: the planar Arm or a spatial arm, by the same rule."""
    import mujoco

    from mjredund.arms import is_spatial
    from mjredund.model import _compile, _read_arm, _scan
    from mjredund.spatial_task import spatial_arm

    model = _compile(mujoco.MjSpec.from_string, xml, name, _scan(xml, Path.cwd(), name))
    return spatial_arm(model, name) if is_spatial(model) else _read_arm(model, name)


def task_from_file(path: Path, suite: str | None = None) -> Task:
    """A task read from one MJCF file (the planar arm or a spatial one, :func:`mjredund.arms.load_any`),
    validated; the model must be self-contained (no includes)."""
    from mjredund.arms import load_any

    arm = load_any(path)
    text = path.read_text()
    try:
        arm_from_text(text, path.name)
    except ModelError as exc:
        raise ModelError(f"{path}: a sweep stores the model's text, which must load on its own "
                         f"(no relative includes or assets): {exc}") from None
    return Task(path.stem, text, arm.n, suite, spatial_arm=None if isinstance(arm, Arm) else model_name(arm.model))


def model_name(model) -> str:
    """The name a compiled model gives itself (``<mujoco model=…>``): the first of MuJoCo's names."""
    return bytes(model.names).split(b"\0", 1)[0].decode()


def is_spatial_suite(path: str | Path) -> bool:
    """Whether a suite file generates seven-joint tasks (:mod:`mjredund.spatial_suites`): a key of its own,
    at the top or in a family, is one of that generator's that a planar suite does not have (``arm``,
    ``post_distance``, ``steps``, …). A file that is not valid TOML is left to the planar parser, which
    says so."""
    from mjredund import spatial_suites  # it builds on this module

    try:
        doc = read_toml(Path(path))
    except MjRedundError:
        return False
    families = doc.get("family", [])
    keys = set(doc).union(*(f for f in families if isinstance(f, dict))) if isinstance(families, list) else set(doc)
    return bool(keys & (set(spatial_suites.FAMILY_KEYS) - set(FAMILY_KEYS) - SUITE_KEYS))


def load_tasks(spec: str | Path,
               progress: Callable[[str], None] | None = None) -> tuple[list[Task], Generation | None]:
    """The tasks of ``--tasks``: a suite file (.toml), a folder of MJCF files, or one MJCF file; ``progress``
    as :func:`generate`'s."""
    path = Path(spec)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix == ".xml")
        if not files:
            raise MjRedundError(f"--tasks: no .xml models in folder {path}")
        return [task_from_file(p, path.name) for p in files], None
    if not path.is_file():
        raise MjRedundError(f"--tasks: no such file or folder: {path}")
    if path.suffix == ".toml":
        if is_spatial_suite(path):
            from mjredund import spatial_suites

            spatial = spatial_suites.run(path, progress)
            tasks = [Task(t.name, t.model, 7, t.suite, spatial_arm=t.arm_name) for t in spatial.tasks]
            return tasks, Generation(tasks, spatial.draws, spatial.rejected)
        gen = generate(read_suite(path), progress=progress)
        return gen.tasks, gen
    if path.suffix == ".xml":
        return [task_from_file(path)], None
    raise MjRedundError(f"--tasks takes a suite file (.toml), a folder of models or a model (.xml), not {path}")


def write_models(tasks: list[Task], folder: str | Path) -> list[Path]:
    """Write every task's MJCF to ``folder/<name>.xml``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for t in tasks:
        p = folder / f"{t.name}.xml"
        p.write_text(t.model)
        out.append(p)
    return out
