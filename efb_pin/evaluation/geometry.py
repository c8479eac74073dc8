"""Areas of pen ink from exact geometry, without a raster: the IoU of two drawings to ±0.003.

The ink of a drawing made with a round pen of width w is the set of board points within
w/2 of one of its polylines: the union of one *capsule* per segment (a rectangle with a
half-disk at each end; a one-point polyline or a zero-length segment is a disk). Its area,
and the area of the union of two such sets (from which the intersection follows,
|A ∩ B| = |A| + |B| - |A ∪ B|), are computed by scanlines:

* along one scanline, each capsule covers ONE interval (a capsule is convex), whose ends are
  given in closed form (the crossings of its two long edges and the chords of its two end
  disks);
* the intervals of one scanline are merged exactly (sorted, running maximum), so the inked
  length along every scanline is exact to rounding;
* the lengths are integrated across the scanlines with the midpoint rule, with at least
  :data:`SCANLINES_PER_WIDTH` scanlines per pen width (more for small drawings, see
  :func:`scan_spacing`).

Only the last step approximates. The inked length is a continuous function of the
scanline's position except where a straight edge of the ink runs parallel to the
scanlines: there it jumps, and the midpoint rule is off by up to half a scanline spacing
times the edge's length. The scanlines are therefore laid along the one of
:data:`SCAN_DIRECTIONS` candidate directions that the fewest long straight pieces of ink
run along (:func:`scan_direction`); every other part of the boundary — arcs, slanted
edges, the corners of dense jittery traces — costs O(spacing^1.5) or less.

Measured against shapely (GEOS buffers with 64 segments per quarter circle, unions,
intersections; tests/test_iou_exact.py): |error| <= 2e-4 in IoU on 16 test drawings
(straight, curved, crossing, dots and zero-length segments, dense jittery 2 ms traces,
disjoint, nested) at 1, 2, 3, 4 and 6 mm pens, and <= 4e-5 on real recordings ('4'
against '4', 'A' against a shifted 'A', 3200-3500 points each). With a fixed spacing
instead of :func:`scan_spacing`, the worst error on the test drawings is 1e-2 at 8
scanlines per width, 5e-3 at 16, 1.7e-3 at 32 and 4e-4 at 64 (the dots are the hardest).
Time: 20-30 ms per IoU of two real drawings, at every pen width (numpy, one core).

The limit: if long straight strokes ran along every candidate direction at once, one of
them would lie along the scanlines, and the IoU could be off by up to the spacing over the
pen width (3 % at the coarsest spacing). Handwriting has a few straight strokes, not
twelve at 15 degree steps.
"""

from __future__ import annotations

import math

import numpy as np

from .._checks import check_number
from ..errors import InvalidInput

__all__ = [
    "MAX_PAIRS_PER_BATCH",
    "MAX_SCANLINES",
    "MAX_SCANLINES_PER_WIDTH",
    "PAIR_BUDGET",
    "SCANLINES_PER_WIDTH",
    "SCAN_DIRECTIONS",
    "ink_areas",
    "scan_direction",
    "segments",
    "scan_spacing",
]

#: Coarsest scanline spacing, in scanlines per pen width. The midpoint rule's error falls
#: with the spacing h: a long straight edge slanted to the scanlines costs nothing, an exposed
#: arc top (a dot's, a stroke end's) costs O(h^1.5): a lone disk's area is off by up to 0.6 %
#: at 32 lines across it (2 % at 16, 0.2 % at 64), while dense traces, whose boundary is the
#: smooth envelope of thousands of disks, stay within 2e-4 in IoU already at 32.
SCANLINES_PER_WIDTH = 32
#: Finest scanline spacing, in scanlines per pen width (for drawings of few segments).
MAX_SCANLINES_PER_WIDTH = 1024
#: (segment, scanline) pairs that the spacing may use: it is made as fine as this budget
#: allows, between :data:`SCANLINES_PER_WIDTH` and :data:`MAX_SCANLINES_PER_WIDTH` lines per
#: width. A real drawing (~8000 segments) gets about the coarsest spacing; a few strokes and
#: dots (where an exposed arc top weighs the most) get the finest, at the same small cost.
PAIR_BUDGET = 1 << 17

