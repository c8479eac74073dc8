"""Many autonomous trials in lockstep: :func:`run_batch`, the batched twin of
:func:`~efb_pin.hierarchy.runtime.run_autonomous`.

B trials of one lower layer replaying one recording (they differ by their seeds: encoder
offsets and noise, the initial-pose perturbation) run tick by tick together:

* one :class:`~efb_pin.dynamics.batch.BatchPlant` (state (B, 7); friction, contact law,
  encoders on (B, ·) arrays; the pen-tip Jacobian and ABA per arm);
* one :class:`~efb_pin.control.hybrid.HybridController` with a batch axis (its
  pseudo-derivative, DOB and RFOB on (B, 7); RNEA of all arms in one Pinocchio call);
* one network call of batch B per network step (:meth:`~efb_pin.learning.lower_layer.
  LowerLayer.step_batch`), and the error feedback of each trial
  (:class:`~efb_pin.hierarchy.error_feedback.ErrorFeedback`, one per trial; a ``two_pass``
  reading's first call is batched too).

Each trial is its sequential run to the bit (``tests/test_batch.py``): the laws are the same
functions, every elementwise operation the same on rows, every matrix product a stacked one
that calls the same BLAS kernel per row, and the MLP's layers matrix-vector products per row,
as a one-sample call computes them. The LSTM's batched oneDNN kernel rounds differently
from its one-sample calls, so by default its rows are called one by one (``exact=True``);
``exact=False`` makes one batched call (faster; a trial is then a statistical twin only).

A trial that diverges stops with its ``diverged`` message and its arrays cut where it
diverged, as in :func:`run_autonomous`; the others go on.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .._stop import check_stop
from ..control.hybrid import HybridController
from ..dynamics.batch import BatchPlant
from ..dynamics.model import RobotModel
from ..dynamics.whiteboard import Whiteboard
from ..errors import InvalidInput
from ..presets import ControlGains
from ..recording import Demonstration
from ..run_settings import RunSettings
from ..state import N_JOINTS, OMEGA, STATE_DIM, TAU, THETA, USED_JOINTS, arm_state
from .runtime import AutonomousRun, _LowerLayerPartner
from .trial import trial_setup
from .upper_layer import ReplayedUpperLayer

__all__ = ["evaluate_batch", "run_batch"]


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
    """:func:`~efb_pin.hierarchy.runtime.run_autonomous` for every seed of ``seeds``, the
    trials run in lockstep; returns one :class:`~efb_pin.hierarchy.runtime.AutonomousRun` per
    seed, in order, each what ``run_autonomous(lower, recording, settings, seed)`` returns.

    Args:
        lower, recording, settings, robot, board, gains, substeps: as for ``run_autonomous``.
        seeds: The trials' seeds (ints >= 0; repeats allowed).
        exact: Keep each trial the bitwise twin of its sequential run (see the module
            docstring; it matters for the LSTM only).
        aba: ``"loop"`` (the bits of the single plant) or ``"parallel"`` (Pinocchio's
            ``abaInParallel``; see :class:`~efb_pin.dynamics.batch.BatchPlant`).

    The network runs on one torch thread (restored afterwards), as in ``run_autonomous``.
    """
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _run_batch(lower, recording, settings, seeds, robot, board, gains, substeps,
                          exact, aba)
    finally:
        torch.set_num_threads(threads)


class _Row:
    """A trial's view of the batched network for its ErrorFeedback's ``two_pass`` first call:
    ``step`` hands back that trial's row of the batched first pass (the recurrent state is
    untouched by it, as the feedback's get_state/step/set_state leaves it)."""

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


class _Arm:
    """A trial's arm as an episode's hand sees it (``arms[0].plant.q``): for the push."""

    def __init__(self, q: np.ndarray):
        self.plant = self
        self.q = q


