"""The exact IoU, ``iou_of_drawings(method="geometry")``, against exact geometry.

Two independent references:

* shapely (GEOS) as the oracle: each polyline buffered by half the pen width (round caps and
  joins, 64 segments per quarter circle, so that its own error is about 3e-5 in IoU), the
  buffers of a drawing united, then intersection area over union area — on every test
  drawing at every pen width, within ±0.003 (:data:`TOL`);
* answers by hand: identical drawings, disjoint ones, capsules shifted across and along,
  two dots, a dot inside a stroke, areas of a capsule, a disk and a square frame.
"""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest

import efb_pin.evaluation.geometry as geometry
from efb_pin.errors import InvalidInput
from efb_pin.evaluation import IOU_METHODS, ink_area, iou_of_drawings

# shapely is in the test extra (the oracle): a missing one is a broken install, not a skip
import shapely  # noqa: E402

#: Pen widths [mm] of the oracle test (the study's are 1-6 mm).
WIDTHS_MM = (1, 2, 3, 4, 6)
#: Largest |ours - shapely| accepted [IoU].
TOL = 0.003
#: Segments per quarter circle of the oracle's buffers: a disk's area is then low by 4e-4
#: relative (shapely's default, 8, is low by 6e-3: too coarse to judge 0.003 on dots).
QUAD_SEGS = 64


def _oracle_iou(ref, out, width):
    """IoU by shapely: |A ∩ B| / |A ∪ B| of the united round-pen buffers [m], [m]."""

    def ink(lines):
        parts = []
        for p in lines:
            p = np.asarray(p, dtype=float)
            # GEOS buffers a zero-length LineString to nothing: a dot is a Point
            single = len(p) == 1 or np.all(p == p[0])
            geom = shapely.Point(p[0]) if single else shapely.LineString(p)
            parts.append(shapely.buffer(geom, width / 2, quad_segs=QUAD_SEGS))
        return shapely.union_all(parts)

    a, b = ink(ref), ink(out)
    return shapely.intersection(a, b).area / shapely.union(a, b).area


# ----------------------------------------------------------------------------- drawings


