"""Training the lower layer, its checkpoints, and loading them back.

A run folder holds::

    best.safetensors  best.json    weights with the lowest validation loss + sidecar
    last.safetensors  last.json    weights after the last epoch + sidecar
    history.json                   per-epoch losses
    loss.png                       train / validation loss vs epoch (log y)

The sidecar is JSON: ``format`` ("efb_pin.lower_layer"), ``version``, ``model``, ``d_in``,
``d_out``, ``hidden``, ``upper``, ``recipe``, ``normalizer``, ``data_hash`` (train then
validation demos), ``seed``, ``epoch``, ``val_loss``, ``efb_pin_version``, ``torch_version``
and a few more. Weights are float32 tensors in safetensors format (no pickle anywhere).
"""

from __future__ import annotations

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
from tqdm import tqdm

from .._io import atomic_path, check_writable, write_text_atomic
from ..errors import CheckpointError, InvalidInput, check_choice
from ..recording import Demonstration, _package_version
from .data import (
    STATE_DIM,
    UPPER_CONTENTS,
    Normalizer,
    Recipe,
    SequenceDataset,
    add_input_noise,
    build_dataset,
    data_hash,
)
from .lower_layer import LowerLayer
from .models import MODEL_KINDS, make_model

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "RUN_FILES",
    "TRAINING_VERSION",
    "TrainResult",
    "evaluate_loss",
    "load_lower_layer",
    "save_checkpoint",
    "train_lower_layer",
]

CHECKPOINT_FORMAT = "efb_pin.lower_layer"
CHECKPOINT_VERSION = 2
"""2: the upper input follows the hierarchy's timing (Recipe.horizon/refresh in network
steps); version-1 checkpoints were trained on the next-step input and are refused."""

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


def evaluate_loss(model: nn.Module, data: SequenceDataset) -> tuple[float, float]:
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


def save_checkpoint(
    path: str | os.PathLike, model: nn.Module, sidecar: dict, overwrite: bool = False
) -> Path:
    """Write ``model``'s weights to ``path`` (.safetensors) and ``sidecar`` beside it (.json).

    Both are written atomically; a few sidecar fields are also copied into the
    safetensors metadata so that a mismatched pair is detected on load.
    """
    from safetensors.torch import save_file

    p = Path(path)
    if p.suffix != ".safetensors":
        raise InvalidInput(f"checkpoint path {p} must end in .safetensors")
    side = p.with_suffix(".json")
    check_writable(p, overwrite)
    check_writable(side, overwrite)
    tensors = {
        k: v.detach().to("cpu", torch.float32).contiguous().clone()
        for k, v in model.state_dict().items()
    }
    meta = {k: str(sidecar[k]) for k in ("format", "model", "upper", "epoch")}
    with atomic_path(p, overwrite) as tmp:
        save_file(tensors, str(tmp), metadata=meta)
    write_text_atomic(side, json.dumps(sidecar, indent=2, sort_keys=True) + "\n", overwrite)
    return p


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
) -> TrainResult:
    """Train a lower layer on ``train_demos``, selecting the epoch by ``val_demos``.

    MSE loss over the padded sequences (all steps, like the paper), Adam(``recipe.lr``),
    minibatches of ``recipe.batch_size`` sequences shuffled each epoch, fresh input noise
    of variance ``recipe.noise_var`` each epoch. The MLP is applied per time step, the
    LSTM over whole sequences from a zero state. Deterministic for a given ``seed`` and
    thread count: ``threads`` (recorded in the sidecar) sets torch's intra-op threads for
    the training and restores them afterwards; None keeps the caller's setting. With
    ``out_dir``, writes the run files listed in the module docstring; existing ones are
    refused before training starts unless ``overwrite``.
    """
    if threads is not None and (
        isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1
    ):
        raise InvalidInput(f"threads={threads!r} must be an int >= 1 or None")
    prev_threads = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(int(threads))
    try:
        return _train(
            train_demos, val_demos, model, upper, recipe, seed, out_dir, progress, overwrite
        )
    finally:
        torch.set_num_threads(prev_threads)


