"""B arms in lockstep: the plant of :mod:`efb_pin.dynamics.plant` with a batch axis.

:class:`BatchPlant` steps B copies of one arm (same robot, board, period and substeps; each
its own initial pose and seed) one control period at a time. Row b is, to the bit, the
:class:`~efb_pin.dynamics.plant.Plant` made with ``q0[b]`` and ``seeds[b]`` given the same
torques: the laws are the same functions (:func:`~efb_pin.dynamics.model.joint_friction`,
:func:`~efb_pin.dynamics.whiteboard.contact_law`, :func:`~efb_pin.dynamics.plant.
encoder_reading`, :func:`~efb_pin.dynamics.plant.divergence_reason`), the elementwise
arithmetic is the same operations on (B, ·) arrays, and every matrix product is a stacked
``np.matmul``, which calls the same BLAS kernel row by row as the single plant's ``dot``.

What is not batched: Pinocchio's pen-tip Jacobian (one call per arm and period) and ABA (one
``pin.aba`` per arm and substep). Pinocchio's ``abaInParallel`` runs ABA for many arms in
C++, but in the WORLD convention, whose last bits differ from ``pin.aba``'s LOCAL one (about
1e-13 rad/s² per substep; an arm's encoders then read a count differently now and then, and the
run is a statistical rather than a bitwise twin of the single plant's). It is offered as
``aba="parallel"``; the default ``aba="loop"`` keeps the bits.

An arm whose state diverges stops (:attr:`BatchPlant.diverged` holds its
:class:`~efb_pin.errors.SimulationDiverged`, raised nowhere); the others go on. The batch
arrays then hold the arms still running, :attr:`BatchPlant.rows` says which.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .._checks import check_array, check_int, check_seed
from ..errors import InvalidInput, SimulationDiverged
from .model import RobotModel, joint_friction
from .plant import (
    MAX_PLANT_SEED,
    ArmsSettings,
    divergence_reason,
    pen_tips,
    state_record,
    torque_array,
)
from .whiteboard import Whiteboard

__all__ = ["ABA_MODES", "BatchPlant"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

ABA_MODES = ("loop", "parallel")
"""How :class:`BatchPlant` runs ABA: ``pin.aba`` arm by arm (the single plant's bits), or
Pinocchio's ``abaInParallel`` (WORLD convention, last bits differ)."""


class BatchPlant(ArmsSettings):
    """B simulated arms in lockstep (see the module docstring).

    Args:
        robot, board, dt, substeps, friction, quantize, angle_noise, max_speed,
            max_penetration: as for :class:`~efb_pin.dynamics.plant.Plant`, shared by all arms.
        q0: Initial joint angles [rad], (B, nq).
        seeds: One seed per arm, (B,) (encoder offsets and noise, as ``Plant(seed=...)``).
        aba: One of :data:`ABA_MODES`.
        threads: Threads of ``abaInParallel`` (``aba="parallel"`` only).
        noise_block: Control periods of encoder noise drawn at a time per arm (the same
            numbers as drawing every period: a generator's normals do not depend on how
            many are asked for at once).

    Attributes:
        n: B, the arms at the start.  rows: (b,) the arms still running, in the order of
        the batch arrays.  k: control periods stepped.  steps: (B,) periods each arm
        completed.  diverged: (B,) the SimulationDiverged that stopped each arm, or None.
    """

    def __init__(
        self,
        robot: RobotModel,
        board: Whiteboard | None,
        q0: np.ndarray,
        seeds,
        dt: float = 0.002,
        substeps: int = 2,
        friction: bool = True,
        quantize: bool = True,
        angle_noise: float = 0.0,
        max_speed: float = 50.0,
        max_penetration: float = 0.02,
        aba: str = "loop",
        threads: int = 1,
        noise_block: int = 250,
    ):
        if aba not in ABA_MODES:
            raise InvalidInput(f"aba={aba!r} is not valid; choose one of {list(ABA_MODES)}")
        self._configure(robot, board, dt, substeps, friction, quantize, angle_noise, max_speed,
                        max_penetration)
        nq, nv = robot.nq, robot.nv
        q0 = check_array(q0, "q0", ("B", nq), copy=True)
        seeds = [check_seed(s, f"seeds[{i}]", maximum=MAX_PLANT_SEED) for i, s in enumerate(seeds)]
        if len(seeds) != len(q0) or not seeds:
            raise InvalidInput(f"seeds has {len(seeds)} entries, q0 has {len(q0)} rows (need >= 1)")
        self.aba = aba
        self.threads = check_int(threads, "threads", 1)
        self._block = check_int(noise_block, "noise_block", 1)
        self.n = len(q0)
        self.rngs = [np.random.default_rng(s) for s in seeds]
        self._offset = np.array([self._offsets(g) for g in self.rngs])
        if aba == "parallel":
            self._pool = pin.ModelPool(self.model, self.threads)
        self.rows = np.arange(self.n)
        self._q, self._v = q0, np.zeros((self.n, nv))
        self._tau = np.zeros((self.n, nv))
        self.k = 0
        self.steps = np.zeros(self.n, dtype=np.int64)
        self.diverged: list[SimulationDiverged | None] = [None] * self.n
        self.normal_force = np.zeros(self.n)
        self._noise = np.zeros((self.n, 0, nv))
        self._noise_at = 0
        # per period: every arm's pen tip (B, 3) and ink flag (B,) (an arm's rows past its
        # completed periods are not read)
        self._trace: list[tuple[np.ndarray, np.ndarray]] = []
        self._stacked: tuple[np.ndarray, np.ndarray] | None = None

    # ------------------------------------------------------------------ state
    @property
    def q(self) -> np.ndarray:
        """True joint angles of the running arms [rad], (b, nq), read-only."""
        out = self._q.view()
        out.flags.writeable = False
        return out

    @property
    def v(self) -> np.ndarray:
        """True joint velocities of the running arms [rad/s], (b, nv), read-only."""
        out = self._v.view()
        out.flags.writeable = False
        return out

    @property
    def running(self) -> int:
        """How many arms are still running."""
        return len(self.rows)

    def measure(self) -> np.ndarray:
        """Joint angles of the running arms as their encoders read them [rad], (b, nq)."""
        noise = None
        if self.angle_noise > 0:
            if self._noise_at == self._noise.shape[1]:
                shape = (self._block, self.robot.nv)
                self._noise = np.array([self.rngs[r].normal(0.0, self.angle_noise, shape)
                                        for r in self.rows])
                self._noise_at = 0
            noise = self._noise[:, self._noise_at]
            self._noise_at += 1
        return self._encoders(self._q, self._offset, noise)

    # ------------------------------------------------------------------ stepping
    def step(self, tau: np.ndarray, tau_ext: np.ndarray | None = None) -> np.ndarray:
        """Advance the running arms one control period under torque commands ``tau`` [N·m],
        (b, nv), one row per running arm; ``tau_ext`` (b, nv) [N·m] is an external torque
        added after the saturation (as ``Plant.step``'s).

        Returns the rows (arm indices) that diverged in this period, (d,): they are dropped
        from the batch arrays, :attr:`diverged` holds why. Raises :class:`InvalidInput` for
        a command that is not real numbers of shape (b, nv) or is infinite.
        """
        tau = self._torques(tau, "torque command")
        if tau_ext is not None:
            tau_ext = self._torques(tau_ext, "external torque")
        # a NaN command (or external torque): that arm diverged, as in Plant.step
        stopped = []
        for arr, name, key in ((tau, "torque command", "tau"), (tau_ext, "external torque", "tau_ext")):
            if arr is None:
                continue
            for i in np.flatnonzero(np.isnan(arr).any(axis=1)):
                r = self.rows[i]
                if self.diverged[r] is None:
                    self.diverged[r] = SimulationDiverged(f"non-finite {name}", self.k,
                                                          {key: arr[i].round(4).tolist()})
                    stopped.append(r)
        stopped = np.array(sorted(stopped), dtype=np.int64)
        if len(stopped):
            keep = ~np.isin(self.rows, stopped)
            tau = tau[keep]
            tau_ext = None if tau_ext is None else tau_ext[keep]
            self._keep(keep)
            if not len(self.rows):
                self.k += 1
                return stopped
        tau = np.minimum(np.maximum(tau, self._nlim), self._lim)
        self._tau = tau
        if tau_ext is not None:
            tau = tau + tau_ext
        model, data, hs = self.model, self.data, self._h
        q, v = self._q, self._v
        board = self.board
        n = self.substeps
        if board is not None:
            fid = self.robot.pen_frame_id
            frame = board.frame
            jacobian, placement = pin.computeFrameJacobian, pin.updateFramePlacement
            Js, P0 = [], []
            for qb in q:
                Js.append(jacobian(model, data, qb, fid, _LWA))
                P0.append(placement(model, data, fid).translation)
            J = np.array(Js)[:, :3]  # (b, 3, nv): each row laid out as the single plant's J
            P0 = np.array(P0)
            B = np.matmul(frame, J)
            Bn = B[:, 2:3]
            c = np.matmul(frame, (P0 - board.origin)[..., None])[..., 0]
            depth0 = -c[:, 2]
            hx, hy = (float(x) for x in board.half_extent)
            covered = (np.abs(c[:, 0]) <= hx) & (np.abs(c[:, 1]) <= hy)
            any_covered = bool(covered.any())
            q0 = q
            f_sum = np.zeros((len(q), 3))
            in_contact = np.zeros(len(q), dtype=bool)
        for i in range(n):
            u = tau - joint_friction(v, self._visc, self._coul, self._inv_vs) if self.friction else tau
            if board is not None and any_covered:
                depth = depth0 - np.matmul(Bn, (q - q0)[..., None])[:, 0, 0] if i else depth0
                w = np.matmul(B, v[..., None])[..., 0]
                f = np.stack(board.contact_law_arrays(depth, w[:, 0], w[:, 1], w[:, 2]), axis=1)
                touch = covered & (depth > 0.0) & (f[:, 2] > 0.0)
                if touch.any():
                    touch2 = touch[:, None]
                    u = np.where(touch2, u + np.matmul(f[:, None, :], B)[:, 0], u)
                    f_sum = np.where(touch2, f_sum + f, f_sum)
                    in_contact |= touch
            a = self._accelerations(q, v, u)
            v = v + hs * a
            q = q + hs * v
        self._q, self._v = q, v
        speed = np.abs(v).max(axis=1)
        finite = np.isfinite(speed) & np.isfinite(q.sum(axis=1))
        depth_end = None
        if board is not None:
            self.normal_force = np.where(in_contact, f_sum[:, 2] / n, 0.0)
            pen = pen_tips(P0, J, q - q0)
            depth_end = np.where(covered, np.matmul(board.origin - pen, frame[2]), -np.inf)
        out = ~finite | (speed > self.max_speed)
        if depth_end is not None:
            out |= depth_end > self.max_penetration
        if out.any():
            for i in np.flatnonzero(out):
                reason = divergence_reason(
                    float(speed[i]), bool(finite[i]),
                    None if depth_end is None or not covered[i] else float(depth_end[i]),
                    self.max_speed, self.max_penetration)
                self.diverged[self.rows[i]] = SimulationDiverged(
                    reason, self.k, state_record(self.k * self.dt, q[i], v[i], self._tau[i]))
        self.k += 1
        keep = ~out
        self.steps[self.rows[keep]] += 1
        if board is not None:
            tips = np.full((self.n, 3), np.nan)
            tips[self.rows] = pen
            ink = np.zeros(self.n, dtype=bool)
            ink[self.rows] = self.normal_force > board.ink_threshold
            self._trace.append((tips, ink))
        if out.any():
            stopped = np.concatenate([stopped, self.rows[out]])
            self._keep(keep)
        return stopped

    def _torques(self, tau, name: str) -> np.ndarray:
        """``tau`` as (b, nv) float64 torques of the running arms, else InvalidInput (±inf,
        complex numbers, strings and the like, as :func:`~efb_pin.dynamics.plant.torque_array`
        refuses them for one arm); NaN passes."""
        b, nv = self._q.shape
        arr = np.asarray(tau)
        if arr.ndim != 2 or arr.shape[0] != b:
            raise InvalidInput(f"{name}s must have shape ({b}, {nv}), got {arr.shape}")
        if arr.dtype != np.float64 or np.isinf(arr).any():
            arr = np.array([torque_array(t, f"{name} of arm {r}", nv) for r, t in zip(self.rows, arr)])
        return arr

    def _accelerations(self, q: np.ndarray, v: np.ndarray, u: np.ndarray) -> np.ndarray:
        """ABA of every running arm, (b, nv)."""
        if self.aba == "parallel":
            return pin.abaInParallel(self.threads, self._pool, q.T, v.T, u.T).T
        model, data, aba = self.model, self.data, pin.aba
        return np.array([aba(model, data, qb, vb, ub) for qb, vb, ub in zip(q, v, u)])

    def _keep(self, keep: np.ndarray) -> None:
        """Drop the rows where ``keep`` is False from the batch arrays."""
        self.rows = self.rows[keep]
        self._q, self._v, self._tau = self._q[keep], self._v[keep], self._tau[keep]
        self._offset = self._offset[keep]
        self.normal_force = self.normal_force[keep]
        if self._noise.shape[1]:
            self._noise = self._noise[keep]

    # ------------------------------------------------------------------ outputs
    def ink_trace(self, arm: int) -> tuple[np.ndarray, np.ndarray]:
        """Arm ``arm``'s pen-tip path on the board: (xy [m], (T, 2); ink flags, (T,) bool),
        T its completed periods (the bits of the single plant's :meth:`~efb_pin.dynamics.
        plant.Plant.ink_trace`)."""
        arm = check_int(arm, "arm", 0)
        if arm >= self.n:
            raise InvalidInput(f"arm={arm} is not one of the {self.n} arms")
        m = int(self.steps[arm])
        if self.board is None or not m:
            return np.zeros((0, 2)), np.zeros(0, dtype=bool)
        if self._stacked is None or len(self._stacked[0]) != len(self._trace):
            self._stacked = (np.array([t for t, _ in self._trace]),
                             np.array([i for _, i in self._trace]))
        tips, ink = self._stacked
        # an arm completes its periods first: its rows are the first m
        return self.board.to_board(np.ascontiguousarray(tips[:m, arm])), ink[:m, arm].copy()
