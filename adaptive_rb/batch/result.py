"""The outcome of a batch: figures of merit per run, computed online."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["BatchResult"]


@dataclass
class BatchResult:
    """Figures of merit of every run of a batch (computed online, no full log unless ``record``).

    Attributes
    ----------
    rms_error, max_error : ndarray, shape (B, n)
        Over t ≥ transient, from the true position (as :mod:`adaptive_rb.metrics`); NaN when no sample.
    control_effort : ndarray, shape (B, n)
        RMS of u over t ≥ transient.
    funnel_violations : ndarray of int, shape (B, n)
        Control steps outside the funnel over t ≥ transient.
    diverged : ndarray of bool, shape (B,)
    failure_time : ndarray, shape (B,)
        s (NaN for runs that did not diverge).
    steps : ndarray of int, shape (B,)
        Control steps logged (N, or up to the divergence).
    messages : list of str
        "" or the divergence message of each run.
    trace : dict of str to ndarray (N, B, n)
        With ``record=True``: q, v, q_meas, v_meas, u, tau, q_d (shared, (N, n)).
    meta : dict
    saturated : ndarray of int, shape (B, n)
        Control steps over t ≥ transient whose command reached the saturation limit, |u| ≥ limit
        (zeros without a saturation).
    """

    rms_error: np.ndarray
    max_error: np.ndarray
    control_effort: np.ndarray
    funnel_violations: np.ndarray
    diverged: np.ndarray
    failure_time: np.ndarray
    steps: np.ndarray
    messages: list
    trace: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    saturated: np.ndarray | None = None

    @property
    def batch(self) -> int:
        return int(self.diverged.shape[0])
