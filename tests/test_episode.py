"""The 500 Hz tick: what it records, when, and that timing it changes nothing."""

from __future__ import annotations

import numpy as np
import pytest

from efb_pin.collect import record_demonstration
from efb_pin.control.bilateral import BilateralController
from efb_pin.control.hybrid import HybridController
from efb_pin.dynamics import Plant, Whiteboard
from efb_pin.episode import PHASES, Arm, Episode, Recorder, TimingRecorder, follower_episode
from efb_pin.errors import InvalidInput, SimulationDiverged
from efb_pin.presets import CRANE_X7_RIG
from efb_pin.state import LOCKED_JOINT, STATE_DIM, USED_JOINTS, ArmState, arm_state

N = 150


def test_timing_recorder_records_the_same_and_times_every_phase(robot):
    timed = TimingRecorder(("leader", "follower"), board="follower")
    demo = record_demonstration("1", 0, 0, robot=robot, recorder=timed)
    plain = record_demonstration("1", 0, 0, robot=robot)
    for key, arr in demo.arrays().items():
        np.testing.assert_array_equal(arr, plain.arrays()[key], err_msg=key)
    np.testing.assert_array_equal(timed.rows("follower/tau_ref"), demo.follower.tau_ref)
    assert timed.n == len(demo) == timed.capacity
    assert set(timed.seconds) == set(PHASES)
    assert all(t >= 0 for t in timed.seconds.values())
    assert timed.seconds["plant steps"] > 0 and timed.seconds["hand"] > 0
    assert sum(timed.seconds.values()) <= timed.wall


