"""The dependency ranges, the lock and the lower bounds agree: what .ci/run installs is what pyproject allows."""

from __future__ import annotations

import importlib.util
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def _lock_module():
    spec = importlib.util.spec_from_file_location("lock", ROOT / "scripts" / "lock.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def locked() -> dict[str, str]:
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        if line and not line.startswith("#"):
            name, _, version = line.partition("==")
            pins[canonicalize_name(name)] = version
    return pins


def requirements(group: list[str]) -> list[Requirement]:
    return [Requirement(r) for r in group]


@pytest.mark.parametrize("req", requirements(PYPROJECT["project"]["dependencies"]
                                             + PYPROJECT["project"]["optional-dependencies"]["dev"]), ids=str)
def test_the_lock_pins_every_dependency_inside_its_range(req):
    pins = locked()
    assert canonicalize_name(req.name) in pins, f"{req.name} is not in constraints.txt: run scripts/lock.py"
    assert req.specifier.contains(pins[canonicalize_name(req.name)], prereleases=True), \
        f"constraints.txt pins {req.name}=={pins[canonicalize_name(req.name)]}, outside {req.specifier}"


@pytest.mark.parametrize("req", requirements(PYPROJECT["project"]["dependencies"]), ids=str)
def test_every_runtime_dependency_has_a_lower_and_an_upper_bound(req):
    ops = {s.operator for s in req.specifier}
    assert ">=" in ops and "<" in ops, f"{req} needs a tested lower bound (>=) and an upper bound (<)"


def test_lower_bounds_are_the_ranges_own():
    lines = _lock_module().lower_bounds(PYPROJECT["project"]["dependencies"])
    for line, req in zip(lines, requirements(PYPROJECT["project"]["dependencies"]), strict=True):
        name, _, version = line.partition("==")
        assert name == req.name and req.specifier.contains(version), (line, str(req))


def test_the_installed_mujoco_is_inside_its_tested_range():
    req = next(r for r in requirements(PYPROJECT["project"]["dependencies"]) if r.name == "mujoco")
    assert req.specifier.contains(metadata.version("mujoco")), (metadata.version("mujoco"), str(req))
