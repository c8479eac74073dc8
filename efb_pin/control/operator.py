"""A simulated person who writes characters on the leader arm.

The operator holds the leader's pen like a human hand: an impedance pulls the leader's pen
frame toward an intended path (and slightly into the board while writing), and holds the
pen's orientation, through the Jacobian transpose. The operator never sees the board: they
feel it only through bilateral control, as in the paper's demonstrations.

The intended path is planned like a person writes: strokes of a Hershey glyph, traversed
with a speed that drops on curves and stops at corners (limited acceleration along the
path, limited lateral acceleration on curves), with pen-up travel between strokes and a
pressing phase at each stroke's start. The hand also looks ahead: it aims at where the path
will be a short time later, and adds the feed-forward of the path's velocity.

People do not repeat themselves: :class:`Variation` draws, per demonstration and from a
seed, the speed, size, position, slant, pressure and a small tremor.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import pinocchio as pin

from ..characters import character_strokes, resample_polyline
from ..dynamics.kinematics import PEN_DOWN
from ..dynamics.model import RobotModel
from ..dynamics.whiteboard import Whiteboard

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class OperatorStyle:
    """How the simulated person writes (nominal values; :class:`Variation` perturbs them).

    Attributes:
        height: Character cap height [m].
        center: Character box centre in board coordinates [m].
        speed: Top pen speed along a stroke [m/s].
        accel: Acceleration along the path [m/s²].
        lateral_accel: Largest centripetal acceleration on curves [m/s²] (sets the slow-down).
        travel_speed: Pen-up travel speed [m/s].
        lift: Pen-up height above the board [m].
        press_depth: How far below the surface the hand aims while writing [m]; the pressing
            force is about stiffness × (press_depth − pen compression).
        press_time: Duration of the pen-down and pen-up phases [s].
        dwell: Pause at each stroke's start and end [s].
        stiffness: Hand stiffness [N/m] (a writing hand is 300–1000 N/m).
        damping: Hand damping [N·s/m].
        rot_stiffness: Orientation stiffness [N·m/rad].  rot_damping: [N·m·s/rad].
        lookahead: How far ahead in time the hand aims [s].
        visual_gain: How strongly the person corrects what they see the follower's pen do:
            the hand's target moves by this times the in-plane error between the intended
            path and the follower's pen tip [-].
        visual_lag: Time constant of that visual correction [s] (a person's reaction).

        tremor: Tremor force amplitude [N] (8–12 Hz).
        settle: Still time before the first stroke [s].
    """

    height: float = 0.06
    center: tuple[float, float] = (0.0, 0.0)
    speed: float = 0.025
    accel: float = 0.25
    lateral_accel: float = 0.03
    travel_speed: float = 0.05
    lift: float = 0.008
    press_depth: float = 0.0015
    press_time: float = 0.25
    dwell: float = 0.08
    stiffness: float = 700.0
    damping: float = 33.0
    rot_stiffness: float = 6.0
    rot_damping: float = 0.35
    lookahead: float = 0.04
    visual_gain: float = 1.0
    visual_lag: float = 0.03
    tremor: float = 0.03
    settle: float = 0.3

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Variation:
    """Per-demonstration variation of a person's writing, drawn from a seed.

    Attributes are multipliers (speed, size, pressure), offsets [m] of the character box,
    a slant (rotation of the character) [rad], and the tremor's frequencies and phases.
    """

    speed: float = 1.0
    size: float = 1.0
    offset: tuple[float, float] = (0.0, 0.0)
    slant: float = 0.0
    pressure: float = 1.0
    tremor_freq: tuple[float, float, float] = (9.0, 10.5, 11.5)
    tremor_phase: tuple[float, float, float] = (0.0, 1.0, 2.0)

    @classmethod
    def draw(cls, seed: int | tuple[int, ...], amount: float = 1.0) -> "Variation":
        """A seeded variation; ``amount`` scales how far it strays from nominal (0: none).

        ``seed`` may be a tuple, e.g. (session seed, demonstration index)."""
        rng = np.random.default_rng(seed)
        return cls(
            speed=float(1.0 + amount * rng.uniform(-0.15, 0.15)),
            size=float(1.0 + amount * rng.uniform(-0.08, 0.08)),
            offset=tuple(float(x) for x in amount * rng.uniform(-0.004, 0.004, 2)),
            slant=float(amount * rng.uniform(-0.05, 0.05)),
            pressure=float(1.0 + amount * rng.uniform(-0.2, 0.2)),
            tremor_freq=tuple(float(f) for f in rng.uniform(8.0, 12.0, 3)),
            tremor_phase=tuple(float(p) for p in rng.uniform(0, 2 * math.pi, 3)),
        )

    def to_dict(self) -> dict:
        return asdict(self)


def _speed_profile(path: np.ndarray, vmax: float, accel: float, lat: float) -> np.ndarray:
    """Speeds [m/s] at the points of a densely sampled path, (n,): limited by the curvature
    (v² κ ≤ lat), by acceleration along the path, and zero at both ends."""
    n = len(path)
    if n < 2:
        return np.zeros(n)
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    v = np.full(n, vmax)
    # Curvature from the turning angle over a short window: corners give a large κ.
    for i in range(1, n - 1):
        a, b = path[i] - path[i - 1], path[i + 1] - path[i]
        la, lb = np.linalg.norm(a), np.linalg.norm(b)
        if la < 1e-12 or lb < 1e-12:
            continue
        turn = math.acos(max(-1.0, min(1.0, float(a @ b) / (la * lb))))
        kappa = turn / (0.5 * (la + lb))
        if kappa > 1e-9:
            v[i] = min(v[i], math.sqrt(lat / kappa))
    v[0] = v[-1] = 0.0
    for i in range(1, n):  # forward pass: accelerate at most `accel`
        v[i] = min(v[i], math.sqrt(v[i - 1] ** 2 + 2 * accel * seg[i - 1]))
    for i in range(n - 2, -1, -1):  # backward pass: brake at most `accel`
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2 * accel * seg[i]))
    return v


def _timed(path: np.ndarray, v: np.ndarray, dt: float) -> np.ndarray:
    """Sample a path with a speed profile at period dt: positions (m, dim)."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    vm = 0.5 * (v[1:] + v[:-1])
    dts = np.where(seg > 0, seg / np.maximum(vm, 1e-4), 0.0)
    t = np.concatenate([[0.0], np.cumsum(dts)])
    ts = np.arange(0.0, t[-1] + dt, dt)
    return np.stack([np.interp(ts, t, path[:, j]) for j in range(path.shape[1])], axis=1)


def _min_jerk(p0: np.ndarray, p1: np.ndarray, duration: float, dt: float) -> np.ndarray:
    n = max(2, int(round(duration / dt)) + 1)
    s = np.linspace(0.0, 1.0, n)
    s = 10 * s**3 - 15 * s**4 + 6 * s**5
    return p0 + (p1 - p0) * s[:, None]


@dataclass(frozen=True)
class WritingPlan:
    """The intended pen-tip path, every dt.

    Attributes:
        xyz: Intended pen-tip position in board coordinates and height above the surface
            [m], (T, 3) (height < 0 while pressing).
        writing: True where the person means to write, (T,).
        strokes: The glyph's strokes on the board [m] (the intended drawing).
        dt: Sample period [s].
    """

    xyz: np.ndarray
    writing: np.ndarray
    strokes: list
    dt: float

    @property
    def duration(self) -> float:
        return len(self.xyz) * self.dt


def plan_writing(
    char: str,
    style: OperatorStyle = OperatorStyle(),
    variation: Variation = Variation(),
    dt: float = 0.002,
) -> WritingPlan:
    """Plan how a person writes ``char``: pen-down strokes, pen-up travel, pressing phases."""
    height = style.height * variation.size
    center = np.asarray(style.center) + np.asarray(variation.offset)
    strokes = character_strokes(char, height, origin=(0.0, 0.0))
    c, s = math.cos(variation.slant), math.sin(variation.slant)
    rot = np.array([[c, -s], [s, c]])
    strokes = [st @ rot.T + center for st in strokes]
    speed = style.speed * variation.speed
    depth = style.press_depth * variation.pressure
    lift = style.lift
    pieces: list[np.ndarray] = []
    flags: list[np.ndarray] = []

    def add(xyz: np.ndarray, writing: bool) -> None:
        pieces.append(xyz)
        flags.append(np.full(len(xyz), writing))

    first = strokes[0][0]
    hover = np.array([first[0], first[1], lift])
    add(np.repeat(hover[None], int(style.settle / dt), axis=0), False)
    pos = hover
    for i, stroke in enumerate(strokes):
        start = np.array([stroke[0][0], stroke[0][1], lift])
        if i > 0:  # pen-up travel to the next stroke
            dist = np.linalg.norm(start - pos)
            add(_min_jerk(pos, start, max(0.2, 1.8 * dist / style.travel_speed), dt), False)
        down = np.array([stroke[0][0], stroke[0][1], -depth])
        add(_min_jerk(start, down, style.press_time, dt), False)
        add(np.repeat(down[None], int(style.dwell / dt), axis=0), True)
        dense = resample_polyline(stroke, 0.0005)
        v = _speed_profile(dense, speed, style.accel, style.lateral_accel * variation.speed**2)
        xy = _timed(dense, v, dt)
        add(np.column_stack([xy, np.full(len(xy), -depth)]), True)
        end = np.array([stroke[-1][0], stroke[-1][1], -depth])
        add(np.repeat(end[None], int(style.dwell / dt), axis=0), True)
        up = np.array([stroke[-1][0], stroke[-1][1], lift])
        add(_min_jerk(end, up, style.press_time, dt), False)
        pos = up
    add(np.repeat(pos[None], int(0.2 / dt), axis=0), False)
    return WritingPlan(np.concatenate(pieces), np.concatenate(flags), strokes, dt)


class SimulatedOperator:
    """The person's hand on the leader: a pose impedance toward the planned path.

    Args:
        robot: The leader's model.  board: Where the person *means* to write (the leader
            itself has no board; the follower's board sits at the same place).
        plan: The intended path from :func:`plan_writing`.
        style: Impedance and look-ahead.  variation: Tremor frequencies and phases.
    """

    def __init__(
        self,
        robot: RobotModel,
        board: Whiteboard,
        plan: WritingPlan,
        style: OperatorStyle = OperatorStyle(),
        variation: Variation = Variation(),
    ):
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.board = board
        self.plan = plan
        self.style = style
        self.var = variation
        self.world = board.to_world(plan.xyz[:, :2]) + plan.xyz[:, 2:3] * board.normal
        self.world_vel = np.gradient(self.world, plan.dt, axis=0)
        self.R_des = PEN_DOWN
        self.lead = int(round(style.lookahead / plan.dt))
        self.visual = np.zeros(3)
        self._vis_a = math.exp(-plan.dt / style.visual_lag) if style.visual_lag > 0 else 0.0
        self.k = 0

    def __len__(self) -> int:
        return len(self.world)

    def target(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Intended pen-tip position [m] and velocity [m/s] (world) at step k."""
        i = min(k, len(self.world) - 1)
        return self.world[i], self.world_vel[i]

    def torque(
        self, k: int, q: np.ndarray, v: np.ndarray, follower_tip: np.ndarray | None = None
    ) -> np.ndarray:
        """Joint torque [N·m], (nv,), the hand applies to the leader at step k, given the
        leader's true joint angles q [rad] and velocities v [rad/s], and where the person
        sees the follower's pen tip [m] (world; None: no visual correction)."""
        st = self.style
        n = len(self.world)
        i = min(k + self.lead, n - 1)
        x_d = self.world[i]
        if follower_tip is not None and st.visual_gain > 0:
            nrm = self.board.normal
            e = self.world[min(k, n - 1)] - follower_tip
            e = e - (e @ nrm) * nrm  # in the board's plane only: depth is felt, not seen
            self.visual = self._vis_a * self.visual + (1.0 - self._vis_a) * e
            x_d = x_d + st.visual_gain * self.visual
        xd_d = self.world_vel[min(k, n - 1)]
        J = pin.computeFrameJacobian(self.model, self.data, q, self.robot.pen_frame_id, _LWA)
        oMf = self.data.oMf[self.robot.pen_frame_id]
        x = oMf.translation
        twist = J @ v
        force = st.stiffness * (x_d - x) + st.damping * (xd_d - twist[:3])
        if st.tremor > 0:
            t = k * self.plan.dt
            f, ph = self.var.tremor_freq, self.var.tremor_phase
            force = force + st.tremor * np.array(
                [math.sin(2 * math.pi * f[j] * t + ph[j]) for j in range(3)]
            )
        err_R = pin.log3(self.R_des @ oMf.rotation.T)
        moment = st.rot_stiffness * err_R - st.rot_damping * twist[3:]
        return J[:3].T @ force + J[3:].T @ moment
