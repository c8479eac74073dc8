"""The paper's figures of a study: PNG and SVG, drawn with the kit of :mod:`.plots`.

:func:`write_figures` draws, from the evaluation documents of a study's parts (and the
traces and training histories beside them in the store):

* ``drawings`` — a grid, one row per character and one column per network x (without,
  with feedback): the robot's ink (black) over the upper layer's drawing (light red), both
  rasterised with the 2 mm pen of the IoU, with that trial's IoU (2 mm) in the corner.
  Every panel of a row has the same scale (millimetres from the centre of the row's
  reference drawing).
* ``bars_iou``, ``bars_angular`` — IoU (2 mm pen) and angular MSE, mean ± (population) std
  over every trial of every training seed and recording, grouped by character.
* ``joint_traces`` — J1, J2 and J4 of one trial against the upper layer's recording,
  without and with feedback.
* ``loss_curves`` — training and validation loss of every training of the study.

The drawings, bars and traces use one part (``main`` if there is one, else the first)
and, in it, one training setup (upper content ``theta,dtheta,tau`` and training timing
``paper`` when present, else the first found), and the two run variants
:data:`RUN_WITHOUT` and :data:`RUN_WITH`. Missing pieces (a network, a character, a run
variant, a trace file, a history) leave their panel empty with a note; a figure with no
data at all is still written, holding the note. Every file is written atomically.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from ..errors import InvalidInput
from . import plots
from .plots import FONT, INK_RGB, REFERENCE_RGB
from .tasks import taught

__all__ = [
    "CAPTIONS",
    "FIGURE_NAMES",
    "FigureList",
    "RUN_WITH",
    "RUN_WITHOUT",
    "TITLES",
    "select_drawings",
    "write_figures",
]

#: The figures :func:`write_figures` writes, in order (each as ``<name>.png`` and ``<name>.svg``).
FIGURE_NAMES = ("drawings", "bars_iou", "bars_angular", "iou_vs_pen", "joint_traces",
                "loss_curves")

#: A title per figure (the report's headings).
TITLES = {
    "drawings": "Drawings",
    "bars_iou": "IoU (2 mm pen)",
    "bars_angular": "Angular error",
    "iou_vs_pen": "IoU against pen width",
    "joint_traces": "Joint angles J1, J2, J4",
    "loss_curves": "Training and validation loss",
}

#: A caption per figure (the report shows them under the images).
CAPTIONS = {
    "iou_vs_pen": (
        "IoU of the robot's ink against the upper layer's at pen widths of 1 to 6 mm (mean "
        "over all trials of all seeds and recordings; dashed without, solid with feedback). "
        "The paper's images came from a camera: the 2 mm pen of the tables is our assumption."
    ),
    "drawings": (
        "Autonomous drawings of the first trial: the robot's ink (black) over the upper "
        "layer's drawing (light red), 2 mm pen, IoU (2 mm) of that trial in the corner. "
        "Rows: characters; columns: network without / with error feedback. Smallest "
        "training seed and recording of each cell."
    ),
    "bars_iou": (
        "IoU (2 mm pen), mean ± std over all trials of all training seeds and recordings."
    ),
    "bars_angular": (
        "Angular error (MSE over time and joints J1 J2 J4 J5 J6 J7) between the upper "
        "layer's recording and the response, mean ± std over all trials of all training "
        "seeds and recordings."
    ),
    "joint_traces": (
        "Joint angles J1, J2 and J4 of one trial (black) against the upper layer's "
        "recording (light red), without and with error feedback."
    ),
    "loss_curves": (
        "Training loss (with input noise) and validation loss of every training of the "
        "study, MSE in normalised units."
    ),
}

#: The run variant drawn as "without feedback" (timing: the network's own).
RUN_WITHOUT = {"feedback": False}
#: The run variant drawn as "with feedback".
RUN_WITH = {"feedback": True, "reading": "previous", "gain": 1.0, "timing": "train"}

PREFERRED_CONTENT = "theta,dtheta,tau"
PREFERRED_TIMING = "paper"
NETWORK_ORDER = ("mlp", "lstm")
FEEDBACK_LABEL = {False: "w/o feedback", True: "w/ feedback"}

DT = 0.002  # trace sample period [s]
TRACE_JOINTS = ((0, "J1"), (1, "J2"), (2, "J4"))  # columns of theta (J1 J2 J4 J5 J6 J7)

TRACE_REFERENCE = "#f08080"  # the upper layer's joint traces: the drawings' light red


class FigureList(list):
    """The paths written by :func:`write_figures` (PNG then SVG of each figure, in order).

    ``info`` says what each figure drew: for ``drawings`` the rows, columns, the number
    of panels drawn and the missing ones with why; for the others the bars, lines or
    columns drawn and the notes.
    """

    def __init__(self, paths: Iterable[Path] = (), info: dict | None = None):
        super().__init__(paths)
        self.info: dict = info if info is not None else {}


# ----------------------------------------------------------------------------- documents


def _training(doc: dict) -> dict:
    t = doc.get("training")
    return t if isinstance(t, dict) else {}


def _run(doc: dict) -> dict:
    r = doc.get("run")
    return r if isinstance(r, dict) else {}


def _feedback_of(doc: dict) -> bool | None:
    """True / False when the document's run is :data:`RUN_WITH` / :data:`RUN_WITHOUT`."""
    r = _run(doc)
    if r.get("timing", "train") != "train":
        return None
    # another law or a fault makes it a study beyond the paper's comparison
    if any(k in r for k in ("law", "ki", "kd", "noise_scale", "push_force", "push_duration",
                            "board_offset", "torque_scale")):
        return None
    if r.get("feedback") is False:
        return False
    if r.get("feedback") is True and r.get("reading", "previous") == RUN_WITH["reading"]:
        try:
            if float(r.get("gain", 1.0)) == RUN_WITH["gain"]:
                return True
        except (TypeError, ValueError):
            return None
    return None


