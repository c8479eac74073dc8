"""What a study leaves in its output folder: results, tables, figures and ``report.html``.

::

    results/<part>.json     every evaluation of the part (per-trial metrics, all settings)
    results/spec.json       the specification;  results/timings.json  stage wall times
    tables/<part>.md, .csv  mean ± std per cell; paired feedback effects with 95 % intervals
    figures/*.png, *.svg    drawings grid, bar charts, joint traces, loss curves, IoU vs pen
    report.html             one self-contained page of all of it

Tables are made from the ``results/*.json`` files alone (:func:`tables_from_results`), so
the README's tables can be regenerated from committed files and checked against them (by
``benchmarks/update_readme.py``, which keeps the README's copies); every table is a
:func:`~efb_pin.evaluation.metrics.markdown_table`, as the beyond-studies' are.
"""

from __future__ import annotations

import csv
import io
import json
import subprocess
from collections import defaultdict
from pathlib import Path

import numpy as np

from .._io import write_text_atomic
from ..evaluation.metrics import markdown_table
from .spec import FAULT_DEFAULTS, run_label
from .beyond import extra_tables
from .stats import paired_effect, pooled
from .tasks import taught, upper_of

__all__ = ["cell_rows", "tables_from_results", "write_study_outputs"]

_METRICS = (
    ("iou_2mm", "IoU 2 mm", "{:.3f}"),
    ("iou_4mm", "IoU 4 mm", "{:.3f}"),
    ("distance_mm", "distance [mm]", "{:.2f}"),
    ("angular_mse", "angular MSE [rad²]", "{:.2e}"),
)
_EFFECTS = (("iou_2mm", "ΔIoU 2 mm", "{:+.3f}"), ("angular_mse", "Δangular MSE [rad²]", "{:+.2e}"))


def _run_label(run: dict) -> str:
    return run_label(run, timing_prefix="run ")


def _row_key(doc: dict) -> tuple:
    t = doc["training"]
    return (t["network"], t["content"], t["timing"], doc["character"], taught(t), upper_of(doc))


def _fmt(v, fmt: str) -> str:
    return "—" if v is None else fmt.format(v)


#: The footnote of a table with rows of evaluation version 1 (made before issue 22).
RASTER_NOTE = ("† evaluated with the OpenCV raster IoU (evaluation version 1, before issue 22), "
               "which reads about 0.005-0.02 too high at a 2 mm pen; not yet re-evaluated "
               "with the exact IoU. A paired effect's two sides share the metric.")


def _iou_method(docs: list[dict]) -> str:
    """``"geometry"`` (exact, evaluation version 2 on), ``"opencv"`` (version 1) or
    ``"mixed"`` for a cell's documents."""
    methods = {"opencv" if str(d.get("version")) == "1" else "geometry" for d in docs}
    return methods.pop() if len(methods) == 1 else "mixed"


