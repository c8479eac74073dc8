"""The writing task as a Gymnasium environment (efb_pin.gym): the env steps the runtime's
tick, an episode driven by the trained lower layer is run_autonomous to the bit, the error
feedback wraps any policy, the vector env's rows are the single env's, and Gymnasium's and
Stable-Baselines3's checkers accept it."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch
from numpy.testing import assert_array_equal

import efb_pin.gym  # noqa: F401 (registers the environment)
from efb_pin.collect import record_demonstration
from efb_pin.errors import InvalidInput
from efb_pin.evaluation.trials import trial_metrics
from efb_pin.gym.env import METRIC_KEYS, UPPER_INDEX, CharacterWritingEnv
from efb_pin.gym.policies import ErrorFeedbackPolicy, LowerLayerPolicy
from efb_pin.hierarchy.runtime import run_autonomous
from efb_pin.learning import Recipe, load_lower_layer, train_lower_layer
from efb_pin.recording import (ArmRecord, Demonstration, load_demonstrations,
                               save_demonstrations)
from efb_pin.run_settings import FeedbackLaw, RunSettings
from efb_pin.state import arm_state

SHORT = 1200  # samples (2.4 s) of the recording: 120 network steps


def prefix(demo: Demonstration, T: int) -> Demonstration:
    def arm(a: ArmRecord) -> ArmRecord:
        return ArmRecord(a.theta[:T], a.omega[:T], a.tau[:T], a.tau_ref[:T])

    return dataclasses.replace(demo, leader=arm(demo.leader), follower=arm(demo.follower),
                               board_force=demo.board_force[:T], pen_tip=demo.pen_tip[:T],
                               pen_xy=demo.pen_xy[:T], ink=demo.ink[:T])


def _build(folder) -> None:
    """The recording (its first SHORT + 5 samples: not a multiple of 10) and an MLP trained
    two epochs on it (a real training, not random weights), once per test run."""
    demo = prefix(record_demonstration("A", 0, 0), SHORT + 5)
    save_demonstrations(folder / "upper.h5", [demo])
    train_lower_layer([demo], [demo], "mlp", "theta,dtheta,tau", recipe=Recipe(epochs=2),
                      out_dir=folder / "run", progress=False)


@pytest.fixture(scope="module")
def built(run_once):
    return run_once("gym_upper_and_mlp", _build)


@pytest.fixture(scope="module")
def upper(built) -> Demonstration:
    (demo,) = load_demonstrations(built / "upper.h5")
    return demo


@pytest.fixture(scope="module")
def mlp(built):
    return load_lower_layer(built / "run")


def leader_replay(rec: Demonstration):
    """A policy steering to the recorded leader's next network-step state."""
    L = arm_state(rec.leader)[::10]

    def act(obs, j):
        return L[min(j + 1, len(L) - 1)]

    return act


def run_env(env, policy, seed, options=None):
    obs, _ = env.reset(seed=seed, options=options)
    if hasattr(policy, "reset"):
        policy.reset()
    j, rewards = 0, []
    while True:
        a = policy(obs, j) if hasattr(policy, "__code__") else policy(obs)
        obs, r, term, trunc, info = env.step(a)
        rewards.append(r)
        j += 1
        if term or trunc:
            return info, np.array(rewards), j


def assert_same_run(a, b):
    for key in ("theta", "omega", "tau", "command", "pen_xy", "ink"):
        assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    assert a.diverged == b.diverged


@pytest.mark.parametrize("settings", [
    RunSettings(),
    RunSettings(feedback=False),
    RunSettings(reading="two_pass", law=FeedbackLaw("pi", kp=0.5, ki=5.0)),
    RunSettings(reading="literal", command="hold", push_force=3.0, board_offset=0.001),
], ids=["previous", "off", "two_pass-pi", "literal-hold-push"])
def test_lower_layer_episode_is_run_autonomous(mlp, upper, settings):
    """The paper's runtime through the env: the same trajectory and metrics, bit for bit."""
    torch.set_num_threads(1)
    ref = run_autonomous(mlp, upper, settings, seed=7)
    world = {k: getattr(settings, k) for k in ("command", "push_force", "board_offset")}
    env = CharacterWritingEnv(recording=upper, **world)
    info, rewards, steps = run_env(env, LowerLayerPolicy(mlp, settings), 7)
    assert steps == len(range(0, len(upper), 10))
    assert_same_run(info["run"], ref)
    expected = trial_metrics(ref, upper)
    for key in METRIC_KEYS:
        assert info[key] == expected[key]
    # the reward is the squared angle error to the upper layer at each network step
    assert np.all(rewards <= 0) and np.isfinite(rewards).all()


