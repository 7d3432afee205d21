"""The allowed range of a config field, declared once on the field.

A core config dataclass declares a numeric field with :func:`ranged`::

    scale_factor: int = ranged(30, ge=1, le=200, unit='px', doc='Coarse scan step')

Its ``validate()`` is :func:`check_ranges` (plus the rules that tie fields together), and the
ROS shell builds the parameter's descriptor (range, description, unit) from the same
declaration (:func:`declared`), so every bound is written in one place.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass

__all__ = ['Declared', 'Range', 'check_ranges', 'declared', 'declared_fields', 'ranged']

_KEY = 'stewart_vision.range'


@dataclass(frozen=True)
class Range:
    """An interval of allowed numbers: at most one lower bound (``ge`` inclusive or ``gt``
    exclusive), at most one upper (``le`` or ``lt``); ``integer``: whole numbers only (a bool
    is never a number here). Values must be finite."""
    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    integer: bool = False

    def __post_init__(self):
        if self.ge is not None and self.gt is not None:
            raise ValueError('a Range has one lower bound: ge or gt')
        if self.le is not None and self.lt is not None:
            raise ValueError('a Range has one upper bound: le or lt')

    @property
    def low(self) -> float | None:
        """The lower bound (inclusive or not), None for none."""
        return self.ge if self.ge is not None else self.gt

    @property
    def high(self) -> float | None:
        """The upper bound (inclusive or not), None for none."""
        return self.le if self.le is not None else self.lt

    def problem(self, value) -> str | None:
        """None if ``value`` is allowed, else what is wrong with it, as the end of a sentence
        that begins with the value ("is below its minimum 1")."""
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            return f'is not {"an integer" if self.integer else "a number"}'
        if self.integer and not isinstance(value, numbers.Integral):
            return 'is not an integer'
        if not math.isfinite(value):
            return 'is not a finite number'
        if self.ge is not None and value < self.ge:
            return f'is below its minimum {self.ge:g}'
        if self.gt is not None and value <= self.gt:
            return f'must be > {self.gt:g}'
        if self.le is not None and value > self.le:
            return f'is above its maximum {self.le:g}'
        if self.lt is not None and value >= self.lt:
            return f'must be < {self.lt:g}'
        return None

    def text(self) -> str:
        """The range as docs/parameters.md writes it: ``>= 1, <= 200``, ``> 0``, or ``''``."""
        parts = []
        for op, bound in (('>=', self.ge), ('>', self.gt), ('<=', self.le), ('<', self.lt)):
            if bound is not None:
                parts.append(f'{op} {bound:g}')
        return ', '.join(parts)


@dataclass(frozen=True)
class Declared:
    """A field's declaration: its range, a one-line description, its unit and a hint that a
    refusal adds (what to give instead)."""
    range: Range
    doc: str = ''
    unit: str = ''
    hint: str = ''


def ranged(default, *, ge=None, gt=None, le=None, lt=None, doc: str = '', unit: str = '',
           hint: str = ''):
    """A dataclass field with ``default`` whose value (each element, for a tuple) must lie in
    the range; integer-only when ``default`` is an int (or a tuple of ints)."""
    sample = default[0] if isinstance(default, tuple) and default else default
    integer = isinstance(sample, numbers.Integral) and not isinstance(sample, bool)
    decl = Declared(Range(ge=ge, gt=gt, le=le, lt=lt, integer=integer), doc, unit, hint)
    return dataclasses.field(default=default, metadata={_KEY: decl})


def declared(cls, name: str) -> Declared:
    """The declaration of field ``name`` of dataclass ``cls``; KeyError when it has none."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            if _KEY not in f.metadata:
                raise KeyError(f'{cls.__name__}.{name} declares no range')
            return f.metadata[_KEY]
    raise KeyError(f'{cls.__name__} has no field {name}')


def declared_fields(cls) -> dict[str, Declared]:
    """{field name: declaration} for every ranged field of ``cls``, in field order."""
    return {f.name: f.metadata[_KEY] for f in dataclasses.fields(cls) if _KEY in f.metadata}


def check_ranges(config) -> None:
    """Raise ValueError, one line naming the field, its value and what is allowed, for the
    first ranged field of ``config`` (a dataclass instance) outside its declared range."""
    for name, decl in declared_fields(type(config)).items():
        value = getattr(config, name)
        values = value if isinstance(value, (tuple, list)) else (value,)
        for v in values:
            problem = decl.range.problem(v)
            if problem:
                hint = f'; {decl.hint}' if decl.hint else ''
                raise ValueError(f'{name} = {value!r} {problem} (allowed: '
                                 f'{decl.range.text() or "any finite number"}){hint}')
