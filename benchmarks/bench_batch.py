"""Speed of many autonomous trials at once: ``run_batch`` against the same trials one by one,
the batched plant in arm-substeps per second, and MuJoCo's ``mj_step`` on the same URDF.

    python benchmarks/bench_batch.py [--batch 64] [--steps 2500] [--sequential 2]
                                     [--model mlp|lstm] [--untrained]

What is measured, in one process:

* trials: the 'A' upper recording (``efb_pin.study.upper_recording('A')``, its first
  ``--steps`` 2 ms steps) replayed by the paper's MLP (trained on ``study.demonstrations('A',
  7, 0)``, from the study store if it is there; ``--untrained`` or a missing one: a fresh
  network, which costs the same per call). ``--sequential`` trials run one after another
  with :func:`~efb_pin.hierarchy.runtime.run_autonomous`, then ``--batch`` trials (seeds 0,
  1, ...) in lockstep with :func:`~efb_pin.hierarchy.runtime.run_batch`; the batched trials of
  the sequential seeds are compared with them (max |Δθ|, and bit for bit);
* the batched plant alone: ``--batch`` arms pressing the pen with 2 N, stepped by
  :class:`~efb_pin.dynamics.batch.BatchPlant` (ABA arm by arm, and by ``abaInParallel``),
  against one :class:`~efb_pin.dynamics.plant.Plant` doing the same, in arm-substeps per
  second (one arm advanced by one substep of 1 ms);
* ABA alone for ``--batch`` arms: ``pin.aba`` in a loop against ``pin.abaInParallel`` on 1
  and 2 threads;
* MuJoCo (``pip install mujoco``; skipped with a note if it is not importable): the same
  URDF loaded by ``mujoco.MjModel.from_xml_path``, ``mj_step`` at h = 1 ms, with its
  collision detection on and off, one arm.

Targets: the batched trials at ``--batch`` 64 at least 4x the throughput of the sequential
ones, each batched trial equal to its sequential twin to 1e-9 rad, and our batched
arm-substeps per second ahead of MuJoCo's single-arm ``mj_step`` rate. Every figure is the best of
``--repeat`` alternating runs (the least disturbed by other processes). The last line of the
output is one line of JSON with the figures.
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

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402
import torch  # noqa: E402

from efb_pin import study  # noqa: E402
from efb_pin.dynamics import (  # noqa: E402
    Plant,
    Whiteboard,
    crane_x7_urdf_path,
    load_crane_x7,
    pen_jacobian,
)
from efb_pin.dynamics.batch import BatchPlant  # noqa: E402
from efb_pin.hierarchy.runtime import run_autonomous, run_batch  # noqa: E402
from efb_pin.run_settings import RunSettings  # noqa: E402
from efb_pin.recording import ArmRecord  # noqa: E402

TARGET_SPEEDUP = 4.0
TARGET_TWIN_RAD = 1e-9


def shortened(demo, T):
    """The first T steps of a recording: every per-step array (its arms' too) cut at T."""
    def cut(x):
        if isinstance(x, ArmRecord):
            return ArmRecord(*(getattr(x, f.name)[:T] for f in dataclasses.fields(x)))
        return x[:T] if isinstance(x, np.ndarray) else x

    return dataclasses.replace(demo, **{f.name: cut(getattr(demo, f.name))
                                        for f in dataclasses.fields(demo) if f.init})


def the_lower_layer(kind: str, untrained: bool):
    """The study's trained lower layer if the store has it (never trained here), else a
    fresh one; and a note saying which."""
    from efb_pin.learning import LowerLayer, Recipe, fit_normalizer, make_model

    demos = study.demonstrations("A", 7, 0, progress=False)
    if not untrained:
        recipe = Recipe()
        _, done = study.store.training_status(demos, kind, "theta,dtheta,tau", recipe, 0, 1)
        if done:
            lower, _ = study.lower_layer(demos, kind, progress=False, threads=1)
            return lower, f"trained {kind} (study store, epoch {lower.config.get('epoch')})"
    torch.manual_seed(0)
    lower = LowerLayer(make_model(kind, 36), fit_normalizer(demos[:5]), "theta,dtheta,tau",
                       {"recipe": Recipe().to_dict()})
    return lower, f"untrained {kind} (same cost per call; not in the study store)"


def trials(lower, upper, batch: int, n_seq: int, exact: bool, repeat: int) -> dict:
    """Sequential and batched trials, alternately ``repeat`` times; the best time of each."""
    settings = RunSettings()
    seq_walls, bat_walls = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        seq = [run_autonomous(lower, upper, settings, seed=s) for s in range(n_seq)]
        seq_walls.append((time.perf_counter() - t0) / n_seq)
        t0 = time.perf_counter()
        bat = run_batch(lower, upper, settings, list(range(batch)), exact=exact)
        bat_walls.append((time.perf_counter() - t0) / batch)
    seq_wall, bat_wall = min(seq_walls), min(bat_walls)
    worst, bits = 0.0, True
    for a, b in zip(seq, bat):
        if a.theta.shape != b.theta.shape:
            worst, bits = float("inf"), False
            continue
        worst = max(worst, float(np.abs(a.theta - b.theta).max(initial=0.0)))
        bits &= all(np.array_equal(getattr(a, f), getattr(b, f))
                    for f in ("theta", "omega", "tau", "command", "pen_xy", "ink"))
    sim = len(upper) * upper.dt
    return {"seq_s_per_trial": seq_wall, "batch_s_per_trial": bat_wall, "sim_s": sim,
            "speedup": seq_wall / bat_wall, "twin_max_rad": worst, "twin_bits": bool(bits),
            "diverged": sum(r.diverged is not None for r in bat),
            "arm_substeps_per_s": batch * len(upper) * 2 / (bat_wall * batch)}


def pressing_torques(robot, board, q0):
    """Per arm: τ = g(q0) + Jᵀ(q0) F, F = 2 N into the board and a little along it."""
    plant = Plant(robot, board)
    return np.array([plant.gravity(q) + pen_jacobian(robot, q)[:3].T @ np.array([0.3, 0.1, -2.0])
                     for q in q0])


def batched_plant(robot, board, batch: int, steps: int, repeat: int) -> dict:
    """Arm-substeps per second of the batched plant (both ABA modes) and of one Plant, the
    best of ``repeat`` runs each, the runs alternating."""
    rng = np.random.default_rng(0)
    q0 = robot.reference_pose + rng.normal(0.0, 0.002, (batch, robot.nq))
    tau = pressing_torques(robot, board, q0)
    out = {"loop": 0.0, "parallel": 0.0, "single": 0.0}
    for _ in range(repeat):
        for mode in ("loop", "parallel"):
            bp = BatchPlant(robot, board, q0, list(range(batch)), aba=mode)
            t0 = time.perf_counter()
            for _ in range(steps):
                bp.step(tau)
            wall = time.perf_counter() - t0
            out[mode] = max(out[mode], batch * steps * bp.substeps / wall)
        single = Plant(robot, board, q0=q0[0])
        t0 = time.perf_counter()
        for _ in range(steps):
            single.step(tau[0])
        out["single"] = max(out["single"], steps * single.substeps / (time.perf_counter() - t0))
    out["normal_force"] = float(single.normal_force)
    return out


def aba_alone(robot, batch: int, reps: int = 200) -> dict:
    model, data = robot.model, robot.model.createData()
    rng = np.random.default_rng(1)
    q = robot.reference_pose + rng.normal(0, 0.1, (batch, robot.nq))
    v, u = rng.normal(0, 1, (2, batch, robot.nv))
    out = {}
    t0 = time.perf_counter()
    for _ in range(reps):
        np.array([pin.aba(model, data, a, b, c) for a, b, c in zip(q, v, u)])
    out["loop"] = (time.perf_counter() - t0) / reps / batch
    for threads in (1, 2):
        pool = pin.ModelPool(model, threads)
        pin.abaInParallel(threads, pool, q.T, v.T, u.T)
        t0 = time.perf_counter()
        for _ in range(reps):
            pin.abaInParallel(threads, pool, q.T, v.T, u.T)
        out[f"parallel_{threads}"] = (time.perf_counter() - t0) / reps / batch
    return out


def mujoco_rate(steps: int = 5000) -> dict | str:
    try:
        import mujoco
    except ImportError:
        return "mujoco is not importable (pip install mujoco): skipped"
    out = {"version": mujoco.__version__}
    for label, contacts in (("contacts_on", True), ("contacts_off", False)):
        m = mujoco.MjModel.from_xml_path(str(crane_x7_urdf_path()))
        m.opt.timestep = 0.001
        if not contacts:
            m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        d = mujoco.MjData(m)
        mujoco.mj_step(m, d)
        best = np.inf
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(steps):
                mujoco.mj_step(m, d)
            best = min(best, (time.perf_counter() - t0) / steps)
        out[label] = {"us_per_step": 1e6 * best, "steps_per_s": 1.0 / best}
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch", type=int, default=64, help="trials (arms) in lockstep")
    parser.add_argument("--steps", type=int, default=2500, help="2 ms steps of the recording")
    parser.add_argument("--sequential", type=int, default=2, help="trials run one by one")
    parser.add_argument("--model", choices=("mlp", "lstm"), default="mlp")
    parser.add_argument("--untrained", action="store_true", help="a fresh network")
    parser.add_argument("--fast-lstm", action="store_true",
                        help="one batched LSTM call (exact=False): not bitwise twins")
    parser.add_argument("--plant-steps", type=int, default=500, help="steps of the plant test")
    parser.add_argument("--repeat", type=int, default=3, help="timed repetitions (best is kept)")
    args = parser.parse_args(argv)
    if min(args.batch, args.steps, args.sequential, args.plant_steps, args.repeat) < 1:
        parser.error("--batch, --steps, --sequential, --plant-steps and --repeat must be >= 1")
    torch.set_num_threads(1)
    print(f"python {platform.python_version()}, pinocchio {pin.__version__}, numpy "
          f"{np.__version__}, torch {torch.__version__}, {platform.machine()}, "
          f"{os.cpu_count()} cpu(s), load average {os.getloadavg()[0]:.2f}")
    robot, board = load_crane_x7(), Whiteboard.horizontal()
    lower, note = the_lower_layer(args.model, args.untrained)
    upper = study.upper_recording("A")
    upper = shortened(upper, min(args.steps, len(upper)))
    res = trials(lower, upper, args.batch, min(args.sequential, args.batch),
                 exact=not args.fast_lstm, repeat=args.repeat)
    plant = batched_plant(robot, board, args.batch, args.plant_steps, args.repeat)
    aba = aba_alone(robot, args.batch)
    mj = mujoco_rate()

    print(f"trials: {note}, 'A' upper recording, {len(upper)} steps = {res['sim_s']:.2f} s "
          f"simulated each, {args.batch} in lockstep ({res['diverged']} diverged)")
    print(f"  one by one (run_autonomous)  {res['seq_s_per_trial']:7.3f} s/trial  "
          f"(real-time factor {res['sim_s'] / res['seq_s_per_trial']:.1f})")
    print(f"  batched (run_batch)          {res['batch_s_per_trial']:7.3f} s/trial  "
          f"(real-time factor {res['sim_s'] / res['batch_s_per_trial']:.1f} per trial)")
    ok_speed = res["speedup"] >= TARGET_SPEEDUP
    ok_twin = res["twin_max_rad"] <= TARGET_TWIN_RAD
    print(f"  throughput ratio {res['speedup']:.2f}   target >= {TARGET_SPEEDUP:.0f} at 64: "
          f"{'met' if ok_speed else 'NOT met'}")
    print(f"  batched vs sequential twins: max |dtheta| {res['twin_max_rad']:.1e} rad, bit for "
          f"bit: {'yes' if res['twin_bits'] else 'no'}   target <= {TARGET_TWIN_RAD:.0e}: "
          f"{'met' if ok_twin else 'NOT met'}")
    print(f"batched plant, {args.batch} arms pressing {plant['normal_force']:.1f} N, "
          f"{args.plant_steps} steps: arm-substeps/s  loop ABA {plant['loop']:,.0f}, "
          f"abaInParallel {plant['parallel']:,.0f}; one Plant {plant['single']:,.0f}")
    print(f"  in the trials (controllers, network, feedback included): "
          f"{res['arm_substeps_per_s']:,.0f} arm-substeps/s")
    print(f"ABA alone, {args.batch} arms: pin.aba loop {1e6 * aba['loop']:.2f} us/arm, "
          f"abaInParallel 1 thread {1e6 * aba['parallel_1']:.2f}, 2 threads "
          f"{1e6 * aba['parallel_2']:.2f} us/arm (WORLD convention: other last bits)")
    ahead = None
    if isinstance(mj, str):
        print(mj)
    else:
        rate = mj["contacts_on"]["steps_per_s"]
        ahead = plant["loop"] / rate
        print(f"MuJoCo {mj['version']} mj_step, the same URDF, h = 1 ms, one arm: "
              f"{mj['contacts_on']['us_per_step']:.2f} us/step ({rate:,.0f}/s) with collision "
              f"detection, {mj['contacts_off']['us_per_step']:.2f} us without")
        print(f"  our batched arm-substeps/s / MuJoCo's mj_step/s: {ahead:.2f} (plant), "
              f"{res['arm_substeps_per_s'] / rate:.2f} (whole trials)   target > 1: "
              f"{'met' if ahead > 1 else 'NOT met'}")
    print(json.dumps({
        "bench": "batch", "batch": args.batch, "model": args.model, "trained": note.startswith("trained"),
        "steps": len(upper), "seq_s_per_trial": round(res["seq_s_per_trial"], 4),
        "batch_s_per_trial": round(res["batch_s_per_trial"], 4),
        "speedup": round(res["speedup"], 2), "twin_max_rad": res["twin_max_rad"],
        "twin_bits": res["twin_bits"],
        "plant_arm_substeps_per_s": {k: round(plant[k]) for k in ("loop", "parallel", "single")},
        "trial_arm_substeps_per_s": round(res["arm_substeps_per_s"]),
        "aba_us_per_arm": {k: round(1e6 * v, 3) for k, v in aba.items()},
        "mujoco_steps_per_s": None if isinstance(mj, str) else round(mj["contacts_on"]["steps_per_s"]),
        "mujoco_steps_per_s_no_contacts": None if isinstance(mj, str) else round(mj["contacts_off"]["steps_per_s"]),
        "ahead_of_mujoco": None if ahead is None else round(ahead, 2),
        "load_average": round(os.getloadavg()[0], 2),
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
