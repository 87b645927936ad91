"""ejm_kernel: the compiled transpose path gives the Python path's results to the last bit."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

pytest.importorskip("numba")

from mjredund.solvers import ejm, ejm_kernel  # noqa: E402
from mjredund.solvers.linalg import (  # noqa: E402
    Chain,
    extended_system_small,
    forward_small,
    pinv_apply_small,
    transpose_step_small,
)
from mjredund.task import Problem  # noqa: E402

# From Python 3.12 on, sum() of floats is compensated (Neumaier): the Python path then rounds its sums
# differently, while the kernel keeps the plain left-to-right sums of 3.11.
same_sums = pytest.mark.skipif(sys.version_info >= (3, 12), reason="sum() is compensated from Python 3.12")


def solve_both(problem: Problem, params: ejm.EjmParams, monkeypatch) -> tuple:
    """(compiled, Python) results of the same EJM run."""
    compiled = ejm.solve(problem, params)
    with monkeypatch.context() as m:
        m.setattr(ejm, "_compiled_transpose", lambda: None)
        python = ejm.solve(problem, params)
    return compiled, python


@same_sums
@pytest.mark.parametrize("which", ["arm"])
@pytest.mark.parametrize("mode", ["ccp", "links"])
def test_whole_walk_is_bit_identical(request, which, mode, monkeypatch):
    """The iteration is chaotic (1e-13 rad in θ0 moves a total by 0.2 rad): equal to the last bit, or wrong."""
    problem = Problem(request.getfixturevalue(which), mode)
    compiled, python = solve_both(problem, ejm.EjmParams(), monkeypatch)
    assert python.success and compiled.success, (python.message, compiled.message)
    assert np.array_equal(compiled.q, python.q)
    assert np.array_equal(compiled.iterations, python.iterations)


@same_sums
def test_failures_are_the_same(arm, monkeypatch):
    """A cap too small for ε_d stops both paths at the same step with the same message."""
    compiled, python = solve_both(Problem(arm, "links"), ejm.EjmParams(transpose_iterations=3), monkeypatch)
    assert not python.success and python.message.startswith("step 1: the transpose iteration missed ε_d")
    assert compiled.message == python.message and compiled.failed_step == python.failed_step
    assert np.array_equal(compiled.q, python.q)


@same_sums
def test_distance_failure_is_the_same(arm):
    """A start with a guard inside the obstacle: no step, the same message."""
    problem = Problem(arm, "ccp")
    chain, params = Chain.of(problem), ejm.EjmParams()
    rng = np.random.default_rng(3)
    for q in arm.home + rng.uniform(-1.5, 1.5, size=(2000, arm.n)):
        if min(extended_system_small(chain, q.tolist())[2]) <= 0:
            break
    else:
        pytest.fail("no configuration with a guard inside the obstacle")
    tol = problem.tolerance
    expected = ejm._transpose_correct(chain, problem.references[1].tolist(), q.tolist(), tol.tolist(), params)
    out = ejm_kernel.transpose_correct(*ejm_kernel.chain_arrays(chain), problem.references[1], q, tol,
                                       params.transpose_iterations, params.max_reference_move, params.tol,
                                       params.max_iterations)
    assert expected[2] == ejm._transpose_failure(out[2], out[1], out[3]) is not None
    assert out[0].tolist() == expected[0] and out[1] == expected[1]


@same_sums
@pytest.mark.parametrize("mode", ["ccp", "links"])
def test_building_blocks_are_bit_identical(arm, arm5, mode):
    """Forward pass, extended system, transpose step and J⁺v at random configurations (both link models)."""
    rng = np.random.default_rng(7)
    for a in (arm, arm5):
        chain = Chain.of(Problem(a, mode))
        arrays = ejm_kernel.chain_arrays(chain)
        for q in a.home + rng.uniform(-1.5, 1.5, size=(50, a.n)):
            pose, J, d, _, fc, Jx = extended_system_small(chain, q.tolist())
            if min(d) <= 0:
                continue
            pose2, d2, fc2, Jx2 = ejm_kernel._extended(*arrays, q)
            assert pose2.tolist() == pose and d2.tolist() == d and fc2.tolist() == fc and Jx2.tolist() == Jx
            assert ejm_kernel._forward(arrays[0], arrays[1], q)[5].tolist() == forward_small(chain, q)[4] == J
            e = rng.normal(size=a.n)
            for rows in (3, a.n):
                assert ejm_kernel._transpose_step(Jx2, e, rows).tolist() == transpose_step_small(Jx, e.tolist(), rows)
            assert ejm_kernel._pinv_apply(np.array(J), e[:3]).tolist() == pinv_apply_small(J, e[:3].tolist())


def test_hypot_is_cpython_hypot():
    """libm's hypot differs from CPython's in the last bit for ~0.5 % of inputs; the port must not."""
    rng = np.random.default_rng(11)
    x = rng.normal(size=20000) * 10.0 ** rng.uniform(-8, 8, size=20000)
    y = x * rng.uniform(-2, 2, size=20000)
    for a, b in zip(x.tolist(), y.tolist(), strict=True):
        assert ejm_kernel._hypot(a, b) == math.hypot(a, b)
    assert ejm_kernel._hypot(0.0, -0.0) == 0.0 and ejm_kernel._hypot(-3.0, 4.0) == 5.0
