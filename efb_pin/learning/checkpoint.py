"""Checkpoints of trained lower layers: writing them, and loading them back as a LowerLayer.

A checkpoint is a pair of files: ``<name>.safetensors``, the weights as float32 tensors in
safetensors format (no pickle anywhere), and ``<name>.json``, the sidecar: ``format``
("efb_pin.lower_layer"), ``version``, ``model``, ``d_in``, ``d_out``, ``hidden``, ``upper``,
``recipe``, ``normalizer``, ``data_hash`` (train then validation demos), ``seed``,
``epoch``, ``val_loss``, ``efb_pin_version``, ``torch_version`` and a few more. A few
sidecar fields are also in the safetensors metadata so that a mismatched pair is detected.
A training's run folder (:mod:`efb_pin.learning.train`) holds ``best.*`` and ``last.*``.

Binding: every sidecar written by :func:`save_checkpoint` holds ``run_id`` (a hash of the
training's identity: everything in the sidecar that is not per-checkpoint — data, settings,
seed, versions) and ``weights_sha256`` (the SHA-256 of its weights file); ``run_id`` is in
the weights' metadata too. A pair whose weights and sidecar come from different runs, or
a run folder whose ``best.*`` and ``last.*`` do, is refused. A run folder whose
``last.json`` has not reached the recipe's last epoch is an unfinished (interrupted)
training: refused unless ``allow_unfinished=True``. Weights files are byte-identical for
identical runs (metadata in sorted order) and get the same permissions as the sidecars.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import torch
from torch import nn

from .._checks import check_path, short_repr
from .._io import check_writable, write_bytes_atomic, write_text_atomic
from ..errors import CheckpointError, EfbPinError, InvalidInput, UnfinishedRun, check_choice
from ..state import STATE_DIM
from .dataset import UPPER_CONTENTS, Normalizer
from .lower_layer import LowerLayer
from .models import MODEL_KINDS, make_model

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "load_lower_layer",
    "run_identity",
    "run_status",
    "save_checkpoint",
]

CHECKPOINT_FORMAT = "efb_pin.lower_layer"
CHECKPOINT_VERSION = 2
"""2: the upper input follows the hierarchy's timing (Recipe.horizon/refresh in network
steps); version-1 checkpoints were trained on the next-step input and are refused."""


#: Sidecar keys that differ between the checkpoints of one run (the rest is the run's identity).
PER_CHECKPOINT_KEYS = ("epoch", "train_loss", "val_loss", "which", "run_id", "weights_sha256")
#: Sidecar keys that say where a run ran, not what it is (the CPU code path,
#: :func:`efb_pin._version.machine_info`): kept out of its identity, so that the same training
#: gives the same ``run_id`` and, weights equal, byte-identical weights on any machine.
MACHINE_KEYS = ("machine",)
_META_KEYS = ("format", "model", "upper", "epoch")


def run_identity(sidecar: dict) -> str:
    """The identity of the training a sidecar belongs to: a hash of every key except the
    per-checkpoint ones (:data:`PER_CHECKPOINT_KEYS`) and the machine's
    (:data:`MACHINE_KEYS`), i.e. data hashes, settings, seed, thread count and versions.
    Two checkpoints of one run share it."""
    skip = PER_CHECKPOINT_KEYS + MACHINE_KEYS
    base = {k: v for k, v in sidecar.items() if k not in skip}
    text = json.dumps(base, sort_keys=True, allow_nan=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _safetensors_bytes(tensors: dict, metadata: dict) -> bytes:
    """The safetensors file of ``tensors`` with its header in one fixed order.

    ``safetensors`` writes the metadata in hash-map order, which changes from process to
    process: identical runs then gave different bytes. The header is re-serialised here with
    sorted keys (the tensor data is untouched)."""
    from safetensors.torch import save

    raw = save(tensors, metadata=metadata)
    n = int.from_bytes(raw[:8], "little")
    header = json.loads(raw[8 : 8 + n])
    meta = header.pop("__metadata__", None)
    ordered: dict = {}
    if meta is not None:
        ordered["__metadata__"] = dict(sorted(meta.items()))
    for key in sorted(header):
        ordered[key] = header[key]
    text = json.dumps(ordered, separators=(",", ":"), ensure_ascii=False).encode()
    text += b" " * (-len(text) % 8)  # the header is padded to 8 bytes, like safetensors does
    return len(text).to_bytes(8, "little") + text + raw[8 + n :]


def save_checkpoint(
    path: str | os.PathLike, model: nn.Module | dict, sidecar: dict, overwrite: bool = False
) -> Path:
    """Write ``model``'s weights (a module, or its ``state_dict()``) to ``path``
    (.safetensors) and ``sidecar`` beside it (.json).

    Both are written atomically (weights first). The sidecar written also holds ``run_id``
    (:func:`run_identity`) and ``weights_sha256``; ``run_id`` and a few sidecar fields are
    copied into the safetensors metadata, so that a mismatched pair is detected on load.
    """
    p = Path(path)
    if p.suffix != ".safetensors":
        raise InvalidInput(f"checkpoint path {p} must end in .safetensors")
    side = p.with_suffix(".json")
    check_writable(p, overwrite)
    check_writable(side, overwrite)
    state = model.state_dict() if isinstance(model, nn.Module) else model
    tensors = {k: v.detach().to("cpu", torch.float32).contiguous().clone() for k, v in state.items()}
    sidecar = {k: v for k, v in sidecar.items() if k not in ("run_id", "weights_sha256")}
    run_id = run_identity(sidecar)
    meta = {k: str(sidecar[k]) for k in _META_KEYS} | {"run_id": run_id}
    data = _safetensors_bytes(tensors, meta)
    sidecar["run_id"] = run_id
    sidecar["weights_sha256"] = hashlib.sha256(data).hexdigest()
    try:
        text = json.dumps(sidecar, indent=2, sort_keys=True, allow_nan=False) + "\n"
    except ValueError as exc:
        raise InvalidInput(f"the sidecar of {p} holds a non-finite number: {exc}") from exc
    write_bytes_atomic(p, data, overwrite)
    write_text_atomic(side, text, overwrite)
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
    for key in ("d_in", "d_out", "hidden", "epoch"):
        v = cfg[key]
        if isinstance(v, bool) or not isinstance(v, int) or v < (0 if key == "epoch" else 1):
            low = 0 if key == "epoch" else 1
            raise CheckpointError(
                f"checkpoint sidecar {path} has {key}={short_repr(v)}; expected an integer >= {low}"
            )
    for key in ("model", "upper"):
        if not isinstance(cfg[key], str):
            raise CheckpointError(
                f"checkpoint sidecar {path} has {key}={short_repr(cfg[key])}; expected a string"
            )
    if "recipe" in cfg:
        from ..presets import Recipe

        try:
            if not isinstance(cfg["recipe"], dict):
                raise InvalidInput(f"expected a JSON object, got {short_repr(cfg['recipe'])}")
            Recipe.from_dict(cfg["recipe"])
        except (EfbPinError, TypeError, ValueError, KeyError) as exc:
            raise CheckpointError(f"checkpoint sidecar {path} has an invalid recipe: {exc}") from exc
    for key in ("run_id", "weights_sha256"):
        if key in cfg and not isinstance(cfg[key], str):
            raise CheckpointError(
                f"checkpoint sidecar {path} has {key}={short_repr(cfg[key])}; expected a string"
            )
    return cfg


def _recipe_epochs(cfg: dict) -> int | None:
    r = cfg.get("recipe")
    e = r.get("epochs") if isinstance(r, dict) else None
    return e if isinstance(e, int) and not isinstance(e, bool) else None


#: Files that mark a run folder shipped without its last epoch's weights: a lower layer
#: committed to a repository (``cell.json``) or installed from one into a store
#: (``installed.json``), see :mod:`efb_pin.study.layers`. Only the best weights are
#: evaluated; ``last.json`` still shows that the training reached its epochs.
WEIGHTLESS_LAST = ("cell.json", "installed.json")


def run_status(run_dir: str | os.PathLike) -> dict:
    """What a run folder holds, without loading weights: ``{"finished": bool, "epoch": int
    | None, "epochs": int | None, "reason": str}`` (``reason`` says why it is unfinished).

    Finished: ``best.*`` and ``last.*`` are there, both sidecars belong to one run
    (:func:`run_identity`), and ``last.json`` reached the recipe's epochs. Raises
    :class:`~efb_pin.errors.CheckpointError` for a folder that mixes two runs' files."""
    d = Path(run_dir)
    out = {"finished": False, "epoch": None, "epochs": None, "reason": ""}
    missing = [n for n in ("best.safetensors", "best.json", "last.safetensors", "last.json")
               if not (d / n).is_file()]
    if missing == ["last.safetensors"] and any((d / m).is_file() for m in WEIGHTLESS_LAST):
        missing = []  # a committed or installed layer: its last.json shows the end, no weights
    if missing:
        out["reason"] = f"it lacks {', '.join(missing)}"
        if (d / "last.json").is_file():
            last = _read_sidecar(d / "last.json")
            out.update(epoch=last["epoch"], epochs=_recipe_epochs(last))
        return out
    best, last = _read_sidecar(d / "best.json"), _read_sidecar(d / "last.json")
    if run_identity(best) != run_identity(last):
        raise CheckpointError(
            f"run folder {d} mixes two runs: best.json (run {run_identity(best)}) and last.json "
            f"(run {run_identity(last)}) differ in their data or settings; train it again "
            "into an empty folder"
        )
    return _status_of_last(last)


