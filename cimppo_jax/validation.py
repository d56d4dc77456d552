"""One-line checks of configuration values, run before anything is traced.

Each raises ``ValueError`` naming the field, the bad value and what is valid. NumPy only,
so any module can validate a string or a count without loading the penalty table.
"""

from __future__ import annotations

import numbers

import numpy as np


def check_choice(name: str, value, choices) -> None:
    """Raises ``ValueError`` naming ``value`` and the valid ``choices`` unless it is one of them."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"invalid {name} {value!r}; valid choices are {list(choices)}")


def check_positive_int(name: str, value, *, allow_none: bool = False) -> None:
    """Raises ``ValueError`` naming ``value`` unless it is an int >= 1 (or ``None`` if allowed)."""
    if value is None and allow_none:
        return
    if not isinstance(value, numbers.Integral) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{name} must be a positive int, got {value!r}")


def check_bool(name: str, value) -> None:
    """Raises ``ValueError`` naming ``value`` unless it is a bool."""
    if not isinstance(value, bool):
        raise ValueError(f"{name} must be a bool, got {value!r}")


def _concrete(value):
    # Only plain numbers and NumPy arrays are checked: inside jit/vmap the fields hold
    # tracers (or tree-util placeholders) that have no value to check.
    if isinstance(value, bool):
        return None
    if isinstance(value, numbers.Real):
        return np.asarray(float(value))
    if isinstance(value, np.ndarray) and np.issubdtype(value.dtype, np.number):
        return value
    return None


def check_index(name: str, value, size: int) -> None:
    """Raises ``ValueError`` naming ``value`` if a concrete number is not an index
    ``0..size-1`` (a traced value is not checked)."""
    v = _concrete(value)
    if v is not None and not np.all((v == np.round(v)) & (v >= 0) & (v < size)):
        raise ValueError(f"{name} must be an index 0..{size - 1}, got {value!r}")


def check_number(name: str, value, *, positive=False, nonnegative=False, below=None) -> None:
    """Raises ``ValueError`` naming ``value`` if a concrete number breaks its bound."""
    v = _concrete(value)
    if v is None:
        return
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if positive and not np.all(v > 0):
        raise ValueError(f"{name} must be > 0, got {value!r}")
    if nonnegative and not np.all(v >= 0):
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    if below is not None and not np.all(v < below):
        raise ValueError(f"{name} must be < {below}, got {value!r}")