def test_rows_are_sampled_at_k_dt(robot):
    """Row k holds the pen tip before tick k's step, i.e. after step k−1 (the plant's own trace)."""
    theta0 = robot.reference_pose
    hold = ArmState(theta0, np.zeros(7), np.zeros(7))  # the partner holds the writing pose
    rec = Recorder(("follower",), board="follower", partners=True)
    ep = follower_episode(robot, Whiteboard(), lambda k, states: (hold,), recorder=rec).run(N // 2)
    ep.run(N - N // 2)  # a second run grows the recorder; the first rows stay
    plant = ep["follower"].plant
    np.testing.assert_array_equal(rec["pen_tip"][1:], np.array(plant.trace_tip)[:-1])
    np.testing.assert_array_equal(rec["ink"][1:], plant.trace_ink[:-1])
    np.testing.assert_array_equal(rec["follower/partner_theta"], np.tile(theta0, (N, 1)))
    assert ep.k == N and ep.t == pytest.approx(N * CRANE_X7_RIG.dt)


def test_a_failing_step_keeps_its_row(robot):
    plant = Plant(robot, max_speed=1e-9)
    far = ArmState(robot.reference_pose + 0.5, np.zeros(7), np.zeros(7))
    arm = Arm("follower", plant, HybridController(robot, CRANE_X7_RIG, plant.measure()))
    rec = Recorder(("follower",))
    ep = Episode([arm], lambda k, states: (far,), recorder=rec)
    with pytest.raises(SimulationDiverged):
        ep.run(10)
    assert ep.k == 0 and rec.n == 1
    assert np.any(rec["follower/tau_ref"][0] != 0)


def test_arms_must_share_the_control_period(robot):
    slow = Plant(robot, dt=0.004)
    arm = Arm("follower", slow, HybridController(robot, CRANE_X7_RIG, slow.measure()))
    with pytest.raises(InvalidInput, match="periods"):
        Episode([arm], lambda k, s: s)


def test_bilateral_partners_are_each_other():
    a, b = ArmState(*np.zeros((3, 7))), ArmState(*np.ones((3, 7)))
    assert BilateralController.partners(0, (a, b)) == (b, a)


def test_the_state_layout_and_its_inverse():
    rng = np.random.default_rng(0)
    s = ArmState(*rng.normal(size=(3, 7)))
    x = arm_state(s)
    assert x.shape == (STATE_DIM,) and LOCKED_JOINT not in USED_JOINTS
    back = ArmState.from_channels(x)
    for name in ("theta", "omega", "tau"):
        np.testing.assert_array_equal(getattr(back, name)[list(USED_JOINTS)],
                                      getattr(s, name)[list(USED_JOINTS)])
        assert getattr(back, name)[LOCKED_JOINT] == 0.0


# ----------------------------------------------------------------------------- B arms in lockstep


class _Hold:
    """A partner rule steering every arm toward one pose, one arm or B (with ``select``)."""

    def __init__(self, target):
        self.target = target
        self.kept = []

    def __call__(self, k, states):
        (s,) = states
        theta = np.broadcast_to(self.target, s.theta.shape).copy()
        return (ArmState(theta, np.zeros_like(theta), np.zeros_like(theta)),)

    def select(self, keep):
        self.kept.append(np.asarray(keep).tolist())


def test_one_tick_for_one_arm_or_b(robot):
    """follower_trials of one seed (a single Plant) and of three (a BatchPlant, the same seed
    first) record the same rows as follower_episode's one arm, to the bit."""
    from efb_pin.episode import BatchRecorder, PlantRows, follower_trials
    from efb_pin.dynamics.batch import BatchPlant

    board = Whiteboard()
    rng = np.random.default_rng(1)
    q0 = robot.reference_pose + rng.normal(0.0, 0.01, (3, 7))
    target = robot.reference_pose + 0.02
    one = Recorder(("follower",), partners=True)
    follower_episode(robot, board, _Hold(target), q0=q0[0], seed=5, angle_noise=2e-4,
                     recorder=one).run(N)
    runs = {}
    for seeds in ([5], [5, 6, 7]):
        rec = BatchRecorder(("follower",), len(seeds), partners=True)
        ep = follower_trials(robot, board, _Hold(target), CRANE_X7_RIG, q0[: len(seeds)], seeds,
                             angle_noise=2e-4, recorder=rec).run(N)
        assert isinstance(ep["follower"].plant, PlantRows if len(seeds) == 1 else BatchPlant)
        assert list(rec.lengths["follower"]) == [N] * len(seeds)
        runs[len(seeds)] = rec
    for key in ("theta", "omega", "tau", "tau_ref", "partner_theta"):
        for rec in runs.values():
            np.testing.assert_array_equal(rec.trial(f"follower/{key}", 0),
                                          one.rows(f"follower/{key}"), err_msg=key)
    assert not np.array_equal(runs[3].trial("follower/theta", 1), one.rows("follower/theta"))


def test_a_stopped_arm_of_a_batch_leaves_its_controller_and_partner(robot):
    """A plant step that stops an arm (pushed past the speed bound) drops its row from the
    controller and the partner rule; the other arms run on as a batch without it would,
    to the bit; a single plant's divergence ends its episode."""
    from efb_pin.episode import BatchRecorder, follower_trials

    rng = np.random.default_rng(2)
    q0 = robot.reference_pose + rng.normal(0.0, 0.01, (3, 7))
    target = robot.reference_pose + 0.02

    def shove(k, arms):  # arm 1 only, from tick 20: far past 50 rad/s within a tick or two
        rows = arms[0].plant.rows
        ext = np.zeros((len(rows), 7))
        ext[rows == 1] = 0.0 if k < 20 else 1e4
        return (ext,)

    hold = _Hold(target)
    rec = BatchRecorder(("follower",), 3)
    ep = follower_trials(robot, None, hold, CRANE_X7_RIG, q0, [0, 1, 2], recorder=rec)
    ep.hand = shove
    ep.run(N)
    plant = ep["follower"].plant
    assert isinstance(plant.diverged[1], SimulationDiverged) and list(plant.rows) == [0, 2]
    assert hold.kept == [[True, False, True]]
    n1 = int(rec.lengths["follower"][1])
    assert 20 < n1 < 30 and list(rec.lengths["follower"][[0, 2]]) == [N, N]
    alone = BatchRecorder(("follower",), 2)
    follower_trials(robot, None, _Hold(target), CRANE_X7_RIG, q0[[0, 2]], [0, 2],
                    recorder=alone).run(N)
    for b, a in ((0, 0), (2, 1)):
        np.testing.assert_array_equal(rec.trial("follower/theta", b),
                                      alone.trial("follower/theta", a))
    # one trial: the single plant's SimulationDiverged is kept, the episode ends
    from efb_pin.episode import PlantRows

    rows = PlantRows(Plant(robot, max_speed=1e-9))
    arm = Arm("follower", rows, HybridController(robot, CRANE_X7_RIG, rows.measure()))
    one = Episode([arm], _Hold(robot.reference_pose + 0.5), recorder=BatchRecorder(
        ("follower",), 1))
    one.run(10)
    assert one.finished and one.k == 1 and len(rows.rows) == 0
    assert isinstance(rows.diverged[0], SimulationDiverged)
    assert list(one.recorder.lengths["follower"]) == [1]  # the failing tick keeps its row
