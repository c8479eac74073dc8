"""The upper layer: what it gives the lower layer, and when.

The paper counts k in NETWORK steps (20 ms, the down-sampled data). At network step k the
upper layer supplies

* f_upper(k+10): its state 10 network steps (200 ms) ahead, "updated every ten steps"; and
* f_upper(k+1): its state one network step ahead, updated every step (used only by the
  error feedback, :mod:`efb_pin.hierarchy.error_feedback`).

:class:`UpperTiming` makes the "10" and the "every ten steps" explicit settings: the horizon
H and the refresh period R, both in network steps. At network step j the held target is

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

from dataclasses import asdict, dataclass

import numpy as np

from ..errors import InvalidInput, check_choice
from ..recording import Demonstration
from ..state import arm_state

__all__ = ["TIMINGS", "ReplayedUpperLayer", "UpperTiming", "get_timing", "held_target_indices"]


@dataclass(frozen=True)
class UpperTiming:
    """When the upper layer's target is taken, in network steps (20 ms each).

    Attributes:
        horizon: H, how far ahead the target lies [network steps] (paper: 10 = 200 ms).
        refresh: R, how often the target is renewed [network steps] (paper: 10 = 200 ms;
            1 = a sliding horizon).
    """

    horizon: int = 10
    refresh: int = 10

    def __post_init__(self) -> None:
        from .._checks import MAX_TIMING_STEPS, short_repr

        for name in ("horizon", "refresh"):
            v = getattr(self, name)
            # at most MAX_TIMING_STEPS: 200 s, ten times the longest recording
            if (isinstance(v, bool) or not isinstance(v, (int, np.integer))
                    or not 1 <= v <= MAX_TIMING_STEPS):
                raise InvalidInput(f"UpperTiming.{name}={short_repr(v)} must be an int from 1 to "
                                   f"{MAX_TIMING_STEPS} (network steps)")
            object.__setattr__(self, name, int(v))

    @property
    def name(self) -> str:
        """``"paper"`` (H = R = 10), ``"sliding"`` (H = 10, R = 1), ``"next-step"``
        (H = R = 1), otherwise ``"H{h}R{r}"``."""
        for name, t in TIMINGS.items():
            if (t.horizon, t.refresh) == (self.horizon, self.refresh):
                return name
        return f"H{self.horizon}R{self.refresh}"

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> UpperTiming:
        if not isinstance(d, dict) or set(d) != {"horizon", "refresh"}:
            raise InvalidInput(f"an UpperTiming needs exactly the keys horizon, refresh; got {d!r}")
        return cls(**d)


TIMINGS: dict[str, UpperTiming] = {
    "paper": UpperTiming(10, 10),
    "sliding": UpperTiming(10, 1),
    "next-step": UpperTiming(1, 1),
}
"""Named timings: the paper's, its sliding variant, and the next-step ablation."""


def get_timing(name_or_timing: str | UpperTiming) -> UpperTiming:
    """An :class:`UpperTiming` from a name of :data:`TIMINGS` (or passed through)."""
    if isinstance(name_or_timing, UpperTiming):
        return name_or_timing
    check_choice("timing", name_or_timing, TIMINGS)
    return TIMINGS[name_or_timing]


def held_target_indices(n_steps: int, timing: UpperTiming, last: int) -> np.ndarray:
    """Indices ``min(R·⌊j/R⌋ + H, last)`` of the upper layer's target for j = 0..n_steps-1.

    Returns an int64 array (n_steps,). ``last`` is the last valid network-step index.
    """
    j = np.arange(int(n_steps), dtype=np.int64)
    return np.minimum(timing.refresh * (j // timing.refresh) + timing.horizon, int(last))


class ReplayedUpperLayer:
    """The upper layer replayed from a recording, answered in network steps.

    Args:
        recording: the bilateral demonstration whose follower states are replayed.
        channels: indices of the 18-channel follower state the lower layer was trained with
            (its upper-layer content: θ, θ and θ̇, or θ, θ̇ and τ).
        timing: :class:`UpperTiming` (or a name of :data:`TIMINGS`).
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
