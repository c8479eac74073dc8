"""Writing outputs so that none is ever half there.

* A file is written beside its target under a hidden temporary name and renamed onto it in
  one step (:func:`atomic_path`); temporaries left by a killed process are removed by the
  next write of the same file.
* A folder of outputs (a training's run folder, an evaluation) is built aside as
  ``<folder>.partial`` and renamed into place whole (:func:`staged_dir`), exchanging it
  with the old folder in one step where the system can: at every moment the folder is
  absent, the old complete one or the new complete one.
* JSON is written strictly (:func:`json_text`): no bare ``Infinity``/``NaN``.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import shutil
import socket
import tempfile
import zlib
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Iterator

from .errors import FileExistsRefused, InvalidInput, OutputBusy

PARTIAL_SUFFIX = ".partial"
"""Suffix of a folder being built aside: ``<folder>.partial`` (see :func:`staged_dir`)."""


def _host_tag() -> str:
    return f"{zlib.crc32(socket.gethostname().encode()) & 0xFFFFFFFF:08x}"


def _tmp_prefix(name: str) -> str:
    """Prefix of the temporaries of file ``name`` made by this process: it names the host
    and the process, so that a later write can tell a dead writer's leftovers."""
    return f".{name}.{_host_tag()}-{os.getpid()}."


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # exists, owned by someone else
        return True
    return True


def remove_stale_temporaries(path: str | os.PathLike) -> list[Path]:
    """Remove temporaries of ``path`` (``.<name>.<host>-<pid>.*.tmp`` beside it) whose
    writer, a process of this host, no longer runs; return what was removed."""
    p = Path(path)
    removed = []
    tag = _host_tag()
    try:
        candidates = list(p.parent.glob(f".{p.name}.*.tmp"))
    except OSError:
        return removed
    for tmp in candidates:
        rest = tmp.name[len(p.name) + 2 :]
        owner = rest.split(".", 1)[0]
        host, _, pid = owner.partition("-")
        if host != tag or not pid.isdigit() or _pid_alive(int(pid)):
            continue
        with contextlib.suppress(OSError):
            if tmp.is_dir():
                shutil.rmtree(tmp)
            else:
                tmp.unlink()
            removed.append(tmp)
    return removed


