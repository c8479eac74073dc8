"""Evaluating autonomous runs the paper's way: IoU of the drawings, angular error, 5 trials.

For each trial the follower runs autonomously (:func:`~efb_pin.hierarchy.runtime.run_autonomous`,
or many trials in lockstep, :func:`~efb_pin.hierarchy.runtime.run_batch`) and is compared with the upper layer's own recording (the bilateral demonstration it
replays): the IoU of the two inks at a 2 mm pen (the paper's measure) and at a 4 mm pen,
the symmetric mean distance between the inks [mm], and the angular error — the mean
squared error over time and the six used joints between the upper layer's angles and the
response angles [rad²]. (The paper's formula is a plain signed sum under an "MSE" heading;
we report the MSE, and the signed sum per joint alongside.)

Trials differ by seeded sensor noise (encoder offsets and white angle noise) and a small
initial-pose perturbation; see :class:`~efb_pin.run_settings.RunSettings`.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .._checks import check_seed
from .._io import json_text, staged_dir, write_text_atomic
from ..recording import Demonstration
from ..errors import InvalidInput
from ..hierarchy.error_feedback import correction_spectrum
from ..hierarchy.runtime import AutonomousRun, run_autonomous, run_batch
from ..hierarchy.trial import check_lower
from ..run_settings import RunSettings
from ..state import USED_JOINTS
from .drawing import DEFAULT_IOU_METHOD, ink_polylines, iou_of_drawings, save_comparison_png
from .metrics import (
    METRICS,
    angular_error_mse,
    angular_error_signed_sum,
    mean_symmetric_distance,
    summarize,
)

if TYPE_CHECKING:
    from ..learning.lower_layer import LowerLayer

__all__ = ["EVALUATION_FILES", "METRICS", "PEN_WIDTHS_MM", "Evaluation", "check_evaluation_dir",
           "diverged_text", "evaluate", "evaluate_batch", "save_evaluation", "summarize",
           "trial_metrics"]

PEN_WIDTHS_MM = (1, 2, 3, 4, 5, 6)
"""Pen widths [mm] at which every trial's IoU is computed: the paper's images came from a
camera, so the 2 mm pen of the main tables is our assumption; the curve shows how much the
conclusions depend on it."""


def trial_metrics(run: AutonomousRun, recording: Demonstration, lower=None) -> dict:
    """Metrics of one autonomous run against the upper layer's ``recording``.

    A run that diverged is scored over the recording's FULL length, as if the arm had
    stayed frozen at its last finite measured pose for the rest of it: it can only lose by
    stopping early (scoring just the part before divergence once let a run that diverged at
    once score a better angular error than every complete one). Its ink is what it drew
    before diverging. ``diverged`` holds the message. With ``lower`` (for its training
    statistics), the spectrum of the feedback's correction is summarised too.
    """
    ref = ink_polylines(recording.pen_xy, recording.ink)
    out = ink_polylines(run.pen_xy, run.ink)
    used = list(USED_JOINTS)
    th_up = recording.follower.theta[:, used]
    th = _full_length(run.theta[:, used], len(recording))
    dist = mean_symmetric_distance(ref, out) if out else float("inf")
    spectrum = {"share_above_20hz": None, "lag1_autocorr": None, "rms": 0.0}
    if lower is not None and len(run.calls.get("correction", ())):
        scale = lower.normalizer.f_std[list(lower.upper_channels)]
        dt_net = lower.recipe.dt * lower.recipe.stride if lower.recipe else 0.02
        sp = correction_spectrum(run.calls["correction"], scale, dt_net)
        spectrum = {k: sp[k] for k in spectrum}
    by_width = {w: iou_of_drawings(ref, out, w * 1e-3) for w in PEN_WIDTHS_MM}
    # the OpenCV raster's IoU, the metric of every result made before issue 22 (it reads
    # 0.005-0.02 high): kept beside the exact one so that old and new numbers can be set
    # side by side trial for trial; no table or statistic uses it
    raster = {w: iou_of_drawings(ref, out, w * 1e-3, method="opencv") for w in (2, 4)}
    return {
        "seed": run.seed,
        "iou_2mm": by_width[2],
        "iou_4mm": by_width[4],
        "iou_by_width_mm": {str(w): v for w, v in by_width.items()},
        "iou_method": DEFAULT_IOU_METHOD,
        "iou_2mm_opencv": raster[2],
        "iou_4mm_opencv": raster[4],
        "distance_mm": 1000.0 * dist,
        "angular_mse": angular_error_mse(th_up, th),
        "angular_signed_sum": angular_error_signed_sum(th_up, th).tolist(),
        "ink_fraction": float(np.mean(run.ink)) if len(run.ink) else 0.0,
        "diverged": run.diverged,
        "correction_share_above_20hz": spectrum["share_above_20hz"],
        "correction_lag1_autocorr": spectrum["lag1_autocorr"],
        "correction_rms": spectrum["rms"],
        "recovery_s": _recovery(run, recording),
    }


def _recovery(run, recording) -> float | None:
    """Seconds from the end of a push until the pen is back within 1 mm of the upper
    layer's inked path (None without a push, or if it never came back)."""
    from .metrics import recovery_time

    window = (getattr(run, "extra", None) or {}).get("push_window_s")
    if not window or not np.any(recording.ink):
        return None
    return recovery_time(run.pen_xy, recording.pen_xy[recording.ink], window[1], recording.dt)


