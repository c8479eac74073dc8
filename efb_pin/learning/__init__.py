"""Learning the lower layer: its training data (the paper's recipe), the networks, training,
checkpoints and the run-time wrapper."""

from ..presets import Recipe
from ..state import STATE_DIM, STATE_NAMES, USED_JOINTS, arm_state
from .checkpoint import load_lower_layer, save_checkpoint
from .dataset import (
    UPPER_CONTENTS,
    Normalizer,
    SequenceDataset,
    build_dataset,
    coarse_pairs,
    data_hash,
    fit_normalizer,
    split_demonstrations,
    upper_dim,
)
from .lower_layer import LowerLayer
from .models import MODEL_KINDS, LSTMLowerLayer, MLPLowerLayer, make_model, parameter_count
from .train import TrainResult, train_lower_layer

__all__ = [
    "MODEL_KINDS",
    "STATE_DIM",
    "STATE_NAMES",
    "UPPER_CONTENTS",
    "USED_JOINTS",
    "LSTMLowerLayer",
    "LowerLayer",
    "MLPLowerLayer",
    "Normalizer",
    "Recipe",
    "SequenceDataset",
    "TrainResult",
    "arm_state",
    "build_dataset",
    "coarse_pairs",
    "data_hash",
    "fit_normalizer",
    "load_lower_layer",
    "make_model",
    "parameter_count",
    "save_checkpoint",
    "split_demonstrations",
    "train_lower_layer",
    "upper_dim",
]
