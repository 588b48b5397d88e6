"""Fused kernel of :class:`~adaptive_rb.controllers.SlidingLawController`: one compiled call per update.

The laws live in :mod:`adaptive_rb.terms`, once each, as array-generic functions
(:func:`adaptive_rb._jit.law`): the term-by-term path calls them on arrays, this
kernel calls their compiled form on each joint's scalars, in one numba loop, so that a
control step costs one call instead of ~50 small numpy operations. What is left here
is the order of the terms and the bookkeeping: the packed layouts below, built from
the blocks the terms declare (``KERNEL_BLOCK``). ``tests/test_fused.py`` checks that
both paths give the same u, diagnostics and estimates; tests/test_law_substitution.py
that a law replaced at its home changes both.

Packed layouts (per joint, the last axis):

- parameters ``P`` (n, N_PARAMS): each term's ``kernel_block()`` at the offsets of :data:`BLOCKS`;
- estimates ``est`` (…, n, N_EST): K̂ (4), θ̂_f (3), d̂_r, d̂_l, ρ̂, p⁻ (the deadzone side of the
  previous command, :func:`~adaptive_rb.terms.deadzone.deadzone_rates`);
- signals ``out`` (…, N_SIG, n): the rows of :data:`SIGNALS` (with the flag ``signals`` off, for a caller that
  logs none, only those of :data:`ALWAYS`);
- the model's feed-forward ``ff`` (…, n) (:class:`~adaptive_rb.terms.GravityFeedforward`, computed by
  Pinocchio outside the kernel; zeros without one), added to u_d before the deadzone inverse.
"""
from __future__ import annotations

import numpy as np

from .._jit import AVAILABLE, njit, prange
from ..terms import _common as _tc
from ..terms import bounds as _bd
from ..terms import deadzone as _dz
from ..terms import feedback as _fb
from ..terms import friction as _fr
from ..terms import funnel as _fu
from ..terms import sliding as _sl

__all__ = ["AVAILABLE", "SIGNALS", "BLOCKS", "EST_K", "EST_THETA", "EST_DR", "EST_DL", "EST_RHO", "EST_SIDE",
           "N_EST", "ALWAYS", "pack_parameters", "pack_flags", "rows_of", "run_row", "run_rows", "run_rows_threaded"]

#: Rows of the signal block, in order.
SIGNALS = ("e", "e_dot", "s", "funnel_boundary", "outside_funnel", "u_feedback", "u_bound", "u_friction",
           "u_finite_time", "u_switching", "u_funnel", "u_model", "u_d", "u")
N_SIG = len(SIGNALS)
EST_K, EST_THETA, EST_DR, EST_DL, EST_RHO, EST_SIDE, N_EST = slice(0, 4), slice(4, 7), 7, 8, 9, 10, 11

#: The controller attribute of each term, its class, in the order of the parameter block.
BLOCKS = (("surface", _sl.SlidingSurface), ("feedback", _fb.Feedback), ("bounds", _bd.BoundAdaptation),
          ("friction", _fr.FrictionCompensator), ("finite_time", _fb.FiniteTimeTerm),
          ("switching", _fb.SwitchingTerm), ("funnel", _fu.FunnelCompensator), ("deadzone", _dz.DeadzoneInverse))


def _offsets() -> tuple[dict[str, int], int]:
    """Column of ``attribute.name`` for every declared block entry, and the total width."""
    off, col = {}, 0
    for attr, cls in BLOCKS:
        for name, width in cls.KERNEL_BLOCK:
            off[f"{attr}.{name}"] = col
            col += width
    return off, col


OFFSETS, N_PARAMS = _offsets()
# the kernels' column constants (numba freezes module globals at compile time)
_LAM, _GAIN = OFFSETS["surface.slope"], OFFSETS["feedback.gain"]
_B_RATE, _B_RL, _B_INV, _B_MAX, _B_LIM = (OFFSETS[f"bounds.{k}"] for k in ("rate", "rate_leak", "inv_delta", "upper",
                                                                           "limit"))
_F_RATE, _F_RL, _F_INV_VS, _F_INV_VBAR2 = (OFFSETS[f"friction.{k}"] for k in ("rate", "rate_leak", "inv_vs",
                                                                               "inv_vbar2"))
