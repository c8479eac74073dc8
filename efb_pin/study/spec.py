"""A study as data: what to collect, train and run, from a TOML file or a named preset.

A :class:`StudySpec` holds the shared data settings (the training character, how many
demonstrations, the collection seed, recordings per character) and a list of
:class:`Part`\\ s. Each part is a full product: networks × upper contents × training timings ×
teaching sets × training seeds (the trainings), × characters × recordings × run variants (the cells), each
run ``trials`` times. Parts share whatever tasks they have in common (a training used by the
main table and by an ablation is trained once).

TOML layout (every key optional except the parts' names; defaults are the paper's)::

    name = "my-study"
    train_char = "A"
    n_demos = 7             # demonstrations of train_char: the last n_val validate
    n_val = 2
    collection_seed = 0
    recordings = 3          # upper-layer recordings per character (indices 100, 101, ...)
    trials = 5
    epochs = 1000
    train_threads = 1       # torch threads of each training (recorded; results depend on it)
    precision = "float32"

    [[part]]
    name = "main"
    networks = ["mlp", "lstm"]
    contents = ["theta,dtheta,tau"]
    train_timings = ["paper"]
    seeds = [0, 1, 2]
    characters = ["A", "4", "B"]
    train_sets = [["A"], ["A", "O", "L"]]  # optional teaching sets (default: [[train_char]]);
                            # n_demos of each character, the last n_val of each validate
    [[part.run]]            # run variants; feedback = false is the conventional model
    feedback = false
    [[part.run]]
    feedback = true
    reading = "previous"
    gain = 1.0
    timing = "train"        # "train" (the network's own), or a name of TIMINGS

Every count is bounded where it is read, each bound justified by what it would cost
(:mod:`efb_pin._checks`): n_demos 2 to 100 (the recordings are the same collection's indices
100, 101, ...), recordings 1 to 100, trials 1 to 1000, epochs 1 to 100,000, train_threads 1
to 1024; the collection seed must leave the last recording's simulation seed within 2**63 - 1;
and the whole study at most 10,000 trainings and 1,000,000 trials.
"""

from __future__ import annotations

import tomllib
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from ..operator.characters import SUPPORTED_CHARACTERS
from .._checks import (
    MAX_EPOCHS,
    MAX_RECORDINGS,
    MAX_SEED,
    MAX_STUDY_TRAININGS,
    MAX_STUDY_TRIALS,
    MAX_THREADS,
    MAX_TRIALS,
    check_number,
    short_repr,
)
from ..errors import InvalidInput, check_choice
from ..hierarchy.error_feedback import READINGS
from ..hierarchy.upper_layer import TIMINGS
from ..learning.dataset import UPPER_CONTENTS
from ..learning.models import MODEL_KINDS

__all__ = ["PRESETS", "Part", "RunVariant", "StudySpec", "load_spec"]

PRECISIONS = ("float32",)


#: The most demonstrations of a character a study collects to teach it: the upper-layer
#: recordings are the same collection's indices 100, 101, ... (``study.cache.UPPER_INDEX``),
#: so more would teach the network the very recordings it is then evaluated on.
MAX_STUDY_DEMOS = 100


def _int(name: str, v, lo: int = 0, hi: int | None = None) -> int:
    """``v`` as an int >= ``lo`` (and <= ``hi``), else :class:`InvalidInput` naming it and
    the range (each ``hi`` is justified where it is defined, in :mod:`efb_pin._checks`)."""
    if isinstance(v, bool) or not isinstance(v, int) or v < lo or (hi is not None and v > hi):
        need = f">= {lo}" if hi is None else f"from {lo} to {hi}"
        raise InvalidInput(f"{name}={short_repr(v)} must be an integer {need}")
    return v


def _list(name: str, v, choices=None, kind=str) -> tuple:
    if not isinstance(v, (list, tuple)) or not v:
        raise InvalidInput(f"{name}={v!r} must be a non-empty list")
    out = []
    for x in v:
        if kind is int:  # the training seeds: torch takes up to 2**64 - 1
            out.append(_int(f"{name}[...]", x, 0, MAX_SEED))
        else:
            if not isinstance(x, str):
                raise InvalidInput(f"{name} holds {x!r}; expected strings")
            if choices is not None:
                check_choice(name, x, choices)
            out.append(x)
    if len(set(out)) != len(out):
        raise InvalidInput(f"{name}={list(v)!r} lists a value twice")
    return tuple(out)


