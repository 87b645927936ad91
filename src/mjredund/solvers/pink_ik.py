"""pink's differential inverse kinematics on Pinocchio (not one of the paper's strategies), walked like mink.

Pinocchio reads the arm's own MJCF file (``pinocchio.buildModelFromMJCF``; sites become frames of the
same name, so the tool frame is ``ee``), and each joint of the chain is found in Pinocchio's q by its
name (``pinocchio_model``). At step k the configuration starts at θ_{k−1} and pink's quadratic programme
is solved and integrated (``pink.solve_ik``, then ``Configuration.integrate_inplace``) until the step
meets the task's contract (``problem.first_violation`` of θ_{k−1} → θ_k: the pose within ε_d, the
10° rule, the joint ranges and the clearance) or ``max_iterations`` programmes have been solved. The
programme holds

- a ``FrameTask`` on frame ``ee`` with target the reference pose ``problem.pose_references[k]``: all six
  rows on a spatial arm; on the planar arm (rows x, y, rz) no position cost along the tool frame's axis
  that is world z and no orientation cost about the other two (``frame_costs``);
- a ``PostureTask`` whose target is θ_{k−1}: among the poses that meet the frame task, the least motion;
- a ``ConfigurationLimit``: the model's joint ranges (the planar arm's joints have none);
- pink's collision barrier, ``SelfCollisionBarrier``, on a Pinocchio collision model of the guarded
  geometry and the obstacles (``collision_model``) with one pair per guarded geom and obstacle: links
  mode, the guarded link capsules with d_min = d0; ccp mode, the same capsules with d_min = the touch
  margin m (0.05 mm) and a sphere of radius d0 − m at each CCP, whose surface is then m from the
  obstacle exactly when the CCP is d0 from it. The shapes are the MJCF's own primitives as Pinocchio's
  MJCF parser reads them (capsules, the cylinder or sphere of the obstacle) and coal measures them, with
  its GJK tolerance tightened from 1e-6 m to ``DISTANCE_TOLERANCE``. ``margin`` is added to d_min.

What is approximated: only the barrier itself, a first-order condition on each pair's distance at the
current configuration, ∂d/∂q Δq ≥ −gain·dt·(d − d_min) (from coal's nearest points), so a programme's
step can end a little inside d_min (``margin`` keeps it outside d0, and the walk checks the real
distances); no shape is replaced by another. The CCPs, points in the task, are spheres here only so that
one d_min serves every pair, which is exact for a convex obstacle.

Parameters (``PinkParams``), with pink 4.4's own defaults where it has one: ``damping`` 1e-12 (``solve_ik``),
``lm_damping`` 0 (``FrameTask``), ``limit_gain`` 0.5 (``ConfigurationLimit``), ``barrier_gain`` 1 and
``safe_displacement_gain`` 1 (``SelfCollisionBarrier``); ``posture_cost`` 1e-3 is its README's. pink has
no default for the frame task's costs, ``dt``, the iterations or the solver. Its barrier adds a cost
safe_displacement_gain/‖∂d/∂q‖² · ‖Δq‖² that at its README's costs of 1 outweighs the frame task (the pose
is still outside ε_d after 200 programmes at step 1), so the costs are one per ε_d of the paper's
task: 1000 /m and 573 /rad. With no velocity limit ``dt`` scales only the barrier: a programme may close
gain·dt of a pair's gap beyond d_min; its README's loop uses 6 ms, at which the links cannot close in
on the obstacle fast enough to follow the contour (a joint jumps more than 10° at step 67 in links mode),
so dt = 1 s: the barrier is the linearised distance, d + ∂d/∂q Δq ≥ d_min. 20 iterations, ``daqp``.

What the defaults do (seed task, ``run.py --method pink``): the circle is completed in both modes in one
programme a reference, ccp mode in 13.74 rad (the CCPs down to 15.006 mm, the links to 3.67 mm), links mode in
14.45 rad (the links down to 10.010 mm); the pose stays within 0.24 mm and 0.48 mm of the references, as the
iteration stops once the step meets the contract; 1.1–1.4 ms a step, most of it pink's own Python (the
barrier's Jacobian, the programme's assembly) and the contract's check. At dt = 6 ms the links mode stops
at step 67 (a joint jumps 11.2°) and the ccp mode at step 112 (the tool 0.58 mm into the obstacle); at
costs of 1 both stop at step 1 (not within ε_d after 20 programmes). On the seven-joint arms (the
default swing) it succeeds in both modes, 3.5–5 ms a step (the spatial contract's numpy check).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pink
import pinocchio as pin
from pink.barriers import SelfCollisionBarrier
from pink.exceptions import NoSolutionFound, NotWithinConfigurationLimits
from pink.limits import ConfigurationLimit

from mjredund import chain, failures
from mjredund.errors import ModelError, ParameterError
from mjredund.params import Params, choice, integer, number
from mjredund.requirements import CAPSULES
from mjredund.solvers import mink_ik
from mjredund.solvers.base import Result, StepOutcome, walk
from mjredund.task import TOLERANCE

CCP_GEOM = "pink_ccp{}"  # the sphere that stands for CCP i in the collision model (module docstring)
# coal's GJK and EPA tolerance [m] for the barrier's distances (its default, 1e-6, is 1 µm off a capsule and
# the cylinder; this one is 1e-9 m off).
DISTANCE_TOLERANCE = 1e-9
_ALONG = 1.0 - 1e-9  # |cos| of a tool frame axis and world z taken as parallel


@dataclass(frozen=True)
class PinkParams(Params):
    """pink's differential IK; defaults are pink 4.4's where it has one (module docstring).

    position_cost [1/m], orientation_cost [1/rad]: FrameTask costs on the ee frame's error (default one per
    ε_d of the paper's task: 1 mm and 0.1°).
    posture_cost [1/rad]: PostureTask cost toward θ_{k−1}.
    lm_damping: the FrameTask's Levenberg–Marquardt damping (pink: 0).
    damping: Tikhonov damping of ``solve_ik`` (pink: 1e-12).
    dt: integration step of ``solve_ik`` [s]; it scales the barrier only.
    max_iterations: programmes solved per reference, at most.
    limit_gain: ``config_limit_gain`` of ConfigurationLimit, the fraction of the way to a joint limit a
        programme may go (pink: 0.5).
    barrier_gain [1/s]: ``gain`` of SelfCollisionBarrier (pink: 1).
    safe_displacement_gain: its ``safe_displacement_gain``, the weight of its damping cost (pink: 1).
    margin [m]: added to the barrier's d_min (ours, not pink's).
    solver: the QP back end (qpsolvers name; must be installed).
    """

    position_cost: float = number(1.0 / TOLERANCE[0], 0.0, 1e6, low_open=True, unit="1/m")
    orientation_cost: float = number(round(1.0 / TOLERANCE[2]), 0.0, 1e6, low_open=True, unit="1/rad")
    posture_cost: float = number(1e-3, 0.0, 1e6, unit="1/rad")
    lm_damping: float = number(0.0, 0.0, 1e3)
    damping: float = number(1e-12, 0.0, 1e3)
    dt: float = number(1.0, 0.0, 10.0, low_open=True, unit="s")
    max_iterations: int = integer(20, 1, 10_000)
    limit_gain: float = number(0.5, 0.0, 1.0, low_open=True)
    barrier_gain: float = number(1.0, 0.0, 1e6, low_open=True, unit="1/s")
    safe_displacement_gain: float = number(1.0, 0.0, 1e6)
    margin: float = number(1e-5, 0.0, 0.1, unit="m")
    solver: str = choice("daqp", mink_ik.SOLVERS)

    check = mink_ik.MinkParams.check  # the same rule: the back end must be installed


def _name(model: mujoco.MjModel, obj: mujoco.mjtObj, idx: int) -> str:
    return mujoco.mj_id2name(model, obj, int(idx))


def pinocchio_model(arm) -> tuple[pin.Model, np.ndarray]:
    """Pinocchio's model of the arm's MJCF file and, for each joint of the chain in order, its index in
    Pinocchio's q, matched by name (each must be a joint of one coordinate). ModelError otherwise."""
    if not Path(arm.path).is_file():
        raise ModelError(f"pink reads the model file, and model '{arm.path}' has none")
    try:
        model = pin.buildModelFromMJCF(str(arm.path))
    except (RuntimeError, ValueError) as exc:
        raise ModelError(f"Pinocchio cannot read {arm.path}: {str(exc).strip()}") from None
    index = []
    for jid in arm.joint_ids:
        name = _name(arm.model, mujoco.mjtObj.mjOBJ_JOINT, jid)
        if not model.existJointName(name):
            raise ModelError(f"Pinocchio's model of {arm.path} has no joint '{name}'")
        joint = model.joints[model.getJointId(name)]
        if joint.nq != 1 or joint.nv != 1:
            raise ModelError(f"Pinocchio reads joint '{name}' of {arm.path} as {joint.shortname()}, not a hinge")
        index.append(joint.idx_q)
    return model, np.array(index)


