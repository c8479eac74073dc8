"""The follower's partner in an autonomous run: the leader state the lower layer predicts.

In bilateral control each arm's controller is steered toward the other arm's state; in an
autonomous run the leader is gone and the follower is steered toward the leader state l̂ the
lower layer predicts (:class:`LowerLayerPartner`, the episode's partner rule,
:data:`~efb_pin.episode.Partners`). Every ``stride`` ticks (one network step j, 20 ms):

* the follower's sensed state f_j = [θ, θ̇, τ] of the used joints is read;
* the error feedback of each trial (:class:`~efb_pin.hierarchy.error_feedback.ErrorFeedback`)
  forms the network's upper-layer input from the upper layer's held target;
* the lower layer predicts f̂(j+1), which the feedback keeps for its next error, and
  l̂(j+1), the command.

Between network steps the command is interpolated linearly from l̂(j) to l̂(j+1), so that
every 2 ms the follower is steered toward the leader state the network predicts for that
instant (``command="hold"`` applies l̂(j+1) at once).

One partner drives one trial or B trials in lockstep, the way
:class:`~efb_pin.control.hybrid.HybridController` drives one arm or B: the states it is
given are (7,) for one arm, (b, 7) for the b trials still running (:meth:`select` drops the
others). The network is called once per network step: for one trial with
:meth:`~efb_pin.learning.lower_layer.LowerLayer.step` (the lower layer keeps its own
recurrent state), for B trials with ``step_batch`` (the rows' recurrent states kept here),
whose rows have the bits of the one-sample calls (``exact=True``; see
:mod:`efb_pin.hierarchy.runtime`). A ``two_pass`` reading's first, uncorrected call is made
here the same way, for every trial at once, and handed to each trial's feedback.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import InvalidInput
from ..run_settings import COMMAND_MODES
from ..state import TAU, ArmState, arm_state
from .error_feedback import ErrorFeedback
from .upper_layer import ReplayedUpperLayer

__all__ = ["CALL_KEYS", "LeaderCommand", "LowerLayerPartner"]

CALL_KEYS = ("j", "k", "f_j", "target", "reference", "prediction", "correction", "f_in",
             "f_hat")
"""What the partner records per network step of each trial (see
:class:`~efb_pin.hierarchy.runtime.AutonomousRun`'s ``calls``)."""


class LeaderCommand:
    """The leader state the follower is steered toward between network steps, for one trial
    or B in lockstep: set at each network step (:meth:`update`, at tick k with l̂(j+1)),
    read every tick (:meth:`at`).

    With ``command="interpolate"`` the command at tick k moves linearly from l̂(j) (at the
    tick of the update) to l̂(j+1) (``stride`` ticks later): (1 − w)·l̂(j) + w·l̂(j+1),
    w = (k − k_update)/stride; with ``"hold"`` it is l̂(j+1) from the update on.
    :class:`LowerLayerPartner` steers the follower with it, and so does the Gymnasium
    environment (:mod:`efb_pin.gym`), whose action is l̂(j+1).

    Args:
        start: the command before the first update, (b, 18) [θ, θ̇, τ of the used joints].
        stride: ticks (2 ms) per network step.
        command: one of :data:`~efb_pin.run_settings.COMMAND_MODES`.
    """

    def __init__(self, start: np.ndarray, stride: int, command: str):
        if command not in COMMAND_MODES:
            raise InvalidInput(f"command={command!r} is not valid; choose one of "
                               f"{list(COMMAND_MODES)}")
        self.stride = int(stride)
        self.interpolate = command == "interpolate"
        self.l_prev = np.array(start, dtype=np.float64)  # (b, 18): l̂(j) of each trial
        self.l_next = self.l_prev.copy()  # l̂(j+1)
        self.k_call = 0

    @classmethod
    def from_upper(cls, upper: ReplayedUpperLayer, n: int, stride: int,
                   command: str) -> LeaderCommand:
        """The command of ``n`` trials before their first network step: where the upper
        layer's recording starts (its full state at step 0), pressing with no force."""
        start = upper.full_state(0)
        start[TAU] = 0.0
        return cls(np.repeat(start[None], n, axis=0), stride, command)

    def update(self, k: int, l_hat: np.ndarray) -> None:
        """The network step at tick ``k`` predicted ``l_hat`` = l̂(j+1), (b, 18)."""
        self.l_prev = self.l_next if self.interpolate else l_hat
        self.l_next = l_hat
        self.k_call = k

    def at(self, k: int, single: bool) -> ArmState:
        """The command at tick ``k``: (7,) arrays for one arm (``single``), else (b, 7)."""
        if self.interpolate and self.stride > 1:
            w = (k - self.k_call) / self.stride
            cmd = (1.0 - w) * self.l_prev + w * self.l_next
        else:
            cmd = self.l_next
        return ArmState.from_channels(cmd[0] if single else cmd)

    def select(self, keep: np.ndarray) -> None:
        """Keep only the batch rows ``keep`` (a mask over the running trials)."""
        self.l_prev, self.l_next = self.l_prev[keep], self.l_next[keep]


class LowerLayerPartner:
    """The leader state the lower layer predicts, for one trial or B in lockstep.

    Args:
        lower: the lower layer (:class:`~efb_pin.learning.lower_layer.LowerLayer`, or an
            object with its run-time interface; B > 1 trials need its ``step_batch``).
        feedbacks: one :class:`~efb_pin.hierarchy.error_feedback.ErrorFeedback` per trial,
            all of the same settings, on ``upper`` (the partner gives them one shared view
            of it: each network step's answers are computed once for all trials).
        upper: the replayed upper layer.
        stride: ticks (2 ms) per network step.
        command: one of :data:`~efb_pin.run_settings.COMMAND_MODES`.
        exact: B trials' network rows with the bits of one-sample calls (see
            ``LowerLayer.step_batch``; it matters for the LSTM only).

    Attributes:
        calls: per trial, what each network step saw and made (lists, keys
            :data:`CALL_KEYS`).
        trials: the trials still running, in the order of the batch rows.
        command: the :class:`LeaderCommand` steering the follower between network steps.
    """

    def __init__(self, lower, feedbacks: Sequence[ErrorFeedback], upper: ReplayedUpperLayer,
                 stride: int, command: str, exact: bool = True):
        feedbacks = list(feedbacks)
        if not feedbacks or not all(isinstance(fb, ErrorFeedback) for fb in feedbacks):
            raise InvalidInput("feedbacks must hold one ErrorFeedback per trial (at least one)")
        self.lower, self.stride, self.exact = lower, int(stride), bool(exact)
        self.feedbacks = feedbacks
        shared = _SharedUpper(upper)  # every trial asks for the same step j: computed once
        for fb in feedbacks:
            fb.upper = shared
        self.upper = shared
        n = len(feedbacks)
        self._one = n == 1  # one trial: one-sample network calls
        self._two_pass = feedbacks[0].reading == "two_pass" and feedbacks[0].active
        self.trials = list(range(n))
        self.calls: list[dict[str, list]] = [{key: [] for key in CALL_KEYS} for _ in feedbacks]
        self.command = LeaderCommand.from_upper(upper, n, stride, command)
        self._states = None  # the B rows' recurrent states (step_batch)

    def reset(self) -> None:
        """The start of a run: the lower layer's and the feedbacks' memories forgotten."""
        self.lower.reset()
        for fb in self.feedbacks:
            fb.reset()
        self._states = None

    def select(self, keep: np.ndarray) -> None:
        """Keep only the batch rows ``keep`` (a mask over the running trials)."""
        keep = np.asarray(keep, dtype=bool)
        self.trials = [t for t, kept in zip(self.trials, keep) if kept]
        self.command.select(keep)
        if self._states is not None:
            self._states = [st for st, kept in zip(self._states, keep) if kept]

    # ------------------------------------------------------------------ the network
    def _predict(self, f_j: np.ndarray, f_in: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """f̂(j+1), l̂(j+1) of every running trial, (b, 18) each; the recurrent states move."""
        if self._one:
            f_hat, l_hat = self.lower.step(f_j[0], f_in[0])
            return np.asarray(f_hat)[None], np.asarray(l_hat)[None]
        f_hat, l_hat, self._states = self.lower.step_batch(f_j, f_in, self._states, self.exact)
        return f_hat, l_hat

    def _first_pass(self, j: int, f_j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The ``two_pass`` reading's uncorrected call on the held target; the recurrent
        states are left as they were."""
        target = self.upper.target(j)
        if self._one:
            state = self.lower.get_state()
            f_first, l_first = self.lower.step(f_j[0], target)
            self.lower.set_state(state)
            return np.asarray(f_first)[None], np.asarray(l_first)[None]
        targets = np.repeat(target[None], len(f_j), axis=0)
        f_first, l_first, _ = self.lower.step_batch(f_j, targets, self._states, self.exact)
        return f_first, l_first

    # ------------------------------------------------------------------ the partner rule
    def __call__(self, k: int, states: Sequence[ArmState]) -> tuple[ArmState]:
        """The state the follower is steered toward at tick ``k``, given what it sensed
        (one arm: (7,) arrays; b trials: (b, 7))."""
        (s,) = states
        single = s.theta.ndim == 1
        stride = self.stride
        if k % stride == 0:
            j = k // stride
            f_j = arm_state(s)
            if single:
                f_j = f_j[None]
            first = self._first_pass(j, f_j) if self._two_pass else None
            steps = [self.feedbacks[t].lower_input(
                j, f_j[i], None if first is None else _Row(first[0][i], first[1][i]))
                for i, t in enumerate(self.trials)]
            f_in = np.array([st.f_in for st in steps])
            f_hat, l_hat = self._predict(f_j, f_in)
            for i, (t, st) in enumerate(zip(self.trials, steps)):
                self.feedbacks[t].observe(f_hat[i])
                for key, val in zip(CALL_KEYS, (j, k, f_j[i], st.target, st.reference,
                                                st.prediction, st.correction, st.f_in,
                                                f_hat[i])):
                    self.calls[t][key].append(val)
            self.command.update(k, l_hat)
        return (self.command.at(k, single),)


class _Row:
    """A trial's view of the first pass for its ErrorFeedback's ``two_pass`` reading:
    ``step`` hands back that trial's row of the first call (made for every trial at once,
    the recurrent states untouched, as the feedback's get_state/step/set_state leaves them)."""

    def __init__(self, f_hat: np.ndarray, l_hat: np.ndarray):
        self.out = (f_hat, l_hat)

    def get_state(self):
        return None

    def set_state(self, state) -> None:
        pass

    def step(self, f_j, f_upper):
        return self.out


class _SharedUpper:
    """The upper layer as every trial's ErrorFeedback asks it: the same step j for all trials
    of a network step, so each answer is computed once (the same values the upper layer
    gives; nothing writes into them)."""

    def __init__(self, upper: ReplayedUpperLayer):
        self.upper = upper
        self.channels = upper.channels
        self._memo: dict[tuple[str, int], np.ndarray] = {}

    def _get(self, what: str, j: int) -> np.ndarray:
        key = (what, j)
        out = self._memo.get(key)
        if out is None:
            if len(self._memo) > 8:
                self._memo.clear()
            out = self._memo[key] = getattr(self.upper, what)(j)
        return out

    def target(self, j: int) -> np.ndarray:
        return self._get("target", j)

    def state(self, j: int) -> np.ndarray:
        return self._get("state", j)

    def __getattr__(self, name):
        return getattr(self.upper, name)
