"""The export rows of the controllers on ADRC's extended state observer: ``adrc`` and ``eso_compensated``.

Each row runs one control step at every joint by calling the laws the Python controllers call
(:func:`~adaptive_rb.controllers.adrc.eso_update`, the observer's step; ``adrc_command``; the paper's
friction and deadzone laws of :mod:`adaptive_rb.terms`; :func:`~adaptive_rb.controllers.eso_compensated.stribeck_damping`),
in the order of :meth:`ADRCController.update` and :meth:`ESOCompensatedController.update`; :mod:`._translate`
writes them as C. The per-joint state is ``x[i]`` = [ẑ_1, ẑ_2, ẑ_3, u_told] (ADRC), followed by
[F̂_c, F̂_s, F̂_v, d̂_r, d̂_l] (eso_compensated): the estimate of the previous step and the command the
observer was told of (``first`` = 1.0 at the first step after a reset: ẑ = [q, 0, 0], θ̂_f and d̂ initial).
"""
from __future__ import annotations

import numpy as np

from ..controllers import adrc as _adrc
from ..controllers import eso_compensated as _eso
from ..controllers.adrc import ADRCController
from ..controllers.eso_compensated import ESOCompensatedController
from ..terms import _common as _tc
from ..terms import bounds as _bd
from ..terms import deadzone as _dz
from ..terms import friction as _fr
from ..terms import funnel as _fu
from ..terms import sliding as _sl

__all__ = ["ADRC_SIGNALS", "ESO_SIGNALS", "FUNNEL_SIGNALS", "ADRC_FIELDS", "ESO_FIELDS", "eso_family"]

#: The signal rows (the Python controllers' diagnostics keys, in order).
ADRC_SIGNALS = ("e", "z1", "z2", "z3", "disturbance_estimate", "u")
ESO_SIGNALS = ("e", "z1", "z2", "z3", "disturbance_estimate", "friction_torque", "friction_coulomb",
               "friction_static", "friction_viscous", "stribeck_damping", "deadzone_right", "deadzone_left", "u")
#: The signal rows the ``funnel`` term adds after :data:`ESO_SIGNALS` (when the composition holds it).
FUNNEL_SIGNALS = ("s", "funnel_boundary", "outside_funnel", "outside_count", "funnel_gain", "u_bound", "u_funnel")

#: The parameter struct's fields (name, columns): ADRC's, then those eso_compensated adds.
ADRC_FIELDS = (("b0", 1), ("l1", 1), ("l2", 1), ("l3", 1), ("kp", 1), ("kd", 1))
ESO_FIELDS = ADRC_FIELDS + (("nominal_inertia", 1), ("inv_vs", 1), ("inv_vs_design", 1), ("loop_damping", 1),
                            ("damping_limit", 1),
                            ("friction_initial", 3), ("friction_rate", 3), ("friction_rate_leak", 3),
                            ("deadzone_initial", 2), ("deadzone_rate", 2), ("deadzone_rate_leak", 2),
                            ("deadzone_lower", 2), ("deadzone_upper", 2),
                            ("slope", 1), ("bound_initial", 4), ("bound_rate", 4), ("bound_rate_leak", 4),
                            ("bound_inv_delta", 1), ("bound_upper", 4), ("bound_limit", 1), ("funnel_initial", 1),
                            ("funnel_final", 1), ("funnel_decay", 1), ("funnel_rate", 1), ("funnel_rate_leak", 1),
                            ("funnel_floor", 1), ("funnel_below", 1), ("funnel_limit", 1), ("funnel_gain_initial", 1))
_COL, _c = {}, 0
for _name, _w in ESO_FIELDS:
    _COL[_name], _c = _c, _c + _w
# the rows' column constants (folded by the translator)
_B0, _L1, _L2, _L3, _KP, _KD = (_COL[k] for k in ("b0", "l1", "l2", "l3", "kp", "kd"))
_JN, _INV_VS, _INV_VSD, _LOOP, _DLIM = (_COL[k] for k in ("nominal_inertia", "inv_vs", "inv_vs_design", "loop_damping",
                                                          "damping_limit"))
_F_INIT, _F_RATE, _F_RL = (_COL[k] for k in ("friction_initial", "friction_rate", "friction_rate_leak"))
_D_INIT, _D_RATE, _D_RL, _D_LO, _D_UP = (_COL[k] for k in ("deadzone_initial", "deadzone_rate", "deadzone_rate_leak",
                                                           "deadzone_lower", "deadzone_upper"))
_LAM, _K_INIT, _K_RATE, _K_RL, _K_INV, _K_MAX, _K_LIM = (_COL[k] for k in (
    "slope", "bound_initial", "bound_rate", "bound_rate_leak", "bound_inv_delta", "bound_upper", "bound_limit"))
