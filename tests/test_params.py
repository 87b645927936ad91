"""The one parameter validator, for every registered method: exact types, bounds, messages naming the field."""

from __future__ import annotations

import dataclasses
import math

import pytest

from mjredund.errors import MjRedundError, ParameterError
from mjredund.params import check_value, parse_text, specs
from mjredund.solvers import METHODS, get_method

FIELDS = [(name, field, spec) for name, m in METHODS.items() for field, spec in specs(m.params).items()]


def test_every_method_field_is_declared_with_a_spec():
    for name, m in METHODS.items():
        assert dataclasses.is_dataclass(m.params)
        assert {f.name for f in dataclasses.fields(m.params)} == set(specs(m.params)), name


@pytest.mark.parametrize(("method", "field", "spec"), FIELDS, ids=[f"{m}.{f}" for m, f, _ in FIELDS])
def test_defaults_pass_and_wrong_kinds_are_refused_by_name(method, field, spec):
    cls = METHODS[method].params
    cls()  # the defaults are valid
    wrong = {"flag": [1, "yes", None], "choice": ["nope", 1, None], "integer": [True, 1.5, 2.0, "3", None],
             "number": [True, math.nan, math.inf, "0.1"], "angles": [(), (math.nan,), 0.1]}[spec.kind]
    if spec.kind == "number" and not spec.optional:
        wrong.append(None)
    for value in wrong:
        with pytest.raises(ParameterError, match=rf"^`{field}` must be .*, it is "):
            cls(**{field: value})


@pytest.mark.parametrize(("method", "field", "spec"), [f for f in FIELDS if f[2].high is not None],
                         ids=[f"{m}.{f}" for m, f, s in FIELDS if s.high is not None])
def test_every_size_has_an_upper_bound_that_is_enforced(method, field, spec):
    cls = METHODS[method].params
    over = spec.high + 1 if spec.kind == "integer" else spec.high * 2 + 1
    value = (over,) if spec.kind == "angles" else over
    with pytest.raises(ParameterError, match=f"`{field}` must be"):
        cls(**{field: value})


def test_an_int_is_a_number_but_a_bool_is_not():
    ga = METHODS["ga"].params
    assert ga(crossover_fraction=1).crossover_fraction == 1.0
    assert isinstance(ga(crossover_fraction=1).crossover_fraction, float)
    with pytest.raises(ParameterError, match="`crossover_fraction` must be a number in \\[0, 1\\], it is True"):
        ga(crossover_fraction=True)
    with pytest.raises(ParameterError, match="^`max_iterations` must be an integer in \\[1, 10000\\], it is True$"):
        METHODS["ejm"].params(max_iterations=True)


def test_rules_between_fields_name_both():
    with pytest.raises(ParameterError, match="`elite` must be smaller than `population` \\(10\\), it is 10"):
        METHODS["ga"].params(population=10, elite=10)


@pytest.mark.parametrize(("text", "value"), [("true", True), ("TRUE", True), ("1", True), ("False", False),
                                             ("0", False)])
def test_flags_parse_exactly_true_false_one_zero(text, value):
    assert parse_text(METHODS["ga"].params, "repair", text) is value


@pytest.mark.parametrize("text", ["no", "maybe", "yes", "", "2", "truee"])
def test_other_flag_words_are_refused(text):
    with pytest.raises(ParameterError, match="^`repair` must be true or false, it is "):
        parse_text(METHODS["ga"].params, "repair", text)


def test_text_is_typed_by_the_field():
    ga = METHODS["ga"]
    p = ga.parse_params({"population": "60", "crossover_fraction": "0.5", "delta_theta": "0.1,0.1,0.1,0.1"})
    assert (p.population, p.crossover_fraction, p.delta_theta) == (60, 0.5, (0.1, 0.1, 0.1, 0.1))
    assert get_method("gpm-mxdc").parse_params({"d_ref": "None"}).d_ref is None
    with pytest.raises(ParameterError, match="^ga: `population` must be an integer in \\[2, 10000\\], it is '1e9'"):
        ga.parse_params({"population": "1e9"})


def test_unknown_names_list_the_valid_ones():
    with pytest.raises(MjRedundError, match="^unknown method 'nope'; valid: gpm-mxdc, gpm-rpf, ejm, ga, optimal"):
        get_method("nope")
    with pytest.raises(MjRedundError, match="^ga: unknown parameter 'foo'; valid: population, tournament"):
        get_method("ga").parse_params({"foo": "1"})


def test_check_value_bounds_are_inclusive_unless_open():
    spec = specs(METHODS["gpm-rpf"].params)["rho0"]  # (0, 10] m
    assert check_value("rho0", 10, spec) == 10.0
    with pytest.raises(ParameterError, match=r"`rho0` must be a number in \(0, 10\] \[m\], it is 0"):
        check_value("rho0", 0, spec)
