"""The writing task as a Gymnasium environment: any policy on the paper's plant.

One :meth:`CharacterWritingEnv.step` is one network step of the paper (20 ms): the policy's
action is the follower's command l̂(j+1) for the next network step, and the follower runs the
10 ticks (2 ms each) of the 500 Hz loop under hybrid control with its DOB and RFOB, through
the tick every autonomous run goes through (:meth:`efb_pin.episode.Episode.sense` and
:meth:`~efb_pin.episode.Episode.act`, the halves of :meth:`~efb_pin.episode.Episode.tick`)
and with the runtime's own pieces: the trial's set-up and faults
(:func:`~efb_pin.hierarchy.trial.trial_setup`), its initial pose and plant seed
(``TrialSetup.start``), the command interpolated over the 10 ticks
(:class:`~efb_pin.hierarchy.partner.LeaderCommand`), the followers
(:func:`~efb_pin.episode.follower_trials`) and the run they make
(:func:`~efb_pin.hierarchy.runtime.recorded_run`). So an episode driven by the lower layer
(:class:`~efb_pin.gym.policies.LowerLayerPolicy`) is, to the bit, ``run_autonomous`` of the
same seed.

Spaces (float64; every state is [θ, θ̇, τ] of the six used joints J1 J2 J4 J5 J6 J7, in
[rad, rad/s, N·m]):

* action, ``Box((18,))``: l̂(j+1), the leader state the follower is steered toward. Bounds:
  the joints' angle limits, ± the plant's divergence speed (50 rad/s), ± the joints' torque
  limits, of the robot given, else of the rig the recording was made on (its
  ``meta['robot']``; a character's own recording is the default rig's), and set anew when
  a reset's options change them. An action outside them is clipped; ``info["clipped"]``
  counts the steps whose action was.
* observation, ``Dict``: ``agent_pos`` (18,) the follower's state sensed at the network
  step (f_j); ``upper_target`` (18,) the upper layer's held target f_upper(k+10) (H and R
  from the settings, default the paper's 10, 10); ``upper_next`` (18,) its state one network
  step ahead, f_upper(k+1); with ``pen=True`` ``pen`` (3,) the pen tip on the board
  [x, y in m, board frame] and whether it inks (1.0) or not (0.0).

Reward: −Σ over the six joints of (θ − θ_upper)² [rad²], the follower's sensed angles after
the step against the upper layer's at that network step (replace it with a wrapper).
``terminated`` when the plant diverges; ``truncated`` at the end of the upper layer's
recording (ceil(T / 10) steps for T samples). The last observation is the state sensed at
the episode's last tick. At the end ``info`` holds the paper's metrics of the episode
(``iou_2mm``, ``iou_4mm``, ``distance_mm``, ``angular_mse``, ``diverged``;
:func:`~efb_pin.evaluation.trials.trial_metrics`), ``is_success`` (IoU at a 2 mm pen at
least :data:`SUCCESS_IOU` and no divergence) and the :class:`~efb_pin.hierarchy.runtime.
AutonomousRun` (``info["run"]``).

Options (constructor arguments, or ``reset(options=...)`` for the next episodes): the
character, the upper layer's recording (``recording``, or a ``character`` recorded with
``collection_seed`` and ``index``), the robot rig (``gains``, ``substeps``), and every
:class:`~efb_pin.run_settings.RunSettings` field about the world (:data:`WORLD_FIELDS`: the
upper timing, the command's interpolation, the noise, the faults), by name or as
``settings``. The feedback's fields are the policy's (:mod:`efb_pin.gym.policies`).

Seeding: ``reset(seed=s)`` runs the trial of seed ``s`` (encoder offsets and noise, the
initial-pose perturbation), as ``run_autonomous(..., seed=s)``; ``reset()`` draws the next
trial's seed from ``self.np_random``.
"""

from __future__ import annotations

import functools

import gymnasium
import numpy as np
from gymnasium import spaces

from ..collect import record_demonstration
from ..dynamics.kinematics import pen_positions
from ..dynamics.model import RobotModel, get_rig
from ..episode import BatchRecorder, follower_trials
from ..errors import InvalidInput
from ..evaluation.drawing import Canvas, ink_polylines, rasterize
from ..evaluation.trials import trial_metrics
from ..hierarchy.partner import LeaderCommand
from ..hierarchy.runtime import AutonomousRun, recorded_run
from ..hierarchy.trial import recorded_rig, trial_setup
from ..operator.characters import check_char
from ..recording import Demonstration
from ..run_settings import RunSettings
from ..state import STATE_DIM, THETA, USED_JOINTS, arm_state

