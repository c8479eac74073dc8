"""A trained lower layer as one ONNX file a real-time controller can run, and run back here.

:func:`export_onnx` writes a checkpoint's network as ONE self-contained ``.onnx`` file
(weights inside, opset :data:`ONNX_OPSET`), with the normaliser folded into the graph, so that
the graph takes and gives PHYSICAL units, and everything else a controller needs in the
model's metadata (``metadata_props["efb_pin.controller"]``, one JSON object, see
:func:`controller_metadata`). The graph, per network step (20 ms), for B rows (B >= 1):

* MLP: ``f_k (B, 18) float64, f_upper (B, n_upper) float64 -> f_hat (B, 18) float64,
  l_hat (B, 18) float64``;
* LSTM: the same plus ``h_in, c_in (3, B, 200) float32 -> h_out, c_out (3, B, 200)
  float32``, the recurrent state made explicit (IsaacLab's names); the state of a fresh run
  is zeros, and each call's ``h_out, c_out`` is the next call's ``h_in, c_in``.

``f_k`` is the follower's sensed state ``[θ (6), θ̇ (6), τ (6)]`` of the used joints J1 J2 J4
J5 J6 J7 [rad, rad/s, N·m], ``f_upper`` the upper-layer input (its first ``n_upper`` channels)
after the error feedback, ``f_hat`` the predicted follower state of the next network step,
``l_hat`` the predicted leader state, the follower's command. Inside the graph the inputs are
z-scored in float64 (``(x − μ)/σ``, the bits numpy gives), cast to float32 for the network, and
the outputs cast back and de-normalised in float64: the only rounding that differs from
:class:`~efb_pin.learning.lower_layer.LowerLayer` is the float32 network's own kernels.

Exporter: torch's dynamo exporter (``torch.onnx.export(..., dynamo=True)``) with
``external_data=False``. The dynamo exporter is torch 2.13's default and the one maintained;
its default ``external_data=True`` would put the weights in a separate ``.onnx.data`` file
even for the 0.4 MB MLP, so it is turned off (the LSTM's 3.4 MB are far below protobuf's 2 GB
limit). The TorchScript exporter (``dynamo=False``) is deprecated. The file's bytes depend on
the lower layer only (:func:`_canonical_names`).

:class:`OnnxLowerLayer` runs such a file with onnxruntime on one thread behind the run-time
interface of :class:`~efb_pin.learning.lower_layer.LowerLayer` (``step``, ``step_batch``,
``reset``, ``get_state``/``set_state``, ``normalizer``, ``recipe``, ...), built from the file
alone: ``efb-pin run --backend onnxruntime``.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import json
import logging
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from .._checks import check_array, check_path
from .._io import check_writable, write_bytes_atomic
from ..errors import CheckpointError, EfbPinError, InvalidInput
from ..presets import Recipe
from ..run_settings import RunSettings
from ..state import STATE_DIM, STATE_NAMES, USED_JOINTS
from .dataset import UPPER_CONTENTS, Normalizer
from .lower_layer import LowerLayerBase

__all__ = [
    "CONTROLLER_KEY",
    "ONNX_FORMAT",
    "ONNX_OPSET",
    "OnnxLowerLayer",
    "controller_metadata",
    "export_onnx",
    "load_onnx_lower_layer",
    "onnx_bytes",
]

ONNX_OPSET = 18
"""The ONNX opset of every exported file (checked after export: the exporter may raise it)."""
ONNX_FORMAT = "efb_pin.lower_layer.onnx"
ONNX_VERSION = 1
CONTROLLER_KEY = "efb_pin.controller"
"""The ``metadata_props`` key holding the controller's JSON (:func:`controller_metadata`)."""

_UNITS = {"theta": "rad", "omega": "rad/s", "tau": "N*m"}
_QUANTITY = {"theta": "joint angle (encoder)", "omega": "joint velocity (pseudo-derivative)",
             "tau": "joint torque (reaction-force observer)"}


