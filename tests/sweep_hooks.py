"""Test-only methods for sweeps, registered on import (``--plugin sweep_hooks``): one that raises, one
that outlives any case timeout, one that kills its worker process."""

from __future__ import annotations

import os
import time

from mjredund import solvers


def _raise(problem, params=None, rng=None):
    raise RuntimeError("injected failure")


def _slow(problem, params=None, rng=None):
    time.sleep(120)
    raise AssertionError("a slow case should have been stopped by its timeout")


def _crash(problem, params=None, rng=None):
    os._exit(3)


for _name, _solve in (("test-raise", _raise), ("test-slow", _slow), ("test-crash", _crash)):
    solvers.METHODS[_name] = solvers.Method(_name, _solve, None, paper=False)
