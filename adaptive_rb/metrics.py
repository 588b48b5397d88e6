"""Figures of merit of a run, computed after a stated transient."""
from __future__ import annotations

from typing import Any

import numpy as np

from .log import SimResult

__all__ = ["summarize", "rms_error", "max_error", "chattering", "control_effort", "funnel_violations",
           "saturated_fraction", "degradations", "SATURATION_TOLERANCE"]

#: A run is "degraded" when, after the transient, a joint's command sat at the saturation limit on
#: more than this fraction of the control steps.
SATURATION_TOLERANCE = 0.01


def _window(res: SimResult, transient: float) -> np.ndarray:
    mask = res.t >= transient
    if not mask.any():
        raise ValueError(f"transient = {transient} s leaves no sample (the run lasts {res.t[-1] if res.n_steps else 0:.6g} s)")
    return mask


def rms_error(res: SimResult, transient: float = 0.0) -> np.ndarray:
    """√mean(e²) per joint over t ≥ transient, shape (n,), m or rad (true position)."""
    e = res.error[_window(res, transient)]
    return np.sqrt(np.mean(e * e, axis=0))


def reference_motion(res: SimResult, transient: float = 0.0) -> np.ndarray:
    """RMS of q_d about its mean per joint over t ≥ transient, shape (n,), m or rad: the motion to track
    (A/√2 for a sinusoid of amplitude A over whole periods; 0 for a joint held still)."""
    qd = res.q_d[_window(res, transient)]
    return np.sqrt(np.mean((qd - qd.mean(axis=0)) ** 2, axis=0))


def tracking_share(res: SimResult, transient: float = 0.0) -> np.ndarray:
    """RMS error over the reference's RMS motion per joint (:func:`reference_motion`), shape (n,), dimensionless:
    about 0 tracks, about 1 or more stood still (NaN on a joint the reference holds still)."""
    motion = reference_motion(res, transient)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(motion > 0, rms_error(res, transient) / motion, np.nan)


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


def saturated_fraction(res: SimResult, limit, transient: float = 0.0) -> np.ndarray:
    """Fraction of the control steps over t ≥ transient with |u| ≥ ``limit``, per joint, shape (n,).

    ``limit`` (shape (n,) or scalar, N or N·m) is the plant's saturation; inf gives 0.
    """
    u = res.u[_window(res, transient)]
    lim = np.broadcast_to(np.asarray(limit, dtype=float), (res.n_joints,))
    return np.mean(np.abs(u) >= lim, axis=0)


def degradations(res: SimResult, transient: float = 0.0, *, saturation=None, effort=None) -> list[str]:
    """Why a run that finished is not healthy, one sentence per joint and cause (empty if healthy).

    After the transient: a step outside the funnel; the command at the saturation limit on more
    than :data:`SATURATION_TOLERANCE` of the steps; |u| above the robot's effort limit.

    Parameters
    ----------
    res : SimResult
    transient : float
        s.
    saturation : array_like, shape (n,), optional
        The plant's saturation limit, N or N·m (None: no saturation).
    effort : array_like, shape (n,), optional
        The robot's effort limits, N or N·m (inf where the URDF gives none).
    """
    names = res.meta.get("joint_names") or [str(j) for j in range(res.n_joints)]
    window = _window(res, transient)
    steps = int(np.count_nonzero(window))
    reasons = []
    for j, k in enumerate(funnel_violations(res, transient)):
        if k:
            reasons.append(f"joint {names[j]!r} was outside the funnel on {k} of {steps} steps after the transient")
    if saturation is not None:
        lim = np.broadcast_to(np.asarray(saturation, dtype=float), (res.n_joints,))
        for j, f in enumerate(saturated_fraction(res, lim, transient)):
            if f > SATURATION_TOLERANCE:
                reasons.append(f"joint {names[j]!r}: the command was at the saturation limit ±{lim[j]:.4g} on "
                               f"{100 * f:.1f} % of the steps (more than {100 * SATURATION_TOLERANCE:g} %)")
    if effort is not None:
        eff = np.broadcast_to(np.asarray(effort, dtype=float), (res.n_joints,))
        peak = np.max(np.abs(res.u[window]), axis=0)
        for j in np.flatnonzero(peak > eff):
            reasons.append(f"joint {names[j]!r}: |u| reached {peak[j]:.4g}, above the effort limit {eff[j]:.4g}")
    return reasons