def need(module: str) -> Any:
    """Import an optional package (onnx, onnxruntime, onnxscript), else a one-line
    :class:`~efb_pin.errors.EfbPinError` naming the extra that installs it."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise EfbPinError(f"{module} is not installed ({exc}); pip install 'efb_pin[onnx]'") from None


def _rig(lower, robot=None):
    """The rig ``lower`` was trained on: its sidecar's ``robot`` (written for every rig but
    the default one, :func:`~efb_pin.learning.train.base_sidecar`; absent: the default rig),
    or ``robot`` (a rig or its name) for a checkpoint that records none; both given and
    different: :class:`InvalidInput` naming both."""
    from ..dynamics.model import get_rig

    recorded = lower.config.get("robot")
    if robot is None:
        return get_rig(recorded)
    given = get_rig(robot)
    if recorded is not None and recorded != given.name:
        raise InvalidInput(f"the checkpoint was trained on the rig {recorded!r}, but "
                           f"robot={given.name!r} was given")
    return given


def _channels(indices, joints: tuple[str, ...]) -> list[dict]:
    """The channels ``indices`` of the state, ``joints`` the rig's URDF joint names J1..J7."""
    out = []
    for i in indices:
        q, joint = STATE_NAMES[i].split("_")
        out.append({"index": int(i), "name": STATE_NAMES[i], "quantity": _QUANTITY[q],
                    "unit": _UNITS[q], "joint": joint,
                    "urdf_joint": joints[USED_JOINTS[i % len(USED_JOINTS)]]})
    return out


def controller_metadata(lower, settings: RunSettings | None = None, robot=None) -> dict:
    """What a controller needs besides the graph, as one JSON-safe dict.

    Keys: ``format``, ``version``, ``robot`` (the rig's name), ``model`` (with ``hidden``,
    ``layers``), ``inputs`` and ``outputs`` (name, shape, dtype, meaning, and for the state
    tensors their channels: name, quantity, unit, the rig's URDF joint name),
    ``recurrent_state`` (LSTM: names, shape, initial
    value zeros), ``normalizer`` (the folded statistics, for the feedback's scale),
    ``upper`` (content, channels, timing H and R in network steps and what the held target
    is), ``timing`` (control period, network period, stride, command mode), ``feedback``
    (the :class:`~efb_pin.run_settings.RunSettings` reading and law it is to be run with, the
    formula, and the per-channel scale for PI/PID), ``training`` (the checkpoint's hashes,
    seed, epoch, losses, versions).

    ``lower`` is a :class:`~efb_pin.learning.lower_layer.LowerLayer` (its ``config`` is the
    checkpoint sidecar); ``settings`` the run settings it is meant for (default: the
    paper's, :class:`RunSettings()`); ``robot`` the rig (or its name) for a checkpoint whose
    sidecar names none (default: the sidecar's ``robot``, absent the default rig; a ``robot``
    the sidecar contradicts is refused).
    """
    s = RunSettings() if settings is None else settings
    if not isinstance(s, RunSettings):
        raise InvalidInput(f"settings must be a RunSettings, got {type(s).__name__}")
    cfg = dict(lower.config)
    rig = _rig(lower, robot)
    joints = rig.joint_names
    recipe = lower.recipe or Recipe()
    timing = s.timing_for(lower)
    ch = list(lower.upper_channels)
    kind = lower.kind
    model = lower.model
    rows = ["B", STATE_DIM]
    inputs = [
        {"name": "f_k", "shape": rows, "dtype": "float64",
         "meaning": "the follower's sensed state at this network step, physical units",
         "channels": _channels(range(STATE_DIM), joints)},
        {"name": "f_upper", "shape": ["B", len(ch)], "dtype": "float64",
         "meaning": "the upper layer's held target plus the error feedback's correction "
                    "(see feedback), physical units",
         "channels": _channels(ch, joints)},
    ]
    outputs = [
        {"name": "f_hat", "shape": rows, "dtype": "float64",
         "meaning": "the predicted follower state one network step ahead (the error "
                    "feedback's prediction)", "channels": _channels(range(STATE_DIM), joints)},
        {"name": "l_hat", "shape": rows, "dtype": "float64",
         "meaning": "the predicted leader state one network step ahead: the follower's "
                    "command (theta, omega as position/velocity targets, tau as force target)",
         "channels": _channels(range(STATE_DIM), joints)},
    ]
    state = None
    if kind == "lstm":
        shape = [model.layers, "B", model.hidden]
        state = {"inputs": ["h_in", "c_in"], "outputs": ["h_out", "c_out"], "shape": shape,
                 "dtype": "float32", "initial": "zeros",
                 "meaning": "the LSTM's hidden and cell states (layers, rows, units): zeros "
                            "at the start of a run, then each call's h_out, c_out fed back "
                            "as the next call's h_in, c_in"}
        inputs += [{"name": n, "shape": shape, "dtype": "float32"} for n in ("h_in", "c_in")]
        outputs += [{"name": n, "shape": shape, "dtype": "float32"} for n in ("h_out", "c_out")]
    law = s.law
    scale = lower.normalizer.f_std[ch].tolist()
    training = {k: cfg[k] for k in ("run_id", "weights_sha256", "data_hash", "train_data_hash",
                                    "val_data_hash", "seed", "epoch", "val_loss", "train_loss",
                                    "training_version", "efb_pin_version", "torch_version")
                if k in cfg}
    from .._version import __version__

    return {
        "format": ONNX_FORMAT,
        "version": ONNX_VERSION,
        "opset": ONNX_OPSET,
        "exported_by": f"efb_pin {__version__}",
        "robot": rig.name,
        "model": {"kind": kind, "hidden": int(model.hidden),
                  "layers": int(getattr(model, "layers", 4 if kind == "mlp" else 0)),
                  "d_in": int(model.d_in), "d_out": int(model.d_out)},
        "inputs": inputs,
        "outputs": outputs,
        "recurrent_state": state,
        "normalizer": {"folded_into_graph": True, **lower.normalizer.to_dict()},
        "upper": {
            "content": lower.upper, "channels": ch,
            "horizon": timing.horizon, "refresh": timing.refresh, "unit": "network steps",
            "trained_horizon": recipe.horizon, "trained_refresh": recipe.refresh,
            "meaning": "at network step j the upper layer holds the target state of step "
                       "min(R*floor(j/R) + H, last): H steps ahead, refreshed every R steps",
        },
        "timing": {"control_period_s": recipe.dt, "network_period_s": recipe.dt * recipe.stride,
                   "stride": recipe.stride, "command": s.command,
                   "command_meaning": "interpolate: each 2 ms tick steers toward l_hat "
                                      "interpolated linearly from the previous call's to this "
                                      "call's over the stride; hold: l_hat at once"},
        "feedback": {
            "enabled": s.feedback, "reading": s.reading, "law": law.law, "kp": law.kp,
            "ki": law.ki, "kd": law.kd, "windup": law.windup, "d_cutoff": law.d_cutoff,
            "ts": law.ts, "active": s.active,
            "formula": "f_upper = target(k+H) + c_k, c_k the law on e_k = f_upper(k+1) - "
                       "f_hat(k+1) (reading 'previous': e = f_upper(k) - f_hat(k) from the "
                       "previous call; 'literal': f_upper(k+1) - f_hat(k); 'two_pass': a "
                       "first uncorrected call gives f_hat(k+1)); P: c = kp*e",
            "scale": scale,
            "scale_meaning": "the training std of each upper channel: the PI/PID integral is "
                             "clamped to windup*scale/ki",
        },
        "training": training,
    }