__all__ = ["METRIC_KEYS", "SUCCESS_IOU", "UPPER_INDEX", "WORLD_FIELDS", "CharacterWritingEnv",
           "WritingTrials", "action_space", "is_success", "observation_space"]

SUCCESS_IOU = 0.4
"""``info["is_success"]``: IoU against the upper layer's drawing at a 2 mm pen of at least
this, and no divergence: a legible character, between what the paper's MLP writes on 'A'
on average without the error feedback and with it (README's main table)."""

UPPER_INDEX = 100
"""The demonstration index of a character's default upper-layer recording: the study's
(``efb_pin.study.store.UPPER_INDEX``, never a training demonstration), so that the default
recording is the one ``efb-pin run`` replays."""

WORLD_FIELDS = ("horizon", "refresh", "command", "angle_noise", "init_noise", "push_force",
                "push_time", "push_duration", "push_angle", "board_offset", "torque_scale")
"""The :class:`~efb_pin.run_settings.RunSettings` fields the environment takes: the world,
not the policy (``feedback``, ``reading`` and ``law`` are the policy's)."""

METRIC_KEYS = ("iou_2mm", "iou_4mm", "distance_mm", "angular_mse", "diverged")
"""The paper's metrics in ``info`` at an episode's end."""

_OPTIONS = ("character", "recording", "collection_seed", "index", "settings", "robot",
            "board", "gains", "substeps", *WORLD_FIELDS)


def is_success(metrics: dict, iou: float = SUCCESS_IOU) -> bool:
    """The episode's ``info["is_success"]``: a trial that did not diverge and whose IoU at
    a 2 mm pen reaches ``iou`` (:data:`SUCCESS_IOU`); ``metrics`` as from ``trial_metrics``."""
    return bool(metrics["diverged"] is None and metrics["iou_2mm"] is not None
                and metrics["iou_2mm"] >= iou)


@functools.lru_cache(maxsize=16)
def _recorded(char: str, seed: int, index: int) -> Demonstration:
    """A character's bilateral demonstration, recorded once per process (a few seconds)."""
    return record_demonstration(char, seed, index)


def world_settings(settings: RunSettings | None = None, **fields) -> RunSettings:
    """The world's settings: ``settings``' :data:`WORLD_FIELDS` (default RunSettings'),
    overridden by ``fields``, with the feedback off (the policy's business)."""
    if settings is not None and not isinstance(settings, RunSettings):
        raise InvalidInput(f"settings must be a RunSettings, got {type(settings).__name__}")
    base = settings or RunSettings()
    unknown = sorted(set(fields) - set(WORLD_FIELDS))
    if unknown:
        raise InvalidInput(f"unknown world settings {unknown}; valid: {list(WORLD_FIELDS)}")
    kw = {name: getattr(base, name) for name in WORLD_FIELDS} | fields
    return RunSettings(feedback=False, **kw)


def action_space(robot: RobotModel, max_speed: float = 50.0) -> spaces.Box:
    """l̂(j+1), (18,): angle limits [rad], ± ``max_speed`` [rad/s], ± torque limits [N·m]."""
    used = list(USED_JOINTS)
    lim = np.asarray(robot.torque_limit, dtype=np.float64)[used]
    low = np.concatenate([robot.q_min[used], np.full(len(used), -max_speed), -lim])
    high = np.concatenate([robot.q_max[used], np.full(len(used), max_speed), lim])
    return spaces.Box(low, high, dtype=np.float64)


def observation_space(pen: bool = True) -> spaces.Dict:
    """The observation's space (see the module docstring)."""
    state = spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float64)
    d = {"agent_pos": state, "upper_target": state, "upper_next": state}
    if pen:
        d["pen"] = spaces.Box(-np.inf, np.inf, (3,), np.float64)
    return spaces.Dict(d)


class _ActionPartner:
    """The episode's partner rule: at each network step the pending actions become the
    command l̂(j+1) of the running trials (a :class:`LeaderCommand`)."""

    def __init__(self, command: LeaderCommand, stride: int):
        self.command, self.stride = command, stride
        self.pending: np.ndarray | None = None  # (b, 18), the running trials' actions

    def __call__(self, k, states):
        (s,) = states
        if k % self.stride == 0:
            self.command.update(k, self.pending)
        return (self.command.at(k, s.theta.ndim == 1),)

    def select(self, keep: np.ndarray) -> None:
        self.command.select(keep)


