"""Demonstrations recorded under bilateral control, and their HDF5 store.

A :class:`Demonstration` holds what one leader/follower run recorded every
``dt`` = 2 ms: for each arm an :class:`ArmRecord` of all seven joints J1..J7
(joint angle, pseudo-derivative velocity, reaction-force-observer torque and the
commanded reference torque), plus the true wall force on the pen tip, the pen-tip
position, the pen-tip position in board coordinates and where the pen left ink.

File schema (``schema_version`` 1), one HDF5 file written once, never appended to::

    /                       attrs: format = "efb_pin.demonstrations"
                                   schema_version = 1
                                   efb_pin_version = "<version that wrote the file>"
                                   json_attrs = JSON list of the user attrs stored as JSON text
                                   <user attrs>   (scalars as is, anything else as JSON text)
    /demos/000              attrs: character (str), seed (int), dt (float, s),
                                   meta (JSON text of a dict)
        leader/theta        float64 (T, 7)  joint angles [rad]
        leader/omega        float64 (T, 7)  joint velocities [rad/s]
        leader/tau          float64 (T, 7)  reaction-force-observer torque [N·m]
        leader/tau_ref      float64 (T, 7)  reference torque commanded [N·m]
        follower/...        the same four datasets for the follower arm
        board_force         float64 (T, 3)  true wall force on the pen tip, world frame [N]
        pen_tip             float64 (T, 3)  follower pen-tip position, world frame [m]
        pen_xy              float64 (T, 2)  follower pen tip in board coordinates [m]
        ink                 bool    (T,)    the pen left ink at this sample
    /demos/001              ...

Groups are numbered from 000 in the order given to :func:`save_demonstrations` (at least
three digits: 000 ... 999, 1000, ...; read back in numeric order); datasets are
gzip-compressed (level 4). Sample ``i`` is at time ``i * dt``.
"""

from __future__ import annotations

import json
import math
import os
import uuid
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._checks import check_array, check_items, check_path, short_repr
from ._io import atomic_path, check_writable, write_bytes_atomic
from ._version import __version__
from .errors import InvalidInput
from .state import N_JOINTS

__all__ = [
    "FORMAT",
    "N_JOINTS",
    "SCHEMA_VERSION",
    "ArmRecord",
    "Demonstration",
    "load_attrs",
    "load_demonstrations",
    "save_demonstrations",
]

FORMAT = "efb_pin.demonstrations"
SCHEMA_VERSION = 1
_ARM_FIELDS = ("theta", "omega", "tau", "tau_ref")
_RESERVED_ATTRS = ("format", "schema_version", "efb_pin_version", "json_attrs")


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"object of type {type(obj).__name__} is not JSON serialisable")


