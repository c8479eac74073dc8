"""Several lower layers that differ only in their seed, trained as one computation.

A study trains each cell's network with seeds 0, 1, 2 on the same data with the same
settings. :func:`train_lower_layers` trains those G networks together: their weights are
stacked along a leading axis (G, ...) and every product is one batched product
(``torch.baddbmm``/``torch.bmm``) over the G networks, so the per-operation overhead of the
training loop (dispatch, autograd, the LSTM's per-step work, Adam) is paid once for all of
them instead of G times.

Each network follows its own alone training (:func:`~efb_pin.learning.train.train_lower_layer`
with its seed) step for step: its initial weights are those of ``torch.manual_seed(seed)``
then :func:`~efb_pin.learning.models.make_model` (bit-equal to the alone case), its own
``torch.Generator(seed)`` draws the per-epoch permutation and input noise in the alone
training's order, so it sees the same minibatches; its loss is its own mean, so its gradient is
its own; Adam is elementwise, so one Adam over the stacked weights is G Adams. Its validation
loss, best epoch, run folder and sidecar are made by the same code as the alone training's
(the validation runs on the network's own ``nn.Module``, the weights copied back each epoch).
What differs is the order of the floating-point sums inside the products (a batched product,
a hand-written LSTM instead of oneDNN's), so the results are equal to the alone training's
within a measured tolerance, not bit for bit (``tests/test_batched_training.py``); the sidecar
records ``"batched": G``, which makes it a run of its own identity.

The LSTM is written out here over stacked weights (``nn.LSTM`` has no batched-weights form and
does not ``vmap``): the same maths as ``nn.LSTM`` — gates ``i, f, g, o`` from
``W_ih x + b_ih + W_hh h + b_hh``, ``c' = σ(f) c + σ(i) tanh(g)``, ``h' = σ(o) tanh(c')``, zero
initial state — with a hand-written backward pass through time (an autograd graph of 936
cell steps per minibatch costs more than the products themselves). Inside, the gate rows are
kept in the order ``o, i, f, g`` (a permutation of nn.LSTM's rows, undone when the weights are
copied back), so that the three sigmoids and the three ``dc``-driven gradients are each one
contiguous slice.

Speed (``benchmarks/bench_learning.py``, the recipe's shapes, one thread, alone and together
interleaved in one run): on an Intel Xeon (AVX-512) the MLP together is as fast as alone
(speed-up 1.00: its products are large, the loop's overhead small) and the LSTM together is
slower (0.73): the alone LSTM (oneDNN's fused cell) runs at 1.07x the floor of its matrix
products, the hand-written cell at 1.46x, so there is nothing for batching to win on this CPU.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from .._checks import check_path, check_seed, short_repr
from .._io import check_output_dir
from .._progress import progress_bar
from .._stop import check_stop
from ..errors import InvalidInput, TrainingDiverged
from ..presets import Recipe
from ..recording import Demonstration
from ..state import STATE_DIM
from .dataset import add_input_noise, build_dataset
from .models import make_model
from .train import (
    RUN_FILES,
    RunLog,
    TrainResult,
    base_sidecar,
    check_threads,
    check_training,
    deterministic_training,
    run_title,
    torch_threads,
    validation_loss,
)

__all__ = ["train_lower_layers"]


def train_lower_layers(
    train_demos: Sequence[Demonstration],
    val_demos: Sequence[Demonstration],
    model: str = "mlp",
    upper: str = "theta,dtheta,tau",
    recipe: Recipe = Recipe(),  # noqa: B008 - frozen, never mutated
    seeds: Sequence[int] = (0, 1, 2),
    out_dirs: Sequence[str | os.PathLike] | None = None,
    progress: bool = True,
    overwrite: bool = False,
    threads: int | None = None,
    precision: str = "float32",
) -> list[TrainResult]:
    """Train one lower layer per seed of ``seeds`` (distinct ints), all on the same data with
    the same settings, as one computation (module docstring); one :class:`TrainResult` per
    seed, in order.

    Every argument means what it means for
    :func:`~efb_pin.learning.train.train_lower_layer`, which network ``k`` follows with
    ``seed=seeds[k]``; ``out_dirs`` (None, or one run folder per seed) get the same files,
    with ``"batched": len(seeds)`` in their sidecars. Every folder is checked before the
    training starts; each is built aside and published when the training ends. Only
    ``precision="float32"``.
    """
    check_threads(threads)
    with torch_threads(threads):
        return _train(train_demos, val_demos, model, upper, recipe, seeds, out_dirs, progress,
                      overwrite, precision)


def _check_seeds(seeds) -> list[int]:
    if isinstance(seeds, (str, bytes)) or not hasattr(seeds, "__iter__"):
        raise InvalidInput(f"seeds must be a list of ints, got {short_repr(seeds)}")
    seeds = [check_seed(s, f"seeds[{i}]", minimum=-(2**63)) for i, s in enumerate(seeds)]
    if not seeds:
        raise InvalidInput("seeds is empty; give at least one seed")
    if len(set(seeds)) != len(seeds):
        raise InvalidInput(f"seeds={seeds} repeats a seed: the networks would be one network")
    return [int(s) for s in seeds]


def _check_out_dirs(out_dirs, n: int, overwrite: bool) -> list:
    if out_dirs is None:
        return [None] * n
    if isinstance(out_dirs, (str, bytes, os.PathLike)) or not hasattr(out_dirs, "__iter__"):
        raise InvalidInput(f"out_dirs must be None or a list of {n} folders (one per seed), "
                           f"got {short_repr(out_dirs)}")
    outs = [check_path(d, f"out_dirs[{i}]") for i, d in enumerate(out_dirs)]
    if len(outs) != n:
        raise InvalidInput(f"out_dirs has {len(outs)} folders for {n} seeds: give one per seed")
    if len({os.path.abspath(o) for o in outs}) != n:
        raise InvalidInput(f"out_dirs={[str(o) for o in outs]} names a folder twice")
    for o in outs:  # before any work: a bad folder is found now, not after the training
        check_output_dir(o, overwrite, RUN_FILES, "run folder")
    return outs


def _train(train_demos, val_demos, model, upper, recipe, seeds, out_dirs, progress, overwrite,
           precision):
    """The training itself; see :func:`train_lower_layers`."""
    train_demos, val_demos, autocast = check_training(
        train_demos, val_demos, model, upper, recipe, precision)
    if autocast is not None:
        raise InvalidInput(f"precision={precision!r}: the batched training is float32 only; "
                           "train each network alone (train_lower_layer) in bfloat16")
    seeds = _check_seeds(seeds)
    outs = _check_out_dirs(out_dirs, len(seeds), overwrite)
    G = len(seeds)

    train, val, norm = build_dataset(train_demos, val_demos, upper, recipe)
    nets, gens = [], []
    for seed in seeds:  # each network's initial weights and draws: its alone training's
        torch.manual_seed(seed)
        nets.append(make_model(model, train.d_in, 2 * STATE_DIM))
        gens.append(torch.Generator().manual_seed(seed))
    stacked = _Stacked(nets)
    opt = torch.optim.Adam(stacked.params, lr=recipe.lr)
    n, bs = len(train), recipe.batch_size
    logs: list[RunLog] = []
    bar = None
    try:
        for seed, net, out in zip(seeds, nets, outs):
            base = base_sidecar(model, upper, recipe, seed, net, train, norm, train_demos,
                                val_demos, precision, extra={"batched": G})
            logs.append(RunLog(net, base, recipe, out, overwrite, run_title(model, upper)))
        with deterministic_training():
            bar = progress_bar(range(1, recipe.epochs + 1), disable=not progress,
                               desc=f"train {G} x {model} [{upper}]", unit="epoch")
            for epoch in bar:  # closed in the finally clause
                # per network, in its alone training's order: the permutation, then the noise
                perms, noisy = [], []
                for gen in gens:
                    perms.append(torch.randperm(n, generator=gen))
                    noisy.append(add_input_noise(train.inputs, recipe.noise_var, gen))
                totals = np.zeros(G)
                for start in range(0, n, bs):
                    check_stop()  # between minibatches, never inside torch (efb_pin._stop)
                    idx = [p[start : start + bs] for p in perms]
                    x = torch.stack([z[i] for z, i in zip(noisy, idx)])  # (G, b, L, d_in)
                    y = torch.stack([train.targets[i] for i in idx])
                    # each network's own MSE (mean over its b·L·d_out elements): the sum's
                    # gradient in network k's weights is its loss's alone
                    losses = (stacked.forward(x) - y).square().mean(dim=(1, 2, 3))
                    opt.zero_grad(set_to_none=True)
                    losses.sum().backward()
                    opt.step()
                    totals += np.asarray(losses.tolist()) * len(idx[0])
                for k, (net, log) in enumerate(zip(nets, logs)):
                    stacked.copy_to(k, net)
                    val_loss, val_masked = validation_loss(net, val)
                    try:
                        log.record(epoch, float(totals[k] / n), val_loss, val_masked)
                    except TrainingDiverged as exc:
                        raise TrainingDiverged(f"seed {seeds[k]}: {exc}") from None
                bar.set_postfix(best=",".join(str(log.best_epoch) for log in logs))
            for log in logs:
                log.finish()
    finally:
        if bar is not None:
            bar.close()
        for log in logs:
            log.release()  # an interrupted training keeps its .partial folders
    return [log.result(norm) for log in logs]


# ---------------------------------------------------------------------------------------------
# Stacked networks


def _lstm_rows(hidden: int) -> torch.Tensor:
    """Row order of the internal gates (o, i, f, g) in nn.LSTM's (i, f, g, o) rows."""
    h = hidden
    return torch.cat([torch.arange(3 * h, 4 * h), torch.arange(0, 3 * h)])


