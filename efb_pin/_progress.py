"""Progress displays that read well in a terminal and in a log.

On a terminal (or in a notebook) :func:`progress_bar` is a tqdm bar, as before. Anywhere
else — a CI log, ``2> log``, a pipe — a tqdm bar rewrites its line with carriage returns at
every update: a 1000-epoch training left one 300 kB line in the log. tqdm has no mode for
that (``mininterval`` throttles ``update`` but ``set_postfix`` redraws every call, and every
redraw starts with ``\\r``), so off a terminal :class:`LogProgress` prints plain
newline-terminated lines instead, e.g.::

    train mlp [theta]: 300/1000 epoch (30 %), 1 min 2 s elapsed, ~2 min 25 s left, train=0.0123

A line is printed at the start, then when the count has reached a new 10 % step
(:data:`STEP`) and at least :data:`MIN_INTERVAL` seconds have passed since the last line
(or, while the count moves, after :data:`MAX_SILENCE` seconds without a line), and a final
line at the end. Output goes to stderr, like tqdm's.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any, Iterable, Iterator

__all__ = ["MAX_SILENCE", "MIN_INTERVAL", "STEP", "LogProgress", "progress_bar"]

MIN_INTERVAL = 10.0
"""Seconds between two lines of a :class:`LogProgress`, at least (the final line excepted)."""

STEP = 0.1
"""A :class:`LogProgress` prints a line when the count reaches a new multiple of this share
of the total (and :data:`MIN_INTERVAL` has passed)."""

MAX_SILENCE = 300.0
"""Seconds after which a :class:`LogProgress` whose count moved prints a line even between
two steps: a slow step (a 10 % of a two-hour training) does not look like a hang."""

_now = time.monotonic  # the clock of LogProgress (a test patches it instead of sleeping)


def progress_bar(
    iterable: Iterable | None = None,
    *,
    total: float | None = None,
    desc: str = "",
    unit: str = "it",
    disable: bool = False,
    file=None,
    log: bool = True,
    **kw: Any,
):
    """A progress display over ``iterable`` (or of ``total`` units counted by ``update``).

    ``file`` is the stream (stderr if None, looked up at the call). When it is a terminal,
    or when stderr is a notebook's, this is ``tqdm.auto.tqdm(iterable, total=..., desc=...,
    unit=..., disable=..., **kw)``. Otherwise it is a :class:`LogProgress` with the same
    interface (iteration, ``update``, ``set_postfix``, ``set_postfix_str``,
    ``set_description``, ``reset``, ``refresh``, ``close``, ``n``, ``total``, ``with``);
    the tqdm-only options in ``kw`` (``position``, ``leave``, ``bar_format``...) are
    ignored there, and ``log=False`` makes it print nothing (for a nested bar, whose lines
    would interleave with the main one's).
    """
    stream = sys.stderr if file is None else file
    if _interactive(stream):
        from tqdm.auto import tqdm

        if file is not None:
            kw["file"] = file
        return tqdm(iterable, total=total, desc=desc, unit=unit, disable=disable, **kw)
    return LogProgress(iterable, total=total, desc=desc, unit=unit, file=stream,
                       disable=disable or not log)


def _interactive(stream) -> bool:
    """Whether ``stream`` shows a live bar well: a terminal, or a notebook's stderr (not a
    terminal, but tqdm.auto draws a widget there)."""
    try:
        if stream.isatty():
            return True
    except (AttributeError, ValueError, OSError):  # no isatty, or a closed stream
        return False
    if stream is not sys.stderr:
        return False
    from tqdm.asyncio import tqdm as text_tqdm
    from tqdm.auto import tqdm as auto_tqdm

    return auto_tqdm is not text_tqdm  # tqdm.auto chose its notebook widget


class LogProgress:
    """Progress as a few plain lines (see the module docstring), with the part of tqdm's
    interface efb_pin uses.

    ``n`` counts the units done (iterating counts one per item, after its loop body);
    ``total`` is the units expected (``len(iterable)`` when not given; None: unknown, then
    lines come only every :data:`MAX_SILENCE`). ``disable=True`` prints nothing but still
    iterates and counts.
    """

    def __init__(self, iterable: Iterable | None = None, total: float | None = None,
                 desc: str = "", unit: str = "it", *, file=None, disable: bool = False):
        if total is None and iterable is not None:
            try:
                total = len(iterable)  # type: ignore[arg-type]
            except TypeError:  # a generator: total unknown
                total = None
        self.iterable = iterable
        self.total = total
        self.desc = desc or ""
        self.unit = unit
        self.n = 0
        self.disable = disable
        self._file = sys.stderr if file is None else file
        self._postfix = ""
        self._closed = False
        self._start = _now()
        self._last_t = self._start
        self._last_step = self._step()
        self._last_state: tuple | None = None
        if not disable:
            self._print(self._start, first=True)

    # ---------------------------------------------------------------- tqdm's interface

    def __iter__(self) -> Iterator:
        if self.iterable is None:
            raise TypeError("this progress display has no iterable (count with update())")
        try:
            for item in self.iterable:
                yield item
                self.update(1)  # after the body, like tqdm: the item is done
        finally:
            self.close()

    def __enter__(self) -> LogProgress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def update(self, n: float = 1) -> None:
        """Count ``n`` more units done; print a line if one is due."""
        self.n += n
        if self.disable or self._closed:
            return
        now = _now()
        quiet = now - self._last_t
        if quiet < MIN_INTERVAL:
            return
        moved = self._state() != self._last_state
        if self._step() > self._last_step or (moved and quiet >= MAX_SILENCE):
            self._print(now)

    def set_postfix(self, ordered_dict: dict | None = None, refresh: bool = True,
                    **kwargs: Any) -> None:
        """Show ``key=value`` pairs at the end of the next lines (``refresh`` is accepted
        for tqdm's sake: a line is printed only when one is due)."""
        items = {**(ordered_dict or {}), **kwargs}
        self._postfix = " ".join(f"{k}={_value_text(v)}" for k, v in items.items())

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        """Show ``s`` at the end of the next lines."""
        self._postfix = str(s)

    def set_description(self, desc: str | None = None, refresh: bool = True) -> None:
        """Start the next lines with ``desc``."""
        self.desc = desc or ""

    def reset(self, total: float | None = None) -> None:
        """Count again from 0 (of ``total`` if given), timing from now; prints nothing."""
        self.n = 0
        if total is not None:
            self.total = total
        self._start = self._last_t = _now()
        self._last_step = self._step()
        self._last_state = self._state()

    def refresh(self) -> None:
        """Print the current line now, unless nothing changed since the last one."""
        if not (self.disable or self._closed) and self._state() != self._last_state:
            self._print(_now())

    def close(self) -> None:
        """Print the final line (unless it would repeat the last one) and stop."""
        if self._closed:
            return
        self._closed = True
        if not self.disable and self._state() != self._last_state:
            self._print(_now(), final=True)

    # ---------------------------------------------------------------- the lines

    def _step(self) -> int:
        """How many :data:`STEP` shares of the total are done (-1: no total)."""
        if not self.total or self.total <= 0:
            return -1
        return math.floor(self.n / self.total / STEP + 1e-9)  # 300/1000 is step 3, not 2.99

    def _state(self) -> tuple:
        return self.n, self.total, self.desc, self._postfix

    def _line(self, now: float, first: bool, final: bool) -> str:
        n = _count_text(self.n)
        # past an estimated total (the study's is one), like tqdm: the count alone
        if self.total is not None and self.total > 0 and self.n <= self.total:
            pct = math.floor(100 * self.n / self.total + 1e-9)
            parts = [f"{n}/{_count_text(self.total)} {self.unit} ({pct} %)"]
        else:
            parts = [f"{n} {self.unit}"]
        elapsed = now - self._start
        if not first:
            parts.append(f"{_duration(elapsed)} elapsed")
        if not final and self.total and 0 < self.n < self.total:
            parts.append(f"~{_duration(elapsed * (self.total - self.n) / self.n)} left")
        if self._postfix:
            parts.append(self._postfix)
        head = f"{self.desc}: " if self.desc else ""
        return head + ", ".join(parts)

    def _print(self, now: float, first: bool = False, final: bool = False) -> None:
        line = self._line(now, first, final)
        self._last_t, self._last_step, self._last_state = now, self._step(), self._state()
        try:
            self._file.write(line + "\n")
            self._file.flush()
        except (OSError, ValueError):  # a closed or broken stream must not stop the work
            self.disable = True


def _count_text(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else f"{x:.3g}"


def _value_text(v: Any) -> str:
    """A postfix value: floats to 3 significant digits (like tqdm), the rest as str."""
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def _duration(seconds: float) -> str:
    """``seconds`` for a reader: ``"45 s"``, ``"1 min 2 s"``, ``"2 h 5 min"``."""
    s = max(0, round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60} s"
    return f"{s // 3600} h {s % 3600 // 60} min"
