"""The allowed range of a config field, declared once on the field.

A core config dataclass declares a numeric field with :func:`ranged`::

    scale_factor: int = ranged(30, ge=1, le=200, unit='px', doc='Coarse scan step')

The field's annotation says whether only whole numbers are allowed (``int``, or a tuple of
``int``). Its ``validate()`` is :func:`check_ranges` (plus the rules that tie fields
together), and the ROS shell builds the parameter's descriptor (range, description, unit) from
the same declaration (:func:`declared`), so every bound is written in one place.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import typing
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
    the range; integer-only when the field is annotated ``int`` (or a tuple of ``int``)."""
    decl = Declared(Range(ge=ge, gt=gt, le=le, lt=lt), doc, unit, hint)
    return dataclasses.field(default=default, metadata={_KEY: decl})


def _integer(annotation) -> bool:
    if typing.get_origin(annotation) is tuple:
        args = [a for a in typing.get_args(annotation) if a is not Ellipsis]
        return bool(args) and all(a is int for a in args)
    return annotation is int


@functools.lru_cache(maxsize=None)
def _declarations(cls) -> dict[str, Declared]:
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        if _KEY in f.metadata:
            decl = f.metadata[_KEY]
            out[f.name] = dataclasses.replace(
                decl, range=dataclasses.replace(decl.range, integer=_integer(hints[f.name])))
    return out


def declared(cls, name: str) -> Declared:
    """The declaration of field ``name`` of dataclass ``cls``; KeyError when it has none."""
    found = _declarations(cls).get(name)
    if found is None:
        if name in {f.name for f in dataclasses.fields(cls)}:
            raise KeyError(f'{cls.__name__}.{name} declares no range')
        raise KeyError(f'{cls.__name__} has no field {name}')
    return found


def declared_fields(cls) -> dict[str, Declared]:
    """{field name: declaration} for every ranged field of ``cls``, in field order."""
    return dict(_declarations(cls))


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
