"""Training the lower layer the paper's way.

A run folder holds::

    best.safetensors  best.json    weights with the lowest validation loss + sidecar
    last.safetensors  last.json    weights after the last epoch + sidecar
    history.json                   per-epoch losses
    loss.png                       train / validation loss vs epoch (log y)

The checkpoint pairs (weights + JSON sidecar) are written and read back by
:mod:`efb_pin.learning.checkpoint`.

The folder is built aside, in ``<run folder>.partial`` (:data:`PARTIAL_SUFFIX`): during the
training it holds ``best.*`` from the first epoch on and, every 50 epochs, ``last.*``,
``history.json`` and the best epoch so far in ``best.*`` (so a progress display reads
``<run folder>.partial/last.json``); at the end ``best.*`` of the best epoch, then
``last.json`` of the final epoch is written last and the folder is renamed into place
whole (exchanged with the old one under ``overwrite``). The run folder is therefore
absent, the old complete run or the new complete run, never a mix. An interrupted
training leaves its ``.partial`` folder (loadable with ``allow_unfinished=True``); the next
training into the same run folder replaces it.
"""

from __future__ import annotations

import contextlib
import copy
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .._checks import MAX_THREADS, check_instance, check_items, check_path, check_seed
from .._io import PARTIAL_SUFFIX, StagedDir, atomic_path, check_output_dir, write_text_atomic
from .._progress import progress_bar
from .._stop import check_stop
from .._version import __version__, machine_info
from ..dynamics.model import DEFAULT_RIG, Rig, rig_of_meta
from ..recording import Demonstration
from ..errors import InvalidInput, TrainingDiverged, check_choice
from ..presets import Recipe
from ..state import STATE_DIM
from .checkpoint import CHECKPOINT_FORMAT, CHECKPOINT_VERSION, save_checkpoint
from .dataset import (
    UPPER_CONTENTS,
    Normalizer,
    SequenceDataset,
    add_input_noise,
    build_dataset,
    data_hash,
)
from .lower_layer import LowerLayer
from .models import MODEL_KINDS, make_model

__all__ = [
    "PARTIAL_SUFFIX",
    "PRECISIONS",
    "RUN_FILES",
    "TRAINING_VERSION",
    "TrainResult",
    "bfloat16_supported",
    "train_lower_layer",
    "validation_loss",
]

TRAINING_VERSION = "2"
"""Identity of the training algorithm (data recipe + model + loop) for content-addressed
stores: a trained lower layer is determined by its data, its settings and this string.
Bump it whenever a change alters the trained tensors; ``tests/test_golden.py`` pins the
tensors of a short training so that such a change cannot go unnoticed."""
RUN_FILES = (
    "best.safetensors",
    "best.json",
    "last.safetensors",
    "last.json",
    "history.json",
    "loss.png",
)
_SAVE_EVERY = 50  # epochs between refreshes of last.* and history.json during a run


@dataclass(frozen=True, eq=False)
class TrainResult:
    """What :func:`train_lower_layer` returns.

    Attributes:
        model: the network holding the BEST (lowest validation loss) weights, in eval mode.
        normalizer: statistics of the training demonstrations.
        config: the best checkpoint's sidecar dict (see the module docstring).
        history: ``{"epoch": [...], "train_loss": [...], "val_loss": [...],
            "val_loss_masked": [...]}``; epochs count from 1; losses are MSE in normalised units.
        best_epoch: epoch (from 1) of the best validation loss.
        best_val_loss: that loss.
        out_dir: the run folder, or None if nothing was written.
    """

    model: nn.Module
    normalizer: Normalizer
    config: dict
    history: dict
    best_epoch: int
    best_val_loss: float
    out_dir: Path | None

    def lower_layer(self) -> LowerLayer:
        """A run-time :class:`LowerLayer` over the best weights (shares the model)."""
        return LowerLayer(self.model, self.normalizer, self.config["upper"], self.config)