_FU_EPS0, _FU_FINAL, _FU_DECAY, _FU_RATE, _FU_RL, _FU_FLOOR, _FU_BELOW, _FU_LIM, _FU_RHO0 = (_COL[k] for k in (
    "funnel_initial", "funnel_final", "funnel_decay", "funnel_rate", "funnel_rate_leak", "funnel_floor", "funnel_below",
    "funnel_limit", "funnel_gain_initial"))
#: The flags of eso_compensated's terms (folded into its row: a term that is off is absent); the funnel term's
#: variants: the floored gap, ε_0 chosen from s(0), and the bound term's sign (tanh: 0).
_HAS_F, _HAS_DZ, _HAS_ST, _HAS_SO, _HAS_FU, _FU_FLOORED, _FU_AUTO, _K_EXACT = range(8)
#: The funnel term's state columns after the 9 of eso_compensated: K̂ (4), ρ̂, ε_0 − ε_∞, the outside count.
_X_K, _X_RHO, _X_SPAN, _X_COUNT = 9, 13, 14, 15


def _adrc_row(dt, q, v, q_d, v_d, a_d, P, x, first, out, x_new):
    """ADRC at every joint (:meth:`ADRCController.update`)."""
    for i in range(q.shape[0]):
        b0 = P[i, _B0]
        z1, z2, z3 = _adrc.eso_update(q[i], x[i, 0], x[i, 1], x[i, 2], x[i, 3], first, b0, dt, P[i, _L1],
                                      P[i, _L2], P[i, _L3])
        u = _adrc.adrc_command(q_d[i], v_d[i], a_d[i], z1, z2, z3, P[i, _KP], P[i, _KD], b0)
        out[0, i] = q[i] - q_d[i]
        out[1, i] = z1
        out[2, i] = z2
        out[3, i] = z3
        out[4, i] = -z3 / b0
        out[5, i] = u
        x_new[i, 0] = z1
        x_new[i, 1] = z2
        x_new[i, 2] = z3
        x_new[i, 3] = u


