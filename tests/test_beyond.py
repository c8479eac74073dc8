"""The studies beyond the paper (efb_pin.study.beyond) and teaching sets in a study:
the alphabet and teaching-set tables against sums done by hand on synthetic evaluations,
the novelty against a brute-force nearest-neighbour search, and the training order of a
multi-character teaching set."""

from __future__ import annotations

import numpy as np
import pytest

from efb_pin.errors import InvalidInput
from efb_pin.study import beyond
from efb_pin.study.report import part_tables
from efb_pin.study.runner import expand
from efb_pin.study.layers import cell_name
from efb_pin.study.spec import Part, StudySpec, TeachingSet
from efb_pin.study.tasks import _MEMO, CollectTask, TrainTask, taught, taught_characters

CHARS = [*"ABCDEFGHIJKLO"]  # ten or more: an alphabet part
RUN_WO = {"feedback": False, "reading": "previous", "gain": 1.0, "timing": "train"}
RUN_W = {"feedback": True, "reading": "previous", "gain": 1.0, "timing": "train"}


def _training(seed: int, chars: tuple[str, ...]) -> dict:
    t = {"network": "mlp", "content": "theta,dtheta,tau", "timing": "paper", "seed": seed,
         "epochs": 10, "threads": 1, "n_val": 2}
    if len(chars) == 1:
        t["data"] = {"char": chars[0], "n_demos": 7, "seed": 0}
    else:
        t["data"] = [{"char": c, "n_demos": 7, "seed": 0} for c in chars]
        t["taught"] = list(chars)
    return t


def _iou(char: str, chars: tuple[str, ...], feedback: bool, seed: int, trial: int) -> float:
    # a made-up but known law: wider sets +0.1, feedback +0.05, a per-character level
    return round(0.2 + 0.01 * CHARS.index(char) + 0.1 * (len(chars) > 1) + 0.05 * feedback
                 + 0.001 * seed + 0.002 * trial, 6)


def _docs(sets=(("A",), ("A", "O", "L"))) -> list[dict]:
    docs = []
    for chars in sets:
        for seed in (0, 1, 2):
            for c in CHARS:
                for run in (RUN_WO, RUN_W):
                    docs.append({
                        "training": _training(seed, chars), "character": c, "recording": 100,
                        "run": run,
                        "trials": [{"seed": 1000 + i,
                                    "iou_2mm": _iou(c, chars, run["feedback"], seed, i),
                                    "iou_4mm": 0.5, "distance_mm": 1.0,
                                    "angular_mse": 1e-4 * (0.5 if run["feedback"] else 1.0),
                                    "diverged": None} for i in range(3)]})
    return docs


def test_taught_reads_both_layouts():
    assert taught(_training(0, ("A",))) == "A"
    assert taught(_training(0, ("A", "O", "L"))) == "A+O+L"
    assert taught({"network": "mlp"}) == ""


def test_alphabet_table_of_one_teaching_set():
    docs = _docs(sets=(("A",),))
    tables = beyond.extra_tables("alphabet", docs, {"B": 1.5})
    assert len(tables) == 1
    title, md, rows = tables[0]
    assert "every character" in title and "taught" not in title
    b = next(r for r in rows[1:] if r[0] == "B")
    # pooled over 3 seeds x 3 trials; the paired effect is exactly the +0.05 of the law
    want0 = np.mean([_iou("B", ("A",), False, s, i) for s in range(3) for i in range(3)])
    assert b[1] == pytest.approx(want0) and b[2] == pytest.approx(want0 + 0.05)
    assert b[9] == pytest.approx(0.05) and b[12] == 3 and b[13] == 3
    assert b[15] == 1.5 and "| B |" in md


