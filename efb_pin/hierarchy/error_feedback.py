"""The error feedback: the paper's correction of the lower layer's upper-layer input.

At network step k (20 ms steps) the lower layer receives, instead of f_upper(k+10),

    f_upper = f_upper(k+10) + g · (f_upper(k+1) − f̂(k+1))            (paper, eq. 1, g = 1)

f_upper(k+10) is the upper layer's held target (:class:`~efb_pin.hierarchy.upper_layer.
ReplayedUpperLayer`), f_upper(k+1) its state one network step ahead, and f̂(k+1) the lower
layer's predicted follower state. Which prediction f̂(k+1) is, the paper does not say: at the
moment the input for step k is formed, the only prediction FOR time k+1 is the one this very
call will make. Three readings are offered (:data:`~efb_pin.run_settings.READINGS`) and recorded
with every result:

* ``"previous"`` (default): the error of the previous call's prediction, for the same instant
  as the upper state it is compared with: f_upper(k) − f̂(k), f̂(k) made at step k−1. One
  network call per step; time-consistent; one step (20 ms) of delay in the loop.
* ``"literal"``: the paper's indices with the only prediction available before the call:
  f_upper(k+1) − f̂(k). NOTE: the two terms are a full network step (20 ms) apart.
* ``"two_pass"``: a first, uncorrected call predicts f̂(k+1); the error f_upper(k+1) − f̂(k+1)
  (the paper's indices exactly, same instant) corrects the input of a second call whose
  output is used. Two calls per step; an LSTM's state is advanced by the second only.

The law on the error — the paper's proportional one with g = 1, or PI / PID — is a
:class:`~efb_pin.run_settings.FeedbackLaw`. The correction acts on the channels the lower
layer was trained with (its upper content). The
network is trained without feedback (the paper: "the learning process does not include an
error feedback mechanism").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._checks import check_instance
from ..errors import InvalidInput, check_choice
from ..run_settings import READINGS, FeedbackLaw
from .upper_layer import ReplayedUpperLayer

__all__ = ["ErrorFeedback", "FeedbackStep", "correction_spectrum"]

@dataclass
class FeedbackStep:
    """What the error feedback did at one network step (all physical units, (n_upper,)).

    Attributes:
        target: f_upper(k+10), the held upper target.
        reference: the upper state the error was taken against.
        prediction: the prediction compared with it (``reference`` itself before any
            prediction exists: no error at the first step).
        correction: ``f_in − target`` = g · (reference − prediction).
        f_in: what the lower layer received.
    """

    target: np.ndarray
    reference: np.ndarray
    prediction: np.ndarray
    correction: np.ndarray
    f_in: np.ndarray


class ErrorFeedback:
    """Forms the lower layer's upper-layer input at each network step.

    Args:
        upper: the replayed upper layer (its channels are those of the lower layer).
        reading: one of :data:`~efb_pin.run_settings.READINGS`.
        law: the :class:`~efb_pin.run_settings.FeedbackLaw` on the error (default: the
            paper's, P with gain g = kp = 1). A law of zero gains, or ``enabled=False``,
            gives the conventional hierarchical model (the input is f_upper(k+10) alone).
        enabled: apply the correction.
        scale: (n_upper,) training standard deviations of the channels (the PI/PID
            anti-windup clamp is in these units); needed for the "pi" and "pid" laws.

    Use: ``f_in = fb.lower_input(j, f_j, lower).f_in``, call the lower layer with it, then
    ``fb.observe(f_hat)`` with the follower state it predicted for step j+1.
    """

    def __init__(
        self,
        upper: ReplayedUpperLayer,
        reading: str = "previous",
        law: FeedbackLaw = FeedbackLaw(),  # noqa: B008 - frozen, never mutated
        enabled: bool = True,
        scale: np.ndarray | None = None,
    ):
        check_choice("reading", reading, READINGS)
        check_instance(law, "law", FeedbackLaw, hint="; e.g. FeedbackLaw('p', kp=1.0)")
        self.upper = upper
        self.reading = reading
        self.law = law
        self.enabled = bool(enabled)
        self._channels = list(upper.channels)
        if self.law.law != "p":
            sc = None if scale is None else np.asarray(scale, dtype=np.float64)
            if sc is None or sc.shape != (len(self._channels),) or not np.all(np.isfinite(sc) & (sc > 0)):
                raise InvalidInput(
                    f"law {self.law.law!r} needs scale: {len(self._channels)} positive training stds"
                )
            self._i_max = self.law.windup * sc / self.law.ki if self.law.ki else None
        self._prediction: np.ndarray | None = None  # f̂ for the coming step, upper channels
        self.reset()

    def reset(self) -> None:
        """Forget the last prediction and the law's memory (start of a run)."""
        self._prediction = None
        self._integral = 0.0
        self._derivative = 0.0
        self._last_error: np.ndarray | None = None

    @property
    def active(self) -> bool:
        return self.enabled and not self.law.zero

    def _correct(self, error: np.ndarray) -> np.ndarray:
        law = self.law
        if law.law == "p":
            return law.kp * error  # the paper's law (kept as the one expression: golden runs)
        c = law.kp * error
        if law.ki:
            self._integral = np.clip(self._integral + law.ts * error, -self._i_max, self._i_max)
            c = c + law.ki * self._integral
        if law.law == "pid":
            if self._last_error is not None:
                a = np.exp(-law.ts * law.d_cutoff)
                self._derivative = a * self._derivative + (1 - a) * (error - self._last_error) / law.ts
            self._last_error = error
            c = c + law.kd * self._derivative
        return c

    def lower_input(self, j: int, f_j: np.ndarray, lower) -> FeedbackStep:
        """The upper-layer input for network step ``j`` given the current follower state
        ``f_j`` (18,). ``lower`` (a :class:`~efb_pin.learning.lower_layer.LowerLayer`) is
        called only by the ``"two_pass"`` reading, with its recurrent state restored after."""
        target = self.upper.target(j)
        if not self.active:
            zero = np.zeros_like(target)
            return FeedbackStep(target, target, target, zero, target)
        if self.reading == "two_pass":
            state = lower.get_state()
            f_first, _ = lower.step(f_j, target)
            lower.set_state(state)
            reference = self.upper.state(j + 1)
            prediction = f_first[self._channels]
        else:
            reference = self.upper.state(j if self.reading == "previous" else j + 1)
            prediction = reference if self._prediction is None else self._prediction
        correction = self._correct(reference - prediction)
        return FeedbackStep(target, reference, prediction, correction, target + correction)

    def observe(self, f_hat: np.ndarray) -> None:
        """Keep the lower layer's prediction f̂(j+1) (18,) for the next step's error."""
        self._prediction = np.asarray(f_hat, dtype=np.float64)[self._channels].copy()


def correction_spectrum(correction: np.ndarray, scale: np.ndarray, dt: float = 0.02) -> dict:
    """How the correction moves over a run: its power spectrum and its share near Nyquist.

    For an identity-like predictor the "previous" reading at gain 1 puts a pole of the loop
    at −1, an alternation at the network's Nyquist frequency (25 Hz at 20 ms): this measures
    whether that shows.

    Args:
        correction: (n_steps, C) the correction f_in − f_upper(k+10) per network step.
        scale: (C,) per-channel scale (the training stds) making channels comparable.
        dt: network period [s].

    Returns:
        ``{"share_above_20hz", "lag1_autocorr", "rms", "freq_hz", "power"}``: the fraction of
        the (mean-removed) power above 20 Hz, the lag-1 autocorrelation of the scaled
        correction pooled over channels, its rms, and the pooled one-sided spectrum.
        ``share_above_20hz`` and ``lag1_autocorr`` are None for fewer than 4 steps or a
        correction identically zero (no feedback).
    """
    c = np.asarray(correction, dtype=np.float64)
    s = np.asarray(scale, dtype=np.float64)
    if c.ndim != 2 or s.shape != (c.shape[1],):
        raise InvalidInput(f"correction (n, C) and scale (C,) needed, got {c.shape} and {s.shape}")
    if not (np.all(np.isfinite(s)) and np.all(s > 0)):
        raise InvalidInput(f"scale must be finite and positive, got {s.tolist()}")
    if not np.all(np.isfinite(c)):
        raise InvalidInput("correction contains non-finite values")
    z = c / s
    rms = float(np.sqrt(np.mean(z**2))) if z.size else 0.0
    if len(z) < 4 or rms == 0.0:
        return {"share_above_20hz": None, "lag1_autocorr": None, "rms": rms, "freq_hz": [],
                "power": []}
    z = z - z.mean(axis=0)
    power = (np.abs(np.fft.rfft(z, axis=0)) ** 2).sum(axis=1)
    freq = np.fft.rfftfreq(len(z), dt)
    total = float(power[1:].sum())
    share = float(power[freq > 20.0].sum() / total) if total > 0 else 0.0
    num = float(np.sum(z[1:] * z[:-1]))
    den = float(np.sum(z * z))
    return {
        "share_above_20hz": share,
        "lag1_autocorr": num / den if den > 0 else 0.0,
        "rms": rms,
        "freq_hz": freq.tolist(),
        "power": power.tolist(),
    }