class _Workspace:
    """Buffers kept from one minibatch to the next.

    The LSTM's per-step buffers of G networks are tens of MB: the allocator hands such
    blocks straight back to the system, so a fresh one per minibatch costs a page fault per
    4 kB on its first write, i.e. inside every small per-step operation (measured: a 9600-
    element multiply 60 us instead of 3 us). Reusing them is safe because a minibatch's
    backward pass is over before the next forward pass starts.
    """

    def __init__(self):
        self._bufs: dict[tuple, torch.Tensor] = {}

    def get(self, key: str, shape: tuple[int, ...]) -> torch.Tensor:
        k = (key, tuple(shape))
        buf = self._bufs.get(k)
        if buf is None:
            buf = self._bufs[k] = torch.empty(shape)
        return buf


class _StackedLSTMLayer(torch.autograd.Function):
    """One LSTM layer of G networks over a whole sequence, from a zero state.

    ``x`` (G, L, B, D) time-major per network; ``w_ih`` (G, 4H, D), ``w_hh`` (G, 4H, H),
    ``b_ih``, ``b_hh`` (G, 4H), gate rows in the internal order o, i, f, g; ``work`` a
    :class:`_Workspace` and ``name`` this layer's key in it. Returns the hidden states
    (G, L, B, H), a workspace buffer (valid until the next call of this layer).
    """

    @staticmethod
    def forward(ctx, x, w_ih, w_hh, b_ih, b_hh, work, name):
        G, L, B, D = x.shape
        H = w_hh.shape[-1]
        acts = work.get(name + "acts", (G, L, B, 4 * H))
        hs = work.get(name + "h", (G, L, B, H))
        cs = work.get(name + "c", (G, L, B, H))
        tcs = work.get(name + "tc", (G, L, B, H))
        # every step's input part at once: one (L·B, D) x (D, 4H) product per network
        torch.baddbmm((b_ih + b_hh).unsqueeze(1), x.reshape(G, L * B, D), w_ih.transpose(1, 2),
                      out=acts.view(G, L * B, 4 * H))
        h = x.new_zeros(G, B, H)
        c = x.new_zeros(G, B, H)
        # a contiguous (H, 4H) operand: the per-step product with a transposed view of W_hh
        # is 1.6x slower (the BLAS re-packs it every step)
        w_hh_t = w_hh.transpose(1, 2).contiguous()
        for t in range(L):
            a = acts[:, t]  # pre-activations, then activations in place
            a.baddbmm_(h, w_hh_t)
            a[..., : 3 * H].sigmoid_()
            a[..., 3 * H :].tanh_()
            c_t = torch.mul(a[..., 2 * H : 3 * H], c, out=cs[:, t])
            c_t.addcmul_(a[..., H : 2 * H], a[..., 3 * H :])
            tc = torch.tanh(c_t, out=tcs[:, t])
            h = torch.mul(a[..., :H], tc, out=hs[:, t])
            c = c_t
        ctx.save_for_backward(x, w_ih, w_hh)
        ctx.inner = (acts, hs, cs, tcs, work, name)
        return hs

    @staticmethod
    def backward(ctx, d_hs):
        x, w_ih, w_hh = ctx.saved_tensors
        acts, hs, cs, tcs, work, name = ctx.inner
        del ctx.inner
        G, L, B, D = x.shape
        H = w_hh.shape[-1]
        o, i, f, g = (acts[..., k * H : (k + 1) * H] for k in range(4))
        # the local derivatives of every step at once (elementwise, no recurrence):
        # dc += dh · k;  d pre(o) = dh · m(o);  d pre(i, f, g) = dc · m(i, f, g), with
        # k = σ(o)(1 - tanh²c), m(o) = tanh(c) σ'(o), m(i) = tanh(g) σ'(i),
        # m(f) = c_prev σ'(f), m(g) = σ(i)(1 - tanh²g); σ' = σ(1 - σ)
        tmp = work.get(name + "tmp", (G, L, B, H))
        k = work.get(name + "k", (G, L, B, H))
        m = work.get(name + "m", (G, L, B, 4 * H))
        torch.mul(tcs, tcs, out=tmp)
        torch.addcmul(o, o, tmp, value=-1, out=k)
        torch.addcmul(o, o, o, value=-1, out=tmp)
        torch.mul(tmp, tcs, out=m[..., :H])
        torch.addcmul(i, i, i, value=-1, out=tmp)
        torch.mul(tmp, g, out=m[..., H : 2 * H])
        torch.addcmul(f, f, f, value=-1, out=tmp)
        torch.mul(tmp[:, 1:], cs[:, :-1], out=m[:, 1:, :, 2 * H : 3 * H])
        m[:, 0, :, 2 * H : 3 * H] = 0  # c_prev of the first step is the zero state
        torch.mul(g, g, out=tmp)
        torch.addcmul(i, i, tmp, value=-1, out=m[..., 3 * H :])
        d_h = work.get(name + "dh", (G, L, B, H))
        d_h.copy_(d_hs)  # gets the recurrent part added step by step
        d_pre = work.get(name + "dpre", (G, L, B, 4 * H))
        dc = x.new_zeros(G, B, H)
        for t in range(L - 1, -1, -1):
            dh = d_h[:, t]
            dc = torch.addcmul(dc, dh, k[:, t])
            dp = d_pre[:, t]
            torch.mul(dh, m[:, t, :, :H], out=dp[..., :H])
            torch.mul(m[:, t, :, H:].unflatten(-1, (3, H)), dc.unsqueeze(-2),
                      out=dp[..., H:].unflatten(-1, (3, H)))
            if t:
                dc = dc * f[:, t]
                d_h[:, t - 1].baddbmm_(dp, w_hh)
        flat = d_pre.view(G, L * B, 4 * H)
        d_b = flat.sum(1)
        d_w_ih = torch.bmm(flat.transpose(1, 2), x.reshape(G, L * B, D))
        d_w_hh = torch.bmm(d_pre[:, 1:].reshape(G, (L - 1) * B, 4 * H).transpose(1, 2),
                           hs[:, :-1].reshape(G, (L - 1) * B, H))
        d_x = None
        if ctx.needs_input_grad[0]:
            d_x = torch.bmm(flat, w_ih, out=work.get(name + "dx", (G, L * B, D))).view(G, L, B, D)
        return d_x, d_w_ih, d_w_hh, d_b, d_b, None, None


