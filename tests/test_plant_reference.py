"""The plant's numbers before and after its speed work: a 2 s run against stored arrays.

``tests/plant_reference.npz`` was written by this file's ``--write`` from the plant as it was
before the speed work (``python tests/test_plant_reference.py --write``; never regenerate it
to make a change pass). Two runs of 1000 control steps are replayed and compared to 1e-12:

* ``board``: the pen pressed on the board (~2 N) and pulled around a circle, an operator's
  torque on the joints for part of the time, quantised encoders (the contact law, the pen-tip
  Jacobian, friction, saturation and the encoders);
* ``free``: no board, a saturating sinusoidal torque, encoder noise (free motion, the noise
  stream of the seeded generator).

Every 10th step is stored (q, v, what the encoders read, the pen tip, the board force and its
normal part, the joint torques of the contact, the applied torque) and the ink flag of every
step, about 40 kB.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from efb_pin.dynamics import Plant, Whiteboard, load_crane_x7, pen_jacobian

FIXTURE = Path(__file__).with_name("plant_reference.npz")
N_STEPS = 1000  # 2 s at 500 Hz
EVERY = 10
KEYS = ("q", "v", "measured", "pen", "force", "normal_force", "tau_contact", "tau_applied")


def _board_run(robot) -> dict:
    board = Whiteboard.horizontal()
    plant = Plant(robot, board, seed=3)
    centre = np.array(plant.pen_position)
    out = {k: [] for k in KEYS}
    ink = []
    for k in range(N_STEPS):
        t = k * plant.dt
        q, v = np.array(plant.q), np.array(plant.v)
        J = pen_jacobian(robot, q)[:3]
        fn = 2.0 * min(1.0, t / 0.2)
        ramp = min(1.0, max(0.0, (t - 0.3) / 0.5))
        phase = 2 * np.pi * max(0.0, t - 0.3) / 1.0
        target = centre + ramp * 0.015 * np.array([np.cos(phase) - 1.0, np.sin(phase), 0.0])
        F = 200.0 * (target - np.array(plant.pen_position)) - 10.0 * (J @ v)
        F[2] = -fn
        tau = plant.gravity() + robot.friction_torque(v) + J.T @ F
        ext = 0.05 * np.sin(np.arange(7) + 7.0 * t) if 0.5 < t < 1.2 else None
        plant.step(tau, ext)
        _keep(out, plant, k)
        ink.append(plant.inking)
    return {k: np.array(v) for k, v in out.items()} | {"ink": np.array(ink, dtype=bool)}


def _free_run(robot) -> dict:
    plant = Plant(robot, None, seed=11, angle_noise=2e-4)
    q0 = np.array(plant.q)
    out = {k: [] for k in KEYS}
    for k in range(N_STEPS):
        t = k * plant.dt
        target = q0 + 0.4 * np.sin(np.arange(7) * 0.7 + 9.0 * t)
        tau = plant.gravity() + 30.0 * (target - plant.q) - 2.0 * plant.v  # saturates at times
        plant.step(tau)
        _keep(out, plant, k)
    return {k: np.array(v) for k, v in out.items()}


def _keep(out: dict, plant: Plant, k: int) -> None:
    measured = plant.measure()  # every step, so that the noise stream is drawn every step
    if k % EVERY:
        return
    for key, val in (("q", plant.q), ("v", plant.v), ("measured", measured),
                     ("pen", plant.pen_position), ("force", plant.contact_force),
                     ("normal_force", plant.normal_force), ("tau_contact", plant.tau_contact),
                     ("tau_applied", plant.tau_applied)):
        out[key].append(np.array(val, dtype=np.float64))


def reference_runs() -> dict:
    robot = load_crane_x7()
    runs = {"board": _board_run(robot), "free": _free_run(robot)}
    return {f"{run}/{key}": val for run, arrays in runs.items() for key, val in arrays.items()}


@pytest.fixture(scope="module")
def runs():
    return reference_runs()


def test_a_two_second_plant_run_equals_the_stored_one(runs):
    with np.load(FIXTURE, allow_pickle=False) as ref:
        assert set(ref.files) == set(runs)
        for key in ref.files:
            got, want = runs[key], ref[key]
            assert got.shape == want.shape, key
            if want.dtype == bool:
                np.testing.assert_array_equal(got, want, err_msg=key)
            else:
                np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12, err_msg=key)


def test_the_reference_run_presses_slides_and_saturates(runs):
    """The stored runs exercise what they are meant to: contact, ink, motion, saturation."""
    assert runs["board/ink"].mean() > 0.5
    assert np.ptp(runs["board/pen"][:, 0]) > 0.01
    assert np.abs(runs["board/normal_force"][-50:]).mean() > 1.0
    lim = load_crane_x7().torque_limit
    assert np.any(np.isclose(np.abs(runs["free/tau_applied"]), lim))


if __name__ == "__main__":
    if sys.argv[1:] == ["--write"]:
        np.savez_compressed(FIXTURE, **reference_runs())
        print(f"wrote {FIXTURE.name} ({FIXTURE.stat().st_size} bytes)")
    else:
        print(__doc__)
