"""Rewrite the README's result tables from the committed JSON in docs/results/.

``python benchmarks/update_readme.py [--check]``: every block between
``<!-- results:<study>/<part> -->`` and ``<!-- /results -->`` is regenerated from
``docs/results/<study>/<part>.json`` with the same code the study report uses
(:func:`efb_pin.study.report.readme_blocks`). ``--check`` only says whether the README is
current (exit 1 if not); ``tests/test_readme.py`` runs that check.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from efb_pin.study.report import readme_blocks, update_readme

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--check", action="store_true")
    a = p.parse_args()
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    new = update_readme(readme, readme_blocks(ROOT / "docs" / "results"))
    if a.check:
        print("README is current" if new == readme else "README tables differ from docs/results")
        return 0 if new == readme else 1
    (ROOT / "README.md").write_text(new, encoding="utf-8")
    print("README tables regenerated")
    return 0


if __name__ == "__main__":
    sys.exit(main())
