"""Figures of merit of a run, computed after a stated transient."""
from __future__ import annotations

from typing import Any

import numpy as np

from .log import SimResult

__all__ = ["summarize", "rms_error", "max_error", "chattering", "control_effort", "funnel_violations"]


def _window(res: SimResult, transient: float) -> np.ndarray:
    mask = res.t >= transient
    if not mask.any():
        raise ValueError(f"transient = {transient} s leaves no sample (the run lasts {res.t[-1] if res.n_steps else 0:.6g} s)")
    return mask


def rms_error(res: SimResult, transient: float = 0.0) -> np.ndarray:
    """√mean(e²) per joint over t ≥ transient, shape (n,), m or rad (true position)."""
    e = res.error[_window(res, transient)]
    return np.sqrt(np.mean(e * e, axis=0))


def max_error(res: SimResult, transient: float = 0.0) -> np.ndarray:
    """max |e| per joint over t ≥ transient, shape (n,)."""
    return np.max(np.abs(res.error[_window(res, transient)]), axis=0)


def control_effort(res: SimResult, transient: float = 0.0) -> np.ndarray:
    """RMS of the command u per joint over t ≥ transient, shape (n,), N or N·m."""
    u = res.u[_window(res, transient)]
    return np.sqrt(np.mean(u * u, axis=0))


def chattering(res: SimResult, transient: float = 0.0) -> np.ndarray:
    """Total variation of u per second, Σ|u_{k+1} − u_k| / duration, per joint, N/s or N·m/s."""
    u = res.u[_window(res, transient)]
    if u.shape[0] < 2:
        return np.zeros(res.n_joints)
    span = u.shape[0] * res.meta.get("control_dt", float(np.mean(np.diff(res.t))))
    return np.sum(np.abs(np.diff(u, axis=0)), axis=0) / span


def funnel_violations(res: SimResult, transient: float = 0.0) -> np.ndarray:
    """Control steps outside the funnel F(t) per joint over t ≥ transient (zeros without a funnel)."""
    out = res.diagnostics.get("outside_funnel")
    if out is None:
        return np.zeros(res.n_joints, dtype=int)
    return np.sum(out[_window(res, transient)] > 0, axis=0).astype(int)


def summarize(res: SimResult, transient: float = 0.0) -> dict[str, Any]:
    """All of the above as lists (JSON-ready), with the status of the run."""
    return {
        "status": res.status,
        "rms_error": rms_error(res, transient).tolist(),
        "max_error": max_error(res, transient).tolist(),
        "control_effort": control_effort(res, transient).tolist(),
        "chattering": chattering(res, transient).tolist(),
        "funnel_violations": funnel_violations(res, transient).tolist(),
        "transient": transient,
        "steps": res.n_steps,
    }
