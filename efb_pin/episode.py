"""The 500 Hz tick: the one loop every simulated run of efb_pin goes through.

An :class:`Episode` steps its :class:`Arm` s (a :class:`~efb_pin.dynamics.plant.Plant` and
the :class:`~efb_pin.control.hybrid.HybridController` that drives it) together, one control
period (2 ms) per :meth:`Episode.tick`:

1. **record** what the boards did over the last period (:meth:`Recorder.begin`);
2. **hand** — external torques, e.g. the simulated person's hand on the leader;
3. **sense** — each arm's encoders are read and its controller updates its
   pseudo-derivative, DOB and RFOB;
4. **partner** — each controller is given its partner's state: in bilateral control the
   other arm's (:meth:`~efb_pin.control.bilateral.BilateralController.partners`), in
   autonomous operation the leader state the lower layer predicts;
5. **command** — each controller's hybrid law gives the reference torque τ_ref;
6. **plant step** — each plant advances one period under τ_ref (and its external torque).

A :class:`Recorder` keeps what was sensed and commanded, row k = time k·dt; a
:class:`TimingRecorder` records the same and adds up the wall time of each phase (the
benchmarks time the library's tick this way). :func:`bilateral_episode` builds the leader and
follower of a demonstration (:mod:`efb_pin.collect`), :func:`follower_episode` the
follower of an autonomous run (:mod:`efb_pin.hierarchy.runtime`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from time import perf_counter

import numpy as np

from ._checks import check_instance, check_int, check_items, short_repr
from ._stop import check_stop
from .control.bilateral import BilateralController
from .control.hybrid import HybridController
from .dynamics.model import RobotModel
from .dynamics.plant import MAX_PLANT_SEED, Plant
from .dynamics.whiteboard import Whiteboard
from .errors import InvalidInput
from .presets import CRANE_X7_RIG, ControlGains
from .state import N_JOINTS, ArmState

__all__ = [
    "PHASES",
    "Arm",
    "Episode",
    "Recorder",
    "TimingRecorder",
    "bilateral_episode",
    "follower_episode",
]

PHASES = ("recording", "hand", "encoders", "observers", "partner", "control law", "plant steps")
"""The phases of a tick, as a :class:`TimingRecorder` names them."""

#: Partner rule: (tick k, the arms' sensed states) -> the state each arm is steered toward.
Partners = Callable[[int, Sequence[ArmState]], Sequence[ArmState]]
#: External torques: (tick k, the arms) -> one joint torque [N·m] (nv,) or None per arm.
Hand = Callable[[int, tuple["Arm", ...]], Sequence[np.ndarray | None]]


class Arm:
    """One arm of an episode: a name ("leader", "follower"), its plant and its controller."""

    __slots__ = ("name", "plant", "controller")

    def __init__(self, name: str, plant: Plant, controller: HybridController):
        self.name = name
        self.plant = plant
        self.controller = controller

    def __repr__(self) -> str:
        return f"Arm({self.name!r}, t={self.plant.t:.3f} s)"


class Recorder:
    """What an episode sensed and commanded, one row per tick (row k: time k·dt).

    Args:
        names: The arms' names, in the episode's order.
        board: Name of the arm whose board contact is recorded, or None.
        partners: Also record the state each arm's controller was steered toward.
        nv: Joints per arm.

    Arrays, by key (``recorder[key]``; :meth:`rows` gives the rows written so far):

    * ``<arm>/theta``, ``<arm>/omega``, ``<arm>/tau``: what the arm's controller sensed at
      k·dt (encoder angles [rad], pseudo-derivative [rad/s], RFOB torque [N·m]), (·, nv);
    * ``<arm>/tau_ref``: the reference torque it commanded then [N·m], (·, nv);
    * with ``partners``: ``<arm>/partner_theta``, ``/partner_omega``, ``/partner_tau``;
    * with ``board``: ``board_force`` (·, 3), the board's force on the pen tip averaged over
      the period ending at k·dt, world [N]; ``pen_tip`` (·, 3), the pen tip at k·dt, world
      [m]; ``ink`` (·,) bool, whether the pen inked over that period.

    :meth:`Episode.run` makes room for the ticks it runs (:meth:`reserve`); :attr:`n` counts
    the rows written (a tick whose plant step fails still has its sensed and commanded row).
    """

    _SENSED = ("theta", "omega", "tau")

    def __init__(
        self,
        names: Sequence[str],
        board: str | None = None,
        partners: bool = False,
        nv: int = N_JOINTS,
    ):
        if (isinstance(names, (str, bytes)) or not hasattr(names, "__iter__")
                or not all(isinstance(n, str) and n for n in names)):
            raise InvalidInput(f"names must be a tuple of arm names (str), e.g. ('leader', "
                               f"'follower'), got {short_repr(names)}")
        nv = check_int(nv, "nv", 1, 64)
        self.names = tuple(names)
        if board is not None and board not in self.names:
            raise InvalidInput(f"board={board!r} is not one of the arms {list(self.names)}")
        self.n = 0
        self.arrays: dict[str, np.ndarray] = {}
        for name in self.names:
            for key in (*self._SENSED, "tau_ref"):
                self.arrays[f"{name}/{key}"] = np.zeros((0, nv))
            if partners:
                for key in self._SENSED:
                    self.arrays[f"{name}/partner_{key}"] = np.zeros((0, nv))
        self._board = None if board is None else self.names.index(board)
        if board is not None:
            self.arrays.update(
                board_force=np.zeros((0, 3)), pen_tip=np.zeros((0, 3)), ink=np.zeros(0, dtype=bool)
            )
        self._partners_kept = partners
        self._bind()

    @property
    def capacity(self) -> int:
        """Rows the arrays hold."""
        return len(next(iter(self.arrays.values()))) if self.arrays else 0

    def reserve(self, n_steps: int) -> None:
        """Make room for ``n_steps`` rows; what is recorded stays."""
        if n_steps <= self.capacity:
            return
        for key, arr in self.arrays.items():
            grown = np.zeros((n_steps, *arr.shape[1:]), dtype=arr.dtype)
            grown[: len(arr)] = arr
            self.arrays[key] = grown
        self._bind()

    def _bind(self) -> None:
        """Look up once the arrays each tick writes into."""
        a = self.arrays
        self._sensed = [tuple(a[f"{n}/{k}"] for k in self._SENSED) for n in self.names]
        self._commanded = [a[f"{n}/tau_ref"] for n in self.names]
        self._partners = (
            [tuple(a[f"{n}/partner_{k}"] for k in self._SENSED) for n in self.names]
            if self._partners_kept
            else None
        )
        self._force, self._tip, self._ink = a.get("board_force"), a.get("pen_tip"), a.get("ink")

    def __getitem__(self, key: str) -> np.ndarray:
        return self.arrays[key]

    def rows(self, key: str) -> np.ndarray:
        """The rows of ``key`` written so far, (n, ...)."""
        return self.arrays[key][: self.n]

    # --- called by Episode.tick
    def begin(self, k: int, arms: tuple[Arm, ...]) -> None:
        """Start of tick k: the board's signals of the period that ended at k·dt."""
        if self._board is not None:
            plant = arms[self._board].plant
            self._force[k] = plant.contact_force
            self._tip[k] = plant.pen_position
            self._ink[k] = plant.inking

    def sensed(self, k: int, states: Sequence[ArmState]) -> None:
        """What each arm's controller sensed at k·dt."""
        for (theta, omega, tau), s in zip(self._sensed, states):
            theta[k], omega[k], tau[k] = s.theta, s.omega, s.tau
        self.n = k + 1

    def commanded(
        self, k: int, partners: Sequence[ArmState], tau_refs: Sequence[np.ndarray]
    ) -> None:
        """The partner states and the reference torques of tick k."""
        for tau_ref, t in zip(self._commanded, tau_refs):
            tau_ref[k] = t
        if self._partners is not None:
            for (theta, omega, tau), p in zip(self._partners, partners):
                theta[k], omega[k], tau[k] = p.theta, p.omega, p.tau

    def phase(self, name: str) -> None:
        """End of a phase of the tick (see :data:`PHASES`); timed by :class:`TimingRecorder`."""


