"""Could the MLP recipe's epoch come within 1.2x of its floor? Three other ways to compute it,
timed beside the eager training and the floor in one run (issue 16).

    python benchmarks/epoch_alternatives.py [--threads 2] [--reps 8] [--no-compile]

At the demo's shapes (50 training sequences of 680 steps, 20 validation sequences of 660,
d_in = d_out = 36, minibatches of 16, Adam), on random data (the time of these operations
does not depend on the values), each way runs whole epochs (forward, loss, backward, Adam,
the validation forward) and reports its best epoch over ``--reps``:

* ``eager``: the training's own loop (``nn.Sequential`` + autograd + ``mse_loss``), as
  ``efb_pin.learning.train`` runs it;
* ``chunked_<C>``: the same minibatch cut into chunks of ``C`` rows, forward and a
  hand-written backward per chunk (``addmm`` + ``tanh_``, ``tanh_backward``, weight
  gradients accumulated with ``addmm_``), so that every activation stays in the core's L2
  cache instead of going to memory; checked against autograd before it is timed
  (``grad_check_rel``: largest relative difference of the gradients of one minibatch);
* ``onednn_fused``: the chunked way with the forward's bias and tanh fused into the product
  (``torch.ops.mkldnn._linear_pointwise``, oneDNN's post-op, what inductor emits on CPU);
* ``compiled``: ``torch.compile`` of the loss (forward + backward through AOTAutograd,
  inductor), with its first epoch (the compilation) timed apart as ``compile_s``.

Every way but ``eager`` sums in another order, so it would train other bits: these are
measurements of what is possible, not training options. ``floor_epoch_ms`` is
``benchmarks/floor.py``'s floor at the same shapes and threads. Name the CPU beside any
number quoted from it; the last line of the output is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).parent))
from bench_demo import cpu_name  # noqa: E402
from floor import mlp_epoch_products, time_products  # noqa: E402

from efb_pin._version import machine_info  # noqa: E402

N_TRAIN, LENGTH, N_VAL, VAL_LENGTH, D_IN, D_OUT, BATCH = 50, 680, 20, 660, 36, 36, 16


def _net() -> nn.Sequential:
    torch.manual_seed(1)
    return nn.Sequential(nn.Linear(D_IN, 200), nn.Tanh(), nn.Linear(200, 200), nn.Tanh(),
                         nn.Linear(200, 200), nn.Tanh(), nn.Linear(200, D_OUT))


def _data():
    g = torch.Generator().manual_seed(0)
    return (torch.randn(N_TRAIN, LENGTH, D_IN, generator=g),
            torch.randn(N_TRAIN, LENGTH, D_OUT, generator=g),
            torch.randn(N_VAL * VAL_LENGTH, D_IN, generator=g))


def _linears(net):
    return [m for m in net if isinstance(m, nn.Linear)]


def _fwd_tanh_addmm(h, w, b):
    return torch.addmm(b, h, w.t()).tanh_()


def _fwd_tanh_onednn(h, w, b):
    return torch.ops.mkldnn._linear_pointwise(h, w, b, "tanh", [], "")


def chunk_gradients(x, t, ws, bs, chunk, fwd_tanh=_fwd_tanh_addmm):
    """Gradients of ``mse_loss(net(x), t)`` (x (R, d_in), t (R, d_out)) for the 4-layer tanh
    MLP with weights ``ws`` and biases ``bs``, chunk by chunk of ``chunk`` rows; returns
    ``(loss, [dW], [db])``."""
    rows = x.shape[0]
    scale = 2.0 / (rows * t.shape[1])
    gw = [torch.zeros_like(w) for w in ws]
    gb = [torch.zeros_like(b) for b in bs]
    loss = torch.zeros(())
    with torch.no_grad():
        for c0 in range(0, rows, chunk):
            hs = [x[c0:c0 + chunk]]
            for i in range(3):
                hs.append(fwd_tanh(hs[-1], ws[i], bs[i]))
            g = torch.addmm(bs[3], hs[-1], ws[3].t()).sub_(t[c0:c0 + chunk])
            loss += g.pow(2).sum()
            g.mul_(scale)
            for i in (3, 2, 1, 0):
                gw[i].addmm_(g.t(), hs[i])
                gb[i].add_(g.sum(0))
                if i:
                    g = torch.ops.aten.tanh_backward(g.mm(ws[i]), hs[i])
    return loss / (rows * t.shape[1]), gw, gb


def grad_check(chunk: int, fwd_tanh) -> float:
    """Largest relative difference between the chunked gradients and autograd's, one
    minibatch of 16 sequences."""
    x, t, _ = _data()
    x, t = x[:BATCH].reshape(-1, D_IN), t[:BATCH].reshape(-1, D_OUT)
    net = _net()
    nn.functional.mse_loss(net(x), t).backward()
    lins = _linears(net)
    _, gw, gb = chunk_gradients(x, t, [m.weight.detach() for m in lins],
                                [m.bias.detach() for m in lins], chunk, fwd_tanh)
    worst = 0.0
    for m, a, c in zip(lins, gw, gb):
        for ref, got in ((m.weight.grad, a), (m.bias.grad, c)):
            worst = max(worst, float((got - ref).abs().max() / ref.abs().max()))
    return worst


def _epoch_runner(way: str, chunk: int = 1024):
    """A function running one epoch of ``way`` (its own net, optimiser and data)."""
    x_all, t_all, vx = _data()
    net = _net()
    opt = torch.optim.Adam(net.parameters(), lr=1e-4)
    gen = torch.Generator().manual_seed(0)
    lins = _linears(net)
    if way == "compiled":
        loss_of = torch.compile(lambda x, t: nn.functional.mse_loss(net(x), t))
        val_of = torch.compile(lambda x: net(x))
    fwd_tanh = _fwd_tanh_onednn if way == "onednn_fused" else _fwd_tanh_addmm

    def epoch():
        perm = torch.randperm(N_TRAIN, generator=gen)
        for s in range(0, N_TRAIN, BATCH):
            idx = perm[s:s + BATCH]
            x, t = x_all[idx], t_all[idx]
            if way in ("eager", "compiled"):
                loss = (nn.functional.mse_loss(net(x), t) if way == "eager"
                        else loss_of(x, t))
                opt.zero_grad(set_to_none=True)
                loss.backward()
            else:
                _, gw, gb = chunk_gradients(
                    x.reshape(-1, D_IN), t.reshape(-1, D_OUT),
                    [m.weight.detach() for m in lins], [m.bias.detach() for m in lins],
                    chunk, fwd_tanh)
                for m, a, c in zip(lins, gw, gb):
                    m.weight.grad, m.bias.grad = a, c
            opt.step()
        with torch.no_grad():
            if way == "compiled":
                val_of(vx)
            elif way == "eager":
                net(vx)
            else:  # the validation forward chunked the same way
                ws, bs = [m.weight for m in lins], [m.bias for m in lins]
                for c0 in range(0, vx.shape[0], chunk):
                    h = vx[c0:c0 + chunk]
                    for i in range(3):
                        h = fwd_tanh(h, ws[i], bs[i])
                    torch.addmm(bs[3], h, ws[3].t())
    return epoch


def best_epochs_ms(runners: dict, reps: int) -> tuple[dict, dict]:
    """``({way: best epoch ms}, {way: seconds of its first epoch})``. The ways take turns,
    one epoch each per round, so that a slow spell of a shared machine falls on all of them
    alike (the VM this was written on varies by +-15 % from minute to minute)."""
    first, best = {}, {w: math.inf for w in runners}
    for way, epoch in runners.items():
        t0 = time.perf_counter()
        epoch()
        first[way] = time.perf_counter() - t0
    for _ in range(reps):
        for way, epoch in runners.items():
            t0 = time.perf_counter()
            epoch()
            best[way] = min(best[way], time.perf_counter() - t0)
    return {w: b * 1e3 for w, b in best.items()}, first


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--threads", type=int, default=2, help="torch threads (the demo: 2)")
    p.add_argument("--reps", type=int, default=8, help="timed epochs per way (best kept)")
    p.add_argument("--chunks", default="512,1024,2048", help="chunk sizes in rows")
    p.add_argument("--no-compile", action="store_true", help="skip torch.compile")
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    chunks = [int(c) for c in a.chunks.split(",")]
    prods = mlp_epoch_products(_net(), N_TRAIN, LENGTH, N_VAL, VAL_LENGTH, BATCH)
    floor_ms = time_products(prods, a.threads) * 1e3
    checks = {f"chunked_{c}": grad_check(c, _fwd_tanh_addmm) for c in chunks}
    checks["onednn_fused"] = grad_check(1024, _fwd_tanh_onednn)
    runners = {"eager": _epoch_runner("eager")}
    runners.update({f"chunked_{c}": _epoch_runner("chunked", c) for c in chunks})
    runners["onednn_fused"] = _epoch_runner("onednn_fused", 1024)
    if not a.no_compile:
        runners["compiled"] = _epoch_runner("compiled")
    ways, first = best_epochs_ms(runners, a.reps)
    compile_s = first.get("compiled")
    for name, ms in ways.items():
        print(f"{name:>14}: {ms:7.1f} ms/epoch = {ms / floor_ms:.2f}x the floor "
              f"({floor_ms:.1f} ms)", file=sys.stderr)
    bad = {k: v for k, v in checks.items() if not v < 1e-4}
    if bad:
        print(f"gradient check failed: {bad}", file=sys.stderr)
    print(json.dumps({
        "bench": "epoch_alternatives", "cpu": cpu_name(),
        "torch_capability": torch.backends.cpu.get_cpu_capability(),
        "threads": a.threads, "reps": a.reps, "floor_epoch_ms": round(floor_ms, 2),
        "epoch_ms": {k: round(v, 2) for k, v in ways.items()},
        "over_floor": {k: round(v / floor_ms, 3) for k, v in ways.items()},
        "grad_check_rel": {k: float(f"{v:.2e}") for k, v in checks.items()},
        "compile_s": None if compile_s is None else round(compile_s, 1),
        "machine": machine_info(), "load_average": round(os.getloadavg()[0], 2),
    }))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
