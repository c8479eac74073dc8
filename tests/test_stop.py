"""Stopping on a signal at a safe point (efb_pin._stop): the first signal is recorded, the
loops raise at their next check, a second signal raises at once."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from efb_pin._stop import StopRequested, check_stop, stop_on_signals


def test_the_first_signal_is_only_recorded_and_raised_at_the_check():
    with stop_on_signals():
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.01)  # the handler has run: nothing was raised
        with pytest.raises(StopRequested) as exc:
            check_stop()
    assert exc.value.signum == signal.SIGTERM
    assert isinstance(exc.value, KeyboardInterrupt)
    check_stop()  # after the block: no stop pending


def test_a_second_signal_stops_at_once():
    with stop_on_signals():
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.01)
        with pytest.raises(StopRequested) as exc:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)  # interrupted by the handler, not slept through
    assert exc.value.signum == signal.SIGINT


def test_the_previous_handlers_come_back():
    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    with stop_on_signals():
        assert signal.getsignal(signal.SIGTERM) is not before[0]
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before


def test_a_training_stops_between_minibatches():
    sys.path.insert(0, os.path.dirname(__file__))
    from synthetic import make_demo

    from efb_pin.learning import Recipe, train_lower_layer

    demos = [make_demo(i, T=300) for i in range(3)]
    with stop_on_signals():
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.01)
        t0 = time.perf_counter()
        with pytest.raises(StopRequested):
            train_lower_layer(demos[:2], demos[2:], "mlp", "theta", Recipe(epochs=1000),
                              progress=False, threads=1)
    assert time.perf_counter() - t0 < 5.0  # at the first minibatch, not after 1000 epochs


@pytest.mark.integration
def test_sigterm_stops_a_huge_collect_within_2_s(tmp_path):
    """Issue 23's case: a SIGTERM used to be swallowed ("Exception ignored ...") and the
    collection went on writing; now it stops at the next 256-tick check. (The issue asked
    for 10**9 demonstrations, which is now refused up front: 1000, the largest allowed, is
    about 20 minutes of work.)"""
    proc = subprocess.Popen([sys.executable, "-m", "efb_pin.cli", "collect", "--char", "A",
                             "--demos", "1000", "--out", "h.h5"], cwd=tmp_path,
                            env=dict(os.environ, MPLBACKEND="Agg"), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    partial = tmp_path / "h.h5.partial"
    deadline = time.time() + 120
    while not list(partial.glob("*.h5")) and time.time() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()[1]
    t0 = time.perf_counter()
    os.killpg(proc.pid, signal.SIGTERM)
    code = proc.wait(30)
    took = time.perf_counter() - t0
    err = proc.stderr.read()
    assert code == 143, err
    assert took < 2.0, f"stopped {took:.2f} s after SIGTERM"
    assert "terminated (SIGTERM)" in err and "Exception ignored" not in err
    assert list(partial.glob("*.h5")), "the finished demonstrations were not kept"


def test_a_signal_after_the_work_of_the_program_is_ignored(tmp_path):
    """``until_exit``: once the command's work is over, a late Ctrl-C must not raise inside
    Python's shutdown (torch's atexit finalizers printed a KeyboardInterrupt traceback)."""
    code = ("import os, signal, time\n"
            "from efb_pin._stop import stop_on_signals\n"
            "with stop_on_signals(until_exit=True):\n"
            "    pass\n"
            "os.kill(os.getpid(), signal.SIGINT)\n"
            "os.kill(os.getpid(), signal.SIGTERM)\n"
            "time.sleep(0.05)\n"
            "print('exited cleanly')\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "exited cleanly" in r.stdout, r.stderr
    assert "Traceback" not in r.stderr
