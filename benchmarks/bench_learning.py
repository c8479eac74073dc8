"""Speed of learning: the paper's MLP recipe in float32 and in bfloat16 against its FLOP floor,
the bare training loop, the LSTM's epoch, and one autonomous trial.

    python benchmarks/bench_learning.py [--epochs 100] [--lstm-epochs 1] [--threads N] [--iou]

Everything is measured in one run, on the 'A' data of ``efb_pin.study.demonstrations('A', 7, 0)``
(5 training and 2 validation demonstrations; collected once, then read from the store):

* matrix-multiply rates, measured first: float32 and bfloat16 (``torch.matmul``) on the
  recipe's hidden-layer product, (batch x steps, 200) x (200, 200), and on 1024³;
* the recipe's FLOPs: per sequence step, forward 2·Σ in·out over the four layers, backward
  the weight gradients (2·Σ in·out) and the input gradients of all but the first layer; times
  the padded steps of an epoch, plus the validation forward pass, times the epochs. Its floor
  in each precision is FLOPs / that precision's rate on the hidden-layer product;
* the MLP recipe, ``train_lower_layer`` with the paper's settings for ``--epochs`` epochs
  (data set-up, input noise, shuffling, validation, checkpoints, loss plot), in
  ``precision="float32"`` and ``precision="bfloat16"`` (CPU autocast), seed 0: wall time,
  wall / floor, the speed-up, and the best validation loss of each;
* the floor at the recipe's own shapes (``benchmarks/floor.py``): every matrix product of an
  epoch timed alone as autograd calls it, summed; ``epoch_over_floor`` in the JSON line is the
  float32 recipe's epoch over it (the issue-16 figure; 1.0 would be an epoch of nothing but
  its products at the BLAS's own speed);
* the bare loop: the same MLP, batch shapes, MSE, Adam and number of steps on random
  tensors, nothing else (float32);
* the LSTM recipe for ``--lstm-epochs`` epochs in each precision, per epoch;
* one autonomous trial (``run_autonomous``) of the float32 MLP on the 'A' upper recording;
* N networks together against N alone (``--together N``, 3 by default, the seeds of one study
  cell): the MLP (``--together-epochs`` epochs) and the LSTM (``--lstm-epochs``), each trained
  N times alone (``train_lower_layer``, seeds 0..N-1) and once as N together
  (``efb_pin.learning.batched.train_lower_layers``), on 1 and on 2 torch threads, alone and
  together interleaved twice in the same run (the best of the two of each: a load that comes
  and goes moves both alike), per network and epoch, and the speed-up alone / together;
* the LSTM epoch's floor at the recipe's own shapes (``benchmarks/floor.py``,
  ``lstm_epoch_floor``: its FLOPs at the matmul rates of its own products, 1 thread) and the
  alone and together epochs over it;
* with ``--iou``: the float32 recipe again with seeds 1 and 2 (the seed-to-seed spread), and
  the 'A' and '4' IoU (2 mm pen, mean of ``--trials`` trials, ``run_batch``) of every model:
  does bfloat16's IoU differ from its float32 twin (seed 0) by less than the float32 seeds'
  spread (max - min)? With ``--store`` the float32 models of
  seeds 0-2 are the study store's (trained there with this recipe; nothing float32 is
  trained or timed here), so that the paper's 1000 epochs cost one bfloat16 training.

On a CPU without bfloat16 hardware (no AVX-512 BF16, no AMX: an AMD Zen 2, most laptops)
only float32 is measured: bfloat16 there runs 15x slower than float32, not faster.

Targets: bfloat16 MLP recipe >= 1.7x faster than float32, its best validation loss within 3 %
of float32's, its IoU within the seed-to-seed spread. With fewer than the paper's 1000 epochs
the comparison is of that shorter recipe. The last line of the output is one line of JSON.
"""

from __future__ import annotations

