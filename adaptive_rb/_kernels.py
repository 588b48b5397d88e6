"""Compiled pieces of the plant step, shared by :class:`~adaptive_rb.plant.Plant`, the batched
plant and the compiled loop of :func:`~adaptive_rb.simulate.simulate`.

Pinocchio does the dynamics (``aba``, ``crba`` or ``computeMinverse``, ``nonLinearEffects``); what runs around
it at every step (sensor, actuator, Tustin friction, the integrator's stage
arithmetic, stick detection, the divergence test and the logging) is restated
here joint by joint, in the same order of operations as the numpy expressions of
:mod:`adaptive_rb.plant` and :mod:`adaptive_rb.integrators`, so that both loops give
the same numbers bit for bit (``tests/test_compiled_loop.py``).

Layouts (each row has shape ``(n,)``):

- workspace ``W`` (N_WORK, n): the rows named ``W_*`` below (stuck is 0/1);
- parameters ``P`` (N_PARAM, n): the rows named ``P_*`` (see :func:`pack_plant`);
- log ``L`` (N_LOG, N, n): one (N, n) block per name of :data:`LOG_FIELDS`.
"""
from __future__ import annotations

import math

import numpy as np

try:  # numba is a dependency; Plant falls back to numpy (and simulate to its Python loop) without it
    import numba
except ImportError:  # pragma: no cover
    numba = None

AVAILABLE = numba is not None

__all__ = ["AVAILABLE", "LOG_FIELDS", "DENSE_MAX_JOINTS", "tustin_sliding", "constrained_solve", "pack_plant",
           "sense", "actuate", "begin_step", "resolve_sticking", "constrained_stage", "euler_end", "rk4_stage",
           "rk4_end", "end_step"]

#: The per-step logs of a SimResult, in the order of the log block ``L``.
LOG_FIELDS = ("q", "v", "q_meas", "v_meas", "q_d", "v_d", "a_d", "u", "tau", "friction", "disturbance")
(L_Q, L_V, L_QM, L_VM, L_QD, L_VD, L_AD, L_U, L_TAU, L_FRICTION, L_DIST) = range(len(LOG_FIELDS))

# workspace rows
(W_Q, W_V, W_STUCK, W_DIR, W_QPREV, W_VFILT, W_TAU, W_D, W_NET, W_F, W_ACC, W_QS, W_VS, W_V2, W_V3, W_V4,
 W_A1, W_A2, W_A3, W_A) = range(20)
N_WORK = 20

# parameter rows
(P_RES, P_PNOISE, P_VNOISE, P_SAT, P_DZR, P_DZL, P_MR, P_ML, P_FC, P_FS, P_FSPAN, P_FV, P_VS, P_LO, P_HI,
 P_VMAX) = range(16)
N_PARAM = 16

# flags
F_IDEAL, F_POS_NOISE, F_VEL_NOISE, F_DIFFERENCED, F_SAT, F_DZ, F_TUSTIN = range(7)
N_FLAGS = 7


def _tustin(v, direction, coulomb, span, viscous, stribeck):
    """σ [F_c + (F_s − F_c) e^{−(v/v_s)²}] + F_v v, with σ the held sliding direction."""
    x = v / stribeck
    return direction * (coulomb + span * math.exp(-x * x)) + viscous * v


if AVAILABLE:
    #: Sliding Tustin friction as a ufunc (broadcasts like numpy); ``span`` = F_s − F_c.
    tustin_sliding = numba.vectorize(["float64(float64, float64, float64, float64, float64, float64)"],
                                     cache=True)(_tustin)
    _tustin = numba.njit(cache=True, inline="always")(_tustin)
else:  # pragma: no cover
    def tustin_sliding(v, direction, coulomb, span, viscous, stribeck):
        x = v / stribeck
        return direction * (coulomb + span * np.exp(-x * x)) + viscous * v


#: Up to this many joints, held-joint steps solve M_FF by Cholesky (from ``crba``); above, they use
#: the Schur complement of M⁻¹ (``computeMinverse``): O(n²) instead of O(n_free³) a stuck step.
DENSE_MAX_JOINTS = 12


