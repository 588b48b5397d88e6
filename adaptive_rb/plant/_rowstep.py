"""The batch's Tustin stick–slip step as one state machine per run, compiled, around batched ABA calls.

:meth:`adaptive_rb.plant.Plant.step` with stick–slip is a sequence per run: the stick resolution
at the segment start, the integrator's stages, the search for a velocity reversal inside the
step (trial re-integrations from the segment start), the resolution at the crossing and the rest
of the step. Every run of a batch follows its own sequence; only the accelerations need
Pinocchio. So each run here is a small state machine (:func:`advance`) that runs until it needs
accelerations, writes its request (q, q̇, τ ÷ α for ``abaInParallel`` on the batch's ``ModelPool``
and, for its stuck joints, the columns M(q)⁻¹ e_j = ABA(q, 0, e_j) on the free-fall pool) and
waits; one Pinocchio call a round serves every waiting run, whatever point of its step it is at
(:meth:`adaptive_rb.plant.batch_dynamics.BatchDynamics.step_rows` drives the rounds). A run's
arithmetic is the one of :meth:`BatchDynamics.integrate` and :meth:`BatchDynamics.segments`,
written joint by joint in the same order of operations, and the laws are the shared ones: the
Tustin curve and the breakaway decision of :mod:`adaptive_rb.plant.nonlinearities`, the crossing
search of :mod:`adaptive_rb.plant._kernels` (``crossing_start``, the Hermite root; ``crossing_accept``).

Work shared inside a run (same numbers, fewer ABA calls): the acceleration at a segment's start
is the first stage of every integration from that start (the segment and each trial of its
reversal search), and when the stick resolution ends with every stuck joint held, its last ABA
is that first stage too.

On a robot whose dynamics do not depend on q (:func:`adaptive_rb.plant.batch.constant_inertia`, every
joint prismatic) the accelerations need no Pinocchio call at all: q̈ = M⁻¹ (τ − b) with the M⁻¹ and the
bias b = RNEA(q₀, 0, 0) Pinocchio computed once (``inline``, :func:`constant_acceleration`, the one
function the vectorised path calls too), and the stuck joints' M⁻¹ columns are columns of that M⁻¹. Every
run then answers its own requests as it makes them and finishes its step in one call of :func:`advance`.

Layouts: ``X`` (B, N_X, n) float rows per run (``X_*``), ``S`` (B, N_S) float scalars per run
(``S_*``), ``I`` (B, N_I) int scalars (``I_*``), ``cols`` (B, n, n) M⁻¹ columns of the stuck
joints at the current stage (cols[r, :, j]); requests ``Qa, Va, Ta`` (B, n) → ``Aa`` and
``Qc, Uc`` (B·n, n) → ``Ac``; ``slot_a`` (B,), ``slot_c`` (B, n) where each run's answers are.
"""
from __future__ import annotations

import numpy as np

from . import _kernels as _k
from . import nonlinearities as _nl
from .._jit import njit

__all__ = ["advance", "constant_rows", "N_X", "N_S", "N_I", "X_ST", "X_DIR", "I_PHASE"]

# float rows per run: the segment start (q, v), its modes (stuck 0/1, σ), the net force, the
# integrator's stage accelerations and velocities, and the current stage's (q, v) and end (q, v)
(X_Q, X_V, X_ST, X_DIR, X_TAU, X_A1, X_A2, X_A3, X_A4, X_V2, X_V3, X_V4, X_QE, X_VE, X_HOLD, X_A0) = range(16)
N_X = 16
# float scalars: the rest of the step, the current integration's length
(S_REM, S_LEN) = range(2)
N_S = 2
# int scalars: the phase, the stage, the kind of integration, the events, whether X_A1 holds the
# first stage at the segment start, whether cols hold the columns at the segment start
(I_PHASE, I_STAGE, I_KIND, I_EVENTS, I_A1, I_COLS) = range(6)
N_I = 6
# phases: done, waiting for a resolution's ABA, waiting for a stage's ABA
PH_DONE, PH_RESOLVE, PH_STAGE = 0, 1, 2
# kinds of integration: a whole segment (the step's first, or the rest after a crossing), a trial
K_SEGMENT, K_TRIAL = 0, 1


def _any_stuck(X, r):
    for j in range(X.shape[2]):
        if X[r, X_ST, j] != 0.0:
            return True
    return False


def _all_stuck(X, r):
    for j in range(X.shape[2]):
        if X[r, X_ST, j] == 0.0:
            return False
    return True


