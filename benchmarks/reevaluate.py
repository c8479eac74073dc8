"""Re-evaluate committed results from the committed lower layers, without training, and
compare them with the committed JSON (issue 22).

    python benchmarks/reevaluate.py --study paper [--parts main ...] [--characters A ...]
        [--workers N] [--layers docs/results/layers] [--tolerance 0.05] [--write] [--store DIR]

1. The study's committed specification (``docs/results/<study>/spec.json``), restricted to
   ``--parts``, is run with ``efb_pin.study.runner.run(..., layers=..., train=False)`` into
   an empty store (a temporary folder unless ``--store``): the demonstrations and the
   upper-layer recordings are made here, the committed lower layers installed (each checked
   against this machine's demonstrations, :mod:`efb_pin.study.layers`), nothing trained.
2. Each re-evaluated cell (training, character, recording, run variant) is paired with the
   committed one. A committed evaluation of the current version is compared metric by
   metric: the largest difference of a cell's mean IoU (2 and 4 mm) must be 0 where every
   layer was installed ``exact`` (this machine's demonstrations: bit-identical) and within
   ``--tolerance`` (:data:`PORTABILITY_TOLERANCE`) where they differ (another CPU); exit 1
   otherwise. One of evaluation version 1 (the OpenCV raster IoU,
   before issue 22) is compared through the raster IoU every new trial keeps beside the exact
   one (``iou_2mm_opencv``): on the machine that made it, that reproduces it bit for bit,
   which shows the lower layers are the ones behind the committed numbers (its cell mean is
   held to ``--tolerance`` too).
3. ``--write`` puts the re-evaluated documents into ``docs/results/<study>/<part>.json`` in
   place of the committed ones they pair with; committed evaluations with no committed lower
   layer stay as they are (the tables mark those still of version 1). Then run
   ``python benchmarks/update_readme.py``.

The last line of the output is one line of JSON: the CPU, the wall time, the counts and the
largest differences.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
LAYERS = RESULTS / "layers"
#: Largest difference of a cell's mean IoU (5 trials) from the committed one accepted on
#: another CPU. Measured on the development Xeon: the main table's 54 cells of its three MLPs
#: re-evaluated under the AVX2 code path of tests/test_golden.py (demonstrations and
#: upper-layer recordings re-collected there, so every trial runs from other data) moved by
#: up to 0.033 (one trial by up to 0.086); the feedback effect of one (seed, recording) pair
#: by up to 0.041, that of a table row (9 pairs pooled) by up to 0.007.
PORTABILITY_TOLERANCE = 0.05
#: the training fields that name where it ran, not what it is
_NOT_IDENTITY = ("key", "best_epoch", "val_loss")


def cell_identity(doc: dict) -> str:
    """What an evaluation document evaluates: its training (without the store key and the
    epoch it chose), character, recording and run variant."""
    t = {k: v for k, v in doc["training"].items() if k not in _NOT_IDENTITY}
    return json.dumps([t, doc["character"], doc["recording"], doc["run"]], sort_keys=True)


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _mean(doc: dict, key: str) -> float:
    vals = [t[key] for t in doc["trials"]]
    return sum(vals) / len(vals)


def compare(new_docs: list[dict], old_docs: list[dict]) -> dict:
    """Pair ``new_docs`` with ``old_docs`` by :func:`cell_identity` and measure them."""
    old = {cell_identity(d): d for d in old_docs}
    out = {"paired": 0, "unpaired_new": 0, "current": 0, "version1": 0,
           "max_abs_diff_cell_iou": 0.0, "max_abs_diff_trial_iou": 0.0,
           "max_abs_diff_angular_mse_rel": 0.0, "max_abs_diff_raster_vs_v1": 0.0,
           "max_abs_diff_cell_raster_vs_v1": 0.0,
           "exact_minus_raster_2mm_mean": None}
    shift = []
    for d in new_docs:
        o = old.get(cell_identity(d))
        shift += [t["iou_2mm"] - t["iou_2mm_opencv"] for t in d["trials"] if "iou_2mm_opencv" in t]
        if o is None:
            out["unpaired_new"] += 1
            continue
        out["paired"] += 1
        if str(o.get("version")) == "1":
            out["version1"] += 1
            diff = max(abs(a["iou_2mm_opencv"] - b["iou_2mm"]) for a, b in zip(d["trials"], o["trials"]))
            out["max_abs_diff_raster_vs_v1"] = max(out["max_abs_diff_raster_vs_v1"], diff)
            cell = abs(_mean(d, "iou_2mm_opencv") - _mean(o, "iou_2mm"))
            out["max_abs_diff_cell_raster_vs_v1"] = max(out["max_abs_diff_cell_raster_vs_v1"], cell)
            continue
        out["current"] += 1
        for key in ("iou_2mm", "iou_4mm"):
            out["max_abs_diff_cell_iou"] = max(out["max_abs_diff_cell_iou"],
                                               abs(_mean(d, key) - _mean(o, key)))
            out["max_abs_diff_trial_iou"] = max(
                out["max_abs_diff_trial_iou"],
                max(abs(a[key] - b[key]) for a, b in zip(d["trials"], o["trials"])))
        a, b = _mean(d, "angular_mse"), _mean(o, "angular_mse")
        out["max_abs_diff_angular_mse_rel"] = max(out["max_abs_diff_angular_mse_rel"],
                                                  abs(a - b) / max(abs(b), 1e-300))
    if shift:
        out["exact_minus_raster_2mm_mean"] = sum(shift) / len(shift)
    out["max_abs_diff_effect"], out["max_abs_diff_row_effect"] = _effect_difference(new_docs, old)
    return out


def _effect_difference(new_docs: list[dict], old: dict) -> float:
    """Largest difference of a (training, character, recording) pair's feedback effect
    (mean IoU 2 mm with − without) between the new and the committed documents, and of a
    table row's (the pairs of every seed and recording pooled); version-1 committed
    documents through the new ones' raster IoU."""
    def pair_key(d):
        t = {k: v for k, v in d["training"].items() if k not in _NOT_IDENTITY}
        faults = {k: v for k, v in d["run"].items() if k not in ("feedback", "reading", "gain")}
        return json.dumps([t, d["character"], d["recording"], faults], sort_keys=True)

    groups: dict = {}
    for d in new_docs:
        o = old.get(cell_identity(d))
        if o is None:
            continue
        v1 = str(o.get("version")) == "1"
        new_iou = _mean(d, "iou_2mm_opencv" if v1 else "iou_2mm")
        old_iou = _mean(o, "iou_2mm")
        side = "with" if d["run"]["feedback"] else "without"
        groups.setdefault(pair_key(d), {})[side] = (new_iou, old_iou)
    worst, rows = 0.0, {}
    for k, g in groups.items():
        if "with" in g and "without" in g:
            e_new = g["with"][0] - g["without"][0]
            e_old = g["with"][1] - g["without"][1]
            worst = max(worst, abs(e_new - e_old))
            t, char, _, faults = json.loads(k)
            t.pop("seed", None)  # a table's row pools the seeds and recordings
            row = json.dumps([t, char, faults], sort_keys=True)
            rows.setdefault(row, []).append((e_new, e_old))
    row_worst = 0.0
    for pairs in rows.values():
        e_new = sum(p[0] for p in pairs) / len(pairs)
        e_old = sum(p[1] for p in pairs) / len(pairs)
        row_worst = max(row_worst, abs(e_new - e_old))
    return worst, row_worst


