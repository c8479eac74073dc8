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
from .collect import CollectionSetup, collect_demonstrations, record_demonstration
from .control.bilateral import BilateralController
from .control.hybrid import HybridController
from .control.observers import DisturbanceObserver, ReactionForceObserver
from .control.operator import OperatorStyle, SimulatedOperator, Variation, plan_writing
from .control.presets import CRANE_X7_RIG, GAIN_PRESETS, ControlGains, get_gains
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

from .recording import ArmRecord, Demonstration, load_demonstrations, save_demonstrations

__version__ = "0.1.0"

# The learning side imports torch: loaded on first use, so that `import efb_pin` stays light.
_LAZY = {
    "LowerLayer": "efb_pin.learning.lower_layer",
    "Recipe": "efb_pin.learning.data",
    "train_lower_layer": "efb_pin.learning.train",
    "load_lower_layer": "efb_pin.learning.train",
    "RunSettings": "efb_pin.hierarchy.runtime",
    "run_autonomous": "efb_pin.hierarchy.runtime",
    "evaluate": "efb_pin.learning.evaluate",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'efb_pin' has no attribute {name!r}")

__all__ = [
    "CRANE_X7_RIG",
    "GAIN_PRESETS",
    "ArmRecord",
    "BilateralController",
    "CollectionSetup",
    "ControlGains",
    "Demonstration",
    "DisturbanceObserver",
    "HybridController",
    "LowerLayer",
    "OperatorStyle",
    "ReactionForceObserver",
    "Recipe",
    "RunSettings",
    "SimulatedOperator",
    "Variation",
    "collect_demonstrations",
    "evaluate",
    "get_gains",
    "load_demonstrations",
    "load_lower_layer",
    "plan_writing",
    "record_demonstration",
    "run_autonomous",
    "save_demonstrations",
    "train_lower_layer",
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


def __dir__():
    return sorted(set(globals()) | set(__all__))
