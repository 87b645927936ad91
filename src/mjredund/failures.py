"""The kinds of failure of a run, by name, and every sentence a failure is worded in.

A failure is a :class:`Failure`: its :class:`FailureKind` and its sentence, made together by one
:class:`Wording`, so that the two cannot disagree. The kind is what the result record's
``failure_kind``, the results database's column of that name and the report read; the sentence is for
people, and no program parses it. The kinds' names are :class:`FailureKind`'s values, defined here once;
a kind may have several wordings (the optimum words a tool in the obstacle its own way), a wording one kind.
"""

from __future__ import annotations

import enum
import string
from dataclasses import dataclass
from typing import NamedTuple


class FailureKind(enum.StrEnum):
    """What a run broke; its value is the name stored in records and databases."""

    meaning: str

    def __new__(cls, name: str, meaning: str):
        kind = str.__new__(cls, name)
        kind._value_ = name
        kind.meaning = meaning
        return kind

    # The task's check of the references (task.Problem.first_violation), in its order within a step.
    POSE = "pose", "the tool pose is outside ε_d at a reference"
    JUMP = "jump", "a joint moves more than 10° between two references"
    RANGE = "range", "a joint leaves its range"
    CCP_CLEARANCE = "ccp_clearance", "a CCP is nearer the obstacle than d0"
    LINK_CLEARANCE = "link_clearance", "a link is nearer the obstacle than d0 (links mode)"
    LINK_CONTACT = "link_contact", "a link touches the obstacle (ccp mode: links must only not touch)"
    TOOL = "tool", "the tool dips further into the obstacle than it may"
    INCOMPLETE = "incomplete", "the path holds fewer steps than the task"
    # A method that stops itself (its StepOutcome, or the optimum's plan).
    GUARD_INSIDE = "guard_inside", "a guarded distance is ≤ 0, where GPM's and EJM's criteria are undefined"
    NOT_CONVERGED = "not_converged", "the method's iteration ended without reaching ε_d"
    NO_SOLUTION = "no_solution", "the method's QP solver found no solution"
    NO_FEASIBLE_INDIVIDUAL = "no_feasible_individual", "the GA's last generation holds no feasible individual"
    DEAD_END = "dead_end", "no configuration within the 10° rule meets the step (the optimum's programme)"
    # The executed motion (verify.verify_rollout, and a simulation that diverged).
    SIM_CONTACT = "sim_contact", "a link touches the obstacle during the executed motion"
    SIM_CLEARANCE = "sim_clearance", "a link is nearer the obstacle than the executed motion allows"
    SIM_TRACKING = "sim_tracking", "the servos do not follow the reference path within 1 mm and 0.2°"
    SIM_DIVERGED = "sim_diverged", "MuJoCo's state diverged during the executed motion"
    # A sweep's case that did not finish (its status).
    ERROR = "error", "the case raised, or its worker died"
    TIMEOUT = "timeout", "the case ran past its time limit"


SIMULATION_KINDS = frozenset({FailureKind.SIM_CONTACT, FailureKind.SIM_CLEARANCE, FailureKind.SIM_TRACKING,
                              FailureKind.SIM_DIVERGED})
STATUS_KINDS = frozenset({FailureKind.ERROR, FailureKind.TIMEOUT})  # a sweep's status of the same name


class Failure(NamedTuple):
    """One failure: its kind and its sentence."""

    kind: FailureKind
    text: str

    def prefixed(self, prefix: str) -> Failure:
        """The same failure with ``prefix`` before its sentence (``step k: ``, ``simulation: ``)."""
        return Failure(self.kind, prefix + self.text)


@dataclass(frozen=True)
class Wording:
    """A sentence of a failure of ``kind``: ``template`` in ``str.format``'s syntax, lengths in mm and
    angles in degrees as the sentence reads (the fields are converted by the caller)."""

    kind: FailureKind
    template: str

    def __call__(self, **fields) -> Failure:
        return Failure(self.kind, self.template.format(**fields))

    def fields(self) -> list[tuple[str, str]]:
        """The template's fields: (name, format spec)."""
        return [(name, spec or "") for _, name, spec, _ in string.Formatter().parse(self.template) if name]


