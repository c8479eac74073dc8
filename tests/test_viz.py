"""The meshcat view: a static offline page from a short trajectory, headless and serverless."""

from __future__ import annotations

import base64
import json
import re
import webbrowser

import meshcat.visualizer
import numpy as np
import pytest
import umsgpack

from efb_pin.dynamics import CRANE_X7_WRITING_POSE, Whiteboard
from efb_pin.errors import FileExistsRefused, InvalidInput
from efb_pin.viz import show


@pytest.fixture
def no_server_no_browser(monkeypatch):
    """Fail the test if meshcat tries to start its server or anything opens a browser."""

    def refuse(*args, **kwargs):
        raise AssertionError("no meshcat server / browser may be started here")

    monkeypatch.setattr(meshcat.visualizer, "start_zmq_server_as_subprocess", refuse)
    monkeypatch.setattr(webbrowser, "open", refuse)


def one_second(robot):
    t = np.arange(501) * 0.002  # 1 s at 2 ms
    q = CRANE_X7_WRITING_POSE + 0.1 * np.sin(2 * np.pi * t)[:, None]
    xy = np.c_[0.02 * np.cos(2 * np.pi * t), 0.02 * np.sin(2 * np.pi * t)]
    return t, q, xy


def scene_commands(html: str) -> list[dict]:
    """The page's recorded meshcat commands (typed arrays stay msgpack Ext: bytes in .data)."""
    found = re.search(r"var sceneCommands = (\[.*?\]);", html, re.S)
    assert found, "the page holds no recorded scene"
    return [umsgpack.unpackb(base64.b64decode(c)) for c in json.loads(found.group(1))]


def test_static_html_of_a_one_second_trajectory(robot, tmp_path, no_server_no_browser):
    t, q, xy = one_second(robot)
    ink = t > 0.25
    out = tmp_path / "scene.html"
    scene = show(robot, q, Whiteboard.horizontal(), ink_xy=xy, ink=ink, upper_xy=1.1 * xy,
                 html_path=out, open_server=False)
    assert scene.url is None and scene.html_path == out
    html = out.read_text()
    assert out.stat().st_size > 200_000  # the viewer script is inlined: opens offline
    assert "meshcat" in html and "MeshCat.Viewer" in html
    assert "http://" not in html.split("<script>")[0]  # no remote stylesheet or script tag

    # sub-sampled to 30 fps: 31 frames over 1 s, never the 501 samples
    assert scene.n_frames == 31
    assert np.array_equal(scene.frame_indices[[0, -1]], [0, 500])
    assert np.all(np.diff(scene.frame_indices) >= 16)

    cmds = scene_commands(html)
    objects = {c["path"]: c for c in cmds if c["type"] == "set_object"}
    visuals = [p for p in objects if p.startswith("/meshcat/robot/visuals/")]
    assert len(visuals) == 14  # the URDF's visual primitives
    board_nodes = {"/meshcat/board/surface", "/meshcat/board/ink", "/meshcat/board/upper_path"}
    assert board_nodes <= set(objects)
    ink_obj = objects["/meshcat/board/ink"]["object"]
    assert ink_obj["object"]["type"] == "LineSegments"
    assert ink_obj["materials"][0]["color"] == 0x000000
    n_inked_pairs = int(np.sum(ink[:-1] & ink[1:]))
    position = ink_obj["geometries"][0]["data"]["attributes"]["position"]
    assert position["itemSize"] == 3
    assert len(position["array"].data) == 2 * n_inked_pairs * 3 * 4  # float32 xyz per segment end
    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    assert {a["path"] for a in anim["animations"]} == set(visuals)
    for track in anim["animations"][0]["clip"]["tracks"]:
        assert len(track["keys"]) == 31
    assert cmds[-1]["type"] == "set_animation"  # replayed after the objects exist

    with pytest.raises(FileExistsRefused):
        show(robot, q[:5], html_path=out, open_server=False)
    show(robot, q[:5], html_path=out, open_server=False, overwrite=True)
    assert out.stat().st_size < len(html.encode())  # replaced (no board, no ink now)


def test_ink_lies_on_the_board_surface(robot, no_server_no_browser):
    board = Whiteboard.horizontal()
    xy = np.array([[0.0, 0.0], [0.01, 0.0], [0.01, 0.02]])
    scene = show(robot, board=board, ink_xy=xy, open_server=False)
    (ink,) = [c for c in scene_commands(scene.static_html()) if c["path"] == "/meshcat/board/ink"]
    raw = ink["object"]["geometries"][0]["data"]["attributes"]["position"]["array"]
    points = np.frombuffer(raw.data, dtype=np.float32).reshape(-1, 3)
    expected = board.to_world(np.array([xy[0], xy[1], xy[1], xy[2]]), 3e-4)
    assert np.allclose(points, expected, atol=1e-6)


def test_bad_arguments(robot, tmp_path, no_server_no_browser):
    with pytest.raises(InvalidInput, match=r"q_traj"):
        show(robot, np.zeros((10, 6)), open_server=False)
    with pytest.raises(InvalidInput, match="board"):
        show(robot, ink_xy=np.zeros((3, 2)), open_server=False)
    with pytest.raises(InvalidInput, match="ink"):
        show(robot, board=Whiteboard.horizontal(), ink_xy=np.zeros((3, 2)), ink=np.ones(4, bool),
             open_server=False)
    with pytest.raises(InvalidInput, match="fps"):
        show(robot, fps=0, open_server=False)
    assert not list(tmp_path.iterdir())


def test_live_server_on_localhost_is_stopped(robot, monkeypatch):
    """open_server=True: meshcat's server runs on 127.0.0.1 and close() ends it."""
    monkeypatch.setattr(webbrowser, "open", lambda *a, **k: pytest.fail("a browser was opened"))
    scene = show(robot, open_server=True)
    try:
        assert scene.url.startswith("http://127.0.0.1:")
        proc = scene._server.server_proc
        assert proc.poll() is None
    finally:
        scene.close()
    assert proc.poll() is not None
    scene.close()  # twice is fine