def _request(X, r, qrow, vrow, alpha, unit, fc, span, fv, vs, Qa, Va, Ta, slot_a, na, masked):
    """Ask for q̈ = ABA(q, v', (τ − F(v', σ)) ÷ α) of run r at q = X[r, qrow], v = X[r, vrow] (v' = v with
    the stuck joints at 0 when ``masked``, as the integrator's derivative holds them); returns the next
    free slot."""
    for j in range(X.shape[2]):
        w = X[r, vrow, j]
        if masked:
            w = w * (0.0 if X[r, X_ST, j] != 0.0 else 1.0)
        net = X[r, X_TAU, j] - _nl.tustin(w, X[r, X_DIR, j], fc[r, j], span[r, j], fv[r, j], vs[r, j])
        Qa[na, j] = X[r, qrow, j]
        Va[na, j] = w
        Ta[na, j] = net if unit else net / alpha[r]
    slot_a[r] = na
    return na + 1


def constant_acceleration(Minv, bias, T, A, k):
    """A[k] = M⁻¹ (T[k] − b): q̈ of a robot of constant M (C = 0, constant gravity b) under the torques T[k],
    in the units of ABA's request (τ ÷ α on the batch's nominal model); M⁻¹ (n, n), b (n,) from Pinocchio."""
    n = Minv.shape[0]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc = acc + Minv[i, j] * (T[k, j] - bias[j])
        A[k, i] = acc


def constant_rows(Minv, bias, T, A):
    """:func:`constant_acceleration` of every row of T (R, n) into A (R, n)."""
    for k in range(T.shape[0]):
        constant_acceleration(Minv, bias, T, A, k)


def _constant_columns(X, r, Minv, cols):
    """cols[r, :, j] = M⁻¹ e_j for each stuck joint j of run r, 0 for the free ones (M constant)."""
    n = X.shape[2]
    for j in range(n):
        stuck = X[r, X_ST, j] != 0.0
        for i in range(n):
            cols[r, i, j] = Minv[i, j] if stuck else 0.0


def _request_columns(X, r, qrow, Qc, Uc, slot_c, nc):
    """Ask for M(q)⁻¹ e_j of run r at q = X[r, qrow] for each stuck joint j; returns the next free slot."""
    n = X.shape[2]
    for j in range(n):
        if X[r, X_ST, j] != 0.0:
            for i in range(n):
                Qc[nc, i] = X[r, qrow, i]
                Uc[nc, i] = 0.0
            Uc[nc, j] = 1.0
            slot_c[r, j] = nc
            nc += 1
    return nc


def _take_columns(X, r, Ac, slot_c, cols):
    n = X.shape[2]
    for j in range(n):
        if X[r, X_ST, j] != 0.0:
            c = slot_c[r, j]
            for i in range(n):
                cols[r, i, j] = Ac[c, i]
        else:
            for i in range(n):
                cols[r, i, j] = 0.0


def _holding(X, r, a0row, cols, W, b, idx):
    """X[r, X_HOLD] = W⁻¹ a0_S with W = (M⁻¹)_SS (Gaussian elimination, partial pivoting), a0 = X[r, a0row];
    0 on the free joints."""
    n = X.shape[2]
    k = 0
    for j in range(n):
        X[r, X_HOLD, j] = 0.0
        if X[r, X_ST, j] != 0.0:
            idx[k] = j
            k += 1
    for a in range(k):
        for c in range(k):
            W[a, c] = cols[r, idx[a], idx[c]]
        b[a] = X[r, a0row, idx[a]]
    for c in range(k):
        p = c
        for a in range(c + 1, k):
            if abs(W[a, c]) > abs(W[p, c]):
                p = a
        if p != c:
            for e in range(k):
                W[c, e], W[p, e] = W[p, e], W[c, e]
            b[c], b[p] = b[p], b[c]
        for a in range(c + 1, k):
            f = W[a, c] / W[c, c]
            for e in range(c, k):
                W[a, e] = W[a, e] - f * W[c, e]
            b[a] = b[a] - f * b[c]
    for a in range(k - 1, -1, -1):
        acc = b[a]
        for e in range(a + 1, k):
            acc = acc - W[a, e] * b[e]
        b[a] = acc / W[a, a]
        X[r, X_HOLD, idx[a]] = b[a]


def _held(X, r, a0row, cols, out):
    """X[r, out] = q̈ with the stuck joints held: a0 − Σ_S M⁻¹ e_j hold_j (a0 = X[r, a0row]), 0 on the
    stuck joints."""
    n = X.shape[2]
    for i in range(n):
        if X[r, X_ST, i] != 0.0:
            X[r, out, i] = 0.0
        else:
            acc = X[r, a0row, i]
            for j in range(n):
                if X[r, X_ST, j] != 0.0:
                    acc = acc - cols[r, i, j] * X[r, X_HOLD, j]
            X[r, out, i] = acc


