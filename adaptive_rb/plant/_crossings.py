"""Zero crossings of a sliding joint's velocity inside one plant step, located as numba kernels.

A sliding joint whose velocity crosses zero inside a step is stopped at the crossing (see the
comment below). One source for every path: :meth:`adaptive_rb.plant.Plant.step` calls these on
numpy arrays, the compiled loop's end kernels (:mod:`adaptive_rb.plant._kernels`) and the batch call them
on their rows. Re-exported by :mod:`adaptive_rb.plant._kernels`.
"""
from __future__ import annotations

from .._jit import numba  # None without numba: these are then plain Python functions

AVAILABLE = numba is not None

__all__ = ["N_EVENT", "E_JOINT", "E_DELTA", "CROSSING_RTOL", "CROSSING_MAX_TRIALS", "HERMITE_ACCEPT", "max_events",
           "crossing_start", "crossing_next", "crossing_accept", "shift_to_crossing"]

# ------------------------------------------------------------------ reversals inside a step
# A sliding joint whose velocity crosses zero inside a step is stopped at the crossing: the
# step is integrated again to trial lengths s chosen by Newton's method on g(s) = σ_j v_j(s)
# (slope: the integrator's last acceleration), safeguarded by regula falsi (Illinois) in the
# bracket, until the crossing time is known to CROSSING_RTOL of the segment, the joint
# is set to v = 0 and stuck there, the stick resolution decides at that instant whether it
# reverses, and the rest of the step is integrated in the new mode. One source for both loops:
# Plant.step calls these on numpy arrays, the compiled loop's end kernels call them on its rows.

#: The bracket of one zero-crossing search, a float vector of N_EVENT entries: the joint, the
#: bracket [lo, hi] with g at both ends, the Illinois side flag, the trial count, the segment,
#: and the previous trial (s, g) for the secant.
(E_JOINT, E_LO, E_GLO, E_HI, E_GHI, E_SIDE, E_ITER, E_SPAN, E_SP, E_GP, E_HERMITE, E_DELTA) = range(12)
N_EVENT = 12
#: The crossing is accepted when the next estimate moves it by less than this fraction of the
#: segment; the velocity set to zero there is then below |q̈|·1e-10·h (far less in practice: the
#: iteration converges superlinearly, and the test of the reversal's order sees none of it).
CROSSING_RTOL = 1e-10
#: Trial integrations per crossing at most (Euler needs 1, RK4 about 2–3).
CROSSING_MAX_TRIALS = 60
#: :func:`crossing_accept` ends the search at the first trial, the root of the cubic Hermite
#: interpolant of σ_j v_j over the segment (from v and v̇ at both ends, the step's own values),
#: when |σ_j v_j| there is at most this fraction of |g| at the bracket's ends (the interpolant's
#: error, O(h⁴) against O(h) for |g|: small steps take it and the reversal keeps the integrator's
#: order, tests/test_plant.py; a coarse step iterates on). On the XY table at 1 kHz, in the Stribeck
#: regime, 1e-4 cuts the RK4 run from 3.61 to 3.21 aba calls a step (10 s, robust adaptive); 1e-3
#: passes more but its first-order state correction then moves q by ~1e-13 m a reversal.
HERMITE_ACCEPT = 1e-4


def max_events(n):
    """Zero crossings resolved inside one step of an ``n``-joint plant; past them, the step-end rule."""
    return 2 * n + 2


def _earliest(v0, v1, direction, stuck, s):
    """Among the sliding joints moving at the segment start (σ v0 > 0) and not at its end
    (σ v1 ≤ 0, after length ``s``), the one whose linear estimate of the crossing time is the
    earliest: ``(joint, estimate)``, or ``(−1, s)``."""
    best, best_t = -1, s
    for j in range(v0.shape[0]):
        if stuck[j] != 0:
            continue
        g0, g1 = direction[j] * v0[j], direction[j] * v1[j]
        if g0 > 0.0 and g1 <= 0.0:
            t = s * (g0 / (g0 - g1))
            if t > 0.0 and (best < 0 or t < best_t):
                best, best_t = j, t
    return best, best_t


