"""What the studies beyond the paper add to a report: a gain sweep of the feedback law, the
whole alphabet (with how far each character lies from the training data), faults, and the
planned upper layer against the replayed one.

Each builder looks at a part's evaluations and draws only when the part holds that kind of
study (P gains at three or more values; ten or more characters; pushes at the pen tip;
cells on the planned upper layer), so the paper's own study is unaffected. The first three
look at the cells on a replayed recording only (the paper's upper layer): a part that also
plans its upper layer gets their tables and figures of the replayed cells, and the planned
layer's own tables beside them (:func:`_planned_tables`).

A study's table and its figures live together here (see :mod:`efb_pin.study`): they come
from one selection of the part's evaluations and, for the alphabet, one set of paired
effects. They are drawn with the kit of :mod:`.plots`, as the paper's figures are; the
novelty of a character is the metric :func:`efb_pin.evaluation.novelty.novelty`, and
:func:`novelty_by_char` computes it for a study's plan (it loads the plan's trainings).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from ..evaluation.metrics import markdown_table
from ..evaluation.novelty import novelty
from . import plots
from .plots import FONT, INK_RGB, REFERENCE_RGB
from .spec import FAULT_DEFAULTS
from .stats import cluster_difference, paired_effect
from .tasks import RecordTask, taught, taught_characters, upper_of

__all__ = ["extra_figures", "extra_tables", "novelty_by_char"]

_EXTRA_KEYS = ("law", "ki", "kd", *FAULT_DEFAULTS)


def _plain(run: dict) -> bool:
    """The paper's P law (any gain), no faults, the network's own timing."""
    return run.get("timing", "train") == "train" and not any(k in run for k in _EXTRA_KEYS)


def _mean(docs: list[dict], metric: str) -> float | None:
    vals = [t.get(metric) for d in docs for t in d["trials"]]
    vals = [v for v in vals if v is not None]
    return float(np.mean(vals)) if vals else None


# ----------------------------------------------------------------------------- gain sweep


def _gain_sweep(name: str, docs: list[dict]):
    p_docs = [d for d in docs if _plain(d["run"]) and d["run"].get("reading", "previous") == "previous"]
    gains = sorted({0.0 if not d["run"]["feedback"] else d["run"]["gain"] for d in p_docs})
    if len(gains) < 3:
        return None
    other = [d for d in docs if d["run"]["feedback"] and d["run"].get("law", "p") != "p"
             and not any(k in d["run"] for k in FAULT_DEFAULTS)]
    nets = plots.ordered(d["training"]["network"] for d in docs)
    chars = plots.ordered(d["character"] for d in docs)
    fig = plots.figure(3.2 * len(chars), 5.0)
    axes = fig.subplots(2, len(chars), squeeze=False)
    info: dict = {"part": name, "gains": gains, "points": {}, "diverged": {}}
    for j, c in enumerate(chars):
        for i, (metric, ylabel) in enumerate((("iou_2mm", "IoU 2 mm [-]"),
                                              ("angular_mse", "angular MSE [rad²]"))):
            ax = axes[i][j]
            plots.style(ax, "both")
            for n in nets:
                xs, ys = [], []
                for g in gains:
                    sel = [d for d in p_docs if d["character"] == c and d["training"]["network"] == n
                           and (0.0 if not d["run"]["feedback"] else d["run"]["gain"]) == g]
                    m = _mean(sel, metric) if sel else None
                    n_div = sum(1 for d in sel for t in d["trials"] if t.get("diverged"))
                    if n_div:
                        info["diverged"][f"{n} '{c}' g={g:g}"] = n_div
                        ax.annotate(f"{n_div} div.", (g, m or 0), fontsize=FONT - 2, color="#b00")
                    if m is not None:
                        xs.append(g)
                        ys.append(m)
                        info["points"][f"{n} '{c}' {metric} g={g:g}"] = m
                ax.plot(xs, ys, marker="o", markersize=3, color=plots.colour(n, nets),
                        label=f"{n.upper()} P")
                # one point per law setting, the mean over its seeds x recordings x trials
                # as for the P curve (not one point per document)
                groups: dict = {}
                for d in other:
                    if d["character"] == c and d["training"]["network"] == n:
                        r = d["run"]
                        groups.setdefault((r["law"], r["gain"], r["ki"], r.get("kd", 0.0)),
                                          []).append(d)
                for (law, kp, ki, kd), sel in groups.items():
                    m = _mean(sel, metric)
                    if m is None:
                        continue
                    mk = "s" if law == "pi" else "^"
                    lab = f"{law.upper()} ki={ki:g}" + (f" kd={kd:g}" if law == "pid" else "")
                    ax.plot([kp], [m], marker=mk, linestyle="none",
                            color=plots.colour(n, nets), markerfacecolor="white",
                            label=f"{n.upper()} {lab}")
                    info["points"][f"{n} '{c}' {metric} {lab} kp={kp:g}"] = m
            if i == 0:
                ax.set_title(f"'{c}'", fontsize=FONT + 1)
            else:
                ax.set_xlabel("feedback gain kp [-] (0 = without feedback)", fontsize=FONT)
                ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3))
            if j == 0:
                ax.set_ylabel(ylabel, fontsize=FONT)
    handles, labels = axes[0][0].get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    fig.legend(uniq.values(), uniq.keys(), loc="outside lower center", ncol=4,
               fontsize=FONT - 1, frameon=False)
    return fig, info


# ----------------------------------------------------------------------------- alphabet


def _alphabet(name: str, docs: list[dict], store: Path | None, novelty_of: dict,
              fname: str | None = None):
    """``(tables, figures)`` of an alphabet part (figures only with a ``store``): per
    teaching set its own table and figures, then (with two or more sets) what the wider
    sets buy on the characters none of them was taught. A part of several networks or
    upper contents gets all of that per (network, content), each titled with them.

    ``novelty_of``: character -> novelty, or teaching set -> (character -> novelty);
    ``fname``: the figures' file-name stem (default ``name``)."""
    plain = [d for d in docs if _plain(d["run"])]
    if len(plots.ordered(d["character"] for d in plain)) < 10:
        return [], []
    fname = fname or name
    setups = plots.ordered((d["training"]["network"], d["training"]["content"]) for d in plain)
    if len(setups) > 1:  # one network and content at a time: never pooled across them
        tables, figs = [], []
        for net, content in setups:
            sel = [d for d in plain
                   if (d["training"]["network"], d["training"]["content"]) == (net, content)]
            t, f = _alphabet(f"{name}, {net} [{content.replace(',', ', ')}]", sel, store,
                             novelty_of, f"{fname}_{net}_{content.replace(',', '_')}")
            tables += t
            figs += f
        return tables, figs
    sets = plots.ordered(taught(d["training"]) for d in plain)
    if novelty_of and not all(isinstance(v, dict) for v in novelty_of.values()):
        novelty_of = {sets[0]: novelty_of}  # the older layout: the first set's
    tables, figs = [], []
    for k, ts in enumerate(sets):
        sel = [d for d in plain if taught(d["training"]) == ts]
        title = name if len(sets) == 1 else f"{name}, taught {ts}"
        stem = fname if k == 0 else f"{fname}_taught_{re.sub('[^A-Za-z0-9]', '', ts)}"
        t, f, _ = _alphabet_one(title, stem, sel, store, novelty_of.get(ts, {}),
                                tuple(taught_characters(ts)))
        tables += t
        figs += f
    if len(sets) > 1:
        rows = _teaching_rows(plain, sets)  # bootstraps: once for the table and the figure
        tables.append(_teaching_table(name, rows, sets))
        if store is not None:
            figs.append(_teaching_figure(fname, rows, sets))
    return tables, figs