def validation_loss(model: nn.Module, data: SequenceDataset) -> tuple[float, float]:
    """``(mse, masked_mse)`` of ``model`` on ``data`` without noise, normalised units.

    ``mse`` averages over every padded step (the training definition); ``masked_mse``
    over the real steps only.
    """
    was_training = model.training
    model.eval()
    with torch.no_grad():
        pred, _ = model(data.inputs)
        err = (pred - data.targets) ** 2
        mse = float(err.mean())
        m = data.mask.unsqueeze(-1).expand_as(err)
        masked = float(err[m].mean())
    model.train(was_training)
    return mse, masked


def _sidecar(base: dict, epoch: int, train_loss: float, val_loss: float, which: str) -> dict:
    out = dict(base)
    out.update(
        epoch=int(epoch), train_loss=float(train_loss), val_loss=float(val_loss), which=which
    )
    return out


def _plot_losses(path: Path, history: dict, title: str, overwrite: bool) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.0))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.plot(history["epoch"], history["train_loss"], label="train (with input noise)")
    ax.plot(history["epoch"], history["val_loss"], label="validation")
    if all(v > 0 for v in history["train_loss"] + history["val_loss"]):
        ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (normalised units)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    with atomic_path(path, overwrite) as tmp:
        fig.savefig(tmp, format="png", dpi=100)


PRECISIONS = ("float32", "bfloat16")
"""Training precisions of :func:`train_lower_layer`."""


def bfloat16_supported() -> bool:
    """Whether this CPU multiplies bfloat16 in hardware (AVX-512 BF16 or AMX), so that
    ``precision="bfloat16"`` is worth it."""
    cpu = getattr(torch, "cpu", None)
    checks = ("_is_amx_tile_supported", "_is_avx512_bf16_supported")
    return any(bool(getattr(cpu, name, lambda: False)()) for name in checks)


def _autocast(precision: str):
    """None for float32, else a factory of the CPU autocast context of ``precision``."""
    check_choice("precision", precision, PRECISIONS)
    if precision == "float32":
        return None
    if not bfloat16_supported():
        raise InvalidInput(
            f"precision={precision!r} needs a CPU that multiplies bfloat16 (AVX-512 BF16 or "
            "AMX); this one does not: train in float32"
        )
    return lambda: torch.autocast("cpu", dtype=torch.bfloat16)


def train_lower_layer(
    train_demos: Sequence[Demonstration],
    val_demos: Sequence[Demonstration],
    model: str = "mlp",
    upper: str = "theta,dtheta,tau",
    recipe: Recipe = Recipe(),  # noqa: B008 - frozen, never mutated
    seed: int = 0,
    out_dir: str | os.PathLike | None = None,
    progress: bool = True,
    overwrite: bool = False,
    threads: int | None = None,
    precision: str = "float32",
) -> TrainResult:
    """Train a lower layer on ``train_demos``, selecting the epoch by ``val_demos``.

    MSE loss over the padded sequences (all steps, like the paper), Adam(``recipe.lr``),
    minibatches of ``recipe.batch_size`` sequences shuffled each epoch, fresh input noise
    of variance ``recipe.noise_var`` each epoch. The MLP is applied per time step, the
    LSTM over whole sequences from a zero state. Deterministic for a given ``seed`` and
    thread count: ``threads`` (recorded in the sidecar) sets torch's intra-op threads for
    the training and restores them afterwards; None keeps the caller's setting. With
    ``out_dir``, writes the run folder described in the module docstring (built aside and
    renamed into place whole); an existing non-empty folder is refused before training
    starts unless ``overwrite``, and so is a folder holding other files than a run's.

    ``precision`` (one of :data:`PRECISIONS`): ``"float32"`` (the default, what every stored
    training used), or ``"bfloat16"``, which runs the forward pass under CPU autocast to
    bfloat16 (weights, optimiser and loss stay float32; validation and the saved network are
    float32), on CPUs whose matrix units multiply bfloat16 (:func:`bfloat16_supported`), where
    the MLP recipe trains about twice as fast (``benchmarks/bench_learning.py``). The
    sidecar records a precision other than float32.
    """
    check_threads(threads)
    with torch_threads(threads):
        return _train(
            train_demos, val_demos, model, upper, recipe, seed, out_dir, progress, overwrite,
            precision,
        )


