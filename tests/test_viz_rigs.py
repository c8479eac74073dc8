"""The viewer draws a rig's visual meshes (issue 19, phase 2): the Panda's ``package://`` DAE
files of example-robot-data, found beside its installed URDF, with no package folder given.

Independent answers: the URDF's ``<visual>`` elements read as plain XML, and every mesh file
they name looked up in example-robot-data's own file list (importlib.metadata), byte for byte.
"""

from __future__ import annotations

import base64
import hashlib
import importlib.metadata
import json
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import umsgpack

from efb_pin.dynamics.model import load_rig
from efb_pin.viz import show
from urdf_answers import crane_x7_urdf, panda_urdf, visual_meshes

MAX_PAGE = 20_000_000  # bytes: beyond this the collision STLs would be drawn instead


def distribution_file(uri: str) -> bytes:
    """The bytes of ``package://example-robot-data/<rest>``, found in the distribution's
    file list."""
    prefix = "package://example-robot-data/"
    assert uri.startswith(prefix), uri
    rest = uri[len(prefix):]
    files = [f for f in importlib.metadata.files("example-robot-data") or []
             if str(f).replace("\\", "/").endswith("/example-robot-data/" + rest)]
    assert len(files) == 1, (uri, files)
    return files[0].locate().read_bytes()


def page_commands(html: str) -> list[dict]:
    found = re.search(r"var sceneCommands = (\[.*?\]);", html, re.S)
    assert found, "the page holds no recorded scene"
    return [umsgpack.unpackb(base64.b64decode(c)) for c in json.loads(found.group(1))]


def mesh_objects(commands: list[dict]) -> dict[str, dict]:
    """Scene path -> the mesh-file object of every set_object that holds one."""
    return {c["path"]: c["object"]["object"] for c in commands
            if c["type"] == "set_object" and c["object"]["object"]["type"] == "_meshfile_object"}


def sha(data) -> str:
    return hashlib.sha256(data.encode() if isinstance(data, str) else data).hexdigest()


@pytest.mark.parametrize("to_page", [False, True])
def test_a_panda_scene_holds_one_mesh_per_visual_of_its_urdf(tmp_path, to_page):
    robot = load_rig("panda")
    expected = sorted((link, sha(distribution_file(uri))) for link, uri in
                      visual_meshes(panda_urdf()))
    assert len(expected) == 11  # links 0-7, the hand, two fingers (locked, still drawn)
    q = np.tile(robot.reference_pose, (10, 1))
    q[:, 0] += np.linspace(0.0, 0.2, 10)
    out = tmp_path / "panda.html" if to_page else None
    scene = show(robot, q, dt=0.1, html_path=out, open_server=False, fps=10)
    if to_page:
        size = out.stat().st_size
        print(f"the Panda's static page: {size / 1e6:.1f} MB")
        # every DAE's text is inside (base64: 4/3 of its bytes), yet below the limit
        assert 4 / 3 * sum(len(distribution_file(u)) for _, u in visual_meshes(panda_urdf())) \
            < size < MAX_PAGE
        commands = page_commands(out.read_text())
    else:
        commands = [umsgpack.unpackb(c) for c in scene._recorder.commands()]
    meshes = mesh_objects(commands)
    # Pinocchio names a link's n-th visual <link>_<n>: one object per <visual>, its file whole
    got = sorted((re.sub(r"_\d+$", "", path.rsplit("/", 1)[1]), sha(obj["data"]))
                 for path, obj in meshes.items())
    assert got == expected
    assert {obj["format"] for obj in meshes.values()} == {"dae"}
    # and each mesh node is animated: one track per visual geometry
    anim = next(c for c in commands if c["type"] == "set_animation")
    tracks = {a["path"] for a in anim["animations"]}
    assert set(meshes) <= tracks


def test_the_crane_x7_scene_stays_its_primitives():
    primitives = [v for v in ET.parse(crane_x7_urdf()).getroot().iter("visual")]
    assert primitives and visual_meshes(crane_x7_urdf()) == []  # a URDF of primitives only
    scene = show(load_rig(), open_server=False)
    commands = [umsgpack.unpackb(c) for c in scene._recorder.commands()]
    assert mesh_objects(commands) == {}
    drawn = [c for c in commands if c["type"] == "set_object"
             and c["path"].startswith("/meshcat/robot/visuals/")]
    assert len(drawn) == len(primitives)
