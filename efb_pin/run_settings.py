"""How an autonomous run is made, as frozen data: the one spelling of every run setting.

The hierarchical runtime (:mod:`efb_pin.hierarchy`), the study's run variants
(:class:`~efb_pin.study.spec.RunVariant`) and the command line all read their settings from
here, so that a reading, a law or a timing is named and defaulted in one place:

* :data:`READINGS` — which prediction f̂(k+1) the paper's error feedback compares with the
  upper layer (the three readings are explained with the computation itself, in
  :mod:`efb_pin.hierarchy.error_feedback`);
* :data:`LAWS` and :class:`FeedbackLaw` — the law turning that error into the correction
  (the paper's proportional one, PI, PID) and its gains;
* :class:`UpperTiming`, :data:`TIMINGS`, :func:`get_timing`, :func:`held_target_indices` —
  when the upper layer's target is taken (the horizon H and refresh R, in network steps;
  explained in :mod:`efb_pin.hierarchy.upper_layer`);
* :data:`COMMAND_MODES` — how the follower's command moves between network steps;
* :class:`RunSettings` — all of these for one run, with the run's noise and faults.

Everything here is data and its checks (numpy and the package's checks only): the runtime
that uses it sits above, and a setting can be read, compared and stored without loading
the simulator.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

from ._checks import MAX_TIMING_STEPS, check_number, short_repr
from .errors import InvalidInput, check_choice

__all__ = [
    "COMMAND_MODES",
    "LAWS",
    "READINGS",
    "TIMINGS",
    "FeedbackLaw",
    "RunSettings",
    "UpperTiming",
    "get_timing",
    "held_target_indices",
]

# ----------------------------------------------------------------------------- error feedback

READINGS = ("previous", "literal", "two_pass")
"""Readings of the prediction f̂(k+1) in the paper's formula (see
:mod:`efb_pin.hierarchy.error_feedback`); the first is the default."""

LAWS = ("p", "pi", "pid")
"""Feedback laws on the error e_k: the paper's proportional one, and PI / PID."""


@dataclass(frozen=True)
class FeedbackLaw:
    """The control law turning the error e_k = f_upper − f̂ (per channel) into the correction.

    Discrete, on network steps of ``ts`` seconds (0.02 s)::

        P:    c_k = kp·e_k                                    (the paper: kp = 1)
        PI:   I_k = clamp(I_{k-1} + ts·e_k, ±windup·σ/ki),    c_k = kp·e_k + ki·I_k
        PID:  D_k = a·D_{k-1} + (1 − a)·(e_k − e_{k-1})/ts,   a = exp(−ts·d_cutoff)
              c_k = kp·e_k + ki·I_k + kd·D_k

    The integral is clamped (anti-windup) so that ki·I never exceeds ``windup`` training
    standard deviations σ of its channel; the derivative is low-passed at ``d_cutoff`` and
    starts at zero (no kick at the first step).

    Attributes:
        law: one of :data:`LAWS`.  kp [-], ki [1/s], kd [s]: the gains (kp is the paper's
            gain g).
        windup: integral clamp in training standard deviations.
        d_cutoff: derivative low-pass [rad/s].  ts: network period [s].
    """

    law: str = "p"
    kp: float = 1.0
    ki: float = 0.0
    kd: float = 0.0
    windup: float = 1.0
    d_cutoff: float = 50.0
    ts: float = 0.02

    def __post_init__(self):
        check_choice("feedback law", self.law, LAWS)
        for name in ("kp", "ki", "kd"):
            object.__setattr__(self, name, check_number(getattr(self, name), f"feedback {name}"))
        for name in ("windup", "d_cutoff", "ts"):
            object.__setattr__(self, name, check_number(getattr(self, name), f"feedback {name}",
                                                        positive=True))
        if self.law == "p" and (self.ki or self.kd):
            raise InvalidInput(f"law 'p' takes no ki/kd (got ki={self.ki}, kd={self.kd}); use 'pi' or 'pid'")
        if self.law == "pi" and self.kd:
            raise InvalidInput(f"law 'pi' takes no kd (got kd={self.kd}); use 'pid'")

    @property
    def zero(self) -> bool:
        """True when the law never corrects (all gains zero)."""
        return self.kp == 0.0 and self.ki == 0.0 and self.kd == 0.0

    def extras(self) -> dict:
        """``windup``, ``d_cutoff`` and ``ts`` where they are not the defaults (what the stored
        dicts of the runs and variants add to the law's name and gains, so that the dicts of
        every run made before these could be set stay as they were)."""
        return {name: getattr(self, name) for name in _LAW_EXTRAS
                if getattr(self, name) != _LAW_DEFAULTS[name]}


