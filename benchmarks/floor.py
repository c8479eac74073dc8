"""The floor of a training: the matrix products of one epoch of the MLP (or the LSTM) recipe,
each timed alone at the recipe's own shapes, on the same threads, in the same run.

Why this floor and not FLOPs over one matmul rate: the recipe's products are not all the
square (rows, 200) x (200, 200) of the hidden layers. The first and last layers have 36-wide
sides, the weight gradients are (200, rows) x (rows, in) reductions over ten thousand rows,
and the last batch of an epoch has 2 sequences, not 16; their FLOP rates differ by up to 3x on
one CPU, and differently on another. Timing each product as PyTorch calls it (``x @ Wᵀ`` with a
transposed weight view, ``gᵀ @ x``, ``g @ W``), best of several calls, and summing gives the
time the epoch would take if it did nothing but its matrix products at the speed the BLAS
reaches at those shapes: tanh, its derivative, the loss, Adam, the noise, the shuffling and
the validation's bookkeeping are what a training spends above it.
"""

from __future__ import annotations

import math
import time

import torch
from torch import nn


def mlp_epoch_products(net: nn.Module, n_train: int, length: int, n_val: int, val_length: int,
                       batch: int) -> list[tuple[str, tuple[int, int, int], int]]:
    """The matrix products of one MLP epoch as ``(kind, (m, k, n), count)``.

    ``kind`` is ``"fwd"`` (``x (m, k) @ Wᵀ (k, n)`` plus bias), ``"grad_w"``
    (``gᵀ (m, k) @ x (k, n)``) or ``"grad_x"`` (``g (m, k) @ W (k, n)``). Training: every
    minibatch of ``batch`` sequences of ``length`` steps (the last one smaller), forward,
    weight gradients of every layer, input gradients of all but the first; validation:
    one forward pass over ``n_val`` sequences of ``val_length`` steps.
    """
    layers = [m for m in net.modules() if isinstance(m, nn.Linear)]
    sizes = [batch] * (n_train // batch) + ([n_train % batch] if n_train % batch else [])
    out: dict[tuple[str, tuple[int, int, int]], int] = {}

    def add(kind, shape):
        out[(kind, shape)] = out.get((kind, shape), 0) + 1

    for b in sizes:
        rows = b * length
        for i, layer in enumerate(layers):
            fin, fout = layer.in_features, layer.out_features
            add("fwd", (rows, fin, fout))
            add("grad_w", (fout, rows, fin))
            if i > 0:
                add("grad_x", (rows, fout, fin))
    for layer in layers:
        add("fwd", (n_val * val_length, layer.in_features, layer.out_features))
    return [(kind, shape, count) for (kind, shape), count in out.items()]


def _product(kind: str, shape: tuple[int, int, int], dtype: torch.dtype = torch.float32):
    """A closure calling the product as autograd does, on random operands of ``dtype``."""
    m, k, n = shape

    def r(*size):
        return torch.randn(*size, dtype=dtype)

    if kind == "fwd":
        x, w, bias = r(m, k), r(n, k), r(n)
        return lambda: torch.addmm(bias, x, w.t())
    if kind == "grad_w":
        g, x = r(k, m), r(k, n)
        return lambda: g.t().mm(x)
    g, w = r(m, k), r(k, n)
    return lambda: g.mm(w)


def time_products(products, threads: int, seconds_each: float = 0.2,
                  dtype: torch.dtype = torch.float32) -> float:
    """Seconds of one epoch's products on ``threads`` torch threads: each product's best
    time over repeated calls (for about ``seconds_each`` s) times its count, summed.
    ``dtype=torch.bfloat16`` times them as a bfloat16 training multiplies (every product,
    validation's too, which the recipe runs in float32: a lower bound still)."""
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        total = 0.0
        for kind, shape, count in products:
            f = _product(kind, shape, dtype)
            f()
            best, end = math.inf, time.perf_counter() + seconds_each
            while time.perf_counter() < end or best == math.inf:
                t0 = time.perf_counter()
                f()
                best = min(best, time.perf_counter() - t0)
            total += best * count
        return total
    finally:
        torch.set_num_threads(before)


def products_flops(products) -> float:
    """FLOPs of the products (2 m k n each)."""
    return float(sum(2 * m * k * n * c for _, (m, k, n), c in products))


def mlp_epoch_floor(net: nn.Module, train, val, batch: int, threads: int,
                    dtype: torch.dtype = torch.float32) -> dict:
    """``{"seconds", "flops", "products"}`` of one MLP epoch on ``train``/``val``
    (:class:`~efb_pin.learning.dataset.SequenceDataset`), its products timed on ``threads``."""
    n, length = train.inputs.shape[:2]
    nv, lv = val.inputs.shape[:2]
    prods = mlp_epoch_products(net, n, length, nv, lv, batch)
    return {"seconds": time_products(prods, threads, dtype=dtype),
            "flops": products_flops(prods), "products": len(prods)}


def lstm_epoch_products(net: nn.Module, n_train: int, length: int, n_val: int, val_length: int,
                        batch: int) -> list[tuple[str, tuple[int, int, int], int]]:
    """The matrix products of one epoch of the LSTM recipe (``LSTMLowerLayer``: ``layers``
    LSTM layers of ``hidden`` units, a Linear head), as :func:`mlp_epoch_products` gives them.

    Per minibatch of ``b`` sequences of ``length`` steps and per layer: the input part of the
    gates for every step at once (``(b·L, in) @ (in, 4H)``) and the recurrent part step by
    step (``length`` products ``(b, H) @ (H, 4H)``); backward, the same two transposed
    (``grad_x``: ``(b·L, 4H) @ (4H, in)`` for all but the first layer, ``length`` products
    ``(b, 4H) @ (4H, H)``) and the weight gradients as two reductions over the ``b·L`` rows;
    the head forward and backward like an MLP layer. Validation: the forward part over
    ``n_val`` sequences of ``val_length`` steps. This is what oneDNN's fused LSTM and
    ``efb_pin.learning.batched`` both compute; the cell's elementwise work is left out.
    """
    H, layers = net.hidden, net.layers
    ins = [net.d_in] + [H] * (layers - 1)
    sizes = [batch] * (n_train // batch) + ([n_train % batch] if n_train % batch else [])
    out: dict[tuple[str, tuple[int, int, int]], int] = {}

    def add(kind, shape, count=1):
        out[(kind, shape)] = out.get((kind, shape), 0) + count

    def forward(b, steps):
        for fin in ins:
            add("fwd", (b * steps, fin, 4 * H))
            add("fwd", (b, H, 4 * H), steps)
        add("fwd", (b * steps, H, net.d_out))

    for b in sizes:
        rows = b * length
        forward(b, length)
        add("grad_w", (net.d_out, rows, H))
        add("grad_x", (rows, net.d_out, H))
        for j, fin in enumerate(ins):
            add("grad_x", (b, 4 * H, H), length)
            add("grad_w", (4 * H, rows, fin))
            add("grad_w", (4 * H, rows, H))
            if j > 0:
                add("grad_x", (rows, 4 * H, fin))
    forward(n_val, val_length)
    return [(kind, shape, count) for (kind, shape), count in out.items()]


def lstm_epoch_floor(net: nn.Module, train, val, batch: int, threads: int,
                     dtype: torch.dtype = torch.float32) -> dict:
    """``{"seconds", "flops", "products"}`` of one LSTM epoch, as :func:`mlp_epoch_floor`."""
    n, length = train.inputs.shape[:2]
    nv, lv = val.inputs.shape[:2]
    prods = lstm_epoch_products(net, n, length, nv, lv, batch)
    return {"seconds": time_products(prods, threads, dtype=dtype),
            "flops": products_flops(prods), "products": len(prods)}
