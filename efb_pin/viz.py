"""Meshcat views of the arm, the whiteboard and the ink.

:func:`show` builds a meshcat scene with Pinocchio's
:class:`~pinocchio.visualize.MeshcatVisualizer` from the URDF's visual geometry (primitives
as they are, ``package://`` mesh files as meshcat mesh objects, their packages found beside
the URDF), adds the board as a thin box and the ink as black line segments on its surface
(optionally the upper layer's planned path in light red), and animates a joint trajectory at
a display frame rate.

The scene is kept by an in-process recorder that plays the part of meshcat's server window:
it stores the latest command for every scene node and writes the static, offline HTML page
(meshcat's bundled viewer script plus the recorded commands). No server, socket or browser is
needed for that. With ``open_server=True`` the same commands are also sent to a live meshcat
server that meshcat starts as a subprocess on localhost; :meth:`MeshcatScene.close` stops it.
"""

from __future__ import annotations

import base64
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import meshcat
import meshcat.geometry as mg
import meshcat.visualizer
import numpy as np
import pinocchio as pin
import umsgpack
from meshcat.animation import Animation
from pinocchio.visualize import MeshcatVisualizer

from ._checks import check_array
from ._io import check_writable, write_text_atomic
from .dynamics.model import RobotModel
from .dynamics.whiteboard import Whiteboard
from .errors import InvalidInput

#: Thickness of the drawn board below its writing surface [m].
BOARD_THICKNESS = 0.01
#: Heights above the surface at which the ink and the upper layer's path are drawn [m]
#: (clear of the board's top face so that the lines are not hidden in it).
INK_HEIGHT = 3e-4
UPPER_HEIGHT = 6e-4

BOARD_COLOR = 0xF4F4F0
INK_COLOR = 0x000000
UPPER_COLOR = 0xFF9090

_VIEWER_JS = Path(meshcat.__file__).resolve().parent / "viewer" / "dist" / "main.min.js"


class _SceneRecorder:
    """Stands in for meshcat's ``ViewerWindow``: keeps the scene and renders it as HTML.

    Like meshcat's server it keeps, per scene path, the last object, transform and
    properties, and the last animation. ``get_scene`` (what ``Visualizer.static_html`` calls)
    replays them in the order objects, properties, transforms, animation, so that the
    animation is bound to nodes that already hold their objects. ``forward``: a live
    meshcat window every command is also sent to, or None.
    """

    def __init__(self, forward: Any = None):
        self.forward = forward
        self.web_url = getattr(forward, "web_url", None)
        self.objects: dict[str, bytes] = {}
        self.properties: dict[tuple[str, str], bytes] = {}
        self.transforms: dict[str, bytes] = {}
        self.animation: bytes | None = None

    # --- the part of meshcat's window interface that Visualizer and Pinocchio use
    def send(self, command) -> None:
        data = command.lower()
        kind, path = data["type"], data.get("path", "")
        packed = umsgpack.packb(data)
        if kind == "set_object":
            self.objects.pop(path, None)
            self.objects[path] = packed
            self.properties = {k: v for k, v in self.properties.items() if k[0] != path}
        elif kind == "set_transform":
            self.transforms[path] = packed
        elif kind == "set_property":
            self.properties[(path, data["property"])] = packed
        elif kind == "set_animation":
            self.animation = packed
        elif kind == "delete":
            self._delete(path)
        if self.forward is not None:
            self.forward.send(command)

    def get_scene(self) -> str:
        return _static_page(self.commands())

    def get_image(self):
        if self.forward is None:
            raise InvalidInput(
                "images need a live meshcat server and a browser (open_server=True)"
            )
        return self.forward.get_image()

    def open(self):
        return self  # headless: never opens a browser

    def wait(self):
        return self.forward.wait() if self.forward is not None else "ok"

    # --- helpers
    def _delete(self, path: str) -> None:
        def under(p: str) -> bool:
            return path in ("", "/") or p == path or p.startswith(path.rstrip("/") + "/")

        self.objects = {p: v for p, v in self.objects.items() if not under(p)}
        self.transforms = {p: v for p, v in self.transforms.items() if not under(p)}
        self.properties = {k: v for k, v in self.properties.items() if not under(k[0])}

    def commands(self) -> list[bytes]:
        """The recorded scene as msgpack-packed meshcat commands, in replay order."""
        out = [*self.objects.values(), *self.properties.values(), *self.transforms.values()]
        if self.animation is not None:
            out.append(self.animation)
        return out