def check_threads(threads) -> None:
    """Refuse a ``threads`` that is not None or an int from 1 to MAX_THREADS."""
    if threads is not None and (
        isinstance(threads, bool) or not isinstance(threads, (int, np.integer))
        or not 1 <= threads <= MAX_THREADS  # more than any machine's cores
    ):
        raise InvalidInput(f"threads={threads!r} must be an int from 1 to {MAX_THREADS} or None")


@contextlib.contextmanager
def torch_threads(threads: int | None):
    """torch's intra-op threads set to ``threads`` (None: left alone) for the block, then
    restored."""
    prev = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(int(threads))
    try:
        yield
    finally:
        torch.set_num_threads(prev)


def check_training(train_demos, val_demos, model, upper, recipe, precision):
    """The arguments every training shares, checked before any work: ``(train_demos,
    val_demos, autocast)`` (lists; the autocast factory of :func:`_autocast`)."""
    train_demos = check_items(train_demos, "train_demos", Demonstration)
    val_demos = check_items(val_demos, "val_demos", Demonstration)
    check_choice("model", model, MODEL_KINDS)
    autocast = _autocast(precision)
    check_choice("upper", upper, UPPER_CONTENTS)
    check_instance(recipe, "recipe", Recipe)
    training_rig(train_demos, val_demos)  # one rig, or refused before any work
    return list(train_demos), list(val_demos), autocast


def training_rig(train_demos: Sequence[Demonstration], val_demos: Sequence[Demonstration]) -> Rig:
    """The rig every training and validation demonstration was recorded on (their
    ``meta['robot']['name']``, :func:`~efb_pin.dynamics.model.rig_of_meta`), else
    :class:`InvalidInput` naming the rigs found: a lower layer learns one arm's dynamics."""
    rigs = {rig.name: rig for rig in (rig_of_meta(d.meta) for d in [*train_demos, *val_demos])}
    if len(rigs) > 1:
        raise InvalidInput(f"the training and validation demonstrations were recorded on "
                           f"{len(rigs)} rigs {sorted(rigs)}; a lower layer is trained on one")
    return next(iter(rigs.values()), rig_of_meta({}))


def base_sidecar(model: str, upper: str, recipe: Recipe, seed: int, net: nn.Module,
                 train: SequenceDataset, norm: Normalizer, train_demos: list,
                 val_demos: list, precision: str, extra: dict | None = None) -> dict:
    """The sidecar fields every checkpoint of one training shares (its identity, plus the
    machine): see :mod:`efb_pin.learning.checkpoint`. ``extra`` (e.g. ``{"batched": G}``)
    is part of the identity. ``robot``, the rig the demonstrations were recorded on
    (:func:`training_rig`), is written only for a rig other than the default one, so that
    the default rig's sidecars, run ids and store keys are those of before rigs existed; a
    sidecar without it is the default rig's."""
    rig = training_rig(train_demos, val_demos)
    return {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "model": model,
        "d_in": train.d_in,
        "d_out": train.d_out,
        "hidden": net.hidden,
        "upper": upper,
        "upper_channels": list(UPPER_CONTENTS[upper]),
        "recipe": recipe.to_dict(),
        "normalizer": norm.to_dict(),
        "data_hash": data_hash(train_demos + val_demos),
        "train_data_hash": data_hash(train_demos),
        "val_data_hash": data_hash(val_demos),
        "n_train_demos": len(train_demos),
        "n_val_demos": len(val_demos),
        "n_train_sequences": len(train),
        "seed": int(seed),
        "timing": recipe.timing.to_dict(),
        "torch_threads": torch.get_num_threads(),
        "training_version": TRAINING_VERSION,
        **({} if precision == "float32" else {"precision": precision}),
        **({} if rig.name == DEFAULT_RIG else {"robot": rig.name}),
        **(extra or {}),
        "efb_pin_version": __version__,
        "torch_version": torch.__version__,
        # where it was trained (CPU, code paths): stored beside, never in the run identity
        "machine": machine_info(),
    }


