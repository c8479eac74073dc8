"""4-channel bilateral control of a leader and a follower, stepped together at 2 ms.

The leader is moved by the operator and has no board; the follower holds the pen over the
board. Each arm runs a :class:`~efb_pin.control.hybrid.HybridController` whose partner is
the other arm: position channels make the follower track the leader, force channels make
τ_reac,leader + τ_reac,follower → 0, so the operator feels the board.
"""

from __future__ import annotations

import numpy as np

from ..dynamics.model import RobotModel
from ..dynamics.plant import Plant
from ..dynamics.whiteboard import Whiteboard
from .hybrid import ArmState, HybridController
from .presets import CRANE_X7_RIG, ControlGains


class BilateralController:
    """A leader plant and a follower plant under 4-channel bilateral control.

    Args:
        robot: The arm model (both arms are the same robot).
        board: The follower's whiteboard.
        gains: Controller gain preset.
        q0: Initial joint angles of both arms [rad], (7,).
        seed: Seeds the encoders (leader ``seed``, follower ``seed + 1``).
        substeps: Plant integration substeps.
    """

    def __init__(
        self,
        robot: RobotModel,
        board: Whiteboard,
        gains: ControlGains = CRANE_X7_RIG,
        q0: np.ndarray | None = None,
        seed: int = 0,
        substeps: int = 2,
        angle_noise: float = 0.0,
    ):
        self.robot = robot
        self.gains = gains
        self.leader = Plant(robot, None, dt=gains.dt, substeps=substeps, q0=q0, seed=2 * seed,
                            angle_noise=angle_noise)
        self.follower = Plant(robot, board, dt=gains.dt, substeps=substeps, q0=q0, seed=2 * seed + 1,
                              angle_noise=angle_noise)
        self.leader_ctrl = HybridController(robot, gains, self.leader.measure())
        self.follower_ctrl = HybridController(robot, gains, self.follower.measure())
        self.leader_state: ArmState = self.leader_ctrl.state
        self.follower_state: ArmState = self.follower_ctrl.state
        self.k = 0

    def step(self, tau_operator: np.ndarray | None = None) -> None:
        """One control period: both arms sense, both command, both plants advance.

        Args:
            tau_operator: Joint torque the operator's hand applies to the leader [N·m], (7,).
        """
        sl = self.leader_ctrl.sense(self.leader.measure())
        sf = self.follower_ctrl.sense(self.follower.measure())
        tl = self.leader_ctrl.command(sf.theta, sf.omega, sf.tau)
        tf = self.follower_ctrl.command(sl.theta, sl.omega, sl.tau)
        self.leader.step(tl, tau_operator)
        self.follower.step(tf)
        self.leader_state, self.follower_state = sl, sf
        self.k += 1
