"""Term-level identities: each derivative against its equation of design/controller.md."""
from __future__ import annotations

import numpy as np
import pytest

from adaptive_rb.terms import (BoundAdaptation, DeadzoneInverse, Feedback, FiniteTimeTerm, FrictionCompensator,
                               FunnelBoundary, FunnelCompensator, SlidingSurface, SwitchingTerm)

N = 3


def random_sig(rng, n=N, batch=(), scale=1.0, t=0.3, slope=None):
    slope = rng.uniform(1, 20, n) if slope is None else slope
    surf = SlidingSurface(n, slope)
    shape = tuple(batch) + (n,)
    q, v, qd, vd, ad = (rng.normal(scale=scale, size=shape) for _ in range(5))
    return surf(t, q, v, qd, vd, ad), (q, v, qd, vd, ad, surf.slope)


# ----------------------------------------------------------------- sliding
@pytest.mark.parametrize("seed", range(5))
def test_sliding_definitions(seed):
    rng = np.random.default_rng(seed)
    sig, (q, v, qd, vd, ad, lam) = random_sig(rng)
    np.testing.assert_array_equal(sig.e, q - qd)
    np.testing.assert_array_equal(sig.e_dot, v - vd)
    np.testing.assert_allclose(sig.v_r, vd - lam * (q - qd), rtol=0, atol=1e-14)
    np.testing.assert_allclose(sig.a_r, ad - lam * (v - vd), rtol=0, atol=1e-13)
    # s = q̇ − q̇_r = ė + Λ e, up to one rounding of magnitude ~|Λ e|
    np.testing.assert_allclose(sig.s, v - sig.v_r, rtol=0, atol=1e-13)
    np.testing.assert_array_equal(sig.v_d, vd)


# ------------------------------------------------------------------ bounds
@pytest.mark.parametrize("seed", range(10))
@pytest.mark.parametrize("regressor", ["global", "local"])
def test_bound_derivative_and_torque_match_eq25(seed, regressor):
    rng = np.random.default_rng(seed)
    sig, _ = random_sig(rng)
    gamma, sigma = rng.uniform(0.1, 3, (N, 4)), rng.uniform(0, 0.1, (N, 4))
    term = BoundAdaptation(N, gamma, sigma, regressor=regressor, sign="exact")
    K = rng.uniform(0, 2, (N, 4))
    for i in range(N):
        if regressor == "global":
            phi = np.array([np.linalg.norm(sig.a_r), np.linalg.norm(sig.v_r), 1, 1])
        else:
            phi = np.array([abs(sig.a_r[i]), abs(sig.v_r[i]), 1, 1])
        expected_dot = gamma[i] * (abs(sig.s[i]) * phi - sigma[i] * K[i])
        np.testing.assert_allclose(term.derivative(K, sig)[i], expected_dot, rtol=1e-12, atol=1e-14)
        # the term opposes s: −(K̂ᵀφ) sgn(s)
        np.testing.assert_allclose(term.torque(K, sig)[i], -(K[i] @ phi) * np.sign(sig.s[i]), rtol=1e-12)


def test_bound_tanh_sign_and_projection():
    rng = np.random.default_rng(1)
    sig, _ = random_sig(rng)
    term = BoundAdaptation(N, 1.0, 0.0, boundary_layer=0.05)
    K = np.ones((N, 4))
    phi = term.regressor_of(sig)
    np.testing.assert_allclose(term.torque(K, sig), -(K * phi).sum(-1) * np.tanh(sig.s / 0.05), rtol=1e-12)
    assert np.all(np.sign(term.torque(K, sig)) == -np.sign(sig.s))
    projected = term.project(np.array([[-1.0, 0.5, -0.0, 2.0]] * N))
    assert np.all(projected >= 0) and projected[0, 1] == 0.5 and projected[0, 3] == 2.0


