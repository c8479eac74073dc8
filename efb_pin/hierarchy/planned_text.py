"""A line of text laid out on the board and planned as ONE upper layer (issue 20, ``efb-pin
write``): no recording of any of its characters is needed.

Layout (:func:`layout_text`), in board coordinates [m] (x to the right, y up, the
:class:`~efb_pin.presets.BoardSettings` frame):

* each character is its Hershey glyph (:mod:`efb_pin.operator.characters`) at cap height
  ``height``, side by side on one baseline: neighbouring inks are :data:`LETTER_GAP` cap
  heights apart, a space is :data:`SPACE_WIDTH` cap heights wide (and has its gaps on both
  sides). Glyphs keep their own widths ('I' is a line, 'W' 0.95 cap heights), and 'Q''s tail
  goes below the baseline, as the font draws it;
* the line is centred on the person's writing centre, :attr:`OperatorStyle.center
  <efb_pin.presets.OperatorStyle.center>` (where the teaching demonstrations were written),
  the cap box's middle at its y;
* the writing area (:func:`writing_area`) is the board's surface less :data:`EDGE_MARGIN`
  on every side (the board makes contact within ``half_extent`` only). The arm reaches all
  of the default board with the pen down and J3 locked except its two far corners (y >
  +0.14 m beyond x = ±0.12 m, measured by IK on a 2 cm grid), so the text's box must also be
  reachable: its corners and edge midpoints are solved by IK before any other work.

A text wider than the area, an unsupported character, an empty text (or one of spaces only)
are refused with one line naming the text, the value and what fits, before any planning.

Plan (:func:`plan_text`): each character is the simulated person's plan of it
(:func:`~efb_pin.operator.plan.plan_writing`: the speed, corners, pressing, pen lifts of
one demonstration) with the character placed at its box (``OperatorStyle.center`` and
``height`` set per character, the nominal :class:`~efb_pin.operator.plan.Variation`); the
first keeps the style's settle time, the others start at once. Between two characters the
pen travels lifted, by the plan's own pen-up rule between strokes (a minimum-jerk move at
the lift height lasting max(0.2 s, 1.8 d / travel_speed) over a distance d), so the pen is
up between characters as between strokes. :func:`planned_text` turns that one plan into one
:class:`~efb_pin.recording.Demonstration` by the planned upper layer's model
(:func:`~efb_pin.hierarchy.planned_upper.demonstration_of_plan`: IK with J3 locked, θ̇ by
central differences, τ = −J_vᵀ F), so a lower layer writes the whole line in one autonomous
run, with error feedback, as it writes one character.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .._checks import MAX_PLAN_SAMPLES, check_instance, check_int, check_number, short_repr
from ..collect import CollectionSetup
from ..dynamics.kinematics import PEN_DOWN, solve_ik
from ..dynamics.model import RobotModel
from ..dynamics.whiteboard import Whiteboard
from ..errors import InvalidInput, UnknownCharacter, UnreachableBoard
from ..operator.characters import SUPPORTED_CHARACTERS, glyph_strokes
from ..operator.plan import (Variation, WritingPlan, min_jerk_profile, plan_writing,
                             travel_duration)
from ..presets import OperatorStyle
from ..recording import Demonstration
from ..state import LOCKED_JOINT
from .planned_upper import demonstration_of_plan

__all__ = [
    "DEFAULT_TEXT_HEIGHT",
    "EDGE_MARGIN",
    "LETTER_GAP",
    "MIN_TEXT_HEIGHT",
    "SPACE_WIDTH",
    "TEXT_CHARACTERS",
    "PlacedCharacter",
    "TextLayout",
    "check_reach",
    "layout_text",
    "line_items",
    "pen_up_travel",
    "plan_text",
    "planned_text",
    "writing_area",
]

#: What a text may hold: the font's characters (:data:`~efb_pin.operator.characters.
#: SUPPORTED_CHARACTERS`, upper-case A-Z and 0-9) and the space.
TEXT_CHARACTERS: str = SUPPORTED_CHARACTERS + " "

#: Gap between neighbouring characters' inks, in cap heights: about the futural font's own
#: side bearings (0.1-0.2 cap heights each side), a little wider so that a wobbly stroke of
#: the lower layer's stays in its own character's region.
LETTER_GAP = 0.3
#: Width of a space, in cap heights (with a LETTER_GAP on each side: a word gap of 1.2).
SPACE_WIDTH = 0.6
#: Margin kept free along every edge of the board [m]: one pen lift (8 mm) and a little.
EDGE_MARGIN = 0.01
#: Default cap height [m]: "HELLO 42" is then 73 mm wide, within ±4 cm of the writing centre,
#: where a lower layer taught on characters written there still writes (see
#: :func:`layout_text`; the board would take 52 mm letters for it).
DEFAULT_TEXT_HEIGHT = 0.01
#: Smallest cap height [m]: below it the 2 mm pen's strokes of a glyph run into each other.
MIN_TEXT_HEIGHT = 0.005


@dataclass(frozen=True)
class PlacedCharacter:
    """One character of a laid-out text.

    Attributes:
        char: The character (never a space).  position: its index in the text.
        center: Centre of its ink's bounding box on the board [m], (x, y) (what
            :func:`~efb_pin.operator.characters.character_strokes` places).
        box: Its ink's bounding box [m], (x_min, y_min, x_max, y_max).
    """

    char: str
    position: int
    center: tuple[float, float]
    box: tuple[float, float, float, float]


@dataclass(frozen=True)
class TextLayout:
    """A line of text placed on the board (see the module docstring).

    Attributes:
        text: The text.  height: cap height [m].  gap, space: the letter gap and the
            space's width [m].
        characters: The non-space characters, left to right.
        width: The line's width from its first item's left edge to its last's right [m]
            (spaces at the ends included).
        box: The text's ink box [m], (x_min, y_min, x_max, y_max).
        area: The writing area [m], (x_min, y_min, x_max, y_max).
        baseline: The baseline's y [m].
    """

    text: str
    height: float
    gap: float
    space: float
    characters: tuple[PlacedCharacter, ...]
    width: float
    box: tuple[float, float, float, float]
    area: tuple[float, float, float, float]
    baseline: float

    def to_dict(self) -> dict:
        """JSON-safe description (lengths in metres)."""
        return {
            "text": self.text, "height_m": self.height, "gap_m": self.gap,
            "space_m": self.space, "width_m": self.width, "box_m": list(self.box),
            "area_m": list(self.area), "baseline_m": self.baseline,
            "characters": [{"char": c.char, "position": c.position, "center_m": list(c.center),
                            "box_m": list(c.box)} for c in self.characters],
        }


def writing_area(board: Whiteboard, margin: float = EDGE_MARGIN) -> tuple[float, float, float, float]:
    """The board's surface less ``margin`` [m] on every side, in board coordinates [m]:
    (x_min, y_min, x_max, y_max)."""
    hx, hy = (float(v) for v in board.half_extent)
    return (-hx + margin, -hy + margin, hx - margin, hy - margin)


def _check_text(text) -> str:
    if not isinstance(text, str):
        raise InvalidInput(f"text must be a str, got {type(text).__name__} {short_repr(text)}; "
                           f"it may hold {SUPPORTED_CHARACTERS} and spaces")
    if not text.strip(" "):
        raise InvalidInput(f"text {text!r} has no character to write; it may hold "
                           f"{SUPPORTED_CHARACTERS} and spaces")
    for i, c in enumerate(text):
        if c not in TEXT_CHARACTERS:
            hint = (f" (upper case only: {text.upper()!r})"
                    if all(ch in TEXT_CHARACTERS for ch in text.upper()) else "")
            exc = UnknownCharacter(c, SUPPORTED_CHARACTERS)
            # the text and the position named, on one line (str(exc) is args[0])
            exc.args = (f"text {text!r} holds {c!r} at position {i}, which cannot be written; "
                        f"a text may hold {SUPPORTED_CHARACTERS} and spaces{hint}",)
            raise exc
    return text


def line_items(text: str, height: float) -> tuple[list[tuple], float]:
    """The items of ``text`` set as one line from x = 0 at cap height ``height`` [m]:
    ``(char or " ", position, left, width, y_min, y_max)`` [m] each (y from the baseline),
    a :data:`LETTER_GAP` between neighbours, a space :data:`SPACE_WIDTH` wide; and the
    line's width [m]. The text is checked (:data:`TEXT_CHARACTERS`, not empty, not only
    spaces)."""
    text = _check_text(text)
    h = check_number(height, "height (cap height) [m]", minimum=MIN_TEXT_HEIGHT)
    gap, space = LETTER_GAP * h, SPACE_WIDTH * h
    items, x = [], 0.0
    for i, c in enumerate(text):
        if i:
            x += gap
        if c == " ":
            items.append((c, i, x, space, 0.0, 0.0))
            x += space
            continue
        pts = np.concatenate(glyph_strokes(c))  # cap heights, baseline 0, ink's left edge 0
        w = h * float(pts[:, 0].max())
        items.append((c, i, x, w, h * float(pts[:, 1].min()), h * float(pts[:, 1].max())))
        x += w
    return items, x


def layout_text(
    text: str,
    setup: CollectionSetup = CollectionSetup(),  # noqa: B008 - frozen, never mutated
    height: float = DEFAULT_TEXT_HEIGHT,
    robot: RobotModel | None = None,
) -> TextLayout:
    """Lay ``text`` out on ``setup``'s board as one line (the rules: the module docstring).

    Args:
        text: Upper-case letters, digits and spaces (:data:`TEXT_CHARACTERS`).
        setup: The board and the person's style (its ``center`` is the line's centre).
        height: Cap height [m], :data:`MIN_TEXT_HEIGHT` or more. The default,
            :data:`DEFAULT_TEXT_HEIGHT`, keeps a short line near the centre, where a lower
            layer taught there writes: one taught on 'A' at the centre wrote nothing of an
            'A' placed 8 cm to either side (docs/writing.md).
        robot: For the reach check (default: the model of ``setup.robot``).

    Raises :class:`~efb_pin.errors.UnknownCharacter` for a character the font cannot write,
    :class:`~efb_pin.errors.InvalidInput` for an empty text, a text of spaces, a height out
    of range or a text wider (or taller) than the writing area, and
    :class:`~efb_pin.errors.UnreachableBoard` if the arm cannot reach the text's box with
    the pen down and J3 locked; each on one line, naming what to change.
    """
    text = _check_text(text)
    check_instance(setup, "setup", CollectionSetup)
    h = check_number(height, "height (cap height) [m]", minimum=MIN_TEXT_HEIGHT)
    check_instance(robot, "robot", RobotModel, none=True, hint="; e.g. setup.load_robot()")
    gap, space = LETTER_GAP * h, SPACE_WIDTH * h
    items, width = line_items(text, h)
    cx, cy = (float(v) for v in setup.style.center)
    area = writing_area(setup.board)
    room = 2.0 * min(area[2] - cx, cx - area[0])  # the widest line centred at cx
    if not width <= room:
        raise InvalidInput(
            f"text {text!r} is {width * 1e3:.0f} mm wide at a cap height of {h * 1e3:.0f} mm, "
            f"but the board's writing area is {max(room, 0.0) * 1e3:.0f} mm wide around the "
            f"writing centre x = {cx:g} m; write fewer characters or a smaller height "
            f"(at most {h * room / width * 1e3:.1f} mm for this text)"
        )
    left, baseline = cx - 0.5 * width, cy - 0.5 * h
    placed = []
    for c, i, x0, w, y0, y1 in items:
        if c == " ":
            continue
        box = (left + x0, baseline + y0, left + x0 + w, baseline + y1)
        centre = (0.5 * (box[0] + box[2]), 0.5 * (box[1] + box[3]))
        placed.append(PlacedCharacter(c, i, centre, box))
    ys = [p.box[1] for p in placed] + [p.box[3] for p in placed]
    box = (left, min(ys), left + width, max(ys))
    if not (box[1] >= area[1] and box[3] <= area[3]):
        raise InvalidInput(
            f"text {text!r} at a cap height of {h * 1e3:.0f} mm reaches y = {box[1]:.3f} to "
            f"{box[3]:.3f} m, beyond the board's writing area (y = {area[1]:.3f} to "
            f"{area[3]:.3f} m around the writing centre y = {cy:g} m); use a smaller height"
        )
    _check_reach(text, box, setup, robot or setup.load_robot())
    return TextLayout(text, h, gap, space, tuple(placed), width, box, area, baseline)


def check_reach(text: str, points, setup: CollectionSetup, robot: RobotModel, where: str,
                advice: str) -> list[np.ndarray]:
    """IK (pen down, J3 locked) of board points ``(x, y)`` [m], each on the surface and at
    the pen's lift height, every solve started from the previous solution: a text the arm
    cannot reach is refused before the plan's thousands of IK solutions. Returns the
    solutions (7,) in order. Raises :class:`~efb_pin.errors.UnreachableBoard` on one line:
    the text, ``where`` it was placed, the point and ``advice``."""
    board, lift = setup.board, setup.style.lift
    q, solved = None, []
    for x, y in points:
        for z in (0.0, lift):
            p = board.from_board(np.array([x, y, z]))
            try:
                q = solve_ik(robot, p, PEN_DOWN, q0=q, locked=(LOCKED_JOINT,))
            except UnreachableBoard as exc:
                raise UnreachableBoard(
                    f"text {text!r} ({where}) cannot be written with J3 locked: board point "
                    f"({x:.3f}, {y:.3f}) m is out of reach ({exc}); {advice}"
                ) from None
            solved.append(q)
    return solved


def _check_reach(text: str, box, setup: CollectionSetup, robot: RobotModel) -> None:
    """:func:`check_reach` of the text box's corners and edge midpoints."""
    x0, y0, x1, y1 = box
    xm, ym = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    check_reach(text, ((xm, ym), (x0, y0), (xm, y0), (x1, y0), (x1, ym), (x1, y1), (xm, y1),
                       (x0, y1), (x0, ym)), setup, robot,
                f"box x = {x0:.3f} to {x1:.3f} m, y = {y0:.3f} to {y1:.3f} m on the board",
                "write fewer characters or a smaller height")


