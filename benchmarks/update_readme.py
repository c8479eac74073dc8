"""Rewrite the result tables of README.md and docs/*.md from the committed JSON in docs/results/.

``python benchmarks/update_readme.py [--check] [--root DIR]``: in each of those files
(:func:`documents`), every block between
``<!-- results:<study>/<part> -->`` and ``<!-- /results -->`` is regenerated from
``docs/results/<study>/<part>.json`` with the same code the study report uses
(:func:`readme_blocks`, over
:func:`efb_pin.study.report.tables_from_results`). ``--check`` only says whether every file is
current (exit 1 if not, or if a block names no JSON); ``tests/test_readme.py`` runs that check.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from efb_pin.study.report import tables_from_results

ROOT = Path(__file__).resolve().parents[1]
#: a generated block's opening line; its name is ``<study>/<part>`` or ``<study>/<part>#<slug>``
MARK = re.compile(r"<!-- results:([\w./#-]+) -->")


# ------------------------------------------------------------------- the README's blocks

README_MARK = "<!-- results:{name} -->"
README_END = "<!-- /results -->"


def table_slug(title: str) -> str:
    """The first five words of a table's title, lower case, joined by '-' (the README's
    name of one table: ``<!-- results:<study>/<part>#<slug> -->``)."""
    words = "".join(ch if ch.isalnum() else " " for ch in title.lower()).split()
    return "-".join(words[:5])


def readme_blocks(results_root: str | Path) -> dict[str, str]:
    """``{"<study>/<part>": markdown}`` for every ``<study>/<part>.json`` under
    ``results_root`` (e.g. ``docs/results``): the text the README holds between
    ``<!-- results:<study>/<part> -->`` and ``<!-- /results -->``; and each table alone
    as ``"<study>/<part>#<slug>"`` (:func:`table_slug`), for a README that shows only some
    of a big part's tables (the report shows them all). The tables are the study report's
    own (:func:`~efb_pin.study.report.tables_from_results`)."""
    out = {}
    root = Path(results_root)
    # a study's folder has its spec.json; others (docs/results/speed/: benchmark figures)
    # hold no tables
    for study in sorted(p for p in root.iterdir() if p.is_dir() and (p / "spec.json").exists()):
        for part, tables in tables_from_results(study).items():
            texts = [f"*{title}*\n\n{text}" for title, text, _ in tables]
            out[f"{study.name}/{part}"] = "\n\n".join(texts)
            for (title, _, _), text in zip(tables, texts):  # one table: <study>/<part>#<slug>
                slug = table_slug(title)
                key, n = f"{study.name}/{part}#{slug}", 2
                while key in out:
                    key, n = f"{study.name}/{part}#{slug}-{n}", n + 1
                out[key] = text
    out.update(write_blocks(root))
    return out


def write_blocks(results_root: str | Path) -> dict[str, str]:
    """``{"write/<name>": markdown}`` for every ``docs/results/write/<name>.json`` (the runs
    of ``efb-pin write`` kept as results: ``{"text", "runs": [metrics.json, ...]}``): one row
    per run, the per-character IoU at a 4 mm pen and the means at 4 and 2 mm."""
    from efb_pin.evaluation.metrics import markdown_table

    out = {}
    for path in sorted((Path(results_root) / "write").glob("*.json")):
        doc = json.loads(path.read_text())
        chars = [c["char"] for c in doc["runs"][0]["characters"]]
        head = ["lower layer", "feedback", *[f"'{c}'" for c in chars], "mean 4 mm", "mean 2 mm"]
        rows = []
        for run in doc["runs"]:
            name = Path(run["lower_layer"]["checkpoint"]).name
            rows.append([f"`{name}`", "w/" if run["settings"]["feedback"] else "w/o",
                         *[f"{c['iou_4mm']:.2f}" for c in run["characters"]],
                         f"{run['mean_iou_4mm']:.3f}", f"{run['mean_iou_2mm']:.3f}"])
        out[f"write/{path.stem}"] = markdown_table(head, rows)
    return out


def update_readme(readme: str, blocks: dict[str, str]) -> str:
    """``readme`` with every marked block replaced by the table text of ``blocks``."""
    for name, text in blocks.items():
        start = README_MARK.format(name=name)
        if start not in readme:
            continue
        head, rest = readme.split(start, 1)
        if README_END not in rest:
            raise ValueError(f"README block {start} has no {README_END}")
        _, tail = rest.split(README_END, 1)
        readme = f"{head}{start}\n{text}\n{README_END}{tail}"
    return readme


def documents(root: Path) -> list[Path]:
    """The files whose result blocks are generated: ``README.md`` and every ``docs/*.md``
    under ``root`` (the repository), the README first."""
    return [root / "README.md", *sorted((root / "docs").glob("*.md"))]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--check", action="store_true",
                   help="only say whether every document is current (exit 1 if not)")
    p.add_argument("--root", type=Path, default=ROOT,
                   help="the repository whose README.md, docs/*.md and docs/results/ are read "
                        "(default: this one)")
    a = p.parse_args(argv)
    blocks = readme_blocks(a.root / "docs" / "results")
    stale, unknown = [], []
    for path in documents(a.root):
        text = path.read_text(encoding="utf-8")
        name = path.relative_to(a.root).as_posix()
        # a marked block with no JSON behind it would be left as it is by update_readme:
        # its numbers would come from nowhere, so it is an error, not a skip
        unknown += [f"{name}: {m}" for m in MARK.findall(text) if m not in blocks]
        new = update_readme(text, blocks)
        if new != text:
            stale.append(name)
            if not a.check:
                path.write_text(new, encoding="utf-8")
    for line in unknown:
        print(f"no docs/results/<study>/<part>.json for the block {line}", file=sys.stderr)
    if a.check:
        for name in stale:
            print(f"{name}: result tables differ from docs/results", file=sys.stderr)
        if not stale and not unknown:
            print("README.md and docs/*.md are current")
        return 1 if stale or unknown else 0
    print(f"regenerated: {', '.join(stale)}" if stale else "README.md and docs/*.md are current")
    return 1 if unknown else 0


if __name__ == "__main__":
    sys.exit(main())
