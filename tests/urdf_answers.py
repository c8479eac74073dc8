"""Shared test helpers (not tests): the rigs' URDFs read without efb_pin, for independent
answers (yourdfpy's parse and plain XML)."""

from __future__ import annotations

import importlib.metadata
import xml.etree.ElementTree as ET
from pathlib import Path

import yourdfpy

ROOT = Path(__file__).resolve().parents[1]

#: The J3 every rig locks (index 2 of J1..J7): the learning's six used joints are the rest.
USED = [0, 1, 3, 4, 5, 6]


def panda_urdf() -> Path:
    """example-robot-data's panda.urdf, found through the installed distribution's files."""
    files = importlib.metadata.files("example-robot-data") or []
    found = [f for f in files if str(f).endswith("panda_description/urdf/panda.urdf")]
    assert found, "example-robot-data's panda.urdf is installed with efb_pin's dependencies"
    return Path(found[0].locate())


def crane_x7_urdf() -> Path:
    """The CRANE-X7 URDF of the checkout's package data."""
    return ROOT / "efb_pin" / "assets" / "crane_x7" / "crane_x7.urdf"


def arm_joints(urdf: Path) -> list[tuple[str, float]]:
    """The revolute actuated joints of a URDF in yourdfpy's order, with their efforts
    [N·m]: an arm's J1..J7 (a gripper's fingers are prismatic, mimic joints are not
    actuated)."""
    u = yourdfpy.URDF.load(str(urdf), build_scene_graph=False, load_meshes=False,
                           build_collision_scene_graph=False, load_collision_meshes=False)
    return [(j, float(u.joint_map[j].limit.effort)) for j in u.actuated_joint_names
            if u.joint_map[j].type == "revolute"]


def visual_meshes(urdf: Path) -> list[tuple[str, str]]:
    """``(link, mesh filename)`` of every ``<visual>`` with a ``<mesh>`` (plain XML)."""
    root = ET.parse(urdf).getroot()
    return [(link.get("name"), mesh.get("filename"))
            for link in root.iter("link") for visual in link.iter("visual")
            for mesh in visual.iter("mesh")]