_FAULT_DEFAULTS = {"noise_scale": 1.0, "push_force": 0.0, "push_duration": 0.1,
                   "board_offset": 0.0, "torque_scale": 1.0}


def _fault_labels(run: dict) -> list[str]:
    """Short labels of a run's faults (for tables), e.g. ``push 5 N``, ``noise ×10``."""
    out = []
    if run.get("push_force", 0.0):
        out.append(f"push {run['push_force']:g} N/{1000 * run.get('push_duration', 0.1):g} ms")
    if run.get("noise_scale", 1.0) != 1.0:
        out.append(f"noise ×{run['noise_scale']:g}")
    if run.get("board_offset", 0.0):
        out.append(f"board {1000 * run['board_offset']:+g} mm")
    if run.get("torque_scale", 1.0) != 1.0:
        out.append(f"torque ×{run['torque_scale']:g}")
    return out


@dataclass(frozen=True)
class RunVariant:
    """One way of running a trained lower layer (a column of a table).

    Attributes:
        feedback: apply the error feedback.
        reading: the reading of f̂(k+1) (:data:`~efb_pin.hierarchy.error_feedback.READINGS`).
        gain: feedback gain g.
        timing: ``"train"`` (the network's own training timing) or a name of
            :data:`~efb_pin.hierarchy.upper_layer.TIMINGS` (the upper layer's timing at run time).
        law: ``"p"`` (the paper's proportional law, kp = ``gain``), ``"pi"`` or ``"pid"``.
        ki, kd: integral [1/s] and derivative [s] gains of a PI/PID law.
        noise_scale: encoder noise × this (1: the default 2e-4 rad).
        push_force, push_duration: a push at the pen tip [N] for [s], mid-stroke.
        board_offset: the board moved along its normal [m] (+ toward the pen).
        torque_scale: the servos' torque limits × this.
    """

    feedback: bool = True
    reading: str = "previous"
    gain: float = 1.0
    timing: str = "train"
    law: str = "p"
    ki: float = 0.0
    kd: float = 0.0
    noise_scale: float = 1.0
    push_force: float = 0.0
    push_duration: float = 0.1
    board_offset: float = 0.0
    torque_scale: float = 1.0

    def __post_init__(self):
        if not isinstance(self.feedback, bool):
            raise InvalidInput(f"run.feedback={self.feedback!r} must be true or false")
        check_choice("run.reading", self.reading, READINGS)
        check_choice("run.timing", self.timing, ("train", *TIMINGS))
        object.__setattr__(self, "gain", check_number(self.gain, "run.gain"))
        from ..hierarchy.error_feedback import FeedbackLaw

        law = FeedbackLaw(self.law, kp=self.gain, ki=self.ki, kd=self.kd)  # validates
        object.__setattr__(self, "ki", law.ki)
        object.__setattr__(self, "kd", law.kd)
        for name, kw in (("noise_scale", {"minimum": 0}), ("push_force", {"minimum": 0}),
                         ("push_duration", {"minimum": 0}), ("board_offset", {}),
                         ("torque_scale", {"positive": True})):
            object.__setattr__(self, name, check_number(getattr(self, name), f"run.{name}", **kw))

    @property
    def label(self) -> str:
        """Short label: ``w/o`` or ``w/ previous g=1`` (plus the law and the timing when they
        are not the paper's / the network's)."""
        s = "w/o" if not self.feedback else f"w/ {self.reading} g={self.gain:g}"
        if self.feedback and self.law != "p":
            s += f" {self.law.upper()} ki={self.ki:g}" + (f" kd={self.kd:g}" if self.law == "pid" else "")
        s += "".join(f" {lab}" for lab in _fault_labels(asdict(self)))
        return s if self.timing == "train" else f"{s} [{self.timing}]"

    def to_dict(self) -> dict:
        """The fields; the law's only when it is not the paper's P, so that P variants keep
        the keys (and stored evaluations) they had before PI/PID existed."""
        d = asdict(self)
        if self.law == "p":
            for k in ("law", "ki", "kd"):
                d.pop(k)
        for k, default in _FAULT_DEFAULTS.items():  # likewise the faults, when there are none
            if d[k] == default:
                d.pop(k)
        return d


