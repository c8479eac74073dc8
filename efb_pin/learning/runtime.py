"""The hierarchical runtime: the upper layer replayed from a recording, the lower layer
every 20 ms, the follower under hybrid control every 2 ms, and the error feedback.

Timeline (k counts 2 ms steps). At every network step (k a multiple of ``stride`` = 10):

* the follower's measured state f_k = [θ, θ̇, τ] of the six used joints is read,
* the upper layer gives f_upper(k+10) — the recorded follower state 20 ms ahead, exactly
  what training presented at a network step — and f_upper(k+1), refreshed every 2 ms,
* the lower layer predicts f̂ for the next network step (k+10) and the leader state l̂(k+10),
  which becomes the follower's command: between network steps the command is interpolated
  linearly from the previous l̂ (for time k) to the new one (for time k+10), so every 2 ms
  the follower is steered toward the leader state the network predicts for that instant
  (``command="hold"`` applies l̂(k+10) at once instead).

Error feedback (applied at run time only, the network is trained without it):
f_upper = f_upper(k+10) + gain · (f_upper(·) − f̂(·)). The paper does not say which
prediction f̂ is; three readings are offered and recorded with every result:

* ``"previous"`` (default): the previous network step's prediction f̂ for time k, compared
  with the upper layer's state for the same time, f_upper(k). One call per step; the
  error is time-consistent.
* ``"literal"``: the paper's indices taken literally with that previous prediction:
  f_upper(k+1) − f̂, where f̂ is the prediction for time k (one sample of mismatch).
* ``"two_pass"``: a first call at this step without correction predicts f̂(k+10); the
  error f_upper(k+10) − f̂(k+10) (same time) corrects the input of a second call whose
  output is used. Two calls per step; the LSTM state advances only by the second.

The upper layer's content (θ; θ, θ̇; or θ, θ̇, τ) is the one the network was trained with;
the feedback acts on those channels.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ..control.hybrid import HybridController
from ..control.presets import CRANE_X7_RIG, ControlGains
from ..dynamics.model import RobotModel, load_crane_x7
from ..dynamics.plant import Plant
from ..dynamics.whiteboard import Whiteboard
from ..errors import InvalidInput, check_choice
from ..recording import Demonstration
from .data import USED_JOINTS, arm_state
from .lower_layer import LowerLayer

FEEDBACK_MODES = ("previous", "literal", "two_pass")
COMMAND_MODES = ("interpolate", "hold")
UPPER_REFRESH = ("held", "every_step")


@dataclass(frozen=True)
class RunSettings:
    """How an autonomous run is made (recorded with every result).

    Attributes:
        feedback: Apply the error feedback.
        feedback_mode: One of :data:`FEEDBACK_MODES`.
        feedback_gain: Gain on the error (1 in the paper).
        command: One of :data:`COMMAND_MODES`.
        upper_refresh: ``"held"``: f_upper(k+10) is sampled at network steps (every 10
            steps, the paper's timing and the one training uses). ``"every_step"``: the
            network is called every 2 ms with f_upper(k+10) refreshed every step and its
            l̂(k+10) applied at once (MLP only; a lead the network was not trained for).
        angle_noise: Encoder noise std added to measured angles [rad].
        init_noise: Std of the initial-pose perturbation of the used joints [rad].
    """

    feedback: bool = True
    feedback_mode: str = "previous"
    feedback_gain: float = 1.0
    command: str = "interpolate"
    upper_refresh: str = "held"
    angle_noise: float = 2e-4
    init_noise: float = 2e-3

    def __post_init__(self):
        check_choice("feedback_mode", self.feedback_mode, FEEDBACK_MODES)
        check_choice("command", self.command, COMMAND_MODES)
        check_choice("upper_refresh", self.upper_refresh, UPPER_REFRESH)
        if not np.isfinite(self.feedback_gain):
            raise InvalidInput(f"feedback_gain must be finite, got {self.feedback_gain}")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class AutonomousRun:
    """What one autonomous run produced, every 2 ms unless stated.

    Attributes:
        theta, omega, tau: Follower response (measured angles [rad], velocities [rad/s],
            RFOB torques [N·m]), (T, 7).
        command: The leader state the follower was steered to, [θ, θ̇, τ] of the used
            joints, (T, 18).
        pen_xy: Follower pen tip in board coordinates [m], (T, 2).  ink: (T,) bool.
        calls: Per network call: ``k``, ``f_k``, ``upper_k10`` (f_upper(k+10)),
            ``upper_ref`` (the upper state the error is taken against), ``f_hat_ref`` (the
            prediction compared with it), ``f_upper_in`` (what the network got) and
            ``f_hat`` (its prediction), as arrays (n_calls, ...).
        settings: The :class:`RunSettings`.  seed: The trial's seed.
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
    diverged: str | None = None
    extra: dict = field(default_factory=dict)


_USED = np.array(USED_JOINTS)


def _full(x6: np.ndarray, fill: float = 0.0) -> np.ndarray:
    out = np.full(7, fill)
    out[_USED] = x6
    return out


def run_autonomous(*args, **kwargs) -> AutonomousRun:
    """Run the follower autonomously for the length of the upper-layer recording.

    Args:
        lower: The trained lower layer.
        upper: The recording the upper layer replays (the follower's states of a bilateral
            demonstration of the target character, not a training demonstration).
        settings: Feedback reading, gain, command interpolation, sensor noise.
        seed: Seeds the trial: encoder offsets, sensor noise, initial-pose perturbation.
        robot, board, gains: The plant and controller (defaults: those of the recording).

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


def _run_autonomous(
    lower: LowerLayer,
    upper: Demonstration,
    settings: RunSettings = RunSettings(),
    seed: int = 0,
    robot: RobotModel | None = None,
    board: Whiteboard | None = None,
    gains: ControlGains = CRANE_X7_RIG,
) -> AutonomousRun:
    """The run itself; see :func:`run_autonomous`."""
    from ..errors import SimulationDiverged

    if settings.upper_refresh == "every_step" and lower.kind != "mlp":
        raise InvalidInput("upper_refresh='every_step' needs a stateless lower layer (mlp)")
    robot = robot or load_crane_x7()
    if board is None:
        b = upper.meta.get("board")
        board = Whiteboard.from_summary(b) if b else Whiteboard()
    stride = lower.recipe.stride if lower.recipe is not None else 10
    period = 1 if settings.upper_refresh == "every_step" else stride
    f_up_all = arm_state(upper.follower)  # (T, 18) physical
    ch = list(lower.upper_channels)
    T = len(upper)
    rng = np.random.default_rng(seed)
    q0 = np.array(upper.follower.theta[0], dtype=float)
    q0[_USED] += rng.normal(0.0, settings.init_noise, len(USED_JOINTS))
    q0[2] = 0.0
    plant = Plant(robot, board, dt=gains.dt, q0=q0, seed=int(rng.integers(2**31)),
                  angle_noise=settings.angle_noise)
    ctrl = HybridController(robot, gains, plant.measure())
    lower.reset()
    theta = np.zeros((T, 7))
    omega = np.zeros((T, 7))
    tau = np.zeros((T, 7))
    command = np.zeros((T, 18))
    calls = {key: [] for key in ("k", "f_k", "upper_k10", "upper_ref", "f_hat_ref", "f_upper_in", "f_hat")}
    predictions: dict[int, np.ndarray] = {}
    l_prev = f_up_all[0].copy()  # before the first call, steer to where the recording starts
    l_prev[12:] = 0.0
    l_next = l_prev.copy()
    gain = settings.feedback_gain if settings.feedback else 0.0
    diverged = None
    for k in range(T):
        s = ctrl.sense(plant.measure())
        theta[k], omega[k], tau[k] = s.theta, s.omega, s.tau
        if k % period == 0:
            f_k = np.concatenate([s.theta[_USED], s.omega[_USED], s.tau[_USED]])
            up10 = f_up_all[min(k + stride, T - 1), ch]
            if settings.feedback_mode == "two_pass":
                state = lower.get_state()
                f_first, _ = lower.step(f_k, up10)
                lower.set_state(state)
                ref = up10
                f_hat_ref = f_first[ch]
            else:
                t_ref = k if settings.feedback_mode == "previous" else min(k + 1, T - 1)
                ref = f_up_all[t_ref, ch]
                prev = predictions.get(k)
                f_hat_ref = prev[ch] if prev is not None else ref  # no prediction yet: no error
            f_in = up10 + gain * (ref - f_hat_ref)
            f_hat, l_hat = lower.step(f_k, f_in)
            predictions[k + stride] = f_hat
            predictions.pop(k, None)
            for key, val in zip(calls, (k, f_k, up10, ref, f_hat_ref, f_in, f_hat)):
                calls[key].append(val)
            l_prev = l_next if settings.command == "interpolate" else l_hat
            l_next = l_hat
            k_call = k
        if settings.command == "interpolate" and period > 1:
            w = (k - k_call) / period
            cmd = (1.0 - w) * l_prev + w * l_next
        else:
            cmd = l_next
        command[k] = cmd
        tau_ref = ctrl.command(_full(cmd[:6]), _full(cmd[6:12]), _full(cmd[12:]))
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
        settings=settings, seed=seed, diverged=diverged,
    )
