"""Pen strokes of characters, taken from a single-stroke Hershey font.

The glyphs come from the ``futural`` font of the ``hershey-fonts`` package (a plain
sans-serif drawn with single strokes, like a whiteboard marker would write it).

Frames
------
*Normalised glyph frame* (:func:`glyph_strokes`): x to the right, y up, baseline at
``y = 0``, cap height ``= 1``, left edge of the glyph's ink at ``x = 0``.

*Board frame* (:func:`character_strokes`): metres on the whiteboard, same axis
directions; the glyph is scaled so that its cap height is ``height`` [m] and moved so
that the centre of its ink bounding box lies at ``origin`` [m].
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .._checks import check_array, check_number
from ..errors import InvalidInput, UnknownCharacter

__all__ = [
    "FONT_NAME",
    "SUPPORTED_CHARACTERS",
    "check_char",
    "glyph_strokes",
    "glyph_aspect",
    "resample_polyline",
    "character_strokes",
]

#: Name of the Hershey font the strokes come from.
FONT_NAME = "futural"

_WANTED = "ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789"


@functools.lru_cache(maxsize=1)
def _font() -> tuple[dict[str, tuple[np.ndarray, ...]], float, float]:
    """Load the font once: (glyphs in the font's own units, cap line, base line).

    Font units have y pointing DOWN; the cap line is above the base line, so its
    y value is smaller.
    """
    from HersheyFonts import HersheyFonts

    font = HersheyFonts()
    font.load_default_font(FONT_NAME)
    opts = font.render_options
    cap_line = float(opts["cap_line"])
    base_line = float(opts["base_line"])
    glyphs: dict[str, tuple[np.ndarray, ...]] = {}
    for char, glyph in font.all_glyphs.items():
        strokes = tuple(
            np.asarray(stroke, dtype=np.float64).reshape(-1, 2)
            for stroke in glyph.strokes
            if len(stroke)
        )
        if strokes:
            glyphs[char] = strokes
    return glyphs, cap_line, base_line


def _supported() -> str:
    glyphs = _font()[0]
    return "".join(c for c in _WANTED if c in glyphs)


#: Characters that :func:`glyph_strokes` can write: upper-case Latin letters and digits.
SUPPORTED_CHARACTERS: str = _supported()


@functools.lru_cache(maxsize=None)
def _normalised(char: str) -> tuple[np.ndarray, ...]:
    glyphs, cap_line, base_line = _font()
    unit = base_line - cap_line  # cap height in font units (> 0)
    raw = glyphs[char]
    x_left = min(float(s[:, 0].min()) for s in raw)
    out = []
    for s in raw:
        p = np.empty_like(s)
        p[:, 0] = (s[:, 0] - x_left) / unit
        p[:, 1] = (base_line - s[:, 1]) / unit  # flip: font y is down, ours is up
        p.setflags(write=False)
        out.append(p)
    return tuple(out)


def check_char(char: object) -> str:
    """``char`` if it is one of :data:`SUPPORTED_CHARACTERS`; else :class:`UnknownCharacter`
    (or :class:`InvalidInput` for a non-str) listing the supported ones."""
    if not isinstance(char, str):
        raise InvalidInput(
            f"char must be a one-character str, got {type(char).__name__} {char!r}; "
            f"supported characters are: {SUPPORTED_CHARACTERS}"
        )
    if len(char) != 1 or char not in SUPPORTED_CHARACTERS:
        raise UnknownCharacter(char, SUPPORTED_CHARACTERS)
    return char


def glyph_strokes(char: str) -> list[np.ndarray]:
    """Pen-down strokes of one glyph in the normalised glyph frame.

    Parameters
    ----------
    char:
        One character of :data:`SUPPORTED_CHARACTERS` (upper case and digits only).

    Returns
    -------
    list of arrays, each of shape (n, 2), float64, in the font's drawing order. Units
    are cap heights: x to the right with the ink's left edge at 0, y up with the
    baseline at 0 and the cap line at 1 (descenders, e.g. the tail of 'Q', go below 0).
    The arrays are fresh copies that the caller may modify.

    Raises
    ------
    UnknownCharacter
        ``char`` is not a single supported character (e.g. lower case, ``""``, ``"AB"``).
    InvalidInput
        ``char`` is not a str.
    """
    char = check_char(char)
    return [s.copy() for s in _normalised(char)]


def glyph_aspect(char: str) -> float:
    """Width / height of the ink bounding box of ``char`` (dimensionless).

    Can be 0 for glyphs that are a single vertical line ('I').
    """
    pts = np.concatenate(_normalised(check_char(char)))
    width, height = pts.max(axis=0) - pts.min(axis=0)
    return float(width / height)


def resample_polyline(points: np.ndarray, spacing: float) -> np.ndarray:
    """Resample one polyline at uniform arc-length steps.

    Parameters
    ----------
    points:
        Polyline vertices, shape (n, 2), any length unit.
    spacing:
        Largest allowed arc-length step, same unit, > 0. The polyline of length ``L`` is
        cut into ``ceil(L / spacing)`` equal steps, so the actual step is
        ``L / ceil(L / spacing) <= spacing``.

    Returns
    -------
    array of shape (m, 2): the first and last input points exactly, with the others
    evenly spaced by arc length between them. Vertices of the input are not kept, so a
    sharp corner is cut by at most one step. A single point comes back as shape (1, 2);
    a polyline of zero length as its first and last point, shape (2, 2).
    """
    p = check_array(points, "points", ("n", 2))
    if len(p) < 1:
        raise InvalidInput("points must hold at least one point, got shape (0, 2)")
    step = check_number(spacing, "spacing", positive=True)
    if p.shape[0] == 1:
        return p.copy()
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate(([0.0], np.cumsum(seg)))
    length = float(s[-1])
    if length == 0.0:
        return p[[0, -1]].copy()
    n_steps = max(1, math.ceil(length / step - 1e-9))
    targets = np.linspace(0.0, length, n_steps + 1)
    # drop zero-length segments so the arc-length abscissa is strictly increasing
    keep = np.concatenate(([True], seg > 0))
    s_k, p_k = s[keep], p[keep]
    out = np.column_stack((np.interp(targets, s_k, p_k[:, 0]), np.interp(targets, s_k, p_k[:, 1])))
    out[0] = p[0]
    out[-1] = p[-1]
    return out


def character_strokes(
    char: str,
    height: float,
    origin: tuple[float, float] = (0.0, 0.0),
    spacing: float | None = None,
) -> list[np.ndarray]:
    """Strokes of ``char`` placed on the board.

    Parameters
    ----------
    char:
        One character of :data:`SUPPORTED_CHARACTERS`.
    height:
        Cap height of the written character [m], > 0.
    origin:
        Board position (x, y) [m] of the centre of the glyph's ink bounding box.
    spacing:
        If given, each stroke is resampled with :func:`resample_polyline` at this
        arc-length step [m], > 0; otherwise the font's vertices are returned.

    Returns
    -------
    list of arrays of board positions [m], each of shape (n, 2), in drawing order.
    """
    strokes = glyph_strokes(char)
    h = check_number(height, "height", positive=True)
    try:
        ox, oy = (float(v) for v in origin)
    except (TypeError, ValueError):
        raise InvalidInput(f"origin must be a pair of numbers (x, y) [m], got {origin!r}") from None
    if not (math.isfinite(ox) and math.isfinite(oy)):
        raise InvalidInput(f"origin must be finite, got {origin!r}")
    if spacing is not None:
        check_number(spacing, "spacing", positive=True)
    pts = np.concatenate(strokes)
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    shift = np.array([ox, oy]) - h * centre
    placed = [s * h + shift for s in strokes]
    if spacing is not None:
        placed = [resample_polyline(s, spacing) for s in placed]
    return placed