@dataclass(frozen=True)
class Part:
    """A product of trainings and cells (see the module docstring)."""

    name: str
    networks: tuple[str, ...] = ("mlp", "lstm")
    contents: tuple[str, ...] = ("theta,dtheta,tau",)
    train_timings: tuple[str, ...] = ("paper",)
    seeds: tuple[int, ...] = (0, 1, 2)
    characters: tuple[str, ...] = ("A", "4", "B")
    runs: tuple[RunVariant, ...] = (RunVariant(feedback=False), RunVariant(feedback=True))
    recordings: int | None = None  # None: the study's
    trials: int | None = None  # None: the study's
    train_sets: tuple[tuple[str, ...], ...] | None = None  # None: the study's train_char only

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise InvalidInput(f"part name={self.name!r} must be an identifier (letters, digits, _)")
        object.__setattr__(self, "networks", _list("networks", self.networks, MODEL_KINDS))
        object.__setattr__(self, "contents", _list("contents", self.contents, UPPER_CONTENTS))
        object.__setattr__(self, "train_timings", _list("train_timings", self.train_timings, TIMINGS))
        object.__setattr__(self, "seeds", _list("seeds", self.seeds, kind=int))
        object.__setattr__(
            self, "characters", _list("characters", self.characters, sorted(SUPPORTED_CHARACTERS))
        )
        runs = tuple(self.runs)
        if not runs or not all(isinstance(r, RunVariant) for r in runs):
            raise InvalidInput(f"part {self.name!r}: runs must be a non-empty list of run variants")
        if len(set(runs)) != len(runs):
            raise InvalidInput(f"part {self.name!r} lists a run variant twice")
        object.__setattr__(self, "runs", runs)
        if self.recordings is not None:
            _int(f"part {self.name!r} recordings", self.recordings, 1, MAX_RECORDINGS)
        if self.trials is not None:
            _int(f"part {self.name!r} trials", self.trials, 1, MAX_TRIALS)
        if self.train_sets is not None:
            if not isinstance(self.train_sets, (list, tuple)) or not self.train_sets:
                raise InvalidInput(f"part {self.name!r}: train_sets={self.train_sets!r} must be a "
                                   "non-empty list of lists of characters, e.g. [[\"A\"], [\"A\", \"O\"]]")
            sets = tuple(_list(f"part {self.name!r} train_sets[{i}]", s,
                               sorted(SUPPORTED_CHARACTERS))
                         for i, s in enumerate(self.train_sets))
            if len(set(sets)) != len(sets):
                raise InvalidInput(f"part {self.name!r}: train_sets lists a teaching set twice")
            object.__setattr__(self, "train_sets", sets)

    def teaching_sets(self, default: str) -> tuple[tuple[str, ...], ...]:
        """The part's teaching sets: ``train_sets``, or the study's one ``train_char``."""
        return self.train_sets if self.train_sets is not None else ((default,),)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["runs"] = [r.to_dict() for r in self.runs]
        for k in ("networks", "contents", "train_timings", "seeds", "characters"):
            d[k] = list(d[k])
        if self.train_sets is None:  # the older parts' spec files stay as they were
            d.pop("train_sets")
        else:
            d["train_sets"] = [list(s) for s in self.train_sets]
        return d