def test_bound_leakage_bounds_estimate_under_persistent_excitation():
    # constant |s| and φ: K̂ → |s| φ / σ, never beyond it (Euler from 0 with γσ dt < 1)
    rng = np.random.default_rng(2)
    sig, _ = random_sig(rng)
    sigma = np.array([0.05, 0.1, 0.2, 0.5])
    term = BoundAdaptation(N, 2.0, sigma)
    K = term.initial()
    dt = 1e-2
    for _ in range(20000):
        K = term.project(K + dt * term.derivative(K, sig))
    limit = np.abs(sig.s)[:, None] * term.regressor_of(sig) / sigma
    assert np.all(K <= limit * (1 + 1e-9))
    np.testing.assert_allclose(K, limit, rtol=1e-3)
    # without leakage the same excitation grows without bound
    free = BoundAdaptation(N, 2.0, 0.0)
    K0 = free.initial()
    for _ in range(100):
        K0 = K0 + dt * free.derivative(K0, sig)
    np.testing.assert_allclose(K0, 100 * dt * 2.0 * np.abs(sig.s)[:, None] * free.regressor_of(sig), rtol=1e-9)


# ---------------------------------------------------------------- friction
def tustin(v, fc, fs, fv, vs):
    return (fc + (fs - fc) * np.exp(-(v / vs) ** 2)) * np.sign(v) + fv * v


@pytest.mark.parametrize("seed", range(10))
@pytest.mark.parametrize("velocity", ["measured", "desired"])
def test_friction_torque_is_tustin_and_derivative_matches_eq26_28(seed, velocity):
    rng = np.random.default_rng(seed)
    sig, _ = random_sig(rng, scale=0.05)
    vs = rng.uniform(0.01, 0.1, N)
    rate, leak = rng.uniform(0.1, 5, (N, 3)), rng.uniform(0, 0.1, (N, 3))
    term = FrictionCompensator(N, rate, leak, vs, velocity=velocity)
    theta = rng.uniform(0, 2, (N, 3))
    v = sig.v if velocity == "measured" else sig.v_d
    # θ̂ = [F_c, F_s, F_v] reproduces eq. (6)
    np.testing.assert_allclose(term.torque(theta, sig), tustin(v, *theta.T, vs), rtol=1e-12, atol=1e-14)
    E = np.exp(-(v / vs) ** 2)
    phi = np.stack([(1 - E) * np.sign(v), E * np.sign(v), v], axis=-1)
    expected = -rate * (sig.s[:, None] * phi + leak * theta)   # s, not |s|
    np.testing.assert_allclose(term.derivative(theta, sig), expected, rtol=1e-12, atol=1e-14)


def test_friction_sign_lowers_estimate_when_moving_too_fast():
    # s > 0 (faster than q̇_r) with v > 0: the friction feedforward must shrink
    term = FrictionCompensator(1, 1.0, 0.0, 0.01)
    surf = SlidingSurface(1, 1.0)
    sig = surf(0.0, np.zeros(1), np.array([0.5]), np.zeros(1), np.array([0.1]), np.zeros(1))
    assert sig.s[0] > 0
    d = term.derivative(np.ones((1, 3)), sig)
    assert d[0, 0] < 0 and d[0, 2] < 0 and d[0, 1] <= 0  # φ_s = E sgn(v) ≈ 0 at v ≫ v_s


def test_friction_projection_and_leakage_bound():
    rng = np.random.default_rng(3)
    sig, _ = random_sig(rng, scale=0.05)
    term = FrictionCompensator(N, 3.0, 0.2, 0.02)
    theta = term.initial()
    for _ in range(5000):
        theta = term.project(theta + 1e-2 * term.derivative(theta, sig))
        assert np.all(theta >= 0)
    phi = term.regressor_of(sig)
    # fixed point of the leaky law: θ̂ = max(−s φ / σ, 0)
    np.testing.assert_allclose(theta, np.maximum(-sig.s[:, None] * phi / 0.2, 0), rtol=1e-6, atol=1e-12)


