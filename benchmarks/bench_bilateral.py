"""Speed of bilateral writing: both arms, observers, controllers, the operator, recording.

    python benchmarks/bench_bilateral.py [--seconds 10] [--char B] [--repeat 3]

The loop is the one :func:`efb_pin.collect.record_demonstration` runs (a simulated person
writes ``--char`` on the leader, the follower writes on the board, every signal is stored
into preallocated arrays every 2 ms), capped at ``--seconds`` of simulated time; past the
end of the plan the person holds the pen where the plan ends. Its wall time is compared
with a floor loop that only steps two arms by ``pin.aba`` and semi-implicit Euler with the
plant's substeps (two arms × substeps ABA calls per control period): what any ABA-based
bilateral simulation pays. Both run in the same process, alternately, ``--repeat`` times
after a short warm-up; the best time of each is reported (the least disturbed by other
processes).

A second pass of the same loop times each part with ``perf_counter`` (operator, encoders,
observers, control law, plant steps, recording) and checks that it reproduces the first
pass bit for bit, so the breakdown describes the code that was timed.

Targets: real-time factor (simulated time / wall time of the loop) >= 20 on one core, and
loop wall time <= 3x the floor's.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core: no BLAS threads (set before numpy loads)

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from time import perf_counter  # noqa: E402

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from efb_pin.collect import CollectionSetup, record_demonstration  # noqa: E402
from efb_pin.control.bilateral import BilateralController  # noqa: E402
from efb_pin.control.operator import SimulatedOperator, Variation, plan_writing  # noqa: E402
from efb_pin.dynamics import load_crane_x7, solve_ik  # noqa: E402

TARGET_RTF = 20.0
TARGET_FLOOR_RATIO = 3.0
SEED, INDEX = 0, 0
PARTS = ("operator", "encoders", "observers", "control law", "plant steps", "recording")


def build(char: str, setup: CollectionSetup, robot):
    """The objects record_demonstration builds: plan, start pose, both arms, the operator."""
    var = Variation.draw((SEED, INDEX), setup.variation_amount)
    plan = plan_writing(char, setup.style, var, dt=setup.gains.dt)
    board = setup.board
    start = board.to_world(plan.xyz[0, :2]) + plan.xyz[0, 2] * board.normal
    q0 = solve_ik(robot, start, locked=(2,))
    bc = BilateralController(
        robot, board, setup.gains, q0=q0, seed=1000 * SEED + INDEX, substeps=setup.substeps
    )
    op = SimulatedOperator(robot, board, plan, setup.style, var)
    return bc, op


def allocate(n: int, nv: int) -> dict:
    rec = {k: np.empty((n, nv)) for k in ("lt", "lw", "lf", "lr", "ft", "fw", "ff", "fr")}
    rec.update(force=np.empty((n, 3)), tip=np.empty((n, 3)), ink=np.empty(n, dtype=bool))
    return rec


def run_plain(bc: BilateralController, op: SimulatedOperator, n: int) -> tuple[float, dict]:
    """record_demonstration's loop for n steps; returns (wall [s], the recorded arrays)."""
    rec = allocate(n, bc.robot.nv)
    lt, lw, lf, lr = rec["lt"], rec["lw"], rec["lf"], rec["lr"]
    ft, fw, ff, fr = rec["ft"], rec["fw"], rec["ff"], rec["fr"]
    force, tip, ink = rec["force"], rec["tip"], rec["ink"]
    leader, follower = bc.leader, bc.follower
    t0 = perf_counter()
    for k in range(n):
        force[k] = follower.contact_force
        tip[k] = follower.pen_position
        ink[k] = follower.inking
        tau_h = op.torque(k, leader._q, leader._v, follower.pen_position)
        bc.step(tau_h)
        sl, sf = bc.leader_state, bc.follower_state
        lt[k], lw[k], lf[k] = sl.theta, sl.omega, sl.tau
        ft[k], fw[k], ff[k] = sf.theta, sf.omega, sf.tau
        lr[k] = bc.leader_ctrl.tau_ref
        fr[k] = bc.follower_ctrl.tau_ref
    return perf_counter() - t0, rec


