"""Trials in lockstep: the batched plant, controller, network and runner against their
one-at-a-time twins, to the bit (the issue asks 1e-9 rad; the encoders' quantisation turns
any rounding difference into a whole count sooner or later, so only bits are safe)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from efb_pin.dynamics import Plant, Whiteboard, pen_jacobian
from efb_pin.dynamics.batch import BatchPlant
from efb_pin.errors import InvalidInput
from efb_pin.evaluation.trials import evaluate_batch
from efb_pin.hierarchy.runtime import run_autonomous, run_batch
from efb_pin.run_settings import RunSettings
from efb_pin.learning import LowerLayer, Recipe, fit_normalizer, make_model
from efb_pin.recording import ArmRecord

FIELDS = ("theta", "omega", "tau", "command", "pen_xy", "ink")


@pytest.fixture(scope="module")
def demo():
    from efb_pin.collect import record_demonstration

    return record_demonstration("A", seed=0, index=0)


def shortened(demo, T):
    def arm(a):
        return ArmRecord(a.theta[:T], a.omega[:T], a.tau[:T], a.tau_ref[:T])

    return dataclasses.replace(demo, leader=arm(demo.leader), follower=arm(demo.follower),
                               board_force=demo.board_force[:T], pen_tip=demo.pen_tip[:T],
                               pen_xy=demo.pen_xy[:T], ink=demo.ink[:T])


def lower_layer(demo, kind, scale=1.0):
    torch.manual_seed(0)
    lower = LowerLayer(make_model(kind, 36), fit_normalizer([demo]), "theta,dtheta,tau",
                       {"recipe": Recipe().to_dict()})
    if scale != 1.0:
        with torch.no_grad():
            head = lower.model.net[-1] if kind == "mlp" else lower.model.head
            head.weight.mul_(scale)
            head.bias.mul_(scale)
    return lower


def assert_twins(seq, bat):
    assert len(seq) == len(bat)
    for a, b in zip(seq, bat):
        assert (a.seed, a.length, a.diverged, a.timing) == (b.seed, b.length, b.diverged, b.timing)
        for name in FIELDS:
            x, y = getattr(a, name), getattr(b, name)
            assert x.shape == y.shape, name
            if name in ("theta", "omega"):
                assert np.abs(x - y).max(initial=0.0) <= 1e-9, name  # the bound
            np.testing.assert_array_equal(x, y, err_msg=name)  # and in fact the bits
        assert set(a.calls) == set(b.calls)
        for key in a.calls:
            np.testing.assert_array_equal(a.calls[key], b.calls[key], err_msg=key)


# ============================================================================ the plant


def test_batch_plant_rows_are_single_plants_to_the_bit(robot):
    board = Whiteboard.horizontal()
    rng = np.random.default_rng(0)
    q0 = robot.reference_pose + rng.normal(0.0, 0.01, (4, 7))
    seeds = [3, 4, 5, 6]
    singles = [Plant(robot, board, q0=q, seed=s, angle_noise=2e-4) for q, s in zip(q0, seeds)]
    batch = BatchPlant(robot, board, q0, seeds, angle_noise=2e-4, noise_block=7)
    for k in range(150):
        taus = []
        for i, p in enumerate(singles):
            J = pen_jacobian(robot, p.q)[:3]
            push = np.array([0.5 * np.sin(0.03 * k + i), 0.3, -1.0 - i])
            taus.append(p.gravity() + J.T @ push)
        if k == 100:
            taus[2] = taus[2].copy()
            taus[2][0] = np.nan  # arm 2 diverges here; the others go on
        measured = batch.measure()
        for row, arm in enumerate(batch.rows):
            np.testing.assert_array_equal(measured[row], singles[arm].measure())
        batch.step(np.array([taus[arm] for arm in batch.rows]))
        for arm in list(batch.rows) + ([2] if k == 100 else []):
            if k == 100 and arm == 2:
                with pytest.raises(Exception) as info:
                    singles[arm].step(taus[arm])
                assert str(info.value) == str(batch.diverged[2])
                continue
            singles[arm].step(taus[arm])
        for row, arm in enumerate(batch.rows):
            np.testing.assert_array_equal(batch.q[row], singles[arm].q)
            np.testing.assert_array_equal(batch.v[row], singles[arm].v)
    assert list(batch.rows) == [0, 1, 3] and batch.steps.tolist() == [150, 150, 100, 150]
    for arm, p in enumerate(singles):
        for x, y in zip(batch.ink_trace(arm), p.ink_trace()):
            np.testing.assert_array_equal(x, y)
    assert singles[3].normal_force > 3.0 and singles[3].trace_ink.all()


def test_batch_plant_checks_its_input(robot):
    batch = BatchPlant(robot, None, np.tile(robot.reference_pose, (2, 1)), [0, 1])
    with pytest.raises(InvalidInput, match=r"\(2, 7\)"):
        batch.step(np.zeros((3, 7)))
    with pytest.raises(InvalidInput, match="arm 1"):
        batch.step(np.array([[0.0] * 7, [np.inf] + [0.0] * 6]))
    with pytest.raises(InvalidInput, match="seeds"):
        BatchPlant(robot, None, np.tile(robot.reference_pose, (2, 1)), [0])
    with pytest.raises(InvalidInput, match="seeds\\[1\\]=-3"):
        BatchPlant(robot, None, np.tile(robot.reference_pose, (2, 1)), [0, -3])


# ============================================================================ the network


@pytest.mark.parametrize("kind", ["mlp", "lstm"])
def test_step_batch_rows_are_one_sample_steps(demo, kind):
    lower = lower_layer(demo, kind)
    rng = np.random.default_rng(1)
    f, u = rng.normal(0, 0.3, (3, 5, 18)), rng.normal(0, 0.3, (3, 5, 18))
    want = []
    for b in range(5):
        lower.reset()
        want.append([lower.step(f[t, b], u[t, b]) for t in range(3)])
    for exact in (True, False):
        states = None
        for t in range(3):
            f_hat, l_hat, states = lower.step_batch(f[t], u[t], states, exact=exact)
            for b in range(5):
                if exact:
                    np.testing.assert_array_equal(f_hat[b], want[b][t][0])
                    np.testing.assert_array_equal(l_hat[b], want[b][t][1])
                else:  # one batched call: float32 rounding of another order
                    np.testing.assert_allclose(l_hat[b], want[b][t][1], rtol=1e-4, atol=1e-4)


# ============================================================================ the runner


@pytest.mark.parametrize("mode", ["previous", "literal", "two_pass"])
def test_batched_trials_are_their_sequential_twins_mlp(demo, mode):
    upper = shortened(demo, 300)
    lower = lower_layer(demo, "mlp")
    settings = RunSettings(reading=mode)
    seeds = [7, 8, 8, 30]
    seq = [run_autonomous(lower, upper, settings, seed=s) for s in seeds]
    assert_twins(seq, run_batch(lower, upper, settings, seeds))


@pytest.mark.parametrize("mode", ["previous", "two_pass"])
def test_batched_trials_are_their_sequential_twins_lstm(demo, mode):
    upper = shortened(demo, 120)
    lower = lower_layer(demo, "lstm")
    settings = RunSettings(reading=mode)
    seeds = [1, 2]
    seq = [run_autonomous(lower, upper, settings, seed=s) for s in seeds]
    assert_twins(seq, run_batch(lower, upper, settings, seeds))


def test_without_feedback_and_with_held_commands(demo):
    upper = shortened(demo, 200)
    lower = lower_layer(demo, "mlp")
    settings = RunSettings(feedback=False, command="hold")
    seq = [run_autonomous(lower, upper, settings, seed=s) for s in (0, 1)]
    assert_twins(seq, run_batch(lower, upper, settings, [0, 1]))


def test_a_diverging_trial_stops_alone(demo):
    """A lower layer whose commands are 30 times too large: seed 6 flails past 50 rad/s at
    step 563 and stops there, cut as run_autonomous cuts it; the other trials run on."""
    upper = shortened(demo, 600)
    lower = lower_layer(demo, "mlp", scale=30.0)
    seeds = list(range(8))
    seq = [run_autonomous(lower, upper, RunSettings(), seed=s) for s in seeds]
    bat = run_batch(lower, upper, RunSettings(), seeds)
    assert_twins(seq, bat)
    stopped = [r.seed for r in bat if r.diverged]
    assert stopped and len(stopped) < len(seeds)
    assert all(len(r.theta) < 600 for r in bat if r.diverged)
    assert all(len(r.theta) == 600 for r in bat if not r.diverged)


def test_run_batch_checks_its_arguments(demo):
    upper = shortened(demo, 50)
    lower = lower_layer(demo, "mlp")
    with pytest.raises(InvalidInput, match="seed"):
        run_batch(lower, upper, RunSettings(), [0, -1])
    with pytest.raises(InvalidInput, match="at least one"):
        run_batch(lower, upper, RunSettings(), [])


def test_evaluate_batch_scores_the_trials_of_evaluate(demo):
    from efb_pin.evaluation.trials import trial_metrics

    upper = shortened(demo, 400)  # the reference inks from step 251 on
    lower = lower_layer(demo, "mlp")
    ev = evaluate_batch(lower, upper, RunSettings(), trials=3, seed=4, batch=2)
    want = [trial_metrics(run_autonomous(lower, upper, RunSettings(), seed=s), upper, lower)
            for s in (4, 5, 6)]
    assert [t["seed"] for t in ev.trials] == [4, 5, 6]
    assert ev.trials == want
    assert ev.first_run.seed == 4 and ev.last_run.seed == 6


def test_faults_push_board_offset_weak_servos(demo):
    """The settings' faults (a push at the pen tip, the board moved, weaker servos) act on the
    batched trials as on the sequential ones."""
    upper = shortened(demo, 400)
    lower = lower_layer(demo, "mlp")
    settings = RunSettings(push_force=2.0, push_time=0.3, push_duration=0.2, push_angle=30.0,
                           board_offset=0.002, torque_scale=0.8)
    seq = [run_autonomous(lower, upper, settings, seed=s) for s in (2, 3)]
    bat = run_batch(lower, upper, settings, [2, 3])
    assert_twins(seq, bat)
    assert [r.extra for r in bat] == [r.extra for r in seq]
    assert bat[0].extra["push_window_s"] == pytest.approx([0.3, 0.5])


def test_parallel_aba_is_pinocchios_world_convention(robot):
    """``aba="parallel"`` (Pinocchio's abaInParallel) computes ABA in the WORLD convention:
    the bits of ``pin.aba(..., Convention.WORLD)``, within 1e-10 of the LOCAL ones the single
    plant uses (which is why it is not the default)."""
    import pinocchio as pin

    rng = np.random.default_rng(3)
    q = robot.reference_pose + rng.normal(0.0, 0.2, (5, 7))
    v, u = rng.normal(0.0, 1.0, (2, 5, 7))
    plant = BatchPlant(robot, None, q, range(5), aba="parallel")
    a = plant._accelerations(q, v, u)
    data = robot.model.createData()
    world = np.array([pin.aba(robot.model, data, *x, pin.Convention.WORLD) for x in zip(q, v, u)])
    local = np.array([pin.aba(robot.model, data, *x) for x in zip(q, v, u)])
    np.testing.assert_array_equal(a, world)
    np.testing.assert_allclose(a, local, rtol=0, atol=1e-10)
