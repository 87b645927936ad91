"""Shared fixtures: the seed arm, a 5-link variant, and MJCF text to edit into broken models."""

from __future__ import annotations

import re

import pytest

from mjredund.model import DEFAULT_MODEL, load_arm, load_arm_from_string

SEED_XML = DEFAULT_MODEL.read_text()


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
