"""efb_pin.study's own public API: each name it lists is the one of the module that is its
home, an unknown name is an AttributeError, and reading the store loads neither torch nor
matplotlib (the spec, runner and report names load on first use)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import efb_pin.study as study

ROOT = Path(__file__).resolve().parents[1]


def test_every_listed_name_is_its_homes():
    from efb_pin.study import report, runner, spec, store

    homes = {
        store: ("UPPER_INDEX", "cache_dir", "demonstrations", "lower_layer", "training_key",
                "upper_recording"),
        spec: ("PRESETS", "Part", "RunVariant", "StudySpec", "load_spec"),
        runner: ("Plan", "dry_run", "expand", "run"),
        report: ("tables_from_results", "write_study_outputs"),
    }
    listed = sorted(n for names in homes.values() for n in names)
    assert sorted(study.__all__) == listed
    for module, names in homes.items():
        for name in names:
            assert getattr(study, name) is getattr(module, name), name


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no_such_name"):
        study.no_such_name  # noqa: B018
    assert not hasattr(study, "run_study")  # the demo's study is efb_pin.demo_study's


def test_reading_the_store_loads_no_torch_or_matplotlib():
    code = ("import sys, efb_pin.study; efb_pin.study.cache_dir; "
            "print('torch' in sys.modules, 'matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True, timeout=120).stdout
    assert out.split() == ["False", "False"]
