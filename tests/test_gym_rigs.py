"""The Gymnasium environment's action bounds are those of the recording's rig (issue 19,
phase 2): a Panda recording's env bounds the Panda's torques and angles, the CRANE-X7's stay.

Independent answers: the torque limits and the angle ranges of the six used joints read from
each rig's URDF with yourdfpy (the Panda's efforts are Franka's datasheet values, 87 and
12 N·m); the Panda's recording is a real bilateral recording on the Panda rig.
"""

from __future__ import annotations

import numpy as np
import pytest
import yourdfpy
from numpy.testing import assert_array_equal

from efb_pin.collect import CollectionSetup, record_demonstration
from efb_pin.gym.env import CharacterWritingEnv
from efb_pin.gym.vector import CharacterWritingVectorEnv
from urdf_answers import USED, arm_joints, crane_x7_urdf, panda_urdf


def urdf_bounds(urdf) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lower angle [rad], upper angle [rad], effort [N·m]) of the used joints, (6,) each."""
    u = yourdfpy.URDF.load(str(urdf), build_scene_graph=False, load_meshes=False,
                           build_collision_scene_graph=False, load_collision_meshes=False)
    names = [n for n, _ in arm_joints(urdf)]
    lims = [u.joint_map[names[j]].limit for j in USED]
    return (np.array([lim.lower for lim in lims]), np.array([lim.upper for lim in lims]),
            np.array([lim.effort for lim in lims]))


def assert_bounds_of(space, urdf) -> None:
    lo, hi, effort = urdf_bounds(urdf)
    assert_array_equal(space.high[-6:], effort)
    assert_array_equal(space.low[-6:], -effort)
    np.testing.assert_allclose(space.low[:6], lo, rtol=0, atol=1e-12)
    np.testing.assert_allclose(space.high[:6], hi, rtol=0, atol=1e-12)


@pytest.fixture(scope="module")
def panda_recording():
    """A real Panda demonstration of '4' (its meta names its rig, as every recording's)."""
    demo = record_demonstration("4", 0, 0, setup=CollectionSetup.for_rig("panda"))
    assert demo.meta["robot"]["name"] == "panda"
    return demo


def test_a_panda_recordings_env_is_bounded_by_the_pandas_limits(panda_recording):
    env = CharacterWritingEnv(recording=panda_recording, pen=False, metrics=False)
    assert_bounds_of(env.action_space, panda_urdf())
    assert_array_equal(env.action_space.high[-6:], [87, 87, 87, 12, 12, 12])  # datasheet
    # and the bounds are the ones the steps clip to: 50 N·m on J2 is within the Panda's
    obs, _ = env.reset(seed=0)
    a = obs["upper_target"].copy()
    a[13] = 50.0
    _, _, _, _, info = env.step(a)
    assert info["clipped"] == 0
    _, _, _, _, info = env.step(a + np.r_[np.zeros(12), np.full(6, 1e3)])  # 1 kN·m
    assert info["clipped"] == 1


def test_the_default_env_keeps_the_crane_x7s_bounds_and_a_reset_switches_them(panda_recording):
    env = CharacterWritingEnv(pen=False)  # a character's own recording: the default rig's
    assert_bounds_of(env.action_space, crane_x7_urdf())
    crane = env.action_space
    env.configure({"recording": panda_recording})
    assert_bounds_of(env.action_space, panda_urdf())
    panda = env.action_space
    env.configure({"index": 3, "settings": None})  # nothing about the rig: the same space
    assert env.action_space is panda
    env.configure({"character": "B"})  # its own recording again: the default rig
    assert_bounds_of(env.action_space, crane_x7_urdf())
    assert_array_equal(env.action_space.high, crane.high)
    # the vector env's bounds are the single env's, and follow a reset's recording
    venv = CharacterWritingVectorEnv(2, recording=panda_recording, pen=False, metrics=False)
    assert_bounds_of(venv.single_action_space, panda_urdf())
    assert venv.action_space.shape == (2, 18)
    assert_array_equal(venv.action_space.high[1], venv.single_action_space.high)
