"""The lower layer's training data, made the paper's way.

From each demonstration (2 ms samples) the follower state ``f = [θ, θ̇, τ]`` and the
leader state ``l = [θ, θ̇, τ]`` of the six used joints are taken (18 channels each,
:func:`~efb_pin.state.arm_state`; J3 is locked). ``τ`` is the reaction-force-observer
torque (``ArmRecord.tau``), θ̇ the pseudo-derivative (``ArmRecord.omega``).

Recipe (:class:`~efb_pin.presets.Recipe`, the paper's values as defaults):

1. Teacher data only (the targets) are low-passed at 20 rad/s on the 2 ms signals
   (:func:`~efb_pin.control.filters.offline_lowpass`); the network's inputs stay raw.
2. Down-sampling ×10 with shifted starts: for offset ``o`` in ``0..stride-1`` the coarse
   sequence is ``x_j = fine[o + stride·j]`` (20 ms steps), ``stride`` sequences per demo.
3. Pairs at coarse (network) step ``j``: input ``[f_j, upper_j]`` with ``f_j`` the raw
   follower state and ``upper_j`` the chosen channels (:data:`UPPER_CONTENTS`) of the raw
   follower state at the upper layer's held target ``min(R·⌊j/R⌋ + H, L)`` of the SAME
   shifted sequence (H = ``Recipe.horizon``, R = ``Recipe.refresh`` network steps, L its
   last step; :func:`~efb_pin.run_settings.held_target_indices`) — exactly what the
   runtime's replayed upper layer gives at network step ``j`` (the paper: f_upper(k+10),
   updated every ten steps). Target ``[f_{j+1}, l_{j+1}]`` from the low-passed data. The
   last coarse step has no target and is dropped.
4. Sequences are padded to one length by repeating their last row (inputs and targets);
   a mask marks the real steps. Like the paper, training uses the padded steps too (the
   loss is not masked); the mask is kept for anyone who wants a masked metric.
5. z-score normalisation with statistics from the training demonstrations only
   (:class:`Normalizer`); Gaussian noise of variance ``noise_var`` is added to the
   normalised inputs during training (:func:`add_input_noise`).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from .._checks import check_array, check_items
from ..control.filters import offline_lowpass
from ..recording import Demonstration
from ..errors import InvalidInput, check_choice
from ..run_settings import held_target_indices
from ..presets import Recipe
from ..state import STATE_DIM, USED_JOINTS, arm_state

__all__ = [
    "STD_FLOOR",
    "UPPER_CONTENTS",
    "Normalizer",
    "SequenceDataset",
    "add_input_noise",
    "build_dataset",
    "coarse_pairs",
    "data_hash",
    "fit_normalizer",
    "make_sequence_dataset",
    "pad_last",
    "split_demonstrations",
    "upper_dim",
]

_N = len(USED_JOINTS)
UPPER_CONTENTS: dict[str, tuple[int, ...]] = {
    "theta": tuple(range(_N)),
    "theta,dtheta": tuple(range(2 * _N)),
    "theta,dtheta,tau": tuple(range(3 * _N)),
}
"""Upper-layer content name → indices of the follower-state channels it carries (6, 12, 18).