_FT_GAIN, _FT_EXP, _FT_INV = (OFFSETS[f"finite_time.{k}"] for k in ("gain", "exponent", "inv_delta"))
_SW_GAIN, _SW_INV = (OFFSETS[f"switching.{k}"] for k in ("gain", "inv_delta"))
_FU_FINAL, _FU_DECAY, _FU_RATE, _FU_RL, _FU_FLOOR, _FU_BELOW, _FU_LIM = (
    OFFSETS[f"funnel.{k}"] for k in ("final", "decay", "rate", "rate_leak", "floor", "below", "limit"))
_DZ_RATE, _DZ_RL, _DZ_MAX = (OFFSETS[f"deadzone.{k}"] for k in ("rate", "rate_leak", "limit"))

# flags (the last: whether the caller keeps the signal rows; see pack_flags)
(_HAS_B, _B_LOCAL, _B_EXACT, _HAS_F, _F_DESIRED, _HAS_FT, _FT_EXACT, _HAS_SW, _SW_EXACT, _HAS_FU, _FU_FLOORED,
 _HAS_DZ, _SIGNALS) = range(13)
#: The signal rows every update writes, kept or not: e, ė and s (read back by the joint loop) and u (the command).
ALWAYS = (0, 1, 2, N_SIG - 1)


def pack_parameters(ctrl) -> np.ndarray:
    """The per-joint parameter block ``P`` (n, N_PARAMS) of a controller's terms (zeros for terms that are off)."""
    P = np.zeros((ctrl.n_joints, N_PARAMS))
    for attr, cls in BLOCKS:
        term = getattr(ctrl, attr, None)
        if term is not None:
            block = term.kernel_block()
            col = OFFSETS[f"{attr}.{cls.KERNEL_BLOCK[0][0]}"]
            P[:, col:col + block.shape[1]] = block
    return P


def pack_flags(ctrl, signals: bool = True) -> np.ndarray:
    """Which terms are on and their options, as an int64 vector.

    ``signals=False``: the kernel writes only the signal rows of :data:`ALWAYS` (e, ė, s, u) and leaves
    the others (F, outside, each term's torque, u_d) unwritten, for a caller that does not log them (the
    batch); the law, the command and the estimates are the same numbers.
    """
    b, f, ft, sw, fu = ctrl.bounds, ctrl.friction, ctrl.finite_time, ctrl.switching, ctrl.funnel
    return np.array([b is not None, b is not None and b._local, b is not None and b._exact,
                     f is not None, f is not None and f._desired,
                     ft is not None, ft is not None and ft._exact,
                     sw is not None, sw is not None and sw._exact,
                     fu is not None, fu is not None and fu.gap_floor is not None,
                     ctrl.deadzone is not None, bool(signals)], dtype=np.int64)


def friction_row(i, s, w, dt, P, est, est_new, col):
    """θ̂_f's torque and next estimate at joint ``i`` (estimates at ``est[i, col:col + 3]``)."""
    p0, p1, p2 = _fr.friction_regressor(w, P[i, _F_INV_VS])
    th0, th1, th2 = est[i, col], est[i, col + 1], est[i, col + 2]
    est_new[i, col] = _tc.box_step(th0, _tc.leaky_rate(-(s * p0), th0, P[i, _F_RATE], P[i, _F_RL]), dt, 0.0, np.inf)
    est_new[i, col + 1] = _tc.box_step(th1, _tc.leaky_rate(-(s * p1), th1, P[i, _F_RATE + 1], P[i, _F_RL + 1]), dt,
                                       0.0, np.inf)
    est_new[i, col + 2] = _tc.box_step(th2, _tc.leaky_rate(-(s * p2), th2, P[i, _F_RATE + 2], P[i, _F_RL + 2])
                                       * _fr.viscous_normalization(p2, P[i, _F_INV_VBAR2]), dt, 0.0, np.inf)
    return _fr.friction_torque(th0, th1, th2, p0, p1, p2)


def funnel_row(i, t, s, abs_s, span, floored, dt, P, rho):
    """(F, outside 1.0/0.0, u_u, next ρ̂) at joint ``i`` with ρ̂ = ``rho``."""
    F = _fu.funnel_boundary(t, span, P[i, _FU_DECAY], P[i, _FU_FINAL])
    inv_gap, outside = _fu.funnel_gap(F, abs_s, P[i, _FU_BELOW], P[i, _FU_FLOOR], floored)
    rho_next = rho
    if floored or outside == 0.0:  # Remark 4: the paper's variant freezes ρ̂ outside
        rho_next = _tc.box_step(rho, _tc.leaky_rate(s * s * inv_gap, rho, P[i, _FU_RATE], P[i, _FU_RL]), dt, 0.0,
                                np.inf)
    return F, outside, _fu.funnel_torque(rho, s, inv_gap, P[i, _FU_LIM]), rho_next


