"""Fused kernel of :class:`~adaptive_rb.controllers.SlidingLawController`: one compiled call per update.

The terms in :mod:`adaptive_rb.terms` are the source of truth; this module
re-states their torques, adaptation laws and projections joint by joint in a
single numba loop, so that a control step costs one call instead of ~50 small
numpy operations. ``tests/test_fused.py`` checks that it gives the same u,
diagnostics and estimates as the term-by-term path (to 1e-12) for every option.

Packed layouts (per joint, the last axis):

- parameters ``P`` (n, N_PARAMS): the columns named below;
- estimates ``est`` (…, n, N_EST): K̂ (4), θ̂_f (3), d̂_r, d̂_l, ρ̂, p⁻ (the deadzone side of the
  previous command, :func:`~adaptive_rb.terms.deadzone.deadzone_rates`);
- signals ``out`` (…, N_SIG, n): the rows of :data:`SIGNALS`.
"""
from __future__ import annotations

import numpy as np

try:  # numba is a dependency; the term-by-term path stays available without it
    from numba import njit
except ImportError:  # pragma: no cover
    njit = None

from ..terms import _common as _tc
from ..terms import deadzone as _dz

__all__ = ["AVAILABLE", "SIGNALS", "EST_K", "EST_THETA", "EST_DR", "EST_DL", "EST_RHO", "EST_SIDE", "N_EST",
           "pack_parameters", "pack_flags", "run_row", "run_rows"]

AVAILABLE = njit is not None

#: Rows of the signal block, in order.
SIGNALS = ("e", "e_dot", "s", "funnel_boundary", "outside_funnel", "u_feedback", "u_bound", "u_friction",
           "u_finite_time", "u_switching", "u_funnel", "u_d", "u")
N_SIG = len(SIGNALS)
EST_K, EST_THETA, EST_DR, EST_DL, EST_RHO, EST_SIDE, N_EST = slice(0, 4), slice(4, 7), 7, 8, 9, 10, 11

# parameter columns
_LAM, _GAIN = 0, 1
_B_RATE, _B_RL, _B_INV = 2, 6, 10          # γ (4), γσ (4), 1/δ
_F_RATE, _F_RL, _F_INV_VS = 11, 14, 17     # Γ_f (3), Γ_f σ_f (3), 1/v_s
_FT_GAIN, _FT_EXP, _FT_INV = 18, 19, 20    # β, γ, 1/δ
_SW_GAIN, _SW_INV = 21, 22                 # K, 1/δ
_FU_FINAL, _FU_DECAY, _FU_RATE, _FU_RL, _FU_FLOOR, _FU_BELOW = 23, 24, 25, 26, 27, 28
_DZ_RATE, _DZ_RL = 29, 31                  # [γ_r, γ_l], [γ_r σ_r, γ_l σ_l]
_B_MAX, _DZ_MAX = 33, 37                   # K̄ (4), [d̄_r, d̄_l]: the projections' upper bounds (inf: none)
N_PARAMS = 39

# flags
(_HAS_B, _B_LOCAL, _B_EXACT, _HAS_F, _F_DESIRED, _HAS_FT, _FT_EXACT, _HAS_SW, _SW_EXACT, _HAS_FU, _FU_FLOORED,
 _HAS_DZ) = range(12)


def pack_parameters(ctrl) -> np.ndarray:
    """The per-joint parameter block ``P`` of a controller's terms (zeros for terms that are off)."""
    n = ctrl.n_joints
    P = np.zeros((n, N_PARAMS))
    P[:, _LAM] = ctrl.surface.slope
    P[:, _GAIN] = ctrl.feedback.feedback_gain
    if ctrl.bounds is not None:
        b = ctrl.bounds
        P[:, _B_RATE:_B_RATE + 4], P[:, _B_RL:_B_RL + 4], P[:, _B_INV] = b.adaptation_rate, b._rate_leak, b._inv_delta
        P[:, _B_MAX:_B_MAX + 4] = b.upper_bound
    if ctrl.friction is not None:
        f = ctrl.friction
        P[:, _F_RATE:_F_RATE + 3], P[:, _F_RL:_F_RL + 3], P[:, _F_INV_VS] = f.adaptation_rate, f._rate_leak, f._inv_vs
    if ctrl.finite_time is not None:
        ft = ctrl.finite_time
        P[:, _FT_GAIN], P[:, _FT_EXP], P[:, _FT_INV] = ft.gain, ft.exponent, ft._inv_delta
    if ctrl.switching is not None:
        sw = ctrl.switching
        P[:, _SW_GAIN], P[:, _SW_INV] = sw.gain, sw._inv_delta
    if ctrl.funnel is not None:
        fu = ctrl.funnel
        P[:, _FU_FINAL], P[:, _FU_DECAY] = fu.boundary.final, fu.boundary.decay_rate
        P[:, _FU_RATE], P[:, _FU_RL], P[:, _FU_FLOOR], P[:, _FU_BELOW] = (fu.adaptation_rate, fu._rate_leak,
                                                                         fu._floor, fu._outside_below)
    if ctrl.deadzone is not None:
        d = ctrl.deadzone
        P[:, _DZ_RATE:_DZ_RATE + 2], P[:, _DZ_RL:_DZ_RL + 2] = d.adaptation_rate, d._rate_leak
        P[:, _DZ_MAX:_DZ_MAX + 2] = d.width_limit
    return P