_LAW_DEFAULTS = {f.name: f.default for f in fields(FeedbackLaw)}
_LAW_EXTRAS = ("windup", "d_cutoff", "ts")


# ----------------------------------------------------------------------------- upper timing


@dataclass(frozen=True)
class UpperTiming:
    """When the upper layer's target is taken, in network steps (20 ms each).

    Attributes:
        horizon: H, how far ahead the target lies [network steps] (paper: 10 = 200 ms).
        refresh: R, how often the target is renewed [network steps] (paper: 10 = 200 ms;
            1 = a sliding horizon).
    """

    horizon: int = 10
    refresh: int = 10

    def __post_init__(self) -> None:
        for name in ("horizon", "refresh"):
            v = getattr(self, name)
            # at most MAX_TIMING_STEPS: 200 s, ten times the longest recording
            if (isinstance(v, bool) or not isinstance(v, (int, np.integer))
                    or not 1 <= v <= MAX_TIMING_STEPS):
                raise InvalidInput(f"UpperTiming.{name}={short_repr(v)} must be an int from 1 to "
                                   f"{MAX_TIMING_STEPS} (network steps)")
            object.__setattr__(self, name, int(v))

    @property
    def name(self) -> str:
        """``"paper"`` (H = R = 10), ``"sliding"`` (H = 10, R = 1), ``"next-step"``
        (H = R = 1), otherwise ``"H{h}R{r}"``."""
        for name, t in TIMINGS.items():
            if (t.horizon, t.refresh) == (self.horizon, self.refresh):
                return name
        return f"H{self.horizon}R{self.refresh}"

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> UpperTiming:
        if not isinstance(d, dict) or set(d) != {"horizon", "refresh"}:
            raise InvalidInput(f"an UpperTiming needs exactly the keys horizon, refresh; got {d!r}")
        return cls(**d)


TIMINGS: dict[str, UpperTiming] = {
    "paper": UpperTiming(10, 10),
    "sliding": UpperTiming(10, 1),
    "next-step": UpperTiming(1, 1),
}
"""Named timings: the paper's, its sliding variant, and the next-step ablation."""


def get_timing(name_or_timing: str | UpperTiming) -> UpperTiming:
    """An :class:`UpperTiming` from a name of :data:`TIMINGS` (or passed through)."""
    if isinstance(name_or_timing, UpperTiming):
        return name_or_timing
    check_choice("timing", name_or_timing, TIMINGS)
    return TIMINGS[name_or_timing]


