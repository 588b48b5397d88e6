"""The adaptive law with the funnel's centre gain folded into Γ: the control for the funnel's claim."""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

__all__ = ["gain_matched_gains", "FUNNEL_KEYS"]

#: The robust_adaptive keys the adaptive law does not have (dropped by :func:`gain_matched_gains`).
FUNNEL_KEYS = ("funnel_initial", "funnel_final", "funnel_decay_rate", "funnel_adaptation_rate", "funnel_leakage",
               "funnel_initial_gain", "funnel_gap_floor", "funnel_gain_limit")

_OWNER = "gain_matched_gains"


def _per_joint(key: str, value: Any, rule: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{_OWNER}: robust_adaptive.{key} must be numeric; got {value!r}") from None
    if arr.ndim > 1:
        raise ValueError(f"{_OWNER}: robust_adaptive.{key} must be a scalar or a per-joint vector; got shape "
                         f"{arr.shape}")
    ok = np.isfinite(arr) & ((arr > 0) if rule == "> 0" else (arr >= 0))
    if not np.all(ok):
        raise ValueError(f"{_OWNER}: robust_adaptive.{key} must be finite and {rule}; got "
                         f"{np.array2string(arr, separator=', ')}")
    return arr


def gain_matched_gains(robust_adaptive_gains: Mapping[str, Any]) -> dict[str, Any]:
    """Map a robust_adaptive gain table to the adaptive table with the same gain at the funnel's centre.

    Parameters
    ----------
    robust_adaptive_gains : mapping
        SI gains of ``robust_adaptive`` (a preset's ``[controllers.robust_adaptive]`` table,
        or the resolved gains). It must give ``feedback_gain`` (Γ, N·s/m or N·m·s/rad),
        ``funnel_initial_gain`` (ρ̂(0), N or N·m) and ``funnel_final`` (ε_∞, m/s or rad/s),
        each a scalar or shape (n,): the defaults are not assumed, since the matched gain
        depends on them.

    Returns
    -------
    dict
        The same table without the funnel keys (:data:`FUNNEL_KEYS`) and with
        ``feedback_gain`` = Γ + ρ̂(0)/ε_∞ (ndarray, the broadcast shape of the three).

    Raises
    ------
    ValueError
        A missing key among the three, Γ < 0, ρ̂(0) < 0, ε_∞ ≤ 0, a non-finite value, or
        per-joint shapes that do not broadcast (naming the key, the rule and the value).

    Notes
    -----
    Near the funnel's centre (|s| ≪ F(t) = ε_∞ after the transient) the funnel torque
    −ρ̂ s / (F − |s|) is the linear feedback −(ρ̂/ε_∞) s, beside the law's own −Γ s. The adaptive law with
    Γ' = Γ + ρ̂(0)/ε_∞ therefore has the robust adaptive law's total feedback gain at
    the centre with no funnel: what the funnel buys beyond its gain (the growth of
    ρ̂/(F − |s|) towards the boundary, the adaptation of ρ̂) is the difference between the two.
    """
    if not isinstance(robust_adaptive_gains, Mapping):
        raise ValueError(f"{_OWNER}: robust_adaptive_gains must be a mapping of gain keys; got "
                         f"{type(robust_adaptive_gains).__name__}")
    for key in ("feedback_gain", "funnel_initial_gain", "funnel_final"):
        if key not in robust_adaptive_gains or robust_adaptive_gains[key] is None:
            raise ValueError(f"{_OWNER}: the robust_adaptive table must give {key!r} (the matched feedback gain "
                             f"Γ + ρ̂(0)/ε_∞ needs feedback_gain, funnel_initial_gain and funnel_final); got keys "
                             f"{sorted(robust_adaptive_gains)}")
    gamma = _per_joint("feedback_gain", robust_adaptive_gains["feedback_gain"], ">= 0")
    rho0 = _per_joint("funnel_initial_gain", robust_adaptive_gains["funnel_initial_gain"], ">= 0")
    eps = _per_joint("funnel_final", robust_adaptive_gains["funnel_final"], "> 0")
    try:
        matched = gamma + rho0 / eps
    except ValueError:
        raise ValueError(f"{_OWNER}: feedback_gain {gamma.shape}, funnel_initial_gain {rho0.shape} and funnel_final "
                         f"{eps.shape} must have the same number of joints (or be scalars)") from None
    out = {key: value for key, value in robust_adaptive_gains.items() if key not in FUNNEL_KEYS}
    out["feedback_gain"] = matched
    return out