def test_teaching_set_table_pairs_the_sets_and_leaves_out_taught_characters():
    docs = _docs()
    tables = beyond.extra_tables("alphabet", docs, {"A": {"B": 1.0}, "A+O+L": {"B": 0.5}})
    titles = [t[0] for t in tables]
    assert titles[0].startswith("alphabet, taught A:") and titles[1].startswith(
        "alphabet, taught A+O+L:")
    title, md, rows = tables[2]
    assert "wider teaching set" in title
    chars = [r[0] for r in rows[1:]]
    assert "A" not in chars and "O" not in chars and "L" not in chars
    assert chars == [c for c in CHARS if c not in "AOL"]
    assert f"on the {len(chars)} characters" in title
    c = rows[1]
    # header: char, then (set, w/o), (set, w/) per set, then the gains of A+O+L w/o and w/
    assert c[3] - c[1] == pytest.approx(0.1) and c[4] - c[2] == pytest.approx(0.1)
    assert c[5] == pytest.approx(0.1) and c[8] == 3 and c[9] == 3  # w/o gain, better in 3 of 3
    assert c[10] == pytest.approx(0.1)  # w/ gain
    assert "**+0.100** (higher on 10 of 10)" in md
    # the part's general tables tell the two sets apart in a 'taught' column
    main = part_tables("alphabet", docs)[0][1]
    assert "| taught |" in main and "| mlp | A+O+L | B | w/o |" in main
    # novelty per set reached each set's table
    assert "| 1.00 |" in tables[0][1] and "| 0.50 |" in tables[1][1]


def test_novelty_is_the_mean_nearest_training_state_distance():
    from efb_pin.evaluation.novelty import novelty
    from efb_pin.learning.dataset import Normalizer
    from efb_pin.state import arm_state

    rng = np.random.default_rng(0)

    class Side:
        def __init__(self, T):
            self.theta = rng.standard_normal((T, 7))
            self.omega = rng.standard_normal((T, 7))
            self.tau = rng.standard_normal((T, 7))

    class Rec:
        def __init__(self, T):
            self.follower = Side(T)

    rec, demos = Rec(40), [Rec(50), Rec(30)]
    n_state = arm_state(rec.follower).shape[1]
    norm = Normalizer(f_mean=rng.standard_normal(n_state), f_std=1 + rng.random(n_state),
                      l_mean=np.zeros(n_state), l_std=np.ones(n_state))
    got = novelty(rec, demos, norm, stride=10)
    z = (arm_state(rec.follower)[::10] - norm.f_mean) / norm.f_std
    ref = np.concatenate([(arm_state(d.follower)[::10] - norm.f_mean) / norm.f_std for d in demos])
    want = np.mean([min(np.linalg.norm(a - b) for b in ref) for a in z])
    assert got == pytest.approx(want, rel=1e-9)
    with pytest.raises(InvalidInput, match="stride=0"):  # a slice step of 0 is no stride
        novelty(rec, demos, norm, stride=0)


def test_teaching_sets_in_the_spec_and_the_plan():
    spec = StudySpec(parts=(Part("wide", networks=("mlp",), seeds=(0,), characters=("B",),
                                 train_sets=(("A",), ("A", "O", "L"))),
                            Part("plain", networks=("mlp",), seeds=(0,), characters=("B",))))
    plan = expand(spec)
    assert [t.taught for t in plan.trains] == [("A",), ("A", "O", "L")]
    assert [c.char for c in plan.collects] == ["A", "O", "L"]
    # the A-only training of 'wide' is the one 'plain' uses: trained once
    assert plan.parts["plain"][0].train == plan.trains[0]
    assert spec.parts[1].to_dict().get("train_sets", "absent") == "absent"
    assert StudySpec.from_dict({"part": [{"name": "w", "train_sets": [["A"], ["A", "O"]]}]}
                               ).parts[0].train_sets == (TeachingSet(("A",)), TeachingSet(("A", "O")))
    for bad, match in (([["A"], ["a"]], "train_sets\\[1\\]='a'"), ([["A"], ["A"]], "twice"),
                       ([], "non-empty"), ([["A", "A"]], "lists a value twice")):
        with pytest.raises(InvalidInput, match=match):
            Part("w", train_sets=bad)