def _status_of_last(last: dict) -> dict:
    epochs = _recipe_epochs(last)
    out = {"finished": False, "epoch": last["epoch"], "epochs": epochs, "reason": ""}
    if epochs is None:
        out["reason"] = "its last.json records no recipe epochs"
    elif last["epoch"] != epochs:
        out["reason"] = f"its last epoch is {last['epoch']} of {epochs}"
    else:
        out["finished"] = True
    return out


def load_lower_layer(
    path: str | os.PathLike,
    expect_model: str | None = None,
    expect_upper: str | None = None,
    allow_unfinished: bool = False,
) -> LowerLayer:
    """Load a checkpoint as a run-time :class:`LowerLayer`.

    ``path`` is a run folder (its ``best.safetensors`` is loaded) or a ``.safetensors``
    file with its ``.json`` sidecar beside it. ``expect_model`` / ``expect_upper``, when
    given, must match the checkpoint's model kind / upper content. Raises
    :class:`~efb_pin.errors.CheckpointError` for a missing or corrupted file, a wrong
    format or version, a mismatch with the expectations, weights and sidecar of different
    runs, a run folder mixing two runs, or tensors whose names or shapes differ from a
    freshly built model's; :class:`~efb_pin.errors.UnfinishedRun` for an interrupted
    training (the folder's ``last.json`` short of the recipe's epochs; a training being
    built aside in ``<folder>.partial``) unless ``allow_unfinished``.
    """
    from safetensors import safe_open

    if expect_model is not None:
        check_choice("expect_model", expect_model, MODEL_KINDS)
    if expect_upper is not None:
        check_choice("expect_upper", expect_upper, UPPER_CONTENTS)
    p = check_path(path, "checkpoint path")
    try:
        is_dir = p.is_dir()
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"checkpoint path {short_repr(str(p))} is not usable: {exc}") from None
    if is_dir:
        weights = p / "best.safetensors"
    elif p.suffix == ".safetensors":
        weights = p
    else:
        hint = ""
        if not p.exists():
            from .._io import partial_dir

            if partial_dir(p).is_dir():
                hint = (f"; {partial_dir(p)} holds an unfinished training (pass it with "
                        "allow_unfinished=True / --allow-unfinished to use it)")
        raise CheckpointError(
            f"checkpoint path {p} is neither a run folder nor a .safetensors file{hint}"
        )
    if not weights.is_file():
        raise CheckpointError(f"checkpoint file {weights} does not exist")
    cfg = _read_sidecar(weights.with_suffix(".json"))
    folder = weights.parent
    status = None  # a lone pair (no last.json beside it) cannot tell, and is taken as it is
    if is_dir:
        status = run_status(folder)  # refuses a folder mixing two runs
    elif (folder / "last.json").is_file():
        last = cfg if weights.name == "last.safetensors" else _read_sidecar(folder / "last.json")
        if run_identity(last) != run_identity(cfg):
            raise CheckpointError(
                f"{weights} and {folder / 'last.json'} belong to different runs (their data or "
                "settings differ): the folder mixes two trainings"
            )
        status = _status_of_last(last)
    if status is not None and not status["finished"]:
        if not allow_unfinished:
            raise UnfinishedRun(
                f"{folder} holds an unfinished training ({status['reason']}): it was "
                "interrupted or is still running. Pass allow_unfinished=True "
                "(--allow-unfinished) to use its weights anyway"
            )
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
    for key in _META_KEYS:
        if meta.get(key) != str(cfg[key]):
            raise CheckpointError(
                f"{weights} and its sidecar disagree on {key}: weights say {meta.get(key)!r}, "
                f"sidecar says {cfg[key]!r}"
            )
    if meta.get("run_id") != cfg.get("run_id"):
        raise CheckpointError(
            f"{weights} and its sidecar come from different runs: weights say "
            f"run_id={meta.get('run_id')!r}, sidecar says run_id={cfg.get('run_id')!r}"
        )
    if "weights_sha256" in cfg:
        digest = hashlib.sha256(weights.read_bytes()).hexdigest()
        if digest != cfg["weights_sha256"]:
            raise CheckpointError(
                f"{weights} is not the weights file its sidecar was written with (SHA-256 "
                f"{digest[:12]}..., sidecar says {str(cfg['weights_sha256'])[:12]}...): the pair "
                "comes from different runs or epochs, or the file was changed"
            )
    if int(cfg["hidden"]) > 100_000:
        raise CheckpointError(f"{weights}: sidecar hidden={cfg['hidden']} is implausibly large")
    try:
        net = make_model(kind, d_in, 2 * STATE_DIM, int(cfg["hidden"]))
    except (InvalidInput, RuntimeError, ValueError) as exc:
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
        if not isinstance(cfg["normalizer"], dict):
            raise InvalidInput(f"expected a JSON object, got {short_repr(cfg['normalizer'])}")
        norm = Normalizer.from_dict(cfg["normalizer"])
    except (EfbPinError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{weights}: the sidecar's normalizer is invalid: {exc}") from exc
    # last, so that a damaged value gets its own message above; this catches a plausible one
    if "run_id" in cfg and run_identity(cfg) != cfg["run_id"]:
        # run_id hashes every setting that shapes the network's behaviour (normaliser,
        # recipe, timing, data hashes, ...): a sidecar edited after it was written differs
        raise CheckpointError(
            f"the sidecar of {weights} was changed after it was written: its contents hash to "
            f"run {run_identity(cfg)}, it says run {cfg['run_id']} (normaliser, recipe or other "
            "settings edited); train it again"
        )
    return LowerLayer(net, norm, upper, cfg)
