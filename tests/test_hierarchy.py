"""The hierarchy's building blocks: the upper layer's timing (efb_pin.hierarchy.upper_layer),
the error feedback (efb_pin.hierarchy.error_feedback), and the agreement of the training
pairs with what the runtime's replayed upper layer gives.

Everything runs on synthetic demonstrations (``tests/synthetic.py``) and a tiny fake lower
layer whose predictions are known in closed form; expected values are recomputed here from
the demonstration's follower θ, θ̇, τ of J1 J2 J4 J5 J6 J7 (columns 0, 1, 3, 4, 5, 6).
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from efb_pin.errors import InvalidInput
from efb_pin.hierarchy.error_feedback import ErrorFeedback, correction_spectrum
from efb_pin.hierarchy.upper_layer import ReplayedUpperLayer
from efb_pin.learning.dataset import (
    UPPER_CONTENTS,
    coarse_pairs,
    fit_normalizer,
    make_sequence_dataset,
)
from efb_pin.presets import Recipe
from efb_pin.run_settings import (
    READINGS,
    TIMINGS,
    FeedbackLaw,
    UpperTiming,
    get_timing,
    held_target_indices,
)
from efb_pin.state import ArmState
from synthetic import make_demo

USED = [0, 1, 3, 4, 5, 6]  # J1 J2 J4 J5 J6 J7: J3 is locked
STRIDE = 10
T_DEMO = 403  # not a multiple of the stride: 41 network steps (samples 0..400), last = 40


def follower_state(demo) -> np.ndarray:
    """(T, 18) [θ, θ̇, τ] of the used joints of the demonstration's follower."""
    f = demo.follower
    return np.concatenate([f.theta[:, USED], f.omega[:, USED], f.tau[:, USED]], axis=1)


@pytest.fixture(scope="module")
def demo():
    return make_demo(3, T_DEMO)


# ----------------------------------------------------------------------------- UpperTiming


def test_default_timing_is_the_papers():
    t = UpperTiming()
    assert (t.horizon, t.refresh) == (10, 10)
    assert t.name == "paper"


@pytest.mark.parametrize(
    "name,h,r", [("paper", 10, 10), ("sliding", 10, 1), ("next-step", 1, 1)]
)
def test_named_timings(name, h, r):
    assert TIMINGS[name] == UpperTiming(h, r)
    assert UpperTiming(h, r).name == name
    assert get_timing(name) == UpperTiming(h, r)


def test_other_timings_are_named_by_their_values():
    assert UpperTiming(3, 2).name == "H3R2"
    assert UpperTiming(1, 10).name == "H1R10"
    t = UpperTiming(5, 4)
    assert get_timing(t) is t


@pytest.mark.parametrize("field", ["horizon", "refresh"])
@pytest.mark.parametrize("bad", [0, -3, 2.5, 10.0, True, "10", None])
def test_timing_validation_names_the_bad_value(field, bad):
    with pytest.raises(InvalidInput) as info:
        UpperTiming(**{field: bad})
    msg = str(info.value)
    assert f"{field}={bad!r}" in msg


def test_timing_takes_numpy_ints_and_round_trips():
    t = UpperTiming(np.int64(7), np.int32(3))
    assert (t.horizon, t.refresh) == (7, 3)
    assert type(t.horizon) is int and type(t.refresh) is int
    assert t.to_dict() == {"horizon": 7, "refresh": 3}
    assert UpperTiming.from_dict(t.to_dict()) == t
    with pytest.raises(InvalidInput, match="keys"):
        UpperTiming.from_dict({"horizon": 7})
    with pytest.raises(InvalidInput, match="keys"):
        UpperTiming.from_dict({"horizon": 7, "refresh": 3, "stride": 10})
    with pytest.raises(InvalidInput, match="horizon=0"):
        UpperTiming.from_dict({"horizon": 0, "refresh": 3})


def test_unknown_timing_name_is_refused():
    with pytest.raises(InvalidInput, match="'every_step'"):
        get_timing("every_step")


# ----------------------------------------------------------------------------- held targets


