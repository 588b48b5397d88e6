"""Compiled pieces of the plant step, shared by :class:`~adaptive_rb.plant.Plant`, the batched
plant and the compiled loop of :func:`~adaptive_rb.simulate.simulate`.

Pinocchio does the dynamics (``aba``, ``crba`` or ``computeMinverse``, ``nonLinearEffects``); what runs around
it at every step (sensor, actuator, Tustin friction, the integrator's stage
arithmetic, stick detection, the divergence test and the logging) runs here joint by joint,
in the same order of operations as the numpy expressions of :mod:`adaptive_rb.plant` and
:mod:`adaptive_rb.plant.integrators`, so that both loops give the same numbers bit for bit
(``tests/test_compiled_loop.py``). The plant's laws are not restated here: the Tustin
curve, the stick/breakaway decision, quantization, the differenced velocity's filter,
saturation and the deadzone are the functions of :mod:`adaptive_rb.plant.nonlinearities`, reached
through that module (``_nl.tustin(...)``) so that numba compiles the law found there.

Layouts (each row has shape ``(n,)``):

- workspace ``W`` (N_WORK, n): the rows named ``W_*`` below (stuck is 0/1);
- parameters ``P`` (N_PARAM, n): the rows named ``P_*`` (see :func:`pack_plant`);
- log ``L`` (N_LOG, N, n): one (N, n) block per name of :data:`LOG_FIELDS`.
"""
from __future__ import annotations

import math

import numpy as np

from . import nonlinearities as _nl
from ._constrained import DENSE_MAX_JOINTS, constrained_solve
from ._crossings import (E_DELTA, E_JOINT, N_EVENT, crossing_accept, crossing_next, crossing_start, max_events,
                         shift_to_crossing)

try:  # numba is a dependency; Plant falls back to numpy (and simulate to its Python loop) without it
    import numba
except ImportError:  # pragma: no cover
    numba = None

AVAILABLE = numba is not None

# the zero crossings (_crossings.py) and the held-joint solve (_constrained.py) are re-exported here
__all__ = ["AVAILABLE", "entry", "LOG_FIELDS", "DENSE_MAX_JOINTS", "N_EVENT", "E_JOINT", "E_DELTA", "tustin_sliding",
           "max_events", "crossing_start", "crossing_next", "crossing_accept", "shift_to_crossing",
           "constrained_solve", "pack_plant", "sense", "actuate",
           "begin_step", "resolve_sticking", "constrained_stage", "euler_end", "rk4_stage", "rk4_end",
           "commit_event", "end_step", "step_start", "euler_finish", "rk4_finish"]

#: The per-step logs of a SimResult, in the order of the log block ``L``.
LOG_FIELDS = ("q", "v", "q_meas", "v_meas", "q_d", "v_d", "a_d", "u", "tau", "friction", "disturbance")
(L_Q, L_V, L_QM, L_VM, L_QD, L_VD, L_AD, L_U, L_TAU, L_FRICTION, L_DIST) = range(len(LOG_FIELDS))

# workspace rows (QN, VN: the end state of the segment just integrated, before it is committed)
(W_Q, W_V, W_STUCK, W_DIR, W_QPREV, W_VFILT, W_TAU, W_D, W_NET, W_F, W_ACC, W_QS, W_VS, W_V2, W_V3, W_V4,
 W_A1, W_A2, W_A3, W_A, W_QN, W_VN) = range(22)
N_WORK = 22

# parameter rows
(P_RES, P_PNOISE, P_VNOISE, P_SAT, P_DZR, P_DZL, P_MR, P_ML, P_FC, P_FS, P_FSPAN, P_FV, P_VS, P_LO, P_HI,
 P_VMAX) = range(16)
N_PARAM = 16

# flags
F_IDEAL, F_POS_NOISE, F_VEL_NOISE, F_DIFFERENCED, F_SAT, F_DZ, F_TUSTIN = range(7)
N_FLAGS = 7


def entry(fn, *args):
    """The compiled entry point of kernel ``fn`` for the types of ``args`` (compiled, or loaded from
    numba's cache, now), or ``fn`` itself without numba.

    Calling it skips the dispatcher's type resolution (about 0.05 µs per argument, most of the cost of
    a small kernel's call). It does not check what it is given: every later call must pass arguments
    of exactly these types, arrays with the same dtype, dimensions and C-contiguity.
    """
    if not AVAILABLE:  # pragma: no cover
        return fn
    return fn.compile(tuple(numba.typeof(a) for a in args))


