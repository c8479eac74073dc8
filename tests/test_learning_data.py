"""The lower layer's data recipe: down-sampling, filtering, pairs, padding, normalisation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from efb_pin.control.filters import offline_lowpass as lowpass
from efb_pin.errors import InvalidInput
from efb_pin.learning.dataset import (
    UPPER_CONTENTS,
    Normalizer,
    add_input_noise,
    build_dataset,
    coarse_pairs,
    data_hash,
    fit_normalizer,
    pad_last,
    split_demonstrations,
)
from efb_pin.presets import Recipe
from efb_pin.state import STATE_DIM, arm_state
from efb_pin.recording import ArmRecord, Demonstration
from synthetic import make_demo as _make_demo



def make_demo(seed: int = 0, T: int = 600) -> Demonstration:
    return _make_demo(seed, T)


def with_follower(
    demo: Demonstration, theta=None, omega=None, tau=None, leader_theta=None
) -> Demonstration:
    f, l = demo.follower, demo.leader
    fol = ArmRecord(
        theta=f.theta if theta is None else theta,
        omega=f.omega if omega is None else omega,
        tau=f.tau if tau is None else tau,
        tau_ref=f.tau_ref,
    )
    lea = ArmRecord(
        theta=l.theta if leader_theta is None else leader_theta,
        omega=l.omega,
        tau=l.tau,
        tau_ref=l.tau_ref,
    )
    return Demonstration(
        character=demo.character,
        seed=demo.seed,
        dt=demo.dt,
        leader=lea,
        follower=fol,
        board_force=demo.board_force,
        pen_tip=demo.pen_tip,
        pen_xy=demo.pen_xy,
        ink=demo.ink,
        meta=demo.meta,
    )


def test_state_layout_skips_j3():
    d = make_demo(0, T=40)
    f = arm_state(d.follower)
    assert f.shape == (40, 18)
    np.testing.assert_array_equal(f[:, 0:2], d.follower.theta[:, [0, 1]])
    np.testing.assert_array_equal(f[:, 2:6], d.follower.theta[:, 3:7])
    np.testing.assert_array_equal(f[:, 6:12], d.follower.omega[:, [0, 1, 3, 4, 5, 6]])
    np.testing.assert_array_equal(f[:, 12:18], d.follower.tau[:, [0, 1, 3, 4, 5, 6]])


def test_shifted_downsampling_counts_and_values():
    demo = make_demo(0, T=605)
    pairs = coarse_pairs(demo, "theta", Recipe())
    assert len(pairs) == 10
    # offsets 0..4 see 61 fine samples (60 pairs), offsets 5..9 see 60 (59 pairs)
    assert [len(x) for x, _ in pairs] == [60] * 5 + [59] * 5
    f = arm_state(demo.follower)
    x, y = pairs[3]
    assert x.shape == (60, 18 + 6) and y.shape == (60, 36)
    np.testing.assert_array_equal(x[:, :18], f[3:600:10])
    # the paper's timing (H = R = 10 network steps): the upper input at network step j is
    # the state at network step 10*(j//10) + 10 of the same shifted sequence, clamped at its
    # last step (60 here): it changes exactly every 10 steps
    coarse = f[3::10]
    for j in range(60):
        want = coarse[min(10 * (j // 10) + 10, 60), :6]
        np.testing.assert_array_equal(x[j, 18:], want)
    changes = np.flatnonzero(np.any(np.diff(x[:, 18:], axis=0) != 0, axis=1)) + 1
    assert changes.tolist() == [10, 20, 30, 40, 50]
    # the next-step ablation (H = R = 1) hands over the state one network step ahead
    xn, _ = coarse_pairs(demo, "theta", Recipe(horizon=1, refresh=1))[3]
    np.testing.assert_array_equal(xn[:, 18:], f[13:605:10, :6])
    # sliding (R = 1): ten network steps ahead at every step, clamped at the end
    xs, _ = coarse_pairs(demo, "theta", Recipe(horizon=10, refresh=1))[3]
    for j in range(60):
        np.testing.assert_array_equal(xs[j, 18:], coarse[min(j + 10, 60), :6])
    train, val, _ = build_dataset([demo, make_demo(1)], [make_demo(2)], "theta")
    assert len(train) == 20 and train.seq_len == 60 and len(val) == 10 and val.seq_len == 59
    assert train.lengths.tolist() == [60] * 5 + [59] * 5 + [59] * 10
    assert train.source[13].tolist() == [1, 3]


@pytest.mark.parametrize("zero_phase, gain", [(False, 1 / np.sqrt(2)), (True, 0.5)])
def test_lowpass_gain_at_cutoff(zero_phase, gain):
    dt, wc = 0.002, 20.0
    t = np.arange(20000) * dt
    x = np.sin(wc * t)
    y = lowpass(x, wc, dt, zero_phase)
    mid = slice(5000, 15000)  # away from start-up (and, zero-phase, the backward start)
    basis = np.stack([np.sin(wc * t[mid]), np.cos(wc * t[mid])], axis=1)
    coef, *_ = np.linalg.lstsq(basis, y[mid], rcond=None)
    assert np.hypot(*coef) == pytest.approx(gain, rel=0.02)
    if zero_phase:
        assert abs(np.arctan2(coef[1], coef[0])) < 1e-3  # no lag
    else:
        assert np.arctan2(coef[1], coef[0]) == pytest.approx(-np.pi / 4, abs=0.02)  # -45 deg


def test_lowpass_passes_constants_and_channels_independently():
    x = np.stack([np.full(100, 3.0), np.linspace(0, 1, 100)], axis=1)
    y = lowpass(x, 20.0, 0.002, zero_phase=True)
    np.testing.assert_allclose(y[:, 0], 3.0, rtol=1e-12)
    np.testing.assert_allclose(y[:, 1], lowpass(x[:, 1], 20.0, 0.002, True), rtol=0, atol=0)
    with pytest.raises(InvalidInput, match="Nyquist"):
        Recipe(cutoff=2000.0)
    with pytest.raises(InvalidInput, match="zero_phase"):
        Recipe(filter_mode="acausal")


def test_targets_are_filtered_inputs_raw():
    demo = make_demo(0)
    (x0, y0), *_ = coarse_pairs(
        demo, "theta,dtheta,tau", Recipe(filter_mode="causal", horizon=1, refresh=1)
    )
    f = arm_state(demo.follower)
    teacher = lowpass(
        np.concatenate([f, arm_state(demo.leader)], axis=1), 20.0, 0.002, zero_phase=False
    )
    np.testing.assert_array_equal(y0, teacher[10::10])
    np.testing.assert_array_equal(x0[:, 18:], f[10::10])  # the raw state, not the filtered one
    assert not np.allclose(y0[:, :18], x0[:, 18:])


def test_padding_repeats_last_value():
    a = np.arange(6.0).reshape(3, 2)
    b = np.arange(10.0, 20.0).reshape(5, 2)
    p, mask = pad_last([a, b])
    assert p.shape == (2, 5, 2)
    np.testing.assert_array_equal(p[0, 3:], [a[-1], a[-1]])
    np.testing.assert_array_equal(p[1], b)
    assert mask.tolist() == [[True] * 3 + [False] * 2, [True] * 5]
    train, _, _ = build_dataset([make_demo(0, T=605)], [make_demo(1)], "theta,dtheta")
    i = 7  # offset 7: 59 real steps out of 60
    assert int(train.lengths[i]) == 59 and not bool(train.mask[i, 59])
    assert torch.equal(train.inputs[i, 59], train.inputs[i, 58])
    assert torch.equal(train.targets[i, 59], train.targets[i, 58])


def test_statistics_from_training_only():
    tr = [make_demo(0), make_demo(1)]
    _, _, n1 = build_dataset(tr, [make_demo(2)])
    _, _, n2 = build_dataset(tr, [with_follower(make_demo(3), theta=np.full((600, 7), 9.0))])
    assert n1.to_dict() == n2.to_dict()
    f = np.concatenate([arm_state(d.follower) for d in tr])
    np.testing.assert_allclose(n1.f_mean, f.mean(0))
    np.testing.assert_allclose(n1.f_std, f.std(0))
    _, _, n3 = build_dataset([make_demo(0), make_demo(4)], [make_demo(2)])
    assert n3.to_dict() != n1.to_dict()
    # one set of follower statistics for the state and the upper input alike
    train, _, _ = build_dataset(tr, [make_demo(2)], "theta,dtheta,tau")
    np.testing.assert_allclose(train.inputs[..., :18].mean((0, 1)).numpy(), 0, atol=0.05)
    # the upper input at j is the raw state at its held target (10, 20, ... here), normalised
    # with the same statistics as the current state
    torch.testing.assert_close(train.inputs[0, :10, 18:], train.inputs[0, 10:11, :18].expand(10, 18),
                               rtol=0, atol=0)
    torch.testing.assert_close(train.inputs[0, 10:20, 18:], train.inputs[0, 20:21, :18].expand(10, 18),
                               rtol=0, atol=0)


def test_std_floor_and_normalizer_round_trip():
    d = with_follower(make_demo(0), theta=np.ones((600, 7)))  # constant joint angles
    n = fit_normalizer([d])
    np.testing.assert_array_equal(n.f_std[:6], 1.0)
    assert np.all(n.f_std[6:] > 0)
    back = Normalizer.from_dict(n.to_dict())
    np.testing.assert_array_equal(back.f_mean, n.f_mean)
    np.testing.assert_array_equal(back.l_std, n.l_std)
    x = np.random.default_rng(0).normal(size=(5, STATE_DIM))
    np.testing.assert_allclose(n.denormalize_f(n.normalize_f(x)), x, rtol=1e-12)
    with pytest.raises(InvalidInput, match="f_std must be positive"):
        Normalizer(n.f_mean, np.zeros(18), n.l_mean, n.l_std)


def test_no_leakage_from_later_raw_data():
    demo = make_demo(0)
    base = coarse_pairs(demo, "theta,dtheta,tau")
    o, j = 4, 20
    # fine index of the latest raw sample input row j may use: its held upper target
    # (network step 10*(j//10) + 10 = 30), i.e. rows 0..29 share targets up to it
    last = o + 10 * (10 * (j // 10) + 10)
    f = demo.follower
    tampered = with_follower(
        demo,
        theta=np.concatenate([f.theta[: last + 1], f.theta[last + 1 :] + 5.0]),
        omega=np.concatenate([f.omega[: last + 1], -f.omega[last + 1 :]]),
        tau=np.concatenate([f.tau[: last + 1], f.tau[last + 1 :] * 3.0]),
        leader_theta=demo.leader.theta + 1.0,  # the leader never enters an input
    )
    new = coarse_pairs(tampered, "theta,dtheta,tau")
    np.testing.assert_array_equal(new[o][0][:30], base[o][0][:30])
    assert not np.array_equal(new[o][0][30], base[o][0][30])
    # every offset: rows whose upper index is <= last are unchanged
    for oo in range(10):
        rows = [jj for jj in range(len(base[oo][0])) if oo + 10 * (10 * (jj // 10) + 10) <= last]
        np.testing.assert_array_equal(new[oo][0][rows], base[oo][0][rows])


@pytest.mark.parametrize("upper, n", [("theta", 6), ("theta,dtheta", 12), ("theta,dtheta,tau", 18)])
def test_upper_contents_sizes(upper, n):
    assert len(UPPER_CONTENTS[upper]) == n
    train, val, _ = build_dataset([make_demo(0)], [make_demo(1)], upper)
    assert train.d_in == 18 + n and val.d_in == 18 + n and train.d_out == 36
    assert train.inputs.dtype == torch.float32 and train.mask.dtype == torch.bool


def test_bad_arguments_name_the_value():
    with pytest.raises(InvalidInput, match="'tau'.*choose one of"):
        build_dataset([make_demo(0)], [make_demo(1)], "tau")
    with pytest.raises(InvalidInput, match="dt=0.001"):
        build_dataset([make_demo(0)], [make_demo(1)], recipe=Recipe(dt=0.001))
    with pytest.raises(InvalidInput, match="T=15"):
        build_dataset([make_demo(0, T=15)], [make_demo(1)])
    with pytest.raises(InvalidInput, match="val_demos is empty"):
        build_dataset([make_demo(0)], [])


def test_split_hash_and_noise():
    demos = [make_demo(i, T=40) for i in range(7)]
    tr, va = split_demonstrations(demos)
    assert [d.seed for d in tr] == [0, 1, 2, 3, 4] and [d.seed for d in va] == [5, 6]
    with pytest.raises(InvalidInput, match="got 6 demonstrations"):
        split_demonstrations(demos[:6])
    h = data_hash(demos[:2])
    assert h == data_hash([make_demo(0, T=40), make_demo(1, T=40)]) and len(h) == 64
    assert h != data_hash(demos[1:3]) and h != data_hash(demos[:2][::-1])
    x = torch.zeros(200, 50, 36)
    n1 = add_input_noise(x, 0.01, torch.Generator().manual_seed(3))
    n2 = add_input_noise(x, 0.01, torch.Generator().manual_seed(3))
    assert torch.equal(n1, n2)
    assert float(n1.var()) == pytest.approx(0.01, rel=0.03)