def loop_indices(n: int, h: int, r: int, last: int) -> list[int]:
    out = []
    for j in range(n):
        start = j - j % r  # the step at which the current target was taken
        out.append(min(start + h, last))
    return out


@pytest.mark.parametrize("h,r", [(10, 10), (10, 1), (1, 1), (3, 2), (1, 7), (12, 5)])
@pytest.mark.parametrize("n,last", [(0, 0), (1, 0), (40, 40), (40, 39), (61, 60), (25, 100),
                                    (30, 5)])
def test_held_target_indices_against_a_loop(h, r, n, last):
    got = held_target_indices(n, UpperTiming(h, r), last)
    assert got.dtype == np.int64 and got.shape == (n,)
    assert got.tolist() == loop_indices(n, h, r, last)


def test_held_target_of_the_paper_changes_every_ten_steps():
    idx = held_target_indices(60, UpperTiming(), 59).tolist()
    assert idx == [10] * 10 + [20] * 10 + [30] * 10 + [40] * 10 + [50] * 10 + [59] * 10


# ----------------------------------------------------------------------------- ReplayedUpperLayer


def test_replayed_upper_layer_states_and_clamping(demo):
    F = follower_state(demo)
    up = ReplayedUpperLayer(demo, UPPER_CONTENTS["theta,dtheta,tau"])
    n = len(range(0, T_DEMO, STRIDE))
    assert n == 41 and len(up) == n and up.last == n - 1
    assert_array_equal(up.states, F[::STRIDE])
    with pytest.raises(ValueError):  # read-only: nobody may change the replay
        up.states[0, 0] = 1.0
    for j in range(-3, n + 15):
        jc = min(max(j, 0), n - 1)
        assert_array_equal(up.state(j), F[STRIDE * jc])
        assert_array_equal(up.full_state(j), F[STRIDE * jc])
    for j in range(n + 15):
        want = STRIDE * min(10 * (j // 10) + 10, n - 1)
        assert up.target_index(j) == want // STRIDE
        assert_array_equal(up.target(j), F[want])
    # j = 30..39 would want step 40, the last one; 40 and on want 50: clamped at 40 too
    assert_array_equal(up.target(35), F[400])
    assert_array_equal(up.target(47), F[400])
    # returned rows are copies
    t = up.target(0)
    t[:] = 0.0
    assert_array_equal(up.target(0), F[100])


@pytest.mark.parametrize("content", ["theta", "theta,dtheta"])
@pytest.mark.parametrize("timing,h,r", [("sliding", 10, 1), ("next-step", 1, 1),
                                        (UpperTiming(4, 3), 4, 3)])
def test_replayed_upper_layer_channels_and_timings(demo, content, timing, h, r):
    F = follower_state(demo)
    ch = list(UPPER_CONTENTS[content])
    up = ReplayedUpperLayer(demo, UPPER_CONTENTS[content], timing)
    assert up.timing == UpperTiming(h, r)
    last = len(range(0, T_DEMO, STRIDE)) - 1
    for j in range(last + 3):
        assert_array_equal(up.target(j), F[STRIDE * min(r * (j // r) + h, last), ch])
        assert_array_equal(up.state(j), F[STRIDE * min(j, last), ch])
        assert up.target(j).shape == (len(ch),)


def test_replayed_upper_layer_stride(demo):
    F = follower_state(demo)
    up = ReplayedUpperLayer(demo, UPPER_CONTENTS["theta"], "paper", stride=7)
    n = len(range(0, T_DEMO, 7))
    assert len(up) == n == 58
    for j in range(n + 2):
        assert_array_equal(up.state(j), F[7 * min(j, n - 1), :6])
        assert_array_equal(up.target(j), F[7 * min(10 * (j // 10) + 10, n - 1), :6])


def test_replayed_upper_layer_refuses_bad_arguments(demo):
    with pytest.raises(InvalidInput, match="Demonstration"):
        ReplayedUpperLayer(follower_state(demo), (0, 1))
    for bad in (0, -1, 2.0, True):
        with pytest.raises(InvalidInput, match=f"stride={bad!r}"):
            ReplayedUpperLayer(demo, (0, 1), stride=bad)
    with pytest.raises(InvalidInput, match="'weekly'"):
        ReplayedUpperLayer(demo, (0, 1), "weekly")


# ----------------------------------------------------------------------------- ErrorFeedback


class FakeLower:
    """A lower layer with a known prediction: f̂ = 2·f_upper on the upper channels, f_j's
    own values plus 100 elsewhere (must never reach the feedback), plus ``n`` (the number
    of calls not undone, its "recurrent state")."""

    def __init__(self, n_upper: int, allow_calls: bool = True):
        self.n_upper = n_upper
        self.allow_calls = allow_calls
        self.n = 0
        self.calls = []

    def get_state(self):
        return self.n

    def set_state(self, state) -> None:
        self.n = state

    def step(self, f_j, f_upper):
        assert self.allow_calls, "the lower layer must not be called"
        self.calls.append((np.array(f_j), np.array(f_upper)))
        self.n += 1
        f_hat = np.asarray(f_j, dtype=float) + 100.0
        f_hat[: self.n_upper] = 2.0 * np.asarray(f_upper) + self.n
        return f_hat, np.zeros(18)


@pytest.fixture(scope="module")
def upper6(demo):
    return ReplayedUpperLayer(demo, UPPER_CONTENTS["theta"], "paper")


def f_hat_of(j: int, n_upper: int = 6) -> np.ndarray:
    """An arbitrary, distinct prediction (18,) for step j+1."""
    v = np.linspace(-1.0, 1.0, 18) * (j + 1) + 0.37 * j
    v[n_upper:] = 1e3  # channels outside the upper content
    return v


def f_now(j: int) -> np.ndarray:
    return np.cos(np.arange(18) + j)


@pytest.mark.parametrize("gain", [1.0, 0.5])
@pytest.mark.parametrize("reading", ["previous", "literal"])
def test_one_pass_readings(demo, upper6, reading, gain):
    F = follower_state(demo)[:, :6]
    last = upper6.last
    fb = ErrorFeedback(upper6, reading, FeedbackLaw(kp=gain))
    lower = FakeLower(6, allow_calls=False)  # one-pass readings never call the lower layer
    for j in range(last + 3):
        step = fb.lower_input(j, f_now(j), lower)
        tgt = F[STRIDE * min(10 * (j // 10) + 10, last)]
        assert_array_equal(step.target, tgt)
        ref = F[STRIDE * min(j if reading == "previous" else j + 1, last)]
        assert_array_equal(step.reference, ref)
        if j == 0:  # no prediction yet: no error, the target alone
            assert_array_equal(step.prediction, ref)
            assert_array_equal(step.correction, np.zeros(6))
            assert_array_equal(step.f_in, tgt)
        else:
            pred = f_hat_of(j - 1)[:6]
            assert_array_equal(step.prediction, pred)
            assert_allclose(step.correction, gain * (ref - pred), rtol=1e-14, atol=1e-15)
            assert_allclose(step.f_in, tgt + gain * (ref - pred), rtol=1e-14, atol=1e-15)
            assert np.abs(step.correction).min() > 0
        fb.observe(f_hat_of(j))


@pytest.mark.parametrize("gain", [1.0, 0.5])
def test_two_pass_reading(demo, upper6, gain):
    F = follower_state(demo)[:, :6]
    last = upper6.last
    fb = ErrorFeedback(upper6, "two_pass", FeedbackLaw(kp=gain))
    lower = FakeLower(6)
    for j in range(last + 3):
        lower.n = 5 * j + 1  # some recurrent state
        f = f_now(j)
        step = fb.lower_input(j, f, lower)
        assert lower.n == 5 * j + 1  # the trial pass was undone
        assert len(lower.calls) == j + 1  # exactly one trial call per step ...
        f_first, u_first = lower.calls[-1]
        tgt = F[STRIDE * min(10 * (j // 10) + 10, last)]
        assert_array_equal(f_first, f)  # ... on the current state and the uncorrected target
        assert_array_equal(u_first, tgt)
        ref = F[STRIDE * min(j + 1, last)]
        pred = 2.0 * tgt + (5 * j + 2)
        assert_array_equal(step.target, tgt)
        assert_array_equal(step.reference, ref)
        assert_allclose(step.prediction, pred, rtol=1e-14, atol=1e-15)
        assert_allclose(step.f_in, tgt + gain * (ref - pred), rtol=1e-14, atol=1e-14)
        assert np.abs(step.correction).min() > 0  # an error from the very first step
        fb.observe(np.full(18, 1e6))  # the previous call's prediction plays no part


def test_gain_scales_the_correction(demo, upper6):
    steps = {}
    for g in (1.0, 0.5, -2.0):
        for reading in READINGS:
            fb = ErrorFeedback(upper6, reading, FeedbackLaw(kp=g))
            lower = FakeLower(6)
            out = []
            for j in range(15):
                out.append(fb.lower_input(j, f_now(j), lower).correction)
                fb.observe(f_hat_of(j))
            steps[g, reading] = np.array(out)
    for reading in READINGS:
        one = steps[1.0, reading]
        assert np.abs(one[1:]).min() > 0
        assert_allclose(steps[0.5, reading], 0.5 * one, rtol=1e-14, atol=1e-15)
        assert_allclose(steps[-2.0, reading], -2.0 * one, rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("reading", READINGS)
@pytest.mark.parametrize("off", [dict(enabled=False), dict(law=FeedbackLaw(kp=0.0)),
                                 dict(law=FeedbackLaw(kp=0))])
def test_disabled_feedback_gives_the_target_exactly(demo, upper6, reading, off):
    F = follower_state(demo)[:, :6]
    fb = ErrorFeedback(upper6, reading, **off)
    assert not fb.active
    lower = FakeLower(6, allow_calls=False)  # not even two_pass calls it
    for j in range(upper6.last + 2):
        step = fb.lower_input(j, f_now(j), lower)
        tgt = F[STRIDE * min(10 * (j // 10) + 10, upper6.last)]
        assert_array_equal(step.f_in, tgt)
        assert_array_equal(step.correction, np.zeros(6))
        fb.observe(f_hat_of(j))


def test_reset_forgets_the_prediction(demo, upper6):
    F = follower_state(demo)[:, :6]
    fb = ErrorFeedback(upper6, "previous")
    fb.lower_input(0, f_now(0), None)
    fb.observe(f_hat_of(0))
    assert np.abs(fb.lower_input(1, f_now(1), None).correction).min() > 0
    fb.reset()
    step = fb.lower_input(1, f_now(1), None)
    assert_array_equal(step.correction, np.zeros(6))
    assert_array_equal(step.f_in, F[100])


def test_feedback_on_a_subset_of_channels(demo):
    """Only the upper channels of f̂ enter; the others (1e3 here) never do."""
    F = follower_state(demo)[:, :12]
    up = ReplayedUpperLayer(demo, UPPER_CONTENTS["theta,dtheta"], "next-step")
    fb = ErrorFeedback(up, "previous")
    fb.lower_input(0, f_now(0), None)
    fb.observe(f_hat_of(0, 12))
    step = fb.lower_input(1, f_now(1), None)
    assert step.f_in.shape == (12,)
    assert_allclose(step.f_in, F[20] + (F[10] - f_hat_of(0, 12)[:12]), rtol=1e-14, atol=1e-15)


def test_feedback_arguments_are_checked(upper6):
    with pytest.raises(InvalidInput, match="'next'"):
        ErrorFeedback(upper6, "next")
    for bad in (0.5, "p", True, None):  # the gain is the law's: no second spelling
        with pytest.raises(InvalidInput, match="law must be a FeedbackLaw"):
            ErrorFeedback(upper6, "previous", bad)


# ----------------------------------------------------------------------------- correction spectrum


def test_alternation_is_all_above_20hz():
    n = 64
    alt = (-1.0) ** np.arange(n)
    c = np.stack([alt, 3.0 * alt, -0.5 * alt], axis=1)
    sp = correction_spectrum(c, np.array([1.0, 3.0, 0.5]))
    assert sp["share_above_20hz"] == pytest.approx(1.0, abs=1e-12)
    assert sp["lag1_autocorr"] == pytest.approx(-(n - 1) / n, abs=1e-12)
    assert sp["lag1_autocorr"] < -0.98
    assert sp["rms"] == pytest.approx(1.0, rel=1e-12)  # each channel is ±1 in its own scale
    assert max(sp["freq_hz"]) == pytest.approx(25.0)  # Nyquist of 20 ms steps
    assert len(sp["power"]) == len(sp["freq_hz"]) == n // 2 + 1


def test_slow_sine_is_all_below_20hz():
    dt = 0.02
    t = np.arange(250) * dt  # 5 s: five periods of 1 Hz
    c = np.stack([np.sin(2 * np.pi * t), 0.1 * np.cos(2 * np.pi * t)], axis=1)
    sp = correction_spectrum(c, np.array([1.0, 0.1]), dt)
    assert sp["share_above_20hz"] == pytest.approx(0.0, abs=1e-12)
    # a sampled sinusoid: lag-1 autocorrelation cos(ω·dt), less the one missing product
    assert sp["lag1_autocorr"] == pytest.approx(np.cos(2 * np.pi * dt) * 249 / 250, abs=1e-3)
    assert sp["lag1_autocorr"] > 0.98
    assert sp["rms"] == pytest.approx(np.sqrt(0.5), rel=1e-9)
    freq = np.array(sp["freq_hz"])
    assert freq[int(np.argmax(sp["power"]))] == pytest.approx(1.0)


def test_spectrum_with_a_period_dt():
    """``dt`` sets the frequency axis: at 2 ms steps the alternation is at 250 Hz (above
    20 Hz) and a 10 Hz sine is below 20 Hz."""
    n = 100
    alt = (-1.0) ** np.arange(n)[:, None]
    assert correction_spectrum(alt, np.ones(1), 0.002)["share_above_20hz"] == pytest.approx(1.0)
    t = np.arange(500) * 0.002
    sp = correction_spectrum(np.sin(2 * np.pi * 10.0 * t)[:, None], np.ones(1), 0.002)
    assert sp["share_above_20hz"] == pytest.approx(0.0, abs=1e-12)


def test_zero_or_too_short_correction_gives_none():
    sp = correction_spectrum(np.zeros((40, 6)), np.ones(6))
    assert sp["share_above_20hz"] is None and sp["lag1_autocorr"] is None
    assert sp["rms"] == 0.0
    sp = correction_spectrum(np.ones((3, 2)), np.ones(2))  # fewer than 4 steps
    assert sp["share_above_20hz"] is None and sp["lag1_autocorr"] is None
    assert sp["rms"] == pytest.approx(1.0)
    sp = correction_spectrum(np.zeros((0, 2)), np.ones(2))
    assert sp["share_above_20hz"] is None and sp["rms"] == 0.0


@pytest.mark.parametrize("shape,scale", [((40,), (1,)), ((40, 6), (5,)), ((40, 6), (6, 1)),
                                         ((2, 40, 6), (6,))])
def test_spectrum_shapes_are_checked(shape, scale):
    with pytest.raises(InvalidInput, match="correction"):
        correction_spectrum(np.ones(shape), np.ones(scale))


# ----------------------------------------------------------------------------- training pairs


@pytest.mark.parametrize("timing", ["paper", "sliding", "next-step", UpperTiming(3, 2)])
@pytest.mark.parametrize("content", ["theta", "theta,dtheta,tau"])
def test_training_pairs_present_the_runtimes_upper_input(demo, timing, content):
    """Offset 0 of the training pairs is the runtime's clock (network step j = sample 10·j):
    its upper part at row j is what ReplayedUpperLayer.target(j) gives the network at j, for
    the same recording and timing (both clamp at network step 40, the last one)."""
    t = get_timing(timing)
    recipe = Recipe(horizon=t.horizon, refresh=t.refresh)
    ch = UPPER_CONTENTS[content]
    up = ReplayedUpperLayer(demo, ch, t)
    inputs, _ = coarse_pairs(demo, content, recipe)[0]
    n_rows = len(range(0, T_DEMO, STRIDE)) - 1  # the last network step has no target
    assert inputs.shape == (n_rows, 18 + len(ch)) and n_rows == len(up) - 1
    runtime = np.array([up.target(j) for j in range(n_rows)])
    assert_array_equal(inputs[:, 18:], runtime)
    # the current-state part is the runtime's f_j of a perfect replay: the state at j
    assert_array_equal(inputs[:, :18], np.array([up.full_state(j) for j in range(n_rows)]))
    # and both are the recording 10·min(R·⌊j/R⌋ + H, 40) samples in
    F = follower_state(demo)
    want = [STRIDE * min(t.refresh * (j // t.refresh) + t.horizon, 40) for j in range(n_rows)]
    assert_array_equal(runtime, F[want][:, list(ch)])


@pytest.mark.parametrize("timing", ["paper", "sliding", "next-step"])
def test_normalised_dataset_presents_the_runtimes_upper_input(demo, timing):
    t = get_timing(timing)
    recipe = Recipe(horizon=t.horizon, refresh=t.refresh)
    content = "theta,dtheta"
    ch = list(UPPER_CONTENTS[content])
    demos = [demo, make_demo(4, 387)]
    norm = fit_normalizer(demos)
    ds = make_sequence_dataset(demos, norm, content, recipe)
    for d_index, d in enumerate(demos):
        src = ds.source.numpy()
        row = int(np.flatnonzero((src[:, 0] == d_index) & (src[:, 1] == 0))[0])
        up = ReplayedUpperLayer(d, tuple(ch), t)
        L = int(ds.lengths[row])
        assert L == len(up) - 1
        want = np.array([up.target(j) for j in range(L)])
        z = (want - norm.f_mean[ch]) / norm.f_std[ch]
        got = ds.inputs[row, :L, 18:].numpy().astype(np.float64)
        assert_allclose(got, z, rtol=1e-6, atol=1e-6)  # float32 storage
        # the training pairs differ between timings: the check can tell them apart
        other = ReplayedUpperLayer(d, tuple(ch), "next-step" if timing != "next-step" else "paper")
        z_other = (np.array([other.target(j) for j in range(L)]) - norm.f_mean[ch]) / norm.f_std[ch]
        assert not np.allclose(got, z_other, rtol=1e-3, atol=1e-3)


# ----------------------------------------------------------------------------- PI / PID laws


def law_loop(errors: np.ndarray, kp, ki, kd, windup_abs, ts=0.02, wd=50.0, pid=False):
    """The PI/PID law written out step by step (an independent reference)."""
    integral = np.zeros(errors.shape[1])
    deriv = np.zeros(errors.shape[1])
    last = None
    out = []
    a = np.exp(-ts * wd)
    for e in errors:
        integral = integral + ts * e
        if ki:
            integral = np.minimum(np.maximum(integral, -windup_abs / ki), windup_abs / ki)
        c = kp * e + ki * integral
        if pid:
            if last is not None:
                deriv = a * deriv + (1 - a) * (e - last) / ts
            last = e
            c = c + kd * deriv
        out.append(c)
    return np.array(out)


@pytest.mark.parametrize("law, kp, ki, kd", [("pi", 0.5, 5.0, 0.0), ("pid", 1.0, 2.0, 0.01),
                                               ("pi", 0.0, 50.0, 0.0)])
def test_pi_pid_laws_against_a_loop(demo, upper6, law, kp, ki, kd):
    scale = np.full(6, 0.05)
    fb = ErrorFeedback(upper6, "previous", law=FeedbackLaw(law, kp=kp, ki=ki, kd=kd), scale=scale)
    lower = FakeLower(6, allow_calls=False)
    errors, corrections = [], []
    for j in range(upper6.last + 1):
        step = fb.lower_input(j, f_now(j), lower)
        errors.append(step.reference - step.prediction)
        corrections.append(step.correction)
        assert_allclose(step.f_in, step.target + step.correction, rtol=1e-14, atol=1e-15)
        fb.observe(f_hat_of(j))
    want = law_loop(np.array(errors), kp, ki, kd, 1.0 * scale, pid=law == "pid")
    assert_allclose(np.array(corrections), want, rtol=1e-12, atol=1e-14)
    if law == "pi" and kp == 0:  # a pure integrator reaches its clamp: windup·σ
        assert np.abs(np.array(corrections)).max() == pytest.approx(0.05, rel=1e-12)


def test_p_law_is_the_papers_formula(demo, upper6):
    """f_in = f_upper(k+10) + g·(f_upper(k) − f̂(k)), g = kp = 0.7, from the recording alone."""
    F = follower_state(demo)[:, :6]
    b = ErrorFeedback(upper6, "previous", law=FeedbackLaw("p", kp=0.7))
    for j in range(20):
        sb = b.lower_input(j, f_now(j), None)
        tgt, ref = F[STRIDE * min(10 * (j // 10) + 10, upper6.last)], F[STRIDE * j]
        pred = ref if j == 0 else f_hat_of(j - 1)[:6]
        assert_array_equal(sb.f_in, tgt + 0.7 * (ref - pred))
        b.observe(f_hat_of(j))


def test_feedback_law_validation():
    with pytest.raises(InvalidInput, match="feedback law='pd'"):
        FeedbackLaw("pd")
    with pytest.raises(InvalidInput, match="takes no ki/kd"):
        FeedbackLaw("p", ki=1.0)
    with pytest.raises(InvalidInput, match="takes no kd"):
        FeedbackLaw("pi", ki=1.0, kd=0.1)
    with pytest.raises(InvalidInput, match="feedback ki must be a finite number, got nan"):
        FeedbackLaw("pi", ki=float("nan"))
    with pytest.raises(InvalidInput, match="needs scale"):
        ErrorFeedback(ReplayedUpperLayer(make_demo(0, T=403), UPPER_CONTENTS["theta"]), law=FeedbackLaw("pi", ki=1.0))


# ----------------------------------------------------------------------------- the partner


class RowLower:
    """A stateless lower layer whose batched call is its one-sample call row by row."""

    upper_channels = tuple(range(6))
    recipe = None

    def reset(self):
        pass

    def get_state(self):
        return None

    def set_state(self, state):
        pass

    def step(self, f_j, f_upper):
        f_hat = np.array(f_j, dtype=float)
        f_hat[:6] = 0.5 * np.asarray(f_upper) + 0.01
        return f_hat, 0.9 * np.asarray(f_j, dtype=float)

    def step_batch(self, f, u, states=None, exact=True):
        out = [self.step(a, b) for a, b in zip(f, u)]
        return np.array([o[0] for o in out]), np.array([o[1] for o in out]), None


@pytest.mark.parametrize("reading", ["previous", "two_pass"])
def test_partner_of_b_trials_is_b_partners_of_one(upper6, reading):
    """One partner driving three trials (states (b, 7)) commands each row as a partner of
    that trial alone (states (7,)) does; a dropped trial leaves the others as they were."""
    from efb_pin.hierarchy.partner import CALL_KEYS, LowerLayerPartner

    law = FeedbackLaw(kp=0.7)
    batch = LowerLayerPartner(RowLower(), [ErrorFeedback(upper6, reading, law) for _ in range(3)],
                              upper6, STRIDE, "interpolate")
    alone = [LowerLayerPartner(RowLower(), [ErrorFeedback(upper6, reading, law)], upper6, STRIDE,
                               "interpolate") for _ in range(3)]
    for p in (batch, *alone):
        p.reset()
    rng = np.random.default_rng(0)
    rows = [0, 1, 2]
    for k in range(45):
        s = [rng.normal(0.0, 0.1, (3, 7)) for _ in range(3)]  # theta, omega, tau of 3 arms
        got = batch(k, [ArmState(*(x[rows] for x in s))])[0]
        for i, t in enumerate(rows):
            want = alone[t](k, [ArmState(*(x[t] for x in s))])[0]
            for name in ("theta", "omega", "tau"):
                np.testing.assert_array_equal(getattr(got, name)[i], getattr(want, name))
        if k == 25:  # trial 1 stops
            batch.select(np.array([True, False, True]))
            rows = [0, 2]
            assert batch.trials == [0, 2]
    for t in (0, 2):
        for key in CALL_KEYS:
            np.testing.assert_array_equal(np.array(batch.calls[t][key]),
                                          np.array(alone[t].calls[0][key]), err_msg=key)
    assert len(batch.calls[1]["j"]) == 3 and len(batch.calls[0]["j"]) == 5
