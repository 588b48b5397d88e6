"""Slotine–Li passivity-based adaptive control: the regressors, base parameters, physical consistency,
the Lyapunov function along a closed loop (and its failure with Cᵀ), payload estimation."""
import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import adaptive_rb as ar
from adaptive_rb import regressor as R
from adaptive_rb.controllers import check_controller, make_controller
from adaptive_rb.controllers._inputs import frozen
from adaptive_rb.controllers._passivity_gains import parameter_rate_scale
from adaptive_rb.controllers.passivity import (PassivityAdaptiveController, PassivityRobustAdaptiveController,
                                               natural_step)
from adaptive_rb.payload import payload_parameters, with_payload
from adaptive_rb.reference import MultiSine, Reference, Sinusoid
from conftest import cached_robot
from test_model import MODEL_PARAMS, robot_of



def _tol(x):
    # Pinocchio's regressor and RNEA are the same recursions in another order: round-off ~1e-15
    # relative to the torque scale; 1e-9 leaves room for the 15-dof arms.
    return 1e-9 * (1.0 + np.abs(x).max())


# ------------------------------------------------------------- regressors
@pytest.mark.parametrize("name", MODEL_PARAMS)  # the paper's robots and every example robot (slow beyond FAST_MODELS)
def test_regressor_times_parameters_is_rnea(name):
    robot = robot_of(name)
    theta = R.inertial_parameters(robot)
    assert theta.shape == (10 * robot.nv,)
    for seed in range(3):
        rng = np.random.default_rng(seed)
        q, v = robot.random_state(rng)
        a = rng.normal(size=robot.nv)
        Y = R.regressor(robot, q, v, a)
        tau = robot.inverse_dynamics(q, v, a) - robot.armature * a  # armature is outside θ
        np.testing.assert_allclose(Y @ theta, tau, atol=_tol(tau))


@pytest.mark.parametrize("name", MODEL_PARAMS)  # the paper's robots and every example robot (slow beyond FAST_MODELS)
def test_reference_regressor_is_m_ar_plus_c_vr_plus_g(name):
    """Y(q, q̇, q̇_r, q̈_r) θ = M q̈_r + C(q, q̇) q̇_r + G with Pinocchio's crba and Coriolis matrix.

    The polarisation identity needs C(q, v) w = C(q, w) v; RNEA(q, q̇, q̈_r) would give C q̇ instead."""
    robot = robot_of(name)
    theta = R.inertial_parameters(robot)
    for seed in range(3):
        rng = np.random.default_rng(100 + seed)
        q, v = robot.random_state(rng)
        v_r, a_r = rng.normal(size=robot.nv), rng.normal(size=robot.nv)
        M = robot.mass_matrix(q) - np.diag(robot.armature)
        want = M @ a_r + robot.coriolis_matrix(q, v) @ v_r + robot.gravity(q)
        Y = R.reference_regressor(robot, q, v, v_r, a_r)
        np.testing.assert_allclose(Y @ theta, want, atol=_tol(want))
        np.testing.assert_allclose(R.reference_regressor(robot, q, v, v, a_r), R.regressor(robot, q, v, a_r),
                                   atol=1e-10 * (1 + np.abs(Y).max()))
        naive = robot.inverse_dynamics(q, v, a_r) - robot.armature * a_r  # C q̇, not C q̇_r
        assert np.abs(naive - want).max() > 1e-6 * (1 + np.abs(want).max()) or robot.nv == 1 or \
            np.allclose(robot.coriolis_matrix(q, v), 0)


def test_reference_regressor_is_linear_in_any_parameters(two_link_arm):
    """Y_r θ' = M' q̈_r + C' q̇_r + G' for a model with other inertias (the regressor does not depend on θ)."""
    rng = np.random.default_rng(3)
    other = with_payload(two_link_arm, 0.7, [0.1, 0.02, -0.03], [1e-3, 1e-4, 2e-3, 0, 0, 1.5e-3])
    q, v = two_link_arm.random_state(rng)
    v_r, a_r = rng.normal(size=2), rng.normal(size=2)
    Y = R.reference_regressor(two_link_arm, q, v, v_r, a_r)
    M = other.mass_matrix(q) - np.diag(other.armature)
    want = M @ a_r + other.coriolis_matrix(q, v) @ v_r + other.gravity(q)
    np.testing.assert_allclose(Y @ R.inertial_parameters(other), want, atol=1e-12)


