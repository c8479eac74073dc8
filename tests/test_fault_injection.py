"""Fault injection: ``efb-pin collect``, ``train`` and ``run`` killed at random points.

Each command runs in a subprocess over the old complete output (``--overwrite``) and is
stopped by SIGINT or SIGKILL at a random moment after its work started. Then every
destination must be the old complete output or the new complete one (byte for byte; never
a mix, never half a file), a SIGINT must end with a message rather than a traceback, and a
rerun of the same command must finish the work, leave nothing else behind (no
``.partial`` folder, no temporary file) and give exactly the uninterrupted result. The
``-m integration`` runs one kill per command (and both signals for ``collect``) and the
SIGTERM resume, ~40 s of subprocesses; ``-m slow`` runs every command with every signal at
several random points. .ci/run runs both; the default run neither.
"""

from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from efb_pin.cli import main

SMALL = ["--char", "1", "--demos", "2"]
TRAIN = ["--model", "mlp", "--upper", "theta", "--epochs", "3", "--n-train", "1", "--n-val", "1",
         "--threads", "1"]
MARKERS = {"collect": "collect '1'", "train": "train mlp", "run": "w/ feedback"}
WINDOW = {"collect": 1.5, "train": 1.0, "run": 1.5}  # seconds after the marker to kill within


def command(name: str, variant: bool = False) -> list[str]:
    """The CLI arguments of ``name`` (paths relative to its folder: the outputs record
    them); ``variant`` gives the 'old' output (other settings)."""
    if name == "collect":
        return ["collect", *SMALL, "--seed", "1" if variant else "0", "--out", "d.h5"]
    if name == "train":
        return ["train", "--data", "data.h5", *TRAIN, "--seed", "1" if variant else "0",
                "--out", "run"]
    return ["run", "--checkpoint", "ckpt", "--char", "1", "--trials", "1", "--upper-data",
            "data.h5", "--out", "res"] + (["--no-feedback"] if variant else [])


def destination(name: str, base: Path) -> Path:
    return base / {"collect": "d.h5", "train": "run", "run": "res"}[name]


def snapshot(path: Path):
    """The bytes of a file, or {name: bytes} of a folder, or None if absent."""
    if not path.exists():
        return None
    if path.is_file():
        return path.read_bytes()
    return {p.name: p.read_bytes() for p in sorted(path.iterdir())}


@pytest.fixture(scope="module")
def outputs(run_once):
    """For each command, the old complete output and the new one (made in-process, once per
    test run: the kills are spread over the workers, the references are not made again)."""
    ref = run_once("fault_references", _references)
    out = {(name, label): snapshot(destination(name, ref / f"{name}_{label}"))
           for name in ("collect", "train", "run") for label in ("old", "new")}
    assert all(out[n, "old"] != out[n, "new"] for n in ("collect", "train", "run"))
    return ref, out


def _references(ref: Path) -> None:
    for name in ("collect", "train", "run"):
        for label, variant in (("old", True), ("new", False)):
            work = ref / f"{name}_{label}"
            work.mkdir()
            _inputs(work, ref)
            here = os.getcwd()
            os.chdir(work)
            try:
                assert main(command(name, variant=variant)) == 0
            finally:
                os.chdir(here)
        if name == "collect":  # the demonstrations the other commands use
            shutil.copy(ref / "collect_new" / "d.h5", ref / "data.h5")
        if name == "train":
            shutil.copytree(ref / "train_new" / "run", ref / "ckpt")


def _inputs(work: Path, ref: Path) -> None:
    for name in ("data.h5", "ckpt"):
        src = ref / name
        if src.is_file():
            shutil.copy(src, work / name)
        elif src.is_dir():
            shutil.copytree(src, work / name)


def _put(path: Path, snap) -> None:
    if isinstance(snap, bytes):
        path.write_bytes(snap)
    else:
        path.mkdir()
        for name, data in snap.items():
            (path / name).write_bytes(data)