import argparse
import json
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
from efb_pin.evaluation.trials import trial_metrics
from efb_pin.hierarchy.runtime import run_autonomous, run_batch
from efb_pin.run_settings import RunSettings
from efb_pin.learning import (
    Recipe,
    build_dataset,
    make_model,
    split_demonstrations,
    train_lower_layer,
)
from efb_pin.learning.batched import train_lower_layers
from efb_pin.learning.train import bfloat16_supported

sys.path.insert(0, str(Path(__file__).parent))
from bench_demo import cpu_name  # noqa: E402
from floor import lstm_epoch_floor, mlp_epoch_floor  # noqa: E402

TARGET_SPEEDUP = 1.7
TARGET_LOSS_REL = 0.03
PAPER_EPOCHS = 1000
UPPER = "theta,dtheta,tau"


def matmul_rate(dtype: torch.dtype, m: int, k: int, n: int, seconds: float = 0.5) -> float:
    """FLOP/s of ``(m, k) @ (k, n)`` in ``dtype`` (best of repeated timings over ``seconds``)."""
    a, b = torch.randn(m, k).to(dtype), torch.randn(k, n).to(dtype)
    a @ b
    best, end = math.inf, time.perf_counter() + seconds
    reps = max(1, int(2e8 / (2 * m * k * n)))
    while time.perf_counter() < end:
        t0 = time.perf_counter()
        for _ in range(reps):
            a @ b
        best = min(best, (time.perf_counter() - t0) / reps)
    return 2 * m * k * n / best


def mlp_flops(net: nn.Module, train_steps: int, val_steps: int) -> float:
    """FLOPs of one epoch of the MLP recipe: training steps forward + backward, validation
    forward (see the module docstring)."""
    layers = [m for m in net.modules() if isinstance(m, nn.Linear)]
    fwd = sum(2 * m.in_features * m.out_features for m in layers)
    bwd = fwd + sum(2 * m.in_features * m.out_features for m in layers[1:])
    return train_steps * (fwd + bwd) + val_steps * fwd


def bare_loop(n: int, length: int, d_in: int, d_out: int, recipe: Recipe) -> tuple[float, int]:
    """Wall time of ``recipe.epochs`` passes of forward, backward and Adam steps over random
    tensors shaped like the training set, and the number of optimisation steps taken."""
    torch.manual_seed(0)
    net = make_model("mlp", d_in, d_out)
    net.train()
    opt = torch.optim.Adam(net.parameters(), lr=recipe.lr)
    x, y = torch.randn(n, length, d_in), torch.randn(n, length, d_out)
    bs, steps = recipe.batch_size, 0
    prev = torch.are_deterministic_algorithms_enabled(), torch.is_deterministic_algorithms_warn_only_enabled()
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
        torch.use_deterministic_algorithms(prev[0], warn_only=prev[1])
    return wall, steps


def train(train_demos, val_demos, kind: str, epochs: int, precision: str, seed: int, out: Path):
    t0 = time.perf_counter()
    res = train_lower_layer(train_demos, val_demos, kind, UPPER, recipe=Recipe(epochs=epochs),
                            seed=seed, out_dir=out / f"{kind}_{precision}_{seed}", progress=False,
                            precision=precision)
    return res, time.perf_counter() - t0


def together_vs_alone(train_demos, val_demos, kind: str, epochs: int, n: int, threads: int,
                      rounds: int = 2) -> dict:
    """Seconds per network and epoch of ``n`` networks (seeds 0..n-1) trained alone one after
    another and trained together, on ``threads`` threads, interleaved ``rounds`` times (best
    of each), and the speed-up alone / together. Nothing is written."""
    recipe, seeds = Recipe(epochs=epochs), list(range(n))
    alone, together = [], []
    for _ in range(rounds):
        t0 = time.perf_counter()
        for seed in seeds:
            train_lower_layer(train_demos, val_demos, kind, UPPER, recipe, seed=seed,
                              progress=False, threads=threads)
        alone.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        train_lower_layers(train_demos, val_demos, kind, UPPER, recipe, seeds, progress=False,
                           threads=threads)
        together.append(time.perf_counter() - t0)
    a, t = min(alone) / (n * epochs), min(together) / (n * epochs)
    return {"alone_s": round(a, 4), "together_s": round(t, 4), "speedup": round(a / t, 2)}