def pack_flags(ctrl) -> np.ndarray:
    """Which terms are on and their options, as an int64 vector."""
    b, f, ft, sw, fu = ctrl.bounds, ctrl.friction, ctrl.finite_time, ctrl.switching, ctrl.funnel
    return np.array([b is not None, b is not None and b._local, b is not None and b._exact,
                     f is not None, f is not None and f._desired,
                     ft is not None, ft is not None and ft._exact,
                     sw is not None, sw is not None and sw._exact,
                     fu is not None, fu is not None and fu.gap_floor is not None,
                     ctrl.deadzone is not None], dtype=np.int64)


def _row(t, dt, q, v, q_d, v_d, a_d, P, flags, span, est, count, out, est_new, count_new):
    """One plant: write the signals into ``out`` (N_SIG, n), the next estimates into ``est_new``."""
    n = q.shape[0]
    has_b, b_local, b_exact = flags[_HAS_B], flags[_B_LOCAL], flags[_B_EXACT]
    has_f, f_desired = flags[_HAS_F], flags[_F_DESIRED]
    has_ft, ft_exact, has_sw, sw_exact = flags[_HAS_FT], flags[_FT_EXACT], flags[_HAS_SW], flags[_SW_EXACT]
    has_fu, fu_floored, has_dz = flags[_HAS_FU], flags[_FU_FLOORED], flags[_HAS_DZ]
    # sliding surface, and the global regressor's norms ‖q̈_r‖, ‖q̇_r‖
    sum_a = 0.0
    sum_v = 0.0
    for i in range(n):
        lam = P[i, _LAM]
        e = q[i] - q_d[i]
        e_dot = v[i] - v_d[i]
        lam_e = lam * e
        out[0, i] = e
        out[1, i] = e_dot
        out[2, i] = e_dot + lam_e
        v_r = v_d[i] - lam_e
        a_r = a_d[i] - lam * e_dot
        sum_a += a_r * a_r
        sum_v += v_r * v_r
    phi_a = np.sqrt(sum_a)
    phi_v = np.sqrt(sum_v)
    for i in range(n):
        s = out[2, i]
        abs_s = abs(s)
        est_new[i, :] = est[i, :]
        u_fb = -P[i, _GAIN] * s
        u_d = u_fb
        u_b = 0.0
        if has_b:
            if b_local:
                lam = P[i, _LAM]
                phi_a = abs(a_d[i] - lam * out[1, i])
                phi_v = abs(v_d[i] - lam * out[0, i])
            sg = np.sign(s) if b_exact else np.tanh(s * P[i, _B_INV])
            k0, k1, k2, k3 = est[i, 0], est[i, 1], est[i, 2], est[i, 3]
            u_b = -(k0 * phi_a + k1 * phi_v + k2 + k3) * sg
            u_d = u_d + u_b
            est_new[i, 0] = min(max(k0 + dt * (P[i, _B_RATE] * (abs_s * phi_a) - P[i, _B_RL] * k0), 0.0),
                                P[i, _B_MAX])
            est_new[i, 1] = min(max(k1 + dt * (P[i, _B_RATE + 1] * (abs_s * phi_v) - P[i, _B_RL + 1] * k1), 0.0),
                                P[i, _B_MAX + 1])
            est_new[i, 2] = min(max(k2 + dt * (P[i, _B_RATE + 2] * abs_s - P[i, _B_RL + 2] * k2), 0.0),
                                P[i, _B_MAX + 2])
            est_new[i, 3] = min(max(k3 + dt * (P[i, _B_RATE + 3] * abs_s - P[i, _B_RL + 3] * k3), 0.0),
                                P[i, _B_MAX + 3])
        u_f = 0.0
        if has_f:
            w = v_d[i] if f_desired else v[i]
            x = w * P[i, _F_INV_VS]
            E = np.exp(-x * x)
            sgn_w = np.sign(w)
            p1 = E * sgn_w
            p0 = sgn_w - p1
            th0, th1, th2 = est[i, 4], est[i, 5], est[i, 6]
            u_f = th0 * p0 + th1 * p1 + th2 * w
            u_d = u_d + u_f
            est_new[i, 4] = max(th0 + dt * (-P[i, _F_RATE] * (s * p0) - P[i, _F_RL] * th0), 0.0)
            est_new[i, 5] = max(th1 + dt * (-P[i, _F_RATE + 1] * (s * p1) - P[i, _F_RL + 1] * th1), 0.0)
            est_new[i, 6] = max(th2 + dt * (-P[i, _F_RATE + 2] * (s * w) - P[i, _F_RL + 2] * th2), 0.0)
        u_ft = 0.0
        if has_ft:
            sg = np.sign(s) if ft_exact else np.tanh(s * P[i, _FT_INV])
            u_ft = -P[i, _FT_GAIN] * abs_s ** P[i, _FT_EXP] * sg
            u_d = u_d + u_ft
        u_sw = 0.0
        if has_sw:
            sg = np.sign(s) if sw_exact else np.tanh(s * P[i, _SW_INV])
            u_sw = -P[i, _SW_GAIN] * sg
            u_d = u_d + u_sw
        u_u = 0.0
        F = 0.0
        outside = 0.0
        count_new[i] = count[i]
        if has_fu:
            F = span[i] * np.exp(-P[i, _FU_DECAY] * t) + P[i, _FU_FINAL]
            gap = F - abs_s
            is_out = gap <= P[i, _FU_BELOW]
            if fu_floored:
                inv_gap = 1.0 / max(gap, P[i, _FU_FLOOR])
            else:
                inv_gap = (0.0 if is_out else 1.0) / max(gap, P[i, _FU_FLOOR])
            rho = est[i, 9]
            u_u = -rho * s * inv_gap
            u_d = u_d + u_u
            if is_out:
                outside = 1.0
                count_new[i] = count[i] + 1
            if fu_floored or not is_out:
                est_new[i, 9] = max(rho + dt * (P[i, _FU_RATE] * (s * s * inv_gap) - P[i, _FU_RL] * rho), 0.0)
        u = u_d
        if has_dz:
            d_r, d_l = est[i, 7], est[i, 8]
            u = _dz.deadzone_command(u_d, d_r, d_l)
            r_dot, l_dot = _dz.deadzone_rates(s, est[i, 10], d_r, d_l, P[i, _DZ_RATE], P[i, _DZ_RATE + 1],
                                              P[i, _DZ_RL], P[i, _DZ_RL + 1])
            est_new[i, 7] = _tc.box_step(d_r, r_dot, dt, 0.0, P[i, _DZ_MAX])
            est_new[i, 8] = _tc.box_step(d_l, l_dot, dt, -P[i, _DZ_MAX + 1], 0.0)
            est_new[i, 10] = _dz.deadzone_side(u_d)
        out[3, i] = F
        out[4, i] = outside
        out[5, i] = u_fb
        out[6, i] = u_b
        out[7, i] = u_f
        out[8, i] = u_ft
        out[9, i] = u_sw
        out[10, i] = u_u
        out[11, i] = u_d
        out[12, i] = u