def _teaching_rows(plain: list[dict], sets: list[str]):
    """Per character taught in none of ``sets``: each set's IoU without / with feedback, and
    each wider set's paired gain over the first (same training seed number, recording and
    trial seeds; the networks differ, so this pairs the trial conditions, not the weights)."""
    taught_chars = {c for ts in sets for c in taught_characters(ts)}
    chars = [c for c in plots.ordered(d["character"] for d in plain) if c not in taught_chars]
    out = []
    for c in chars:
        cell = {}
        for ts in sets:
            for fb in (False, True):
                cell[(ts, fb)] = [d for d in plain if d["character"] == c
                                  and taught(d["training"]) == ts and _is_run(d["run"], fb)]
        gains = {(a, b, fb): paired_effect(cell[(a, fb)], cell[(b, fb)], "iou_2mm")
                 for a, b in _set_pairs(sets) for fb in (False, True)}
        out.append((c, cell, gains))
    return out


def _set_pairs(sets: list[str]) -> list[tuple[str, str]]:
    """Which teaching sets the table compares, (base, other): every later set against the
    first, then every other pair in order, e.g. for A, A+O+L and a same-size control
    "A (15 train, 6 val)": A+O+L − A, control − A, then control − A+O+L (variety against
    data at equal size, read with the sign turned)."""
    first = [(sets[0], b) for b in sets[1:]]
    rest = [(sets[i], sets[j]) for i in range(1, len(sets)) for j in range(i + 1, len(sets))]
    return first + rest