def iou(lower, upper, trials: int) -> float:
    runs = run_batch(lower, upper, RunSettings(), list(range(trials)))
    return float(np.mean([trial_metrics(r, upper)["iou_2mm"] for r in runs]))


def verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--epochs", type=int, default=100,
                        help=f"MLP epochs (the paper: {PAPER_EPOCHS})")
    parser.add_argument("--lstm-epochs", type=int, default=1, help="LSTM epochs to time")
    parser.add_argument("--threads", type=int, default=None,
                        help="torch intra-op threads (default: torch's own choice)")
    parser.add_argument("--iou", action="store_true",
                        help="also the seed-to-seed spread and the 'A' and '4' IoU")
    parser.add_argument("--trials", type=int, default=5, help="trials per IoU (with --iou)")
    parser.add_argument("--together", type=int, default=3,
                        help="networks trained together against alone (0: skip)")
    parser.add_argument("--together-epochs", type=int, default=5,
                        help="MLP epochs of the together/alone comparison")
    parser.add_argument("--store", action="store_true",
                        help="with --iou: the float32 models of seeds 0-2 from the study store")
    args = parser.parse_args(argv)
    if min(args.epochs, args.lstm_epochs, args.trials, args.together_epochs) < 1:
        parser.error("--epochs, --lstm-epochs, --together-epochs and --trials must be >= 1")
    if args.together < 0 or args.together == 1:
        parser.error("--together must be 0 (skip) or >= 2")
    if args.threads is not None:
        if args.threads < 1:
            parser.error("--threads must be >= 1")
        torch.set_num_threads(args.threads)
    bf16 = bfloat16_supported()
    if not bf16 and (args.store or args.iou):
        print("this CPU does not multiply bfloat16 in hardware: --iou/--store compare bfloat16")
        return 1

    threads = torch.get_num_threads()
    print(f"CPU {cpu_name()}, torch capability {torch.backends.cpu.get_cpu_capability()}, "
          f"python {platform.python_version()}, torch {torch.__version__}, numpy {np.__version__}, "
          f"{platform.machine()}, {os.cpu_count()} CPUs, torch threads {threads}, "
          f"load average {os.getloadavg()[0]:.2f}")
    if not bf16:
        print("this CPU does not multiply bfloat16 in hardware (no AVX-512 BF16, no AMX): "
              "float32 only")
    demos = study.demonstrations("A", 7, 0, progress=False)
    train_demos, val_demos = split_demonstrations(demos)
    tr, va, _ = build_dataset(train_demos, val_demos, UPPER)
    n, length, d_in = tr.inputs.shape
    d_out = tr.d_out
    bs = Recipe().batch_size
    rows = bs * length
    precisions = (("float32", torch.float32),) + ((("bfloat16", torch.bfloat16),) if bf16 else ())
    rates = {name: {"hidden": matmul_rate(dt, rows, 200, 200), "1024": matmul_rate(dt, 1024, 1024, 1024)}
             for name, dt in precisions}
    net = make_model("mlp", d_in, d_out)
    flops = mlp_flops(net, n * length, va.inputs.shape[0] * va.inputs.shape[1]) * args.epochs
    floor = {p: flops / rates[p]["hidden"] for p in rates}
    # the stricter floor: the epoch's own products, each timed alone (benchmarks/floor.py)
    own = mlp_epoch_floor(net, tr, va, bs, threads)
    own_floor = own["seconds"] * args.epochs

    if args.store and args.iou:
        return store_comparison(args, demos, train_demos, val_demos, rates, floor, flops)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        mlp = {p: train(train_demos, val_demos, "mlp", args.epochs, p, 0, out) for p in rates}
        bare_wall, steps = bare_loop(n, length, d_in, d_out, Recipe(epochs=args.epochs))
        lstm = {p: train(train_demos, val_demos, "lstm", args.lstm_epochs, p, 0, out)[1] / args.lstm_epochs
                for p in rates}
        together = {}
        if args.together:
            together = {kind: {str(th): together_vs_alone(
                train_demos, val_demos, kind, ep, args.together, th) for th in (1, 2)}
                for kind, ep in (("mlp", args.together_epochs), ("lstm", args.lstm_epochs))}
        lstm_floor = lstm_epoch_floor(make_model("lstm", d_in, d_out), tr, va, bs, 1)
        spread = {}
        if args.iou:
            spread = {s: train(train_demos, val_demos, "mlp", args.epochs, "float32", s, out)[0]
                      for s in (1, 2)}
    lower32 = mlp["float32"][0].lower_layer()
    upper_a = study.upper_recording("A")
    t0 = time.perf_counter()
    run = run_autonomous(lower32, upper_a, RunSettings(), seed=1000)
    trial_wall = time.perf_counter() - t0
    sim = len(upper_a) * upper_a.dt

    wall = {p: mlp[p][1] for p in rates}
    val = {p: mlp[p][0].best_val_loss for p in rates}
    speedup = wall["float32"] / wall["bfloat16"] if bf16 else None
    loss_rel = val["bfloat16"] / val["float32"] - 1.0 if bf16 else None
    print(f"training set: {n} sequences x {length} steps x {d_in} inputs -> {d_out} outputs, "
          f"batch {bs} ({math.ceil(n / bs)} steps/epoch)")
    for p in rates:
        print(f"matmul rate {p:8s}: {rates[p]['hidden'] / 1e9:6.1f} GFLOP/s on ({rows}, 200) x "
              f"(200, 200), {rates[p]['1024'] / 1e9:6.1f} GFLOP/s on 1024^3")
    print(f"MLP recipe, {args.epochs} epochs: {flops / 1e12:.3f} TFLOP")
    for p in rates:
        res = mlp[p][0]
        print(f"  {p:8s} {wall[p]:7.2f} s  ({1000 * wall[p] / args.epochs:.1f} ms/epoch), "
              f"floor {floor[p]:6.2f} s, wall / floor {wall[p] / floor[p]:5.2f}; best epoch "
              f"{res.best_epoch}, val loss {res.best_val_loss:.5f}")
    print(f"floor at the recipe's own shapes (float32, {threads} threads): "
          f"{1000 * own['seconds']:.1f} ms/epoch, {own_floor:.2f} s; epoch / floor "
          f"{wall['float32'] / own_floor:.2f}")
    print(f"bare loop (float32), {steps} steps {bare_wall:7.2f} s  (recipe / bare "
          f"{wall['float32'] / bare_wall:.2f})")
    for p in rates:
        print(f"LSTM recipe, {p:8s} {lstm[p]:6.2f} s/epoch ({PAPER_EPOCHS} epochs ~ "
              f"{lstm[p] * PAPER_EPOCHS / 60:.0f} min)")
    print(f"LSTM epoch floor at the recipe's own shapes (float32, 1 thread): "
          f"{lstm_floor['flops'] / 1e9:.1f} GFLOP in {1000 * lstm_floor['seconds']:.0f} ms "
          f"({lstm_floor['flops'] / lstm_floor['seconds'] / 1e9:.1f} GFLOP/s over its products)")
    for kind, by_threads in together.items():
        for th, r in by_threads.items():
            over = ""
            if kind == "lstm" and th == "1":
                over = (f"; over the floor: alone {r['alone_s'] / lstm_floor['seconds']:.2f}, "
                        f"together {r['together_s'] / lstm_floor['seconds']:.2f}")
            print(f"{kind.upper():4s} {args.together} together vs alone, {th} thread(s): "
                  f"{r['alone_s']:.3f} s alone, {r['together_s']:.3f} s together per network "
                  f"and epoch, speed-up {r['speedup']:.2f}"
                  f"{'' if r['speedup'] > 1 else ' (together is NOT faster)'}{over}")
    print(f"autonomous trial ('A', {len(upper_a)} steps = {sim:.2f} s simulated, float32 MLP) "
          f"{trial_wall:6.2f} s, real-time factor {sim / trial_wall:.2f} "
          f"({'diverged' if run.diverged else 'no divergence'})")
    if bf16:
        print(f"bfloat16 / float32 speed-up {speedup:5.2f}   target >= {TARGET_SPEEDUP}: "
              f"{verdict(speedup >= TARGET_SPEEDUP)}")
        print(f"best val loss, bfloat16 vs float32 {100 * loss_rel:+.2f} %   target within "
              f"{100 * TARGET_LOSS_REL:.0f} %: {verdict(abs(loss_rel) <= TARGET_LOSS_REL)}")
    doc = {"bench": "learning", "cpu": cpu_name(),
           "torch_capability": torch.backends.cpu.get_cpu_capability(),
           "epochs": args.epochs, "threads": threads,
           "epoch_ms": round(1000 * wall["float32"] / args.epochs, 1),
           "floor_epoch_ms": round(1000 * own["seconds"], 1),
           "epoch_over_floor": round(wall["float32"] / own_floor, 2),
           "flops": flops, "matmul_gflops": {p: {k: round(v / 1e9, 1) for k, v in r.items()}
                                            for p, r in rates.items()},
           "wall_s": {p: round(w, 2) for p, w in wall.items()},
           "wall_over_floor": {p: round(wall[p] / floor[p], 2) for p in rates},
           "speedup_bf16": None if speedup is None else round(speedup, 2), "best_val_loss": val,
           "val_loss_rel_bf16": None if loss_rel is None else round(loss_rel, 4),
           "bare_loop_s": round(bare_wall, 2),
           "lstm_s_per_epoch": {p: round(v, 2) for p, v in lstm.items()},
           "trial_rtf": round(sim / trial_wall, 2),
           "lstm_floor_epoch_ms": round(1000 * lstm_floor["seconds"], 1),
           "lstm_flops_epoch": lstm_floor["flops"],
           "together": {"n": args.together, **together} if together else None,
           "lstm_epoch_over_floor": None if not together else {
               k: round(together["lstm"]["1"][f"{k}_s"] / lstm_floor["seconds"], 2)
               for k in ("alone", "together")},
           "load_average": round(os.getloadavg()[0], 2)}
    if args.iou:
        lowers = {"float32 seed 0": lower32, "bfloat16 seed 0": mlp["bfloat16"][0].lower_layer()}
        lowers |= {f"float32 seed {s}": r.lower_layer() for s, r in spread.items()}
        vals = {"float32 seed 0": val["float32"], "bfloat16 seed 0": val["bfloat16"]}
        vals |= {f"float32 seed {s}": r.best_val_loss for s, r in spread.items()}
        doc |= iou_table(lowers, vals, args)
    print(json.dumps(doc))
    return 0


