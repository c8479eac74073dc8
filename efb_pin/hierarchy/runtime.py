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

from dataclasses import dataclass, field

import numpy as np

from ..recording import Demonstration
from ..dynamics.model import RobotModel
from ..dynamics.whiteboard import Whiteboard
from ..episode import Recorder, follower_episode
from ..errors import InvalidInput, SimulationDiverged
from ..presets import CRANE_X7_RIG, ControlGains
from ..run_settings import RunSettings, UpperTiming
from ..state import OMEGA, STATE_DIM, TAU, THETA, USED_JOINTS, ArmState, arm_state
from .error_feedback import ErrorFeedback
from .upper_layer import ReplayedUpperLayer

__all__ = ["RUNTIME_VERSION", "AutonomousRun", "run_autonomous"]

RUNTIME_VERSION = "1"
"""Identity of an autonomous run's computation (plant, control, runtime, metrics) for the
study store's evaluation keys; ``tests/test_golden.py`` pins a short run so that a change of
behaviour cannot keep the version by accident."""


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


def run_autonomous(
    lower,
    recording: Demonstration,
    settings: RunSettings = RunSettings(),
    seed: int = 0,
    robot: RobotModel | None = None,
    board: Whiteboard | None = None,
    gains: ControlGains | None = None,
    substeps: int | None = None,
) -> AutonomousRun:
    """Run the follower autonomously for the length of the upper layer's recording.

    Args:
        lower: The trained lower layer (:class:`~efb_pin.learning.lower_layer.LowerLayer`).
        recording: The recording the upper layer replays (the follower's states of a
            bilateral demonstration of the target character, not a training demonstration).
        settings: Feedback reading and gain, upper timing, command interpolation, noise.
        seed: Seeds the trial: encoder offsets, sensor noise, initial-pose perturbation.
        robot, board, gains, substeps: The plant and controller (defaults: those the
            recording was made with, from its ``meta``).

    The network runs on one torch thread during the run (restored afterwards): one-sample
    calls are fastest that way, and the numbers do not depend on the caller's thread count.
    """
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _run_autonomous(lower, recording, settings, seed, robot, board, gains, substeps)
    finally:
        torch.set_num_threads(threads)


def _recorded_gains(recording: Demonstration) -> ControlGains:
    g = recording.meta.get("gains")
    if not isinstance(g, dict):
        return CRANE_X7_RIG
    try:
        return ControlGains.from_dict(g)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"the recording's meta['gains'] cannot be rebuilt: {exc}") from exc


class _LowerLayerPartner:
    """The follower's partner in an autonomous run: the leader state the lower layer predicts.

    Every ``stride`` ticks (one network step j) the follower's sensed f_j, the upper layer's
    target and the error feedback form the network's input; between network steps the
    command is interpolated from l̂(j) to l̂(j+1) (or held, ``command="hold"``).
    """

    KEYS = ("j", "k", "f_j", "target", "reference", "prediction", "correction", "f_in", "f_hat")

    def __init__(self, lower, feedback: ErrorFeedback, upper: ReplayedUpperLayer, stride: int,
                 command: str):
        self.lower, self.feedback, self.stride = lower, feedback, stride
        self.interpolate = command == "interpolate"
        self.calls: dict[str, list] = {key: [] for key in self.KEYS}
        # before the first call, steer to where the recording starts, pressing with no force
        self.l_prev = upper.full_state(0)
        self.l_prev[TAU] = 0.0
        self.l_next = self.l_prev.copy()
        self.k_call = 0

    def __call__(self, k: int, states: tuple[ArmState]) -> tuple[ArmState]:
        (s,) = states
        stride = self.stride
        if k % stride == 0:
            j = k // stride
            f_j = arm_state(s)
            step = self.feedback.lower_input(j, f_j, self.lower)
            f_hat, l_hat = self.lower.step(f_j, step.f_in)
            self.feedback.observe(f_hat)
            for key, val in zip(self.KEYS, (j, k, f_j, step.target, step.reference,
                                            step.prediction, step.correction, step.f_in, f_hat)):
                self.calls[key].append(val)
            self.l_prev = self.l_next if self.interpolate else l_hat
            self.l_next = l_hat
            self.k_call = k
        if self.interpolate and stride > 1:
            w = (k - self.k_call) / stride
            cmd = (1.0 - w) * self.l_prev + w * self.l_next
        else:
            cmd = self.l_next
        return (ArmState.from_channels(cmd),)


