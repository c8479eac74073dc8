"""A whole study (``efb-pin study --preset paper``) from an empty store, against its floor.

    python benchmarks/bench_study.py [--preset paper] [--precision float32] [--workers N]
                                     [--rates FILE] [--keep DIR]
    python benchmarks/bench_study.py --from DIR [--rates FILE]

The study command itself runs in a subprocess, on a fresh store (``--keep DIR``: the store
in ``DIR/store`` and the study in ``DIR/study``, kept; else a temporary folder), so the wall
time is a user's, imports and report included. Beside it stand the estimates the dry run
gives before the study starts: from the default rates (what an empty store knows) and, with
``--rates``, from a ``rates.json`` this machine measured before (e.g. your store's), so that
the estimate can be checked against the measurement (issue 21: within 25 %).

``--from DIR`` analyses a study already run that way by hand (``efb-pin study --preset paper
--store DIR/store --out DIR/study`` from an empty store); its wall time is then the study's
own ``timings.json`` ``wall_seconds`` (from the start of the study to its last output,
without Python's start), and the preset must be the one given. Either way the study's
estimate is the one it recorded at its start (``timings.json`` ``estimate``: on an empty store,
from the default rates).

The floor, measured in the same run after the study: each training's epochs times the matrix
products of one epoch of its network at its own shapes on its threads (``floor.py``), in the
study's precision (``--precision bfloat16``: every product in bfloat16, a lower bound),
and the whole study's floor those training floors scheduled as well as they can be on the
workers (exactly, over every assignment, for 2 workers; else the larger of their sum over
the workers and the longest) — the evaluations, collection and recordings, which have no
matrix-product floor, are added at their measured time spread over the workers. Target
(issue 21): the paper preset in <= 90 min on an idle 2-core machine. The last line of output
is one line of JSON.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from floor import lstm_epoch_floor, mlp_epoch_floor  # noqa: E402
from bench_demo import cpu_name  # noqa: E402

TARGET_S = 90 * 60
CLI = "import sys; from efb_pin.cli import program; sys.exit(program())"


def _estimate(spec, workers: int, rates: Path | None) -> dict:
    """The dry run's estimate of ``spec`` from an empty store holding only ``rates``."""
    from efb_pin.study.runner import expand, remaining

    with tempfile.TemporaryDirectory() as tmp:
        before = os.environ.get("EFB_PIN_CACHE")
        os.environ["EFB_PIN_CACHE"] = tmp
        try:
            if rates is not None:
                shutil.copyfile(rates, Path(tmp) / "rates.json")
            r = remaining(expand(spec), workers)
        finally:
            if before is None:
                os.environ.pop("EFB_PIN_CACHE", None)
            else:
                os.environ["EFB_PIN_CACHE"] = before
    return {"wall_s": round(r["wall_seconds"], 1), "rates": r["rates"]}


def best_makespan(jobs: list[float], workers: int) -> float:
    """The shortest time ``jobs`` (seconds, each on one worker) can take on ``workers``:
    exact over every assignment for 2 workers, else max(sum / workers, longest)."""
    if not jobs:
        return 0.0
    if workers == 1:
        return sum(jobs)
    if workers == 2 and len(jobs) <= 20:
        total = sum(jobs)
        best = total
        for mask in itertools.product((0, 1), repeat=len(jobs) - 1):  # the last on worker 0
            one = sum(j for j, m in zip(jobs, mask) if m)
            best = min(best, max(one, total - one))
        return best
    return max(sum(jobs) / workers, max(jobs))


def training_floors(plan, threads: int, precision: str = "float32") -> list[dict]:
    """Each training's floor: epochs x its epoch's products at its own shapes, multiplied in
    the study's ``precision`` (one timing per distinct network, content and timing: the
    seeds share their shapes)."""
    from efb_pin.learning import build_dataset, make_model, split_demonstrations

    floors, memo = [], {}
    for t in plan.trains:
        shape_key = (t.network, t.content, t.timing, t.taught, t.n_val)
        if shape_key not in memo:
            demos = t.demos()
            tr, va, _ = build_dataset(*split_demonstrations(demos, len(demos) - t.n_val_total,
                                                            t.n_val_total),
                                      t.content, t.recipe())
            net = make_model(t.network, tr.d_in, tr.d_out)
            fn = mlp_epoch_floor if t.network == "mlp" else lstm_epoch_floor
            memo[shape_key] = fn(net, tr, va, t.recipe().batch_size, t.threads,
                                 dtype=getattr(torch, precision))
        f = memo[shape_key]
        floors.append({"label": t.label, "network": t.network, "epochs": t.epochs,
                       "epoch_floor_s": f["seconds"], "floor_s": f["seconds"] * t.epochs,
                       "gflop_per_epoch": f["flops"] / 1e9})
    return floors


