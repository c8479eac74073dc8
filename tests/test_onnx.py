"""The lower layer as one ONNX file (efb_pin.learning.onnx) and the onnxruntime backend.

The file is checked the way a controller would meet it: in a separate Python that imports
onnx and onnxruntime and nothing of efb_pin or torch, which must find in the file alone the
channels (names, units, the URDF's joint names), the upper layer's content and timing, the
periods, the feedback and the training's hashes, and whose call must give what the torch
lower layer gives. The expected values here are written out independently (the URDF joint
names as the official CRANE-X7 description spells them, the paper's periods) or recomputed
(the SHA-256 of the weights file).

The whole-trial comparison (-m integration) runs one autonomous trial under torch and under
onnxruntime. Tolerance: one network call differs by float32 rounding only (the normaliser is
float64 in both, bit for bit; measured ≤ 2e-6 in z-units for the MLP's Gemm against torch's
matrix-vector products, ≤ 3e-7 for the LSTM). The follower reads its angles through a 4096-count
encoder (2π/4096 = 1.53 mrad a count), so a rounding difference can, at some tick, put one
reading on the other side of a count boundary; from there the two runs are two runs of a stable
closed loop one count apart. Measured with these barely trained networks (the arm does not
write): the first differing reading after 750-1100 ticks, never more than one count apart over
a whole 12 s trial, metrics within 1e-4 relative. Allowed: two counts on every angle and 1e-3
relative on every metric; the paper's signed angle sum, a sum over time with no scale of its
own, may move by at most the two runs' summed angle differences. A real disagreement (a wrong
normaliser, a dropped LSTM state) gives 0.1 rad and more. A network that writes amplifies the
count further (docs/real_rig.md: up to 7 counts, IoU within the trial-to-trial spread): there
the two backends are statistical, not bitwise, twins.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch

from efb_pin.cli import main
from efb_pin.errors import CheckpointError
from efb_pin.learning import Recipe, load_lower_layer, train_lower_layer
from efb_pin.learning.onnx import ONNX_OPSET, OnnxLowerLayer, export_onnx
from efb_pin.run_settings import RunSettings
from synthetic import make_demo

URDF_JOINTS = {  # the official crane_x7_description's names, J1..J7
    "J1": "crane_x7_shoulder_fixed_part_pan_joint",
    "J2": "crane_x7_shoulder_revolute_part_tilt_joint",
    "J3": "crane_x7_upper_arm_revolute_part_twist_joint",
    "J4": "crane_x7_upper_arm_revolute_part_rotate_joint",
    "J5": "crane_x7_lower_arm_fixed_part_joint",
    "J6": "crane_x7_lower_arm_revolute_part_joint",
    "J7": "crane_x7_wrist_joint",
}
USED = ["J1", "J2", "J4", "J5", "J6", "J7"]  # J3 is locked
USED_COLUMNS = [0, 1, 3, 4, 5, 6]
COUNT = 2 * np.pi / 4096  # one encoder count [rad]

# What a controller does with the file, with onnx + onnxruntime only.
CONTROLLER = textwrap.dedent(r"""
    import json, sys
    import numpy as np, onnx, onnxruntime as ort
    path = sys.argv[1]
    model = onnx.load(path)
    props = {p.key: p.value for p in model.metadata_props}
    meta = json.loads(props["efb_pin.controller"])
    init_bytes = sum(t.ByteSize() for t in model.graph.initializer)
    external = [t.name for t in model.graph.initializer
                if t.data_location == onnx.TensorProto.EXTERNAL]
    opts = ort.SessionOptions(); opts.intra_op_num_threads = 1
    s = ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])
    x = np.array(json.loads(sys.argv[2]))
    n_up = meta["inputs"][1]["shape"][1]
    feeds = {"f_k": x, "f_upper": x[:, :n_up]}
    if meta["recurrent_state"]:
        st = meta["recurrent_state"]
        shape = [len(x) if d == "B" else d for d in st["shape"]]
        feeds["h_in"] = np.zeros(shape, np.float32); feeds["c_in"] = np.zeros(shape, np.float32)
    outs = []
    for step in range(3):  # three network steps, the state fed back
        out = dict(zip([o.name for o in s.get_outputs()], s.run(None, feeds)))
        outs.append([out["f_hat"].tolist(), out["l_hat"].tolist()])
        if meta["recurrent_state"]:
            feeds["h_in"], feeds["c_in"] = out["h_out"], out["c_out"]
    print(json.dumps({
        "meta": meta, "opset": {o.domain: o.version for o in model.opset_import},
        "inputs": [(i.name, i.shape, i.type) for i in s.get_inputs()],
        "outputs": [(o.name, o.shape, o.type) for o in s.get_outputs()],
        "external": external, "init_bytes": init_bytes, "outs": outs,
        "loaded": sorted(m for m in sys.modules if m.split(".")[0] in ("efb_pin", "torch")),
    }))
