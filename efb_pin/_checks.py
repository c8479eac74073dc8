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

__all__ = ["MAX_SEED", "check_array", "check_int", "check_number", "check_seed", "shape_text"]

MAX_SEED = 2**64 - 1
"""The largest seed accepted anywhere: NumPy, torch and the HDF5 store all take unsigned
64-bit seeds (an HDF5 attribute holds up to 2**64 - 1; torch refuses more)."""


def short_repr(value: Any, limit: int = 60) -> str:
    """``repr(value)``, cut to about ``limit`` characters (a 400-digit int stays readable)."""
    try:
        text = repr(value)
    except Exception:  # noqa: BLE001 - a broken __repr__ must not hide the real message
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else f"{text[: limit - 15]}...{text[-10:]} ({len(text)} chars)"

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
    if isinstance(value, (np.ndarray, np.generic)) and value.dtype.kind == "c" and dtype is not bool:
        # numpy would drop the imaginary part with only a warning
        raise InvalidInput(f"{name} must be a real numeric array of shape {shape_text(shape)}, "
                           f"got complex values (dtype {value.dtype})")
    try:
        if copy or readonly:
            arr = np.array(value, dtype=dtype, copy=True)
        else:
            arr = np.asarray(value, dtype=dtype)
    except OverflowError:
        raise InvalidInput(
            f"{name} holds a number too large for a float64 (|x| <= 1.8e308 accepted): "
            f"{short_repr(value)}"
        ) from None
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
    except (TypeError, ValueError, OverflowError):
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
        raise InvalidInput(f"{name} must be {need}, got {short_repr(value)}")
    return v


def check_int(value: Any, name: str, minimum: int = 0, maximum: int | None = None) -> int:
    """``value`` as an int >= ``minimum`` (and <= ``maximum``; bools refused), else
    :class:`InvalidInput`."""
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, np.integer))
        or value < minimum
        or (maximum is not None and value > maximum)
    ):
        need = f"an int >= {minimum}" if maximum is None else f"an int from {minimum} to {maximum}"
        raise InvalidInput(f"{name}={short_repr(value)} must be {need}")
    return int(value)


def check_seed(value: Any, name: str = "seed", offset: int = 0, minimum: int = 0) -> int:
    """A seed: an int from ``minimum`` (0) to :data:`MAX_SEED` (2**64 - 1), else
    :class:`InvalidInput`.

    ``offset`` is the largest amount the caller adds to it (e.g. trial seeds ``seed + i``),
    so that every derived seed stays in range too. (Training seeds go to torch alone, which
    also takes negative ones: ``minimum=-2**63`` there.)
    """
    top = MAX_SEED - int(offset)
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, np.integer))
        or not minimum <= value <= top
    ):
        low = "-2**63" if minimum == -(2**63) else str(minimum)
        limit = "2**64 - 1" if not offset else f"2**64 - 1 - {int(offset)} = {top}"
        raise InvalidInput(
            f"{name}={short_repr(value)} is not a valid seed; seeds are integers from {low} to {limit}"
        )
    return int(value)
