"""Figures of merit of a run, computed after a stated transient."""
from __future__ import annotations

from typing import Any

import numpy as np

from .log import SimResult

__all__ = ["summarize", "rms_error", "max_error", "chattering", "control_effort", "funnel_violations",
           "saturated_fraction", "degradations", "SATURATION_TOLERANCE", "spectral_chattering", "high_frequency_rms",
           "SPECTRAL_CUTOFF_FRACTION"]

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


#: The spectral chattering's cutoff as a fraction of the control rate 1/T: 0.05/T, 50 Hz at 1 kHz (a tenth of
#: the Nyquist frequency; above every loop bandwidth the tuner's boxes allow, ω T ≤ 0.25 rad: 40 Hz at 1 kHz).
SPECTRAL_CUTOFF_FRACTION = 0.05


def high_frequency_rms(u, dt: float, cutoff: float | None = None) -> np.ndarray:
    """RMS of the part of ``u`` above ``cutoff`` Hz, per column: the spectral chattering figure.

    Parameters
    ----------
    u : array_like, shape (K, ...)
        K samples at period ``dt`` (each column a joint or a run and joint), N or N·m.
    dt : float
        s.
    cutoff : float, optional
        f_c, Hz, in (0, 1/(2 dt)); default :data:`SPECTRAL_CUTOFF_FRACTION` / dt.

    Returns
    -------
    ndarray, shape u.shape[1:]
        √(Σ_{f_k > f_c} w_k |U_k|² / (K Σ h²)), N or N·m; zeros with fewer than 2 samples.

    Notes
    -----
    U = rfft(h (u − ū)) with a Hann window h (side lobes fall as 1/f³, so a slow, large command does not
    leak above f_c from the window's ends) and w_k = 2 but at DC and Nyquist; dividing by Σ h² makes it a
    power average, so a sinusoid of amplitude A whose frequency lies a few bins above f_c gives A/√2, one
    below f_c gives ≈ 0 (tested), and white noise of variance σ² gives σ √(1 − 2 f_c dt).
    """
    u = np.asarray(u, dtype=float)
    dt = float(dt)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"high_frequency_rms.dt must be > 0 s; got {dt!r}")
    fc = SPECTRAL_CUTOFF_FRACTION / dt if cutoff is None else float(cutoff)
    if not (np.isfinite(fc) and 0 < fc < 0.5 / dt):
        raise ValueError(f"high_frequency_rms.cutoff must be in (0, {0.5 / dt:g}) Hz (below Nyquist); got {cutoff!r}")
    K = u.shape[0] if u.ndim else 0
    if K < 2:
        return np.zeros(u.shape[1:])
    h = np.hanning(K).reshape((K,) + (1,) * (u.ndim - 1))
    spec = np.fft.rfft(h * (u - u.mean(axis=0)), axis=0)
    f = np.fft.rfftfreq(K, dt)
    w = np.full(f.shape, 2.0)
    w[0] = 1.0
    if K % 2 == 0:
        w[-1] = 1.0
    w = np.where(f > fc, w, 0.0).reshape((-1,) + (1,) * (u.ndim - 1))
    return np.sqrt(np.sum(w * np.abs(spec) ** 2, axis=0) / (K * np.sum(h * h)))


def spectral_chattering(res: SimResult, transient: float = 0.0, cutoff: float | None = None) -> np.ndarray:
    """RMS of u above ``cutoff`` Hz over t ≥ transient per joint, shape (n,), N or N·m (:func:`high_frequency_rms`;
    default cutoff :data:`SPECTRAL_CUTOFF_FRACTION` of the control rate)."""
    u = res.u[_window(res, transient)]
    dt = res.meta.get("control_dt", float(np.mean(np.diff(res.t))) if res.n_steps > 1 else 1.0)
    return high_frequency_rms(u, dt, cutoff)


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
        "chattering_spectral": spectral_chattering(res, transient).tolist(),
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
