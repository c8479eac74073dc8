"""Tests of efb_pin.operator.characters: Hershey glyph strokes, placement and resampling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from efb_pin.operator.characters import (
    FONT_NAME,
    SUPPORTED_CHARACTERS,
    character_strokes,
    glyph_aspect,
    glyph_strokes,
    resample_polyline,
)
from efb_pin.errors import InvalidInput, UnknownCharacter


def _bbox(strokes):
    pts = np.concatenate(strokes)
    return pts.min(axis=0), pts.max(axis=0)


def test_supported_characters_cover_capitals_and_digits():
    assert FONT_NAME == "futural"
    assert SUPPORTED_CHARACTERS == "ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789"


@pytest.mark.parametrize("char", list(SUPPORTED_CHARACTERS))
def test_every_glyph_is_normalised(char):
    strokes = glyph_strokes(char)
    assert len(strokes) >= 1
    for s in strokes:
        assert s.dtype == np.float64 and s.ndim == 2 and s.shape[1] == 2 and s.shape[0] >= 2
        assert np.all(np.isfinite(s))
    lo, hi = _bbox(strokes)
    assert lo[0] == pytest.approx(0.0, abs=1e-12)  # ink's left edge at x = 0
    assert hi[1] == pytest.approx(1.0, abs=1e-12)  # every capital / digit reaches the cap line
    if char == "Q":
        assert lo[1] < 0  # the tail goes below the baseline
    else:
        assert lo[1] == pytest.approx(0.0, abs=1e-12)


def test_stroke_counts_of_the_font():
    # futural: 'A' = two legs from the apex + the bar; '4' = the bent stroke + the stem;
    # 'B' = stem + two bowls; 'O' one closed loop; 'E' stem + three bars.
    counts = {c: len(glyph_strokes(c)) for c in "A4BOE"}
    assert counts == {"A": 3, "4": 2, "B": 3, "O": 1, "E": 4}


def test_y_is_up_and_drawing_order_kept():
    a = glyph_strokes("A")
    # both legs start at the apex, which is the topmost point, in the middle
    for leg in a[:2]:
        assert leg[0, 1] == pytest.approx(1.0)
        assert leg[-1, 1] == pytest.approx(0.0)
    assert a[0][0, 0] == pytest.approx(8 / 21)  # apex half-way across the 16-unit-wide 'A'
    assert a[0][-1, 0] < a[1][-1, 0]  # first leg goes to the left foot
    # the bar of 'A' is horizontal, a third of the way up (font units: y = 2 of -12..9)
    assert np.allclose(a[2][:, 1], 7 / 21)
    # 'L': the horizontal stroke lies on the baseline, not at the top
    lower = glyph_strokes("L")[1]
    assert np.allclose(lower[:, 1], 0.0)
    # '7': the horizontal bar is at the top
    flat = [s for s in glyph_strokes("7") if np.ptp(s[:, 1]) == 0]
    assert len(flat) == 1 and np.allclose(flat[0][:, 1], 1.0)
    # 'O' is closed
    o = glyph_strokes("O")[0]
    assert np.allclose(o[0], o[-1])


def test_glyph_strokes_returns_copies():
    s = glyph_strokes("B")
    s[0][:] = 99.0
    assert np.all(glyph_strokes("B")[0] < 2.0)


def test_glyph_aspect():
    assert glyph_aspect("A") == pytest.approx(16 / 21)
    assert glyph_aspect("O") == pytest.approx(16 / 21)
    assert glyph_aspect("I") == 0.0
    assert glyph_aspect("W") == pytest.approx(20 / 21)


@pytest.mark.parametrize("char", ["A", "E", "B", "8"])
def test_character_strokes_scale_and_centre(char):
    height, origin = 0.04, (0.31, -0.12)
    strokes = character_strokes(char, height, origin)
    lo, hi = _bbox(strokes)
    assert hi[1] - lo[1] == pytest.approx(height, rel=0.02)
    assert hi[0] - lo[0] == pytest.approx(height * glyph_aspect(char), rel=1e-9)
    centre = 0.5 * (lo + hi)
    assert np.allclose(centre, origin, atol=1e-12)


def test_character_strokes_resampled_stay_on_the_glyph():
    height, spacing = 0.05, 0.001
    plain = character_strokes("S", height, (0.1, 0.2))
    dense = character_strokes("S", height, (0.1, 0.2), spacing=spacing)
    assert len(plain) == len(dense)
    for p, d in zip(plain, dense):
        assert np.allclose(d[0], p[0]) and np.allclose(d[-1], p[-1])
        steps = np.linalg.norm(np.diff(d, axis=0), axis=1)
        assert steps.max() <= spacing + 1e-12
        # every dense point lies on the original polyline (distance to its segments ~ 0)
        a, b = p[:-1], p[1:]
        ab = b - a
        proj = np.einsum("nkj,kj->nk", d[:, None] - a[None], ab)
        t = np.clip(proj / np.einsum("kj,kj->k", ab, ab), 0, 1)
        dist = np.linalg.norm(d[:, None] - (a[None] + t[..., None] * ab[None]), axis=2).min(axis=1)
        assert dist.max() < 1e-12


def test_resample_straight_line_exact():
    out = resample_polyline(np.array([[0.0, 0.0], [0.4, 0.0], [1.0, 0.0]]), 0.3)
    # length 1, ceil(1 / 0.3) = 4 equal steps of 0.25
    assert np.allclose(out, [[0, 0], [0.25, 0], [0.5, 0], [0.75, 0], [1, 0]])


def test_resample_uniform_and_endpoints_exact():
    rng = np.random.default_rng(3)
    pts = np.cumsum(rng.normal(size=(30, 2)), axis=0)
    spacing = 0.05
    out = resample_polyline(pts, spacing)
    assert np.array_equal(out[0], pts[0]) and np.array_equal(out[-1], pts[-1])
    length = np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()
    n_steps = math.ceil(length / spacing)
    assert len(out) == n_steps + 1
    steps = np.linalg.norm(np.diff(out, axis=0), axis=1)
    # chords equal the arc step except where a step straddles a corner (shorter there)
    assert steps.max() <= length / n_steps + 1e-9
    assert np.median(steps) == pytest.approx(length / n_steps, rel=1e-6)


def test_resample_degenerate_inputs():
    one = resample_polyline(np.array([[1.0, 2.0]]), 0.1)
    assert one.shape == (1, 2) and np.array_equal(one, [[1.0, 2.0]])
    same = resample_polyline(np.array([[1.0, 2.0], [1.0, 2.0], [1.0, 2.0]]), 0.1)
    assert np.all(np.isfinite(same)) and np.allclose(same, [1.0, 2.0])
    # repeated vertices inside a polyline are harmless
    rep = resample_polyline(np.array([[0.0, 0.0], [0.5, 0.0], [0.5, 0.0], [1.0, 0.0]]), 0.5)
    assert np.allclose(rep, [[0, 0], [0.5, 0], [1, 0]])
    # a very short polyline keeps both ends
    short = resample_polyline(np.array([[0.0, 0.0], [1e-6, 0.0]]), 0.1)
    assert np.array_equal(short, [[0.0, 0.0], [1e-6, 0.0]])


@pytest.mark.parametrize("spacing", [0.0, -0.1, float("nan"), float("inf"), "x", None])
def test_resample_rejects_bad_spacing(spacing):
    with pytest.raises(InvalidInput, match="spacing"):
        resample_polyline(np.array([[0.0, 0.0], [1.0, 0.0]]), spacing)


@pytest.mark.parametrize(
    "points",
    [np.zeros((0, 2)), np.zeros((3,)), np.zeros((3, 3)), np.array([[0.0, np.nan], [1.0, 0.0]])],
)
def test_resample_rejects_bad_points(points):
    with pytest.raises(InvalidInput, match="points"):
        resample_polyline(points, 0.1)


@pytest.mark.parametrize("height", [0.0, -0.05, float("nan"), float("inf")])
def test_character_strokes_rejects_bad_height(height):
    with pytest.raises(InvalidInput, match="height"):
        character_strokes("A", height)


def test_character_strokes_rejects_bad_spacing_and_origin():
    with pytest.raises(InvalidInput, match="spacing"):
        character_strokes("A", 0.05, spacing=0.0)
    with pytest.raises(InvalidInput, match="origin"):
        character_strokes("A", 0.05, origin=(0.0,))
    with pytest.raises(InvalidInput, match="origin"):
        character_strokes("A", 0.05, origin=(0.0, float("nan")))


@pytest.mark.parametrize("char", ["a", "z", "", "AB", "?", " ", "é"])
def test_unknown_character(char):
    with pytest.raises(UnknownCharacter) as info:
        glyph_strokes(char)
    assert isinstance(info.value, InvalidInput)
    assert info.value.name == char
    # the message lists every supported character (UnknownCharacter sorts them)
    assert "".join(sorted(SUPPORTED_CHARACTERS)) in str(info.value)
    with pytest.raises(UnknownCharacter):
        character_strokes(char, 0.05)
    with pytest.raises(UnknownCharacter):
        glyph_aspect(char)


@pytest.mark.parametrize("char", [5, None, b"A", ["A"]])
def test_non_str_character(char):
    with pytest.raises(InvalidInput, match="str"):
        glyph_strokes(char)
