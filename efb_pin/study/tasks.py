"""The study's tasks: collect → train → evaluate, each stored content-addressed.

Every task is a small frozen dataclass (picklable: it crosses process and Ray boundaries)
with a ``run()`` that computes its output into the store (``$EFB_PIN_CACHE``) or finds it
there, and a ``done()`` that says whether it is there. Outputs:

* :class:`CollectTask` — the training demonstrations of a character (HDF5).
* :class:`RecordTask` — one upper-layer recording (a bilateral demonstration, index ≥ 100).
* :class:`PlannedUpperTask` — the upper layer of a character planned from its glyph (one per
  character: it has no recording variation).
* :class:`TrainTask` — a trained lower layer (run folder), keyed by the data's hash, the
  settings, the thread count and the training algorithm's version.
* :class:`EvalTask` — one (training, character, recording, run variant) cell-part: ``trials``
  autonomous trials, stored as ``eval/<key>.json`` (per-trial metrics and every setting) and
  ``eval/<key>.npz`` (the traces of the first trial, for the figures). Its upper layer is a
  recording (a :class:`RecordTask`) or the planned layer (a :class:`PlannedUpperTask`).

Evaluation keys hash the training key, the recording's data hash, the run settings, the trial
seeds, the metrics' version and :data:`~efb_pin.hierarchy.runtime.RUNTIME_VERSION` (pinned by
``tests/test_golden.py``), not source paths: code can move without re-running the study.

An evaluation on the planned upper layer is the same document with three more fields:
``"upper": "planned"``, ``"recording": "planned"`` (in place of a recording index: there is
one planned layer per character, so its cells pair over training seeds only) and
``"planned"``, how far the planned layer lies from the replayed recording
:data:`~efb_pin.study.store.UPPER_INDEX` of the same character (:func:`upper_distance`),
so that the planned-vs-replayed table is made from the results JSON alone. Its key also
holds that recording's data hash. Evaluations on a recording keep their documents and keys.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from .._io import write_bytes_atomic, write_text_atomic
from .._version import machine_info
from ..dynamics.model import DEFAULT_RIG
from .spec import RunVariant

__all__ = ["TRIAL_SEED", "CollectTask", "EvalTask", "PlannedUpperTask", "RecordTask", "TrainTask",
           "eval_key", "taught", "taught_characters", "teaching_label", "upper_distance",
           "upper_of"]

TRIAL_SEED = 1000
"""Trial i of every cell uses seed TRIAL_SEED + i: without and with feedback are paired."""

EVAL_VERSION = "2"
"""Version of what an evaluation document holds (the metrics, pen widths, traces). "2"
(issue 22): the IoUs are the exact-geometry ones (``iou_of_drawings(method="geometry")``),
with the OpenCV raster's of version "1" kept beside as ``iou_2mm_opencv`` / ``iou_4mm_opencv``;
no stored evaluation of version "1" is reused."""


#: The paper's demonstrations of a taught character: 7, the last 2 validate. A teaching set
#: with these counts is labelled by its characters alone.
PAPER_COUNTS = (7, 2)


def teaching_label(chars, n_demos, n_val: int) -> str:
    """A teaching set's label in tables and figures: ``"A"``, ``"A+O+L"``; with counts
    other than the paper's (:data:`PAPER_COUNTS`) the counts follow, per character:
    ``"A (15 train, 6 val)"``, ``"A+O (3 train, 1 val each)"``. ``n_demos`` is one count
    per character; ``n_val`` is per character. The characters are the label's first word
    (:func:`taught_characters`)."""
    chars, n_demos = [str(c) for c in chars], [int(n) for n in n_demos]
    base = "+".join(chars)
    if all((n, n_val) == PAPER_COUNTS for n in n_demos):
        return base
    if len(set(n_demos)) == 1:
        each = " each" if len(chars) > 1 else ""
        return f"{base} ({n_demos[0] - n_val} train, {n_val} val{each})"
    counts = ", ".join(f"{c} {n - n_val}" for c, n in zip(chars, n_demos))
    return f"{base} ({counts} train, {n_val} val each)"


def taught_characters(label: str) -> list[str]:
    """The characters of a :func:`teaching_label`."""
    return label.split(" ")[0].split("+")


def taught(training: dict) -> str:
    """The teaching set of a stored evaluation's ``training`` (:func:`teaching_label`),
    e.g. ``"A"``, ``"A+O+L"`` or ``"A (15 train, 6 val)"``."""
    data = training.get("data")  # one character: its collect task; several: a list of them
    data = [data] if isinstance(data, dict) else data if isinstance(data, list) else []
    chars = training.get("taught") if isinstance(training.get("taught"), list) else [
        d.get("char", "") for d in data if isinstance(d, dict)]
    if not chars:
        return ""
    counts = [d.get("n_demos", PAPER_COUNTS[0]) for d in data if isinstance(d, dict)]
    if len(counts) != len(chars):  # a document without its collect tasks: the characters
        return "+".join(map(str, chars))
    return teaching_label(chars, counts, training.get("n_val", PAPER_COUNTS[1]))


def upper_of(doc: dict) -> str:
    """The upper-layer source of a stored evaluation: ``"planned"``, or ``"replayed"`` (a
    recording: a document without the field, as every one made before the planned layer)."""
    return str(doc.get("upper", "replayed"))


_MEMO: dict = {}  # store path -> loaded demonstrations / recording, per process


def _setup(robot: str):
    """The collection setup of rig ``robot``: the default rig's is ``CollectionSetup()``, as
    it always was (its store keys unchanged)."""
    from ..collect import CollectionSetup

    return CollectionSetup() if robot == DEFAULT_RIG else CollectionSetup.for_rig(robot)


def _repr(task) -> str:
    """The dataclass repr, without ``robot`` when it is the default rig's (the tasks of
    every study on the default rig print, and so are pinned, as before rigs existed)."""
    shown = [f for f in fields(task) if not (f.name == "robot" and task.robot == DEFAULT_RIG)]
    return (f"{type(task).__name__}("
            + ", ".join(f"{f.name}={getattr(task, f.name)!r}" for f in shown) + ")")


def _on_rig(robot: str) -> str:
    """What a label says of the rig: nothing for the default one."""
    return "" if robot == DEFAULT_RIG else f" on {robot}"


def _hash(*items) -> str:
    return hashlib.sha256(json.dumps(items, sort_keys=True).encode()).hexdigest()[:16]


@dataclass(frozen=True, repr=False)
class CollectTask:
    """The training demonstrations of ``char``: ``n_demos`` by collection seed ``seed``, on
    the rig ``robot``."""

    char: str
    n_demos: int
    seed: int
    robot: str = DEFAULT_RIG

    __repr__ = _repr

    @property
    def label(self) -> str:
        return f"collect {self.char} x{self.n_demos}{_on_rig(self.robot)}"

    def done(self) -> bool:
        from . import store

        return store.demonstrations_path(self.char, self.n_demos, self.seed,
                                         _setup(self.robot)).exists()

    def run(self):
        from . import store

        setup = _setup(self.robot)
        path = str(store.demonstrations_path(self.char, self.n_demos, self.seed, setup))
        if path not in _MEMO:  # tasks ask for the same data many times: load it once
            _MEMO[path] = store.demonstrations(self.char, self.n_demos, self.seed, setup,
                                               progress=False)
        return _MEMO[path]


@dataclass(frozen=True, repr=False)
class RecordTask:
    """Upper-layer recording ``index`` of ``char`` (collection seed ``seed``, rig ``robot``)."""

    char: str
    seed: int
    index: int
    robot: str = DEFAULT_RIG

    __repr__ = _repr

    @property
    def label(self) -> str:
        return f"record {self.char} #{self.index}{_on_rig(self.robot)}"

    def done(self) -> bool:
        from . import store

        return store.upper_recording_path(self.char, self.seed, self.index,
                                          _setup(self.robot)).exists()

    def run(self):
        from . import store

        setup = _setup(self.robot)
        path = str(store.upper_recording_path(self.char, self.seed, self.index, setup))
        if path not in _MEMO:
            _MEMO[path] = store.upper_recording(self.char, self.seed, setup, index=self.index)
        return _MEMO[path]


@dataclass(frozen=True, repr=False)
class PlannedUpperTask:
    """The upper layer of ``char`` planned from its glyph (:func:`~.store.planned_upper`).

    ``seed`` is the study's collection seed: it names the recording the planned layer is
    compared with (:attr:`reference`), not the layer, which draws nothing (its store key
    holds the character, the setup and its producers' source, no seed)."""

    char: str
    seed: int
    robot: str = DEFAULT_RIG

    __repr__ = _repr

    @property
    def label(self) -> str:
        return f"plan {self.char}{_on_rig(self.robot)}"

    @property
    def reference(self) -> RecordTask:
        """The replayed recording the planned layer is measured against
        (:func:`upper_distance`): index :data:`~.store.UPPER_INDEX` of the same character."""
        from .store import UPPER_INDEX

        return RecordTask(self.char, self.seed, UPPER_INDEX, self.robot)

    def done(self) -> bool:
        from . import store

        return store.planned_upper_path(self.char, _setup(self.robot)).exists()

    def run(self):
        from . import store

        setup = _setup(self.robot)
        path = str(store.planned_upper_path(self.char, setup))
        if path not in _MEMO:
            _MEMO[path] = store.planned_upper(self.char, setup)
        return _MEMO[path]


def upper_distance(planned, recorded) -> dict:
    """How far a planned upper layer lies from a recording, in joint space.

    The two take different times (the plan is the nominal one; the recording's person wrote
    at 0.85-1.15 × its speed), so each is resampled, by linear interpolation of its joint
    angles, onto one normalised time s = t / T ∈ [0, 1] of max(T_planned, T_recorded)
    samples: sample k of either is the same fraction of its writing. The distance is then
    the RMS over those samples of the angle difference of the six used joints (J1 J2 J4 J5
    J6 J7, :data:`~efb_pin.state.USED_JOINTS`), over all six and per joint. The settle, dwell
    and pen-up times of a plan do not scale with its speed, so normalised time aligns the
    strokes only to within about (speed − 1) × their share of the time; what remains is
    mostly that, and the recording's size, slant and offset.

    Args:
        planned, recorded: :class:`~efb_pin.recording.Demonstration`\\ s (their follower's
            ``theta`` [rad], (T, 7)).
    Returns:
        ``{"joint_rms_rad", "joint_rms_by_joint_rad" (six, J1 J2 J4 J5 J6 J7),
        "planned_seconds", "recording_seconds", "alignment": "normalised time"}``.
    """
    from ..state import USED_JOINTS

    a = np.asarray(planned.follower.theta, dtype=float)[:, list(USED_JOINTS)]
    b = np.asarray(recorded.follower.theta, dtype=float)[:, list(USED_JOINTS)]
    n = max(len(a), len(b))
    s = np.linspace(0.0, 1.0, n)

    def on_s(x):  # (T, 6) -> (n, 6) at the common normalised times
        return np.stack([np.interp(s, np.linspace(0.0, 1.0, len(x)), x[:, j])
                         for j in range(x.shape[1])], axis=1)

    d = on_s(a) - on_s(b)
    return {"joint_rms_rad": float(np.sqrt(np.mean(d**2))),
            "joint_rms_by_joint_rad": [float(v) for v in np.sqrt(np.mean(d**2, axis=0))],
            "planned_seconds": float(len(a) * planned.dt),
            "recording_seconds": float(len(b) * recorded.dt),
            "alignment": "normalised time"}


@dataclass(frozen=True)
class TrainTask:
    """A lower layer: ``network`` with upper ``content`` and training ``timing``, ``seed``,
    taught the characters of ``data`` (one :class:`CollectTask` per character).

    ``n_val`` is per character: of each character's demonstrations the last ``n_val``
    validate and the rest train. With one character the demonstrations are used in their
    collected order (the keys of every single-character training stay what they were); with
    several, every character's training demonstrations come first, then every character's
    validation ones (the split the store's trainer takes: the last ``n_val_total`` validate).
    """

    data: tuple[CollectTask, ...]
    network: str
    content: str
    timing: str
    seed: int
    epochs: int
    threads: int
    n_val: int
    precision: str = "float32"  # the study's (spec ``precision``): float32 or bfloat16

    def __post_init__(self):
        if isinstance(self.data, CollectTask):
            object.__setattr__(self, "data", (self.data,))
        object.__setattr__(self, "data", tuple(self.data))

    @property
    def taught(self) -> tuple[str, ...]:
        """The characters this lower layer is taught."""
        return tuple(d.char for d in self.data)

    @property
    def n_val_total(self) -> int:
        return self.n_val * len(self.data)

    @property
    def teaching_label(self) -> str:
        """The teaching set as tables name it (:func:`teaching_label`)."""
        return teaching_label(self.taught, [d.n_demos for d in self.data], self.n_val)

    def _on(self) -> str:
        """What a label says of the teaching set: nothing for the paper's (one character,
        its 7 demonstrations), else ``" on <teaching label>"``."""
        label = self.teaching_label
        return "" if label == self.taught[0] else f" on {label}"

    def describe(self) -> dict:
        """The fields as stored with every evaluation. One character: ``data`` is its
        collect task (as before teaching sets existed); several: a list, and ``taught``. A
        collect task on the default rig says no ``robot`` (the committed layers' cell names
        and sidecars are what they were before rigs existed)."""
        d = asdict(self)
        for c in d["data"]:
            if c.get("robot") == DEFAULT_RIG:
                del c["robot"]
        if len(self.data) == 1:
            d["data"] = d["data"][0]
        else:
            d["taught"] = list(self.taught)
        if self.precision == "float32":  # as the committed documents, made before it existed
            del d["precision"]
        return d

    def demos(self) -> list:
        """The demonstrations in training order (see the class docstring)."""
        if len(self.data) == 1:
            return list(self.data[0].run())
        sets = [list(d.run()) for d in self.data]
        train = [x for s in sets for x in s[: len(s) - self.n_val]]
        val = [x for s in sets for x in s[len(s) - self.n_val:]]
        return train + val

    def precision_suffix(self, sep: str = "_") -> str:
        """``""`` for float32 (every name made before bfloat16 existed keeps its form), else
        ``sep`` + the precision: the one tag of a bfloat16 training in its label, its cell
        name and its rates key."""
        return "" if self.precision == "float32" else f"{sep}{self.precision}"

    @property
    def label(self) -> str:
        return (f"train {self.network} [{self.content}] {self.timing} seed {self.seed}"
                f"{self.precision_suffix(' ')}{self._on()}")

    def recipe(self):
        from ..presets import Recipe
        from ..run_settings import get_timing

        t = get_timing(self.timing)
        return Recipe(epochs=self.epochs, horizon=t.horizon, refresh=t.refresh)

    def status(self) -> tuple[Path | None, bool]:
        """``(run folder, finished?)``; (None, False) while its data is not collected."""
        from . import store

        if self not in _MEMO:
            if not all(d.done() for d in self.data):
                return None, False
            _MEMO[self] = store.training_status(
                self.demos(), self.network, self.content, self.recipe(), self.seed, self.threads,
                self.n_val_total, self.precision)[0]
        run_dir = _MEMO[self]
        return run_dir, store.training_finished(run_dir, self.epochs)

    def done(self) -> bool:
        return self.status()[1]

    def key(self) -> str:
        run_dir, _ = self.status()
        if run_dir is None:
            raise RuntimeError(f"{self.label}: its data is not collected yet")
        return run_dir.name

    def run(self) -> dict:
        """Train (or find) the lower layer; returns a summary of the run."""
        from . import store

        t0 = time.perf_counter()
        was_done = self.done()
        demos = self.demos()
        lower, run_dir = store.lower_layer(
            demos, self.network, self.content, seed=self.seed, progress=False,
            recipe=self.recipe(), threads=self.threads, n_val=self.n_val_total,
            precision=self.precision,
        )
        return {
            "key": run_dir.name,
            "run_dir": str(run_dir),
            "best_epoch": lower.config.get("epoch"),
            "val_loss": lower.config.get("val_loss"),
            "seconds": None if was_done else time.perf_counter() - t0,
            "flops": self.flops(lower, demos),
        }

    def flops(self, lower, demos) -> float:
        """The recipe's floating-point operations: every weight is used once per step and
        sample forward (2 FLOPs: multiply, add) and twice backward, so one epoch is about
        6·P·(training sequences × length) + 2·P·(validation sequences × length) for P
        parameters (an estimate: biases, activations and Adam are left out)."""
        from ..learning.models import parameter_count

        recipe = self.recipe()
        params = parameter_count(lower.model)
        length = max(-(-len(d) // recipe.stride) - 1 for d in demos)  # padded coarse steps
        n_train = (len(demos) - self.n_val_total) * recipe.stride
        n_val = self.n_val_total * recipe.stride
        return float(recipe.epochs * (6 * params * n_train * length + 2 * params * n_val * length))


def eval_key(train_key: str, recording_hash: str, run: RunVariant, trials: int,
             reference_hash: str | None = None) -> str:
    """The store key of ``trials`` trials of run variant ``run`` of the training keyed
    ``train_key`` on the recording of data hash ``recording_hash``
    (:func:`~efb_pin.learning.dataset.data_hash`): 16 hex digits of the SHA-256 of those,
    the variant's dict (:meth:`~efb_pin.study.spec.RunVariant.to_dict`), the trial seeds,
    the document's version and the runtime's.

    On a planned upper layer, ``recording_hash`` is the planned layer's data hash and
    ``reference_hash`` that of the recording its document measures it against (the document
    depends on both); ``None`` (a recording) leaves the key what it always was."""
    from ..hierarchy.runtime import RUNTIME_VERSION

    items = ["eval", EVAL_VERSION, train_key, recording_hash, run.to_dict(), trials,
             TRIAL_SEED, RUNTIME_VERSION]
    if reference_hash is not None:
        items.append(["planned, against", reference_hash])
    return _hash(*items)


def _stored_eval(js: Path) -> dict | None:
    """A stored evaluation document, or None (with a warning: it is computed again) if it
    is unreadable, of another format or version, or another key's document copied under
    this name (its ``key`` is its file name's)."""
    from .store import damaged

    try:
        doc = json.loads(js.read_text())
    except (OSError, ValueError) as exc:
        damaged(js, f"is unreadable ({exc})")
        return None
    if not isinstance(doc, dict) or doc.get("format") != "efb_pin.study.eval" \
            or doc.get("version") != EVAL_VERSION or doc.get("key") != js.stem:
        found = doc.get("key") if isinstance(doc, dict) else type(doc).__name__
        damaged(js, f"is not this evaluation's document (it holds key {found!r})")
        return None
    return doc


@dataclass(frozen=True)
class EvalTask:
    """``trials`` autonomous trials of a trained lower layer writing one upper layer:
    ``record`` is a recording (:class:`RecordTask`) or the planned layer
    (:class:`PlannedUpperTask`)."""

    train: TrainTask
    record: RecordTask | PlannedUpperTask
    run: RunVariant
    trials: int

    @property
    def planned(self) -> bool:
        """Whether the upper layer is the planned one."""
        return isinstance(self.record, PlannedUpperTask)

    @property
    def label(self) -> str:
        t = self.train
        upper = " planned" if self.planned else f"#{self.record.index}"
        return (f"run {t.network}[{t.content}] {t.timing} s{t.seed}{t._on()} {self.record.char}"
                f"{upper} {self.run.label}")

    def key(self) -> str:
        from ..learning.dataset import data_hash

        memo = ("eval", self)
        if memo not in _MEMO:
            rec = self.record.run()
            ref = data_hash([self.record.reference.run()]) if self.planned else None
            _MEMO[memo] = eval_key(self.train.key(), data_hash([rec]), self.run, self.trials,
                                   reference_hash=ref)
        return _MEMO[memo]

    def paths(self) -> tuple[Path, Path]:
        from .store import cache_dir

        k = self.key()
        d = cache_dir() / "eval"
        return d / f"{k}.json", d / f"{k}.npz"

    def done(self) -> bool:
        if not (self.train.done() and self.record.done()):
            return False
        if self.planned and not self.record.reference.done():
            return False
        js, npz = self.paths()
        return js.exists() and npz.exists()

    def execute(self) -> dict:
        """Run the trials (or read them from the store); returns the stored document."""
        js, npz = self.paths()
        if js.exists() and npz.exists():
            doc = _stored_eval(js)
            if doc is not None:
                return doc
        from ..evaluation.trials import evaluate_batch
        from ..learning.checkpoint import load_lower_layer

        run_dir, done = self.train.status()
        if not done:
            raise RuntimeError(f"{self.label}: its training is not finished")
        lower = load_lower_layer(run_dir)
        rec = self.record.run()
        settings = self.run.settings()
        t0 = time.perf_counter()
        # the trials in lockstep: each equal to its one-at-a-time twin bit for bit
        # (tests/test_batch.py), a few times faster
        ev = evaluate_batch(lower, rec, settings, self.trials, seed=TRIAL_SEED, batch=self.trials)
        seconds = time.perf_counter() - t0
        first = ev.first_run
        doc = {
            "format": "efb_pin.study.eval",
            "version": EVAL_VERSION,
            "key": js.stem,
            "training": {**self.train.describe(), "key": run_dir.name,
                         "best_epoch": lower.config.get("epoch"),
                         "val_loss": lower.config.get("val_loss")},
            "character": self.record.char,
            **({"upper": "planned", "recording": "planned",
                "planned": {"reference_recording": self.record.reference.index,
                            **upper_distance(rec, self.record.reference.run())}}
               if self.planned else {"recording": self.record.index}),
            "run": self.run.to_dict(),
            "settings": settings.to_dict(),
            "timing": first.timing.to_dict(),
            "trial_seeds": [TRIAL_SEED + i for i in range(self.trials)],
            "trials": ev.trials,
            "summary": ev.summary,
            "seconds": seconds,
            # where the trials ran: beside the key, never in it (a store moves between machines)
            "machine": machine_info(),
        }
        from ..state import USED_JOINTS

        used = list(USED_JOINTS)
        arrays = {
            "pen_xy": first.pen_xy.astype(np.float32),
            "ink": first.ink,
            "theta": first.theta[:, used].astype(np.float32),
            "upper_pen_xy": rec.pen_xy.astype(np.float32),
            "upper_ink": rec.ink,
            "upper_theta": rec.follower.theta[:, used].astype(np.float32),
            "correction": np.asarray(first.calls["correction"], dtype=np.float32),
        }
        import io

        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        write_bytes_atomic(npz, buf.getvalue(), overwrite=True)
        text = json.dumps(_strict(doc), indent=1, allow_nan=False)
        write_text_atomic(js, text + "\n", overwrite=True)
        return doc


def _strict(obj):
    """A JSON-safe copy: non-finite floats become None (JSON has no inf or NaN)."""
    if isinstance(obj, dict):
        return {k: _strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_strict(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return _strict(obj.tolist())
    return obj
