"""The hierarchical runtime (efb_pin.hierarchy.runtime) and the paper's evaluation of its runs.

Most tests replay a SHORT prefix of one real bilateral demonstration of 'A' as the upper
layer and drive the follower with an UNTRAINED network (or a stand-in whose predictions
are known in closed form): the error-feedback bookkeeping, the call timing and the command
interpolation do not need a good network. Every expected value is recomputed here from the
recording itself (its follower's θ, θ̇, τ of J1 J2 J4 J5 J6 J7), not taken from the code
under test. One slow end-to-end test (``-m slow``) trains an MLP and writes 'A'.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from numpy.testing import assert_allclose, assert_array_equal

from efb_pin import study
from efb_pin.cli import main
from efb_pin.collect import record_demonstration
from efb_pin.errors import CheckpointError, InvalidInput, UnknownCharacter
from efb_pin.learning import (
    UPPER_CONTENTS,
    LowerLayer,
    Recipe,
    fit_normalizer,
    load_lower_layer,
    make_model,
    train_lower_layer,
)
from efb_pin.evaluation.trials import METRICS, summarize, trial_metrics
from efb_pin.hierarchy.runtime import run_autonomous
from efb_pin.hierarchy.upper_layer import ReplayedUpperLayer
from efb_pin.run_settings import FeedbackLaw, RunSettings, UpperTiming
from efb_pin.recording import ArmRecord, Demonstration
from synthetic import make_demo

USED = [0, 1, 3, 4, 5, 6]  # J1 J2 J4 J5 J6 J7: J3 is locked
STRIDE = 10  # 2 ms steps between network calls (20 ms)
SHORT = 400  # length of the replayed prefix: 0.8 s, 40 network steps (samples 0, 10, ..., 390)
CHANNELS = {"theta": 6, "theta,dtheta": 12, "theta,dtheta,tau": 18}
TIGHT = dict(rtol=1e-10, atol=1e-12)  # "the same computation", allowing nothing more


# ----------------------------------------------------------------------------- helpers


def follower_state(demo: Demonstration) -> np.ndarray:
    """(T, 18) [θ, θ̇, τ] of the used joints of the recording's follower."""
    f = demo.follower
    return np.concatenate([f.theta[:, USED], f.omega[:, USED], f.tau[:, USED]], axis=1)


def prefix(demo: Demonstration, T: int) -> Demonstration:
    """The first T samples of a demonstration."""

    def arm(a: ArmRecord) -> ArmRecord:
        return ArmRecord(a.theta[:T], a.omega[:T], a.tau[:T], a.tau_ref[:T])

    return dataclasses.replace(
        demo,
        leader=arm(demo.leader),
        follower=arm(demo.follower),
        board_force=demo.board_force[:T],
        pen_tip=demo.pen_tip[:T],
        pen_xy=demo.pen_xy[:T],
        ink=demo.ink[:T],
    )


def start_command(upper: Demonstration) -> np.ndarray:
    """What the runtime steers to before its first call: the recording's first follower
    state with the torque channels zeroed."""
    c = follower_state(upper)[0].copy()
    c[12:] = 0.0
    return c


def response_state(run, k: int) -> np.ndarray:
    return np.concatenate([run.theta[k, USED], run.omega[k, USED], run.tau[k, USED]])


class ShiftLower:
    """A LowerLayer stand-in with known outputs.

    ``step(f_j, f_upper)`` predicts f̂ = f_upper + ``shift`` on the upper channels (and a
    large constant on the others, which must never leak into the feedback) and commands
    ``hold + n · ramp``, where n counts the calls that were not undone: its "recurrent
    state" is that counter, so ``get_state``/``set_state`` undo a trial pass.
    """

    kind = "mlp"

    def __init__(self, upper: str, hold: np.ndarray, ramp: np.ndarray, shift: float,
                 recipe: Recipe | None = None):
        self.upper = upper
        self.upper_channels = tuple(range(CHANNELS[upper]))
        self.hold, self.ramp, self.shift = hold, ramp, shift
        self.recipe = recipe
        self.n = 0
        self.n_step_calls = 0

    def reset(self) -> None:
        self.n = 0

    def get_state(self):
        return self.n

    def set_state(self, state) -> None:
        self.n = state

    def step(self, f_j, f_upper):
        assert np.shape(f_j) == (18,) and np.shape(f_upper) == (len(self.upper_channels),)
        self.n += 1
        self.n_step_calls += 1
        f_hat = np.full(18, 1e3)
        f_hat[: len(self.upper_channels)] = np.asarray(f_upper) + self.shift
        return f_hat, self.hold + self.n * self.ramp