""")


def train(tmp_path_factory, kind: str):
    demos = [make_demo(i) for i in range(7)]
    out = tmp_path_factory.mktemp(f"onnx_{kind}") / "run"
    torch.manual_seed(0)
    train_lower_layer(demos[:5], demos[5:], kind, "theta,dtheta,tau", recipe=Recipe(epochs=2),
                      out_dir=out, progress=False)
    return out


@pytest.fixture(scope="module")
def mlp_run(tmp_path_factory):
    return train(tmp_path_factory, "mlp")


@pytest.fixture(scope="module")
def lstm_run(tmp_path_factory):
    return train(tmp_path_factory, "lstm")


@pytest.fixture(scope="module")
def demo_a():
    """A real bilateral demonstration of 'A' (12 s, with ink: the metrics need a drawing)."""
    from efb_pin.collect import record_demonstration

    return record_demonstration("A", 0, 0)


def controller_view(path, x: np.ndarray) -> dict:
    res = subprocess.run([sys.executable, "-c", CONTROLLER, str(path), json.dumps(x.tolist())],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


def torch_steps(lower, x: np.ndarray, n: int = 3) -> list:
    """n calls of the torch lower layer on every row (each row its own fresh state)."""
    out = []
    states = None
    for _ in range(n):
        f_hat, l_hat, states = lower.step_batch(x, x[:, : lower.n_upper], states)
        out.append((f_hat, l_hat))
    return out


def check_file(run, kind: str, tmp_path):
    out = tmp_path / f"{kind}.onnx"
    settings = RunSettings(reading="two_pass")
    export_onnx(run, out, settings)
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{kind}.onnx"]  # no .onnx.data
    again = export_onnx(run, tmp_path / "again" / f"{kind}.onnx", settings)
    assert again.read_bytes() == out.read_bytes()  # one lower layer, one file, byte for byte
    lower = load_lower_layer(run)
    rng = np.random.default_rng(1)
    x = lower.normalizer.f_mean + rng.normal(size=(3, 18)) * lower.normalizer.f_std
    view = controller_view(out, x)
    assert view["loaded"] == []  # neither efb_pin nor torch: the file alone
    assert view["external"] == [] and view["init_bytes"] > 0  # the weights are inside
    assert view["opset"].get("", view["opset"].get("ai.onnx")) == ONNX_OPSET == 18
    meta = view["meta"]
    names_in = [i[0] for i in view["inputs"]]
    names_out = [o[0] for o in view["outputs"]]
    if kind == "mlp":
        assert names_in == ["f_k", "f_upper"] and names_out == ["f_hat", "l_hat"]
        assert meta["recurrent_state"] is None
    else:
        assert names_in == ["f_k", "f_upper", "h_in", "c_in"]
        assert names_out == ["f_hat", "l_hat", "h_out", "c_out"]
        assert meta["recurrent_state"]["initial"] == "zeros"
        assert meta["recurrent_state"]["shape"] == [3, "B", 200]
    assert view["inputs"][0][1] == ["B", 18] and view["inputs"][0][2] == "tensor(double)"
    # channels: θ, θ̇, τ of the six used joints, with units and the URDF's joint names
    chans = meta["inputs"][0]["channels"]
    expected = [(f"{q}_{j}", unit, URDF_JOINTS[j]) for q, unit in
                (("theta", "rad"), ("omega", "rad/s"), ("tau", "N*m")) for j in USED]
    assert [(c["name"], c["unit"], c["urdf_joint"]) for c in chans] == expected
    assert [c["name"] for c in meta["outputs"][1]["channels"]] == [e[0] for e in expected]
    assert meta["upper"]["content"] == "theta,dtheta,tau" and len(meta["inputs"][1]["channels"]) == 18
    assert (meta["upper"]["horizon"], meta["upper"]["refresh"]) == (10, 10)  # the paper's H, R
    t = meta["timing"]
    assert (t["control_period_s"], t["network_period_s"], t["stride"]) == (0.002, 0.02, 10)
    fb = meta["feedback"]
    assert (fb["reading"], fb["law"], fb["kp"], fb["enabled"]) == ("two_pass", "p", 1.0, True)
    side = json.loads((run / "best.json").read_text())
    assert meta["training"]["run_id"] == side["run_id"]
    assert meta["training"]["data_hash"] == side["data_hash"]
    digest = hashlib.sha256((run / "best.safetensors").read_bytes()).hexdigest()
    assert meta["training"]["weights_sha256"] == digest
    assert meta["normalizer"]["folded_into_graph"] is True
    # the controller's three calls give the torch lower layer's, in physical units
    want = torch_steps(lower, x)
    for (f_o, l_o), (f_t, l_t) in zip(view["outs"], want):
        np.testing.assert_allclose(np.array(f_o), f_t, rtol=0, atol=1e-5 * lower.normalizer.f_std.max())
        np.testing.assert_allclose(np.array(l_o), l_t, rtol=0, atol=1e-5 * lower.normalizer.l_std.max())
    # the run-time wrapper's other calls: a sequence from a fresh state, a batch in one call
    ort_lower = OnnxLowerLayer(out)
    tol = dict(rtol=0, atol=1e-5 * max(lower.normalizer.f_std.max(), lower.normalizer.l_std.max()))
    for got, want in zip(ort_lower.predict(x, x), lower.predict(x, x)):
        np.testing.assert_allclose(got, want, **tol)
    states_o = states_t = None
    for _ in range(2):
        *got, states_o = ort_lower.step_batch(x, x, states_o, exact=False)
        *want, states_t = lower.step_batch(x, x, states_t, exact=False)
        for g, w in zip(got, want):
            np.testing.assert_allclose(g, w, **tol)
    return out, lower


@pytest.mark.integration
def test_an_mlp_file_alone_tells_a_controller_everything(mlp_run, tmp_path):
    check_file(mlp_run, "mlp", tmp_path)


@pytest.mark.integration
def test_an_lstm_file_alone_tells_a_controller_everything(lstm_run, tmp_path):
    check_file(lstm_run, "lstm", tmp_path)


@pytest.fixture(scope="module")
def untrained_pair(tmp_path_factory):
    """An untrained MLP saved as a checkpoint pair (no training: the default suite's speed)."""
    from efb_pin.learning import fit_normalizer, make_model, save_checkpoint
    from efb_pin.learning.checkpoint import CHECKPOINT_FORMAT, CHECKPOINT_VERSION

    torch.manual_seed(0)
    norm = fit_normalizer([make_demo(0)])
    side = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "model": "mlp",
            "d_in": 24, "d_out": 36, "hidden": 200, "upper": "theta", "epoch": 0,
            "normalizer": norm.to_dict(), "recipe": Recipe(horizon=5).to_dict(),
            "data_hash": "d" * 16}
    path = tmp_path_factory.mktemp("pair") / "m.safetensors"
    save_checkpoint(path, make_model("mlp", 24), side)
    return path


