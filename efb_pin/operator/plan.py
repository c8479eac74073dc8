"""What the simulated person means to write: the writing plan, and how each demonstration varies.

The intended path is planned like a person writes: strokes of a Hershey glyph
(:mod:`efb_pin.operator.characters`), traversed with a speed that drops on curves and stops
at corners (limited acceleration along the path, limited lateral acceleration on curves),
with pen-up travel between strokes and a pressing phase at each stroke's start. How fast,
how large and how hard is the person's :class:`~efb_pin.presets.OperatorStyle`.

People do not repeat themselves: :class:`Variation` draws, per demonstration and from a
seed, the speed, size, position, slant, pressure and a small tremor.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .._checks import (
    MAX_DT,
    MAX_PLAN_SAMPLES,
    MAX_VARIATION,
    MIN_DT,
    check_array,
    check_instance,
    check_number,
    short_repr,
)
from ..errors import InvalidInput
from ..presets import OperatorStyle
from .characters import check_char, character_strokes, resample_polyline

__all__ = ["Variation", "WritingPlan", "min_jerk_profile", "plan_writing", "travel_duration"]


@dataclass(frozen=True)
class Variation:
    """Per-demonstration variation of a person's writing, drawn from a seed.

    Attributes are multipliers (speed, size, pressure), offsets [m] of the character box,
    a slant (rotation of the character) [rad], and the tremor's frequencies [Hz] and phases
    [rad]. The multipliers are checked against a person's range, a tenth to ten times the
    nominal (pressure from 0), the rest must be finite (frequencies positive).
    """

    speed: float = 1.0
    size: float = 1.0
    offset: tuple[float, float] = (0.0, 0.0)
    slant: float = 0.0
    pressure: float = 1.0
    tremor_freq: tuple[float, float, float] = (9.0, 10.5, 11.5)
    tremor_phase: tuple[float, float, float] = (0.0, 1.0, 2.0)

    def __post_init__(self):
        # checked only, never converted (a variation is stored with its demonstration)
        check_number(self.speed, "Variation.speed", minimum=0.1, maximum=10.0)
        check_number(self.size, "Variation.size", minimum=0.1, maximum=10.0)
        check_number(self.pressure, "Variation.pressure", minimum=0, maximum=10.0)
        check_number(self.slant, "Variation.slant [rad]", minimum=-math.pi, maximum=math.pi)
        check_array(self.offset, "Variation.offset [m]", (2,))
        check_array(self.tremor_freq, "Variation.tremor_freq [Hz]", (3,), positive=True)
        check_array(self.tremor_phase, "Variation.tremor_phase [rad]", (3,))

    @classmethod
    def draw(cls, seed: int | tuple[int, ...], amount: float = 1.0) -> "Variation":
        """A seeded variation; ``amount`` scales how far it strays from nominal (0: none).

        ``seed`` may be a tuple, e.g. (session seed, demonstration index); ``amount`` is at
        most :data:`~efb_pin._checks.MAX_VARIATION` (the multipliers stay positive)."""
        parts = seed if isinstance(seed, tuple) else (seed,)
        if not parts or any(isinstance(x, bool) or not isinstance(x, (int, np.integer)) or x < 0
                            for x in parts):
            raise InvalidInput(f"Variation.draw seed={short_repr(seed)} must be an int >= 0 or a "
                               "tuple of them, e.g. (session seed, demonstration index)")
        amount = check_number(amount, "variation amount", minimum=0, maximum=MAX_VARIATION)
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


class _Budget:
    """Counts a plan's samples as it is built and refuses one longer than
    :data:`~efb_pin._checks.MAX_PLAN_SAMPLES` before its arrays are allocated."""

    def __init__(self, char: str, style: OperatorStyle, variation: Variation, dt: float):
        self.char, self.style, self.variation, self.dt = char, style, variation, dt
        self.n = 0.0

    def take(self, n: float) -> None:
        self.n += n
        if not self.n <= MAX_PLAN_SAMPLES:
            st, dt = self.style, self.dt
            raise InvalidInput(
                f"the writing plan of {self.char!r} would last more than "
                f"{MAX_PLAN_SAMPLES * dt:g} s ({MAX_PLAN_SAMPLES} samples at dt={dt:g} s): "
                f"OperatorStyle speed={st.speed:g} m/s, accel={st.accel:g} m/s², "
                f"lateral_accel={st.lateral_accel:g} m/s², travel_speed={st.travel_speed:g} m/s, "
                f"press_time={st.press_time:g} s, dwell={st.dwell:g} s, settle={st.settle:g} s "
                f"with Variation speed={self.variation.speed:g} (height {st.height:g} m, size "
                f"{self.variation.size:g}) are too slow; write faster or a smaller character"
            )


def _timed(path: np.ndarray, v: np.ndarray, dt: float, budget: _Budget | None = None) -> np.ndarray:
    """Sample a path with a speed profile at period dt: positions (m, dim)."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    vm = 0.5 * (v[1:] + v[:-1])
    dts = np.where(seg > 0, seg / np.maximum(vm, 1e-4), 0.0)
    t = np.concatenate([[0.0], np.cumsum(dts)])
    if budget is not None:
        budget.take((t[-1] + dt) / dt + 1)
    ts = np.arange(0.0, t[-1] + dt, dt)
    return np.stack([np.interp(ts, t, path[:, j]) for j in range(path.shape[1])], axis=1)


