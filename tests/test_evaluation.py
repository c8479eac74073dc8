"""Tests of efb_pin.evaluation against hand-computed or analytic answers."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from efb_pin.errors import FileExistsRefused, InvalidInput
from efb_pin.evaluation import (
    Canvas,
    angular_error_mse,
    angular_error_signed_sum,
    ink_polylines,
    iou,
    iou_of_drawings,
    mean_symmetric_distance,
    rasterize,
    save_comparison_png,
)

PPM = 4000.0  # px per m
W = 0.002  # pen width [m]
L = 0.05  # stroke length [m]


def _hline(y=0.0, x0=0.0, length=L):
    return np.array([[x0, y], [x0 + length, y]])


# ----------------------------------------------------------------------------- ink_polylines


def test_ink_polylines_splits_runs():
    xy = np.arange(16, dtype=float).reshape(8, 2)
    ink = np.array([True, True, False, True, False, False, True, True])
    parts = ink_polylines(xy, ink)
    assert [p.shape for p in parts] == [(2, 2), (1, 2), (2, 2)]
    assert np.array_equal(parts[0], xy[0:2])
    assert np.array_equal(parts[1], xy[3:4])
    assert np.array_equal(parts[2], xy[6:8])
    parts[0][:] = -1  # copies, not views
    assert xy[0, 0] == 0.0


def test_ink_polylines_edge_cases():
    xy = np.zeros((4, 2))
    assert ink_polylines(xy, np.zeros(4, bool)) == []
    whole = ink_polylines(xy, np.ones(4, bool))
    assert len(whole) == 1 and whole[0].shape == (4, 2)
    assert len(ink_polylines(xy, np.array([1, 0, 0, 1]))) == 2  # 0/1 integers accepted
    assert ink_polylines(np.zeros((0, 2)), np.zeros(0, bool)) == []


def test_ink_polylines_shape_errors():
    with pytest.raises(InvalidInput, match=r"\(5, 3\)"):
        ink_polylines(np.zeros((5, 3)), np.ones(5, bool))
    with pytest.raises(InvalidInput, match=r"\(4,\)"):
        ink_polylines(np.zeros((5, 2)), np.ones(4, bool))
    with pytest.raises(InvalidInput, match="dtype"):
        ink_polylines(np.zeros((3, 2)), np.array([0.5, 1.0, 0.0]))


# ----------------------------------------------------------------------------- Canvas


def test_canvas_around_bounds_all_drawings():
    a = [np.array([[0.0, 0.0], [0.1, 0.02]])]
    b = [np.array([[-0.05, 0.3]]), np.array([[0.2, -0.1], [0.2, -0.1]])]
    c = Canvas.around(a, b, margin=0.01)
    assert (c.x_min, c.x_max, c.y_min, c.y_max) == pytest.approx((-0.06, 0.21, -0.11, 0.31))
    assert c.px_per_m == PPM
    assert c.shape == (round(0.42 * PPM), round(0.27 * PPM))


def test_canvas_errors():
    with pytest.raises(InvalidInput, match="x_max"):
        Canvas(0.1, 0.0, 0.0, 1.0)
    with pytest.raises(InvalidInput, match="px_per_m"):
        Canvas(0.0, 1.0, 0.0, 1.0, px_per_m=0)
    with pytest.raises(InvalidInput, match="exceeds"):
        Canvas(0.0, 10.0, 0.0, 10.0, px_per_m=4000)
    with pytest.raises(InvalidInput, match="no point"):
        Canvas.around([], [])
    with pytest.raises(InvalidInput, match="margin"):
        Canvas.around([_hline()], margin=-1)


# ----------------------------------------------------------------------------- rasterize


@pytest.mark.parametrize("angle", [0.0, 0.3, math.pi / 2, 2.0])
def test_rasterized_line_area(angle):
    line = np.array([[0.0, 0.0], [L * math.cos(angle), L * math.sin(angle)]])
    canvas = Canvas.around([line], margin=0.005, px_per_m=PPM)
    img = rasterize([line], canvas, pen_width=W)
    w_px, l_px = W * PPM, L * PPM
    expected = l_px * w_px + math.pi * w_px**2 / 4  # rectangle + two half-disk caps
    assert img.dtype == bool and img.shape == canvas.shape
    assert img.sum() == pytest.approx(expected, rel=0.10)


def test_rasterized_line_width_and_orientation():
    canvas = Canvas(0.0, 0.06, 0.0, 0.04, PPM)
    img = rasterize([_hline(y=0.03, x0=0.005)], canvas, pen_width=W)
    col = img[:, int(0.03 * PPM)]
    rows = np.flatnonzero(col)
    assert len(rows) == round(W * PPM)  # 8 px thick
    # y = 0.03 is 0.01 m below the top edge (y_max = 0.04): row 40, i.e. rows 36..43
    assert rows.min() == 36 and rows.max() == 43
    assert not img[80:].any()  # nothing in the lower half


def test_rasterize_dot_and_thin_pen():
    canvas = Canvas(0.0, 0.01, 0.0, 0.01, PPM)
    dot = rasterize([np.array([[0.005, 0.005]])], canvas, pen_width=W)
    assert dot.sum() == pytest.approx(math.pi * (W * PPM / 2) ** 2, rel=0.15)
    thin = rasterize([np.array([[0.005, 0.005]])], canvas, pen_width=1e-6)
    assert thin.sum() >= 1  # at least one pixel


def test_rasterize_errors():
    canvas = Canvas(0.0, 0.01, 0.0, 0.01, PPM)
    with pytest.raises(InvalidInput, match="non-finite"):
        rasterize([np.array([[0.0, 0.0], [np.nan, 0.0]])], canvas)
    with pytest.raises(InvalidInput, match=r"\(n, 2\)"):
        rasterize([np.zeros((3, 3))], canvas)
    with pytest.raises(InvalidInput, match="wrap it in a list"):
        rasterize(np.zeros((3, 2)), canvas)
    with pytest.raises(InvalidInput, match="pen_width"):
        rasterize([_hline()], canvas, pen_width=0)
    assert not rasterize([], canvas).any()


# ----------------------------------------------------------------------------- IoU


def test_iou_identical_disjoint_and_known_overlap():
    a = np.zeros((20, 20), bool)
    b = np.zeros((20, 20), bool)
    a[0:10, 0:10] = True  # 100 px
    b[5:15, 5:15] = True  # 100 px, overlap 5 x 5 = 25
    assert iou(a, a) == 1.0
    assert iou(a, b) == pytest.approx(25 / 175)
    c = np.zeros((20, 20), bool)
    c[15:, 15:] = True
    assert iou(a, c) == 0.0
    assert iou(a.astype(np.uint8) * 255, b.astype(np.uint8)) == pytest.approx(25 / 175)


def test_iou_errors():
    with pytest.raises(InvalidInput, match=r"\(3, 3\).*\(3, 4\)"):
        iou(np.ones((3, 3), bool), np.ones((3, 4), bool))
    with pytest.raises(InvalidInput, match="both images are empty"):
        iou(np.zeros((3, 3), bool), np.zeros((3, 3), bool))


def test_iou_of_drawings_parallel_offset_lines():
    # Two pen strokes of length L, width w = 2r, offset s across: their intersection is a
    # strip L x (w - s) plus one disk-disk lens (two half lenses at the ends).
    r, s = W / 2, W / 2
    lens = 2 * r**2 * math.acos(s / (2 * r)) - (s / 2) * math.sqrt(4 * r**2 - s**2)
    inter = L * (W - s) + lens
    area = L * W + math.pi * r**2
    expected = inter / (2 * area - inter)
    got = iou_of_drawings([_hline(0.0)], [_hline(s)], pen_width=W, px_per_m=PPM)
    assert got == pytest.approx(expected, rel=0.02)


def test_iou_of_drawings_special_cases():
    ref = [_hline(0.0)]
    assert iou_of_drawings(ref, ref) == 1.0
    assert iou_of_drawings(ref, [_hline(0.01)]) == 0.0
    assert iou_of_drawings(ref, []) == 0.0
    assert iou_of_drawings(ref, [_hline(50.0)]) == 0.0  # far away: no giant canvas needed
    with pytest.raises(InvalidInput, match="ref_polylines is empty"):
        iou_of_drawings([], ref)


# ----------------------------------------------------------------------------- distances


def test_mean_distance_of_shifted_line():
    d = mean_symmetric_distance([_hline(0.0)], [_hline(0.001)], px_per_m=PPM)
    assert d == pytest.approx(0.001, abs=1e-4)


def test_mean_distance_colinear_overlap_analytic():
    # ref = [0, L], out = [delta, L + delta] on one line: each direction has a piece of
    # length delta whose distance grows from 0 to delta, mean = delta^2 / (2 L).
    delta = 0.01
    d = mean_symmetric_distance([_hline()], [_hline(x0=delta)], px_per_m=PPM)
    assert d == pytest.approx(delta**2 / (2 * L), abs=2.5e-5)


def test_mean_distance_dense_trace_and_special_cases():
    s = np.linspace(0.0, 1.0, 5000)
    circle = np.column_stack((0.03 * np.cos(2 * np.pi * s), 0.03 * np.sin(2 * np.pi * s)))
    bigger = circle * (0.032 / 0.03)  # concentric, 2 mm apart everywhere
    assert mean_symmetric_distance([circle], [bigger]) == pytest.approx(0.002, abs=1e-4)
    assert mean_symmetric_distance([circle], [circle]) == pytest.approx(0.0, abs=1e-5)
    assert mean_symmetric_distance([circle], []) == math.inf
    with pytest.raises(InvalidInput, match="ref_polylines is empty"):
        mean_symmetric_distance([], [circle])
    # a dot 3 mm away from another dot
    dots = mean_symmetric_distance([np.array([[0.0, 0.0]])], [np.array([[0.003, 0.0]])])
    assert dots == pytest.approx(0.003)


# ----------------------------------------------------------------------------- joint angles


def test_angular_error_hand_values():
    upper = np.array([[0.0, 0.0], [1.0, 2.0]])
    res = np.array([[1.0, 0.0], [0.0, 0.0]])
    # differences [[-1, 0], [1, 2]] -> squares 1, 0, 1, 4 -> mean 1.5
    assert angular_error_mse(upper, res) == pytest.approx(1.5)
    assert np.allclose(angular_error_signed_sum(upper, res), [0.0, 2.0])
    six_u = np.full((3, 6), 0.1)
    six_r = np.zeros((3, 6))
    assert angular_error_mse(six_u, six_r) == pytest.approx(0.01)
    sums = angular_error_signed_sum(six_u, six_r)
    assert sums.shape == (6,) and np.allclose(sums, 0.3)


def test_angular_error_shape_errors():
    with pytest.raises(InvalidInput, match=r"\(4, 6\).*\(4, 5\)"):
        angular_error_mse(np.zeros((4, 6)), np.zeros((4, 5)))
    with pytest.raises(InvalidInput, match=r"\(T, n\)"):
        angular_error_mse(np.zeros(4), np.zeros(4))
    with pytest.raises(InvalidInput, match="non-finite"):
        angular_error_signed_sum(np.zeros((2, 6)), np.full((2, 6), np.nan))


# ----------------------------------------------------------------------------- PNG


def test_save_comparison_png(tmp_path):
    ref = [_hline(0.0)]
    out = [_hline(0.01)]
    path = tmp_path / "cmp" / "a.png"
    written = save_comparison_png(path, ref, out, pen_width=W, px_per_m=PPM)
    assert written == path and path.exists()
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert img is not None and img.ndim == 3
    colours = {tuple(int(v) for v in c) for c in img.reshape(-1, 3)}
    assert colours == {(255, 255, 255), (170, 170, 255), (0, 0, 0)}
    # the reference (lower line, y = 0) is red and lies below the black output (y = 0.01)
    red_rows = np.flatnonzero(np.all(img == (170, 170, 255), axis=2).any(axis=1))
    black_rows = np.flatnonzero(np.all(img == (0, 0, 0), axis=2).any(axis=1))
    assert black_rows.max() < red_rows.min()

    with pytest.raises(FileExistsRefused):
        save_comparison_png(path, ref, out)
    save_comparison_png(path, ref, out, overwrite=True, title="A  IoU 0.00")
    titled = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert titled.shape[0] > img.shape[0] and titled.shape[1] == img.shape[1]
    assert sorted(p.name for p in path.parent.iterdir()) == ["a.png"]  # no temporary files left


def test_save_comparison_png_errors(tmp_path):
    with pytest.raises(InvalidInput, match=".png"):
        save_comparison_png(tmp_path / "a.jpg", [_hline()], [])
    with pytest.raises(InvalidInput, match="no point"):
        save_comparison_png(tmp_path / "b.png", [], [])
    assert list(tmp_path.iterdir()) == []


def test_opencv_rasteriser_agrees_with_exact_one():
    """The default OpenCV raster and the exact disk-sweep raster are independent ways to
    draw the same ink; at 0.25 mm/px and a 2 mm pen they must nearly coincide."""
    from efb_pin.operator.characters import character_strokes
    from efb_pin.evaluation import Canvas, iou, rasterize

    strokes = character_strokes("B", 0.06, spacing=0.001)
    canvas = Canvas.around(strokes)
    for width in (0.002, 0.004):
        a = rasterize(strokes, canvas, width, method="opencv")
        b = rasterize(strokes, canvas, width, method="exact")
        assert iou(a, b) > 0.95
        assert abs(int(a.sum()) - int(b.sum())) / b.sum() < 0.05