def start(args: list[str], cwd: Path) -> tuple[subprocess.Popen, threading.Event, list]:
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "efb_pin.cli", *args], cwd=cwd, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    seen, lines = threading.Event(), []

    def read():
        for chunk in iter(lambda: proc.stderr.read(64), ""):
            lines.append(chunk)
            if MARKERS[args[0]] in "".join(lines[-3:]):
                seen.set()
        seen.set()  # the process ended

    threading.Thread(target=read, daemon=True).start()
    return proc, seen, lines


def sigterm_within_2_s(proc: subprocess.Popen, lines: list, what: str) -> str:
    """SIGTERM to the command alone (as `timeout` sends it); assert it exits 143 within 2 s
    without a traceback; its stderr."""
    t0 = time.perf_counter()
    proc.send_signal(signal.SIGTERM)
    code = proc.wait(60)
    seconds = time.perf_counter() - t0
    time.sleep(0.2)  # the reader's last lines
    err = "".join(lines)
    assert code == 143 and "Traceback" not in err, err
    assert seconds <= 2.0, f"the {what} took {seconds:.1f} s to stop"
    return err


def leftovers(base: Path, name: str) -> list[str]:
    """Files and folders beside the destination that should not stay after a finished run."""
    dest = destination(name, base)
    return sorted(p.name for p in base.iterdir()
                  if p.name.startswith(f".{dest.name}.") or p.name.startswith(f"{dest.name}.")
                  or p.name.startswith(".efb_pin-probe"))


def kill_and_rerun(name: str, sig: int, rng: random.Random, outputs, tmp_path: Path) -> None:
    ref, snaps = outputs
    base = tmp_path / f"{name}_{sig}"
    base.mkdir()
    _inputs(base, ref)
    dest = destination(name, base)
    _put(dest, snaps[name, "old"])
    args = command(name) + ["--overwrite"]
    proc, seen, lines = start(args, base)
    assert seen.wait(120), "the command never started its work"
    time.sleep(rng.uniform(0, WINDOW[name]))
    if proc.poll() is None:
        os.killpg(proc.pid, sig)
    code = proc.wait(120)
    err = "".join(lines)
    state = snapshot(dest)
    assert state in (snaps[name, "old"], snaps[name, "new"]), (
        f"{name} killed by {signal.Signals(sig).name}: {dest.name} is neither the old nor the new "
        f"complete output (exit {code}); beside it: {leftovers(base, name)}")
    if sig == signal.SIGINT:
        assert "Traceback" not in err, err
        # 130: stopped with its message; 0 or -2: done before (or exiting when) it came
        assert code in (0, 130) or (code == -signal.SIGINT and state == snaps[name, "new"]), err
        if code == 130:
            assert "efb-pin: interrupted" in err
    # the same command again finishes the work, exactly, and leaves nothing else behind
    rerun = subprocess.run([sys.executable, "-m", "efb_pin.cli", *args], cwd=base,
                           env=dict(os.environ, MPLBACKEND="Agg"), capture_output=True, text=True,
                           timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert snapshot(dest) == snaps[name, "new"]
    assert leftovers(base, name) == [], "left behind after the rerun"


@pytest.mark.integration
@pytest.mark.parametrize("name, sig", [
    ("collect", signal.SIGKILL),
    ("collect", signal.SIGINT),
    ("train", signal.SIGKILL),
    ("run", signal.SIGINT),
])
def test_killed_commands_leave_old_or_new_and_a_rerun_finishes(outputs, tmp_path, name, sig):
    kill_and_rerun(name, sig, random.Random(f"{name}{sig}"), outputs, tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("point", range(3))
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL, signal.SIGTERM])
@pytest.mark.parametrize("name", ["collect", "train", "run"])
def test_killed_anywhere_with_any_signal(outputs, tmp_path, name, sig, point):
    kill_and_rerun(name, sig, random.Random(f"{name}{sig}{point}{time.time()}"), outputs, tmp_path)


