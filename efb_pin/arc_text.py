"""A line of text written along an arc about J1's axis, by a lower layer taught at the
writing centre (issue 20's legibility; our addition, not the paper's).

Why an arc. A lower layer taught 'A' at the board's centre writes only near the centre
(docs/writing.md): away from it J1 stands where no demonstration took it. But the plant
does not change when the whole arm turns about J1's axis, as long as that axis is vertical
and the board horizontal: gravity lies along the axis, the board's contact law is the same
at every point of its plane and its friction is isotropic. So a character written at an
angle φ about the axis is, state for state, the centre character with θ_J1 + φ — the same
θ̇, the same τ (the joint torques of the turned arm against the turned board force are the
same numbers). A character on a straight line is no such copy: it lies farther from the
axis than the centre. On the circle through the writing centre about the axis, every
character is.

So each character of the line is planned at the writing centre (as
:func:`~efb_pin.hierarchy.planned_upper.planned_demonstration` plans one), turned about
the axis by its own angle (:func:`arc_layout`: the characters' arc lengths follow the
straight layout's spacing, :func:`~efb_pin.hierarchy.planned_text.line_items`), and joined
to the next by a pen-up move in joint space. The lower layer then runs behind
:class:`TurnedLowerLayer`, which shows it every state turned back by the angle of the
character being written and turns its answer forward again: what it sees is a centre
character, which it was taught to write. Between characters the angle follows the move's
own minimum-jerk profile, so the turned-back view is a pen-up move near the centre.

Measured while this was built (MLP of the paper's main table, seed 0, a planned 'A' at
the centre, run seed 1000, 4 mm IoU): 0.496 at the centre; turned by 0.15 and 0.30 rad,
0.033 and 0.000 without the turned view and 0.495 and 0.494 with it (the encoders' counts
fall differently, so not to the bit).

The characters lean with the arc (each stands along its own radius), as text written
round a circle does.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from ._checks import check_instance
from .collect import CollectionSetup
from .dynamics.kinematics import pen_positions
from .dynamics.model import RobotModel
from .errors import InvalidInput, UnreachableBoard
from .hierarchy.planned_text import EDGE_MARGIN, check_reach, line_items
from .hierarchy.planned_upper import planned_demonstration
from .operator.plan import min_jerk_profile, travel_duration
from .recording import ArmRecord, Demonstration
from .state import STATE_DIM, THETA, USED_JOINTS

__all__ = ["ArcLayout", "ArcText", "TurnedLowerLayer", "arc_character_ious", "arc_layout",
           "arc_text", "turn_demonstration"]

#: Index of θ_J1 in the lower layer's 18 state channels (J1 is the first used joint).
_J1 = int(np.arange(STATE_DIM)[THETA][0])
assert USED_JOINTS[0] == 0, "the turn is about J1: it must be a used joint"


def _j1_axis(robot: RobotModel) -> tuple[np.ndarray, np.ndarray]:
    """J1's axis in the world: a point on it and its unit direction (at q = 0: J1 is the
    first joint, so its axis does not move)."""
    model, data = robot.model, robot.model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    joint = model.joints[1]
    axes = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2}
    name = joint.shortname()
    if name not in axes:
        raise InvalidInput(f"the arm's first joint is a {name}, not a revolute joint about one "
                           "of its axes: the arc writing needs J1 to be one")
    placement = data.oMi[1]
    return placement.translation.copy(), placement.rotation[:, axes[name]].copy()


def _turn_matrix(axis: np.ndarray, phi: float) -> np.ndarray:
    return pin.AngleAxis(float(phi), np.asarray(axis, dtype=float)).toRotationMatrix()


@dataclass(frozen=True)
class ArcLayout:
    """A line of text placed on the arc through the writing centre about J1's axis.

    Attributes:
        text: The text.  height: cap height [m].
        radius: The arc's radius, the writing centre's distance from the axis [m].
        axis_point, axis: J1's axis in the world [m], (3,) each (``axis`` a unit vector).
        centre: The writing centre on the board's surface, world [m], (3,).
        characters: Per non-space character ``(char, position in the text, angle [rad])``,
            left to right; the angle turns the centre character about the axis to its place.
    """

    text: str
    height: float
    radius: float
    axis_point: tuple[float, float, float]
    axis: tuple[float, float, float]
    centre: tuple[float, float, float]
    characters: tuple[tuple[str, int, float], ...]

    def to_dict(self) -> dict:
        """JSON-safe description (lengths in metres, angles in radians)."""
        return {"text": self.text, "layout": "arc", "height_m": self.height,
                "radius_m": self.radius, "axis_point_m": list(self.axis_point),
                "axis": list(self.axis), "centre_m": list(self.centre),
                "characters": [{"char": c, "position": i, "angle_rad": a}
                               for c, i, a in self.characters]}


def arc_layout(text: str, setup: CollectionSetup = CollectionSetup(),  # noqa: B008 - frozen
               height: float | None = None, robot: RobotModel | None = None) -> ArcLayout:
    """Lay ``text`` out on the arc through the writing centre (``setup.style.center``)
    about J1's axis: the straight layout's spacing (letter gap, space width) measured along
    the arc, centred on the writing centre, left to right along the board's x.

    Args:
        text: Upper-case letters, digits and spaces.
        setup: The board and the person's style (its ``center`` is the line's centre).
        height: Cap height [m] (default: the style's, the size the demonstrations were
            written at, which a lower layer taught on them writes best).
        robot: The arm (default: the model of ``setup.robot``).

    Raises :class:`~efb_pin.errors.InvalidInput` (one line) for a bad text or height, a
    board not perpendicular to J1's axis (the turn would then change the physics) or a line
    that leaves the board's writing area.
    """
    check_instance(setup, "setup", CollectionSetup)
    robot = check_instance(robot, "robot", RobotModel, none=True,
                           hint="; e.g. setup.load_robot()") or setup.load_robot()
    h = setup.style.height if height is None else height
    items, width = line_items(text, h)  # checks the text and the height
    text = "".join(c for c, *_ in items)
    board = setup.board
    point, axis = _j1_axis(robot)
    if abs(abs(float(np.dot(axis, board.normal))) - 1.0) > 1e-9:
        raise InvalidInput(
            f"the board's normal {np.round(board.normal, 6).tolist()} is not along J1's axis "
            f"{np.round(axis, 6).tolist()}: turning the arm about J1 would change how it "
            "meets the board, so text cannot be written on an arc there")
    cx, cy = (float(v) for v in setup.style.center)
    centre = board.from_board(np.array([cx, cy, 0.0]))
    radial = centre - point - np.dot(centre - point, axis) * axis
    radius = float(np.linalg.norm(radial))
    if radius < 0.05:
        raise InvalidInput(f"the writing centre is {radius * 1e3:.0f} mm from J1's axis: too "
                           "near it for a line of text on an arc about it")
    # board +x per radian of turn: the sign that makes the line read left to right
    sign = 1.0 if float(np.dot(np.cross(axis, radial), board.axis_x)) > 0 else -1.0
    placed = []
    for c, i, x0, w, _y0, _y1 in items:
        if c != " ":
            placed.append((c, i, sign * (x0 + 0.5 * w - 0.5 * width) / radius))
    layout = ArcLayout(text, h, radius, tuple(point.tolist()), tuple(axis.tolist()),
                       tuple(centre.tolist()), tuple(placed))
    _check_on_board(layout, setup, centre)
    _check_reach(layout, setup, robot)
    return layout


def _check_reach(layout: ArcLayout, setup: CollectionSetup, robot: RobotModel) -> None:
    """IK (:func:`~efb_pin.hierarchy.planned_text.check_reach`) of the centre character's
    box centre and corners: every character is that box turned, so the arc is reachable if
    it is and if J1 stays within its limits when turned by every character's angle."""
    h = layout.height
    cx, cy = (float(v) for v in setup.style.center)
    points = [(cx + 0.5 * h * dx, cy + 0.5 * h * dy)
              for dx, dy in ((0, 0), (-1, -1), (1, -1), (1, 1), (-1, 1))]
    solved = check_reach(layout.text, points, setup, robot,
                         "its characters' box at the writing centre", "use a smaller height")
    lo, hi = robot.model.lowerPositionLimit[0], robot.model.upperPositionLimit[0]
    angles = [a for _c, _i, a in layout.characters]
    for q in solved:
        for a in (min(angles), max(angles)):
            if not lo <= q[0] + a <= hi:
                raise UnreachableBoard(
                    f"text {layout.text!r} turns J1 to {q[0] + a:.2f} rad, out of its "
                    f"range [{lo:.2f}, {hi:.2f}] rad: the text is out of reach; write "
                    "fewer characters or a smaller height")