The names spell the paper's f^upper = [θ], [θ, θ̇], [θ, θ̇, τ]; they are stored in every
checkpoint, study key and command line, so θ̇ keeps its ``dtheta`` there (the channel is
``omega`` in :data:`~efb_pin.state.STATE_NAMES` and in the recordings)."""

STD_FLOOR = 1e-6
"""A channel whose training std is below this is treated as constant: its std is set to 1."""


def upper_dim(upper: str) -> int:
    """Number of channels of the upper-layer content ``upper`` (6, 12 or 18)."""
    check_choice("upper", upper, UPPER_CONTENTS)
    return len(UPPER_CONTENTS[upper])


def _check_demos(demos: Sequence[Demonstration], what: str, recipe: Recipe) -> list[Demonstration]:
    demos = check_items(demos, what, Demonstration)
    if not demos:
        raise InvalidInput(f"{what} is empty; at least one Demonstration is needed")
    for i, d in enumerate(demos):
        if not math.isclose(d.dt, recipe.dt, rel_tol=1e-9):
            raise InvalidInput(f"{what}[{i}].dt={d.dt} s does not match Recipe.dt={recipe.dt} s")
        if len(d) < 2 * recipe.stride:
            raise InvalidInput(
                f"{what}[{i}] has T={len(d)} samples; at least 2*stride={2 * recipe.stride} are needed"
            )
    return demos


def coarse_pairs(
    demo: Demonstration, upper: str = "theta,dtheta,tau", recipe: Recipe = Recipe()
) -> list[tuple[np.ndarray, np.ndarray]]:
    """The (input, target) sequences of one demonstration in PHYSICAL units, one per offset.

    Element ``o`` (offset ``o`` in ``0..stride-1``) is ``(inputs, targets)``:

    * ``inputs`` (L_o, 18 + n_upper): row ``j`` is ``[f(o + s·j), f(o + s·u_j)[upper]]``
      from the raw follower state (``s`` = stride), ``u_j = min(R·⌊j/R⌋ + H, L_o)`` the
      upper layer's held target (H, R from the recipe);
    * ``targets`` (L_o, 36): row ``j`` is ``[f̃, l̃](o + s·(j+1))``, the low-passed follower
      and leader states.

    ``L_o = len(range(o, T, s)) - 1``. The demo needs T >= 2·stride samples.
    """
    check_choice("upper", upper, UPPER_CONTENTS)
    (demo,) = _check_demos([demo], "demo", recipe)
    ch = list(UPPER_CONTENTS[upper])
    f_raw = arm_state(demo.follower)
    l_raw = arm_state(demo.leader)
    teacher = np.concatenate([f_raw, l_raw], axis=1)
    teacher = offline_lowpass(
        teacher, recipe.cutoff, recipe.dt, zero_phase=recipe.filter_mode == "zero_phase"
    )
    out = []
    s = recipe.stride
    for o in range(s):
        idx = np.arange(o, len(demo), s)
        cur, nxt = idx[:-1], idx[1:]
        up = idx[held_target_indices(len(cur), recipe.timing, len(idx) - 1)]
        inputs = np.concatenate([f_raw[cur], f_raw[up][:, ch]], axis=1)
        out.append((inputs, teacher[nxt]))
    return out


def pad_last(
    seqs: Sequence[np.ndarray], length: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Pad sequences (L_i, D) to one length by repeating each one's last row.

    Returns ``(padded (N, L, D), mask (N, L) bool)`` with ``L = length or max L_i`` and
    ``mask[i, t]`` True for the real steps ``t < L_i``.
    """
    if not seqs:
        raise InvalidInput("pad_last needs at least one sequence")
    lengths = [len(s) for s in seqs]
    if min(lengths) < 1:
        raise InvalidInput(f"pad_last cannot pad an empty sequence (lengths {lengths})")
    d = seqs[0].shape[1:]
    if any(s.shape[1:] != d for s in seqs):
        raise InvalidInput(
            f"pad_last: sequences have different row shapes {sorted({s.shape[1:] for s in seqs})}"
        )
    L = max(lengths) if length is None else int(length)
    if L < max(lengths):
        raise InvalidInput(
            f"pad_last: length={length} is shorter than the longest sequence ({max(lengths)})"
        )
    out = np.empty((len(seqs), L) + d, dtype=np.result_type(*seqs))
    mask = np.zeros((len(seqs), L), dtype=bool)
    for i, s in enumerate(seqs):
        n = len(s)
        out[i, :n] = s
        out[i, n:] = s[-1]
        mask[i, :n] = True
    return out, mask


