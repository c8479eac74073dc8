"""The one argument checker: arrays of a shape, finite numbers.

Every public function and constructor of efb_pin checks its arguments here, so that a bad
value fails early with one kind of message: it names the argument, what was received and
what is accepted (:class:`~efb_pin.errors.InvalidInput`).
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from .errors import InvalidInput

__all__ = [
    "MAX_BATCH_SIZE",
    "MAX_DEMOS",
    "MAX_DT",
    "MAX_EPOCHS",
    "MAX_PLAN_SAMPLES",
    "MAX_RECORDINGS",
    "MAX_SEED",
    "MAX_STRIDE",
    "MAX_STUDY_TRAININGS",
    "MAX_STUDY_TRIALS",
    "MAX_SUBSTEPS",
    "MAX_THREADS",
    "MAX_TIMING_STEPS",
    "MAX_TRIALS",
    "MAX_VARIATION",
    "MIN_DT",
    "check_array",
    "check_instance",
    "check_int",
    "check_items",
    "check_number",
    "check_path",
    "check_seed",
    "shape_text",
]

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

# ----------------------------------------------------------------------------- limits
# Every size and count a user gives is bounded where it is given, so that a typo (an extra
# zero or six) is one clear error up front instead of a MemoryError, a full disk or a run of
# days. The bounds are generous (tens to hundreds of times what the study uses) but real;
# each says what reaching it would cost. Rates: about 1.3 s of simulation per 12 s
# demonstration, 1 s per autonomous trial, 0.25 s (MLP) to 2 s (LSTM) per training epoch
# (the study's DEFAULT_RATES); a demonstration holds about 0.5 kB per 2 ms sample (3.2 MB for
# 'A', 12 s); a trial run in the study's lockstep batch about 6 MB.

MAX_TRIALS = 1000
"""Trials of one evaluation (the paper: 5). 1000 is about 17 min of simulation, and the
study runs an evaluation's trials in lockstep, holding about 6 MB each (6 GB at the bound);
beyond that the batch no longer fits a workstation's memory (10**9 was a MemoryError)."""

MAX_DEMOS = 1000
"""Demonstrations of one collection (the paper: 7). 1000 is about 22 min of simulation and
3 to 5 GB held in memory until the file is written whole at the end."""

MAX_EPOCHS = 100_000
"""Training epochs (the paper: 1000): 7 hours for the MLP at 0.25 s an epoch, 2 days for
the LSTM at 2 s."""

MAX_RECORDINGS = 100
"""Upper-layer recordings per character in a study (the paper's preset: 3): each is a
collection and multiplies every cell's evaluations."""

MAX_THREADS = 1024
"""Torch threads of a training: more than the cores of any machine this runs on (each thread
reserves its own stack and scratch memory)."""

MAX_SUBSTEPS = 100
"""Plant integration substeps per 2 ms control period (default 2): the simulation's cost
grows with them, 50 times the default's at the bound."""

MAX_STRIDE = 100
"""Control periods per network step (the paper: 10 = 20 ms): 100 is a 0.2 s network step,
slower than the writing it must follow."""

MAX_TIMING_STEPS = 10_000
"""The upper layer's horizon and refresh [network steps] (the paper: 10): 10,000 steps are
200 s, ten times the longest recording (targets past a recording's end are its last one)."""

MAX_BATCH_SIZE = 100_000
"""Sequences per optimisation step (the paper: 16); a batch larger than the training set is
the whole set, and 100,000 sequences would be 10,000 demonstrations."""

MIN_DT = 1e-4
MAX_DT = 0.02
"""The control period's range [s] (the rig's: 2 ms): from 10 kHz (20 times the samples, time
and memory of the default) to 50 Hz (the network's own 20 ms step)."""

MAX_PLAN_SAMPLES = 300_000
"""Control periods of one writing plan (the longest character, 'M', takes 10,000): 10 min of
writing at 2 ms, about 2 min of simulation and 150 MB of recording per demonstration. A
slower style (``OperatorStyle(speed=0)`` once planned at 0.1 mm/s and hung the collection)
is refused before anything is allocated."""

MAX_VARIATION = 4.0
"""The largest ``variation_amount`` of a collection (the paper's: 1): the drawn speed, size
and pressure multipliers stay in 0.4-1.6, 0.68-1.32 and 0.2-1.8 (at 5 the pressure could
reach 0, at 6.7 the speed)."""

MAX_STUDY_TRIALS = 1_000_000
"""Autonomous trials of one whole study (the paper's preset: 1,200; the committed studies:
360 to 2,160): 1,000,000 trials are 12 days of one core."""

