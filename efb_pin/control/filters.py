"""Discrete first-order filters at the control period: low-pass and pseudo-derivative.

Both use the exact pole of g/(s+g) sampled at Ts, a = exp(−g·Ts), so the step response of
the discrete filter equals the continuous one at the sampling instants:
y_k = a·y_{k−1} + (1 − a)·u_k.
"""

from __future__ import annotations

import numpy as np

from ..errors import InvalidInput


def _gains(cutoff, n: int | None) -> np.ndarray:
    g = np.atleast_1d(np.asarray(cutoff, dtype=float))
    if n is not None:
        g = np.broadcast_to(g, (n,)).copy() if g.size == 1 else g
        if g.shape != (n,):
            raise InvalidInput(f"cut-off must be a scalar or shape ({n},), got {g.shape}")
    if not np.all(np.isfinite(g)) or np.any(g <= 0):
        raise InvalidInput(f"cut-off frequencies must be positive [rad/s], got {g}")
    return g


class LowPass:
    """First-order low-pass g/(s+g), one per channel.

    Args:
        cutoff: g [rad/s], scalar or shape (n,).
        dt: Sampling period [s].
        n: Number of channels.
        initial: Initial output, shape (n,) (default zero).
    """

    def __init__(self, cutoff, dt: float, n: int, initial: np.ndarray | None = None):
        if not (dt > 0):
            raise InvalidInput(f"dt must be > 0 s, got {dt}")
        self.g = _gains(cutoff, n)
        self.dt = float(dt)
        self.a = np.exp(-self.g * self.dt)
        self.b = 1.0 - self.a
        self.y = np.zeros(n) if initial is None else np.array(initial, dtype=float)

    def reset(self, initial: np.ndarray) -> None:
        self.y = np.array(initial, dtype=float)

    def __call__(self, u: np.ndarray) -> np.ndarray:
        """Filter one sample u, shape (n,); returns the new output (n,)."""
        self.y = self.a * self.y + self.b * u
        return self.y


class PseudoDerivative:
    """Velocity from sampled angles: g·s/(s+g) θ, a low-passed backward difference.

    Args:
        cutoff: g [rad/s], scalar or (n,).  dt: period [s].
        theta0: First angle sample [rad], shape (n,) (so the first velocity is zero).
    """

    def __init__(self, cutoff, dt: float, theta0: np.ndarray):
        theta0 = np.array(theta0, dtype=float)
        self.lowpass = LowPass(cutoff, dt, theta0.size)
        self.prev = theta0
        self.inv_dt = 1.0 / float(dt)

    def reset(self, theta0: np.ndarray) -> None:
        self.prev = np.array(theta0, dtype=float)
        self.lowpass.reset(np.zeros_like(self.prev))

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        """Velocity estimate [rad/s], (n,), from the new angle sample [rad], (n,)."""
        diff = (theta - self.prev) * self.inv_dt
        self.prev = theta
        return self.lowpass(diff)
