"""The paper's measures beyond the IoU: distances between drawings, joint-angle errors, and
their summaries and tables.

* :func:`mean_symmetric_distance` is the mean distance between two pen paths [m];
* :func:`angular_error_mse` is the paper's joint-angle error between the upper layer's
  angles and the response [rad²] (:func:`angular_error_signed_sum`: its formula read
  literally);
* :func:`summarize` gives mean ± std of each metric over trials, :func:`metric_table` a
  Markdown table of such summaries (the demo, the study and the benchmarks print these).

The IoU of two drawings is in :mod:`efb_pin.evaluation.drawing`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .._checks import check_array, check_number
from ..errors import InvalidInput
from ..operator.characters import resample_polyline
from .drawing import DEFAULT_PX_PER_M, Polylines, as_drawing
from .geometry import segments

__all__ = [
    "recovery_time",
    "METRICS",
    "METRIC_COLUMNS",
    "angular_error_mse",
    "angular_error_signed_sum",
    "markdown_table",
    "mean_std",
    "mean_symmetric_distance",
    "summarize",
]

# ----------------------------------------------------------------------------- distances


def _decimate(p: np.ndarray, tol: float) -> np.ndarray:
    """Drop vertices closer than ``tol`` to the previous kept one (the last one is always kept)."""
    if len(p) <= 2:
        return p
    keep = [0]
    last = p[0]
    for i in range(1, len(p) - 1):
        if math.hypot(p[i, 0] - last[0], p[i, 1] - last[1]) >= tol:
            keep.append(i)
            last = p[i]
    keep.append(len(p) - 1)
    return p[keep]


def _directed_mean_distance(a: list[np.ndarray], b: list[np.ndarray], res: float) -> float:
    """Mean distance [m] from points sampled every <= ``res`` [m] along drawing a to drawing b."""
    pts = np.concatenate([resample_polyline(p, res) for p in a])
    p0, p1 = segments([_decimate(p, 0.25 * res) for p in b])
    d = p1 - p0
    dd = np.einsum("ij,ij->i", d, d)
    inv = np.where(dd > 0, 1.0 / np.where(dd > 0, dd, 1.0), 0.0)
    best = np.empty(len(pts))
    chunk = max(1, (1 << 16) // max(1, len(p0)))
    for k in range(0, len(pts), chunk):
        q = pts[k : k + chunk]
        wx = q[:, 0, None] - p0[None, :, 0]
        wy = q[:, 1, None] - p0[None, :, 1]
        t = np.clip((wx * d[None, :, 0] + wy * d[None, :, 1]) * inv[None, :], 0.0, 1.0)
        ex, ey = wx - t * d[None, :, 0], wy - t * d[None, :, 1]
        best[k : k + chunk] = np.min(ex * ex + ey * ey, axis=1)
    return float(np.mean(np.sqrt(best)))


def mean_symmetric_distance(
    ref_polylines: Polylines, out_polylines: Polylines, px_per_m: float = DEFAULT_PX_PER_M
) -> float:
    """Symmetric mean distance between two pen paths [m].

    ``0.5 * (mean_{p in ref} dist(p, out) + mean_{q in out} dist(q, ref))``, where the
    means run over points taken uniformly by arc length along each path (one point for
    a dot) and ``dist`` is the exact distance to the other drawing's polylines. The pen
    width does not enter: this compares pen-tip paths (centre lines).

    Parameters
    ----------
    ref_polylines, out_polylines:
        Drawings, lists of (n, 2) board positions [m]; ``ref_polylines`` must not be empty.
    px_per_m:
        Resolution [1/m]: paths are sampled every ``1 / px_per_m`` and vertices of the
        other path closer than ``0.25 / px_per_m`` are merged, so the result is accurate
        to about a quarter of a pixel.

    Returns
    -------
    Distance [m]; ``inf`` when the output drawing is empty.
    """
    ref = as_drawing(ref_polylines, "ref_polylines")
    out = as_drawing(out_polylines, "out_polylines")
    res = 1.0 / check_number(px_per_m, "px_per_m", positive=True)
    if not ref:
        raise InvalidInput("ref_polylines is empty: the reference drawing has no ink")
    if not out:
        return math.inf
    return 0.5 * (_directed_mean_distance(ref, out, res) + _directed_mean_distance(out, ref, res))


# ----------------------------------------------------------------------------- joint angles


def _angles_pair(theta_upper: np.ndarray, theta_res: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = check_array(theta_upper, "theta_upper", ("T", "n"))
    if a.shape[0] < 1 or a.shape[1] < 1:
        raise InvalidInput(f"theta_upper must have shape (T, n) with T, n >= 1, got {a.shape}")
    return a, check_array(theta_res, "theta_res", a.shape)


def angular_error_mse(theta_upper: np.ndarray, theta_res: np.ndarray) -> float:
    """Mean squared joint-angle error [rad^2], averaged over time and joints.

    ``mean_{k, j} (theta_upper[k, j] - theta_res[k, j])^2`` for arrays of shape (T, n)
    [rad] (n = 6 joints in the paper's tables). This is the quantity the paper reports
    under the heading "MSE"; see :func:`angular_error_signed_sum` for its equation taken
    literally.
    """
    a, b = _angles_pair(theta_upper, theta_res)
    return float(np.mean((a - b) ** 2))


def angular_error_signed_sum(theta_upper: np.ndarray, theta_res: np.ndarray) -> np.ndarray:
    """Per-joint signed sum of the angle error [rad], shape (n,).

    ``sum_k (theta_upper[k] - theta_res[k])`` for arrays of shape (T, n) [rad]: the
    paper's angular-error equation read literally (no square, no mean). The section
    is headed MSE and the reported numbers are MSE, so use :func:`angular_error_mse`
    to compare with the paper; this signed sum only shows a systematic bias.
    """
    a, b = _angles_pair(theta_upper, theta_res)
    return np.sum(a - b, axis=0)


# ----------------------------------------------------------------------------- summaries

#: The metrics every trial is scored by: key, label, number format.
METRIC_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("iou_2mm", "IoU 2 mm", "{:.3f}"),
    ("iou_4mm", "IoU 4 mm", "{:.3f}"),
    ("distance_mm", "distance [mm]", "{:.2f}"),
    ("angular_mse", "angular MSE [rad²]", "{:.2e}"),
)
METRICS = tuple(key for key, _, _ in METRIC_COLUMNS)


def recovery_time(pen_xy: np.ndarray, path_xy: np.ndarray, t_end: float, dt: float,
                  within: float = 1e-3) -> float | None:
    """How long after ``t_end`` [s] (the end of a push) the pen tip ``pen_xy`` (T, 2) [m]
    first comes back within ``within`` [m] of the upper layer's path ``path_xy`` (n, 2) [m]
    (its inked samples): seconds, 0 if it never left, None if it never came back."""
    pen = np.asarray(pen_xy, dtype=np.float64)
    path = np.asarray(path_xy, dtype=np.float64)
    if path.ndim != 2 or path.shape[1] != 2 or not len(path):
        raise InvalidInput(f"path_xy must be a non-empty (n, 2) array, got {path.shape}")
    k0 = int(round(t_end / dt))
    after = pen[k0:]
    for k, p in enumerate(after):  # nearest path point per sample, stop at the first hit
        if np.min(np.sum((path - p) ** 2, axis=1)) <= within**2:
            return k * dt
    return None


def summarize(trials: list[dict]) -> dict:
    """Mean and (population) std of each metric of :data:`METRICS` over trials."""
    out = {}
    for m in METRICS:
        vals = np.array([np.inf if t[m] is None else t[m] for t in trials], dtype=float)
        if np.all(np.isfinite(vals)):
            out[m] = {"mean": float(np.mean(vals)), "std": float(np.std(vals))}
        else:  # e.g. no ink at all: an infinite distance; JSON has no inf, so null + count
            out[m] = {"mean": None, "std": None, "n_nonfinite": int(np.sum(~np.isfinite(vals)))}
    out["n_trials"] = len(trials)
    out["n_diverged"] = sum(1 for t in trials if t["diverged"])
    return out


def mean_std(mean: float | None, std: float | None, fmt: str) -> str:
    """``"mean ± std"`` in ``fmt`` (e.g. ``"{:.3f}"``); ``"—"`` for a missing value."""
    if mean is None or std is None:
        return "—"
    return f"{fmt.format(mean)} ± {fmt.format(std)}"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A GitHub-style Markdown pipe table of text cells: the ``header`` row, a ``|---|``
    separator and one line per row, joined by newlines (no trailing one). The package's one
    table maker: the study report's tables, the beyond-studies' and the README's copies of
    them are all made with it, so that they stay cell for cell alike."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)
