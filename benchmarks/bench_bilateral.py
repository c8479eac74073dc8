"""Speed of bilateral writing: both arms, observers, controllers, the operator, recording.

    python benchmarks/bench_bilateral.py [--char B] [--repeat 3]

What is timed is the library's own tick, through the recorder of the episode that
:func:`efb_pin.collect.record_demonstration` runs: a simulated person writes ``--char`` on the
leader, the follower writes on the board, and every signal is kept in preallocated arrays
every 2 ms. A plain recorder that notes when the first tick starts and the last one ends gives
the loop's wall time (set-up, inverse kinematics and packing the recording are left out); it
is compared with a floor loop that only steps two arms by ``pin.aba`` and semi-implicit Euler
with the plant's substeps (two arms × substeps ABA calls per control period): what any
ABA-based bilateral simulation pays. Both run in the same process, alternately, ``--repeat``
times after a short warm-up; the best time of each is reported (the least disturbed by other
processes).

A second pass records through a :class:`efb_pin.episode.TimingRecorder`, which adds up the
wall time of each phase of the tick (recording, the person's hand, encoders, observers,
control law, plant steps), and checks that it reproduces the first pass bit for bit, so the
breakdown describes the code that was timed.

Targets: real-time factor (simulated time / wall time of the loop) >= 30 on one core, and
loop wall time <= 3.5x the floor's. The last line of the output is one line of JSON with the
figures.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core: no BLAS threads (set before numpy loads)

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from time import perf_counter  # noqa: E402

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from efb_pin.collect import CollectionSetup, record_demonstration  # noqa: E402
from efb_pin.dynamics import load_crane_x7  # noqa: E402
from efb_pin.episode import PHASES, Recorder, TimingRecorder  # noqa: E402

TARGET_RTF = 30.0
TARGET_FLOOR_RATIO = 3.5
SEED, INDEX = 0, 0
ARMS = ("leader", "follower")


class WallClock(Recorder):
    """A plain recorder that also notes when each tick starts and ends."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.starts: list[float] = []
        self.ends: list[float] = []

    def begin(self, k, arms):
        self.starts.append(perf_counter())
        super().begin(k, arms)

    def phase(self, name):
        if name == "plant steps":
            self.ends.append(perf_counter())

    @property
    def ticks(self) -> np.ndarray:
        """Wall time of every tick [s]."""
        return np.array(self.ends) - np.array(self.starts[: len(self.ends)])

    @property
    def wall(self) -> float:
        return self.ends[-1] - self.starts[0]


def record(char: str, setup: CollectionSetup, robot, recorder_cls=WallClock):
    """One demonstration of ``char`` and the recorder its episode ran with."""
    rec = recorder_cls(ARMS, board="follower", nv=robot.nv)
    return record_demonstration(char, SEED, INDEX, setup, robot, recorder=rec), rec


def same(a, b) -> bool:
    return all(np.array_equal(x, b.arrays()[key]) for key, x in a.arrays().items())


