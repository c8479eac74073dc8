"""The README's result tables are generated from the committed JSON in docs/results/."""

from __future__ import annotations

import re
from pathlib import Path

from efb_pin.study.report import README_END, readme_blocks, update_readme

ROOT = Path(__file__).resolve().parents[1]


def test_readme_tables_equal_the_committed_results():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = readme_blocks(ROOT / "docs" / "results")
    marked = re.findall(r"<!-- results:([\w./#-]+) -->", readme)
    assert marked, "the README has no generated result tables"
    for name in marked:
        assert name in blocks, f"README block {name!r} has no docs/results/{name}.json"
    assert update_readme(readme, blocks) == readme, (
        "README tables differ from docs/results: run python benchmarks/update_readme.py")


def test_one_table_of_a_part_by_its_slug():
    blocks = readme_blocks(ROOT / "docs" / "results")
    whole = blocks["paper/main"]
    singles = [v for k, v in blocks.items() if k.startswith("paper/main#")]
    assert len(singles) == 3 and "\n\n".join(singles) == whole
    assert "paper/main#main-feedback-effect-with-without" in blocks


def test_update_readme_replaces_only_marked_blocks():
    text = "a\n<!-- results:s/p -->\nold\n" + README_END + "\nb\n"
    out = update_readme(text, {"s/p": "| x |\n|---|\n| 1 |", "s/q": "unused"})
    assert out == "a\n<!-- results:s/p -->\n| x |\n|---|\n| 1 |\n" + README_END + "\nb\n"
