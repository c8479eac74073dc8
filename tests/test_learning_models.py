"""Lower-layer networks, training, checkpoints and the run-time wrapper."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from efb_pin.errors import CheckpointError, FileExistsRefused, InvalidInput
from efb_pin.learning import (
    LowerLayer,
    LSTMLowerLayer,
    MLPLowerLayer,
    Recipe,
    load_lower_layer,
    make_model,
    parameter_count,
    train_lower_layer,
)
from synthetic import make_demo




TRAIN = [make_demo(i) for i in range(5)]
VAL = [make_demo(i) for i in (5, 6)]
FAST = Recipe(epochs=3, lr=1e-3)


def linear(i: int, o: int) -> int:
    return i * o + o


def lstm_layer(i: int, h: int) -> int:
    return 4 * (h * (i + h) + 2 * h)  # W_ih, W_hh and PyTorch's two bias vectors, four gates


@pytest.mark.parametrize("d_in", [24, 30, 36])
def test_parameter_counts(d_in):
    mlp = make_model("mlp", d_in)
    lstm = make_model("lstm", d_in)
    assert parameter_count(mlp) == linear(d_in, 200) + 2 * linear(200, 200) + linear(200, 36)
    assert parameter_count(lstm) == lstm_layer(d_in, 200) + 2 * lstm_layer(200, 200) + linear(
        200, 36
    )
    if d_in == 36:
        assert (parameter_count(mlp), parameter_count(lstm)) == (95036, 840836)


def test_shapes_and_uniform_interface():
    torch.manual_seed(0)
    mlp, lstm = MLPLowerLayer(30), LSTMLowerLayer(30)
    x = torch.randn(4, 7, 30)
    y, s = mlp(x)
    assert y.shape == (4, 7, 36) and s is None
    assert mlp(x[0, 0])[0].shape == (36,)
    assert [type(m) for m in mlp.net] == [torch.nn.Linear, torch.nn.Tanh] * 3 + [torch.nn.Linear]
    y, (h, c) = lstm(x)
    assert y.shape == (4, 7, 36) and h.shape == c.shape == (3, 4, 200)
    y1, (h1, _) = lstm(x[0, 0])
    assert y1.shape == (36,) and h1.shape == (3, 200)
    # the MLP is stateless per step; the LSTM carries its state across calls
    torch.testing.assert_close(mlp(x)[0][:, 3], mlp(x[:, 3])[0], rtol=1e-5, atol=1e-6)
    ya, sa = lstm(x[:, :3])
    yb, _ = lstm(x[:, 3:], sa)
    torch.testing.assert_close(torch.cat([ya, yb], 1), lstm(x)[0], rtol=1e-5, atol=1e-6)
    with pytest.raises(InvalidInput, match="'cnn'.*choose one of"):
        make_model("cnn", 30)
    with pytest.raises(InvalidInput, match=r"\(\.\.\., 30\)"):
        mlp(torch.zeros(2, 29))


def test_short_training_lowers_validation_loss():
    res = train_lower_layer(
        TRAIN, VAL, "mlp", "theta,dtheta,tau", Recipe(epochs=30, lr=1e-3), progress=False
    )
    v = res.history["val_loss"]
    assert len(v) == 30 and res.history["epoch"] == list(range(1, 31))
    assert min(v) < 0.2 * v[0]
    assert res.best_val_loss == min(v) and v[res.best_epoch - 1] == min(v)


def test_training_is_deterministic():
    a = train_lower_layer(TRAIN, VAL, "mlp", "theta", FAST, seed=4, progress=False)
    b = train_lower_layer(TRAIN, VAL, "mlp", "theta", FAST, seed=4, progress=False)
    c = train_lower_layer(TRAIN, VAL, "mlp", "theta", FAST, seed=5, progress=False)
    assert a.history == b.history and a.history != c.history


@pytest.mark.parametrize("kind", ["mlp", "lstm"])
def test_checkpoint_round_trip_is_bitwise(tmp_path, kind):
    run = tmp_path / "run"
    res = train_lower_layer(
        TRAIN[:2], VAL[:1], kind, "theta,dtheta", FAST, out_dir=run, progress=False
    )
    names = sorted(p.name for p in run.iterdir())
    assert names == [
        "best.json",
        "best.safetensors",
        "history.json",
        "last.json",
        "last.safetensors",
        "loss.png",
    ]
    side = json.loads((run / "best.json").read_text())
    assert (
        side["format"] == "efb_pin.lower_layer"
        and side["model"] == kind
        and side["upper"] == "theta,dtheta"
    )
    assert side["d_in"] == 30 and side["epoch"] == res.best_epoch and side["recipe"]["epochs"] == 3
    for key in ("normalizer", "data_hash", "seed", "val_loss", "efb_pin_version", "torch_version"):
        assert key in side
    assert json.loads((run / "last.json").read_text())["epoch"] == 3
    assert (run / "loss.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    loaded = load_lower_layer(run, expect_model=kind, expect_upper="theta,dtheta")
    ref = res.lower_layer()
    f = arm_f = np.concatenate(
        [
            VAL[0].follower.theta[:, [0, 1, 3, 4, 5, 6]],
            VAL[0].follower.omega[:, [0, 1, 3, 4, 5, 6]],
            VAL[0].follower.tau[:, [0, 1, 3, 4, 5, 6]],
        ],
        axis=1,
    )[::10]
    for k in range(3):
        a, b = ref.step(f[k], arm_f[k + 1, :12]), loaded.step(f[k], arm_f[k + 1, :12])
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    pa, pb = ref.predict(f[:5], f[1:6, :12]), loaded.predict(f[:5], f[1:6, :12])
    assert np.array_equal(pa[0], pb[0]) and np.array_equal(pa[1], pb[1])
    with pytest.raises(FileExistsRefused):
        train_lower_layer(
            TRAIN[:2], VAL[:1], kind, "theta,dtheta", FAST, out_dir=run, progress=False
        )


def test_load_refuses_mismatch_and_corruption(tmp_path):
    run = tmp_path / "run"
    train_lower_layer(TRAIN[:2], VAL[:1], "mlp", "theta", FAST, out_dir=run, progress=False)
    assert load_lower_layer(run / "last.safetensors").kind == "mlp"
    with pytest.raises(CheckpointError, match="model='mlp' but expect_model='lstm'"):
        load_lower_layer(run, expect_model="lstm")
    with pytest.raises(CheckpointError, match="upper='theta' but expect_upper='theta,dtheta,tau'"):
        load_lower_layer(run, expect_upper="theta,dtheta,tau")
    with pytest.raises(InvalidInput, match="expect_model"):
        load_lower_layer(run, expect_model="gru")
    with pytest.raises(CheckpointError, match="does not exist"):
        load_lower_layer(tmp_path / "nothing.safetensors")
    data = (run / "best.safetensors").read_bytes()
    (run / "best.safetensors").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="corrupted"):
        load_lower_layer(run)
    side = json.loads((run / "last.json").read_text())
    (run / "last.json").write_text(json.dumps({**side, "hidden": 100}))
    with pytest.raises(CheckpointError, match="wrong shapes"):
        load_lower_layer(run / "last.safetensors")
    (run / "last.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="not readable JSON"):
        load_lower_layer(run / "last.safetensors")


def test_lower_layer_lstm_state_carries():
    torch.manual_seed(1)
    res = train_lower_layer(TRAIN[:1], VAL[:1], "lstm", "theta", Recipe(epochs=1), progress=False)
    ll = res.lower_layer()
    assert isinstance(ll, LowerLayer) and ll.n_upper == 6 and ll.recipe == Recipe(epochs=1)
    rng = np.random.default_rng(0)
    f, up = rng.normal(size=(2, 18)) * 0.1, rng.normal(size=(2, 6)) * 0.1
    s1 = ll.step(f[0], up[0])
    s2 = ll.step(f[1], up[1])
    seq_f, seq_l = ll.predict(f, up)
    np.testing.assert_allclose(np.stack([s1[0], s2[0]]), seq_f, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.stack([s1[1], s2[1]]), seq_l, rtol=1e-5, atol=1e-6)
    assert not np.allclose(s2[0], ll.step(f[1], up[1])[0])  # a third step sees a different state
    ll.reset()
    np.testing.assert_array_equal(ll.step(f[0], up[0])[0], s1[0])
    with pytest.raises(InvalidInput, match=r"f_upper must have shape \(6,\)"):
        ll.step(f[0], np.zeros(18))


def test_feedback_sum_same_in_both_unit_systems():
    res = train_lower_layer(
        TRAIN[:1], VAL[:1], "mlp", "theta,dtheta,tau", Recipe(epochs=1), progress=False
    )
    ll = res.lower_layer()
    rng = np.random.default_rng(2)
    a, b, c = (rng.normal(size=18) for _ in range(3))
    np.testing.assert_allclose(
        ll.normalize_f(a + b - c),
        ll.normalize_f(a) + ll.normalize_f(b) - ll.normalize_f(c),
        rtol=1e-10,
        atol=1e-10,
    )
    np.testing.assert_allclose(ll.denormalize_f(ll.normalize_f(a)), a, rtol=1e-12)


def test_best_weights_are_written_at_the_first_epoch_every_50_and_at_the_end(tmp_path, monkeypatch):
    """``best.*`` is written at the first epoch, with each 50-epoch refresh and at the end
    (not at every improvement, which cost a fifth of an MLP epoch), and what it holds is the
    best epoch's weights, not the network's at the time of writing: checked against the
    returned model and against a training that stops at the best epoch."""
    from efb_pin.learning import checkpoint as ckpt
    from efb_pin.learning import train as train_mod

    writes = []
    real = ckpt.save_checkpoint

    def counting(path, model, sidecar, overwrite=False):
        writes.append((path.stem, sidecar["epoch"]))
        return real(path, model, sidecar, overwrite)

    monkeypatch.setattr(train_mod, "save_checkpoint", counting)
    recipe = Recipe(epochs=120, lr=3e-3)
    run = tmp_path / "run"
    res = train_lower_layer(TRAIN[:2], VAL[:1], "mlp", "theta", recipe, out_dir=run,
                            progress=False, threads=1)
    val = res.history["val_loss"]
    best_by = {e: 1 + int(np.argmin(val[:e])) for e in (50, 100, 120)}
    assert len(set(best_by.values())) == 3 and best_by[120] < 120, best_by  # a best that moves
    assert [w for w in writes if w[0] == "best"] == [
        ("best", 1), ("best", best_by[50]), ("best", best_by[100]), ("best", best_by[120])]
    assert [w for w in writes if w[0] == "last"] == [("last", 50), ("last", 100), ("last", 120)]
    loaded = load_lower_layer(run)
    assert loaded.config["epoch"] == res.best_epoch == best_by[120]
    for (k, a), (_, b) in zip(loaded.model.state_dict().items(), res.model.state_dict().items()):
        assert torch.equal(a, b), k
    stopped = train_lower_layer(TRAIN[:2], VAL[:1], "mlp", "theta",
                                Recipe(epochs=res.best_epoch, lr=3e-3), progress=False, threads=1)
    for (k, a), (_, b) in zip(loaded.model.state_dict().items(),
                              stopped.model.state_dict().items()):
        assert torch.equal(a, b), k  # the same weights a training ending there has