def test_the_controller_metadata_names_every_channel_and_setting(untrained_pair):
    from efb_pin.learning.onnx import controller_metadata
    from efb_pin.run_settings import FeedbackLaw

    lower = load_lower_layer(untrained_pair)
    meta = controller_metadata(lower, RunSettings(law=FeedbackLaw("pi", kp=0.5, ki=5.0)))
    json.dumps(meta, allow_nan=False)  # strict JSON: what goes into the file
    chans = meta["inputs"][0]["channels"]
    expected = [(f"{q}_{j}", unit, URDF_JOINTS[j]) for q, unit in
                (("theta", "rad"), ("omega", "rad/s"), ("tau", "N*m")) for j in USED]
    assert [(c["name"], c["unit"], c["urdf_joint"]) for c in chans] == expected
    # upper content theta: the six angles only; the training's timing H = 5, R = 10
    assert [c["name"] for c in meta["inputs"][1]["channels"]] == [f"theta_{j}" for j in USED]
    assert meta["inputs"][1]["shape"] == ["B", 6]
    assert (meta["upper"]["horizon"], meta["upper"]["refresh"]) == (5, 10)
    assert (meta["feedback"]["law"], meta["feedback"]["kp"], meta["feedback"]["ki"]) == ("pi", 0.5, 5.0)
    # the PI law's clamp needs the training stds of the upper channels
    np.testing.assert_array_equal(meta["feedback"]["scale"], lower.normalizer.f_std[:6])
    side = json.loads(untrained_pair.with_suffix(".json").read_text())
    assert meta["training"]["run_id"] == side["run_id"]
    assert meta["training"]["weights_sha256"] == hashlib.sha256(
        untrained_pair.read_bytes()).hexdigest()
    assert meta["recurrent_state"] is None and meta["model"]["kind"] == "mlp"