def _gain_name(a: str, b: str, sets: list[str]) -> str:
    """A gain column's name: ``gain of B`` against the first set, else ``B − A``."""
    return f"gain of {b}" if a == sets[0] else f"{b} − {a}"


def _is_run(run: dict, feedback: bool) -> bool:
    """The paper's comparison: without feedback, or with it (previous reading, gain 1)."""
    if not feedback:
        return not run["feedback"]
    return run["feedback"] and run["gain"] == 1.0 and run.get("reading", "previous") == "previous"


def _teaching_table(name: str, rows: list, sets: list[str]):
    head = ["char"] + [f"IoU 2 mm taught {ts}: w/o → w/" for ts in sets]
    pairs = _set_pairs(sets)
    for a, b in pairs:
        g = _gain_name(a, b, sets)
        head += [f"{g} w/o [95 % CI]", f"{g} w/ [95 % CI]"]
    body = []
    csv_rows = [["character"] + [f"iou_2mm_{ts}_{'with' if fb else 'without'}"
                                 for ts in sets for fb in (False, True)]
                + [f"gain_{b}{'' if a == sets[0] else f'_over_{a}'}_"
                   f"{'with' if fb else 'without'}_{q}" for a, b in pairs
                   for fb in (False, True) for q in ("mean", "ci_lo", "ci_hi", "better", "pairs")]]
    mean_rows = {ts: {fb: [] for fb in (False, True)} for ts in sets}
    for c, cell, gains in rows:
        line, crow = [c], [c]
        for ts in sets:
            i0, i1 = _mean(cell[(ts, False)], "iou_2mm"), _mean(cell[(ts, True)], "iou_2mm")
            for fb, v in ((False, i0), (True, i1)):
                if v is not None:
                    mean_rows[ts][fb].append(v)
            line.append(f"{'—' if i0 is None else f'{i0:.3f}'} → {'—' if i1 is None else f'{i1:.3f}'}")
            crow += [i0, i1]
        for a, b in pairs:
            for fb in (False, True):
                e = gains[(a, b, fb)]
                line.append("—" if e["mean"] is None else
                            f"{e['mean']:+.3f} [{e['ci95'][0]:+.3f}, {e['ci95'][1]:+.3f}] "
                            f"({e['helped']} of {e['pairs']})")
                crow += [e["mean"], *e["ci95"], e["helped"], e["pairs"]]
        body.append(line)
        csv_rows.append(crow)
    means = ["**mean**"] + [
        f"**{np.mean(mean_rows[ts][False]):.3f} → {np.mean(mean_rows[ts][True]):.3f}**"
        if mean_rows[ts][False] and mean_rows[ts][True] else "—" for ts in sets]
    for a, b in pairs:
        for fb in (False, True):
            vals = [g[(a, b, fb)]["mean"] for _, _, g in rows if g[(a, b, fb)]["mean"] is not None]
            better = sum(v > 0 for v in vals)
            means.append(f"**{np.mean(vals):+.3f}** (higher on {better} of {len(vals)})"
                         if vals else "—")
    body.append(means)
    return (f"{name}: what the wider teaching set buys on the {len(rows)} characters none of "
            f"the sets was taught (IoU 2 mm, pooled over seeds and trials)",
            markdown_table(head, body), csv_rows)


def _teaching_figure(name: str, rows: list, sets: list[str]):
    fig = plots.figure(max(6.0, 0.22 * len(rows) + 1.5), 3.4)
    ax = fig.add_subplot()
    plots.style(ax)
    order = sorted(rows, key=lambda r: _mean(r[1][(sets[0], True)], "iou_2mm") or 0.0)
    xs = np.arange(len(order))
    width = 0.8 / (2 * len(sets))
    info: dict = {"characters": [r[0] for r in order], "sets": sets}
    k = 0
    for ts in sets:
        for fb in (False, True):
            ys = [(_mean(r[1][(ts, fb)], "iou_2mm") or 0.0) for r in order]
            shade = 0.55 if not fb else 1.0
            # the first set light red, the last black (two sets: as before), any between
            # in the other colours
            base = (REFERENCE_RGB if ts == sets[0] else INK_RGB if ts == sets[-1]
                    else plots.OTHER_COLOURS[(sets.index(ts) - 1) % len(plots.OTHER_COLOURS)])
            ax.bar(xs - 0.4 + width * (k + 0.5), ys, width=width, color=base, alpha=shade,
                   label=f"taught {ts}, {'w/' if fb else 'w/o'} feedback")
            k += 1
    ax.set_xticks(xs, [r[0] for r in order], fontsize=FONT - 1)
    ax.set_ylabel("IoU 2 mm", fontsize=FONT)
    ax.set_xlabel("character not taught to any set (sorted by the first set's IoU with "
                  "feedback)", fontsize=FONT)
    ax.legend(fontsize=FONT - 2, frameon=False, ncol=2)
    return (f"{name}_teaching_sets", fig, info)


