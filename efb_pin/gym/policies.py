"""Policies for the writing environment: the paper's error feedback for any policy that
predicts the follower's next state, and the paper's runtime (a lower layer) as one of them.

A policy is called with each observation of :class:`~efb_pin.gym.env.CharacterWritingEnv`
and returns the action l̂(j+1); :meth:`reset` starts an episode.

* :class:`ErrorFeedbackPolicy` wraps a user's ``predict(obs) -> (action, f_hat)`` (f̂(j+1),
  (18,), its prediction of the follower's state at the next network step) and hands it, in
  place of the upper layer's held target ``obs["upper_target"]``, the paper's corrected
  input f_upper(k+10) + g·(f_upper(k+1) − f̂(k+1)) (:class:`~efb_pin.hierarchy.
  error_feedback.ErrorFeedback`, any reading, any law): so a user's own network gets the
  paper's method.
* :class:`LowerLayerPolicy` is the lower layer of :mod:`efb_pin.learning` under that
  wrapper: an episode of the environment driven by it is ``run_autonomous`` of the same seed
  and settings, to the bit (``tests/test_gym.py``).

The upper layer's states the feedback compares with come from the observations:
f_upper(k+1) is ``obs["upper_next"]``, f_upper(k) the previous observation's (at the first
step, where no prediction exists yet and the error is zero whatever it is compared with,
``obs["upper_next"]`` stands in).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ..errors import InvalidInput
from ..hierarchy.error_feedback import ErrorFeedback
from ..run_settings import FeedbackLaw, RunSettings
from ..state import STATE_DIM

__all__ = ["ErrorFeedbackPolicy", "LowerLayerPolicy"]


class _ObservedUpper:
    """The upper layer as an :class:`ErrorFeedback` asks it, answered from the observations
    of the current network step (target(j), state(j), state(j + 1) on ``channels``)."""

    def __init__(self, channels: Sequence[int]):
        self.channels = tuple(int(c) for c in channels)
        self.j = -1
        self._target = self._now = self._next = None

    def see(self, j: int, obs: dict) -> None:
        ch = list(self.channels)
        before = self._next
        self._target = np.asarray(obs["upper_target"], dtype=np.float64)[ch]
        self._next = np.asarray(obs["upper_next"], dtype=np.float64)[ch]
        self._now = self._next if before is None else before
        self.j = j

    def target(self, j: int) -> np.ndarray:
        return self._target.copy()

    def state(self, j: int) -> np.ndarray:
        return (self._next if j > self.j else self._now).copy()


class _Stepper:
    """The wrapped policy as the feedback's ``two_pass`` reading calls it: ``step(f_j,
    f_upper)`` -> (f̂, action) on the observation with ``f_upper`` as its target."""

    def __init__(self, owner: ErrorFeedbackPolicy):
        self.owner = owner

    def get_state(self):
        return self.owner.predict.get_state()

    def set_state(self, state) -> None:
        self.owner.predict.set_state(state)

    def step(self, f_j, f_upper):
        action, f_hat = self.owner.predict(self.owner.with_target(f_upper))
        return f_hat, action


class ErrorFeedbackPolicy:
    """The paper's error feedback for any policy that predicts the follower's next state.

    Args:
        predict: ``predict(obs) -> (action, f_hat)``: the action l̂(j+1) (18,) and the
            policy's prediction f̂(j+1) of the follower's state [θ, θ̇, τ] (18,). It gets the
            observation with ``upper_target`` corrected on ``channels``. With a ``reset()``
            method it is reset with the policy; the ``two_pass`` reading calls it twice a
            step and needs its ``get_state()`` / ``set_state(state)`` (a recurrent
            policy's memory, restored after the first call).
        reading: one of :data:`~efb_pin.run_settings.READINGS`.
        law: the :class:`~efb_pin.run_settings.FeedbackLaw` (default: the paper's, P, g = 1).
        enabled: apply the correction (False: ``predict`` sees the held target).
        channels: which of the 18 channels the correction acts on (default: all).
        scale: the channels' training standard deviations, for the "pi" and "pid" laws.

    Attributes:
        last: the :class:`~efb_pin.hierarchy.error_feedback.FeedbackStep` of the last call.
    """

    def __init__(self, predict: Callable, reading: str = "previous",
                 law: FeedbackLaw = FeedbackLaw(),  # noqa: B008 - frozen, never mutated
                 enabled: bool = True, channels: Sequence[int] | None = None,
                 scale: np.ndarray | None = None):
        if not callable(predict):
            raise InvalidInput(f"predict must be a callable predict(obs) -> (action, f_hat), got "
                               f"{type(predict).__name__}")
        channels = tuple(range(STATE_DIM)) if channels is None else tuple(channels)
        if not channels or not all(0 <= int(c) < STATE_DIM for c in channels):
            raise InvalidInput(f"channels must be indices 0..{STATE_DIM - 1}, got {channels}")
        self.predict = predict
        self.upper = _ObservedUpper(channels)
        self.feedback = ErrorFeedback(self.upper, reading, law, enabled, scale=scale)
        if self.feedback.active and reading == "two_pass":
            missing = [m for m in ("get_state", "set_state") if not hasattr(predict, m)]
            if missing:
                raise InvalidInput(f"the two_pass reading calls predict twice a step and needs "
                                   f"its {' and '.join(missing)}")
        self._stepper = _Stepper(self)
        self._obs: dict | None = None
        self.j = 0
        self.last = None

    def reset(self) -> None:
        """The start of an episode: the feedback's and ``predict``'s memories forgotten."""
        self.feedback.reset()
        self.upper = _ObservedUpper(self.upper.channels)
        self.feedback.upper = self.upper
        if hasattr(self.predict, "reset"):
            self.predict.reset()
        self.j = 0

    def with_target(self, f_upper: np.ndarray) -> dict:
        """The observation of this step with ``f_upper`` (on the channels) as its target."""
        target = np.array(self._obs["upper_target"], dtype=np.float64)
        target[list(self.upper.channels)] = f_upper
        return {**self._obs, "upper_target": target}

    def __call__(self, obs: dict) -> np.ndarray:
        """The action l̂(j+1) for the observation of network step j."""
        self._obs = obs
        self.upper.see(self.j, obs)
        f_j = np.asarray(obs["agent_pos"], dtype=np.float64)
        st = self.feedback.lower_input(self.j, f_j, self._stepper)
        action, f_hat = self.predict(self.with_target(st.f_in))
        self.feedback.observe(np.asarray(f_hat, dtype=np.float64))
        self.last = st
        self.j += 1
        return np.asarray(action, dtype=np.float64)


class _LowerLayerNet:
    """A lower layer as ``predict(obs) -> (l̂, f̂)``: one step of its network on the
    follower's state and the (corrected) target's channels."""

    def __init__(self, lower):
        self.lower = lower
        self.channels = list(lower.upper_channels)

    def reset(self) -> None:
        self.lower.reset()

    def get_state(self):
        return self.lower.get_state()

    def set_state(self, state) -> None:
        self.lower.set_state(state)

    def __call__(self, obs):
        f_hat, l_hat = self.lower.step(np.asarray(obs["agent_pos"], dtype=np.float64),
                                       obs["upper_target"][self.channels])
        return np.asarray(l_hat), np.asarray(f_hat)


class LowerLayerPolicy(ErrorFeedbackPolicy):
    """The paper's runtime as a policy: a trained lower layer with (or without) the error
    feedback of ``settings`` (its ``feedback``, ``reading`` and ``law``; the world's fields
    are the environment's, which must use the lower layer's upper timing,
    :attr:`timing`, for the runtime's run).

    Args:
        lower: a :class:`~efb_pin.learning.lower_layer.LowerLayer`.
        settings: the :class:`~efb_pin.run_settings.RunSettings` of the feedback.

    The network runs on one torch thread during each call (as ``run_autonomous`` runs it,
    so that the numbers are its).
    """

    def __init__(self, lower, settings: RunSettings = RunSettings()):  # noqa: B008
        from ..hierarchy.trial import check_lower

        check_lower(lower)
        if not isinstance(settings, RunSettings):
            raise InvalidInput(f"settings must be a RunSettings, got {type(settings).__name__}")
        scale = None if settings.law.law == "p" else lower.normalizer.f_std[
            list(lower.upper_channels)]
        super().__init__(_LowerLayerNet(lower), settings.reading, settings.law,
                         settings.feedback, lower.upper_channels, scale)
        self.lower, self.settings = lower, settings
        self.timing = settings.timing_for(lower)

    def __call__(self, obs: dict) -> np.ndarray:
        import torch

        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            return super().__call__(obs)
        finally:
            torch.set_num_threads(threads)