def _full_length(theta: np.ndarray, n: int) -> np.ndarray:
    """``theta`` (m, C) extended to n rows by holding its last finite row (zeros if none)."""
    theta = np.asarray(theta, dtype=np.float64)[:n]
    finite = np.flatnonzero(np.all(np.isfinite(theta), axis=1))
    m = int(finite[-1]) + 1 if len(finite) else 0
    out = np.empty((n, theta.shape[1]))
    out[:m] = theta[:m]
    out[m:] = theta[m - 1] if m else 0.0
    return out


@dataclass
class Evaluation:
    """Per-trial metrics, their mean ± std, and the last trial's run (for pictures)."""

    trials: list[dict]
    summary: dict
    last_run: AutonomousRun
    settings: RunSettings
    first_run: AutonomousRun | None = None

    def to_dict(self) -> dict:
        return {"settings": self.settings.to_dict(), "summary": self.summary, "trials": self.trials}


def evaluate(
    lower: LowerLayer,
    recording: Demonstration,
    settings: RunSettings = RunSettings(),
    trials: int = 5,
    seed: int = 0,
    progress: bool = False,
) -> Evaluation:
    """Run ``trials`` autonomous trials (seeds seed, seed+1, ...) of ``lower`` replaying the
    upper layer's ``recording``, and compute the metrics.

    A stop (:class:`efb_pin._stop.StopRequested`, under ``efb-pin``'s signal handling) after
    one trial or more has finished raises with ``.evaluation`` set to the
    :class:`Evaluation` of the finished trials, so a caller can keep them (``efb-pin run``
    writes them)."""
    from .._checks import MAX_TRIALS, check_instance, check_int
    from .._progress import progress_bar

    check_lower(lower)
    check_instance(recording, "recording", Demonstration)
    check_instance(settings, "settings", RunSettings)
    trials = check_int(trials, "trials", 1, MAX_TRIALS)
    seed = check_seed(seed, "seed", offset=trials - 1)  # trial seeds seed .. seed + trials - 1
    rows = []
    run = first = None
    label = "w/ feedback" if settings.feedback else "w/o feedback"
    try:
        for i in progress_bar(range(trials), desc=f"{recording.character!r} {label}",
                              unit="trial", disable=not progress):
            done = run_autonomous(lower, recording, settings, seed=seed + i)
            rows.append(trial_metrics(done, recording, lower))
            run, first = done, first or done
    except KeyboardInterrupt as exc:  # a stop: the finished trials go with it
        if rows:
            exc.evaluation = Evaluation(rows, summarize(rows), run, settings, first)
        raise
    return Evaluation(rows, summarize(rows), run, settings, first)


