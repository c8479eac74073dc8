"""Drawings and their IoU: ink polylines, the shared raster canvas, the paper's IoU, the picture.

A *drawing* is a list of polylines of pen-tip positions on the board [m], each of
shape (n, 2) (x to the right, y up). :func:`ink_polylines` turns a simulated pen-tip
trace into a drawing. Two drawings are compared on ONE shared :class:`Canvas`:

* :func:`iou_of_drawings` inks both with a round pen of width ``pen_width`` and returns
  intersection over union of the inks (the paper's IoU, B^upper ∩ B^output / B^upper ∪
  B^output): by default of their exact areas (``method="geometry"``, :mod:`.geometry`,
  within 2e-4 of exact geometry), or of their pixels on a shared raster canvas (the
  OpenCV raster, the default before issue 22, reads about +0.01 too high on real drawings
  at a 2 mm pen);
* :func:`ink_area` is the exact area of one drawing's ink;
* :func:`save_comparison_png` writes the paper-style overlay image.

Distances and joint-angle errors are in :mod:`efb_pin.evaluation.metrics`.

Raster convention: pixel (row, col) covers the board square
``x in [x_min + col / px_per_m, x_min + (col + 1) / px_per_m)`` and
``y in (y_max - (row + 1) / px_per_m, y_max - row / px_per_m]``; rows go top-down, so
board y up is image up. With ``rasterize(method="exact")`` a pixel is inked when its
centre lies within half the pen width of a polyline (the Minkowski sum of the path and a
disk, sampled at the pixel centres); the default OpenCV raster approximates the same set.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from .._checks import check_array, check_number
from .._io import check_writable, write_bytes_atomic
from ..errors import InvalidInput, check_choice
from .geometry import ink_areas, segments

__all__ = [
    "DEFAULT_IOU_METHOD",
    "DEFAULT_PEN_WIDTH",
    "DEFAULT_PX_PER_M",
    "IOU_METHODS",
    "Canvas",
    "as_drawing",
    "ink_area",
    "ink_polylines",
    "iou",
    "iou_of_drawings",
    "rasterize",
    "save_comparison_png",
]

#: Default raster resolution [px/m]: 0.25 mm per pixel.
DEFAULT_PX_PER_M = 4000.0
#: Default pen (marker) width [m].
DEFAULT_PEN_WIDTH = 0.002
#: Largest canvas, in pixels, that :class:`Canvas` accepts.
MAX_CANVAS_PIXELS = 100_000_000

#: Colours of :func:`save_comparison_png`, BGR.
REFERENCE_BGR = (170, 170, 255)
OUTPUT_BGR = (0, 0, 0)

#: Choices of ``iou_of_drawings(method=...)``: the two rasters of :func:`rasterize`, and
#: the exact areas of :mod:`.geometry`. The default, and what every evaluation uses since
#: issue 22, is ``"geometry"`` (:data:`DEFAULT_IOU_METHOD`); the results committed before it
#: were made with ``"opencv"``, which read 0.005-0.02 too high at a 2 mm pen.
IOU_METHODS = ("opencv", "exact", "geometry")
#: The IoU method of :func:`iou_of_drawings` by default: the exact areas.
DEFAULT_IOU_METHOD = "geometry"

Polylines = Sequence[np.ndarray]


# ----------------------------------------------------------------------------- drawings


def as_drawing(polylines: Polylines, name: str) -> list[np.ndarray]:
    """Check a drawing; return its non-empty polylines as float64 (n, 2) arrays."""
    if isinstance(polylines, np.ndarray) and polylines.ndim == 2:
        raise InvalidInput(
            f"{name} must be a list of (n, 2) polylines, got one array of shape "
            f"{polylines.shape}; wrap it in a list"
        )
    try:
        items = list(polylines)
    except TypeError:
        raise InvalidInput(
            f"{name} must be a list of (n, 2) polylines, got {type(polylines).__name__}"
        ) from None
    lines = (check_array(line, f"{name}[{i}]", ("n", 2)) for i, line in enumerate(items))
    return [p for p in lines if len(p)]


def ink_polylines(xy: np.ndarray, ink: np.ndarray) -> list[np.ndarray]:
    """Split a pen-tip trace into the polylines drawn while the pen touches the board.

    Parameters
    ----------
    xy:
        Pen-tip positions on the board [m], shape (T, 2).
    ink:
        Whether the pen leaves ink at each sample, shape (T,), bool (or 0/1 integers).

    Returns
    -------
    list of arrays of shape (n, 2) [m], one per run of consecutive True samples, in
    time order; a run of one sample gives a one-point polyline (a dot).
    """
    p = check_array(xy, "xy", ("T", 2), finite=False)
    m = np.asarray(ink)
    if m.shape != (p.shape[0],):
        raise InvalidInput(
            f"ink must have shape (T,) = ({p.shape[0]},) to match xy {p.shape}, got shape {m.shape}"
        )
    if m.dtype != bool:
        if not (np.issubdtype(m.dtype, np.integer) and np.all((m == 0) | (m == 1))):
            raise InvalidInput(f"ink must be boolean (or 0/1 integers), got dtype {m.dtype}")
        m = m.astype(bool)
    edges = np.diff(np.concatenate(([0], m.astype(np.int8), [0])))
    starts = np.flatnonzero(edges == 1)
    stops = np.flatnonzero(edges == -1)
    return [p[a:b].copy() for a, b in zip(starts, stops)]


# ----------------------------------------------------------------------------- canvas


@dataclass(frozen=True)
class Canvas:
    """A rectangle of the board [m] and its raster resolution [px/m].

    ``shape`` is (H, W) = (ceil((y_max - y_min) * px_per_m), ceil((x_max - x_min) * px_per_m)).
    """

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    px_per_m: float = DEFAULT_PX_PER_M

    def __post_init__(self) -> None:
        for name in ("x_min", "x_max", "y_min", "y_max"):
            check_number(getattr(self, name), f"Canvas.{name} [m]")
        check_number(self.px_per_m, "Canvas.px_per_m", positive=True)
        if not self.x_max > self.x_min:
            raise InvalidInput(
                f"Canvas needs x_max > x_min, got x_min={self.x_min!r}, x_max={self.x_max!r}"
            )
        if not self.y_max > self.y_min:
            raise InvalidInput(
                f"Canvas needs y_max > y_min, got y_min={self.y_min!r}, y_max={self.y_max!r}"
            )
        h, w = self.shape
        if h * w > MAX_CANVAS_PIXELS:
            raise InvalidInput(
                f"Canvas of {h} x {w} px exceeds {MAX_CANVAS_PIXELS} px; lower px_per_m "
                f"(now {self.px_per_m}) or the board extent"
            )

    @property
    def shape(self) -> tuple[int, int]:
        """Raster shape (H, W) [px]."""
        w = max(1, math.ceil((self.x_max - self.x_min) * self.px_per_m - 1e-9))
        h = max(1, math.ceil((self.y_max - self.y_min) * self.px_per_m - 1e-9))
        return h, w

    def to_pixels(self, points: np.ndarray) -> np.ndarray:
        """Board points [m], shape (n, 2) -> continuous pixel coordinates (col, row), shape (n, 2).

        Pixel (row, col) spans [col, col + 1) x [row, row + 1); its centre is at
        (col + 0.5, row + 0.5).
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        cols = (p[:, 0] - self.x_min) * self.px_per_m
        rows = (self.y_max - p[:, 1]) * self.px_per_m
        return np.column_stack((cols, rows))

    @classmethod
    def around(
        cls, *polyline_lists: Polylines, margin: float = 0.01, px_per_m: float = DEFAULT_PX_PER_M
    ) -> "Canvas":
        """The smallest canvas holding every point of every given drawing, plus ``margin`` [m].

        Pass all drawings that will be compared so they share one canvas. Raises
        :class:`InvalidInput` if the drawings hold no point at all.
        """
        margin_f = check_number(margin, "margin [m]", minimum=0)
        ppm = check_number(px_per_m, "px_per_m", positive=True)
        lines = [
            p for i, d in enumerate(polyline_lists) for p in as_drawing(d, f"polyline_lists[{i}]")
        ]
        if not lines:
            raise InvalidInput("Canvas.around: the given drawings contain no point")
        pts = np.concatenate(lines)
        lo = pts.min(axis=0) - margin_f
        hi = pts.max(axis=0) + margin_f
        pad = np.maximum(0.0, 1.0 / ppm - (hi - lo)) / 2  # at least one pixel each way
        lo, hi = lo - pad, hi + pad
        return cls(float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]), ppm)