def iou_table(lowers: dict, vals: dict, args) -> dict:
    """The 'A' and '4' IoU of every model, and whether bfloat16's is inside the float32
    seeds' range (printed; returned for the JSON line)."""
    table = {}
    for char in ("A", "4"):
        up = study.upper_recording(char)
        table[char] = {name: iou(lo, up, args.trials) for name, lo in lowers.items()}
    print(f"IoU (2 mm, mean of {args.trials} trials) and best val loss, {args.epochs} epochs:")
    for name in lowers:
        print(f"  {name:16s} 'A' {table['A'][name]:.3f}  '4' {table['4'][name]:.3f}  "
              f"val {vals[name]:.5f}")
    inside, within = {}, {}
    for char in ("A", "4"):
        f32 = [v for k, v in table[char].items() if k.startswith("float32")]
        bf, twin = table[char]["bfloat16 seed 0"], table[char]["float32 seed 0"]
        inside[char] = min(f32) <= bf <= max(f32)
        # the verdict: bfloat16 differs from its float32 twin (same seed) by less than the
        # float32 seeds differ among themselves
        within[char] = abs(bf - twin) <= max(f32) - min(f32)
        print(f"  '{char}': bfloat16 - float32 (seed 0) {bf - twin:+.3f}, float32 seed-to-seed "
              f"spread {max(f32) - min(f32):.3f} (range [{min(f32):.3f}, {max(f32):.3f}], "
              f"bfloat16 {'inside' if inside[char] else 'outside'} it)   target within the "
              f"spread: {verdict(within[char])}")
    f32 = [v for k, v in vals.items() if k.startswith("float32")]
    rel = vals["bfloat16 seed 0"] / vals["float32 seed 0"] - 1.0
    print(f"  best val loss: bfloat16 {vals['bfloat16 seed 0']:.5f}, float32 seeds "
          f"[{min(f32):.5f}, {max(f32):.5f}]; bfloat16 vs float32 seed 0 {100 * rel:+.2f} %   "
          f"target within {100 * TARGET_LOSS_REL:.0f} %: {verdict(abs(rel) <= TARGET_LOSS_REL)}")
    return {"iou_2mm": table, "val_loss_by_model": vals, "bf16_iou_inside_range": inside,
            "bf16_iou_diff_within_spread": within,
            "val_loss_rel_bf16_vs_seed0": round(rel, 4)}