def test_regressor_refuses_bad_states(two_link_arm):
    with pytest.raises(ValueError, match=r"v must have shape \(2,\) for 'two_link_arm'; got \(3,\)"):
        R.regressor(two_link_arm, [0, 0], [0, 0, 0], [0, 0])
    with pytest.raises(ValueError, match="a_r is not finite at joint 1 .'elbow'."):
        R.reference_regressor(two_link_arm, [0, 0], [0, 0], [0, 0], [0, np.nan])


@pytest.mark.parametrize("name", ["two_link_arm", pytest.param("panda", marks=pytest.mark.slow), "ur5"])
def test_base_parameters_reproduce_the_torques(name):
    """Y θ = Y_b θ_b at states the QR never saw, and a direction of the null space moves no torque."""
    robot = robot_of(name)
    bp = R.base_parameters(robot, samples=60, seed=1)
    p = 10 * robot.nv
    assert 0 < bp.rank < p and bp.independent.size + bp.dependent.size == p
    theta = R.inertial_parameters(robot)
    null = np.zeros(p)
    null[bp.dependent[0]] = 1.0
    null[bp.independent] = -bp.regrouping[:, 0]
    for seed in range(5):
        rng = np.random.default_rng(1000 + seed)
        q, v = robot.random_state(rng)
        Y = R.regressor(robot, q, v, rng.normal(size=robot.nv))
        np.testing.assert_allclose(bp.columns(Y) @ bp.project(theta), Y @ theta, atol=1e-8 * (1 + np.abs(Y @ theta).max()))
        assert np.abs(Y @ null).max() < 1e-8 * (1 + np.abs(Y).max())
    np.testing.assert_allclose(bp.project(theta + 5.0 * null), bp.project(theta), atol=1e-9)


def test_base_parameters_refuses_too_few_samples(two_link_arm):
    with pytest.raises(ValueError, match="base_parameters.samples = 2 gives 4 rows for 20 parameters"):
        R.base_parameters(two_link_arm, samples=2)
    with pytest.raises(ValueError, match="must be an integer >= 1; got 0"):
        R.base_parameters(two_link_arm, samples=0)


def test_last_panda_body_is_identifiable_alone():
    """The payload block: with the arm known, all 10 parameters of the last body are identifiable
    (its mass alone is not among the arm's base parameters)."""
    robot = robot_of("panda")
    bp = R.base_parameters(robot, samples=60)
    assert "panda_joint7.m" not in bp.names
    rng = np.random.default_rng(0)
    W = np.vstack([R.regressor(robot, *robot.random_state(rng), rng.normal(size=7))[:, 60:] for _ in range(40)])
    sv = np.linalg.svd(W / np.linalg.norm(W, axis=0), compute_uv=False)
    assert sv[-1] > 1e-2 * sv[0]


# --------------------------------------------------- physical consistency
def test_pseudo_inertia_round_trip_and_consistency():
    robot = robot_of("panda")
    theta = R.inertial_parameters(robot)
    J = R.pseudo_inertia(theta)
    np.testing.assert_allclose(R.parameters_from_pseudo_inertia(J), theta, atol=1e-15)
    assert R.is_physically_consistent(theta).all()
    bad = theta.copy()
    bad[60] = -0.1  # negative mass of the last body
    assert R.is_physically_consistent(bad).tolist() == [True] * 6 + [False]
    thin = theta.copy()
    thin[64] = 10.0  # I_xx > I_yy + I_zz: no mass distribution has it
    assert not R.is_physically_consistent(thin)[6]


def test_log_det_divergence_and_hessian():
    robot = robot_of("two_link_arm")
    theta = R.inertial_parameters(robot)
    other = R.inertial_parameters(with_payload(robot, 0.5, [0.05, 0, 0]))
    np.testing.assert_allclose(R.log_det_divergence(theta, theta), 0.0, atol=1e-12)
    assert np.all(R.log_det_divergence(other, theta) >= -1e-12) and R.log_det_divergence(other, theta)[1] > 1e-3
    # ∇²ψ[δ1, δ2] = tr(J⁻¹ δJ1 J⁻¹ δJ2), the defining identity
    H = R.log_det_hessian(theta)
    rng = np.random.default_rng(0)
    d1, d2 = rng.normal(size=10), rng.normal(size=10)
    Jinv = np.linalg.inv(R.pseudo_inertia(theta))[1]
    dJ1, dJ2 = ((R.PSEUDO_INERTIA_MAP @ d).reshape(4, 4) for d in (d1, d2))
    assert d1 @ H[1] @ d2 == pytest.approx(np.trace(Jinv @ dJ1 @ Jinv @ dJ2), rel=1e-10)