def cell_rows(docs: list[dict]) -> list[dict]:
    """One row per (network, content, training timing, character, teaching set, upper-layer
    source, run variant): pooled metrics over every seed, recording and trial, and the
    paired effect against the without-feedback run of the same row (so of the same upper
    source) and run timing (when there is one)."""
    groups: dict = defaultdict(list)
    for d in docs:
        groups[(_row_key(d), json.dumps(d["run"], sort_keys=True))].append(d)
    rows = []
    for (rk, run_s), ds in groups.items():
        run = json.loads(run_s)
        row = {"network": rk[0], "content": rk[1], "train_timing": rk[2], "character": rk[3],
               "taught": rk[4], "upper": rk[5], "run": run, "label": _run_label(run),
               "seeds": sorted({d["training"]["seed"] for d in ds}),
               "recordings": sorted({d["recording"] for d in ds}),
               "epochs": sorted({d["training"]["epochs"] for d in ds}),
               "iou_method": _iou_method(ds)}
        for m, *_ in _METRICS:
            row[m] = pooled(ds, m)
        # the OpenCV raster's IoU every trial of evaluation version 2 keeps beside the exact
        # one: the README's comparison of the two metrics on the same trials
        has_raster = all("iou_2mm_opencv" in t for d in ds for t in d["trials"])
        if has_raster:
            row["iou_2mm_opencv"] = pooled(ds, "iou_2mm_opencv")
        widths = sorted({w for d in ds for t in d["trials"] for w in t.get("iou_by_width_mm", {})},
                        key=float)
        row["iou_by_width_mm"] = {
            w: float(np.mean([t["iou_by_width_mm"][w] for d in ds for t in d["trials"]]))
            for w in widths
        }
        shares = [t.get("correction_share_above_20hz") for d in ds for t in d["trials"]]
        if run["feedback"] and shares and all(v is not None for v in shares):
            row["loop"] = {
                "share": float(np.mean(shares)),
                "lag1": float(np.mean([t["correction_lag1_autocorr"] for d in ds for t in d["trials"]])),
                "rms": float(np.mean([t["correction_rms"] for d in ds for t in d["trials"]])),
            }
        if run["feedback"]:
            # the baseline: no feedback, same run timing and the same faults
            faults = {k: run[k] for k in FAULT_DEFAULTS if k in run}
            base_run = json.dumps({"feedback": False, "reading": "previous", "gain": 1.0,
                                   "timing": run.get("timing", "train"), **faults},
                                  sort_keys=True)
            base = groups.get((rk, base_run))
            if base:
                row["effect"] = {m: paired_effect(base, ds, m) for m in
                                 ("iou_2mm", "iou_4mm", "distance_mm", "angular_mse")}
                if has_raster and all("iou_2mm_opencv" in t for d in base for t in d["trials"]):
                    row["effect_opencv"] = paired_effect(base, ds, "iou_2mm_opencv")
        rows.append(row)
    order = {"mlp": 0, "lstm": 1}
    first = {}
    for d in docs:  # characters and contents in the order the study lists them
        first.setdefault(("c", d["character"]), len(first))
        first.setdefault(("u", d["training"]["content"]), len(first))
        first.setdefault(("t", d["training"]["timing"]), len(first))
        first.setdefault(("s", taught(d["training"])), len(first))
        first.setdefault(("p", upper_of(d)), len(first))
        first.setdefault(("r", json.dumps(d["run"], sort_keys=True)), len(first))
    rows.sort(key=lambda r: (order.get(r["network"], 9), first[("u", r["content"])],
                             first[("t", r["train_timing"])], first[("s", r["taught"])],
                             first[("c", r["character"])], first[("p", r["upper"])],
                             first[("r", json.dumps(r["run"], sort_keys=True))]))
    return rows


