"""The whiteboard: a plane the pen tip presses into, as a spring-damper wall with friction."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import InvalidInput


@dataclass(frozen=True)
class Whiteboard:
    """A flat board seen by the pen tip.

    The board's surface passes through ``origin`` with outward unit ``normal``; board
    coordinates (x_b, y_b) run along ``axis_x`` and ``normal × axis_x``.

    Contact law at penetration δ = (origin − p)·n ≥ 0 and its rate δ̇:
    normal force f_n = max(0, k δ + c δ̇) (the wall never pulls), and tangential friction
    −μ f_n v_t / sqrt(|v_t|² + ε²) (smooth Coulomb).

    Default numbers (see README): a horizontal board 0.08 m above the base, centred 0.30 m in
    front of it, 0.40 m wide (world y) and 0.30 m deep (world x). Its x axis points to the
    robot's right (world −y) and its y axis away from the robot (world +x), so a character
    written with "up" = board +y reads upright for someone standing behind the robot.
    Horizontal rather than vertical: the pen then hangs straight down from the wrist with
    J3, J5 and J7 near zero, gravity loads J2/J4/J6 only, and the pressing force is along
    gravity, which keeps the writing pose far from joint limits and singularities. k = 3000 N/m: a felt marker's tip compresses about 0.3–1 mm under the 1–3 N
    of writing, which is 2e3–1e4 N/m; we take the softer end so that the pen's own
    compliance is in the law. c = 30 N·s/m gives a damping ratio of about 0.3–0.5 for the
    0.5–1 kg the arm's inertia presents at the tip, so the pen does not bounce, yet the
    damper force at 5 cm/s of normal speed (1.5 N) stays of the order of the writing force.
    μ = 0.25 is felt on melamine. The smooth Coulomb law is linear below ε = 5 mm/s (a
    fifth of the writing speed): a smaller ε makes the sticking pen a stiff damper
    (slope μ f_n/ε) that the plant's explicit substeps cannot hold still above a few N.
    Ink is left where f_n exceeds ``ink_threshold``.

    Attributes:
        origin: A point of the surface, world frame [m], shape (3,).
        normal: Outward surface normal, world frame, shape (3,) (normalised here).
        axis_x: Board x axis, world frame, shape (3,) (projected onto the plane, normalised).
        stiffness: k [N/m].  damping: c [N·s/m].  friction: μ [-].
        friction_smoothing: ε [m/s].  ink_threshold: [N].
        half_extent: Half-sizes of the board along its x and y [m]; outside it there is no
            contact (the pen can pass below the board's plane beside the board).
    """

    origin: np.ndarray = field(default_factory=lambda: np.array([0.30, 0.0, 0.08]))
    normal: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    axis_x: np.ndarray = field(default_factory=lambda: np.array([0.0, -1.0, 0.0]))
    stiffness: float = 3000.0
    damping: float = 30.0
    friction: float = 0.25
    friction_smoothing: float = 5e-3
    ink_threshold: float = 0.05
    half_extent: tuple[float, float] = (0.20, 0.15)

    @classmethod
    def from_summary(cls, summary: dict) -> "Whiteboard":
        """Rebuild a board from :meth:`summary` (as stored with recordings)."""
        kw = {k: v for k, v in summary.items() if k in cls.__dataclass_fields__}
        for k in ("origin", "normal", "axis_x"):
            if k in kw:
                kw[k] = np.asarray(kw[k], dtype=float)
        if "half_extent" in kw:
            kw["half_extent"] = tuple(kw["half_extent"])
        return cls(**kw)
    axis_y: np.ndarray = field(init=False)
    #: Rows axis_x, axis_y, normal: world vector -> board axes, shape (3, 3).
    frame: np.ndarray = field(init=False)

    def __post_init__(self):
        origin = np.asarray(self.origin, dtype=float)
        normal = np.asarray(self.normal, dtype=float)
        axis_x = np.asarray(self.axis_x, dtype=float)
        for name, arr in (("origin", origin), ("normal", normal), ("axis_x", axis_x)):
            if arr.shape != (3,) or not np.all(np.isfinite(arr)):
                raise InvalidInput(f"Whiteboard.{name} must be a finite 3-vector, got {arr!r}")
        n_norm = np.linalg.norm(normal)
        if n_norm < 1e-9:
            raise InvalidInput(f"Whiteboard.normal must be non-zero, got {normal}")
        normal = normal / n_norm
        axis_x = axis_x - normal * float(axis_x @ normal)
        if np.linalg.norm(axis_x) < 1e-9:
            raise InvalidInput(f"Whiteboard.axis_x {self.axis_x} is parallel to the normal {normal}")
        axis_x = axis_x / np.linalg.norm(axis_x)
        axis_y = np.cross(normal, axis_x)
        for name, value, lo in (
            ("stiffness", self.stiffness, 0.0),
            ("damping", self.damping, 0.0),
            ("friction", self.friction, 0.0),
            ("friction_smoothing", self.friction_smoothing, 0.0),
            ("ink_threshold", self.ink_threshold, 0.0),
        ):
            if not (math.isfinite(value) and value >= lo):
                raise InvalidInput(f"Whiteboard.{name} must be finite and >= {lo}, got {value}")
        if self.stiffness <= 0 or self.friction_smoothing <= 0:
            raise InvalidInput("Whiteboard.stiffness and friction_smoothing must be > 0")
        frame = np.stack([axis_x, axis_y, normal])
        for name, arr in (
            ("origin", origin), ("normal", normal), ("axis_x", axis_x), ("axis_y", axis_y), ("frame", frame)
        ):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @classmethod
    def horizontal(cls, height: float = 0.08, center_x: float = 0.30, center_y: float = 0.0, **kw):
        """A horizontal board ``height`` [m] above the base, centred at (center_x, center_y)."""
        return cls(origin=np.array([center_x, center_y, height]), **kw)

    def penetration(self, p: np.ndarray) -> float:
        """Depth of point p [m] below the surface (positive inside the board) [m]."""
        return float((self.origin - p) @ self.normal)

    def covers(self, p: np.ndarray) -> bool:
        """True if world point p [m], (3,), lies over the board's area (within half_extent)."""
        d = p - self.origin
        return abs(float(d @ self.axis_x)) <= self.half_extent[0] and abs(
            float(d @ self.axis_y)
        ) <= self.half_extent[1]

    def to_board(self, p: np.ndarray) -> np.ndarray:
        """Board coordinates [m] of world points p, shape (..., 3) → (..., 2)."""
        d = np.asarray(p, dtype=float) - self.origin
        return np.stack([d @ self.axis_x, d @ self.axis_y], axis=-1)

    def to_world(self, xy: np.ndarray, height: float = 0.0) -> np.ndarray:
        """World points [m] of board coordinates xy (..., 2), ``height`` above the surface."""
        xy = np.asarray(xy, dtype=float)
        return (
            self.origin
            + xy[..., :1] * self.axis_x
            + xy[..., 1:2] * self.axis_y
            + height * self.normal
        )

    def contact_law(self, depth: float, wx: float, wy: float, wn: float) -> tuple[float, float, float]:
        """The contact law in board axes, the one home of it (the plant calls it every substep).

        Args:
            depth: Penetration δ of the tip below the surface [m] (> 0 in contact).
            wx, wy, wn: Tip velocity along the board's x, y axes and its normal [m/s].
        Returns:
            (f_x, f_y, f_n): the board's force on the tip along those axes [N]; all zero when
            the tip is above the surface or the wall would pull (f_n = k δ − c ẇ_n ≤ 0).
        """
        if depth <= 0.0:
            return 0.0, 0.0, 0.0
        fn = self.stiffness * depth - self.damping * wn
        if fn <= 0.0:
            return 0.0, 0.0, 0.0
        g = self.friction * fn / math.sqrt(wx * wx + wy * wy + self.friction_smoothing**2)
        return -g * wx, -g * wy, fn

    def contact_force(self, p: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, float]:
        """Force of the board on the pen tip (world-frame wrapper of :meth:`contact_law`).

        Args:
            p: Pen-tip position, world [m], (3,).  v: its velocity, world [m/s], (3,).
        Returns:
            (F, f_n): the force on the tip, world [N], (3,), and its normal part [N].
        """
        if not self.covers(p):
            return np.zeros(3), 0.0
        wx, wy, wn = (self.frame @ np.asarray(v, dtype=float)).tolist()
        f = self.contact_law(self.penetration(p), wx, wy, wn)
        return np.array(f) @ self.frame, f[2]

    def summary(self) -> dict:
        """JSON-safe description."""
        return {
            "origin": self.origin.tolist(),
            "normal": self.normal.tolist(),
            "axis_x": self.axis_x.tolist(),
            "stiffness": self.stiffness,
            "damping": self.damping,
            "friction": self.friction,
            "friction_smoothing": self.friction_smoothing,
            "ink_threshold": self.ink_threshold,
            "half_extent": list(self.half_extent),
        }