def _static_page(commands: list[bytes]) -> str:
    """A self-contained HTML page: meshcat's viewer script and the scene's commands."""
    viewer_js = _VIEWER_JS.read_text(encoding="utf-8")
    encoded = json.dumps([base64.b64encode(c).decode("ascii") for c in commands])
    return f"""<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>efb_pin meshcat scene</title>
<style>
body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script>
{viewer_js}
</script>
<script>
// Recorded scene: base64 of msgpack-encoded meshcat commands, replayed in order.
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var sceneCommands = {encoded};
for (var i = 0; i < sceneCommands.length; i++) {{
    var raw = atob(sceneCommands[i]);
    var bytes = new Uint8Array(raw.length);
    for (var j = 0; j < raw.length; j++) {{ bytes[j] = raw.charCodeAt(j); }}
    viewer.handle_command_bytearray(bytes);
}}
</script>
</body>
</html>
"""


@dataclass
class MeshcatScene:
    """What :func:`show` built.

    Attributes:
        visualizer: Pinocchio's MeshcatVisualizer holding the robot's visual model.
        url: The live server's web address (localhost), or None without a server.
        html_path: Where the static page was written, or None.
        frame_times: Times [s] of the animation's frames in the trajectory, shape (F,).
        frame_indices: Trajectory samples shown as frames, shape (F,).
    """

    visualizer: MeshcatVisualizer
    url: str | None
    html_path: Path | None
    frame_times: np.ndarray
    frame_indices: np.ndarray
    _recorder: _SceneRecorder = field(repr=False)
    _server: Any = field(default=None, repr=False)

    @property
    def n_frames(self) -> int:
        return len(self.frame_indices)

    def static_html(self) -> str:
        """The scene as a self-contained HTML page."""
        return self.visualizer.viewer.static_html()

    def close(self) -> None:
        """Stop the meshcat server this scene started (if any). Safe to call twice."""
        server, self._server = self._server, None
        self._recorder.forward = None
        _stop_server(server)

    def __enter__(self) -> MeshcatScene:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __str__(self) -> str:
        return self.url or (str(self.html_path) if self.html_path else "<meshcat scene in memory>")


def _stop_server(server) -> None:
    """Close the socket to a meshcat server window and end the server process."""
    if server is None:
        return
    proc = getattr(server, "server_proc", None)
    try:
        server.zmq_socket.close(linger=0)
    finally:
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except Exception:
                proc.kill()
                proc.wait()


