"""Atomic file writing: write beside the target, then rename over it in one step."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Iterator

from .errors import FileExistsRefused, InvalidInput


def check_writable(path: str | os.PathLike, overwrite: bool = False) -> Path:
    """Check that ``path`` may be written; return it as a :class:`Path`.

    Raises :class:`FileExistsRefused` if it exists and ``overwrite`` is False, and
    :class:`InvalidInput` if its folder cannot be created or written.
    """
    p = Path(path)
    if p.exists() and not overwrite:
        raise FileExistsRefused(f"{p} already exists; pass overwrite=True (--overwrite) to replace it")
    if p.exists() and p.is_dir():
        raise InvalidInput(f"output path {p} is a directory, expected a file path")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InvalidInput(f"cannot create the folder of output path {p}: {exc}") from exc
    if not os.access(p.parent, os.W_OK):
        raise InvalidInput(f"output folder {p.parent} is not writable")
    return p


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; on success rename it onto ``path``.

    On error the temporary file is removed and any existing file at ``path`` is untouched.
    """
    p = check_writable(path, overwrite)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    # mkstemp makes the file private (0600); give it the permissions a plain open() would.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)
    try:
        yield tmp_path
        if p.exists() and not overwrite:  # appeared while we were writing
            raise FileExistsRefused(f"{p} appeared while writing; not overwriting it")
        os.replace(tmp_path, p)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_text_atomic(path: str | os.PathLike, text: str, overwrite: bool = False) -> Path:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path, overwrite) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_bytes_atomic(path: str | os.PathLike, data: bytes, overwrite: bool = False) -> Path:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path, overwrite) as tmp:
        tmp.write_bytes(data)
    return Path(path)