def _alphabet_one(name: str, fname: str, plain: list[dict], store: Path | None,
                  novelty_of: dict, taught_chars: tuple[str, ...] = ()):
    """The table and figures of one teaching set of an alphabet part, and its effects."""
    chars = plots.ordered(d["character"] for d in plain)
    without = [d for d in plain if _is_run(d["run"], False)]
    with_ = [d for d in plain if _is_run(d["run"], True)]
    rows, effects = [], {}
    for c in chars:
        w0 = [d for d in without if d["character"] == c]
        w1 = [d for d in with_ if d["character"] == c]
        e = paired_effect(w0, w1, "iou_2mm")
        ea = paired_effect(w0, w1, "angular_mse")
        effects[c] = e
        rows.append((c, _mean(w0, "iou_2mm"), _mean(w1, "iou_2mm"), _mean(w0, "iou_4mm"),
                     _mean(w1, "iou_4mm"), _mean(w0, "distance_mm"), _mean(w1, "distance_mm"),
                     _mean(w0, "angular_mse"), _mean(w1, "angular_mse"), e, ea,
                     novelty_of.get(c)))

    def f(v, fmt):
        return "—" if v is None else fmt.format(v)

    head = ["char", "IoU 2 mm w/o → w/", "IoU 4 mm w/o → w/", "distance [mm] w/o → w/",
            "angular MSE w/o → w/", "ΔIoU 2 mm [95 % CI]", "helped", "Δangular MSE",
            "novelty [z]"]
    body = []
    csv_rows = [["character", "iou_2mm_without", "iou_2mm_with", "iou_4mm_without", "iou_4mm_with",
                 "distance_mm_without", "distance_mm_with", "angular_mse_without",
                 "angular_mse_with", "d_iou_2mm", "ci_lo", "ci_hi", "helped", "pairs",
                 "d_angular_mse", "novelty"]]
    for (c, i0, i1, j0, j1, d0, d1, a0, a1, e, ea, nov) in rows:
        ci = ("—" if e["mean"] is None else
              f"{e['mean']:+.3f} [{e['ci95'][0]:+.3f}, {e['ci95'][1]:+.3f}]")
        body.append([c, f"{f(i0, '{:.3f}')} → {f(i1, '{:.3f}')}",
                     f"{f(j0, '{:.3f}')} → {f(j1, '{:.3f}')}",
                     f"{f(d0, '{:.2f}')} → {f(d1, '{:.2f}')}",
                     f"{f(a0, '{:.2e}')} → {f(a1, '{:.2e}')}", ci,
                     f"{e['helped']} of {e['pairs']}", f(ea["mean"], "{:+.2e}"),
                     f(nov, "{:.2f}")])
        csv_rows.append([c, i0, i1, j0, j1, d0, d1, a0, a1, e["mean"], e["ci95"][0], e["ci95"][1],
                         e["helped"], e["pairs"], ea["mean"], nov])
    tables = [(f"{name}: every character, without → with feedback (pooled over seeds and trials)",
               markdown_table(head, body), csv_rows)]
    figs = []
    if store is None:
        return tables, figs, effects

    # the drawings: each character's first seed, without and with feedback
    cols = 6
    nrow = int(np.ceil(len(chars) / cols))
    fig = plots.figure(1.0 + 2.0 * cols, 0.4 + 1.1 * nrow)
    axes = fig.subplots(nrow, 2 * cols, squeeze=False)
    for ax in axes.flat:
        ax.set_axis_off()
    drawn = 0
    for idx, c in enumerate(chars):
        r, col = divmod(idx, cols)
        pick = []
        for grp in (without, with_):
            cand = sorted((d for d in grp if d["character"] == c),
                          key=lambda d: (d["training"]["seed"], d["recording"]))
            pick.append(cand[0] if cand else None)
        loaded = []
        for d in pick:
            arrays, _ = plots.load_traces(store, d) if d else (None, "")
            loaded.append((d, plots.xy_ink(arrays, "upper_") if arrays else None,
                           plots.xy_ink(arrays, "") if arrays else None))
        good = [x for x in loaded if x[1] is not None and x[2] is not None]
        canvas = plots.row_canvas([x[1] for x in good], [x[2] for x in good])[0] if good else None
        for k, (d, ref, out) in enumerate(loaded):
            ax = axes[r][2 * col + k]
            if canvas is None or ref is None or out is None:
                plots.note(ax, "—")
                continue
            ax.imshow(plots.panel_image(canvas, ref, out), interpolation="antialiased")
            ax.set_axis_off()
            v = d["trials"][0].get("iou_2mm")
            ax.set_title(f"'{c}' {'w/' if k else 'w/o'} {'' if v is None else f'{v:.2f}'}",
                         fontsize=FONT - 2)
            drawn += 1
    figs.append((f"{fname}_drawings", fig, {"panels": drawn}))

    # the feedback effect, sorted
    order = sorted((c for c in chars if effects[c]["mean"] is not None), key=lambda c: effects[c]["mean"])
    fig = plots.figure(max(6.0, 0.22 * len(order) + 1.5), 3.2)
    ax = fig.add_subplot()
    plots.style(ax)
    m = np.array([effects[c]["mean"] for c in order])
    lo = np.array([effects[c]["ci95"][0] for c in order])
    hi = np.array([effects[c]["ci95"][1] for c in order])
    ax.bar(range(len(order)), m, color=[INK_RGB if v > 0 else REFERENCE_RGB for v in m],
           yerr=[m - lo, hi - m], capsize=2, error_kw={"elinewidth": 0.7})
    ax.axhline(0, color="#333", linewidth=0.7)
    ax.set_xticks(range(len(order)), [f"{c}" for c in order], fontsize=FONT - 1)
    ax.set_ylabel("ΔIoU 2 mm (with − without)", fontsize=FONT)
    ax.set_xlabel("character (sorted by the feedback effect; bars: 95 % cluster-bootstrap CI)",
                  fontsize=FONT)
    figs.append((f"{fname}_effect", fig, {"order": order}))

    # why: the effect and the result without feedback against the novelty
    pts = [(novelty_of[c], effects[c]["mean"], _mean([d for d in without if d["character"] == c], "iou_2mm"), c)
           for c in chars if novelty_of.get(c) is not None and effects[c]["mean"] is not None]
    if pts:
        fig = plots.figure(8.0, 3.2)
        axs = fig.subplots(1, 2)
        for ax, (k, ylabel) in zip(axs, ((2, "IoU 2 mm without feedback"),
                                         (1, "ΔIoU 2 mm (with − without)"))):
            plots.style(ax, "both")
            xs = np.array([p[0] for p in pts])
            ys = np.array([p[k] for p in pts], dtype=float)
            ax.scatter(xs, ys, s=12, color=INK_RGB)
            for p in pts:
                ax.annotate(p[3], (p[0], p[k]), fontsize=FONT - 2, xytext=(2, 2),
                            textcoords="offset points")
            if len(xs) > 2:
                r = float(np.corrcoef(xs, ys)[0, 1])
                title = f"Pearson r = {r:+.2f}"
                # the taught characters sit apart (near zero novelty) and pull r alone
                new = np.array([p[3] not in taught_chars for p in pts])
                if 2 < new.sum() < len(pts):
                    r_new = float(np.corrcoef(xs[new], ys[new])[0, 1])
                    title += f" ({r_new:+.2f} without the taught {', '.join(taught_chars)})"
                ax.set_title(title, fontsize=FONT)
            ax.set_xlabel("novelty: mean distance to the nearest training state [z]",
                          fontsize=FONT)
            ax.set_ylabel(ylabel, fontsize=FONT)
        figs.append((f"{fname}_novelty", fig, {"n": len(pts)}))
    return tables, figs, effects