def _check_on_board(layout: ArcLayout, setup: CollectionSetup, centre: np.ndarray) -> None:
    """Every character's box corners, turned to its place, within the writing area."""
    board, h = setup.board, layout.height
    half = np.asarray(board.half_extent, dtype=float) - EDGE_MARGIN
    for c, _i, phi in layout.characters:
        rot = _turn_matrix(layout.axis, phi)
        for dx in (-0.5 * h, 0.5 * h):
            for dy in (-0.5 * h, 0.5 * h):
                p = board.from_board(np.array([dx, dy, 0.0])) - board.origin + centre
                q = board.to_board(np.asarray(layout.axis_point)
                                   + rot @ (p - np.asarray(layout.axis_point)))
                if np.any(np.abs(q) > half):
                    raise InvalidInput(
                        f"text {layout.text!r} on an arc at a cap height of {h * 1e3:.0f} mm "
                        f"puts {c!r} at board ({q[0]:.3f}, {q[1]:.3f}) m, beyond the board's writing "
                        f"area (±{half[0]:.3f}, ±{half[1]:.3f} m); write fewer characters or "
                        "a smaller height")


def turn_demonstration(demo: Demonstration, phi: float, axis_point, axis, board,
                       robot: RobotModel) -> Demonstration:
    """``demo`` with the whole arm turned by ``phi`` [rad] about J1's axis: θ_J1 + φ on
    both arms, θ̇ and τ unchanged (the module docstring says why), the pen tip and the board
    force turned, the pen's board coordinates recomputed."""
    def arm(r: ArmRecord) -> ArmRecord:
        theta = r.theta.copy()
        theta[:, 0] += phi
        return ArmRecord(theta, r.omega.copy(), r.tau.copy(), r.tau_ref.copy())

    follower = arm(demo.follower)
    tip = pen_positions(robot, follower.theta)
    rot = _turn_matrix(axis, phi)
    return dataclasses.replace(demo, leader=arm(demo.leader), follower=follower,
                               pen_tip=tip, pen_xy=board.to_board(tip),
                               board_force=demo.board_force @ rot.T)