@dataclass(frozen=True)
class StudySpec:
    """The whole study (see the module docstring for the fields)."""

    name: str = "study"
    train_char: str = "A"
    n_demos: int = 7
    n_val: int = 2
    collection_seed: int = 0
    recordings: int = 3
    trials: int = 5
    epochs: int = 1000
    train_threads: int = 1
    precision: str = "float32"
    parts: tuple[Part, ...] = field(default_factory=tuple)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise InvalidInput(f"study name={self.name!r} must be a non-empty string")
        check_choice("train_char", self.train_char, sorted(SUPPORTED_CHARACTERS))
        _int("n_demos", self.n_demos, 2, MAX_STUDY_DEMOS)  # beyond: the recordings (see above)
        _int("n_val", self.n_val, 1)
        if self.n_val >= self.n_demos:
            raise InvalidInput(
                f"n_val={self.n_val} must be smaller than n_demos={self.n_demos} (the rest train)"
            )
        _int("collection_seed", self.collection_seed)
        # the bounds of efb_pin._checks, each justified there (time, memory)
        _int("recordings", self.recordings, 1, MAX_RECORDINGS)
        _int("trials", self.trials, 1, MAX_TRIALS)
        _int("epochs", self.epochs, 1, MAX_EPOCHS)
        _int("train_threads", self.train_threads, 1, MAX_THREADS)
        check_choice("precision", self.precision, PRECISIONS)
        parts = tuple(self.parts)
        if not parts or not all(isinstance(p, Part) for p in parts):
            raise InvalidInput("a study needs at least one [[part]]")
        names = [p.name for p in parts]
        if len(set(names)) != len(names):
            raise InvalidInput(f"part names {names} must be distinct")
        object.__setattr__(self, "parts", parts)
        self._check_size()

    def _check_size(self) -> None:
        """The collection seed against the last recording index, and the whole study's
        trainings and trials against :data:`~efb_pin._checks.MAX_STUDY_TRAININGS` and
        :data:`~efb_pin._checks.MAX_STUDY_TRIALS` (counted per part, shared tasks twice:
        an upper bound of what :func:`~efb_pin.study.runner.expand` makes)."""
        from ..collect import check_collection_seed
        from .store import UPPER_INDEX

        last = UPPER_INDEX + max(self.part_recordings(p) for p in self.parts) - 1
        check_collection_seed(self.collection_seed, last, "collection_seed")
        trainings = trials = 0
        for p in self.parts:
            n = (len(p.networks) * len(p.contents) * len(p.train_timings)
                 * len(p.teaching_sets(self.train_char)) * len(p.seeds))
            trainings += n
            trials += (n * len(p.characters) * self.part_recordings(p) * len(p.runs)
                       * self.part_trials(p))
        if trainings > MAX_STUDY_TRAININGS:
            raise InvalidInput(
                f"study {self.name!r} asks for {trainings} trainings (networks x contents x "
                f"timings x teaching sets x seeds, summed over its parts); at most "
                f"{MAX_STUDY_TRAININGS} are accepted (a month of one core at 1000 epochs)"
            )
        if trials > MAX_STUDY_TRIALS:
            raise InvalidInput(
                f"study {self.name!r} asks for {trials} autonomous trials (trainings x characters "
                f"x recordings x runs x trials, summed over its parts); at most "
                f"{MAX_STUDY_TRIALS} are accepted (12 days of one core)"
            )

    def part_recordings(self, part: Part) -> int:
        return part.recordings if part.recordings is not None else self.recordings

    def part_trials(self, part: Part) -> int:
        return part.trials if part.trials is not None else self.trials

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "parts"}
        d["parts"] = [p.to_dict() for p in self.parts]
        return d

    @classmethod
    def from_dict(cls, d: dict, where: str = "specification") -> StudySpec:
        """Build from the TOML layout of the module docstring; unknown keys are errors."""
        if not isinstance(d, dict):
            raise InvalidInput(f"{where}: expected a table, got {type(d).__name__}")
        d = dict(d)
        raw_parts = d.pop("part", d.pop("parts", None))
        top = set(cls.__dataclass_fields__) - {"parts"}
        extra = sorted(set(d) - top)
        if extra:
            raise InvalidInput(f"{where}: unknown keys {extra}; valid keys: {sorted(top)} and [[part]]")
        if not isinstance(raw_parts, list) or not raw_parts:
            raise InvalidInput(f"{where}: needs at least one [[part]] table")
        parts = []
        part_keys = set(Part.__dataclass_fields__) - {"runs"}
        for i, p in enumerate(raw_parts):
            if not isinstance(p, dict):
                raise InvalidInput(f"{where}: part {i} is a {type(p).__name__}, expected a table")
            p = dict(p)
            runs = p.pop("run", p.pop("runs", None))
            extra = sorted(set(p) - part_keys)
            if extra:
                raise InvalidInput(
                    f"{where}: part {p.get('name', i)!r} has unknown keys {extra}; valid: "
                    f"{sorted(part_keys)} and [[part.run]]"
                )
            if "name" not in p:
                raise InvalidInput(f"{where}: part {i} needs a name")
            if runs is not None:
                if not isinstance(runs, list):
                    raise InvalidInput(f"{where}: part {p['name']!r}: run must be a list of tables")
                rv = []
                run_keys = set(RunVariant.__dataclass_fields__)
                for r in runs:
                    if not isinstance(r, dict) or set(r) - run_keys:
                        raise InvalidInput(
                            f"{where}: part {p['name']!r}: run {r!r} must be a table with keys "
                            f"among {sorted(run_keys)}"
                        )
                    rv.append(RunVariant(**r))
                p["runs"] = tuple(rv)
            try:
                parts.append(Part(**p))
            except TypeError as exc:
                raise InvalidInput(f"{where}: part {p.get('name')!r}: {exc}") from exc
        try:
            return cls(parts=tuple(parts), **d)
        except TypeError as exc:
            raise InvalidInput(f"{where}: {exc}") from exc