def test_natural_step_is_the_natural_gradient_and_stays_consistent():
    robot = robot_of("two_link_arm")
    theta = R.inertial_parameters(robot).reshape(2, 10)
    Jinv = np.linalg.inv(R.pseudo_inertia(theta.ravel()))
    g = np.random.default_rng(1).normal(size=(2, 10))
    out_t, out_J = np.empty_like(theta), np.empty_like(Jinv)
    c = 1e-7
    # the rates read-only, as the controller holds them (frozen): the kernel the controller runs, not a
    # compilation of its own for a writable array
    h = natural_step(theta, Jinv, g, frozen(np.array([c, 0.0])), R.PSEUDO_INERTIA_DUAL, out_t, out_J)
    assert h == 0
    P = np.linalg.inv(R.log_det_hessian(theta.ravel())[0])
    # mirror step = θ − c P g + O(c²)
    np.testing.assert_allclose(out_t[0], theta[0] - c * P @ g[0], atol=1e-3 * c * np.abs(P @ g[0]).max())
    np.testing.assert_array_equal(out_t[1], theta[1])  # rate 0: frozen
    # a huge step is halved until the estimate stays physically consistent
    h = natural_step(theta, Jinv, 1e6 * g, frozen(np.array([1.0, 1.0])), R.PSEUDO_INERTIA_DUAL, out_t, out_J)
    assert h > 0
    assert R.is_physically_consistent(out_t.ravel()).all()


# ------------------------------------------------ the Lyapunov function
def _closed_loop(plant_robot, model, theta0, gamma, K, lam, ref, duration, transpose_c=False):
    """Continuous-time Slotine–Li with natural adaptation; plant M q̈ + C q̇ + G = u (or Cᵀ)."""
    n = model.nv
    arm = model.armature
    theta_true = R.inertial_parameters(plant_robot)

    def parts(x, t):
        q, v, th = x[:n], x[n:2 * n], x[2 * n:]
        r = ref(t)
        e, ed = q - r.q, v - r.v
        s = ed + lam * e
        v_r, a_r = r.v - lam * e, r.a - lam * ed
        Y = R.reference_regressor(model, q, v, v_r, a_r)
        u = Y @ th + arm * a_r - K * s
        return q, v, th, s, Y, u

    def rhs(t, x):
        q, v, th, s, Y, u = parts(x, t)
        if transpose_c:
            M = plant_robot.mass_matrix(q)
            acc = np.linalg.solve(M, u - plant_robot.coriolis_matrix(q, v).T @ v - plant_robot.gravity(q))
        else:
            acc = plant_robot.forward_dynamics(q, v, u)
        H = R.log_det_hessian(th)
        g = (s @ Y).reshape(-1, 10)
        th_dot = np.concatenate([-gamma * np.linalg.solve(H[b], g[b]) for b in range(n)])
        return np.concatenate([v, acc, th_dot])

    def lyapunov(t, x):
        q, v, th, s, Y, u = parts(x, t)
        return 0.5 * s @ plant_robot.mass_matrix(q) @ s + R.log_det_divergence(theta_true, th).sum() / gamma, \
            s @ (K * s)

    r0 = ref(0.0)
    x0 = np.concatenate([r0.q + 0.05, r0.v, theta0])
    ts = np.linspace(0.0, duration, 301)
    sol = solve_ivp(rhs, (0.0, duration), x0, method="DOP853", rtol=1e-10, atol=1e-12, t_eval=ts)
    assert sol.success
    V, P = np.array([lyapunov(t, sol.y[:, k]) for k, t in enumerate(sol.t)]).T
    return sol, V, P


@pytest.fixture(scope="module")
def payload_arm():
    arm = cached_robot("two_link_arm")
    return arm, with_payload(arm, 0.6, [0.05, 0.0, 0.0], [2e-4, 0, 2e-4, 0, 0, 2e-4])


