"""The study's content-addressed store: demonstrations, upper-layer recordings, planned upper
layers and trained lower layers, each computed once and found again by its key.

The store is the user's cache folder (``$EFB_PIN_CACHE``, else ``$XDG_CACHE_HOME/efb_pin``,
else ``~/.cache/efb_pin``). Demonstration, recording and planned-layer files are keyed by a
hash of everything that changes them: the package version, the source code of the modules
that produce them, the presets and the seeds (a planned layer has none); trained lower
layers by their data's hash, their settings and the training algorithm's version
(:func:`training_key`). What the store reads is checked (a file against the SHA-256 written
beside it, a checkpoint against its own run identity); a damaged entry is computed again
with a :class:`~efb_pin.errors.StoreEntryDamaged` warning (:func:`damaged`), never used.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
from pathlib import Path


from ..operator.characters import check_char
from ..collect import CollectionSetup, collect_demonstrations, record_demonstration
from ..dynamics.model import DEFAULT_RIG, get_rig
from ..errors import check_choice
from ..recording import Demonstration, load_demonstrations, save_demonstrations

#: Index of the demonstration replayed as the upper layer: never one of the training ones.
UPPER_INDEX = 100

_PRODUCERS = ("operator", "collect.py", "recording.py", "dynamics", "control", "episode.py",
              "presets.py", "state.py")
#: What makes a planned upper layer: the recordings' producers (the plan, the setup, the
#: metadata and the file format are theirs) and the planner.
_PLANNED_PRODUCERS = (*_PRODUCERS, "hierarchy/planned_upper.py")


def cache_dir() -> Path:
    """The cache folder (created on first use)."""
    root = os.environ.get("EFB_PIN_CACHE")
    if root:
        path = Path(root)
    else:
        base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        path = Path(base) / "efb_pin"
    path.mkdir(parents=True, exist_ok=True)
    return path


@functools.lru_cache(maxsize=None)
def _source_hash(parts: tuple[str, ...]) -> str:
    pkg = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for part in parts:
        p = pkg / part
        files = sorted(p.rglob("*.py")) if p.is_dir() else [p]
        for f in files:
            h.update(f.relative_to(pkg).as_posix().encode())
            h.update(f.read_bytes())
    h.update(get_rig().urdf_path().read_bytes())  # the default rig's model, as data
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=None)
def _urdf_hash(robot: str) -> str:
    return hashlib.sha256(get_rig(robot).urdf_path().read_bytes()).hexdigest()[:16]


def _key(*items) -> str:
    from .._version import __version__

    text = json.dumps([__version__, *items], sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _setup_repr(setup: CollectionSetup) -> dict:
    return {
        "board": setup.board.summary(),
        "gains": setup.gains.to_dict(),
        "style": setup.style.to_dict(),
        "variation_amount": setup.variation_amount,
        "substeps": setup.substeps,
    } | ({} if setup.robot == DEFAULT_RIG else  # the default rig's keys are as they were
         {"robot": setup.robot, "urdf": _urdf_hash(setup.robot)})


def demonstrations_path(
    char: str, n_demos: int = 7, seed: int = 0, setup: CollectionSetup = CollectionSetup()
) -> Path:
    """Where :func:`demonstrations` stores its file."""
    char = check_char(char)
    key = _key("demos", char, n_demos, seed, _setup_repr(setup), _source_hash(_PRODUCERS))
    return cache_dir() / f"demos_{char}_{key}.h5"


def upper_recording_path(
    char: str, seed: int = 0, index: int = UPPER_INDEX, setup: CollectionSetup = CollectionSetup()
) -> Path:
    """Where :func:`upper_recording` stores its file."""
    char = check_char(char)
    key = _key("upper", char, seed, index, _setup_repr(setup), _source_hash(_PRODUCERS))
    return cache_dir() / f"upper_{char}_{index}_{key}.h5"


def planned_upper_path(char: str, setup: CollectionSetup = CollectionSetup()) -> Path:
    """Where :func:`planned_upper` stores its file: keyed by the character, the setup and
    the source of the modules that make it (no seed or index: a planned layer draws nothing)."""
    char = check_char(char)
    key = _key("planned", char, _setup_repr(setup), _source_hash(_PLANNED_PRODUCERS))
    return cache_dir() / f"planned_{char}_{key}.h5"


def damaged(entry: Path, why: str) -> None:
    """Say (a :class:`~efb_pin.errors.StoreEntryDamaged` warning) that a store entry is
    computed again instead of used."""
    import warnings

    from ..errors import StoreEntryDamaged

    warnings.warn(f"store entry {entry.name} {why}: computing it again", StoreEntryDamaged,
                  stacklevel=3)


def _digest_path(path: Path) -> Path:
    return path.with_name(path.name + ".sha256")


def _save_checked(path: Path, demos: list[Demonstration]) -> None:
    """Write a store file and, beside it, the SHA-256 of its bytes (``<file>.sha256``)."""
    from .._io import write_text_atomic

    save_demonstrations(path, demos, overwrite=True)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    write_text_atomic(_digest_path(path), digest + "\n", overwrite=True)


def _load_checked(path: Path) -> list[Demonstration] | None:
    """The demonstrations of a store file, or None (with a warning) if the file is
    unreadable or its bytes are not those its ``.sha256`` was written for. A file without
    one (a store older than the check) is read as it is."""
    from ..errors import InvalidInput

    digest = _digest_path(path)
    try:
        if digest.exists():
            want = digest.read_text().strip()
            got = hashlib.sha256(path.read_bytes()).hexdigest()
            if got != want:
                damaged(path, f"was changed after it was written (SHA-256 {got[:12]}..., "
                        f"recorded {want[:12]}...)")
                return None
        return load_demonstrations(path)
    except (InvalidInput, OSError) as exc:
        damaged(path, f"is unreadable ({exc})")
        return None


def demonstrations(
    char: str, n_demos: int = 7, seed: int = 0, setup: CollectionSetup = CollectionSetup(),
    progress: bool = True,
) -> list[Demonstration]:
    """The training demonstrations of ``char`` (indices 0..n-1), from the cache if there
    and intact (:func:`_load_checked`), else collected (again)."""
    char = check_char(char)
    path = demonstrations_path(char, n_demos, seed, setup)
    if path.exists():
        demos = _load_checked(path)
        if demos is not None:
            return demos
    demos = collect_demonstrations(char, n_demos, seed, setup=setup, progress=progress)
    _save_checked(path, demos)
    return demos


def upper_recording(
    char: str, seed: int = 0, setup: CollectionSetup = CollectionSetup(), index: int = UPPER_INDEX
) -> Demonstration:
    """A recording the upper layer replays for ``char``: a bilateral demonstration made in
    advance (index :data:`UPPER_INDEX` and up, so never a training demonstration)."""
    char = check_char(char)
    path = upper_recording_path(char, seed, index, setup)
    if path.exists():
        demos = _load_checked(path)
        if demos is not None:
            return demos[0]
    demo = record_demonstration(char, seed, index, setup)
    _save_checked(path, [demo])
    return demo


def planned_upper(char: str, setup: CollectionSetup = CollectionSetup()) -> Demonstration:
    """The upper layer of ``char`` planned from its glyph, with the nominal writing plan (no
    person's variation; :func:`~efb_pin.hierarchy.planned_upper.planned_demonstration`),
    from the cache if there and intact (:func:`_load_checked`), else planned (again)."""
    from ..hierarchy.planned_upper import planned_demonstration  # pinocchio: on first use

    char = check_char(char)
    path = planned_upper_path(char, setup)
    if path.exists():
        demos = _load_checked(path)
        if demos is not None:
            return demos[0]
    demo = planned_demonstration(char, setup)
    _save_checked(path, [demo])
    return demo


def training_key(
    demos: list[Demonstration], model: str, upper: str, recipe, seed: int, threads: int | None,
    n_val: int = 2, precision: str = "float32",
) -> str:
    """Content address of a trained lower layer: the data (its hash), the settings, the
    thread count, the precision and :data:`~efb_pin.learning.train.TRAINING_VERSION` (not
    source paths, so that moving code does not orphan hours of training; a golden test pins
    the algorithm)."""
    from ..learning import data_hash
    from ..learning.train import TRAINING_VERSION

    items = ["lower", TRAINING_VERSION, data_hash(demos), model, upper, recipe.to_dict(),
             int(seed), threads]
    if n_val != 2:  # the split is part of the identity; the default (5/2) keeps older keys
        items.append(["n_val", int(n_val)])
    if precision != "float32":  # likewise: float32, every training so far, keeps its key
        items.append(["precision", str(precision)])
    text = json.dumps(items, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def training_status(
    demos: list[Demonstration], model: str, upper: str, recipe, seed: int, threads: int | None,
    n_val: int = 2, precision: str = "float32",
) -> tuple[Path, bool]:
    """``(run folder, finished?)`` of a training in the store (nothing is trained)."""
    key = training_key(demos, model, upper, recipe, seed, threads, n_val, precision)
    run_dir = cache_dir() / f"lower_{model}_{key}"
    return run_dir, training_finished(run_dir, recipe.epochs)


def training_finished(run_dir: Path, epochs: int) -> bool:
    """Whether ``run_dir`` holds a training that reached ``epochs``."""
    last = run_dir / "last.json"
    # last.json is also written every 50 epochs during training: only a run that reached
    # the requested epoch is a finished one (an interrupted run is trained again).
    if (run_dir / "best.safetensors").exists() and last.exists():
        try:
            return json.loads(last.read_text()).get("epoch") == epochs
        except (OSError, ValueError):
            return False
    return False


def lower_layer(
    demos: list[Demonstration],
    model: str = "mlp",
    upper: str = "theta,dtheta,tau",
    epochs: int = 1000,
    seed: int = 0,
    progress: bool = True,
    recipe=None,
    threads: int | None = 1,
    n_val: int = 2,
    precision: str = "float32",
):
    """A lower layer trained on ``demos`` (the last ``n_val`` validate, the rest train), from
    the cache if there; ``precision`` as :func:`~efb_pin.learning.train_lower_layer`'s.

    ``recipe`` defaults to the paper's :class:`~efb_pin.learning.data.Recipe` with
    ``epochs``; ``threads`` torch threads train it (1 by default: two one-thread trainings
    side by side use a 2-core machine 1.4x better than one two-thread training).
    Returns ``(LowerLayer, run folder)``.
    """
    from ..learning import Recipe, load_lower_layer, split_demonstrations, train_lower_layer

    check_choice("model", model, ("mlp", "lstm"))
    if recipe is None:
        recipe = Recipe(epochs=epochs)
    from ..errors import CheckpointError

    run_dir, done = training_status(demos, model, upper, recipe, seed, threads, n_val,
                                    precision)

    def stored():  # the finished training in the store, or None if it fails its checks
        try:
            return load_lower_layer(run_dir, expect_model=model, expect_upper=upper)
        except CheckpointError as exc:
            damaged(run_dir, f"fails its checks ({exc})")
            return None

    if done and (lower := stored()) is not None:
        return lower, run_dir
    # Two processes sharing a store (two studies, or workers on a cluster) must not train
    # into the same folder: the second waits for the first and then loads its result.
    with _locked(run_dir.with_name(run_dir.name + ".lock")):
        if training_finished(run_dir, recipe.epochs) and (lower := stored()) is not None:
            return lower, run_dir
        train, val = split_demonstrations(demos, len(demos) - n_val, n_val)
        res = train_lower_layer(
            train, val, model=model, upper=upper, recipe=recipe, seed=seed, out_dir=run_dir,
            progress=progress, overwrite=True, threads=threads, precision=precision,
        )
    return res.lower_layer(), run_dir


@contextlib.contextmanager
def _locked(path: Path):
    """An exclusive advisory lock (``fcntl.flock``) on ``path`` for the ``with`` body."""
    import fcntl

    with open(path, "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
