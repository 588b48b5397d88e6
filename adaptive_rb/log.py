"""SimResult: everything a simulation logged, with save/load to .npz and CSV export."""
from __future__ import annotations

import csv
import json
import math
import os
import stat
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._atomic import atomic_write, check_output_path
from ._text import printable

__all__ = ["SimResult", "default_load_limit"]

_ARRAYS = ("t", "q", "v", "q_meas", "v_meas", "q_d", "v_d", "a_d", "u", "tau", "friction", "disturbance")

#: The statuses a log may declare in ``meta["status"]``.
STATUSES = ("ok", "diverged", "interrupted", "error")
#: dtype kinds a logged array may have: real numbers (float, signed and unsigned int); diagnostics may
#: also be bool. Complex, str, bytes, object, datetime and structured arrays are refused.
_REAL_KINDS = "fiu"
_DIAG_KINDS = "fiub"
#: The largest ``.npy`` header :meth:`SimResult.load` reads, bytes (numpy writes about 128).
_MAX_HEADER = 10_000


def default_load_limit() -> int:
    """What :meth:`SimResult.load` may inflate by default, bytes: half the machine's physical memory
    (4 GiB where the platform does not say)."""
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):
        total = 0
    return int(total // 2) if total > 0 else 4 << 30


def _size(n: int) -> str:
    return f"{n / 1e9:.3g} GB" if n >= 1e8 else f"{n / 1e6:.3g} MB"


@dataclass
class SimResult:
    """The log of one run at the control instants t_k = k T.

    Attributes
    ----------
    t : ndarray, shape (N,)
        s.
    q, v : ndarray, shape (N, n)
        True position and velocity at t_k.
    q_meas, v_meas : ndarray, shape (N, n)
        What the controller saw.
    q_d, v_d, a_d : ndarray, shape (N, n)
        Reference.
    u : ndarray, shape (N, n)
        Commanded input, held over [t_k, t_k + T).
    tau : ndarray, shape (N, n)
        Force/torque actually applied, D(sat(u)).
    friction : ndarray, shape (N, n)
        Friction force at t_k (the holding force on a stuck joint).
    disturbance : ndarray, shape (N, n)
        F_d(t_k).
    diagnostics : dict of str to ndarray, each shape (N, ...)
        The controller's diagnostics at each step.
    meta : dict
        Robot, joint names, controller, settings, ``status`` ("ok", "diverged",
        "interrupted", or "error": the partial log an exception from user code carries)
        and ``message``.
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    q_meas: np.ndarray
    v_meas: np.ndarray
    q_d: np.ndarray
    v_d: np.ndarray
    a_d: np.ndarray
    u: np.ndarray
    tau: np.ndarray
    friction: np.ndarray
    disturbance: np.ndarray
    diagnostics: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    # ------------------------------------------------------------ accessors
    @property
    def n_steps(self) -> int:
        return int(self.t.shape[0])

    @property
    def n_joints(self) -> int:
        return int(self.q.shape[1])

    @property
    def status(self) -> str:
        return self.meta.get("status", "ok")

    @property
    def error(self) -> np.ndarray:
        """Tracking error e = q − q_d (true position), shape (N, n)."""
        return self.q - self.q_d

    def truncated(self, k: int) -> "SimResult":
        """The first ``k`` samples."""
        arrays = {name: getattr(self, name)[:k] for name in _ARRAYS}
        return SimResult(**arrays, diagnostics={key: val[:k] for key, val in self.diagnostics.items()},
                         meta=dict(self.meta))

    # -------------------------------------------------------------- storage
    def save(self, path: str | Path) -> Path:
        """Write the log to a compressed ``.npz``, atomically.

        Parameters
        ----------
        path : str or Path
            Must end in ``.npz``; used exactly as given (nothing is appended). Checked
            before anything is written: not a directory, the parent exists and is writable.

        Returns
        -------
        Path
            ``Path(path)``.

        Raises
        ------
        ValueError
            A bad path (see :func:`adaptive_rb._atomic.check_output_path`), or arrays of
            inconsistent length (the log is refused rather than written).

        Notes
        -----
        Arrays ``t``, ``q`` … ``disturbance``, diagnostics as ``diag/NAME``, and ``meta`` as
        one JSON string. The file is written beside ``path`` under a temporary name and
        renamed over it once complete (:func:`adaptive_rb._atomic.atomic_write`): after a
        crash, Ctrl-C or a full disk, ``path`` holds the previous file or nothing, never a
        partial one; of two runs saving to one path, the last to finish wins.
        """
        path = check_output_path(path, (".npz",), what="SimResult.save path")
        self._check_consistent("SimResult.save")
        payload = {name: getattr(self, name) for name in _ARRAYS}
        payload.update({f"diag/{key}": val for key, val in self.diagnostics.items()})
        payload["meta"] = np.array(json.dumps(self.meta, default=_json_default))
        with atomic_write(path, "wb", what="SimResult.save path") as fh:
            np.savez_compressed(fh, **payload)
        return path

    @classmethod
    def load(cls, path: str | Path, *, max_bytes: int | None = None) -> "SimResult":
        """Read a log written by :meth:`save`, checking the file before reading it and the log after.

        Parameters
        ----------
        path : str or Path
            A regular file (a FIFO, a device or a socket is refused without opening it for reading
            data, so the call never blocks).
        max_bytes : int, optional
            The most the file may hold on disk and its arrays may take once inflated, bytes, as the
            zip and ``.npy`` headers declare them (checked before any array is read, so a zip bomb or
            a header declaring a huge shape is refused rather than filling the memory). Default:
            :func:`default_load_limit`, half the physical memory.

        Raises
        ------
        ValueError
            Naming the file: not a regular file; over ``max_bytes``; not an ``.npz`` (or truncated);
            a missing array; an array whose dtype is not real numbers (complex, str, object: only
            float and int, and bool for diagnostics); an array whose length differs from ``t``'s or
            whose joint count differs from ``q``'s; no sample at all; a ``t`` that is not strictly
            increasing; ``meta`` that is not a JSON object or a ``status`` not one of
            ``ok, diverged, interrupted, error``; a NaN or inf in a logged state, reference, command
            or force of a log whose status is "ok".
        FileNotFoundError
            No such file.
        """
        path = Path(path)
        where = printable(path)
        limit = default_load_limit() if max_bytes is None else int(max_bytes)
        fh = _open_regular(path, where, limit)
        try:
            _check_declared_sizes(fh, where, limit)
            fh.seek(0)
            try:
                f = np.load(fh, allow_pickle=False, max_header_size=_MAX_HEADER)
            except (zipfile.BadZipFile, zlib.error, EOFError, ValueError, OSError) as exc:
                raise ValueError(f"{where}: not a SimResult .npz file ({type(exc).__name__}: {exc})") from None
            if not isinstance(f, np.lib.npyio.NpzFile):
                raise ValueError(f"{where}: not a SimResult .npz file (it holds a single array, not a zip of arrays)")
            with f:
                members = set(f.files)
                for name in (*_ARRAYS, "meta"):
                    if name not in members:
                        raise ValueError(f"{where}: missing array '{name}' (a SimResult .npz holds "
                                         f"{', '.join(_ARRAYS)} and meta)")
                arrays = {name: _member(f, name, where, _REAL_KINDS) for name in _ARRAYS}
                diags = {key[5:]: _member(f, key, where, _DIAG_KINDS) for key in f.files if key.startswith("diag/")}
                text = _member(f, "meta", where, "U")
        finally:
            fh.close()
        try:
            meta = json.loads(str(text))
        except ValueError as exc:
            raise ValueError(f"{where}: meta is not valid JSON ({exc})") from None
        if not isinstance(meta, dict):
            raise ValueError(f"{where}: meta must be a JSON object; got {type(meta).__name__}")
        status = meta.get("status", "ok")
        if status not in STATUSES:
            raise ValueError(f"{where}: meta.status must be one of {', '.join(STATUSES)}; got {printable(repr(status))}")
        res = cls(**arrays, diagnostics=diags, meta=meta)
        res._check_consistent(where)
        if res.n_steps == 0:
            raise ValueError(f"{where}: the log holds no sample (t has 0 rows); a SimResult file holds at least one "
                             f"control step")
        if status == "ok":
            for name in _ARRAYS:
                a = getattr(res, name)
                bad = ~np.isfinite(a)
                if bad.any():
                    k = int(np.flatnonzero(bad.reshape(a.shape[0], -1).any(axis=1))[0])
                    j = "" if a.ndim == 1 else f", joint {int(np.flatnonzero(bad[k])[0])}"
                    raise ValueError(f"{where}: array '{name}' holds {a[k] if a.ndim == 1 else a[k].tolist()} at row "
                                     f"{k}{j} (t = {res.t[k]:g} s) but meta.status is 'ok': an ok log is finite")
        return res

    def _check_consistent(self, where: str) -> None:
        """Raise ValueError (prefixed ``where``) unless every array has one row per sample of t."""
        t = np.asarray(self.t)
        if t.ndim != 1:
            raise ValueError(f"{where}: t must be 1-D; got shape {t.shape}")
        N = t.shape[0]
        if N and not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)):
            bad = np.flatnonzero(~np.isfinite(t))
            if bad.size:
                raise ValueError(f"{where}: t must be finite and strictly increasing; t[{bad[0]}] = {t[bad[0]]}")
            k = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
            raise ValueError(f"{where}: t must be finite and strictly increasing; "
                             f"t[{k}] = {t[k]:g} after t[{k - 1}] = {t[k - 1]:g}")
        q = np.asarray(self.q)
        for name in _ARRAYS[1:]:
            a = np.asarray(getattr(self, name))
            if a.ndim != 2 or a.shape[0] != N:
                rows = a.shape[0] if a.ndim else "no"
                if a.ndim >= 1 and a.shape[0] != N:
                    raise ValueError(f"{where}: array '{name}' has {rows} rows but t has {N}")
                raise ValueError(f"{where}: array '{name}' must have shape (N, n_joints); got {a.shape}")
            if a.shape != q.shape:
                raise ValueError(f"{where}: array '{name}' has shape {a.shape}; expected {q.shape} like q")
        for key, val in self.diagnostics.items():
            a = np.asarray(val)
            if a.ndim == 0 or a.shape[0] != N:
                rows = a.shape[0] if a.ndim else "no"
                raise ValueError(f"{where}: array 'diag/{key}' has {rows} rows but t has {N}")

    def to_csv(self, path: str | Path) -> Path:
        """One row per control step; columns ``t``, then ``q[joint]`` etc. for each logged array.

        Diagnostics of shape (N, n) are included; wider ones (estimates with
        several columns per joint) get ``name[joint][k]`` columns.
        """
        path = check_output_path(path, what="SimResult.to_csv path")
        self._check_consistent("SimResult.to_csv")
        names = self.meta.get("joint_names") or [str(i) for i in range(self.n_joints)]
        cols, data = ["t"], [self.t[:, None]]
        for name in _ARRAYS[1:]:
            cols += [f"{name}[{j}]" for j in names]
            data.append(getattr(self, name))
        for key, val in self.diagnostics.items():
            flat = val.reshape(val.shape[0], -1)
            if val.ndim == 2:
                cols += [f"{key}[{j}]" for j in names[: val.shape[1]]] if val.shape[1] == self.n_joints else \
                    [f"{key}[{i}]" for i in range(val.shape[1])]
            elif val.ndim == 1:
                cols.append(key)
                flat = val[:, None]
            else:
                cols += [f"{key}[{names[i]}][{k}]" for i in range(val.shape[1]) for k in range(val.shape[2])]
            data.append(flat)
        table = np.hstack([np.asarray(d, dtype=float) for d in data])
        with atomic_write(path, "w", newline="", what="SimResult.to_csv path") as fh:
            w = csv.writer(fh)
            w.writerow([printable(c) for c in cols])  # names from files: one line each
            w.writerows(table.tolist())
        return path


def _member(f, name: str, where: str, kinds: str) -> np.ndarray:
    """Array ``name`` of the open npz ``f``; a corrupt or pickled member, or one whose dtype kind is not
    in ``kinds``, is a ValueError naming it. Real arrays come back as float64."""
    try:
        a = f[name]
    except (zipfile.BadZipFile, zlib.error, EOFError, ValueError, OSError) as exc:
        raise ValueError(f"{where}: array '{printable(name)}' cannot be read ({type(exc).__name__}: {exc})") from None
    if a.dtype.kind not in kinds:
        want = "a string" if kinds == "U" else "real numbers (float or int)" + (" or bool" if "b" in kinds else "")
        raise ValueError(f"{where}: array '{printable(name)}' has dtype {a.dtype}; it must hold {want}")
    return a if kinds == "U" or a.dtype.kind == "f" else a.astype(float)


def _open_regular(path: Path, where: str, limit: int):
    """Open ``path`` for reading without blocking (O_NONBLOCK: a FIFO with no writer would wait) and
    refuse it unless it is a regular file of at most ``limit`` bytes."""
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(path, flags)
    except IsADirectoryError:
        raise IsADirectoryError(f"{where}: is a directory, not a SimResult .npz file") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = ("a FIFO" if stat.S_ISFIFO(st.st_mode) else "a directory" if stat.S_ISDIR(st.st_mode)
                    else "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)
                    else "a socket" if stat.S_ISSOCK(st.st_mode) else "not a regular file")
            raise ValueError(f"{where}: is {kind}, not a regular file; a SimResult .npz is read from a regular file")
        if st.st_size > limit:
            raise ValueError(f"{where}: the file holds {_size(st.st_size)}, over the limit of {_size(limit)} "
                             f"(SimResult.load max_bytes)")
    except BaseException:
        os.close(fd)
        raise
    return os.fdopen(fd, "rb")


def _check_declared_sizes(fh, where: str, limit: int) -> None:
    """Refuse a zip whose members declare more than ``limit`` bytes in all, by the zip directory
    and by each ``.npy`` header's shape and dtype, before any member is inflated.

    A member's declared sizes are what reading it would allocate; a member that inflates beyond its
    declared size fails zipfile's own check while it is read.
    """
    try:
        zf = zipfile.ZipFile(fh)
    except (zipfile.BadZipFile, OSError, EOFError, ValueError):
        return  # not a zip: np.load says what it is
    with zf:
        infos = zf.infolist()
        declared = sum(i.file_size for i in infos)
        if declared > limit:
            raise ValueError(f"{where}: its arrays inflate to {_size(declared)} (the zip directory's sizes), over "
                             f"the limit of {_size(limit)} (SimResult.load max_bytes)")
        total = 0
        for info in infos:
            if not info.filename.endswith(".npy"):
                continue
            try:
                with zf.open(info) as member:
                    version = np.lib.format.read_magic(member)
                    header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                              else np.lib.format.read_array_header_2_0)
                    shape, _, dtype = header(member, max_header_size=_MAX_HEADER)
            except (ValueError, zipfile.BadZipFile, zlib.error, EOFError, OSError, RuntimeError) as exc:
                raise ValueError(f"{where}: array '{printable(info.filename[:-4])}' has an unreadable header "
                                 f"({type(exc).__name__}: {exc})") from None
            nbytes = math.prod(int(d) for d in shape) * dtype.itemsize
            total += nbytes
            if total > limit:
                raise ValueError(f"{where}: array '{printable(info.filename[:-4])}' declares shape {tuple(shape)} of "
                                 f"{dtype} ({_size(nbytes)}); the arrays need over {_size(limit)}, the limit "
                                 f"(SimResult.load max_bytes)")


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    return str(obj)
