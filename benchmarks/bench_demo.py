"""The demo's first run (``python -m efb_pin.demo --char 4``) from an empty store, against its floor.

    python benchmarks/bench_demo.py [--epochs 1000] [--threads N] [--char 4] [--end-to-end]

By default the demo's stages are run and timed one by one in this process, in a fresh
temporary store (``EFB_PIN_CACHE``), exactly as :func:`efb_pin.demo_study.run_study` runs them:
collect the 7 'A' demonstrations, record the upper layer's '4', train the MLP (the paper's
recipe, ``--epochs`` epochs, on ``--threads`` torch threads: the demo's default is torch's
own count), and 5 + 5 trials. With ``--end-to-end`` the demo command itself is run in a
subprocess instead (the wall time includes Python's start and the imports, the pictures and
metrics; no per-stage times).

The floor is :func:`floor.mlp_epoch_floor`, the epoch's matrix products timed alone at the
recipe's shapes on the same threads, times the epochs; measured after the training, in the
same run. Target (issue 16): first run <= 1.2 x floor + 30 s. The last line of output is one
line of JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from floor import mlp_epoch_floor  # noqa: E402

TARGET_RATIO, TARGET_SLACK_S = 1.2, 30.0


def cpu_name() -> str:
    """The CPU's model name, as every stored result records it (``machine_info``)."""
    from efb_pin._version import machine_info

    return machine_info()["cpu_model"]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--epochs", type=int, default=1000)
    p.add_argument("--threads", type=int, default=torch.get_num_threads())
    p.add_argument("--char", default="4")
    p.add_argument("--end-to-end", action="store_true")
    args = p.parse_args(argv)
    if args.epochs < 1 or args.threads < 1:
        p.error("--epochs and --threads must be >= 1")
    print(f"CPU {cpu_name()}, torch capability {torch.backends.cpu.get_cpu_capability()}, "
          f"{os.cpu_count()} CPUs, torch {torch.__version__}, {args.threads} training threads, "
          f"load average {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["EFB_PIN_CACHE"] = str(Path(tmp) / "store")
        from efb_pin import study
        from efb_pin.evaluation.trials import evaluate_batch
        from efb_pin.run_settings import RunSettings
        from efb_pin.learning import Recipe, build_dataset, make_model, split_demonstrations

        stages: dict[str, float] = {}
        t_all = time.perf_counter()
        if args.end_to_end:
            env = {**os.environ, "OMP_NUM_THREADS": str(args.threads)}
            subprocess.run([sys.executable, "-m", "efb_pin.demo", "--char", args.char,
                            "--epochs", str(args.epochs), "--out", str(Path(tmp) / "out")],
                           check=True, env=env, stdout=subprocess.DEVNULL)
            wall = time.perf_counter() - t_all
        else:
            t = time.perf_counter()
            demos = study.demonstrations("A", 7, 0, progress=False)
            stages["collect"] = time.perf_counter() - t
            t = time.perf_counter()
            upper = study.upper_recording(args.char, 0)
            stages["upper"] = time.perf_counter() - t
            t = time.perf_counter()
            lower, _ = study.lower_layer(demos, "mlp", "theta,dtheta,tau", args.epochs, 0,
                                         progress=False, threads=args.threads)
            stages["train"] = time.perf_counter() - t
            t = time.perf_counter()
            for fb in (False, True):
                evaluate_batch(lower, upper, RunSettings(feedback=fb), 5, seed=1000)
            stages["trials"] = time.perf_counter() - t
            wall = time.perf_counter() - t_all
        demos = study.demonstrations("A", 7, 0, progress=False)
        tr, va, _ = build_dataset(*split_demonstrations(demos), "theta,dtheta,tau")
        net = make_model("mlp", tr.d_in, tr.d_out)
        floor = mlp_epoch_floor(net, tr, va, Recipe().batch_size, args.threads)
    floor_s = floor["seconds"] * args.epochs
    budget = TARGET_RATIO * floor_s + TARGET_SLACK_S
    for name, s in stages.items():
        print(f"  {name:8s} {s:8.1f} s")
    print(f"first run {wall:.1f} s; training floor {floor_s:.1f} s ({args.epochs} epochs x "
          f"{1000 * floor['seconds']:.1f} ms of products, {floor['flops'] / 1e9:.2f} GFLOP/epoch, "
          f"{floor['flops'] / floor['seconds'] / 1e9:.0f} GFLOP/s)")
    if "train" in stages:
        print(f"training / floor {stages['train'] / floor_s:.2f}")
    print(f"target first run <= {TARGET_RATIO} x floor + {TARGET_SLACK_S:.0f} s = {budget:.1f} s: "
          f"{'met' if wall <= budget else 'NOT met'}")
    doc = {"bench": "demo", "cpu": cpu_name(),
           "torch_capability": torch.backends.cpu.get_cpu_capability(),
           "threads": args.threads, "epochs": args.epochs, "end_to_end": args.end_to_end,
           "first_run_s": round(wall, 1), "stages_s": {k: round(v, 1) for k, v in stages.items()},
           "floor_s": round(floor_s, 1), "floor_epoch_ms": round(1000 * floor["seconds"], 2),
           "train_over_floor": round(stages["train"] / floor_s, 3) if "train" in stages else None,
           "budget_s": round(budget, 1), "met": wall <= budget,
           "load_average": round(os.getloadavg()[0], 2)}
    print(json.dumps(doc))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