def _probe_folder(folder: Path, what: str) -> None:
    """Create ``folder`` (and its parents) and prove a file can be made in it.

    ``os.access`` is not enough: root passes it everywhere, /proc and read-only mounts
    then refuse the file itself.
    """
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InvalidInput(f"cannot create the folder {folder} of {what}: {exc.strerror or exc}") from None
    if not folder.is_dir():
        raise InvalidInput(f"the folder {folder} of {what} is not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=".efb_pin-probe.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise InvalidInput(f"cannot write in the folder {folder} of {what}: {exc.strerror or exc}") from None
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(probe)


def _follow_link(p: Path, what: str) -> Path:
    """``p`` itself, or, if ``p`` is a symbolic link, the path it points to.

    Outputs are written THROUGH a link: the file or folder the link names is replaced (built
    beside it, then renamed onto it) and the link stays as the user made it. Renaming onto
    the link itself would replace the link by the new output, or, for a folder, move the
    link aside and then fail to delete it (``rmtree`` refuses links) after all the work. A
    dangling link is written through too (its target is created), unless the target's
    folder does not exist: that is refused before any work.
    """
    if not p.is_symlink():
        return p
    target = p.resolve()
    if not target.exists() and not target.parent.is_dir():
        raise InvalidInput(
            f"{what} {p} is a symbolic link to {os.readlink(p)}, whose folder does not exist; "
            "point the link at a folder that exists, or give the real path"
        )
    return target


def check_writable(path: str | os.PathLike, overwrite: bool = False, probe: bool = True) -> Path:
    """Check that ``path`` may be written as a file; return it as a :class:`Path`.

    Raises :class:`FileExistsRefused` if it exists and ``overwrite`` is False, and
    :class:`InvalidInput` if it names a folder (an existing one, or a path ending in
    ``/``), or if its folder cannot be created or (``probe``) a file cannot be made in it.
    """
    text = os.fspath(path)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    if not text:
        raise InvalidInput("the output path is empty")
    if text.endswith(("/", os.sep)) or (os.altsep and text.endswith(os.altsep)):
        raise InvalidInput(f"output path {text!r} ends with '/': expected a file path, not a folder")
    p = _follow_link(Path(text), "output path")
    if p.is_dir():
        raise InvalidInput(f"output path {p} is a directory, expected a file path")
    if p.exists() and not overwrite:
        raise FileExistsRefused(f"{p} already exists; pass overwrite=True (--overwrite) to replace it")
    if p.exists() and not p.is_file():
        raise InvalidInput(f"output path {p} exists and is not a regular file")
    if probe:
        _probe_folder(p.parent, f"output path {p}")
    else:
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InvalidInput(
                f"cannot create the folder {p.parent} of output path {p}: {exc.strerror or exc}"
            ) from None
    return p


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; on success rename it onto ``path``.

    On error the temporary file is removed and any existing file at ``path`` is untouched;
    temporaries of ``path`` left by killed processes are removed first.
    """
    p = check_writable(path, overwrite, probe=False)  # the temporary file is the probe
    remove_stale_temporaries(p)
    try:
        fd, tmp = tempfile.mkstemp(prefix=_tmp_prefix(p.name), suffix=".tmp", dir=p.parent)
    except OSError as exc:
        raise InvalidInput(f"cannot write in the folder {p.parent} of {p}: {exc.strerror or exc}") from None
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


def write_json_atomic(path: str | os.PathLike, obj: Any, overwrite: bool = False, **kw) -> Path:
    """Write ``obj`` as strict JSON (:func:`json_text`) to ``path`` atomically."""
    return write_text_atomic(path, json_text(obj, **kw), overwrite)


# ----------------------------------------------------------------------------- strict JSON


def _flag(value: float) -> str:
    return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")


def strict(obj: Any) -> Any:
    """``obj`` with every non-finite float replaced by None, and flagged.

    In a dict, a key whose value is (or whose list holds) a non-finite number gets None
    there, and the dict gets ``"nonfinite": {key: "inf"}`` (``"key[i]"`` for list items;
    ``"nan"``, ``"inf"`` or ``"-inf"``), so that strict JSON parsers read the file and
    nothing is silently lost. NumPy scalars and arrays become plain values.
    """
    import numpy as np

    def walk(x: Any, flags: dict, key: str) -> Any:
        if isinstance(x, np.ndarray):
            x = x.tolist()
        elif isinstance(x, np.generic):
            x = x.item()
        if isinstance(x, float) and not math.isfinite(x):
            flags[key] = _flag(x)
            return None
        if isinstance(x, dict):
            inner: dict = {}
            out = {k: walk(v, inner, str(k)) for k, v in x.items()}
            if inner:
                merged = dict(out.get("nonfinite") or {}) if isinstance(out.get("nonfinite"), dict) else {}
                merged.update(inner)
                out["nonfinite"] = merged
            return out
        if isinstance(x, (list, tuple)):
            return [walk(v, flags, f"{key}[{i}]") for i, v in enumerate(x)]
        return x

    top: dict = {}
    out = walk(obj, top, "value")
    if top and not isinstance(out, dict):
        return {"value": out, "nonfinite": top}
    return out


def json_text(obj: Any, indent: int | None = 2, sort_keys: bool = False) -> str:
    """``obj`` as strict JSON text (see :func:`strict`), newline-terminated."""
    return json.dumps(strict(obj), indent=indent, sort_keys=sort_keys, allow_nan=False) + "\n"


# ----------------------------------------------------------------------------- folders


def partial_dir(final: str | os.PathLike) -> Path:
    """The folder ``final`` is built in before it is renamed into place: ``<final>.partial``."""
    p = Path(final)
    return p.with_name(p.name + PARTIAL_SUFFIX)


def _ours(entry: Path, names: Iterable[str]) -> bool:
    names = set(names)
    if entry.name in names:
        return True
    # our temporaries of those files, live or left by a killed process
    return entry.name.startswith(".") and entry.name.endswith(".tmp") and any(
        entry.name.startswith(f".{n}.") for n in names | {"efb_pin-probe"}
    )


def check_output_dir(
    final: str | os.PathLike, overwrite: bool, names: Iterable[str], what: str = "output folder"
) -> Path:
    """Check, before any work, that folder ``final`` may be (re)written with files ``names``.

    A symbolic link is followed (the folder it names is the one replaced; the link stays),
    and the returned path is that folder. Refused: a path that is a file (:class:`InvalidInput`); a folder that holds anything
    without ``overwrite`` (:class:`FileExistsRefused`); a folder holding files that are not
    ``names`` even with ``overwrite`` (replacing the folder whole would delete them); a
    place where no folder can be made (e.g. under /proc, a read-only mount).
    """
    names = tuple(names)
    p = _follow_link(Path(final), what)
    if p.exists() and not p.is_dir():
        raise InvalidInput(f"{what} {p} exists and is a file, not a folder; choose a folder path")
    if p.is_dir():
        entries = sorted(p.iterdir())
        if entries and not overwrite:
            shown = ", ".join(e.name for e in entries[:5]) + (", ..." if len(entries) > 5 else "")
            raise FileExistsRefused(
                f"{what} {p} already holds {shown}; pass overwrite=True (--overwrite) to "
                "replace the folder, or choose another one"
            )
        foreign = [e.name for e in entries if not _ours(e, names)]
        if foreign:
            raise InvalidInput(
                f"{what} {p} holds files this command does not write ({', '.join(foreign[:5])}); "
                "it replaces the folder whole, so choose an empty or new folder"
            )
    _probe_folder(p.parent, f"{what} {p}")
    return p


def lock_dir(path: Path):
    """An exclusive non-blocking ``flock`` on folder ``path``; the open fd, or None if held."""
    import fcntl

    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    return fd


def _exchange(a: Path, b: Path) -> bool:
    """Swap folders ``a`` and ``b`` in one step (Linux ``renameat2(RENAME_EXCHANGE)``).

    False where the system or the file system cannot; the caller then falls back.
    """
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd, rename_exchange = -100, 2
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EPERM):
        return False
    raise OSError(err, os.strerror(err), str(b))


def publish_dir(staged: Path, final: Path) -> None:
    """Put folder ``staged`` at ``final``: a rename, or an exchange with the old ``final``
    (then the old one is deleted). At no moment is ``final`` a mix of the two."""
    if not final.exists():
        os.rename(staged, final)  # onto nothing (or onto an empty folder made meanwhile)
        return
    if _exchange(staged, final):
        shutil.rmtree(staged)  # it now holds the old folder
        return
    old = final.with_name(f".{final.name}.{_host_tag()}-{os.getpid()}.old.tmp")
    os.rename(final, old)  # a moment without final: absent, never mixed
    os.rename(staged, final)
    shutil.rmtree(old, ignore_errors=True)


def clear_partial(staged: Path, names: Iterable[str], what: str) -> None:
    """Remove a partial folder left by a dead process (:class:`OutputBusy` if one is still
    writing it; :class:`InvalidInput` if it holds files that are not ours)."""
    if not staged.exists():
        return
    if not staged.is_dir():
        raise InvalidInput(f"{staged} (where {what} is built) exists and is not a folder; remove it")
    fd = lock_dir(staged)
    if fd is None:
        raise OutputBusy(f"another process is writing {what} in {staged}; wait for it or stop it")
    try:
        foreign = [e.name for e in staged.iterdir() if not _ours(e, names)]
        if foreign:
            raise InvalidInput(
                f"{staged} holds files that are not ours ({', '.join(foreign[:5])}); remove it "
                f"to write {what}"
            )
        shutil.rmtree(staged)
    finally:
        os.close(fd)


class StagedDir:
    """Folder ``final`` built aside in ``<final>.partial`` and published whole.

    Creating one checks ``final`` (:func:`check_output_dir`), clears a partial folder left
    by a dead process and makes a fresh one, held locked (``flock``) against a second
    writer until :meth:`release`. Write into :attr:`path`, then call :meth:`publish`.
    """

    def __init__(
        self, final: str | os.PathLike, overwrite: bool, names: Iterable[str], what: str = "output folder"
    ):
        self.names = tuple(names)
        self.what = what
        self.overwrite = overwrite
        self.final = check_output_dir(final, overwrite, self.names, what)
        self.path = partial_dir(self.final)
        remove_stale_temporaries(self.final)  # e.g. an old folder a killed exchange left
        clear_partial(self.path, self.names, what)
        try:
            self.path.mkdir()
        except FileExistsError:
            raise OutputBusy(f"another process started writing {what} in {self.path}") from None
        except OSError as exc:
            raise InvalidInput(f"cannot create {self.path}: {exc.strerror or exc}") from None
        self._fd = lock_dir(self.path)
        if self._fd is None:
            raise OutputBusy(f"another process is writing {what} in {self.path}")

    def publish(self) -> Path:
        """Put the built folder at ``final`` (checked again first) and release it."""
        check_output_dir(self.final, self.overwrite, self.names, self.what)
        publish_dir(self.path, self.final)
        self.release()
        return self.final

    def release(self, remove: bool = False) -> None:
        """Drop the lock (idempotent); with ``remove``, delete the partial folder too."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        if remove:
            shutil.rmtree(self.path, ignore_errors=True)


@contextlib.contextmanager
def staged_dir(
    final: str | os.PathLike,
    overwrite: bool,
    names: Iterable[str],
    what: str = "output folder",
    keep_on_error: bool = False,
) -> Iterator[Path]:
    """Build folder ``final`` aside (:class:`StagedDir`) and publish it whole on success.

    Yields the partial folder. On an exception it is removed, or kept with
    ``keep_on_error`` (e.g. a training's progress), and ``final`` is untouched.
    """
    stage = StagedDir(final, overwrite, names, what)
    ok = False
    try:
        yield stage.path
        stage.publish()
        ok = True
    finally:
        stage.release(remove=not ok and not keep_on_error)