def _line(p, q, n=2):
    """n points evenly from p to q [m], shape (n, 2)."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    return np.asarray(p, float) + t * (np.asarray(q, float) - np.asarray(p, float))


def _wave(s, x0=0.0, y0=0.0):
    """A curve 30 mm long, 16 mm high at parameters s in [0, 1] [m], shape (len(s), 2)."""
    return np.column_stack((x0 + 0.03 * s, y0 + 0.008 * np.sin(2 * np.pi * 1.3 * s)))


def _trace(path, length, seed, jitter, step=50e-6):
    """A 2 ms pen trace: ``path`` sampled every ``step`` [m] (2.5 cm/s) plus Gaussian
    jitter of std ``jitter`` [m] per coordinate, shape (n, 2)."""
    s = np.linspace(0.0, 1.0, int(length / step) + 1)
    p = path(s)
    return p + np.random.default_rng(seed).normal(0.0, jitter, p.shape)


def _loop(s):
    """A handwriting-like loop, 40 x 30 mm, about 190 mm long, at s in [0, 1]."""
    a = 2 * np.pi * 1.5 * s
    return np.column_stack((0.02 * np.cos(a) + 0.012 * s, 0.015 * np.sin(2 * a)))


def _drawings() -> dict[str, tuple[list, list]]:
    """Test cases: name -> (reference, output), each a list of (n, 2) polylines [m]."""
    cases = {}
    h = _line((0.0, 0.0), (0.03, 0.0))
    cases["horizontal line vs 0.7 mm above"] = ([h], [h + [0.0, 0.0007]])
    v = _line((0.0, 0.0), (0.0, 0.03))
    cases["vertical line vs 0.4 mm across, 5 mm along"] = ([v], [v + [0.0004, 0.005]])
    d = np.array([math.cos(math.radians(30)), math.sin(math.radians(30))])
    n = np.array([-d[1], d[0]])
    slant = _line((0.0, 0.0), 0.025 * d)
    cases["30 degree line vs 0.9 mm across"] = ([slant], [slant + 0.0009 * n])
    # a dense straight stroke exactly along the first candidate scanline direction: the
    # one case the midpoint rule integrates badly, which the choice of direction avoids
    phi = geometry._DIRECTION_OFFSET
    e = np.array([math.cos(phi), math.sin(phi)])
    along = _line((0.0, 0.0), 0.04 * e, n=800)
    cases["dense line along a scan direction vs 0.3 mm across"] = (
        [along], [along + 0.0003 * np.array([-e[1], e[0]])])
    wave = _wave(np.linspace(0.0, 1.0, 300))
    cases["curve vs shifted copy"] = ([wave], [wave + [0.0005, 0.0006]])
    x = [_line((0.0, 0.0), (0.02, 0.02)), _line((0.0, 0.02), (0.02, 0.0))]
    plus = [_line((0.01, -0.002), (0.01, 0.022)), _line((-0.002, 0.01), (0.022, 0.01))]
    cases["crossing: X vs +"] = (x, plus)
    cases["crossing: X vs one of its strokes"] = (x, x[:1])
    cases["dot vs dot 0.63 mm away"] = ([np.array([[0.0, 0.0]])], [np.array([[0.0006, 0.0002]])])
    cases["zero-length segment and dots vs a line"] = (
        [np.array([[0.001, 0.0], [0.001, 0.0]]), np.array([[0.004, 0.0003]]),
         np.array([[0.008, -0.0004]])],
        [_line((0.0, 0.0), (0.01, 0.0))])
    # 20 um of jitter (a tenth of a pixel) makes GEOS slow at wide pens: short traces
    cases["dense jittery line vs 0.8 mm above"] = (
        [_trace(lambda s: np.column_stack((0.02 * s, 0 * s)), 0.02, 1, 20e-6)],
        [_trace(lambda s: np.column_stack((0.02 * s, 0 * s + 0.0008)), 0.02, 2, 20e-6)])
    cases["dense jittery curve vs clean curve"] = (
        [_trace(lambda s: _wave(0.5 * s), 0.025, 3, 20e-6)],
        [_wave(np.linspace(0, 0.5, 100)) + [0.0003, -0.0002]])
    # real-sized: ~3800 points each, 1 um jitter as in the simulated traces; the spacing of
    # the scanlines is then the coarsest one (SCANLINES_PER_WIDTH), as for real drawings
    cases["dense 2 ms loops, 3800 points each"] = (
        [_trace(_loop, 0.19, 4, 1e-6)],
        [_trace(lambda s: _loop(s) * 1.03 + [0.0004, 0.0], 0.19, 5, 1e-6)])
    cases["far apart"] = ([h], [h + [0.0, 0.05]])
    cases["apart, bounding boxes overlapping"] = (
        [_line((0.0, 0.0), (0.02, 0.0)), _line((0.02, 0.0), (0.02, 0.02))],
        [np.array([[0.008, 0.013]])])
    cases["dot on a line, 0.2 mm off its centre"] = ([_line((0.0, 0.0), (0.02, 0.0))], [np.array([[0.01, 0.0002]])])
    cases["short stroke inside a long one"] = (
        [_line((0.0, 0.0), (0.03, 0.01))], [_line((0.01, 0.01 / 3), (0.02, 0.02 / 3))])
    return cases


DRAWINGS = _drawings()


# ----------------------------------------------------------------------------- the oracle


@pytest.mark.parametrize("name", list(DRAWINGS))
def test_geometry_iou_matches_shapely(name):
    ref, out = DRAWINGS[name]
    for width_mm in WIDTHS_MM:
        w = width_mm * 1e-3
        want = _oracle_iou(ref, out, w)
        got = iou_of_drawings(ref, out, w, method="geometry")
        assert abs(got - want) <= TOL, f"{name}, {width_mm} mm: ours {got:.5f}, shapely {want:.5f}"
    # symmetric in its two drawings
    assert iou_of_drawings(out, ref, w, method="geometry") == pytest.approx(got, abs=1e-9)


# ----------------------------------------------------------------------------- by hand

W = 0.002  # pen width [m]
R = W / 2
L = 0.03  # stroke length [m]


def _lens(s, r=R):
    """Area [m²] of the intersection of two disks of radius r [m] whose centres are s [m] apart."""
    return 2 * r**2 * math.acos(s / (2 * r)) - (s / 2) * math.sqrt(4 * r**2 - s**2)


def test_identical_and_disjoint_drawings():
    drawing = DRAWINGS["dense jittery curve vs clean curve"][0] + [np.array([[0.0, 0.02]])]
    assert iou_of_drawings(drawing, drawing, W, method="geometry") == pytest.approx(1.0, abs=1e-12)
    h = _line((0.0, 0.0), (L, 0.0))
    assert iou_of_drawings([h], [h + [0.0, 0.01]], W, method="geometry") == 0.0  # shortcut
    ref, out = DRAWINGS["apart, bounding boxes overlapping"]  # through the scanlines
    assert iou_of_drawings(ref, out, W, method="geometry") == pytest.approx(0.0, abs=1e-12)
    assert iou_of_drawings([h], [], W, method="geometry") == 0.0


@pytest.mark.parametrize("s", [0.25 * W, 0.5 * W, 0.9 * W, W])
def test_capsule_shifted_sideways(s):
    # two strokes of length L offset s across: their intersection is a strip L x (w - s)
    # plus one disk-disk lens (two half lenses at the ends); at s = w they only touch
    inter = L * (W - s) + _lens(s)
    area = L * W + math.pi * R**2
    expected = inter / (2 * area - inter)
    h = _line((0.0, 0.0), (L, 0.0))
    got = iou_of_drawings([h], [h + [0.0, s]], W, method="geometry")
    assert got == pytest.approx(expected, abs=2e-5)


def test_capsule_shifted_along_and_nested():
    # along its own axis by d < L: intersection a capsule of length L - d, union of L + d
    d = 0.004
    h = _line((0.0, 0.0), (L, 0.0))
    expected = ((L - d) * W + math.pi * R**2) / ((L + d) * W + math.pi * R**2)
    got = iou_of_drawings([h], [h + [d, 0.0]], W, method="geometry")
    assert got == pytest.approx(expected, abs=2e-5)
    # a dot inside the stroke (on its centre line): its disk over the capsule
    dot = [np.array([[0.01, 0.0]])]
    expected = math.pi * R**2 / (L * W + math.pi * R**2)
    assert iou_of_drawings([h], dot, W, method="geometry") == pytest.approx(expected, abs=2e-5)


@pytest.mark.parametrize("s", [0.1 * W, 0.5 * W, 0.95 * W])
def test_two_dots(s):
    lens = _lens(s)
    expected = lens / (2 * math.pi * R**2 - lens)
    got = iou_of_drawings([np.array([[0.0, 0.0]])], [np.array([[s, 0.0]])], W, method="geometry")
    assert got == pytest.approx(expected, abs=2e-5)


def test_ink_areas_by_hand():
    assert ink_area([_line((0.0, 0.0), (L, 0.01), n=50)], W) == pytest.approx(
        math.hypot(L, 0.01) * W + math.pi * R**2, rel=1e-5)
    for dot in ([np.array([[0.0, 0.0]])], [np.array([[0.0, 0.0], [0.0, 0.0]])]):
        assert ink_area(dot, W) == pytest.approx(math.pi * R**2, rel=2e-5)
    # a square frame of side a: rounded outer square minus the sharp inner one
    a = 0.02
    frame = np.array([[0.0, 0.0], [a, 0.0], [a, a], [0.0, a], [0.0, 0.0]])
    assert ink_area([frame], W) == pytest.approx(4 * a * W - (4 - math.pi) * R**2, rel=1e-5)
    assert ink_area([], W) == 0.0


# ----------------------------------------------------------------------------- mechanics


def test_bands_translation_and_rotation_do_not_matter(monkeypatch):
    ref, out = DRAWINGS["dense jittery curve vs clean curve"]
    base = geometry.ink_areas(ref, out, W)
    monkeypatch.setattr(geometry, "MAX_PAIRS_PER_BATCH", 5000)  # many bands of scanlines
    assert geometry.ink_areas(ref, out, W) == pytest.approx(base, rel=1e-12)
    monkeypatch.undo()
    got = iou_of_drawings(ref, out, W, method="geometry")
    moved = iou_of_drawings([p + [0.3, -0.2] for p in ref], [p + [0.3, -0.2] for p in out], W,
                            method="geometry")
    assert moved == pytest.approx(got, abs=1e-9)
    c, s = math.cos(0.7), math.sin(0.7)
    rot = np.array([[c, s], [-s, c]])
    turned = iou_of_drawings([p @ rot for p in ref], [p @ rot for p in out], W, method="geometry")
    assert turned == pytest.approx(got, abs=3e-4)  # another scan direction: within its error


def test_method_choice():
    assert inspect.signature(iou_of_drawings).parameters["method"].default == "geometry"
    assert IOU_METHODS == ("opencv", "exact", "geometry")
    h = [_line((0.0, 0.0), (L, 0.0))]
    with pytest.raises(InvalidInput, match=r"method='shapely'.*'opencv', 'exact', 'geometry'"):
        iou_of_drawings(h, h, W, method="shapely")
    with pytest.raises(InvalidInput, match="px_per_m"):
        iou_of_drawings(h, h, W, px_per_m=0.0, method="geometry")
    # the raster methods are still reachable through iou_of_drawings
    assert iou_of_drawings(h, h, W, method="exact") == 1.0


def test_runaway_drawing_is_refused():
    # a stroke a kilometre long (a diverged run): refused, not gigabytes of scanlines
    runaway = [np.array([[0.0, 0.0], [0.0, 1000.0]])]
    h = [_line((0.0, 0.0), (L, 0.0))]
    with pytest.raises(InvalidInput, match="runaway"):
        iou_of_drawings(runaway, h, 0.001, method="geometry")
