"""The upper layer: what it gives the lower layer, and when.

The paper counts k in NETWORK steps (20 ms, the down-sampled data). At network step k the
upper layer supplies

* f_upper(k+10): its state 10 network steps (200 ms) ahead, "updated every ten steps"; and
* f_upper(k+1): its state one network step ahead, updated every step (used only by the
  error feedback, :mod:`efb_pin.hierarchy.error_feedback`).

:class:`~efb_pin.run_settings.UpperTiming` makes the "10" and the "every ten steps" explicit
settings: the horizon H and the refresh period R, both in network steps (the timing is run
data, kept with the other run settings in :mod:`efb_pin.run_settings`, which also names the
timings of :data:`~efb_pin.run_settings.TIMINGS` and computes the held targets' indices,
:func:`~efb_pin.run_settings.held_target_indices`). At network step j the held target is

    f_upper(R·⌊j/R⌋ + H)          (clamped at the last step of the recording)

so with the paper's H = R = 10 it jumps every 10 steps to the state 10 steps past the jump,
and between jumps it is the same target while the arm moves toward it (the lower layer
"interpolates between different steps"). R = 1 slides the horizon every step. H = R = 1 is
the "next-step" timing (the upper layer hands over the very state the network must predict),
kept as an ablation.

In this study the upper layer is not a network: it replays the follower states of a bilateral
demonstration recorded in advance (the paper does the same), :class:`ReplayedUpperLayer`.
"""

from __future__ import annotations

import numpy as np

from ..errors import InvalidInput
from ..recording import Demonstration
from ..run_settings import UpperTiming, get_timing
from ..state import arm_state

__all__ = ["ReplayedUpperLayer"]


class ReplayedUpperLayer:
    """The upper layer replayed from a recording, answered in network steps.

    Args:
        recording: the bilateral demonstration whose follower states are replayed.
        channels: indices of the 18-channel follower state the lower layer was trained with
            (its upper-layer content: θ, θ and θ̇, or θ, θ̇ and τ).
        timing: :class:`~efb_pin.run_settings.UpperTiming` (or a name of
            :data:`~efb_pin.run_settings.TIMINGS`).
        stride: 2 ms samples per network step (10).

    Network step j is the recording's 2 ms sample ``stride·j`` (the runtime calls the network
    at k = 0, 10, 20, ... of the 2 ms clock). States are [θ, θ̇, τ] of J1 J2 J4 J5 J6 J7 in
    [rad, rad/s, N·m].
    """

    def __init__(
        self,
        recording: Demonstration,
        channels: tuple[int, ...],
        timing: str | UpperTiming = "paper",
        stride: int = 10,
    ):
        if not isinstance(recording, Demonstration):
            raise InvalidInput(f"recording must be a Demonstration, got {type(recording).__name__}")
        if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
            raise InvalidInput(f"stride={stride!r} must be an int >= 1")
        self.timing = get_timing(timing)
        self.stride = int(stride)
        self.channels = tuple(int(c) for c in channels)
        self.recording = recording
        fine = arm_state(recording.follower)
        self.states = fine[:: self.stride].copy()  # (J, 18): network step j = sample stride·j
        self.states.setflags(write=False)
        self.last = len(self.states) - 1

    def __len__(self) -> int:
        """Network steps in the recording."""
        return len(self.states)

    def _clamp(self, j: int) -> int:
        return min(max(int(j), 0), self.last)

    def target_index(self, j: int) -> int:
        """Network-step index of the held target at step j: min(R·⌊j/R⌋ + H, last)."""
        t = self.timing
        return min(t.refresh * (int(j) // t.refresh) + t.horizon, self.last)

    def target(self, j: int) -> np.ndarray:
        """f_upper(k+10) of the paper at network step j: the held target, (n_upper,)."""
        return self.states[self.target_index(j), list(self.channels)].copy()

    def state(self, j: int) -> np.ndarray:
        """f_upper(j), the upper layer's state for network step j (clamped), (n_upper,)."""
        return self.states[self._clamp(j), list(self.channels)].copy()

    def full_state(self, j: int) -> np.ndarray:
        """All 18 channels of the replayed follower state at network step j (clamped)."""
        return self.states[self._clamp(j)].copy()