def _eso_row(t, dt, q, v, q_d, v_d, a_d, P, x, first, flags, out, x_new):
    """eso_compensated at every joint (:meth:`ESOCompensatedController.update`)."""
    has_f, has_dz, has_st, has_so = flags[_HAS_F], flags[_HAS_DZ], flags[_HAS_ST], flags[_HAS_SO]
    has_fu, fu_floored, fu_auto, k_exact = flags[_HAS_FU], flags[_FU_FLOORED], flags[_FU_AUTO], flags[_K_EXACT]
    for i in range(q.shape[0]):
        b0 = P[i, _B0]
        z1, z2, z3 = _adrc.eso_update(q[i], x[i, 0], x[i, 1], x[i, 2], x[i, 3], first, b0, dt, P[i, _L1],
                                      P[i, _L2], P[i, _L3])
        th0 = x[i, 4]
        th1 = x[i, 5]
        th2 = x[i, 6]
        d_r = x[i, 7]
        d_l = x[i, 8]
        if first:  # the initial estimates (the controller's reset)
            th0 = P[i, _F_INIT]
            th1 = P[i, _F_INIT + 1]
            th2 = P[i, _F_INIT + 2]
            d_r = P[i, _D_INIT]
            d_l = P[i, _D_INIT + 1]
        u0 = _adrc.adrc_command(q_d[i], v_d[i], a_d[i], z1, z2, z3, P[i, _KP], P[i, _KD], b0)
        r = -z3 / b0
        f_hat = 0.0
        k_s = 0.0
        u_s = 0.0
        u_dz = 0.0
        if has_f:
            p0, p1, p2 = _fr.friction_regressor(v_d[i], P[i, _INV_VS])
            f_hat = _fr.friction_torque(th0, th1, th2, p0, p1, p2)
        if has_st:
            k_s = _eso.stribeck_damping(th0, th1, th2, P[i, _INV_VSD], P[i, _LOOP], P[i, _DLIM])
            u_s = -k_s * (z2 - v_d[i])
        if has_so:
            u_s = _eso.stribeck_observer_torque(th1 - th0, z2, v_d[i], P[i, _INV_VSD])
        if has_dz:
            u_ff = P[i, _JN] * (a_d[i] - z3) + f_hat
            u_dz = _dz.deadzone_command(u_ff, d_r, d_l) - u_ff
            side = _dz.deadzone_side(u_ff)
        u_r = 0.0
        s = 0.0
        abs_s = 0.0
        phi_a = 0.0
        phi_v = 0.0
        rho = 0.0
        span = 0.0
        count = 0.0
        F = 0.0
        inv_gap = 0.0
        outside = 0.0
        u_b = 0.0
        u_u = 0.0
        if has_fu:  # the paper's robust part on s of the observer's states (controllers/_eso_funnel.py)
            e, e_dot, s, v_r, a_r = _sl.sliding_errors(z1, z2, q_d[i], v_d[i], a_d[i], P[i, _LAM])
            abs_s = abs(s)
            k0 = x[i, _X_K]
            k1 = x[i, _X_K + 1]
            k2 = x[i, _X_K + 2]
            k3 = x[i, _X_K + 3]
            rho = x[i, _X_RHO]
            span = x[i, _X_SPAN]
            count = x[i, _X_COUNT]
            if first:
                k0 = P[i, _K_INIT]
                k1 = P[i, _K_INIT + 1]
                k2 = P[i, _K_INIT + 2]
                k3 = P[i, _K_INIT + 3]
                rho = P[i, _FU_RHO0]
                count = 0.0
                span = P[i, _FU_EPS0] - P[i, _FU_FINAL]
                if fu_auto:
                    span = _fu.funnel_initial(abs_s, P[i, _FU_FINAL]) - P[i, _FU_FINAL]
            phi_a = abs(a_r)
            phi_v = abs(v_r)
            u_b = _bd.bound_torque(k0, k1, k2, k3, phi_a, phi_v, _tc.smooth_sign(s, k_exact, P[i, _K_INV]),
                                   P[i, _K_LIM])
            F = _fu.funnel_boundary(t, span, P[i, _FU_DECAY], P[i, _FU_FINAL])
            inv_gap, outside = _fu.funnel_gap(F, abs_s, P[i, _FU_BELOW], P[i, _FU_FLOOR], fu_floored)
            u_u = _fu.funnel_torque(rho, s, inv_gap, P[i, _FU_LIM])
            u_r = u_b + u_u
        u = u0 + u_s + u_r + f_hat + u_dz
        x_new[i, 0] = z1
        x_new[i, 1] = z2
        x_new[i, 2] = z3
        x_new[i, 3] = u0 + u_s + u_r
        x_new[i, 4] = th0
        x_new[i, 5] = th1
        x_new[i, 6] = th2
        x_new[i, 7] = d_r
        x_new[i, 8] = d_l
        if has_f:
            x_new[i, 4] = _tc.box_step(th0, _tc.leaky_rate(p0 * r, th0, P[i, _F_RATE], P[i, _F_RL]), dt, 0.0,
                                       np.inf)
            x_new[i, 5] = _tc.box_step(th1, _tc.leaky_rate(p1 * r, th1, P[i, _F_RATE + 1], P[i, _F_RL + 1]), dt,
                                       0.0, np.inf)
            x_new[i, 6] = _tc.box_step(th2, _tc.leaky_rate(p2 * r, th2, P[i, _F_RATE + 2], P[i, _F_RL + 2]), dt,
                                       0.0, np.inf)
        if has_dz:
            x_new[i, 7] = _tc.box_step(d_r, _tc.leaky_rate(side * r, d_r, P[i, _D_RATE], P[i, _D_RL]), dt,
                                       P[i, _D_LO], P[i, _D_UP])
            x_new[i, 8] = _tc.box_step(d_l, _tc.leaky_rate((1.0 - side) * r, d_l, P[i, _D_RATE + 1], P[i, _D_RL + 1]),
                                       dt, P[i, _D_LO + 1], P[i, _D_UP + 1])
        out[0, i] = q[i] - q_d[i]
        out[1, i] = z1
        out[2, i] = z2
        out[3, i] = z3
        out[4, i] = r
        out[5, i] = f_hat
        out[6, i] = th0
        out[7, i] = th1
        out[8, i] = th2
        out[9, i] = k_s
        out[10, i] = d_r
        out[11, i] = d_l
        out[12, i] = u
        if has_fu:
            for j, drive in ((0, abs_s * phi_a), (1, abs_s * phi_v), (2, abs_s), (3, abs_s)):
                k = x[i, _X_K + j]
                if first:
                    k = P[i, _K_INIT + j]
                x_new[i, _X_K + j] = _tc.box_step(k, _tc.leaky_rate(drive, k, P[i, _K_RATE + j], P[i, _K_RL + j]), dt,
                                                  0.0, P[i, _K_MAX + j])
            x_new[i, _X_RHO] = rho
            if fu_floored or outside == 0.0:  # Remark 4: the paper's variant freezes ρ̂ outside
                x_new[i, _X_RHO] = _tc.box_step(rho, _tc.leaky_rate(s * s * inv_gap, rho, P[i, _FU_RATE],
                                                                    P[i, _FU_RL]), dt, 0.0, np.inf)
            x_new[i, _X_SPAN] = span
            x_new[i, _X_COUNT] = count + outside
            out[13, i] = s
            out[14, i] = F
            out[15, i] = outside
            out[16, i] = count + outside
            out[17, i] = rho
            out[18, i] = u_b
            out[19, i] = u_u