def pen_up_travel(p0: np.ndarray, p1: np.ndarray, style: OperatorStyle, dt: float) -> np.ndarray:
    """The writing plan's pen-up travel from ``p0`` to ``p1`` (board coordinates and height
    [m], (3,)): a minimum-jerk move lasting max(0.2 s, 1.8 d / ``style.travel_speed``) over
    the distance d, sampled every ``dt`` [s], both ends included: (n, 3).

    It is :func:`~efb_pin.operator.plan.plan_writing`'s move between two strokes (the same
    :func:`~efb_pin.operator.plan.travel_duration` and
    :func:`~efb_pin.operator.plan.min_jerk_profile`; ``tests/test_write.py`` checks its
    samples against the writing plan's to the bit), used here between two characters."""
    p0, p1 = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
    s = min_jerk_profile(travel_duration(np.linalg.norm(p1 - p0), style), dt)
    return p0 + (p1 - p0) * s[:, None]


def plan_text(
    layout: TextLayout,
    setup: CollectionSetup = CollectionSetup(),  # noqa: B008 - frozen, never mutated
) -> tuple[WritingPlan, list[tuple[int, int]]]:
    """The writing plan of a laid-out text (see the module docstring), at ``setup.gains.dt``.

    Returns the plan (its ``strokes`` every character's, in order) and, per character of
    ``layout.characters``, the samples [k0, k1) of the plan that are its own plan (the
    pen-up travel to it comes before k0). A plan longer than
    :data:`~efb_pin._checks.MAX_PLAN_SAMPLES` is refused with
    :class:`~efb_pin.errors.InvalidInput`.
    """
    check_instance(layout, "layout", TextLayout, hint="; from layout_text(text)")
    check_instance(setup, "setup", CollectionSetup)
    dt = float(setup.gains.dt)
    style = setup.style
    xyz: list[np.ndarray] = []
    writing: list[np.ndarray] = []
    strokes: list[np.ndarray] = []
    spans: list[tuple[int, int]] = []
    n = 0
    for j, pc in enumerate(layout.characters):
        own = dataclasses.replace(style, height=layout.height, center=pc.center,
                                  settle=style.settle if j == 0 else 0.0)
        plan = plan_writing(pc.char, own, Variation(), dt=dt)
        if j:
            move = pen_up_travel(xyz[-1][-1], plan.xyz[0], style, dt)
            xyz.append(move)
            writing.append(np.zeros(len(move), dtype=bool))
            n += len(move)
        spans.append((n, n + len(plan.xyz)))
        xyz.append(plan.xyz)
        writing.append(plan.writing)
        strokes.extend(plan.strokes)
        n += len(plan.xyz)
        if n > MAX_PLAN_SAMPLES:
            raise InvalidInput(
                f"the writing plan of text {layout.text!r} would last more than "
                f"{MAX_PLAN_SAMPLES * dt:g} s ({MAX_PLAN_SAMPLES} samples at dt={dt:g} s); "
                "write fewer characters"
            )
    return WritingPlan(np.concatenate(xyz), np.concatenate(writing), strokes, dt), spans


