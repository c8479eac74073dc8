"""Golden values: the numbers the stored studies were made with.

The content-addressed store keys trained lower layers by ``TRAINING_VERSION`` and evaluations
by ``RUNTIME_VERSION`` (not by source-file hashes, so that moving code does not orphan hours
of training). These tests are what makes that safe: they pin

* a bilateral demonstration (the plant, the controllers, the simulated person),
* a short training of each network (the recipe, the models, the loop),
* a short autonomous run with error feedback (the plant, the hybrid control, the runtime),

to the values in ``tests/golden.json``. A change that alters any of them fails here; if the
change is meant, bump the version it belongs to and regenerate the file with
``python tests/test_golden.py --write``. Comparisons allow a relative 1e-7 (float64
simulations) or 1e-5 (float32 training), enough for another CPU's rounding, far too little
for any change of behaviour.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

GOLDEN = Path(__file__).with_name("golden.json")


def _sample(a: np.ndarray, n: int = 12) -> list:
    a = np.asarray(a, dtype=np.float64).reshape(-1)
    idx = np.linspace(0, len(a) - 1, n).astype(int)
    return a[idx].tolist()


def _fingerprint(arrays: dict) -> dict:
    return {k: {"shape": list(np.shape(v)), "sum": float(np.sum(np.asarray(v, dtype=np.float64))),
                "abs_sum": float(np.sum(np.abs(np.asarray(v, dtype=np.float64)))),
                "sample": _sample(v)} for k, v in arrays.items()}


def demonstration_fingerprint() -> dict:
    from efb_pin.collect import record_demonstration

    d = record_demonstration("L", seed=3, index=1)
    arrays = {f"{arm}/{n}": getattr(getattr(d, arm), n) for arm in ("leader", "follower")
              for n in ("theta", "omega", "tau", "tau_ref")}
    arrays.update(board_force=d.board_force, pen_xy=d.pen_xy, ink=d.ink.astype(float))
    return _fingerprint(arrays)


def training_fingerprint(kind: str) -> dict:
    sys.path.insert(0, str(Path(__file__).parent))
    from synthetic import make_demo

    from efb_pin.learning import Recipe, train_lower_layer

    demos = [make_demo(i, T=300) for i in range(4)]
    res = train_lower_layer(demos[:3], demos[3:], kind, "theta,dtheta,tau", Recipe(epochs=3),
                            seed=5, progress=False, threads=1)
    return _fingerprint({k: v.detach().numpy() for k, v in res.model.state_dict().items()}) | {
        "history": {"val_loss": res.history["val_loss"]}}


def run_fingerprint() -> dict:
    import dataclasses

    from efb_pin.collect import record_demonstration
    from efb_pin.hierarchy.runtime import RunSettings, run_autonomous
    from efb_pin.learning import LowerLayer, Recipe, fit_normalizer, make_model
    from efb_pin.recording import ArmRecord

    demo = record_demonstration("A", seed=0, index=0)
    T = 500

    def arm(a):
        return ArmRecord(a.theta[:T], a.omega[:T], a.tau[:T], a.tau_ref[:T])

    upper = dataclasses.replace(demo, leader=arm(demo.leader), follower=arm(demo.follower),
                                board_force=demo.board_force[:T], pen_tip=demo.pen_tip[:T],
                                pen_xy=demo.pen_xy[:T], ink=demo.ink[:T])
    torch.manual_seed(0)
    lower = LowerLayer(make_model("mlp", 36), fit_normalizer([demo]), "theta,dtheta,tau",
                       {"recipe": Recipe().to_dict()})
    out = {}
    for mode in ("previous", "two_pass"):
        run = run_autonomous(lower, upper, RunSettings(feedback_mode=mode), seed=7)
        out[mode] = _fingerprint({"theta": run.theta, "tau": run.tau, "command": run.command,
                                  "f_in": run.calls["f_in"]})
    return out


def _compare(got, want, rtol: float, path: str = "") -> None:
    if isinstance(want, dict):
        assert set(got) == set(want), f"{path}: keys {sorted(got)} != {sorted(want)}"
        for k in want:
            _compare(got[k], want[k], rtol, f"{path}/{k}")
    elif isinstance(want, list) and want and isinstance(want[0], (int, float)):
        np.testing.assert_allclose(got, want, rtol=rtol, atol=rtol * 1e-3, err_msg=path)
    else:
        assert got == want, f"{path}: {got!r} != {want!r}"


@pytest.fixture(scope="module")
def golden() -> dict:
    return json.loads(GOLDEN.read_text())


def test_demonstration_is_unchanged(golden):
    _compare(demonstration_fingerprint(), golden["demonstration"], 1e-7, "demonstration")


@pytest.mark.parametrize("kind", ["mlp", "lstm"])
def test_training_is_unchanged(golden, kind):
    from efb_pin.learning.train import TRAINING_VERSION

    assert golden["training_version"] == TRAINING_VERSION
    _compare(training_fingerprint(kind), golden[f"training_{kind}"], 1e-5, kind)


def test_autonomous_run_is_unchanged(golden):
    from efb_pin.hierarchy.runtime import RUNTIME_VERSION

    assert golden["runtime_version"] == RUNTIME_VERSION
    _compare(run_fingerprint(), golden["run"], 1e-7, "run")


if __name__ == "__main__" and "--write" in sys.argv:
    from efb_pin.hierarchy.runtime import RUNTIME_VERSION
    from efb_pin.learning.train import TRAINING_VERSION

    doc = {"training_version": TRAINING_VERSION, "runtime_version": RUNTIME_VERSION,
           "demonstration": demonstration_fingerprint(), "training_mlp": training_fingerprint("mlp"),
           "training_lstm": training_fingerprint("lstm"), "run": run_fingerprint()}
    GOLDEN.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {GOLDEN}")
