"""ParameterSpec: the check of a value against its spec, per-joint specs, markdown."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from spheroplat_ros.core.parameters import (
    ParameterSpec,
    StringList,
    by_name,
    check_value,
    expand,
    markdown,
)

FINITE = st.floats(allow_nan=False, allow_infinity=False, width=64)


@given(low=FINITE, span=st.floats(0.0, 1e12), value=st.floats(width=64))
def test_a_float_is_accepted_exactly_when_finite_and_within_its_bounds(low, span, value):
    spec = ParameterSpec('x.y', float, 'm', 'a length', low, low + span)
    inside = math.isfinite(value) and spec.low <= value <= spec.high
    reason = check_value(spec, value)
    assert (reason is None) == inside
    if reason is not None:
        assert reason.startswith('x.y ')


@given(low=st.integers(-(2**31), 2**31), span=st.integers(0, 2**32), value=st.integers())
def test_an_int_is_accepted_exactly_within_its_bounds(low, span, value):
    spec = ParameterSpec('n', int, '', 'a count', low, low + span)
    assert (check_value(spec, value) is None) == (low <= value <= low + span)


@given(
    value=st.one_of(
        st.booleans(),
        st.integers(),
        FINITE,
        st.text(min_size=1),
        st.lists(st.sampled_from(['yaw', 'crank']), min_size=1),
    )
)
def test_a_value_of_another_type_is_refused(value):
    for kind in (bool, int, float, str, StringList):
        spec = ParameterSpec('p', kind, '', 'anything')
        fits = {
            bool: isinstance(value, bool),
            int: isinstance(value, int) and not isinstance(value, bool),
            float: isinstance(value, int | float) and not isinstance(value, bool),
            str: isinstance(value, str),
            StringList: isinstance(value, list),
        }[kind]
        assert (check_value(spec, value) is None) == fits, (kind, value)


def test_choices_and_empty_values():
    direction = ParameterSpec('d', int, '', 'sign', -1, 1, choices=(1, -1))
    assert [check_value(direction, v) is None for v in (-1, 0, 1)] == [True, False, True]
    fault = ParameterSpec('f', str, '', 'fault', choices=('', 'jam'))
    assert check_value(fault, '') is None and check_value(fault, 'smoke') is not None
    assert check_value(ParameterSpec('c', str, '', 'channel'), '') == 'c must not be empty'
    joints = ParameterSpec('j', StringList, '', 'joints', choices=('yaw', 'crank'))
    assert check_value(joints, ['crank']) is None
    assert check_value(joints, []) == 'j must not be empty'
    assert 'pitch' in check_value(joints, ['yaw', 'pitch'])


def test_specs_refuse_what_cannot_be_checked():
    with pytest.raises(TypeError):
        ParameterSpec('s', str, '', 'text', 0.0, 1.0)
    with pytest.raises(ValueError, match='empty range'):
        ParameterSpec('x', float, '', 'x', 1.0, 0.0)
    with pytest.raises(TypeError):
        ParameterSpec('t', tuple, '', 'x')  # type: ignore[arg-type]
    with pytest.raises(ValueError, match='twice'):
        by_name([ParameterSpec('a', int, '', 'a'), ParameterSpec('a', int, '', 'b')])


def test_per_joint_specs_expand_per_joint_in_place():
    specs = [
        ParameterSpec('g.a', int, '', 'a'),
        ParameterSpec('d.{joint}.x', int, '', 'x of {joint}'),
        ParameterSpec('d.{joint}.y', int, '', 'y'),
        ParameterSpec('g.b', int, '', 'b'),
    ]
    assert [s.name for s in expand(specs, ('yaw', 'crank'))] == [
        'g.a',
        'd.yaw.x',
        'd.yaw.y',
        'd.crank.x',
        'd.crank.y',
        'g.b',
    ]
    assert expand(specs, ('yaw',))[1].description == 'x of yaw'


def test_markdown_is_a_table_per_group():
    text = markdown(
        [
            ParameterSpec('a.x', float, 'm', 'x | y', 0.0, 1.0),
            ParameterSpec('b.y', str, '', 'y', choices=('p', 'q'), read_only=True),
            ParameterSpec('a.z', bool, '', 'z'),
        ]
    )
    assert text.startswith('## a\n') and text.count('## ') == 2
    assert '| `a.x` | float | m | [0, 1] | no | x \\| y |' in text
    assert "| `b.y` | str |  | one of 'p', 'q' | yes | y |" in text
    assert text.index('`a.z`') < text.index('## b')