def _int(v: Any, default: int = 10**9) -> int:
    try:
        return int(v)
    except (TypeError, ValueError):
        return default


def _finite(v: Any) -> float | None:
    if isinstance(v, bool):
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _pick_part(parts: dict[str, list[dict]]) -> tuple[str | None, list[dict]]:
    if not isinstance(parts, dict) or not parts:
        return None, []
    if parts.get("main"):
        return "main", list(parts["main"])
    for name, docs in parts.items():
        if docs:
            return name, list(docs)
    name = next(iter(parts))
    return name, []


def _setup(doc: dict) -> tuple[str, str, str]:
    t = _training(doc)
    return str(t.get("content", "")), str(t.get("timing", "")), taught(t)


def _primary_setup(docs: list[dict]) -> tuple[str, str] | None:
    """The (content, training timing, teaching set) the comparison figures use (the
    paper's content and timing first, then the first teaching set the part lists)."""
    setups = plots.ordered(_setup(d) for d in docs if _feedback_of(d) is not None)
    if not setups:
        return None
    return min(setups, key=lambda s: (s[0] != PREFERRED_CONTENT, s[1] != PREFERRED_TIMING,
                                      setups.index(s)))


def _comparison_docs(parts: dict[str, list[dict]]) -> tuple[str | None, tuple | None, list]:
    """(part name, setup, the part's documents of that setup run as w/o or w/ feedback)."""
    name, docs = _pick_part(parts)
    docs = [d for d in docs if isinstance(d, dict)]
    setup = _primary_setup(docs)
    chosen = [d for d in docs if _feedback_of(d) is not None and _setup(d) == setup]
    return name, setup, chosen


def _axes_of(docs: list[dict]) -> tuple[list[str], list[str]]:
    nets = plots.ordered((str(_training(d).get("network", "?")) for d in docs), NETWORK_ORDER)
    chars = plots.ordered(str(d.get("character", "?")) for d in docs)
    return nets, chars


def select_drawings(parts: dict[str, list[dict]]) -> dict[tuple[str, str, bool], dict]:
    """The document of every drawn (network, character, feedback) panel.

    From the part ``main`` (else the first non-empty part) and its training setup (see the
    module docstring): for each (network, character, with feedback?) the document with the
    smallest training seed, then the smallest recording index, run as :data:`RUN_WITHOUT`
    (``False``) or :data:`RUN_WITH` (``True``). Panels without such a document are absent.
    """
    _, _, docs = _comparison_docs(parts)
    best: dict[tuple[str, str, bool], dict] = {}
    for d in docs:
        k = (str(_training(d).get("network", "?")), str(d.get("character", "?")), _feedback_of(d))
        rank = (_int(_training(d).get("seed")), _int(d.get("recording")), str(d.get("key", "")))
        if k not in best or rank < best[k][0]:
            best[k] = (rank, d)
    return {k: v[1] for k, v in best.items()}


# ----------------------------------------------------------------------------- traces of one trial