K = FailureKind
POSE = Wording(K.POSE, "pose error ({x:.3f} mm, {y:.3f} mm, {phi:.3f}°) exceeds ε_d")
JUMP = Wording(K.JUMP, "a joint jumps {jump:.1f}° (at most {limit:g}° between references)")
RANGE = Wording(K.RANGE, "joint {joint} leaves its range [{low:.4g}, {high:.4g}] rad ({q:.4g} rad)")
CCP_CLEARANCE = Wording(K.CCP_CLEARANCE, "CCP {index} is {distance:.2f} mm from the obstacle, needs {need}")
LINK_CLEARANCE = Wording(K.LINK_CLEARANCE, "link {index} is {distance:.2f} mm from the obstacle, needs {need}")
LINK_CONTACT = Wording(K.LINK_CONTACT, "link {index} touches the obstacle ({distance:.2f} mm)")
TOOL = Wording(K.TOOL, "the tool is {depth:.2f} mm inside the obstacle (at most {allowed:g} mm)")
INCOMPLETE = Wording(K.INCOMPLETE, "only {solved} of {steps} steps were solved")
GPM_GUARD_INSIDE = Wording(K.GUARD_INSIDE, "guarded distance {distance:.2f} mm ≤ 0 at the start of the step: "
                                           "the criterion is undefined inside the obstacle")
EJM_GUARD_INSIDE = Wording(K.GUARD_INSIDE, "a guarded distance is ≤ 0: g = Σ 1/d is undefined")
EJM_MISSED = Wording(K.NOT_CONVERGED, "the transpose iteration missed ε_d after {full} iterations with f_c "
                                      "and {rest} without")
# The differential-IK peers (mink, pink): a reference whose programmes do not reach ε_d, a QP without a solution.
IK_MISSED = Wording(K.NOT_CONVERGED, "the pose is not within ε_d after {iterations} iterations")
IK_NO_SOLUTION = Wording(K.NO_SOLUTION, "the QP solver {solver} found no solution")
GA_STALL = Wording(K.NO_FEASIBLE_INDIVIDUAL, "no individual satisfies the constraints after {generations} "
                                             "generations; the best breaks: {broken}")
OPTIMUM_DEAD_END = Wording(K.DEAD_END, "no configuration meets the pose with {requirement} within {limit:g}° "
                                       "per joint of any path that reaches step {reached} (θ1 grid {grid})")
OPTIMUM7_DEAD_END = Wording(K.DEAD_END, "no configuration meets the pose with {requirement} within {limit:g}° "
                                        "per joint of any path that reaches step {reached} ({sampling})")
OPTIMUM_TOOL = Wording(K.TOOL, "the pose puts the tool {depth:.2f} mm into the obstacle (at most {allowed:g} mm)")
OPTIMUM_RANGE = Wording(K.RANGE, "the least-displacement path takes joint {joint} out of its range "
                                 "[{low:.4g}, {high:.4g}] rad; the programme models only ranges narrower than "
                                 "a full turn")
SIM_CONTACT = Wording(K.SIM_CONTACT, "link {link} touches the obstacle at {where}: {contacts} contact(s), "
                                     "distance {distance:.2f} mm")
SIM_CLEARANCE = Wording(K.SIM_CLEARANCE, "link {link} clearance {distance:.2f} mm at {where}; required {need} "
                                         "({mode} mode)")
SIM_TRACKING = Wording(K.SIM_TRACKING, "the servos could not follow the reference path at a step time of "
                                       "{step_time:g} s: the tool is {position:.3f} mm, {angle:.3f}° off it at "
                                       "{where} (allowed {position_tol:g} mm, {angle_tol:g}°); try a longer "
                                       "step time, e.g. {longer:g} s")
SIM_DIVERGED = Wording(K.SIM_DIVERGED, "MuJoCo's state diverged along this path (warning {warnings}); the "
                                       "servos cannot follow it")
del K

# Every wording, in the order above.
WORDINGS: tuple[Wording, ...] = tuple(v for v in list(globals().values()) if isinstance(v, Wording))
# The prefix of a record's message whose failure is the executed motion's.
SIMULATION_PREFIX = "simulation: "


def step_prefix(k: int) -> str:
    """What a failure's sentence starts with when it names reference step ``k``."""
    return f"step {k}: "
