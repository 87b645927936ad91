"""Shared fixtures: the seed arm, a 5-link variant, and MJCF text to edit into broken models."""

from __future__ import annotations

import re
import sqlite3

import numpy as np
import pytest

import mjredund

mjredund.setup_process()  # before MuJoCo and numba load: the command line's GL backend and numba cache

from mjredund import clearance, kinematics, task  # noqa: E402
from mjredund.model import DEFAULT_MODEL, load_arm, load_arm_from_string  # noqa: E402

SEED_XML = DEFAULT_MODEL.read_text()
# Two tiny generated tasks: 8 contour steps keep every case of a sweep at a few milliseconds.
TINY_SUITE = """
name = "tiny"
seed = 7
count = 2
contour_steps = 8
link_length = {uniform = [0.09, 0.13]}
obstacle_radius = {uniform = [0.02, 0.04]}
contour_start_deg = {uniform = [0, 360]}
obstacle_bearing_deg = {uniform = [0, 360]}
"""


def query(db, sql: str, args: tuple = ()) -> list[tuple]:
    """The rows of ``sql`` on the SQLite database at ``db`` (the connection closed again)."""
    con = sqlite3.connect(db)
    try:
        return con.execute(sql, args).fetchall()
    finally:
        con.close()


def five_link_xml() -> str:
    """The seed arm with link 3 split into two 0.05 m links; home keeps the same tool pose."""
    xml = SEED_XML
    link3 = re.search(r'( *)<body name="link3" pos="0.12 0 0">.*?<site name="ccp2"[^>]*/>\n', xml, re.S)
    indent = link3.group(1)
    new_link3 = (
        f'{indent}<body name="link3" pos="0.12 0 0">\n'
        f'{indent}  <joint name="joint3"/>\n'
        f'{indent}  <geom name="link3" class="link" fromto="0 0 0 0.05 0 0"/>\n'
        f'{indent}  <site name="ccp2" class="ccp" pos="0.05 0 0"/>\n'
        f'{indent}  <body name="link4" pos="0.05 0 0">\n'
        f'{indent}  <joint name="joint4"/>\n'
        f'{indent}  <geom name="link4" class="link" fromto="0 0 0 0.05 0 0"/>\n'
    )
    xml = xml.replace(link3.group(0), new_link3)
    xml = xml.replace('<body name="link4" pos="0.10 0 0">', '<body name="link5" pos="0.05 0 0">')
    xml = xml.replace('<joint name="joint4"/>\n            <!--', '<joint name="joint5"/>\n            <!--')
    xml = xml.replace('<geom name="link4" class="tool"', '<geom name="link5" class="tool"')
    xml = xml.replace("</body>\n        </body>\n      </body>\n    </body>",
                      "</body>\n        </body>\n      </body>\n    </body>\n    </body>")
    xml = xml.replace('<position name="joint4" joint="joint4" class="planar4r"/>',
                      '<position name="joint4" joint="joint4" class="planar4r"/>\n'
                      '    <position name="joint5" joint="joint5" class="planar4r"/>')
    # Same tool pose: joint 4 straight (0), the old joint 4 angle moves to joint 5.
    xml = xml.replace('qpos="0.72 5.49 5.55 3.93" ctrl="0.72 5.49 5.55 3.93"',
                      'qpos="0.72 5.49 5.55 0 3.93" ctrl="0.72 5.49 5.55 0 3.93"')
    return xml


@pytest.fixture(scope="session")
def arm():
    return load_arm()


@pytest.fixture(scope="session")
def arm5():
    return load_arm_from_string(five_link_xml(), "five_link")

def contour_arc_path(arm, steps=80):
    """A smooth joint path whose tool rides the contour for ``steps`` references, in closed form.

    Joint 1 follows a chosen smooth schedule, the wrist point (tip minus tool) fixes links 2–3 by the
    two-link inverse kinematics on the home elbow branch, joint 4 closes the orientation. Links 1–3 stay
    > 13 mm clear of the obstacle for the first 80 of the 120 contour steps (asserted where used).
    """
    ref = task.references(arm)[: steps + 1]
    l1, l2, l3, l4 = arm.lengths
    alpha = np.arange(steps + 1) * arm.contour_step
    q1 = arm.home[0] + 0.5 * np.sin(alpha / 2) ** 2
    wrist = ref[:, :2] - l4 * np.stack([np.cos(ref[:, 2]), np.sin(ref[:, 2])], axis=1)
    gap = wrist - l1 * np.stack([np.cos(q1), np.sin(q1)], axis=1)
    c3 = (np.sum(gap**2, axis=1) - l2**2 - l3**2) / (2 * l2 * l3)
    assert np.all(np.abs(c3) < 1), "wrist out of reach"
    q3 = -np.arccos(c3)  # the home configuration's elbow branch
    q2 = np.arctan2(gap[:, 1], gap[:, 0]) - np.arctan2(l3 * np.sin(q3), l2 + l3 * np.cos(q3)) - q1
    q4 = ref[:, 2] - q1 - q2 - q3
    q = np.unwrap(np.stack([q1, q2, q3, q4], axis=1), axis=0)
    q += 2 * np.pi * np.round((arm.home - q[0]) / (2 * np.pi))
    q[0] = arm.home  # the task starts at θ0 (1 mm off its reference)
    return q

def contour_path(arm, steps: int, gain: float = 1e-4) -> np.ndarray:
    """Joint references along the first ``steps`` contour references: pose by Gauss–Newton, links
    pushed away from the obstacle in the null space (a stand-in for a solver, smooth and clear)."""
    refs = task.references(arm)
    q = arm.home.copy()
    out = [q.copy()]
    for k in range(1, steps + 1):
        for _ in range(6):
            jac = kinematics.pose_jacobian(arm, q)
            pinv = np.linalg.pinv(jac)
            d = clearance.link_distances(arm, q)[:-1]
            grad = clearance.link_distance_gradient(arm, q)[:-1]
            z = gain * (grad.T @ (1 / np.maximum(d, 1e-3) ** 2))
            q = q - pinv @ task.pose_error(kinematics.tool_pose(arm, q), refs[k])
            q = q + (np.eye(arm.n) - pinv @ jac) @ z
        out.append(q.copy())
    return np.array(out)
