"""Build a frozen dataclass from an instance, a dict of overrides, or None."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, TypeVar

T = TypeVar("T")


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