# ----------------------------------------------------------------------------- faults


def _pushes(name: str, docs: list[dict], store: Path):
    pushed = [d for d in docs if d["run"].get("push_force")]
    if not pushed:
        return None
    force = max(d["run"]["push_force"] for d in pushed)
    pushed = [d for d in pushed if d["run"]["push_force"] == force]
    nets = plots.ordered(d["training"]["network"] for d in pushed)
    chars = plots.ordered(d["character"] for d in pushed)
    c = "4" if "4" in chars else chars[0]
    fig = plots.figure(2.4 * 2 * len(nets) + 0.6, 2.8)
    axes = fig.subplots(1, 2 * len(nets), squeeze=False)[0]
    info: dict = {"force": force, "character": c, "panels": []}
    for i, n in enumerate(nets):
        for k, fb in enumerate((False, True)):
            ax = axes[2 * i + k]
            cand = sorted((d for d in pushed if d["training"]["network"] == n and d["character"] == c
                           and d["run"]["feedback"] == fb),
                          key=lambda d: (d["training"]["seed"], d["recording"]))
            arrays = plots.load_traces(store, cand[0])[0] if cand else None
            ref = plots.xy_ink(arrays, "upper_") if arrays else None
            out = plots.xy_ink(arrays, "") if arrays else None
            if ref is None or out is None:
                plots.note(ax, "—")
                continue
            canvas = plots.row_canvas([ref], [out])[0]
            ax.imshow(plots.panel_image(canvas, ref, out), interpolation="antialiased")
            ax.set_axis_off()
            t = cand[0]["trials"][0]
            rec = t.get("recovery_s")
            ax.set_title(f"{n.upper()} {'w/' if fb else 'w/o'} feedback\nIoU {t['iou_2mm']:.2f}, "
                         f"back within 1 mm {'never' if rec is None else f'after {1000 * rec:.0f} ms'}",
                         fontsize=FONT - 1)
            info["panels"].append(f"{n} {fb}")
    fig.suptitle(f"'{c}' pushed at the pen tip: {force:g} N for "
                 f"{1000 * pushed[0]['run'].get('push_duration', 0.1):g} ms, mid-stroke",
                 fontsize=FONT + 1)
    return fig, info


