"""Rewrite the result tables of README.md and docs/*.md from the committed JSON in docs/results/.

``python benchmarks/update_readme.py [--check] [--root DIR]``: in each of those files
(:func:`documents`), every block between
``<!-- results:<study>/<part> -->`` and ``<!-- /results -->`` is regenerated from
``docs/results/<study>/<part>.json`` with the same code the study report uses
(:func:`efb_pin.study.report.readme_blocks`). ``--check`` only says whether every file is
current (exit 1 if not, or if a block names no JSON); ``tests/test_readme.py`` runs that check.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from efb_pin.study.report import readme_blocks, update_readme

ROOT = Path(__file__).resolve().parents[1]
#: a generated block's opening line; its name is ``<study>/<part>`` or ``<study>/<part>#<slug>``
MARK = re.compile(r"<!-- results:([\w./#-]+) -->")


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