def _wrapper(lower):
    """The lower layer's network between its normaliser, as one torch module."""
    import torch
    from torch import nn

    norm = lower.normalizer
    ch = list(lower.upper_channels)
    f64 = torch.float64

    class Folded(nn.Module):
        def __init__(self, net):
            super().__init__()
            self.net = net
            self.register_buffer("f_mean", torch.tensor(norm.f_mean, dtype=f64))
            self.register_buffer("f_std", torch.tensor(norm.f_std, dtype=f64))
            self.register_buffer("u_mean", torch.tensor(norm.f_mean[ch], dtype=f64))
            self.register_buffer("u_std", torch.tensor(norm.f_std[ch], dtype=f64))
            self.register_buffer("l_mean", torch.tensor(norm.l_mean, dtype=f64))
            self.register_buffer("l_std", torch.tensor(norm.l_std, dtype=f64))

        def forward(self, f_k, f_upper, *state):
            z = torch.cat([(f_k - self.f_mean) / self.f_std,
                           (f_upper - self.u_mean) / self.u_std], dim=-1).to(torch.float32)
            if state:
                h, (h_out, c_out) = self.net.lstm(z.unsqueeze(1), (state[0], state[1]))
                y = self.net.head(h[:, 0])
            else:
                y = self.net.net(z)
            y = y.to(f64)
            f_hat = y[:, :STATE_DIM] * self.f_std + self.f_mean
            l_hat = y[:, STATE_DIM:] * self.l_std + self.l_mean
            return (f_hat, l_hat, h_out, c_out) if state else (f_hat, l_hat)

    return Folded(lower.model).eval()


