"""Hard stops (``Plant(joint_limits="stop", restitution=e)``) against event-driven references.

The references here share nothing with the plant's step but Pinocchio's M(q) and h(q, q̇): the
motion between contacts is ``solve_ivp`` (DOP853, rtol 1e-12) with terminal events on q_j = bound
and on the holding force of a held joint turning inward, and a multi-contact impact is Newton's
restitution law solved by enumerating every active set (not the plant's pivoting).
"""
from __future__ import annotations

import itertools

import numpy as np
import pinocchio as pin
import pytest
from scipy.integrate import solve_ivp

import adaptive_rb as ar
from adaptive_rb.plant import Plant, stop_impulse

PEND = """<?xml version="1.0"?><robot name="pend"><link name="world"/>
<joint name="th" type="revolute"><parent link="world"/><child link="p"/><axis xyz="0 1 0"/>
<limit lower="0.2" upper="1.5" effort="1e4" velocity="100"/></joint>
<link name="p"><inertial><origin xyz="0 0 -0.3"/><mass value="1.0"/>
<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link></robot>"""
#: the pendulum: J = 0.01 + 1.0·0.3² + armature 0.02 = 0.12 kg m², gravity torque m g l sin q, stop at 0.2 rad
J, MGL, LO = 0.12, 9.81 * 0.3, 0.2


def steps(plant, q0, v0, n_steps, h, tau=lambda t: 0.0):
    """``Plant.step`` (RK4) from (q0, v0), every step recorded: q, v, held, each shape (n_steps + 1, n)."""
    s = plant.initial_state(np.asarray(q0, float), np.asarray(v0, float))
    Q, V, H = [s.q], [s.v], [s.stuck]
    for k in range(n_steps):
        s, _ = plant.step(s, np.broadcast_to(np.asarray(tau(k * h), float), s.q.shape).copy(), h, "rk4")
        Q.append(s.q), V.append(s.v), H.append(s.stuck)
    return np.array(Q), np.array(V), np.array(H)


def _enumerate(A, w, c, active):
    """λ ≥ 0 on ``active`` with w⁺ = c where λ > 0 and w⁺ ≤ c elsewhere on it, by trying every
    active set; the unique solution."""
    idx = np.flatnonzero(active)
    found = []
    for r in range(len(idx) + 1):
        for S in itertools.combinations(idx.tolist(), r):
            S = list(S)
            lam = np.zeros(len(w))
            if S:
                lam[S] = np.linalg.solve(A[np.ix_(S, S)], w[S] - c[S])
            w_new = w - A @ lam
            if np.all(lam >= -1e-12) and np.all(w_new[idx] <= c[idx] + 1e-12):
                found.append(lam)
    assert len(found) >= 1
    return found[0]


def lcp_by_enumeration(minv, v, at, outward, e):
    """Newton's multi-contact restitution, enumerated: the contacts approaching or resting
    (w⁻ ≥ 0) with w⁺ = −e w⁻ where pushed, then, if a separating one was turned outward, a plastic
    pass over all. Returns q̇ after the impact."""
    A = outward[:, None] * minv[np.ix_(at, at)] * outward[None, :]
    w = outward * v[at]
    lam = _enumerate(A, w, -e * np.maximum(w, 0.0), w >= 0.0)
    v = v - minv[:, at] @ (outward * lam)
    w = outward * v[at]
    if np.any(w > 1e-12):
        v = v - minv[:, at] @ (outward * _enumerate(A, w, np.zeros(len(at)), np.ones(len(at), bool)))
    return v


