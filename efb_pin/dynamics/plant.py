"""The simulator: one arm advanced at the control period by Pinocchio's ABA.

Each control period ``dt`` (2 ms, 500 Hz) holds the commanded joint torque (zero-order hold,
saturated at the servos' limits) and integrates ``substeps`` semi-implicit Euler steps. In
each substep the pen-tip contact force of the :class:`~efb_pin.dynamics.whiteboard.Whiteboard`
is mapped to joint torques through the pen-tip Jacobian, joint friction is subtracted, and
ABA gives the acceleration. Joint angles are measured through encoders of finite resolution.

The laws are not written here: joint friction is :func:`~efb_pin.dynamics.model.joint_friction`,
the board's force :func:`~efb_pin.dynamics.whiteboard.contact_law`, the encoders
:func:`encoder_reading` and the divergence tests :func:`divergence_reason`; the batched
plant (:class:`~efb_pin.dynamics.batch.BatchPlant`, B arms in lockstep) calls the same ones.

Speed. A step costs a few µs of Python around its ABA calls (``benchmarks/bench_plant.py``):
the pen tip is followed in board coordinates as floats (the tip moves by h·B·v each substep,
B the board-axes Jacobian of the period), the contact law runs on floats, matrix products use
``ndarray.dot`` (half the call cost of ``@``), the checks take one dot product when all is
well, and what is only sometimes read (the pen tip in world axes, the board force in world
axes, its joint torques) is computed when read.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from .._checks import check_array, check_int, check_number, check_seed
from ..errors import InvalidInput, SimulationDiverged
from .model import RobotModel, joint_friction
from .whiteboard import Whiteboard, contact_law

__all__ = ["MAX_PLANT_SEED", "Plant", "divergence_reason", "encoder_reading", "pen_tips",
           "state_record", "torque_array"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_F64 = np.dtype(np.float64)

MAX_PLANT_SEED = 2**63 - 1
"""The largest seed a plant takes: seeds are stored as int64 with every recording."""


def torque_array(value, name: str, nv: int) -> np.ndarray:
    """``value`` as a float64 joint torque of shape (nv,) [N·m], else :class:`InvalidInput`
    naming the value: strings, booleans, complex numbers, objects, other shapes and ±inf are
    refused. NaN passes: the plant reports it as a divergence (a controller that produced it
    has diverged), and the check below for it costs one dot product."""
    if isinstance(value, (str, bytes)):
        raise InvalidInput(f"{name} must be real numbers [N·m] of shape ({nv},), got {value!r}")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{name} must be real numbers [N·m] of shape ({nv},): {exc}") from None
    if arr.dtype.kind not in "iuf":
        raise InvalidInput(
            f"{name} must be real numbers [N·m] of shape ({nv},), got {value!r} (dtype {arr.dtype})"
        )
    arr = arr.astype(np.float64)
    if arr.shape != (nv,):
        raise InvalidInput(f"{name} must have shape ({nv},), got {arr.shape}")
    inf = np.isinf(arr)
    if inf.any():
        raise InvalidInput(
            f"{name} {arr.tolist()} is infinite at index {np.flatnonzero(inf).tolist()}; "
            "a torque must be finite"
        )
    return arr


def encoder_reading(q: np.ndarray, offset: np.ndarray, resolution: float) -> np.ndarray:
    """Angles q [rad], (nv,) or (B, nv), as encoders of ``resolution`` [rad] whose zeros sit
    ``offset`` [rad] from the joints' read them: the nearest count, offset included."""
    return np.floor((q - offset) / resolution + 0.5) * resolution + offset


def divergence_reason(speed: float, finite: bool, depth: float | None, max_speed: float,
                      max_penetration: float) -> str | None:
    """Why a state counts as diverged, or None: a non-finite state, a joint faster than
    ``max_speed`` [rad/s] (``speed`` is the fastest joint's), or the pen ``depth`` [m] in the
    board beyond ``max_penetration`` (None: not over the board)."""
    if not finite:
        return "non-finite joint state"
    if speed > max_speed:
        return f"joint speed {speed:.1f} rad/s exceeds {max_speed} rad/s"
    if depth is not None and depth > max_penetration:
        return (f"pen {depth * 1000:.1f} mm deep in the board "
                f"(limit {max_penetration * 1000:.0f} mm)")
    return None