def _onnx_bytes(lower) -> bytes:
    """The bare exported graph (no metadata yet), as the bytes of one file."""
    import warnings

    import torch

    wrapper = _wrapper(lower)
    rows = 2  # an example batch of 2: a batch of 1 would be specialised to a fixed size
    args: tuple = (torch.zeros(rows, STATE_DIM, dtype=torch.float64),
                   torch.zeros(rows, lower.n_upper, dtype=torch.float64))
    b = torch.export.Dim("B", min=1, max=65536)
    dynamic: dict[str, Any] = {"f_k": {0: b}, "f_upper": {0: b}}
    names_in, names_out = ["f_k", "f_upper"], ["f_hat", "l_hat"]
    if lower.kind == "lstm":
        m = lower.model
        args += (torch.zeros(m.layers, rows, m.hidden), torch.zeros(m.layers, rows, m.hidden))
        dynamic["state"] = ({1: b}, {1: b})
        names_in += ["h_in", "c_in"]
        names_out += ["h_out", "c_out"]
    quiet = logging.getLogger("torch.onnx")
    level = quiet.level
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings(), \
            contextlib.redirect_stdout(io.StringIO()):
        # the exporter's progress lines and its deprecation chatter (torch internals) are
        # not the user's concern: a command's output is its own
        warnings.simplefilter("ignore")
        quiet.setLevel(logging.ERROR)
        out = Path(tmp) / "model.onnx"
        try:
            torch.onnx.export(wrapper, args, str(out), dynamo=True, external_data=False,
                              opset_version=ONNX_OPSET, dynamic_shapes=dynamic,
                              input_names=names_in, output_names=names_out, verbose=False)
        finally:
            quiet.setLevel(level)
        extra = sorted(p.name for p in Path(tmp).iterdir() if p.name != "model.onnx")
        if extra:  # one self-contained file, or nothing
            raise CheckpointError(f"the ONNX exporter wrote more than one file: {extra}")
        return out.read_bytes()


def _canonical_names(model) -> None:
    """Name the graph's intermediate values and nodes by their order (``v0``, ``n0_Gemm``...)
    and drop the exporter's debug metadata (Python stack and module paths) and its list of
    intermediate shapes, so that one lower layer gives the same bytes at every export: the
    exporter numbers its values with a counter that runs on across exports in one process."""
    g = model.graph
    keep = {v.name for v in g.input} | {v.name for v in g.output}
    if any(a.type in (a.GRAPH, a.GRAPHS) for n in g.node for a in n.attribute):
        return  # a graph with sub-graphs keeps its names (none of ours has one)
    names: dict[str, str] = {}
    for i, t in enumerate(g.initializer):
        if t.name not in keep:
            names[t.name] = f"w{i}_{t.name}" if "." in t.name else f"w{i}"
    for n in g.node:
        for out in n.output:
            if out and out not in keep and out not in names:
                names[out] = f"v{len(names)}"
    for i, n in enumerate(g.node):
        n.name = f"n{i}_{n.op_type}"
        del n.metadata_props[:]
        n.input[:] = [names.get(x, x) for x in n.input]
        n.output[:] = [names.get(x, x) for x in n.output]
    for t in g.initializer:
        t.name = names.get(t.name, t.name)
    # the intermediate shapes are optional (onnxruntime infers them) and come in no fixed
    # order; the graph's own metadata is the exporter's debug notes too
    del g.value_info[:]
    del g.metadata_props[:]


def export_onnx(lower_or_path, out: str | os.PathLike, settings: RunSettings | None = None,
                overwrite: bool = False, allow_unfinished: bool = False, robot=None) -> Path:
    """Write a lower layer as one self-contained ONNX file (see the module docstring).

    Args:
        lower_or_path: a :class:`~efb_pin.learning.lower_layer.LowerLayer` or a checkpoint
            path (a run folder or a ``.safetensors`` file, :func:`load_lower_layer`).
        out: the ``.onnx`` file to write (atomically; an existing file only with
            ``overwrite``).
        settings: the run settings it is meant to be run with, recorded in the metadata
            (default: the paper's).
        allow_unfinished: as for :func:`~efb_pin.learning.checkpoint.load_lower_layer`.
        robot: the rig (or its name) whose URDF joint names the channels carry, for a
            checkpoint that does not record it (default: the checkpoint's ``robot``, absent
            the default rig); one the checkpoint contradicts is refused before any export.
    Returns:
        The path written.
    """
    from .checkpoint import load_lower_layer
    from .lower_layer import LowerLayer

    p = Path(out)
    if p.suffix != ".onnx":
        raise InvalidInput(f"the ONNX output {p} must end in .onnx")
    check_writable(p, overwrite)
    lower = lower_or_path
    if not isinstance(lower, LowerLayer):
        lower = load_lower_layer(lower_or_path, allow_unfinished=allow_unfinished)
    _rig(lower, robot)  # a robot the checkpoint contradicts: refused before the export's work
    write_bytes_atomic(p, onnx_bytes(lower, settings, robot), overwrite)
    return p