def _bracket(E, j, g0, s, g1):
    E[E_JOINT], E[E_LO], E[E_GLO], E[E_HI], E[E_GHI], E[E_SIDE] = j, 0.0, g0, s, g1, 0.0
    E[E_SP], E[E_GP] = -1.0, 0.0  # no trial yet


def _estimate(E, s, g, slope):
    """The next trial in the bracket ``E`` after g(s) = ``g``: a Newton step with the secant slope
    through the previous trial (``slope`` ≈ g'(s), the integrator's, on the first), when it lands inside the bracket,
    else the Illinois (regula falsi) estimate. Records (s, g) as the previous trial."""
    lo, hi = E[E_LO], E[E_HI]
    sp, gp = E[E_SP], E[E_GP]
    E[E_SP], E[E_GP] = s, g
    if sp >= 0.0 and sp != s:
        slope = (g - gp) / (s - sp)
    if slope < 0.0:
        t = s - g / slope
        if lo < t < hi:
            return t
    return lo + (hi - lo) * (E[E_GLO] / (E[E_GLO] - E[E_GHI]))


def _hermite_root(g0, m0, g1, m1, theta):
    """Root in (0, 1) of the cubic Hermite interpolant with values g0, g1 and slopes m0, m1 (per unit
    θ) at θ = 0, 1, by Newton's method from ``theta``; −1.0 if it leaves (0, 1) or stalls."""
    for _ in range(8):
        t2 = theta * theta
        t3 = t2 * theta
        p = (2.0 * t3 - 3.0 * t2 + 1.0) * g0 + (t3 - 2.0 * t2 + theta) * m0 + (3.0 * t2 - 2.0 * t3) * g1 \
            + (t3 - t2) * m1
        dp = (6.0 * t2 - 6.0 * theta) * (g0 - g1) + (3.0 * t2 - 4.0 * theta + 1.0) * m0 + (3.0 * t2 - 2.0 * theta) * m1
        if not dp < 0.0:
            return -1.0
        step = p / dp
        theta = theta - step
        if not (0.0 < theta < 1.0):
            return -1.0
        if abs(step) <= 1e-15:
            break
    return theta


def crossing_start(v0, v1, a0, a1, direction, stuck, s, E):
    """After a segment of length ``s`` (s) from velocities ``v0`` to ``v1`` (shape (n,)) with the
    directions σ and the stuck set held (``a0``, ``a1``: the integrator's first and last
    accelerations, v̇ at the start and its estimate at the end): the first trial length of the
    search for the earliest zero crossing of a sliding joint (the root of the cubic Hermite
    interpolant of σ_j v_j), its bracket in ``E``; or −1.0 when no sliding joint crossed zero
    before the segment's end (the step-end rule then is exact)."""
    j, t = _earliest(v0, v1, direction, stuck, s)
    if j < 0 or not t < s:
        return -1.0
    g0, g1 = direction[j] * v0[j], direction[j] * v1[j]
    _bracket(E, j, g0, s, g1)
    E[E_ITER], E[E_SPAN] = 0.0, s
    theta = _hermite_root(g0, s * direction[j] * a0[j], g1, s * direction[j] * a1[j], t / s)
    E[E_HERMITE], E[E_DELTA] = (1.0 if theta > 0.0 else 0.0), 0.0
    return theta * s if theta > 0.0 else t