def _theta(arrays: dict | None, name: str) -> np.ndarray | None:
    if arrays is None:
        return None
    th = arrays.get(name)
    if th is None:
        return None
    th = np.asarray(th, dtype=np.float64)
    if th.ndim != 2 or th.shape[0] < 1 or th.shape[1] < 3:
        return None
    return th


# ----------------------------------------------------------------------------- labels


def _net_label(net: str) -> str:
    return net.upper()


def _setup_label(part: str | None, setup: tuple | None) -> str:
    if setup is None:
        return ""
    content, timing, taught = setup
    s = f"part {part}: upper = [{content}], training timing {timing}"
    return s + (f", taught {taught}" if "+" in taught else "")


# ----------------------------------------------------------------------------- drawings


def _drawings(parts: dict, store: Path) -> tuple[Any, dict]:
    from matplotlib.patches import Patch

    part, setup, _ = _comparison_docs(parts)
    sel = select_drawings(parts)
    nets, chars = _axes_of(list(sel.values()))
    columns = [(n, fb) for n in nets for fb in (False, True)]
    info: dict = {"part": part, "setup": list(setup) if setup else None, "rows": chars,
                  "columns": [f"{_net_label(n)} {FEEDBACK_LABEL[fb]}" for n, fb in columns],
                  "panels": 0, "drawn": [], "missing": []}
    if not sel:
        info["note"] = "no evaluation without / with feedback"
        return plots.empty_figure("Drawings: no evaluation without / with feedback to draw"), info

    # load everything first: each row shares one canvas
    loaded: dict = {}
    for key, doc in sel.items():
        arrays, why = plots.load_traces(store, doc)
        ref = plots.xy_ink(arrays, "upper_") if arrays is not None else None
        out = plots.xy_ink(arrays, "") if arrays is not None else None
        if arrays is not None and (ref is None or out is None):
            why = "traces incomplete"
        loaded[key] = (doc, ref, out, why)

    ncol, nrow = len(columns), len(chars)
    fig = plots.figure(1.0 + 2.1 * ncol, 0.6 + 2.1 * nrow)
    axes = fig.subplots(nrow, ncol, squeeze=False)
    for i, c in enumerate(chars):
        row = [loaded.get((n, c, fb)) for n, fb in columns]
        good = [r for r in row if r is not None and r[1] is not None and r[2] is not None]
        try:
            canvas, centre = plots.row_canvas([r[1] for r in good], [r[2] for r in good])
        except InvalidInput:
            canvas, centre = None, None
        for j, (n, fb) in enumerate(columns):
            ax = axes[i][j]
            label = f"{_net_label(n)} {FEEDBACK_LABEL[fb]} '{c}'"
            if i == 0:
                ax.set_title(f"{_net_label(n)}\n{FEEDBACK_LABEL[fb]}", fontsize=FONT + 1)
            entry = loaded.get((n, c, fb))
            if entry is None:
                info["missing"].append({"panel": label, "why": "no evaluation"})
                plots.note(ax, "no evaluation")
                continue
            doc, ref, out, why = entry
            if ref is None or out is None or canvas is None:
                why = why or "no ink to draw"
                info["missing"].append({"panel": label, "why": why})
                plots.note(ax, why)
                continue
            img = plots.panel_image(canvas, ref, out)
            ext = 1000.0 * np.array([canvas.x_min - centre[0], canvas.x_min - centre[0]
                                     + canvas.shape[1] / canvas.px_per_m,
                                     canvas.y_max - centre[1] - canvas.shape[0] / canvas.px_per_m,
                                     canvas.y_max - centre[1]])
            ax.imshow(img, extent=tuple(ext), origin="upper", interpolation="antialiased")
            ax.set_aspect("equal")
            plots.style(ax, grid=None)
            for side in ("top", "right"):
                ax.spines[side].set_visible(True)
            for s in ax.spines.values():
                s.set_color("#bbbbbb")
            trials = doc.get("trials") or [{}]
            v = _finite(trials[0].get("iou_2mm")) if isinstance(trials[0], dict) else None
            ax.text(0.04, 0.96, "IoU —" if v is None else f"IoU {v:.2f}",
                    transform=ax.transAxes, ha="left", va="top", fontsize=FONT,
                    bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8, "pad": 1.5})
            if i == nrow - 1:
                ax.set_xlabel("x [mm]", fontsize=FONT)
            if j == 0:
                ax.set_ylabel(f"'{c}'\ny [mm]", fontsize=FONT)
            info["panels"] += 1
            info["drawn"].append(label)
    # row labels for rows whose first panel is missing
    for i, c in enumerate(chars):
        if not axes[i][0].axison:
            axes[i][0].text(0.02, 0.5, f"'{c}'", transform=axes[i][0].transAxes,
                            ha="left", va="center", fontsize=FONT + 2)
    fig.legend(handles=[Patch(color=REFERENCE_RGB, label="upper layer (reference)"),
                        Patch(color=INK_RGB, label="autonomous (robot)")],
               loc="outside lower center", ncol=2, fontsize=FONT, frameon=False)
    return fig, info