def held_target_indices(n_steps: int, timing: UpperTiming, last: int) -> np.ndarray:
    """Indices ``min(R·⌊j/R⌋ + H, last)`` of the upper layer's target for j = 0..n_steps-1.

    Returns an int64 array (n_steps,). ``last`` is the last valid network-step index.
    """
    j = np.arange(int(n_steps), dtype=np.int64)
    return np.minimum(timing.refresh * (j // timing.refresh) + timing.horizon, int(last))


# ----------------------------------------------------------------------------- the run

COMMAND_MODES = ("interpolate", "hold")
"""How the follower's command moves between network steps (see :class:`RunSettings`)."""

#: The keys of the feedback in :meth:`RunSettings.to_dict` (the names the stored results
#: have used since before the settings held a FeedbackLaw): field or law attribute -> key.
_STORED = {"reading": "feedback_mode", "kp": "feedback_gain", "law": "feedback_law",
           "ki": "feedback_ki", "kd": "feedback_kd",
           **{name: f"feedback_{name}" for name in _LAW_EXTRAS}}


@dataclass(frozen=True)
class RunSettings:
    """How an autonomous run is made (recorded with every result).

    Attributes:
        feedback: Apply the error feedback. Without it the reading and the law do nothing,
            and they are set to their defaults at construction, so that two runs without
            feedback compare (and are stored) as the same run whatever gain they were given.
        reading: The reading of f̂(k+1), one of :data:`READINGS`.
        law: The :class:`FeedbackLaw` on the error (default: the paper's, P with gain 1).
        horizon, refresh: The upper layer's timing H, R [network steps]; None (default)
            takes the lower layer's training timing (``Recipe.horizon``/``refresh``).
        command: One of :data:`COMMAND_MODES`: ``"interpolate"`` steers the follower every
            2 ms toward the leader state interpolated between the network's predictions,
            ``"hold"`` applies each prediction at once.
        angle_noise: Encoder noise std added to measured angles [rad].
        init_noise: Std of the initial-pose perturbation of the used joints [rad].
        push_force: Faults: a push at the pen tip [N] in the board plane (0: none) ...
        push_time: ... starting at this time [s] (None: mid-stroke, the middle of the
            recording's longest inked stretch) ...
        push_duration: ... for this long [s] ...
        push_angle: ... along this direction in the board plane [deg] (0 = board x).
        board_offset: The board moved along its normal [m] (+ toward the pen), against the
            recording's board.
        torque_scale: The servos' torque limits scaled by this factor (0.8 = 20 % weaker).

    :meth:`to_dict` writes the reading and the law flat, under the names the stored results
    have always used (``feedback_mode``, ``feedback_gain``, ``feedback_law``,
    ``feedback_ki``, ``feedback_kd``); :meth:`from_dict` reads them back.
    """

    feedback: bool = True
    reading: str = "previous"
    law: FeedbackLaw = FeedbackLaw()
    horizon: int | None = None
    refresh: int | None = None
    command: str = "interpolate"
    angle_noise: float = 2e-4
    init_noise: float = 2e-3
    push_force: float = 0.0
    push_time: float | None = None
    push_duration: float = 0.1
    push_angle: float = 0.0
    board_offset: float = 0.0
    torque_scale: float = 1.0

    def __post_init__(self):
        if not isinstance(self.feedback, bool):  # "no" would be true
            raise InvalidInput(f"RunSettings.feedback={short_repr(self.feedback)} must be True "
                               "or False")
        check_choice("RunSettings.reading", self.reading, READINGS)
        if not isinstance(self.law, FeedbackLaw):
            raise InvalidInput(f"RunSettings.law={short_repr(self.law)} must be a FeedbackLaw, "
                               "e.g. FeedbackLaw('pi', kp=0.5, ki=5.0)")
        if not self.feedback:  # nothing reads them: one run, whatever they were given
            defaults = {f.name: f.default for f in fields(self)}
            object.__setattr__(self, "reading", defaults["reading"])
            object.__setattr__(self, "law", defaults["law"])
        for name, kw in (("push_force", {"minimum": 0}), ("push_duration", {"minimum": 0}),
                         ("push_angle", {}), ("board_offset", {}),
                         ("torque_scale", {"positive": True})):
            object.__setattr__(self, name, check_number(getattr(self, name), name, **kw))
        if self.push_time is not None:
            object.__setattr__(self, "push_time", check_number(self.push_time, "push_time [s]",
                                                                minimum=0))
        check_choice("command", self.command, COMMAND_MODES)
        for name in ("horizon", "refresh"):
            v = getattr(self, name)
            if v is not None:
                UpperTiming(**{name: v})  # validates: an int >= 1
                object.__setattr__(self, name, int(v))
        for name in ("angle_noise", "init_noise"):
            v = check_number(getattr(self, name), f"{name} [rad]", minimum=0)
            object.__setattr__(self, name, v)

    @property
    def active(self) -> bool:
        """Whether the feedback corrects anything (on, and a law with a gain)."""
        return self.feedback and not self.law.zero

    def timing_for(self, lower) -> UpperTiming:
        """The upper-layer timing of a run of ``lower``: these settings', else its training's."""
        recipe = lower.recipe
        h = self.horizon if self.horizon is not None else (recipe.horizon if recipe else 10)
        r = self.refresh if self.refresh is not None else (recipe.refresh if recipe else 10)
        return UpperTiming(h, r)

    def to_dict(self) -> dict:
        """JSON-safe and flat: the feedback under its stored names (see the class docstring),
        then every other field, in the order of the fields."""
        law = self.law
        d = {"feedback": self.feedback, _STORED["reading"]: self.reading}
        for name in ("kp", "law", "ki", "kd"):
            d[_STORED[name]] = getattr(law, name)
        d.update({_STORED[name]: v for name, v in law.extras().items()})
        d.update({f.name: getattr(self, f.name) for f in fields(self)
                  if f.name not in ("feedback", "reading", "law")})
        return d

    @classmethod
    def from_dict(cls, d: dict) -> RunSettings:
        """Inverse of :meth:`to_dict` (a dict stored before some fields existed lacks them:
        they take their defaults); unknown keys raise :class:`InvalidInput`."""
        if not isinstance(d, dict):
            raise InvalidInput(f"a RunSettings is rebuilt from a dict, got {type(d).__name__}")
        own = [f.name for f in fields(cls) if f.name not in ("reading", "law")]
        known = set(own) | set(_STORED.values())
        extra = sorted(set(d) - known)
        if extra:
            raise InvalidInput(f"unknown RunSettings keys {extra}; valid keys: {sorted(known)}")
        law = {name: d[key] for name, key in _STORED.items() if name != "reading" and key in d}
        kw = {k: d[k] for k in own if k in d}
        if _STORED["reading"] in d:
            kw["reading"] = d[_STORED["reading"]]
        return cls(law=FeedbackLaw(**law), **kw)
