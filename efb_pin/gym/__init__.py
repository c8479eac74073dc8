"""The writing task for Gymnasium clients (``pip install "efb_pin[gym]"``).

Importing this package registers ``efb_pin/CharacterWriting-v0`` (:data:`ENV_ID`;
``import efb_pin`` registers it too when gymnasium is already imported), so that::

    import gymnasium as gym
    import efb_pin.gym  # noqa: F401 (registers the environment)

    env = gym.make("efb_pin/CharacterWriting-v0", character="A")
    venv = gym.make_vec("efb_pin/CharacterWriting-v0", num_envs=16)  # the batched plant

The modules: :mod:`efb_pin.gym.env` (the environment, :class:`CharacterWritingEnv`),
:mod:`efb_pin.gym.policies` (the paper's runtime as a policy, :class:`LowerLayerPolicy`, and
the error feedback for any policy, :class:`ErrorFeedbackPolicy`), :mod:`efb_pin.gym.vector`
(N trials in lockstep on the batched plant, :class:`CharacterWritingVectorEnv`).
"""

from __future__ import annotations

import gymnasium

__all__ = ["ENV_ID", "CharacterWritingEnv", "CharacterWritingVectorEnv", "ErrorFeedbackPolicy",
           "LowerLayerPolicy", "register_envs"]

ENV_ID = "efb_pin/CharacterWriting-v0"
"""The environment's Gymnasium id."""

_HOMES = {"CharacterWritingEnv": "efb_pin.gym.env",
          "CharacterWritingVectorEnv": "efb_pin.gym.vector",
          "ErrorFeedbackPolicy": "efb_pin.gym.policies",
          "LowerLayerPolicy": "efb_pin.gym.policies"}


def register_envs() -> None:
    """Register :data:`ENV_ID` with Gymnasium (again: a no-op), its entry points named by
    string, so that registering loads nothing of the simulator. Its time limit is the
    recording's (the environment truncates), not Gymnasium's."""
    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(id=ENV_ID, entry_point="efb_pin.gym.env:CharacterWritingEnv",
                       vector_entry_point="efb_pin.gym.vector:CharacterWritingVectorEnv")


def __getattr__(name: str):
    if name in _HOMES:
        import importlib

        return getattr(importlib.import_module(_HOMES[name]), name)
    raise AttributeError(f"module 'efb_pin.gym' has no attribute {name!r}")


register_envs()
