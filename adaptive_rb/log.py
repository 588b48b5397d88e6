"""SimResult: everything a simulation logged, with save/load to .npz and CSV export."""
from __future__ import annotations

import csv
import json
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._atomic import atomic_write, check_output_path

__all__ = ["SimResult"]

_ARRAYS = ("t", "q", "v", "q_meas", "v_meas", "q_d", "v_d", "a_d", "u", "tau", "friction", "disturbance")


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
    def load(cls, path: str | Path) -> "SimResult":
        """Read a log written by :meth:`save`.

        Raises
        ------
        ValueError
            Naming the file: not an ``.npz`` (or truncated), a missing array, an array
            whose length differs from ``t``'s or whose joint count differs from ``q``'s,
            a ``t`` that is not strictly increasing, or ``meta`` that is not a JSON object.
        FileNotFoundError
            No such file.
        """
        path = Path(path)
        where = str(path)
        try:
            f = np.load(path, allow_pickle=False)
        except (FileNotFoundError, IsADirectoryError, PermissionError):
            raise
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
            arrays = {name: _member(f, name, where) for name in _ARRAYS}
            diags = {key[5:]: _member(f, key, where) for key in f.files if key.startswith("diag/")}
            text = _member(f, "meta", where)
        try:
            meta = json.loads(str(text))
        except ValueError as exc:
            raise ValueError(f"{where}: meta is not valid JSON ({exc})") from None
        if not isinstance(meta, dict):
            raise ValueError(f"{where}: meta must be a JSON object; got {type(meta).__name__}")
        res = cls(**arrays, diagnostics=diags, meta=meta)
        res._check_consistent(where)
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
            w.writerow(cols)
            w.writerows(table.tolist())
        return path


def _member(f, name: str, where: str) -> np.ndarray:
    """Array ``name`` of the open npz ``f``; a corrupt or pickled member is a ValueError naming it."""
    try:
        return f[name]
    except (zipfile.BadZipFile, zlib.error, EOFError, ValueError, OSError) as exc:
        raise ValueError(f"{where}: array '{name}' cannot be read ({type(exc).__name__}: {exc})") from None


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    return str(obj)