# ----------------------------------------------------------------------------- bars


def _bars(parts: dict, metric: str, ylabel: str) -> tuple[Any, dict]:
    part, setup, docs = _comparison_docs(parts)
    nets, chars = _axes_of(docs)
    values: dict[tuple[str, str, bool], list[float]] = {}
    for d in docs:
        k = (str(_training(d).get("network", "?")), str(d.get("character", "?")), _feedback_of(d))
        for t in d.get("trials") or []:
            v = _finite(t.get(metric)) if isinstance(t, dict) else None
            if v is not None:
                values.setdefault(k, []).append(v)
    info: dict = {"part": part, "setup": list(setup) if setup else None, "groups": chars,
                  "bars": {}}
    if not values:
        info["note"] = f"no finite {metric}"
        return plots.empty_figure(f"{ylabel}: no trials with a finite value"), info

    series = [(n, fb) for n in nets for fb in (False, True)]
    fig = plots.figure(max(4.5, 1.2 + 0.55 * len(series) * len(chars)), 3.4)
    ax = fig.add_subplot()
    plots.style(ax)
    width = 0.8 / len(series)
    x0 = np.arange(len(chars))
    for s, (n, fb) in enumerate(series):
        xs, means, stds = [], [], []
        for g, c in enumerate(chars):
            vals = values.get((n, c, fb))
            if not vals:
                continue
            xs.append(x0[g] + (s - (len(series) - 1) / 2) * width)
            means.append(float(np.mean(vals)))
            stds.append(float(np.std(vals)))
            info["bars"][f"{_net_label(n)} {FEEDBACK_LABEL[fb]} '{c}'"] = {
                "mean": means[-1], "std": stds[-1], "n": len(vals)}
        if not xs:
            continue
        colour = plots.colour(n, nets)
        ax.bar(xs, means, width * 0.92, yerr=stds, capsize=3,
               color=colour if fb else "white", edgecolor=colour, linewidth=1.2,
               hatch=None if fb else "///", error_kw={"elinewidth": 0.9, "ecolor": "#333333"},
               label=f"{_net_label(n)} {FEEDBACK_LABEL[fb]}")
    ax.set_xticks(x0, [f"'{c}'" for c in chars], fontsize=FONT + 1)
    ax.set_xlabel("character", fontsize=FONT)
    ax.set_ylabel(ylabel, fontsize=FONT)
    ax.set_ylim(bottom=0)
    if metric == "angular_mse":
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3))
    fig.legend(loc="outside lower center", fontsize=FONT - 1, frameon=False,
               ncol=min(4, len(series)) if len(series) * len(chars) > 8 else 2)
    if setup:
        ax.set_title(_setup_label(part, setup), fontsize=FONT - 1, color="#555555")
    return fig, info


def _iou_vs_pen(parts: dict) -> tuple[Any, dict]:
    part, setup, docs = _comparison_docs(parts)
    nets, chars = _axes_of(docs)
    curves: dict[tuple[str, str, bool], dict[float, list[float]]] = {}
    for d in docs:
        k = (str(_training(d).get("network", "?")), str(d.get("character", "?")), _feedback_of(d))
        for t in d.get("trials") or []:
            for w, v in ((t.get("iou_by_width_mm") or {}) if isinstance(t, dict) else {}).items():
                v = _finite(v)
                if v is not None:
                    curves.setdefault(k, {}).setdefault(float(w), []).append(v)
    info: dict = {"part": part, "lines": {}}
    if not curves:
        info["note"] = "no IoU by pen width in the documents"
        return plots.empty_figure("IoU against pen width: no data"), info
    fig = plots.figure(max(4.0, 2.6 * len(chars)), 3.0)
    axes = fig.subplots(1, len(chars), sharey=True, squeeze=False)[0]
    for ax, c in zip(axes, chars):
        plots.style(ax, "both")
        for n in nets:
            for fb in (False, True):
                pts = curves.get((n, c, fb))
                if not pts:
                    continue
                ws = sorted(pts)
                ys = [float(np.mean(pts[w])) for w in ws]
                info["lines"][f"{_net_label(n)} {FEEDBACK_LABEL[fb]} '{c}'"] = dict(zip(ws, ys))
                ax.plot(ws, ys, color=plots.colour(n, nets), linestyle="-" if fb else "--",
                        marker="o", markersize=3, label=f"{_net_label(n)} {FEEDBACK_LABEL[fb]}")
        ax.set_title(f"'{c}'", fontsize=FONT)
        ax.set_xlabel("pen width [mm]", fontsize=FONT)
        ax.set_ylim(0, 1)
    axes[0].set_ylabel("IoU [-]", fontsize=FONT)
    handles, labels = axes[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", fontsize=FONT - 1, frameon=False,
                   ncol=4)
    return fig, info


