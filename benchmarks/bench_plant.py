"""Speed of the plant: the CRANE-X7 pressing its pen on the board and drawing circles.

    python benchmarks/bench_plant.py [--seconds 10] [--substeps N]

A driver presses the pen with about 2 N and pulls its tip around a small circle on the board
(τ = g(q) + friction(v) + Jᵀ F, F following the circle slowly; J is recomputed from the plant's
state every control step). The driver's cost is its own: the plant's ``step`` calls are timed
separately from the whole loop. The floor is a loop that only calls ``pin.aba`` and
integrates (v += h a; q += h v) the same number of substeps: what any ABA-based plant pays.

Targets: real-time factor (simulated time / wall time of the plant's steps) >= 50 on one
core, and plant wall time <= 2x the floor's.
"""

from __future__ import annotations

import argparse
import inspect
import platform
import sys
import time

import numpy as np
import pinocchio as pin

from efb_pin.dynamics import CRANE_X7_WRITING_POSE, Plant, Whiteboard, load_crane_x7, pen_jacobian

TARGET_RTF = 50.0
TARGET_FLOOR_RATIO = 2.0

FN = 2.0  # pressing force [N]
RADIUS = 0.015  # circle radius on the board [m]
PERIOD = 2.0  # one circle [s]
KP, KD = 200.0, 10.0  # tip stiffness [N/m] and damping [N·s/m] of the driver


def run_plant(seconds: float, substeps: int):
    robot = load_crane_x7()
    board = Whiteboard.horizontal()
    plant = Plant(robot, board, substeps=substeps)
    n_steps = round(seconds / plant.dt)
    centre = np.array(plant.pen_position)  # the writing pose puts the tip on the board origin
    step_wall = 0.0
    fn_sum, fn_count = 0.0, 0
    t_loop = time.perf_counter()
    for _ in range(n_steps):
        t = plant.t
        q, v = plant.q, plant.v
        J = pen_jacobian(robot, q)[:3]
        tip_v = J @ v
        fn = FN * min(1.0, t / 0.2)  # press gently first, then hold ~2 N
        ramp = min(1.0, max(0.0, (t - 0.3) / 0.5))  # then start circling
        phase = 2 * np.pi * max(0.0, t - 0.3) / PERIOD
        target = centre + ramp * RADIUS * np.array([np.cos(phase) - 1.0, np.sin(phase), 0.0])
        F = KP * (target - plant.pen_position) - KD * tip_v
        F[2] = -fn
        tau = plant.gravity() + robot.friction_torque(v) + J.T @ F
        t0 = time.perf_counter()
        plant.step(tau)
        step_wall += time.perf_counter() - t0
        if t > 0.3:
            fn_sum += plant.normal_force
            fn_count += 1
    loop_wall = time.perf_counter() - t_loop
    xy, ink = plant.ink_trace()
    stats = {
        "mean_fn": fn_sum / max(fn_count, 1),
        "ink_fraction": float(ink.mean()),
        "path_span_mm": 1000 * float(np.ptp(xy, axis=0).max()),
    }
    return plant, n_steps, step_wall, loop_wall, stats


def run_floor(n_substeps: int, h: float) -> float:
    """Wall time of n_substeps of bare ABA + semi-implicit Euler on the same model
    (the median of three runs: the loop is short, so one run is at the mercy of noise)."""
    return float(np.median([_floor_once(n_substeps, h) for _ in range(3)]))


def _floor_once(n_substeps: int, h: float) -> float:
    robot = load_crane_x7()
    model, data = robot.model, robot.model.createData()
    q = CRANE_X7_WRITING_POSE.copy()
    v = np.zeros(model.nv)
    tau = np.array(pin.computeGeneralizedGravity(model, data, q))
    t0 = time.perf_counter()
    for _ in range(n_substeps):
        a = pin.aba(model, data, q, v, tau)
        v = v + h * a
        q = q + h * v
    wall = time.perf_counter() - t0
    assert np.all(np.isfinite(q))
    return wall


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated time [s]")
    parser.add_argument(
        "--substeps", type=int, default=None, help="plant substeps (default: the plant's)"
    )
    args = parser.parse_args(argv)
    if args.seconds <= 0:
        parser.error("--seconds must be > 0")
    substeps = args.substeps
    if substeps is None:
        substeps = inspect.signature(Plant).parameters["substeps"].default
    if substeps < 1:
        parser.error("--substeps must be >= 1")

    print(f"python {platform.python_version()} ({platform.python_implementation()}), "
          f"pinocchio {pin.__version__}, numpy {np.__version__}, {platform.machine()}")
    plant, n_steps, step_wall, loop_wall, stats = run_plant(args.seconds, substeps)
    sim_time = n_steps * plant.dt
    floor_wall = run_floor(n_steps * substeps, plant.h)
    rtf = sim_time / step_wall
    ratio = step_wall / floor_wall

    print(f"scenario: CRANE-X7 pen pressing {FN:.0f} N, circling r = {RADIUS * 1000:.0f} mm "
          f"every {PERIOD:.0f} s on the board")
    print(f"  control period {plant.dt * 1000:.1f} ms, substeps {substeps} "
          f"(h = {plant.h * 1000:.2f} ms), {n_steps} steps")
    print(f"  mean normal force {stats['mean_fn']:.3f} N, "
          f"inked {100 * stats['ink_fraction']:.1f} % of steps, "
          f"path span {stats['path_span_mm']:.1f} mm")
    print(f"simulated time          {sim_time:8.3f} s")
    print(f"wall, plant.step calls  {step_wall:8.3f} s  ({1e6 * step_wall / n_steps:.1f} us/step)")
    print(f"wall, whole loop        {loop_wall:8.3f} s  "
          f"(driver incl.; RTF {sim_time / loop_wall:.1f})")
    print(f"wall, ABA floor loop    {floor_wall:8.3f} s  ({n_steps * substeps} substeps, "
          f"{1e6 * floor_wall / (n_steps * substeps):.1f} us/substep)")
    print(f"real-time factor (plant steps)  {rtf:7.1f}   target >= {TARGET_RTF:.0f}: "
          f"{'met' if rtf >= TARGET_RTF else 'NOT met'}")
    print(f"plant / floor wall-time ratio   {ratio:7.2f}   target <= {TARGET_FLOOR_RATIO:.0f}: "
          f"{'met' if ratio <= TARGET_FLOOR_RATIO else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