def _travel(a: Demonstration, b: Demonstration, setup: CollectionSetup,
            robot: RobotModel) -> tuple[Demonstration, np.ndarray]:
    """The pen-up move from ``a``'s last sample to ``b``'s first, in joint space, with a
    minimum-jerk profile over :func:`~efb_pin.operator.plan.travel_duration` of the pen's
    distance (the writing plan's rule), both ends excluded; and the profile s in (0, 1)."""
    dt, style = float(setup.gains.dt), setup.style
    d = float(np.linalg.norm(b.pen_tip[0] - a.pen_tip[-1]))
    s = min_jerk_profile(travel_duration(d, style), dt)[1:-1]
    q0, q1 = a.follower.theta[-1], b.follower.theta[0]
    theta = q0 + (q1 - q0) * s[:, None]
    omega = np.gradient(theta, dt, axis=0)
    alpha = np.gradient(omega, dt, axis=0)
    model, data = robot.model, robot.model.createData()
    rnea = np.array([pin.rnea(model, data, q, w, al) for q, w, al in zip(theta, omega, alpha)])
    zero = np.zeros_like(theta)  # pen up: no contact torque
    tip = pen_positions(robot, theta)
    move = dataclasses.replace(
        a, leader=ArmRecord(theta, omega, zero.copy(), rnea.copy()),
        follower=ArmRecord(theta.copy(), omega.copy(), zero, rnea),
        board_force=np.zeros((len(s), 3)), pen_tip=tip, pen_xy=setup.board.to_board(tip),
        ink=np.zeros(len(s), dtype=bool))
    return move, s


@dataclass
class ArcText:
    """A line planned on an arc: the upper layer, the turn of every sample and the layout.

    Attributes:
        upper: The planned upper layer (a Demonstration; ``meta['text']`` is the layout's
            :meth:`ArcLayout.to_dict` with each character's ``samples`` [k0, k1)).
        turn: The angle [rad] about J1's axis of every sample, (T,): the character's own
            over its samples, the move's profile between two.
        layout: The :class:`ArcLayout`.
    """

    upper: Demonstration
    turn: np.ndarray
    layout: ArcLayout
    board: Any = None  # the Whiteboard the text was planned on (board <-> world)

    def angles_of(self, pen_xy: np.ndarray) -> np.ndarray:
        """The turn [rad] about J1's axis from the writing centre to each board point
        (board coordinates (n, 2) -> (n,)): the layout's angles for its characters'
        centres."""
        lay = self.layout
        axis, point = np.asarray(lay.axis), np.asarray(lay.axis_point)
        xy = np.asarray(pen_xy, dtype=float).reshape(-1, 2)
        world = self.board.from_board(np.column_stack([xy, np.zeros(len(xy))]))

        def radial(p):  # the part of p - point across the axis; p (3,) or (n, 3)
            v = p - point
            return v - np.multiply.outer(v @ axis, axis)

        c = radial(np.asarray(lay.centre))
        v = radial(world)
        return np.arctan2(np.cross(c, v) @ axis, v @ c)


