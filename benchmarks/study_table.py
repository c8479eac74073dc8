"""The paper's comparison table: A, 4 and B with MLP and LSTM, with and without feedback.

``python benchmarks/study_table.py --out study_results [--models mlp lstm] [--seeds 0 1 2]
[--epochs 1000] [--trials 5]`` trains one lower layer per (model, training seed) on the 'A'
demonstrations (the demonstrations and the upper-layer recordings are the same for every
seed: collection seed 0), runs each character ``trials`` times with and without error
feedback, and writes one JSON per (model, seed) as soon as it is done, plus ``table.md``
(mean ± std over trials, then the mean over training seeds). Long: the LSTM's 1000 epochs
take tens of minutes per seed on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from efb_pin.evaluation.metrics import METRIC_COLUMNS, markdown_table
from efb_pin.evaluation.trials import evaluate
from efb_pin.hierarchy.runtime import FEEDBACK_MODES, RunSettings
from efb_pin.study import demonstrations, lower_layer, upper_recording

CHARS = ("A", "4", "B")


def table(results: dict, chars=CHARS) -> str:
    """Per cell: the mean over training seeds of the per-seed means, then in brackets each
    seed's mean ± std over its trials."""
    rows = []
    for model in sorted({k[0] for k in results}):
        seeds = sorted(k[1] for k in results if k[0] == model)
        for c in chars:
            for fb in ("without", "with"):
                cells = []
                for m, _, fmt in METRIC_COLUMNS:
                    per_seed = [results[(model, s)][c][fb]["summary"][m] for s in seeds]
                    means = np.array([p["mean"] for p in per_seed])
                    stds = np.array([p["std"] for p in per_seed])
                    each = ", ".join((fmt + "±" + fmt).format(a, b) for a, b in zip(means, stds))
                    cells.append((fmt + " ({})").format(means.mean(), each))
                rows.append([model, c, fb, *cells, str(len(seeds))])
    header = ["model", "char", "feedback", *(label for _, label, _ in METRIC_COLUMNS), "seeds"]
    return markdown_table(header, rows)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", default="study_results")
    p.add_argument("--models", nargs="+", default=["mlp", "lstm"])
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--epochs", type=int, default=1000)
    p.add_argument("--trials", type=int, default=5)
    p.add_argument("--feedback-mode", default="previous", choices=list(FEEDBACK_MODES))
    p.add_argument("--upper", default="theta,dtheta,tau", help="upper-layer content")
    p.add_argument("--chars", nargs="+", default=list(CHARS))
    a = p.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    demos = demonstrations("A", 7, 0, progress=False)
    uppers = {c: upper_recording(c, 0) for c in a.chars}
    results = {}
    for f in out.glob("*_seed*.json"):
        d = json.loads(f.read_text())
        results[(d["model"], d["seed"])] = d["chars"]
    for model in a.models:
        for seed in a.seeds:
            if (model, seed) in results:
                continue
            t0 = time.perf_counter()
            lower, run_dir = lower_layer(demos, model, a.upper, a.epochs, seed, progress=False)
            t_train = time.perf_counter() - t0
            chars = {}
            for c in a.chars:
                chars[c] = {}
                for fb in (False, True):
                    s = RunSettings(feedback=fb, feedback_mode=a.feedback_mode)
                    ev = evaluate(lower, uppers[c], s, a.trials, seed=1000)
                    chars[c]["with" if fb else "without"] = ev.to_dict()
            doc = {"model": model, "seed": seed, "epochs": a.epochs, "upper": a.upper, "train_seconds": t_train,
                   "checkpoint": run_dir.name, "feedback_mode": a.feedback_mode, "chars": chars}
            (out / f"{model}_seed{seed}.json").write_text(json.dumps(doc, indent=2))
            results[(model, seed)] = chars
            (out / "table.md").write_text(table(results, a.chars) + "\n")
            print(f"{model} seed {seed}: trained in {t_train:.0f} s, evaluated in "
                  f"{time.perf_counter() - t0 - t_train:.0f} s", flush=True)
    print(table(results, a.chars))


if __name__ == "__main__":
    main()
