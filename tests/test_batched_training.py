"""Networks trained together (efb_pin.learning.batched) against each trained alone.

The independent answer is ``train_lower_layer`` with the same seed: each network of a batched
training must follow it step for step. Both networks are compared within the portability
tolerance of ``tests/test_golden.py`` (losses relative 1e-6, update of the weights relative
1e-4; the spread between CPU code paths there is 6.7e-8 and 2.8e-6), the best epoch equal:

- the LSTM is a hand-written cell against oneDNN's. Measured (Intel Xeon, AVX-512, torch
  2.13): 20 epochs deviate by at most 2.4e-7 in the validation losses, 1.7e-7 in the training
  losses and 1.7e-6 in the update;
- the MLP's batched products (``bmm``) are not the alone training's ``mm`` calls. With MKL's
  AVX-512 kernels they happen to give the same bits (20 epochs, seeds 0 and 3: deviation 0,
  also with the SSE4 code path), with its AVX2 kernels (``MKL_ENABLE_INSTRUCTIONS=AVX2``, as
  on an AMD Zen 2) they do not: 1.7e-7 in the losses, 7.0e-7 in the update. This test
  compared them bit for bit until session 12, and so failed on an AVX2-only CPU.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))
from synthetic import make_demo  # noqa: E402

from efb_pin.errors import InvalidInput  # noqa: E402
from efb_pin.learning import Recipe, load_lower_layer, make_model, train_lower_layer  # noqa: E402
from efb_pin.learning.batched import _Stacked, train_lower_layers  # noqa: E402
from efb_pin.learning.checkpoint import run_identity  # noqa: E402

UPPER = "theta,dtheta,tau"
LOSS_RTOL = 1e-6  # tests/test_golden.py TOL["val_loss_rtol"]
UPDATE_REL = 1e-4  # tests/test_golden.py TOL["update_rel"]


def _demos(T=200):
    demos = [make_demo(i, T=T) for i in range(4)]
    return demos[:3], demos[3:]


def _update_rel(kind, seed, alone, batched) -> float:
    """max over tensors of |w_batched - w_alone| / |w_alone - w_init| (test_golden's measure)."""
    torch.manual_seed(seed)
    init = make_model(kind, alone.config["d_in"], alone.config["d_out"]).state_dict()
    a, b = alone.model.state_dict(), batched.model.state_dict()
    return max(float((b[k] - a[k]).norm() / (a[k] - init[k]).norm()) for k in init)


def _rel(x, y) -> float:
    x, y = np.asarray(x, float), np.asarray(y, float)
    return float(np.max(np.abs(x - y) / np.abs(y)))


def _compare(kind, epochs, seeds, T=200):
    tr, va = _demos(T)
    recipe = Recipe(epochs=epochs)
    together = train_lower_layers(tr, va, kind, UPPER, recipe, seeds, progress=False, threads=1)
    alone = [train_lower_layer(tr, va, kind, UPPER, recipe, s, progress=False, threads=1)
             for s in seeds]
    return alone, together


@pytest.mark.parametrize("kind", ["mlp", "lstm"])
def test_stacked_forward_and_gradient_are_each_networks(kind):
    """The stacked forward pass and its gradient, network by network, against the network's
    own nn.Module under autograd (nn.LSTM for the LSTM)."""
    G, B, L = 3, 4, 9
    nets = []
    for s in range(G):
        torch.manual_seed(s)
        nets.append(make_model(kind, 36, 36))
    st = _Stacked(nets)
    gen = torch.Generator().manual_seed(1)
    x, y = torch.randn(G, B, L, 36, generator=gen), torch.randn(G, B, L, 36, generator=gen)
    losses = (st.forward(x) - y).square().mean(dim=(1, 2, 3))
    losses.sum().backward()
    rows = torch.argsort(st.rows) if st.rows is not None else None
    for k, net in enumerate(nets):
        pred, _ = net(x[k])
        loss = torch.nn.functional.mse_loss(pred, y[k])
        loss.backward()
        assert abs(float(loss) - float(losses[k])) <= 1e-6 * float(loss)
        own = dict(net.named_parameters())
        for name, w in zip(st.names, st.params):
            g = w.grad[k]
            if st._permuted(name):
                g = g[rows]
            ref = own[name].grad
            assert float((g - ref).norm()) <= 1e-5 * float(ref.norm()), name
        # and the weights go back into the module unchanged
        torch.manual_seed(99)
        other = make_model(kind, 36, 36)
        st.copy_to(k, other)
        for (n1, a), (n2, b) in zip(other.state_dict().items(), net.state_dict().items()):
            assert torch.equal(a, b), n1


def _assert_each_follows_alone(kind, seeds, alone, together) -> None:
    """Each network of ``together`` is its alone twin within the golden tolerances: the same
    epochs and best epoch, losses within LOSS_RTOL, weight update within UPDATE_REL."""
    for seed, a, b in zip(seeds, alone, together):
        assert a.history["epoch"] == b.history["epoch"]
        assert a.best_epoch == b.best_epoch
        assert _rel(b.history["val_loss"], a.history["val_loss"]) <= LOSS_RTOL
        assert _rel(b.history["train_loss"], a.history["train_loss"]) <= LOSS_RTOL
        assert _update_rel(kind, seed, a, b) <= UPDATE_REL


def test_mlp_together_is_alone_within_tolerance():
    _assert_each_follows_alone("mlp", [0, 3], *_compare("mlp", 3, [0, 3]))


def test_lstm_together_is_alone_within_tolerance():
    _assert_each_follows_alone("lstm", [0, 1], *_compare("lstm", 2, [0, 1], T=120))


def test_run_folders_and_sidecar(tmp_path):
    """Each network's folder holds the alone training's files; its sidecar is the alone one's
    plus ``batched``, so it is a run of its own identity; it loads as a lower layer."""
    tr, va = _demos()
    recipe = Recipe(epochs=2)
    outs = [tmp_path / "s0", tmp_path / "s1"]
    res = train_lower_layers(tr, va, "mlp", UPPER, recipe, [0, 1], out_dirs=outs,
                             progress=False, threads=1)
    alone = train_lower_layer(tr, va, "mlp", UPPER, recipe, 0, out_dir=tmp_path / "alone",
                              progress=False, threads=1)
    names = sorted(p.name for p in (tmp_path / "alone").iterdir())
    for out, r, seed in zip(outs, res, [0, 1]):
        assert sorted(p.name for p in out.iterdir()) == names
        side = json.loads((out / "best.json").read_text())
        assert side["batched"] == 2 and side["seed"] == seed
        assert r.out_dir == out and r.config["batched"] == 2
        lower = load_lower_layer(out)
        assert lower.config["epoch"] == r.best_epoch
    want = json.loads((tmp_path / "alone" / "best.json").read_text())
    got = json.loads((outs[0] / "best.json").read_text())
    skip = {"batched", "run_id", "weights_sha256", "machine"}
    assert {k: v for k, v in got.items() if k not in skip} == {
        k: v for k, v in want.items() if k not in skip}
    assert got["run_id"] != want["run_id"] == run_identity(want)


def test_bad_input_is_refused_before_training(tmp_path):
    tr, va = _demos()
    r = Recipe(epochs=1)
    with pytest.raises(InvalidInput, match="repeats a seed"):
        train_lower_layers(tr, va, "mlp", UPPER, r, [1, 1], progress=False)
    with pytest.raises(InvalidInput, match="seeds is empty"):
        train_lower_layers(tr, va, "mlp", UPPER, r, [], progress=False)
    with pytest.raises(InvalidInput, match="one per seed"):
        train_lower_layers(tr, va, "mlp", UPPER, r, [0, 1], out_dirs=[tmp_path / "a"],
                           progress=False)
    with pytest.raises(InvalidInput, match="twice"):
        train_lower_layers(tr, va, "mlp", UPPER, r, [0, 1],
                           out_dirs=[tmp_path / "a", tmp_path / "a"], progress=False)
    # "float32 only" here, or on a CPU without bfloat16 "... train in float32" (checked first)
    with pytest.raises(InvalidInput, match="float32"):
        train_lower_layers(tr, va, "mlp", UPPER, r, [0, 1], progress=False, precision="bfloat16")
    with pytest.raises(InvalidInput, match="model"):
        train_lower_layers(tr, va, "gru", UPPER, r, [0, 1], progress=False)
    with pytest.raises(InvalidInput, match="threads"):
        train_lower_layers(tr, va, "mlp", UPPER, r, [0, 1], progress=False, threads=0)
    assert not any(tmp_path.iterdir())


@pytest.mark.integration
@pytest.mark.parametrize("kind,epochs", [("mlp", 30), ("lstm", 20)])
def test_together_is_alone_over_many_epochs(kind, epochs):
    """Three seeds of one cell, 20-30 epochs, within the golden tolerances (deviations
    measured: module docstring; the MLP's are 0 with MKL's AVX-512 kernels, not with its
    AVX2 ones)."""
    _assert_each_follows_alone(kind, [0, 1, 2], *_compare(kind, epochs, [0, 1, 2], T=300))
