"""Named, immutable controller gains (printed in every result, easy to diff)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..errors import check_choice


def _ro(values) -> np.ndarray:
    arr = np.array(values, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class ControlGains:
    """Per-joint gains of the position/force hybrid controller, J1..J7.

    Attributes:
        kp: Position gain Kp [1/s²], (7,).
        kd: Velocity gain Kd [1/s], (7,).
        kf: Force gain Kf [-], (7,).
        cutoff: Observer and pseudo-derivative cut-off g [rad/s], (7,).
        locked_joint: Index of the joint held by position control at ``locked_angle``
            (2: the upper-arm twist J3), or None.
        locked_angle: Its set-point [rad].
        lock_kp, lock_kd: Gains of that position loop [1/s², 1/s] (full J_n, no /2).
        dt: Control period [s].
    """

    name: str
    kp: np.ndarray
    kd: np.ndarray
    kf: np.ndarray
    cutoff: np.ndarray
    locked_joint: int | None = 2
    locked_angle: float = 0.0
    lock_kp: float = 200.0
    lock_kd: float = 25.0
    dt: float = 0.002
    note: str = ""

    def __post_init__(self):
        for name in ("kp", "kd", "kf", "cutoff"):
            object.__setattr__(self, name, _ro(getattr(self, name)))

    def to_dict(self) -> dict:
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, np.ndarray):
                d[k] = v.tolist()
        return d


#: The gains of a real CRANE-X7 bilateral rig (fact sheet §10) for the six used joints,
#: unchanged: with the calibrated armature the simulated arm sees the rig's nominal inertias
#: at the writing pose. One change: the J3 lock. The rig's J3 gains (961, 66) applied as a
#: full-J_n position loop limit-cycle at ~0.2 rad in J1/J3 when no joint friction damps them
#: (J1, J3 and J7 are nearly parallel at the writing pose and strongly coupled, and the
#: pseudo-derivative at 20 rad/s lags a 31 rad/s loop); (200, 25) is stable with friction
#: and leaves a ~1.5 mrad limit cycle without it (tests/test_control.py), while J3 stays
#: within ~6 mrad of its centre during writing.
CRANE_X7_RIG = ControlGains(
    name="crane_x7_rig",
    kp=[256, 196, 961, 144, 289, 324, 144],
    kd=[40, 28, 66, 24, 34, 36, 24],
    kf=[0.70, 0.70, 1.0, 1.0, 0.80, 1.0, 0.80],
    cutoff=[15, 15, 20, 20, 20, 20, 20],
    note="fact sheet §10 (lab rig), unchanged",
)

GAIN_PRESETS: dict[str, ControlGains] = {CRANE_X7_RIG.name: CRANE_X7_RIG}


def get_gains(name: str) -> ControlGains:
    """The gain preset called ``name`` (see :data:`GAIN_PRESETS`)."""
    check_choice("gains", name, GAIN_PRESETS)
    return GAIN_PRESETS[name]
