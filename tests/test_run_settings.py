"""The run settings, spelled once (efb_pin.run_settings): what they hold, how they are stored,
and that every committed result still loads and keys the same with them.

The committed results (docs/results/<study>/<part>.json) hold, for every evaluation, the
variant's dict that entered its store key (``run``) and the run settings it was made with
(``settings``); their spec.json holds the study as it was written. The tests below rebuild
the variants from the stored spec with today's classes and check that they give back those
dicts key for key, and that the store key computed from them (:func:`efb_pin.study.tasks.
eval_key`) is the documented SHA-256 of the stored dict.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import pytest

from efb_pin.errors import InvalidInput
from efb_pin.hierarchy.runtime import RUNTIME_VERSION
from efb_pin.run_settings import (
    COMMAND_MODES,
    LAWS,
    READINGS,
    TIMINGS,
    FeedbackLaw,
    RunSettings,
    UpperTiming,
)
from efb_pin.study.runner import expand
from efb_pin.study.spec import Part, RunVariant, StudySpec
from efb_pin.study.tasks import EVAL_VERSION, TRIAL_SEED, eval_key

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"

#: RunSettings().to_dict() as the committed results store it (docs/results/paper/
#: preliminary.json, an evaluation made after the law and the faults existed), in its order.
STORED_DEFAULTS = {
    "feedback": True, "feedback_mode": "previous", "feedback_gain": 1.0, "feedback_law": "p",
    "feedback_ki": 0.0, "feedback_kd": 0.0, "horizon": None, "refresh": None,
    "command": "interpolate", "angle_noise": 0.0002, "init_noise": 0.002, "push_force": 0.0,
    "push_time": None, "push_duration": 0.1, "push_angle": 0.0, "board_offset": 0.0,
    "torque_scale": 1.0,
}


def committed_evaluations() -> list[tuple[Path, dict, dict]]:
    """(part file, its study's spec.json, evaluation) for every committed evaluation."""
    out = []
    for spec_file in sorted(RESULTS.glob("*/spec.json")):
        spec = json.loads(spec_file.read_text())
        for part_file in sorted(spec_file.parent.glob("*.json")):
            doc = json.loads(part_file.read_text())
            if doc.get("format") == "efb_pin.study.part":
                out.extend((part_file, spec, ev) for ev in doc["evaluations"])
    return out


EVALUATIONS = committed_evaluations()


# ----------------------------------------------------------------------------- RunSettings


def test_the_stored_dict_of_the_defaults_is_the_committed_one():
    d = RunSettings().to_dict()
    assert d == STORED_DEFAULTS
    assert list(d) == list(STORED_DEFAULTS)  # the order of the files too
    assert RunSettings.from_dict(d) == RunSettings()


def test_reading_and_law_are_stored_flat_and_read_back():
    s = RunSettings(reading="two_pass", law=FeedbackLaw("pid", kp=0.5, ki=2.0, kd=0.01),
                    horizon=5, refresh=1, push_force=2.0)
    d = s.to_dict()
    assert (d["feedback_mode"], d["feedback_gain"], d["feedback_law"], d["feedback_ki"],
            d["feedback_kd"]) == ("two_pass", 0.5, "pid", 2.0, 0.01)
    assert "reading" not in d and "law" not in d
    assert RunSettings.from_dict(d) == s
    # a law's windup, cut-off or period is stored only where it is not the default
    w = RunSettings(law=FeedbackLaw("pi", kp=1.0, ki=2.0, windup=0.5))
    assert w.to_dict()["feedback_windup"] == 0.5 and "feedback_ts" not in w.to_dict()
    assert RunSettings.from_dict(w.to_dict()) == w


def test_an_older_stored_dict_loads_with_the_later_fields_at_their_defaults():
    old = {"feedback": True, "feedback_mode": "literal", "feedback_gain": 0.5, "horizon": None,
           "refresh": None, "command": "interpolate", "angle_noise": 0.0002, "init_noise": 0.002}
    s = RunSettings.from_dict(old)
    assert s == RunSettings(reading="literal", law=FeedbackLaw(kp=0.5))
    with pytest.raises(InvalidInput, match=r"unknown RunSettings keys \['feedback_gian'\]"):
        RunSettings.from_dict({"feedback_gian": 1.0})


def test_without_feedback_the_reading_and_law_take_their_defaults():
    a = RunSettings(feedback=False, reading="two_pass", law=FeedbackLaw("pi", kp=3.0, ki=1.0))
    b = RunSettings(feedback=False)
    assert a == b and hash(a) == hash(b) and a.to_dict() == b.to_dict()
    assert (a.reading, a.law) == ("previous", FeedbackLaw())
    assert not a.active and RunSettings().active
    assert not RunSettings(law=FeedbackLaw(kp=0.0)).active
    # with feedback they are kept
    assert RunSettings(reading="two_pass").reading == "two_pass"


@pytest.mark.parametrize("kw, match", [
    ({"reading": "next"}, r"RunSettings.reading='next' is not valid; choose one of "
                          r"\['previous', 'literal', 'two_pass'\]"),
    ({"law": "pi"}, r"RunSettings.law='pi' must be a FeedbackLaw"),
    ({"feedback": "no"}, r"RunSettings.feedback='no' must be True or False"),
    ({"command": "jump"}, r"command='jump' is not valid; choose one of \['interpolate', 'hold'\]"),
])
def test_bad_settings_name_the_value_and_the_choices(kw, match):
    with pytest.raises(InvalidInput, match=match):
        RunSettings(**kw)


def test_the_choices_are_the_ones_the_command_line_offers():
    from efb_pin.cli import build_parser

    run = build_parser()._subparsers._group_actions[0].choices["run"]
    acts = {a.dest: a for a in run._actions}
    assert acts["feedback_mode"].choices == list(READINGS)
    assert acts["feedback_law"].choices == list(LAWS)
    assert acts["timing"].choices == list(TIMINGS)
    d, law = RunSettings(), FeedbackLaw()
    assert (acts["feedback_mode"].default, acts["feedback_gain"].default,
            acts["feedback_law"].default, acts["ki"].default, acts["kd"].default) == (
        d.reading, law.kp, law.law, law.ki, law.kd)
    assert set(COMMAND_MODES) == {"interpolate", "hold"}
    assert TIMINGS["paper"] == UpperTiming() == UpperTiming(10, 10)


def test_kp_is_one_line_naming_its_replacement(tmp_path, monkeypatch, capsys):
    from efb_pin.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["run", "--checkpoint", "ck", "--char", "1", "--kp", "0.5", "--out", "r"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("efb-pin: error: --kp is gone: the proportional gain is --feedback-gain "
                   "(--feedback-gain 0.5)")


# ----------------------------------------------------------------------------- RunVariant


def test_two_variants_without_feedback_that_differ_only_in_gain_are_one():
    off1 = RunVariant(feedback=False)
    off2 = RunVariant(feedback=False, law=FeedbackLaw(kp=2.0))
    assert off1 == off2 and off1.to_dict() == off2.to_dict()
    part = Part("p", networks=("mlp",), seeds=(0,), characters=("A",),
                runs=(off1, RunVariant(), off2))
    assert part.runs == (off1, RunVariant())
    spec = StudySpec(name="s", recordings=1, parts=(part,))
    plan = expand(spec)
    assert len(plan.evals) == 2  # evaluated once without feedback, once with
    # ... and from a TOML table the same
    tables = [{"feedback": False, "gain": 1.0}, {"feedback": False, "gain": 0.25}]
    assert len({RunVariant.from_dict(t) for t in tables}) == 1


def test_a_variant_is_its_run_settings():
    v = RunVariant(reading="literal", law=FeedbackLaw("pi", kp=0.5, ki=5.0), timing="sliding",
                   noise_scale=2.0, push_force=5.0, torque_scale=0.8)
    s = v.settings()
    assert s == RunSettings(reading="literal", law=FeedbackLaw("pi", kp=0.5, ki=5.0),
                            horizon=10, refresh=1, angle_noise=2 * RunSettings().angle_noise,
                            push_force=5.0, torque_scale=0.8)
    assert v.to_dict() == {"feedback": True, "reading": "literal", "gain": 0.5,
                           "timing": "sliding", "law": "pi", "ki": 5.0, "kd": 0.0,
                           "noise_scale": 2.0, "push_force": 5.0, "torque_scale": 0.8}
    assert RunVariant.from_dict(v.to_dict()) == v
    assert v.label == "w/ literal g=0.5 PI ki=5 push 5 N/100 ms noise ×2 torque ×0.8 [sliding]"
    # the variant's defaults are the run settings' defaults
    for name in ("feedback", "reading", "law", "push_force", "push_duration", "board_offset",
                 "torque_scale"):
        assert getattr(RunVariant(), name) == getattr(RunSettings(), name), name
    assert [f.name for f in dataclasses.fields(RunVariant) if f.name in
            {f.name for f in dataclasses.fields(RunSettings)}] == [
        "feedback", "reading", "law", "push_force", "push_duration", "board_offset",
        "torque_scale"]


@pytest.mark.parametrize("table, match", [
    ({"reading": "later"}, "run.reading='later'"),
    ({"gain": "big"}, "run.gain must be a finite number, got 'big'"),
    ({"law": "pi", "kd": 1.0}, "law 'pi' takes no kd"),
    ({"gian": 1.0}, "must be a table with keys among"),
])
def test_bad_variant_tables_name_the_bad_value(table, match):
    with pytest.raises(InvalidInput, match=match):
        RunVariant.from_dict(table)


# ----------------------------------------------------------------------------- committed results


def test_there_are_committed_results_to_check():
    studies = {p.parent.name for p, _, _ in EVALUATIONS}
    assert {"paper", "faults", "feedback-laws", "alphabet"} <= studies
    assert len(EVALUATIONS) > 1000


@pytest.mark.parametrize("spec_file", sorted(RESULTS.glob("*/spec.json")),
                         ids=lambda p: p.parent.name)
def test_every_committed_spec_loads_and_writes_back_the_same(spec_file):
    stored = json.loads(spec_file.read_text())
    spec = StudySpec.from_dict(stored)
    assert spec.to_dict() == stored


def test_every_committed_evaluation_keys_the_same():
    """Each evaluation's variant, rebuilt from its study's stored spec with today's classes,
    gives the stored ``run`` dict; the key computed from it is the documented hash of that
    dict; and its run settings give back the stored ``settings``."""
    specs = {}
    for part_file, spec_dict, ev in EVALUATIONS:
        study = part_file.parent.name
        if study not in specs:
            spec = StudySpec.from_dict(spec_dict)
            specs[study] = {p.name: {json.dumps(r.to_dict(), sort_keys=True): r for r in p.runs}
                            for p in spec.parts}
        variants = {k: v for runs in specs[study].values() for k, v in runs.items()}
        stored_run = ev["run"]
        variant = variants[json.dumps(stored_run, sort_keys=True)]  # the spec has it ...
        assert variant.to_dict() == stored_run  # ... and writes it as stored, key for key
        assert RunVariant.from_dict(stored_run) == variant
        # the store key: the hash the tasks document, over the stored dict itself
        train_key, rec_hash, trials = ev["training"]["key"], "0123456789abcdef", len(ev["trials"])
        want = hashlib.sha256(json.dumps(
            ["eval", EVAL_VERSION, train_key, rec_hash, stored_run, trials, TRIAL_SEED,
             RUNTIME_VERSION],
            sort_keys=True).encode()).hexdigest()[:16]
        assert eval_key(train_key, rec_hash, variant, trials) == want
        # the run settings: the stored dict (older evaluations stored fewer fields: those
        # they have are equal, the others are at their defaults)
        settings = variant.settings().to_dict()
        stored = ev["settings"]
        assert {k: settings[k] for k in stored} == stored, (part_file, stored_run)
        assert all(settings[k] == STORED_DEFAULTS[k] for k in settings.keys() - stored.keys())
        assert RunSettings.from_dict(stored) == variant.settings()
