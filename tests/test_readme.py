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


def test_readme_speed_figures_are_the_committed_benchmark_lines():
    """The demo's first-run table and the learning benchmark's row quote
    docs/results/speed/*.json (the last JSON line of each benchmark run)."""
    import json

    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    speed = ROOT / "docs" / "results" / "speed"
    e2e = json.loads((speed / "bench_demo_e2e_xeon.json").read_text())
    stages = json.loads((speed / "bench_demo_stages_xeon.json").read_text())
    avx2 = json.loads((speed / "bench_demo_stages_xeon_avx2_200epochs.json").read_text())
    learn = json.loads((speed / "bench_learning_xeon.json").read_text())
    assert e2e["end_to_end"] and e2e["epochs"] == stages["epochs"] == 1000
    assert avx2["torch_capability"] == "AVX2" and avx2["epochs"] == 200
    quoted = [
        f"**{e2e['first_run_s']:.1f} s**", f"{e2e['floor_s']:.1f} s", f"{e2e['budget_s']:.1f} s",
        f"{stages['first_run_s']:.1f} s", f"{stages['stages_s']['train']:.1f} s",
        f"{stages['train_over_floor']:.2f}× its floor", f"{stages['floor_s']:.1f} s",
        f"{stages['budget_s']:.1f} s", f"collect {stages['stages_s']['collect']:.1f} s",
        f"upper {stages['stages_s']['upper']:.1f} s", f"trials {stages['stages_s']['trials']:.1f} s",
        f"{avx2['stages_s']['train']:.1f} s, {avx2['train_over_floor']:.2f}× its floor",
        f"{avx2['floor_s']:.1f} s",
        f"{learn['wall_s']['float32']:.1f} s, {learn['epoch_ms']:.0f} ms/epoch, "
        f"{learn['epoch_over_floor']:.2f}× its floor at the recipe's own shapes "
        f"({learn['floor_epoch_ms']:.1f} ms/epoch)",
        f"bfloat16 {learn['wall_s']['bfloat16']:.1f} s, {learn['speedup_bf16']:.2f}× faster",
    ]
    missing = [q for q in quoted if q not in readme]
    assert not missing, f"README speed figures differ from docs/results/speed: {missing}"
    assert not e2e["met"] and not stages["met"]
    assert readme.count("**not met**") >= 2