def _stage_inputs(X, r, stage, hh):
    """X[r, X_QE], X[r, X_VE] = the (q, v) at which RK4's stage ``stage`` (1–3) of length ``hh`` evaluates
    (integrators.rk4_step); its velocity also in X_V2 / X_V3 / X_V4."""
    h2 = 0.5 * hh
    for j in range(X.shape[2]):
        q0, v0 = X[r, X_Q, j], X[r, X_V, j]
        if stage == 1:
            vv = v0 + h2 * X[r, X_A1, j]
            X[r, X_V2, j] = vv
            X[r, X_QE, j] = q0 + h2 * v0
        elif stage == 2:
            vv = v0 + h2 * X[r, X_A2, j]
            X[r, X_V3, j] = vv
            X[r, X_QE, j] = q0 + h2 * X[r, X_V2, j]
        else:
            vv = v0 + hh * X[r, X_A3, j]
            X[r, X_V4, j] = vv
            X[r, X_QE, j] = q0 + hh * X[r, X_V3, j]
        X[r, X_VE, j] = vv


def _stage_end(X, r, rk4, hh):
    """The integration's end in X_QE, X_VE (integrators.rk4_step / semi_implicit_euler_step), the stuck
    joints' velocities at 0; returns the row of its last acceleration."""
    for j in range(X.shape[2]):
        if rk4:
            h6 = hh / 6.0
            X[r, X_QE, j] = X[r, X_Q, j] + h6 * (X[r, X_V, j] + 2.0 * X[r, X_V2, j] + 2.0 * X[r, X_V3, j]
                                                 + X[r, X_V4, j])
            ve = X[r, X_V, j] + h6 * (X[r, X_A1, j] + 2.0 * X[r, X_A2, j] + 2.0 * X[r, X_A3, j] + X[r, X_A4, j])
        else:
            ve = X[r, X_V, j] + hh * X[r, X_A1, j]
            X[r, X_QE, j] = X[r, X_Q, j] + hh * ve
        X[r, X_VE, j] = 0.0 if X[r, X_ST, j] != 0.0 else ve
    return X_A4 if rk4 else X_A1


def _any_crossed(X, r):
    for j in range(X.shape[2]):
        if X[r, X_ST, j] == 0.0 and X[r, X_DIR, j] * X[r, X_VE, j] <= 0.0:
            return True
    return False


def load_rows(X, q, v, tau, stuck, direction):
    """The step's start of every run into X (X_Q, X_V, X_TAU, X_ST, X_DIR) from (B, n) arrays; X's rows
    are strided, so a loop here costs less than numpy's five strided copies."""
    for r in range(X.shape[0]):
        for j in range(X.shape[2]):
            X[r, X_Q, j] = q[r, j]
            X[r, X_V, j] = v[r, j]
            X[r, X_TAU, j] = tau[r, j]
            X[r, X_ST, j] = 1.0 if stuck[r, j] else 0.0
            X[r, X_DIR, j] = direction[r, j]


def step_end(X, active, q, v, stuck, direction):
    """The step's end: (q, v, stuck, direction) of the active runs from X, the inactive runs' inputs kept;
    new (B, n) arrays."""
    q1, v1, st1, d1 = q.copy(), v.copy(), stuck.copy(), direction.copy()
    for r in range(X.shape[0]):
        if active[r]:
            for j in range(X.shape[2]):
                q1[r, j] = X[r, X_Q, j]
                v1[r, j] = X[r, X_V, j]
                st1[r, j] = X[r, X_ST, j] != 0.0
                d1[r, j] = X[r, X_DIR, j]
    return q1, v1, st1, d1