def event_driven_arm(robot, q0, v0, e, t_end, t_grid, rest_speed=1e-6):
    """Event-driven solution of the unactuated robot on its stops (tau = 0): q at ``t_grid``.

    Held joints (q̈_H = 0, the stops' force f_H = −h_H − M_HF q̈_F) are released when f_H turns
    inward; a joint reaching its stop is resolved with every held joint by
    :func:`lcp_by_enumeration`; a contact left with an inward speed below ``rest_speed`` rad/s
    (the tail of a Zeno sequence: it would rise r²/2q̈ ~ 1e-13 rad) rests.
    """
    model, data = robot.model, robot.model.createData()
    lo, hi = robot.limits.lower, robot.limits.upper
    n = model.nv
    t, q, v = 0.0, np.array(q0, float), np.array(v0, float)
    held = np.zeros(n, bool)
    out = np.full((len(t_grid), n), np.nan)

    def accel(q, v, held):
        M = robot.mass_matrix(q)
        f = -pin.nonLinearEffects(model, data, q, np.where(held, 0.0, v))
        a = np.zeros(n)
        F, H = np.flatnonzero(~held), np.flatnonzero(held)
        if F.size:
            a[F] = np.linalg.solve(M[np.ix_(F, F)], f[F])
        return a, f[H] - M[np.ix_(H, F)] @ a[F]

    def outward_of(q):
        return np.where(q >= hi, 1.0, -1.0)

    def release(q, held):
        while held.any():
            _, f = accel(q, np.zeros(n), held)
            pull = -outward_of(q)[held] * f
            if pull.max() <= 0.0:
                break
            held = held.copy()
            held[np.flatnonzero(held)[int(np.argmax(pull))]] = False
        return held

    for _ in range(10_000):
        held = release(q, held)
        events = []
        for j in range(n):
            if held[j]:
                k = int(np.flatnonzero(held).tolist().index(j))
                def ev(tt, y, k=k, j=j, H=held.copy()):  # the pull the stop would need, rising through 0
                    return -outward_of(y[:n])[j] * accel(y[:n], y[n:], H)[1][k]
                ev.direction = 1.0
            else:
                for bound, d in ((hi[j], 1.0), (lo[j], -1.0)):
                    ev2 = lambda tt, y, j=j, b=bound: y[j] - b
                    ev2.terminal, ev2.direction = True, d
                    events.append(ev2)
                continue
            ev.terminal = True
            events.append(ev)
        H = held.copy()
        # a joint leaving the stop it is on: steps of at most a quarter of its flight 2r/|q̈|, or
        # the first step could pass its landing and bracket the take-off as the root
        a0 = accel(q, v, H)[0]
        leaving = ~H & ((q >= hi) | (q <= lo)) & (v != 0.0) & (a0 != 0.0)
        max_step = 0.5 * np.min(np.abs(v[leaving] / a0[leaving])) if leaving.any() else np.inf
        sol = solve_ivp(lambda tt, y: np.concatenate([np.where(H, 0.0, y[n:]), accel(y[:n], y[n:], H)[0]]),
                        (t, t_end), np.concatenate([q, v]), method="DOP853", rtol=1e-12, atol=1e-14,
                        events=events, dense_output=True, max_step=max_step)
        t1 = sol.t[-1]
        sel = (t_grid >= t) & (t_grid <= t1)
        if sel.any() and t1 > t:
            out[sel] = sol.sol(t_grid[sel])[:n].T
        if sol.status != 1:
            break
        t, y = t1, sol.y[:, -1]
        q, v = y[:n].copy(), np.where(held, 0.0, y[n:])
        at_stop = ~held & ((q >= hi - 1e-12) & (v > 0) | (q <= lo + 1e-12) & (v < 0))
        if at_stop.any():  # an impact: every joint on a stop, held ones included
            q = np.clip(q, lo, hi)
            q[at_stop] = np.where(v[at_stop] > 0, hi, lo)[at_stop]
            on = held | at_stop
            at = np.flatnonzero(on)
            v = lcp_by_enumeration(np.linalg.inv(robot.mass_matrix(q)), v, at, outward_of(q)[at], e)
            w = outward_of(q)[at] * v[at]
            rest = w >= -rest_speed
            v[at[rest]] = 0.0
            held = np.zeros(n, bool)
            held[at[rest]] = True
    sel = t_grid > t  # at rest from t on
    out[sel] = q
    return out


@pytest.fixture(scope="module")
def arm():
    return ar.load_robot("two_link_arm")