def crossing_next(v0, v, a, direction, stuck, s, E):
    """After a trial of length ``s`` that ended at velocities ``v`` (``a``: the integrator's last
    acceleration): the next trial length (> 0), or 0.0 when this trial's end is the crossing of
    joint ``E[E_JOINT]`` (to CROSSING_RTOL, and no other sliding joint crossed before it)."""
    n = v0.shape[0]
    j = int(E[E_JOINT])
    it = E[E_ITER] + 1.0
    E[E_ITER] = it
    for k in range(n):
        if k != j and stuck[k] == 0 and direction[k] * v0[k] > 0.0 and direction[k] * v[k] <= 0.0:
            # another joint crossed before s: the earliest of them all, searched on [0, s]
            b, t = _earliest(v0, v, direction, stuck, s)
            if b < 0:
                return 0.0
            _bracket(E, b, direction[b] * v0[b], s, direction[b] * v[b])
            return t if t < s and it < CROSSING_MAX_TRIALS else 0.0
    g = direction[j] * v[j]
    if g == 0.0 or it >= CROSSING_MAX_TRIALS:
        return 0.0
    if g < 0.0:
        E[E_HI], E[E_GHI] = s, g
        if E[E_SIDE] < 0.0:
            E[E_GLO] *= 0.5
        E[E_SIDE] = -1.0
    else:
        E[E_LO], E[E_GLO] = s, g
        if E[E_SIDE] > 0.0:
            E[E_GHI] *= 0.5
        E[E_SIDE] = 1.0
    t = _estimate(E, s, g, direction[j] * a[j])
    if not (E[E_LO] < t < E[E_HI]) or abs(t - s) <= CROSSING_RTOL * E[E_SPAN]:
        return 0.0
    return t


def crossing_accept(v0, v, a, direction, stuck, s, E):
    """:func:`crossing_next`, except that the first trial, at the Hermite root of
    :func:`crossing_start`, is the crossing when no other sliding joint crossed before it and
    |σ_j v_j| there is within :data:`HERMITE_ACCEPT` of the bracket's |g0| + |g1|: one
    re-integration per reversal instead of two to four (RK4; Euler's linear v is exact at once).

    Accepted, the crossing is moved by the Newton correction δ = −v_j / v̇_j (``a``: the trial's
    last acceleration), O(h⁴) for RK4, to which the caller advances the trial's end to first order,
    q += δ v, v += δ a (:func:`shift_to_crossing`), an error O(δ²): ``E[E_DELTA]`` = δ (0 when the
    search iterated to CROSSING_RTOL instead, or the correction leaves the bracket)."""
    j = int(E[E_JOINT])
    E[E_DELTA] = 0.0
    if E[E_ITER] == 0.0 and E[E_HERMITE] != 0.0:
        alone = True
        for k in range(v0.shape[0]):
            if k != j and stuck[k] == 0 and direction[k] * v0[k] > 0.0 and direction[k] * v[k] <= 0.0:
                alone = False
                break
        if alone and abs(direction[j] * v[j]) <= HERMITE_ACCEPT * (abs(E[E_GLO]) + abs(E[E_GHI])):
            E[E_ITER] = 1.0
            if direction[j] * a[j] < 0.0:
                d = -v[j] / a[j]
                if E[E_LO] < s + d < E[E_HI]:
                    E[E_DELTA] = d
            return 0.0
    return crossing_next(v0, v, a, direction, stuck, s, E)


def shift_to_crossing(q, v, a, d):
    """q + d v and v + d a, each shape (n,): a segment's end moved by the crossing's correction ``d``
    (s) of :func:`crossing_accept`, written into ``q`` and ``v``."""
    for j in range(q.shape[0]):
        q[j] = q[j] + d * v[j]
        v[j] = v[j] + d * a[j]


if AVAILABLE:
    _earliest = numba.njit(cache=True)(_earliest)
    _bracket = numba.njit(cache=True, inline="always")(_bracket)
    _estimate = numba.njit(cache=True)(_estimate)
    _hermite_root = numba.njit(cache=True)(_hermite_root)
    crossing_start = numba.njit(cache=True)(crossing_start)
    crossing_next = numba.njit(cache=True)(crossing_next)
    crossing_accept = numba.njit(cache=True)(crossing_accept)
    shift_to_crossing = numba.njit(cache=True)(shift_to_crossing)
