"""A trained lower layer records the rig it learned (issue 19, phase 2), and its ONNX export
names that rig's joints.

Independent answers: the URDF joint names of the channels are read from each rig's URDF by
yourdfpy (its revolute joints in order, J3 dropped), not from efb_pin's rigs; the Panda's
demonstrations are real bilateral recordings on the Panda rig, which say so in their
metadata the way every recording does.
"""

from __future__ import annotations

import json

import onnx
import pytest
import torch

from efb_pin.cli import main
from efb_pin.collect import CollectionSetup, record_demonstration
from efb_pin.errors import InvalidInput
from efb_pin.learning import Recipe, load_lower_layer, train_lower_layer
from efb_pin.learning.batched import train_lower_layers
from efb_pin.learning.onnx import CONTROLLER_KEY, controller_metadata, export_onnx
from synthetic import make_demo
from urdf_answers import USED, arm_joints, crane_x7_urdf, panda_urdf

RECIPE = Recipe(epochs=2)


def used_joint_names(urdf) -> list[str]:
    names = [name for name, _ in arm_joints(urdf)]
    assert len(names) == 7
    return [names[j] for j in USED]


def channel_joints(meta: dict) -> list[list[str]]:
    """The URDF joint names of every state tensor's channels (θ, θ̇, τ of six joints each)."""
    return [[c["urdf_joint"] for c in t["channels"]] for t in (*meta["inputs"][:1], *meta["outputs"])]


@pytest.fixture(scope="module")
def panda_demos():
    """A real bilateral demonstration of '4' on the Panda rig (about 1.7 s), the training's
    and the validation's (the networks' quality is not the point)."""
    return [record_demonstration("4", 0, 0, setup=CollectionSetup.for_rig("panda"))]


@pytest.fixture(scope="module")
def panda_run(panda_demos, tmp_path_factory):
    out = tmp_path_factory.mktemp("panda") / "run"
    torch.manual_seed(0)
    train_lower_layer(panda_demos, panda_demos, "mlp", recipe=RECIPE, out_dir=out,
                      progress=False)
    return out


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    """A training on recordings that name no rig: the default rig's (synthetic, short)."""
    demos = [make_demo(i, T=200) for i in range(3)]
    out = tmp_path_factory.mktemp("default") / "run"
    train_lower_layer(demos[:2], demos[2:], "mlp", recipe=RECIPE, out_dir=out, progress=False)
    return out


def sidecar(run) -> dict:
    return json.loads((run / "best.json").read_text())


def test_a_panda_training_records_its_rig_and_the_default_rigs_records_nothing(
        panda_demos, panda_run, default_run, tmp_path):
    assert all(d.meta["robot"]["name"] == "panda" for d in panda_demos)
    assert sidecar(panda_run)["robot"] == "panda"
    assert json.loads((panda_run / "last.json").read_text())["robot"] == "panda"
    # the default rig's sidecar is what it was before rigs existed: no robot key at all
    assert "robot" not in sidecar(default_run)
    assert "robot" not in json.loads((default_run / "last.json").read_text())
    # the batched twin writes the same field through the same sidecar
    outs = [tmp_path / "s0", tmp_path / "s1"]
    train_lower_layers(panda_demos, panda_demos, "mlp", recipe=Recipe(epochs=1),
                       seeds=[0, 1], out_dirs=outs, progress=False)
    assert [sidecar(o)["robot"] for o in outs] == ["panda", "panda"]
    assert [sidecar(o)["batched"] for o in outs] == [2, 2]


def test_demonstrations_of_two_rigs_are_refused_before_any_training(panda_demos, tmp_path):
    other = make_demo(0)  # a recording that names no rig: the default rig's
    for train, val in (([panda_demos[0]], [other]), ([other, panda_demos[0]], [other])):
        out = tmp_path / "run"
        with pytest.raises(InvalidInput) as err:
            train_lower_layer(train, val, "mlp", recipe=RECIPE, out_dir=out, progress=False)
        msg = str(err.value)
        assert "\n" not in msg and "'panda'" in msg and "'crane_x7'" in msg
        assert not out.exists() and not list(tmp_path.iterdir())  # nothing was started
        with pytest.raises(InvalidInput, match="'panda'"):
            train_lower_layers(train, val, "mlp", recipe=RECIPE, seeds=[0, 1], progress=False)


def test_the_metadata_names_the_joints_of_the_checkpoints_rig(panda_run, default_run):
    panda, crane = used_joint_names(panda_urdf()), used_joint_names(crane_x7_urdf())
    assert panda != crane
    meta = controller_metadata(load_lower_layer(panda_run))
    assert meta["robot"] == "panda"
    assert channel_joints(meta) == [panda * 3] * 3
    assert [c["urdf_joint"] for c in meta["inputs"][1]["channels"]] == panda * 3
    # the same rig named again agrees; another one is refused, naming both
    assert channel_joints(controller_metadata(load_lower_layer(panda_run), robot="panda")) == \
        [panda * 3] * 3
    with pytest.raises(InvalidInput) as err:
        controller_metadata(load_lower_layer(panda_run), robot="crane_x7")
    assert "\n" not in str(err.value) and "'panda'" in str(err.value) \
        and "'crane_x7'" in str(err.value)
    # a checkpoint that records no rig: the default rig's joints, unless one is named
    lower = load_lower_layer(default_run)
    meta = controller_metadata(lower)
    assert meta["robot"] == "crane_x7" and channel_joints(meta) == [crane * 3] * 3
    named = controller_metadata(lower, robot="panda")
    assert named["robot"] == "panda" and channel_joints(named) == [panda * 3] * 3


def file_meta(path) -> dict:
    props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    return json.loads(props[CONTROLLER_KEY])


def test_efb_pin_export_writes_the_rig_of_the_checkpoint(panda_run, tmp_path, capsys):
    out = tmp_path / "panda.onnx"
    assert main(["export", "--checkpoint", str(panda_run), "--format", "onnx",
                 "--out", str(out)]) == 0
    capsys.readouterr()
    meta = file_meta(out)
    assert meta["robot"] == "panda"
    assert channel_joints(meta) == [used_joint_names(panda_urdf()) * 3] * 3
    # a rig the checkpoint contradicts: one line naming both, and no file
    bad = tmp_path / "bad.onnx"
    assert main(["export", "--checkpoint", str(panda_run), "--format", "onnx", "--out",
                 str(bad), "--robot", "crane_x7"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'panda'" in err and "'crane_x7'" in err
    assert not bad.exists()
    with pytest.raises(InvalidInput, match="'crane_x7'"):
        export_onnx(panda_run, bad, robot="crane_x7")
    assert not bad.exists()
    # --robot is a checkpoint's: a dataset or a gain preset exports what it holds
    assert main(["export", "--gains", "crane_x7_rig", "--format", "yaml", "--out",
                 str(tmp_path / "g.yaml"), "--robot", "panda"]) == 2
    assert "--robot" in capsys.readouterr().err and not (tmp_path / "g.yaml").exists()
