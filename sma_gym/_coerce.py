"""Build a frozen dataclass from an instance, a dict of overrides, or None."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")

ABSOLUTE_ZERO = -273.15  # °C


def is_real(value: Any) -> bool:
    """A real number, Python or numpy scalar; not a bool (numpy bools are not numpy integers)."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def is_finite_real(value: Any) -> bool:
    """A real number (`is_real`) that is finite; an integer too large for a float is not."""
    if not is_real(value):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def checked_real(label: str, value: Any, ok: Callable[[float], bool], expected: str) -> float:
    """``value`` as a float, or ValueError naming ``label``, the value and what was ``expected``
    unless it is a finite real number for which ``ok`` holds."""
    if not is_finite_real(value) or not ok(float(value)):
        raise ValueError(f"{label} must be {expected}, got {value!r}")
    return float(value)


def check_temperature(label: str, value: Any) -> float:
    """``value`` (°C) as a float, or ValueError naming ``label`` unless finite and above absolute zero."""
    expected = f"a finite temperature above absolute zero ({ABSOLUTE_ZERO} °C)"
    return checked_real(label, value, lambda t: t > ABSOLUTE_ZERO, expected)


def is_integer(value: Any) -> bool:
    """An integer, Python or numpy; not a bool."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


class FieldError(ValueError):
    """A ValueError about named fields: ``fields`` (names) and ``rule`` (a short label of the
    violated condition, the same for every value that breaks it)."""

    def __init__(self, message: str, fields: tuple[str, ...], rule: str) -> None:
        super().__init__(message)
        self.fields = tuple(fields)
        self.rule = rule


def coerce_dataclass(cls: type[T], value: Any, label: str) -> T:
    """``cls()`` for None, ``value`` if already a ``cls``, ``cls(**value)`` for a mapping."""
    if value is None:
        return cls()
    if isinstance(value, cls):
        return value
    if isinstance(value, Mapping):
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(value) - names)
        if unknown:
            raise ValueError(f"unknown {label} field(s) {unknown}; expected some of {sorted(names)}")
        return cls(**value)
    raise TypeError(f"{label} must be a {cls.__name__}, a dict of field overrides or None, got {value!r}")


def check_fields(
    obj: Any, label: str, positive: tuple[str, ...] = (), nonnegative: tuple[str, ...] = ()
) -> None:
    """In a frozen dataclass's ``__post_init__``: every field a finite real, stored as float,
    the ``positive`` ones > 0 and the ``nonnegative`` ones >= 0."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if not is_real(value):
            raise TypeError(f"{label}.{f.name} must be a real number, got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"{label}.{f.name} must be finite, got {value!r}")
        object.__setattr__(obj, f.name, float(value))
    for names, bound, op in ((positive, "> 0", float.__gt__), (nonnegative, ">= 0", float.__ge__)):
        for name in names:
            if not op(getattr(obj, name), 0.0):
                message = f"{label}.{name} must be {bound}, got {getattr(obj, name)!r}"
                raise FieldError(message, fields=(name,), rule=f"{name} {bound}")
