"""Per-call latency of the lower layer under onnxruntime and under torch, on one thread,
against the budgets of a real-time loop: 20 ms per network step, 2 ms per control tick.

    python benchmarks/bench_onnx.py [--calls 2000] [--repeat 5] [--checkpoint RUN]

What is timed, in one process, for the MLP and the LSTM of the paper's sizes (upper content
``theta,dtheta,tau``: 36 inputs, 36 outputs; untrained networks unless ``--checkpoint`` names
one, which costs the same per call):

* ``torch``: :meth:`efb_pin.learning.lower_layer.LowerLayer.step`, one sample in physical
  units, the call the runtime makes (the normaliser in numpy, the network in torch);
* ``onnxruntime``: :meth:`efb_pin.learning.onnx.OnnxLowerLayer.step` on the exported file,
  the same call (normaliser folded into the graph);
* ``onnxruntime_bare``: ``InferenceSession.run`` alone on preallocated inputs, what a C++
  controller's call costs at least (no Python argument checks around it).

Each figure is the median and the 99th percentile of ``--calls`` calls, best of ``--repeat``
rounds (the least disturbed by other processes), in microseconds; both backends run on one
intra-op thread. The last line of the output is one line of JSON with the figures, the CPU
(:func:`efb_pin._version.machine_info`) and the load average.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core: what a real-time loop gives its network

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from efb_pin._version import machine_info  # noqa: E402
from efb_pin.learning import LowerLayer, Normalizer, load_lower_layer, make_model  # noqa: E402
from efb_pin.learning.onnx import OnnxLowerLayer, onnx_bytes  # noqa: E402

NETWORK_STEP_US = 20_000.0  # 20 ms: one network step
TICK_US = 2_000.0  # 2 ms: one control tick


def untrained(kind: str) -> LowerLayer:
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    norm = Normalizer(f_mean=rng.normal(size=18), f_std=rng.uniform(0.5, 2, 18),
                      l_mean=rng.normal(size=18), l_std=rng.uniform(0.5, 2, 18))
    return LowerLayer(make_model(kind, 36), norm, "theta,dtheta,tau")


def time_calls(call, calls: int, repeat: int) -> dict:
    best = None
    for _ in range(repeat):
        t = np.empty(calls)
        for i in range(calls):
            t0 = time.perf_counter_ns()
            call()
            t[i] = time.perf_counter_ns() - t0
        t /= 1e3  # [us]
        got = {"median_us": float(np.median(t)), "p99_us": float(np.percentile(t, 99))}
        if best is None or got["median_us"] < best["median_us"]:
            best = got
    return {k: round(v, 2) for k, v in best.items()}


def bench(lower: LowerLayer, calls: int, repeat: int) -> dict:
    ort_lower = OnnxLowerLayer(onnx_bytes(lower), threads=1)
    rng = np.random.default_rng(1)
    f = lower.normalizer.f_mean + rng.normal(size=18) * lower.normalizer.f_std
    u = f.copy()
    out = {}
    for name, layer in (("torch", lower), ("onnxruntime", ort_lower)):
        layer.reset()
        for _ in range(50):  # warm-up: first-call allocations, kernel selection
            layer.step(f, u)
        out[name] = time_calls(lambda layer=layer: layer.step(f, u), calls, repeat)
    feeds = {"f_k": f[None].copy(), "f_upper": u[None].copy()}
    if lower.kind == "lstm":
        m = lower.model
        feeds |= {n: np.zeros((m.layers, 1, m.hidden), np.float32) for n in ("h_in", "c_in")}
    session = ort_lower.session
    for _ in range(50):
        session.run(None, feeds)
    out["onnxruntime_bare"] = time_calls(lambda: session.run(None, feeds), calls, repeat)
    # the same answer from both (float32 rounding apart), or the timing means nothing
    lower.reset()
    ort_lower.reset()
    a, b = lower.step(f, u), ort_lower.step(f, u)
    out["max_abs_diff"] = float(max(np.abs(a[0] - b[0]).max(), np.abs(a[1] - b[1]).max()))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--calls", type=int, default=2000)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--checkpoint", default=None, help="a trained run folder (default: untrained)")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    import onnxruntime

    info = machine_info()
    print(f"CPU {info.get('cpu_model')}, torch {torch.__version__} (1 thread), onnxruntime "
          f"{onnxruntime.__version__} (1 intra-op thread), load {os.getloadavg()[0]:.2f}")
    res = {}
    for kind in ("mlp", "lstm"):
        if args.checkpoint:
            lower = load_lower_layer(args.checkpoint)
            if lower.kind != kind:
                continue
        else:
            lower = untrained(kind)
        r = res[kind] = bench(lower, args.calls, args.repeat)
        for name in ("torch", "onnxruntime", "onnxruntime_bare"):
            m, q = r[name]["median_us"], r[name]["p99_us"]
            print(f"{kind:4s} {name:17s} median {m:8.1f} us  p99 {q:8.1f} us   "
                  f"{100 * m / NETWORK_STEP_US:5.2f} % of a 20 ms network step, "
                  f"{100 * m / TICK_US:5.1f} % of a 2 ms tick")
        print(f"{kind:4s} torch / onnxruntime: {r['torch']['median_us'] / r['onnxruntime']['median_us']:.2f}x"
              f"   max |torch - onnxruntime| {r['max_abs_diff']:.1e}")
    print(json.dumps({
        "bench": "onnx", "calls": args.calls, "repeat": args.repeat,
        "trained": bool(args.checkpoint), "network_step_us": NETWORK_STEP_US, "tick_us": TICK_US,
        **{kind: r for kind, r in res.items()},
        "cpu_model": info.get("cpu_model"), "torch_cpu_capability": info.get("torch_cpu_capability"),
        "torch": torch.__version__, "onnxruntime": onnxruntime.__version__,
        "load_average": round(os.getloadavg()[0], 2),
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
