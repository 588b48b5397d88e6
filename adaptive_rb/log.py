"""SimResult: everything a simulation logged, with save/load to .npz and CSV export."""
from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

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

    def after(self, t0: float) -> np.ndarray:
        """Boolean mask of the samples with t ≥ t0."""
        return self.t >= t0

    def truncated(self, k: int) -> "SimResult":
        """The first ``k`` samples."""
        arrays = {name: getattr(self, name)[:k] for name in _ARRAYS}
        return SimResult(**arrays, diagnostics={key: val[:k] for key, val in self.diagnostics.items()},
                         meta=dict(self.meta))

    # -------------------------------------------------------------- storage
    def save(self, path: str | Path) -> Path:
        """Write a compressed ``.npz`` (arrays, ``diag/NAME`` diagnostics, JSON meta)."""
        path = Path(path)
        payload = {name: getattr(self, name) for name in _ARRAYS}
        payload.update({f"diag/{key}": val for key, val in self.diagnostics.items()})
        payload["meta"] = np.array(json.dumps(self.meta, default=_json_default))
        np.savez_compressed(path, **payload)
        return path if path.suffix == ".npz" else path.with_suffix(path.suffix + ".npz")

    @classmethod
    def load(cls, path: str | Path) -> "SimResult":
        with np.load(Path(path), allow_pickle=False) as f:
            arrays = {name: f[name] for name in _ARRAYS}
            diags = {key[5:]: f[key] for key in f.files if key.startswith("diag/")}
            meta = json.loads(str(f["meta"]))
        return cls(**arrays, diagnostics=diags, meta=meta)

    def to_csv(self, path: str | Path) -> Path:
        """One row per control step; columns ``t``, then ``q[joint]`` etc. for each logged array.

        Diagnostics of shape (N, n) are included; wider ones (estimates with
        several columns per joint) get ``name[joint][k]`` columns.
        """
        path = Path(path)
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
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(cols)
            w.writerows(table.tolist())
        return path


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    return str(obj)
