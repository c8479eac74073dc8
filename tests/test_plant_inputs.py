"""What the plant takes and hands out: checked inputs, outputs that cannot rewrite its state."""

from __future__ import annotations

import numpy as np
import pytest

from efb_pin.dynamics import Plant, Whiteboard, pen_jacobian
from efb_pin.errors import InvalidInput, SimulationDiverged


def pressing_plant(robot, steps=100):
    plant = Plant(robot, Whiteboard.horizontal())
    for _ in range(steps):
        J = pen_jacobian(robot, plant.q)[:3]
        plant.step(plant.gravity() + J.T @ np.array([0.2, 0.0, -2.0]))
    return plant


def test_outputs_are_copies_or_read_only(robot):
    plant = pressing_plant(robot)
    assert plant.normal_force > 1.0
    xy, ink = plant.ink_trace()
    for name in ("q", "v", "tau_applied", "pen_position", "contact_force", "tau_contact",
                 "encoder_offset"):
        arr = getattr(plant, name)
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 123.0
    # the arrays handed out are the plant's no more: writing into copies changes nothing
    for arr in (plant.measure(), plant.trace_tip, plant.trace_ink, plant.gravity(), xy):
        arr[...] = 0
    again_xy, again_ink = plant.ink_trace()
    assert np.array_equal(again_ink, ink) and not np.array_equal(again_xy, xy)
    assert np.array_equal(plant.ink_trace()[0], plant.board.to_board(plant.trace_tip))
    free = Plant(robot, quantize=False)
    m = free.measure()
    m[0] += 1.0
    assert free.q[0] != m[0]


@pytest.mark.parametrize("bad, text", [
    ("not a torque", "not a torque"),
    (np.full(7, 1.0 + 2.0j), "complex"),
    ([0.0, 0.0, np.inf, 0.0, 0.0, 0.0, 0.0], "inf"),
    (np.array([0.0, 0.0, 0.0, -np.inf, 0.0, 0.0, 0.0]), "infinite at index [3]"),
    ([True] * 7, "bool"),
    (np.zeros(6), "(6,)"),
    ([["a"] * 7], "<U1"),
])
@pytest.mark.filterwarnings("ignore:invalid value encountered in dot:RuntimeWarning")
def test_bad_torques_are_refused_naming_the_value(robot, bad, text):
    plant = Plant(robot)
    with pytest.raises(InvalidInput, match="torque command") as info:
        plant.step(bad)
    assert text in str(info.value)
    with pytest.raises(InvalidInput, match="external torque"):
        plant.step(plant.gravity(), bad)
    assert plant.k == 0  # nothing was stepped


def test_a_nan_torque_is_a_divergence_not_an_input_error(robot):
    plant = Plant(robot)
    tau = plant.gravity()
    tau[1] = np.nan
    with pytest.raises(SimulationDiverged, match="non-finite torque"):
        plant.step(tau)
    ext = np.zeros(7)
    ext[4] = np.nan
    with pytest.raises(SimulationDiverged, match="non-finite external torque"):
        plant.step(plant.gravity(), ext)


def test_lists_and_ints_are_torques(robot):
    a, b = Plant(robot), Plant(robot)
    a.step(a.gravity().tolist())
    b.step(b.gravity())
    c = Plant(robot)
    c.step(np.zeros(7, dtype=np.int64))
    assert np.array_equal(a.q, b.q) and np.all(np.isfinite(c.q))


def test_numpy_scalars_are_accepted_for_dt_and_substeps(robot):
    plant = Plant(robot, dt=np.float64(0.002), substeps=np.int64(2))
    ref = Plant(robot, dt=0.002, substeps=2)
    for p in (plant, ref):
        for _ in range(5):
            p.step(p.gravity() + 0.1)
    assert type(plant.substeps) is int and type(plant.dt) is float
    assert np.array_equal(plant.q, ref.q)
    Plant(robot, dt=np.float32(0.004), substeps=np.int32(4))


@pytest.mark.parametrize("kwargs, text", [
    ({"substeps": True}, "substeps"), ({"substeps": 0}, "substeps"), ({"substeps": 2.0}, "substeps"),
    ({"dt": -0.002}, "dt"), ({"dt": "2 ms"}, "dt"), ({"dt": np.nan}, "dt"),
    ({"seed": -1}, "seed=-1"), ({"seed": 2**63}, "seed="), ({"seed": 1.5}, "seed=1.5"),
    ({"seed": None}, "seed=None"), ({"seed": True}, "seed=True"),
    ({"angle_noise": -1e-4}, "angle_noise"), ({"max_speed": 0.0}, "max_speed"),
])
def test_bad_settings_are_refused(robot, kwargs, text):
    with pytest.raises(InvalidInput, match=text.replace("(", r"\(").replace(")", r"\)")):
        Plant(robot, **kwargs)


def test_large_seeds_up_to_int64_work(robot):
    a, b = Plant(robot, seed=2**63 - 1), Plant(robot, seed=np.uint64(2**63 - 1))
    assert np.array_equal(a.encoder_offset, b.encoder_offset)