def test_error_feedback_policy_corrects_any_predictor(upper):
    """A predictor that always predicts the held target: the paper's correction (previous
    reading, g = 1) is f_upper(j) − f_upper(j+10-held) from the second step on."""
    seen = []

    def predict(obs):
        seen.append(obs["upper_target"].copy())
        return obs["upper_target"], np.zeros(18)  # f̂ = 0: the error is the upper state

    pol = ErrorFeedbackPolicy(predict, law=FeedbackLaw("p", kp=0.5))
    env = CharacterWritingEnv(recording=upper)
    obs, _ = env.reset(seed=0)
    pol.reset()
    raw = []
    for _ in range(3):
        raw.append(obs)
        obs, *_ = env.step(np.clip(pol(obs), env.action_space.low, env.action_space.high))
    assert_array_equal(seen[0], raw[0]["upper_target"])  # first step: no prediction yet
    for j in (1, 2):  # target + 0.5·(f_upper(j) − 0), f_upper(j) = the previous upper_next
        assert_array_equal(seen[j], raw[j]["upper_target"] + 0.5 * raw[j - 1]["upper_next"])


def test_leader_replay_writes_and_spaces(upper):
    env = gym.make("efb_pin/CharacterWriting-v0", recording=upper, render_mode="rgb_array")
    obs, info = env.reset(seed=1)
    assert set(obs) == {"agent_pos", "upper_target", "upper_next", "pen"}
    assert env.observation_space.contains(obs)
    # the start: the target is the recording's follower state 10 network steps ahead
    assert_array_equal(obs["upper_target"], arm_state(upper.follower)[100])
    assert_array_equal(obs["upper_next"], arm_state(upper.follower)[10])
    info, rewards, steps = run_env(env, leader_replay(upper), 1)
    assert info["diverged"] is None and info["iou_4mm"] > 0.3
    assert info["is_success"] == (info["iou_2mm"] >= 0.4)
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and (img == 0).any()  # black ink drawn


def test_out_of_bounds_actions_are_clipped_and_counted(upper):
    env = CharacterWritingEnv(recording=upper, pen=False)
    obs, _ = env.reset(seed=0)
    assert "pen" not in obs
    a = np.clip(obs["upper_target"], env.action_space.low, env.action_space.high)
    _, _, _, _, info = env.step(a)
    assert info["clipped"] == 0
    _, _, _, _, info = env.step(a + np.r_[np.zeros(12), np.full(6, 1e3)])  # 1 kN·m
    assert info["clipped"] == 1
    with pytest.raises(InvalidInput, match="shape"):
        env.step(np.zeros(5))
    with pytest.raises(InvalidInput, match="unknown reset options"):
        env.reset(options={"feedback_gain": 2.0})


def test_default_recording_is_the_studys_upper_recording():
    from efb_pin.study.store import UPPER_INDEX as STUDY_UPPER_INDEX

    assert UPPER_INDEX == STUDY_UPPER_INDEX


def test_env_checkers_pass(upper):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    check_env(CharacterWritingEnv(recording=prefix(upper, 100)), skip_render_check=True)
    sb3_check_env(CharacterWritingEnv(recording=prefix(upper, 100)), warn=False)


def test_vector_env_rows_are_the_single_envs(upper):
    """Four trials in lockstep on the batched plant: each row the single env's episode."""
    rec = prefix(upper, 400)
    venv = gym.make_vec("efb_pin/CharacterWriting-v0", num_envs=4, recording=rec)
    obs, _ = venv.reset(seed=[3, 4, 5, 6])
    act = leader_replay(rec)
    j, rewards = 0, []
    while True:
        a = np.repeat(act(None, j)[None], 4, axis=0)
        obs, r, term, trunc, info = venv.step(a)
        rewards.append(r)
        j += 1
        if np.all(term | trunc):
            break
    env = CharacterWritingEnv(recording=rec)
    for b, seed in enumerate((3, 4, 5, 6)):
        single, rew, _ = run_env(env, act, seed)
        assert_same_run(venv.unwrapped.trials.run(b), single["run"])
        assert_array_equal(np.array(rewards)[:, b], rew)
        assert info["iou_2mm"][b] == single["iou_2mm"]


def test_import_efb_pin_loads_no_gymnasium():
    code = "import sys, efb_pin; print('gymnasium' in sys.modules, 'torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]
    code = ("import gymnasium, efb_pin, sys; print('efb_pin/CharacterWriting-v0' in "
            "gymnasium.registry, 'torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True", "False"]