def _this_runs_rates(store: Path) -> dict:
    """The per-epoch rates this study measured: the last entry of each kind the store's
    rates.json holds (the store was empty before it, so they are this run's)."""
    try:
        recent = json.loads((store / "rates.json").read_text()).get("recent", {})
    except (OSError, ValueError):
        return {}
    return {k: v[-1] for k, v in recent.items() if isinstance(v, list) and v}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", default="paper", choices=["paper", "smoke"])
    p.add_argument("--precision", default="float32", choices=["float32", "bfloat16"])
    p.add_argument("--workers", type=int, default=os.cpu_count())
    p.add_argument("--rates", type=Path, default=None,
                   help="a rates.json this machine measured before, for a second estimate")
    p.add_argument("--keep", type=Path, default=None, help="keep the store and study in DIR")
    p.add_argument("--from", dest="from_dir", type=Path, default=None,
                   help="analyse DIR/store and DIR/study, a study already run from nothing")
    args = p.parse_args(argv)
    if args.workers < 1:
        p.error(f"--workers {args.workers} must be >= 1")
    if args.rates is not None and not args.rates.is_file():
        p.error(f"--rates {args.rates} is not a file")
    if args.keep is not None and args.from_dir is not None:
        p.error("--keep runs a study, --from analyses one: give one")
    import dataclasses

    from efb_pin.study.runner import _train_rate, expand
    from efb_pin.study.spec import PRESETS

    spec = dataclasses.replace(PRESETS[args.preset], precision=args.precision)
    print(f"CPU {cpu_name()}, torch capability {torch.backends.cpu.get_cpu_capability()}, "
          f"{os.cpu_count()} CPUs, torch {torch.__version__}, {args.workers} workers, "
          f"load average {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        root = args.from_dir or args.keep or Path(tmp)
        store, out = root / "store", root / "study"
        if args.from_dir is None:
            if store.exists() or out.exists():
                p.error(f"{root} already holds a store or a study: give an empty folder")
            cmd = [sys.executable, "-c", CLI, "study", "--preset", args.preset,
                   "--precision", args.precision, "--workers", str(args.workers),
                   "--store", str(store), "--out", str(out), "--quiet"]
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            wall, wall_source = time.perf_counter() - t0, "the command's, measured here"
            timings = json.loads((out / "results" / "timings.json").read_text())
        else:
            timings = json.loads((out / "results" / "timings.json").read_text())
            wall, wall_source = timings["wall_seconds"], "the study's timings.json"
        est = timings.get("estimate") or {}
        if not timings.get("complete") or est.get("to_do", {}).get("train") != len(
                expand(spec).trains):
            p.error(f"{out} is not a complete {args.preset} study run from an empty store")
        # the estimate the study made at its start: an empty store's, the default rates
        estimates = {"at_study_start": {"wall_s": est["wall_seconds"], "rates": est["rates"]}}
        if args.rates is not None:
            estimates["machine_rates"] = _estimate(spec, timings["workers"], args.rates)
        workers = timings["workers"]
        os.environ["EFB_PIN_CACHE"] = str(store)
        plan = expand(spec)
        floors = training_floors(plan, spec.train_threads, args.precision)
    stages = timings["stages"]
    other = sum(s for k, s in stages.items() if k != "train")  # no matrix-product floor
    train_floor = [f["floor_s"] for f in floors]
    wall_floor = max(best_makespan(train_floor, workers), (sum(train_floor) + other) / workers)
    rates = _this_runs_rates(store)
    per_net = {}
    for net in ("mlp", "lstm"):
        mine = [f for f in floors if f["network"] == net]
        if not mine:
            continue
        key = _train_rate(next(t for t in plan.trains if t.network == net))
        epoch_floor = sum(f["epoch_floor_s"] for f in mine) / len(mine)
        per_net[net] = {"trainings": len(mine), "epoch_floor_s": round(epoch_floor, 4),
                        "epoch_measured_s": rates.get(key),
                        "over_floor": (round(rates[key] / epoch_floor, 3) if key in rates
                                       else None)}
    doc = {"bench": "study", "preset": args.preset, "precision": args.precision,
           "cpu": cpu_name(), "torch_capability": torch.backends.cpu.get_cpu_capability(),
           "workers": workers, "wall_s": round(wall, 1), "wall_source": wall_source,
           "estimates": {k: {"wall_s": v["wall_s"],
                             "over_measured": round(v["wall_s"] / wall, 3)}
                         for k, v in estimates.items()},
           "stages_s": {k: round(v, 1) for k, v in stages.items()},
           "trainings": len(floors), "train_floor_s": round(sum(train_floor), 1),
           "train_over_floor": round(stages.get("train", 0.0) / sum(train_floor), 3),
           "networks": per_net, "wall_floor_s": round(wall_floor, 1),
           "wall_over_floor": round(wall / wall_floor, 3), "target_s": TARGET_S,
           "met": wall <= TARGET_S, "load_average": round(os.getloadavg()[0], 2)}
    print(f"{args.preset} ({args.precision}) on {workers} workers: {wall / 60:.1f} min "
          f"({wall_source}); floor {wall_floor / 60:.1f} min, {doc['wall_over_floor']:.2f}x; "
          f"target <= {TARGET_S / 60:.0f} min: {'met' if doc['met'] else 'NOT met'}")
    for k, v in estimates.items():
        print(f"  estimate from {k.replace('_', ' ')}: {v['wall_s'] / 60:.1f} min "
              f"({v['wall_s'] / wall:.2f}x the measured)")
    for net, v in per_net.items():
        print(f"  {net}: {v['trainings']} trainings, epoch floor {1000 * v['epoch_floor_s']:.0f} "
              f"ms, measured {v['epoch_measured_s']} s/epoch ({v['over_floor']}x)")
    print(json.dumps(doc))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