# ----------------------------------------------------------------------------- traces


def _joint_traces(parts: dict, store: Path) -> tuple[Any, dict]:
    sel = select_drawings(parts)
    nets, chars = _axes_of(list(sel.values()))
    pairs = [(n, c) for n in nets for c in chars if (n, c, False) in sel or (n, c, True) in sel]
    info: dict = {"network": None, "character": None, "columns": [], "missing": []}
    if not pairs:
        info["note"] = "no evaluation without / with feedback"
        return plots.empty_figure("Joint traces: no evaluation without / with feedback"), info
    net, char = ("mlp", "4") if ("mlp", "4") in pairs else pairs[0]
    info.update(network=net, character=char)

    fig = plots.figure(8.0, 6.0)
    axes = fig.subplots(len(TRACE_JOINTS), 2, squeeze=False, sharey="row")
    sub = []
    for j, fb in enumerate((False, True)):
        doc = sel.get((net, char, fb))
        arrays, why = (None, "no evaluation") if doc is None else plots.load_traces(store, doc)
        th, up = _theta(arrays, "theta"), _theta(arrays, "upper_theta")
        if arrays is not None and (th is None or up is None):
            why = "joint traces incomplete"
        axes[0][j].set_title(FEEDBACK_LABEL[fb], fontsize=FONT + 1)
        if th is None or up is None:
            info["missing"].append({"column": FEEDBACK_LABEL[fb], "why": why})
            for i in range(len(TRACE_JOINTS)):
                plots.note(axes[i][j], why if i == 0 else "")
            continue
        info["columns"].append(FEEDBACK_LABEL[fb])
        if doc is not None:
            seeds = doc.get("trial_seeds") or [None]
            sub.append((FEEDBACK_LABEL[fb], seeds[0]))
        for i, (col, name) in enumerate(TRACE_JOINTS):
            ax = axes[i][j]
            plots.style(ax, grid="both")
            ax.plot(np.arange(len(up)) * DT, up[:, col], color=TRACE_REFERENCE, linewidth=2.4,
                    label="upper layer")
            ax.plot(np.arange(len(th)) * DT, th[:, col], color="black", linewidth=0.9,
                    label="autonomous")
            if j == 0 or not axes[i][0].axison:
                ax.set_ylabel(f"{name} [rad]", fontsize=FONT)
            if i == len(TRACE_JOINTS) - 1:
                ax.set_xlabel("time [s]", fontsize=FONT)
            if i == 0 and len(info["columns"]) == 1:
                ax.legend(fontsize=FONT - 1, frameon=False, loc="best")
    doc0 = sel.get((net, char, False)) or sel.get((net, char, True)) or {}
    t = _training(doc0)
    if len({s for _, s in sub}) == 1:
        trial = f", trial seed {sub[0][1]}"
    else:
        trial = "".join(f", {lab}: trial seed {s}" for lab, s in sub)
    fig.suptitle(f"{_net_label(net)} writing '{char}': training seed {t.get('seed')}, "
                 f"recording {doc0.get('recording')}{trial}", fontsize=FONT + 1)
    return fig, info


# ----------------------------------------------------------------------------- losses