# ------------------------------------------------------------------ the impulse
@pytest.mark.parametrize("seed", range(10))
def test_simultaneous_impulse_is_newtons_law_and_never_adds_energy(arm, seed):
    """:func:`stop_impulse` (Murty's pivoting) against the enumeration of every active set, at
    random configurations and velocities with both joints on a stop (either one resting, w⁻ = 0):
    the same q̇ to 1e-12 (round-off of a 2×2 solve), exactly −e·w⁻ on a lone rebound, exactly 0 on a
    resting contact, and the kinetic energy never rises (to 1e-15 of it)."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-2.0, 2.0, 2)
    minv = np.linalg.inv(arm.mass_matrix(q))
    for e in (0.0, 0.5, 1.0):
        v = rng.uniform(-3.0, 3.0, 2)
        v[rng.integers(2)] = 0.0 if seed % 2 else v[0]  # a resting contact on even seeds
        outward = np.sign(rng.uniform(-1, 1, 2))
        v_new, rest = stop_impulse(minv, v, np.arange(2), outward, np.full(2, e))
        np.testing.assert_allclose(v_new, lcp_by_enumeration(minv, v, np.arange(2), outward, e), atol=1e-12)
        w, w_new = outward * v, outward * v_new
        assert np.all(w_new <= 1e-12)  # nothing leaves through its stop
        assert np.all(v_new[rest] == 0.0)
        M = np.linalg.inv(minv)
        assert 0.5 * v_new @ M @ v_new <= 0.5 * v @ M @ v * (1 + 1e-15)
        if e == 0.0:
            assert np.all(rest | (w_new < 0.0))  # plastic: at rest, or leaving


@pytest.mark.parametrize("seed", range(40))
def test_simultaneous_impulse_on_many_contacts_is_the_unique_complementarity_solution(seed):
    """Four of six joints on stops (random SPD M, random velocities: approaching, resting or
    separating), e random in [0, 1]: Murty's pivoting gives the solution the enumeration of every
    active set finds (to 1e-10 relative: solves of 4×4 blocks), the kinetic energy never rises (plain
    Newton over every contact, separating ones included, gained up to 6× on such draws), and a
    resting contact given as ``settle`` ends at rest, the energy still not rising."""
    rng = np.random.default_rng(100 + seed)
    L = rng.normal(size=(6, 6))
    M = L @ L.T + 0.5 * np.eye(6)
    minv = np.linalg.inv(M)
    v = rng.uniform(-2.0, 2.0, 6)
    at = np.sort(rng.choice(6, 4, replace=False))
    v[at[rng.random(4) < 0.3]] = 0.0
    outward = np.sign(rng.uniform(-1, 1, 4))
    e = float(rng.uniform(0.0, 1.0))
    v_new, rest = stop_impulse(minv, v, at, outward, np.full(4, e))
    ref = lcp_by_enumeration(minv, v, at, outward, e)
    np.testing.assert_allclose(v_new, ref, atol=1e-10 * max(1.0, np.abs(v).max()))
    assert 0.5 * v_new @ M @ v_new <= 0.5 * v @ M @ v * (1 + 1e-14)
    settle = np.zeros(4, bool)
    settle[0] = True
    v[at[0]] = 0.0  # settled while resting: held at w⁺ = 0 whichever way the others push it
    v_set, rest_set = stop_impulse(minv, v, at, outward, np.full(4, e), settle)
    assert rest_set[0] and v_set[at[0]] == 0.0 and np.all(outward * v_set[at] <= 1e-12)
    assert 0.5 * v_set @ M @ v_set <= 0.5 * v @ M @ v * (1 + 1e-14)


def test_lone_impact_rebounds_at_minus_e_with_the_contact_energy_loss(arm):
    """One joint on its stop: q̇_j⁺ = −e q̇_j exactly, the momentum conjugate to the other joint
    (M q̇)_0 unchanged, and the energy lost (1 − e²)/2 · q̇_j² / (M⁻¹)_jj (to 1e-15 J)."""
    q, v = np.array([0.3, 2.5]), np.array([0.7, 1.5])
    M = arm.mass_matrix(q)
    minv = np.linalg.inv(M)
    for e in (0.0, 0.5, 1.0):
        v_new, rest = stop_impulse(minv, v, np.array([1]), np.array([1.0]), np.array([e]))
        assert v_new[1] == -e * v[1] and bool(rest[0]) == (e == 0.0)
        assert abs((M @ v_new)[0] - (M @ v)[0]) < 1e-14
        loss = 0.5 * v @ M @ v - 0.5 * v_new @ M @ v_new
        assert abs(loss - 0.5 * (1 - e ** 2) * v[1] ** 2 / minv[1, 1]) < 1e-15


# -------------------------------------------------- (a) a held joint and another's impact
def test_a_held_joint_knocked_off_its_stop_swings_and_the_arm_matches_the_event_driven_solution(arm):
    """The unactuated arm from q = (1.2, 2.2), v = (2.0, 2.5), e = 0: the elbow lands on its 2.5 rad
    stop at 0.083 s and is held; the shoulder lands on 1.5708 at 0.192 s and its impulse pulls the
    elbow off its stop (v ≈ −0.49 rad/s). The elbow must swing off and fall back, not stay flagged
    held with v ≠ 0 and freeze the arm (the defect: frozen at (1.5708, 2.5) with v = (0, −0.512)).

    Against the event-driven reference on the 1 ms grid: until 0.24 s (two impacts, the elbow's
    flight off its stop) max |Δq| is measured 2.0e-12 rad, bound 1e-10; over the whole second,
    with the settling tail where the plant rests up to a step early (the skipped bounces rise at
    most α h²/8, α ≤ 22 rad/s² the pressing acceleration here: 2.7e-6 rad), measured 1.5e-6 rad,
    bound 5e-6. Both joints end held on their stops, v = 0; a held joint has v = 0 at every step."""
    h, T = 1e-3, 1.0
    plant = Plant(arm, joint_limits="stop", restitution=0.0)
    Q, V, H = steps(plant, [1.2, 2.2], [2.0, 2.5], int(round(T / h)), h)
    assert np.all(V[H] == 0.0)
    t = np.arange(len(Q)) * h
    ref = event_driven_arm(arm, [1.2, 2.2], [2.0, 2.5], 0.0, T, t)
    err = np.abs(Q - ref).max(axis=1)
    assert err[t < 0.24].max() < 1e-10, err[t < 0.24].max()
    assert err.max() < 5e-6, err.max()
    assert H[83, 1] and not H[83, 0]  # the elbow held first
    after = t > 0.193
    assert Q[after, 1].min() < 2.5 - 1e-3  # the elbow left its stop
    assert H[-1].all() and np.array_equal(Q[-1], arm.limits.upper) and np.all(V[-1] == 0.0)  # and came back to rest


# ------------------------------------------------------- (b) resting contact with 0 < e < 1
def pendulum_rest_time(e, q0=1.0):
    """Event-driven pendulum dropped from q0 onto its stop LO: the first impact and the time the
    bounces e^k v sum to rest (to |v| < 1e-9, then the closed-form remainder of a constant force).

    Each flight's steps are capped at a quarter of its estimated length 2v/α (α = m g l sin LO / J):
    a first step past the landing would bracket the root at the take-off instead and end the flight
    at once (the take-off is on the stop too)."""
    alpha = MGL * np.sin(LO) / J
    t, q, v = 0.0, q0, 0.0
    first = None
    while True:
        def hit(tt, y):
            return y[0] - LO
        hit.terminal, hit.direction = True, -1
        sol = solve_ivp(lambda tt, y: [y[1], -MGL * np.sin(y[0]) / J], (t, t + 10.0), [q, v], method="DOP853",
                        rtol=1e-13, atol=1e-15, events=hit, max_step=0.5 * v / alpha if v > 0 else np.inf)
        t, vin = float(sol.t_events[0][0]), float(sol.y_events[0][0][1])
        first = first or (t, vin)
        q, v = LO, -e * vin
        if abs(v) < 1e-9:
            return first, t + 2 * abs(v) * J / (MGL * np.sin(LO)) / (1 - e)


@pytest.mark.parametrize("e", [0.5, 0.2, 0.8, pytest.param(0.9, marks=pytest.mark.slow)])
def test_a_pressed_joint_bouncing_with_restitution_comes_to_rest_and_never_gains_energy(e):
    """The pendulum dropped from 1 rad onto its 0.2 rad stop under gravity, no input: the
    event-driven bounces sum to rest at t* (1.5811 s for e = 0.5, 0.6972 s for 0.2, 4.8842 s for 0.8,
    10.3389 s for 0.9). The plant (1 ms) must hold the
    joint from within [t* − max(3h, h/(1 − e)), t* + h] (it rests when the remaining bounces fit in a step; when a
    step's event budget runs out first it may rest up to h/(1 − e) early: measured 0.2, 0.1, 1.2 and
    2.9 steps early for e = 0.2, 0.5, 0.8, 0.9), then keep q = 0.2, v = 0
    exactly until t_push; the energy ½Jq̇² − m g l cos q must not rise on any step by more than 1e-11 J (RK4's
    per-step error on this swing is ~1e-13 J; the defect rose by ~1e-6 J a step), and an inward
    torque of 1.2× the gravity torque from t_push releases it on the first step."""
    h = 1e-3
    (t_first, _), t_rest = pendulum_rest_time(e)
    plant = Plant(ar.load_robot(PEND, armature=[0.02]), joint_limits="stop", restitution=e)
    t_push = np.ceil(t_rest) + 0.5
    n = int(round((t_push + 0.1) / h))
    push = 1.2 * MGL * np.sin(LO)
    Q, V, H = steps(plant, [1.0], [0.0], n, h, tau=lambda t: push if t >= t_push - 1e-12 else 0.0)
    t = np.arange(n + 1) * h
    before = t <= t_push
    held = np.flatnonzero(H[:, 0] & before)
    early = max(3 * h, h / (1 - e))  # the documented bound when the event budget ends the bounces
    assert held.size and t_rest - early <= t[held[0]] <= t_rest + h, (t[held[0]] if held.size else None, t_rest)
    k0, k3 = held[0], int(round(t_push / h))
    assert np.all(H[k0:k3 + 1, 0]) and np.all(Q[k0:k3 + 1, 0] == LO) and np.all(V[k0:k3 + 1, 0] == 0.0)
    assert not H[k3 + 1, 0] and V[k3 + 1, 0] > 0.0  # released by the inward torque
    E = 0.5 * J * V[:, 0] ** 2 - MGL * np.cos(Q[:, 0])
    rise = np.diff(E[before])
    assert rise.max() < 1e-11, rise.max()
    assert np.all(Q[:, 0] >= LO)
    assert t[np.argmax(np.diff(np.sign(V[:, 0])) > 0)] == pytest.approx(t_first, abs=h)


def test_bounces_on_a_stop_converge_at_rk4s_order():
    """The pendulum's first 0.9 s with e = 0.5 (two impacts, the second with the plant's located
    contact and rebound) against the event-driven flights on the grid: halving h (4, 2, 1 ms) cuts
    max |Δq| by more than 2^3.5 (measured 1.8e-9, 1.1e-10, 7.0e-12 rad: 3.98, 4.02)."""
    e, T = 0.5, 0.9
    plant = Plant(ar.load_robot(PEND, armature=[0.02]), joint_limits="stop", restitution=e)
    errs = []
    for h in (4e-3, 2e-3, 1e-3):
        n = int(round(T / h))
        Q, _, _ = steps(plant, [1.0], [0.0], n, h)
        t = np.arange(n + 1) * h
        ref = np.empty(n + 1)
        t0, q0, v0 = 0.0, 1.0, 0.0
        while True:
            def hit(tt, y):
                return y[0] - LO
            hit.terminal, hit.direction = True, -1
            sol = solve_ivp(lambda tt, y: [y[1], -MGL * np.sin(y[0]) / J], (t0, T + h), [q0, v0], method="DOP853",
                            rtol=1e-13, atol=1e-15, events=hit, dense_output=True)
            t1 = float(sol.t[-1])
            sel = (t >= t0) & (t <= t1)
            ref[sel] = sol.sol(t[sel])[0]
            if sol.status != 1:
                break
            t0, q0, v0 = t1, LO, -e * float(sol.y_events[0][0][1])
        errs.append(np.abs(Q[:, 0] - ref).max())
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all(ratios > 2 ** 3.5), (errs, np.log2(ratios))


@pytest.mark.parametrize("e", [0.5, 0.0])
def test_the_arm_bouncing_on_its_stops_never_gains_energy(arm, e):
    """The unactuated arm (no friction) from q = (1.2, 2.2), v = (2.0, 2.5), 3 s at 1 ms: the defect
    raised the energy on 550 of 5000 steps by up to 2.3e-6 J (e = 0.5). On every step the stops
    change (the step differs from the same step without stops) the energy may not rise by more
    than 1e-13 J (measured ≤ 1.8e-15 J, round-off of E ≈ 5 J); on the others it is RK4's own
    drift (measured ≤ 1.9e-10 J a step at the elbow's 24 rad/s; bound 1e-9 J)."""
    h = 1e-3
    plant, free = Plant(arm, joint_limits="stop", restitution=e), Plant(arm)
    s = plant.initial_state(np.array([1.2, 2.2]), np.array([2.0, 2.5]))
    E = [arm.energy(s.q, s.v)]
    on_stops = []
    for _ in range(3000):
        f, _ = free.step(free.initial_state(s.q, s.v), np.zeros(2), h)
        s, _ = plant.step(s, np.zeros(2), h)
        assert np.all(s.v[s.stuck] == 0.0) and np.all((s.q >= arm.limits.lower) & (s.q <= arm.limits.upper))
        E.append(arm.energy(s.q, s.v))
        on_stops.append(not (np.array_equal(f.q, s.q) and np.array_equal(f.v, s.v)))
    rise, on_stops = np.diff(E), np.array(on_stops)
    assert on_stops.sum() > 100  # many steps on the stops
    assert rise[on_stops].max() < 1e-13, rise[on_stops].max()
    assert rise.max() < 1e-9, rise.max()
    assert E[-1] < E[0] - 0.1  # the impacts dissipate (measured 0.56 J at e = 0, 9.3 J at e = 0.5)


# ------------------------------------------------------------------- the loops
def test_every_loop_either_runs_the_stops_or_refuses_them_by_name(arm):
    """``simulate`` runs a plant with stops in its Python loop, which is ``Plant.step`` itself (bit
    for bit), and so does the batch, run by run; the compiled loop and the unmodelled drive do not
    implement stops and refuse them, naming the setting."""
    plant = Plant(arm, joint_limits="stop", restitution=0.5)

    class Zero:
        n_joints, dt, diagnostics = 2, 1e-3, {}

        def reset(self):
            pass

        def update(self, t, q, v, ref):
            return np.zeros(2)

    res = ar.simulate(plant, Zero(), ar.reference.Hold([1.2, 2.2]), 0.5, v0=[2.0, 2.5], substeps=2)
    Q, V, _ = steps(plant, [1.2, 2.2], [2.0, 2.5], 1000, 5e-4)
    np.testing.assert_array_equal(res.q, Q[:-1:2])
    np.testing.assert_array_equal(res.v, V[:-1:2])
    with pytest.raises(ValueError, match="the compiled loop .* does not run Plant.joint_limits .*stage 'stops'"):
        ar.simulate(plant, Zero(), ar.reference.Hold([0.0, 0.0]), 0.1, compiled=True)
    from adaptive_rb.batch import BatchPlant, simulate_batch

    class Zeros(Zero):
        def reset(self, batch=None):
            pass

        def update(self, t, q, v, ref):
            return np.zeros(np.shape(q))
    batch = simulate_batch(BatchPlant.from_plants([plant, plant]), Zeros(), ar.reference.Hold([1.2, 2.2]), 0.5,
                           q0=[1.2, 2.2], v0=[2.0, 2.5], substeps=2, record=True)
    for k in range(2):  # Plant.step itself, run by run
        np.testing.assert_array_equal(batch.trace["q"][:, k], res.q)
    from adaptive_rb.plant.transmission import InputDelay
    with pytest.raises(ValueError, match="need joint_limits='none'"):
        Plant(arm, joint_limits="stop", delay=InputDelay(1e-3, 1e-3, 2))