def test_a_teaching_set_of_its_own_size_the_same_size_control():
    """21 demonstrations of 'A' (15 train, 6 validate) beside A+O+L (5 + 2 of each): its
    own collect task and validation count, a label that tells it from the 7-demonstration
    'A', and a spec file that reads back; the paper's sets keep their tasks and labels."""
    control = {"characters": ["A"], "n_demos": 21, "n_val": 6}
    spec = StudySpec.from_dict({"part": [{"name": "w", "networks": ["mlp"], "seeds": [0],
                                          "characters": ["B"],
                                          "train_sets": [["A"], ["A", "O", "L"], control]}]})
    plan = expand(spec)
    paper, wider, same = plan.trains
    assert [(d.char, d.n_demos) for d in same.data] == [("A", 21)] and same.n_val == 6
    assert same.n_val_total == wider.n_val_total == 6
    assert [(d.char, d.n_demos) for d in paper.data] == [("A", 7)] and paper.n_val == 2
    assert (paper.teaching_label, wider.teaching_label, same.teaching_label) == (
        "A", "A+O+L", "A (15 train, 6 val)")
    assert "on A (15 train, 6 val)" in same.label and " on " not in paper.label
    assert taught(same.describe()) == "A (15 train, 6 val)" and taught(paper.describe()) == "A"
    assert taught(wider.describe()) == "A+O+L"
    assert taught_characters("A (15 train, 6 val)") == ["A"]
    assert taught_characters("A+O+L") == ["A", "O", "L"]
    # the two A trainings are two cells (and two folders of committed layers)
    assert len({cell_name(t) for t in plan.trains}) == 3
    assert cell_name(same).startswith("mlp_theta+dtheta+tau_paper_s0_on_A-15-train-6-val_")
    again = StudySpec.from_dict(spec.to_dict())
    assert again == spec and spec.to_dict()["parts"][0]["train_sets"][2] == control
    for bad, match in (({"characters": ["A"], "n_demos": 5, "n_val": 5}, "n_val=5 must be smaller"),
                       ({"characters": ["A"], "n_demos": 101}, "n_demos"),
                       ({"chars": ["A"]}, "characters \\(required\\)"),
                       ({"characters": ["a"]}, "characters")):
        with pytest.raises(InvalidInput, match=match):
            StudySpec(parts=(Part("w", train_sets=[["A"], bad]),))


def test_a_multi_character_training_validates_on_every_character(tmp_path, monkeypatch):
    """Each character's last n_val demonstrations validate; the rest train."""
    monkeypatch.setenv("EFB_PIN_CACHE", str(tmp_path))
    from efb_pin.study import store as cache

    tasks = [CollectTask(c, 4, 0) for c in "AOL"]
    for t in tasks:  # stand-ins for the collected files
        _MEMO[str(cache.demonstrations_path(t.char, t.n_demos, t.seed))] = [
            f"{t.char}{i}" for i in range(4)]
    try:
        tr = TrainTask(tuple(tasks), "mlp", "theta", "paper", 0, 3, 1, n_val=1)
        assert tr.n_val_total == 3
        demos = tr.demos()
        assert demos == ["A0", "A1", "A2", "O0", "O1", "O2", "L0", "L1", "L2", "A3", "O3", "L3"]
        train, val = demos[: len(demos) - tr.n_val_total], demos[len(demos) - tr.n_val_total:]
        assert {d[0] for d in val} == set("AOL") and not set(train) & set(val)
        one = TrainTask(tasks[0], "mlp", "theta", "paper", 0, 3, 1, n_val=1)
        assert one.data == (tasks[0],) and one.demos() == ["A0", "A1", "A2", "A3"]
        assert "data" in one.describe() and "taught" not in one.describe()
        assert tr.describe()["taught"] == ["A", "O", "L"] and "on A+O+L" in tr.label
    finally:
        for t in tasks:
            _MEMO.pop(str(cache.demonstrations_path(t.char, t.n_demos, t.seed)), None)