def _recovery_table(name: str, docs: list[dict]):
    pushed = [d for d in docs if d["run"].get("push_force")]
    if not pushed:
        return None
    groups: dict = {}
    for d in pushed:
        k = (d["training"]["network"], d["character"], d["run"]["push_force"], d["run"]["feedback"])
        groups.setdefault(k, []).append(d)
    head = ["network", "char", "push", "feedback", "back within 1 mm after [ms]", "never back"]
    body = []
    rows = [["network", "character", "push_N", "feedback", "recovery_ms_mean", "recovery_ms_std",
             "n_never", "n"]]
    for (n, c, f, fb), ds in sorted(groups.items(), key=lambda kv: (kv[0][0] != "mlp", *kv[0][1:])):
        vals = [t.get("recovery_s") for d in ds for t in d["trials"]]
        ok = [1000 * v for v in vals if v is not None]
        never = sum(v is None for v in vals)
        cell = "—" if not ok else f"{np.mean(ok):.0f} ± {np.std(ok):.0f}"
        body.append([n, c, f"{f:g} N", "w/" if fb else "w/o", cell, f"{never} of {len(vals)}"])
        rows.append([n, c, f, fb, np.mean(ok) if ok else None, np.std(ok) if ok else None,
                     never, len(vals)])
    return (f"{name}: recovery after a push", markdown_table(head, body), rows)


# ----------------------------------------------------------------------------- planned upper layer

_JOINTS = ("J1", "J2", "J4", "J5", "J6", "J7")  # the used joints, as upper_distance lists them


def _planned_tables(name: str, docs: list[dict]) -> list:
    """A part with cells on the planned upper layer: how far the planned layer lies from the
    replayed recording of each character (stored in the planned cells' documents:
    :func:`~efb_pin.study.tasks.upper_distance`), and the IoU without and with feedback on
    each upper layer side by side, per network and content (pooled over the characters
    when there are several, then per character). Only the paper's comparison (without
    feedback; with it, previous reading, gain 1) on the network's own timing is shown."""
    planned = [d for d in docs if upper_of(d) == "planned"]
    if not planned:
        return []
    tables = [_distance_table(name, planned)]
    plain = [d for d in docs if _plain(d["run"])]
    chars = plots.ordered(d["character"] for d in plain)
    if len(chars) > 1:
        tables.append(_side_by_side(name, plain, None))
    tables.append(_side_by_side(name, plain, chars))
    against = _against_the_paper(name, plain)
    return tables + ([against] if against else [])


#: The paper's design, which every other (network, content, upper layer, feedback) of a
#: planned part is set against: the MLP on [θ, θ̇, τ] from the replayed recording, with
#: feedback. The follow-up paper's claim is the MLP on [θ] from a planned position
#: trajectory, with its correction.
_PAPER_DESIGN = ("mlp", "theta,dtheta,tau", "replayed", True)