def _sym(M, i, j):
    """M[i, j] read from the upper triangle (what ``crba`` and ``computeMinverse`` fill)."""
    return M[i, j] if i <= j else M[j, i]


def _cholesky_solve(A, idx, b, out):
    """out[idx] = A[idx, idx]⁻¹ b (b indexed like idx) by Cholesky, A read from its upper triangle.

    Returns False (out is NaN) if A[idx, idx] is not positive definite."""
    m = idx.shape[0]
    C = np.zeros((m, m))  # lower factor
    ok = True
    for i in range(m):
        for j in range(i + 1):
            acc = _sym(A, idx[j], idx[i])
            for k in range(j):
                acc -= C[i, k] * C[j, k]
            if i == j:
                if not acc > 0.0:
                    ok = False
                    acc = np.nan
                C[i, i] = math.sqrt(acc)
            else:
                C[i, j] = acc / C[j, j]
    y = np.empty(m)
    for i in range(m):
        acc = b[i]
        for k in range(i):
            acc -= C[i, k] * y[k]
        y[i] = acc / C[i, i]
    for i in range(m - 1, -1, -1):
        acc = y[i]
        for k in range(i + 1, m):
            acc -= C[k, i] * out[idx[k]]
        out[idx[i]] = acc / C[i, i]
    return ok


def constrained_solve(M, rhs, free_idx, stuck_idx, a, hold, inverse):
    """The accelerations ``a`` and holding forces ``hold`` with the joints ``stuck_idx`` held.

    q̈_S = 0, q̈_F = M_FF⁻¹ rhs_F, f_S = rhs_S − M_SF q̈_F, with ``M`` the mass matrix
    (``inverse`` False: Cholesky of M_FF; one free joint is one division), or ``M`` = M⁻¹
    (``inverse`` True: x = M⁻¹ rhs, f_S = (M⁻¹)_SS⁻¹ x_S, q̈_F = x_F − (M⁻¹)_FS f_S, the same
    solution through the Schur complement). Either is read from its upper triangle;
    ``hold`` has one entry per stuck joint. Returns False if the block to factor is not
    positive definite.
    """
    nf, ns = free_idx.shape[0], stuck_idx.shape[0]
    for j in range(a.shape[0]):
        a[j] = 0.0
    if nf == 0:
        for i in range(ns):
            hold[i] = rhs[stuck_idx[i]]
        return True
    if inverse:
        n = a.shape[0]
        x = np.empty(n)
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += _sym(M, i, j) * rhs[j]
            x[i] = acc
        xs = np.empty(ns)
        for i in range(ns):
            xs[i] = x[stuck_idx[i]]
        f = np.zeros(n)
        ok = _cholesky_solve(M, stuck_idx, xs, f)
        for i in range(ns):
            hold[i] = f[stuck_idx[i]]
        for m in range(nf):
            r = free_idx[m]
            acc = 0.0
            for i in range(ns):
                acc += _sym(M, r, stuck_idx[i]) * hold[i]
            a[r] = x[r] - acc
        return ok
    ok = True
    if nf == 1:
        f0 = free_idx[0]
        a[f0] = rhs[f0] / M[f0, f0]
    else:
        b = np.empty(nf)
        for i in range(nf):
            b[i] = rhs[free_idx[i]]
        ok = _cholesky_solve(M, free_idx, b, a)
    for i in range(ns):
        s = stuck_idx[i]
        acc = 0.0
        for m in range(nf):
            acc += _sym(M, s, free_idx[m]) * a[free_idx[m]]
        hold[i] = rhs[s] - acc
    return ok


def _split(W):
    """Indices of the free and the stuck joints of the workspace, in joint order."""
    n = W.shape[1]
    ns = 0
    for j in range(n):
        if W[W_STUCK, j] != 0.0:
            ns += 1
    free, stuck = np.empty(n - ns, np.int64), np.empty(ns, np.int64)
    a = b = 0
    for j in range(n):
        if W[W_STUCK, j] != 0.0:
            stuck[b] = j
            b += 1
        else:
            free[a] = j
            a += 1
    return free, stuck