def test_export_refuses_to_overwrite_and_bad_combinations(untrained_pair, tmp_path, capsys):
    mlp_run = untrained_pair
    out = tmp_path / "x.onnx"
    out.write_bytes(b"mine")
    assert main(["export", "--checkpoint", str(mlp_run), "--format", "onnx", "--out", str(out)]) == 2
    assert out.read_bytes() == b"mine"  # nothing a user saved is overwritten
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "overwrite" in err
    assert main(["export", "--checkpoint", str(mlp_run), "--format", "lerobot", "--out",
                 str(tmp_path / "d")]) == 2
    assert "exports as onnx" in capsys.readouterr().err
    assert main(["export", "--format", "onnx", "--out", str(tmp_path / "y.onnx")]) == 2
    assert "exactly one of" in capsys.readouterr().err
    assert main(["export", "--checkpoint", str(mlp_run), "--format", "onnx", "--out",
                 str(tmp_path / "y.txt")]) == 2
    assert "must end in .onnx" in capsys.readouterr().err
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(CheckpointError, match="not an efb_pin ONNX lower layer"):
        OnnxLowerLayer(bad)


def trial_both_ways(run, recording, tmp_path, kind: str):
    from efb_pin.evaluation.trials import trial_metrics
    from efb_pin.hierarchy.runtime import run_autonomous

    torch.set_num_threads(1)
    lower = load_lower_layer(run)
    path = export_onnx(run, tmp_path / f"{kind}.onnx")
    ort_lower = OnnxLowerLayer(path)
    a = run_autonomous(lower, recording, RunSettings(), seed=3)
    b = run_autonomous(ort_lower, recording, RunSettings(), seed=3)
    assert a.theta.shape == b.theta.shape
    np.testing.assert_allclose(b.theta, a.theta, rtol=0, atol=2 * COUNT + 1e-12)
    np.testing.assert_allclose(b.pen_xy, a.pen_xy, rtol=0, atol=1e-3)  # [m]: 1 mm
    ma, mb = trial_metrics(a, recording, lower), trial_metrics(b, recording, ort_lower)
    assert ma.keys() == mb.keys()
    compared = 0
    for key, va in ma.items():
        if isinstance(va, dict) or isinstance(va, str):  # e.g. the divergence's description
            assert mb[key] == va, key
            continue
        va, vb = np.asarray(va, dtype=float), np.asarray(mb[key], dtype=float)
        if key == "angular_signed_sum":  # a sum over time of signed errors: no relative scale,
            # but it cannot move by more than the two runs' summed angle differences
            bound = np.abs(a.theta - b.theta)[:, USED_COLUMNS].sum(axis=0)
            assert np.all(np.abs(vb - va) <= bound + 1e-9), key
        else:
            np.testing.assert_allclose(vb, va, rtol=1e-3, atol=1e-9, equal_nan=True, err_msg=key)
        compared += 1
    assert compared >= 5 and np.isfinite(ma["angular_mse"])
    return a, b