def _run_autonomous(
    lower, recording, settings, seed, robot, board, gains, substeps
) -> AutonomousRun:
    """The run itself; see :func:`run_autonomous`. The recording, settings and seed are
    checked by :func:`~efb_pin.hierarchy.trial.trial_setup` and ``TrialSetup.start``."""
    from .trial import trial_setup

    setup = trial_setup(lower, recording, settings, robot, board, gains, substeps)
    fb = setup.feedback()
    used = list(USED_JOINTS)
    T = len(recording)
    q0, plant_seed = setup.start(seed)
    timing = setup.timing
    partner = _LowerLayerPartner(lower, fb, setup.upper, setup.stride, settings.command)
    rec = Recorder(("follower",), partners=True, nv=setup.robot.nv)
    episode = follower_episode(setup.robot, setup.board, partner, setup.gains, q0=q0,
                               seed=plant_seed, substeps=setup.substeps,
                               angle_noise=settings.angle_noise, recorder=rec)
    push = setup.push
    if push is not None:
        episode.hand = push
    lower.reset()
    fb.reset()
    diverged = None
    try:
        episode.run(T)
    except SimulationDiverged as exc:
        diverged = str(exc)
    xy, ink = episode["follower"].plant.ink_trace()
    n = rec.n
    command = np.empty((n, STATE_DIM))  # C order, as every other array of the run
    for part, key in zip((THETA, OMEGA, TAU), ("theta", "omega", "tau")):
        command[:, part] = rec.rows(f"follower/partner_{key}")[:, used]
    return AutonomousRun(
        theta=rec.rows("follower/theta"), omega=rec.rows("follower/omega"),
        tau=rec.rows("follower/tau"), command=command, pen_xy=xy, ink=ink,
        calls={key: np.array(v) for key, v in partner.calls.items()},
        settings=settings, seed=int(seed), timing=timing, diverged=diverged, length=T,
        extra={"push_window_s": list(push.window) if push is not None else None},
    )


def _faulty_plant(board: Whiteboard, robot: RobotModel, settings: RunSettings):
    """The board and robot of a run with the settings' faults: the board moved along its
    normal by ``board_offset``, the torque limits scaled by ``torque_scale``."""
    import dataclasses

    if settings.board_offset:
        d = board.to_dict()
        d["origin"] = (np.asarray(board.origin) + settings.board_offset * np.asarray(board.normal)).tolist()
        board = Whiteboard.from_dict(d)
    if settings.torque_scale != 1.0:
        robot = dataclasses.replace(robot, torque_limit=robot.torque_limit * settings.torque_scale)
    return board, robot


def longest_ink_middle(recording: Demonstration) -> float:
    """The middle of the recording's longest stretch of ink [s] (where "mid-stroke" is)."""
    ink = np.asarray(recording.ink, dtype=bool)
    best, best_len, start = 0, 0, None
    for k, v in enumerate(np.append(ink, False)):
        if v and start is None:
            start = k
        elif not v and start is not None:
            if k - start > best_len:
                best, best_len = start, k - start
            start = None
    return (best + best_len / 2) * recording.dt


class _Push:
    """A constant force at the pen tip over a time window, as joint torques Jᵀ F (the
    episode's external torque on the follower)."""

    def __init__(self, robot: RobotModel, force: np.ndarray, k0: int, k1: int, dt: float):
        from ..dynamics.kinematics import pen_jacobian

        self._jac = pen_jacobian
        self.robot, self.force, self.k0, self.k1 = robot, force, k0, k1
        self.window = (k0 * dt, k1 * dt)
        self._data = robot.model.createData()

    def __call__(self, k: int, arms) -> tuple:
        if not self.k0 <= k < self.k1:
            return (None,)
        q = arms[0].plant.q
        return (self._jac(self.robot, q, self._data)[:3].T @ self.force,)


def _push(recording: Demonstration, robot: RobotModel, board: Whiteboard, settings: RunSettings):
    if settings.push_force == 0:
        return None
    t0 = settings.push_time if settings.push_time is not None else longest_ink_middle(recording)
    a = np.deg2rad(settings.push_angle)
    axis_x = np.asarray(board.axis_x, dtype=float)
    axis_y = np.cross(np.asarray(board.normal, dtype=float), axis_x)
    force = settings.push_force * (np.cos(a) * axis_x + np.sin(a) * axis_y)
    k0 = int(round(t0 / recording.dt))
    k1 = k0 + max(1, int(round(settings.push_duration / recording.dt)))
    return _Push(robot, force, k0, k1, recording.dt)