def merge(new_docs: list[dict], old_docs: list[dict]) -> list[dict]:
    """The committed documents with each one re-evaluated replaced, in their order; new
    documents with no committed counterpart are appended."""
    new = {cell_identity(d): d for d in new_docs}
    merged = [new.pop(cell_identity(o), o) for o in old_docs]
    return merged + list(new.values())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", default="paper", help="a folder of docs/results/")
    ap.add_argument("--parts", nargs="*", default=None, help="parts to re-evaluate (default: all)")
    ap.add_argument("--characters", nargs="*", default=None,
                    help="only these characters of each part (default: the part's)")
    ap.add_argument("--networks", nargs="*", default=None,
                    help="only these networks of each part (default: the part's); e.g. mlp "
                    "while not every seed of the LSTM is committed, so that no table row "
                    "mixes re-evaluated and older cells")
    ap.add_argument("--layers", default=str(LAYERS))
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--tolerance", type=float, default=PORTABILITY_TOLERANCE,
                    help="largest accepted difference of a cell's mean IoU from the committed "
                    "one when the demonstrations differ from those the layers were taught "
                    "(another CPU); where they are the same (every layer installed 'exact') "
                    "the re-evaluation must be bit-identical")
    ap.add_argument("--store", default=None, help="store folder (default: a new temporary one)")
    ap.add_argument("--out", default=None, help="the study's output folder (default: temporary)")
    ap.add_argument("--write", action="store_true", help="merge into docs/results/<study>/")
    a = ap.parse_args(argv)

    import torch

    from efb_pin._io import write_text_atomic
    from efb_pin.study.runner import run
    from efb_pin.study.spec import StudySpec

    folder = RESULTS / a.study
    spec_path = folder / "spec.json"
    if not spec_path.is_file():
        choices = sorted(p.name for p in RESULTS.iterdir() if (p / "spec.json").is_file())
        print(f"--study {a.study!r} has no committed spec.json; choose one of {choices}",
              file=sys.stderr)
        return 2
    spec = StudySpec.from_dict(json.loads(spec_path.read_text()), where=str(spec_path))
    if a.parts:
        names = [p.name for p in spec.parts]
        bad = [p for p in a.parts if p not in names]
        if bad:
            print(f"--parts {bad} are not parts of {a.study!r}; choose among {names}", file=sys.stderr)
            return 2
        spec = replace(spec, parts=tuple(p for p in spec.parts if p.name in a.parts))
    if a.characters:
        spec = replace(spec, parts=tuple(
            replace(p, characters=tuple(c for c in p.characters if c in a.characters))
            for p in spec.parts if any(c in a.characters for c in p.characters)))
    if a.networks:
        spec = replace(spec, parts=tuple(
            replace(p, networks=tuple(n for n in p.networks if n in a.networks))
            for p in spec.parts if any(n in a.networks for n in p.networks)))
    tmp = tempfile.TemporaryDirectory(prefix="efb_reeval_")
    store = a.store or os.path.join(tmp.name, "store")
    out = a.out or os.path.join(tmp.name, "out")
    t0 = time.perf_counter()
    res = run(spec, out, workers=a.workers, store=store, progress=False, train=False,
              layers=a.layers)
    wall = time.perf_counter() - t0
    installed = res["timings"].get("installed_layers", [])
    figures: dict = {"bench": "reevaluate", "study": a.study,
                     "parts": [p.name for p in spec.parts], "cpu": _cpu(),
                     "torch_capability": torch.backends.cpu.get_cpu_capability(),
                     "workers": res["timings"]["workers"], "wall_s": round(wall, 1),
                     "installed_layers": len(installed),
                     "installed_not_exact": sum(i["match"] != "exact" for i in installed),
                     "evaluations": len(res["docs"]), "missing": len(res["missing"]),
                     "tolerance": a.tolerance, "parts_compared": {}}
    worst = 0.0
    for part in spec.parts:
        new_path = Path(out) / "results" / f"{part.name}.json"
        old_path = folder / f"{part.name}.json"
        if not new_path.is_file() or not old_path.is_file():
            continue
        new_doc, old_doc = json.loads(new_path.read_text()), json.loads(old_path.read_text())
        c = compare(new_doc["evaluations"], old_doc["evaluations"])
        c["not_reevaluated"] = len(old_doc["evaluations"]) - c["paired"]
        figures["parts_compared"][part.name] = c
        # a version-1 cell is held to the same tolerance through its raster IoU
        worst = max(worst, c["max_abs_diff_cell_iou"], c["max_abs_diff_cell_raster_vs_v1"])
        print(f"{a.study}/{part.name}: {c['paired']} cells re-evaluated ({c['current']} against "
              f"current documents, {c['version1']} against version 1), {c['not_reevaluated']} "
              f"not (no committed lower layer); largest cell-mean IoU difference "
              f"{c['max_abs_diff_cell_iou']:.2g}; raster IoU vs version 1: "
              f"{c['max_abs_diff_raster_vs_v1']:.2g}")
        if a.write:
            merged = {**old_doc, "evaluations": merge(new_doc["evaluations"],
                                                     old_doc["evaluations"])}
            for k, v in new_doc.items():  # the new document's own fields (versions, novelty)
                if k == "novelty":  # per character: keep those of cells not re-evaluated
                    merged[k] = {**(old_doc.get(k) or {}), **(v or {})}
                elif k != "evaluations":
                    merged[k] = v
            write_text_atomic(old_path, json.dumps(merged, indent=1) + "\n", overwrite=True)
    # same demonstrations as the layers were taught (this machine's code path): the
    # re-evaluation must be bit-identical; otherwise within the portability tolerance
    same_data = bool(installed) and all(i["match"] == "exact" for i in installed)
    figures["tolerance"] = 0.0 if same_data else a.tolerance
    figures["within_tolerance"] = worst <= figures["tolerance"]
    print(json.dumps(figures))
    return 0 if figures["within_tolerance"] else 1


if __name__ == "__main__":
    sys.exit(main())
