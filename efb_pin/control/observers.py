"""Disturbance observer (DOB) and reaction-force observer (RFOB), per joint.

Sign convention (used everywhere in efb_pin, and by the bilateral force law):
the RFOB's estimate τ̂_reac is the torque the arm exerts ON its environment, i.e. the
negative of the external torque the environment (the board, the operator's hand) applies
to the arm: τ̂_reac ≈ −τ_ext = −Jᵀ F_ext. With this sign, the 4-channel force law
τ_reac,leader + τ_reac,follower → 0 is negative feedback: a follower that presses harder
than the operator pushes gets a torque that backs it off.

Both observers use the nominal model J_n θ̈ = τ_ref − τ_dis and the standard trick of
filtering τ_ref + J_n g ω so that no acceleration is differentiated:
τ̂_dis = g/(s+g)·(τ_ref + J_n g ω) − J_n g ω.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..dynamics.model import RobotModel
from .filters import LowPass


class DisturbanceObserver:
    """DOB of a vector of joints.

    Args:
        nominal_inertia: J_n [kg·m²], shape (n,).
        cutoff: g [rad/s], shape (n,).
        dt: Control period [s].
        tau_dis0: Initial disturbance estimate [N·m], (n,): the gravity torque of the
            initial pose, so that switching the observer on does not kick the arm.
    """

    def __init__(self, nominal_inertia, cutoff, dt: float, tau_dis0: np.ndarray):
        self.Jn = np.array(nominal_inertia, dtype=float)
        n = self.Jn.size
        self.filter = LowPass(cutoff, dt, n)
        self.Jg = self.Jn * self.filter.g
        self.reset(tau_dis0)

    def reset(self, tau_dis0: np.ndarray, omega0: np.ndarray | None = None) -> None:
        omega0 = np.zeros_like(self.Jn) if omega0 is None else omega0
        self.filter.reset(np.asarray(tau_dis0, float) + self.Jg * omega0)
        self.estimate = np.array(tau_dis0, dtype=float)

    def update(self, tau_ref_prev: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """New estimate τ̂_dis [N·m], (n,), from the torque commanded at the previous step
        [N·m] (its own estimate included) and the current velocity [rad/s]."""
        jgw = self.Jg * omega
        self.estimate = self.filter(tau_ref_prev + jgw) - jgw
        return self.estimate


class ReactionForceObserver:
    """RFOB: the DOB less what the exact rigid-body model explains.

    The model terms — gravity, Coriolis and centrifugal torques from RNEA(q, ω, 0) on the
    Pinocchio model, plus the modelled joint friction — are subtracted *inside* the filter,
    so their lag matches the estimate's: τ̂_reac = g/(s+g)·(τ_ref + J_n g ω − n(q, ω)) − J_n g ω.
    What remains is the torque the arm exerts on its environment (see the module's sign
    convention). Inertial coupling (M(q) − diag J_n)·θ̈ is not removed: it is zero when the
    arm is still and small at writing speeds.

    Args:
        robot: The exact model (shared with the plant).
        nominal_inertia: J_n [kg·m²], (nv,).  cutoff: g [rad/s], (nv,).  dt: period [s].
        friction: Subtract the modelled friction.
    """

    def __init__(self, robot: RobotModel, nominal_inertia, cutoff, dt: float, friction: bool = True):
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.Jn = np.array(nominal_inertia, dtype=float)
        self.filter = LowPass(cutoff, dt, self.Jn.size)
        self.Jg = self.Jn * self.filter.g
        self.friction = friction
        self._zero = np.zeros(robot.nv)
        self.reset()

    def reset(self) -> None:
        self.filter.reset(np.zeros_like(self.Jn))
        self.estimate = np.zeros_like(self.Jn)

    def model_torque(self, q: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """Gravity + Coriolis/centrifugal (+ friction) torque the model predicts [N·m], (nv,)."""
        n = pin.rnea(self.model, self.data, q, omega, self._zero)
        if self.friction:
            n = n + self.robot.friction_torque(omega)
        return n

    def update(self, tau_ref_prev: np.ndarray, q: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """New reaction-torque estimate τ̂_reac [N·m], (nv,), from the previous command
        [N·m], the measured angles q [rad] and the velocity estimate ω [rad/s]."""
        jgw = self.Jg * omega
        self.estimate = self.filter(tau_ref_prev + jgw - self.model_torque(q, omega)) - jgw
        return self.estimate