#: Sliding Tustin friction σ g(v) + F_v v (``span`` = F_s − F_c), the one law of
#: :func:`adaptive_rb.plant.nonlinearities.tustin`: every path calls that compiled function (the kernels
#: below through the module, with scalars; the numpy paths with arrays, broadcasting like numpy).
tustin_sliding = _nl.tustin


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
        P[P_FSPAN] = fr.span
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
            qm = _nl.quantize(q, P[P_RES, j])
            if pos_noise:
                qm = qm + P[P_PNOISE, j] * noise[row, j]
            if differenced:
                raw = 0.0 if first else _nl.difference(qm, W[W_QPREV, j], dt)
                vf = _nl.lowpass(W[W_VFILT, j], raw, alpha)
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
            x = _nl.saturate(x, P[P_SAT, j])
        if dz:
            x = _nl.deadzone(x, P[P_DZR, j], P[P_DZL, j], P[P_MR, j], P[P_ML, j])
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
            f = _nl.tustin(W[W_V, j], W[W_DIR, j], P[P_FC, j], P[P_FSPAN, j], P[P_FV, j], P[P_VS, j])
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
    rhs, a, hold, held = np.empty(n), W[W_A], np.empty(n), np.zeros(n)
    for j in range(n):
        W[W_F, j] = _nl.tustin(W[W_V, j], W[W_DIR, j], P[P_FC, j], P[P_FSPAN, j], P[P_FV, j], P[P_VS, j])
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
        for i in range(stuck.shape[0]):
            held[stuck[i]] = hold[i]
        j = _nl.breakaway(held, P[P_FS], W[W_STUCK])  # the one stick/breakaway decision
        if j < 0:
            for i in range(stuck.shape[0]):
                W[W_F, stuck[i]] = hold[i]
            return 1 if free.shape[0] == 0 else 2
        W[W_STUCK, j] = 0.0
        W[W_DIR, j] = np.sign(held[j])
        for i in range(n):
            W[W_F, i] = _nl.tustin(W[W_V, i], W[W_DIR, i], P[P_FC, i], P[P_FSPAN, i], P[P_FV, i], P[P_VS, i])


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


def _segment_end(h, W, flags, E, phase, a_last):
    """The segment just integrated (end state in rows QN, VN), by ``phase``:

    0, a whole segment: −1.0 once committed with the step-end rule, or the first trial length
    of a zero crossing (:func:`crossing_start`; nothing committed); 1, a whole segment with no
    crossing search (the plant's event budget is spent, or there is no Tustin friction): −1.0,
    committed; 2, a trial: the next trial length, or 0.0 once the crossing is committed
    (:func:`commit_event`). ``a_last``: the integrator's last acceleration (v̇ at the end)."""
    tustin = flags[F_TUSTIN]
    if phase == 2:
        t = crossing_accept(W[W_V], W[W_VN], a_last, W[W_DIR], W[W_STUCK], h, E)
        if t == 0.0:
            if E[E_DELTA] != 0.0:
                shift_to_crossing(W[W_QN], W[W_VN], a_last, E[E_DELTA])
            commit_event(W, E)
        return t
    if phase == 0 and tustin:
        t = crossing_start(W[W_V], W[W_VN], W[W_A1], a_last, W[W_DIR], W[W_STUCK], h, E)
        if t > 0.0:
            return t
    for j in range(W.shape[1]):
        _finish(j, W[W_QN, j], W[W_VN, j], W, tustin)
    return -1.0


def commit_event(W, E):
    """The state at a crossing: rows QN, VN become the state, joint ``E[E_JOINT]`` and any other
    sliding joint with σ v ≤ 0 there get v = 0 and stick (the stick resolution decides next)."""
    ej = int(E[E_JOINT])
    for j in range(W.shape[1]):
        v = W[W_VN, j]
        if W[W_STUCK, j] == 0.0 and (j == ej or W[W_DIR, j] * v <= 0.0):
            v = 0.0
            W[W_STUCK, j] = 1.0
            W[W_DIR, j] = 0.0
        W[W_Q, j], W[W_V, j] = W[W_QN, j], v


def euler_end(a, h, W, flags, E, phase):
    """Semi-implicit Euler with ``a`` = aba(q, v, net − f): v⁺ = v + h a, q⁺ = q + h v⁺ into rows
    QN, VN (``a`` kept in row A1 for the trials), then :func:`_segment_end`."""
    for j in range(W.shape[1]):
        aj = a[j]
        W[W_A1, j] = aj
        v_new = W[W_V, j] + h * aj
        W[W_QN, j], W[W_VN, j] = W[W_Q, j] + h * v_new, v_new
    return _segment_end(h, W, flags, E, phase, a)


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
        aj = a[j]
        W[ra, j] = aj
        v = W[W_V, j] + step * aj
        W[rv, j] = v
        W[W_QS, j] = W[W_Q, j] + step * W[rqv, j]
        if tustin:
            v = v * (1.0 - W[W_STUCK, j])
            W[W_VS, j] = v
            W[W_ACC, j] = W[W_NET, j] - _nl.tustin(v, W[W_DIR, j], P[P_FC, j], P[P_FSPAN, j], P[P_FV, j],
                                                   P[P_VS, j])
        else:
            W[W_ACC, j] = W[W_NET, j]


