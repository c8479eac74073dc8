"""Demonstrations as LeRobot v3.0 and robomimic datasets, the rig's gains as YAML
(efb_pin.interchange).

The default suite reads the exports back with pyarrow and h5py against the layouts the two
projects document (LeRobot v3.0's ``meta/info.json``, ``meta/tasks.parquet``,
``meta/episodes/...``, ``data/chunk-000/file-000.parquet``; robomimic's ``data/demo_N/{obs,
actions, states, rewards, dones}`` with ``num_samples``, ``total``, ``env_args``), every array
compared with the recording's own (recomputed here from the ArmRecords, J3 left out). The
``-m integration`` tests read them with Hugging Face ``datasets`` and robomimic's own
``SequenceDataset`` (skipped where those are not installed).
"""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from efb_pin.cli import main
from efb_pin.errors import EfbPinError, FileExistsRefused, InvalidInput
from efb_pin.interchange import (
    LEROBOT_FPS,
    ROBOMIMIC_FILE,
    export_dataset,
    read_gains_yaml,
    rig_yaml,
    write_gains_yaml,
)
from efb_pin.presets import CRANE_X7_RIG
from efb_pin.recording import save_demonstrations
from synthetic import make_demo

USED = [0, 1, 3, 4, 5, 6]  # J1 J2 J4 J5 J6 J7


def state(arm) -> np.ndarray:
    """[θ, θ̇, τ] of the used joints, (T, 18), from an ArmRecord."""
    return np.concatenate([arm.theta[:, USED], arm.omega[:, USED], arm.tau[:, USED]], axis=1)


@pytest.fixture(scope="module")
def demos():
    out = [make_demo(i, T=200 + 7 * i) for i in range(3)]
    return out


@pytest.fixture(scope="module")
def data_file(demos, tmp_path_factory):
    path = tmp_path_factory.mktemp("demos") / "d.h5"
    save_demonstrations(path, demos)
    return path