def travel_duration(distance: float, style: OperatorStyle) -> float:
    """How long the person takes for a pen-up move over ``distance`` [m]: max(0.2 s,
    1.8 d / ``style.travel_speed``) [s] (1.8: a minimum-jerk move's peak speed is 1.875 times
    its mean, so its peak stays near the travel speed; 0.2 s: no move is quicker).

    One rule for every pen-up move: between two strokes here, between two characters of a
    planned text (:mod:`efb_pin.hierarchy.planned_text`, board space; :mod:`efb_pin.arc_text`,
    joint space)."""
    return max(0.2, 1.8 * float(distance) / style.travel_speed)


def min_jerk_profile(duration: float, dt: float) -> np.ndarray:
    """The minimum-jerk profile s(t) = 10 τ³ − 15 τ⁴ + 6 τ⁵ of a move lasting ``duration``
    [s], sampled every ``dt`` [s] from 0 to 1, both ends included: (n,), n >= 2."""
    n = max(2, int(round(duration / dt)) + 1)
    s = np.linspace(0.0, 1.0, n)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def _min_jerk(p0: np.ndarray, p1: np.ndarray, duration: float, dt: float,
              budget: _Budget | None = None) -> np.ndarray:
    if budget is not None:
        budget.take(duration / dt + 2)
    return p0 + (p1 - p0) * min_jerk_profile(duration, dt)[:, None]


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
    """Plan how a person writes ``char``: pen-down strokes, pen-up travel, pressing phases.

    ``dt`` is the control period [s]. A plan longer than
    :data:`~efb_pin._checks.MAX_PLAN_SAMPLES` samples (a style too slow for the character)
    is refused with :class:`~efb_pin.errors.InvalidInput` before it is built.
    """
    char = check_char(char)
    check_instance(style, "style", OperatorStyle)
    check_instance(variation, "variation", Variation)
    check_number(dt, "dt [s]", minimum=MIN_DT, maximum=MAX_DT)
    budget = _Budget(char, style, variation, dt)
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
    budget.take(int(style.settle / dt))
    add(np.repeat(hover[None], int(style.settle / dt), axis=0), False)
    pos = hover
    for i, stroke in enumerate(strokes):
        start = np.array([stroke[0][0], stroke[0][1], lift])
        if i > 0:  # pen-up travel to the next stroke
            dist = np.linalg.norm(start - pos)
            add(_min_jerk(pos, start, travel_duration(dist, style), dt, budget), False)
        down = np.array([stroke[0][0], stroke[0][1], -depth])
        add(_min_jerk(start, down, style.press_time, dt, budget), False)
        budget.take(2 * int(style.dwell / dt))
        add(np.repeat(down[None], int(style.dwell / dt), axis=0), True)
        dense = resample_polyline(stroke, 0.0005)
        v = _speed_profile(dense, speed, style.accel, style.lateral_accel * variation.speed**2)
        xy = _timed(dense, v, dt, budget)
        add(np.column_stack([xy, np.full(len(xy), -depth)]), True)
        end = np.array([stroke[-1][0], stroke[-1][1], -depth])
        add(np.repeat(end[None], int(style.dwell / dt), axis=0), True)
        up = np.array([stroke[-1][0], stroke[-1][1], lift])
        add(_min_jerk(end, up, style.press_time, dt, budget), False)
        pos = up
    add(np.repeat(pos[None], int(0.2 / dt), axis=0), False)
    return WritingPlan(np.concatenate(pieces), np.concatenate(flags), strokes, dt)
