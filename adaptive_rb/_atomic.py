"""Atomic file output: a reader sees the old file or the new one, never a partial one.

Every file adaptive_rb writes (``.npz`` logs, CSV, PNG, HTML, JSON) goes through
:func:`atomic_write`: the data is written to a temporary file beside the target
(same directory, so the rename cannot cross file systems; a unique name per
writer), flushed and fsync'ed, then renamed over the target with
:func:`os.replace`. If anything fails before the rename (an exception, a full
disk, Ctrl-C) the temporary file is removed and the old target is untouched;
after ``kill -9`` at most a hidden ``.NAME.*.tmp`` file is left behind, never a
partial file under the target's name. Two writers to one path each write their
own temporary file and the last rename wins: the target is always one complete
file.

Use::

    from adaptive_rb._atomic import atomic_write, check_output_path, write_json

    check_output_path("runs/a.json", suffixes=(".json",), what="--summary")  # before a long run
    write_json("runs/a.json", {"rms": [1e-6, 2e-6]}, indent=1)               # after it
    with atomic_write("runs/a.csv", "w", newline="") as fh:                  # any writer
        fh.write("t,q\\n")

Rules for the path (checked by :func:`check_output_path`, also called by every writer):
it is used exactly as given (no suffix is appended); it must not be an existing
directory; its parent directory must exist and be writable; with ``suffixes``, its
suffix must be one of them.
"""
from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import IO, Any, Iterator, Sequence

__all__ = ["atomic_write", "check_output_path", "write_bytes", "write_text", "write_json"]


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


#: Permissions of a new file, as ``open(path, "w")`` would create it (0o666 minus the umask).
_NEW_FILE_MODE = 0o666 & ~_umask()


def check_output_path(path: str | os.PathLike, suffixes: Sequence[str] | None = None, *,
                      what: str = "output path") -> Path:
    """Check, without writing anything, that ``path`` can be written as a file.

    Call it before a long computation whose result goes to ``path``, so that a typo
    fails at once rather than after the work.

    Parameters
    ----------
    path : str or path-like
        The file to write, used exactly as given (relative to the working directory).
    suffixes : sequence of str, optional
        Accepted suffixes including the dot, e.g. ``(".npz",)``; compared case-sensitively.
        Default: any.
    what : str
        Who the path belongs to, for the message (``"--save"``, ``"SimResult.save"``).

    Returns
    -------
    Path
        ``Path(path)``.

    Raises
    ------
    ValueError
        The path is empty, is an existing directory, its parent does not exist or is not a
        directory or is not writable, or its suffix is not one of ``suffixes``.
    """
    if path is None or str(path) == "":
        raise ValueError(f"{what} must be a file path; got {path!r}")
    p = Path(path)
    if suffixes is not None and p.suffix not in tuple(suffixes):
        allowed = ", ".join(repr(s) for s in suffixes)
        raise ValueError(f"{what} must end in {allowed} (the path is used exactly as given); got '{p}'")
    if p.is_dir():
        raise ValueError(f"{what} must be a file, not a directory; got '{p}', an existing directory")
    parent = _parent(p)
    if not parent.exists():
        raise ValueError(f"{what}: the directory '{parent}' of '{p}' does not exist")
    if not parent.is_dir():
        raise ValueError(f"{what}: '{parent}' (the parent of '{p}') is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{what}: the directory '{parent}' of '{p}' is not writable")
    return p


def _parent(p: Path) -> Path:
    """The directory a file ``p`` lives in (``.`` for a bare name), following a symlinked target."""
    real = Path(os.path.realpath(p)) if p.is_symlink() else p
    return real.parent if str(real.parent) != "" else Path(".")


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb", *, encoding: str | None = None,
                 newline: str | None = None, what: str = "output path") -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; on a clean exit it replaces ``path`` atomically.

    Parameters
    ----------
    path : str or path-like
        The target, used exactly as given (see :func:`check_output_path`, called first).
        A symlink is followed: the file it points to is replaced, the link is kept.
    mode : {"wb", "w"}
        Binary (default) or text.
    encoding, newline : str, optional
        As for :func:`open`, text mode only (``encoding`` defaults to UTF-8).
    what : str
        Who the path belongs to, for error messages.

    Yields
    ------
    file object
        Write the whole content to it; do not close it.

    Notes
    -----
    On a clean exit: flush, ``os.fsync``, set the permissions a new file would get
    (or keep those of the file replaced), ``os.replace`` onto the target, fsync the
    directory. On any exception, ``KeyboardInterrupt`` included: the temporary file is
    removed, the target is left as it was, and the exception propagates.
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_write mode must be 'wb' or 'w'; got {mode!r}")
    target = check_output_path(path, what=what)
    if target.is_symlink():
        target = Path(os.path.realpath(target))
    directory = target.parent if str(target.parent) != "" else Path(".")
    if mode == "w":
        encoding = encoding or "utf-8"
    elif encoding is not None or newline is not None:
        raise ValueError("atomic_write: encoding and newline apply to text mode 'w' only")
    try:
        keep_mode = target.stat().st_mode & 0o7777 if target.exists() else _NEW_FILE_MODE
    except OSError:
        keep_mode = _NEW_FILE_MODE
    fh = tempfile.NamedTemporaryFile(mode=mode, dir=directory, prefix=f".{target.name}.", suffix=".tmp",
                                     delete=False, encoding=encoding, newline=newline)
    tmp = fh.name
    try:
        with fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, keep_mode)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(directory)


def _fsync_dir(directory: Path) -> None:
    """Make the rename durable (POSIX); a no-op where directories cannot be opened (Windows)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_bytes(path: str | os.PathLike, data: bytes, *, what: str = "output path") -> Path:
    """Write ``data`` to ``path`` atomically; returns ``Path(path)``."""
    with atomic_write(path, "wb", what=what) as fh:
        fh.write(data)
    return Path(path)


def write_text(path: str | os.PathLike, text: str, *, encoding: str = "utf-8", what: str = "output path") -> Path:
    """Write ``text`` to ``path`` atomically (UTF-8 by default); returns ``Path(path)``."""
    with atomic_write(path, "w", encoding=encoding, what=what) as fh:
        fh.write(text)
    return Path(path)


def write_json(path: str | os.PathLike, obj: Any, *, what: str = "output path", **dump_kwargs: Any) -> Path:
    """Serialise ``obj`` with :func:`json.dumps` (``dump_kwargs`` passed on) and write it atomically.

    The whole text is built before the file is opened, so an object that does not
    serialise (``TypeError``, or ``ValueError`` with ``allow_nan=False``) leaves the
    target untouched. A trailing newline is added. Returns ``Path(path)``.
    """
    text = json.dumps(obj, **dump_kwargs)
    return write_text(path, text + "\n", what=what)