def _against_the_paper(name: str, plain: list[dict]):
    """Every (network, content, upper layer, without / with feedback) of the part against
    the paper's design (:data:`_PAPER_DESIGN`), IoU 4 and 2 mm, by (seed, character)
    cluster; None when the part lacks the paper's design."""

    def cond(d):
        t = d["training"]
        fb = _is_run(d["run"], True)
        if not fb and not _is_run(d["run"], False):
            return None
        return (t["network"], t["content"], upper_of(d), fb)

    by: dict = {}
    for d in plain:
        c = cond(d)
        if c is not None:
            by.setdefault(c, []).append(d)
    ref = by.get(_PAPER_DESIGN)
    if not ref:
        return None
    order = {"mlp": 0, "lstm": 1}
    conds = sorted(by, key=lambda c: (order.get(c[0], 9), c[2] != "planned", c[1], c[3]))
    head = ["network", "upper content", "upper layer", "feedback", "IoU 4 mm",
            "− paper's design [95 % CI]", "higher in", "IoU 2 mm", "− paper's design [95 % CI]"]
    csv_rows = [["network", "content", "upper", "feedback", "iou_4mm", "diff_4mm", "ci_lo_4mm",
                 "ci_hi_4mm", "higher_4mm", "clusters", "iou_2mm", "diff_2mm", "ci_lo_2mm",
                 "ci_hi_2mm"]]
    body = []
    for c in conds:
        line = [c[0], f"[{c[1].replace(',', ', ')}]", c[2], "w/" if c[3] else "w/o"]
        crow = [c[0], c[1], c[2], c[3]]
        for m in ("iou_4mm", "iou_2mm"):
            mean = _mean(by[c], m)
            counted = m == "iou_4mm"  # "higher in" is given at the 4 mm pen only
            if c == _PAPER_DESIGN:  # the reference row: no difference, blank cells
                e = {"mean": None, "ci95": [None, None], "higher": None, "clusters": None}
                line += [f"**{mean:.3f}**", "(the paper's design)"] + ([""] if counted else [])
            else:
                e = cluster_difference(by[c], ref, m)
                lo, hi = e["ci95"]
                line += [f"{mean:.3f}", f"{e['mean']:+.3f} [{lo:+.3f}, {hi:+.3f}]"] + (
                    [f"{e['higher']}/{e['clusters']}"] if counted else [])
            crow += [mean, e["mean"], *e["ci95"]] + ([e["higher"], e["clusters"]]
                                                     if counted else [])
        body.append(line)
        csv_rows.append(crow)
    return (f"{name}: every lower layer and upper layer against the paper's design (MLP, "
            f"[theta, dtheta, tau], replayed, with feedback), by (seed, character) cluster "
            f"(mean over recordings and trials)", markdown_table(head, body), csv_rows)


def _distance_table(name: str, planned: list[dict]):
    chars = plots.ordered(d["character"] for d in planned)
    head = ["char", "planned [s]", "recording [s]", "joint RMS distance [rad]",
            "largest joint's [rad]"]
    body, rms = [], []
    csv_rows = [["character", "reference_recording", "planned_s", "recording_s", "joint_rms_rad",
                 *(f"joint_rms_{j}_rad" for j in _JOINTS)]]
    ref = set()
    for c in chars:
        p = next(d["planned"] for d in planned if d["character"] == c)
        ref.add(p["reference_recording"])
        by = p["joint_rms_by_joint_rad"]
        k = int(np.argmax(by))
        body.append([c, f"{p['planned_seconds']:.2f}", f"{p['recording_seconds']:.2f}",
                     f"{p['joint_rms_rad']:.4f}", f"{by[k]:.4f} ({_JOINTS[k]})"])
        rms.append(p["joint_rms_rad"])
        csv_rows.append([c, p["reference_recording"], p["planned_seconds"],
                         p["recording_seconds"], p["joint_rms_rad"], *by])
    if len(chars) > 1:
        body.append(["**mean**", "", "", f"**{np.mean(rms):.4f}**", ""])
    which = ", ".join(f"#{r}" for r in sorted(ref))
    return (f"{name}: the planned upper layer against the replayed recording {which} of each "
            f"character: RMS of the six used joints' angle difference over a common "
            f"normalised time", markdown_table(head, body), csv_rows)