def _to_json(value: Any, what: str) -> str:
    try:
        return json.dumps(value, default=_json_default, allow_nan=False, sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(
            f"{what} must be JSON-serialisable (finite numbers, str, list, dict): {exc}"
        ) from exc


@dataclass(frozen=True, eq=False)
class ArmRecord:
    """One arm's signals, one row every ``dt`` (2 ms), columns J1..J7.

    Attributes:
        theta: joint angles [rad], (T, 7); the encoder-quantised measurement.
        omega: joint velocities [rad/s], (T, 7); pseudo-derivative of ``theta``.
        tau: reaction-force-observer torque estimate [N·m], (T, 7).
        tau_ref: reference torque commanded to the joint [N·m], (T, 7).

    The arrays are copied to read-only float64 arrays; all must be finite and share T.
    """

    theta: np.ndarray
    omega: np.ndarray
    tau: np.ndarray
    tau_ref: np.ndarray

    def __post_init__(self) -> None:
        theta = check_array(self.theta, "theta", ("T", N_JOINTS), readonly=True)
        object.__setattr__(self, "theta", theta)
        for name in _ARM_FIELDS[1:]:
            object.__setattr__(
                self, name, check_array(getattr(self, name), name, (theta.shape[0], N_JOINTS), readonly=True)
            )

    def __len__(self) -> int:
        return int(self.theta.shape[0])


@dataclass(frozen=True, eq=False)
class Demonstration:
    """One bilateral-control demonstration (leader driven by the operator, follower writing).

    Attributes:
        character: the character written, e.g. ``"A"``.
        seed: seed of the run that produced it (operator variation, noise).
        dt: sampling period [s], 0.002 in the paper.
        leader: the leader arm's :class:`ArmRecord`, T rows.
        follower: the follower arm's :class:`ArmRecord`, T rows.
        board_force: true wall force on the pen tip, world frame [N], (T, 3).
        pen_tip: follower pen-tip position, world frame [m], (T, 3).
        pen_xy: follower pen tip in board coordinates [m], (T, 2).
        ink: bool (T,), True where the pen left ink.
        meta: JSON-serialisable dict (gains, model info, software versions, operator
            variation, ...). It is stored as its JSON round trip, so tuples become lists.

    ``len(demo)`` is T; :attr:`time` is ``arange(T) * dt`` [s]. Arrays are read-only.
    """

    character: str
    seed: int
    dt: float
    leader: ArmRecord
    follower: ArmRecord
    board_force: np.ndarray
    pen_tip: np.ndarray
    pen_xy: np.ndarray
    ink: np.ndarray
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.character, str) or not self.character:
            raise InvalidInput(f"character must be a non-empty str, got {self.character!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
            raise InvalidInput(f"seed must be an int, got {self.seed!r}")
        if not -(2**63) <= self.seed < 2**64:  # stored as a 64-bit HDF5 integer
            raise InvalidInput(
                f"seed={short_repr(self.seed)} does not fit a 64-bit HDF5 integer (-2**63 to "
                "2**64 - 1)"
            )
        object.__setattr__(self, "seed", int(self.seed))
        try:
            dt = float(self.dt)
        except (TypeError, ValueError):
            raise InvalidInput(
                f"dt must be a positive number of seconds, got {self.dt!r}"
            ) from None
        if not math.isfinite(dt) or dt <= 0:
            raise InvalidInput(f"dt must be a positive number of seconds, got {self.dt!r}")
        object.__setattr__(self, "dt", dt)
        for arm in ("leader", "follower"):
            if not isinstance(getattr(self, arm), ArmRecord):
                raise InvalidInput(
                    f"{arm} must be an ArmRecord, got {type(getattr(self, arm)).__name__}"
                )
        n = len(self.follower)
        if n < 1:
            raise InvalidInput("a demonstration needs at least one sample (T >= 1), got T=0")
        if len(self.leader) != n:
            raise InvalidInput(f"leader has T={len(self.leader)} samples but follower has T={n}")
        object.__setattr__(
            self, "board_force", check_array(self.board_force, "board_force", (n, 3), readonly=True)
        )
        object.__setattr__(self, "pen_tip", check_array(self.pen_tip, "pen_tip", (n, 3), readonly=True))
        object.__setattr__(self, "pen_xy", check_array(self.pen_xy, "pen_xy", (n, 2), readonly=True))
        ink = np.asarray(self.ink)
        if ink.dtype != bool:
            raise InvalidInput(f"ink must be a bool array of shape ({n},), got dtype {ink.dtype}")
        object.__setattr__(self, "ink", check_array(ink, "ink", (n,), dtype=bool, readonly=True))
        if not isinstance(self.meta, dict):
            raise InvalidInput(f"meta must be a dict, got {type(self.meta).__name__}")
        object.__setattr__(self, "meta", json.loads(_to_json(self.meta, "meta")))

    def __len__(self) -> int:
        return len(self.follower)

    @property
    def time(self) -> np.ndarray:
        """Sample times [s], (T,): ``arange(T) * dt``."""
        return np.arange(len(self)) * self.dt

    def arrays(self) -> dict[str, np.ndarray]:
        """Every array by its dataset name in the file (``leader/theta``, ..., ``ink``), in
        the schema's order."""
        return {key: _get(self, key) for key in _DATASETS}


_DATASETS = tuple(f"{arm}/{name}" for arm in ("leader", "follower") for name in _ARM_FIELDS) + (
    "board_force",
    "pen_tip",
    "pen_xy",
    "ink",
)


def _get(demo: Demonstration, key: str) -> np.ndarray:
    obj: Any = demo
    for part in key.split("/"):
        obj = getattr(obj, part)
    return obj


def save_demonstrations(
    path: str | os.PathLike,
    demos: Sequence[Demonstration],
    overwrite: bool = False,
    attrs: dict | None = None,
) -> Path:
    """Write ``demos`` to a new HDF5 file at ``path`` (schema in the module docstring).

    The file is written to a temporary file beside ``path`` and renamed onto it only
    when complete, so a failure leaves any existing file untouched. ``attrs`` are extra
    file-level attributes: str/int/float/bool values are stored as they are, anything
    else as JSON text (listed in the ``json_attrs`` attribute; :func:`load_attrs`
    decodes them). Raises :class:`~efb_pin.errors.FileExistsRefused` if ``path``
    exists and ``overwrite`` is False. Returns ``path``.
    """
    import h5py

    check_path(path, "path")  # its type; the text itself goes on (a trailing / is refused)
    if isinstance(demos, Demonstration):
        demos = [demos]
    demos = check_items(demos, "demos", Demonstration)
    if not demos:
        raise InvalidInput("demos is empty; save_demonstrations needs at least one Demonstration")
    for i, d in enumerate(demos):
        if not isinstance(d, Demonstration):
            raise InvalidInput(f"demos[{i}] is a {type(d).__name__}, expected a Demonstration")
    if attrs is not None and not isinstance(attrs, dict):
        raise InvalidInput(f"attrs must be a dict or None, got {short_repr(attrs)} "
                           f"({type(attrs).__name__})")
    attrs = dict(attrs or {})
    clash = sorted(set(attrs) & set(_RESERVED_ATTRS))
    if clash:
        raise InvalidInput(
            f"attrs may not set the reserved keys {clash}; reserved: {list(_RESERVED_ATTRS)}"
        )
    plain: dict[str, Any] = {}
    encoded: dict[str, str] = {}
    for key, value in attrs.items():
        if not isinstance(key, str) or not key or "/" in key:
            raise InvalidInput(f"attrs key {key!r} must be a non-empty str without '/'")
        if isinstance(value, (str, bool, int, float, np.generic)):
            plain[key] = value.item() if isinstance(value, np.generic) else value
        else:
            encoded[key] = _to_json(value, f"attrs[{key!r}]")

    check_writable(path, overwrite, probe=False)  # before building anything
    # Built in memory (HDF5's core driver, no backing file) and written by Python: on a full
    # disk HDF5's own writes printed 22 tracebacks and crashed the process (signal 11, issue
    # 23), while Python's write raises OSError (ENOSPC, EIO) and atomic_path removes the
    # temporary file. The image is byte for byte the file HDF5 writes to disk; it is held in
    # memory once (about 1 MB per demonstration of a character).
    with h5py.File(f"efb_pin-{uuid.uuid4().hex}.h5", "w", driver="core",
                   backing_store=False) as f:
        f.attrs["format"] = FORMAT
        f.attrs["schema_version"] = SCHEMA_VERSION
        f.attrs["efb_pin_version"] = __version__
        f.attrs["json_attrs"] = json.dumps(sorted(encoded))
        for key, value in plain.items():
            f.attrs[key] = value
        for key, value in encoded.items():
            f.attrs[key] = value
        root = f.create_group("demos")
        for i, demo in enumerate(demos):
            g = root.create_group(f"{i:03d}")
            g.attrs["character"] = demo.character
            g.attrs["seed"] = int(demo.seed)
            g.attrs["dt"] = float(demo.dt)
            g.attrs["meta"] = _to_json(demo.meta, f"demos[{i}].meta")
            for key, arr in demo.arrays().items():
                g.create_dataset(key, data=arr, compression="gzip", compression_opts=4)
        f.flush()
        image = f.id.get_file_image()
    return write_bytes_atomic(path, image, overwrite)


def _open(path: str | os.PathLike):
    """Open ``path`` for reading as an efb_pin demonstrations file; return the h5py File."""
    import h5py

    p = Path(path)
    try:
        exists = p.exists()
    except (OSError, ValueError) as exc:  # e.g. an embedded NUL, a name too long
        raise InvalidInput(f"demonstrations path {short_repr(str(p))} is not usable: {exc}") from None
    if not exists:
        raise InvalidInput(f"demonstrations file {p} does not exist")
    if not p.is_file():
        raise InvalidInput(f"demonstrations path {p} is not a file")
    try:
        is_hdf5 = h5py.is_hdf5(p)
    except OSError:
        is_hdf5 = False
    if not is_hdf5:
        raise InvalidInput(f"{p} is not an HDF5 file (expected an efb_pin demonstrations file)")
    try:
        f = h5py.File(p, "r")
    except OSError as exc:
        raise InvalidInput(f"{p} is a corrupted or unreadable HDF5 file: {exc}") from exc
    try:
        fmt = _plain(f.attrs.get("format"))
        if not isinstance(fmt, str) or fmt != FORMAT:
            raise InvalidInput(f"{p} has format={short_repr(fmt)}; expected format={FORMAT!r}")
        ver = _plain(f.attrs.get("schema_version"))
        if not isinstance(ver, int) or isinstance(ver, bool) or ver != SCHEMA_VERSION:
            raise InvalidInput(
                f"{p} has schema_version={short_repr(ver)}; this efb_pin reads "
                f"schema_version={SCHEMA_VERSION}"
            )
    except InvalidInput:
        f.close()
        raise
    except Exception as exc:  # h5py raises assorted types for damaged attributes
        f.close()
        raise InvalidInput(
            f"{p} has unreadable file attributes: {type(exc).__name__}: {exc}"
        ) from exc
    return f


def _group_order(names: list[str], where: str) -> list[str]:
    """The demonstration groups in stored (numeric) order: "999" before "1000"."""
    bad = [n for n in names if not (n.isascii() and n.isdigit())]
    if bad:
        raise InvalidInput(
            f"{where} holds groups {bad[:5]} that are not demonstration numbers (000, 001, ...)"
        )
    return sorted(names, key=int)


def _plain(value: Any) -> Any:
    """An HDF5 attribute value as a plain Python value (bytes decoded, numpy scalars unwrapped)."""
    if isinstance(value, bytes):
        return value.decode(errors="replace")
    if isinstance(value, np.generic):
        return value.item()
    return value


def _text(value: Any) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


def load_demonstrations(path: str | os.PathLike) -> list[Demonstration]:
    """Read every demonstration of the file at ``path``, in stored order.

    Raises :class:`~efb_pin.errors.InvalidInput`, naming the path and what was found,
    for a missing file, a file that is not HDF5, a corrupted file, a wrong ``format``
    or ``schema_version``, or content that fails :class:`Demonstration`'s checks.
    """
    p = check_path(path, "path")
    f = _open(p)
    out: list[Demonstration] = []
    try:
        try:
            root = f["demos"] if "demos" in f else None
            names = list(root.keys()) if root is not None else None
        except Exception as exc:  # noqa: BLE001 - e.g. /demos is a dataset, or damaged
            raise InvalidInput(f"{p}:/demos is not a readable group: {type(exc).__name__}: {exc}") from exc
        if names is None:
            raise InvalidInput(f"{p} has no /demos group")
        for name in _group_order(names, f"{p}:/demos"):
            where = f"{p}:/demos/{name}"
            try:
                g = f["demos"][name]
                arrays = {key: g[key][()] for key in _DATASETS}
                arms = {
                    arm: ArmRecord(**{n: arrays[f"{arm}/{n}"] for n in _ARM_FIELDS})
                    for arm in ("leader", "follower")
                }
                out.append(
                    Demonstration(
                        character=_text(g.attrs["character"]),
                        seed=int(g.attrs["seed"]),
                        dt=float(g.attrs["dt"]),
                        leader=arms["leader"],
                        follower=arms["follower"],
                        board_force=arrays["board_force"],
                        pen_tip=arrays["pen_tip"],
                        pen_xy=arrays["pen_xy"],
                        ink=arrays["ink"],
                        meta=json.loads(_text(g.attrs["meta"])),
                    )
                )
            except InvalidInput as exc:
                raise InvalidInput(f"{where}: {exc}") from exc
            except Exception as exc:  # noqa: BLE001 - h5py/numpy raise assorted types
                raise InvalidInput(
                    f"{where} is corrupted or incomplete: {type(exc).__name__}: {exc}"
                ) from exc
    finally:
        f.close()
    return out


def load_attrs(path: str | os.PathLike) -> dict:
    """The file-level attributes of a demonstrations file, JSON-encoded ones decoded.

    Includes ``format``, ``schema_version`` and ``efb_pin_version``; same errors as
    :func:`load_demonstrations`.
    """
    p = check_path(path, "path")
    f = _open(p)
    try:
        raw = {k: f.attrs[k] for k in f.attrs}
        json_keys = set(json.loads(_text(raw.pop("json_attrs", "[]"))))
        out: dict[str, Any] = {}
        for k, v in raw.items():
            out[k] = json.loads(_text(v)) if k in json_keys else _plain(v)
    except Exception as exc:  # noqa: BLE001 - damaged attributes, bad JSON text
        raise InvalidInput(f"{p} has unreadable file attributes: {type(exc).__name__}: {exc}") from exc
    finally:
        f.close()
    return out