def evaluate_batch(
    lower: LowerLayer,
    recording: Demonstration,
    settings: RunSettings = RunSettings(),  # noqa: B008 - frozen, never mutated
    trials: int = 5,
    seed: int = 0,
    batch: int = 64,
    exact: bool = True,
) -> Evaluation:
    """:func:`evaluate` with the trials run ``batch`` at a time in lockstep
    (:func:`~efb_pin.hierarchy.runtime.run_batch`, each trial the bits of its run alone): the
    same :class:`Evaluation` (seeds seed, seed + 1, ...)."""
    from .._checks import MAX_TRIALS, check_int

    # MAX_TRIALS: the lockstep batch holds every trial's records at once (efb_pin._checks)
    trials = check_int(trials, "trials", 1, MAX_TRIALS)
    batch = check_int(batch, "batch", 1, MAX_TRIALS)
    rows, first, run = [], None, None
    for start in range(0, trials, batch):
        seeds = list(range(seed + start, seed + min(start + batch, trials)))
        for run in run_batch(lower, recording, settings, seeds, exact=exact):
            rows.append(trial_metrics(run, recording, lower))
            first = first or run
    return Evaluation(rows, summarize(rows), run, settings, first)


EVALUATION_FILES = ("metrics.json", "trials.csv", "drawing.png")
"""The files :func:`save_evaluation` writes (and the only ones its folder may hold)."""


def check_evaluation_dir(out_dir: str | Path, overwrite: bool = False) -> Path:
    """Check, before any simulation, that :func:`save_evaluation` may write ``out_dir``
    (see :func:`~efb_pin._io.check_output_dir`)."""
    from .._io import check_output_dir

    return check_output_dir(out_dir, overwrite, EVALUATION_FILES, "evaluation folder")


def diverged_text(summary: dict) -> str:
    """``"0 of 5 trials diverged"``, from a :func:`summarize` summary."""
    return f"{summary['n_diverged']} of {summary['n_trials']} trials diverged"


def save_evaluation(
    out_dir: str | Path,
    ev: Evaluation,
    recording: Demonstration,
    info: dict,
    overwrite: bool = False,
) -> list[Path]:
    """Write metrics.json, trials.csv and drawing.png (the paper's style) into ``out_dir``.

    The folder is written whole: built aside in ``<out_dir>.partial`` and renamed into place
    (an existing folder is replaced whole with ``overwrite``, refused otherwise, and so is
    a folder holding other files). ``metrics.json`` is strict JSON: a non-finite number
    (e.g. the distance of a trial without ink) is ``null`` with a ``"nonfinite"`` flag
    beside it. The summary's ``n_diverged`` is in ``metrics.json``, each trial's
    ``diverged`` in ``trials.csv``, and the count in the drawing's title.
    """
    doc = {"info": info} | ev.to_dict()
    metrics = json_text(doc)  # before any file: a document that cannot be written fails here
    buf = io.StringIO()
    cols = ["seed", *METRICS, "ink_fraction", "diverged"]
    w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore")
    w.writeheader()
    for row in ev.trials:
        w.writerow(row)
    s = ev.summary
    iou = s["iou_2mm"]
    iou_text = "—" if iou["mean"] is None else f"{iou['mean']:.2f}±{iou['std']:.2f}"
    title = (
        f"{recording.character} {'w/' if ev.settings.feedback else 'w/o'} feedback  IoU {iou_text}"
    )
    if s.get("n_diverged"):
        title += f"  ({s['n_diverged']}/{s['n_trials']} diverged)"
    final = Path(out_dir)
    with staged_dir(final, overwrite, EVALUATION_FILES, "evaluation folder") as tmp:
        write_text_atomic(tmp / "metrics.json", metrics)
        write_text_atomic(tmp / "trials.csv", buf.getvalue())
        save_comparison_png(
            tmp / "drawing.png",
            ink_polylines(recording.pen_xy, recording.ink),
            ink_polylines(ev.last_run.pen_xy, ev.last_run.ink),
            title=title,
        )
    return [final / name for name in EVALUATION_FILES]