def test_a_same_size_control_is_compared_with_both_other_sets():
    """Three teaching sets — A (5 + 2), A+O+L (5 + 2 of each) and the same-size control, 21
    demonstrations of A (15 + 6) — give the gains of A+O+L and of the control over A, and the
    control against A+O+L (variety at equal data, read with the sign turned), each equal to
    the made-up law's difference."""
    level = {"A": 0.0, "A+O+L": 0.1, "A (15 train, 6 val)": 0.04}

    def training(seed, label):
        t = _training(seed, ("A", "O", "L") if label == "A+O+L" else ("A",))
        if label.startswith("A ("):
            t["data"] = {"char": "A", "n_demos": 21, "seed": 0}
            t["n_val"] = 6
        return t

    docs = []
    for label, lift in level.items():
        for seed in (0, 1, 2):
            for c in CHARS:
                for run in (RUN_WO, RUN_W):
                    iou = [0.2 + 0.01 * CHARS.index(c) + lift + 0.05 * run["feedback"]
                           + 0.001 * seed + 0.002 * i for i in range(3)]
                    docs.append({"training": training(seed, label), "character": c,
                                 "recording": 100, "run": run,
                                 "trials": [{"seed": 1000 + i, "iou_2mm": round(v, 6),
                                             "iou_4mm": 0.5, "distance_mm": 1.0,
                                             "angular_mse": 1e-4, "diverged": None}
                                            for i, v in enumerate(iou)]})
    assert {taught(d["training"]) for d in docs} == set(level)
    tables = beyond.extra_tables("alphabet", docs, {})
    title, md, rows = tables[-1]
    head = rows[0]
    ctl = "A (15 train, 6 val)"
    want = {("A+O+L", ""): 0.1, (ctl, ""): 0.04, (ctl, "_over_A+O+L"): -0.06}
    for (b, over), gain in want.items():
        for fb in ("without", "with"):
            col = head.index(f"gain_{b}{over}_{fb}_mean")
            assert all(r[col] == pytest.approx(gain) for r in rows[1:]), (b, over, fb)
    header = md.splitlines()[0]
    assert f"| {ctl} − A+O+L w/o [95 % CI] |" in header
    assert "| gain of A+O+L w/o [95 % CI] |" in header and f"| gain of {ctl} w/ [95 % CI] |" in header
    # only the characters none of the sets was taught: A, O, L are left out
    assert [r[0] for r in rows[1:]] == [c for c in CHARS if c not in "AOL"]


def test_the_gain_sweep_averages_a_law_setting_over_its_seeds_and_recordings():
    # three P gains and one PI setting, two seeds x two recordings per cell: the PI point
    # must be the mean over all four documents' trials, one point, as the P curve's are
    def doc(seed, rec, run, iou):
        return {"training": _training(seed, ("A",)), "character": "A", "recording": rec,
                "run": run, "trials": [{"seed": 1, "iou_2mm": iou, "angular_mse": 1e-4,
                                        "diverged": None}]}
    pi = {**RUN_W, "law": "pi", "gain": 0.5, "ki": 5.0}
    docs, pi_ious = [], []
    for seed in (0, 1):
        for rec in (100, 101):
            docs.append(doc(seed, rec, RUN_WO, 0.2))
            for g in (1.0, 2.0):
                docs.append(doc(seed, rec, {**RUN_W, "gain": g}, 0.2 + 0.1 * g))
            pi_ious.append(0.3 + 0.01 * seed + 0.02 * (rec - 100))
            docs.append(doc(seed, rec, pi, pi_ious[-1]))
    fig, info = beyond._gain_sweep("laws", docs)
    pi_points = {k: v for k, v in info["points"].items() if "PI" in k and "iou_2mm" in k}
    assert pi_points == {"mlp 'A' iou_2mm PI ki=5 kp=0.5": pytest.approx(np.mean(pi_ious))}
    assert info["points"]["mlp 'A' iou_2mm g=2"] == pytest.approx(0.4)
    # one PI marker on the IoU axes, not one per document
    ax = fig.axes[0]
    assert sum(1 for line in ax.get_lines() if line.get_marker() == "s") == 1
