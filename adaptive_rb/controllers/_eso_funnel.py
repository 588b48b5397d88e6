"""The ``funnel`` term of ``eso_compensated``: the paper's robust part (eq. 41) on the ESO loop's tracking variable.

ADRC's feedback is a sliding law in disguise: with e = ẑ_1 − q_d and ė = ẑ_2 − q̇_d (the observer's states),

    u_0 = J_n (q̈_d − ẑ_3) − J_n (ω_c² e + 2 ω_c ė) = J_n (q̈_d − ẑ_3) − Γ s,   s = ė + Λ e,  Λ = ω_c/2,  Γ = 2 ω_c J_n,

so s is the loop's tracking variable, and the paper's robust terms act on it unchanged: the adaptive bound
−min(K̂·φ, L) tanh(s/δ) (eq. 25, :class:`~adaptive_rb.terms.BoundAdaptation`, local regressor
φ_i = [|q̈_r,i|, |q̇_r,i|, 1, 1]) and the funnel compensator −min(ρ̂/(F − |s|), k̄) s with F(t) (eqs. 35–37, 42,
:class:`~adaptive_rb.terms.FunnelCompensator`). Their gains come from :mod:`adaptive_rb.scaling`'s rules for
robust_adaptive with the loop's own κ_Γ = Γ T/m = 2 ω_c T J_n/m (:func:`funnel_defaults`): ε_∞, δ and D from
:func:`~adaptive_rb.scaling.robust_widths`, the funnel's gains from :func:`~adaptive_rb.scaling.funnel_gains`, and
the run-time bound L of the robust term's total slope from :func:`~adaptive_rb.scaling.robust_torque_limit`, so
(Γ + ρ̂(0)/ε_∞ + L/δ) T/m ≤ 0.75 on any reference.

ε_∞ also holds the disturbance jump Δd of a velocity reversal (scaling's *Funnel width*: a sampled loop whose gain
on s is capped at (κ_Γ + κ_cap) m/T cannot hold s below s* = Δd T/((κ_Γ + κ_cap) m)), with Δd from the datasheet
friction the table declares and its declared relative uncertainty u (``funnel_friction_uncertainty``,
:func:`friction_jump`), not only from the URDF's nominal Coulomb friction.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..terms import BoundAdaptation, FunnelBoundary, FunnelCompensator

__all__ = ["FUNNEL_KEYS", "FunnelPart", "funnel_part", "funnel_defaults", "check_funnel_keys", "eso_scale_sensor",
           "FRICTION_UNCERTAINTY", "friction_jump"]

#: The gain keys of the ``funnel`` term (flat names: ``[controllers.eso_compensated.funnel] final`` is
#: ``funnel_final``, ``[controllers.eso_compensated.bound] torque_limit`` is ``bound_torque_limit``).
FUNNEL_KEYS = ("funnel_initial", "funnel_final", "funnel_decay_rate", "funnel_adaptation_rate", "funnel_leakage",
               "funnel_initial_gain", "funnel_gap_floor", "funnel_gain_limit", "boundary_layer",
               "bound_adaptation_rate", "bound_leakage", "bound_initial", "bound_limit", "bound_torque_limit",
               "funnel_friction_uncertainty")
#: Keys with a fixed default (None: ε_0 from s(0), the paper's gap; 0: K̂(0); inf: no projection bound; the
#: friction uncertainty None: FRICTION_UNCERTAINTY where it sizes ε_∞, unused when ``funnel_final`` is given).
_FIXED = {"funnel_initial": None, "funnel_gap_floor": None, "bound_initial": 0.0, "bound_limit": np.inf,
          "funnel_friction_uncertainty": None}
#: u: the default relative uncertainty of the datasheet friction (the plant's F_c and F_s within (1 ± u) of
#: ``friction_initial``'s), which the jump bound of ε_∞ covers; 0.4 covers the held-out study's ±40 % plants.
FRICTION_UNCERTAINTY = 0.4
#: The estimates the term adds per joint (K̂: 4, ρ̂: 1): each gets 1/5 of the adaptation ratio η.
_ESTIMATES = 5


@dataclass(frozen=True)
class FunnelPart:
    """The ``funnel`` term's two parts and the loop's slope.

    Attributes
    ----------
    slope : ndarray, shape (n,)
        Λ = ω_c / 2, 1/s: s = ė + Λ e on the observer's states.
    bounds : BoundAdaptation
        −min(K̂·φ, L) tanh(s/δ) with the local regressor.
    funnel : FunnelCompensator
        −min(ρ̂/(F − |s|), k̄) s and F(t).
    """

    slope: np.ndarray
    bounds: BoundAdaptation
    funnel: FunnelCompensator


def check_funnel_keys(owner: str, gains: dict[str, Any], on: bool, terms) -> None:
    """Refuse a ``funnel`` gain given while ``terms`` holds no ``funnel`` (it would not take effect)."""
    if on:
        return
    given = [key for key in FUNNEL_KEYS if gains.get(key) is not None and key not in _FIXED]
    given += [key for key in ("bound_initial", "bound_limit", "funnel_initial", "funnel_gap_floor",
                              "funnel_friction_uncertainty")
              if gains.get(key) is not None and not _is_fixed(key, gains[key])]
    if given:
        raise ValueError(f"{owner}.{given[0]} is a gain of the 'funnel' term, and terms = {tuple(terms)!r} does not "
                         f"hold it (the gain would not take effect); add 'funnel' to terms or drop the key; got "
                         f"{gains[given[0]]!r}")


def _is_fixed(key: str, value) -> bool:
    fixed = _FIXED[key]
    if fixed is None or value is None:
        return value is fixed
    arr = np.asarray(value, dtype=float)
    return bool(np.all(arr == fixed))


def funnel_part(owner: str, n: int, control_bandwidth: np.ndarray, gains: dict[str, Any]) -> FunnelPart:
    """The term from its resolved gain keys (:data:`FUNNEL_KEYS`); a key still None is refused by name."""
    g = {key: gains.get(key) if gains.get(key) is not None else _FIXED.get(key) for key in FUNNEL_KEYS}
    for key in FUNNEL_KEYS:
        if g[key] is None and key not in _FIXED:
            raise ValueError(f"{owner}.{key} is None: the 'funnel' term's defaults are scaled from the robot's model "
                             f"(make_controller(..., robot=...)); without one, give {key}")
    bounds = BoundAdaptation(n, adaptation_rate=g["bound_adaptation_rate"], leakage=g["bound_leakage"],
                             initial_estimate=g["bound_initial"], regressor="local", sign="tanh",
                             boundary_layer=g["boundary_layer"], upper_bound=g["bound_limit"],
                             torque_limit=g["bound_torque_limit"])
    boundary = FunnelBoundary(n, final=g["funnel_final"], decay_rate=g["funnel_decay_rate"], initial=g["funnel_initial"])
    funnel = FunnelCompensator(n, boundary, adaptation_rate=g["funnel_adaptation_rate"], leakage=g["funnel_leakage"],
                               initial_gain=g["funnel_initial_gain"], gap_floor=g["funnel_gap_floor"],
                               gain_limit=g["funnel_gain_limit"])
    slope = 0.5 * np.asarray(control_bandwidth, dtype=float)
    slope.setflags(write=False)
    return FunnelPart(slope, bounds, funnel)


def check_uncertainty(owner: str, value, n: int) -> np.ndarray:
    """u of ``funnel_friction_uncertainty`` as shape (n,), refused unless 0 <= u < 1 (owner.key, rule, value)."""
    from .._validate import per_joint

    u = per_joint(f"{owner}.funnel_friction_uncertainty", value, n, rule=">= 0")
    if np.any(u >= 1):
        raise ValueError(f"{owner}.funnel_friction_uncertainty must be in [0, 1) (the relative uncertainty u of the "
                         f"datasheet F_c, F_s: the plant's within (1 ± u) of friction_initial's); got {u.tolist()}")
    return u


def friction_jump(friction, uncertainty, compensated: bool) -> np.ndarray:
    """Δd: the largest friction jump of a velocity reversal the loop must absorb, shape (n,), N or N·m.

    Parameters
    ----------
    friction : ndarray, shape (n, 3)
        The datasheet θ̂_f = [F̂_c, F̂_s, F̂_v] of the table (``friction_initial``), N or N·m (and N·s/m or N·m·s/rad).
    uncertainty : ndarray, shape (n,)
        u in [0, 1): the plant's F_c ∈ (1 ± u) F̂_c and F_s ∈ (1 ± u) F̂_s.
    compensated : bool
        Whether the composition feeds the Coulomb part forward (the ``friction`` term).

    Returns
    -------
    ndarray, shape (n,)
        2 max(F_s − F_c) = 2 ((1 + u) F̂_s − (1 − u) F̂_c) with the friction term, else 2 (1 + u) F̂_s (≥ 0).

    Notes
    -----
    Through a reversal the Tustin curve goes from +F_s to −F_s; with the Coulomb part fed forward at q̇_d what is left
    is the Stribeck hump sgn(q̇)(F_s − F_c)e^(−(q̇/v_s)²), whose swing 2 (F_s − F_c) happens within one period at the
    plant's own reversal and breakaway once the velocity changes by more than v_s in a period (the step takes
    Δd T/m; any v_s down to 0), not at the reference's, so the feed-forward of the nominal hump at q̇_d does not
    remove it in time: the bound takes the whole swing at the corner of the declared box, so no lower bound on v_s is
    needed. Without the friction term the whole 2 F_s is left.
    """
    f = np.asarray(friction, dtype=float)
    fc, fs = f[:, 0], f[:, 1]
    u = np.asarray(uncertainty, dtype=float)
    swing = (1 + u) * fs - ((1 - u) * fc if compensated else 0.0)
    return 2 * np.maximum(swing, 0.0)


def eso_scale_sensor(sensor):
    """The sensor as the ESO sees it: the observer differentiates q, so the noise floor of ẑ_2 is taken as a
    differenced encoder's, r/T + 3√2 σ_q/T, whatever the sensor's own velocity (None stays None)."""
    if sensor is None or getattr(sensor, "velocity", "difference") == "difference":
        return sensor
    return replace(sensor, velocity="difference", velocity_noise=0.0)


def funnel_defaults(owner: str, g: dict[str, Any], n: int, dt: float, scale) -> dict[str, Any]:
    """Fill the None ``funnel`` keys of an ``eso_compensated`` table from the model (:mod:`adaptive_rb.scaling`).

    Parameters
    ----------
    owner : str
        The controller's name, for messages.
    g : dict
        The table, ``nominal_inertia`` and ``control_bandwidth`` resolved (shape (n,)).
    n : int
    dt : float
        T, s.
    scale : ModelScale or None
        :func:`adaptive_rb.scaling.model_scale` of the robot with the sensor as the ESO sees it
        (:func:`eso_scale_sensor`); None (no model): every key must be given.

    Returns
    -------
    dict
        ``g`` with the scaled keys filled (a key the caller gave is kept).

    Notes
    -----
    With m the effective inertia, Λ = ω_c/2 and κ_Γ = 2 ω_c T J_n/m (ADRC's feedback on s), and robust_adaptive's
    default knobs (k_ε = 10, κ_ρ = 0.1, κ_cap = 0.5, η = 2e-3 shared by K̂ and ρ̂): ε_∞, δ, D
    (:func:`~adaptive_rb.scaling.robust_widths`), the funnel's keys (:func:`~adaptive_rb.scaling.funnel_gains`, ε_∞
    at least 1.5 Δd T/((κ_Γ + κ_cap) m) with Δd the larger of :func:`friction_jump` of ``friction_initial`` at the
    uncertainty u = ``funnel_friction_uncertainty`` (default :data:`FRICTION_UNCERTAINTY`) and the URDF's 2 F_c),
    L (:func:`~adaptive_rb.scaling.robust_torque_limit`), K̄ = L/(4 ψ̄), γ_K = (η/5) m/(T² ψ̄²) and σ_K = 2σ*
    (:func:`~adaptive_rb.scaling.drift_leakage`) with ψ̄ the local regressor's scale.
    """
    from ..scaling import (KNOBS, _regressor_scales, drift_leakage, funnel_gains, robust_torque_limit,
                           robust_widths)

    g = dict(g)
    given_u = g.get("funnel_friction_uncertainty")
    if given_u is not None:
        if g.get("funnel_final") is not None:
            raise ValueError(f"{owner}.funnel_friction_uncertainty sizes the default funnel_final (ε_∞'s jump bound), "
                             f"and funnel_final is given ({g['funnel_final']!r}), so it would not take effect; give "
                             f"one of the two; got {given_u!r}")
        check_uncertainty(owner, given_u, n)
    missing = [key for key in FUNNEL_KEYS if g.get(key) is None and key not in _FIXED]
    if not missing:
        return g
    if scale is None:
        raise ValueError(f"{owner}.{missing[0]} is None: the 'funnel' term's defaults are scaled from the robot's "
                         f"model (make_controller(..., robot=...)); without one, give {missing[0]}")
    T, m = float(dt), scale.inertia
    Jn = np.broadcast_to(np.asarray(g["nominal_inertia"], dtype=float), (n,))
    wc = np.broadcast_to(np.asarray(g["control_bandwidth"], dtype=float), (n,))
    lam = 0.5 * wc
    kg = 2.0 * wc * T * Jn / m
    ke, kr, kc = (np.full(n, float(KNOBS[key][0])) for key in ("noise_margin", "funnel_gain_ratio",
                                                               "funnel_cap_ratio"))
    if np.any(kg + kc >= 2):
        i = int(np.argmax(kg))
        raise ValueError(f"{owner}.control_bandwidth at joint {i} gives ADRC's feedback on s the slope "
                         f"2 ω_c T J_n/m = {kg[i]:.4g}; with the funnel's cap {kc[i]:g} m/T the sampled loop needs "
                         f"the sum < 2; got control_bandwidth {wc[i]:.6g} rad/s")
    eta_col = float(KNOBS["adaptation_ratio"][0]) / _ESTIMATES
    eps, delta, _ = robust_widths(scale, lam, ke)
    options = {key: g[key] for key in ("funnel_final", "funnel_initial_gain") if g.get(key) is not None}
    if g.get("boundary_layer") is not None:
        delta = np.broadcast_to(np.asarray(g["boundary_layer"], dtype=float), (n,))
    jump = None
    if g.get("funnel_final") is None:  # ε_∞ from the rules: its jump bound from the datasheet friction and u
        u = check_uncertainty(owner, FRICTION_UNCERTAINTY if given_u is None else given_u, n)
        theta = np.broadcast_to(np.asarray(g.get("friction_initial", 0.0), dtype=float), (n, 3))
        jump = friction_jump(theta, u, "friction" in tuple(g.get("terms", ())))
        g["funnel_friction_uncertainty"] = u
    scaled = funnel_gains(owner, scale, lam, eps, kg, kr, kc, eta_col, options, jump=jump)
    scaled["boundary_layer"] = delta
    psi_K, _ = _regressor_scales(owner, scale, lam, "local")
    total = robust_torque_limit(scale, delta, kg, kr)
    scaled["bound_torque_limit"] = total
    scaled["bound_limit"] = (total / 4)[:, None] / psi_K
    scaled["bound_adaptation_rate"] = (eta_col * m / T ** 2)[:, None] / psi_K ** 2
    scaled["bound_leakage"] = 2 * drift_leakage(scale, psi_K, kg)
    for key, value in scaled.items():
        if g.get(key) is None:
            g[key] = value
    return g
