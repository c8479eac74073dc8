"""N trials of the writing task in lockstep on the batched plant, as one Gymnasium vector
environment (``gymnasium.make_vec("efb_pin/CharacterWriting-v0", num_envs=N)``, its
``vector_entry_point``): not N environments, one :class:`~efb_pin.dynamics.batch.BatchPlant`
of N arms under one hybrid controller with a batch axis, stepped by the same tick as the
single environment (:class:`~efb_pin.gym.env.WritingTrials`). With ``aba="loop"`` (the
default) each row is, to the bit, the single environment's episode of its seed
(``tests/test_gym.py``); ``aba="parallel"`` is Pinocchio's ``abaInParallel`` (faster, a
statistical twin; see :mod:`efb_pin.dynamics.batch`).

The trials replay one recording, so they end together at its end (``truncated``). A trial
that diverges is ``terminated`` and then stands still (its observation its last, reward 0,
neither flag) until the batch is reset: the autoreset mode is ``DISABLED`` (a row of a
lockstep batch cannot restart alone); ``reset`` resets every trial (a ``reset_mask`` must
be all true).

``info`` follows Gymnasium's vector convention: per key an array over the N trials and a
mask ``_key`` saying which hold a value: ``clipped`` (each trial's steps with a clipped
action) every step; at a trial's end the paper's metrics (:data:`~efb_pin.gym.env.
METRIC_KEYS`) and ``is_success``.
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from ..errors import InvalidInput
from ..run_settings import RunSettings
from ..state import STATE_DIM
from .env import (METRIC_KEYS, SUCCESS_IOU, UPPER_INDEX, CharacterWritingEnv, WritingTrials,
                  is_success, observation_space, world_settings)

__all__ = ["CharacterWritingVectorEnv"]


class CharacterWritingVectorEnv(gymnasium.vector.VectorEnv):
    """N trials of :class:`~efb_pin.gym.env.CharacterWritingEnv` in lockstep (see the module
    docstring).

    Args:
        num_envs: N.  aba: the batched plant's ABA (``"loop"``: the single env's bits).
        character, recording, collection_seed, index, settings, robot, board, gains,
            substeps, pen, render_mode, success_iou, metrics, world fields: as for
            :class:`~efb_pin.gym.env.CharacterWritingEnv` (``render`` draws trial 0).
    """

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.DISABLED}

    def __init__(self, num_envs: int = 1, character: str = "A",
                 recording=None, collection_seed: int = 0, index: int = UPPER_INDEX,
                 settings: RunSettings | None = None, robot=None, board=None, gains=None,
                 substeps: int | None = None, pen: bool = True, render_mode: str | None = None,
                 success_iou: float = SUCCESS_IOU, metrics: bool = True, aba: str = "loop",
                 **world):
        from .._checks import MAX_TRIALS, check_int

        self.num_envs = check_int(num_envs, "num_envs", 1, MAX_TRIALS)
        # the single env checks and holds the configuration (it builds no plant until reset)
        self._env = CharacterWritingEnv(character, recording, collection_seed, index,
                                        world_settings(settings, **world), robot, board, gains,
                                        substeps, pen, render_mode, success_iou, metrics)
        self.render_mode = render_mode
        self.aba = aba
        # the robot's limits, else the recording's rig's (the single env's)
        self.single_action_space = self._env.action_space
        self.single_observation_space = observation_space(bool(pen))
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.trials: WritingTrials | None = None
        self._clipped = np.zeros(self.num_envs, dtype=np.int64)

    def reset(self, *, seed=None, options: dict | None = None):
        """Reset every trial: ``seed`` an int s (trials s, s+1, ...), a list of N seeds, or
        None (drawn from ``self.np_random``); ``options`` as the single env's."""
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is not None and not np.all(mask):
            raise InvalidInput("the trials run in lockstep: a reset resets them all "
                               "(reset_mask must be all true)")
        if isinstance(seed, (list, tuple, np.ndarray)):
            seeds = [int(s) for s in seed]
            if len(seeds) != self.num_envs:
                raise InvalidInput(f"seed must hold {self.num_envs} seeds, got {len(seeds)}")
            super().reset(seed=seeds[0])
        else:
            super().reset(seed=seed)
            if seed is not None:
                seeds = [int(seed) + i for i in range(self.num_envs)]
            else:
                seeds = [int(s) for s in self.np_random.integers(2**31, size=self.num_envs)]
        if options:
            self._env.configure(options)
            if self._env.action_space is not self.single_action_space:  # another rig's
                self.single_action_space = self._env.action_space
                self.action_space = batch_space(self.single_action_space, self.num_envs)
        c = self._env.config
        self.trials = WritingTrials(self._env.recording(), c["settings"], seeds, c["robot"],
                                    c["board"], c["gains"], c["substeps"], self._env.pen,
                                    self.aba)
        self._clipped[:] = 0
        return self.trials.observation(), {"seed": np.array(seeds),
                                           "_seed": np.ones(self.num_envs, dtype=bool)}

    def step(self, actions):
        if self.trials is None:
            raise InvalidInput("call reset() before step()")
        if self.trials.done.all():
            raise InvalidInput("every trial has ended: call reset()")
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, STATE_DIM):
            raise InvalidInput(f"actions must be ({self.num_envs}, {STATE_DIM}), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise InvalidInput("actions must be finite")
        box = self.single_action_space
        clipped = np.clip(a, box.low, box.high)
        self._clipped += np.any(clipped != a, axis=1) & ~self.trials.done
        reward, terminated, truncated = self.trials.step(clipped)
        info = {"clipped": self._clipped.copy(), "_clipped": np.ones(self.num_envs, bool)}
        ended = np.flatnonzero(terminated | truncated)
        if len(ended) and self._env.metrics:
            mask = np.zeros(self.num_envs, dtype=bool)
            mask[ended] = True
            values = {key: np.full(self.num_envs, None, dtype=object) for key in METRIC_KEYS}
            success = np.zeros(self.num_envs, dtype=bool)
            for b in ended:
                _, m = self.trials.metrics(b)
                for key in METRIC_KEYS:
                    values[key][b] = m[key]
                success[b] = is_success(m, self._env.success_iou)
            for key in METRIC_KEYS:
                info[key], info[f"_{key}"] = values[key], mask
            info["is_success"], info["_is_success"] = success, mask
        return self.trials.observation(), reward, terminated, truncated, info

    # the first trial's board, as the single env draws it (the same attributes)
    render = CharacterWritingEnv.render