def onnx_bytes(lower, settings: RunSettings | None = None, robot=None) -> bytes:
    """The ONNX file :func:`export_onnx` writes for the
    :class:`~efb_pin.learning.lower_layer.LowerLayer` ``lower``, as bytes (e.g. for
    :class:`OnnxLowerLayer` without a file); ``robot`` as for :func:`controller_metadata`."""
    onnx = need("onnx")
    need("onnxscript")  # the dynamo exporter's back end
    meta = controller_metadata(lower, settings, robot)
    model = onnx.load_from_string(_onnx_bytes(lower))
    _canonical_names(model)
    opsets = {o.domain: o.version for o in model.opset_import}
    if opsets.get("", opsets.get("ai.onnx")) != ONNX_OPSET:
        raise CheckpointError(f"the exporter gave opset {opsets}, not {ONNX_OPSET}")
    del model.metadata_props[:]
    props = {CONTROLLER_KEY: json.dumps(meta, sort_keys=True, allow_nan=False),
             "format": ONNX_FORMAT, "model": lower.kind, "upper": lower.upper,
             "run_id": str(lower.config.get("run_id", ""))}
    for key, value in props.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    model.producer_name = "efb_pin"
    model.doc_string = (
        f"efb_pin lower layer ({lower.kind}, upper {lower.upper!r}): one call per "
        f"{meta['timing']['network_period_s'] * 1e3:g} ms network step; inputs and outputs in "
        f"physical units (normaliser folded in); the metadata key {CONTROLLER_KEY!r} holds "
        "the channels, units, URDF joint names, timing, feedback and training hashes")
    onnx.checker.check_model(model)
    return model.SerializeToString()