#: Candidate scanline directions, spread over 180 degrees, offset from the board axes and
#: the diagonals (by 5.7 degrees) so that axis-parallel strokes are never along a candidate.
SCAN_DIRECTIONS = 12
_DIRECTION_OFFSET = 0.1  # [rad]
#: A straight piece of ink closer than this to the scanlines' direction counts against it
#: (linearly less up to this angle): at a few degrees, the jump it causes is spread over
#: enough scanlines for the midpoint rule to integrate it well.
_RISKY_ANGLE = math.radians(4.0)

#: Most scanlines accepted (a drawing 125 m across at a 1 mm pen): beyond, the drawing is
#: a runaway, and the per-scanline bookkeeping alone would take gigabytes.
MAX_SCANLINES = 4_000_000

#: Largest number of (segment, scanline) pairs held in memory at once (about 200 bytes
#: each in the temporaries); the scanlines are processed in bands of at most this many.
MAX_PAIRS_PER_BATCH = 1 << 18


def segments(lines: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Start and end points, each (k, 2), of every segment; a dot is a zero-length segment."""
    if not lines:
        return np.zeros((0, 2)), np.zeros((0, 2))
    a = [p[:-1] if len(p) > 1 else p for p in lines]
    b = [p[1:] if len(p) > 1 else p for p in lines]
    return np.concatenate(a), np.concatenate(b)


def scan_direction(p0: np.ndarray, p1: np.ndarray) -> float:
    """The scanline direction [rad from the board's x axis] for segments p0 -> p1, each (k, 2).

    Of the :data:`SCAN_DIRECTIONS` candidates, the one with the least ink length running
    within a few degrees of it: a long straight stroke along the scanlines is the one case
    the midpoint rule integrates badly (its edge is a jump in the inked length), while the
    short, variously oriented segments of a jittery trace or a curve spread evenly over all
    candidates and do not move the choice.
    """
    phi = _DIRECTION_OFFSET + np.arange(SCAN_DIRECTIONS) * (math.pi / SCAN_DIRECTIONS)
    d = p1 - p0
    length = np.hypot(d[:, 0], d[:, 1])
    keep = length > 0
    if not np.any(keep):
        return float(phi[0])
    alpha = np.arctan2(d[keep, 1], d[keep, 0])
    # |sin| of the angle between each segment and each candidate: 0 when parallel
    s = np.abs(np.sin(alpha[:, None] - phi[None, :]))
    weight = np.clip(1.0 - s / math.sin(_RISKY_ANGLE), 0.0, None)
    risk = length[keep] @ weight
    return float(phi[int(np.argmin(risk))])


def _line_range(lo: np.ndarray, hi: np.ndarray, v0: float, dv: float, n: int):
    """First and last scanline (k0, k1) within [lo, hi] [m]; scanline k is at v0 + (k + 1/2) dv."""
    k0 = np.maximum(np.ceil((lo - v0) / dv - 0.5), 0).astype(np.int64)
    k1 = np.minimum(np.floor((hi - v0) / dv - 0.5), n - 1).astype(np.int64)
    return k0, k1


def _chords(a, b, r, n, k, v):
    """Interval [lo, hi] of each capsule a-b (radius r) on each of its scanlines.

    a, b: segment ends (m, 2) in scanline coordinates (u along, v across); n: (m,) number
    of scanlines of each segment; k, v: (sum(n),) index and position [m] of those
    scanlines, segment after segment. The capsule is convex, so its chord is the span of
    the chords of its pieces — the two end disks and the two long edges (each crossed in
    one point) — whichever the scanline meets; a piece it misses gives NaN, which
    ``fmin``/``fmax`` skip. Returns (k, lo, hi) of the pairs whose chord is not empty
    (rounding can empty one at the capsule's very top or bottom).
    """
    au, av = a[:, 0], a[:, 1]
    du, dv = b[:, 0] - au, b[:, 1] - av
    length = np.hypot(du, dv)
    # per segment: long edge s (= -1, +1) is a + s r n + t (b - a), t in [0, 1], n the unit
    # normal; at height v it is crossed at u = c_s + w * du/dv, w = v - av, where
    # w - s r n_v lies in [min(0, dv), max(0, dv)]. An edge parallel to the scanlines
    # (dv = 0) adds nothing that the end disks do not cover: its range is left empty (NaN).
    slanted = dv != 0.0
    inv_len = np.divide(1.0, length, out=np.zeros_like(length), where=length > 0)
    nu, nv = -dv * inv_len, du * inv_len
    slope = np.divide(du, dv, out=np.zeros_like(du), where=slanted)
    w_lo = np.where(slanted, np.minimum(0.0, dv), np.nan)
    w_hi = np.maximum(0.0, dv)

    def rep(x):  # per segment -> per pair
        return np.repeat(x, n)

    w = v - rep(av)
    with np.errstate(invalid="ignore"):  # sqrt of a negative: NaN, the disk is missed
        ha = np.sqrt(r * r - w * w)
        hb = np.sqrt(r * r - (w - rep(dv)) ** 2)
        cu_a, cu_b = rep(au), rep(au + du)
        lo = np.fmin(cu_a - ha, cu_b - hb)
        hi = np.fmax(cu_a + ha, cu_b + hb)
        del ha, hb, cu_a, cu_b
        sl = rep(slope)
        for s in (-1.0, 1.0):
            off = s * r * nv
            ws = w - rep(off)
            hit = (ws >= rep(w_lo)) & (ws <= rep(w_hi))
            x = np.where(hit, rep(au + s * r * nu) + ws * sl, np.nan)
            lo = np.fmin(lo, x)
            hi = np.fmax(hi, x)
        keep = hi >= lo  # False where both are NaN
    return k[keep], lo[keep], hi[keep]


def _pairs(a, b, k0, k1, ka, kb, r, v0, dv):
    """(scanline, chord) pairs of the segments a-b on scanlines ka..kb-1, k relative to ka."""
    sel = (k1 >= ka) & (k0 < kb)
    a, b = a[sel], b[sel]
    lo_k, hi_k = np.maximum(k0[sel], ka), np.minimum(k1[sel], kb - 1)
    n = hi_k - lo_k + 1
    k = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n - lo_k, n)
    v = v0 + (k + 0.5) * dv
    k, lo, hi = _chords(a, b, r, n, k, v)
    return k - ka, lo, hi


def _sorted_intervals(k, lo, hi, stride):
    """The intervals as keys ordered by (scanline, start): start + k * stride, end + k * stride.

    ``stride`` exceeds every interval coordinate, so one scanline's keys never mix with the
    next one's and one sort orders by both.
    """
    start = lo + k * stride
    end = hi + k * stride
    order = np.argsort(start)  # ties in any order: the covered length is the same
    return start[order], end[order]


def _covered(start: np.ndarray, end: np.ndarray) -> float:
    """Total length covered by intervals sorted by start (keys of :func:`_sorted_intervals`).

    Each interval adds what reaches past every interval before it on its scanline; the
    running maximum of the ends never carries over to the next scanline since its keys are
    all larger.
    """
    if len(start) == 0:
        return 0.0
    reach = np.maximum.accumulate(end)
    before = np.concatenate(([-np.inf], reach[:-1]))
    return float(np.sum(np.maximum(0.0, end - np.maximum(start, before))))


def _merge(s1, e1, s2, e2):
    """Two sets of sorted interval keys merged into one sorted set."""
    start = np.concatenate((s1, s2))
    end = np.concatenate((e1, e2))
    order = np.argsort(start, kind="stable")  # two sorted runs: a merge, linear time
    return start[order], end[order]


def scan_spacing(extent_sum: float, pen_width: float) -> float:
    """Scanline spacing [m] for a pen of ``pen_width`` [m].

    ``extent_sum`` [m] is the sum over all segments of their capsules' extents across the
    scanlines, so that a spacing h costs about ``extent_sum / h`` (segment, scanline)
    pairs. The spacing is as fine as :data:`PAIR_BUDGET` pairs allow, clipped to between
    :data:`SCANLINES_PER_WIDTH` and :data:`MAX_SCANLINES_PER_WIDTH` lines per pen width.
    """
    coarsest = pen_width / SCANLINES_PER_WIDTH
    finest = pen_width / MAX_SCANLINES_PER_WIDTH
    return float(min(coarsest, max(finest, extent_sum / PAIR_BUDGET)))


def ink_areas(
    ref: list[np.ndarray], out: list[np.ndarray], pen_width: float, spacing: float | None = None,
) -> tuple[float, float, float]:
    """Areas [m²] of the ink of ``ref``, of ``out`` and of their union, for a round pen.

    Parameters
    ----------
    ref, out:
        Drawings: lists of non-empty, finite float (n, 2) polylines [m] (checked by the
        caller, e.g. with :func:`~efb_pin.evaluation.drawing.as_drawing`); either may be empty.
    pen_width:
        Pen diameter [m], > 0 (used as it is: there is no pixel to widen it to).
    spacing:
        Scanline spacing [m], > 0; default :func:`scan_spacing` (measurements of the error
        against the spacing pass it explicitly).

    Returns
    -------
    (|A|, |B|, |A ∪ B|) [m²]; the intersection is |A| + |B| - |A ∪ B|.
    """
    r = pen_width / 2.0
    a0, a1 = segments(ref)
    b0, b1 = segments(out)
    if len(a0) + len(b0) == 0:
        return 0.0, 0.0, 0.0
    phi = scan_direction(np.concatenate((a0, b0)), np.concatenate((a1, b1)))
    # scanline coordinates: u along the scanlines, v across; origin at the ink's corner so
    # that the numbers stay small (and a translated drawing gives the same result)
    c, s = math.cos(phi), math.sin(phi)
    rot = np.array([[c, -s], [s, c]])  # p @ rot = (u, v)
    a0, a1, b0, b1 = (p @ rot for p in (a0, a1, b0, b1))
    pts = np.concatenate((a0, a1, b0, b1))
    origin = pts.min(axis=0) - r
    a0, a1, b0, b1 = (p - origin for p in (a0, a1, b0, b1))
    span_u = float(pts[:, 0].max() - origin[0] + r)
    stride = 2.0 * span_u  # > every u of every chord: they lie in [0, span_u], span_u >= w
    extents = [np.abs(q[:, 1] - p[:, 1]) + 2.0 * r for p, q in ((a0, a1), (b0, b1))]
    if spacing is None:
        dv = scan_spacing(float(sum(e.sum() for e in extents)), pen_width)
    else:
        dv = check_number(spacing, "spacing [m]", positive=True)
    v0 = 0.0
    span_v = float(pts[:, 1].max() - origin[1] + r)
    if span_v / dv > MAX_SCANLINES:
        raise InvalidInput(
            f"the drawings span {span_v:.3g} m across the scanlines: more than "
            f"{MAX_SCANLINES} scanlines of {dv:.3g} m; is one of them a runaway?"
        )
    n_lines = max(1, math.ceil(span_v / dv))

    ranges = []
    per_line = np.zeros(n_lines + 1, dtype=np.int64)  # +1 / -1 where a segment's lines start / end
    for p, q in ((a0, a1), (b0, b1)):
        k0, k1 = _line_range(np.minimum(p[:, 1], q[:, 1]) - r, np.maximum(p[:, 1], q[:, 1]) + r,
                             v0, dv, n_lines)
        ranges.append((k0, k1))
        ok = k1 >= k0
        np.add.at(per_line, k0[ok], 1)
        np.add.at(per_line, k1[ok] + 1, -1)
    # bands of consecutive scanlines holding at most MAX_PAIRS_PER_BATCH pairs (or one line)
    load = np.cumsum(np.cumsum(per_line[:-1]))
    edges = [0]
    while edges[-1] < n_lines:
        base = load[edges[-1] - 1] if edges[-1] else 0
        nxt = int(np.searchsorted(load, base + MAX_PAIRS_PER_BATCH, side="right"))
        edges.append(min(n_lines, max(nxt, edges[-1] + 1)))

    len_a = len_b = len_ab = 0.0  # summed inked lengths over the scanlines [m]
    for ka, kb in zip(edges[:-1], edges[1:]):
        sa, ea = _sorted_intervals(*_pairs(a0, a1, *ranges[0], ka, kb, r, v0, dv), stride)
        sb, eb = _sorted_intervals(*_pairs(b0, b1, *ranges[1], ka, kb, r, v0, dv), stride)
        la, lb = _covered(sa, ea), _covered(sb, eb)
        len_a += la
        len_b += lb
        # where only one drawing has ink, the union is that ink: no merge, and exactly so
        len_ab += _covered(*_merge(sa, ea, sb, eb)) if len(sa) and len(sb) else la + lb
    return len_a * dv, len_b * dv, len_ab * dv