# ----------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread():
    """Network calls of one sample are faster and steadier on one thread."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def demo_a() -> Demonstration:
    return record_demonstration("A", 0, 0)


@pytest.fixture(scope="module")
def upper(demo_a) -> Demonstration:
    return prefix(demo_a, SHORT)


def untrained(kind: str, content: str, demo: Demonstration, seed: int = 0) -> LowerLayer:
    torch.manual_seed(seed)
    model = make_model(kind, 18 + CHANNELS[content])
    return LowerLayer(model, fit_normalizer([demo]), content)


@pytest.fixture(scope="module")
def lowers(demo_a):
    return {
        (kind, content): untrained(kind, content, demo_a)
        for kind in ("mlp", "lstm")
        for content in ("theta", "theta,dtheta,tau")
    }


@pytest.fixture(scope="module")
def shift_run_parts(upper):
    hold = start_command(upper)
    ramp = np.zeros(18)
    ramp[:6] = 2e-4  # every used joint moves 0.2 mrad per call: 8 mrad over the prefix
    return hold, ramp


@pytest.fixture(scope="module")
def mlp_checkpoint(tmp_path_factory):
    demos = [make_demo(i) for i in range(7)]
    out = tmp_path_factory.mktemp("ckpt") / "run"
    train_lower_layer(demos[:5], demos[5:], "mlp", "theta,dtheta,tau", recipe=Recipe(epochs=2),
                      out_dir=out, progress=False)
    return out


# ----------------------------------------------------------------------------- expected values


def network_steps(T: int, stride: int = STRIDE) -> int:
    """Network steps of a recording of T samples: samples 0, stride, 2·stride, ..."""
    return len(range(0, T, stride))


def target_sample(j: int, T: int, H: int = 10, R: int = 10, stride: int = STRIDE) -> int:
    """The 2 ms sample of the upper layer's held target at network step j:
    network step min(R·⌊j/R⌋ + H, last), last the recording's last network step."""
    last = network_steps(T, stride) - 1
    return stride * min(R * (j // R) + H, last)


def state_sample(j: int, T: int, stride: int = STRIDE) -> int:
    """The 2 ms sample of the upper layer's state at network step j (clamped)."""
    last = network_steps(T, stride) - 1
    return stride * min(max(j, 0), last)


def expected_inputs(lower, upper, calls, mode: str, gain: float, H: int = 10, R: int = 10):
    """target, reference, prediction and f_in at each call, recomputed from the recording and
    the predictions recorded in ``calls`` (the MLP is stateless: a first pass is recomputed)."""
    F = follower_state(upper)
    ch = slice(0, CHANNELS[lower.upper])
    T = len(upper)
    rows = []
    for i, j in enumerate(calls["j"]):
        tgt = F[target_sample(int(j), T, H, R), ch]
        ref = F[state_sample(int(j) if mode == "previous" else int(j) + 1, T), ch]
        if mode == "two_pass":
            pred = lower.step(calls["f_j"][i], tgt)[0][ch]
        else:
            pred = calls["f_hat"][i - 1][ch] if i > 0 else ref  # first call: no error yet
        rows.append((tgt, ref, pred, tgt + gain * (ref - pred)))
    return [np.array(col) for col in zip(*rows)]


CALL_KEYS = {"j", "k", "f_j", "target", "reference", "prediction", "correction", "f_in", "f_hat"}


# ----------------------------------------------------------------------------- feedback input


@pytest.mark.parametrize("content", ["theta", "theta,dtheta,tau"])
@pytest.mark.parametrize(
    "mode,gain",
    [("previous", 1.0), ("literal", 1.0), ("two_pass", 1.0), ("previous", 0.5),
     ("literal", 0.5), ("two_pass", 0.5)],
)
def test_feedback_input_matches_recomputation(lowers, upper, content, mode, gain):
    lower = lowers[("mlp", content)]
    run = run_autonomous(lower, upper, RunSettings(reading=mode, law=FeedbackLaw(kp=gain)), seed=3)
    assert run.diverged is None
    assert run.length == SHORT and len(run.theta) == SHORT
    assert run.timing == UpperTiming(10, 10)
    c = run.calls
    assert set(c) == CALL_KEYS
    n = network_steps(SHORT)
    assert_array_equal(c["j"], np.arange(n))
    assert_array_equal(c["k"], STRIDE * np.arange(n))
    for i, k in enumerate(c["k"]):  # the network sees the follower's response at k
        assert_array_equal(c["f_j"][i], response_state(run, k))
    tgt, ref, pred, f_in = expected_inputs(lower, upper, c, mode, gain)
    assert_array_equal(c["target"], tgt)
    assert_array_equal(c["reference"], ref)
    assert_allclose(c["prediction"], pred, **TIGHT)
    assert_allclose(c["f_in"], f_in, **TIGHT)
    # the correction is really there, scaled by the gain, and it is f_in - target
    assert_allclose(c["correction"], gain * (ref - pred), rtol=1e-9, atol=1e-12)
    assert_allclose(c["f_in"] - c["target"], c["correction"], rtol=1e-9, atol=1e-12)
    assert np.abs(c["correction"][1:]).min(axis=1).max() > 0
    if mode == "two_pass":  # the first pass gives an error at the very first call
        assert np.abs(c["correction"][0]).max() > 0
    else:  # no prediction before the first call: no error
        assert_array_equal(c["f_in"][0], tgt[0])
        assert_array_equal(c["correction"][0], np.zeros(CHANNELS[content]))
    # ... and it is what the network got: its prediction from it is the recorded one
    for i in range(len(c["j"])):
        assert_allclose(lower.step(c["f_j"][i], c["f_in"][i])[0], c["f_hat"][i], **TIGHT)


@pytest.mark.parametrize("law, ki, kd", [("pi", 3.0, 0.0), ("pid", 3.0, 0.005)])
def test_pi_and_pid_laws_in_a_run(lowers, upper, law, ki, kd):
    """The run applies the law to the recorded errors: recomputed here from them."""
    lower = lowers[("mlp", "theta,dtheta,tau")]
    s = RunSettings(law=FeedbackLaw(law, kp=0.8, ki=ki, kd=kd))
    run = run_autonomous(lower, upper, s, seed=4)
    c = run.calls
    e = c["reference"] - c["prediction"]
    ts, cap = 0.02, 1.0 * lower.normalizer.f_std / ki  # windup: one training std
    integral, deriv, out = np.zeros(18), np.zeros(18), []
    a = np.exp(-ts * 50.0)
    for i in range(len(e)):
        integral = np.clip(integral + ts * e[i], -cap, cap)
        if law == "pid" and i > 0:
            deriv = a * deriv + (1 - a) * (e[i] - e[i - 1]) / ts
        out.append(0.8 * e[i] + ki * integral + kd * deriv)
    assert_allclose(c["correction"], np.array(out), rtol=1e-10, atol=1e-13)
    assert np.abs(c["correction"][1:]).max() > 0
    p_run = run_autonomous(lower, upper, RunSettings(law=FeedbackLaw(kp=0.8)), seed=4)
    assert not np.allclose(p_run.theta, run.theta)
    with pytest.raises(InvalidInput, match="takes no ki/kd"):
        FeedbackLaw(ki=1.0)


def test_gain_half_is_half_the_unit_gain_correction(lowers, upper):
    """Same trial, gain 0.5 vs 1: the first correction (same state, same prediction) halves."""
    lower = lowers[("mlp", "theta,dtheta,tau")]
    runs = {g: run_autonomous(lower, upper, RunSettings(reading="two_pass", law=FeedbackLaw(kp=g)),
                              seed=4) for g in (1.0, 0.5)}
    c1, c5 = runs[1.0].calls, runs[0.5].calls
    assert_array_equal(c1["f_j"][0], c5["f_j"][0])
    assert np.abs(c1["correction"][0]).max() > 0
    assert_allclose(c5["f_in"][0] - c5["target"][0], 0.5 * (c1["f_in"][0] - c1["target"][0]),
                    rtol=1e-9, atol=1e-12)
    assert not np.allclose(runs[1.0].theta, runs[0.5].theta)


@pytest.mark.parametrize("off", [dict(feedback=False), dict(law=FeedbackLaw(kp=0.0))])
@pytest.mark.parametrize("mode", ["previous", "literal", "two_pass"])
def test_without_feedback_the_input_is_the_held_target(lowers, upper, shift_run_parts, mode, off):
    lower = lowers[("mlp", "theta,dtheta,tau")]
    run = run_autonomous(lower, upper, RunSettings(reading=mode, **off), seed=3)
    F = follower_state(upper)
    want = F[[target_sample(j, SHORT) for j in range(network_steps(SHORT))]]
    assert_array_equal(run.calls["f_in"], want)
    assert_array_equal(run.calls["target"], want)
    assert_array_equal(run.calls["correction"], np.zeros_like(want))
    # the reading does not matter then: the same trial as with 'previous'
    base = run_autonomous(lower, upper, RunSettings(feedback=False), seed=3)
    assert_array_equal(run.theta, base.theta)
    # and no trial pass is made, even for 'two_pass'
    hold, ramp = shift_run_parts
    shift = ShiftLower("theta", hold, ramp, 0.001)
    run = run_autonomous(shift, upper, RunSettings(reading=mode, **off), seed=3)
    assert shift.n_step_calls == network_steps(SHORT)
    assert_array_equal(run.calls["f_in"], want[:, :6])


@pytest.mark.parametrize("gain", [1.0, 0.5])
@pytest.mark.parametrize("mode", ["previous", "literal", "two_pass"])
def test_feedback_formula_with_a_known_predictor(upper, shift_run_parts, mode, gain):
    """f̂ = input + s: the fed input follows a recursion computed from the recording alone."""
    hold, ramp = shift_run_parts
    shift = 0.003
    lower = ShiftLower("theta,dtheta", hold, ramp, shift)
    run = run_autonomous(lower, upper, RunSettings(reading=mode, law=FeedbackLaw(kp=gain)), seed=1)
    assert run.diverged is None
    F = follower_state(upper)[:, :12]
    n = network_steps(SHORT)
    x = []
    for j in range(n):
        tgt = F[target_sample(j, SHORT)]
        if mode == "two_pass":  # the first pass predicts tgt + s for step j+1
            x.append(tgt + gain * (F[state_sample(j + 1, SHORT)] - (tgt + shift)))
        elif j == 0:
            x.append(tgt)
        else:
            ref = F[state_sample(j if mode == "previous" else j + 1, SHORT)]
            x.append(tgt + gain * (ref - (x[-1] + shift)))
    x = np.array(x)
    assert_allclose(run.calls["f_in"], x, rtol=1e-12, atol=1e-15)
    assert run.calls["prediction"].shape == (n, 12)  # the other channels (1e3) never leak
    if mode != "two_pass":
        assert_allclose(run.calls["prediction"][1:], x[:-1] + shift, rtol=1e-12, atol=1e-15)
    assert lower.n_step_calls == (2 if mode == "two_pass" else 1) * n


# ----------------------------------------------------------------------------- upper timing


def test_default_timing_holds_the_target_ten_network_steps(lowers, demo_a):
    """The paper's f_upper(k+10), updated every ten steps: over 60 network steps the target
    changes at j = 10, 20, 30, 40, 50 only; each window's target is the recording 10 network
    steps (100 samples, 200 ms) past the window start; the last window clamps at the end."""
    T = 600
    long_upper = prefix(demo_a, T)
    run = run_autonomous(lowers[("mlp", "theta")], long_upper, RunSettings(), seed=2)
    assert run.diverged is None
    assert run.timing == UpperTiming(10, 10) and run.timing.name == "paper"
    F = follower_state(long_upper)[:, :6]
    tgt = run.calls["target"]
    assert len(tgt) == 60
    changes = [j for j in range(1, 60) if not np.array_equal(tgt[j], tgt[j - 1])]
    assert changes == [10, 20, 30, 40, 50]
    for start in range(0, 50, 10):
        for j in range(start, start + 10):
            assert_array_equal(tgt[j], F[STRIDE * (start + 10)])
    for j in range(50, 60):  # 60 is past the end: the last network step (sample 590)
        assert_array_equal(tgt[j], F[590])


def test_replayed_upper_layer_on_a_whole_recording(demo_a):
    up = ReplayedUpperLayer(demo_a, UPPER_CONTENTS["theta,dtheta,tau"])
    F = follower_state(demo_a)
    T = len(demo_a)
    n = -(-T // STRIDE)  # ceil
    assert len(up) == n and n == network_steps(T)
    for j in range(n + 5):
        assert_array_equal(up.target(j), F[STRIDE * min(10 * (j // 10) + 10, n - 1)])
        assert_array_equal(up.state(j), F[STRIDE * min(j, n - 1)])


@pytest.mark.parametrize("H,R,name", [(10, 1, "sliding"), (1, 1, "next-step")])
def test_sliding_and_next_step_targets(lowers, upper, H, R, name):
    lower = lowers[("mlp", "theta")]
    run = run_autonomous(lower, upper, RunSettings(horizon=None if H == 10 else H, refresh=R),
                         seed=2)
    assert run.diverged is None
    assert run.timing == UpperTiming(H, R) and run.timing.name == name
    c = run.calls
    n = network_steps(SHORT)
    assert_array_equal(c["k"], STRIDE * np.arange(n))  # still one call per 20 ms
    F = follower_state(upper)[:, :6]
    last = n - 1
    assert_array_equal(c["target"], F[[STRIDE * min(j + H, last) for j in range(n)]])
    tgt, ref, pred, f_in = expected_inputs(lower, upper, c, "previous", 1.0, H, R)
    assert_array_equal(c["target"], tgt)
    assert_array_equal(c["reference"], F[STRIDE * np.arange(n)])
    # 'previous': the prediction for step j was made by the call at j-1
    assert_array_equal(c["prediction"][0], c["reference"][0])
    assert_array_equal(c["prediction"][1:], c["f_hat"][:-1, :6])
    assert_allclose(c["f_in"], f_in, **TIGHT)


@pytest.mark.parametrize("mode", ["previous", "two_pass"])
@pytest.mark.parametrize("H,R", [(10, 1), (1, 1)])
def test_sliding_and_next_step_with_a_known_predictor(upper, shift_run_parts, H, R, mode):
    hold, ramp = shift_run_parts
    s = 0.002
    lower = ShiftLower("theta", hold, ramp, s)
    run = run_autonomous(lower, upper, RunSettings(horizon=H, refresh=R, reading=mode),
                         seed=0)
    F = follower_state(upper)[:, :6]
    n = network_steps(SHORT)
    last = n - 1
    x = np.empty((n, 6))
    for j in range(n):
        tgt = F[STRIDE * min(j + H, last)]
        if mode == "two_pass":
            x[j] = tgt + (F[STRIDE * min(j + 1, last)] - (tgt + s))
        else:
            x[j] = tgt if j == 0 else tgt + (F[STRIDE * j] - (x[j - 1] + s))
    assert_allclose(run.calls["f_in"], x, rtol=1e-12, atol=1e-15)
    if (H, R, mode) == (1, 1, "two_pass"):  # target and reference coincide: only -s is left
        assert_allclose(run.calls["f_in"], F[[STRIDE * min(j + 1, last) for j in range(n)]] - s,
                        rtol=1e-12, atol=1e-15)


def test_timing_comes_from_the_training_recipe(upper, shift_run_parts):
    hold, ramp = shift_run_parts
    lower = ShiftLower("theta", hold, ramp, 0.0, recipe=Recipe(horizon=3, refresh=2))
    F = follower_state(upper)[:, :6]
    n = network_steps(SHORT)
    run = run_autonomous(lower, upper, RunSettings(feedback=False), seed=0)
    assert run.timing == UpperTiming(3, 2)
    assert_array_equal(run.calls["f_in"], F[[STRIDE * min(2 * (j // 2) + 3, n - 1)
                                             for j in range(n)]])
    # a setting overrides the recipe's value, the other one is still the recipe's
    run = run_autonomous(lower, upper, RunSettings(feedback=False, horizon=5), seed=0)
    assert run.timing == UpperTiming(5, 2)
    assert_array_equal(run.calls["f_in"], F[[STRIDE * min(2 * (j // 2) + 5, n - 1)
                                             for j in range(n)]])
    # no recipe: the paper's 10 / 10
    bare = ShiftLower("theta", hold, ramp, 0.0)
    run = run_autonomous(bare, upper, RunSettings(feedback=False, refresh=1), seed=0)
    assert run.timing == UpperTiming(10, 1)


def test_stride_comes_from_the_training_recipe(upper, shift_run_parts):
    hold, ramp = shift_run_parts
    lower = ShiftLower("theta", hold, ramp, 0.0, recipe=Recipe(stride=5))
    run = run_autonomous(lower, upper, RunSettings(feedback=False), seed=0)
    n = network_steps(SHORT, 5)
    assert n == 80
    assert_array_equal(run.calls["k"], np.arange(0, SHORT, 5))
    assert_array_equal(run.calls["j"], np.arange(n))
    want = follower_state(upper)[[5 * min(10 * (j // 10) + 10, n - 1) for j in range(n)], :6]
    assert_array_equal(run.calls["f_in"], want)


def test_run_settings_are_checked():
    with pytest.raises(InvalidInput, match=r"RunSettings.reading='next' is not valid; choose one of \['previous'"):
        RunSettings(reading="next")
    with pytest.raises(InvalidInput, match="feedback kp"):
        RunSettings(law=FeedbackLaw(kp=float("nan")))
    with pytest.raises(InvalidInput, match="RunSettings.law=1.0 must be a FeedbackLaw"):
        RunSettings(law=1.0)
    with pytest.raises(InvalidInput, match="horizon=0"):
        RunSettings(horizon=0)
    with pytest.raises(InvalidInput, match="refresh=2.5"):
        RunSettings(refresh=2.5)
    with pytest.raises(InvalidInput, match="refresh=True"):
        RunSettings(refresh=True)
    with pytest.raises(TypeError, match="upper_refresh"):  # the option is gone
        RunSettings(upper_refresh="every_step")
    s = RunSettings(horizon=np.int64(3))
    assert s.horizon == 3 and type(s.horizon) is int and s.refresh is None


# ----------------------------------------------------------------------------- the LSTM's state


def test_lstm_two_pass_advances_the_state_once_per_network_step(lowers, upper):
    lower = lowers[("lstm", "theta,dtheta,tau")]
    run = run_autonomous(lower, upper, RunSettings(reading="two_pass"), seed=5)
    assert run.diverged is None
    c = run.calls
    F = follower_state(upper)
    lower.reset()
    for i, j in enumerate(c["j"]):
        tgt = F[target_sample(int(j), SHORT)]
        ref = F[state_sample(int(j) + 1, SHORT)]
        assert_array_equal(c["target"][i], tgt)
        assert_array_equal(c["reference"][i], ref)
        state = lower.get_state()
        first, _ = lower.step(c["f_j"][i], tgt)
        lower.set_state(state)
        assert_allclose(c["prediction"][i], first, **TIGHT)
        assert_allclose(c["f_in"][i], tgt + (ref - first), **TIGHT)
        assert_allclose(lower.step(c["f_j"][i], c["f_in"][i])[0], c["f_hat"][i], **TIGHT)
    # the check can tell: letting the first pass advance the state too gives other outputs
    lower.reset()
    doubled = []
    for i in range(len(c["j"])):
        lower.step(c["f_j"][i], c["target"][i])
        doubled.append(lower.step(c["f_j"][i], c["f_in"][i])[0])
    assert not np.allclose(np.array(doubled)[1:], c["f_hat"][1:], rtol=1e-6, atol=1e-6)


def test_lstm_carries_its_state_from_call_to_call(lowers, upper):
    lower = lowers[("lstm", "theta")]
    run = run_autonomous(lower, upper, RunSettings(), seed=6)
    c = run.calls
    lower.reset()
    seq = np.array([lower.step(c["f_j"][i], c["f_in"][i])[0] for i in range(len(c["j"]))])
    assert_allclose(seq, c["f_hat"], **TIGHT)
    assert_allclose(c["prediction"][1:], c["f_hat"][:-1, :6], **TIGHT)
    F = follower_state(upper)[:, :6]
    assert_array_equal(c["reference"], F[STRIDE * np.arange(network_steps(SHORT))])


# ----------------------------------------------------------------------------- the command


@pytest.mark.parametrize("mode", ["previous", "two_pass"])
def test_command_is_interpolated_between_calls(upper, shift_run_parts, mode):
    """Call i commands l_i = hold + (i+1)·ramp (for time 10i+10); the command moves linearly
    from l_{i-1} (at 10i) to l_i, i.e. command[k] = hold + (k/10)·ramp at every step. With
    'two_pass' this also shows the trial pass was undone (else the ramp would be twice as steep)."""
    hold, ramp = shift_run_parts
    lower = ShiftLower("theta,dtheta,tau", hold, ramp, 0.0)
    run = run_autonomous(lower, upper, RunSettings(reading=mode), seed=0)
    k = np.arange(SHORT)
    assert_allclose(run.command, hold + (k / STRIDE)[:, None] * ramp, rtol=0, atol=1e-13)
    assert_allclose(run.command[0], start_command(upper), rtol=0, atol=0)


def test_hold_command_applies_each_prediction_at_once(upper, shift_run_parts):
    hold, ramp = shift_run_parts
    lower = ShiftLower("theta,dtheta,tau", hold, ramp, 0.0)
    run = run_autonomous(lower, upper, RunSettings(command="hold"), seed=0)
    k = np.arange(SHORT)
    assert_allclose(run.command, hold + (k // STRIDE + 1)[:, None] * ramp, rtol=0, atol=1e-13)


def test_command_interpolates_the_networks_leader_predictions(lowers, upper):
    lower = lowers[("mlp", "theta,dtheta,tau")]
    run = run_autonomous(lower, upper, RunSettings(), seed=8)
    c = run.calls
    l_hat = [start_command(upper)] + [lower.step(c["f_j"][i], c["f_in"][i])[1]
                                      for i in range(len(c["j"]))]
    for k in range(SHORT):
        i, w = divmod(k, STRIDE)
        want = (1 - w / STRIDE) * l_hat[i] + (w / STRIDE) * l_hat[i + 1]
        assert_allclose(run.command[k], want, **TIGHT)


# ----------------------------------------------------------------------------- determinism


def test_same_seed_same_trial_other_seed_other_trial(lowers, upper):
    lower = lowers[("mlp", "theta,dtheta,tau")]
    a = run_autonomous(lower, upper, RunSettings(), seed=11)
    b = run_autonomous(lower, upper, RunSettings(), seed=11)
    c = run_autonomous(lower, upper, RunSettings(), seed=12)
    assert_array_equal(a.theta, b.theta)
    assert_array_equal(a.command, b.command)
    assert not np.array_equal(a.theta, c.theta)
    assert (a.seed, c.seed) == (11, 12) and a.settings == RunSettings()


# ----------------------------------------------------------------------------- evaluation


def replay_of(demo: Demonstration, n: int | None = None, **changes):
    """An AutonomousRun-like object that drew exactly what the recording drew."""
    n = len(demo) if n is None else n
    fields = dict(theta=demo.follower.theta[:n], pen_xy=demo.pen_xy[:n], ink=demo.ink[:n],
                  seed=5, diverged=None, calls={})
    fields.update(changes)
    return SimpleNamespace(**fields)


def held_to_full_length(theta: np.ndarray, T: int) -> np.ndarray:
    """(n, C) angles extended to T rows by repeating the last row whose values are all finite
    (the pose the arm is taken to have frozen at)."""
    rows = [r for r in theta[:T]]
    while rows and not np.all(np.isfinite(rows[-1])):
        rows.pop()
    while len(rows) < T:
        rows.append(rows[-1])
    return np.array(rows)


def test_metrics_of_the_upper_recording_against_itself(demo_a):
    assert demo_a.ink.sum() > 100
    m = trial_metrics(replay_of(demo_a), demo_a)
    assert m["iou_2mm"] == 1.0 and m["iou_4mm"] == 1.0
    # the distance resamples one path and decimates the other (a quarter pixel, 62.5 µm)
    assert m["distance_mm"] == pytest.approx(0.0, abs=0.01)
    assert m["angular_mse"] == 0.0
    assert m["angular_signed_sum"] == [0.0] * 6
    assert m["seed"] == 5 and m["diverged"] is None
    assert m["ink_fraction"] == pytest.approx(demo_a.ink.mean())
    # no lower layer given: no correction spectrum
    assert (m["correction_share_above_20hz"], m["correction_lag1_autocorr"],
            m["correction_rms"]) == (None, None, 0.0)


def test_metrics_of_known_offsets(demo_a):
    T = len(demo_a)
    theta = demo_a.follower.theta + 0.01
    shifted = demo_a.pen_xy + np.array([0.001, 0.0])
    m = trial_metrics(replay_of(demo_a, theta=theta, pen_xy=shifted), demo_a)
    assert m["angular_mse"] == pytest.approx(1e-4, rel=1e-9)
    assert_allclose(m["angular_signed_sum"], [-0.01 * T] * 6, rtol=1e-9)
    assert 0.0 < m["iou_2mm"] < m["iou_4mm"] < 1.0
    assert 0.0 < m["distance_mm"] <= 1.0 + 1e-6


def test_metrics_of_a_run_cut_short(demo_a):
    """A run that diverged is scored over the recording's full length, frozen at its last
    pose: exact up to the divergence, the rest of the motion counts as error."""
    T = len(demo_a)
    n = T // 3
    m = trial_metrics(replay_of(demo_a, n, diverged="simulation diverged at step 9"), demo_a)
    th = demo_a.follower.theta[:, USED]
    held = np.concatenate([th[:n], np.repeat(th[n - 1][None, :], T - n, axis=0)])
    want = float(np.mean((th - held) ** 2))
    assert want > 1e-4  # the arm moves on after n: holding costs a lot
    assert m["angular_mse"] == pytest.approx(want, rel=1e-12)
    assert_allclose(m["angular_signed_sum"], (th - held).sum(axis=0), rtol=1e-12, atol=1e-12)
    assert 0.0 < m["iou_2mm"] < 1.0  # and the drawing misses the rest of the character
    assert m["diverged"].startswith("simulation diverged")


def test_a_run_that_diverged_at_once_cannot_beat_a_complete_one(demo_a):
    T = len(demo_a)
    th = demo_a.follower.theta[:, USED]
    complete = trial_metrics(replay_of(demo_a, theta=demo_a.follower.theta + 0.003), demo_a)
    assert complete["angular_mse"] == pytest.approx(9e-6, rel=1e-9)
    for n in (1, 2, 50):
        early = trial_metrics(replay_of(demo_a, n, diverged="boom"), demo_a)
        want = float(np.mean((th - np.repeat(th[n - 1][None, :], T, axis=0)) ** 2
                             * (np.arange(T) >= n)[:, None]))
        assert early["angular_mse"] == pytest.approx(want, rel=1e-12)
        assert early["angular_mse"] > complete["angular_mse"]


def test_a_non_finite_last_pose_is_not_held(demo_a):
    """A divergence may leave non-finite angles in the last rows: the last finite pose is held."""
    T = len(demo_a)
    n = 700
    theta = demo_a.follower.theta[:n].copy()
    theta[-1, 1] = np.nan
    theta[-2, 4] = np.inf
    m = trial_metrics(replay_of(demo_a, n, theta=theta, diverged="boom"), demo_a)
    th = demo_a.follower.theta[:, USED]
    held = held_to_full_length(theta[:, USED], T)
    assert_array_equal(held[n - 3:], np.repeat(th[n - 3][None, :], T - n + 3, axis=0))
    assert np.isfinite(m["angular_mse"])
    assert m["angular_mse"] == pytest.approx(float(np.mean((th - held) ** 2)), rel=1e-12)


def test_correction_spectrum_of_a_run_is_reported(lowers, upper, demo_a):
    """With the lower layer, the correction's rms (in training stds), its share of power
    above 20 Hz and lag-1 autocorrelation are recomputed from f_in - target here."""
    lower = lowers[("mlp", "theta,dtheta,tau")]
    run = run_autonomous(lower, upper, RunSettings(), seed=9)
    corr = run.calls["f_in"] - run.calls["target"]
    F = follower_state(demo_a)  # the normalizer was fitted on demo_a alone
    std = F.std(axis=0)
    std = np.where(std < 1e-6, 1.0, std)
    z = corr / std
    m = trial_metrics(replay_of(upper, calls=run.calls, seed=run.seed), upper, lower)
    assert m["correction_rms"] == pytest.approx(float(np.sqrt(np.mean(z**2))), rel=1e-9)
    z = z - z.mean(axis=0)
    power = (np.abs(np.fft.rfft(z, axis=0)) ** 2).sum(axis=1)
    freq = np.arange(len(power)) / (len(z) * 0.02)  # 20 ms network steps
    share = power[freq > 20.0].sum() / power[1:].sum()
    assert m["correction_share_above_20hz"] == pytest.approx(float(share), rel=1e-9)
    lag1 = np.sum(z[1:] * z[:-1]) / np.sum(z * z)
    assert m["correction_lag1_autocorr"] == pytest.approx(float(lag1), rel=1e-9)
    assert m["angular_mse"] == 0.0  # scored as the replay it is
    # without feedback there is no correction to speak of
    off = run_autonomous(lower, upper, RunSettings(feedback=False), seed=9)
    m = trial_metrics(replay_of(upper, calls=off.calls), upper, lower)
    assert m["correction_rms"] == 0.0
    assert m["correction_share_above_20hz"] is None and m["correction_lag1_autocorr"] is None


def test_summarize_mean_and_population_std():
    vals = {"iou_2mm": [1.0, 2.0, 3.0, 4.0], "iou_4mm": [0.5] * 4,
            "distance_mm": [0.0, 0.0, 2.0, 2.0], "angular_mse": [1e-4, 3e-4, 1e-4, 3e-4]}
    trials = [{m: vals[m][i] for m in METRICS} | {"diverged": d}
              for i, d in enumerate([None, None, "boom", None])]
    s = summarize(trials)
    assert set(s) == set(METRICS) | {"n_trials", "n_diverged"}
    assert s["iou_2mm"]["mean"] == 2.5
    assert s["iou_2mm"]["std"] == pytest.approx(1.25**0.5, rel=1e-15)
    assert s["iou_4mm"] == {"mean": 0.5, "std": 0.0}
    assert s["distance_mm"] == {"mean": 1.0, "std": 1.0}
    assert s["angular_mse"]["mean"] == pytest.approx(2e-4, rel=1e-12)
    assert s["angular_mse"]["std"] == pytest.approx(1e-4, rel=1e-12)
    assert (s["n_trials"], s["n_diverged"]) == (4, 1)


def test_summarize_reports_non_finite_metrics_as_null_with_a_count():
    vals = {"iou_2mm": [0.0, 0.5, 0.5], "iou_4mm": [0.1, 0.2, 0.3],
            "distance_mm": [float("inf"), 1.0, float("inf")], "angular_mse": [None, 1e-4, 2e-4]}
    trials = [{m: vals[m][i] for m in METRICS} | {"diverged": None} for i in range(3)]
    s = summarize(trials)
    assert s["distance_mm"] == {"mean": None, "std": None, "n_nonfinite": 2}
    assert s["angular_mse"] == {"mean": None, "std": None, "n_nonfinite": 1}
    assert s["iou_2mm"]["mean"] == pytest.approx(1 / 3, rel=1e-12)
    assert s["iou_4mm"]["mean"] == pytest.approx(0.2, rel=1e-12)
    json.dumps(s, allow_nan=False)  # JSON-safe: no inf, no nan


# ----------------------------------------------------------------------------- checkpoints


def test_checkpoint_loads_with_the_right_expectations(mlp_checkpoint):
    lower = load_lower_layer(mlp_checkpoint, expect_model="mlp", expect_upper="theta,dtheta,tau")
    assert lower.kind == "mlp" and lower.recipe == Recipe(epochs=2)


def test_checkpoint_of_another_kind_or_upper_is_refused(mlp_checkpoint):
    with pytest.raises(CheckpointError, match="model='mlp'.*expect_model='lstm'"):
        load_lower_layer(mlp_checkpoint, expect_model="lstm")
    with pytest.raises(CheckpointError, match="expect_upper='theta'"):
        load_lower_layer(mlp_checkpoint, expect_upper="theta")


@pytest.mark.parametrize("damage", ["truncate", "header", "empty", "sidecar"])
def test_damaged_checkpoint_is_refused(mlp_checkpoint, tmp_path, damage):
    run = tmp_path / "run"
    shutil.copytree(mlp_checkpoint, run)
    weights = run / "best.safetensors"
    data = weights.read_bytes()
    if damage == "truncate":
        weights.write_bytes(data[: len(data) // 2])
    elif damage == "header":  # header length field claims more bytes than the file has
        weights.write_bytes((2**40).to_bytes(8, "little") + data[8:])
    elif damage == "empty":
        weights.write_bytes(b"")
    else:
        (run / "best.json").write_text(json.dumps({"format": "something else"}))
    with pytest.raises(CheckpointError):
        load_lower_layer(run)


def test_unknown_character_has_no_upper_recording(tmp_path, monkeypatch):
    monkeypatch.setenv("EFB_PIN_CACHE", str(tmp_path / "cache"))
    with pytest.raises(UnknownCharacter, match="'é'"):
        study.upper_recording("é")
    assert not (tmp_path / "cache").exists()


# ----------------------------------------------------------------------------- CLI


def test_cli_run_with_an_unknown_character(mlp_checkpoint, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("EFB_PIN_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "out"
    code = main(["run", "--checkpoint", str(mlp_checkpoint), "--char", "é", "--out", str(out),
                 "--trials", "1"])
    assert code == 2
    err = capsys.readouterr().err
    assert "error" in err and "'é'" in err and "supported characters" in err
    assert not out.exists()


def test_cli_run_with_a_wrong_upper_content(mlp_checkpoint, tmp_path, capsys):
    code = main(["run", "--checkpoint", str(mlp_checkpoint), "--char", "A", "--upper", "theta",
                 "--out", str(tmp_path / "out")])
    assert code == 2
    assert "expect_upper='theta'" in capsys.readouterr().err


def test_cli_collect_zero_demonstrations(tmp_path, capsys):
    out = tmp_path / "demos.h5"
    assert main(["collect", "--char", "A", "--demos", "0", "--out", str(out)]) == 2
    assert "n_demos" in capsys.readouterr().err
    assert not out.exists()


# ----------------------------------------------------------------------------- end to end


@pytest.mark.slow
def test_trained_mlp_writes_its_own_character(tmp_path, monkeypatch):
    """Collect 7 'A' demos, train an MLP 150 epochs, write 'A' from its upper recording: the
    drawing matches the 'A' recording far better than an unrelated one ('B')."""
    monkeypatch.setenv("EFB_PIN_CACHE", str(tmp_path / "cache"))
    demos = study.demonstrations("A", 7, 0, progress=False)
    assert len(demos) == 7 and all(d.character == "A" for d in demos)
    lower, run_dir = study.lower_layer(demos, "mlp", epochs=150, progress=False)
    assert (run_dir / "best.safetensors").is_file() and run_dir.parent == tmp_path / "cache"
    up_a, up_b = study.upper_recording("A"), study.upper_recording("B")
    assert up_a.meta["index"] == study.UPPER_INDEX  # never a training demonstration
    run = run_autonomous(lower, up_a, RunSettings(), seed=1000)
    assert run.diverged is None and len(run.theta) == len(up_a)
    own = trial_metrics(run, up_a)
    n = min(len(run.theta), len(up_b))  # compare the angles over the common duration
    other = trial_metrics(replay_of(up_b, theta=run.theta[:n], pen_xy=run.pen_xy, ink=run.ink,
                                    seed=run.seed), up_b)
    assert own["iou_2mm"] > 0.2
    assert own["iou_2mm"] > 3 * other["iou_2mm"]
    assert own["iou_4mm"] > 2 * other["iou_4mm"]
    assert own["distance_mm"] < other["distance_mm"]
    assert own["angular_mse"] < 1e-3


# ----------------------------------------------------------------------------- faults


def test_a_push_changes_the_run_only_from_its_start(lowers, upper):
    lower = lowers[("mlp", "theta,dtheta,tau")]
    base = run_autonomous(lower, upper, RunSettings(), seed=9)
    pushed = run_autonomous(lower, upper, RunSettings(push_force=5.0, push_time=0.2,
                                                      push_duration=0.1), seed=9)
    k0 = 100  # 0.2 s at 2 ms: the push acts from the plant step of tick 100 on
    assert_array_equal(pushed.theta[: k0 + 1], base.theta[: k0 + 1])
    dev = np.abs(pushed.pen_xy - base.pen_xy).max(axis=1)
    assert dev[k0 + 25] > 1e-4  # 5 N for 50 ms moves the pen by more than 0.1 mm
    assert pushed.extra["push_window_s"] == pytest.approx([0.2, 0.3])
    assert base.extra["push_window_s"] is None


def test_board_offset_and_weaker_servos_reach_the_plant():
    from efb_pin.dynamics import Whiteboard, load_crane_x7
    from efb_pin.hierarchy.trial import faulty_plant

    board, robot = Whiteboard(), load_crane_x7()
    b2, r2 = faulty_plant(board, robot, RunSettings(board_offset=0.002, torque_scale=0.8))
    assert_allclose(np.asarray(b2.origin) - np.asarray(board.origin),
                    0.002 * np.asarray(board.normal), atol=1e-15)
    assert_allclose(r2.torque_limit, 0.8 * robot.torque_limit)
    assert faulty_plant(board, robot, RunSettings()) == (board, robot)
    with pytest.raises(InvalidInput, match="torque_scale"):
        RunSettings(torque_scale=0.0)


def test_recovery_time_against_a_hand_made_path():
    from efb_pin.evaluation.metrics import recovery_time

    path = np.stack([np.linspace(0, 0.05, 501), np.zeros(501)], axis=1)  # a 5 cm line
    pen = np.zeros((100, 2))
    pen[:, 0] = 0.02
    pen[:, 1] = np.where(np.arange(100) < 60, 0.004, 0.0005)  # 4 mm off until sample 60
    assert recovery_time(pen, path, t_end=40 * 0.002, dt=0.002) == pytest.approx(20 * 0.002)
    assert recovery_time(pen, path, t_end=70 * 0.002, dt=0.002) == 0.0
    pen[:, 1] = 0.004
    assert recovery_time(pen, path, t_end=0.0, dt=0.002) is None