def eso_family(ctrl):
    """(family ``"adrc"`` or ``"eso"``, row, signals, state columns, fields with shapes, values, flags, law text) of ``ctrl``, an
    :class:`ADRCController` or :class:`ESOCompensatedController`, for :func:`adaptive_rb.export.c99.export_c`."""
    n = ctrl.n_joints
    L = ctrl._L
    values = {"b0": ctrl._b0, "l1": L[:, 0], "l2": L[:, 1], "l3": L[:, 2], "kp": ctrl._kp, "kd": ctrl._kd}
    if type(ctrl) is ADRCController:
        family, spec, row, signals, width, flags = "adrc", ADRC_FIELDS, _adrc_row, ADRC_SIGNALS, 4, None
        law = ("z = eso_update(q, z, u_told) (predict with the last u, correct with q; z = [q, 0, 0] first), "
               "u = (kp (q_d - z1) + kd (v_d - z2) + a_d - z3) / b0")
    elif type(ctrl) is ESOCompensatedController:
        family, spec, row, signals, width = "eso", ESO_FIELDS, _eso_row, ESO_SIGNALS, 9
        part = ctrl.robust
        flags = (int(ctrl._friction), int(ctrl._deadzone), int(ctrl._stribeck), int(ctrl._stribeck_observer),
                 int(part is not None), int(part is not None and part.funnel.gap_floor is not None),
                 int(part is not None and not part.funnel.boundary.resolved), 0)
        if part is not None:
            signals, width = ESO_SIGNALS + FUNNEL_SIGNALS, 16
            b, fu = part.bounds, part.funnel
            values.update(slope=part.slope, bound_initial=b.initial_estimate, bound_rate=b.adaptation_rate,
                          bound_rate_leak=b._rate_leak, bound_inv_delta=b._inv_delta, bound_upper=b.upper_bound,
                          bound_limit=b.torque_limit,
                          funnel_initial=fu.boundary.initial if fu.boundary.resolved else fu.boundary.final,
                          funnel_final=fu.boundary.final, funnel_decay=fu.boundary.decay_rate,
                          funnel_rate=fu.adaptation_rate, funnel_rate_leak=fu._rate_leak, funnel_floor=fu._floor,
                          funnel_below=fu._outside_below, funnel_limit=fu.gain_limit,
                          funnel_gain_initial=fu.initial_gain)
        values.update(nominal_inertia=ctrl.nominal_inertia, inv_vs=ctrl._inv_vs, inv_vs_design=ctrl._inv_vs_design, loop_damping=ctrl._loop_damping,
                      damping_limit=ctrl.friction_damping_limit, friction_initial=ctrl.friction_initial,
                      friction_rate=ctrl.friction_rate, friction_rate_leak=ctrl._f_leak,
                      deadzone_initial=np.stack([ctrl.deadzone_initial_right, ctrl.deadzone_initial_left], axis=-1),
                      deadzone_rate=ctrl.deadzone_rate, deadzone_rate_leak=ctrl._dz_leak,
                      deadzone_lower=ctrl._dz_lower, deadzone_upper=ctrl._dz_upper)
        law = (f"ADRC on the same observer plus the terms {', '.join(ctrl.terms) or 'none'} "
               "(friction feed-forward at v_d, deadzone inverse of the desired demand, Stribeck damping on z2, or the "
               "Stribeck curve at z2 less at v_d; funnel: -min(K.phi, L) tanh(s/delta) - min(rho/(F - |s|), k) s on "
               "s = (z2 - v_d) + (w_c/2)(z1 - q_d))")
        u = getattr(ctrl, "funnel_friction_uncertainty", None)
        if part is not None and u is not None:  # the design value behind the funnel's default eps_inf
            law += (f"; funnel_final (eps_inf) holds the reversal jump of friction_initial's F_c, F_s within "
                    f"(1 +- u), u = {np.asarray(u, dtype=float).tolist()} (funnel_friction_uncertainty)")
    else:  # pragma: no cover - the caller dispatches on these two types
        raise TypeError(type(ctrl).__name__)
    fields = tuple((name, (n,) if w == 1 else (n, w)) for name, w in spec)
    vals = tuple(np.broadcast_to(np.asarray(values.get(name, 0.0), dtype=float), shape) for name, shape in fields)
    return family, row, signals, width, fields, vals, flags, law