_OFF = RunVariant(feedback=False)
_ON = RunVariant(feedback=True)

PAPER = StudySpec(
    name="paper",
    parts=(
        # The main table: A learned, 4 and B not; MLP and LSTM; without / with feedback.
        Part("main"),
        # Preliminary: which upper-layer content, on the learned 'A', both networks.
        Part("preliminary", contents=("theta", "theta,dtheta", "theta,dtheta,tau"), seeds=(0,),
             characters=("A",)),
        # Ablations (MLP, seed 0). The readings, and the held-trained network run on a
        # sliding horizon (a lead it was not trained for) ...
        Part(
            "ablation",
            networks=("mlp",),
            seeds=(0,),
            runs=(
                _OFF,
                _ON,
                RunVariant(reading="literal"),
                RunVariant(reading="two_pass"),
                RunVariant(feedback=False, timing="sliding"),
                RunVariant(timing="sliding"),
            ),
        ),
        # ... and networks trained on the sliding and on the next-step timing, run on their
        # own timing and on the paper's held one (what the mismatch costs).
        Part(
            "ablation_timing",
            networks=("mlp",),
            train_timings=("sliding", "next-step"),
            seeds=(0,),
            runs=(_OFF, _ON, RunVariant(feedback=False, timing="paper"), RunVariant(timing="paper")),
        ),
    ),
)
"""The paper's study on its own timing (H = R = 10 network steps), issue-by-issue as the
README's tables show it."""

SMOKE = StudySpec(
    name="smoke",
    n_demos=3,
    n_val=1,
    recordings=1,
    trials=2,
    epochs=3,
    parts=(
        Part("main", seeds=(0,), characters=("A", "4")),
        Part("preliminary", networks=("mlp",), contents=("theta",), seeds=(0,), characters=("A",)),
    ),
)
"""Every stage, tiny: a test runs it (and runs it on Ray)."""

PRESETS: dict[str, StudySpec] = {"paper": PAPER, "smoke": SMOKE}


def load_spec(preset: str | None = None, path: str | Path | None = None) -> StudySpec:
    """A spec by preset name or from a TOML file (exactly one of the two)."""
    if (preset is None) == (path is None):
        raise InvalidInput("give exactly one of a preset name or a specification file")
    if preset is not None:
        check_choice("preset", preset, PRESETS)
        return PRESETS[preset]
    p = Path(path)
    if not p.is_file():
        raise InvalidInput(f"study specification {p} is not a file")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InvalidInput(f"study specification {p} is not valid TOML: {exc}") from exc
    return StudySpec.from_dict(data, where=str(p))


def with_name(spec: StudySpec, name: str) -> StudySpec:
    return replace(spec, name=name)