def store_comparison(args, demos, train_demos, val_demos, rates, floor, flops) -> int:
    """--iou --store: float32 seeds 0-2 from the study store, one bfloat16 training here."""
    recipe = Recipe(epochs=args.epochs)
    lowers, vals = {}, {}
    for seed in (0, 1, 2):
        _, done = study.store.training_status(demos, "mlp", UPPER, recipe, seed, 1)
        if not done:
            print(f"the study store has no float32 MLP of seed {seed} at {args.epochs} epochs "
                  "(train it with the study, or drop --store)")
            return 1
        lower, _ = study.lower_layer(demos, "mlp", UPPER, seed=seed, progress=False,
                                     recipe=recipe, threads=1)
        lowers[f"float32 seed {seed}"] = lower
        vals[f"float32 seed {seed}"] = float(lower.config["val_loss"])
    with tempfile.TemporaryDirectory() as tmp:
        res, wall = train(train_demos, val_demos, "mlp", args.epochs, "bfloat16", 0, Path(tmp))
    lowers["bfloat16 seed 0"] = res.lower_layer()
    vals["bfloat16 seed 0"] = res.best_val_loss
    print(f"MLP recipe, {args.epochs} epochs, {flops / 1e12:.3f} TFLOP: bfloat16 {wall:.1f} s "
          f"(wall / floor {wall / floor['bfloat16']:.2f}, best epoch {res.best_epoch}); the "
          f"float32 models are the study store's (not timed here)")
    doc = {"bench": "learning", "epochs": args.epochs, "mode": "store",
           "matmul_gflops": {p: {k: round(v / 1e9, 1) for k, v in r.items()} for p, r in rates.items()},
           "flops": flops, "wall_s": {"bfloat16": round(wall, 2)},
           "wall_over_floor": {"bfloat16": round(wall / floor["bfloat16"], 2)},
           "load_average": round(os.getloadavg()[0], 2)}
    doc |= iou_table(lowers, vals, args)
    print(json.dumps(doc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