def advance(rows, first, h, rk4, budget, const_mass, inline, Minv, bias, X, S, I, E, cols, fc, span, fv, vs, fs,
            alpha, unit, Aa, Ac, slot_a, slot_c, Qa, Va, Ta, Qc, Uc, counts, W, b, idx, hold):
    """Run every run of ``rows`` until it needs accelerations or its step is done.

    ``first``: the runs start their step (X_Q, X_V, X_ST, X_DIR, X_TAU set, length ``h``); else
    they resume with the answers to their last requests in ``Aa`` / ``Ac``. Writes the new
    requests (``counts`` = [ABA requests, column requests]) and the runs still waiting to the
    front of ``rows``; returns how many wait. A finished run's step end is X_Q, X_V, X_ST, X_DIR.
    ``const_mass``: M does not depend on q (every joint prismatic), so the M⁻¹ columns of the
    resolution at the segment start serve every stage and trial of the segment. ``inline`` (needs
    ``const_mass``): every request is answered at once by :func:`constant_acceleration` with ``Minv`` (n, n)
    and ``bias`` (n,), the columns are those of ``Minv``, and no run waits (returns 0).
    """
    n = X.shape[2]
    na = 0
    nc = 0
    waiting = 0
    for i in range(rows.shape[0]):
        r = rows[i]
        # pc: 0 the segment start (resolve if stuck), 1 a resolution's answer, 2 a stage's answer,
        # 3 begin the integration of length S_LEN (first stage reused when I_A1), 4 request stage I_STAGE,
        # 5 the integration's end
        if first:
            S[r, S_REM] = h
            I[r, I_EVENTS] = 0
            pc = 0
        elif I[r, I_PHASE] == PH_RESOLVE:
            pc = 1
        else:
            pc = 2
        while True:
            if pc == 0:  # a segment start: no first stage known yet
                I[r, I_A1] = 0
                I[r, I_COLS] = 0
                if _any_stuck(X, r):
                    na = _request(X, r, X_Q, X_V, alpha, unit, fc, span, fv, vs, Qa, Va, Ta, slot_a, na, False)
                    if inline:  # answered now: the acceleration in slot 0, the columns of the constant M⁻¹
                        constant_acceleration(Minv, bias, Ta, Aa, na - 1)
                        na = 0
                        _constant_columns(X, r, Minv, cols)
                        I[r, I_COLS] = 1
                        pc = 1
                        continue
                    nc = _request_columns(X, r, X_Q, Qc, Uc, slot_c, nc)
                    I[r, I_PHASE] = PH_RESOLVE
                    break
                I[r, I_KIND] = K_SEGMENT
                S[r, S_LEN] = S[r, S_REM]
                pc = 3
            elif pc == 1:  # the stick resolution (BatchDynamics.resolve_rows) at the segment start
                if I[r, I_COLS] == 0:
                    _take_columns(X, r, Ac, slot_c, cols)
                    I[r, I_COLS] = 1
                sa = slot_a[r]
                for j in range(n):
                    X[r, X_A0, j] = Aa[sa, j]
                _holding(X, r, X_A0, cols, W, b, idx)
                for j in range(n):
                    hold[j] = X[r, X_HOLD, j] if unit else alpha[r] * X[r, X_HOLD, j]
                k = _nl.breakaway(hold, fs[r], X[r, X_ST])  # the one decision
                if k >= 0:
                    X[r, X_ST, k] = 0.0
                    X[r, X_DIR, k] = np.sign(hold[k])
                    if _any_stuck(X, r):
                        na = _request(X, r, X_Q, X_V, alpha, unit, fc, span, fv, vs, Qa, Va, Ta, slot_a, na, False)
                        if inline:  # the columns of the segment start still serve (M constant)
                            constant_acceleration(Minv, bias, Ta, Aa, na - 1)
                            na = 0
                            continue
                        break
                elif _all_stuck(X, r):
                    I[r, I_PHASE] = PH_DONE
                    break
                else:  # every stuck joint holds: the last ABA is the first stage of this segment
                    _held(X, r, X_A0, cols, X_A1)
                    I[r, I_A1] = 1
                I[r, I_KIND] = K_SEGMENT
                S[r, S_LEN] = S[r, S_REM]
                pc = 3
            elif pc == 2:  # a stage's accelerations
                stage = I[r, I_STAGE]
                row = X_A1 + stage
                sa = slot_a[r]
                if _any_stuck(X, r):
                    if not (const_mass and I[r, I_COLS] != 0):
                        _take_columns(X, r, Ac, slot_c, cols)
                    for j in range(n):
                        X[r, X_A0, j] = Aa[sa, j]
                    _holding(X, r, X_A0, cols, W, b, idx)
                    _held(X, r, X_A0, cols, row)
                else:
                    for j in range(n):
                        X[r, row, j] = Aa[sa, j]
                if stage == 0:
                    I[r, I_A1] = 1
                if rk4 and stage < 3:
                    I[r, I_STAGE] = stage + 1
                    pc = 4
                else:
                    pc = 5
            elif pc == 3:
                if I[r, I_A1] != 0:
                    if not rk4:
                        pc = 5
                        continue
                    I[r, I_STAGE] = 1
                else:
                    I[r, I_STAGE] = 0
                pc = 4
            elif pc == 4:
                stage = I[r, I_STAGE]
                held = _any_stuck(X, r)
                columns = held and not (const_mass and I[r, I_COLS] != 0)
                if columns and inline:
                    _constant_columns(X, r, Minv, cols)
                    I[r, I_COLS] = 1
                    columns = False
                if stage == 0:
                    na = _request(X, r, X_Q, X_V, alpha, unit, fc, span, fv, vs, Qa, Va, Ta, slot_a, na, held)
                    if columns:
                        nc = _request_columns(X, r, X_Q, Qc, Uc, slot_c, nc)
                else:
                    _stage_inputs(X, r, stage, S[r, S_LEN])
                    na = _request(X, r, X_QE, X_VE, alpha, unit, fc, span, fv, vs, Qa, Va, Ta, slot_a, na, held)
                    if columns:
                        nc = _request_columns(X, r, X_QE, Qc, Uc, slot_c, nc)
                I[r, I_PHASE] = PH_STAGE
                if inline:
                    constant_acceleration(Minv, bias, Ta, Aa, na - 1)
                    na = 0
                    pc = 2
                    continue
                break
            else:  # pc == 5: the end of an integration from the segment start
                s = S[r, S_LEN]
                last = _stage_end(X, r, rk4, s)
                if I[r, I_KIND] == K_SEGMENT:
                    t = -1.0
                    if _any_crossed(X, r) and I[r, I_EVENTS] < budget:
                        t = _k.crossing_start(X[r, X_V], X[r, X_VE], X[r, X_A1], X[r, last], X[r, X_DIR], X[r, X_ST],
                                              s, E[r])
                    if t < 0.0:  # the step-end rule
                        for j in range(n):
                            X[r, X_Q, j] = X[r, X_QE, j]
                            if X[r, X_ST, j] == 0.0 and X[r, X_DIR, j] * X[r, X_VE, j] <= 0.0:
                                X[r, X_V, j] = 0.0
                                X[r, X_ST, j] = 1.0
                                X[r, X_DIR, j] = 0.0
                            else:
                                X[r, X_V, j] = X[r, X_VE, j]
                        I[r, I_PHASE] = PH_DONE
                        break
                else:
                    t = _k.crossing_accept(X[r, X_V], X[r, X_VE], X[r, last], X[r, X_DIR], X[r, X_ST], s, E[r])
                    if t == 0.0:  # the crossing (kernels' shift_to_crossing and commit_event)
                        d = E[r, _k.E_DELTA]
                        if d != 0.0:
                            for j in range(n):
                                X[r, X_QE, j] = X[r, X_QE, j] + d * X[r, X_VE, j]
                                X[r, X_VE, j] = X[r, X_VE, j] + d * X[r, last, j]
                            s = s + d
                        jc = int(E[r, _k.E_JOINT])
                        for j in range(n):
                            X[r, X_Q, j] = X[r, X_QE, j]
                            if j == jc or (X[r, X_ST, j] == 0.0 and X[r, X_DIR, j] * X[r, X_VE, j] <= 0.0):
                                X[r, X_V, j] = 0.0
                                X[r, X_ST, j] = 1.0
                                X[r, X_DIR, j] = 0.0
                            else:
                                X[r, X_V, j] = X[r, X_VE, j]
                        S[r, S_REM] = S[r, S_REM] - s
                        I[r, I_EVENTS] += 1
                        pc = 0
                        continue
                I[r, I_KIND] = K_TRIAL  # a trial of length t from the segment start
                S[r, S_LEN] = t
                pc = 3
        if I[r, I_PHASE] != PH_DONE:
            rows[waiting] = r
            waiting += 1
    counts[0] = na
    counts[1] = nc
    return waiting


if _k.AVAILABLE:
    # The helpers are inlined into advance by numba (inline="always"): as separate calls, each passing its
    # arrays cost more than its arithmetic (the reference counts of every array argument, ~0.2 µs a request).
    # error_model="numpy": a division is IEEE's, without numba's test for a zero divisor before each one (the
    # divisors here are α > 0, validated, the pivots of a positive definite (M⁻¹)_SS and constants), which
    # took a fifth of a free RK4 step; the quotients are the same.
    for _name in ("_any_stuck", "_all_stuck", "_request", "constant_acceleration", "_constant_columns",
                  "_request_columns", "_take_columns", "_holding", "_held", "_stage_inputs", "_stage_end",
                  "_any_crossed"):
        globals()[_name] = njit(globals()[_name], inline="always", error_model="numpy")
    for _name in ("constant_rows", "load_rows", "step_end", "advance"):
        globals()[_name] = njit(globals()[_name], error_model="numpy")