class _Stacked:
    """The trainable weights of G networks of one kind, stacked (G, ...), and their forward
    pass over (G, B, L, d_in) inputs; :meth:`copy_to` puts network ``k``'s weights into its
    ``nn.Module``."""

    def __init__(self, nets: list[nn.Module]):
        self.kind = nets[0].kind
        self.names = [n for n, _ in nets[0].named_parameters()]
        self.rows = _lstm_rows(nets[0].hidden) if self.kind == "lstm" else None
        if self.kind == "lstm":
            self.depth = nets[0].layers
        else:
            self.depth = sum(isinstance(m, nn.Linear) for m in nets[0].net)
        self.work = _Workspace()
        self.params = []
        with torch.no_grad():
            for name in self.names:
                ws = [dict(n.named_parameters())[name].detach() for n in nets]
                w = torch.stack(ws).clone()
                if self._permuted(name):
                    w = w[:, self.rows].contiguous()
                self.params.append(w.requires_grad_(True))

    def _permuted(self, name: str) -> bool:
        return self.rows is not None and name.startswith("lstm.")

    def copy_to(self, k: int, net: nn.Module) -> None:
        """Network ``k``'s weights into ``net`` (same kind and sizes), in nn.LSTM's row order."""
        own = dict(net.named_parameters())
        with torch.no_grad():
            for name, w in zip(self.names, self.params):
                v = w[k]
                if self._permuted(name):
                    v = v[torch.argsort(self.rows)]
                own[name].copy_(v)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` (G, B, L, d_in) -> predictions (G, B, L, d_out)."""
        p = dict(zip(self.names, self.params))
        G, B, L, _ = x.shape
        if self.kind == "mlp":
            h = x.reshape(G, B * L, -1)
            for j in range(self.depth):  # nn.Sequential(Linear, Tanh, ..., Linear)
                w, b = p[f"net.{2 * j}.weight"], p[f"net.{2 * j}.bias"]
                h = torch.baddbmm(b.unsqueeze(1), h, w.transpose(1, 2))
                if j < self.depth - 1:
                    h = torch.tanh(h)
            return h.view(G, B, L, -1)
        h = x.transpose(1, 2).contiguous()  # (G, L, B, d_in): each step's rows contiguous
        for j in range(self.depth):
            h = _StackedLSTMLayer.apply(h, p[f"lstm.weight_ih_l{j}"], p[f"lstm.weight_hh_l{j}"],
                                        p[f"lstm.bias_ih_l{j}"], p[f"lstm.bias_hh_l{j}"],
                                        self.work, f"l{j}.")
        w, b = p["head.weight"], p["head.bias"]
        y = torch.baddbmm(b.unsqueeze(1), h.reshape(G, L * B, -1), w.transpose(1, 2))
        return y.view(G, L, B, -1).transpose(1, 2)