def collision_model(problem, model: pin.Model, margin: float = 0.0) -> tuple[pin.GeometryModel, float]:
    """The collision model the barrier reads, with its pairs, and the barrier's d_min [m] (module docstring)."""
    arm = problem.arm
    parsed = pin.buildGeomFromMJCF(model, str(arm.path), pin.GeometryType.COLLISION)
    point_need, link_need = problem.requirement.planned_needs(problem.d0)
    geometry = pin.GeometryModel()

    def take(gid: int) -> int:
        name = _name(arm.model, mujoco.mjtObj.mjOBJ_GEOM, gid)
        if not parsed.existGeometryName(name):
            raise ModelError(f"Pinocchio's collision model of {arm.path} has no geom '{name}' (it keeps only "
                             "geoms with contact bits)")
        return geometry.addGeometryObject(parsed.geometryObjects[parsed.getGeometryId(name)])

    guarded = [take(g) for g in CAPSULES.members(arm)[1]]
    points, sites = problem.requirement.guard.members(arm)
    if points:
        radius = point_need - link_need
        if radius <= 0.0:
            raise ParameterError(f"pink: d0 must exceed the links' {link_need * 1e3:g} mm in {problem.clearance} "
                                 f"mode, it is {problem.d0 * 1e3:g} mm")
        for i, sid in enumerate(sites):
            frame = model.frames[model.getFrameId(_name(arm.model, mujoco.mjtObj.mjOBJ_SITE, sid))]
            guarded.append(geometry.addGeometryObject(pin.GeometryObject(
                CCP_GEOM.format(i + 1), frame.parentJoint, frame.placement, pin.coal.Sphere(radius))))
    obstacles = [take(g) for g in arm.obstacle_geom_ids]
    for a in guarded:
        for b in obstacles:
            geometry.addCollisionPair(pin.CollisionPair(a, b))
    return geometry, link_need + margin


