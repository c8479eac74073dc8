"""The whiteboard: a plane the pen tip presses into, as a spring-damper wall with friction."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import InvalidInput
from ..presets import BoardSettings, check_board


@dataclass(frozen=True)
class Whiteboard(BoardSettings):
    """A flat board seen by the pen tip: a :class:`~efb_pin.presets.BoardSettings` (its
    placement and contact numbers, whose defaults say why they are what they are) with its
    geometry and the contact law.

    The board's surface passes through ``origin`` with outward unit ``normal``; board
    coordinates (x_b, y_b) run along ``axis_x`` and ``normal × axis_x``. Here ``origin``,
    ``normal`` and ``axis_x`` become read-only arrays (3,), the normal normalised and
    ``axis_x`` projected onto the plane and normalised.

    Contact law at penetration δ = (origin − p)·n ≥ 0 and its rate δ̇:
    normal force f_n = max(0, k δ + c δ̇) (the wall never pulls), and tangential friction
    −μ f_n v_t / sqrt(|v_t|² + ε²) (smooth Coulomb).
    """

    axis_y: np.ndarray = field(init=False)
    #: Rows axis_x, axis_y, normal: world vector -> board axes, shape (3, 3).
    frame: np.ndarray = field(init=False)

    def __post_init__(self):
        # every field checked (the BoardSettings checks, messages naming Whiteboard.<field>)
        origin, normal, axis_x = check_board(self)
        n_norm = np.linalg.norm(normal)
        normal = normal / n_norm
        axis_x = axis_x - normal * float(axis_x @ normal)
        if np.linalg.norm(axis_x) < 1e-9:
            raise InvalidInput(f"Whiteboard.axis_x {self.axis_x} is parallel to the normal {normal}")
        axis_x = axis_x / np.linalg.norm(axis_x)
        axis_y = np.cross(normal, axis_x)
        frame = np.stack([axis_x, axis_y, normal])
        object.__setattr__(self, "_eps2", self.friction_smoothing**2)
        #: (k, c, μ, ε²): the numbers :func:`contact_law` takes, as floats.
        object.__setattr__(self, "contact_numbers", (float(self.stiffness), float(self.damping),
                                                     float(self.friction), self._eps2))
        object.__setattr__(self, "_axes", tuple(origin.tolist()) + tuple(frame.T.reshape(-1).tolist()))
        for name, arr in (
            ("origin", origin), ("normal", normal), ("axis_x", axis_x), ("axis_y", axis_y), ("frame", frame)
        ):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @classmethod
    def horizontal(
        cls, height: float | None = None, center_x: float | None = None,
        center_y: float | None = None, **kw,
    ) -> Whiteboard:
        """A horizontal board ``height`` [m] above the base, centred at (center_x, center_y)
        [m]; what is not given is the :class:`~efb_pin.presets.BoardSettings` default's."""
        x, y, z = BoardSettings().origin
        origin = (x if center_x is None else center_x, y if center_y is None else center_y,
                  z if height is None else height)
        return cls(origin=np.array(origin), **kw)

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

    def from_board(self, b) -> np.ndarray:
        """World points [m] of board coordinates ``b`` = (x_b, y_b, height above the
        surface), shape (..., 3) → (..., 3): origin + x_b·axis_x + y_b·axis_y + h·normal,
        summed in that order element by element, so that one point (given as a tuple of three
        floats, the plant's fast path) and a stack of points give the same bits."""
        if type(b) is tuple:
            x, y, h = b
            o0, o1, o2, a00, a01, a02, a10, a11, a12, a20, a21, a22 = self._axes
            return np.array((o0 + x * a00 + y * a01 + h * a02, o1 + x * a10 + y * a11 + h * a12,
                             o2 + x * a20 + y * a21 + h * a22))
        b = np.asarray(b, dtype=float)
        return (self.origin + b[..., 0:1] * self.axis_x + b[..., 1:2] * self.axis_y
                + b[..., 2:3] * self.normal)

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
        """The contact law in board axes on floats (the plant calls it every substep in
        contact); :func:`contact_law` is its one home, :meth:`contact_law_arrays` its form
        on arrays.

        Args:
            depth: Penetration δ of the tip below the surface [m] (> 0 in contact).
            wx, wy, wn: Tip velocity along the board's x, y axes and its normal [m/s].
        Returns:
            (f_x, f_y, f_n): the board's force on the tip along those axes [N]; all zero when
            the tip is above the surface or the wall would pull (f_n = k δ − c ẇ_n ≤ 0).
        """
        if depth <= 0.0:
            return 0.0, 0.0, 0.0
        f = contact_law(self.stiffness, self.damping, self.friction, self._eps2, depth, wx, wy, wn)
        return f if f[2] > 0.0 else (0.0, 0.0, 0.0)

    def contact_law_arrays(self, depth: np.ndarray, wx: np.ndarray, wy: np.ndarray,
                           wn: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`contact_law` on arrays of any one shape (e.g. (B,) for B arms): the same
        law, element by element (zero where out of contact)."""
        return contact_law(self.stiffness, self.damping, self.friction, self._eps2, depth, wx,
                           wy, wn, np.maximum, np.sqrt)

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
        """JSON-safe description (:meth:`to_dict`; the name the recordings' meta uses)."""
        return self.to_dict()


def contact_law(stiffness, damping, friction, eps2, depth, wx, wy, wn, maximum=max,
                sqrt=math.sqrt):
    """The board's contact law, its one home: the force on the pen tip in board axes [N].

    f_n = max(0, k δ − c ẇ_n) where δ > 0 (zero elsewhere), and the smooth Coulomb friction
    (f_x, f_y) = −μ f_n (ẇ_x, ẇ_y) / sqrt(ẇ_x² + ẇ_y² + ε²). On floats (``maximum=max``,
    ``sqrt=math.sqrt``) or, element by element, on arrays (``np.maximum``, ``np.sqrt``): the
    same operations in the same order, so both give the same bits.

    Args:
        stiffness k [N/m], damping c [N·s/m], friction μ, eps2 ε² [m²/s²]: the board's.
        depth: δ [m]; wx, wy, wn: the tip's velocity along the board's axes [m/s].
    Returns:
        (f_x, f_y, f_n).
    """
    fn = maximum(stiffness * depth - damping * wn, 0.0) * (depth > 0.0)
    g = friction * fn / sqrt(wx * wx + wy * wy + eps2)
    return -g * wx, -g * wy, fn
