"""The one argument checker: arrays of a shape, finite numbers.

Every public function and constructor of efb_pin checks its arguments here, so that a bad
value fails early with one kind of message: it names the argument, what was received and
what is accepted (:class:`~efb_pin.errors.InvalidInput`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .errors import InvalidInput

__all__ = ["check_array", "check_int", "check_number", "shape_text"]

#: A shape to check against: ints are exact sizes, a str (e.g. "T", "n") is any size.
Shape = tuple


def shape_text(shape: Shape) -> str:
    """A shape as text: ``(T, 7)``, ``(3,)``; str entries stand for any size."""
    inner = ", ".join(str(s) for s in shape)
    return f"({inner},)" if len(shape) == 1 else f"({inner})"


def check_array(
    value: Any,
    name: str,
    shape: Shape,
    *,
    dtype: type = np.float64,
    finite: bool = True,
    copy: bool = False,
    readonly: bool = False,
) -> np.ndarray:
    """``value`` as an array of ``dtype`` and ``shape``, else :class:`InvalidInput`.

    Args:
        value: Anything numpy can turn into an array.
        name: The argument's name, for the message.
        shape: Sizes per axis; a str entry ("T", "n") accepts any size.
        dtype: The array's dtype (float64 by default; ``bool`` skips the finiteness test).
        finite: Refuse NaN and inf.
        copy: Return a copy even when ``value`` already is such an array.
        readonly: Mark the returned array read-only (implies a copy).
    """
    try:
        if copy or readonly:
            arr = np.array(value, dtype=dtype, copy=True)
        else:
            arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(
            f"{name} must be a numeric array of shape {shape_text(shape)}: {exc}"
        ) from None
    if arr.ndim != len(shape) or any(
        not isinstance(s, str) and a != s for a, s in zip(arr.shape, shape)
    ):
        raise InvalidInput(f"{name} must have shape {shape_text(shape)}, got {arr.shape}")
    if finite and dtype is not bool and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0].tolist()
        raise InvalidInput(f"{name} contains a non-finite value at index {bad}")
    if readonly:
        arr.setflags(write=False)
    return arr


def check_number(
    value: Any,
    name: str,
    *,
    minimum: float | None = None,
    positive: bool = False,
    below: float | None = None,
) -> float:
    """``value`` as a finite float, else :class:`InvalidInput`.

    Args:
        minimum: Smallest value accepted (inclusive).
        positive: Accept only values > 0.
        below: Accept only values < ``below``.
    """
    try:
        v = math.nan if isinstance(value, (bool, str, bytes)) else float(value)
    except (TypeError, ValueError):
        v = math.nan
    if positive:
        need = "a positive finite number"
    elif minimum is not None:
        need = f"a finite number >= {minimum:g}"
    else:
        need = "a finite number"
    if below is not None:
        need += f" below {below:g}"
    if (
        not math.isfinite(v)
        or (positive and v <= 0)
        or (minimum is not None and v < minimum)
        or (below is not None and v >= below)
    ):
        raise InvalidInput(f"{name} must be {need}, got {value!r}")
    return v


def check_int(value: Any, name: str, minimum: int = 0) -> int:
    """``value`` as an int >= ``minimum`` (bools refused), else :class:`InvalidInput`."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InvalidInput(f"{name}={value!r} must be an int >= {minimum}")
    return int(value)
