"""Pool the per-seed JSON files of ``study_table.py`` into one table: mean ± std over all
trials of all training seeds (5 trials × n seeds per cell).

    python benchmarks/pool_table.py DIR [DIR ...]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from efb_pin.evaluation.metrics import METRIC_COLUMNS, markdown_table, mean_std


def main(dirs: list[str]) -> None:
    cells: dict = {}
    for d in dirs:
        for f in sorted(Path(d).glob("*_seed*.json")):
            doc = json.loads(f.read_text())
            label = f"{doc['model']} ({doc['epochs']} ep, {doc.get('feedback_mode', 'previous')})"
            for char, by_fb in doc["chars"].items():
                for fb, ev in by_fb.items():
                    cell = cells.setdefault((label, char, fb), {"seeds": set(), "trials": []})
                    cell["seeds"].add(doc["seed"])
                    cell["trials"].extend(ev["trials"])
    rows = []
    for (label, char, fb), cell in sorted(cells.items(), key=lambda kv: (kv[0][0], "A4B".find(kv[0][1]), kv[0][2] != "without")):
        row = []
        for m, _, fmt in METRIC_COLUMNS:
            v = np.array([t[m] for t in cell["trials"]], dtype=float)
            row.append(mean_std(v.mean(), v.std(), fmt))
        n = f"{len(cell['seeds'])} × {len(cell['trials']) // max(1, len(cell['seeds']))}"
        rows.append([label, char, "w/" if fb == "with" else "w/o", *row, n])
    labels = [label for _, label, _ in METRIC_COLUMNS]
    header = ["lower layer", "char", "feedback", *labels, "seeds × trials"]
    print(markdown_table(header, rows))


if __name__ == "__main__":
    main(sys.argv[1:])