def pen_tips(p0: np.ndarray, J: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """Pen tips p0 + J dq [m], (N, 3), of N control periods (or arms) at once: p0 (N, 3) the
    tips at the periods' starts, J (N, 3, nv) their Jacobians, dq (N, nv) the joint motion.
    A stacked matrix product is one BLAS matrix-vector product per row, so each row has the
    bits of ``p0[i] + J[i].dot(dq[i])``, what :attr:`Plant.pen_position` computes."""
    return p0 + np.matmul(J, dq[..., None])[..., 0]


def state_record(t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> dict:
    """The state a :class:`SimulationDiverged` of a plant carries (rounded for its message)."""
    return {
        "t": round(t, 4),
        "q": np.round(q, 4).tolist(),
        "v": np.round(v, 3).tolist(),
        "tau": np.round(tau, 3).tolist(),
    }


def _reach_bound(robot: RobotModel) -> float:
    """A bound on |∂p/∂q| summed over the joints [m/rad], p the pen tip, any pose: a revolute
    joint moves the tip by at most its distance to it, itself at most the sum of the joint
    placements' offsets down the chain plus the pen frame's. inf for a non-revolute joint."""
    model = robot.model
    fid = robot.pen_frame_id
    frame = model.frames[fid]
    chain = []
    j = frame.parentJoint
    while j > 0:
        chain.append(j)
        j = model.parents[j]
    if any(not model.joints[j].shortname().startswith("JointModelR") for j in chain):
        return math.inf
    offset = float(np.linalg.norm(frame.placement.translation))
    reach, total = 0.0, offset
    for j in chain:  # from the joint nearest the tip towards the base
        reach += total
        total += float(np.linalg.norm(model.jointPlacements[j].translation))
    return reach


class ArmsSettings:
    """The settings of a plant of one arm (:class:`Plant`) or of B arms in lockstep
    (:class:`~efb_pin.dynamics.batch.BatchPlant`), checked and derived in one place."""

    def _configure(self, robot, board, dt, substeps, friction, quantize, angle_noise,
                   max_speed, max_penetration) -> None:
        if not isinstance(robot, RobotModel):
            raise InvalidInput(f"robot must be a RobotModel, got {type(robot).__name__}")
        if board is not None and not isinstance(board, Whiteboard):
            raise InvalidInput(f"board must be a Whiteboard or None, got {type(board).__name__}")
        self.robot, self.board = robot, board
        self.model, self.data = robot.model, robot.model.createData()
        self.dt = check_number(dt, "dt [s]", positive=True)
        self.substeps = check_int(substeps, "substeps", 1)
        self.h = self.dt / self.substeps
        self.friction = bool(friction)
        self.quantize = bool(quantize) and robot.encoder_counts > 0
        self.angle_noise = check_number(angle_noise, "angle_noise [rad]", minimum=0)
        self.max_speed = check_number(max_speed, "max_speed [rad/s]", positive=True)
        self.max_penetration = check_number(max_penetration, "max_penetration [m]", positive=True)
        nv = robot.nv
        self._res = robot.encoder_resolution
        self._lim = np.array(robot.torque_limit)
        self._nlim = -self._lim
        self._visc = np.array(robot.viscous)
        self._coul = np.array(robot.coulomb)
        self._inv_vs = np.full(nv, 1.0 / robot.coulomb_smoothing)
        self._h = np.full(nv, self.h)  # h as an array: array·array costs less than float·array

    def _offsets(self, rng: np.random.Generator) -> np.ndarray:
        """An arm's encoder zero offsets [rad], (nv,): the first draws of its generator (an
        encoder's zero is not aligned with the joint's zero: a fixed sub-count offset)."""
        nv = self.robot.nv
        return rng.uniform(0.0, self._res, nv) if self.quantize else np.zeros(nv)

    def _encoders(self, q: np.ndarray, offset: np.ndarray, noise: np.ndarray | None) -> np.ndarray:
        """What encoders with ``offset`` read of angles ``q``, plus ``noise``: a new array."""
        out = encoder_reading(q, offset, self._res) if self.quantize else q
        if noise is not None:
            out = out + noise
        return out.copy() if out is q else out


def _readonly(a: np.ndarray) -> np.ndarray:
    out = a.view()
    out.flags.writeable = False
    return out


class Plant(ArmsSettings):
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
        seed = check_seed(seed, maximum=MAX_PLANT_SEED)
        self._configure(robot, board, dt, substeps, friction, quantize, angle_noise, max_speed,
                        max_penetration)
        self.rng = np.random.default_rng(seed)
        nv = robot.nv
        offset = self._offsets(self.rng)
        offset.flags.writeable = False
        #: Each encoder's zero offset [rad], (nv,), read-only.
        self.encoder_offset = offset
        self._zero = np.zeros(nv)
        self._shape = (nv,)
        self._consts = (self.model, self.data, self._h, self.friction, self._visc, self._coul,
                        self._inv_vs, self.substeps, self.max_speed**2)
        self._board = board
        if board is not None:
            hx, hy = (float(x) for x in board.half_extent)
            self._board_consts = (robot.pen_frame_id, board.frame, board.origin, hx, hy,
                                  board.contact_numbers, float(board.ink_threshold),
                                  self.h * _reach_bound(robot))
        self.reset(q0, v0)

    # ------------------------------------------------------------------ state
    def reset(self, q0: np.ndarray | None = None, v0: np.ndarray | None = None) -> None:
        """Put the arm at q0 [rad] with v0 [rad/s] and clear time, forces and the ink trace."""
        nq, nv = self.robot.nq, self.robot.nv
        q = self.robot.reference_pose.copy() if q0 is None else check_array(q0, "q0", (nq,), copy=True)
        v = np.zeros(nv) if v0 is None else check_array(v0, "v0", (nv,), copy=True)
        self._q, self._v = q, v
        self.k = 0
        self._tau = np.zeros(nv)
        self._fb: tuple[float, float, float] | None = None  # board force, board axes, or None
        self._B: np.ndarray | None = None  # board-axes pen-tip Jacobian of the last period
        self._world_force = self._tau_contact = None
        self.normal_force = 0.0
        self.inking = False
        self._tip: tuple | None = None  # (p0, J, q0, q): the pen tip p0 + J (q - q0)
        self._pen: np.ndarray | None = None
        self._trace: list[tuple] = []  # the _tip of every step
        self._trace_ink: list[bool] = []

    @property
    def t(self) -> float:
        """Simulated time [s]."""
        return self.k * self.dt

    @property
    def q(self) -> np.ndarray:
        """True joint angles [rad], (nq,): a read-only view, and a snapshot, since every step
        replaces the state's arrays rather than writing into them."""
        return _readonly(self._q)

    @property
    def v(self) -> np.ndarray:
        """True joint velocities [rad/s], (nv,): a read-only snapshot, like :attr:`q`."""
        return _readonly(self._v)

    @property
    def tau_applied(self) -> np.ndarray:
        """The torque applied over the last period after saturation [N·m], (nv,), read-only."""
        return _readonly(self._tau)

    def measure(self) -> np.ndarray:
        """Joint angles as the encoders read them [rad], (nq,): a new array."""
        noise = self.rng.normal(0.0, self.angle_noise, self._shape) if self.angle_noise > 0 else None
        return self._encoders(self._q, self.encoder_offset, noise)

    @property
    def pen_position(self) -> np.ndarray:
        """Pen-tip position in the world [m], (3,), read-only."""
        pen = self._pen
        if pen is None:
            if self._tip is not None:
                p0, J, q0, q = self._tip
                pen = p0 + J.dot(q - q0)
            else:
                pin.framesForwardKinematics(self.model, self.data, self._q)
                pen = np.array(self.data.oMf[self.robot.pen_frame_id].translation)
            pen.flags.writeable = False
            self._pen = pen
        return pen

    @property
    def contact_force(self) -> np.ndarray:
        """The board's force on the pen tip averaged over the last period, world axes [N],
        (3,), read-only."""
        f = self._world_force
        if f is None:
            f = np.zeros(3) if self._fb is None else np.array(self._fb).dot(self.board.frame)
            f.flags.writeable = False
            self._world_force = f
        return f

    @property
    def tau_contact(self) -> np.ndarray:
        """The joint torques [N·m], (nv,), of that force (read-only): B is constant over the
        period, so the mean of F·B is (mean F)·B."""
        t = self._tau_contact
        if t is None:
            t = np.zeros(self.robot.nv) if self._fb is None else np.array(self._fb).dot(self._B)
            t.flags.writeable = False
            self._tau_contact = t
        return t

    @property
    def trace_tip(self) -> np.ndarray:
        """Pen-tip positions after every step since reset, world frame [m], (T, 3): a new
        array, of the same bits :attr:`pen_position` gave after each step."""
        if not self._trace:
            return np.zeros((0, 3))
        p0, J, q0, q = (np.array(x) for x in zip(*self._trace))
        return pen_tips(p0, J, q - q0)

    @property
    def trace_ink(self) -> np.ndarray:
        """Whether the pen inked in each of those steps, (T,) bool (a new array)."""
        return np.array(self._trace_ink, dtype=bool)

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

        The command is saturated at the torque limits (:attr:`tau_applied` keeps what was
        applied). :attr:`contact_force` and :attr:`normal_force` hold the board's force on the
        pen tip averaged over the period, world frame [N]; :attr:`tau_contact` the joint
        torques it produced [N·m]. Raises :class:`InvalidInput` for a torque that is not real
        numbers of shape (nv,) or is infinite, and :class:`SimulationDiverged` on a NaN
        torque or a non-finite or runaway state.
        """
        zero = self._zero
        if type(tau) is not np.ndarray or tau.dtype != _F64 or tau.shape != self._shape:
            tau = torque_array(tau, "torque command", self.robot.nv)
        if tau.dot(zero) != 0.0:  # each product is 0, or NaN for a NaN or an inf
            self._refuse(tau, "torque command", "tau")
        tau = np.minimum(np.maximum(tau, self._nlim), self._lim)
        self._tau = tau
        if tau_ext is not None:
            if type(tau_ext) is not np.ndarray or tau_ext.dtype != _F64 or tau_ext.shape != self._shape:
                tau_ext = torque_array(tau_ext, "external torque", self.robot.nv)
            if tau_ext.dot(zero) != 0.0:
                self._refuse(tau_ext, "external torque", "tau_ext")
            tau = tau + tau_ext
        model, data, hs, friction, visc, coul, inv_vs, substeps, max_speed2 = self._consts
        q, v = self._q, self._v
        aba = pin.aba
        sx = sy = sn = 0.0  # board force summed over substeps, board axes (x, y, n)
        in_contact = covered = False
        board = self._board
        if board is not None:
            # The pen-tip Jacobian is evaluated once per control period and the tip advanced
            # with it inside the period: p = p0 + J0 (q - q0). Over 2 ms the joints move by
            # ~1e-3 rad, so the error is ~|dq|^2 * 0.5 m < 1 um; a Jacobian per substep would
            # double a substep's cost. B maps joint motion to tip motion along the board's
            # (x, y, normal) axes, so the board's contact law works on a few floats.
            fid, frame, origin, hx, hy, (k, c, mu, eps2), ink_threshold, h_reach = self._board_consts
            J = pin.computeFrameJacobian(model, data, q, fid, _LWA)[:3]
            p0 = pin.updateFramePlacement(model, data, fid).translation
            B = frame.dot(J)
            Bn = B[2]
            bx, by, bn = frame.dot(p0 - origin).tolist()
            depth0 = -bn
            q0 = q
            # Contact is possible in this period only over the board's area.
            covered = -hx <= bx <= hx and -hy <= by <= hy
            if covered:
                BT = B.T
        for i in range(substeps):
            # the friction law with 1/v_s multiplied rather than v_s divided: the stored
            # demonstrations pin this rounding (see RobotModel.friction_torque)
            u = tau - joint_friction(v, visc, coul, inv_vs) if friction else tau
            if covered:
                depth = depth0 - float(Bn.dot(q - q0)) if i else depth0  # q = q0 at i = 0
                if depth > 0.0:
                    fx, fy, fn = contact_law(k, c, mu, eps2, depth, *B.dot(v).tolist())
                    if fn > 0.0:
                        u = u + BT.dot((fx, fy, fn))  # the bits of np.array(f) @ B
                        sx += fx
                        sy += fy
                        sn += fn
                        in_contact = True
            a = aba(model, data, q, v, u)
            v = v + hs * a
            q = q + hs * v
        self._q, self._v = q, v
        if in_contact:
            self._fb = (sx / substeps, sy / substeps, sn / substeps)
            self.normal_force = sn / substeps
        else:
            self._fb = None
            self.normal_force = 0.0
        self._world_force = self._tau_contact = self._pen = None
        v_dot_v = v.dot(v)
        if not v_dot_v <= max_speed2:  # else even the fastest joint is slow enough
            self._check(None)
        if board is None:
            self.k += 1
            return
        self._B = B
        self._tip = tip = (p0, J, q0, q)  # the pen tip p0 + J (q - q0), computed when read
        # The last substep moved the tip along the normal by h Bn·v <= h |v| Σ reach_i
        # (|∂p/∂q_i| is at most joint i's reach to the tip, see __init__).
        if covered and depth + h_reach * math.sqrt(v_dot_v) > self.max_penetration:
            self._check(float((origin - self.pen_position).dot(frame[2])))
        self.k += 1
        self.inking = inking = self.normal_force > ink_threshold
        self._trace.append(tip)
        self._trace_ink.append(inking)

    def _refuse(self, tau: np.ndarray, name: str, key: str) -> None:
        """A torque with NaN (a divergence) or ±inf (an invalid input) in it."""
        if np.isinf(tau).any():
            torque_array(tau, name, self.robot.nv)  # raises InvalidInput naming the value
        raise SimulationDiverged(f"non-finite {name}", self.k, {key: tau.round(4).tolist()})

    def _check(self, depth: float | None) -> None:
        speed = float(np.abs(self._v).max())  # NaN propagates into the tests below
        finite = math.isfinite(speed) and math.isfinite(float(self._q.sum()))
        reason = divergence_reason(speed, finite, depth, self.max_speed, self.max_penetration)
        if reason is not None:
            raise SimulationDiverged(reason, self.k, self._state())

    def _state(self) -> dict:
        return state_record(self.t, self._q, self._v, self._tau)

    # ------------------------------------------------------------------ outputs
    def ink_trace(self) -> tuple[np.ndarray, np.ndarray]:
        """The pen-tip path on the board since reset: (xy [m], (T, 2); ink flags, (T,) bool)."""
        if not self._trace:
            return np.zeros((0, 2)), np.zeros(0, dtype=bool)
        return self.board.to_board(self.trace_tip), np.array(self._trace_ink, dtype=bool)

    def pen_velocity(self) -> np.ndarray:
        """Pen-tip linear velocity in the world [m/s], (3,)."""
        J = pin.computeFrameJacobian(self.model, self.data, self._q, self.robot.pen_frame_id, _LWA)
        return J[:3] @ self._v

    def gravity(self, q: np.ndarray | None = None) -> np.ndarray:
        """Gravity torque g(q) [N·m], (nv,), at q (default: the current state)."""
        q = self._q if q is None else np.asarray(q, dtype=float)
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, q))