def arc_text(text: str | ArcLayout, setup: CollectionSetup = CollectionSetup(),  # noqa: B008
             height: float | None = None, robot: RobotModel | None = None,
             seed: int = 0) -> ArcText:
    """Plan ``text`` on the arc (see the module docstring): each character planned at the
    writing centre, turned to its place, joined by pen-up moves.

    Args:
        text: The text (laid out by :func:`arc_layout` with ``height``) or an ArcLayout.
        setup, robot: As for :func:`~efb_pin.hierarchy.planned_upper.planned_demonstration`.
        seed: Stored as the upper layer's ``seed``.
    """
    robot = check_instance(robot, "robot", RobotModel, none=True,
                           hint="; e.g. setup.load_robot()") or setup.load_robot()
    layout = text if isinstance(text, ArcLayout) else arc_layout(text, setup, height, robot)
    board = setup.board
    pieces: list[Demonstration] = []
    turns: list[np.ndarray] = []
    spans = []
    n = 0
    plans: dict = {}
    for j, (c, _i, phi) in enumerate(layout.characters):
        style = dataclasses.replace(setup.style, height=layout.height,
                                    settle=setup.style.settle if j == 0 else 0.0)
        key = (c, j == 0)
        if key not in plans:  # a character that comes back is planned once
            plans[key] = planned_demonstration(c, dataclasses.replace(setup, style=style),
                                               robot)
        demo = turn_demonstration(plans[key], phi, layout.axis_point, layout.axis, board, robot)
        if pieces:
            move, s = _travel(pieces[-1], demo, setup, robot)
            prev = turns[-1][-1]
            pieces.append(move)
            turns.append(prev + (phi - prev) * s)
            n += len(s)
        spans.append((n, n + len(demo)))
        pieces.append(demo)
        turns.append(np.full(len(demo), phi))
        n += len(demo)
    meta = dict(pieces[0].meta)
    text_meta = layout.to_dict()
    for c, (k0, k1) in zip(text_meta["characters"], spans):
        c["samples"] = [k0, k1]
    meta["text"] = text_meta
    meta["intended_strokes"] = None  # each character's are in its own plan; see meta['text']
    meta["writing"] = None
    cat = np.concatenate

    def arm(which: str) -> ArmRecord:
        rs = [getattr(p, which) for p in pieces]
        return ArmRecord(*(cat([getattr(r, f) for r in rs]) for f in
                           ("theta", "omega", "tau", "tau_ref")))

    upper = Demonstration(
        character=layout.text, seed=int(seed), dt=pieces[0].dt, leader=arm("leader"),
        follower=arm("follower"), board_force=cat([p.board_force for p in pieces]),
        pen_tip=cat([p.pen_tip for p in pieces]), pen_xy=cat([p.pen_xy for p in pieces]),
        ink=cat([p.ink for p in pieces]), meta={k: v for k, v in meta.items() if v is not None})
    return ArcText(upper, cat(turns), layout, board)