def _train(train_demos, val_demos, model, upper, recipe, seed, out_dir, progress, overwrite):
    """The training itself; see :func:`train_lower_layer`."""
    check_choice("model", model, MODEL_KINDS)
    check_choice("upper", upper, UPPER_CONTENTS)
    if not isinstance(recipe, Recipe):
        raise InvalidInput(f"recipe must be a Recipe, got {type(recipe).__name__}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise InvalidInput(f"seed must be an int, got {seed!r}")
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        for name in RUN_FILES:
            check_writable(out / name, overwrite)

    train_demos, val_demos = list(train_demos), list(val_demos)
    train, val, norm = build_dataset(train_demos, val_demos, upper, recipe)

    torch.manual_seed(int(seed))
    net = make_model(model, train.d_in, 2 * STATE_DIM)
    gen = torch.Generator().manual_seed(int(seed))
    opt = torch.optim.Adam(net.parameters(), lr=recipe.lr)
    base = {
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
        "efb_pin_version": _package_version(),
        "torch_version": torch.__version__,
    }
    history: dict[str, list] = {
        "epoch": [],
        "train_loss": [],
        "val_loss": [],
        "val_loss_masked": [],
    }
    written: set[str] = set()

    def ow(name: str) -> bool:
        was = name in written
        written.add(name)
        return overwrite or was

    def save(name: str, sidecar: dict) -> None:
        assert out is not None
        save_checkpoint(
            out / f"{name}.safetensors",
            net,
            sidecar,
            overwrite=ow(f"{name}.safetensors") | ow(f"{name}.json"),
        )

    def save_history() -> None:
        assert out is not None
        write_text_atomic(
            out / "history.json", json.dumps(history, indent=1) + "\n", ow("history.json")
        )

    best_state = copy.deepcopy(net.state_dict())
    best_epoch, best_val, best_side = 0, math.inf, None
    n = len(train)
    bs = recipe.batch_size
    prev_det = torch.are_deterministic_algorithms_enabled()
    prev_warn = torch.is_deterministic_algorithms_warn_only_enabled()
    torch.use_deterministic_algorithms(True, warn_only=True)
    # Deterministic mode also fills every new tensor with NaN by default, which costs the
    # LSTM ~40 % of its training time on CPU and changes no result (every element is
    # written before it is read): switched off for the training, restored after.
    prev_fill = torch.utils.deterministic.fill_uninitialized_memory
    torch.utils.deterministic.fill_uninitialized_memory = False
    bar = None
    try:
        bar = tqdm(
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
                idx = perm[start : start + bs]
                pred, _ = net(noisy[idx])
                loss = nn.functional.mse_loss(pred, train.targets[idx])
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                total += loss.item() * len(idx)
            train_loss = total / n
            val_loss, val_masked = evaluate_loss(net, val)
            if not math.isfinite(train_loss) or not math.isfinite(val_loss):
                raise FloatingPointError(
                    f"training diverged at epoch {epoch}: train_loss={train_loss}, val_loss={val_loss}"
                )
            history["epoch"].append(epoch)
            history["train_loss"].append(train_loss)
            history["val_loss"].append(val_loss)
            history["val_loss_masked"].append(val_masked)
            if val_loss < best_val:
                best_epoch, best_val = epoch, val_loss
                best_state = copy.deepcopy(net.state_dict())
                best_side = _sidecar(base, epoch, train_loss, val_loss, "best")
                if out is not None:
                    save("best", best_side)
            if out is not None and (epoch % _SAVE_EVERY == 0 or epoch == recipe.epochs):
                save("last", _sidecar(base, epoch, train_loss, val_loss, "last"))
                save_history()
            bar.set_postfix(train=f"{train_loss:.3g}", val=f"{val_loss:.3g}", best=best_epoch)
    finally:
        if bar is not None:
            bar.close()
        torch.use_deterministic_algorithms(prev_det, warn_only=prev_warn)
        torch.utils.deterministic.fill_uninitialized_memory = prev_fill

    if out is not None:
        _plot_losses(
            out / "loss.png", history, f"{model} lower layer, upper = [{upper}]", ow("loss.png")
        )
    net.load_state_dict(best_state)
    net.eval()
    assert best_side is not None
    return TrainResult(
        model=net,
        normalizer=norm,
        config=best_side,
        history=history,
        best_epoch=best_epoch,
        best_val_loss=best_val,
        out_dir=out,
    )


def _read_sidecar(path: Path) -> dict:
    if not path.is_file():
        raise CheckpointError(f"checkpoint sidecar {path} is missing")
    try:
        cfg = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"checkpoint sidecar {path} is not readable JSON: {exc}") from exc
    if not isinstance(cfg, dict):
        raise CheckpointError(
            f"checkpoint sidecar {path} holds a {type(cfg).__name__}, expected a JSON object"
        )
    if cfg.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(
            f"{path} has format={cfg.get('format')!r}; expected {CHECKPOINT_FORMAT!r}"
        )
    if cfg.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(
            f"{path} has version={cfg.get('version')!r}; this efb_pin reads version {CHECKPOINT_VERSION}"
        )
    missing = [
        k
        for k in ("model", "upper", "d_in", "d_out", "hidden", "normalizer", "epoch")
        if k not in cfg
    ]
    if missing:
        raise CheckpointError(f"checkpoint sidecar {path} lacks the keys {missing}")
    return cfg


def load_lower_layer(
    path: str | os.PathLike, expect_model: str | None = None, expect_upper: str | None = None
) -> LowerLayer:
    """Load a checkpoint as a run-time :class:`LowerLayer`.

    ``path`` is a run folder (its ``best.safetensors`` is loaded) or a ``.safetensors``
    file with its ``.json`` sidecar beside it. ``expect_model`` / ``expect_upper``, when
    given, must match the checkpoint's model kind / upper content. Raises
    :class:`~efb_pin.errors.CheckpointError` for a missing or corrupted file, a wrong
    format or version, a mismatch with the expectations, or tensors whose names or
    shapes differ from a freshly built model's.
    """
    from safetensors import safe_open

    if expect_model is not None:
        check_choice("expect_model", expect_model, MODEL_KINDS)
    if expect_upper is not None:
        check_choice("expect_upper", expect_upper, UPPER_CONTENTS)
    p = Path(path)
    if p.is_dir():
        weights = p / "best.safetensors"
    elif p.suffix == ".safetensors":
        weights = p
    else:
        raise CheckpointError(
            f"checkpoint path {p} is neither a run folder nor a .safetensors file"
        )
    if not weights.is_file():
        raise CheckpointError(f"checkpoint file {weights} does not exist")
    cfg = _read_sidecar(weights.with_suffix(".json"))
    kind, upper = cfg["model"], cfg["upper"]
    if kind not in MODEL_KINDS or upper not in UPPER_CONTENTS:
        raise CheckpointError(
            f"{weights}: sidecar has model={kind!r}, upper={upper!r}; valid models {list(MODEL_KINDS)}, "
            f"upper contents {list(UPPER_CONTENTS)}"
        )
    if expect_model is not None and kind != expect_model:
        raise CheckpointError(f"{weights} holds model={kind!r} but expect_model={expect_model!r}")
    if expect_upper is not None and upper != expect_upper:
        raise CheckpointError(f"{weights} holds upper={upper!r} but expect_upper={expect_upper!r}")
    d_in = STATE_DIM + len(UPPER_CONTENTS[upper])
    if cfg["d_in"] != d_in or cfg["d_out"] != 2 * STATE_DIM:
        raise CheckpointError(
            f"{weights}: sidecar d_in={cfg['d_in']}, d_out={cfg['d_out']} do not fit upper={upper!r} "
            f"(d_in={d_in}, d_out={2 * STATE_DIM})"
        )
    try:
        with safe_open(str(weights), framework="pt") as f:
            meta = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 (not iterable)
    except Exception as exc:
        raise CheckpointError(
            f"checkpoint file {weights} is corrupted or unreadable: {exc}"
        ) from exc
    for key in ("format", "model", "upper", "epoch"):
        if meta.get(key) != str(cfg[key]):
            raise CheckpointError(
                f"{weights} and its sidecar disagree on {key}: weights say {meta.get(key)!r}, "
                f"sidecar says {cfg[key]!r}"
            )
    try:
        net = make_model(kind, d_in, 2 * STATE_DIM, int(cfg["hidden"]))
    except InvalidInput as exc:
        raise CheckpointError(f"{weights}: cannot build the model of its sidecar: {exc}") from exc
    expected = {k: tuple(v.shape) for k, v in net.state_dict().items()}
    found = {k: tuple(v.shape) for k, v in tensors.items()}
    if expected != found:
        missing = sorted(set(expected) - set(found))
        extra = sorted(set(found) - set(expected))
        wrong = sorted(k for k in set(expected) & set(found) if expected[k] != found[k])
        raise CheckpointError(
            f"{weights} does not fit a {kind} model with d_in={d_in}: missing {missing}, unexpected {extra}, "
            f"wrong shapes {[(k, found[k], expected[k]) for k in wrong]}"
        )
    bad = sorted(
        k for k, v in tensors.items() if v.dtype != torch.float32 or not torch.isfinite(v).all()
    )
    if bad:
        raise CheckpointError(f"{weights}: tensors {bad} are not finite float32")
    net.load_state_dict(tensors, strict=True)
    try:
        norm = Normalizer.from_dict(cfg["normalizer"])
    except (InvalidInput, TypeError) as exc:
        raise CheckpointError(f"{weights}: the sidecar's normalizer is invalid: {exc}") from exc
    return LowerLayer(net, norm, upper, cfg)