def test_lyapunov_function_is_non_increasing(payload_arm):
    """V = ½ sᵀ M s + Σ D_ψ(π ‖ π̂)/γ along the closed loop, exact friction compensation, no noise:
    V̇ = −sᵀ K_D s, so V never rises (to the integration tolerance) and V(0) − V(T) = ∫ sᵀ K_D s."""
    model, plant = payload_arm
    ref = Sinusoid([0.6, 0.8], [3.0, 4.0], offset=[0.3, -0.4])
    sol, V, P = _closed_loop(plant, model, R.inertial_parameters(model), gamma=20.0, K=np.array([1.0, 0.5]),
                             lam=np.array([5.0, 5.0]), ref=ref, duration=2.0)
    tol = 1e-7 * V[0]
    assert np.max(np.diff(V)) <= tol, f"V rose by {np.max(np.diff(V)):.3e} (tolerance {tol:.1e})"
    dissipated = np.concatenate([[0.0], np.cumsum(0.5 * (P[1:] + P[:-1]) * np.diff(sol.t))])
    # trapezoid on 301 points: O(dt²) ≈ 1e-4 relative
    np.testing.assert_allclose(V[0] - V, dissipated, atol=2e-3 * V[0])
    assert V[-1] < 0.9 * V[0]  # it did something
    theta_hat = sol.y[4:, -1]
    assert np.abs(theta_hat - R.inertial_parameters(model)).max() > 1e-3  # the estimate moved


def test_lyapunov_check_fails_with_c_transposed_in_the_plant(payload_arm):
    """The same loop on a plant with Cᵀ in place of C: Ṁ − 2Cᵀ is not skew, V̇ = −sᵀKs + sᵀ(C − Cᵀ) q̇,
    and V rises: the check above can fail."""
    model, plant = payload_arm
    ref = Sinusoid([0.6, 0.8], [3.0, 4.0], offset=[0.3, -0.4])
    sol, V, P = _closed_loop(plant, model, R.inertial_parameters(model), gamma=20.0, K=np.array([1.0, 0.5]),
                             lam=np.array([5.0, 5.0]), ref=ref, duration=2.0, transpose_c=True)
    assert np.max(np.diff(V)) > 1e3 * 1e-7 * V[0]


# ------------------------------------------------ sampled controller
def test_payload_estimate_converges_under_persistent_excitation(payload_arm):
    """The sampled law (1 kHz, ZOH, mirror steps) on the arm with an unmodelled 0.6 kg tip payload:
    the last body's estimate converges to the truth under a multi-sine reference."""
    model, plant_robot = payload_arm
    true_payload, body = payload_parameters(model, 0.6, [0.05, 0.0, 0.0], [2e-4, 0, 2e-4, 0, 0, 2e-4])
    ref = MultiSine([[0.5, 0.3], [0.6, 0.3]], [[2.0, 5.3], [2.9, 7.1]], offset=[0.3, -0.4])
    plant = ar.Plant(plant_robot)
    ctrl = make_controller("passivity_adaptive", 2, 1e-3, robot=model, reference=ref, adapted_bodies="last",
                           adaptation_ratio=0.02)
    # start on the reference: a large initial s would make the first mirror steps large (the rate is scaled
    # for the reference's regressor, as every scaled rate of adaptive_rb.scaling is)
    res = ar.simulate(plant, ctrl, ref, duration=3.0, compiled=False, v0=ref(0.0).v)
    theta_hat = np.asarray(res.diagnostics["parameter_estimate"])
    est = theta_hat[:, body] - R.inertial_parameters(model)[10 * body:10 * body + 10]
    assert abs(est[0, 0]) < 1e-12  # starts at the nominal model: 100 % error
    last = res.t >= 2.0  # the mean over the last second: the sampled loop leaves a ±3 % ripple
    mass = est[last, 0].mean()
    assert abs(mass - 0.6) < 0.05 * 0.6, f"mass estimate {mass:.4f} kg, truth 0.6"
    first_moment = est[last, 1].mean()
    assert abs(first_moment - true_payload[1]) < 0.1 * abs(true_payload[1])
    assert R.is_physically_consistent(theta_hat[-1].ravel()).all()


def test_payload_stays_unknown_without_adaptation(payload_arm):
    """Control: the same run with γ = 0 keeps the nominal model (so the convergence above is adaptation's)."""
    model, plant_robot = payload_arm
    ref = MultiSine([[0.5, 0.3], [0.6, 0.3]], [[2.0, 5.3], [2.9, 7.1]], offset=[0.3, -0.4])
    ctrl = make_controller("passivity_adaptive", 2, 1e-3, robot=model, reference=ref, parameter_adaptation_rate=0.0)
    res = ar.simulate(ar.Plant(plant_robot), ctrl, ref, duration=0.5, compiled=False, v0=ref(0.0).v)
    np.testing.assert_array_equal(np.asarray(res.diagnostics["mass_estimate"])[-1], R.inertial_parameters(model)[::10])


