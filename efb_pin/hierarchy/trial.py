"""What an autonomous trial is made of, computed once for the one-at-a-time runner
(:func:`~efb_pin.hierarchy.runtime.run_autonomous`) and the batched one
(:func:`~efb_pin.hierarchy.batch.run_batch`): the plant, board and gains the recording was
made with (and the settings' faults), the upper layer, the error feedback, and each trial's
initial pose and plant seed from its own seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..dynamics.model import RobotModel, load_crane_x7
from ..dynamics.whiteboard import Whiteboard
from ..errors import InvalidInput
from ..presets import ControlGains
from ..recording import Demonstration
from ..run_settings import RunSettings, UpperTiming
from ..state import LOCKED_JOINT, USED_JOINTS
from .error_feedback import ErrorFeedback
from .upper_layer import ReplayedUpperLayer

__all__ = ["TrialSetup", "trial_setup"]


@dataclass
class TrialSetup:
    """The parts shared by every trial of one lower layer on one recording and settings.

    Attributes:
        robot, board, gains, substeps: the plant and controller (faults applied).
        stride: 2 ms steps per network step.  timing: the upper layer's H, R.
        upper: the replayed upper layer.  push: the settings' push (or None), an external
        torque ``push(k, arms)`` as an episode's hand.
    """

    recording: Demonstration
    settings: RunSettings
    lower: object
    robot: RobotModel
    board: Whiteboard
    gains: ControlGains
    substeps: int
    stride: int
    timing: UpperTiming
    upper: ReplayedUpperLayer
    push: object | None

    def feedback(self) -> ErrorFeedback:
        """A fresh error feedback for one trial."""
        s, lower = self.settings, self.lower
        scale = None if s.law.law == "p" else lower.normalizer.f_std[list(lower.upper_channels)]
        return ErrorFeedback(self.upper, s.reading, s.law, s.feedback, scale=scale)

    def start(self, seed: int) -> tuple[np.ndarray, int]:
        """A trial's initial joint angles [rad], (7,), and its plant's seed, from its seed."""
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise InvalidInput(f"seed={seed!r} must be an int >= 0")
        used = list(USED_JOINTS)
        rng = np.random.default_rng(seed)
        q0 = np.array(self.recording.follower.theta[0], dtype=float)
        q0[used] += rng.normal(0.0, self.settings.init_noise, len(used))
        q0[LOCKED_JOINT] = self.gains.locked_angle
        return q0, int(rng.integers(2**31))


def check_lower(lower) -> None:
    """Refuse, with :class:`InvalidInput`, a ``lower`` that is not a lower layer: a
    :class:`~efb_pin.learning.lower_layer.LowerLayer` or an object with its run-time
    interface (``upper_channels``, ``recipe``, ``step``, ``reset``), e.g. a test's stand-in."""
    from .._checks import short_repr

    missing = [name for name in ("upper_channels", "recipe", "step", "reset")
               if not hasattr(lower, name)]
    if missing:
        raise InvalidInput(
            f"lower must be a LowerLayer (from load_lower_layer or train_lower_layer), got "
            f"{short_repr(lower)} ({type(lower).__name__}, without {', '.join(missing)})"
        )
    from ..presets import Recipe

    if lower.recipe is not None and not isinstance(lower.recipe, Recipe):
        raise InvalidInput(
            f"lower.recipe must be a Recipe or None, got {type(lower.recipe).__name__}")


def trial_setup(
    lower,
    recording: Demonstration,
    settings: RunSettings,
    robot: RobotModel | None = None,
    board: Whiteboard | None = None,
    gains: ControlGains | None = None,
    substeps: int | None = None,
) -> TrialSetup:
    """The :class:`TrialSetup` of ``lower`` replaying ``recording`` under ``settings``;
    robot, board, gains and substeps default to those the recording was made with."""
    from .._checks import MAX_SUBSTEPS, check_instance, check_int
    from .runtime import _faulty_plant, _push, _recorded_gains

    check_lower(lower)
    if not isinstance(recording, Demonstration):
        raise InvalidInput(f"recording must be a Demonstration, got {type(recording).__name__}")
    if not isinstance(settings, RunSettings):
        raise InvalidInput(f"settings must be a RunSettings, got {type(settings).__name__}")
    check_instance(robot, "robot", RobotModel, none=True)
    check_instance(board, "board", Whiteboard, none=True)
    check_instance(gains, "gains", ControlGains, none=True)
    if substeps is not None:
        check_int(substeps, "substeps", 1, MAX_SUBSTEPS)
    robot = robot or load_crane_x7()
    if board is None:
        b = recording.meta.get("board")
        board = Whiteboard.from_dict(b) if b else Whiteboard()
    board, robot = _faulty_plant(board, robot, settings)
    gains = gains or _recorded_gains(recording)
    substeps = substeps or int(recording.meta.get("substeps", 2))
    stride = lower.recipe.stride if lower.recipe is not None else 10
    if lower.recipe is not None and not np.isclose(recording.dt, lower.recipe.dt, rtol=1e-9):
        raise InvalidInput(
            f"the recording's dt={recording.dt} s differs from the lower layer's training "
            f"dt={lower.recipe.dt} s: its stride of {stride} samples would not be 20 ms"
        )
    timing = settings.timing_for(lower)
    upper = ReplayedUpperLayer(recording, lower.upper_channels, timing, stride)
    push = _push(recording, robot, board, settings)
    return TrialSetup(recording, settings, lower, robot, board, gains, substeps, stride, timing,
                      upper, push)
