"""mink's differential inverse kinematics (not one of the paper's strategies), walked like every other method.

At step k the configuration starts at θ_{k−1} and mink's quadratic programme is solved and integrated
(``mink.solve_ik``, then ``Configuration.integrate_inplace``) until the tool pose is within ε_d of x_d(k)
or ``max_iterations`` programmes have been solved. The programme holds

- a ``FrameTask`` on site ``ee`` with target the reference pose ``problem.pose_references[k]``: a spatial
  arm's contour pose; on the planar arm (x_d, y_d, φ_d) at the tool's home height, turned about z;
- a ``PostureTask`` whose target is θ_{k−1}: among the poses that meet the frame task, the least motion;
- a ``ConfigurationLimit`` (mink's default limit: the model's joint ranges) and, per minimum distance, a
  ``CollisionAvoidanceLimit`` between the mode's guarded geometry and every obstacle geom of the arm
  (``obstacle_geom_ids``: the planar arm's post; a spatial arm's post and table), ``guarded_pairs``:
  links mode, the guarded link capsules with minimum distance d0; ccp mode, a sphere of radius
  ``CCP_RADIUS`` at each CCP with minimum distance d0 − ``CCP_RADIUS``, which is exactly "the CCP keeps
  d0 from the obstacle surface", and the guarded link capsules with the touch margin (the links' planned
  need, ``Requirement.planned_needs``), which the links keep from touching.

mink measures geoms, not sites (the CCPs are sites), and drops a geom pair whose bodies are welded
together or parent and child, or whose contact bits do not meet: link 1, whose parent is the world that
holds the obstacles, would go unguarded. mink therefore plans on a copy of the model file
(``planning_model``) in which each obstacle geom sits, under its own name, in a mocap body of its own,
each CCP carries its sphere, and the contact bits meet for exactly the guarded pairs; the simulated and
verified model is the user's, unchanged.

Parameters (``MinkParams``), with mink 1.3's own defaults where it has one: ``damping`` 1e-12 (``solve_ik``),
``detection_distance`` 0.01 m and ``collision_gain`` 0.85 (``CollisionAvoidanceLimit``). mink has no default
for the task costs; ``position_cost`` = ``orientation_cost`` = 1 and ``posture_cost`` = 1e-3 are the values in
its task docstrings. It has none for ``dt``, the iterations or the solver either: 0.01 s, 20, and ``daqp``.
``safety_margin`` (0) is ours: every minimum distance mink is given is the requirement's plus it. It acts
only when mink's bound can hold it: with the default dt the bound allows 85 times the remaining gap, and
a margin changes nothing on the Panda's links task; at ``dt=1 detection_distance=0.02`` a margin of 5 mm
keeps the links 15.06 mm off instead of 10.06 mm.

What the defaults do (seed task, ``run.py --method mink``): mink does not keep the d0 it is given, and the
walk stops it where it breaks it. Links mode: step 101, link 3 at 9.18 mm (10 mm asked), 100 steps done
in 11.92 rad; ccp mode: step 104, CCP 2 at 13.96 mm (15 mm asked), 103 steps in 12.15 rad; about 0.3 ms
and one programme a reference. Both causes are in ``CollisionAvoidanceLimit``: a pair enters the
constraint only once it is nearer than the detection distance (mink's 0.01 m is d0 itself in links mode,
and below d0 in ccp mode), and its bound on the programme's displacement Δq is
``collision_gain · (d − d0) / dt``, i.e. 85 times the remaining gap at dt = 0.01 s, so one programme can
carry a link from outside d0 to well inside it. That is mink with its own defaults, reported as measured;
``--param dt=1 --param detection_distance=0.015`` (links) or ``0.02`` (ccp) keeps d0 to step 117 and 119.

On the seven-joint arms (``run.py --model models/panda.xml --method mink``), for the same cause: the Panda
stops in links mode at step 33, link 4 at 8.87 mm from the post (32 of 60 steps in 7.23 rad), and in ccp
mode at step 35, link 4 5.72 mm into the post (34 steps in 7.57 rad): it went from 8.87 mm to 1.45 mm and
on inside in one programme a step, the capsules' bound at the touch margin allowing 85 times the gap;
the CCPs stay 93.6 mm or more off. The iiwa's quarter circle completes in both modes in 6.62 rad, the pose
within 0.94 mm and 0.097° (its links never come nearer an obstacle than 89 mm, its CCPs than 199 mm, so
no pair enters the constraint). Two programmes a reference at most; 1.28–1.31 ms a step on the Panda
(run.py's ms/step; 1.9–2.7 ms with the machine's two cores shared four ways), 1.3–1.5 ms on the iiwa.
``--param dt=1 --param detection_distance=0.02`` completes the Panda's half circle in both modes: ccp
mode in 13.68 rad (the links down to 0.11 mm), links mode in 14.04 rad (10.06 mm), 1.35–1.38 ms a step,
two thirds of it the ε_d check (the spatial task's numpy ``pose_error``, 2.7 calls a step) and a quarter
``solve_ik`` (1.7 programmes a step). Iterating until the step meets the whole contract, as
pink does, instead of ε_d alone was measured and left out: no step it fails passes with it (at
d < d_min the limit's bound is 0: no further approach, but nothing pushes the pair apart), it takes the full 20
programmes at the failing step and 4.6–5.9 ms a step on the Panda, and it moves the seed task's ccp figure
(13.90 mm for 13.96 mm).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mink
import mujoco
import numpy as np
import qpsolvers

from mjredund import failures
from mjredund.chain import _name
from mjredund.errors import ModelError, ParameterError
from mjredund.params import Params, choice, integer, number
from mjredund.requirements import CAPSULES
from mjredund.solvers.base import Result, StepOutcome, walk

# The CCP spheres of the planning copy [m]: small, so that the detection distance (measured from the sphere's
# surface) means nearly what it means for a link; their minimum distance is d0 less this radius.
CCP_RADIUS = 1e-4
OBSTACLE = "mink_{}"  # the mocap body of obstacle geom {} in the planning copy
CCP_GEOM = "mink_ccp{}"
# QP back ends that qpsolvers can drive; a choice is accepted only if it is installed here.
SOLVERS = ("daqp", "quadprog", "osqp", "proxqp", "clarabel", "piqp", "highs", "cvxopt")


@dataclass(frozen=True)
class MinkParams(Params):
    """mink's differential IK; defaults are mink 1.3's where it has one (module docstring).

    position_cost [1/m], orientation_cost [1/rad]: FrameTask costs on the ee site's error.
    posture_cost [1/rad]: PostureTask cost toward θ_{k−1}.
    damping: Levenberg–Marquardt damping of ``solve_ik`` (mink: 1e-12).
    dt: integration step of ``solve_ik`` [s]; it scales the collision bound only.
    max_iterations: programmes solved per reference, at most.
    detection_distance: pairs nearer than this enter the collision constraint [m] (mink: 0.01).
    collision_gain: ``gain`` of CollisionAvoidanceLimit (mink: 0.85).
    safety_margin: added to every minimum distance it is given [m] (0: the requirement's own), so that a
    programme that crosses its bound still stays outside the requirement's.
    solver: the QP back end (qpsolvers name; must be installed).
    """

    position_cost: float = number(1.0, 0.0, 1e6, low_open=True, unit="1/m")
    orientation_cost: float = number(1.0, 0.0, 1e6, low_open=True, unit="1/rad")
    posture_cost: float = number(1e-3, 0.0, 1e6, unit="1/rad")
    damping: float = number(1e-12, 0.0, 1e3)
    dt: float = number(0.01, 0.0, 10.0, low_open=True, unit="s")
    max_iterations: int = integer(20, 1, 10_000)
    detection_distance: float = number(0.01, 0.0, 1.0, low_open=True, unit="m")
    collision_gain: float = number(0.85, 0.0, 1.0, low_open=True)
    safety_margin: float = number(0.0, 0.0, 0.1, unit="m")
    solver: str = choice("daqp", SOLVERS)

    def check(self) -> None:
        if self.solver not in qpsolvers.available_solvers:
            raise ParameterError(f"`solver` '{self.solver}' is not installed; installed: "
                                 f"{', '.join(sorted(qpsolvers.available_solvers))}")


def planning_model(arm) -> mujoco.MjModel:
    """The arm's model file compiled with what mink needs (module docstring): each obstacle geom moved,
    under its own name, into a mocap body of its own, a sphere of radius CCP_RADIUS at each CCP, and
    contact bits that pass mink's filter for exactly the guarded pairs: the guarded link capsules and the
    CCP spheres against the obstacles (the copy is never simulated). Its joints, sites and the arm's bodies
    are the file's."""
    if not Path(arm.path).is_file():
        raise ModelError(f"mink plans on a copy of the model file, and model '{arm.path}' has none")
    model = arm.model
    spec = mujoco.MjSpec.from_file(str(arm.path))
    bodies = list(spec.bodies)  # in the compiled order, whether named or not: by the site's body id
    for geom in spec.geoms:
        geom.contype, geom.conaffinity = 0, 0
    for og in dict.fromkeys(arm.obstacle_geom_ids):  # a geom the text names twice moves once
        name = _name(model, mujoco.mjtObj.mjOBJ_GEOM, int(og))
        # The compiled placement and size, whatever way the file gives them (pos, fromto, euler, classes).
        body = spec.worldbody.add_body(name=OBSTACLE.format(name), mocap=True, pos=model.geom_pos[og],
                                       quat=model.geom_quat[og])
        spec.delete(spec.geom(name))
        body.add_geom(name=name, type=mujoco.mjtGeom(int(model.geom_type[og])), size=model.geom_size[og],
                      contype=0, conaffinity=1)
    for gid in CAPSULES.members(arm)[1]:
        link = spec.geom(_name(model, mujoco.mjtObj.mjOBJ_GEOM, int(gid)))
        link.contype, link.conaffinity = 1, 0
    for i, sid in enumerate(arm.ccp_site_ids):
        bodies[int(model.site_bodyid[sid])].add_geom(name=CCP_GEOM.format(i + 1), type=mujoco.mjtGeom.mjGEOM_SPHERE,
                                                     size=[CCP_RADIUS, 0, 0], pos=model.site_pos[sid], contype=1,
                                                     conaffinity=0, density=0.0)
    try:
        return spec.compile()
    except ValueError as exc:
        raise ModelError(f"mink's planning copy of {arm.path} does not compile: {str(exc).strip()}") from None


def guarded_pairs(problem, margin: float = 0.0) -> list[tuple[list[str], list[str], float]]:
    """What mink keeps apart in the planning copy, one CollisionAvoidanceLimit each: guarded geoms, the
    obstacle geoms and the minimum distance [m]. The guarded link capsules at the links' planned need
    (d0 in links mode, the touch margin in ccp mode) and, in ccp mode, the CCP spheres at d0 − CCP_RADIUS
    (module docstring); each distance ``margin`` [m] more."""
    arm = problem.arm
    geom = lambda g: _name(arm.model, mujoco.mjtObj.mjOBJ_GEOM, int(g))  # noqa: E731
    obstacles = [geom(g) for g in arm.obstacle_geom_ids]
    points, sites = problem.requirement.guard.members(arm)
    point_need, link_need = problem.requirement.planned_needs(problem.d0)
    out = [([geom(g) for g in CAPSULES.members(arm)[1]], obstacles, link_need + margin)]
    if points:
        out.insert(0, ([CCP_GEOM.format(i + 1) for i in range(len(sites))], obstacles,
                       point_need - CCP_RADIUS + margin))
    return out


def solve(problem, params: MinkParams | None = None, rng=None) -> Result:
    """Walk the references with mink's IK (module docstring). ``rng`` is unused: it is deterministic."""
    params = MinkParams() if params is None else params
    arm = problem.arm
    model = planning_model(arm)
    qadr = arm.qpos_adr  # the copy adds no joint: its q is laid out as the arm's
    config = mink.Configuration(model)
    frame = mink.FrameTask("ee", "site", position_cost=params.position_cost,
                           orientation_cost=params.orientation_cost)
    posture = mink.PostureTask(model, cost=params.posture_cost)
    limits = [mink.ConfigurationLimit(model)] + [
        mink.CollisionAvoidanceLimit(model, [(guarded, obstacles)], gain=params.collision_gain,
                                     minimum_distance_from_collisions=minimum,
                                     collision_detection_distance=params.detection_distance)
        for guarded, obstacles, minimum in guarded_pairs(problem, params.safety_margin)]
    q_full = config.q.copy()
    targets = [mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(r[3:].reshape(3, 3)), r[:3])
               for r in problem.pose_references]

    def step(k: int, q_prev: np.ndarray) -> StepOutcome:
        q_full[qadr] = q_prev
        config.update(q_full)
        frame.set_target(targets[k])
        posture.set_target(config.q)
        for it in range(params.max_iterations + 1):
            q = config.q[qadr]
            if np.all(np.abs(problem.pose_error(q, k)) <= problem.tolerance):
                return StepOutcome(q.copy(), it)
            if it == params.max_iterations:
                break
            try:
                v = mink.solve_ik(config, [frame, posture], params.dt, params.solver, damping=params.damping,
                                  limits=limits)
            except mink.NoSolutionFound:
                return StepOutcome(q.copy(), it + 1, failures.IK_NO_SOLUTION(solver=params.solver))
            config.integrate_inplace(v, params.dt)
        return StepOutcome(config.q[qadr].copy(), params.max_iterations,
                           failures.IK_MISSED(iterations=params.max_iterations))

    return walk(problem, "mink", params.record(), step)


__all__ = ["CCP_GEOM", "CCP_RADIUS", "MinkParams", "OBSTACLE", "guarded_pairs", "planning_model", "solve"]
