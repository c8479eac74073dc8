"""Committed lower layers: a study's trained networks kept in the repository, so that any
machine re-evaluates its results in minutes instead of retraining them for hours.

The store finds a trained lower layer by the hash of its DATA (:func:`~.store.training_key`):
the demonstrations it was taught, re-collected on another CPU, differ (a closed loop with
encoders turns a last-bit difference into whole counts), so their hash, and the store key,
differ too. A committed layer is therefore found by its
study CELL instead (:func:`cell_name`): the network, the upper content, the timing, the seed,
the epochs, the thread count, the taught characters with their number of demonstrations,
collection seed and validation split, and the training algorithm's version — everything of
:class:`~.tasks.TrainTask` but the data's bits.

Installing one into the store (:func:`install_layers`) then checks that this machine's
demonstrations of the cell come from the same code as the ones it was taught:

* the same data hash: installed as trained here (``"exact"``);
* another data hash but the same demonstration store entries (their file names hash the
  package version, the source of every module that produces a demonstration, the presets and
  the seeds): the same code on another CPU (``"same code"``). A closed loop with encoders
  turns the CPU's last-bit differences into whole counts, so seven demonstrations collected
  under another code path differ for real: measured on the development Xeon under the AVX2
  and SSE4 code paths of tests/test_golden.py, the training statistics moved by up to 0.026 of
  a channel's standard deviation (a joint velocity's spread), far beyond rounding. The layer
  is the one behind the committed results all the same, and it is used; the difference of
  the statistics is recorded;
* other entries (the code that makes demonstrations changed since it was trained): the
  training statistics (:func:`~efb_pin.learning.dataset.fit_normalizer`, each channel's mean
  and standard deviation) must agree with the sidecar's within
  :data:`NORMALIZER_TOLERANCE` of each channel's standard deviation (``"within
  tolerance"``), else it is refused with a warning — the cell is then trained, or left
  missing with ``--no-train``. That check is coarse (it is above the CPU spread, so it
  catches a changed teaching set or operator, not a 1 % friction change): the golden tests
  are what guard the behaviour of the code.

A committed layer is a folder ``<layers>/<cell name>/`` of:

    best.safetensors  best.json   the weights the study evaluates, and their sidecar
    last.json                     the last epoch's sidecar (it shows the training finished)
    history.json                  per-epoch losses
    cell.json                     the cell (the TrainTask's fields), the store key, data
                                  hash and demonstration store entries it had where it was
                                  trained

(not ``last.safetensors``: no evaluation uses the last epoch's weights, and it would double
the size). In the store, an installed layer is its run folder with the same files and
``installed.json`` (where it came from, how it was checked), which
:func:`~efb_pin.learning.checkpoint.run_status` accepts in place of ``last.safetensors``.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import warnings
from dataclasses import dataclass
from pathlib import Path

from .._io import StagedDir, write_text_atomic
from ..errors import FileExistsRefused, InvalidInput
from .tasks import TrainTask

__all__ = ["COMMITTED_FILES", "NORMALIZER_TOLERANCE", "Installed", "cell_name", "install_layers",
           "save_layers"]

#: The files of a committed layer's folder.
COMMITTED_FILES = ("best.safetensors", "best.json", "last.json", "history.json", "cell.json")
#: Largest difference of a channel's training mean or standard deviation, in units of that
#: channel's standard deviation, between this machine's demonstrations and a committed
#: layer's when the code that makes them changed since it was trained. The CPU code paths
#: of tests/test_golden.py moved them by up to 0.026 (native against AVX2: 0.020; against
#: SSE4: 0.026; the demonstrations' closed loop with encoders amplifies rounding), so the
#: tolerance sits above that.
NORMALIZER_TOLERANCE = 0.05

_FORMAT = "efb_pin.committed_layer"
_VERSION = 1


def cell_name(task: TrainTask) -> str:
    """The folder name of ``task``'s committed layer: readable fields and 10 hex digits of
    the hash of every field of the cell and the training version (not of its data)."""
    from ..learning.train import TRAINING_VERSION

    ident = json.dumps(["cell", TRAINING_VERSION, task.describe()], sort_keys=True)
    digest = hashlib.sha256(ident.encode()).hexdigest()[:10]
    content = task.content.replace(",", "+")
    # "A", "A+O+L"; a set of its own counts as "A-15-train-6-val" (a folder name)
    taught = re.sub("[^A-Za-z0-9+]+", "-", task.teaching_label).strip("-")
    return (f"{task.network}_{content}_{task.timing}_s{task.seed}_on_{taught}"
            f"{task.precision_suffix()}_{digest}")


def _sidecar(path: Path) -> dict:
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InvalidInput(f"{path} is not a readable JSON sidecar: {exc}") from None
    if not isinstance(doc, dict):
        raise InvalidInput(f"{path} does not hold a JSON object")
    return doc


def save_layers(plan, dest: str | Path) -> list[str]:
    """Copy every finished training of ``plan`` from the store into ``dest/<cell name>/``.

    A cell already in ``dest`` with the same weights is left as it is; one with OTHER
    weights is refused (:class:`~efb_pin.errors.FileExistsRefused`, nothing written): a
    committed layer is replaced only by removing its folder first. Returns the names
    written. A layer installed here from another folder is not saved again (it is that
    folder's)."""
    dest = Path(dest)
    if dest.exists() and not dest.is_dir():
        raise InvalidInput(f"--save-layers {dest} exists and is not a folder")
    todo = []
    for task in plan.trains:
        run_dir, done = task.status()
        if not done or (run_dir / "installed.json").exists():
            continue
        name = cell_name(task)
        target = dest / name
        if (target / "best.safetensors").is_file():
            same = (target / "best.safetensors").read_bytes() == \
                (run_dir / "best.safetensors").read_bytes()
            if same:
                continue
            raise FileExistsRefused(
                f"{target} holds other weights of cell {name} than the store's "
                f"{run_dir.name}; remove the folder to replace it")
        todo.append((task, run_dir, target))
    written = []
    for task, run_dir, target in todo:
        best = _sidecar(run_dir / "best.json")
        cell = {"format": _FORMAT, "version": _VERSION, "cell": target.name,
                "task": task.describe(), "store_key": run_dir.name,
                "demonstrations": _demonstration_entries(task),
                "data_hash": best.get("data_hash"), "machine": best.get("machine")}
        stage = StagedDir(target, False, COMMITTED_FILES, "committed layer")
        try:
            for f in COMMITTED_FILES[:-1]:
                shutil.copyfile(run_dir / f, stage.path / f)
            write_text_atomic(stage.path / "cell.json", json.dumps(cell, indent=1) + "\n")
            stage.publish()
        finally:
            stage.release(remove=True)
        written.append(target.name)
    return written


@dataclass(frozen=True)
class Installed:
    """One committed layer put into the store: its cell, the store run folder, and how it
    matched this machine's data (``"exact"``, ``"same code"`` or ``"within tolerance"``, see
    the module docstring), with the largest difference of the training statistics in units
    of the channel's standard deviation (0 when exact)."""

    cell: str
    run_dir: Path
    match: str
    normalizer_difference: float


def _demonstration_entries(task: TrainTask) -> list[str]:
    """The store file names of ``task``'s demonstrations: they hash the package version, the
    producing modules' source, the presets and the seeds (:func:`~.store.demonstrations_path`)."""
    from .store import demonstrations_path

    return [demonstrations_path(d.char, d.n_demos, d.seed).name for d in task.data]


def _normalizer_difference(task: TrainTask, committed: dict) -> float:
    """Largest |Δmean| or |Δstd| of the training statistics, over each channel's std."""
    import numpy as np

    from ..learning import fit_normalizer, split_demonstrations

    demos = task.demos()
    train, _ = split_demonstrations(demos, len(demos) - task.n_val_total, task.n_val_total)
    here = fit_normalizer(train).to_dict()
    if not isinstance(committed, dict) or any(k not in committed for k in here):
        return float("inf")  # no statistics to compare: not shown to be the same data
    worst = 0.0
    for key in ("f_mean", "l_mean"):
        std_key = key[: -len("_mean")] + "_std"
        a_m, b_m = np.asarray(here[key], float), np.asarray(committed[key], float)
        a_s, b_s = np.asarray(here[std_key], float), np.asarray(committed[std_key], float)
        if a_m.shape != b_m.shape or a_s.shape != b_s.shape:
            return float("inf")
        scale = np.maximum(np.abs(b_s), 1e-12)
        worst = max(worst, float(np.max(np.abs(a_m - b_m) / scale)),
                    float(np.max(np.abs(a_s - b_s) / scale)))
    return worst


def install_layers(plan, src: str | Path) -> list[Installed]:
    """Put into the store every committed layer of ``src`` that a training of ``plan``
    lacks, after checking it against this machine's demonstrations (module docstring).

    The demonstrations of those trainings are collected first if the store lacks them.
    A layer that fails its checks is skipped with a :class:`UserWarning` saying why.
    Returns what was installed."""
    from ..learning import data_hash
    from ..learning.checkpoint import load_lower_layer

    src = Path(src)
    if not src.is_dir():
        raise InvalidInput(f"--layers {src} is not a folder of committed lower layers")
    out = []
    for task in plan.trains:
        folder = src / cell_name(task)
        if not (folder / "best.safetensors").is_file():
            continue
        for d in task.data:  # the data the check needs (cheap next to a training)
            d.run()
        run_dir, done = task.status()
        if done:
            continue
        try:
            cell = _sidecar(folder / "cell.json")
            if cell.get("format") != _FORMAT or cell.get("task") != task.describe():
                raise InvalidInput("its cell.json is not this cell's")
            lower = load_lower_layer(folder, expect_model=task.network, expect_upper=task.content)
            best = lower.config
            last = _sidecar(folder / "last.json")
            if last.get("epoch") != task.epochs:
                raise InvalidInput(f"its last.json is epoch {last.get('epoch')}, not {task.epochs}")
        except Exception as exc:  # noqa: BLE001 - any damage: say so, train it instead
            warnings.warn(f"committed layer {folder.name} is not used: {exc}", stacklevel=2)
            continue
        exact = best.get("data_hash") == data_hash(task.demos())
        same_code = cell.get("demonstrations") == _demonstration_entries(task)
        diff = 0.0 if exact else _normalizer_difference(task, best.get("normalizer", {}))
        if not exact and not same_code and not diff <= NORMALIZER_TOLERANCE:
            warnings.warn(
                f"committed layer {folder.name} is not used: it was taught other demonstrations "
                f"than this machine collects (the code that makes them changed since, and the "
                f"training statistics differ by {diff:.2g} std, more than "
                f"{NORMALIZER_TOLERANCE:g}); train it again", stacklevel=2)
            continue
        match = "exact" if exact else "same code" if same_code else "within tolerance"
        names = (*COMMITTED_FILES[:-1], "installed.json")
        stage = StagedDir(run_dir, False, names, "store run folder")
        try:
            for f in COMMITTED_FILES[:-1]:
                shutil.copyfile(folder / f, stage.path / f)
            info = {"format": "efb_pin.installed_layer", "version": _VERSION,
                    "cell": folder.name, "match": match, "normalizer_difference": diff,
                    "trained_with_data_hash": best.get("data_hash"),
                    "trained_as": cell.get("store_key"), "trained_on": cell.get("machine")}
            write_text_atomic(stage.path / "installed.json", json.dumps(info, indent=1) + "\n")
            stage.publish()
        finally:
            stage.release(remove=True)
        out.append(Installed(folder.name, run_dir, match, diff))
    return out
