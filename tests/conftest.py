"""Suite-wide set-up: the default run spreads the tests over every core (pytest-xdist), and
the few expensive fixtures are built once per run, not once per worker.

Why the default is set here and not as ``-n auto`` in pyproject's ``addopts``: ``addopts`` is
parsed before the command line's ``-p no:xdist``, so an ``-n`` there makes
``pytest -p no:xdist`` an "unrecognized arguments" error. The hook below sets the same default
only when the plugin is loaded and the command line chose nothing itself:

* ``pytest``                          -- one worker per core, ``--dist worksteal``;
* ``pytest -n 0`` or ``-p no:xdist``  -- in this process (a single test, ``-s``; ``--pdb``
  also turns the workers off);
* ``pytest -n N --dist MODE``         -- as given.
"""

from __future__ import annotations

import fcntl
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

# Measured on the 2-core development machine, the default run: worksteal 38-39 s, load
# 40-46 s, loadgroup 46 s. The tests' durations are very uneven (a 6 s wheel build beside
# hundreds of millisecond checks), so a worker that runs out of work taking the other's
# queue beats handing work out in fixed chunks. Expensive fixtures need no grouping of their
# tests on one worker: ``run_once`` shares them between workers.
DEFAULT_DIST = "worksteal"


@pytest.hookimpl(tryfirst=True)  # before xdist's own hook turns numprocesses into workers
def pytest_cmdline_main(config: pytest.Config) -> None:
    # A worker runs this hook too, with numprocesses reset to None: without these checks every
    # worker would start workers of its own, and so on, until the machine stops.
    if (not config.pluginmanager.hasplugin("xdist") or hasattr(config, "workerinput")
            or os.environ.get("PYTEST_XDIST_WORKER")):
        return
    opt = config.option
    if opt.numprocesses is None and not opt.tx and not config.getoption("usepdb", False):
        opt.numprocesses = "auto"
        if opt.dist == "no":
            opt.dist = DEFAULT_DIST


def pytest_configure(config: pytest.Config) -> None:
    # Each worker owns a share of the cores: torch's default of one intra-op thread per core
    # in every worker would put twice as many busy threads as cores on the machine (and its
    # OpenMP threads spin while they wait: a 30-epoch training took 2-3.5 s instead of 1 s).
    # Trainings whose results are compared with stored ones set their thread count themselves
    # (``threads=``), so this changes the speed, not what a test checks.
    workers = os.environ.get("PYTEST_XDIST_WORKER_COUNT")
    if workers:
        import torch

        torch.set_num_threads(max(1, (os.cpu_count() or 1) // int(workers)))


@pytest.fixture(scope="module")
def robot():
    """The CRANE-X7 model (efb_pin.load_crane_x7()), one per test module: loading parses the
    URDF (~50 ms), and a module may change a model's settings for its own tests."""
    from efb_pin.dynamics import load_crane_x7

    return load_crane_x7()


@pytest.fixture(scope="session")
def run_once(tmp_path_factory) -> Callable[[str, Callable[[Path], None]], Path]:
    """``run_once(name, build)``: the folder ``name``, filled by ``build(folder)`` once per
    test run however many xdist workers ask for it (the first builds, the others wait for it
    and then read it). For outputs that take many seconds and that tests only read.

    A build that fails leaves no 'done' mark: the next caller starts it again from an empty
    folder, and fails the same way, in its own test."""
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # the run's folder, above the workers' own (popen-gw0, ...)

    def get(name: str, build: Callable[[Path], None]) -> Path:
        folder, done = root / name, root / f"{name}.done"
        with open(root / f"{name}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file is closed
            if not done.exists():
                shutil.rmtree(folder, ignore_errors=True)
                folder.mkdir()
                build(folder)
                done.touch()
        return folder

    return get