def planned_text(
    text: str | TextLayout,
    setup: CollectionSetup = CollectionSetup(),  # noqa: B008 - frozen, never mutated
    height: float = DEFAULT_TEXT_HEIGHT,
    robot: RobotModel | None = None,
    seed: int = 0,
) -> Demonstration:
    """The planned upper layer of a whole line of text: ONE
    :class:`~efb_pin.recording.Demonstration` with a recording's channels, units and 2 ms
    sampling (the model: :mod:`~efb_pin.hierarchy.planned_upper`), planned from
    :func:`plan_text`.

    Args:
        text: The text (laid out by :func:`layout_text` with ``height``), or a
            :class:`TextLayout` (then ``height`` is not used).
        setup, robot: As for :func:`~efb_pin.hierarchy.planned_upper.planned_demonstration`.
        seed: Stored as the demonstration's ``seed``.
    Returns:
        The demonstration; its ``character`` is the text, its ``meta['text']`` the layout
        (:meth:`TextLayout.to_dict`) with each character's ``samples`` [k0, k1).

    Raises what :func:`layout_text` and :func:`plan_text` raise, before the IK; and
    :class:`~efb_pin.errors.UnreachableBoard` if a planned point is out of reach.
    """
    check_instance(setup, "setup", CollectionSetup)
    robot = check_instance(robot, "robot", RobotModel, none=True,
                           hint="; e.g. setup.load_robot()") or setup.load_robot()
    seed = check_int(seed, "seed", 0)
    if isinstance(text, TextLayout):
        layout = text
    else:
        layout = layout_text(text, setup, height, robot)
    plan, spans = plan_text(layout, setup)
    meta = layout.to_dict()
    for c, (k0, k1) in zip(meta["characters"], spans):
        c["samples"] = [k0, k1]
    return demonstration_of_plan(plan, layout.text, setup, robot, Variation(), seed=seed,
                                 meta={"text": meta})