def _loss_curves(parts: dict, store: Path) -> tuple[Any, dict]:
    trainings: dict[str, dict] = {}
    for docs in (parts or {}).values():
        for d in docs or []:
            if isinstance(d, dict):
                t = _training(d)
                k = str(t.get("key", ""))
                if k and k not in trainings:
                    trainings[k] = t
    def rank(kv):
        net = str(kv[1].get("network"))
        pos = NETWORK_ORDER.index(net) if net in NETWORK_ORDER else len(NETWORK_ORDER)
        return (pos, net, str(kv[1].get("content")), str(kv[1].get("timing")),
                _int(kv[1].get("seed")), kv[0])

    order = sorted(trainings.items(), key=rank)
    info: dict = {"lines": [], "missing": []}
    curves = []
    for key, t in order:
        h, why = plots.load_history(store, t)
        label = (f"{_net_label(str(t.get('network', '?')))} / {t.get('content', '?')} / "
                 f"{t.get('timing', '?')} / seed {t.get('seed', '?')}")
        if h is None:
            info["missing"].append({"training": label, "why": why})
            continue
        ep = h.get("epoch") or []
        got = {}
        for name in ("train_loss", "val_loss"):
            ys = h.get(name) or []
            pts = [(e, _finite(y)) for e, y in zip(ep, ys)]
            pts = [(float(e), y) for e, y in pts
                   if y is not None and y > 0 and _finite(e) is not None]
            if pts:
                got[name] = np.array(pts)
        if not got:
            info["missing"].append({"training": label, "why": "no positive finite losses"})
            continue
        curves.append((label, str(t.get("network")), got))
        info["lines"].append(label)
    if not curves:
        info["note"] = "no training history"
        return plots.empty_figure("Loss curves: no training history found"), info

    fig = plots.figure(9.0, 3.6 + 0.17 * ((len(curves) + 2) // 3))
    axes = fig.subplots(1, 2, sharey=True)
    import matplotlib as mpl
    from matplotlib.ticker import MaxNLocator

    cmap = mpl.colormaps["tab20" if len(curves) > 10 else "tab10"]
    styles = ("-", "--", ":", "-.")
    handles = []
    for i, (label, _, got) in enumerate(curves):
        colour = cmap(i % cmap.N)
        ls = styles[(i // cmap.N) % len(styles)]
        ln = None
        for ax, name in zip(axes, ("train_loss", "val_loss")):
            if name in got:
                (ln,) = ax.plot(got[name][:, 0], got[name][:, 1], color=colour, linestyle=ls,
                                linewidth=1.1, label=label)
        handles.append(ln)
    for ax, title in zip(axes, ("training loss (with input noise)", "validation loss")):
        plots.style(ax, grid="both")
        ax.set_yscale("log")
        ax.set_xlabel("epoch", fontsize=FONT)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_title(title, fontsize=FONT + 1)
    axes[0].set_ylabel("MSE (normalised units)", fontsize=FONT)
    fig.legend(handles=handles, labels=[c[0] for c in curves], loc="outside lower center",
               ncol=min(3, len(curves)), fontsize=FONT - 1, frameon=False)
    return fig, info


# ----------------------------------------------------------------------------- entry


def write_figures(out_dir: Path, parts: dict[str, list[dict]], store: Path) -> list[Path]:
    """Write the study's figures as PNG and SVG into ``out_dir``; return the paths.

    Parameters
    ----------
    out_dir:
        Folder of the figures (created if needed); existing figures are replaced.
    parts:
        Part name -> its evaluation documents (``efb_pin.study.eval``).
    store:
        The store folder: ``eval/<key>.npz`` traces and ``<training key>/history.json``.

    Returns
    -------
    A :class:`FigureList`: ``<name>.png`` and ``<name>.svg`` for each name of
    :data:`FIGURE_NAMES`, in that order; its ``info`` says what each figure drew. A figure
    whose drawing fails is written as a note saying so (``info[name]["error"]``), so one
    bad document never costs the others.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    store = Path(store)
    builders = {
        "drawings": lambda: _drawings(parts, store),
        "bars_iou": lambda: _bars(parts, "iou_2mm", "IoU (2 mm pen) [-]"),
        "bars_angular": lambda: _bars(parts, "angular_mse", "angular MSE [rad²]"),
        "iou_vs_pen": lambda: _iou_vs_pen(parts),
        "joint_traces": lambda: _joint_traces(parts, store),
        "loss_curves": lambda: _loss_curves(parts, store),
    }
    result = FigureList()
    for name in FIGURE_NAMES:
        try:
            fig, info = builders[name]()
        except Exception as exc:  # noqa: BLE001 - a figure must never stop the report
            info = {"error": f"{type(exc).__name__}: {exc}"}
            fig = plots.empty_figure(f"{name}: could not be drawn ({type(exc).__name__}: {exc})")
        result.info[name] = info
        result.extend(plots.save(fig, out, name))
    return result
