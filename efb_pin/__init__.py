"""efb_pin: the error-feedback imitation-learning study of Sato et al., simulated on Pinocchio.

A CRANE-X7 arm holding a pen (the plant), bilateral control of a leader and a follower with
disturbance and reaction-force observers (the control), a hierarchical lower layer learned
from demonstrations with error feedback at run time (the learning), and the paper's
evaluation (IoU of drawn characters, angular error).
"""

from .dynamics import (
    Plant,
    RobotModel,
    Whiteboard,
    load_crane_x7,
    load_robot,
    pen_jacobian,
    pen_position,
    solve_ik,
)
from .errors import (
    CheckpointError,
    EfbPinError,
    FileExistsRefused,
    InvalidInput,
    ModelLoadError,
    SimulationDiverged,
    UnknownCharacter,
    UnreachableBoard,
)

__version__ = "0.1.0"

__all__ = [
    "CheckpointError",
    "EfbPinError",
    "FileExistsRefused",
    "InvalidInput",
    "ModelLoadError",
    "Plant",
    "RobotModel",
    "SimulationDiverged",
    "UnknownCharacter",
    "UnreachableBoard",
    "Whiteboard",
    "__version__",
    "load_crane_x7",
    "load_robot",
    "pen_jacobian",
    "pen_position",
    "solve_ik",
]