@pytest.mark.integration
@pytest.mark.parametrize("kind", ["mlp", "lstm"])
def test_a_whole_trial_under_onnxruntime_agrees_with_torch(kind, mlp_run, lstm_run, demo_a,
                                                           tmp_path):
    trial_both_ways(mlp_run if kind == "mlp" else lstm_run, demo_a, tmp_path, kind)


@pytest.mark.integration
def test_run_backend_onnxruntime_on_the_command_line(mlp_run, demo_a, tmp_path, capsys):
    from efb_pin.recording import save_demonstrations

    upper = tmp_path / "upper.h5"
    save_demonstrations(upper, [demo_a])
    out = tmp_path / "m.onnx"
    assert main(["export", "--checkpoint", str(mlp_run), "--format", "onnx", "--out", str(out)]) == 0
    res = {}
    for name, args in (("torch", ["--checkpoint", str(mlp_run)]),
                       ("file", ["--checkpoint", str(out), "--backend", "onnxruntime"]),
                       ("memory", ["--checkpoint", str(mlp_run), "--backend", "onnxruntime"])):
        assert main(["run", *args, "--char", "A", "--trials", "2", "--upper-data", str(upper),
                     "--out", str(tmp_path / name)]) == 0
        res[name] = json.loads((tmp_path / name / "metrics.json").read_text())
    capsys.readouterr()
    assert res["file"]["info"]["backend"] == "onnxruntime" and "backend" not in res["torch"]["info"]
    for name in ("file", "memory"):
        for key, stat in res["torch"]["summary"].items():
            if isinstance(stat, dict) and isinstance(stat.get("mean"), float):
                assert res[name]["summary"][key]["mean"] == pytest.approx(stat["mean"], rel=1e-3,
                                                                          abs=1e-9), key
    # an ONNX file under torch is a one-line error
    assert main(["run", "--checkpoint", str(out), "--char", "A", "--upper-data", str(upper),
                 "--out", str(tmp_path / "no")]) == 2
    assert "--backend onnxruntime" in capsys.readouterr().err


@pytest.mark.slow
def test_a_network_that_writes_is_a_statistical_twin_under_onnxruntime(tmp_path, monkeypatch):
    """An MLP trained 150 epochs on seven 'A' demonstrations writes 'A'; six trials of it
    under onnxruntime and six under torch (the same trial seeds) have mean IoU and angular
    error within one trial-to-trial standard deviation of each other. Measured (8 trials):
    IoU at 2 mm 0.343 ± 0.012 (torch) against 0.342 ± 0.015 (onnxruntime)."""
    from efb_pin import study
    from efb_pin.evaluation.trials import evaluate

    monkeypatch.setenv("EFB_PIN_CACHE", str(tmp_path / "cache"))
    torch.set_num_threads(1)
    demos = study.demonstrations("A", 7, 0, progress=False)
    lower, run_dir = study.lower_layer(demos, "mlp", epochs=150, progress=False)
    ort_lower = OnnxLowerLayer(export_onnx(run_dir, tmp_path / "a.onnx"))
    upper = study.upper_recording("A")
    ev = {name: evaluate(layer, upper, RunSettings(), trials=6, seed=1000).summary
          for name, layer in (("torch", lower), ("onnxruntime", ort_lower))}
    assert ev["torch"]["iou_2mm"]["mean"] > 0.2  # it writes: the comparison means something
    for key in ("iou_2mm", "iou_4mm", "angular_mse"):
        t, o = ev["torch"][key], ev["onnxruntime"][key]
        assert abs(o["mean"] - t["mean"]) <= max(t["std"], o["std"]), (key, t, o)