class WritingTrials:
    """B trials of the writing task in lockstep, one network step at a time: the engine of
    :class:`CharacterWritingEnv` (B = 1, the single plant: ``run_autonomous``'s bits) and of
    the vector environment (:mod:`efb_pin.gym.vector`, the batched plant; each row the bits
    of its trial alone with ``aba="loop"``).

    Args:
        recording: the upper layer's recording.  settings: the world's settings.
        seeds: the trials' seeds.  robot, board, gains, substeps: the rig (default: the
            recording's).  pen: observe the pen.  aba: the batched plant's ABA.

    Attributes:
        j: network steps taken.  n_steps: network steps of an episode.  done: per trial,
        whether it ended (diverged, or the recording's end).
    """

    def __init__(self, recording: Demonstration, settings: RunSettings, seeds, robot=None,
                 board=None, gains=None, substeps=None, pen: bool = True, aba: str = "loop"):
        self.recording, self.settings, self.pen = recording, settings, bool(pen)
        self.seeds = [int(s) for s in seeds]
        setup = self.setup = trial_setup(None, recording, settings, robot, board, gains,
                                         substeps)
        starts = [setup.start(seed) for seed in self.seeds]
        n = self.n = len(self.seeds)
        self.stride, self.T = setup.stride, len(recording)
        self.n_steps = len(setup.upper)
        self.partner = _ActionPartner(
            LeaderCommand.from_upper(setup.upper, n, setup.stride, settings.command),
            setup.stride)
        self.rec = BatchRecorder(("follower",), n, partners=True, nv=setup.robot.nv)
        self.episode = follower_trials(setup.robot, setup.board, self.partner, setup.gains,
                                       np.array([q for q, _ in starts]),
                                       [s for _, s in starts], substeps=setup.substeps,
                                       angle_noise=settings.angle_noise, aba=aba,
                                       recorder=self.rec)
        if setup.push is not None:
            self.episode.hand = setup.push
        self.rec.reserve(self.T)
        self.plant = self.episode["follower"].plant
        self.j = 0
        self.done = np.zeros(n, dtype=bool)
        self.f = np.zeros((n, STATE_DIM))  # each trial's last sensed state
        self._states = self.episode.sense()
        self._sensed()

    def _sensed(self) -> None:
        """Keep the running trials' state just sensed."""
        f = arm_state(self._states[0])
        self.f[self.plant.rows] = f

    def _last_recorded(self, rows) -> None:
        """The trials ``rows``' last recorded sensed state (a diverged or finished trial's
        last observation)."""
        used = list(USED_JOINTS)
        for b in rows:
            m = int(self.rec.lengths["follower"][b])
            parts = [self.rec[f"follower/{key}"][m - 1, b, used] for key in ("theta", "omega", "tau")]
            self.f[b] = np.concatenate(parts)

    def observation(self) -> dict:
        """Every trial's observation, each key (B, dim)."""
        up = self.setup.upper
        obs = {"agent_pos": self.f.copy(),
               "upper_target": np.repeat(up.target(self.j)[None], self.n, axis=0),
               "upper_next": np.repeat(up.state(self.j + 1)[None], self.n, axis=0)}
        if self.pen:
            obs["pen"] = self._pen()
        return obs

    def _pen(self) -> np.ndarray:
        out = np.zeros((self.n, 3))
        board, rows = self.setup.board, self.plant.rows
        if len(rows):
            q = np.asarray(self.plant.q).reshape(len(rows), -1)
            out[rows, :2] = board.to_board(pen_positions(self.setup.robot, q))
            # the batched plant's normal forces, or the single plant's (PlantRows holds it)
            plant = getattr(self.plant, "plant", self.plant)
            out[rows, 2] = np.asarray(plant.normal_force) > board.ink_threshold
        return out

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One network step of every running trial under ``actions`` (B, 18) (already in
        bounds); returns (reward (B,), terminated (B,), truncated (B,)); a trial that had
        ended before gets 0 and neither flag."""
        ep, rows = self.episode, self.plant.rows
        was_running = ~self.done
        self.partner.pending = np.asarray(actions, dtype=np.float64)[rows]
        end = min(self.stride * (self.j + 1), self.T)
        ep.act(self._states)  # the network step's tick: the actions enter here
        while ep.k < end and not ep.finished:
            ep.tick()
        self.j += 1
        diverged = np.array([d is not None for d in self.plant.diverged])
        at_end = ep.k >= self.T
        if not ep.finished and not at_end:
            self._states = ep.sense()
            self._sensed()
        ended = diverged | at_end
        self._last_recorded(np.flatnonzero(ended & was_running))
        terminated = diverged & was_running
        truncated = at_end & ~diverged & was_running
        self.done |= ended
        theta_up = self.setup.upper.state(self.j)[THETA]
        reward = -np.sum((self.f[:, THETA] - theta_up) ** 2, axis=1)
        reward[~was_running] = 0.0
        return reward, terminated, truncated

    def run(self, b: int) -> AutonomousRun:
        """Trial ``b`` as an :class:`AutonomousRun` (what ``run_autonomous`` returns)."""
        return recorded_run(self.rec, self.plant, b, self.seeds[b], self.settings,
                            self.setup.timing, self.T, self.setup.push)

    def metrics(self, b: int) -> tuple[AutonomousRun, dict]:
        """Trial ``b``'s run and its paper metrics (:func:`trial_metrics`; a recording
        without ink has no drawing to compare with: its metrics are None, but ``diverged``)."""
        run = self.run(b)
        if not np.any(self.recording.ink):
            return run, dict.fromkeys(METRIC_KEYS) | {"diverged": run.diverged}
        return run, trial_metrics(run, self.recording)

    def image(self, b: int = 0) -> np.ndarray:
        """Trial ``b``'s ink on the board so far over the upper layer's (grey), RGB uint8
        (H, W, 3), 0.5 mm a pixel, row 0 the board's top."""
        rec = self.recording
        ref = ink_polylines(rec.pen_xy, rec.ink)
        xy, ink = self.plant.ink_trace(b)
        pts = rec.pen_xy[rec.ink] if np.any(rec.ink) else rec.pen_xy
        lo, hi = (pts.min(axis=0), pts.max(axis=0)) if len(pts) else (np.zeros(2), np.zeros(2))
        canvas = Canvas(lo[0] - 0.01, hi[0] + 0.01, lo[1] - 0.01, hi[1] + 0.01, 2000.0)
        img = np.full((*canvas.shape, 3), 255, dtype=np.uint8)
        if ref:
            img[rasterize(ref, canvas)] = (200, 200, 200)
        drawn = ink_polylines(xy, ink)
        if drawn:
            img[rasterize(drawn, canvas)] = (0, 0, 0)
        return img


