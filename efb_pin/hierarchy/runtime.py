"""The hierarchical runtime: the upper layer replayed from a recording, the lower layer every
20 ms, the follower under hybrid control every 2 ms, and the error feedback.

Two clocks. k counts 2 ms control steps; j = k / stride counts network steps (20 ms), the
paper's k. At every network step (k a multiple of ``stride`` = 10):

* the follower's measured state f_j = [θ, θ̇, τ] of the six used joints is read;
* the upper layer (:class:`~efb_pin.hierarchy.upper_layer.ReplayedUpperLayer`) gives its held
  target f_upper(R·⌊j/R⌋ + H) — the paper's f_upper(k+10), H = R = 10 network steps by
  default, the lower layer's own training timing unless the settings say otherwise;
* the error feedback (:class:`~efb_pin.hierarchy.error_feedback.ErrorFeedback`) adds
  g · (f_upper(j+1) − f̂(j+1)) in the chosen reading;
* the lower layer predicts f̂(j+1) and the leader state l̂(j+1), the follower's command:
  between network steps the command is interpolated linearly from the previous l̂ (for step j)
  to the new one (for j+1), so every 2 ms the follower is steered toward the leader state the
  network predicts for that instant (``command="hold"`` applies l̂(j+1) at once instead).

The plant, board, gains and substeps are those the recording was made with (read from its
``meta``) unless given.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ..control.hybrid import HybridController
from ..control.presets import CRANE_X7_RIG, ControlGains
from ..dynamics.model import RobotModel, load_crane_x7
from ..dynamics.plant import Plant
from ..dynamics.whiteboard import Whiteboard
from ..errors import InvalidInput, SimulationDiverged, check_choice
from ..recording import Demonstration
from .error_feedback import READINGS, ErrorFeedback
from .upper_layer import ReplayedUpperLayer, UpperTiming

__all__ = ["COMMAND_MODES", "FEEDBACK_MODES", "RUNTIME_VERSION", "AutonomousRun", "RunSettings",
           "run_autonomous"]

RUNTIME_VERSION = "1"
"""Identity of an autonomous run's computation (plant, control, runtime, metrics) for the
study store's evaluation keys; ``tests/test_golden.py`` pins a short run so that a change of
behaviour cannot keep the version by accident."""

FEEDBACK_MODES = READINGS
COMMAND_MODES = ("interpolate", "hold")


@dataclass(frozen=True)
class RunSettings:
    """How an autonomous run is made (recorded with every result).

    Attributes:
        feedback: Apply the error feedback.
        feedback_mode: The reading of f̂(k+1), one of :data:`FEEDBACK_MODES`
            (see :mod:`efb_pin.hierarchy.error_feedback`).
        feedback_gain: Gain g on the error (1 in the paper).
        horizon, refresh: The upper layer's timing H, R [network steps]; None (default)
            takes the lower layer's training timing (``Recipe.horizon``/``refresh``).
        command: One of :data:`COMMAND_MODES`.
        angle_noise: Encoder noise std added to measured angles [rad].
        init_noise: Std of the initial-pose perturbation of the used joints [rad].
    """

    feedback: bool = True
    feedback_mode: str = "previous"
    feedback_gain: float = 1.0
    horizon: int | None = None
    refresh: int | None = None
    command: str = "interpolate"
    angle_noise: float = 2e-4
    init_noise: float = 2e-3

    def __post_init__(self):
        check_choice("feedback_mode", self.feedback_mode, FEEDBACK_MODES)
        check_choice("command", self.command, COMMAND_MODES)
        g = self.feedback_gain
        if isinstance(g, bool) or not isinstance(g, (int, float, np.integer, np.floating)) or not np.isfinite(g):
            raise InvalidInput(f"feedback_gain={g!r} must be a finite number")
        object.__setattr__(self, "feedback_gain", float(g))
        for name in ("horizon", "refresh"):
            v = getattr(self, name)
            if v is not None:
                UpperTiming(**{name: v})  # validates: an int >= 1
                object.__setattr__(self, name, int(v))
        for name in ("angle_noise", "init_noise"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not (
                np.isfinite(v) and v >= 0
            ):
                raise InvalidInput(f"{name}={v!r} must be a finite number >= 0 [rad]")
            object.__setattr__(self, name, float(v))

    def timing_for(self, lower) -> UpperTiming:
        """The upper-layer timing of a run of ``lower``: these settings', else its training's."""
        recipe = lower.recipe
        h = self.horizon if self.horizon is not None else (recipe.horizon if recipe else 10)
        r = self.refresh if self.refresh is not None else (recipe.refresh if recipe else 10)
        return UpperTiming(h, r)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class AutonomousRun:
    """What one autonomous run produced, every 2 ms unless stated.

    Attributes:
        theta, omega, tau: Follower response (measured angles [rad], velocities [rad/s],
            RFOB torques [N·m]), (T, 7); shorter than the recording if the run diverged.
        command: The leader state the follower was steered to, [θ, θ̇, τ] of the used
            joints, (T, 18).
        pen_xy: Follower pen tip in board coordinates [m], (T, 2).  ink: (T,) bool.
        calls: Per network step, arrays (n_calls, ...): ``j``, ``k`` (2 ms index),
            ``f_j``, ``target`` (f_upper(k+10)), ``reference`` and ``prediction`` (the two
            terms of the error), ``correction`` (f_in − target), ``f_in`` (what the network
            got) and ``f_hat`` (its prediction for j+1).
        settings: The :class:`RunSettings`.  timing: the :class:`UpperTiming` used.
        seed: The trial's seed.  diverged: the divergence message, or None.
        length: Samples of the recording (the full length of the run had it not diverged).
    """

    theta: np.ndarray
    omega: np.ndarray
    tau: np.ndarray
    command: np.ndarray
    pen_xy: np.ndarray
    ink: np.ndarray
    calls: dict
    settings: RunSettings
    seed: int
    timing: UpperTiming = field(default_factory=UpperTiming)
    diverged: str | None = None
    length: int = 0
    extra: dict = field(default_factory=dict)


def run_autonomous(*args, **kwargs) -> AutonomousRun:
    """Run the follower autonomously for the length of the upper-layer recording.

    Args:
        lower: The trained lower layer (:class:`~efb_pin.learning.lower_layer.LowerLayer`).
        upper: The recording the upper layer replays (the follower's states of a bilateral
            demonstration of the target character, not a training demonstration).
        settings: Feedback reading and gain, upper timing, command interpolation, noise.
        seed: Seeds the trial: encoder offsets, sensor noise, initial-pose perturbation.
        robot, board, gains, substeps: The plant and controller (defaults: those the
            recording was made with).

    The network runs on one torch thread during the run (restored afterwards): one-sample
    calls are fastest that way, and the numbers do not depend on the caller's thread count.
    """
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _run_autonomous(*args, **kwargs)
    finally:
        torch.set_num_threads(threads)


def _recorded_gains(upper: Demonstration) -> ControlGains:
    g = upper.meta.get("gains")
    if not isinstance(g, dict):
        return CRANE_X7_RIG
    try:
        return ControlGains(**g)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"the recording's meta['gains'] cannot be rebuilt: {exc}") from exc


def _run_autonomous(
    lower,
    upper: Demonstration,
    settings: RunSettings = RunSettings(),
    seed: int = 0,
    robot: RobotModel | None = None,
    board: Whiteboard | None = None,
    gains: ControlGains | None = None,
    substeps: int | None = None,
) -> AutonomousRun:
    """The run itself; see :func:`run_autonomous`."""
    from ..learning.data import USED_JOINTS

    if not isinstance(upper, Demonstration):
        raise InvalidInput(f"upper must be a Demonstration, got {type(upper).__name__}")
    if not isinstance(settings, RunSettings):
        raise InvalidInput(f"settings must be a RunSettings, got {type(settings).__name__}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InvalidInput(f"seed={seed!r} must be an int >= 0")
    robot = robot or load_crane_x7()
    if board is None:
        b = upper.meta.get("board")
        board = Whiteboard.from_summary(b) if b else Whiteboard()
    gains = gains or _recorded_gains(upper)
    substeps = substeps or int(upper.meta.get("substeps", 2))
    stride = lower.recipe.stride if lower.recipe is not None else 10
    if lower.recipe is not None and not np.isclose(upper.dt, lower.recipe.dt, rtol=1e-9):
        raise InvalidInput(
            f"the recording's dt={upper.dt} s differs from the lower layer's training "
            f"dt={lower.recipe.dt} s: its stride of {stride} samples would not be 20 ms"
        )
    timing = settings.timing_for(lower)
    up = ReplayedUpperLayer(upper, lower.upper_channels, timing, stride)
    fb = ErrorFeedback(up, settings.feedback_mode, settings.feedback_gain, settings.feedback)
    used = np.array(USED_JOINTS)

    def full(x6: np.ndarray) -> np.ndarray:
        out = np.zeros(7)
        out[used] = x6
        return out

    T = len(upper)
    rng = np.random.default_rng(seed)
    q0 = np.array(upper.follower.theta[0], dtype=float)
    q0[used] += rng.normal(0.0, settings.init_noise, len(used))
    q0[2] = 0.0
    plant = Plant(robot, board, dt=gains.dt, substeps=substeps, q0=q0,
                  seed=int(rng.integers(2**31)), angle_noise=settings.angle_noise)
    ctrl = HybridController(robot, gains, plant.measure())
    lower.reset()
    fb.reset()
    theta = np.zeros((T, 7))
    omega = np.zeros((T, 7))
    tau = np.zeros((T, 7))
    command = np.zeros((T, 18))
    keys = ("j", "k", "f_j", "target", "reference", "prediction", "correction", "f_in", "f_hat")
    calls: dict[str, list] = {key: [] for key in keys}
    l_prev = up.full_state(0)  # before the first call, steer to where the recording starts
    l_prev[12:] = 0.0
    l_next = l_prev.copy()
    k_call = 0
    diverged = None
    for k in range(T):
        s = ctrl.sense(plant.measure())
        theta[k], omega[k], tau[k] = s.theta, s.omega, s.tau
        if k % stride == 0:
            j = k // stride
            f_j = np.concatenate([s.theta[used], s.omega[used], s.tau[used]])
            step = fb.lower_input(j, f_j, lower)
            f_hat, l_hat = lower.step(f_j, step.f_in)
            fb.observe(f_hat)
            for key, val in zip(keys, (j, k, f_j, step.target, step.reference, step.prediction,
                                       step.correction, step.f_in, f_hat)):
                calls[key].append(val)
            l_prev = l_next if settings.command == "interpolate" else l_hat
            l_next = l_hat
            k_call = k
        if settings.command == "interpolate" and stride > 1:
            w = (k - k_call) / stride
            cmd = (1.0 - w) * l_prev + w * l_next
        else:
            cmd = l_next
        command[k] = cmd
        tau_ref = ctrl.command(full(cmd[:6]), full(cmd[6:12]), full(cmd[12:]))
        try:
            plant.step(tau_ref)
        except SimulationDiverged as exc:
            diverged = str(exc)
            theta, omega, tau, command = theta[: k + 1], omega[: k + 1], tau[: k + 1], command[: k + 1]
            break
    xy, ink = plant.ink_trace()
    return AutonomousRun(
        theta=theta, omega=omega, tau=tau, command=command, pen_xy=xy, ink=ink,
        calls={key: np.array(v) for key, v in calls.items()},
        settings=settings, seed=int(seed), timing=timing, diverged=diverged, length=T,
    )
