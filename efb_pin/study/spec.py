"""A study as data: what to collect, train and run, from a TOML file or a named preset.

A :class:`StudySpec` holds the shared data settings (the training character, how many
demonstrations, the collection seed, recordings per character) and a list of
:class:`Part`\\ s. Each part is a full product: networks × upper contents × training timings ×
teaching sets × training seeds (the trainings), × characters × recordings × run variants (the cells), each
run ``trials`` times. A part with ``uppers = ["replayed", "planned"]`` adds, per character, one
cell set on the upper layer planned from its glyph (one planned layer, whatever
``recordings`` says). Parts share whatever tasks they have in common (a training used by the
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
    precision = "float32"   # or "bfloat16" (CPUs with AVX-512 BF16 or AMX; see PRECISIONS)
    robot = "<rig>"         # the arm and its rig (efb_pin.dynamics.model.RIGS; default: the
                            # default rig, which the spec then does not name)

    [[part]]
    name = "main"
    networks = ["mlp", "lstm"]
    contents = ["theta,dtheta,tau"]
    train_timings = ["paper"]
    seeds = [0, 1, 2]
    characters = ["A", "4", "B"]
    train_sets = [["A"], ["A", "O", "L"]]  # optional teaching sets (default: [[train_char]]);
                            # n_demos of each character, the last n_val of each validate;
                            # a set of its own size is a table, e.g. the same-size control
                            # {characters = ["A"], n_demos = 21, n_val = 6}
    uppers = ["replayed", "planned"]  # optional upper-layer sources (default: ["replayed"]):
                            # "replayed", the recordings 100, 101, ... of each character;
                            # "planned", ONE upper layer planned from its glyph
                            # (hierarchy.planned_upper: no recording variation, so
                            # `recordings` does not apply to it: its cells pair over seeds)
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
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

from ..operator.characters import SUPPORTED_CHARACTERS
from .._checks import (
    MAX_EPOCHS,
    MAX_RECORDINGS,
    MAX_STUDY_TRAININGS,
    MAX_STUDY_TRIALS,
    MAX_THREADS,
    MAX_TRIALS,
    check_int,
    check_number,
    check_seed,
)
from ..dynamics.model import DEFAULT_RIG, get_rig
from ..errors import InvalidInput, check_choice
from ..learning.dataset import UPPER_CONTENTS
from ..learning.models import MODEL_KINDS
from ..run_settings import READINGS, TIMINGS, FeedbackLaw, RunSettings, get_timing

__all__ = ["FAULT_DEFAULTS", "PRESETS", "UPPER_SOURCES", "Part", "RunVariant", "StudySpec",
           "TeachingSet", "fault_labels", "load_spec", "run_label"]

#: The trainings' precisions (those of :func:`~efb_pin.learning.train_lower_layer`):
#: ``"bfloat16"`` runs the forward pass under CPU autocast, on CPUs that multiply it
#: (AVX-512 BF16 or AMX; elsewhere a local study refuses before any work, and on Ray the
#: first training says so); the layers it trains have their own store keys.
PRECISIONS = ("float32", "bfloat16")

#: Where a cell's upper layer comes from: ``"replayed"``, a bilateral recording of the
#: character (the paper's; indices 100, 101, ...), or ``"planned"``, the one upper layer
#: planned from the character's glyph
#: (:func:`~efb_pin.hierarchy.planned_upper.planned_demonstration`).
UPPER_SOURCES = ("replayed", "planned")


#: The most demonstrations of a character a study collects to teach it: the upper-layer
#: recordings are the same collection's indices 100, 101, ... (``study.store.UPPER_INDEX``),
#: so more would teach the network the very recordings it is then evaluated on.
MAX_STUDY_DEMOS = 100


def _list(name: str, v, choices=None, kind=str) -> tuple:
    if not isinstance(v, (list, tuple)) or not v:
        raise InvalidInput(f"{name}={v!r} must be a non-empty list")
    out = []
    for i, x in enumerate(v):
        if kind is int:  # the training seeds: the range of `efb-pin train --seed` (torch's)
            out.append(check_seed(x, f"{name}[{i}]", minimum=-(2**63)))
        else:
            if not isinstance(x, str):
                raise InvalidInput(f"{name} holds {x!r}; expected strings")
            if choices is not None:
                check_choice(name, x, choices)
            out.append(x)
    if len(set(out)) != len(out):
        raise InvalidInput(f"{name}={list(v)!r} lists a value twice")
    return tuple(out)


_RUN = RunSettings()  # the defaults a run variant starts from


@dataclass(frozen=True)
class RunVariant:
    """One way of running a trained lower layer (a column of a table): the run settings a
    study varies, spelled as :class:`~efb_pin.run_settings.RunSettings` spells them, with
    their defaults.

    Attributes:
        feedback: apply the error feedback. Without it the reading and the law are set to
            their defaults (:class:`~efb_pin.run_settings.RunSettings` does the same), so
            variants without feedback that differ only there are one variant, run once.
        reading: the reading of f̂(k+1) (:data:`~efb_pin.run_settings.READINGS`).
        law: the :class:`~efb_pin.run_settings.FeedbackLaw` (the paper's P law with gain g =
            ``law.kp`` = 1 by default; PI and PID).
        timing: ``"train"`` (the network's own training timing) or a name of
            :data:`~efb_pin.run_settings.TIMINGS` (the upper layer's timing at run time).
        noise_scale: encoder noise × this (1: the run settings' ``angle_noise``).
        push_force, push_duration: a push at the pen tip [N] for [s], mid-stroke.
        board_offset: the board moved along its normal [m] (+ toward the pen).
        torque_scale: the servos' torque limits × this.

    In a TOML file (and :meth:`to_dict`, whose dict keys the stored evaluations) the law is
    written flat: ``gain`` (its kp), and ``law``, ``ki``, ``kd`` for a PI/PID law.
    """

    feedback: bool = _RUN.feedback
    reading: str = _RUN.reading
    law: FeedbackLaw = _RUN.law
    timing: str = "train"
    noise_scale: float = 1.0
    push_force: float = _RUN.push_force
    push_duration: float = _RUN.push_duration
    board_offset: float = _RUN.board_offset
    torque_scale: float = _RUN.torque_scale

    def __post_init__(self):
        check_choice("run.timing", self.timing, ("train", *TIMINGS))
        object.__setattr__(self, "noise_scale",
                           check_number(self.noise_scale, "run.noise_scale", minimum=0))
        s = self.settings()  # checks the rest as the run settings do ...
        for name in ("feedback", "reading", "law", *FAULT_DEFAULTS.keys() - {"noise_scale"}):
            object.__setattr__(self, name, getattr(s, name))  # ... and takes their normal form

    def settings(self) -> RunSettings:
        """The :class:`~efb_pin.run_settings.RunSettings` of this variant."""
        kw = {}
        if self.timing != "train":
            t = get_timing(self.timing)
            kw = {"horizon": t.horizon, "refresh": t.refresh}
        return RunSettings(feedback=self.feedback, reading=self.reading, law=self.law,
                           angle_noise=_RUN.angle_noise * self.noise_scale,
                           push_force=self.push_force, push_duration=self.push_duration,
                           board_offset=self.board_offset, torque_scale=self.torque_scale, **kw)

    @property
    def label(self) -> str:
        """Short label: ``w/o`` or ``w/ previous g=1`` (plus the law and the timing when they
        are not the paper's / the network's)."""
        return run_label(self.to_dict())

    def to_dict(self) -> dict:
        """The TOML layout: ``feedback``, ``reading``, ``gain``, ``timing``; the law's name and
        ki, kd only when it is not the paper's P, and the faults only where they are not the
        defaults, so that every variant keeps the keys (and stored evaluations) it had before
        PI/PID and the faults existed."""
        law = self.law
        d = {"feedback": self.feedback, "reading": self.reading, "gain": law.kp,
             "timing": self.timing}
        if law.law != "p":
            d.update(law=law.law, ki=law.ki, kd=law.kd)
        d.update(law.extras())
        d.update({k: getattr(self, k) for k, default in FAULT_DEFAULTS.items()
                  if getattr(self, k) != default})
        return d

    @classmethod
    def from_dict(cls, d: dict, where: str = "run") -> RunVariant:
        """Inverse of :meth:`to_dict` (a ``[[part.run]]`` table; every key optional)."""
        known = [f.name for f in fields(cls) if f.name != "law"] + list(_LAW_KEYS)
        if not isinstance(d, dict) or set(d) - set(known):
            raise InvalidInput(f"{where} {d!r} must be a table with keys among {sorted(known)}")
        d = dict(d)
        if "gain" in d:
            check_number(d["gain"], "run.gain")
        if "reading" in d:
            check_choice("run.reading", d["reading"], READINGS)
        law = {name: d.pop(key) for key, name in _LAW_KEYS.items() if key in d}
        return cls(law=FeedbackLaw(**law), **d)


#: The faults of a run variant and their defaults (a variant's dict names a fault only where
#: it differs from its default).
FAULT_DEFAULTS: dict[str, float] = {
    f.name: f.default for f in fields(RunVariant)
    if f.name in ("noise_scale", "push_force", "push_duration", "board_offset", "torque_scale")
}

#: A variant's dict keys of its law -> the FeedbackLaw attributes.
_LAW_KEYS = {"gain": "kp", "law": "law", "ki": "ki", "kd": "kd",
             **{name: name for name in ("windup", "d_cutoff", "ts")}}


def fault_labels(run: dict) -> list[str]:
    """Short labels of a run's faults (for tables), e.g. ``push 5 N/100 ms``, ``noise ×10``,
    from a variant's dict (:meth:`RunVariant.to_dict`)."""
    f = {**FAULT_DEFAULTS, **{k: run[k] for k in FAULT_DEFAULTS if k in run}}
    out = []
    if f["push_force"] != FAULT_DEFAULTS["push_force"]:
        out.append(f"push {f['push_force']:g} N/{1000 * f['push_duration']:g} ms")
    if f["noise_scale"] != FAULT_DEFAULTS["noise_scale"]:
        out.append(f"noise ×{f['noise_scale']:g}")
    if f["board_offset"] != FAULT_DEFAULTS["board_offset"]:
        out.append(f"board {1000 * f['board_offset']:+g} mm")
    if f["torque_scale"] != FAULT_DEFAULTS["torque_scale"]:
        out.append(f"torque ×{f['torque_scale']:g}")
    return out


def run_label(run: dict, timing_prefix: str = "") -> str:
    """The label of a variant's dict: ``w/o`` or ``w/ previous g=1``, then the law when it
    is not the paper's P, the faults, and ``[<timing_prefix><timing>]`` when the timing is
    not the network's own."""
    s = "w/o" if not run["feedback"] else f"w/ {run['reading']} g={run['gain']:g}"
    if run["feedback"] and run.get("law", "p") != "p":
        s += f" {run['law'].upper()} ki={run['ki']:g}" + (
            f" kd={run['kd']:g}" if run["law"] == "pid" else "")
    s += "".join(f" {lab}" for lab in fault_labels(run))
    timing = run.get("timing", "train")
    return s if timing == "train" else f"{s} [{timing_prefix}{timing}]"


@dataclass(frozen=True)
class TeachingSet:
    """The characters one lower layer is taught, and how many demonstrations of each.

    ``n_demos`` / ``n_val`` of None are the study's (:class:`StudySpec`); a set with its own
    counts is e.g. the wider set's same-size control: 21 demonstrations of 'A' (15 train,
    6 validate) against 7 of each of A, O, L (5 + 2 each, 15 + 6 in all). In a spec file a
    set is a list of characters, or a table ``{characters = [...], n_demos = .., n_val = ..}``.
    """

    characters: tuple[str, ...]
    n_demos: int | None = None
    n_val: int | None = None

    def __post_init__(self):
        if self.n_demos is not None:
            check_int(self.n_demos, "teaching set n_demos", 2, MAX_STUDY_DEMOS)
        if self.n_val is not None:
            check_int(self.n_val, "teaching set n_val", 1)

    @property
    def sized(self) -> bool:
        """Whether the set has counts of its own."""
        return self.n_demos is not None or self.n_val is not None

    def to_spec(self):
        """As a spec file writes it: a list, or a table when it has counts of its own."""
        if not self.sized:
            return list(self.characters)
        d = {"characters": list(self.characters)}
        d.update({k: getattr(self, k) for k in ("n_demos", "n_val") if getattr(self, k) is not None})
        return d

    @classmethod
    def parse(cls, value, where: str) -> TeachingSet:
        """A list of characters, a table (see the class docstring) or a TeachingSet."""
        if isinstance(value, TeachingSet):
            value = value.to_spec()
        chars = sorted(SUPPORTED_CHARACTERS)
        if isinstance(value, dict):
            extra = sorted(set(value) - {"characters", "n_demos", "n_val"})
            if extra or "characters" not in value:
                raise InvalidInput(f"{where}={value!r}: a teaching-set table has the keys "
                                   "characters (required), n_demos and n_val"
                                   + (f"; unknown: {extra}" if extra else ""))
            return cls(_list(f"{where}.characters", value["characters"], chars),
                       value.get("n_demos"), value.get("n_val"))
        return cls(_list(where, value, chars))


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
    train_sets: tuple[TeachingSet, ...] | None = None  # None: the study's train_char only
    uppers: tuple[str, ...] = ("replayed",)  # UPPER_SOURCES; "planned" adds one per character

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
        # variants that are the same run (e.g. two without feedback that differ only in the
        # gain they do not use) are one variant: run once, one row; the first is kept
        object.__setattr__(self, "runs", tuple(dict.fromkeys(runs)))
        if self.recordings is not None:
            check_int(self.recordings, f"part {self.name!r} recordings", 1, MAX_RECORDINGS)
        if self.trials is not None:
            check_int(self.trials, f"part {self.name!r} trials", 1, MAX_TRIALS)
        if self.train_sets is not None:
            if not isinstance(self.train_sets, (list, tuple)) or not self.train_sets:
                raise InvalidInput(f"part {self.name!r}: train_sets={self.train_sets!r} must be a "
                                   "non-empty list of lists of characters, e.g. [[\"A\"], [\"A\", \"O\"]]")
            sets = tuple(TeachingSet.parse(s, f"part {self.name!r} train_sets[{i}]")
                         for i, s in enumerate(self.train_sets))
            if len(set(sets)) != len(sets):
                raise InvalidInput(f"part {self.name!r}: train_sets lists a teaching set twice")
            object.__setattr__(self, "train_sets", sets)
        object.__setattr__(self, "uppers", _list(f"part {self.name!r} uppers", self.uppers,
                                                 UPPER_SOURCES))

    def upper_references(self, recordings: int) -> int:
        """Upper layers per character: ``recordings`` replayed ones (when the part replays)
        and one planned one (when it plans)."""
        return (recordings if "replayed" in self.uppers else 0) + ("planned" in self.uppers)

    def teaching_sets(self, default: str) -> tuple[TeachingSet, ...]:
        """The part's teaching sets: ``train_sets``, or the study's one ``train_char``."""
        return self.train_sets if self.train_sets is not None else (TeachingSet((default,)),)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["runs"] = [r.to_dict() for r in self.runs]
        for k in ("networks", "contents", "train_timings", "seeds", "characters"):
            d[k] = list(d[k])
        if self.train_sets is None:  # the older parts' spec files stay as they were
            d.pop("train_sets")
        else:
            d["train_sets"] = [s.to_spec() for s in self.train_sets]
        if self.uppers == ("replayed",):  # likewise without the planned upper layer
            d.pop("uppers")
        else:
            d["uppers"] = list(self.uppers)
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
    robot: str = DEFAULT_RIG

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise InvalidInput(f"study name={self.name!r} must be a non-empty string")
        check_choice("train_char", self.train_char, sorted(SUPPORTED_CHARACTERS))
        check_int(self.n_demos, "n_demos", 2, MAX_STUDY_DEMOS)  # beyond: the recordings (see above)
        check_int(self.n_val, "n_val", 1)
        if self.n_val >= self.n_demos:
            raise InvalidInput(
                f"n_val={self.n_val} must be smaller than n_demos={self.n_demos} (the rest train)"
            )
        check_int(self.collection_seed, "collection_seed")
        # the bounds of efb_pin._checks, each justified there (time, memory)
        check_int(self.recordings, "recordings", 1, MAX_RECORDINGS)
        check_int(self.trials, "trials", 1, MAX_TRIALS)
        check_int(self.epochs, "epochs", 1, MAX_EPOCHS)
        check_int(self.train_threads, "train_threads", 1, MAX_THREADS)
        check_choice("precision", self.precision, PRECISIONS)
        get_rig(self.robot)  # a known rig, else InvalidInput naming the rigs there are
        parts = tuple(self.parts)
        if not parts or not all(isinstance(p, Part) for p in parts):
            raise InvalidInput("a study needs at least one [[part]]")
        names = [p.name for p in parts]
        if len(set(names)) != len(names):
            raise InvalidInput(f"part names {names} must be distinct")
        object.__setattr__(self, "parts", parts)
        for p in parts:
            for i, ts in enumerate(p.teaching_sets(self.train_char)):
                n, v = self.set_counts(ts)
                if v >= n:
                    raise InvalidInput(f"part {p.name!r} train_sets[{i}]: n_val={v} must be "
                                       f"smaller than n_demos={n} (the rest train)")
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
            trials += (n * len(p.characters) * p.upper_references(self.part_recordings(p))
                       * len(p.runs) * self.part_trials(p))
        if trainings > MAX_STUDY_TRAININGS:
            raise InvalidInput(
                f"study {self.name!r} asks for {trainings} trainings (networks x contents x "
                f"timings x teaching sets x seeds, summed over its parts); at most "
                f"{MAX_STUDY_TRAININGS} are accepted (a month of one core at 1000 epochs)"
            )
        if trials > MAX_STUDY_TRIALS:
            raise InvalidInput(
                f"study {self.name!r} asks for {trials} autonomous trials (trainings x characters "
                f"x upper layers x runs x trials, summed over its parts); at most "
                f"{MAX_STUDY_TRIALS} are accepted (12 days of one core)"
            )

    def set_counts(self, teaching_set: TeachingSet) -> tuple[int, int]:
        """``(n_demos, n_val)`` per character of ``teaching_set``: its own, or the study's."""
        ts = teaching_set
        return (ts.n_demos if ts.n_demos is not None else self.n_demos,
                ts.n_val if ts.n_val is not None else self.n_val)

    def part_recordings(self, part: Part) -> int:
        return part.recordings if part.recordings is not None else self.recordings

    def part_trials(self, part: Part) -> int:
        return part.trials if part.trials is not None else self.trials

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "parts"}
        if self.robot == DEFAULT_RIG:  # the default rig's specs read as they always did
            del d["robot"]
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
                p["runs"] = tuple(RunVariant.from_dict(r, f"{where}: part {p['name']!r}: run")
                                  for r in runs)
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
