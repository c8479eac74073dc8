"""Stopping on SIGINT / SIGTERM at a safe point, not wherever Python happens to be.

A handler that raises (Python's default for SIGINT, and what ``efb-pin`` used to do for
SIGTERM) interrupts whatever bytecode runs when the signal is handled: inside a weakref
callback or a destructor the exception is swallowed ("Exception ignored in ...") and the
program goes on; inside torch's autograd or an OpenMP region a training has been seen to die
at interpreter exit ("Fatal Python error: PyThreadState_Get"). Under :func:`stop_on_signals`
the first signal only records itself; the long loops (epochs and minibatches of a training,
demonstrations and control ticks of a collection, trials and ticks of a run) call
:func:`check_stop` between steps, which raises :class:`StopRequested` there, so ``finally``
clauses and the commands' "what was kept" messages run as before. A second signal raises at
once, wherever the program is: a loop that forgot to check can still be stopped.

Outside :func:`stop_on_signals` (library use, a notebook) nothing changes: the flag is never
set and :func:`check_stop` costs one global read.
"""

from __future__ import annotations

import contextlib
import signal
import threading

__all__ = ["StopRequested", "check_stop", "stop_on_signals", "stop_pending"]

_requested: int | None = None  # the first signal's number while a stop is pending
_exiting = False  # the program's work is over: a signal now is ignored (see stop_on_signals)


class StopRequested(KeyboardInterrupt):
    """A stop asked for by a signal (``signum``: SIGINT or SIGTERM); a
    :class:`KeyboardInterrupt`, so code that already cleans up on Ctrl-C cleans up on it."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


def _record(signum, frame) -> None:
    global _requested
    if _exiting:  # nothing left to stop; raising now would land in an atexit hook
        return
    if _requested is not None:  # the second signal: stop now
        raise StopRequested(signum)
    _requested = signum


def check_stop() -> None:
    """Raise :class:`StopRequested` if a signal asked to stop (see the module docstring)."""
    if _requested is not None:
        raise StopRequested(_requested)


def stop_pending() -> bool:
    """Whether a signal asked to stop (for a loop that must clean up before it raises)."""
    return _requested is not None


@contextlib.contextmanager
def stop_on_signals(signums=(signal.SIGINT, signal.SIGTERM), until_exit: bool = False):
    """Within the block, ``signums`` only request a stop (the first) or stop at once (the
    second); the previous handlers are restored after it. Off the main thread (where Python
    cannot install handlers) the block runs with the signals left alone.

    ``until_exit``: the block is the whole program (the ``efb-pin`` command, ``python -m``).
    The handlers then stay, and ignore signals, until the interpreter has exited: with
    Python's own handler back, a Ctrl-C that came just after the work raised
    ``KeyboardInterrupt`` inside torch's atexit finalizers ("Exception ignored in atexit
    callback ... Traceback", seen in the fault-injection tests)."""
    global _requested, _exiting
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, _record) for s in signums}
    _requested, _exiting = None, False
    try:
        yield
    finally:
        if until_exit:
            _exiting = True
        else:
            for s, handler in previous.items():
                signal.signal(s, handler)
        _requested = None