@pytest.mark.integration
def test_stable_baselines3_trains_and_its_episode_is_scored(upper):
    """PPO trains a few thousand steps on the env; its policy's episode gets the paper's
    metrics, the same as trial_metrics of the run it made."""
    from stable_baselines3 import PPO

    rec = prefix(upper, 600)  # 60 network steps, inked
    env = CharacterWritingEnv(recording=rec)
    model = PPO("MultiInputPolicy", env, n_steps=512, batch_size=128, n_epochs=2, seed=0,
                device="cpu", verbose=0)
    model.learn(total_timesteps=2048)
    obs, _ = env.reset(seed=11)
    while True:
        action, _ = model.predict(obs, deterministic=True)
        obs, _, term, trunc, info = env.step(action)
        if term or trunc:
            break
    expected = trial_metrics(info["run"], rec)
    for key in METRIC_KEYS:
        assert info[key] == expected[key]
    assert info["is_success"] == (info["diverged"] is None and info["iou_2mm"] >= 0.4)


# ----------------------------------------------------------------------------- the pieces


def test_leader_command_interpolates_over_the_stride():
    """LeaderCommand (hierarchy/partner.py) against its formula: (1 − w)·l̂(j) + w·l̂(j+1)."""
    from efb_pin.hierarchy.partner import LeaderCommand
    from efb_pin.state import USED_JOINTS

    start, l1 = np.zeros((2, 18)), np.arange(36.0).reshape(2, 18)
    cmd = LeaderCommand(start, 10, "interpolate")
    cmd.update(0, l1)
    assert_array_equal(cmd.at(0, False).theta[:, list(USED_JOINTS)], start[:, :6])
    at4 = cmd.at(4, False)
    assert_array_equal(at4.omega[:, list(USED_JOINTS)], 0.6 * start[:, 6:12] + 0.4 * l1[:, 6:12])
    assert_array_equal(at4.theta[:, 2], 0.0)  # the locked joint J3
    hold = LeaderCommand(start, 10, "hold")
    hold.update(0, l1)
    assert_array_equal(hold.at(0, False).tau[:, list(USED_JOINTS)], l1[:, 12:])
    cmd.select(np.array([False, True]))
    assert cmd.at(10, False).theta.shape == (1, 7)
    with pytest.raises(InvalidInput, match="command="):
        LeaderCommand(start, 10, "jump")


def test_episode_halves_are_the_tick(upper):
    """Episode.sense then act, called by hand, give the rows tick gives."""
    from efb_pin.dynamics.model import load_crane_x7
    from efb_pin.dynamics.whiteboard import Whiteboard
    from efb_pin.episode import Recorder, follower_episode
    from efb_pin.state import ArmState

    robot = load_crane_x7()
    q0 = np.array(upper.follower.theta[0])
    steer = ArmState(q0 + 0.01, np.zeros(7), np.zeros(7))
    recs = []
    for halves in (False, True):
        rec = Recorder(("follower",), "follower", partners=True)
        ep = follower_episode(robot, Whiteboard.horizontal(), lambda k, s: (steer,),
                              q0=q0, seed=3, angle_noise=2e-4, recorder=rec)
        rec.reserve(50)
        for _ in range(50):
            if halves:
                states = ep.sense()
                assert_array_equal(states[0].theta, rec["follower/theta"][ep.k])
                ep.act(states)
            else:
                ep.tick()
        recs.append(rec)
    for key in recs[0].arrays:
        assert_array_equal(recs[0].rows(key), recs[1].rows(key), err_msg=key)


def test_trial_setup_without_a_lower_layer(upper):
    from efb_pin.hierarchy.trial import trial_setup

    setup = trial_setup(None, upper, RunSettings(refresh=1))
    assert setup.upper.channels == tuple(range(18)) and setup.stride == 10
    assert (setup.timing.horizon, setup.timing.refresh) == (10, 1)
    with pytest.raises(InvalidInput, match="no error feedback"):
        setup.feedback()


def test_without_metrics_the_end_has_the_run_only(upper):
    env = CharacterWritingEnv(recording=prefix(upper, 40), metrics=False)
    env.reset(seed=0)
    info = {}
    for _ in range(4):
        *_, info = env.step(np.clip(np.zeros(18), env.action_space.low, env.action_space.high))
    assert "run" in info and "iou_2mm" not in info and "is_success" not in info
    with pytest.raises(InvalidInput, match="ended"):
        env.step(np.zeros(18))