# ----------------------------------------------------------------------------- raster


def _paint_capsules(img: np.ndarray, p0: np.ndarray, p1: np.ndarray, radius: float) -> None:
    """Set every pixel whose centre is within ``radius`` [px] of a segment p0-p1 (pixel coords)."""
    h, w = img.shape
    max_len = max(2.0 * radius, 2.0)
    # cut long segments into pieces no longer than max_len: same union, bounded windows
    d = p1 - p0
    n_pieces = np.maximum(1, np.ceil(np.hypot(d[:, 0], d[:, 1]) / max_len)).astype(np.int64)
    seg = np.repeat(np.arange(len(p0)), n_pieces)
    first = np.repeat(np.cumsum(n_pieces) - n_pieces, n_pieces)
    j = np.arange(len(seg)) - first
    t0 = (j / n_pieces[seg])[:, None]
    t1 = ((j + 1) / n_pieces[seg])[:, None]
    q0 = p0[seg] + t0 * d[seg]
    q1 = p0[seg] + t1 * d[seg]

    size = int(math.ceil(max_len + 2.0 * radius)) + 2
    offs = np.arange(size)
    chunk = max(1, (1 << 17) // (size * size))
    r2 = radius * radius
    for k in range(0, len(q0), chunk):
        a, b = q0[k : k + chunk], q1[k : k + chunk]
        c0 = np.ceil(np.minimum(a[:, 0], b[:, 0]) - radius - 0.5).astype(np.int64)
        r0 = np.ceil(np.minimum(a[:, 1], b[:, 1]) - radius - 0.5).astype(np.int64)
        cols = c0[:, None, None] + offs[None, None, :]
        rows = r0[:, None, None] + offs[None, :, None]
        dx, dy = (b - a)[:, 0, None, None], (b - a)[:, 1, None, None]
        wx = cols + 0.5 - a[:, 0, None, None]
        wy = rows + 0.5 - a[:, 1, None, None]
        dd = dx * dx + dy * dy
        t = np.clip((wx * dx + wy * dy) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
        ex, ey = wx - t * dx, wy - t * dy
        hit = (ex * ex + ey * ey <= r2) & (cols >= 0) & (cols < w) & (rows >= 0) & (rows < h)
        rr, cc = np.broadcast_to(rows, hit.shape)[hit], np.broadcast_to(cols, hit.shape)[hit]
        img[rr, cc] = True
    # the pixel under every vertex, so that even a 1 px pen never vanishes
    v = np.floor(np.concatenate((p0, p1))).astype(np.int64)
    ok = (v[:, 0] >= 0) & (v[:, 0] < w) & (v[:, 1] >= 0) & (v[:, 1] < h)
    img[v[ok, 1], v[ok, 0]] = True


#: Supersampling of the OpenCV rasteriser: OpenCV draws a line of thickness t about t + 1 px
#: wide, so lines are drawn at 4x and averaged down, which leaves a quarter-pixel excess.
SUPERSAMPLE = 4


def _rasterize_opencv(lines: list[np.ndarray], canvas: Canvas, width_px: float) -> np.ndarray:
    h, w = canvas.shape
    s = SUPERSAMPLE
    big = np.zeros((h * s, w * s), dtype=np.uint8)
    shift = 4  # OpenCV fixed-point sub-pixel bits
    scale = s * (1 << shift)
    thick = max(1, int(round(width_px * s)) - 1)
    radius = max(0, int(round(width_px * s / 2.0 * (1 << shift))))
    pixels = [canvas.to_pixels(p) for p in lines]
    for pp in pixels:
        px = np.round(pp * scale).astype(np.int32)
        if len(px) > 1:
            cv2.polylines(big, [px.reshape(-1, 1, 2)], False, 255, thick, cv2.LINE_8, shift)
        for x, y in px:  # round caps and joins
            cv2.circle(big, (int(x), int(y)), radius, 255, -1, cv2.LINE_8, shift)
    img = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA) >= 128
    # the pixel under every vertex, so that even a 1 px pen never vanishes
    v = np.floor(np.concatenate(pixels)).astype(np.int64)
    ok = (v[:, 0] >= 0) & (v[:, 0] < w) & (v[:, 1] >= 0) & (v[:, 1] < h)
    img[v[ok, 1], v[ok, 0]] = True
    return img


def rasterize(
    polylines: Polylines,
    canvas: Canvas,
    pen_width: float = DEFAULT_PEN_WIDTH,
    method: str = "opencv",
) -> np.ndarray:
    """Ink image of a drawing made with a round pen.

    Parameters
    ----------
    polylines:
        The drawing: list of board positions [m], each of shape (n, 2).
    canvas:
        Board rectangle and resolution; ink outside it is clipped.
    pen_width:
        Pen diameter [m], > 0; at least one pixel is used.
    method:
        ``"opencv"`` (default): ``cv2.polylines`` with round caps (``cv2.circle``) drawn at
        4x and averaged down. ``"exact"``: every pixel whose centre lies within half the
        pen width of the path (numpy); the two agree to a fraction of a pixel and the
        tests use one to check the other. Either is a picture: the IoU of two rasters is
        off the exact geometry's by a pixel's share of the pen width (see
        :func:`iou_of_drawings`, whose ``method="geometry"`` is the exact one).

    Returns
    -------
    bool array of shape ``canvas.shape`` = (H, W); row 0 is the top (largest y).
    Round caps and joins: the inked set is the path swept by a disk of diameter
    ``pen_width``, so a straight stroke of length L covers about L*w + pi*w^2/4.
    """
    if not isinstance(canvas, Canvas):
        raise InvalidInput(f"canvas must be a Canvas, got {type(canvas).__name__}")
    if method not in ("opencv", "exact"):
        raise InvalidInput(f"method={method!r}; choose 'opencv' or 'exact'")
    lines = as_drawing(polylines, "polylines")
    width_px = max(1.0, check_number(pen_width, "pen_width", positive=True) * canvas.px_per_m)
    if not lines:
        return np.zeros(canvas.shape, dtype=bool)
    if method == "opencv":
        return _rasterize_opencv(lines, canvas, width_px)
    img = np.zeros(canvas.shape, dtype=bool)
    p0, p1 = segments([canvas.to_pixels(p) for p in lines])
    _paint_capsules(img, p0, p1, width_px / 2.0)
    return img


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union |a & b| / |a | b| of two ink images of the same shape (H, W).

    Non-boolean images count non-zero pixels as ink. Raises :class:`InvalidInput` when
    the shapes differ or when both images are empty (the ratio is undefined).
    """
    x, y = np.asarray(a), np.asarray(b)
    if x.ndim != 2:
        raise InvalidInput(f"image a must be 2-D (H, W), got shape {x.shape}")
    if y.shape != x.shape:
        raise InvalidInput(f"images must have the same shape, got a {x.shape} and b {y.shape}")
    x, y = x.astype(bool), y.astype(bool)
    union = int(np.count_nonzero(x | y))
    if union == 0:
        raise InvalidInput("IoU is undefined: both images are empty")
    return int(np.count_nonzero(x & y)) / union


def ink_area(polylines: Polylines, pen_width: float = DEFAULT_PEN_WIDTH) -> float:
    """Area [m²] of a drawing's ink: the board points within ``pen_width / 2`` [m] of a polyline.

    Exact geometry (round caps and joins; a one-point polyline is a disk), integrated by
    the scanlines of :mod:`.geometry`: a straight stroke of length L gives
    L * w + pi * w² / 4, a lone dot pi * w² / 4, both to a relative 1e-5 (measured on
    300 random ones of each at 1-6 mm).
    """
    lines = as_drawing(polylines, "polylines")
    width = check_number(pen_width, "pen_width", positive=True)
    return ink_areas(lines, [], width)[0]


def iou_of_drawings(
    ref_polylines: Polylines,
    out_polylines: Polylines,
    pen_width: float = DEFAULT_PEN_WIDTH,
    px_per_m: float = DEFAULT_PX_PER_M,
    method: str = DEFAULT_IOU_METHOD,
) -> float:
    """IoU of two drawings inked with the same round pen.

    Parameters
    ----------
    ref_polylines:
        Reference drawing (e.g. the upper layer's), list of (n, 2) [m]; must not be empty.
    out_polylines:
        Drawing to score (e.g. the autonomous run's), list of (n, 2) [m].
    pen_width:
        Pen diameter [m].
    px_per_m:
        Raster resolution [px/m] of the raster methods (checked, but not used by
        ``"geometry"``).
    method:
        One of :data:`IOU_METHODS`.

        * ``"opencv"`` (the default before issue 22, what the results committed before it
          used) and ``"exact"``: the pixel IoU of :func:`rasterize` on one shared canvas (``px_per_m``); a pen
          narrower than a pixel is widened to one. Against exact geometry at 0.25 mm
          pixels, ``"opencv"`` scored +0.009 and +0.013 too high on two real drawings at
          2 mm (+0.008 and +0.033 at 1 mm, +0.006 and +0.007 at 4 mm: its strokes come
          out about a quarter pixel too wide) and up to +0.06 on jittery test traces;
          ``"exact"`` -0.008 and +0.004 at 2 mm, and up to 0.05 on axis-parallel strokes
          and dots (whole pixel columns in or out).
        * ``"geometry"`` (the default): |A ∩ B| / |A ∪ B| of the exact inked sets A, B — the board points
          within ``pen_width / 2`` of a polyline (round caps and joins, dots as disks) —
          with no raster and no pixel (``px_per_m`` is not used): every scanline's inked
          length is exact, only the integration across the scanlines (:mod:`.geometry`,
          at least 32 per pen width) approximates. Measured against shapely (GEOS
          buffers, 64 segments per quarter circle): within 2e-4 on straight, curved,
          crossing, dotted, dense jittery 2 ms, disjoint and nested test drawings at 1-6
          mm pens and within 4e-5 on real recordings; tests/test_iou_exact.py holds it
          to ±0.003. 20-30 ms per IoU of two real drawings (~3300 points each) at any
          pen width, no slower than the OpenCV raster at 2 mm.

    Returns
    -------
    IoU in [0, 1]; 0.0 when the output drawing is empty or too far away to touch the
    reference. Raises :class:`InvalidInput` if the shared canvas of a raster method would
    exceed :data:`MAX_CANVAS_PIXELS` (e.g. an output scribbled over metres of board), if
    the drawings of ``"geometry"`` would need more than
    :data:`~efb_pin.evaluation.geometry.MAX_SCANLINES` scanlines (a runaway, 125 m across
    at 1 mm), or for an unknown ``method``.
    """
    check_choice("method", method, IOU_METHODS)
    ref = as_drawing(ref_polylines, "ref_polylines")
    out = as_drawing(out_polylines, "out_polylines")
    width = check_number(pen_width, "pen_width", positive=True)
    check_number(px_per_m, "px_per_m", positive=True)
    if not ref:
        raise InvalidInput("ref_polylines is empty: the reference drawing has no ink")
    if not out:
        return 0.0
    ref_pts, out_pts = np.concatenate(ref), np.concatenate(out)
    gap = np.maximum(
        ref_pts.min(axis=0) - out_pts.max(axis=0), out_pts.min(axis=0) - ref_pts.max(axis=0)
    )
    if np.any(gap > width):  # inks cannot touch: skip the (possibly huge) raster
        return 0.0
    if method == "geometry":
        area_ref, area_out, area_union = ink_areas(ref, out, width)
        # |A ∩ B| = |A| + |B| - |A ∪ B|; rounding can leave it a hair below 0 or above |A ∪ B|
        return min(1.0, max(0.0, (area_ref + area_out - area_union) / area_union))
    canvas = Canvas.around(ref, out, margin=width, px_per_m=px_per_m)
    return iou(rasterize(ref, canvas, width, method), rasterize(out, canvas, width, method))


# ----------------------------------------------------------------------------- images


def save_comparison_png(
    path: str | os.PathLike,
    ref_polylines: Polylines,
    out_polylines: Polylines,
    pen_width: float = DEFAULT_PEN_WIDTH,
    px_per_m: float = DEFAULT_PX_PER_M,
    overwrite: bool = False,
    title: str | None = None,
) -> Path:
    """Write a paper-style overlay: reference in light red, output in black, on white.

    Parameters
    ----------
    path:
        Output file, must end in ``.png``; written atomically.
    ref_polylines, out_polylines:
        Drawings, lists of (n, 2) board positions [m] (either may be empty, not both).
    pen_width:
        Pen diameter [m].
    px_per_m:
        Image resolution [px/m].
    overwrite:
        Replace an existing file; otherwise :class:`~efb_pin.errors.FileExistsRefused`.
    title:
        Optional caption drawn in a strip above the drawing (ASCII; other characters
        are shown as '?').

    Returns
    -------
    The path written.
    """
    p = Path(path)
    if p.suffix.lower() != ".png":
        raise InvalidInput(f"path must end in .png, got {str(p)!r}")
    check_writable(p, overwrite)
    ref = as_drawing(ref_polylines, "ref_polylines")
    out = as_drawing(out_polylines, "out_polylines")
    width = check_number(pen_width, "pen_width", positive=True)
    canvas = Canvas.around(ref, out, margin=max(2.0 * width, 0.005), px_per_m=px_per_m)
    img = np.full(canvas.shape + (3,), 255, dtype=np.uint8)
    img[rasterize(ref, canvas, width)] = REFERENCE_BGR
    img[rasterize(out, canvas, width)] = OUTPUT_BGR
    if title:
        text = "".join(c if 32 <= ord(c) < 127 else "?" for c in str(title))
        scale, thick = 0.5, 1
        (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
        strip = np.full((th + base + 12, img.shape[1], 3), 255, dtype=np.uint8)
        cv2.putText(
            strip, text, (6, th + 6), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), thick, cv2.LINE_AA
        )
        img = np.vstack((strip, img))
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise InvalidInput(f"OpenCV could not encode a {img.shape} image as PNG")
    return write_bytes_atomic(p, buf.tobytes(), overwrite=overwrite)
