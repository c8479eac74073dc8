"""The plotting kit the study's figures are drawn with (matplotlib: Agg, no pyplot), and the
readers of the store's files they draw from.

Used by the paper's figures (:mod:`.figures`) and the figures of the studies beyond the
paper (:mod:`.beyond`), so that both look alike: one font size, one resolution, the
evaluation images' colours (the upper layer light red, the robot's ink black), one colour
per network, white backgrounds, PNG and SVG written atomically. A panel without data says
why (:func:`note`) rather than failing.
"""

from __future__ import annotations

import json
import math
import re
import zipfile
from pathlib import Path
from typing import Iterable

import numpy as np

from .._io import atomic_path
from ..errors import InvalidInput
from ..evaluation import (
    DEFAULT_PEN_WIDTH,
    REFERENCE_BGR,
    Canvas,
    ink_polylines,
    rasterize,
)

__all__ = [
    "DPI",
    "FONT",
    "INK_RGB",
    "NETWORK_COLOURS",
    "OTHER_COLOURS",
    "REFERENCE_RGB",
    "SAFE_NAME",
    "colour",
    "empty_figure",
    "figure",
    "load_history",
    "load_traces",
    "note",
    "ordered",
    "panel_image",
    "row_canvas",
    "save",
    "style",
    "xy_ink",
]

#: Font size of labels and titles [pt]; ticks one smaller.
FONT = 9
#: Resolution of the PNG files [dots per inch].
DPI = 150

# Colours (matplotlib RGB): the upper layer in the evaluation images' light red, ink black.
REFERENCE_RGB = tuple(c / 255 for c in REFERENCE_BGR[::-1])
INK_RGB = (0.0, 0.0, 0.0)
#: A colour per network; other networks take :data:`OTHER_COLOURS` in turn.
NETWORK_COLOURS = {"mlp": "#2c6fbb", "lstm": "#d9822b"}
OTHER_COLOURS = ("#4d9a4d", "#8e5ea2", "#8c6d31", "#666666")

#: What a store key must look like before it is used in a path (no '/', no '..').
SAFE_NAME = re.compile(r"[0-9A-Za-z][0-9A-Za-z_.-]{0,200}")
_MAX_PANEL_PX = 700  # longest side of a rasterised drawing panel [px]


# ----------------------------------------------------------------------------- order


def ordered(values: Iterable[str], preferred: tuple[str, ...] = ()) -> list[str]:
    """Distinct values: the preferred ones first (in that order), then by first appearance."""
    seen: list[str] = []
    for v in values:
        if v not in seen:
            seen.append(v)
    return [v for v in preferred if v in seen] + [v for v in seen if v not in preferred]


# ----------------------------------------------------------------------------- store


def load_traces(store: Path, doc: dict) -> tuple[dict | None, str]:
    """The first trial's traces of the evaluation document ``doc``
    (``<store>/eval/<key>.npz``: ``pen_xy`` [m] (T, 2), ``ink`` (T,), ``theta`` [rad] (T, 6)
    and the upper layer's ``upper_*`` of the same), or ``None`` and why when they cannot be
    read."""
    key = str(doc.get("key", ""))
    if not SAFE_NAME.fullmatch(key):
        return None, "no valid key"
    path = Path(store) / "eval" / f"{key}.npz"
    if not path.is_file():
        return None, "traces missing"
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: np.asarray(z[k]) for k in z.files}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        return None, f"traces unreadable ({type(exc).__name__})"
    return arrays, ""


def xy_ink(arrays: dict, prefix: str) -> list[np.ndarray] | None:
    """Ink polylines [m], each (n, 2), of ``<prefix>pen_xy`` / ``<prefix>ink`` of
    :func:`load_traces`' arrays (non-finite samples cut strokes); None if they are absent
    or malformed."""
    xy, ink = arrays.get(prefix + "pen_xy"), arrays.get(prefix + "ink")
    if xy is None or ink is None:
        return None
    xy = np.asarray(xy, dtype=np.float64)
    ink = np.asarray(ink)
    if xy.ndim != 2 or xy.shape[1] != 2 or ink.shape != (xy.shape[0],):
        return None
    ok = np.all(np.isfinite(xy), axis=1)
    try:
        return ink_polylines(np.where(ok[:, None], xy, 0.0), ink.astype(bool) & ok)
    except InvalidInput:
        return None


def load_history(store: Path, training: dict) -> tuple[dict | None, str]:
    """The training history (``<store>/<training key>/history.json``: epochs and losses) of
    a stored evaluation's ``training`` (``None`` and why when it cannot be read)."""
    key = str(training.get("key", ""))
    if not SAFE_NAME.fullmatch(key):
        return None, "no valid training key"
    path = Path(store) / key / "history.json"
    try:
        h = json.loads(path.read_text())
    except FileNotFoundError:
        return None, "history.json missing"
    except (OSError, ValueError) as exc:
        return None, f"history.json unreadable ({type(exc).__name__})"
    if not isinstance(h, dict):
        return None, "history.json is not an object"
    return h, ""


