"""Learning the lower layer: the data recipe, the networks, training and the run-time wrapper."""

from .data import (
    STATE_DIM,
    STATE_NAMES,
    UPPER_CONTENTS,
    USED_JOINTS,
    Normalizer,
    Recipe,
    SequenceDataset,
    arm_state,
    build_dataset,
    coarse_pairs,
    data_hash,
    fit_normalizer,
    lowpass,
    split_demonstrations,
    upper_dim,
)
from .lower_layer import LowerLayer
from .models import MODEL_KINDS, LSTMLowerLayer, MLPLowerLayer, make_model, parameter_count
from .train import TrainResult, load_lower_layer, save_checkpoint, train_lower_layer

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
    "lowpass",
    "make_model",
    "parameter_count",
    "save_checkpoint",
    "split_demonstrations",
    "train_lower_layer",
    "upper_dim",
]