@contextlib.contextmanager
def deterministic_training():
    """torch's deterministic algorithms on (warn only) for the block, then restored."""
    prev_det = torch.are_deterministic_algorithms_enabled()
    prev_warn = torch.is_deterministic_algorithms_warn_only_enabled()
    torch.use_deterministic_algorithms(True, warn_only=True)
    # Deterministic mode also fills every new tensor with NaN by default, which costs the
    # LSTM ~40 % of its training time on CPU and changes no result (every element is
    # written before it is read): switched off for the training, restored after.
    prev_fill = torch.utils.deterministic.fill_uninitialized_memory
    torch.utils.deterministic.fill_uninitialized_memory = False
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(prev_det, warn_only=prev_warn)
        torch.utils.deterministic.fill_uninitialized_memory = prev_fill


class RunLog:
    """One network's record of a training: its history, its best epoch and, with ``out``,
    its run folder (module docstring), built aside from the start.

    Call :meth:`record` after every epoch, :meth:`finish` after the last, :meth:`release`
    in a ``finally`` clause (an interrupted training keeps its ``.partial`` folder), then
    :meth:`result`. ``net`` is read when a checkpoint is written: it must hold the epoch's
    weights when :meth:`record` and :meth:`finish` are called.

    The best weights are kept in memory at every improvement but written to ``best.*``
    only at the first epoch, with the 50-epoch refresh and at the end: about half of a
    1000-epoch MLP training's epochs improve on the best, and writing each of them cost
    ~30 ms, a fifth of the epoch (the trained tensors are the same either way).
    """

    def __init__(self, net: nn.Module, base: dict, recipe: Recipe, out: Path | None,
                 overwrite: bool, title: str):
        self.net, self.base, self.recipe, self.out = net, base, recipe, out
        self.overwrite, self.title = overwrite, title
        self.history: dict[str, list] = {
            "epoch": [],
            "train_loss": [],
            "val_loss": [],
            "val_loss_masked": [],
        }
        self._written: set[str] = set()
        self.best_state = copy.deepcopy(net.state_dict())
        self.best_epoch, self.best_val, self.best_side = 0, math.inf, None
        self._last: tuple[int, float, float] | None = None
        self._best_pending = False  # best_state improved since best.* was last written
        self.stage = StagedDir(out, overwrite, RUN_FILES, "run folder") if out is not None else None

    def _ow(self, name: str) -> bool:
        was = name in self._written
        self._written.add(name)
        return self.overwrite or was

    def _save(self, name: str, sidecar: dict, state: dict | None = None) -> None:
        save_checkpoint(
            self.stage.path / f"{name}.safetensors",
            self.net if state is None else state,
            sidecar,
            overwrite=self._ow(f"{name}.safetensors") | self._ow(f"{name}.json"),
        )

    def _save_best(self) -> None:
        """``best.*`` from the kept best weights, if they changed since the last write."""
        if self.stage is not None and self._best_pending:
            self._save("best", self.best_side, self.best_state)
            self._best_pending = False

    def _save_history(self) -> None:
        write_text_atomic(self.stage.path / "history.json",
                          json.dumps(self.history, indent=1) + "\n", self._ow("history.json"))

    def record(self, epoch: int, train_loss: float, val_loss: float, val_masked: float) -> None:
        """Epoch ``epoch`` is over: its losses into the history, the best weights kept
        (written at the first epoch), ``last.*``, ``best.*`` and the history refreshed every
        50 epochs. Raises
        :class:`TrainingDiverged` on a non-finite loss."""
        if not math.isfinite(train_loss) or not math.isfinite(val_loss):
            raise TrainingDiverged(
                f"training diverged at epoch {epoch}: train_loss={train_loss}, val_loss={val_loss}"
            )
        h = self.history
        h["epoch"].append(epoch)
        h["train_loss"].append(train_loss)
        h["val_loss"].append(val_loss)
        h["val_loss_masked"].append(val_masked)
        self._last = (epoch, train_loss, val_loss)
        if val_loss < self.best_val:
            self.best_epoch, self.best_val = epoch, val_loss
            self.best_state = copy.deepcopy(self.net.state_dict())
            self.best_side = _sidecar(self.base, epoch, train_loss, val_loss, "best")
            self._best_pending = True
            if "best.json" not in self._written:  # the first: an interrupted run has one
                self._save_best()
        if self.stage is not None and epoch % _SAVE_EVERY == 0 and epoch != self.recipe.epochs:
            self._save_best()
            self._save("last", _sidecar(self.base, epoch, train_loss, val_loss, "last"))
            self._save_history()

    def finish(self) -> None:
        """The training is over: the history, the loss plot, the final ``last.json`` last,
        then the folder published."""
        if self.stage is None:
            return
        self._save_best()
        self._save_history()
        _plot_losses(self.stage.path / "loss.png", self.history, self.title, self._ow("loss.png"))
        self._save("last", _sidecar(self.base, *self._last, "last"))
        self.stage.publish()

    def release(self) -> None:
        if self.stage is not None:
            self.stage.release()

    def result(self, normalizer: Normalizer) -> TrainResult:
        """The network with its best weights (eval mode) and the record."""
        self.net.load_state_dict(self.best_state)
        self.net.eval()
        assert self.best_side is not None
        return TrainResult(
            model=self.net,
            normalizer=normalizer,
            config=self.best_side,
            history=self.history,
            best_epoch=self.best_epoch,
            best_val_loss=self.best_val,
            out_dir=self.out,
        )