def _side_by_side(name: str, plain: list[dict], chars: list[str] | None):
    """IoU (2 and 4 mm) without → with feedback on the replayed and on the planned upper
    layer, one row per (network, content[, timing][, teaching set]) and, with ``chars``,
    per character of them (``None``: pooled over every character)."""

    def group(d):
        t = d["training"]
        return (t["network"], t["content"], t["timing"], taught(t))

    keys = [group(d) for d in plain]  # once per document: the loop below looks them up
    by_group: dict[tuple, list[dict]] = {}
    by_char: dict[tuple, list[dict]] = {}
    for k, d in zip(keys, plain):  # each list keeps the documents' order
        by_group.setdefault(k, []).append(d)
        by_char.setdefault((k, d["character"]), []).append(d)
    groups = plots.ordered(keys)
    groups.sort(key=lambda g: {"mlp": 0, "lstm": 1}.get(g[0], 9))  # stable: the study's order
    vary_timing = len({g[2] for g in groups}) > 1
    vary_taught = len({g[3] for g in groups}) > 1
    head = ["network", "upper content"] + (["trained on"] if vary_timing else []) + (
        ["taught"] if vary_taught else []) + (["char"] if chars else [])
    cols = [(m, u) for m in ("iou_2mm", "iou_4mm") for u in ("replayed", "planned")]
    head += [f"{'IoU 2 mm' if m == 'iou_2mm' else 'IoU 4 mm'} {u}: w/o → w/" for m, u in cols]
    csv_rows = [["network", "content", "train_timing", "taught", "character"]
                + [f"{m}_{u}_{'with' if fb else 'without'}" for m, u in cols
                   for fb in (False, True)]]
    body = []
    for g in groups:
        for c in (chars or [None]):
            sel = by_group[g] if c is None else by_char.get((g, c), [])
            if not sel:
                continue
            line = [g[0], f"[{g[1].replace(',', ', ')}]"] + ([g[2]] if vary_timing else []) + (
                [g[3]] if vary_taught else []) + ([c] if chars else [])
            crow = [*g[:2], g[2], g[3], "all" if c is None else c]
            for m, u in cols:
                v = [_mean([d for d in sel if upper_of(d) == u and _is_run(d["run"], fb)], m)
                     for fb in (False, True)]
                line.append(" → ".join("—" if x is None else f"{x:.3f}" for x in v))
                crow += v
            body.append(line)
            csv_rows.append(crow)
    what = ("per character" if chars else
            "pooled over the characters")
    return (f"{name}: IoU without → with feedback on the replayed and on the planned upper "
            f"layer, {what} (mean over seeds, recordings and trials)",
            markdown_table(head, body), csv_rows)


# ----------------------------------------------------------------------------- entry


def _replayed(docs: list[dict]) -> list[dict]:
    return [d for d in docs if upper_of(d) == "replayed"]


def extra_tables(name: str, docs: list[dict], novelty_of: dict) -> list:
    """The tables a beyond-the-paper part adds, from its evaluations (and, for an alphabet,
    the novelty of each character, stored with the part's results)."""
    replayed = _replayed(docs)
    tables = _alphabet(name, replayed, None, novelty_of)[0]
    r = _recovery_table(name, replayed)
    return tables + ([r] if r else []) + _planned_tables(name, docs)


def extra_figures(parts: dict[str, list[dict]], store: Path, fig_dir: Path,
                  novelty: dict) -> list[Path]:
    """The figures the beyond-the-paper studies add (PNG paths; SVG beside them)."""
    figures = []
    for name, docs in parts.items():
        docs = _replayed(docs)
        built: list[tuple[str, Any, dict]] = []
        g = _gain_sweep(name, docs)
        if g:
            built.append((f"{name}_gain_sweep", *g))
        built += _alphabet(name, docs, store, novelty.get(name, {}))[1]
        p = _pushes(name, docs, store)
        if p:
            built.append((f"{name}_push", *p))
        for fname, fig, _info in built:
            figures += [q for q in plots.save(fig, fig_dir, fname) if q.suffix == ".png"]
    return figures


def novelty_by_char(plan) -> dict:
    """Per part with ten or more characters: teaching set (``"A"``, ``"A+O+L"``) ->
    character -> mean novelty of its recordings against that set's first finished
    training (its training demonstrations and its normalisation statistics)."""
    if plan is None:
        return {}
    out = {}
    from ..learning.checkpoint import load_lower_layer

    for name, evs in plan.parts.items():
        # of the recordings: the planned layer's novelty is not the alphabet table's
        evs = [ev for ev in evs if isinstance(ev.record, RecordTask)]
        chars = plots.ordered(ev.record.char for ev in evs)
        if len(chars) < 10 or not evs:
            continue
        by_set: dict = {}
        for ev in evs:
            by_set.setdefault(ev.train.teaching_label, []).append(ev)
        for ts, set_evs in by_set.items():
            tr = next((ev.train for ev in set_evs if ev.train.done()), None)
            if tr is None:
                continue
            demos = tr.demos()
            train_demos = demos[: len(demos) - tr.n_val_total]
            norm = load_lower_layer(tr.status()[0]).normalizer
            per: dict = {}
            for rec in _ordered_records(set_evs):
                per.setdefault(rec.char, []).append(novelty(rec.run(), train_demos, norm))
            out.setdefault(name, {})[ts] = {c: float(np.mean(v)) for c, v in per.items()}
    return out


def _ordered_records(evs):
    seen = []
    for ev in evs:
        if ev.record not in seen:
            seen.append(ev.record)
    return seen

