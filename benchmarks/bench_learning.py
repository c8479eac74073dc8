"""Speed of learning and of the runtime: the paper's MLP recipe against a bare training loop,
the LSTM's epoch, and one autonomous trial.

    python benchmarks/bench_learning.py [--epochs 1000] [--lstm-epochs 3] [--threads N]

Everything is measured in one run, on the 'A' data of ``efb_pin.study.demonstrations('A', 7, 0)``
(5 training and 2 validation demonstrations; collected once, then read from the cache):

* the MLP recipe: ``train_lower_layer`` with the paper's settings for ``--epochs`` epochs
  (data set-up, input noise, shuffling, validation, checkpoints, loss plot), into a
  temporary folder;
* the bare loop: the same MLP, the same batch shapes, MSE, Adam and the same number of
  optimisation steps on random tensors, with nothing else (no data pipeline, validation or
  checkpointing): what any implementation of the recipe pays;
* the LSTM recipe for ``--lstm-epochs`` epochs, reported per epoch (data set-up excluded);
* one autonomous trial (``run_autonomous``) replaying the 'A' upper-layer recording with
  the MLP just trained, and its real-time factor (simulated time / wall time).

Targets: the MLP recipe (1000 epochs) in under 2 min on 2 cores, and at most 1.5x the bare
loop. With fewer epochs the recipe's time is projected linearly to 1000 epochs (its one-off
costs, data set-up and the loss plot, then weigh more than they would). Torch's
thread count is printed: on a machine where another process keeps a core busy, two OpenMP
threads can be several times slower than one (try ``--threads 1``).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from efb_pin import study
from efb_pin.learning import (
    Recipe,
    build_dataset,
    make_model,
    split_demonstrations,
    train_lower_layer,
)
from efb_pin.evaluation.trials import trial_metrics
from efb_pin.hierarchy.runtime import RunSettings, run_autonomous

TARGET_MLP_SECONDS = 120.0  # 1000 epochs, 2 cores
TARGET_BARE_RATIO = 1.5
PAPER_EPOCHS = 1000
UPPER = "theta,dtheta,tau"


def bare_loop(n: int, length: int, d_in: int, d_out: int, recipe: Recipe) -> tuple[float, int]:
    """Wall time of ``recipe.epochs`` passes of forward, backward and Adam steps over random
    tensors shaped like the training set (n sequences of ``length`` steps, minibatches of
    ``recipe.batch_size``), and the number of optimisation steps taken."""
    torch.manual_seed(0)
    net = make_model("mlp", d_in, d_out)
    net.train()
    opt = torch.optim.Adam(net.parameters(), lr=recipe.lr)
    x = torch.randn(n, length, d_in)
    y = torch.randn(n, length, d_out)
    bs = recipe.batch_size
    steps = 0
    prev_det = torch.are_deterministic_algorithms_enabled()
    prev_warn = torch.is_deterministic_algorithms_warn_only_enabled()
    torch.use_deterministic_algorithms(True, warn_only=True)  # as the recipe runs
    try:
        t0 = time.perf_counter()
        for _ in range(recipe.epochs):
            for start in range(0, n, bs):
                pred, _ = net(x[start : start + bs])
                loss = nn.functional.mse_loss(pred, y[start : start + bs])
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                steps += 1
        wall = time.perf_counter() - t0
    finally:
        torch.use_deterministic_algorithms(prev_det, warn_only=prev_warn)
    assert math.isfinite(float(loss.detach()))
    return wall, steps


def timed_trial(lower, upper, seed: int = 1000):
    t0 = time.perf_counter()
    run = run_autonomous(lower, upper, RunSettings(), seed=seed)
    return run, time.perf_counter() - t0


def verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--epochs", type=int, default=PAPER_EPOCHS,
                        help=f"MLP epochs (the paper: {PAPER_EPOCHS})")
    parser.add_argument("--lstm-epochs", type=int, default=3, help="LSTM epochs to time")
    parser.add_argument("--threads", type=int, default=None,
                        help="torch intra-op threads (default: torch's own choice)")
    args = parser.parse_args(argv)
    if args.epochs < 1 or args.lstm_epochs < 1:
        parser.error("--epochs and --lstm-epochs must be >= 1")
    if args.threads is not None:
        if args.threads < 1:
            parser.error("--threads must be >= 1")
        torch.set_num_threads(args.threads)

    threads = torch.get_num_threads()
    print(f"python {platform.python_version()}, torch {torch.__version__}, numpy {np.__version__}, "
          f"{platform.machine()}, {os.cpu_count()} CPUs")
    print(f"torch threads: {threads} (intra-op), {torch.get_num_interop_threads()} (inter-op)")
    if hasattr(os, "getloadavg"):
        print("load average at start: " + ", ".join(f"{v:.2f}" for v in os.getloadavg()))

    t0 = time.perf_counter()
    demos = study.demonstrations("A", 7, 0)
    train, val = split_demonstrations(demos)
    upper = study.upper_recording("A")
    print(f"data: {len(demos)} 'A' demonstrations (5 train / 2 validation) and the 'A' upper "
          f"recording, ready in {time.perf_counter() - t0:.1f} s (cached after the first run)")

    t0 = time.perf_counter()
    tr, _, _ = build_dataset(train, val, UPPER)
    setup_wall = time.perf_counter() - t0
    n, length, d_in = tr.inputs.shape
    d_out = tr.d_out

    mlp_recipe = Recipe(epochs=args.epochs)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        t0 = time.perf_counter()
        res = train_lower_layer(train, val, "mlp", UPPER, recipe=mlp_recipe, out_dir=out / "mlp",
                                progress=False)
        mlp_wall = time.perf_counter() - t0
        bare_wall, steps = bare_loop(n, length, d_in, d_out, mlp_recipe)

        lstm_recipe = Recipe(epochs=args.lstm_epochs)
        t0 = time.perf_counter()
        train_lower_layer(train, val, "lstm", UPPER, recipe=lstm_recipe, out_dir=out / "lstm",
                          progress=False)
        lstm_wall = time.perf_counter() - t0
    lstm_epoch = max(lstm_wall - setup_wall, 0.0) / args.lstm_epochs

    lower = res.lower_layer()
    run, trial_wall = timed_trial(lower, upper)
    sim = len(upper) * upper.dt
    metrics = trial_metrics(run, upper)
    one_thread = None
    if threads > 1:
        torch.set_num_threads(1)
        try:
            one_thread = timed_trial(lower, upper)[1]
        finally:
            torch.set_num_threads(threads)

    per_epoch = mlp_wall / args.epochs
    projected = mlp_wall * PAPER_EPOCHS / args.epochs
    ratio = mlp_wall / bare_wall
    batches = math.ceil(n / mlp_recipe.batch_size)
    print(f"\ntraining set: {n} sequences x {length} steps x {d_in} inputs -> {d_out} outputs, "
          f"batch {mlp_recipe.batch_size} ({batches} steps/epoch); data set-up {setup_wall:.2f} s")
    print(f"MLP recipe, {args.epochs} epochs        {mlp_wall:8.2f} s  "
          f"({1000 * per_epoch:.1f} ms/epoch, best epoch {res.best_epoch}, "
          f"val loss {res.best_val_loss:.4f})")
    print(f"bare loop, {steps} steps           {bare_wall:8.2f} s  "
          f"({1000 * bare_wall / steps:.1f} ms/step)")
    print(f"LSTM recipe, {args.lstm_epochs} epochs        {lstm_wall:8.2f} s  "
          f"({lstm_epoch:.2f} s/epoch without set-up; {PAPER_EPOCHS} epochs ~ "
          f"{lstm_epoch * PAPER_EPOCHS / 60:.0f} min)")
    print(f"autonomous trial ('A', {len(upper)} steps = {sim:.2f} s simulated)  "
          f"{trial_wall:6.2f} s  real-time factor {sim / trial_wall:.2f}  "
          f"(IoU 2 mm {metrics['iou_2mm']:.3f}, {'diverged' if run.diverged else 'no divergence'})")
    if one_thread is not None:
        print(f"  the same trial on 1 torch thread            {one_thread:6.2f} s  "
              f"real-time factor {sim / one_thread:.2f}")

    scale = "" if args.epochs == PAPER_EPOCHS else f" (projected from {args.epochs} epochs)"
    print(f"\nMLP recipe, {PAPER_EPOCHS} epochs: {projected:7.1f} s{scale}   target < "
          f"{TARGET_MLP_SECONDS:.0f} s on 2 cores: {verdict(projected < TARGET_MLP_SECONDS)}"
          + ("" if threads == 2 else f"  [measured with {threads} torch threads]"))
    print(f"MLP recipe / bare loop:  {ratio:5.2f}   target <= {TARGET_BARE_RATIO}: "
          f"{verdict(ratio <= TARGET_BARE_RATIO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
