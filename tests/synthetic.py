"""Shared test helpers (not tests): synthetic demonstrations."""

from __future__ import annotations

import numpy as np

from efb_pin.recording import ArmRecord, Demonstration


def make_demo(seed: int = 0, T: int = 400) -> Demonstration:
    """Synthetic demonstration: sinusoids plus a little noise on every joint, 2 ms samples."""
    rng = np.random.default_rng(seed)
    t = np.arange(T)[:, None] * 0.002
    w = 2 * np.pi * np.linspace(0.8, 2.0, 7)[None, :]
    ph = rng.uniform(0, 2 * np.pi, (1, 7))
    amp = rng.uniform(0.2, 0.5, (1, 7))

    def arm(scale: float) -> ArmRecord:
        theta = scale * amp * np.sin(w * t + ph) + 1e-3 * rng.normal(size=(T, 7))
        omega = scale * amp * w * np.cos(w * t + ph) + 1e-2 * rng.normal(size=(T, 7))
        tau = scale * 0.3 * np.sin(w * t + ph + 0.5) + 1e-2 * rng.normal(size=(T, 7))
        return ArmRecord(theta=theta, omega=omega, tau=tau, tau_ref=-tau)

    return Demonstration(
        character="A",
        seed=seed,
        dt=0.002,
        leader=arm(1.05),
        follower=arm(1.0),
        board_force=np.zeros((T, 3)),
        pen_tip=np.zeros((T, 3)),
        pen_xy=np.zeros((T, 2)),
        ink=np.zeros(T, dtype=bool),
        meta={},
    )
