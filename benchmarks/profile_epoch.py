"""Where one epoch of the paper's MLP recipe spends its time, by operation, against its floor.

    python benchmarks/profile_epoch.py [--epochs 20] [--threads 2]

On the 'A' data of ``efb_pin.study.demonstrations('A', 7, 0)`` (5 training and 2 validation
demonstrations, as the demo and ``bench_learning.py`` use), in one run:

* ``epoch_ms``: ``train_lower_layer`` with the paper's recipe for ``--epochs`` epochs, no run
  folder, unprofiled: wall time per epoch;
* ``floor_epoch_ms``: the epoch's matrix products each timed alone at the recipe's shapes
  (``benchmarks/floor.py``, the issue-16 floor);
* ``ops_ms``: the same training again under ``torch.profiler``, self CPU time per epoch of
  each operation group — the products (``aten::mm``/``aten::addmm``), ``tanh`` and its
  derivative, ``copy_`` (``addmm`` first copies the broadcast bias into its output, then adds
  the product to it: one pass over every (rows, 200) activation), the bias gradients' sums,
  the input noise, the minibatch gathers, Adam, and the rest. The profiler adds its own
  overhead, so ``ops_share`` (fractions of the profiled total) is the figure to read;
  ``products_in_loop_over_floor`` says how much slower the products run inside the training
  than timed alone (cold caches: every activation of a minibatch is 16 x 680 x 200 floats).

Name the CPU beside any number quoted from it; the last line of the output is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import torch

from efb_pin import study
from efb_pin._version import machine_info
from efb_pin.learning import Recipe, build_dataset, make_model, split_demonstrations, train_lower_layer

sys.path.insert(0, str(Path(__file__).parent))
from bench_demo import cpu_name  # noqa: E402
from floor import mlp_epoch_floor  # noqa: E402

UPPER = "theta,dtheta,tau"
#: operation groups: profiler op name -> group
GROUPS = {
    "aten::mm": "products", "aten::addmm": "products",
    "aten::tanh": "tanh", "aten::tanh_backward": "tanh_backward",
    "aten::copy_": "bias_copy", "aten::sum": "bias_grad_sum",
    "aten::normal_": "input_noise", "aten::index": "minibatch_gather",
    "aten::mse_loss": "loss", "aten::mse_loss_backward": "loss",
}
ADAM_OPS = ("aten::lerp_", "aten::mul_", "aten::addcmul_", "aten::sqrt", "aten::div",
            "aten::add_", "aten::addcdiv_", "aten::div_")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--epochs", type=int, default=20, help="epochs per measurement")
    p.add_argument("--threads", type=int, default=2, help="torch threads (the demo: 2)")
    a = p.parse_args(argv)
    if a.epochs < 2 or a.threads < 1:
        p.error(f"--epochs {a.epochs} must be >= 2 and --threads {a.threads} >= 1")
    torch.set_num_threads(a.threads)
    demos = study.demonstrations("A", 7, 0, progress=False)
    train_demos, val_demos = split_demonstrations(demos, 5, 2)
    recipe = replace(Recipe(), epochs=a.epochs)
    train, val, _ = build_dataset(train_demos, val_demos, UPPER, recipe)
    net = make_model("mlp", train.d_in, train.d_out)
    floor = mlp_epoch_floor(net, train, val, recipe.batch_size, a.threads)

    def training():
        return train_lower_layer(train_demos, val_demos, "mlp", UPPER, recipe, seed=0,
                                 progress=False, threads=a.threads)

    training()  # warm-up: imports, first allocations
    t0 = time.perf_counter()
    training()
    epoch_ms = (time.perf_counter() - t0) / a.epochs * 1000

    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        training()
    groups: dict[str, float] = {}
    for ev in prof.key_averages():
        name = GROUPS.get(ev.key, "adam" if ev.key in ADAM_OPS else None)
        if name is None:
            name = "other"
        groups[name] = groups.get(name, 0.0) + ev.self_cpu_time_total / 1000 / a.epochs
    total = sum(groups.values())
    ops_ms = {k: round(v, 2) for k, v in sorted(groups.items(), key=lambda kv: -kv[1])}
    out = {
        "bench": "profile_epoch", "cpu": cpu_name(),
        "torch_capability": torch.backends.cpu.get_cpu_capability(), "threads": a.threads,
        "epochs": a.epochs, "epoch_ms": round(epoch_ms, 1),
        "floor_epoch_ms": round(floor["seconds"] * 1000, 1),
        "epoch_over_floor": round(epoch_ms / (floor["seconds"] * 1000), 2),
        "ops_ms": ops_ms, "ops_share": {k: round(v / total, 3) for k, v in ops_ms.items()},
        "products_in_loop_over_floor": round(groups.get("products", 0.0) / (floor["seconds"] * 1000), 2),
        "train_shape": list(train.inputs.shape), "val_shape": list(val.inputs.shape),
        "machine": machine_info(),
    }
    try:
        import os
        out["load_average"] = round(os.getloadavg()[0], 2)
    except OSError:
        pass
    for k, v in ops_ms.items():
        print(f"{k:>18s} {v:8.2f} ms/epoch  ({v / total:5.1%})")
    print(f"epoch {epoch_ms:.1f} ms, floor {floor['seconds'] * 1000:.1f} ms "
          f"({out['epoch_over_floor']}x) on {out['cpu']}, {a.threads} threads")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