def run_timed(bc: BilateralController, op: SimulatedOperator, n: int) -> tuple[float, dict, dict]:
    """The same loop with BilateralController.step written out, each part timed."""
    rec = allocate(n, bc.robot.nv)
    lt, lw, lf, lr = rec["lt"], rec["lw"], rec["lf"], rec["lr"]
    ft, fw, ff, fr = rec["ft"], rec["fw"], rec["ff"], rec["fr"]
    force, tip, ink = rec["force"], rec["tip"], rec["ink"]
    leader, follower = bc.leader, bc.follower
    lc, fc = bc.leader_ctrl, bc.follower_ctrl
    acc = dict.fromkeys(PARTS, 0.0)
    t_start = perf_counter()
    for k in range(n):
        t0 = perf_counter()
        force[k] = follower.contact_force
        tip[k] = follower.pen_position
        ink[k] = follower.inking
        t1 = perf_counter()
        tau_h = op.torque(k, leader._q, leader._v, follower.pen_position)
        t2 = perf_counter()
        ml, mf = leader.measure(), follower.measure()
        t3 = perf_counter()
        sl, sf = lc.sense(ml), fc.sense(mf)
        t4 = perf_counter()
        tl = lc.command(sf.theta, sf.omega, sf.tau)
        tf = fc.command(sl.theta, sl.omega, sl.tau)
        t5 = perf_counter()
        leader.step(tl, tau_h)
        follower.step(tf)
        t6 = perf_counter()
        bc.leader_state, bc.follower_state = sl, sf
        bc.k += 1
        lt[k], lw[k], lf[k] = sl.theta, sl.omega, sl.tau
        ft[k], fw[k], ff[k] = sf.theta, sf.omega, sf.tau
        lr[k] = lc.tau_ref
        fr[k] = fc.tau_ref
        t7 = perf_counter()
        acc["recording"] += (t1 - t0) + (t7 - t6)
        acc["operator"] += t2 - t1
        acc["encoders"] += t3 - t2
        acc["observers"] += t4 - t3
        acc["control law"] += t5 - t4
        acc["plant steps"] += t6 - t5
    return perf_counter() - t_start, rec, acc


