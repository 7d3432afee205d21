"""A config field's declared range: check_ranges names the field, the value and what is
allowed, for scalars and each element of a tuple, and leaves fields without a range alone."""

import dataclasses

import pytest

from stewart_vision.ranges import Range, check_ranges, declared, ranged


@dataclasses.dataclass(frozen=True)
class _Config:
    count: int = ranged(3, ge=1, le=5)
    share: float = ranged(0.5, gt=0.0, lt=1.0, hint='a fraction')
    pair: tuple = ranged((1.0, 2.0), ge=0.0)
    free: float = 1.0


@pytest.mark.parametrize('changes, message', [
    ({'count': 0}, 'count = 0 is below its minimum 1'),
    ({'count': 6}, 'count = 6 is above its maximum 5'),
    ({'count': 2.5}, 'count = 2.5 is not an integer'),
    ({'count': True}, 'count = True is not an integer'),
    ({'share': 0.0}, r'share = 0.0 must be > 0 \(allowed: > 0, < 1\); a fraction'),
    ({'share': 1.0}, 'share = 1.0 must be < 1'),
    ({'share': float('nan')}, 'share = nan is not a finite number'),
    ({'share': 'x'}, "share = 'x' is not a number"),
    ({'pair': (1.0, -1.0)}, r'pair = \(1.0, -1.0\) is below its minimum 0'),
])
def test_check_ranges_names_the_field_the_value_and_what_is_allowed(changes, message):
    with pytest.raises(ValueError, match=message):
        check_ranges(dataclasses.replace(_Config(), **changes))
    check_ranges(_Config(free=float('inf')))      # a field without a range is not checked


def test_a_range_has_one_bound_on_each_side_and_says_it():
    with pytest.raises(ValueError):
        Range(ge=0, gt=0)
    with pytest.raises(ValueError):
        Range(le=1, lt=1)
    assert Range(ge=1, le=200).text() == '>= 1, <= 200' and Range(gt=0).text() == '> 0'
    assert declared(_Config, 'count').range == Range(ge=1, le=5, integer=True)
    assert not declared(_Config, 'share').range.integer
    with pytest.raises(KeyError):
        declared(_Config, 'free')


@dataclasses.dataclass(frozen=True)
class _Typed:
    gain: float = ranged(1, ge=0.0)               # a whole-number default, a real field
    steps: tuple[int, int] = ranged((2, 3), ge=1)


def test_the_annotation_not_the_default_says_whether_only_integers_are_allowed():
    check_ranges(_Typed(gain=0.5))
    assert not declared(_Typed, 'gain').range.integer
    assert declared(_Typed, 'steps').range.integer
    with pytest.raises(ValueError, match=r'steps = \(2, 2.5\) is not an integer'):
        check_ranges(_Typed(steps=(2, 2.5)))