class OnnxLowerLayer(LowerLayerBase):
    """An exported lower layer run by onnxruntime (one thread), with the run-time interface
    of :class:`~efb_pin.learning.lower_layer.LowerLayer`; built from the ``.onnx`` file alone.

    Args:
        source: the ``.onnx`` file (or its bytes).
        threads: onnxruntime's intra-op threads (1: what a real-time loop uses).

    ``step`` / ``step_batch`` / ``predict`` take and give what the torch lower layer's do,
    float64 physical units; the LSTM's state is a ``(h, c)`` pair of (3, 1, 200) float32
    arrays per row (None: zeros).
    """

    def __init__(self, source: str | os.PathLike | bytes, threads: int = 1):
        onnx, ort = need("onnx"), need("onnxruntime")
        if isinstance(source, bytes):
            data, where = source, "the ONNX bytes"
        else:
            path = check_path(source, "ONNX file")
            where = str(path)
            try:
                data = path.read_bytes()
            except OSError as exc:
                raise CheckpointError(f"ONNX file {path} is not readable: {exc}") from None
        try:
            model = onnx.load_from_string(data)
            props = {p.key: p.value for p in model.metadata_props}
            meta = json.loads(props[CONTROLLER_KEY])
        except Exception as exc:  # noqa: BLE001 - any damage is the same one-line error
            raise CheckpointError(f"{where} is not an efb_pin ONNX lower layer: {exc!r}") from None
        if meta.get("format") != ONNX_FORMAT or meta.get("version") != ONNX_VERSION:
            raise CheckpointError(
                f"{where} has format={meta.get('format')!r} version={meta.get('version')!r}; "
                f"this efb_pin reads {ONNX_FORMAT!r} version {ONNX_VERSION}")
        self.meta = meta
        self.upper = meta["upper"]["content"]
        if self.upper not in UPPER_CONTENTS:
            raise CheckpointError(f"{where} has upper={self.upper!r}; valid: {list(UPPER_CONTENTS)}")
        self.upper_channels: tuple[int, ...] = UPPER_CONTENTS[self.upper]
        self.n_upper = len(self.upper_channels)
        self.normalizer = Normalizer.from_dict(
            {k: meta["normalizer"][k] for k in ("f_mean", "f_std", "l_mean", "l_std")})
        t = meta["timing"]
        # the training recipe's timing; its other fields (epochs, ...) are not run-time facts
        self.config = {"recipe": Recipe(dt=t["control_period_s"], stride=t["stride"],
                                        horizon=meta["upper"]["trained_horizon"],
                                        refresh=meta["upper"]["trained_refresh"]).to_dict(),
                       **meta["training"], "model": meta["model"]["kind"], "upper": self.upper}
        self._kind = meta["model"]["kind"]
        self._layers, self._hidden = meta["model"]["layers"], meta["model"]["hidden"]
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(threads)
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        self.session = ort.InferenceSession(data, opts, providers=["CPUExecutionProvider"])
        self._state: Any = None

    @property
    def kind(self) -> str:
        return self._kind

    def _zeros(self, n: int) -> np.ndarray:
        return np.zeros((self._layers, n, self._hidden), dtype=np.float32)

    def _run(self, f: np.ndarray, u: np.ndarray, h=None, c=None):
        feeds = {"f_k": np.ascontiguousarray(f, dtype=np.float64),
                 "f_upper": np.ascontiguousarray(u, dtype=np.float64)}
        if self._kind == "lstm":
            feeds["h_in"] = self._zeros(len(f)) if h is None else h
            feeds["c_in"] = self._zeros(len(f)) if c is None else c
        return self.session.run(None, feeds)

    def step(self, f_k: np.ndarray, f_upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One network call: ``f_k`` (18,), ``f_upper`` (n_upper,) -> ``(f_hat, l_hat)``,
        (18,) each; the LSTM's state is carried to the next call."""
        f = check_array(f_k, "f_k", (STATE_DIM,))[None]
        u = check_array(f_upper, "f_upper", (self.n_upper,))[None]
        h, c = self._state if self._state is not None else (None, None)
        out = self._run(f, u, h, c)
        if self._kind == "lstm":
            self._state = (out[2], out[3])
        return out[0][0], out[1][0]

    def step_batch(self, f_k: np.ndarray, f_upper: np.ndarray, states: list | None = None,
                   exact: bool = True) -> tuple[np.ndarray, np.ndarray, list | None]:
        """B rows at once (see ``LowerLayer.step_batch``): ``exact=True`` calls the session
        row by row (the one-sample calls' bits), ``exact=False`` once for the batch."""
        f = check_array(f_k, "f_k", ("B", STATE_DIM))
        u = check_array(f_upper, "f_upper", (len(f), self.n_upper))
        n = len(f)
        lstm = self._kind == "lstm"
        states = [None] * n if states is None else list(states)
        if lstm and len(states) != n:
            raise InvalidInput(f"states has {len(states)} rows, f_k has {n}")
        if not exact:
            h = c = None
            if lstm:
                h = np.concatenate([self._zeros(1) if s is None else s[0] for s in states], 1)
                c = np.concatenate([self._zeros(1) if s is None else s[1] for s in states], 1)
            out = self._run(f, u, h, c)
            new = [(out[2][:, b:b + 1], out[3][:, b:b + 1]) for b in range(n)] if lstm else None
            return out[0], out[1], new
        fs, ls = [], []
        for b in range(n):
            h, c = states[b] if states[b] is not None else (None, None)
            out = self._run(f[b:b + 1], u[b:b + 1], h, c)
            fs.append(out[0][0])
            ls.append(out[1][0])
            if lstm:
                states[b] = (out[2], out[3])
        return np.stack(fs), np.stack(ls), states if lstm else None

    def predict(self, f: np.ndarray, f_upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Open-loop prediction of a sequence (L, 18), (L, n_upper) from a fresh state."""
        f = check_array(f, "f", ("L", STATE_DIM))
        u = check_array(f_upper, "f_upper", (len(f), self.n_upper))
        if self._kind == "mlp":
            out = self._run(f, u)
            return out[0], out[1]
        state, fs, ls = None, [], []
        for j in range(len(f)):
            h, c = state if state is not None else (None, None)
            out = self._run(f[j:j + 1], u[j:j + 1], h, c)
            state = (out[2], out[3])
            fs.append(out[0][0])
            ls.append(out[1][0])
        return np.stack(fs), np.stack(ls)

    def __repr__(self) -> str:
        return f"OnnxLowerLayer(kind={self.kind!r}, upper={self.upper!r})"


def load_onnx_lower_layer(path: str | os.PathLike, threads: int = 1) -> OnnxLowerLayer:
    """An exported ``.onnx`` lower layer, run by onnxruntime (:class:`OnnxLowerLayer`)."""
    return OnnxLowerLayer(path, threads)