def deadzone_row(i, s, u_d, dt, P, est, est_new, col, side):
    """u = D̂⁻¹(u_d) and the next d̂_r, d̂_l (at ``est[i, col]``, ``est[i, col + 1]``) and p⁻ (at ``est[i, side]``)."""
    d_r, d_l = est[i, col], est[i, col + 1]
    r_dot, l_dot = _dz.deadzone_rates(s, est[i, side], d_r, d_l, P[i, _DZ_RATE], P[i, _DZ_RATE + 1], P[i, _DZ_RL],
                                      P[i, _DZ_RL + 1])
    est_new[i, col] = _tc.box_step(d_r, r_dot, dt, 0.0, P[i, _DZ_MAX])
    est_new[i, col + 1] = _tc.box_step(d_l, l_dot, dt, -P[i, _DZ_MAX + 1], 0.0)
    est_new[i, side] = _dz.deadzone_side(u_d)
    return _dz.deadzone_command(u_d, d_r, d_l)


def _row(t, dt, q, v, q_d, v_d, a_d, ff, P, flags, span, est, count, out, est_new, count_new):
    """One plant: write the signals into ``out`` (N_SIG, n), the next estimates into ``est_new``."""
    n = q.shape[0]
    has_b, b_local, b_exact = flags[_HAS_B], flags[_B_LOCAL], flags[_B_EXACT]
    has_f, f_desired = flags[_HAS_F], flags[_F_DESIRED]
    has_ft, ft_exact, has_sw, sw_exact = flags[_HAS_FT], flags[_FT_EXACT], flags[_HAS_SW], flags[_SW_EXACT]
    has_fu, fu_floored, has_dz = flags[_HAS_FU], flags[_FU_FLOORED], flags[_HAS_DZ]
    signals = flags[_SIGNALS]
    # sliding surface, and the global regressor's norms ‖q̈_r‖, ‖q̇_r‖
    sum_a = 0.0
    sum_v = 0.0
    for i in range(n):
        e, e_dot, s, v_r, a_r = _sl.sliding_errors(q[i], v[i], q_d[i], v_d[i], a_d[i], P[i, _LAM])
        out[0, i] = e
        out[1, i] = e_dot
        out[2, i] = s
        sum_a += a_r * a_r
        sum_v += v_r * v_r
    phi_a = np.sqrt(sum_a)
    phi_v = np.sqrt(sum_v)
    for i in range(n):
        s = out[2, i]
        abs_s = abs(s)
        est_new[i, :] = est[i, :]
        u_fb = _fb.feedback_torque(s, P[i, _GAIN])
        u_d = u_fb
        u_b = 0.0
        if has_b:
            if b_local:
                lam = P[i, _LAM]
                phi_a = abs(a_d[i] - lam * out[1, i])
                phi_v = abs(v_d[i] - lam * out[0, i])
            k0, k1, k2, k3 = est[i, 0], est[i, 1], est[i, 2], est[i, 3]
            u_b = _bd.bound_torque(k0, k1, k2, k3, phi_a, phi_v, _tc.smooth_sign(s, b_exact, P[i, _B_INV]),
                                   P[i, _B_LIM])
            u_d = u_d + u_b
            for j, drive in ((0, abs_s * phi_a), (1, abs_s * phi_v), (2, abs_s), (3, abs_s)):
                k = est[i, j]
                est_new[i, j] = _tc.box_step(k, _tc.leaky_rate(drive, k, P[i, _B_RATE + j], P[i, _B_RL + j]), dt,
                                             0.0, P[i, _B_MAX + j])
        u_f = 0.0
        if has_f:
            u_f = friction_row(i, s, v_d[i] if f_desired else v[i], dt, P, est, est_new, 4)  # θ̂_f at 4:7
            u_d = u_d + u_f
        u_ft = 0.0
        if has_ft:
            u_ft = _fb.finite_time_torque(abs_s, _tc.smooth_sign(s, ft_exact, P[i, _FT_INV]), P[i, _FT_GAIN],
                                          P[i, _FT_EXP])
            u_d = u_d + u_ft
        u_sw = 0.0
        if has_sw:
            u_sw = _fb.switching_torque(_tc.smooth_sign(s, sw_exact, P[i, _SW_INV]), P[i, _SW_GAIN])
            u_d = u_d + u_sw
        u_u = 0.0
        F = 0.0
        outside = 0.0
        count_new[i] = count[i]
        if has_fu:
            F, outside, u_u, rho_next = funnel_row(i, t, s, abs_s, span[i], fu_floored, dt, P, est[i, EST_RHO])
            est_new[i, EST_RHO] = rho_next
            u_d = u_d + u_u
            if outside > 0.0:
                count_new[i] = count[i] + 1
        u_d = u_d + ff[i]
        u = u_d
        if has_dz:
            u = deadzone_row(i, s, u_d, dt, P, est, est_new, EST_DR, EST_SIDE)
        if signals:
            out[3, i] = F
            out[4, i] = outside
            out[5, i] = u_fb
            out[6, i] = u_b
            out[7, i] = u_f
            out[8, i] = u_ft
            out[9, i] = u_sw
            out[10, i] = u_u
            out[11, i] = ff[i]
            out[12, i] = u_d
        out[13, i] = u


