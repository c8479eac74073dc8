"""The arm state: what a controller senses, and the paper's follower and leader states f, l.

:class:`ArmState` is what one arm's controller knows at a control step, for all seven
joints J1..J7: the encoder angles θ [rad], their pseudo-derivative ω [rad/s] (the paper's
θ̇; recordings store it as ``omega``) and the reaction-force observer's torque τ [N·m].

The networks see the paper's f (follower) and l (leader): [θ, ω, τ] of the six used joints
J1 J2 J4 J5 J6 J7, 18 channels in that order (θ of the six, then ω, then τ). J3, the
upper-arm twist, is locked: the hybrid controller holds it by position control at its
centre (``ControlGains.locked_joint``, which defaults to :data:`LOCKED_JOINT`), the
collection's inverse kinematics keeps it there, and the networks never see it. This module
is the one place that knows that layout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "LOCKED_JOINT",
    "N_JOINTS",
    "OMEGA",
    "STATE_DIM",
    "STATE_NAMES",
    "TAU",
    "THETA",
    "USED_JOINTS",
    "ArmState",
    "arm_state",
]

N_JOINTS = 7
"""Joints of the arm, J1..J7 (the columns of every recorded signal)."""

LOCKED_JOINT = 2
"""Index of J3 (upper-arm twist), held by position control and left out of f and l."""

USED_JOINTS: tuple[int, ...] = tuple(j for j in range(N_JOINTS) if j != LOCKED_JOINT)
"""Column indices (J1 J2 J4 J5 J6 J7) of the joints the networks see."""

_N = len(USED_JOINTS)

STATE_DIM = 3 * _N
"""Channels of f or l: 18."""

THETA, OMEGA, TAU = slice(0, _N), slice(_N, 2 * _N), slice(2 * _N, 3 * _N)
"""Where θ, ω and τ sit in an 18-channel state."""

STATE_NAMES: tuple[str, ...] = tuple(
    f"{q}_J{j + 1}" for q in ("theta", "omega", "tau") for j in USED_JOINTS
)
"""Names of the 18 channels, in order (``omega`` is the paper's θ̇)."""


@dataclass
class ArmState:
    """What one arm's controller knows at a step, each (7,): angles θ [rad], velocities ω
    [rad/s] (pseudo-derivative) and reaction torques τ [N·m] (RFOB)."""

    theta: np.ndarray
    omega: np.ndarray
    tau: np.ndarray

    @classmethod
    def from_channels(cls, x: np.ndarray) -> ArmState:
        """The all-joint state of an 18-channel f or l, (..., 18) (e.g. (B, 18) for B arms in
        lockstep): each part (..., 7), the locked joint zeros."""
        used = list(USED_JOINTS)
        parts = []
        if np.ndim(x) == 1:  # one arm, every tick of a run: the plainest indexing
            for part in (THETA, OMEGA, TAU):
                full = np.zeros(N_JOINTS)
                full[used] = x[part]
                parts.append(full)
            return cls(*parts)
        x = np.asarray(x)
        for part in (THETA, OMEGA, TAU):
            full = np.zeros((*x.shape[:-1], N_JOINTS))
            full[..., used] = x[..., part]
            parts.append(full)
        return cls(*parts)


def arm_state(arm) -> np.ndarray:
    """f or l of an arm's signals: [θ, ω, τ] of the used joints, (..., 18), [rad, rad/s, N·m].

    ``arm`` has ``theta``, ``omega`` and ``tau`` of shape (..., 7): an
    :class:`~efb_pin.recording.ArmRecord` (T rows) gives (T, 18), an :class:`ArmState`
    (one step) gives (18,).
    """
    cols = list(USED_JOINTS)
    return np.concatenate([arm.theta[..., cols], arm.omega[..., cols], arm.tau[..., cols]], axis=-1)
