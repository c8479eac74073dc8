"""First-order low-pass filters g/(s+g): online (in the 500 Hz loop) and offline (on records).

Two discretisations of the same filter, for two jobs:

* **Online** — :class:`LowPass` and :class:`PseudoDerivative` run inside the control loop,
  one sample at a time, causally: the observers (DOB, RFOB) and the velocity estimate. They
  use the exact pole of g/(s+g) sampled at Ts, a = exp(−g·Ts):
  y_k = a·y_{k−1} + (1 − a)·u_k, so the step response equals the continuous one at the
  sampling instants and the observers keep the first-order response they are designed for.
* **Offline** — :func:`offline_lowpass` filters whole recorded signals (the teacher data of
  the training recipe): bilinear (Tustin) pre-warped at the cut-off, so its gain at the
  cut-off is exactly 1/√2, which keeps the −3 dB point where the recipe says when the filter
  is run forward and backward (zero phase, gain 1/2 at the cut-off). Zero phase needs the
  future samples: it is only possible on a finished record, never in the loop.

At 20 rad/s and 2 ms the two differ by well under 1 % in gain below the cut-off; each is
pinned by stored results (demonstrations and trained lower layers, ``tests/golden.json``).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InvalidInput

__all__ = ["LowPass", "PseudoDerivative", "offline_lowpass"]


def _gains(cutoff, n: int | None) -> np.ndarray:
    try:
        g = np.atleast_1d(np.asarray(cutoff, dtype=float))
    except (TypeError, ValueError, OverflowError):
        raise InvalidInput(f"cut-off must be positive numbers [rad/s], got {cutoff!r}") from None
    if n is not None:
        g = np.broadcast_to(g, (n,)).copy() if g.size == 1 else g
        if g.shape != (n,):
            raise InvalidInput(f"cut-off must be a scalar or shape ({n},), got {g.shape}")
    if not np.all(np.isfinite(g)) or np.any(g <= 0):
        raise InvalidInput(f"cut-off frequencies must be positive [rad/s], got {g}")
    return g


class LowPass:
    """First-order low-pass g/(s+g), one per channel.

    The samples may carry leading batch axes, (..., n) (e.g. (B, n) for B arms run in
    lockstep): every row is filtered alone, with the same bits as a filter of its own.

    Args:
        cutoff: g [rad/s], scalar or shape (n,).
        dt: Sampling period [s].
        n: Number of channels.
        initial: Initial output, shape (n,) or (..., n) (default zero).
    """

    def __init__(self, cutoff, dt: float, n: int, initial: np.ndarray | None = None):
        from .._checks import check_int, check_number

        check_number(dt, "dt [s]", positive=True)
        n = check_int(n, "n (channels)", 1)
        self.g = _gains(cutoff, n)
        self.dt = float(dt)
        self.a = np.exp(-self.g * self.dt)
        self.b = 1.0 - self.a
        self.y = np.zeros(n) if initial is None else np.array(initial, dtype=float)

    def reset(self, initial: np.ndarray) -> None:
        self.y = np.array(initial, dtype=float)

    def __call__(self, u: np.ndarray) -> np.ndarray:
        """Filter one sample u, shape (n,) or (..., n); returns the new output."""
        self.y = self.a * self.y + self.b * u
        return self.y

    def select(self, rows) -> None:
        """Keep only the batch rows ``rows`` (an index or mask of the leading axis)."""
        if self.y.ndim > 1:
            self.y = self.y[rows]


class PseudoDerivative:
    """Velocity from sampled angles: g·s/(s+g) θ, a low-passed backward difference.

    Args:
        cutoff: g [rad/s], scalar or (n,).  dt: period [s].
        theta0: First angle sample [rad], shape (n,) (so the first velocity is zero).
    """

    def __init__(self, cutoff, dt: float, theta0: np.ndarray):
        theta0 = np.array(theta0, dtype=float)  # (n,) or (B, n): B arms in lockstep
        self.lowpass = LowPass(cutoff, dt, theta0.shape[-1])
        self.prev = theta0
        self.inv_dt = 1.0 / float(dt)
        self._inv_dt = np.full(theta0.shape[-1], self.inv_dt)  # array·array: cheaper, same bits

    def reset(self, theta0: np.ndarray) -> None:
        self.prev = np.array(theta0, dtype=float)
        self.lowpass.reset(np.zeros_like(self.prev))

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        """Velocity estimate [rad/s], (n,), from the new angle sample [rad], (n,) (or both
        (B, n))."""
        diff = (theta - self.prev) * self._inv_dt
        self.prev = theta
        return self.lowpass(diff)

    def select(self, rows) -> None:
        """Keep only the batch rows ``rows``."""
        self.prev = self.prev[rows]
        self.lowpass.select(rows)


def offline_lowpass(x: np.ndarray, cutoff: float, dt: float, zero_phase: bool) -> np.ndarray:
    """First-order low-pass ``cutoff/(s + cutoff)`` along axis 0 of a record ``x``, (T,) or (T, C).

    Discretisation: bilinear (Tustin) transform pre-warped at ``cutoff``, so the discrete
    filter's gain at exactly ``cutoff`` rad/s is 1/√2 (−3 dB) and its DC gain is 1::

        K = tan(cutoff·dt/2),  y[n] = a·y[n-1] + b·(x[n] + x[n-1]),
        b = K/(1+K),           a = (1-K)/(1+K)

    The filter starts in steady state at the first sample (``y[-1] = x[-1] = x[0]``), so a
    constant signal passes unchanged. With ``zero_phase`` it is run forward and then
    backward (starting in steady state at the last sample): no lag, gain squared (1/2 at
    the cut-off). The backward pass uses future samples: for records only, never in the loop.
    Returns a new float64 array of the same shape.
    """
    arr = np.array(x, dtype=np.float64, copy=True)
    if arr.ndim not in (1, 2) or arr.shape[0] < 1:
        raise InvalidInput(
            f"offline_lowpass expects x of shape (T,) or (T, C) with T >= 1, got {arr.shape}"
        )
    if not (cutoff > 0 and dt > 0) or cutoff * dt >= math.pi:
        raise InvalidInput(
            f"offline_lowpass needs 0 < cutoff < pi/dt, got cutoff={cutoff}, dt={dt}"
        )
    k = math.tan(cutoff * dt / 2.0)
    b = k / (1.0 + k)
    a = (1.0 - k) / (1.0 + k)
    y = _tustin_pass(arr, a, b)
    if zero_phase:
        y = _tustin_pass(y[::-1], a, b)[::-1].copy()
    return y


def _tustin_pass(x: np.ndarray, a: float, b: float) -> np.ndarray:
    u = np.empty_like(x)
    u[0] = 2.0 * b * x[0]
    u[1:] = b * (x[1:] + x[:-1])
    y = np.empty_like(x)
    prev = x[0]
    # y[-1] = x[0]: steady state for a constant x[0]; y[0] = a x0 + 2b x0 = x0.
    for n in range(x.shape[0]):
        prev = a * prev + u[n]
        y[n] = prev
    return y
