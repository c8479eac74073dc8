"""The hierarchical runtime: the upper layer replayed from a recording, the lower layer every
20 ms, the follower under hybrid control every 2 ms, and the error feedback — for one trial
or for many in lockstep, by one runner (:func:`run_batch`; :func:`run_autonomous` is its one
trial).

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

The pieces: what a trial is made of (:mod:`.trial`: plant, board, gains, faults, the upper
layer, each trial's start), the partner that turns the network's predictions into the
follower's commands (:mod:`.partner`), and the episode's 500 Hz tick
(:func:`~efb_pin.episode.follower_trials`: sense → partner → command → plant step). The
plant, board, gains and substeps are those the recording was made with (read from its
``meta``) unless given.

B trials of one lower layer replaying one recording differ by their seeds (encoder offsets
and noise, the initial-pose perturbation) and run tick by tick together: one
:class:`~efb_pin.dynamics.batch.BatchPlant` (state (B, 7)), one
:class:`~efb_pin.control.hybrid.HybridController` with a batch axis, and one network call of
batch B per network step (:meth:`~efb_pin.learning.lower_layer.LowerLayer.step_batch`; a
``two_pass`` reading's first call is batched too). One trial runs on the single
:class:`~efb_pin.dynamics.plant.Plant` with one-sample network calls. Each of B trials is its
run alone to the bit (``tests/test_batch.py``): the laws are the same functions, every
elementwise operation the same on rows, every matrix product a stacked one that calls the
same BLAS kernel per row, and the MLP's layers matrix-vector products per row, as a
one-sample call computes them. The LSTM's batched oneDNN kernel rounds differently from its
one-sample calls, so by default its rows are called one by one (``exact=True``);
``exact=False`` makes one batched call (faster; a trial is then a statistical twin only). A
trial that diverges stops with its ``diverged`` message and its arrays cut where it
diverged; the others go on.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..dynamics.model import RobotModel
from ..dynamics.whiteboard import Whiteboard
from ..episode import BatchRecorder, follower_trials
from ..errors import InvalidInput
from ..presets import ControlGains
from ..recording import Demonstration
from ..run_settings import RunSettings, UpperTiming
from ..state import OMEGA, STATE_DIM, TAU, THETA, USED_JOINTS
from .partner import LowerLayerPartner
from .trial import check_lower, trial_setup

__all__ = ["RUNTIME_VERSION", "AutonomousRun", "recorded_run", "run_autonomous", "run_batch"]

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
    settings: RunSettings = RunSettings(),  # noqa: B008 - frozen, never mutated
    seed: int = 0,
    robot: RobotModel | None = None,
    board: Whiteboard | None = None,
    gains: ControlGains | None = None,
    substeps: int | None = None,
) -> AutonomousRun:
    """Run the follower autonomously for the length of the upper layer's recording: the one
    trial of :func:`run_batch` with ``seeds=[seed]``.

    Args:
        lower: The trained lower layer (:class:`~efb_pin.learning.lower_layer.LowerLayer`).
        recording: The recording the upper layer replays (the follower's states of a
            bilateral demonstration of the target character, not a training demonstration).
        settings: Feedback reading and law, upper timing, command interpolation, noise,
            faults.
        seed: Seeds the trial: encoder offsets, sensor noise, initial-pose perturbation.
        robot, board, gains, substeps: The plant and controller (defaults: those the
            recording was made with, from its ``meta``).

    The network runs on one torch thread during the run (restored afterwards): one-sample
    calls are fastest that way, and the numbers do not depend on the caller's thread count.
    """
    (run,) = run_batch(lower, recording, settings, [seed], robot, board, gains, substeps)
    return run


def run_batch(
    lower,
    recording: Demonstration,
    settings: RunSettings = RunSettings(),  # noqa: B008 - frozen, never mutated
    seeds: Sequence[int] = (0,),
    robot: RobotModel | None = None,
    board: Whiteboard | None = None,
    gains: ControlGains | None = None,
    substeps: int | None = None,
    exact: bool = True,
    aba: str = "loop",
) -> list[AutonomousRun]:
    """The trials of ``seeds`` run in lockstep (see the module docstring); returns one
    :class:`AutonomousRun` per seed, in order, each what ``run_autonomous(lower, recording,
    settings, seed)`` returns.

    Args:
        lower, recording, settings, robot, board, gains, substeps: as for
            :func:`run_autonomous`.
        seeds: The trials' seeds (ints >= 0; repeats allowed).
        exact: Keep each trial the bitwise twin of its run alone (it matters for the LSTM
            only).
        aba: ``"loop"`` (the bits of the single plant) or ``"parallel"`` (Pinocchio's
            ``abaInParallel``; see :class:`~efb_pin.dynamics.batch.BatchPlant`).

    The network runs on one torch thread (restored afterwards).
    """
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _run(lower, recording, settings, seeds, robot, board, gains, substeps, exact, aba)
    finally:
        torch.set_num_threads(threads)


def _run(lower, recording, settings, seeds, robot, board, gains, substeps, exact, aba):
    """The run itself; see :func:`run_batch`. The recording, settings and seeds are checked
    by :func:`~efb_pin.hierarchy.trial.trial_setup` and ``TrialSetup.start``."""
    check_lower(lower)  # trial_setup takes None too (the world alone): a run needs a lower layer
    seeds = list(seeds)
    if not seeds:
        raise InvalidInput("seeds must hold at least one seed")
    setup = trial_setup(lower, recording, settings, robot, board, gains, substeps)
    starts = [setup.start(seed) for seed in seeds]
    partner = LowerLayerPartner(lower, [setup.feedback() for _ in seeds], setup.upper,
                                setup.stride, settings.command, exact)
    T, n = len(recording), len(seeds)
    rec = BatchRecorder(("follower",), n, partners=True, nv=setup.robot.nv)
    episode = follower_trials(setup.robot, setup.board, partner, setup.gains,
                              np.array([q for q, _ in starts]), [s for _, s in starts],
                              substeps=setup.substeps, angle_noise=settings.angle_noise,
                              aba=aba, recorder=rec)
    push = setup.push
    if push is not None:
        episode.hand = push
    partner.reset()
    episode.run(T)

    plant = episode["follower"].plant
    return [recorded_run(rec, plant, i, seed, settings, setup.timing, T, push,
                         {key: np.array(v) for key, v in partner.calls[i].items()})
            for i, seed in enumerate(seeds)]


def recorded_run(rec: BatchRecorder, plant, i: int, seed: int, settings: RunSettings,
                 timing: UpperTiming, length: int, push=None, calls: dict | None = None
                 ) -> AutonomousRun:
    """Trial ``i`` of an episode of followers (:func:`~efb_pin.episode.follower_trials`) as
    an :class:`AutonomousRun`: what ``rec`` (a :class:`~efb_pin.episode.BatchRecorder` with
    partners, arm ``"follower"``) kept of it and its ``plant``'s ink trace (a
    :class:`~efb_pin.dynamics.batch.BatchPlant` or :class:`~efb_pin.episode.PlantRows`).

    Args:
        rec, plant: the episode's recorder and follower plant.  i: the trial's row.
        seed: its seed.  settings, timing: the run's settings and upper timing.
        length: the recording's samples.  push: the run's :class:`~.trial.Push` or None.
        calls: the network steps' records (default: none).

    The runner (:func:`run_batch`) and the Gymnasium environment (:mod:`efb_pin.gym`) both
    make their runs with it, so that a run reads the same whichever drove the follower.
    """
    used = list(USED_JOINTS)
    xy, ink = plant.ink_trace(i)
    exc = plant.diverged[i]
    m = int(rec.lengths["follower"][i])
    command = np.empty((m, STATE_DIM))  # C order, as every other array of the run
    for part, key in zip((THETA, OMEGA, TAU), ("theta", "omega", "tau")):
        command[:, part] = rec.trial(f"follower/partner_{key}", i)[:, used]
    return AutonomousRun(
        theta=rec.trial("follower/theta", i).copy(),
        omega=rec.trial("follower/omega", i).copy(),
        tau=rec.trial("follower/tau", i).copy(), command=command, pen_xy=xy, ink=ink,
        calls={} if calls is None else calls,
        settings=settings, seed=int(seed), timing=timing,
        diverged=None if exc is None else str(exc), length=length,
        extra={"push_window_s": list(push.window) if push is not None else None},
    )