def _finite(q, v, q_d, v_d, a_d):
    acc = 0.0
    for i in range(q.shape[0]):
        acc += q[i] * 0.0 + v[i] * 0.0 + q_d[i] * 0.0 + v_d[i] * 0.0 + a_d[i] * 0.0
    return acc == 0.0  # x * 0 is NaN exactly when x is NaN or ±inf


def _rows(t, dt, q, v, q_d, v_d, a_d, P, flags, span, est, count, out, est_new, count_new):
    """A batch of plants, row by row (the reference and span arrays have one row per plant)."""
    ok = True
    for r in range(q.shape[0]):
        ok = ok and _finite(q[r], v[r], q_d[r], v_d[r], a_d[r])
    if not ok:
        return False
    for r in range(q.shape[0]):
        _row(t, dt, q[r], v[r], q_d[r], v_d[r], a_d[r], P, flags, span[r], est[r], count[r], out[r],
             est_new[r], count_new[r])
    return True


def _one(t, dt, q, v, q_d, v_d, a_d, P, flags, span, est, count, out, est_new, count_new):
    """One plant; False (nothing written) if an input holds NaN or inf."""
    if not _finite(q, v, q_d, v_d, a_d):
        return False
    _row(t, dt, q, v, q_d, v_d, a_d, P, flags, span, est, count, out, est_new, count_new)
    return True


if AVAILABLE:
    _row = njit(cache=True, nogil=True)(_row)
    _finite = njit(cache=True, nogil=True)(_finite)
    run_rows = njit(cache=True, nogil=True)(_rows)
    run_row = njit(cache=True, nogil=True)(_one)
else:  # pragma: no cover
    run_rows = run_row = None