def _frame_samples(n_samples: int, dt: float, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Sample indices (and their times [s]) of a trajectory shown at ``fps`` frames per second."""
    duration = (n_samples - 1) * dt
    n_frames = int(np.floor(duration * fps + 1e-9)) + 1
    times = np.arange(n_frames) / fps
    indices = np.minimum(np.rint(times / dt).astype(int), n_samples - 1)
    return times, indices


def _board_pose(board: Whiteboard) -> np.ndarray:
    """Homogeneous pose of the drawn board box: axes (x, y, normal), top face on the surface."""
    T = np.eye(4)
    T[:3, :3] = np.column_stack([board.axis_x, board.axis_y, board.normal])
    T[:3, 3] = board.origin - 0.5 * BOARD_THICKNESS * board.normal
    return T


def _package_dirs(urdf_path: str | Path) -> list[str]:
    """The folders under which a URDF's ``package://NAME/...`` files are found: for every
    NAME, the parent of the nearest folder above the URDF that is called NAME (a ROS package
    keeps its URDF inside it: ``<dir>/NAME/.../x.urdf``, whether installed by ROS or, like
    example-robot-data's, unpacked from a wheel, where the rig's URDF is found through the
    installed distribution). Empty for a URDF of primitives only; a NAME not found above
    the URDF is left to Pinocchio's own search (``ROS_PACKAGE_PATH``)."""
    path = Path(urdf_path).resolve()
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InvalidInput(f"cannot read the URDF {path}: {exc}") from exc
    found: list[str] = []
    for name in sorted(set(re.findall(r"package://([^/\"']+)/", text))):
        root = next((d for d in path.parents if d.name == name), None)
        if root is not None and str(root.parent) not in found:
            found.append(str(root.parent))
    return found


def _points(p: np.ndarray) -> mg.PointsGeometry:
    return mg.PointsGeometry(position=np.ascontiguousarray(p, dtype=np.float32).T)


def show(
    robot: RobotModel,
    q_traj: np.ndarray | None = None,
    board: Whiteboard | None = None,
    ink_xy: np.ndarray | None = None,
    ink: np.ndarray | None = None,
    upper_xy: np.ndarray | None = None,
    dt: float = 0.002,
    html_path: str | Path | None = None,
    open_server: bool = True,
    fps: float = 30,
    overwrite: bool = False,
    package_dirs: list[str] | None = None,
) -> MeshcatScene:
    """Show the arm (animated along ``q_traj``), the board and the ink in meshcat.

    Args:
        robot: The robot; its URDF's ``<visual>`` geometry is drawn (primitives, and mesh
            files: DAE, STL or OBJ).
        q_traj: Joint trajectory [rad], (T, nq), sampled every ``dt``; None shows the
            reference pose.
        board: The whiteboard, drawn as a thin box whose top face is the writing surface.
        ink_xy: Pen-tip path in board coordinates [m], (N, 2), e.g. ``plant.ink_trace()[0]``.
        ink: Ink flags, (N,) bool (default: all inked); segments between two inked
            samples are drawn black on the surface.
        upper_xy: The upper layer's planned path in board coordinates [m], (M, 2), drawn as
            a light-red polyline.
        dt: Sample period of ``q_traj`` [s].
        html_path: Write a static page that opens offline (refuses to overwrite an existing
            file unless ``overwrite``).
        open_server: Also start meshcat's server on localhost and send it the scene; the
            returned scene's ``url`` is its address. No browser is opened.
        fps: Display frame rate of the animation: ``q_traj`` is sub-sampled to it.
        package_dirs: More folders where ``package://`` meshes of the URDF are looked up,
            searched first (then those found beside the URDF: the parent of the folder
            called NAME above it, for every ``package://NAME/``).

    Returns:
        A :class:`MeshcatScene` (call ``close()`` to stop the server).
    """
    if not (np.isfinite(dt) and dt > 0):
        raise InvalidInput(f"dt must be a positive number of seconds, got {dt!r}")
    if not (np.isfinite(fps) and fps > 0):
        raise InvalidInput(f"fps must be a positive frame rate, got {fps!r}")
    if q_traj is None:
        q_traj = np.asarray(robot.reference_pose, dtype=float)[None, :]
    q_traj = check_array(q_traj, "q_traj", ("T", robot.nq))
    if len(q_traj) == 0:
        raise InvalidInput(f"q_traj must hold at least one pose, got shape {q_traj.shape}")
    if (ink_xy is not None or upper_xy is not None) and board is None:
        raise InvalidInput("ink_xy and upper_xy are board coordinates: pass the board too")
    if ink_xy is not None:
        ink_xy = check_array(ink_xy, "ink_xy (board coordinates [m])", ("T", 2))
        ink = np.ones(len(ink_xy), bool) if ink is None else np.asarray(ink, dtype=bool)
        if ink.shape != (len(ink_xy),):
            raise InvalidInput(f"ink must have shape ({len(ink_xy)},) like ink_xy, got {ink.shape}")
    elif ink is not None:
        raise InvalidInput("ink flags need ink_xy")
    if upper_xy is not None:
        upper_xy = check_array(upper_xy, "upper_xy (board coordinates [m])", ("M", 2))
    out_path = check_writable(html_path, overwrite) if html_path is not None else None

    dirs = [*(package_dirs or []), *_package_dirs(robot.urdf_path)]
    try:
        # Pinocchio finds the meshes; MeshcatVisualizer sends each file whole as meshcat's
        # DAE / STL / OBJ object. The visual meshes, not the far coarser collision STLs: a
        # Panda's visual DAEs are 10.5 MB, its static page 15 MB, which a browser opens.
        # A locked joint's links (a gripper's fingers) are fixed to their parent's frame in
        # the reduced model, so they are drawn where the lock holds them.
        visual_model = pin.buildGeomFromUrdf(
            robot.model, str(robot.urdf_path), pin.GeometryType.VISUAL,
            package_dirs=dirs or None,
        )
    except Exception as exc:
        raise InvalidInput(f"cannot build the visual model of {robot.urdf_path}: {exc}") from exc

    server = None
    if open_server:  # meshcat starts its server as a subprocess bound to 127.0.0.1
        server = meshcat.visualizer.ViewerWindow(zmq_url=None, start_server=True, server_args=[])
    recorder = _SceneRecorder(forward=server)
    try:
        vis = meshcat.Visualizer(window=recorder)
        viz = MeshcatVisualizer(robot.model, None, visual_model)
        viz.initViewer(viewer=vis)
        viz.loadViewerModel(rootNodeName="robot")
        viz.display(q_traj[0])
        # The default camera, in meshcat's y-up "rotated" frame: world (x, y, z) -> (x, z, -y).
        vis["/Cameras/default/rotated/<object>"].set_property("position", [0.9, 0.7, 0.8])

        if board is not None:
            hx, hy = board.half_extent
            vis["board/surface"].set_object(
                mg.Box([2 * hx, 2 * hy, BOARD_THICKNESS]), mg.MeshPhongMaterial(color=BOARD_COLOR)
            )
            vis["board/surface"].set_transform(_board_pose(board))
        if ink_xy is not None:
            both = ink[:-1] & ink[1:]
            if both.any():
                starts, ends = ink_xy[:-1][both], ink_xy[1:][both]
                seg = np.empty((2 * len(starts), 2))
                seg[0::2], seg[1::2] = starts, ends
                vis["board/ink"].set_object(
                    mg.LineSegments(
                        _points(board.to_world(seg, INK_HEIGHT)),
                        mg.LineBasicMaterial(color=INK_COLOR, linewidth=2),
                    )
                )
        if upper_xy is not None and len(upper_xy) >= 2:
            vis["board/upper_path"].set_object(
                mg.Line(
                    _points(board.to_world(upper_xy, UPPER_HEIGHT)),
                    mg.LineBasicMaterial(color=UPPER_COLOR, linewidth=1),
                )
            )

        times, indices = _frame_samples(len(q_traj), dt, fps)
        if len(indices) > 1:
            _record_animation(viz, vis, q_traj, indices, fps)
        html_written = None
        if out_path is not None:
            html_written = write_text_atomic(out_path, vis.static_html(), overwrite=overwrite)
    except BaseException:
        _stop_server(server)
        raise
    return MeshcatScene(
        visualizer=viz,
        url=server.web_url if server is not None else None,
        html_path=html_written,
        frame_times=times,
        frame_indices=indices,
        _recorder=recorder,
        _server=server,
    )


def _record_animation(viz: MeshcatVisualizer, vis, q_traj, indices, fps) -> None:
    """One animation frame per display frame: the placement of every visual geometry."""
    model, data = viz.model, viz.data
    gmodel, gdata = viz.visual_model, viz.visual_data
    names = [viz.getViewerNodeName(g, pin.GeometryType.VISUAL) for g in gmodel.geometryObjects]
    scales = [np.asarray(g.meshScale, dtype=float) for g in gmodel.geometryObjects]
    anim = Animation(default_framerate=fps)
    for frame_no, k in enumerate(indices):
        pin.forwardKinematics(model, data, q_traj[k])
        pin.updateGeometryPlacements(model, data, gmodel, gdata)
        with anim.at_frame(vis, frame_no) as frame:
            for gid, (name, scale) in enumerate(zip(names, scales)):
                T = np.array(gdata.oMg[gid].homogeneous)
                T[:3, :3] = T[:3, :3] * scale  # mesh scale on the columns, as Pinocchio does
                frame[name].set_transform(T)
    vis.set_animation(anim, play=True, repetitions=1)