def part_tables(name: str, docs: list[dict]) -> list[tuple[str, str, list[list[str]]]]:
    """``[(title, markdown, csv rows)]``: the metrics table and the paired-effect table.

    A part with cells on the planned upper layer gets an ``upper layer`` column (planned /
    replayed) in every table, and an ``upper`` field in every CSV row; a part without keeps
    the tables it always had."""
    rows = cell_rows(docs)
    if not rows:
        return []
    vary_content = len({r["content"] for r in rows}) > 1
    vary_timing = len({r["train_timing"] for r in rows}) > 1
    vary_taught = len({r["taught"] for r in rows}) > 1
    show_upper = any(r["upper"] != "replayed" for r in rows)
    head = ["network"] + (["upper content"] if vary_content else []) + (
        ["trained on"] if vary_timing else []) + (["taught"] if vary_taught else []) + [
        "char"] + (["upper layer"] if show_upper else []) + ["feedback"]

    def _csv(r: dict) -> list:  # a CSV row's lead fields
        return [r["network"], r["content"], r["train_timing"], r["character"], r["taught"]] + (
            [r["upper"]] if show_upper else []) + [r["label"]]

    def _csv_head(*rest: str) -> list[str]:
        return ["network", "content", "train_timing", "character", "taught"] + (
            ["upper"] if show_upper else []) + ["run", *rest]

    raster = any(r["iou_method"] != "geometry" for r in rows)

    def _lead(r: dict) -> list[str]:
        # the columns that tell rows apart: only what varies within the part; a dagger marks
        # a row still scored with the old raster IoU (RASTER_NOTE)
        mark = " †" if r["iou_method"] != "geometry" else ""
        return [r["network"] + mark] + ([f"[{r['content'].replace(',', ', ')}]"] if vary_content else []) + (
            [r["train_timing"]] if vary_timing else []) + ([r["taught"]] if vary_taught else []) + [
            r["character"]] + ([r["upper"]] if show_upper else []) + [r["label"]]
    body, csv_rows = [], [_csv_head("metric", "mean", "std", "n", "n_diverged")]
    for r in rows:
        lead = _lead(r)
        cells = []
        for m, _, fmt in _METRICS:
            p = r[m]
            cells.append("—" if p["mean"] is None else f"{fmt.format(p['mean'])} ± {fmt.format(p['std'])}")
            csv_rows.append(_csv(r) + [m, p["mean"], p["std"], p["n"], p["n_diverged"]])
        n = r["iou_2mm"]["n"]
        div = r["iou_2mm"]["n_diverged"]
        trials = f"{len(r['seeds'])}×{len(r['recordings'])}×{n // max(1, len(r['seeds']) * len(r['recordings']))}"
        body.append(lead + cells + [trials + (f" ({div} diverged)" if div else "")])
    note = f"\n\n{RASTER_NOTE}" if raster else ""
    tables = [(f"{name}: mean ± std over seeds × recordings × trials",
               markdown_table(head + [m[1] for m in _METRICS] + ["seeds×rec×trials"], body) + note,
               csv_rows)]
    eff_rows, eff_csv = [], [_csv_head("metric", "mean_diff", "ci_lo", "ci_hi", "helped", "pairs")]
    for r in rows:
        if "effect" not in r:
            continue
        lead = _lead(r)
        cells = []
        for m, _, fmt in _EFFECTS:
            e = r["effect"][m]
            if e["mean"] is None:
                cells += ["—", "—"]
            else:
                cells += [f"{fmt.format(e['mean'])} [{fmt.format(e['ci95'][0])}, {fmt.format(e['ci95'][1])}]",
                          f"{e['helped']} of {e['pairs']}"]
        for m, e in r["effect"].items():
            eff_csv.append(_csv(r) + [m, e["mean"], e["ci95"][0], e["ci95"][1], e["helped"],
                                      e["pairs"]])
        eff_rows.append(lead + cells)
    if eff_rows:
        eh = head + ["ΔIoU 2 mm [95 % CI]", "IoU helped", "Δangular MSE [95 % CI]", "angle helped"]
        tables.append((f"{name}: feedback effect (with − without, paired), cluster-bootstrap 95 % CI",
                       markdown_table(eh, eff_rows) + note, eff_csv))
    loop_rows, loop_csv = [], [_csv_head("share_above_20hz", "lag1_autocorr", "rms_z")]
    for r in rows:
        if not r["run"]["feedback"] or r.get("loop") is None:
            continue
        lp = r["loop"]
        lead = _lead(r)
        loop_rows.append(lead + [f"{lp['share']:.3f}", f"{lp['lag1']:+.2f}", f"{lp['rms']:.3f}"])
        loop_csv.append(_csv(r) + [lp["share"], lp["lag1"], lp["rms"]])
    if loop_rows:
        lh = head + ["power above 20 Hz", "lag-1 autocorr.", "rms [z]"]
        tables.append((f"{name}: the feedback loop — the correction's spectrum (mean over trials)",
                       markdown_table(lh, loop_rows), loop_csv))
    m_rows, m_csv = [], [_csv_head("iou_2mm_opencv", "iou_2mm", "effect_opencv", "effect")]
    for r in rows:
        if "iou_2mm_opencv" not in r or r["iou_2mm_opencv"]["mean"] is None \
                or r["iou_2mm"]["mean"] is None:
            continue
        old, new = r["iou_2mm_opencv"]["mean"], r["iou_2mm"]["mean"]
        eo, ee = r.get("effect_opencv"), r.get("effect", {}).get("iou_2mm")
        effect = ("—", "—") if eo is None or eo["mean"] is None or ee["mean"] is None else (
            f"{eo['mean']:+.3f} [{eo['ci95'][0]:+.3f}, {eo['ci95'][1]:+.3f}]",
            f"{ee['mean']:+.3f} [{ee['ci95'][0]:+.3f}, {ee['ci95'][1]:+.3f}]")
        m_rows.append(_lead(r) + [f"{old:.3f}", f"{new:.3f}", f"{new - old:+.3f}", *effect])
        m_csv.append(_csv(r) + [old, new, None if eo is None else eo["mean"],
                                     None if ee is None else ee["mean"]])
    if m_rows:
        mh = head + ["IoU 2 mm, raster", "IoU 2 mm, exact", "exact − raster",
                     "ΔIoU raster [95 % CI]", "ΔIoU exact [95 % CI]"]
        tables.append((f"{name}: the exact IoU against the OpenCV raster's, same trials (2 mm)",
                       markdown_table(mh, m_rows), m_csv))
    return tables


def tables_from_results(results_dir: str | Path) -> dict[str, list[tuple[str, str, list]]]:
    """Every part's tables, made from ``results_dir/<part>.json`` alone."""
    results_dir = Path(results_dir)
    names = sorted(p.stem for p in results_dir.glob("*.json") if p.stem not in ("spec", "timings"))
    spec = results_dir / "spec.json"
    if spec.exists():  # the study's own order of parts
        order = [p["name"] for p in json.loads(spec.read_text()).get("parts", [])]
        names.sort(key=lambda n: order.index(n) if n in order else len(order))
    out = {}
    for name in names:
        doc = json.loads((results_dir / f"{name}.json").read_text())
        out[name] = part_tables(name, doc["evaluations"]) + extra_tables(
            name, doc["evaluations"], doc.get("novelty") or {})
    return out


def _versions() -> dict:
    import torch

    from .._version import software_versions

    return {**software_versions(), "torch": torch.__version__}