# ----------------------------------------------------------------------------- the documents

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def test_docs_speed_table_is_the_committed_benchmark_line():
    """docs/gymnasium.md's table quotes benchmarks/bench_gym.py's committed JSON line."""
    import json
    import re

    doc = json.loads((ROOT / "docs/results/speed/bench_gym_xeon.json").read_text())
    assert doc["bench"] == "gym" and [r["n"] for r in doc["rows"]] == [1, 16, 64]
    want = [f"| {r['n']} | {r['vector_steps_per_s']:,.0f} | {r['sync_steps_per_s']:,.0f} | "
            f"{r['speedup']:.2f}× |" for r in doc["rows"]]
    text = (ROOT / "docs/gymnasium.md").read_text()
    block = re.search(r"<!-- bench_gym -->\n(.*?)<!-- /bench_gym -->", text, re.S).group(1)
    assert block.strip().splitlines()[2:] == want
    assert doc["cpu"] in text


def _gym_snippet() -> str:
    import re

    text = (ROOT / "README.md").read_text()
    section = text.split("## Use it from Gymnasium", 1)[1].split("\n## ", 1)[0]
    assert len(section.strip().splitlines()) <= 25
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


@pytest.mark.integration
def test_the_readme_gymnasium_example_runs(capsys):
    """The README's "Use it from Gymnasium" example as written: it writes a legible 'A'."""
    exec(compile(_gym_snippet(), "README.md", "exec"), {"__name__": "readme_gym"})
    iou, mse, success = capsys.readouterr().out.split()
    assert 0.0 < float(iou) <= 1.0 and 0.0 < float(mse) < 1e-3 and success in ("True", "False")


def test_an_episode_in_meshcat_as_the_docs_show_it(upper, tmp_path):
    """docs/gymnasium.md's meshcat route: the viewer shows the episode's run (offline page)."""
    from efb_pin.viz import show

    env = CharacterWritingEnv(recording=prefix(upper, 200), metrics=False)
    run_env(env, leader_replay(upper), 0)
    run, setup = env.trials.run(0), env.trials.setup  # what info["run"] holds at the end
    show(setup.robot, run.theta, setup.board, run.pen_xy, run.ink,
         html_path=tmp_path / "episode.html", open_server=False)
    assert (tmp_path / "episode.html").stat().st_size > 1000
    spec_id = "efb_pin.gym:efb_pin/CharacterWriting-v0"  # the module:id spelling loads it too
    assert gym.make(spec_id, recording=prefix(upper, 50)).unwrapped.spec.id.endswith("-v0")


def test_a_diverging_row_of_the_vector_env_stops_alone(upper):
    """Row 1 is steered to the action bounds' top until it diverges: it is terminated once,
    then stands still (reward 0, neither flag); rows 0 and 2 run on, each its single env's
    episode to the bit, and the one that diverged is its single env's diverged episode."""
    rec = prefix(upper, 900)
    venv = gym.make_vec("efb_pin/CharacterWriting-v0", num_envs=3, recording=rec, metrics=False)
    box = venv.unwrapped.single_action_space
    act = leader_replay(rec)
    obs, _ = venv.reset(seed=[0, 1, 2])
    terms, rewards, j = [], [], 0
    while True:
        a = np.repeat(act(None, j)[None], 3, axis=0)
        a[1] = box.high
        obs, r, term, trunc, _ = venv.step(a)
        terms.append(term)
        rewards.append(r)
        j += 1
        if trunc[0]:
            break
    terms = np.array(terms)
    assert terms[:, 1].sum() == 1 and not terms[:, [0, 2]].any()
    stop = int(np.flatnonzero(terms[:, 1])[0])
    assert np.all(np.array(rewards)[stop + 1:, 1] == 0.0)
    env = CharacterWritingEnv(recording=rec, metrics=False)
    for b in (0, 2):
        single, _, _ = run_env(env, act, b)
        assert_same_run(venv.unwrapped.trials.run(b), single["run"])
    diverging, _, steps = run_env(env, lambda obs, j: box.high, 1)
    assert steps == stop + 1 and diverging["run"].diverged is not None
    assert_same_run(venv.unwrapped.trials.run(1), diverging["run"])


@pytest.mark.parametrize("options", [{"torque_scale": 0.8, "init_noise": 0.01},
                                     {"horizon": 5, "refresh": 1, "angle_noise": 0.0}])
def test_reset_options_are_the_runs_settings(mlp, upper, options):
    """World settings given as reset options: the run of run_autonomous with those settings."""
    torch.set_num_threads(1)
    settings = RunSettings(**options)
    ref = run_autonomous(mlp, prefix(upper, 400), settings, seed=2)
    env = CharacterWritingEnv(recording=prefix(upper, 400))
    info, _, _ = run_env(env, LowerLayerPolicy(mlp, settings), 2, options=options)
    assert_same_run(info["run"], ref)
    assert env.settings.torque_scale == settings.torque_scale
