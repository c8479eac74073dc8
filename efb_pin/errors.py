"""The package's exceptions: one base class, a few subclasses that carry context."""

from __future__ import annotations

from typing import Iterable


class EfbPinError(Exception):
    """Base class of every error raised on purpose by efb_pin."""


class InvalidInput(EfbPinError, ValueError):
    """An argument has the wrong value, shape or type.

    The message names the argument, the value received and what is accepted.
    """


class ModelLoadError(EfbPinError):
    """A robot description could not be found or parsed."""


class UnknownCharacter(InvalidInput):
    """A character that the stroke font cannot write."""

    def __init__(self, name: str, available: Iterable[str]):
        self.name = name
        self.available = "".join(sorted(available))
        super().__init__(
            f"unknown character {name!r}; supported characters are: {self.available}"
        )


class UnreachableBoard(InvalidInput):
    """The whiteboard (or a character box on it) lies outside the arm's workspace."""


class SimulationDiverged(EfbPinError, FloatingPointError):
    """The simulation left sane bounds (non-finite state, deep penetration, runaway speed)."""

    def __init__(self, reason: str, step: int, state: dict | None = None):
        self.reason = reason
        self.step = step
        self.state = state or {}
        details = ", ".join(f"{k}={v}" for k, v in self.state.items())
        super().__init__(f"simulation diverged at step {step}: {reason}" + (f" ({details})" if details else ""))


class CheckpointError(EfbPinError):
    """A checkpoint is missing, corrupted, or does not match what it is loaded into."""


class TrainingDiverged(EfbPinError, FloatingPointError):
    """A training's loss became NaN or infinite."""


class UnfinishedRun(CheckpointError):
    """A run folder holds an interrupted training: its last epoch is not the last one asked for.

    Loading it anyway needs ``allow_unfinished=True`` (``--allow-unfinished``).
    """


class OutputBusy(EfbPinError):
    """Another process is writing the same output right now."""


class FileExistsRefused(EfbPinError, FileExistsError):
    """Refused to overwrite an existing file without ``overwrite=True``."""


def check_choice(name: str, value, choices: Iterable) -> None:
    """Raise :class:`InvalidInput` unless ``value`` is one of ``choices``."""
    choices = list(choices)
    if value not in choices:
        raise InvalidInput(f"{name}={value!r} is not valid; choose one of {choices}")


class StoreEntryDamaged(UserWarning):
    """A warning: an entry of the content-addressed store failed its checks (unreadable,
    changed since it was written, or another entry's file under its name) and is being
    computed again rather than used."""