def frame_costs(problem, rotation: np.ndarray, params: PinkParams) -> tuple[np.ndarray, np.ndarray]:
    """The FrameTask's position and orientation costs along the axes of the tool frame, whose rotation is
    ``rotation`` (3, 3): all six rows on a spatial task; on a planar one (x, y, rz), no position cost
    along the axis that is world z and no orientation cost about the other two."""
    position, orientation = np.full(3, params.position_cost), np.full(3, params.orientation_cost)
    rows = tuple(problem.rows)
    if rows == tuple(chain.POSE_ROWS):
        return position, orientation
    along = np.flatnonzero(np.abs(rotation[2]) >= _ALONG)
    if rows != ("x", "y", "rz") or len(along) != 1:
        raise ModelError(f"pink: a task of rows ({', '.join(rows)}) needs all six or (x, y, rz) with an axis of "
                         "site ee along world z")
    position[along] = 0.0
    orientation[np.arange(3) != along[0]] = 0.0
    return position, orientation


def solve(problem, params: PinkParams | None = None, rng=None) -> Result:
    """Walk the references with pink's IK (module docstring). ``rng`` is unused: it is deterministic."""
    params = PinkParams() if params is None else params
    model, index = pinocchio_model(problem.arm)
    geometry, d_min = collision_model(problem, model, params.margin)
    collision_data = pin.GeometryData(geometry)
    for request in collision_data.distanceRequests:
        request.gjk_tolerance = request.epa_tolerance = DISTANCE_TOLERANCE
    q_full = pin.neutral(model)
    q_full[index] = problem.arm.home
    config = pink.Configuration(model, model.createData(), q_full, collision_model=geometry,
                                collision_data=collision_data)
    position_cost, orientation_cost = frame_costs(problem, config.get_transform_frame_to_world("ee").rotation,
                                                  params)
    frame = pink.FrameTask("ee", position_cost=position_cost, orientation_cost=orientation_cost,
                           lm_damping=params.lm_damping)
    posture = pink.PostureTask(cost=params.posture_cost)
    limits = [ConfigurationLimit(model, config_limit_gain=params.limit_gain)]
    barriers = [SelfCollisionBarrier(len(geometry.collisionPairs), gain=params.barrier_gain,
                                     safe_displacement_gain=params.safe_displacement_gain, d_min=d_min)]
    targets = [pin.SE3(r[3:].reshape(3, 3), r[:3]) for r in problem.pose_references]

    def meets(k: int, q_prev: np.ndarray, q: np.ndarray) -> tuple[bool, bool]:
        """Whether ``q`` is within ε_d of reference ``k``, and whether the step from ``q_prev`` meets the
        whole contract (the walk's own check)."""
        within = bool(np.all(np.abs(problem.pose_error(q, k)) <= problem.tolerance))
        return within, within and problem.first_violation(np.stack([q_prev, q]), first_step=k, partial=True) is None

    def step(k: int, q_prev: np.ndarray) -> StepOutcome:
        q_full[index] = q_prev
        config.update(q_full)
        frame.set_target(targets[k])
        posture.set_target(config.q)
        for it in range(params.max_iterations + 1):
            q = config.q[index].copy()
            within, done = meets(k, q_prev, q)
            if done or it == params.max_iterations:
                break
            try:
                v = pink.solve_ik(config, [frame, posture], params.dt, params.solver, damping=params.damping,
                                  limits=limits, barriers=barriers)
            except NoSolutionFound:
                return StepOutcome(q, it + 1, failures.IK_NO_SOLUTION(solver=params.solver))
            except NotWithinConfigurationLimits:
                # pink's own last step left its joint limits by more than its 1e-6 rad tolerance (its
                # limit holds them to rounding only): pink stops there, and the walk names the joint.
                return StepOutcome(q, it, None)
            config.integrate_inplace(v, params.dt)
        # Within ε_d but short of the contract after the last programme: the walk names what it breaks.
        return StepOutcome(q, it, None if within else failures.IK_MISSED(iterations=params.max_iterations))

    return walk(problem, "pink", params.record(), step)


__all__ = ["CCP_GEOM", "DISTANCE_TOLERANCE", "PinkParams", "collision_model", "frame_costs", "pinocchio_model",
           "solve"]
