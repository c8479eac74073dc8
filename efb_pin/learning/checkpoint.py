"""Checkpoints of trained lower layers: writing them, and loading them back as a LowerLayer.

A checkpoint is a pair of files: ``<name>.safetensors``, the weights as float32 tensors in
safetensors format (no pickle anywhere), and ``<name>.json``, the sidecar: ``format``
("efb_pin.lower_layer"), ``version``, ``model``, ``d_in``, ``d_out``, ``hidden``, ``upper``,
``recipe``, ``normalizer``, ``data_hash`` (train then validation demos), ``seed``,
``epoch``, ``val_loss``, ``efb_pin_version``, ``torch_version`` and a few more. A few
sidecar fields are also in the safetensors metadata so that a mismatched pair is detected.
A training's run folder (:mod:`efb_pin.learning.train`) holds ``best.*`` and ``last.*``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch
from torch import nn

from .._io import atomic_path, check_writable, write_text_atomic
from ..errors import CheckpointError, InvalidInput, check_choice
from ..state import STATE_DIM
from .dataset import UPPER_CONTENTS, Normalizer
from .lower_layer import LowerLayer
from .models import MODEL_KINDS, make_model

__all__ = ["CHECKPOINT_FORMAT", "CHECKPOINT_VERSION", "load_lower_layer", "save_checkpoint"]

CHECKPOINT_FORMAT = "efb_pin.lower_layer"
CHECKPOINT_VERSION = 2
"""2: the upper input follows the hierarchy's timing (Recipe.horizon/refresh in network
steps); version-1 checkpoints were trained on the next-step input and are refused."""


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
