"""The README and the documents in docs/ show only numbers generated from, or checked
against, the committed JSON in docs/results/; their Layout, links, command lines and the
"Using it" snippet match the code."""

from __future__ import annotations

import ast
import importlib.util
import json
import re
import shlex
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
END = "<!-- /results -->"  # a generated block's closing line (the tool's README_END)
MARK = re.compile(r"<!-- results:([\w./#-]+) -->")


def _tool():
    """benchmarks/update_readme.py as a module (benchmarks/ is no package)."""
    spec = importlib.util.spec_from_file_location("update_readme", ROOT / "benchmarks" /
                                                  "update_readme.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _read(path: Path) -> str:
    return path.read_text(encoding="utf-8")


def _section(text: str, heading: str) -> str:
    """The body of the ``## heading`` section of a markdown text, up to the next ``## ``."""
    start = text.index(f"\n## {heading}\n") + len(heading) + 5
    end = text.find("\n## ", start)
    return text[start:] if end < 0 else text[start:end]


# ----------------------------------------------------------------- generated result tables


def test_the_tool_reads_the_readme_and_every_document_in_docs():
    names = [p.relative_to(ROOT).as_posix() for p in _tool().documents(ROOT)]
    assert names[0] == "README.md"
    for doc in ("results", "beyond", "speed", "reliability", "reference"):
        assert f"docs/{doc}.md" in names
    assert names == ["README.md", *sorted(p.relative_to(ROOT).as_posix()
                                          for p in (ROOT / "docs").glob("*.md"))]


def test_every_document_equals_the_committed_results():
    tool = _tool()
    blocks = tool.readme_blocks(RESULTS)
    for path in tool.documents(ROOT):
        text = _read(path)
        for name in MARK.findall(text):
            assert name in blocks, f"{path.name}: block {name!r} has no docs/results JSON"
        assert tool.update_readme(text, blocks) == text, (
            f"{path.name}: tables differ from docs/results: run python benchmarks/update_readme.py")
    assert tool.main(["--check"]) == 0


def test_every_committed_part_is_shown_somewhere():
    """Each docs/results/<study>/<part>.json is shown whole, or table by table, in the README
    or a document: nothing committed is left out of them by the move to docs/."""
    tool = _tool()
    parts = {k for k in tool.readme_blocks(RESULTS) if "#" not in k}
    shown = {m.split("#")[0] for p in tool.documents(ROOT) for m in MARK.findall(_read(p))}
    assert parts == shown
    readme = set(MARK.findall(_read(ROOT / "README.md")))
    assert {"paper/main#main-mean-std-over-seeds",
            "paper/main#main-feedback-effect-with-without"} <= readme  # the main table


def _copy_repo(tmp: Path) -> Path:
    """The README, docs/*.md and docs/results/ of this repository under ``tmp``."""
    shutil.copy(ROOT / "README.md", tmp / "README.md")
    (tmp / "docs").mkdir()
    for doc in (ROOT / "docs").glob("*.md"):
        shutil.copy(doc, tmp / "docs" / doc.name)
    shutil.copytree(RESULTS, tmp / "docs" / "results")
    return tmp


def _change_a_number_in_a_block(path: Path) -> None:
    """Replace the first decimal number of the first generated block of ``path`` by another."""
    text = _read(path)
    start = MARK.search(text).end()
    m = re.compile(r"\d\.\d{3}").search(text, start)
    assert m and m.start() < text.index(END, start)
    wrong = "9.999" if m.group() != "9.999" else "1.111"
    path.write_text(text[:m.start()] + wrong + text[m.end():], encoding="utf-8")


def _effects(block: str) -> dict[tuple[str, str], str]:
    """``{(network, char): "+0.12 [+0.09, +0.15]"}``: the ΔIoU of a generated effect table,
    rounded half up to the two decimals the README's reading quotes (minus as '−')."""
    from decimal import ROUND_HALF_UP, Decimal

    def two(x: str) -> str:
        return f"{Decimal(x).quantize(Decimal('0.01'), ROUND_HALF_UP):+}".replace("-", "−")

    out = {}
    for net, char, d, lo, hi in re.findall(
            r"^\| (\w+)(?: †)? \| (\w) \| [^|]+ \| ([+-][\d.]+) \[([+-][\d.]+), ([+-][\d.]+)\] \|",
            block, re.M):
        out[net, char] = f"{two(d)} [{two(lo)}, {two(hi)}]"
    return out


def test_the_readings_quotes_are_the_main_tables():
    """The README's reading of the main table quotes each ΔIoU interval it discusses as the
    generated table has it: a re-run that moves a number fails here too, not only in the
    table."""
    effect = _tool().readme_blocks(RESULTS)["paper/main#main-feedback-effect-with-without"]
    quotes = _effects(effect)
    assert len(quotes) == 6 and quotes["mlp", "A"].startswith("+")
    reading = " ".join(_section(_read(ROOT / "README.md"), "Main result: the paper's main "
                                "table, simulated").split())
    reading = reading[reading.index("What this says"):]
    missing = [f"{k}: {q}" for k, q in quotes.items() if q not in reading]
    assert not missing, f"the README's reading differs from the main table: {missing}"


def test_effects_on_a_known_table():
    table = ("| mlp | A | w/ previous g=1 | +0.116 [+0.085, +0.149] | 9 of 9 | x | 9 of 9 |\n"
             "| lstm | B | w/ previous g=1 | -0.009 [-0.021, +0.003] | 4 of 9 | x | 9 of 9 |\n")
    assert _effects(table) == {("mlp", "A"): "+0.12 [+0.09, +0.15]",
                               ("lstm", "B"): "−0.01 [−0.02, +0.00]"}


def test_a_number_changed_in_any_document_fails_the_check(tmp_path, capsys, monkeypatch):
    tool = _tool()
    root = _copy_repo(tmp_path)
    assert tool.main(["--check", "--root", str(root)]) == 0
    # only the documents change below, never the JSON: its tables are made once (each
    # readme_blocks call takes ~4 s, and this test makes ten checks)
    blocks = tool.readme_blocks(root / "docs" / "results")
    monkeypatch.setattr(tool, "readme_blocks", lambda results_root: blocks)
    with_blocks = [p for p in tool.documents(root) if MARK.search(_read(p))]
    assert {p.name for p in with_blocks} >= {"README.md", "results.md", "beyond.md"}
    for path in with_blocks:
        kept = _read(path)
        _change_a_number_in_a_block(path)
        capsys.readouterr()
        assert tool.main(["--check", "--root", str(root)]) == 1, path.name
        name = path.relative_to(root).as_posix()
        assert f"{name}: result tables differ" in capsys.readouterr().err
        assert tool.main(["--root", str(root)]) == 0  # regenerated ...
        assert _read(path) == kept                      # ... back to the committed numbers


def test_a_number_changed_in_the_json_fails_the_check(tmp_path, capsys):
    tool = _tool()
    root = _copy_repo(tmp_path)
    path = root / "docs" / "results" / "faults" / "faults.json"
    doc = json.loads(_read(path))
    for trial in doc["evaluations"][0]["trials"]:
        trial["iou_2mm"] = 0.999
    path.write_text(json.dumps(doc), encoding="utf-8")
    assert tool.main(["--check", "--root", str(root)]) == 1
    assert "docs/beyond.md: result tables differ" in capsys.readouterr().err


def test_a_block_without_json_fails_the_check(tmp_path, capsys):
    tool = _tool()
    root = _copy_repo(tmp_path)
    with open(root / "docs" / "speed.md", "a", encoding="utf-8") as f:
        f.write("\n<!-- results:paper/no_such_part -->\n| 1 |\n" + END + "\n")
    assert tool.main(["--check", "--root", str(root)]) == 1
    assert "docs/speed.md: paper/no_such_part" in capsys.readouterr().err


def test_one_table_of_a_part_by_its_slug():
    blocks = _tool().readme_blocks(RESULTS)
    whole = blocks["paper/main"]
    singles = [v for k, v in blocks.items() if k.startswith("paper/main#")]
    assert len(singles) == 4 and "\n\n".join(singles) == whole
    assert "paper/main#main-feedback-effect-with-without" in blocks


def test_update_readme_replaces_only_marked_blocks():
    text = "a\n<!-- results:s/p -->\nold\n" + END + "\nb\n"
    out = _tool().update_readme(text, {"s/p": "| x |\n|---|\n| 1 |", "s/q": "unused"})
    assert out == "a\n<!-- results:s/p -->\n| x |\n|---|\n| 1 |\n" + END + "\nb\n"


# ------------------------------------------------------------------------ speed figures


def _speed_quotes(root: Path) -> dict[str, list[str]]:
    """What the README's first-run table and docs/speed.md's learning row must quote from
    docs/results/speed/*.json (the last JSON line of each benchmark run), by file."""
    speed = root / "docs" / "results" / "speed"
    e2e = json.loads(_read(speed / "bench_demo_e2e_xeon.json"))
    stages = json.loads(_read(speed / "bench_demo_stages_xeon.json"))
    avx2 = json.loads(_read(speed / "bench_demo_stages_xeon_avx2_200epochs.json"))
    clone = json.loads(_read(speed / "bench_demo_e2e_xeon_fresh_clone.json"))
    learn = json.loads(_read(speed / "bench_learning_xeon.json"))
    alt = json.loads(_read(speed / "epoch_alternatives_xeon.json"))
    alt2 = json.loads(_read(speed / "epoch_alternatives_xeon_avx2_emulated.json"))
    assert alt["torch_capability"] == "AVX512" and alt2["torch_capability"] == "AVX2"
    assert alt["machine"]["env"] == {} and alt2["machine"]["env"]  # native / emulated
    assert e2e["end_to_end"] and e2e["epochs"] == stages["epochs"] == 1000
    assert avx2["torch_capability"] == "AVX2" and avx2["epochs"] == 200
    assert not e2e["met"] and not stages["met"]
    readme = [
        f"**{e2e['first_run_s']:.1f} s**", f"{e2e['floor_s']:.1f} s", f"{e2e['budget_s']:.1f} s",
        f"{stages['first_run_s']:.1f} s", f"{stages['stages_s']['train']:.1f} s",
        f"{stages['train_over_floor']:.2f}× its floor", f"{stages['floor_s']:.1f} s",
        f"{stages['budget_s']:.1f} s", f"collect {stages['stages_s']['collect']:.1f} s",
        f"upper {stages['stages_s']['upper']:.1f} s",
        f"trials {stages['stages_s']['trials']:.1f} s",
        f"{avx2['stages_s']['train']:.1f} s, {avx2['train_over_floor']:.2f}× its floor",
        f"{avx2['floor_s']:.1f} s",
        # the prose around the table and in the known limitations, rounded
        f"why the training takes {stages['train_over_floor']:.1f}× it",
        f"trains at {stages['train_over_floor']:.1f}× the epoch's matrix products",
        f"reach at best {alt['over_floor']['chunked_1024']:.2f}× its floor "
        f"({alt2['over_floor']['chunked_2048']:.2f}× with AVX2 kernels)",
    ]

    def row(way):  # docs/speed.md's table of the ways, native | AVX2 emulated
        return " | ".join(f"{d['epoch_ms'][way]:.1f} ms = {d['over_floor'][way]:.2f}×"
                          for d in (alt, alt2))
    speed_md = [
        f"took {clone['first_run_s']:.1f} s against a budget of {clone['budget_s']:.1f} s: "
        f"its floor measured {clone['floor_epoch_ms']:.1f} ms per epoch, not "
        f"{e2e['floor_epoch_ms']:.1f}",
        f"by the same factor, {clone['first_run_s'] / clone['budget_s']:.2f} against "
        f"{e2e['first_run_s'] / e2e['budget_s']:.2f}",
        f"{learn['wall_s']['float32']:.1f} s, {learn['epoch_ms']:.0f} ms/epoch, "
        f"{learn['epoch_over_floor']:.2f}× its floor at the recipe's own shapes "
        f"({learn['floor_epoch_ms']:.1f} ms/epoch)",
        f"bfloat16 {learn['wall_s']['bfloat16']:.1f} s, {learn['speedup_bf16']:.2f}× faster",
        f"The training runs at {stages['train_over_floor']:.1f}× it",
        f"why its training takes {stages['train_over_floor']:.1f}× its floor",
        f"| {alt['floor_epoch_ms']:.1f} ms | {alt2['floor_epoch_ms']:.1f} ms |",
        f"the training's own loop | {row('eager')} |",
        f"stay in the 2 MB L2) | **{row('chunked_1024').split(' | ')[0]}** | "
        f"{row('chunked_1024').split(' | ')[1]} |",
        f"| 1024: {alt['over_floor']['chunked_1024']:.2f}× | "
        f"2048: {alt2['epoch_ms']['chunked_2048']:.1f} ms = "
        f"{alt2['over_floor']['chunked_2048']:.2f}× |",
        f"(`mkldnn._linear_pointwise`) | {row('onednn_fused')} |",
        f"forward + backward | {row('compiled')} |",
        f"**The best of them, chunking, is {alt['over_floor']['chunked_1024']:.2f}× the floor.**",
    ]
    study = json.loads(_read(speed / "bench_study_paper_xeon.json"))
    assert study["preset"] == "paper" and study["precision"] == "float32" and study["workers"] == 2
    assert not study["met"]

    def mins(s):
        return f"{s / 60:.1f} min"
    est = study["estimates"]
    readme += [
        f"**{mins(study['wall_s'])}** | {mins(study['wall_floor_s'])} "
        f"({study['wall_over_floor']:.2f}×) | {mins(est['at_study_start']['wall_s'])} | "
        f"{mins(est['machine_rates']['wall_s'])} | **not met** |",
        f"the float32 preset needs {mins(study['wall_floor_s'])}",
        f"The paper preset takes {mins(study['wall_s'])} end to end",
        f"floor there is {mins(study['wall_floor_s'])}",
    ]
    nets = study["networks"]
    results_md = [
        f"paper` with its defaults: **{mins(study['wall_s'])}**",
        f"was {mins(est['at_study_start']['wall_s'])} "
        f"({est['at_study_start']['over_measured']:.2f}× the measured)",
        f"under load, {mins(est['machine_rates']['wall_s'])} "
        f"({est['machine_rates']['over_measured']:.2f}×)",
        f"Its **floor is {mins(study['wall_floor_s'])}**",
        f"run: {nets['lstm']['epoch_floor_s']:.2f} s per LSTM epoch, "
        f"{nets['mlp']['epoch_floor_s']:.2f} s per MLP epoch)",
        f"measured {sum(study['stages_s'][k] for k in ('eval', 'record', 'collect')) / 60:.0f} "
        "min spread over both",
        f"The run took {study['wall_over_floor']:.2f}× that floor",
        f"at {nets['lstm']['epoch_measured_s']:.2f} s per epoch "
        f"({nets['lstm']['over_floor']:.2f}× their floor)",
        f"the MLPs at {nets['mlp']['epoch_measured_s']:.2f} s ({nets['mlp']['over_floor']:.2f}×)",
        f"even at its floor the preset needs {study['wall_floor_s'] / 60:.0f} min",
    ]
    bf = json.loads(_read(speed / "bench_study_paper_bfloat16_xeon.json"))
    assert bf["preset"] == "paper" and bf["precision"] == "bfloat16" and bf["workers"] == 2
    assert bf["met"]
    bf_est, bf_nets = bf["estimates"], bf["networks"]
    readme += [
        f"| bfloat16 (`--precision bfloat16`) | **{mins(bf['wall_s'])}** | "
        f"{mins(bf['wall_floor_s'])} ({bf['wall_over_floor']:.2f}×) | "
        f"{mins(bf_est['at_study_start']['wall_s'])} | {mins(bf_est['machine_rates']['wall_s'])} "
        "| met |",
        f"In bfloat16 (CPUs with AVX-512 BF16 or AMX only) the preset takes {mins(bf['wall_s'])}",
        f"float32-like guesses ({bf_est['at_study_start']['over_measured']:.2f}×)",
        f"In bfloat16 it takes {mins(bf['wall_s'])}",
    ]
    results_md += [
        f"`docs/results/paper-bfloat16/`): **{mins(bf['wall_s'])}**, within the 90 min",
        f"is {mins(bf['wall_floor_s'])}: {bf_nets['lstm']['epoch_floor_s']:.2f} s per LSTM "
        f"epoch and {bf_nets['mlp']['epoch_floor_s']:.2f} s per MLP epoch",
        f"The run took {bf['wall_over_floor']:.2f}× it",
        f"the LSTMs trained at {bf_nets['lstm']['epoch_measured_s']:.2f} s per epoch "
        f"({bf_nets['lstm']['over_floor']:.2f}× their bfloat16 floor; "
        f"{nets['lstm']['epoch_measured_s'] / bf_nets['lstm']['epoch_measured_s']:.2f}× faster "
        f"than the float32 run's {nets['lstm']['epoch_measured_s']:.2f} s)",
        f"the MLPs at {bf_nets['mlp']['epoch_measured_s']:.2f} s ({bf_nets['mlp']['over_floor']:.2f}×",
        f"The estimate from an empty store was {mins(bf_est['at_study_start']['wall_s'])} "
        f"({bf_est['at_study_start']['over_measured']:.2f}× the measured), from this machine's "
        f"earlier rates {mins(bf_est['machine_rates']['wall_s'])} "
        f"({bf_est['machine_rates']['over_measured']:.2f}×)",
    ]
    return {"README.md": readme, "docs/speed.md": speed_md, "docs/results.md": results_md}


def _missing_speed_figures(root: Path) -> list[str]:
    # a quote may be wrapped over two lines of its file: compared with single spaces
    return [f"{name}: {q}" for name, quotes in _speed_quotes(root).items()
            for q in quotes if q not in " ".join(_read(root / name).split())]


def test_speed_figures_are_the_committed_benchmark_lines():
    missing = _missing_speed_figures(ROOT)
    assert not missing, f"speed figures differ from docs/results/speed: {missing}"
    first_run = _section(_read(ROOT / "README.md"), "Set-up on a fresh machine")
    assert first_run.count("**not met**") == 2  # the two timed rows, both missing the target


def _change_speed_figure(root: Path, name: str, key: str, change) -> list[str]:
    """Set ``key`` of docs/results/speed/``name`` to ``change(old value)`` under ``root``;
    the speed quotes then missing."""
    path = root / "docs" / "results" / "speed" / name
    doc = json.loads(_read(path))
    doc[key] = change(doc[key])
    path.write_text(json.dumps(doc), encoding="utf-8")
    return _missing_speed_figures(root)


def test_a_changed_speed_figure_is_found(tmp_path):
    root = _copy_repo(tmp_path)
    missing = _change_speed_figure(root, "bench_learning_xeon.json", "speedup_bf16",
                                   lambda v: v + 0.5)
    assert [m for m in missing if m.startswith("docs/speed.md: bfloat16")]
    missing = _change_speed_figure(root, "bench_demo_e2e_xeon.json", "first_run_s",
                                   lambda v: v + 1.0)
    assert [m for m in missing if m.startswith("README.md: **")]
    missing = _change_speed_figure(root, "bench_demo_stages_xeon.json", "train_over_floor",
                                   lambda v: 3.0)
    assert "README.md: trains at 3.0× the epoch's matrix products" in missing
    assert "docs/speed.md: The training runs at 3.0× it" in missing
    missing = _change_speed_figure(root, "bench_study_paper_xeon.json", "wall_s",
                                   lambda v: v + 60.0)
    assert "README.md: The paper preset takes 136.8 min end to end" in missing
    assert "docs/results.md: paper` with its defaults: **136.8 min**" in missing
    missing = _change_speed_figure(root, "bench_study_paper_bfloat16_xeon.json", "wall_s",
                                   lambda v: v + 60.0)
    assert "README.md: In bfloat16 it takes 81.3 min" in missing
    missing = _change_speed_figure(root, "bench_demo_e2e_xeon_fresh_clone.json",
                                   "floor_epoch_ms", lambda v: 80.0)
    assert [m for m in missing if "its floor measured 80.0 ms per epoch" in m]


# ------------------------------------------------------------------------------- Layout


def _layout_paths(readme: str) -> set[str]:
    """Every path the README's Layout table names, relative to the repository.

    In a row's first cell, an item with a '/' is a path from the repository's root and sets
    the row's folder (itself if it ends with '/', else its parent); an item without one is a
    file in that folder. In the second cell, a ``*.py`` item with a '/' is a path from the
    root, one without a file in the row's folder if the first cell names a folder."""
    rows = [line for line in _section(readme, "Layout").splitlines()
            if line.startswith("| `")]
    assert rows, "the README has no Layout table"
    out = set()
    for row in rows:
        where, what = row.split(" | ", 1)
        folder, names_folder = "", False
        for item in re.findall(r"`([^`]+)`", where):
            if "/" in item:
                names_folder = item.endswith("/")
                folder = item if names_folder else item.rsplit("/", 1)[0] + "/"
                out.add(item.rstrip("/"))
            else:
                out.add(folder + item)
        for item in re.findall(r"`([\w./]+\.py)`", what):
            if "/" in item:
                out.add(item)
            elif names_folder:
                out.add(folder + item)
    return out


def _modules_on_disk() -> set[str]:
    """Every module of the package and every benchmark; a package's ``__init__.py`` counts as
    its folder (the Layout names folders, not their ``__init__``)."""
    out = {"benchmarks/" + p.name for p in (ROOT / "benchmarks").glob("*.py")}
    for p in (ROOT / "efb_pin").rglob("*.py"):
        rel = p.relative_to(ROOT).as_posix()
        out.add(rel.rsplit("/", 1)[0] if p.name == "__init__.py" else rel)
    return out


def test_layout_lists_every_module_and_nothing_that_is_not_there():
    listed = _layout_paths(_read(ROOT / "README.md"))
    unlisted = sorted(_modules_on_disk() - listed)
    assert not unlisted, f"modules missing from the README's Layout table: {unlisted}"
    gone = sorted(p for p in listed if not (ROOT / p).exists())
    assert not gone, f"the README's Layout table lists what is not on disk: {gone}"


def test_layout_parser_on_a_known_table():
    readme = ("\n## Layout\n\n| where | what |\n|---|---|\n"
              "| `efb_pin/x/` | `a.py` (one), `b.py`; see `tests/t.py` |\n"
              "| `efb_pin/c.py`, `d.py` | mentions `e.py` only |\n\n## Next\n")
    assert _layout_paths(readme) == {"efb_pin/x", "efb_pin/x/a.py", "efb_pin/x/b.py",
                                     "tests/t.py", "efb_pin/c.py", "efb_pin/d.py"}


# ------------------------------------------------------------------------------- links


def _slug(heading: str) -> str:
    """GitHub's anchor of a markdown heading: lower case, punctuation dropped, spaces '-'."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower().replace("`", ""))
    return text.replace(" ", "-")


def test_every_relative_link_and_anchor_resolves():
    bad = []
    for path in _tool().documents(ROOT):
        for target in re.findall(r"\]\(([^)\s]+)\)", _read(path)):
            if re.match(r"[a-z]+:", target):
                continue  # an outside address
            file, _, anchor = target.partition("#")
            dest = (path.parent / file).resolve() if file else path
            if not dest.exists():
                bad.append(f"{path.name}: {target}")
            elif anchor and dest.suffix == ".md":
                headings = re.findall(r"^#+ (.+)$", _read(dest), re.M)
                if anchor not in {_slug(h) for h in headings}:
                    bad.append(f"{path.name}: {target} (no such heading)")
    assert not bad, bad


def _inline_code(text: str) -> list[str]:
    """The `inline code` spans of a markdown text, fenced blocks left out."""
    return re.findall(r"`([^`\n]+)`", re.sub(r"```.*?```", "", text, flags=re.S))


def _missing_names(text: str) -> list[str]:
    """The repository paths (``efb_pin/...``, ``tests/...``, ...) and dotted names
    (``efb_pin.x.y``) quoted in ``text`` that are not there."""
    import importlib

    bad = []
    for span in _inline_code(text):
        span = span.removeprefix("python -m ")
        if re.fullmatch(r"(efb_pin|benchmarks|tests|studies|docs|\.ci)/[\w./*-]*", span):
            if not list(ROOT.glob(span.rstrip("/"))):
                bad.append(span)
        elif re.fullmatch(r"efb_pin(\.\w+)+", span):
            parts = span.split(".")
            for n in range(len(parts), 0, -1):  # the longest importable module, then names
                try:
                    obj = importlib.import_module(".".join(parts[:n]))
                    break
                except ImportError:
                    continue
            try:
                for name in parts[n:]:
                    obj = getattr(obj, name)
            except AttributeError:
                bad.append(span)
    return bad


def test_every_named_file_and_python_name_exists():
    """Nothing the README or a document quotes points at a file or a name that has moved."""
    bad = {p.name: m for p in _tool().documents(ROOT) if (m := _missing_names(_read(p)))}
    assert not bad, bad


def test_missing_names_on_a_known_text():
    text = ("`efb_pin.episode.Episode`, `python -m efb_pin.demo`, `tests/test_readme.py`, "
            "`docs/results/speed/*.json`, `efb_pin.episode.NoSuch`, `efb_pin.no_such.x`, "
            "`tests/no_such.py`, `runs/mlp`\n```\n`efb_pin.in_a_fence`\n```\n")
    assert _missing_names(text) == ["efb_pin.episode.NoSuch", "efb_pin.no_such.x",
                                    "tests/no_such.py"]


def test_slug_is_githubs():
    assert _slug("Studies: `efb-pin study`") == "studies-efb-pin-study"
    assert (_slug("The hierarchy at the paper's timescales")
            == "the-hierarchy-at-the-papers-timescales")


# ------------------------------------------------------------------- "Using it" and the CLI


def _snippet() -> str:
    body = _section(_read(ROOT / "README.md"), "Using it")
    return re.search(r"```python\n(.*?)```", body, re.S).group(1)


def test_the_snippet_uses_first_hand_public_names():
    """Only ``efb_pin``'s own flat names: no ``efb_pin.<module>`` path a reader would have
    to unlearn when the package's insides move."""
    import efb_pin

    tree = ast.parse(_snippet())
    imported = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            assert node.module == "efb_pin", f"the snippet imports from {node.module}"
            imported += [a.name for a in node.names]
        elif isinstance(node, ast.Import):
            assert [a.name for a in node.names] == ["efb_pin"], "the snippet imports a module"
        elif (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
              and node.value.id == "efb_pin"):
            imported.append(node.attr)
    assert imported and set(imported) <= set(efb_pin.__all__), set(imported) - set(efb_pin.__all__)
    assert {"RunSettings", "FeedbackLaw", "evaluate"} <= set(imported)
    comments = re.findall(r"#.*", _snippet())
    for name in re.findall(r"efb_pin\.(\w+)", " ".join(comments)):
        assert name in efb_pin.__all__, name


@pytest.mark.integration
def test_the_snippet_runs(tmp_path, monkeypatch, capsys):
    """The README's snippet as written, in an empty folder, with one change: its training
    runs 2 epochs instead of the recipe's 1000 (what is checked is that every call works and
    prints what the comments say, not the trained network's quality)."""
    from efb_pin import Recipe
    from efb_pin.learning import train

    full = train.train_lower_layer

    def short(*args, **kwargs):
        assert "recipe" not in kwargs  # the snippet uses the paper's recipe
        return full(*args, recipe=Recipe(epochs=2), progress=False, **kwargs)

    monkeypatch.setattr(train, "train_lower_layer", short)
    monkeypatch.chdir(tmp_path)
    exec(compile(_snippet(), "README.md", "exec"), {"__name__": "readme_snippet"})
    lines = [line.rsplit(maxsplit=2) for line in capsys.readouterr().out.splitlines()
             if line.strip()]
    assert [name for name, _, _ in lines] == ["without", "with", "with PI"]
    for _, iou, mse in lines:
        assert 0.0 <= float(iou) <= 1.0 and 0.0 < float(mse) < 1.0
    assert (tmp_path / "data" / "A.h5").is_file() and (tmp_path / "runs" / "mlp").is_dir()


def test_the_two_set_up_commands_are_the_ones_ci_runs():
    """"Set-up on a fresh machine" holds two one-line commands: the demo's and the tests';
    `.ci/run` runs the second word for word, and the first's demo arguments parse."""
    import argparse

    from efb_pin.demo import add_demo_arguments

    setup = _section(_read(ROOT / "README.md"), "Set-up on a fresh machine")
    commands = [b.strip() for b in re.findall(r"```bash\n(.*?)```", setup, re.S)]
    assert len(commands) == 2 and all("\n" not in c for c in commands)
    install = ("python3 -m venv .venv && .venv/bin/pip install torch==2.13.0 && "
               ".venv/bin/pip install -e ")
    demo, tests = commands
    assert demo == install + ". && .venv/bin/python -m efb_pin.demo --char 4"
    assert tests == install + '".[test]" && .venv/bin/python -m pytest'
    assert tests in _read(ROOT / ".ci" / "run").splitlines()
    p = argparse.ArgumentParser()
    add_demo_arguments(p)
    assert p.parse_args(shlex.split(demo.split("efb_pin.demo", 1)[1])).char == "4"


def _options(parser) -> set[str]:
    """Every option string of an argparse parser and of its subcommands."""
    import argparse

    out = set()
    for action in parser._actions:  # argparse keeps no public list of them
        out.update(action.option_strings)
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                out |= _options(sub)
    return out


def test_every_option_the_readme_names_exists():
    """Each ``--option`` the README or a document names is an option of ``efb-pin`` or of a
    benchmark or test program it is quoted with."""
    from efb_pin.cli import build_parser

    known = _options(build_parser())
    # the other programs the documents quote: the benchmarks and tests/test_golden.py (their
    # options are the "--..." literals of their source)
    for src in [*(ROOT / "benchmarks").glob("*.py"), ROOT / "tests" / "test_golden.py"]:
        known |= set(re.findall(r"[\"'](--[a-z][\w-]*)[\"']", _read(src)))
    bad = {}
    for path in _tool().documents(ROOT):
        names = set(re.findall(r"(?<![\w-])--[a-z][\w-]*", _read(path)))
        if names - known:
            bad[path.name] = sorted(names - known)
    assert not bad, f"options no program has: {bad}"


def test_every_command_line_in_the_documents_parses():
    """Each ``efb-pin ...`` line of the shell blocks of the README and docs/*.md is accepted
    by the command's parser (no option or value the program does not have)."""
    from efb_pin.cli import build_parser

    lines = {}
    for path in _tool().documents(ROOT):
        for block in re.findall(r"```bash\n(.*?)```", _read(path), re.S):
            for line in block.splitlines():
                if line.startswith("efb-pin "):
                    lines[line.split("  #")[0]] = path.name
    assert sum(name == "README.md" for name in lines.values()) >= 6
    assert sum(name == "reference.md" for name in lines.values()) >= 5
    parser = build_parser()
    for line, name in lines.items():
        try:
            parser.parse_args(shlex.split(line)[1:])
        except SystemExit as exc:
            raise AssertionError(f"{name}: the command does not parse: {line}") from exc


def test_the_writing_numbers_are_the_committed_runs():
    """The README's sentence on `efb-pin write` quotes the committed arc runs' means (the
    layer taught 'A', then the one taught A, O, L), and docs/writing.md its feedback gains."""
    doc = json.loads((RESULTS / "write" / "HELLO_42_arc.json").read_text())
    by = {(Path(r["lower_layer"]["checkpoint"]).name.split("_on_")[1].rsplit("_", 1)[0],
           r["settings"]["feedback"]): r["mean_iou_4mm"] for r in doc["runs"]}
    text = " ".join(_read(ROOT / "README.md").split())

    def f3(v):
        return f"0.{round(v * 1000):03d}"

    assert (f"{f3(by['A', True])} with feedback, {f3(by['A', False])} without (taught A, O "
            f"and L: {f3(by['A+O+L', True])}, {f3(by['A+O+L', False])})") in text
    writing = " ".join(_read(ROOT / "docs" / "writing.md").split())
    assert (f"from {by['A', False]:.2f} to {by['A', True]:.2f} (taught 'A') and from "
            f"{by['A+O+L', False]:.2f} to {by['A+O+L', True]:.2f} (taught A, O, L)") in writing