def run_title(model: str, upper: str) -> str:
    """The loss plot's title."""
    return f"{model} lower layer, upper = [{upper}]"


def _train(train_demos, val_demos, model, upper, recipe, seed, out_dir, progress, overwrite,
           precision="float32"):


    """The training itself; see :func:`train_lower_layer`."""
    train_demos, val_demos, autocast = check_training(
        train_demos, val_demos, model, upper, recipe, precision)
    seed = check_seed(seed, minimum=-(2**63))  # torch's range
    out = check_path(out_dir, "out_dir") if out_dir is not None else None
    if out is not None:  # before any work: a bad folder is found now, not after the training
        check_output_dir(out, overwrite, RUN_FILES, "run folder")

    train, val, norm = build_dataset(train_demos, val_demos, upper, recipe)

    torch.manual_seed(int(seed))
    net = make_model(model, train.d_in, 2 * STATE_DIM)
    gen = torch.Generator().manual_seed(int(seed))
    opt = torch.optim.Adam(net.parameters(), lr=recipe.lr)
    base = base_sidecar(model, upper, recipe, seed, net, train, norm, train_demos, val_demos,
                        precision)
    log = RunLog(net, base, recipe, out, overwrite, run_title(model, upper))
    n = len(train)
    bs = recipe.batch_size
    bar = None
    try:
        with deterministic_training():
            bar = progress_bar(
                range(1, recipe.epochs + 1),
                disable=not progress,
                desc=f"train {model} [{upper}]",
                unit="epoch",
            )
            for epoch in bar:  # closed in the finally clause
                net.train()
                perm = torch.randperm(n, generator=gen)
                noisy = add_input_noise(train.inputs, recipe.noise_var, gen)
                total = 0.0
                for start in range(0, n, bs):
                    check_stop()  # between minibatches, never inside torch (efb_pin._stop)
                    idx = perm[start : start + bs]
                    if autocast is None:
                        pred, _ = net(noisy[idx])
                    else:  # the forward pass in bfloat16, the loss in float32
                        with autocast():
                            pred, _ = net(noisy[idx])
                        pred = pred.float()
                    loss = nn.functional.mse_loss(pred, train.targets[idx])
                    opt.zero_grad(set_to_none=True)
                    loss.backward()
                    opt.step()
                    total += loss.item() * len(idx)
                train_loss = total / n
                val_loss, val_masked = validation_loss(net, val)
                log.record(epoch, train_loss, val_loss, val_masked)
                bar.set_postfix(train=f"{train_loss:.3g}", val=f"{val_loss:.3g}",
                                best=log.best_epoch)
            log.finish()
    finally:
        if bar is not None:
            bar.close()
        log.release()  # an interrupted training keeps its .partial folder
    return log.result(norm)