def _finite(q, v, q_d, v_d, a_d):
    acc = 0.0
    for i in range(q.shape[0]):
        acc += q[i] * 0.0 + v[i] * 0.0 + q_d[i] * 0.0 + v_d[i] * 0.0 + a_d[i] * 0.0
    return acc == 0.0  # x * 0 is NaN exactly when x is NaN or ±inf


def _rows_finite(q, v, q_d, v_d, a_d):
    """True when no entry of the five (B, n) arrays is NaN or ±inf."""
    ok = True
    for r in range(q.shape[0]):
        ok = ok and _finite(q[r], v[r], q_d[r], v_d[r], a_d[r])
    return ok


def _rows(t, dt, q, v, q_d, v_d, a_d, ff, P, flags, span, est, count, out, est_new, count_new):
    """A batch of plants, row by row (the reference and span arrays have one row per plant)."""
    if not _rows_finite(q, v, q_d, v_d, a_d):
        return False
    for r in range(q.shape[0]):
        _row(t, dt, q[r], v[r], q_d[r], v_d[r], a_d[r], ff[r], P, flags, span[r], est[r], count[r], out[r],
             est_new[r], count_new[r])
    return True


def _rows_threaded(t, dt, q, v, q_d, v_d, a_d, ff, P, flags, span, est, count, out, est_new, count_new):
    """:func:`_rows` with the rows shared among numba's threads (``prange``): each row is its own plant,
    written only by its own :func:`_row`, so the numbers are those of :func:`_rows`, bit for bit."""
    if not _rows_finite(q, v, q_d, v_d, a_d):
        return False
    for r in prange(q.shape[0]):
        _row(t, dt, q[r], v[r], q_d[r], v_d[r], a_d[r], ff[r], P, flags, span[r], est[r], count[r], out[r],
             est_new[r], count_new[r])
    return True


def _one(t, dt, q, v, q_d, v_d, a_d, ff, P, flags, span, est, count, out, est_new, count_new):
    """One plant; False (nothing written) if an input holds NaN or inf."""
    if not _finite(q, v, q_d, v_d, a_d):
        return False
    _row(t, dt, q, v, q_d, v_d, a_d, ff, P, flags, span, est, count, out, est_new, count_new)
    return True


if AVAILABLE:
    friction_row = njit(friction_row)
    funnel_row = njit(funnel_row)
    deadzone_row = njit(deadzone_row)
    _row = njit(_row)
    _finite = njit(_finite)
    _rows_finite = njit(_rows_finite)
    run_rows = njit(_rows)
    run_rows_threaded = njit(_rows_threaded, parallel=True)
    run_row = njit(_one)
else:  # pragma: no cover
    run_rows = run_rows_threaded = run_row = None
#: True when no entry of the five (n,) arrays is NaN or ±inf (one compiled call).
all_finite = _finite


def rows_of(a, shape: tuple[int, int]) -> np.ndarray:
    """``a`` as a batch kernel's (B, n) float argument: ``a`` itself when it already is a writable C-ordered
    float64 array of that shape, else a C-ordered copy broadcast to ``shape`` (a reference shared by the rows).

    One array type for every caller: numba compiles a kernel once per combination of its arguments' types, and
    a read-only or F-ordered array is another type than a writable C-ordered one (each combination a
    compilation of the whole law, ~1.5 CPU-s).
    """
    if type(a) is np.ndarray and a.shape == shape and a.dtype == np.float64:
        flags = a.flags
        if flags.c_contiguous and flags.writeable:
            return a
    return np.array(np.broadcast_to(a, shape), dtype=float, order="C")
