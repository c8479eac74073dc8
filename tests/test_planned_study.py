"""The planned upper layer in studies (issue 20): the ``uppers`` option of a part, the planned
layer's store entry and task, evaluations on it, the tables with an upper-layer column and the
planned-vs-replayed tables, and — the hard constraint — every study without the option
expanding to exactly the tasks, keys, specs and tables it had before.

A tiny study (the smoke preset's sizes, both upper sources) runs end to end under
``-m integration``."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from efb_pin.errors import InvalidInput, StoreEntryDamaged
from efb_pin.study.beyond import extra_tables
from efb_pin.study.report import part_tables
from efb_pin.study.runner import expand
from efb_pin.study.spec import PRESETS, Part, RunVariant, StudySpec, load_spec
from efb_pin.study.stats import paired_effect
from efb_pin.study.tasks import (EvalTask, PlannedUpperTask, RecordTask, eval_key,
                                 upper_distance)

ROOT = Path(__file__).resolve().parents[1]

# ----------------------------------------------------------------------------- unchanged


def _plan_digest(spec: StudySpec) -> tuple[str, int]:
    """SHA-256 of every expanded task (kind, label, its fields' repr), of which evaluations
    make up each part, and of the spec's dict as results/spec.json writes it."""
    plan = expand(spec)
    lines = []
    for kind in ("collects", "records", "trains", "evals"):
        for t in getattr(plan, kind):
            # a training's precision came after the pins; float32, its default, is what
            # every pinned training was (its keys and documents leave it out likewise)
            r = repr(t).replace(", precision='float32'", "")
            lines.append(f"{kind}|{t.label}|{r}")
    for name, evs in plan.parts.items():
        lines.append(f"part|{name}|" + ",".join(str(plan.evals.index(e)) for e in evs))
    lines.append("spec|" + json.dumps(spec.to_dict(), indent=1))
    return hashlib.sha256("\n".join(lines).encode()).hexdigest(), len(lines)


#: Computed from the code before the planned upper layer existed (commit 1d24695).
PINNED_PLANS = {
    "paper": ("e96d2188968dd404cb86d01d283c095ebdb2c497c9fce24b755a0f690840b2e5", 267),
    # the smoke preset's 3 demonstrations (2 + 1) are not the paper's 7 (5 + 2): since
    # teaching sets may have counts of their own, its trainings' and cells' labels say them
    # ("... seed 0 on A (2 train, 1 val)"); its tasks are those of commit 1d24695 (checked
    # with the labels' "on" part removed: digest 1099ace7...)
    "smoke": ("3f0782642206cfde5c9b7ab3048a9df38d658107afd9963d662cccf5fd177294", 19),
    "studies/alphabet.toml": (
        "3fd54bdce68f99503f7f774fe94d90f9e3d6bfb5e38144124b3f33a33c7d984a", 480),
    "studies/faults.toml": (
        "349754238038b888d713031295321f51f21da87538bc73852cfe7404556b224d", 300),
    "studies/feedback_laws.toml": (
        "0b0b55c7042abb2a0c5f0c49fbab139fbdf0a05b363633104c6cc7984481befa", 80),
}


def _without_the_same_size_control(spec: StudySpec) -> StudySpec:
    """studies/alphabet.toml before its wider part got its third teaching set (issue 21)."""
    parts = tuple(replace(p, train_sets=p.train_sets[:2]) if p.name == "wider" else p
                  for p in spec.parts)
    return replace(spec, parts=parts)


def _at_their_first_size(name: str, spec: StudySpec) -> StudySpec:
    """studies/feedback_laws.toml (1 seed, 1 recording) and studies/faults.toml (1 recording)
    before issue 21 raised them to the paper's 3 seeds x 3 recordings."""
    if name == "studies/feedback_laws.toml":
        spec = replace(spec, parts=tuple(replace(p, seeds=(0,)) for p in spec.parts))
    if name in ("studies/feedback_laws.toml", "studies/faults.toml"):
        spec = replace(spec, recordings=1)
    return spec


@pytest.mark.parametrize("name", sorted(PINNED_PLANS))
def test_studies_without_the_option_expand_to_the_tasks_they_did_before(name):
    spec = PRESETS[name] if name in PRESETS else load_spec(path=ROOT / name)
    if name == "studies/alphabet.toml":
        spec = _without_the_same_size_control(spec)
    spec = _at_their_first_size(name, spec)
    assert _plan_digest(spec) == PINNED_PLANS[name]
    plan = expand(spec)
    assert plan.planned == [] and plan.data_tasks() == [*plan.collects, *plan.records]
    assert all(isinstance(ev.record, RecordTask) and not ev.planned for ev in plan.evals)


def test_the_same_size_control_only_adds_its_own_tasks():
    """The alphabet spec with its same-size control: every task of the spec without it is
    still there, unchanged (pinned above); the control adds 3 trainings and 108 evaluations
    (the wider part's characters x 3 seeds x without / with) and nothing else."""
    spec = load_spec(path=ROOT / "studies" / "alphabet.toml")
    before, after = expand(_without_the_same_size_control(spec)), expand(spec)
    for kind in ("collects", "records", "trains", "evals"):
        assert set(getattr(before, kind)) <= set(getattr(after, kind))
    new_trains = [t for t in after.trains if t not in set(before.trains)]
    assert len(new_trains) == 3 and all("(15 train, 6 val)" in t.label for t in new_trains)
    assert len(after.evals) - len(before.evals) == 36 * 3 * 2
    assert _plan_digest(spec) == (
        "ad3728d0765e63b9dd78358fde21c2c89157cd39fe90c9668dad76d3ec1e18a6", 700)


@pytest.mark.parametrize("name", ["studies/feedback_laws.toml", "studies/faults.toml"])
def test_the_raised_law_and_fault_studies_only_add_seeds_and_recordings(name):
    """Issue 21's open cells: every task of the first, smaller spec is still there, unchanged;
    what is added trains nothing new beyond the paper's main table (seeds 1, 2 of the same
    trainings) and evaluates on recordings #101 and #102 as well as #100."""
    spec = load_spec(path=ROOT / name)
    before, after = expand(_at_their_first_size(name, spec)), expand(spec)
    for kind in ("collects", "records", "trains", "evals"):
        assert set(getattr(before, kind)) <= set(getattr(after, kind))
    assert set(after.trains) <= set(expand(PRESETS["paper"]).trains)  # its committed layers
    runs = len(spec.parts[0].runs)
    assert len(after.evals) == 2 * 3 * 3 * 3 * runs  # networks x seeds x chars x recordings
    assert {ev.record.index for ev in after.evals} == {100, 101, 102}


@pytest.mark.parametrize("study, spec", [("paper", "paper"), ("alphabet", "alphabet.toml"),
                                         ("faults", "faults.toml"),
                                         ("feedback-laws", "feedback_laws.toml"),
                                         ("panda", "panda.toml")])
def test_the_committed_spec_files_are_the_specs_dicts(study, spec):
    """results/spec.json of every committed study is still what its spec writes (no
    ``uppers`` key appears where the option is not used)."""
    s = PRESETS[spec] if spec in PRESETS else load_spec(path=ROOT / "studies" / spec)
    committed = (ROOT / "docs" / "results" / study / "spec.json").read_text()
    assert json.dumps(s.to_dict(), indent=1) + "\n" == committed
    assert '"uppers"' not in committed


def test_the_committed_planned_study_is_its_spec_and_complete():
    """docs/results/planned/ is what studies/planned.toml writes (the README's planned tables
    come from it) and every one of its cells was evaluated."""
    spec = load_spec(path=ROOT / "studies" / "planned.toml")
    res = ROOT / "docs" / "results" / "planned"
    assert json.dumps(spec.to_dict(), indent=1) + "\n" == (res / "spec.json").read_text()
    plan = expand(spec)
    for part, evs in plan.parts.items():
        doc = json.loads((res / f"{part}.json").read_text())
        assert len(doc["evaluations"]) == len(evs), part
    assert json.loads((res / "timings.json").read_text())["complete"]


def test_eval_keys_on_a_recording_are_unchanged_and_a_planned_one_holds_its_reference():
    # pinned from the code before the planned upper layer existed
    pinned = {RunVariant(feedback=False): "106c95283b658e54", RunVariant(): "7e5038a92f5244a9",
              RunVariant(reading="two_pass", timing="sliding"): "c6c2f818d8d8dad0"}
    for run, key in pinned.items():
        assert eval_key("lower_mlp_0123456789abcdef", "fedcba9876543210", run, 5) == key
        assert eval_key("lower_mlp_0123456789abcdef", "fedcba9876543210", run, 5,
                        reference_hash=None) == key
    run = RunVariant()
    a = eval_key("t", "planned-hash", run, 5, reference_hash="rec-1")
    b = eval_key("t", "planned-hash", run, 5, reference_hash="rec-2")
    assert len({a, b, eval_key("t", "planned-hash", run, 5)}) == 3


# ----------------------------------------------------------------------------- the option


def test_uppers_default_round_trip_and_bad_values():
    assert Part("p").uppers == ("replayed",)
    assert "uppers" not in Part("p").to_dict()
    both = Part("p", uppers=["replayed", "planned"])
    assert both.uppers == ("replayed", "planned") and both.to_dict()["uppers"] == ["replayed", "planned"]
    spec = StudySpec(parts=(both, Part("q", uppers=("planned",))))
    again = StudySpec.from_dict({**{k: v for k, v in spec.to_dict().items() if k != "parts"},
                                 "part": [{**p, "run": p.pop("runs")} for p in spec.to_dict()["parts"]]})
    assert again == spec
    with pytest.raises(InvalidInput, match=r"uppers='recorded' is not valid; choose one of \['replayed', 'planned'\]"):
        Part("p", uppers=["recorded"])
    with pytest.raises(InvalidInput, match="lists a value twice"):
        Part("p", uppers=["planned", "planned"])
    with pytest.raises(InvalidInput, match="non-empty list"):
        Part("p", uppers=[])


def test_a_part_with_both_uppers_expands_one_planned_layer_per_character():
    spec = StudySpec(recordings=3, parts=(
        Part("p", networks=("mlp",), seeds=(0, 1), characters=("A", "4"),
             uppers=("replayed", "planned")),))
    plan = expand(spec)
    assert plan.planned == [PlannedUpperTask("A", 0), PlannedUpperTask("4", 0)]
    # the recordings, and (already among them) #100 the planned layers are measured against
    assert plan.records == [RecordTask(c, 0, 100 + r) for c in ("A", "4") for r in range(3)]
    cells = plan.parts["p"]
    assert len(cells) == 2 * 2 * (3 + 1) * 2  # seeds x chars x (recordings + planned) x runs
    planned = [ev for ev in cells if ev.planned]
    assert len(planned) == 2 * 2 * 2
    assert planned[0].label == "run mlp[theta,dtheta,tau] paper s0 A planned w/o"
    assert cells[0].label == "run mlp[theta,dtheta,tau] paper s0 A#100 w/o"
    # a planned-only part still records #100 of each character (its documents' distance)
    only = expand(StudySpec(parts=(Part("q", networks=("mlp",), seeds=(0,), characters=("B",),
                                        uppers=("planned",)),)))
    assert only.records == [RecordTask("B", 0, 100)] and len(only.evals) == 2
    assert only.all_tasks()[:3] == [*only.collects, RecordTask("B", 0, 100),
                                    PlannedUpperTask("B", 0)]


def test_the_planned_study_shares_the_paper_presets_trainings():
    plan = expand(load_spec(path=ROOT / "studies" / "planned.toml"))
    paper = expand(PRESETS["paper"])
    want = [t for t in paper.trains if t.timing == "paper" and (
        t.content == "theta,dtheta,tau" or (t.content in ("theta", "theta,dtheta") and t.seed == 0))]
    assert len(want) == 2 * 3 + 2 * 2
    assert set(want) <= set(plan.trains)  # equal dataclasses: the same store keys
    # the counts its header states
    assert (len(plan.collects), len(plan.records), len(plan.planned), len(plan.trains),
            len(plan.evals)) == (1, 42, 36, 18, 1620)
    assert sum(ev.planned for ev in plan.evals) == 702
    shared = set(paper.evals) | set(expand(load_spec(path=ROOT / "studies" / "alphabet.toml")).evals)
    assert sum(ev in shared for ev in plan.evals) == 330


# ----------------------------------------------------------------------------- the store


def _fake_plan(char):
    from dataclasses import replace

    sys.path.insert(0, str(Path(__file__).parent))
    from synthetic import make_demo

    return replace(make_demo(seed=0, T=300), character=char)


def test_the_planned_layer_is_stored_read_back_and_checked(tmp_path, monkeypatch):
    """The store keeps one planned layer per character (the planner is replaced by a cheap
    one here: the store's part is under test), reads it back bit for bit, and plans it
    again, with a warning, when its bytes were changed."""
    import efb_pin.hierarchy.planned_upper as planned_upper
    from efb_pin.study import store

    monkeypatch.setenv("EFB_PIN_CACHE", str(tmp_path))
    calls = []
    monkeypatch.setattr(planned_upper, "planned_demonstration",
                        lambda c, setup=None: calls.append(c) or _fake_plan(c))
    task = PlannedUpperTask("4", 0)
    assert not task.done()
    first = store.planned_upper("4")
    path = store.planned_upper_path("4")
    assert task.done() and path.name.startswith("planned_4_") and path.parent == tmp_path
    assert path.with_name(path.name + ".sha256").read_text().strip() == \
        hashlib.sha256(path.read_bytes()).hexdigest()
    again = store.planned_upper("4")
    assert calls == ["4"]  # read back, not planned again
    for name, arr in first.arrays().items():
        assert np.array_equal(arr, again.arrays()[name]), name
    assert store.planned_upper_path("A") != path  # keyed by the character
    assert store.planned_upper_path("4") == path  # and by nothing that varies per call
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    path.write_bytes(bytes(raw))
    with pytest.warns(StoreEntryDamaged, match="was changed after it was written"):
        store.planned_upper("4")
    assert calls == ["4", "4"]
    assert task.reference == RecordTask("4", 0, 100)


# ----------------------------------------------------------------------------- the distance


def test_upper_distance_against_a_known_answer():
    """Joint angles linear in normalised time, the recording offset by c on each used joint:
    interpolation is exact, so the RMS is sqrt(mean(c^2)) and joint j's is |c_j|, whatever
    the two lengths."""
    used = [0, 1, 3, 4, 5, 6]
    c = np.array([0.01, -0.02, 0.0, 0.03, 0.005, -0.01])

    def demo(T, offset):
        s = np.linspace(0, 1, T)[:, None]
        theta = 0.3 * s + np.linspace(-0.5, 0.5, 7)[None, :]
        theta[:, 2] = 7.0  # J3 (locked, not used): a difference there must not count
        theta[:, used] += offset
        return SimpleNamespace(follower=SimpleNamespace(theta=theta), dt=0.002)

    out = upper_distance(demo(600, 0.0), demo(451, c))
    assert out["joint_rms_rad"] == pytest.approx(np.sqrt(np.mean(c**2)), abs=1e-12)
    assert out["joint_rms_by_joint_rad"] == pytest.approx(np.abs(c), abs=1e-12)
    assert out["planned_seconds"] == pytest.approx(1.2) and out["recording_seconds"] == pytest.approx(0.902)


# ----------------------------------------------------------------------------- tables


def _doc(net, content, seed, char, upper, feedback, ious, rng):
    run = {"feedback": feedback, "reading": "previous", "gain": 1.0, "timing": "train"}
    d = {"format": "efb_pin.study.eval", "version": "2", "key": rng.bytes(8).hex(),
         "training": {"network": net, "content": content, "timing": "paper", "seed": seed,
                      "data": {"char": "A", "n_demos": 7, "seed": 0}, "epochs": 10},
         "character": char, "recording": 100, "run": run,
         "trials": [{"seed": 1000 + i, "iou_2mm": v, "iou_4mm": min(1.0, v + 0.2),
                     "distance_mm": 1.0, "angular_mse": 1e-4 * (1 - v)} for i, v in enumerate(ious)]}
    if upper == "planned":
        d.update(upper="planned", recording="planned",
                 planned={"reference_recording": 100, "joint_rms_rad": {"A": 0.011, "4": 0.013}.get(char, 0.02),
                          "joint_rms_by_joint_rad": [0.001, 0.002, 0.02, 0.003, 0.004, 0.005],
                          "planned_seconds": 10.0, "recording_seconds": 9.5,
                          "alignment": "normalised time"})
    return d


@pytest.fixture(scope="module")
def docs():
    rng = np.random.default_rng(3)
    out = []
    for net in ("mlp", "lstm"):
        for content in ("theta", "theta,dtheta,tau"):
            for seed in (0, 1):
                for char in ("A", "4"):
                    for upper in ("replayed", "planned"):
                        for fb in (False, True):
                            base = 0.5 if upper == "replayed" else 0.3
                            ious = list(np.clip(base + 0.1 * fb + 0.05 * rng.standard_normal(3), 0, 1))
                            out.append(_doc(net, content, seed, char, upper, fb, ious, rng))
    return out


def _table(tables, start):
    (t,) = [t for t in tables if t[0].startswith(start)]
    return t


def _rows(markdown: str) -> list[list[str]]:
    lines = [ln for ln in markdown.splitlines() if ln.startswith("|")]
    return [[c.strip() for c in ln.strip("|").split("|")] for ln in lines[:1] + lines[2:]]


def test_tables_get_an_upper_layer_column_and_pair_within_one_upper(docs):
    tables = part_tables("p", docs)
    main = _rows(tables[0][1])
    assert main[0][:6] == ["network", "upper content", "char", "upper layer", "feedback", "IoU 2 mm"]
    assert {r[3] for r in main[1:]} == {"replayed", "planned"} and len(main) - 1 == 2 * 2 * 2 * 2 * 2
    assert tables[0][2][0][:7] == ["network", "content", "train_timing", "character", "taught",
                                   "upper", "run"]
    eff = _rows(_table(tables, "p: feedback effect")[1])
    (row,) = [r for r in eff[1:] if r[:4] == ["lstm", "[theta]", "4", "planned"]]

    def sel(upper, fb):
        return [d for d in docs if d["training"]["network"] == "lstm" and d["character"] == "4"
                and d["training"]["content"] == "theta" and d.get("upper", "replayed") == upper
                and d["run"]["feedback"] == fb]
    # independent: the mean of the per-trial differences of the planned cells alone
    diffs = [tw["iou_2mm"] - to["iou_2mm"] for w, o in zip(sel("planned", True), sel("planned", False))
             for tw, to in zip(w["trials"], o["trials"])]
    assert row[5].startswith(f"{np.mean(diffs):+.3f} [")
    assert row[6] == f"{paired_effect(sel('planned', False), sel('planned', True), 'iou_2mm')['helped']} of 2"
    # a part of replayed cells only keeps its columns (the committed tables: tests/test_readme.py)
    plain = part_tables("p", [d for d in docs if "upper" not in d])
    assert "upper layer" not in plain[0][1] and plain[0][2][0][5] == "run"


def test_planned_tables_from_the_documents_alone(docs):
    tables = extra_tables("p", docs, {})
    dist = _rows(_table(tables, "p: the planned upper layer against")[1])
    assert dist[0][0] == "char" and [r[0] for r in dist[1:]] == ["A", "4", "**mean**"]
    for r in dist[1:3]:
        d = next(d for d in docs if d["character"] == r[0] and "planned" in d)["planned"]
        assert r[3] == f"{d['joint_rms_rad']:.4f}"
        assert r[4] == f"{max(d['joint_rms_by_joint_rad']):.4f} (J4)"
    pooled = _rows(_table(tables, "p: IoU without → with feedback on the replayed and on the "
                                  "planned upper layer, pooled")[1])
    assert len(pooled) - 1 == 2 * 2  # networks x contents
    per_char = _rows(_table(tables, "p: IoU without → with feedback on the replayed and on the "
                                    "planned upper layer, per character")[1])
    assert len(per_char) - 1 == 2 * 2 * 2
    (row,) = [r for r in pooled[1:] if r[:2] == ["mlp", "[theta, dtheta, tau]"]]

    def mean(upper, fb, metric):
        return np.mean([t[metric] for d in docs if d["training"]["network"] == "mlp"
                        and d["training"]["content"] == "theta,dtheta,tau"
                        and d.get("upper", "replayed") == upper and d["run"]["feedback"] == fb
                        for t in d["trials"]])
    for col, (metric, upper) in enumerate([("iou_2mm", "replayed"), ("iou_2mm", "planned"),
                                           ("iou_4mm", "replayed"), ("iou_4mm", "planned")]):
        assert row[2 + col] == f"{mean(upper, False, metric):.3f} → {mean(upper, True, metric):.3f}"
    # no planned cells, no planned tables
    assert extra_tables("p", [d for d in docs if "upper" not in d], {}) == []


def test_every_layer_is_set_against_the_papers_design(docs):
    """The follow-up paper's claim needs each (network, content, upper layer, feedback) set
    against the paper's design (MLP, [theta, dtheta, tau], replayed, with feedback): the
    difference of (seed, character) cluster means, recomputed here from the trials."""
    from efb_pin.study.stats import cluster_difference

    tables = extra_tables("p", docs, {})
    rows = _rows(_table(tables, "p: every lower layer and upper layer against the paper's")[1])
    assert len(rows) - 1 == 2 * 2 * 2 * 2  # networks x contents x uppers x without / with
    (ref,) = [r for r in rows[1:] if r[:4] == ["mlp", "[theta, dtheta, tau]", "replayed", "w/"]]
    assert ref[5] == "(the paper's design)" and ref[4].startswith("**")

    def cell_means(net, content, upper, fb):
        out = {}
        for d in docs:
            t = d["training"]
            if (t["network"], t["content"], d.get("upper", "replayed"), d["run"]["feedback"]) \
                    == (net, content, upper, fb):
                out.setdefault((t["seed"], d["character"]), []).extend(
                    x["iou_4mm"] for x in d["trials"])
        return {k: np.mean(v) for k, v in out.items()}

    a = cell_means("mlp", "theta", "planned", True)
    b = cell_means("mlp", "theta,dtheta,tau", "replayed", True)
    diffs = [a[k] - b[k] for k in sorted(a)]
    (row,) = [r for r in rows[1:] if r[:4] == ["mlp", "[theta]", "planned", "w/"]]
    assert row[5].startswith(f"{np.mean(diffs):+.3f} [")
    assert row[6] == f"{sum(x > 0 for x in diffs)}/{len(diffs)}"
    # a constant shift: the interval is the shift itself; only shared clusters count
    shifted = [{**d, "trials": [{**t, "iou_4mm": t["iou_4mm"] + 0.1} for t in d["trials"]]}
               for d in docs[:8]]  # seed 0, 'A' and '4'
    e = cluster_difference(shifted, docs[:8], "iou_4mm")
    assert e["mean"] == pytest.approx(0.1) and e["ci95"] == pytest.approx([0.1, 0.1])
    assert e["clusters"] == 2 and e["higher"] == 2
    assert cluster_difference(shifted, docs[:4], "iou_4mm")["clusters"] == 1  # 'A' only
    assert cluster_difference(docs[:1], [], "iou_4mm")["mean"] is None
    # without the paper's design in the part, no such table
    no_ref = [d for d in docs if d["training"]["content"] != "theta,dtheta,tau"]
    assert not [t for t in extra_tables("p", no_ref, {}) if "paper's design" in t[0]]


# ----------------------------------------------------------------------------- end to end

TINY = """name = "tiny-planned"
n_demos = 3
n_val = 1
recordings = 1
trials = 2
epochs = 3

[[part]]
name = "main"
seeds = [0]
characters = ["A", "4"]
{uppers}
"""


def _run_cli(store: Path, *args: str) -> str:
    env = {**os.environ, "EFB_PIN_CACHE": str(store), "MPLBACKEND": "Agg"}
    p = subprocess.run([sys.executable, "-m", "efb_pin.cli", "study", *args], env=env,
                       cwd=store.parent, capture_output=True, text=True, timeout=1200)
    assert p.returncode == 0, p.stdout + p.stderr
    return p.stdout


@pytest.fixture(scope="module")
def tiny(run_once):
    """The smoke preset's sizes (3 demonstrations, 2 trials, 3 epochs, MLP and LSTM, A and 4)
    with both upper sources, run once."""

    def build(base: Path) -> None:
        (base / "both.toml").write_text(TINY.format(uppers='uppers = ["replayed", "planned"]'))
        (base / "replayed.toml").write_text(TINY.format(uppers=""))
        _run_cli(base / "store", "--spec", str(base / "both.toml"), "--out", str(base / "out"),
                 "--quiet")

    base = run_once("planned_tiny", build)
    return base


@pytest.mark.integration
def test_a_tiny_study_with_both_uppers_end_to_end(tiny, monkeypatch):
    store, out = tiny / "store", tiny / "out"
    evs = json.loads((out / "results" / "main.json").read_text())["evaluations"]
    planned = [d for d in evs if d.get("upper") == "planned"]
    replayed = [d for d in evs if "upper" not in d]
    assert len(planned) == len(replayed) == 2 * 2 * 2  # networks x characters x runs
    # a replayed document has the fields it always had; a planned one three more
    old = {"format", "version", "key", "training", "character", "recording", "run", "settings",
           "timing", "trial_seeds", "trials", "summary"}
    assert all(set(d) == old and d["recording"] == 100 for d in replayed)
    assert all(set(d) == old | {"upper", "planned"} and d["recording"] == "planned" for d in planned)

    monkeypatch.setenv("EFB_PIN_CACHE", str(store))
    from efb_pin.study import store as st

    both = expand(load_spec(path=tiny / "both.toml"))
    alone = expand(load_spec(path=tiny / "replayed.toml"))
    # the replayed cells are the same tasks with the same keys as in the study without planned
    # cells, so a store made by one is the other's
    assert [ev for ev in both.evals if not ev.planned] == alone.evals
    assert [ev.key() for ev in alone.evals] == [d["key"] for d in replayed]
    assert all(ev.done() for ev in both.evals)

    # the planned layer: stored, read back equal to the planner's answer computed here
    from efb_pin.hierarchy.planned_upper import planned_demonstration

    stored = PlannedUpperTask("4", 0).run()
    fresh = planned_demonstration("4")
    assert st.planned_upper_path("4").is_file()
    for name, arr in fresh.arrays().items():
        assert np.array_equal(stored.arrays()[name], arr), name
    # the traces of a planned cell are the planned layer's
    (p0,) = [d for d in planned if d["character"] == "4" and d["training"]["network"] == "mlp"
             and not d["run"]["feedback"]]
    with np.load(store / "eval" / f"{p0['key']}.npz", allow_pickle=False) as z:
        assert np.array_equal(z["upper_theta"], fresh.follower.theta[:, [0, 1, 3, 4, 5, 6]]
                              .astype(np.float32))

    # the distance against an independent computation: each joint resampled with scipy at
    # the common normalised times, RMS over samples and joints
    from scipy.interpolate import interp1d

    rec = RecordTask("4", 0, 100).run()
    a, b = fresh.follower.theta[:, [0, 1, 3, 4, 5, 6]], rec.follower.theta[:, [0, 1, 3, 4, 5, 6]]
    n = max(len(a), len(b))
    s = np.arange(n) / (n - 1)
    ra = interp1d(np.arange(len(a)) / (len(a) - 1), a, axis=0)(s)
    rb = interp1d(np.arange(len(b)) / (len(b) - 1), b, axis=0)(s)
    want = float(np.sqrt(np.mean((ra - rb) ** 2)))
    assert p0["planned"]["joint_rms_rad"] == pytest.approx(want, rel=1e-9)
    assert 0.001 < want < 0.05  # a plan of the same character, not another one
    assert p0["planned"]["planned_seconds"] == pytest.approx(len(a) * 0.002)

    # the tables: the upper column, and the distance table from the JSON
    md = (out / "tables" / "main.md").read_text()
    # one content: the part's tables have no content column, only the upper layer's
    assert "| network | char | upper layer | feedback | IoU 2 mm |" in md
    assert f"| 4 | {len(a) * 0.002:.2f} | {len(b) * 0.002:.2f} | {want:.4f} |" in md
    assert "IoU without → with feedback on the replayed and on the planned upper layer" in md
    csv = (out / "tables" / "main.csv").read_text().splitlines()
    assert csv[0].startswith("network,content,train_timing,character,taught,upper,run,")


def test_an_alphabet_part_of_several_contents_gets_one_alphabet_table_per_content():
    """The alphabet table pools over seeds and trials, never over contents (nor over upper
    sources: its rows are the replayed cells')."""
    rng = np.random.default_rng(5)
    chars = list("ABCDEFGHIJ")
    docs = [_doc("mlp", content, seed, c, upper, fb,
                 [0.2 + 0.3 * (content == "theta") + 0.1 * fb + 0.2 * (upper == "planned")] * 2, rng)
            for content in ("theta", "theta,dtheta,tau") for seed in (0, 1) for c in chars
            for upper in ("replayed", "planned") for fb in (False, True)]
    titles = [t[0] for t in extra_tables("p", docs, {})]
    alpha = [t for t in titles if "every character" in t]
    assert alpha == ["p, mlp [theta]: every character, without → with feedback (pooled over "
                     "seeds and trials)", "p, mlp [theta, dtheta, tau]: every character, "
                     "without → with feedback (pooled over seeds and trials)"]
    tables = extra_tables("p", docs, {})
    for title, want in ((alpha[0], "0.500 → 0.600"), (alpha[1], "0.200 → 0.300")):
        rows = _rows(_table(tables, title)[1])
        assert {r[1] for r in rows[1:]} == {want}  # the replayed cells of that content only