def run_floor(robot, n: int, substeps: int, h: float, q0: np.ndarray) -> float:
    """Wall time of n control periods of two bare arms: substeps × (ABA + Euler) each.

    The torque is the gravity torque at q0 (no feedback), so the arms drift; every 500
    periods they are put back at q0 (a cost of one assignment per second simulated) so that
    long runs stay finite.
    """
    model = robot.model
    q0 = np.array(q0, dtype=float)
    arms = []
    for _ in range(2):
        data = model.createData()
        q = np.array(q0, dtype=float)
        tau = np.array(pin.computeGeneralizedGravity(model, data, q))
        arms.append([data, q, np.zeros(model.nv), tau])
    t0 = perf_counter()
    for k in range(n):
        if k % 500 == 0:
            for arm in arms:
                arm[1], arm[2] = q0, np.zeros(model.nv)
        for arm in arms:
            data, q, v, tau = arm
            for _ in range(substeps):
                a = pin.aba(model, data, q, v, tau)
                v = v + h * a
                q = q + h * v
            arm[1], arm[2] = q, v
    wall = perf_counter() - t0
    assert all(np.all(np.isfinite(arm[1])) for arm in arms)
    return wall


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated time [s]")
    parser.add_argument("--char", default="B", help="character written (default B, 15 s)")
    parser.add_argument("--repeat", type=int, default=3, help="timed repetitions (best is kept)")
    args = parser.parse_args(argv)
    if not args.seconds > 0:
        parser.error("--seconds must be > 0")
    if args.repeat < 1:
        parser.error("--repeat must be >= 1")

    setup = CollectionSetup()
    robot = load_crane_x7()
    dt = setup.gains.dt
    n = int(round(args.seconds / dt))
    sim_time = n * dt

    print(f"python {platform.python_version()} ({platform.python_implementation()}), "
          f"pinocchio {pin.__version__}, numpy {np.__version__}, {platform.machine()}, "
          f"{os.cpu_count()} cpu(s) visible, BLAS threads {os.environ['OMP_NUM_THREADS']}")

    t_build = time.perf_counter()
    bc, op = build(args.char, setup, robot)
    t_build = time.perf_counter() - t_build
    substeps, h, q_start = bc.leader.substeps, bc.leader.h, bc.leader_ctrl.state.theta.copy()
    run_plain(*build(args.char, setup, robot), min(n, 250))  # warm-up
    run_floor(robot, min(n, 250), substeps, h, q_start)
    walls, floors = [], []
    rec = None
    for i in range(args.repeat):
        w, r = run_plain(bc, op, n)
        walls.append(w)
        floors.append(run_floor(robot, n, substeps, h, q_start))
        if rec is None:
            rec = r
        elif not all(np.array_equal(rec[key], r[key]) for key in rec):
            print("repetitions differ: the loop is not deterministic")
            return 1
        bc, op = build(args.char, setup, robot)
    wall, floor = min(walls), min(floors)
    rtf, ratio = sim_time / wall, wall / floor

    bc2, op2 = build(args.char, setup, robot)
    wall2, rec2, parts = run_timed(bc2, op2, n)
    same = all(np.array_equal(rec[key], rec2[key]) for key in rec)

    t_rec = time.perf_counter()
    demo = record_demonstration(args.char, SEED, INDEX, setup, robot)
    t_rec = time.perf_counter() - t_rec

    fn = rec["force"] @ setup.board.normal
    print(f"scenario: bilateral writing of {args.char!r} (seed {SEED}, index {INDEX}; plan "
          f"{len(op) * dt:.1f} s), {sim_time:.2f} s simulated, {n} steps of {dt * 1000:.0f} ms, "
          f"plant substeps {substeps}")
    print(f"  pen down {100 * rec['ink'].mean():.0f} % of steps, mean force when inking "
          f"{fn[rec['ink']].mean() if rec['ink'].any() else 0.0:.2f} N; "
          f"set-up (plan, IK) {t_build:.3f} s, not timed")
    print(f"wall, bilateral loop    {wall:8.3f} s  ({1e6 * wall / n:.1f} us/step; best of "
          f"{args.repeat}: {', '.join(f'{x:.3f}' for x in walls)})")
    print(f"wall, ABA floor loop    {floor:8.3f} s  (2 arms x {substeps} substeps x {n} steps, "
          f"{1e6 * floor / (2 * substeps * n):.1f} us/ABA+Euler; "
          f"{', '.join(f'{x:.3f}' for x in floors)})")
    print(f"record_demonstration({args.char!r}) whole: {len(demo) * dt:.2f} s simulated "
          f"in {t_rec:.3f} s "
          f"(RTF {len(demo) * dt / t_rec:.1f}, set-up and IK included)")
    print(f"real-time factor (loop)       {rtf:7.1f}   target >= {TARGET_RTF:.0f}: "
          f"{'met' if rtf >= TARGET_RTF else 'NOT met'}")
    print(f"loop / floor wall-time ratio  {ratio:7.2f}   target <= {TARGET_FLOOR_RATIO:.0f}: "
          f"{'met' if ratio <= TARGET_FLOOR_RATIO else 'NOT met'}")
    total = sum(parts.values())
    print(f"breakdown (second pass, {wall2:.3f} s wall incl. timer overhead; reproduces the first "
          f"pass bit for bit: {'yes' if same else 'NO'}):")
    for name in PARTS:
        share = parts[name] / wall2
        print(f"  {name:<12} {parts[name]:7.3f} s  {100 * share:5.1f} %  "
              f"{1e6 * parts[name] / n:6.1f} us/step  ({parts[name] / floor:4.2f} x floor)")
    print(f"  {'(timers)':<12} {wall2 - total:7.3f} s  {100 * (wall2 - total) / wall2:5.1f} %")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