def _run_batch(lower, recording, settings, seeds, robot, board, gains, substeps, exact, aba):
    seeds = list(seeds)
    if not seeds:
        raise InvalidInput("seeds must hold at least one seed")
    setup = trial_setup(lower, recording, settings, robot, board, gains, substeps)
    starts = [setup.start(seed) for seed in seeds]
    robot, gains, stride, up, push = setup.robot, setup.gains, setup.stride, setup.upper, setup.push
    shared = _SharedUpper(up)
    fbs = [setup.feedback() for _ in seeds]
    for fb in fbs:
        fb.upper = shared
    used = list(USED_JOINTS)
    T, n = len(recording), len(seeds)
    plant = BatchPlant(robot, setup.board, np.array([q for q, _ in starts]),
                       [s for _, s in starts], dt=gains.dt, substeps=setup.substeps,
                       angle_noise=settings.angle_noise, aba=aba)
    control = HybridController(robot, gains, plant.measure())

    # the partner: the leader state the network predicts, interpolated between its calls
    start = _LowerLayerPartner(lower, fbs[0], up, stride, settings.command)
    l_prev = np.repeat(start.l_prev[None], n, axis=0)
    l_next = l_prev.copy()
    interpolate = start.interpolate
    keys = _LowerLayerPartner.KEYS
    calls = [{key: [] for key in keys} for _ in seeds]
    lower.reset()
    for fb in fbs:
        fb.reset()
    states = None  # the LSTM rows' recurrent states
    two_pass = settings.reading == "two_pass" and fbs[0].active

    sensed = np.zeros((3, T, n, N_JOINTS))  # theta, omega, tau of every trial, every tick
    command = np.zeros((T, n, STATE_DIM))
    length = np.zeros(n, dtype=np.int64)  # rows written per trial
    rows = plant.rows  # the trials still running, in the order of the batch arrays
    k_call = 0
    for k in range(T):
        s = control.sense(plant.measure())
        sensed[0, k, rows], sensed[1, k, rows], sensed[2, k, rows] = s.theta, s.omega, s.tau
        length[rows] = k + 1
        if k % stride == 0:
            check_stop()  # once per network step: a signal's stop (efb_pin._stop)
            j = k // stride
            f_j = arm_state(s)
            first = None
            if two_pass:
                target = np.repeat(up.target(j)[None], len(rows), axis=0)
                first = lower.step_batch(f_j, target, states, exact)
            steps = [fbs[r].lower_input(j, f_j[i], None if first is None else
                                        _Row(first[0][i], first[1][i]))
                     for i, r in enumerate(rows)]
            f_in = np.array([st.f_in for st in steps])
            f_hat, l_hat, states = lower.step_batch(f_j, f_in, states, exact)
            for i, (r, st) in enumerate(zip(rows, steps)):
                fbs[r].observe(f_hat[i])
                for key, val in zip(keys, (j, k, f_j[i], st.target, st.reference,
                                           st.prediction, st.correction, st.f_in, f_hat[i])):
                    calls[r][key].append(val)
            l_prev = l_next if interpolate else l_hat
            l_next = l_hat
            k_call = k
        if interpolate and stride > 1:
            w = (k - k_call) / stride
            cmd = (1.0 - w) * l_prev + w * l_next
        else:
            cmd = l_next
        command[k, rows] = cmd
        partner = np.zeros((3, len(rows), N_JOINTS))
        for c, part in enumerate((THETA, OMEGA, TAU)):
            partner[c][:, used] = cmd[:, part]
        tau_ref = control.command(partner[0], partner[1], partner[2])
        ext = None
        if push is not None and push.k0 <= k < push.k1:
            ext = np.array([push(k, (_Arm(q),))[0] for q in plant.q])
        stopped = plant.step(tau_ref, ext)
        if len(stopped):
            keep = ~np.isin(rows, stopped)
            control.select(keep)
            l_prev, l_next = l_prev[keep], l_next[keep]
            if states is not None:
                states = [st for st, kept in zip(states, keep) if kept]
            rows = plant.rows
            if not len(rows):
                break

    runs = []
    for i, seed in enumerate(seeds):
        m = int(length[i])
        xy, ink = plant.ink_trace(i)
        exc = plant.diverged[i]
        runs.append(AutonomousRun(
            theta=sensed[0, :m, i].copy(), omega=sensed[1, :m, i].copy(),
            tau=sensed[2, :m, i].copy(), command=command[:m, i].copy(), pen_xy=xy, ink=ink,
            calls={key: np.array(v) for key, v in calls[i].items()},
            settings=settings, seed=int(seed), timing=setup.timing,
            diverged=None if exc is None else str(exc), length=T,
            extra={"push_window_s": list(push.window) if push is not None else None},
        ))
    return runs


def evaluate_batch(
    lower,
    recording: Demonstration,
    settings: RunSettings = RunSettings(),  # noqa: B008 - frozen, never mutated
    trials: int = 5,
    seed: int = 0,
    batch: int = 64,
    exact: bool = True,
):
    """:func:`~efb_pin.evaluation.trials.evaluate` with the trials run ``batch`` at a time by
    :func:`run_batch`: the same :class:`~efb_pin.evaluation.trials.Evaluation` (seeds seed,
    seed + 1, ...)."""
    from ..evaluation.metrics import summarize
    from ..evaluation.trials import Evaluation, trial_metrics

    from .._checks import MAX_TRIALS, check_int

    # MAX_TRIALS: the lockstep batch holds every trial's records at once (efb_pin._checks)
    trials = check_int(trials, "trials", 1, MAX_TRIALS)
    batch = check_int(batch, "batch", 1, MAX_TRIALS)
    rows, first, run = [], None, None
    for start in range(0, trials, batch):
        seeds = list(range(seed + start, seed + min(start + batch, trials)))
        for run in run_batch(lower, recording, settings, seeds, exact=exact):
            rows.append(trial_metrics(run, recording, lower))
            first = first or run
    return Evaluation(rows, summarize(rows), run, settings, first)