class TimingRecorder(Recorder):
    """A :class:`Recorder` that also adds up the wall time of each phase of the tick.

    :attr:`seconds` maps each name of :data:`PHASES` to its total [s]; the recording
    itself is timed as ``"recording"``. The timers cost about a microsecond a tick, which
    falls between the phases (the loop's own overhead) and is left out of every phase.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.seconds = dict.fromkeys(PHASES, 0.0)
        self._t = 0.0
        self._first: float | None = None

    @property
    def wall(self) -> float:
        """Wall time from the start of the first tick to the end of the last [s]."""
        return 0.0 if self._first is None else self._t - self._first

    def phase(self, name: str) -> None:
        t = perf_counter()
        self.seconds[name] += t - self._t
        self._t = t

    def begin(self, k, arms):
        self._t = perf_counter()
        if self._first is None:
            self._first = self._t
        super().begin(k, arms)
        self.phase("recording")

    def sensed(self, k, states):
        super().sensed(k, states)
        self.phase("recording")

    def commanded(self, k, partners, tau_refs):
        super().commanded(k, partners, tau_refs)
        self.phase("recording")


class _Unrecorded(Recorder):
    """The recorder of an episode given none: keeps nothing."""

    def reserve(self, n_steps):
        pass

    def begin(self, k, arms):
        pass

    def sensed(self, k, states):
        self.n = k + 1

    def commanded(self, k, partners, tau_refs):
        pass


class Episode:
    """Arms stepped together at the control period, every tick recorded.

    Args:
        arms: The arms, each with its plant and controller (all at the same ``dt``).
        partners: The partner rule: the state each arm's controller is steered toward.
        hand: External joint torques per arm, or None.
        recorder: Where the ticks are recorded (default: nowhere).
    """

    def __init__(
        self,
        arms: Sequence[Arm],
        partners: Partners,
        hand: Hand | None = None,
        recorder: Recorder | None = None,
    ):
        self.arms = tuple(check_items(arms, "arms", Arm))
        for what, fn in (("partners", partners), ("hand", hand)):
            if not callable(fn) and not (what == "hand" and fn is None):
                raise InvalidInput(f"{what} must be a callable (k, ...), got {short_repr(fn)}")
        check_instance(recorder, "recorder", Recorder, none=True)
        if not self.arms:
            raise InvalidInput("an Episode needs at least one Arm")
        dts = {arm.plant.dt for arm in self.arms} | {arm.controller.gains.dt for arm in self.arms}
        if len(dts) != 1:
            raise InvalidInput(
                f"the arms' plants and controllers run at different periods {sorted(dts)} s"
            )
        self.dt = dts.pop()
        self.partners = partners
        self.hand = hand
        self.recorder = recorder if recorder is not None else _Unrecorded(())
        names = tuple(arm.name for arm in self.arms)
        if recorder is not None and recorder.names != names:
            raise InvalidInput(
                f"the recorder is for arms {list(recorder.names)}, the episode has {list(names)}"
            )
        self.k = 0
        # the tick's calls, looked up once (the tick runs 500 times a simulated second)
        self._measure = [arm.plant.measure for arm in self.arms]
        self._sense = [arm.controller.sense for arm in self.arms]
        self._command = [arm.controller.command for arm in self.arms]
        self._step = [arm.plant.step for arm in self.arms]
        self._no_hand = (None,) * len(self.arms)

    def __getitem__(self, name: str) -> Arm:
        """The arm called ``name``."""
        for arm in self.arms:
            if arm.name == name:
                return arm
        raise KeyError(f"no arm {name!r}; the arms are {[a.name for a in self.arms]}")

    @property
    def t(self) -> float:
        """Simulated time [s]."""
        return self.k * self.dt

    def tick(self) -> None:
        """One control period for every arm (sense → partner → command → plant step), recorded.

        Raises :class:`~efb_pin.errors.SimulationDiverged` from a plant step; the tick's
        sensed and commanded row is recorded before the plants step. The recorder must
        have room for the row: :meth:`run` makes it (or call ``recorder.reserve``).
        """
        k, arms, rec = self.k, self.arms, self.recorder
        rec.begin(k, arms)
        tau_ext = self.hand(k, arms) if self.hand is not None else self._no_hand
        rec.phase("hand")
        thetas = [measure() for measure in self._measure]
        rec.phase("encoders")
        states = [sense(theta) for sense, theta in zip(self._sense, thetas)]
        rec.phase("observers")
        rec.sensed(k, states)
        partners = self.partners(k, states)
        rec.phase("partner")
        tau_refs = [command(p.theta, p.omega, p.tau) for command, p in zip(self._command, partners)]
        rec.phase("control law")
        rec.commanded(k, partners, tau_refs)
        for step, tau_ref, ext in zip(self._step, tau_refs, tau_ext):
            step(tau_ref, ext)
        rec.phase("plant steps")
        self.k = k + 1

    def run(self, n_steps: int) -> Episode:
        """``n_steps`` ticks (the recorder first makes room for them); returns the episode."""
        n_steps = int(n_steps)
        self.recorder.reserve(self.k + n_steps)
        tick = self.tick
        for i in range(n_steps):
            if not i & 255:  # every 0.5 s of simulated time: a signal's stop (efb_pin._stop)
                check_stop()
            tick()
        return self


def _is_int(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _check_episode_args(robot, gains, seed, recorder, plant_seed) -> None:
    """The checks :class:`Plant` does not do itself (its own come first otherwise: a seed
    of the wrong type would end in a TypeError before them)."""
    check_instance(robot, "robot", RobotModel, hint="; e.g. load_crane_x7()")
    check_instance(gains, "gains", ControlGains, hint="; e.g. CRANE_X7_RIG")
    check_instance(recorder, "recorder", Recorder, none=True)
    if not _is_int(seed) or not 0 <= plant_seed <= MAX_PLANT_SEED:
        top = MAX_PLANT_SEED if plant_seed is seed else (MAX_PLANT_SEED - 1) // 2
        raise InvalidInput(f"seed={short_repr(seed)} must be an int from 0 to {top} (the plants' "
                           "seeds must fit 2**63 - 1)")


def bilateral_episode(
    robot: RobotModel,
    board: Whiteboard | None,
    gains: ControlGains = CRANE_X7_RIG,
    q0: np.ndarray | None = None,
    seed: int = 0,
    substeps: int = 2,
    angle_noise: float = 0.0,
    operator=None,
    recorder: Recorder | None = None,
) -> Episode:
    """A leader and a follower under 4-channel bilateral control, the person's hand on the leader.

    Args:
        robot: The arm model (both arms are the same robot).
        board: The follower's whiteboard (the leader has none).
        gains: Controller gains of both arms.
        q0: Initial joint angles of both arms [rad], (7,) (default: the writing pose).
        seed: Seeds the encoders: leader ``2 seed``, follower ``2 seed + 1``.
        substeps: Plant integration substeps per control period.
        angle_noise: Encoder noise std [rad].
        operator: The hand on the leader: an object with ``torque(k, q, v, follower_tip)``
            (a :class:`~efb_pin.operator.hand.SimulatedOperator`) that sees the leader's true
            joint state and the follower's pen tip, or None for no hand.
        recorder: Records the ticks (arms ``"leader"``, ``"follower"``).
    """
    _check_episode_args(robot, gains, seed, recorder, 2 * seed + 1 if _is_int(seed) else seed)
    leader = Plant(robot, None, dt=gains.dt, substeps=substeps, q0=q0, seed=2 * seed,
                   angle_noise=angle_noise)
    follower = Plant(robot, board, dt=gains.dt, substeps=substeps, q0=q0, seed=2 * seed + 1,
                     angle_noise=angle_noise)
    control = BilateralController(robot, gains, leader.measure(), follower.measure())
    arms = (Arm("leader", leader, control.leader), Arm("follower", follower, control.follower))
    hand = None
    if operator is not None:
        torque = operator.torque

        def hand(k: int, arms: tuple[Arm, ...]) -> tuple[np.ndarray, None]:
            lp, fp = arms[0].plant, arms[1].plant
            return torque(k, lp.q, lp.v, fp.pen_position), None

    return Episode(arms, control.partners, hand, recorder)


def follower_episode(
    robot: RobotModel,
    board: Whiteboard | None,
    partners: Partners,
    gains: ControlGains = CRANE_X7_RIG,
    q0: np.ndarray | None = None,
    seed: int = 0,
    substeps: int = 2,
    angle_noise: float = 0.0,
    recorder: Recorder | None = None,
) -> Episode:
    """One follower under hybrid control, steered by ``partners`` (e.g. the lower layer).

    Args are those of :func:`bilateral_episode`; ``seed`` seeds the follower's encoders and
    the arm is called ``"follower"``.
    """
    _check_episode_args(robot, gains, seed, recorder, seed)
    if not callable(partners):
        raise InvalidInput(f"partners must be a callable partners(k, states) -> states, got "
                           f"{short_repr(partners)}")
    plant = Plant(robot, board, dt=gains.dt, substeps=substeps, q0=q0, seed=seed,
                  angle_noise=angle_noise)
    control = HybridController(robot, gains, plant.measure())
    return Episode((Arm("follower", plant, control),), partners, None, recorder)