@pytest.mark.parametrize("name", ["passivity_adaptive", "passivity_robust_adaptive"])
def test_contract_and_batch(name, two_link_arm):
    ctrl = make_controller(name, 2, 1e-3, robot=two_link_arm)
    check_controller(ctrl)
    rng = np.random.default_rng(0)
    q, v = rng.normal(scale=0.1, size=(3, 2)), rng.normal(scale=0.1, size=(3, 2))
    ref = Reference(np.zeros(2), np.ones(2) * 0.1, np.zeros(2))
    ctrl.reset(batch=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for k in range(5):
            ub = ctrl.update(k * 1e-3, q + k * 1e-3, v, ref)
        for b in range(3):
            ctrl.reset()
            for k in range(5):
                u1 = ctrl.update(k * 1e-3, q[b] + k * 1e-3, v[b], ref)
            np.testing.assert_allclose(u1, ub[b], rtol=1e-12, atol=1e-12)


def test_model_scaled_rate_meets_the_budget(two_link_arm):
    ctrl = make_controller("passivity_adaptive", 2, 1e-3, robot=two_link_arm, adaptation_ratio=1e-3)
    unit = parameter_rate_scale(two_link_arm, 1e-3, np.ones(2))
    np.testing.assert_allclose(ctrl.adaptation_rate * unit, 1e-3, rtol=1e-12)
    with pytest.raises(ValueError, match=r"adaptation_ratio must be in \(0, feedback_ratio\)"):
        make_controller("passivity_adaptive", 2, 1e-3, robot=two_link_arm, adaptation_ratio=0.5)


def test_refusals(two_link_arm):
    bad = R.inertial_parameters(two_link_arm)
    bad[10] = -1.0
    with pytest.raises(ValueError, match="initial_parameters of body 'elbow' are not physically consistent"):
        PassivityAdaptiveController(2, 1e-3, two_link_arm, initial_parameters=bad)
    with pytest.raises(ValueError, match="unknown .*adapted_bodies.* 'elbw'.*did you mean 'elbow'"):
        PassivityAdaptiveController(2, 1e-3, two_link_arm, adapted_bodies=["elbw"])
    with pytest.raises(ValueError, match="robot must have nv = 3; got 2"):
        PassivityAdaptiveController(3, 1e-3, two_link_arm)
    with pytest.raises(ValueError, match="funnel must be a FunnelCompensator; got None"):
        PassivityRobustAdaptiveController(2, 1e-3, two_link_arm, funnel=None)
    with pytest.raises(ValueError, match="adaptation_rate must be .* >= 0"):
        PassivityAdaptiveController(2, 1e-3, two_link_arm, adaptation_rate=-1.0)
    with pytest.raises(ValueError, match="needs robot="):
        make_controller("passivity_adaptive", 2, 1e-3)
    with pytest.raises(ValueError, match="payload.mass must be a finite number > 0 kg; got -2"):
        with_payload(two_link_arm, -2)
    with pytest.raises(ValueError, match="payload.inertia .* triangle inequality"):
        with_payload(two_link_arm, 1.0, [0, 0, 0], [1.0, 0, 0.1, 0, 0, 0.1])


@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_panda_payload_preset_hides_the_payload_from_the_controllers():
    from adaptive_rb.presets import load_preset

    p = load_preset("panda_payload")
    plant = p.build_plant()
    nominal = p.build_robot()
    assert plant.robot.model.inertias[7].mass == pytest.approx(nominal.model.inertias[7].mass + 2.0)
    ctrl = p.build_controller("passivity_robust_adaptive", plant=plant)
    assert ctrl.robot is nominal
    assert ctrl.adaptation_rate[:6].tolist() == [0.0] * 6 and ctrl.adaptation_rate[6] > 0
    with pytest.raises(ValueError, match="panda_payload.toml.*payload.mass must be a finite number > 0"):
        p.with_overrides({"plant.payload.mass": -1.0})


@pytest.mark.parametrize("batch", [None, pytest.param(3, marks=pytest.mark.slow)])
def test_fused_kernel_equals_the_terms(batch):
    """The compiled per-joint kernel gives the terms' u, diagnostics and estimates (to round-off)."""
    from adaptive_rb.presets import load_preset

    p = load_preset("panda_payload")
    plant = p.build_plant()
    shape = (7,) if batch is None else (batch, 7)
    ref = p.build_reference()
    runs = []
    for fused in (True, False):
        ctrl = p.build_controller("passivity_robust_adaptive", plant=plant, adapted_bodies="all",
                                  parameter_adaptation_rate=5.0)
        ctrl.fused = fused
        ctrl.reset(batch=batch)
        r2 = np.random.default_rng(4)
        us, diags = [], []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            for k in range(40):
                rk = ref(k * 1e-3)
                q = rk.q + r2.normal(scale=0.05, size=shape)
                v = rk.v + r2.normal(scale=0.5, size=shape)
                us.append(ctrl.update(k * 1e-3, q, v, rk).copy())
                diags.append({key: np.array(val) for key, val in ctrl.diagnostics.items()})
        runs.append((np.array(us), diags, ctrl.parameter_estimate))
    (u1, d1, th1), (u2, d2, th2) = runs
    # the kernel sums Y θ̂ and Yᵀ s in another order than BLAS: round-off, grown over 40 adapting steps
    np.testing.assert_allclose(u1, u2, rtol=1e-9, atol=1e-9)
    for a, b in zip(d1, d2):
        assert a.keys() == b.keys()
        for key in a:
            np.testing.assert_allclose(a[key], b[key], rtol=1e-9, atol=1e-9, err_msg=key)
    np.testing.assert_allclose(th1, th2, rtol=1e-9, atol=1e-12)
    assert np.abs(th1 - R.inertial_parameters(p.build_robot()).reshape(7, 10)).max() > 1e-6  # it adapted


# ------------------------------------------------- default gains on a weakly excited plant
def test_xy_table_default_rate_stays_below_what_the_reference_and_noise_allow():
    """On the XY table the reference's inertial force (6 kg x 80 µm/s², 0.5 mN) is a thousandth of the force
    the differenced encoder's noise makes the feedback produce (K_D ν_s = 0.78 N): the default γ is cut by
    χ² (excitation_ratio) and the budget uses q̈_r at the noise floor (|q̈_d| + Λ ν_ė), so the rate is
    orders below the one normalised to q̈_d alone (1.3e11, with which the mass went to 1.7e5 kg in 10 ms)."""
    from adaptive_rb.presets import load_preset

    p = load_preset("xy_table")
    ctrl = p.build_controller("passivity_adaptive")
    assert np.all(ctrl.adaptation_rate > 0) and np.all(ctrl.adaptation_rate < 1e4), ctrl.adaptation_rate
    assert p.build_controller("passivity_robust_adaptive").friction.velocity == "desired"  # ν_ė = 0.25 v̄


@pytest.mark.parametrize("name, rms_bound", [("passivity_adaptive", 3e-4), ("passivity_robust_adaptive", 5e-5)])
def test_xy_table_default_gains_stay_healthy(name, rms_bound):
    """A 4 s XY-table run (stick–slip, deadzone, 0.1 µm differenced encoder) at the model-scaled defaults:
    healthy after the 2 s transient (no |u| above the effort limit, no step outside the funnel), the mass
    estimates within a factor 2 of the model's at every step, and the error within a stated bound. The
    bound of passivity_adaptive, which has no friction term, is what its feedback needs to hold the
    static friction: F_s / (Λ K_D) = 30 N / (20 x 7770 N·s/m) = 193 µm, +50 %; the robust law's friction
    compensator and funnel bring it to 17 µm (bound 50 µm). Before the fix: mass 1.7e5 kg at 10 ms, then
    1e-7 kg; |u| 5e8 N (robust law)."""
    from adaptive_rb.metrics import degradations, rms_error
    from adaptive_rb.presets import load_preset

    p = load_preset("xy_table")
    plant = p.build_plant()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = p.simulate(name, duration=4.0, plant=plant)
    assert res.status == "ok"
    assert degradations(res, 2.0, saturation=plant.saturation.limit if plant.saturation else None,
                        effort=plant.robot.limits.effort) == []
    mass = np.asarray(res.diagnostics["mass_estimate"])
    nominal = R.inertial_parameters(plant.robot).reshape(-1, 10)[:, 0]
    assert np.all(mass > 0.5 * nominal) and np.all(mass < 2.0 * nominal), (mass.min(axis=0), mass.max(axis=0))
    assert np.all(rms_error(res, 2.0) < rms_bound), rms_error(res, 2.0)