# ---------------------------------------------------------------- deadzone
def deadzone(u, dr, dl):
    return np.where(u >= dr, u - dr, np.where(u <= dl, u - dl, 0.0))


@pytest.mark.parametrize("seed", range(10))
def test_deadzone_inverse_matches_eq3_and_derivative_eq29_30(seed):
    rng = np.random.default_rng(seed)
    sig, _ = random_sig(rng)
    rate, leak = rng.uniform(0.1, 5, (N, 2)), rng.uniform(0, 0.1, (N, 2))
    term = DeadzoneInverse(N, rate, leak)
    dr, dl = rng.uniform(0, 1, N), -rng.uniform(0, 1, N)
    est = np.stack([dr, dl], axis=-1)
    u_d = rng.normal(size=N)
    u = term.command(est, u_d)
    p = (u_d > 0).astype(float)
    np.testing.assert_allclose(u, (u_d + dr) * p + (u_d + dl) * (1 - p), rtol=1e-14)
    # with the true widths the inverse cancels the deadzone exactly
    np.testing.assert_allclose(deadzone(u, dr, dl), u_d, atol=1e-14)
    d = term.derivative(est, sig, term.side(u_d))  # p⁻: here the side of the same u_d
    np.testing.assert_allclose(d[:, 0], -rate[:, 0] * (sig.s * p + leak[:, 0] * dr), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(d[:, 1], -rate[:, 1] * (sig.s * (1 - p) + leak[:, 1] * dl), rtol=1e-12,
                               atol=1e-15)


def test_bound_upper_bound_is_a_box_projection():
    term = BoundAdaptation(2, 1.0, 0.0, upper_bound=[0.5, 1.0, np.inf, 2.0])
    est = np.array([[-1.0, 3.0, 1e9, 1.5], [0.7, 0.2, 5.0, 9.0]])
    np.testing.assert_array_equal(term.project(est), [[0.0, 1.0, 1e9, 1.5], [0.5, 0.2, 5.0, 2.0]])
    # the clip is non-expansive toward any K inside the box (the Lyapunov argument of the projection)
    rng = np.random.default_rng(0)
    for _ in range(50):
        k_true = rng.uniform(0, [0.5, 1.0, 10.0, 2.0], (2, 4))
        x = rng.normal(scale=3.0, size=(2, 4))
        assert np.linalg.norm(term.project(x) - k_true) <= np.linalg.norm(x - k_true) + 1e-15


def test_deadzone_width_limit_bounds_both_sides():
    term = DeadzoneInverse(2, 1.0, 0.0, width_limit=[[0.3, 0.2], [np.inf, 0.1]])
    projected = term.project(np.array([[0.5, -0.5], [7.0, -0.05]]))
    np.testing.assert_array_equal(projected, [[0.3, -0.2], [7.0, -0.05]])
    # a period-2 chatter of s with u_d = −Γ s opposing it (the H1 relay). Paired with the previous
    # command's side p⁻ (the command whose effect s_k shows) the update shrinks the width sum;
    # paired with the same step's p it would only grow, to the bound on the bounded joint.
    surf = SlidingSurface(2, 1.0)
    est = np.array([[0.2, -0.1], [2.0, -0.05]])
    same = est.copy()
    side = term.initial_side((), 2)
    for k in range(4000):
        s_sign = 1.0 if k % 2 else -1.0
        sig = surf(0.0, np.zeros(2), np.full(2, 0.05 * s_sign), np.zeros(2), np.zeros(2), np.zeros(2))
        est = term.step(est, sig, side, 1e-1)
        side = term.side(-sig.s)
        same = term.step(same, sig, term.side(-sig.s), 1e-1)
    np.testing.assert_allclose(est, [[0.0, 0.0], [0.0, 0.0]], atol=1e-12)  # widths shrink to 0: no relay drift
    np.testing.assert_allclose(same[0], [0.3, -0.2])  # the same-step pairing runs to the bound d̄ ...
    assert same[1, 0] > 10.0 and same[1, 1] == -0.1  # ... and grows without one (from 2.0: +0.005 a step)


def test_deadzone_sign_and_projection():
    term = DeadzoneInverse(1, 1.0, 0.0)
    surf = SlidingSurface(1, 1.0)
    # pushing forward (u_d > 0) but too fast (s > 0): the right width estimate shrinks
    sig = surf(0.0, np.zeros(1), np.array([0.2]), np.zeros(1), np.zeros(1), np.zeros(1))
    d = term.derivative(np.array([[0.5, -0.5]]), sig, np.array([1.0]))
    assert d[0, 0] < 0 and d[0, 1] == 0
    projected = term.project(np.array([[-0.1, 0.3], [0.2, -0.4]]))
    np.testing.assert_array_equal(projected, [[0.0, 0.0], [0.2, -0.4]])


# ------------------------------------------------------------------ funnel
def test_funnel_boundary_eq37():
    b = FunnelBoundary(2, final=[0.01, 0.02], decay_rate=[5.0, 1.0], initial=[0.2, 0.3])
    np.testing.assert_allclose(b(0.0), [0.2, 0.3])
    t = 0.7
    np.testing.assert_allclose(b(t), (np.array([0.19, 0.28]) * np.exp(-np.array([5.0, 1.0]) * t)
                                      + [0.01, 0.02]), rtol=1e-14)
    assert np.all(b(1e3) >= b.final)


def test_funnel_resolve_chooses_initial_above_s0():
    b = FunnelBoundary(3, final=0.01, decay_rate=1.0)
    s0 = np.array([0.0, 0.05, -0.3])
    r = b.resolve(s0)
    np.testing.assert_allclose(r.initial, [0.1, 0.1, 0.6])
    assert np.all(np.abs(s0) < r(0.0))
    assert np.all(r.initial > r.final)


@pytest.mark.parametrize("seed", range(10))
def test_funnel_inside_matches_eq35_42(seed):
    rng = np.random.default_rng(seed)
    b = FunnelBoundary(N, final=0.01, decay_rate=2.0, initial=5.0)
    rate, leak = rng.uniform(0.1, 5, N), rng.uniform(0, 0.1, N)
    term = FunnelCompensator(N, b, rate, leak)
    sig, _ = random_sig(rng, scale=0.1, t=0.1)
    F = b(sig.t)
    assert np.all(np.abs(sig.s) < F)
    rho = rng.uniform(0, 2, N)
    gap = F - np.abs(sig.s)
    np.testing.assert_allclose(term.torque(rho, sig), -rho * sig.s / gap, rtol=1e-12)
    np.testing.assert_allclose(term.derivative(rho, sig), rate * (sig.s ** 2 / gap - leak * rho), rtol=1e-12,
                               atol=1e-15)


def test_funnel_outside_is_off_and_frozen_and_finite():
    b = FunnelBoundary(4, final=0.01, decay_rate=1.0, initial=0.1)
    term = FunnelCompensator(4, b, 10.0, 0.1)
    surf = SlidingSurface(4, 1.0)
    F = b(0.0)[0]
    # exactly on, a hair inside, a hair outside, far outside
    s = np.array([F, F * (1 - 1e-15), F * (1 + 1e-15), -10 * F])
    z = np.zeros(4)
    sig = surf(0.0, z, s, z, z, z)
    rho = np.full(4, 2.0)
    inv_gap, outside = term.gap(sig)
    u = term.torque(rho, sig)
    d = term.derivative(rho, sig)
    assert np.all(np.isfinite(u)) and np.all(np.isfinite(d)) and np.all(np.isfinite(inv_gap))
    np.testing.assert_array_equal(outside, [True, True, True, True])  # gap ≤ 1e-12 ε_∞ counts as outside
    np.testing.assert_array_equal(u, 0.0)
    np.testing.assert_array_equal(d, 0.0)
    # just inside by a resolvable margin: large but finite push back toward 0
    sig = surf(0.0, z[:1], np.array([F * (1 - 1e-9)]), z[:1], z[:1], z[:1])
    one = FunnelCompensator(1, FunnelBoundary(1, 0.01, 1.0, 0.1), 10.0, 0.1)
    u1 = one.torque(np.array([2.0]), sig)
    assert np.isfinite(u1[0]) and u1[0] < -1e6


def test_funnel_floored_variant_stays_on_and_bounded():
    b = FunnelBoundary(2, final=0.01, decay_rate=1.0, initial=0.1)
    term = FunnelCompensator(2, b, 10.0, 0.0, gap_floor=0.5)
    surf = SlidingSurface(2, 1.0)
    z = np.zeros(2)
    sig = surf(0.0, z, np.array([0.5, -0.5]), z, z, z)
    rho = np.ones(2)
    u = term.torque(rho, sig)
    np.testing.assert_allclose(u, -rho * sig.s / (0.5 * 0.01))
    assert np.all(term.derivative(rho, sig) > 0)
    assert np.all(term.gap(sig)[1])


def test_funnel_projection():
    term = FunnelCompensator(2, FunnelBoundary(2, 0.01, 1.0, 0.1))
    np.testing.assert_array_equal(term.project(np.array([-1.0, 3.0])), [0.0, 3.0])


# --------------------------------------------------------- stateless terms
def test_feedback_finite_time_switching():
    rng = np.random.default_rng(4)
    sig, _ = random_sig(rng)
    np.testing.assert_allclose(Feedback(N, [1.0, 2.0, 3.0]).torque(sig), -np.array([1, 2, 3]) * sig.s)
    ft = FiniteTimeTerm(N, 0.7, 0.4, sign="exact")
    np.testing.assert_allclose(ft.torque(sig), -0.7 * np.abs(sig.s) ** 0.4 * np.sign(sig.s), rtol=1e-14)
    ft_tanh = FiniteTimeTerm(N, 0.7, 0.4, boundary_layer=0.1)
    np.testing.assert_allclose(ft_tanh.torque(sig), -0.7 * np.abs(sig.s) ** 0.4 * np.tanh(sig.s / 0.1),
                               rtol=1e-14)
    np.testing.assert_array_equal(SwitchingTerm(N, 2.0).torque(sig), -2.0 * np.sign(sig.s))


# ------------------------------------------------------------------ batches
def test_terms_broadcast_over_a_batch_row_by_row():
    rng = np.random.default_rng(5)
    B = 4
    sig, _ = random_sig(rng, batch=(B,), slope=np.array([3.0, 5.0, 7.0]))
    surf = SlidingSurface(N, [3.0, 5.0, 7.0])
    terms = [
        (BoundAdaptation(N, 1.3, 0.02), rng.uniform(0, 1, (B, N, 4))),
        (BoundAdaptation(N, 1.3, 0.02, regressor="local"), rng.uniform(0, 1, (B, N, 4))),
        (FrictionCompensator(N, 1.1, 0.01, 0.05), rng.uniform(0, 1, (B, N, 3))),
        (FunnelCompensator(N, FunnelBoundary(N, 0.01, 1.0, 5.0), 2.0, 0.1), rng.uniform(0, 1, (B, N))),
    ]
    for term, est in terms:
        u, d = term.torque(est, sig), term.derivative(est, sig)
        for b in range(B):
            row = surf(sig.t, sig.e[b] + 0, sig.v[b], 0 * sig.e[b], sig.v_d[b], sig.a_r[b])
            row = row._replace(e=sig.e[b], e_dot=sig.e_dot[b], s=sig.s[b], v_r=sig.v_r[b], a_r=sig.a_r[b])
            np.testing.assert_allclose(term.torque(est[b], row), u[b], rtol=1e-15, atol=0)
            np.testing.assert_allclose(term.derivative(est[b], row), d[b], rtol=1e-15, atol=0)


# -------------------------------------------------------------- validation
@pytest.mark.parametrize("build, match", [
    (lambda: SlidingSurface(2, [1.0, -1.0]), r"SlidingSurface\.slope must be > 0; got \[ 1\., -1\.\]"),
    (lambda: SlidingSurface(2, [1.0, 2.0, 3.0]), r"SlidingSurface\.slope must be a scalar or have shape \(2,\)"),
    (lambda: SlidingSurface(0), r"SlidingSurface\.n_joints must be an integer >= 1; got 0"),
    (lambda: Feedback(2, 0.0), r"Feedback\.feedback_gain must be > 0"),
    (lambda: FiniteTimeTerm(2, 1.0, 1.0), r"FiniteTimeTerm\.exponent must be in \(0, 1\); got \[1\., 1\.\]"),
    (lambda: FiniteTimeTerm(2, 1.0, 0.0), r"FiniteTimeTerm\.exponent must be in \(0, 1\)"),
    (lambda: FiniteTimeTerm(2, 1.0, 0.5, sign="smooth"), r"FiniteTimeTerm\.sign must be one of"),
    (lambda: BoundAdaptation(2, [1.0, 1.0, 1.0]), r"BoundAdaptation\.adaptation_rate must be a scalar or have "
                                                   r"shape \(2, 4\)"),
    (lambda: BoundAdaptation(2, 1.0, -0.1), r"BoundAdaptation\.leakage must be >= 0"),
    (lambda: BoundAdaptation(2, regressor="norm"), r"BoundAdaptation\.regressor must be one of"),
    (lambda: BoundAdaptation(2, boundary_layer=0.0), r"BoundAdaptation\.boundary_layer must be > 0"),
    (lambda: FrictionCompensator(2, stribeck_velocity=[0.001, 0.0]),
     r"FrictionCompensator\.stribeck_velocity must be > 0; got \[0\.001, 0\.   \]"),
    (lambda: FrictionCompensator(2, velocity="commanded"), r"FrictionCompensator\.velocity must be one of"),
    (lambda: DeadzoneInverse(2, initial_right=-0.1), r"DeadzoneInverse\.initial_right must be >= 0"),
    (lambda: DeadzoneInverse(2, initial_left=0.1), r"DeadzoneInverse\.initial_left must be <= 0"),
    (lambda: DeadzoneInverse(2, width_limit=0.0), r"DeadzoneInverse\.width_limit must be > 0 \(inf: no bound\)"),
    (lambda: DeadzoneInverse(2, width_limit=np.nan), r"DeadzoneInverse\.width_limit must be > 0"),
    (lambda: DeadzoneInverse(2, initial_right=0.5, width_limit=0.2),
     r"DeadzoneInverse\.initial_right must be within width_limit; got \|0\.5\| > 0\.2 at joint 0"),
    (lambda: BoundAdaptation(2, upper_bound=-1.0), r"BoundAdaptation\.upper_bound must be > 0 \(inf: no bound\)"),
    (lambda: BoundAdaptation(2, initial_estimate=1.0, upper_bound=[2.0, 2.0, 0.5, 2.0]),
     r"BoundAdaptation\.initial_estimate must be <= upper_bound; got 1 > 0\.5 at joint 0, column 2"),
    (lambda: FunnelBoundary(2, final=0.1, initial=0.1), r"FunnelBoundary\.initial must be > final"),
    (lambda: FunnelBoundary(2, final=0.0), r"FunnelBoundary\.final must be > 0"),
    (lambda: FunnelBoundary(2, decay_rate=-1.0), r"FunnelBoundary\.decay_rate must be > 0"),
    (lambda: FunnelCompensator(2, FunnelBoundary(3)), r"FunnelCompensator\.boundary must have n_joints = 2"),
    (lambda: FunnelCompensator(2, FunnelBoundary(2), gap_floor=2.0), r"FunnelCompensator\.gap_floor must be"),
    (lambda: FunnelCompensator(2, FunnelBoundary(2), initial_gain=-1.0),
     r"FunnelCompensator\.initial_gain must be >= 0"),
])
def test_bad_parameters_are_named(build, match):
    with pytest.raises(ValueError, match=match):
        build()


# ------------------------------------------------------ run-time slope bounds
@pytest.mark.parametrize("seed", range(5))
def test_robust_and_funnel_terms_are_bounded_at_run_time_whatever_the_regressor(seed):
    """−min(K̂·φ, L) sgn s and −min(ρ̂/gap, k̄) s: the bounds hold for any φ (a reference 100× faster) and
    any adapted ρ̂; below them the terms are the paper's, bit for bit."""
    rng = np.random.default_rng(seed)
    sig, _ = random_sig(rng, scale=100.0)  # |q̈_r|, |q̇_r| far above any design scale
    K = rng.uniform(0.5, 2.0, (N, 4))
    L = rng.uniform(0.1, 1.0, N)
    capped = BoundAdaptation(N, torque_limit=L, boundary_layer=0.01)
    free = BoundAdaptation(N, boundary_layer=0.01)
    u, u_free = capped.torque(K, sig), free.torque(K, sig)
    assert np.all(np.abs(u) <= L * (1 + 1e-15)), (u, L)
    assert np.all(np.abs(u_free) > L)  # the regressor is large enough that the bound acts
    np.testing.assert_array_equal(np.sign(u), np.sign(u_free))
    big = BoundAdaptation(N, torque_limit=1e12, boundary_layer=0.01)
    np.testing.assert_array_equal(big.torque(K, sig), u_free)
    b = FunnelBoundary(N, final=0.5, decay_rate=1.0, initial=1e7)  # every joint inside the funnel
    k_bar = rng.uniform(1.0, 5.0, N)
    fun = FunnelCompensator(N, b, 1.0, 0.0, gain_limit=k_bar)
    rho = rng.uniform(1e9, 1e10, N)  # an adapted gain: ρ̂/gap ≥ 100, far above the cap
    uu = fun.torque(rho, sig)
    assert np.all(np.abs(uu) <= k_bar * np.abs(sig.s) * (1 + 1e-15))
    np.testing.assert_allclose(uu, -k_bar * sig.s, rtol=1e-15)


def test_viscous_rate_is_normalized_above_its_speed_scale():
    """The viscous column's rate is Γ_f,v (v̄/v)² above v̄ (so Γ_f,v v² stays at Γ_f,v v̄²), unchanged below."""
    surf = SlidingSurface(2, 1.0)
    z = np.zeros(2)
    v = np.array([0.5, 8.0])  # below and 4× above v̄ = 2
    sig = surf(0.0, z, v, z, v, z)
    sig = sig._replace(s=np.array([0.3, -0.2]))
    est = np.full((2, 3), 0.5)
    norm = FrictionCompensator(2, 1.0, 0.0, velocity="desired", velocity_scale=2.0)
    free = FrictionCompensator(2, 1.0, 0.0, velocity="desired")
    d, d_free = norm.derivative(est, sig), free.derivative(est, sig)
    np.testing.assert_array_equal(d[:, :2], d_free[:, :2])
    np.testing.assert_allclose(d[:, 2], d_free[:, 2] * np.array([1.0, (2.0 / 8.0) ** 2]), rtol=1e-15)
    with pytest.raises(ValueError, match=r"FrictionCompensator.velocity_scale must be > 0 \(inf: no bound\)"):
        FrictionCompensator(2, velocity_scale=0.0)