class CharacterWritingEnv(gymnasium.Env):
    """``efb_pin/CharacterWriting-v0``: the writing task, one network step a step (see the
    module docstring for the spaces, reward, ends, options and seeding).

    Args:
        character: the character to write (default "A"), its upper-layer recording made
            with ``collection_seed`` and ``index`` (default :data:`UPPER_INDEX`) ...
        recording: ... unless given (a :class:`~efb_pin.recording.Demonstration`).
        settings: a :class:`~efb_pin.run_settings.RunSettings` whose :data:`WORLD_FIELDS`
            are the world's; a field given by name overrides it (``push_force=5.0``).
        robot, board, gains, substeps: the rig (default: the recording's).
        pen: observe the pen.  render_mode: None or ``"rgb_array"`` (the board's ink).
        success_iou: the IoU at 2 mm of ``is_success`` (default :data:`SUCCESS_IOU`).
        metrics: score the episode at its end (``False`` leaves the metrics and
            ``is_success`` out of ``info``: the rasters of the IoU cost about 70 ms a
            trial, as much as some 50 steps).

    Attributes:
        config: the options of the coming episodes.  trials: the episode's
            :class:`WritingTrials` (after ``reset``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, character: str = "A", recording: Demonstration | None = None,
                 collection_seed: int = 0, index: int = UPPER_INDEX,
                 settings: RunSettings | None = None, robot: RobotModel | None = None,
                 board=None, gains=None, substeps: int | None = None, pen: bool = True,
                 render_mode: str | None = None, success_iou: float = SUCCESS_IOU,
                 metrics: bool = True, **world):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InvalidInput(f"render_mode={render_mode!r} is not valid; choose None or one of "
                               f"{self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.pen = bool(pen)
        self.success_iou = float(success_iou)
        self.metrics = bool(metrics)
        self.config = {"character": character, "recording": recording,
                        "collection_seed": collection_seed, "index": index,
                        "settings": world_settings(settings, **world), "robot": robot,
                        "board": board, "gains": gains, "substeps": substeps}
        self._check_config(self.config)
        self._bounds = None
        self._set_bounds(self.config)
        self.observation_space = observation_space(self.pen)
        self.trials: WritingTrials | None = None
        self._clipped = 0

    @staticmethod
    def _check_config(c: dict) -> None:
        if c["recording"] is None:
            c["character"] = check_char(c["character"])
        elif not isinstance(c["recording"], Demonstration):
            raise InvalidInput(f"recording must be a Demonstration, got "
                               f"{type(c['recording']).__name__}")

    def _set_bounds(self, c: dict) -> None:
        """The action space of the robot given, else of the model of the recording's rig, as
        the trials' (:func:`~efb_pin.hierarchy.trial.trial_setup`); built anew only when that
        robot or rig changes. A character's own recording is made on the default rig
        (:func:`_recorded`): its rig is known without recording it."""
        if c["robot"] is not None:
            source = c["robot"]
        else:
            source = recorded_rig(c["recording"]) if c["recording"] is not None else get_rig()
        if source is not self._bounds:
            robot = source if isinstance(source, RobotModel) else source.load()
            self.action_space = action_space(robot)
            self._bounds = source

    def recording(self) -> Demonstration:
        """The upper layer's recording of the coming episodes."""
        c = self.config
        if c["recording"] is not None:
            return c["recording"]
        return _recorded(c["character"], int(c["collection_seed"]), int(c["index"]))

    def configure(self, options: dict) -> None:
        """Set the options of the coming episodes (the keys ``reset(options=...)`` takes:
        those of the constructor); :attr:`config` holds them."""
        unknown = sorted(set(options) - set(_OPTIONS))
        if unknown:
            raise InvalidInput(f"unknown reset options {unknown}; valid: {list(_OPTIONS)}")
        c = dict(self.config)
        world = {k: options[k] for k in WORLD_FIELDS if k in options}
        if "settings" in options or world:
            c["settings"] = world_settings(options.get("settings", c["settings"]), **world)
        for key in ("character", "recording", "collection_seed", "index", "robot", "board",
                    "gains", "substeps"):
            if key in options:
                c[key] = options[key]
        if "character" in options and "recording" not in options:
            c["recording"] = None  # a character asks for its own recording
        self._check_config(c)
        self._set_bounds(c)  # a recording of another rig, or another robot: its limits
        self.config = c

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options:
            self.configure(dict(options))
        trial_seed = seed if seed is not None else int(self.np_random.integers(2**31))
        c = self.config
        self.trials = WritingTrials(self.recording(), c["settings"], [trial_seed], c["robot"],
                                    c["board"], c["gains"], c["substeps"], self.pen)
        self._clipped = 0
        return self._obs(), {"seed": trial_seed, "n_steps": self.trials.n_steps}

    def _obs(self) -> dict:
        return {k: v[0] for k, v in self.trials.observation().items()}

    def step(self, action):
        if self.trials is None:
            raise InvalidInput("call reset() before step()")
        if self.trials.done[0]:
            raise InvalidInput("the episode has ended: call reset()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (STATE_DIM,):
            raise InvalidInput(f"action must be l̂(j+1), shape ({STATE_DIM},), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise InvalidInput("action must be finite")
        box = self.action_space
        clipped = np.clip(a, box.low, box.high)
        self._clipped += int(np.any(clipped != a))
        reward, terminated, truncated = self.trials.step(clipped[None])
        info = {"clipped": self._clipped, "j": self.trials.j, "t": self.trials.episode.t}
        if (terminated[0] or truncated[0]) and not self.metrics:
            info["run"] = self.trials.run(0)
        elif terminated[0] or truncated[0]:
            run, m = self.trials.metrics(0)
            info |= {k: m[k] for k in METRIC_KEYS}
            info["is_success"] = is_success(m, self.success_iou)
            info["run"] = run
        return self._obs(), float(reward[0]), bool(terminated[0]), bool(truncated[0]), info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self.trials is None:
            raise InvalidInput("call reset() before render()")
        return self.trials.image(0)

    @property
    def settings(self) -> RunSettings:
        """The world's settings of the coming episodes."""
        return self.config["settings"]

