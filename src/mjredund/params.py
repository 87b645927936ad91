"""One validator for every method's parameter dataclass: exact types, ranges, and a message naming the field.

A parameter dataclass derives from :class:`Params` and declares each field with :func:`number`,
:func:`integer`, :func:`flag`, :func:`choice` or :func:`angles`; ``__post_init__`` checks every field and
then calls the class's own :meth:`Params.check` for rules that tie fields together. Types are exact: a
bool is not a number, an integer field refuses 1.5 (and 2.0), a number field takes an int and stores it
as a float; NaN and infinities are refused everywhere. Every size has an upper bound, so no parameter
can ask for more memory than a laptop has (docs/limits.md lists them).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from mjredund.errors import ParameterError


@dataclass(frozen=True)
class Spec:
    """What a field accepts: its kind, bounds (inclusive unless ``*_open``), choices and unit."""

    kind: str  # "number", "integer", "flag", "choice", "angles"
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] = ()
    optional: bool = False  # None is allowed
    unit: str = ""

    def describe(self) -> str:
        """The accepted values in words, e.g. 'an integer in [1, 10000]'."""
        if self.kind == "flag":
            return "true or false"
        if self.kind == "choice":
            return "one of " + ", ".join(self.choices)
        what = {"number": "a number", "integer": "an integer", "angles": "a list of angles"}[self.kind]
        lo = "(" if self.low_open else "["
        hi = ")" if self.high_open else "]"
        if self.low is not None or self.high is not None:
            low = "-inf" if self.low is None else f"{self.low:g}"
            high = "inf" if self.high is None else f"{self.high:g}"
            what += f" in {lo}{low}, {high}{hi}"
        if self.unit:
            what += f" [{self.unit}]"
        if self.optional:
            what += " or None"
        return what


def _field(default: Any, spec: Spec) -> Any:
    return dataclasses.field(default=default, metadata={"spec": spec})


def number(default: float | None, low: float | None = None, high: float | None = None, *, low_open: bool = False,
           high_open: bool = False, unit: str = "", optional: bool = False) -> Any:
    """A finite real number field."""
    return _field(default, Spec("number", low, high, low_open, high_open, optional=optional, unit=unit))


def integer(default: int, low: int, high: int, unit: str = "") -> Any:
    """A whole-number field (an int, never a bool or a float)."""
    return _field(default, Spec("integer", low, high, unit=unit))


def flag(default: bool) -> Any:
    """A boolean field (True or False only)."""
    return _field(default, Spec("flag"))


def choice(default: str, choices: tuple[str, ...]) -> Any:
    """A field that takes one of a few words."""
    return _field(default, Spec("choice", choices=tuple(choices)))


def angles(default: tuple[float, ...] | None, low: float, high: float, *, low_open: bool = True) -> Any:
    """A tuple of angles [rad], each in the bounds, or None."""
    return _field(default, Spec("angles", low, high, low_open=low_open, optional=True, unit="rad"))


def _in_bounds(value: float, spec: Spec) -> bool:
    if spec.low is not None and (value < spec.low or (spec.low_open and value == spec.low)):
        return False
    return not (spec.high is not None and (value > spec.high or (spec.high_open and value == spec.high)))


def _is_real(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def check_value(name: str, value: Any, spec: Spec) -> Any:
    """``value`` normalised (ints of a number field become floats, lists tuples), or ParameterError."""
    def bad() -> ParameterError:
        return ParameterError(f"`{name}` must be {spec.describe()}, it is {value!r}")

    if value is None:
        if spec.optional:
            return None
        raise bad()
    if spec.kind == "flag":
        if not isinstance(value, bool):
            raise bad()
        return value
    if spec.kind == "choice":
        if value not in spec.choices:
            raise bad()
        return value
    if spec.kind == "integer":
        if not (isinstance(value, int) and not isinstance(value, bool) and _in_bounds(value, spec)):
            raise bad()
        return value
    if spec.kind == "number":
        if not (_is_real(value) and _in_bounds(value, spec)):
            raise bad()
        return float(value)
    if spec.kind == "angles":
        if not (isinstance(value, list | tuple) and value and len(value) <= 64
                and all(_is_real(v) and _in_bounds(v, spec) for v in value)):
            raise bad()
        return tuple(float(v) for v in value)
    raise AssertionError(spec.kind)


def specs(cls: type) -> dict[str, Spec]:
    """Each field's Spec, by name, in declaration order."""
    return {f.name: f.metadata["spec"] for f in dataclasses.fields(cls)}


@dataclass(frozen=True)
class Params:
    """Base of every parameter dataclass: validated on construction, then :meth:`check`."""

    def __post_init__(self):
        for name, spec in specs(type(self)).items():
            object.__setattr__(self, name, check_value(name, getattr(self, name), spec))
        self.check()

    def check(self) -> None:
        """Rules that tie fields together; raise ParameterError naming the fields."""

    def record(self) -> dict[str, Any]:
        """The parameters as a JSON-ready dict (tuples as lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}


_TRUE, _FALSE = ("true", "1"), ("false", "0")


def parse_text(cls: type, name: str, text: str) -> Any:
    """The value of field ``name`` of ``cls`` written as command-line text, typed by its Spec.

    Flags take true/false or 1/0 (any case); optional fields take None; angle lists are comma-separated
    (brackets optional). The value is checked by the field's Spec.
    """
    fields = specs(cls)
    if name not in fields:
        raise ParameterError(f"unknown parameter '{name}'; valid: {', '.join(fields)}")
    spec = fields[name]
    raw = text.strip()
    value: Any = raw
    if spec.optional and raw.lower() == "none":
        value = None
    elif spec.kind == "flag":
        if raw.lower() in _TRUE:
            value = True
        elif raw.lower() in _FALSE:
            value = False
    elif spec.kind == "integer":
        try:
            value = int(raw)
        except ValueError:
            pass
    elif spec.kind == "number":
        try:
            value = float(raw)
        except ValueError:
            pass
    elif spec.kind == "angles":
        try:
            value = tuple(float(v) for v in raw.strip("[]()").split(","))
        except ValueError:
            pass
    return check_value(name, value, spec)