def machines_of(docs) -> list[dict]:
    """The CPU code paths the evaluation documents ``docs`` were computed on:
    ``[{"code_path", "evaluations", "here"}]``, most evaluations first; ``here`` says whether
    it is this machine's.

    A store is reused wherever it is read (its keys hold no machine): evaluations made on
    another CPU are taken as they are, not recomputed. They agree with a recomputation here
    within the golden tolerances (``tests/test_golden.py``), not bit for bit, so the report
    says where they came from."""
    from .._version import code_path, machine_info

    here = code_path(machine_info())
    counts: dict[str, int] = {}
    for doc in docs:
        line = code_path(doc.get("machine"))
        counts[line] = counts.get(line, 0) + 1
    return [{"code_path": k, "evaluations": n, "here": k == here}
            for k, n in sorted(counts.items(), key=lambda kv: -kv[1])]


def machines_table(machines: list[dict]) -> str:
    """Markdown table of :func:`machines_of`, with the note on what a mixed store means."""
    rows = [[m["code_path"], str(m["evaluations"]), "yes" if m["here"] else "no"]
            for m in machines]
    return ("Some evaluations were read from a store made on another CPU code path (or before "
            "machines were recorded): they are reused, not recomputed, and agree with a "
            "recomputation here within the golden tolerances, not bit for bit.\n\n"
            + markdown_table(["CPU code path", "evaluations", "this machine"], rows))


def _commit() -> str | None:
    try:
        r = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                           cwd=Path(__file__).resolve().parent)
        return r.stdout.strip() or None if r.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def write_study_outputs(out: Path, plan, docs: dict, timings: dict, missing=()) -> dict:
    """Write results/, tables/, figures/ and report.html for the evaluations in ``docs``
    (``missing``: labels of the evaluations not done yet, listed in the report)."""
    from ..learning.train import TRAINING_VERSION
    from .store import cache_dir

    out = Path(out)
    res_dir, tab_dir, fig_dir = out / "results", out / "tables", out / "figures"
    for d in (res_dir, tab_dir, fig_dir):
        d.mkdir(parents=True, exist_ok=True)
    from .beyond import novelty_by_char

    novelty = novelty_by_char(plan)  # only parts with ten or more characters
    parts = {}
    for name, evs in plan.parts.items():
        # wall times and machines differ from run to run: timings.json, not the results
        part_docs = [{k: v for k, v in docs[ev.key()].items() if k not in ("seconds", "machine")}
                     for ev in evs if ev.key() in docs]
        parts[name] = part_docs
        write_text_atomic(res_dir / f"{name}.json", json.dumps(
            {"format": "efb_pin.study.part", "part": name, "study": plan.spec.name,
             "training_version": TRAINING_VERSION, "novelty": novelty.get(name, {}),
             "evaluations": part_docs},
            indent=1, allow_nan=False) + "\n", overwrite=True)
    write_text_atomic(res_dir / "spec.json", json.dumps(plan.spec.to_dict(), indent=1) + "\n",
                      overwrite=True)
    machines = machines_of(docs.values())
    write_text_atomic(res_dir / "timings.json", json.dumps(
        {**timings, "missing": list(missing), "machines": machines}, indent=1) + "\n",
        overwrite=True)
    all_tables = []
    for name, tables in tables_from_results(res_dir).items():
        md = []
        for title, text, rows in tables:
            md.append(f"### {title}\n\n{text}\n")
            all_tables.append((title, text))
        write_text_atomic(tab_dir / f"{name}.md", "\n".join(md), overwrite=True)
        buf = io.StringIO()
        w = csv.writer(buf)
        for i, (_, _, rows) in enumerate(tables):
            if i:
                w.writerow([])
            w.writerows(rows)
        write_text_atomic(tab_dir / f"{name}.csv", buf.getvalue(), overwrite=True)
    from .figures import write_figures
    from .html import write_report_html

    # the paper's figures show the replayed cells of a part that also has planned ones (its
    # own table, beyond.py's, sets the two side by side)
    replayed = {n: [d for d in ds if upper_of(d) == "replayed"] or ds for n, ds in parts.items()}
    figures = [p for p in write_figures(fig_dir, replayed, cache_dir()) if p.suffix == ".png"]
    from .beyond import extra_figures

    figures += extra_figures(parts, cache_dir(), fig_dir, novelty)
    if any(not m["here"] for m in machines):
        all_tables.append(("where the evaluations ran", machines_table(machines)))
    if missing:
        all_tables.append(("not yet run", markdown_table(["evaluation"], [[m] for m in missing])))
    write_report_html(out / "report.html", f"efb_pin study '{plan.spec.name}'",
                      plan.spec.to_dict(), all_tables, figures, timings, _versions(), _commit())
    return parts

