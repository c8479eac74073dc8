"""The simulator: one arm advanced at the control period by Pinocchio's ABA.

Each control period ``dt`` (2 ms, 500 Hz) holds the commanded joint torque (zero-order hold,
saturated at the servos' limits) and integrates ``substeps`` semi-implicit Euler steps. In
each substep the pen-tip contact force of the :class:`~efb_pin.dynamics.whiteboard.Whiteboard`
is mapped to joint torques through the pen-tip Jacobian, joint friction is subtracted, and
ABA gives the acceleration. Joint angles are measured through encoders of finite resolution.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from .._checks import check_array
from ..errors import InvalidInput, SimulationDiverged
from .model import RobotModel
from .whiteboard import Whiteboard

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class Plant:
    """One simulated arm, optionally with a pen touching a whiteboard.

    Args:
        robot: The model (armature, friction, limits, encoders).
        board: The whiteboard the pen tip can touch, or None for free space.
        dt: Control period [s] (the step of :meth:`step`).
        substeps: Integration substeps per control period (default 2, h = 1 ms). Stability
            of the explicit parts needs, with the tip's effective masses at the writing pose
            (0.64 kg along the board normal, 0.19–0.22 kg along it): the wall ω·h =
            √(3000/0.64)·1e-3 ≈ 0.07 ≪ 2; the wall damper c·h/m = 0.05; the sticking pen
            (smooth Coulomb slope μ f_n/ε) h μ f_n/(ε m) < 2, i.e. f_n < 7.6 N at
            ε = 5 mm/s; and the joints' smooth Coulomb slope h F_c/(v_s J) ≤ 0.8 for
            J ≥ 0.0063 kg·m². Against 8 substeps a press-and-slide run differs by < 50 µm
            (tests/test_dynamics.py).
        q0: Initial joint angles [rad], (nq,) (default: the robot's reference pose).
        v0: Initial joint velocities [rad/s], (nv,) (default zero).
        seed: Seeds the encoders' zero offsets and any sensor noise.
        friction: Apply joint friction (viscous + Coulomb).
        quantize: Quantise measured angles like the encoders.
        angle_noise: Std of white noise added to measured angles [rad] (default 0).
        max_speed: Joint speed treated as divergence [rad/s].
        max_penetration: Pen depth in the board treated as divergence [m].
    """

    def __init__(
        self,
        robot: RobotModel,
        board: Whiteboard | None = None,
        dt: float = 0.002,
        substeps: int = 2,
        q0: np.ndarray | None = None,
        v0: np.ndarray | None = None,
        seed: int = 0,
        friction: bool = True,
        quantize: bool = True,
        angle_noise: float = 0.0,
        max_speed: float = 50.0,
        max_penetration: float = 0.02,
    ):
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise InvalidInput(f"dt must be a positive number of seconds, got {dt!r}")
        if not (isinstance(substeps, int) and substeps >= 1):
            raise InvalidInput(f"substeps must be an integer >= 1, got {substeps!r}")
        if not (math.isfinite(angle_noise) and angle_noise >= 0):
            raise InvalidInput(f"angle_noise must be >= 0 rad, got {angle_noise!r}")
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.board = board
        self.dt = float(dt)
        self.substeps = substeps
        self.h = self.dt / substeps
        self.friction = bool(friction)
        self.quantize = bool(quantize) and robot.encoder_counts > 0
        self.angle_noise = float(angle_noise)
        self.max_speed = float(max_speed)
        self.max_penetration = float(max_penetration)
        self.rng = np.random.default_rng(seed)
        res = robot.encoder_resolution
        # An encoder's zero is not aligned with the joint's zero: a fixed sub-count offset.
        self.encoder_offset = self.rng.uniform(0.0, res, robot.nv) if self.quantize else np.zeros(robot.nv)
        self._lim = np.array(robot.torque_limit)
        self._visc = np.array(robot.viscous)
        self._coul = np.array(robot.coulomb)
        self._inv_vs = 1.0 / robot.coulomb_smoothing
        self.reset(q0, v0)

    # ------------------------------------------------------------------ state
    def reset(self, q0: np.ndarray | None = None, v0: np.ndarray | None = None) -> None:
        """Put the arm at q0 [rad] with v0 [rad/s] and clear time, forces and the ink trace."""
        nq, nv = self.robot.nq, self.robot.nv
        q = self.robot.reference_pose.copy() if q0 is None else check_array(q0, "q0", (nq,), copy=True)
        v = np.zeros(nv) if v0 is None else check_array(v0, "v0", (nv,), copy=True)
        self._q, self._v = q, v
        self._pen = None
        self.k = 0
        self.tau_applied = np.zeros(nv)
        self.contact_force = np.zeros(3)
        self.normal_force = 0.0
        self.tau_contact = np.zeros(nv)
        self.inking = False
        self._update_pen()
        #: Pen-tip positions after every step since reset, world frame [m], each (3,).
        self.trace_tip: list[np.ndarray] = []
        #: Whether the pen inked in each of those steps.
        self.trace_ink: list[bool] = []

    @property
    def t(self) -> float:
        """Simulated time [s]."""
        return self.k * self.dt

    @property
    def q(self) -> np.ndarray:
        """True joint angles [rad], (nq,): a read-only view, and a snapshot, since every step
        replaces the state's arrays rather than writing into them."""
        out = self._q.view()
        out.setflags(write=False)
        return out

    @property
    def v(self) -> np.ndarray:
        """True joint velocities [rad/s], (nv,): a read-only snapshot, like :attr:`q`."""
        out = self._v.view()
        out.setflags(write=False)
        return out

    def measure(self) -> np.ndarray:
        """Joint angles as the encoders read them [rad], (nq,)."""
        q = self._q
        if self.quantize:
            res = self.robot.encoder_resolution
            q = np.floor((q - self.encoder_offset) / res + 0.5) * res + self.encoder_offset
        if self.angle_noise > 0:
            q = q + self.rng.normal(0.0, self.angle_noise, q.shape)
        return q

    def _update_pen(self) -> None:
        pin.framesForwardKinematics(self.model, self.data, self._q)
        self._pen = np.array(self.data.oMf[self.robot.pen_frame_id].translation)

    @property
    def pen_position(self) -> np.ndarray:
        """Pen-tip position in the world [m], (3,)."""
        if self._pen is None:
            self._update_pen()
        return self._pen

    @pen_position.setter
    def pen_position(self, value) -> None:
        self._pen = value

    def energy(self) -> float:
        """Kinetic (armature included) plus potential energy [J]."""
        M = pin.crba(self.model, self.data, self._q)
        M = np.triu(M) + np.triu(M, 1).T
        return 0.5 * float(self._v @ M @ self._v) + float(
            pin.computePotentialEnergy(self.model, self.data, self._q)
        )

    # ------------------------------------------------------------------ stepping
    def step(self, tau: np.ndarray, tau_ext: np.ndarray | None = None) -> None:
        """Advance one control period under joint torque command ``tau`` [N·m], (nv,).

        ``tau_ext`` [N·m], (nv,), is an external joint torque (e.g. an operator's hand),
        added after the servos' saturation.

        The command is saturated at the torque limits (``tau_applied`` keeps what was
        applied). ``contact_force`` and ``normal_force`` hold the board's force on the pen
        tip averaged over the period, world frame [N]; ``tau_contact`` the joint torques it
        produced [N·m]. Raises :class:`SimulationDiverged` on a non-finite or runaway state.
        """
        tau = np.asarray(tau, dtype=float)
        nv = self.robot.nv
        if tau.shape != (nv,):
            raise InvalidInput(f"torque command must have shape ({nv},), got {tau.shape}")
        lim = self._lim
        tau = np.minimum(np.maximum(tau, -lim), lim)  # NaN passes through to the check below
        if not math.isfinite(float(tau.sum())):
            raise SimulationDiverged("non-finite torque command", self.k, {"tau": tau.round(4).tolist()})
        self.tau_applied = tau
        if tau_ext is not None:
            tau_ext = np.asarray(tau_ext, dtype=float)
            if tau_ext.shape != (nv,):
                raise InvalidInput(f"external torque must have shape ({nv},), got {tau_ext.shape}")
            if not math.isfinite(float(tau_ext.sum())):
                raise SimulationDiverged(
                    "non-finite external torque", self.k, {"tau_ext": tau_ext.round(4).tolist()}
                )
            tau = tau + tau_ext
        model, data, h = self.model, self.data, self.h
        board, fid = self.board, self.robot.pen_frame_id
        q, v = self._q, self._v
        visc, coul, inv_vs = self._visc, self._coul, self._inv_vs
        friction = self.friction
        fb_sum = [0.0, 0.0, 0.0]  # board force summed over substeps, board axes (x, y, n)
        in_contact = False
        if board is not None:
            # The pen-tip Jacobian is evaluated once per control period and the tip advanced
            # with it inside the period: p = p0 + J0 (q - q0). Over 2 ms the joints move by
            # ~1e-3 rad, so the error is ~|dq|^2 * 0.5 m < 1 um; a Jacobian per substep would
            # double a substep's cost. B maps joint motion to tip motion along the board's
            # (x, y, normal) axes, so the board's contact law works on a few floats.
            q0 = q
            J = pin.computeFrameJacobian(model, data, q, fid, _LWA)[:3]
            p0 = np.array(data.oMf[fid].translation)
            B = board.frame @ J
            Bn = B[2]
            bx, by, bn = (board.frame @ (p0 - board.origin)).tolist()
            depth0 = -bn
            # Contact is possible in this period only over the board's area.
            covered = abs(bx) <= board.half_extent[0] and abs(by) <= board.half_extent[1]
            law = board.contact_law
        for _ in range(self.substeps):
            if friction:
                # RobotModel.friction_torque's law, with 1/v_s multiplied rather than v_s
                # divided: the stored demonstrations pin this rounding (see that method).
                u = tau - (visc * v + coul * np.tanh(v * inv_vs))
            else:
                u = tau
            if board is not None and covered:
                depth = depth0 - float(Bn @ (q - q0))
                if depth > 0.0:
                    fx, fy, fn = law(depth, *(B @ v).tolist())
                    if fn > 0.0:
                        u = u + np.array((fx, fy, fn)) @ B
                        fb_sum[0] += fx
                        fb_sum[1] += fy
                        fb_sum[2] += fn
                        in_contact = True
            a = pin.aba(model, data, q, v, u)
            v = v + h * a
            q = q + h * v
        self._q, self._v = q, v
        if in_contact:
            fb = np.array(fb_sum) / self.substeps
            self.contact_force = fb @ board.frame
            self.normal_force = float(fb[2])
            self.tau_contact = fb @ B  # B is constant over the period: mean of F·B = (mean F)·B
        else:
            self.contact_force = np.zeros(3)
            self.normal_force = 0.0
            self.tau_contact = np.zeros(nv)
        if board is not None:
            self.pen_position = p0 + J @ (q - q0)
            self._check(covered)
        else:
            self.pen_position = None  # computed on demand, see pen_position property
            self._check(False)
        self.k += 1
        if board is not None:
            self.inking = self.normal_force > board.ink_threshold
            self.trace_tip.append(self.pen_position)
            self.trace_ink.append(self.inking)

    def _check(self, covered: bool) -> None:
        speed = float(np.abs(self._v).max())  # NaN propagates into the comparison below
        if not math.isfinite(speed) or not math.isfinite(float(self._q.sum())):
            raise SimulationDiverged("non-finite joint state", self.k, self._state())
        if speed > self.max_speed:
            raise SimulationDiverged(
                f"joint speed {speed:.1f} rad/s exceeds {self.max_speed} rad/s", self.k, self._state()
            )
        if covered:
            depth = float((self.board.origin - self.pen_position) @ self.board.normal)
            if depth > self.max_penetration:
                raise SimulationDiverged(
                    f"pen {depth * 1000:.1f} mm deep in the board (limit {self.max_penetration * 1000:.0f} mm)",
                    self.k,
                    self._state(),
                )

    def _state(self) -> dict:
        return {
            "t": round(self.t, 4),
            "q": np.round(self._q, 4).tolist(),
            "v": np.round(self._v, 3).tolist(),
            "tau": np.round(self.tau_applied, 3).tolist(),
        }

    # ------------------------------------------------------------------ outputs
    def ink_trace(self) -> tuple[np.ndarray, np.ndarray]:
        """The pen-tip path on the board since reset: (xy [m], (T, 2); ink flags, (T,) bool)."""
        if not self.trace_tip or self.board is None:
            return np.zeros((0, 2)), np.zeros(0, dtype=bool)
        return self.board.to_board(np.array(self.trace_tip)), np.array(self.trace_ink, dtype=bool)

    def pen_velocity(self) -> np.ndarray:
        """Pen-tip linear velocity in the world [m/s], (3,)."""
        J = pin.computeFrameJacobian(self.model, self.data, self._q, self.robot.pen_frame_id, _LWA)
        return J[:3] @ self._v

    def gravity(self, q: np.ndarray | None = None) -> np.ndarray:
        """Gravity torque g(q) [N·m], (nv,), at q (default: the current state)."""
        q = self._q if q is None else np.asarray(q, dtype=float)
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, q))