@pytest.mark.integration
def test_sigterm_keeps_finished_demonstrations_and_says_so(tmp_path):
    """SIGTERM (a batch system's stop) during a collect: the finished demonstrations stay in
    the partial store, the message says how to resume, the rerun records only the rest."""
    args = ["collect", "--char", "1", "--demos", "3", "--out", "d.h5"]
    proc, _, lines = start(args, tmp_path)
    partial = tmp_path / "d.h5.partial"
    deadline = time.time() + 120
    while not (partial / "0.h5").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
    code = proc.wait(60)
    if code == 0:
        pytest.skip("the collection finished before SIGTERM arrived")
    err = "".join(lines)
    assert code == 143 and "Traceback" not in err, err
    assert "terminated (SIGTERM)" in err and "run the same command again to resume" in err
    kept = sorted(p.name for p in partial.glob("*.h5"))
    assert kept and not (tmp_path / "d.h5").exists()
    rerun = subprocess.run([sys.executable, "-m", "efb_pin.cli", *args], cwd=tmp_path,
                           env=dict(os.environ, MPLBACKEND="Agg"), capture_output=True, text=True,
                           timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert not partial.exists() and (tmp_path / "d.h5").is_file()


@pytest.mark.integration
def test_sigterm_keeps_the_finished_trials_of_a_run_and_says_so(outputs, tmp_path):
    """SIGTERM during a long `run` (issue 23): it exits within 2 s, and the trials that had
    finished are written (metrics.json says it stopped and how many finished), each as the
    uninterrupted run gives it."""
    import csv
    import json

    ref, _ = outputs
    _inputs(tmp_path, ref)
    args = ["run", "--checkpoint", "ckpt", "--char", "1", "--trials", "1000", "--upper-data",
            "data.h5", "--out", "res"]
    proc, started, lines = start(args, tmp_path)  # "w/ feedback": the trials have begun
    assert started.wait(300), "".join(lines)
    time.sleep(3.0)  # a trial takes ~0.3 s
    assert proc.poll() is None, "".join(lines)
    err = sigterm_within_2_s(proc, lines, "run")
    doc = json.loads((tmp_path / "res" / "metrics.json").read_text())
    n = doc["info"]["trials_finished"]
    assert doc["info"]["stopped"] is True and doc["info"]["trials_requested"] == 1000
    assert 1 <= n < 1000 and doc["summary"]["n_trials"] == n
    assert f"kept the {n} of 1000 trials that finished in res" in err
    with open(tmp_path / "res" / "trials.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == n
    # the same trials, uninterrupted (the first n seeds): equal rows
    main(["run", "--checkpoint", str(tmp_path / "ckpt"), "--char", "1", "--trials", str(n),
          "--upper-data", str(tmp_path / "data.h5"), "--out", str(tmp_path / "whole")])
    with open(tmp_path / "whole" / "trials.csv") as f:
        assert list(csv.DictReader(f)) == rows


@pytest.mark.integration
def test_sigterm_stops_a_long_training_within_2_s_and_keeps_its_partial_run(outputs, tmp_path):
    """SIGTERM during `train --epochs 1000`: exit 143 within 2 s, the unfinished training's
    best and last checkpoints kept in <out>.partial (loadable with allow_unfinished)."""
    from efb_pin.learning.checkpoint import load_lower_layer

    ref, _ = outputs
    _inputs(tmp_path, ref)
    args = ["train", "--data", "data.h5", *TRAIN, "--out", "run"]
    args[args.index("--epochs") + 1] = "1000"
    proc, seen, lines = start(args, tmp_path)
    assert seen.wait(120), "the training never started"
    partial = tmp_path / "run.partial"
    deadline = time.time() + 120
    while not (partial / "best.json").exists() and time.time() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "".join(lines)
    err = sigterm_within_2_s(proc, lines, "training")
    assert "the unfinished training is in" in err and not (tmp_path / "run").exists()
    lower = load_lower_layer(partial, allow_unfinished=True)
    assert lower.kind == "mlp"