# ----------------------------------------------------------------------------- matplotlib


def figure(width: float, height: float):
    """A white matplotlib ``Figure`` of ``width`` x ``height`` [inch] with the Agg canvas
    and the constrained layout (no pyplot: no global state, no display needed)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), facecolor="white", layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def style(ax, grid: str | None = "y") -> None:
    """The house style of an axes: white, no top and right spines, small ticks, a light
    grid along ``grid`` (``"x"``, ``"y"``, ``"both"`` or None)."""
    ax.set_facecolor("white")
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    ax.tick_params(which="both", labelsize=FONT - 1)
    if grid:
        ax.grid(True, axis=grid, color="#dddddd", linewidth=0.6)
        ax.set_axisbelow(True)


def note(ax, text: str) -> None:
    """An empty panel that says why it is empty."""
    ax.set_axis_off()
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center",
            fontsize=FONT, color="#777777", wrap=True)


def save(fig, out_dir: Path, name: str) -> list[Path]:
    """Write ``fig`` as ``<out_dir>/<name>.png`` (:data:`DPI`) and ``.svg`` (without a date,
    so the same figure gives the same bytes), each atomically; return the two paths."""
    paths = []
    for fmt in ("png", "svg"):
        path = out_dir / f"{name}.{fmt}"
        kw = {"metadata": {"Date": None}} if fmt == "svg" else {}
        with atomic_path(path, overwrite=True) as tmp:
            fig.savefig(tmp, format=fmt, dpi=DPI, facecolor="white", **kw)
        paths.append(path)
    return paths


def empty_figure(text: str):
    """A small figure that only says ``text`` (why there is nothing to draw)."""
    fig = figure(6.0, 2.0)
    note(fig.add_subplot(), text)
    return fig


def colour(net: str, nets: list[str]) -> str:
    """The colour of network ``net``: its own in :data:`NETWORK_COLOURS`, else the next of
    :data:`OTHER_COLOURS` in the order of ``nets``."""
    if net in NETWORK_COLOURS:
        return NETWORK_COLOURS[net]
    others = [n for n in nets if n not in NETWORK_COLOURS]
    return OTHER_COLOURS[others.index(net) % len(OTHER_COLOURS)] if net in others else "#666666"


# ----------------------------------------------------------------------------- drawings


def row_canvas(refs: list[list[np.ndarray]], outs: list[list[np.ndarray]]):
    """One canvas for a row of drawing panels: around its references' polylines [m],
    widened to its inks' within limits; ``(Canvas, centre [m] (2,))``, or ``(None, None)``
    with nothing to draw."""
    ref_pts = [p for d in refs for p in d if len(p)]
    out_pts = [p for d in outs for p in d if len(p)]
    if not ref_pts and not out_pts:
        return None, None
    base = np.concatenate(ref_pts or out_pts)
    lo, hi = base.min(axis=0), base.max(axis=0)
    centre = (lo + hi) / 2
    size = float(max(np.max(hi - lo), 0.01))
    margin = max(0.004, 0.12 * size)
    lo_v, hi_v = lo - margin, hi + margin
    if out_pts:  # show stray ink, but not further than half the character's size away
        allp = np.concatenate(out_pts)
        reach = max(0.01, 0.5 * size)
        lo_v = np.minimum(lo_v, np.maximum(allp.min(axis=0) - margin, lo - reach))
        hi_v = np.maximum(hi_v, np.minimum(allp.max(axis=0) + margin, hi + reach))
    ppm = min(4000.0, _MAX_PANEL_PX / float(np.max(hi_v - lo_v)))
    canvas = Canvas(float(lo_v[0]), float(hi_v[0]), float(lo_v[1]), float(hi_v[1]), ppm)
    return canvas, centre


def panel_image(canvas: Canvas, ref, out) -> np.ndarray:
    """An RGB image (H, W, 3) of ``canvas``: the reference polylines in
    :data:`REFERENCE_RGB` under the ink's in :data:`INK_RGB`, both with the IoU's pen."""
    img = np.ones(canvas.shape + (3,), dtype=np.float32)
    pen = max(DEFAULT_PEN_WIDTH, 1.0 / canvas.px_per_m)
    if ref:
        img[rasterize(ref, canvas, pen)] = REFERENCE_RGB
    if out:
        img[rasterize(out, canvas, pen)] = INK_RGB
    return img