def pack_plant(plant, lo: np.ndarray, hi: np.ndarray, vmax: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(P, flags)`` of a plant with Tustin friction or none, and its divergence bounds."""
    n = plant.n_joints
    P = np.zeros((N_PARAM, n))
    flags = np.zeros(N_FLAGS, dtype=np.int64)
    s = plant.sensor
    P[P_RES], P[P_PNOISE], P[P_VNOISE] = s.resolution, s.position_noise, s.velocity_noise
    flags[F_IDEAL] = s.ideal
    flags[F_POS_NOISE] = bool(np.any(s.position_noise))
    flags[F_VEL_NOISE] = bool(np.any(s.velocity_noise))
    flags[F_DIFFERENCED] = s.velocity == "difference"
    if plant.saturation is not None:
        flags[F_SAT] = 1
        P[P_SAT] = plant.saturation.limit
    if plant.deadzone is not None:
        dz = plant.deadzone
        flags[F_DZ] = 1
        P[P_DZR], P[P_DZL], P[P_MR], P[P_ML] = dz.right, dz.left, dz.slope_right, dz.slope_left
    if plant.friction is not None:
        fr = plant.friction
        flags[F_TUSTIN] = 1
        P[P_FC], P[P_FS], P[P_FV], P[P_VS] = fr.coulomb, fr.static, fr.viscous, fr.stribeck_velocity
        P[P_FSPAN] = fr.static - fr.coulomb
    else:
        P[P_VS] = 1.0
    P[P_LO], P[P_HI], P[P_VMAX] = lo, hi, vmax
    return P, flags


def sense(k, first, W, P, flags, alpha, dt, noise, row, L):
    """Measure the state in ``W`` for step ``k`` and log q, v, q_meas, v_meas at row k.

    q_meas = r·round(q/r) (+ noise), v_meas = v or the low-passed difference (+ noise), as
    :func:`~adaptive_rb.simulate.simulate` does; ``noise[row]`` holds this step's
    draws (position first, then velocity); ``first`` starts the difference at zero.
    """
    n = W.shape[1]
    ideal, pos_noise, vel_noise = flags[F_IDEAL], flags[F_POS_NOISE], flags[F_VEL_NOISE]
    differenced = flags[F_DIFFERENCED]
    vel_offset = n if pos_noise else 0
    for j in range(n):
        q, v = W[W_Q, j], W[W_V, j]
        qm, vm = q, v
        if not ideal:
            r = P[P_RES, j]
            if r > 0:
                qm = np.rint(q / r) * r
            if pos_noise:
                qm = qm + P[P_PNOISE, j] * noise[row, j]
            if differenced:
                raw = 0.0 if first else (qm - W[W_QPREV, j]) / dt
                vf = W[W_VFILT, j] + alpha * (raw - W[W_VFILT, j])
                W[W_VFILT, j] = vf
                W[W_QPREV, j] = qm
                vm = vf
            if vel_noise:
                vm = vm + P[P_VNOISE, j] * noise[row, vel_offset + j]
        L[L_Q, k, j], L[L_V, k, j] = q, v
        L[L_QM, k, j], L[L_VM, k, j] = qm, vm


def actuate(k, u, W, P, flags, L):
    """τ = D(sat(u)) into ``W``, net = τ − F_d, and log u, τ, F_d at row k.

    Returns the first joint with a non-finite u (nothing written), or −1.
    """
    n = W.shape[1]
    for j in range(n):
        if not math.isfinite(u[j]):
            return j
    sat, dz = flags[F_SAT], flags[F_DZ]
    for j in range(n):
        x = u[j]
        if sat:
            x = min(max(x, -P[P_SAT, j]), P[P_SAT, j])
        if dz:
            if x >= P[P_DZR, j]:
                x = P[P_MR, j] * (x - P[P_DZR, j])
            elif x <= P[P_DZL, j]:
                x = P[P_ML, j] * (x - P[P_DZL, j])
            else:
                x = 0.0
        W[W_TAU, j] = x
        W[W_NET, j] = x - W[W_D, j]
        L[L_U, k, j], L[L_TAU, k, j], L[L_DIST, k, j] = u[j], x, W[W_D, j]
    return -1


def begin_step(W, P, flags):
    """Friction at the step start and the force the first ``aba`` call sees.

    Returns True (nothing written) when a joint is stuck: that step is the plant's own
    (:meth:`~adaptive_rb.plant.Plant.step` solves the holding forces).
    """
    n = W.shape[1]
    if flags[F_TUSTIN]:
        for j in range(n):
            if W[W_STUCK, j] != 0.0:
                return True
        for j in range(n):
            f = _tustin(W[W_V, j], W[W_DIR, j], P[P_FC, j], P[P_FSPAN, j], P[P_FV, j], P[P_VS, j])
            W[W_F, j] = f
            W[W_ACC, j] = W[W_NET, j] - f
    else:
        for j in range(n):
            W[W_F, j] = 0.0
            W[W_ACC, j] = W[W_NET, j]
    return False


def resolve_sticking(W, P, M, nle, inverse):
    """Release stuck joints whose holding force exceeds static friction, one at a time, as
    :meth:`~adaptive_rb.plant.Plant.step` does, with ``M`` = crba(q) (or M⁻¹ when ``inverse``,
    see :func:`constrained_solve`) and ``nle`` = h(q, v).

    Writes the friction at the step start (holding force on the joints that stay stuck)
    and returns 0 when every joint now slides (the force of the first ``aba`` call is
    ready), 1 when every joint stays stuck (nothing moves this step), 2 otherwise (the
    constrained acceleration is in row A); −1 if M_FF is not positive definite.
    """
    n = W.shape[1]
    rhs, a, hold = np.empty(n), W[W_A], np.empty(n)
    for j in range(n):
        W[W_F, j] = _tustin(W[W_V, j], W[W_DIR, j], P[P_FC, j], P[P_FSPAN, j], P[P_FV, j], P[P_VS, j])
    while True:
        free, stuck = _split(W)
        if stuck.shape[0] == 0:
            for j in range(n):
                W[W_ACC, j] = W[W_NET, j] - W[W_F, j]
            return 0
        for j in range(n):
            rhs[j] = (W[W_NET, j] - W[W_F, j]) - nle[j]
        if not constrained_solve(M, rhs, free, stuck, a, hold, inverse):
            return -1
        # breakaway_joint: the largest |f_i| / F_s,i above 1 (NaN first, as numpy's argmax)
        best, best_ratio = -1, -np.inf
        for i in range(stuck.shape[0]):
            fs = P[P_FS, stuck[i]]
            excess = abs(hold[i]) - fs
            ratio = excess / fs if fs > 0 else (np.inf if excess > 0 else 0.0)
            if math.isnan(ratio):
                best = i
                break
            if ratio > best_ratio:
                best, best_ratio = i, ratio
        if abs(hold[best]) - P[P_FS, stuck[best]] <= 0.0:
            for i in range(stuck.shape[0]):
                W[W_F, stuck[i]] = hold[i]
            return 1 if free.shape[0] == 0 else 2
        j = stuck[best]
        W[W_STUCK, j] = 0.0
        W[W_DIR, j] = np.sign(hold[best])
        for i in range(n):
            W[W_F, i] = _tustin(W[W_V, i], W[W_DIR, i], P[P_FC, i], P[P_FSPAN, i], P[P_FV, i], P[P_VS, i])


def constrained_stage(W, M, nle, inverse):
    """Row A = the constrained acceleration at the stage state (QS, VS) with the force in ACC
    (``M`` = crba(QS) or its inverse, ``nle`` = h(QS, VS)); False if the solve fails."""
    n = W.shape[1]
    free, stuck = _split(W)
    rhs, hold = np.empty(n), np.empty(stuck.shape[0])
    for j in range(n):
        rhs[j] = W[W_ACC, j] - nle[j]
    return constrained_solve(M, rhs, free, stuck, W[W_A], hold, inverse)


def _finish(j, q_new, v_new, W, tustin):
    """Store the step's end state; a sliding joint whose velocity reached or crossed zero sticks."""
    if tustin and W[W_DIR, j] * v_new <= 0.0:
        v_new = 0.0
        W[W_STUCK, j] = 1.0
        W[W_DIR, j] = 0.0
    W[W_Q, j], W[W_V, j] = q_new, v_new


def euler_end(a, h, W, flags):
    """Semi-implicit Euler with ``a`` = aba(q, v, net − f): v⁺ = v + h a, q⁺ = q + h v⁺."""
    tustin = flags[F_TUSTIN]
    for j in range(W.shape[1]):
        v_new = W[W_V, j] + h * a[j]
        _finish(j, W[W_Q, j] + h * v_new, v_new, W, tustin)


def rk4_stage(stage, a, h, W, P, flags):
    """After RK4 stage ``stage`` (1–3) with acceleration ``a``: the next stage's q (row QS),
    v, and the force (row ACC). With a joint stuck, the stage velocity is masked (row VS,
    zero on stuck joints) as the plant's constrained derivative does."""
    h2 = 0.5 * h
    tustin = flags[F_TUSTIN]
    if stage == 1:
        ra, rv, rqv, step = W_A1, W_V2, W_V, h2
    elif stage == 2:
        ra, rv, rqv, step = W_A2, W_V3, W_V2, h2
    else:
        ra, rv, rqv, step = W_A3, W_V4, W_V3, h
    for j in range(W.shape[1]):
        W[ra, j] = a[j]
        v = W[W_V, j] + step * a[j]
        W[rv, j] = v
        W[W_QS, j] = W[W_Q, j] + step * W[rqv, j]
        if tustin:
            v = v * (1.0 - W[W_STUCK, j])
            W[W_VS, j] = v
            W[W_ACC, j] = W[W_NET, j] - _tustin(v, W[W_DIR, j], P[P_FC, j], P[P_FSPAN, j], P[P_FV, j], P[P_VS, j])
        else:
            W[W_ACC, j] = W[W_NET, j]


def rk4_end(a4, h, W, flags):
    """The RK4 combination of the four stages (``a4`` is the last stage's acceleration)."""
    h6 = h / 6.0
    tustin = flags[F_TUSTIN]
    for j in range(W.shape[1]):
        v = W[W_V, j]
        q_new = W[W_Q, j] + h6 * (v + 2.0 * W[W_V2, j] + 2.0 * W[W_V3, j] + W[W_V4, j])
        v_new = v + h6 * (W[W_A1, j] + 2.0 * W[W_A2, j] + 2.0 * W[W_A3, j] + a4[j])
        _finish(j, q_new, v_new, W, tustin)


def end_step(k, N, W, P, flags, alpha, dt, noise, row, L):
    """After step ``k``: the first joint whose state is non-finite or far outside its limits
    (−1 if none); otherwise, when k + 1 < N, sense and log the state of step k + 1."""
    n = W.shape[1]
    for j in range(n):
        q, v = W[W_Q, j], W[W_V, j]
        if not (q >= P[P_LO, j] and q <= P[P_HI, j] and math.isfinite(q) and abs(v) <= P[P_VMAX, j]):
            return j
    if k + 1 < N:
        sense(k + 1, False, W, P, flags, alpha, dt, noise, row, L)
    return -1


if AVAILABLE:
    _jit = numba.njit(cache=True, nogil=True)
    sense = _jit(sense)
    actuate = _jit(actuate)
    begin_step = _jit(begin_step)
    _finish = numba.njit(cache=True, inline="always")(_finish)
    _sym = numba.njit(cache=True, inline="always")(_sym)
    _cholesky_solve = _jit(_cholesky_solve)
    constrained_solve = _jit(constrained_solve)
    _split = _jit(_split)
    resolve_sticking = _jit(resolve_sticking)
    constrained_stage = _jit(constrained_stage)
    euler_end = _jit(euler_end)
    rk4_stage = _jit(rk4_stage)
    rk4_end = _jit(rk4_end)
    end_step = _jit(end_step)
