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
from ..terms import deadzone as _dz
from ..terms import friction as _fr

__all__ = ["ADRC_SIGNALS", "ESO_SIGNALS", "ADRC_FIELDS", "ESO_FIELDS", "eso_family"]

#: The signal rows (the Python controllers' diagnostics keys, in order).
ADRC_SIGNALS = ("e", "z1", "z2", "z3", "disturbance_estimate", "u")
ESO_SIGNALS = ("e", "z1", "z2", "z3", "disturbance_estimate", "friction_torque", "friction_coulomb",
               "friction_static", "friction_viscous", "stribeck_damping", "deadzone_right", "deadzone_left", "u")

#: The parameter struct's fields (name, columns): ADRC's, then those eso_compensated adds.
ADRC_FIELDS = (("b0", 1), ("l1", 1), ("l2", 1), ("l3", 1), ("kp", 1), ("kd", 1))
ESO_FIELDS = ADRC_FIELDS + (("nominal_inertia", 1), ("inv_vs", 1), ("inv_vs_design", 1), ("loop_damping", 1),
                            ("damping_limit", 1),
                            ("friction_initial", 3), ("friction_rate", 3), ("friction_rate_leak", 3),
                            ("deadzone_initial", 2), ("deadzone_rate", 2), ("deadzone_rate_leak", 2),
                            ("deadzone_lower", 2), ("deadzone_upper", 2))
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
#: The flags of eso_compensated's terms (folded into its row: a term that is off is absent).
_HAS_F, _HAS_DZ, _HAS_ST, _HAS_SO = range(4)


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


def _eso_row(dt, q, v, q_d, v_d, a_d, P, x, first, flags, out, x_new):
    """eso_compensated at every joint (:meth:`ESOCompensatedController.update`)."""
    has_f, has_dz, has_st, has_so = flags[_HAS_F], flags[_HAS_DZ], flags[_HAS_ST], flags[_HAS_SO]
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
        u = u0 + u_s + f_hat + u_dz
        x_new[i, 0] = z1
        x_new[i, 1] = z2
        x_new[i, 2] = z3
        x_new[i, 3] = u0 + u_s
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
        flags = (int(ctrl._friction), int(ctrl._deadzone), int(ctrl._stribeck), int(ctrl._stribeck_observer))
        values.update(nominal_inertia=ctrl.nominal_inertia, inv_vs=ctrl._inv_vs, inv_vs_design=ctrl._inv_vs_design, loop_damping=ctrl._loop_damping,
                      damping_limit=ctrl.friction_damping_limit, friction_initial=ctrl.friction_initial,
                      friction_rate=ctrl.friction_rate, friction_rate_leak=ctrl._f_leak,
                      deadzone_initial=np.stack([ctrl.deadzone_initial_right, ctrl.deadzone_initial_left], axis=-1),
                      deadzone_rate=ctrl.deadzone_rate, deadzone_rate_leak=ctrl._dz_leak,
                      deadzone_lower=ctrl._dz_lower, deadzone_upper=ctrl._dz_upper)
        law = (f"ADRC on the same observer plus the terms {', '.join(ctrl.terms) or 'none'} "
               "(friction feed-forward at v_d, deadzone inverse of the desired demand, Stribeck damping on z2, or the Stribeck curve at z2 less at v_d)")
    else:  # pragma: no cover - the caller dispatches on these two types
        raise TypeError(type(ctrl).__name__)
    fields = tuple((name, (n,) if w == 1 else (n, w)) for name, w in spec)
    vals = tuple(np.broadcast_to(np.asarray(values[name], dtype=float), shape) for name, shape in fields)
    return family, row, signals, width, fields, vals, flags, law