def rk4_end(a4, h, W, flags, E, phase):
    """The RK4 combination of the four stages (``a4`` is the last stage's acceleration) into rows
    QN, VN, then :func:`_segment_end`."""
    h6 = h / 6.0
    for j in range(W.shape[1]):
        v = W[W_V, j]
        W[W_QN, j] = W[W_Q, j] + h6 * (v + 2.0 * W[W_V2, j] + 2.0 * W[W_V3, j] + W[W_V4, j])
        W[W_VN, j] = v + h6 * (W[W_A1, j] + 2.0 * W[W_A2, j] + 2.0 * W[W_A3, j] + a4[j])
    return _segment_end(h, W, flags, E, phase, a4)


def step_start(k, u, W, P, flags, L, D, drow):
    """The start of control step ``k`` in one call: F_d = ``D[drow]`` into row D, then
    :func:`actuate` (τ, net, the log of u, τ, F_d) and :func:`begin_step`; when every joint
    slides, the friction at the step start is logged at row k too.

    Returns the first joint with a non-finite u (nothing written), −1 when every joint slides
    (the force of the first ``aba`` call is in row ACC), −2 when a joint is stuck (the caller
    resolves the holding forces)."""
    n = W.shape[1]
    for j in range(n):
        if not math.isfinite(u[j]):
            return j
    for j in range(n):
        W[W_D, j] = D[drow, j]
    actuate(k, u, W, P, flags, L)
    if begin_step(W, P, flags):
        return -2
    for j in range(n):
        L[L_FRICTION, k, j] = W[W_F, j]
    return -1


def _finish_code(t, k, N, W, P, flags, alpha, dt, noise, row, L):
    """After a step's whole first segment: ``t`` (> 0) when a crossing search starts there, else
    the end of the step (:func:`end_step`): −1.0, or −2.0 − j when joint j diverged."""
    if t > 0.0:
        return t
    j = end_step(k, N, W, P, flags, alpha, dt, noise, row, L)
    return -1.0 if j < 0 else -2.0 - j


def euler_finish(k, N, a, h, W, P, flags, E, alpha, dt, noise, row, L):
    """:func:`euler_end` of a step's whole segment (every joint sliding) and, unless a zero crossing
    is to be located inside it, :func:`end_step`, in one call. Returns the first trial length of the
    crossing search (> 0; nothing committed), −1.0 when the step is done and step k + 1 sensed, or
    −2.0 − j when joint j left the finite or physical range."""
    # np.int64(0), not 0: a literal constant would compile euler_end once more than simulate's int phase
    return _finish_code(euler_end(a, h, W, flags, E, np.int64(0)), k, N, W, P, flags, alpha, dt, noise, row, L)


def rk4_finish(k, N, a4, h, W, P, flags, E, alpha, dt, noise, row, L):
    """:func:`rk4_end` then, as :func:`euler_finish`, :func:`end_step` unless a crossing search starts."""
    return _finish_code(rk4_end(a4, h, W, flags, E, np.int64(0)), k, N, W, P, flags, alpha, dt, noise, row, L)


def end_step(k, N, W, P, flags, alpha, dt, noise, row, L):
    """After step ``k``: the first joint whose state is non-finite or far outside its limits
    (−1 if none); otherwise, when k + 1 < N, sense and log the state of step k + 1."""
    n = W.shape[1]
    for j in range(n):
        q, v = W[W_Q, j], W[W_V, j]
        if not (q >= P[P_LO, j] and q <= P[P_HI, j] and math.isfinite(q) and abs(v) <= P[P_VMAX, j]):
            return j
    if k + 1 < N:
        sense(k + 1, np.bool_(False), W, P, flags, alpha, dt, noise, row, L)  # not a literal: simulate's signature
    return -1


if AVAILABLE:
    _jit = numba.njit(cache=True, nogil=True)
    sense = _jit(sense)
    actuate = _jit(actuate)
    begin_step = _jit(begin_step)
    _finish = numba.njit(cache=True, inline="always")(_finish)
    commit_event = _jit(commit_event)
    _segment_end = _jit(_segment_end)
    _split = _jit(_split)
    resolve_sticking = _jit(resolve_sticking)
    constrained_stage = _jit(constrained_stage)
    euler_end = _jit(euler_end)
    rk4_stage = _jit(rk4_stage)
    rk4_end = _jit(rk4_end)
    end_step = _jit(end_step)
    step_start = _jit(step_start)
    _finish_code = _jit(_finish_code)
    euler_finish = _jit(euler_finish)
    rk4_finish = _jit(rk4_finish)
