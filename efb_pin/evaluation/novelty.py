"""How new a recording is to a trained lower layer: the distance of its states from the
training data.

A character the network was not taught can lie close to what it was taught (strokes and
speeds it has seen in the 'A') or far from it; the alphabet study sets the feedback's effect
on each character against this distance, to see whether feedback helps most where the
network is furthest from its data.
"""

from __future__ import annotations

import numpy as np

from .._checks import check_int
from ..state import arm_state

__all__ = ["novelty"]


def novelty(recording, train_demos, normalizer, stride: int = 10) -> float:
    """How far a recording's states lie from the training data [z-units].

    The mean, over the recording's network steps (every ``stride``-th 2 ms sample), of the
    distance from its follower state (18 channels: angle, velocity and torque of the six
    used joints, z-scored with ``normalizer``, the lower layer's training statistics) to the
    nearest training state (every network step of every demonstration of ``train_demos``).

    Args:
        recording: a :class:`~efb_pin.recording.Demonstration` (its ``follower`` is used).
        train_demos: the training :class:`~efb_pin.recording.Demonstration`\\ s.
        normalizer: the lower layer's :class:`~efb_pin.learning.dataset.Normalizer`.
        stride: samples per network step (10: the paper's 20 ms steps).
    """
    stride = check_int(stride, "stride", 1)
    z = normalizer.normalize_f(arm_state(recording.follower)[::stride])
    ref = np.concatenate([normalizer.normalize_f(arm_state(d.follower)[::stride])
                          for d in train_demos])
    # squared distances of every (recording, training) pair of states, (n_rec, n_train),
    # by |a|² + |b|² - 2 a·b: one matrix product instead of an (n_rec, n_train, 18) array
    d2 = (np.sum(z**2, axis=1)[:, None] + np.sum(ref**2, axis=1)[None, :] - 2.0 * z @ ref.T)
    return float(np.mean(np.sqrt(np.maximum(d2.min(axis=1), 0.0))))