def run_floor(robot, n: int, substeps: int, h: float, q0: np.ndarray) -> np.ndarray:
    """Wall times of n control periods of two bare arms: substeps × (ABA + Euler) each.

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
    times = np.empty(n)
    for k in range(n):
        t0 = perf_counter()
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
        times[k] = perf_counter() - t0
    assert all(np.all(np.isfinite(arm[1])) for arm in arms)
    return times


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--char", default="B", help="character written (default B, 15 s)")
    parser.add_argument("--repeat", type=int, default=3, help="timed repetitions (best is kept)")
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error("--repeat must be >= 1")

    setup = CollectionSetup()
    robot = load_crane_x7()
    dt = setup.gains.dt

    print(f"python {platform.python_version()} ({platform.python_implementation()}), "
          f"pinocchio {pin.__version__}, numpy {np.__version__}, {platform.machine()}, "
          f"{os.cpu_count()} cpu(s) visible, BLAS threads {os.environ['OMP_NUM_THREADS']}")

    t_whole = time.perf_counter()
    demo, _ = record(args.char, setup, robot)
    t_whole = time.perf_counter() - t_whole
    n = len(demo)
    sim_time = n * dt
    substeps = setup.substeps
    h = dt / substeps
    q_start = demo.leader.theta[0]
    run_floor(robot, min(n, 250), substeps, h, q_start)  # warm-up (the first demo was the loop's)
    walls, ticks, floors = [], [], []
    for _ in range(args.repeat):
        again, r = record(args.char, setup, robot)
        walls.append(r.wall)
        ticks.append(r.ticks)
        floors.append(run_floor(robot, n, substeps, h, q_start))
        if not same(demo, again):
            print("repetitions differ: the loop is not deterministic")
            return 1
    # each tick's least disturbed time over the repetitions, summed (a preempted tick shows
    # in one repetition, rarely in all); the floor's periods are summed the same way
    wall = float(np.min(ticks, axis=0).sum())
    floor = float(np.min(floors, axis=0).sum())
    rtf, ratio = sim_time / wall, wall / floor

    timed_demo, timed = record(args.char, setup, robot, TimingRecorder)
    parts, wall2 = timed.seconds, timed.wall
    identical = same(demo, timed_demo)

    fn = demo.board_force @ setup.board.normal
    print(f"scenario: bilateral writing of {args.char!r} (seed {SEED}, index {INDEX}), "
          f"{sim_time:.2f} s simulated, {n} steps of {dt * 1000:.0f} ms, plant substeps {substeps}")
    print(f"  pen down {100 * demo.ink.mean():.0f} % of steps, mean force when inking "
          f"{fn[demo.ink].mean() if demo.ink.any() else 0.0:.2f} N")
    print(f"wall, bilateral episode {wall:8.3f} s  ({1e6 * wall / n:.1f} us/step; each tick's "
          f"best of {args.repeat}; whole loops {', '.join(f'{x:.3f}' for x in walls)})")
    print(f"wall, ABA floor loop    {floor:8.3f} s  (2 arms x {substeps} substeps x {n} steps, "
          f"{1e6 * floor / (2 * substeps * n):.1f} us/ABA+Euler; "
          f"totals {', '.join(f'{x.sum():.3f}' for x in floors)})")
    print(f"record_demonstration({args.char!r}) whole: {sim_time:.2f} s simulated in "
          f"{t_whole:.3f} s (RTF {sim_time / t_whole:.1f}, set-up, IK and packing included)")
    print(f"real-time factor (loop)       {rtf:7.1f}   target >= {TARGET_RTF:.0f}: "
          f"{'met' if rtf >= TARGET_RTF else 'NOT met'}")
    print(f"loop / floor wall-time ratio  {ratio:7.2f}   target <= {TARGET_FLOOR_RATIO}: "
          f"{'met' if ratio <= TARGET_FLOOR_RATIO else 'NOT met'}")
    total = sum(parts.values())
    print(f"breakdown (second pass, {wall2:.3f} s wall incl. timer overhead; reproduces the first "
          f"pass bit for bit: {'yes' if identical else 'NO'}):")
    for name in PHASES:
        share = parts[name] / wall2
        print(f"  {name:<12} {parts[name]:7.3f} s  {100 * share:5.1f} %  "
              f"{1e6 * parts[name] / n:6.1f} us/step  ({parts[name] / floor:4.2f} x floor)")
    print(f"  {'(timers)':<12} {wall2 - total:7.3f} s  {100 * (wall2 - total) / wall2:5.1f} %")
    print(json.dumps({
        "bench": "bilateral", "rtf": round(rtf, 1), "ratio_to_floor": round(ratio, 2),
        "us_per_step": round(1e6 * wall / n, 2),
        "floor_us_per_aba_euler": round(1e6 * floor / (2 * substeps * n), 2),
        "steps": n, "char": args.char, "repeat": args.repeat,
        "breakdown_us_per_step": {k: round(1e6 * v / n, 2) for k, v in parts.items()},
        "target_rtf": TARGET_RTF, "target_ratio": TARGET_FLOOR_RATIO,
        "identical_passes": identical, "load_average": round(os.getloadavg()[0], 2),
    }))
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