@pytest.fixture(scope="module")
def lerobot_dir(data_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("lr") / "lerobot"
    assert main(["export", "--data", str(data_file), "--format", "lerobot", "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def robomimic_dir(data_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("rm") / "robomimic"
    assert main(["export", "--data", str(data_file), "--format", "robomimic", "--out",
                 str(out)]) == 0
    return out


def test_lerobot_v3_layout_read_back_with_pyarrow(lerobot_dir, demos):
    import pyarrow.parquet as pq

    info = json.loads((lerobot_dir / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == LEROBOT_FPS == 500
    assert info["robot_type"] == "crane_x7"
    assert info["total_episodes"] == 3 and info["total_frames"] == sum(len(d) for d in demos)
    names = info["features"]["observation.state"]["names"]
    assert len(names) == 18 and names[0].startswith("theta_J1 (crane_x7_shoulder_fixed_part_pan_joint")
    assert names[6].startswith("omega_J1") and names[17].startswith("tau_J7 (crane_x7_wrist_joint")
    data = lerobot_dir / info["data_path"].format(chunk_index=0, file_index=0)
    t = pq.read_table(data).to_pydict()
    assert set(t) == set(info["features"])
    obs, act = np.array(t["observation.state"]), np.array(t["action"])
    start = 0
    for e, d in enumerate(demos):
        rows = slice(start, start + len(d))
        np.testing.assert_array_equal(obs[rows], state(d.follower))
        np.testing.assert_array_equal(act[rows], state(d.leader))
        np.testing.assert_array_equal(np.array(t["observation.pen_xy"])[rows], d.pen_xy)
        np.testing.assert_array_equal(np.array(t["frame_index"])[rows], np.arange(len(d)))
        np.testing.assert_array_equal(np.array(t["episode_index"])[rows], e)
        np.testing.assert_allclose(np.array(t["timestamp"])[rows], np.arange(len(d)) * 0.002,
                                   atol=1e-6)
        start += len(d)
    np.testing.assert_array_equal(t["index"], np.arange(start))
    tasks = pq.read_table(lerobot_dir / "meta" / "tasks.parquet").to_pydict()
    assert tasks["task"] == ["A"] and tasks["task_index"] == [0]
    eps = pq.read_table(lerobot_dir / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    eps = eps.to_pydict()
    assert eps["length"] == [len(d) for d in demos] and eps["tasks"] == [["A"]] * 3
    assert eps["dataset_to_index"][-1] == start
    np.testing.assert_allclose(eps["stats/observation.state/mean"][1], state(demos[1].follower).mean(0),
                               rtol=1e-12)
    assert eps["stats/action/count"] == [[len(d)] for d in demos]
    stats = json.loads((lerobot_dir / "meta" / "stats.json").read_text())
    all_f = np.concatenate([state(d.follower) for d in demos])
    np.testing.assert_allclose(stats["observation.state"]["mean"], all_f.mean(0), rtol=1e-12)
    np.testing.assert_allclose(stats["action"]["max"], np.concatenate(
        [state(d.leader) for d in demos]).max(0), rtol=0)


def test_robomimic_layout_read_back_with_h5py(robomimic_dir, demos):
    with h5py.File(robomimic_dir / ROBOMIMIC_FILE, "r") as f:
        g = f["data"]
        assert g.attrs["total"] == sum(len(d) for d in demos)
        env = json.loads(g.attrs["env_args"])
        assert {"env_name", "type", "env_kwargs"} <= set(env)
        assert sorted(g) == ["demo_0", "demo_1", "demo_2"]
        for i, d in enumerate(demos):
            e = g[f"demo_{i}"]
            assert e.attrs["num_samples"] == len(d)
            np.testing.assert_array_equal(e["actions"][()], state(d.leader))
            np.testing.assert_array_equal(e["states"][()], state(d.follower))
            np.testing.assert_array_equal(e["obs/follower_state"][()], state(d.follower))
            np.testing.assert_array_equal(e["obs/joint_pos"][()], d.follower.theta[:, USED])
            np.testing.assert_array_equal(e["next_obs/joint_pos"][:-1], d.follower.theta[1:, USED])
            assert e["rewards"].shape == (len(d),) and e["dones"][-1] == 1 and e["dones"][:-1].sum() == 0
        assert [n.decode() for n in f["mask/train"][()]] == ["demo_0", "demo_1", "demo_2"]


def test_outputs_are_never_silently_replaced_and_bad_input_is_one_line(data_file, lerobot_dir,
                                                                        tmp_path, capsys):
    before = (lerobot_dir / "meta" / "info.json").read_text()
    with pytest.raises(FileExistsRefused):
        export_dataset(data_file, lerobot_dir, "lerobot")
    assert (lerobot_dir / "meta" / "info.json").read_text() == before
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    assert main(["export", "--data", str(data_file), "--format", "robomimic", "--out", str(mine),
                 "--overwrite"]) == 2  # a folder holding a user's file is not replaced
    assert (mine / "notes.txt").read_text() == "keep"
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "notes.txt" in err
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"not hdf5")
    assert main(["export", "--data", str(bad), "--format", "lerobot", "--out",
                 str(tmp_path / "x")]) == 2
    assert capsys.readouterr().err.count("\n") == 1 and not (tmp_path / "x").exists()
    with pytest.raises(InvalidInput, match="lerobot"):
        export_dataset(data_file, tmp_path / "y", "parquet")


def test_the_rig_yaml_reads_back_as_the_preset(tmp_path, capsys):
    import yaml

    out = tmp_path / "rig.yaml"
    assert main(["export", "--gains", "crane_x7_rig", "--format", "yaml", "--out", str(out)]) == 0
    assert read_gains_yaml(out).to_dict() == CRANE_X7_RIG.to_dict()
    doc = yaml.safe_load(out.read_text())  # what a controller's YAML parser sees
    assert [j["urdf_joint"] for j in doc["joints"]][1] == "crane_x7_shoulder_revolute_part_tilt_joint"
    assert [j["kp"] for j in doc["joints"]] == [256, 196, 961, 144, 289, 324, 144]  # fact sheet §10
    assert [j["locked"] for j in doc["joints"]] == [False, False, True, False, False, False, False]
    assert [j["current_to_effort"] for j in doc["joints"]][:2] == [2.20, 3.60]
    assert doc["control"]["rate_hz"] == 500 and doc["control"]["network_every_ticks"] == 10
    assert out.read_text() == rig_yaml(CRANE_X7_RIG)
    assert main(["export", "--gains", "crane_x7_rig", "--format", "yaml", "--out", str(out)]) == 2
    assert "overwrite" in capsys.readouterr().err
    with pytest.raises(EfbPinError, match="crane_x7_rig"):
        write_gains_yaml("no_such_rig", tmp_path / "x.yaml")


@pytest.mark.integration
def test_lerobot_read_back_by_hugging_face_datasets(lerobot_dir, demos):
    datasets = pytest.importorskip("datasets")
    ds = datasets.load_dataset("parquet", data_files=str(lerobot_dir / "data" / "*" / "*.parquet"),
                               split="train")
    assert len(ds) == sum(len(d) for d in demos)
    assert ds.features["observation.state"].feature.dtype == "float64"
    rows = ds.to_dict()  # python floats: the float64 values as stored (no numpy formatter cast)
    want_f = np.concatenate([state(d.follower) for d in demos])
    want_l = np.concatenate([state(d.leader) for d in demos])
    np.testing.assert_array_equal(np.array(rows["observation.state"]), want_f)
    np.testing.assert_array_equal(np.array(rows["action"]), want_l)
    np.testing.assert_array_equal(rows["episode_index"], np.repeat([0, 1, 2], [len(d) for d in demos]))
    np.testing.assert_array_equal(rows["index"], np.arange(len(want_f)))


@pytest.mark.integration
def test_robomimic_read_back_by_its_sequence_dataset(robomimic_dir, demos):
    pytest.importorskip("robomimic")
    import robomimic.utils.obs_utils as obs_utils
    from robomimic.utils.dataset import SequenceDataset

    obs_utils.initialize_obs_utils_with_obs_specs(
        {"obs": {"low_dim": ["follower_state", "pen_xy"]}})
    ds = SequenceDataset(str(robomimic_dir / ROBOMIMIC_FILE), obs_keys=("follower_state", "pen_xy"),
                         dataset_keys=("actions", "rewards", "dones"), hdf5_cache_mode="all",
                         hdf5_use_swmr=False, load_next_obs=True)
    assert len(ds) == sum(len(d) for d in demos)
    want_f = np.concatenate([state(d.follower) for d in demos])
    want_l = np.concatenate([state(d.leader) for d in demos])
    got_f = np.stack([ds[i]["obs"]["follower_state"][0] for i in range(len(ds))])
    got_l = np.stack([ds[i]["actions"][0] for i in range(len(ds))])
    # robomimic's loader keeps the observations float64 and casts the dataset keys (actions)
    # to float32 (utils/dataset.py): each equal at the precision it is handed out
    assert got_f.dtype == np.float64 and got_l.dtype == np.float32
    np.testing.assert_array_equal(got_f, want_f)
    np.testing.assert_array_equal(got_l, want_l.astype(np.float32))
