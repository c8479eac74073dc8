"""Speed of the Gymnasium environment: the vector env on the batched plant against
Gymnasium's sync vector env of the same env, side by side in one process.

    python benchmarks/bench_gym.py [--envs 1 16 64] [--steps 100] [--repeat 3] [--aba loop]

For each N of ``--envs``: ``gymnasium.make_vec("efb_pin/CharacterWriting-v0", num_envs=N)``
(its ``vector_entry_point``: N trials in lockstep on one
:class:`~efb_pin.dynamics.batch.BatchPlant`) and ``gymnasium.make_vec(...,
vectorization_mode="sync")`` (N environments stepped one after another) are reset with
seeds 0..N-1 on the 'A' upper recording's first ``--steps`` network steps and stepped
through it with the recorded leader's next state as every trial's action (a policy that
writes the character, so the trials stay on the board and none diverges). Timed: the
steps, the reset not; the paper's metrics at the episode's end only with ``--metrics``
(the same rasters on both sides, about 70 ms a trial: at 100 steps they would be most of
the time measured).
Steps/s counts environment steps (N per vector step). Every figure is the best of
``--repeat`` alternating runs. The last line of the output is one line of JSON with the
figures and the CPU (``efb_pin._version.machine_info()``).

Target (issue 17): at N = 64 the vector env at least 5x the sync vector env's steps/s.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core per process: no BLAS threads

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import efb_pin.gym  # noqa: E402, F401 (registers the environment)
from efb_pin._version import machine_info  # noqa: E402
from efb_pin.collect import record_demonstration  # noqa: E402
from efb_pin.gym import ENV_ID  # noqa: E402
from efb_pin.gym.env import UPPER_INDEX  # noqa: E402
from efb_pin.recording import ArmRecord  # noqa: E402
from efb_pin.state import arm_state  # noqa: E402

TARGET_SPEEDUP = 5.0


def shortened(demo, T: int):
    """The first T samples of a demonstration."""
    def arm(a):
        return ArmRecord(a.theta[:T], a.omega[:T], a.tau[:T], a.tau_ref[:T])

    return dataclasses.replace(demo, leader=arm(demo.leader), follower=arm(demo.follower),
                               board_force=demo.board_force[:T], pen_tip=demo.pen_tip[:T],
                               pen_xy=demo.pen_xy[:T], ink=demo.ink[:T])


def episode(venv, n: int, leader: np.ndarray) -> tuple[float, int, int]:
    """One timed episode of ``venv``: (seconds, environment steps, trials diverged)."""
    venv.reset(seed=list(range(n)))
    steps, diverged, j = 0, np.zeros(n, bool), 0
    done = np.zeros(n, dtype=bool)
    t0 = time.perf_counter()
    while not done.all():
        a = np.repeat(leader[min(j + 1, len(leader) - 1)][None], n, axis=0)
        _, _, term, trunc, _ = venv.step(a)
        steps += int((~done).sum())
        diverged |= term
        done |= term | trunc
        j += 1
    return time.perf_counter() - t0, steps, int(diverged.sum())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 16, 64], help="N's")
    parser.add_argument("--steps", type=int, default=100, help="network steps an episode")
    parser.add_argument("--repeat", type=int, default=3, help="timed runs (best is kept)")
    parser.add_argument("--metrics", action="store_true",
                        help="score every trial at its end (the same cost on both sides)")
    parser.add_argument("--aba", choices=("loop", "parallel"), default="loop",
                        help="the batched plant's ABA (loop: the single env's bits)")
    args = parser.parse_args(argv)
    if min(*args.envs, args.steps, args.repeat) < 1:
        parser.error("--envs, --steps and --repeat must be >= 1")
    info = machine_info()
    print(f"python {platform.python_version()}, gymnasium {gym.__version__}, numpy "
          f"{np.__version__}, {info.get('cpu_model', 'unknown CPU')}, {os.cpu_count()} cpu(s), "
          f"load average {os.getloadavg()[0]:.2f}")
    rec = record_demonstration("A", 0, UPPER_INDEX)
    rec = shortened(rec, min(len(rec), 10 * args.steps))
    leader = arm_state(rec.leader)[::10]
    rows = []
    for n in args.envs:
        kw = {"recording": rec, "metrics": args.metrics}
        ours = gym.make_vec(ENV_ID, num_envs=n, aba=args.aba, **kw)
        sync = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="sync", **kw)
        best = {"vector": float("inf"), "sync": float("inf")}
        diverged = {}
        for _ in range(args.repeat):
            for name, venv in (("vector", ours), ("sync", sync)):
                s, steps, d = episode(venv, n, leader)
                best[name] = min(best[name], s)
                diverged[name] = d
        row = {"n": n, "env_steps": steps,
               "vector_steps_per_s": round(steps / best["vector"], 1),
               "sync_steps_per_s": round(steps / best["sync"], 1),
               "diverged": diverged["vector"]}
        row["speedup"] = round(row["vector_steps_per_s"] / row["sync_steps_per_s"], 2)
        rows.append(row)
        print(f"N = {n:3d}: vector env (batched plant) {row['vector_steps_per_s']:9.1f} steps/s, "
              f"sync vector env {row['sync_steps_per_s']:9.1f} steps/s: {row['speedup']:.2f}x "
              f"({diverged['vector']} of {n} diverged)")
        ours.close()
        sync.close()
    at64 = next((r for r in rows if r["n"] == 64), None)
    if at64 is not None:
        print(f"target at N = 64: >= {TARGET_SPEEDUP:.0f}x: "
              f"{'met' if at64['speedup'] >= TARGET_SPEEDUP else 'NOT met'}")
    print(json.dumps({
        "bench": "gym", "steps": args.steps, "aba": args.aba, "repeat": args.repeat,
        "metrics": args.metrics,
        "rows": rows, "target_speedup_at_64": TARGET_SPEEDUP,
        "cpu": info.get("cpu_model"), "machine": info,
        "load_average": round(os.getloadavg()[0], 2),
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