@dataclass(frozen=True, eq=False)
class Normalizer:
    """Per-channel z-score ``z = (x - mean) / std`` for follower and leader states.

    One (mean, std) set for the 18 follower channels, used for the current state, the
    upper-layer input (its channel subset) and the predicted follower state alike; a
    separate set for the 18 leader channels. Statistics come from the training data only.

    Attributes:
        f_mean, f_std: follower channel means / stds, (18,), physical units.
        l_mean, l_std: leader channel means / stds, (18,), physical units.
    """

    f_mean: np.ndarray
    f_std: np.ndarray
    l_mean: np.ndarray
    l_std: np.ndarray

    def __post_init__(self) -> None:
        for name in ("f_mean", "f_std", "l_mean", "l_std"):
            arr = check_array(getattr(self, name), f"Normalizer.{name}", (STATE_DIM,), readonly=True)
            if name.endswith("std") and np.any(arr <= 0):
                raise InvalidInput(f"Normalizer.{name} must be positive, got {arr.tolist()}")
            object.__setattr__(self, name, arr)

    def _f(self, channels: Sequence[int] | None) -> tuple[np.ndarray, np.ndarray]:
        if channels is None:
            return self.f_mean, self.f_std
        ch = list(channels)
        return self.f_mean[ch], self.f_std[ch]

    def normalize_f(self, x: np.ndarray, channels: Sequence[int] | None = None) -> np.ndarray:
        """Follower values (..., 18), or (..., len(channels)) of those channels, to z-scores."""
        m, s = self._f(channels)
        return (np.asarray(x, dtype=np.float64) - m) / s

    def denormalize_f(self, z: np.ndarray, channels: Sequence[int] | None = None) -> np.ndarray:
        """Inverse of :meth:`normalize_f`."""
        m, s = self._f(channels)
        return np.asarray(z, dtype=np.float64) * s + m

    def normalize_l(self, x: np.ndarray) -> np.ndarray:
        """Leader values (..., 18) to z-scores."""
        return (np.asarray(x, dtype=np.float64) - self.l_mean) / self.l_std

    def denormalize_l(self, z: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`normalize_l`."""
        return np.asarray(z, dtype=np.float64) * self.l_std + self.l_mean

    def to_dict(self) -> dict:
        """JSON-safe dict of lists."""
        return {k: getattr(self, k).tolist() for k in ("f_mean", "f_std", "l_mean", "l_std")}

    @classmethod
    def from_dict(cls, d: dict) -> Normalizer:
        """Inverse of :meth:`to_dict`."""
        keys = ("f_mean", "f_std", "l_mean", "l_std")
        missing = [k for k in keys if k not in d]
        if missing:
            raise InvalidInput(f"Normalizer dict lacks {missing}; needs {list(keys)}")
        return cls(**{k: d[k] for k in keys})


def fit_normalizer(train_demos: Sequence[Demonstration]) -> Normalizer:
    """Per-channel mean and std (population, ddof=0) over every 2 ms sample of the raw
    follower / leader states of ``train_demos``; a std below :data:`STD_FLOOR` becomes 1."""
    demos = check_items(train_demos, "train_demos", Demonstration)
    if not demos:
        raise InvalidInput("fit_normalizer needs at least one training Demonstration")
    f = np.concatenate([arm_state(d.follower) for d in demos], axis=0)
    l = np.concatenate([arm_state(d.leader) for d in demos], axis=0)

    def stats(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m = x.mean(axis=0)
        s = x.std(axis=0)
        return m, np.where(s < STD_FLOOR, 1.0, s)

    fm, fs = stats(f)
    lm, ls = stats(l)
    return Normalizer(f_mean=fm, f_std=fs, l_mean=lm, l_std=ls)


@dataclass(frozen=True, eq=False)
class SequenceDataset:
    """Padded, normalised training sequences (float32 tensors, no noise added).

    Attributes:
        inputs: (N, L, 18 + n_upper) ``[z(f_j), z(f_{u_j})[upper]]``, ``u_j`` the held target.
        targets: (N, L, 36) ``[z(f̃_{j+1}), z_l(l̃_{j+1})]``.
        mask: (N, L) bool, True on real (unpadded) steps.
        lengths: (N,) int64 real lengths.
        source: (N, 2) int64 ``(demo index, offset)`` of each sequence.
        upper: the upper-layer content name.
    """

    inputs: torch.Tensor
    targets: torch.Tensor
    mask: torch.Tensor
    lengths: torch.Tensor
    source: torch.Tensor
    upper: str

    def __len__(self) -> int:
        return int(self.inputs.shape[0])

    @property
    def d_in(self) -> int:
        return int(self.inputs.shape[-1])

    @property
    def d_out(self) -> int:
        return int(self.targets.shape[-1])

    @property
    def seq_len(self) -> int:
        return int(self.inputs.shape[1])


def make_sequence_dataset(
    demos: Sequence[Demonstration],
    normalizer: Normalizer,
    upper: str = "theta,dtheta,tau",
    recipe: Recipe = Recipe(),
) -> SequenceDataset:
    """Pairs of every demo and offset (:func:`coarse_pairs`), normalised and padded."""
    check_choice("upper", upper, UPPER_CONTENTS)
    demos = _check_demos(demos, "demos", recipe)
    ch = list(UPPER_CONTENTS[upper])
    ins, outs, src = [], [], []
    for i, demo in enumerate(demos):
        for o, (x, y) in enumerate(coarse_pairs(demo, upper, recipe)):
            zx = np.concatenate(
                [
                    normalizer.normalize_f(x[:, :STATE_DIM]),
                    normalizer.normalize_f(x[:, STATE_DIM:], ch),
                ],
                axis=1,
            )
            zy = np.concatenate(
                [
                    normalizer.normalize_f(y[:, :STATE_DIM]),
                    normalizer.normalize_l(y[:, STATE_DIM:]),
                ],
                axis=1,
            )
            ins.append(zx)
            outs.append(zy)
            src.append((i, o))
    lengths = [len(x) for x in ins]
    px, mask = pad_last(ins)
    py, _ = pad_last(outs)
    return SequenceDataset(
        inputs=torch.from_numpy(px.astype(np.float32)),
        targets=torch.from_numpy(py.astype(np.float32)),
        mask=torch.from_numpy(mask),
        lengths=torch.tensor(lengths, dtype=torch.int64),
        source=torch.tensor(src, dtype=torch.int64),
        upper=upper,
    )


def build_dataset(
    train_demos: Sequence[Demonstration],
    val_demos: Sequence[Demonstration],
    upper: str = "theta,dtheta,tau",
    recipe: Recipe = Recipe(),
) -> tuple[SequenceDataset, SequenceDataset, Normalizer]:
    """Training and validation datasets plus the normalizer fitted on ``train_demos`` only.

    Each set is padded to its own longest sequence. Raises :class:`InvalidInput` for an
    unknown ``upper``, an empty set, a demo too short or with a ``dt`` other than the recipe's.
    """
    check_choice("upper", upper, UPPER_CONTENTS)
    train_demos = _check_demos(train_demos, "train_demos", recipe)
    val_demos = _check_demos(val_demos, "val_demos", recipe)
    norm = fit_normalizer(train_demos)
    return (
        make_sequence_dataset(train_demos, norm, upper, recipe),
        make_sequence_dataset(val_demos, norm, upper, recipe),
        norm,
    )


def add_input_noise(
    inputs: torch.Tensor, noise_var: float, generator: torch.Generator
) -> torch.Tensor:
    """``inputs`` plus fresh Gaussian noise of variance ``noise_var`` (normalised units)."""
    if noise_var == 0:
        return inputs
    noise = torch.randn(inputs.shape, generator=generator, dtype=inputs.dtype)
    return inputs + noise * math.sqrt(noise_var)


def split_demonstrations(
    demos: Sequence[Demonstration], n_train: int = 5, n_val: int = 2
) -> tuple[list[Demonstration], list[Demonstration]]:
    """The first ``n_train`` demos for training, the next ``n_val`` for validation.

    Further demos are left out. Raises :class:`InvalidInput` if fewer than
    ``n_train + n_val`` are given.
    """
    from .._checks import check_int

    demos = check_items(demos, "demos", Demonstration)
    n_train = check_int(n_train, "n_train", 1)
    n_val = check_int(n_val, "n_val", 1)
    if len(demos) < n_train + n_val:
        raise InvalidInput(
            f"got {len(demos)} demonstrations; n_train={n_train} + n_val={n_val} = {n_train + n_val} are needed"
        )
    return demos[:n_train], demos[n_train : n_train + n_val]


def data_hash(demos: Sequence[Demonstration]) -> str:
    """SHA-256 (hex) over each demo's character, seed, dt and every array (name, dtype,
    shape, bytes), in order. ``meta`` is not included."""
    h = hashlib.sha256()
    for d in demos:
        h.update(f"demo|{d.character}|{d.seed}|{d.dt!r}|".encode())
        for name, arr in d.arrays().items():
            a = np.ascontiguousarray(arr)
            h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
            h.update(a.tobytes())
    return h.hexdigest()
