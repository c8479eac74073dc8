"""The store checks what it reads (issue 23, case 4): a changed, unreadable or swapped entry
is computed again with a warning, never used; a changed checkpoint sidecar does not load."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from synthetic import make_demo  # noqa: E402

from efb_pin.errors import CheckpointError, StoreEntryDamaged  # noqa: E402
from efb_pin.learning import Recipe, load_lower_layer, train_lower_layer  # noqa: E402


@pytest.fixture()
def store(tmp_path, monkeypatch):
    monkeypatch.setenv("EFB_PIN_CACHE", str(tmp_path / "store"))
    return tmp_path / "store"


def _scale_normaliser(sidecar: Path, factor: float) -> None:
    cfg = json.loads(sidecar.read_text())
    norm = cfg["normalizer"]
    key = next(k for k, v in norm.items() if isinstance(v, list))
    norm[key] = (np.asarray(norm[key]) * factor).tolist()
    sidecar.write_text(json.dumps(cfg))


def test_a_sidecar_changed_after_it_was_written_does_not_load(tmp_path):
    demos = [make_demo(i, T=300) for i in range(3)]
    train_lower_layer(demos[:2], demos[2:], "mlp", "theta", Recipe(epochs=2), threads=1,
                      progress=False, out_dir=tmp_path / "run")
    load_lower_layer(tmp_path / "run")  # intact: loads
    for name in ("best.json", "last.json"):  # both, so the runs still agree with each other
        _scale_normaliser(tmp_path / "run" / name, 3.0)
    with pytest.raises(CheckpointError, match="changed after it was written"):
        load_lower_layer(tmp_path / "run")


def test_a_damaged_training_in_the_store_is_trained_again(store):
    from efb_pin.study import store as cache

    demos = [make_demo(i, T=300) for i in range(3)]
    kw = dict(model="mlp", upper="theta", recipe=Recipe(epochs=2), threads=1, n_val=1,
              progress=False)
    first, run_dir = cache.lower_layer(demos, **kw)
    for name in ("best.json", "last.json"):
        _scale_normaliser(run_dir / name, 3.0)
    with pytest.warns(StoreEntryDamaged, match="fails its checks"):
        again, run_dir2 = cache.lower_layer(demos, **kw)
    assert run_dir2 == run_dir
    assert again.normalizer.to_dict() == first.normalizer.to_dict()
    load_lower_layer(run_dir)  # the store holds an intact training again


def test_a_changed_demonstration_file_is_collected_again(store):
    import h5py

    from efb_pin.study import store as cache

    demos = cache.demonstrations("1", n_demos=1, seed=0, progress=False)
    path = cache.demonstrations_path("1", 1, 0)
    assert path.with_name(path.name + ".sha256").is_file()
    with h5py.File(path, "r+") as f:  # what the issue did: theta += 0.3 in the store
        f["demos/000/follower/theta"][...] += 0.3
    with pytest.warns(StoreEntryDamaged, match="changed after it was written"):
        again = cache.demonstrations("1", n_demos=1, seed=0, progress=False)
    np.testing.assert_array_equal(again[0].follower.theta, demos[0].follower.theta)
    path.write_bytes(path.read_bytes()[:1000])  # truncated
    with pytest.warns(StoreEntryDamaged):
        third = cache.demonstrations("1", n_demos=1, seed=0, progress=False)
    np.testing.assert_array_equal(third[0].follower.theta, demos[0].follower.theta)


def test_an_evaluation_document_is_read_back_only_whole_and_under_its_own_key(tmp_path):
    from efb_pin.study.tasks import EVAL_VERSION, _stored_eval

    good = {"format": "efb_pin.study.eval", "version": EVAL_VERSION, "key": "aaaa", "trials": []}
    js = tmp_path / "aaaa.json"
    js.write_text(json.dumps(good))
    assert _stored_eval(js) == good
    js.write_text(json.dumps(good)[:20])  # truncated
    with pytest.warns(StoreEntryDamaged, match="unreadable"):
        assert _stored_eval(js) is None
    js.write_text(json.dumps(good | {"key": "bbbb"}))  # another evaluation copied over it
    with pytest.warns(StoreEntryDamaged, match="'bbbb'"):
        assert _stored_eval(js) is None
    js.write_text(json.dumps(good | {"version": "0"}))
    with pytest.warns(StoreEntryDamaged):
        assert _stored_eval(js) is None