class TurnedLowerLayer:
    """A lower layer shown every state turned back about J1's axis by the angle of the
    sample being written, and its answer turned forward again (the module docstring says
    why this is the same physics): θ_J1 − φ on the follower's state and on the upper
    layer's input, + φ on the predicted follower and leader states.

    Args:
        lower: The lower layer (a :class:`~efb_pin.learning.lower_layer.LowerLayer`).
        turn: The angle [rad] of every 2 ms sample of the upper layer, (T,)
            (:attr:`ArcText.turn`); network step j uses sample j × stride (the last one
            past the end).

    One trial at a time: the network step is counted call by call (the partner's
    ``two_pass`` reading undoes its first call with :meth:`get_state` / :meth:`set_state`,
    which carry the count); B trials in lockstep are refused.
    """

    def __init__(self, lower, turn):
        if not hasattr(lower, "step") or not hasattr(lower, "upper_channels"):
            raise InvalidInput(f"lower must be a lower layer, got {type(lower).__name__}")
        turn = np.asarray(turn, dtype=float)
        if turn.ndim != 1 or not len(turn) or not np.all(np.isfinite(turn)):
            raise InvalidInput(f"turn must be a non-empty 1-D array of finite angles [rad], got "
                               f"shape {turn.shape}")
        self.lower, self.turn = lower, turn
        recipe = lower.recipe
        self.stride = recipe.stride if recipe is not None else 10
        channels = list(lower.upper_channels)
        if _J1 not in channels:
            raise InvalidInput("the lower layer's upper content has no θ_J1: nothing to turn")
        self._upper_j1 = channels.index(_J1)
        self._j = 0

    def __getattr__(self, name: str) -> Any:  # the wrapped layer's config, normaliser, ...
        if name in ("lower", "turn"):
            raise AttributeError(name)
        return getattr(self.lower, name)

    @property
    def recipe(self):
        return self.lower.recipe

    def _phi(self) -> float:
        return float(self.turn[min(self._j * self.stride, len(self.turn) - 1)])

    def reset(self) -> None:
        self.lower.reset()
        self._j = 0

    def get_state(self) -> Any:
        return (self._j, self.lower.get_state())

    def set_state(self, state: Any) -> None:
        self._j, inner = state
        self.lower.set_state(inner)

    def step(self, f_k: np.ndarray, f_upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One network step (the wrapped layer's ``step``, in the turned-back view)."""
        phi = self._phi()
        f = np.array(f_k, dtype=float, copy=True)
        u = np.array(f_upper, dtype=float, copy=True)
        f[..., _J1] -= phi
        u[..., self._upper_j1] -= phi
        f_hat, l_hat = self.lower.step(f, u)
        f_hat, l_hat = np.array(f_hat, dtype=float), np.array(l_hat, dtype=float)
        f_hat[..., _J1] += phi
        l_hat[..., _J1] += phi
        self._j += 1
        return f_hat, l_hat

    def step_batch(self, *args, **kwargs):
        raise InvalidInput("TurnedLowerLayer runs one trial at a time (it counts the network "
                           "steps call by call); run the seeds one by one")

    def predict(self, *args, **kwargs):
        raise InvalidInput("TurnedLowerLayer is a run-time wrapper: predict with the wrapped "
                           "lower layer")


def arc_character_ious(arc: ArcText, pen_xy: np.ndarray, ink: np.ndarray,
                       pen_widths_mm=(2, 4)) -> list[dict]:
    """Per character of an arc text, the exact IoU of a run's ink against that character's
    planned ink: the run's ink goes to the character whose sector about J1's axis it lies
    in, the sectors cut half-way across the gap between neighbouring characters' planned
    inks (the straight line's rule, ``writing.character_ious``, in angles instead of x).

    Args:
        arc: The planned text.  pen_xy: the run's pen tip on the board [m], (T, 2).
        ink: its ink flags, (T,).  pen_widths_mm: the pen widths [mm].
    Returns one dict per character: ``char``, ``position``, ``angle_rad`` and
    ``iou_<w>mm`` per pen width.
    """
    from .evaluation.drawing import ink_polylines, iou_of_drawings

    check_instance(arc, "arc", ArcText)
    pen_xy, ink = np.asarray(pen_xy, dtype=float), np.asarray(ink, dtype=bool)
    if pen_xy.shape != (len(ink), 2):
        raise InvalidInput(f"pen_xy must be (T, 2) with T = len(ink) = {len(ink)}, got "
                           f"{pen_xy.shape}")
    chars = arc.upper.meta["text"]["characters"]
    angles = np.array([c["angle_rad"] for c in chars])
    # each character's angular extent: that of its planned ink
    spans = []
    for c in chars:
        k0, k1 = c["samples"]
        own = arc.angles_of(arc.upper.pen_xy[k0:k1][arc.upper.ink[k0:k1]])
        spans.append((own.min(), own.max()) if len(own) else (c["angle_rad"],) * 2)
    order = np.argsort(angles)
    lo, hi = np.array(spans)[order].T
    cuts = 0.5 * (hi[:-1] + lo[1:])  # half-way across the gap between neighbours
    sector = (order[np.searchsorted(cuts, arc.angles_of(pen_xy))] if len(ink)
              else np.zeros(0, dtype=int))
    out = []
    for i, c in enumerate(chars):
        k0, k1 = c["samples"]
        ref = ink_polylines(arc.upper.pen_xy[k0:k1], arc.upper.ink[k0:k1])
        mine = ink_polylines(pen_xy, ink & (sector == i))
        row = {"char": c["char"], "position": c["position"], "angle_rad": c["angle_rad"]}
        for w in pen_widths_mm:
            row[f"iou_{w}mm"] = iou_of_drawings(ref, mine, w * 1e-3, method="geometry")
        out.append(row)
    return out