MAX_STUDY_TRAININGS = 10_000
"""Trainings of one whole study (the paper's preset: 12): at the paper's 1000 epochs,
10,000 MLP trainings are a month of one core."""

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
    minimum: float | None = None,
    positive: bool = False,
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
        minimum: Refuse entries below it.  positive: Refuse entries <= 0.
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
    low = (arr <= 0) if positive else (arr < minimum) if minimum is not None else None
    if low is not None and np.any(low):
        need = "positive" if positive else f">= {minimum:g}"
        bad = np.argwhere(low)[0].tolist()
        raise InvalidInput(f"{name} must hold values {need}, got {short_repr(arr.tolist())} "
                           f"(index {bad})")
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
    maximum: float | None = None,
) -> float:
    """``value`` as a finite float, else :class:`InvalidInput`.

    Args:
        minimum: Smallest value accepted (inclusive).
        positive: Accept only values > 0.
        below: Accept only values < ``below``.
        maximum: Largest value accepted (inclusive).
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
    if maximum is not None:
        need += f" and <= {maximum:g}" if positive or minimum is not None else f" <= {maximum:g}"
    if (
        not math.isfinite(v)
        or (positive and v <= 0)
        or (minimum is not None and v < minimum)
        or (below is not None and v >= below)
        or (maximum is not None and v > maximum)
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


def check_seed(value: Any, name: str = "seed", offset: int = 0, minimum: int = 0,
               maximum: int = MAX_SEED) -> int:
    """A seed: an int from ``minimum`` (0) to ``maximum`` (:data:`MAX_SEED`, 2**64 - 1), else
    :class:`InvalidInput`.

    ``offset`` is the largest amount the caller adds to it (e.g. trial seeds ``seed + i``),
    so that every derived seed stays in range too. (Training seeds go to torch alone, which
    also takes negative ones: ``minimum=-2**63`` there; a plant's seed is stored as int64 with
    its recording: ``maximum=2**63 - 1`` there.)
    """
    top = int(maximum) - int(offset)
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, np.integer))
        or not minimum <= value <= top
    ):
        low = "-2**63" if minimum == -(2**63) else str(minimum)
        names = {2**64 - 1: "2**64 - 1", 2**63 - 1: "2**63 - 1"}
        high = names.get(int(maximum), str(int(maximum)))
        limit = high if not offset else f"{high} - {int(offset)} = {top}"
        raise InvalidInput(
            f"{name}={short_repr(value)} is not a valid seed; seeds are integers from {low} to {limit}"
        )
    return int(value)


def check_instance(value: Any, name: str, cls: type | tuple[type, ...], *, none: bool = False,
                   hint: str = "") -> Any:
    """``value`` if it is a ``cls`` (or None, with ``none``), else :class:`InvalidInput`
    naming the argument, the type received and the type expected (``hint`` adds how to make
    one)."""
    if (none and value is None) or isinstance(value, cls):
        return value
    names = " or ".join(c.__name__ for c in (cls if isinstance(cls, tuple) else (cls,)))
    if none:
        names += " or None"
    article = "an" if names[0] in "AEIOU" else "a"
    raise InvalidInput(f"{name} must be {article} {names}, got {short_repr(value)} "
                       f"({type(value).__name__}){hint}")


def check_path(value: Any, name: str = "path"):
    """``value`` (a str or an ``os.PathLike``, not empty) as a :class:`~pathlib.Path`, else
    :class:`InvalidInput` naming it."""
    from pathlib import Path

    if isinstance(value, os.PathLike):
        value = os.fspath(value)
    if not isinstance(value, str) or not value:
        raise InvalidInput(f"{name} must be a file system path (a non-empty str or "
                           f"os.PathLike), got {short_repr(value)} ({type(value).__name__})")
    return Path(value)


def check_items(value: Any, name: str, cls: type) -> list:
    """``value`` (a list, tuple or other iterable, not a str, bytes or dict) as a list whose
    every item is a ``cls``, else :class:`InvalidInput` naming the argument and the item."""
    if isinstance(value, (str, bytes, dict)) or not hasattr(value, "__iter__"):
        raise InvalidInput(f"{name} must be a list of {cls.__name__}s, got {short_repr(value)} "
                           f"({type(value).__name__})")
    items = list(value)
    for i, item in enumerate(items):
        if not isinstance(item, cls):
            raise InvalidInput(f"{name}[{i}] is a {type(item).__name__}, expected a {cls.__name__}")
    return items
