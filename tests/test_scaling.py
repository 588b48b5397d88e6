"""Model-scaled gains (adaptive_rb.scaling): tracking with no gains on arms that diverged at the fixed
defaults, the discrete-time adaptation-rate limit, the relay drift, and the refusals."""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

import adaptive_rb as ar
from adaptive_rb.controllers import controller_parameters, make_controller
from adaptive_rb.scaling import model_scale, scaled_gains

XY_URDF = str(Path(__file__).resolve().parent.parent / "urdf" / "xy_table.urdf")
T = 1e-3

pytestmark = pytest.mark.filterwarnings("ignore:.*funnel condition of Remark 3:RuntimeWarning")


def rrr_urdf() -> str:
    """A vertical 3-joint RRR arm (yaw, then two pitch joints under gravity)."""
    parts = ['<?xml version="1.0"?>', '<robot name="rrr">', '<link name="base"/>']
    prev, z = "base", 0.0
    for i, (length, mass) in enumerate([(0.4, 2.0), (0.3, 1.2), (0.2, 0.5)], start=1):
        axis = "0 0 1" if i == 1 else "0 1 0"
        parts.append(f'<joint name="j{i}" type="revolute"><parent link="{prev}"/><child link="l{i}"/>'
                     f'<origin xyz="0 0 {z}"/><axis xyz="{axis}"/>'
                     f'<limit lower="-2.5" upper="2.5" effort="80" velocity="4"/></joint>')
        inertia = mass * length ** 2 / 12
        parts.append(f'<link name="l{i}"><inertial><origin xyz="0 0 {length / 2}"/><mass value="{mass}"/>'
                     f'<inertia ixx="{inertia}" ixy="0" ixz="0" iyy="{inertia}" iyz="0" izz="1e-3"/>'
                     f'</inertial></link>')
        prev, z = f"l{i}", length
    parts.append("</robot>")
    return "\n".join(parts)


@pytest.fixture(scope="module")
def arms():
    return {"z1": ar.load_robot("z1"), "ur10": ar.load_robot("ur10"), "rrr": ar.load_robot(rrr_urdf())}


def mid_range_sinusoid(robot):
    lo = np.where(np.isfinite(robot.limits.lower), robot.limits.lower, -np.pi)
    hi = np.where(np.isfinite(robot.limits.upper), robot.limits.upper, np.pi)
    return ar.Sinusoid(0.1 * (hi - lo) / 2, 1.0 + 0.2 * np.arange(robot.nv), offset=(lo + hi) / 2)


@pytest.mark.parametrize("arm", ["z1", "ur10", "rrr"])
@pytest.mark.parametrize("name", ["pd", "adaptive", "robust_adaptive"])
def test_no_gains_track_without_divergence(arms, arm, name):
    robot = arms[arm]
    ref = mid_range_sinusoid(robot)
    ctrl = make_controller(name, robot.nv, T, robot=robot, reference=ref)
    res = ar.simulate(ar.Plant(robot), ctrl, ref, 2.0, progress=False)
    assert res.status == "ok"
    late = res.t > 0.5
    rms = np.sqrt(np.mean((res.q - res.q_d)[late] ** 2, axis=0))
    # measured: worst joint 0.21 of the amplitude (z1 joint4, adaptive laws), ≤ 0.1 on ur10 and the RRR arm
    assert np.all(rms < 0.3 * ref.amplitude), rms / ref.amplitude
    # normal regime (after the 0.5 s start-up from rest on a moving reference): |u| within the effort limits
    assert np.all(np.max(np.abs(res.u[late]), axis=0) <= robot.limits.effort), np.max(np.abs(res.u[late]), axis=0)


def test_fixed_defaults_diverge_where_the_scaled_ones_track(arms):
    robot = arms["ur10"]
    ref = mid_range_sinusoid(robot)
    ctrl = make_controller("robust_adaptive", robot.nv, T, scaling="none")
    with pytest.raises(ar.SimulationDiverged):
        ar.simulate(ar.Plant(robot), ctrl, ref, 0.2, progress=False)


def test_effective_inertia_bounds_the_sampled_loop_on_a_coupled_arm(arms):
    robot = arms["z1"]
    scale = model_scale(robot, T)
    assert scale.coupling > 1.5  # z1 is strongly coupled: the largest M_ii would give λ_max(T M⁻¹ Γ) ≈ 34
    gain = 0.3 * scale.inertia / T
    rng = np.random.default_rng(5)  # postures the scaling did not sample
    for _ in range(20):
        q = robot.random_state(rng)[0]
        lam = np.max(np.linalg.eigvals(T * np.linalg.solve(robot.mass_matrix(q), np.diag(gain))).real)
        assert lam < 2 * 0.3, lam  # κ_Γ = 0.3 at the sampled postures; margin for unsampled ones


def test_noise_floor_formula():
    robot = ar.load_robot(XY_URDF, armature=[16.9, 9.7])
    sensor = ar.Sensor(2, resolution=1e-7, velocity="difference")
    scale = model_scale(robot, T, sensor=sensor)
    np.testing.assert_allclose(scale.noise_floor(10.0), 1e-7 / T + 10.0 * 0.5e-7)  # r/T + Λ r/2
    gains = make_controller("robust_adaptive", 2, T, robot=robot, sensor=sensor).funnel.boundary.final
    np.testing.assert_allclose(gains, np.maximum(10 * scale.noise_floor(20.0), gains))  # ε_∞ ≥ 10 ν_s


def xy_table_run(compensation, plant_kw, duration, **gains):
    robot = ar.load_robot(XY_URDF, armature=[16.9, 9.7])
    ref = ar.Sinusoid([0.01, 0.01], [2.0, 2.5])
    plant = ar.Plant(robot, **plant_kw)
    ctrl = make_controller("adaptive", 2, T, robot=robot, reference=ref, compensation=compensation, **gains)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return ar.simulate(plant, ctrl, ref, duration, progress=False)


def test_deadzone_only_zero_leakage_settles_near_the_widths_at_the_scaled_and_the_presets_rates():
    """Noise-free, deadzone only, zero leakage: the estimates settle near the true widths (no relay drift)."""
    true_r, true_l = np.array([6.0, 3.0]), np.array([-4.0, -2.0])
    dz = {"deadzone": ar.Deadzone(right=true_r, left=true_l, n_joints=2)}
    res = xy_table_run(["deadzone"], dz, 30.0, deadzone_leakage=0.0, scaling="model")
    d_r, d_l = res.diagnostics["deadzone_right"], res.diagnostics["deadzone_left"]
    k20, k30 = int(round(20.0 / T)) - 1, len(d_r) - 1
    # measured at 30 s: 6.54 / 3.50 N and −4.64 / −2.46 N; 20 → 30 s they move by 0.2–0.9 % of the width
    for est, true in ((d_r, true_r), (d_l, true_l)):
        assert np.all(np.abs(est[k30] - est[k20]) <= 0.02 * np.abs(true)), (est[k20], est[k30])
        assert np.all(np.abs(est[k30] / true - 1) <= 0.3), est[k30]  # a bias of 9–23 %, see the Notes
        assert np.all(np.abs(est).max(axis=0) <= 1.3 * np.abs(true)), np.abs(est).max(axis=0)
    # the preset's rate 4e4 with zero leakage and no upper bound: with the same-step pairing of s_k and p_k
    # this diverged at 4.3 s (the Y estimate past 100 N); paired with p_{k−1}: 6.6 / 3.6 N at 10 s
    res = xy_table_run(["deadzone"], dz, 10.0, deadzone_leakage=0.0, deadzone_adaptation_rate=4e4,
                       deadzone_limit=np.inf, scaling="model")
    assert res.status == "ok"
    for est, true in ((res.diagnostics["deadzone_right"], true_r), (res.diagnostics["deadzone_left"], true_l)):
        # measured: at most 1.10 / 1.20 (right) and 1.21 / 1.35 (left) of the width, at 8x the scaled rate
        assert np.all(np.abs(est).max(axis=0) <= 1.5 * np.abs(true)), np.abs(est).max(axis=0)


def test_the_scaled_deadzone_bound_holds_an_estimate_the_plant_pushes_past_it():
    # a Y deadzone of 90 N, past the model-scaled bound d̄ = 0.1 × effort = 59.7 N: d̂_r stops at d̄
    dz = {"deadzone": ar.Deadzone(right=[6.0, 90.0], left=[-4.0, -2.0], n_joints=2)}
    cap = 0.1 * np.asarray(ar.load_robot(XY_URDF).limits.effort, dtype=float)
    assert np.all(np.isfinite(cap))
    res = xy_table_run(["deadzone"], dz, 10.0, deadzone_leakage=0.0, deadzone_adaptation_rate=4e4, scaling="model")
    d_r, d_l = res.diagnostics["deadzone_right"], res.diagnostics["deadzone_left"]
    assert np.all(d_r.max(axis=0) <= cap * (1 + 1e-12)) and np.all(d_l.min(axis=0) >= -cap * (1 + 1e-12))
    assert d_r[-1, 1] == pytest.approx(cap[1])  # measured: on the bound from t = 0.11 s
    assert abs(d_r[-1, 0] / 6.0 - 1) < 0.3  # the X estimate, inside its bound, still near its 6 N


@pytest.mark.parametrize("factor", [0.5, 2.0])
def test_the_adaptation_rate_limit_is_real(factor):
    """F̂_c behind a Coulomb-only plant, regressor sgn(q̇_d): the limit is γ T² / m < Γ T / m (Jury)."""
    m, kappa = np.array([25.9, 12.7]), 0.3
    rate = np.stack([factor * kappa * m / T ** 2, np.full(2, 1e-9), np.full(2, 1e-9)], axis=1)
    fr = {"friction": ar.TustinFriction(coulomb=[20.0, 10.0], static=[20.0, 10.0], viscous=0.0,
                                        stribeck_velocity=1e-3, n_joints=2)}
    res = xy_table_run(["friction"], fr, 2.0, scaling="none", slope=20.0, feedback_gain=kappa * m / T,
                       friction_adaptation_rate=rate, friction_leakage=0.0, friction_velocity="desired",
                       stribeck_velocity=1e-3, bound_adaptation_rate=1e-9, finite_time_gain=1e-9)
    f_c = res.diagnostics["friction_estimate"][:, :, 0]
    err = np.abs(f_c[-1] - [20.0, 10.0]) / [20.0, 10.0]
    if factor < 1:
        assert np.all(err < 0.1), f_c[-1]  # measured 19.2 / 10.8 N
    else:
        assert np.any(err > 0.5), f_c[-1]  # measured 53.7 / 9.8 N, peaks 546 / 333 N


def test_a_rate_above_the_limit_is_refused_with_the_key_and_the_limit():
    robot = ar.load_robot(XY_URDF, armature=[16.9, 9.7])
    with pytest.raises(ValueError, match=r"adaptive\.deadzone_adaptation_rate at joint 1 is past the discrete-time "
                                         r"limit.*must be < Γ T/m = 0\.3"):
        make_controller("adaptive", 2, T, robot=robot, deadzone_adaptation_rate=2e7, scaling="model")


@pytest.mark.parametrize("gains, match", [
    ({"bandwidth": 500.0}, r"adaptive\.bandwidth must be > 0 rad/s and <= 0\.1/T = 100"),
    ({"feedback_ratio": 1.5}, r"adaptive\.feedback_ratio must be in \(0, 1\)"),
    ({"adaptation_ratio": 0.5}, r"adaptive\.adaptation_ratio must be in \(0, feedback_ratio\)"),
    ({"noise_margin": 1.0}, r"adaptive\.noise_margin must be > 1"),
])
def test_bad_knobs_are_named(gains, match):
    robot = ar.load_robot(XY_URDF, armature=[16.9, 9.7])
    with pytest.raises(ValueError, match=match):
        make_controller("adaptive", 2, T, robot=robot, **gains)


def test_knob_without_a_robot_is_refused():
    with pytest.raises(ValueError, match=r"pd\.bandwidth is a model-scaled knob, but no robot= is given"):
        make_controller("pd", 2, T, bandwidth=20.0)


def test_explicit_si_gain_overrides_one_key_and_knobs_are_parameters():
    robot = ar.load_robot(XY_URDF, armature=[16.9, 9.7])
    scaled = make_controller("pd", 2, T, robot=robot)
    np.testing.assert_allclose(scaled.kp, (0.05 / T) ** 2 * np.array([25.9, 12.7]))  # ω² m
    mixed = make_controller("pd", 2, T, robot=robot, kp=5.0, bandwidth=10.0)
    np.testing.assert_allclose(mixed.kp, 5.0)
    np.testing.assert_allclose(mixed.kd, 2 * 10.0 * np.array([25.9, 12.7]))
    params = controller_parameters("robust_adaptive")
    assert "funnel_cap_ratio" in params and "scaling" in params and "feedback_gain" in params
    assert params["feedback_gain"].default == 10.0 and params["slope"].unit == "1/s"


def test_scaled_funnel_is_floored_and_continuous_at_the_boundary():
    robot = ar.load_robot(XY_URDF, armature=[16.9, 9.7])
    ctrl = make_controller("robust_adaptive", 2, T, robot=robot)
    fu = ctrl.funnel
    assert fu.gap_floor is not None
    # the gain at the floor is κ_cap m / T = 0.5 m/T while ρ̂ = ρ̂(0)
    np.testing.assert_allclose(fu.initial_gain / (fu.gap_floor * fu.boundary.final), 0.5 * np.array([25.9, 12.7]) / T)


def test_tanh_layer_covers_the_torque_the_reference_needs_with_coupling():
    """δ ≥ D T/(0.3 m) with D ≥ max|RNEA(q_d, q̇_d, q̈_d)|: on a planar chain (no gravity) the base joint
    needs 5.9× M̄_1 ā_1 (the distal joints' motion), which the per-joint estimate misses."""
    robot = ar.load_robot(ar.model.chain_urdf(10))
    ref = ar.Sinusoid(np.full(10, 0.3), 0.5 * (1 + 0.13 * np.arange(10)))
    ctrl = make_controller("adaptive", 10, T, robot=robot, reference=ref)
    scale = model_scale(robot, T, reference=ref)
    x = ref.sample(np.linspace(0.0, 20.0, 400))
    need = np.max([np.abs(robot.inverse_dynamics(q, v, a)) for q, v, a in zip(x.q, x.v, x.a)], axis=0)
    assert need[0] > 3 * scale.max_inertia[0] * scale.acceleration[0]  # the coupling is what matters here
    delta = np.broadcast_to(ctrl.bounds.boundary_layer, (10,))
    np.testing.assert_array_less(need * T / (0.3 * scale.inertia) * (1 - 1e-12), delta)


def test_bound_rates_respect_the_limit_at_the_regressor_size_in_operation():
    """|a_r| = |q̈_d − Λ ė| carries Λ ν_ė of a differenced encoder: on a slow reference the K̂ rates
    must be scaled to that size, else η = Σ γ ψ² T²/m is past κ_Γ (the talos_arm failure, |u| ≈ 1000× effort)."""
    robot = ar.load_robot(ar.model.chain_urdf(3))
    ref = ar.Sinusoid(np.full(3, 0.05), 0.3)  # ā = 0.0045 rad/s², far below Λ ν_ė = 0.48 rad/s²
    sensor = ar.Sensor(3, resolution=2 * np.pi / 2 ** 18, velocity="difference")
    gains = make_controller("adaptive", 3, T, robot=robot, reference=ref, sensor=sensor)
    scale = model_scale(robot, T, reference=ref, sensor=sensor)
    lam = 0.02 / T
    a_r = np.linalg.norm(scale.acceleration + lam * scale.velocity_noise)
    v_r = np.linalg.norm(scale.speed + lam * scale.position_noise)
    psi = np.array([a_r, v_r, 1.0, 1.0])
    rate = np.broadcast_to(gains.bounds.adaptation_rate, (3, 4))
    eta = (rate * psi ** 2).sum(axis=1) * T ** 2 / scale.inertia
    assert np.all(eta < 0.3), eta  # κ_Γ, the default feedback_ratio


@pytest.mark.parametrize("arm", ["z1", "ur10"])
def test_scaled_pid_is_hurwitz_on_the_coupled_mass_matrix(arms, arm):
    # M ë + K_d ė + K_p e + K_i ∫e = 0 at frozen postures: a triple pole at −ω on the effective inertia m
    # (k_i = ω³ m) is unstable wherever a mode's inertia exceeds 9 m (Routh: k_d k_p > k_i M); k_i = μ ω³ m is not
    robot = arms[arm]
    ctrl = make_controller("pid", robot.nv, T, robot=robot)
    scale = model_scale(robot, T)
    w = 0.05 / T
    assert scale.mode_ratio < 1 / 9  # coupled: the old rule is unstable here
    np.testing.assert_allclose(ctrl.ki, scale.mode_ratio * w ** 3 * scale.inertia, rtol=1e-12)
    n, rng = robot.nv, np.random.default_rng(3)
    I, Z = np.eye(n), np.zeros((n, n))

    def worst(ki):
        out = -np.inf
        for _ in range(16):
            Mi = np.linalg.inv(robot.mass_matrix(robot.random_state(rng)[0]))
            A = np.block([[Z, I, Z], [Z, Z, I], [-Mi @ np.diag(ki), -Mi @ np.diag(ctrl.kp), -Mi @ np.diag(ctrl.kd)]])
            out = max(out, float(np.linalg.eigvals(A).real.max()))
        return out

    assert worst(ctrl.ki) < 0  # measured: −0.12 (z1), −0.20 (ur10) 1/s
    assert worst(w ** 3 * scale.inertia) > 1.0  # the old rule: +3.9 1/s


def test_scaled_bound_limit_caps_the_robust_term_at_twice_the_effort(arms):
    robot = arms["rrr"]
    ref = mid_range_sinusoid(robot)
    scale = model_scale(robot, T, reference=ref)
    g = scaled_gains("adaptive", scale, {}, {})
    from adaptive_rb.scaling import _regressor_scales

    psi_K, _ = _regressor_scales("adaptive", scale, g["slope"], "global")
    # the four columns together at the regressor's scale: the sampled loop's slope limit and at most 2 x effort
    # (chain30 before the bound: K̂ wound up and |u| reached 1600x the limit)
    total = (g["bound_limit"] * psi_K).sum(axis=1)
    slope = (g["feedback_gain"] + total / g["boundary_layer"]) * T / scale.inertia
    assert np.all(slope <= 1.0 + 1e-12), slope
    assert np.all(total <= 2 * robot.limits.effort * (1 + 1e-12))
    np.testing.assert_allclose(g["deadzone_limit"], 0.1 * np.stack([robot.limits.effort] * 2, axis=-1))
    # no model: no bound (the shipped presets' SI gains do not move)
    ctrl = make_controller("adaptive", 3, T, slope=10.0, feedback_gain=10.0)
    assert np.all(np.isinf(ctrl.bounds.upper_bound)) and np.all(np.isinf(ctrl.deadzone.width_limit))


def wrist_urdf(friction: float | None = 1.0, damping: float | None = 1.0) -> str:
    """A yaw joint (9 N·m) carrying a pitch wrist (3 N·m) that declares talos_arm's URDF friction
    (1 N·m Coulomb, 1 N·m·s/rad damping on a 3 N·m joint); None leaves out the <dynamics> tag."""
    dyn = "" if friction is None else f'<dynamics friction="{friction}" damping="{damping}"/>'
    parts = ['<?xml version="1.0"?>', '<robot name="wrist">', '<link name="base"/>']
    prev = "base"
    for i, (length, mass, axis, effort) in enumerate([(0.3, 1.0, "0 0 1", 9.0), (0.1, 0.5, "0 1 0", 3.0)], start=1):
        parts.append(f'<joint name="j{i}" type="revolute"><parent link="{prev}"/><child link="l{i}"/>'
                     f'<origin xyz="0 0 0.1"/><axis xyz="{axis}"/>'
                     f'<limit lower="-0.7" upper="0.7" effort="{effort}" velocity="3"/>{dyn}</joint>')
        inertia = mass * length ** 2 / 12
        parts.append(f'<link name="l{i}"><inertial><origin xyz="0 0 {length / 2}"/><mass value="{mass}"/>'
                     f'<inertia ixx="{inertia}" ixy="0" ixz="0" iyy="{inertia}" iyz="0" izz="{inertia / 4}"/>'
                     f'</inertial></link>')
        prev = f"l{i}"
    parts.append("</robot>")
    return "\n".join(parts)


def test_the_demand_holds_the_friction_the_model_declares():
    """D is the torque the reference needs: with the URDF's <dynamics friction damping> it needs F_c + b |q̇_d|
    more than gravity and inertia (the K̄ reach, ≥ 2.3 D, must cover it: talos_arm's wrist)."""
    ref = ar.Sinusoid([0.2, 0.15], [0.8, 1.1])
    sensor = ar.Sensor(2, resolution=2 * np.pi / 2 ** 18, velocity="difference")
    bare = model_scale(ar.load_robot(wrist_urdf(None)), T, reference=ref, sensor=sensor)
    robot = ar.load_robot(wrist_urdf(1.0, 0.5))
    scale = model_scale(robot, T, reference=ref, sensor=sensor)
    np.testing.assert_allclose(scale.friction, 1.0)
    np.testing.assert_allclose(scale.damping, 0.5)
    lam = 0.02 / T
    np.testing.assert_allclose(scale.demand(lam) - bare.demand(lam), 1.0 + 0.5 * scale.speed, rtol=1e-12)
    x = ref.sample(np.linspace(0.0, 20.0, 400))
    need = np.max([np.abs(robot.inverse_dynamics(q, v, a) + 1.0 * np.sign(v) + 0.5 * v)
                   for q, v, a in zip(x.q, x.v, x.a)], axis=0)
    assert np.all(scale.demand(lam) >= need), (scale.demand(lam), need)


def test_negative_model_friction_is_refused_with_the_joint():
    robot = ar.load_robot(wrist_urdf(1.0, 0.5))
    robot.model.damping = np.array([0.5, -0.1])
    with pytest.raises(ValueError, match=r"'wrist' model\.damping must be finite and >= 0 .* got -0\.1 at joint 1 "
                                         r"\('j2'\)"):
        model_scale(robot, T)


def test_scaled_friction_feedforward_pushes_a_stuck_joint_along_the_reference():
    """φ_f at q̇_d: a stuck joint (v = 0) that the reference moves off gets F̂_c sgn(q̇_d) + F̂_v q̇_d, the breakaway
    feedforward (at the measured v = 0 the regressor, hence the feedforward, is zero)."""
    robot = ar.load_robot(wrist_urdf(1.0, 0.5))
    ctrl = make_controller("adaptive", 2, T, robot=robot, reference=ar.Sinusoid([0.2, 0.15], [0.8, 1.1]),
                           friction_initial=[1.0, 1.0, 0.5])  # an estimate that has converged to the URDF's
    np.testing.assert_allclose(ctrl.friction.initial_estimate, [[1.0, 1.0, 0.5]] * 2)
    v_d = np.array([0.3, -0.3])  # ≫ the Stribeck velocity: φ_f(q̇_d) = [sgn(q̇_d), ~0, q̇_d]
    ctrl.update(0.0, np.zeros(2), np.zeros(2), ar.Reference(np.zeros(2), v_d, np.zeros(2)))
    np.testing.assert_allclose(ctrl.diagnostics["u_friction"], np.sign(v_d) * 1.0 + 0.5 * v_d, rtol=1e-6)
    si = make_controller("adaptive", 2, T, robot=robot, slope=10.0, feedback_gain=1.0)
    assert si.friction.velocity == "desired"  # SI gains override key by key: the rest stays the model's
    fixed = make_controller("adaptive", 2, T, robot=robot, scaling="none", slope=10.0, feedback_gain=1.0)
    assert fixed.friction.velocity == "measured"  # a whole SI table (the shipped presets'): the fixed default


def test_adaptive_tracks_a_wrist_whose_friction_is_most_of_its_effort():
    """The default preset of the wrist (plant: the URDF's Coulomb 1 N·m, static 1.5, viscous 1 on 3 N·m):
    the criterion of tests/test_any_robot.py on every joint. Measured 3.5 % of the amplitude and |u| ≤ 0.52 τ_max;
    13.7 % with D from gravity and inertia alone and φ_f at the measured v (scaling Notes, *Friction*)."""
    import tempfile

    from adaptive_rb.defaults import preset_for_robot

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "wrist.urdf"
        path.write_text(wrist_urdf())
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            preset = preset_for_robot(str(path))
            res = preset.simulate("adaptive", progress=False)
    assert res.status == "ok"
    late = res.t >= preset.simulation["transient"]
    amplitude = np.abs(np.asarray(preset.data["reference"]["amplitude"], dtype=float))
    rms = np.sqrt(np.mean((res.q - res.q_d)[late] ** 2, axis=0))
    assert np.all(rms <= 0.05 * amplitude), rms / amplitude
    peak = np.max(np.abs(res.u[late]), axis=0)
    assert np.all(peak <= preset.build_robot().limits.effort), peak


@pytest.mark.slow
def test_gravity_feedforward_removes_the_steady_bias_on_a_gravity_loaded_arm(tmp_path):
    """On a user's own arm (the RRR arm's default preset), the adaptive laws add the model's G(q_d)
    (Pinocchio), so the shoulder and elbow carry no steady one-signed error; without it they do."""
    from adaptive_rb.defaults import preset_for_robot

    path = tmp_path / "rrr.urdf"
    path.write_text(rrr_urdf())
    preset = preset_for_robot(str(path))
    ctrl = preset.build_controller("robust_adaptive")
    assert ctrl.gains_in_use["feedforward"] == "gravity_desired"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = preset.simulate("robust_adaptive", duration=5.0, progress=False)
        off = preset.simulate("robust_adaptive", duration=5.0, progress=False, feedforward="none")
    robot = preset.build_robot()
    k = [10, 1000, 2500]
    np.testing.assert_allclose(res.diagnostics["u_model"][k], [robot.gravity(q) for q in res.q_d[k]], rtol=0,
                               atol=1e-12)  # exactly Pinocchio's G at the reference
    late = res.t > 1.0
    for r, bias_bound in ((res, 0.2), (off, None)):
        e = (r.q - r.q_d)[late][:, 1:]  # the two pitch joints under gravity
        ratio = np.abs(e.mean(axis=0)) / np.sqrt(np.mean(e ** 2, axis=0))
        if bias_bound is not None:
            # measured (5 s): shoulder mean/RMS 0.03 (−0.005 / 0.181 mrad), elbow 0.07; without: 0.74 (0.318 / 0.429)
            assert np.all(ratio <= bias_bound), ratio
        else:
            assert ratio[0] >= 0.5, ratio  # the shoulder's bias without the feed-forward: the test can fail
    # a horizontal stage has no gravity: 'auto' leaves the paper's law exactly as it was
    xy = load_xy()
    assert xy.build_controller("robust_adaptive").gains_in_use["feedforward"] == "none"
    with pytest.raises(ValueError, match=r"robust_adaptive.feedforward='gravity_desired' needs robot="):
        make_controller("robust_adaptive", 3, T, feedforward="gravity_desired")
    with pytest.raises(ValueError, match=r"adaptive.feedforward must be one of .*; got 'gravity'"):
        make_controller("adaptive", 3, T, feedforward="gravity")


def load_xy():
    from adaptive_rb.presets import load_preset

    return load_preset("xy_table")


@pytest.mark.slow
def test_a_tuned_table_does_not_saturate_on_a_faster_reference_than_it_was_tuned_for():
    """The XY robust_adaptive table of the 160-trial study (6fe3969, the one the review ran), scaled for the preset's
    0.4 mm/s sinusoid (as compare builds it), on the review's fast sine (1 mm at 3.1 / 3.7 rad/s, 8-12x the design
    velocity): no saturated relay cycle. (The table is written here: docs/fair_comparison_xy_table.json is rerun
    with other budgets, and its held-out section reports how each rerun's table does on this reference.)"""
    from adaptive_rb.metrics import funnel_violations, rms_error

    xy = load_xy()
    table = {"finite_time_exponent": 0.5, "stribeck_velocity": 0.001, "friction_velocity": "desired",
             "bandwidth": 98.83281151142513, "feedback_ratio": 0.6454778067004735,
             "finite_time_ratio": 0.7553384154431638, "noise_margin": 76.40133910397648,
             "funnel_gain_ratio": 0.036301251009836374, "funnel_cap_ratio": 0.7457524495531707,
             "adaptation_ratio": 0.30309421805479353}
    ref = ar.Sinusoid([1e-3, 1e-3], [3.1, 3.7])
    plant = xy.build_plant()
    limit = np.asarray(plant.saturation.limit)

    def run(**extra):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            res = ar.simulate(plant, xy.build_controller("robust_adaptive", table={**table, **extra}), ref, 3.0,
                              progress=False)
        late = res.t >= 1.0
        return res, float(np.mean(np.abs(res.u[late]) >= 0.999 * limit))

    res, saturated = run()
    # measured (3 s): 3.59 / 4.08 µm, 0 % saturated, no exit; the review's re-scaled runs reached 3.55 / 3.96
    assert saturated <= 0.01 and not np.any(funnel_violations(res, 1.0))
    assert np.all(rms_error(res, 1.0) <= 5e-6), rms_error(res, 1.0)
    # without the viscous rate's normalization (the paper's law): F̂_v ran to 2.2e6 N·s/m, 1.37 mm, 90 % saturated
    _, saturated = run(friction_velocity_scale=np.inf)
    assert saturated >= 0.5


@pytest.mark.slow
def test_the_scaled_defaults_tolerate_one_and_a_half_periods_of_input_delay_on_a_generic_arm(tmp_path):
    """robust_adaptive's model-scaled defaults on the RRR arm's default preset with 1.5 T of input delay: inside
    the funnel, unsaturated, and within 1.3x its own RMS without the delay (the slope budget S, scaling Notes)."""
    from adaptive_rb.defaults import preset_for_robot
    from adaptive_rb.metrics import funnel_violations, rms_error

    path = tmp_path / "rrr.urdf"
    path.write_text(rrr_urdf())
    preset = preset_for_robot(str(path))
    T = preset.simulation["control_dt"]
    delayed = preset.with_overrides([f"plant.delay.time=[{1.5 * T},{1.5 * T},{1.5 * T}]"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        nominal = preset.simulate("robust_adaptive", duration=3.0, progress=False)
        res = delayed.simulate("robust_adaptive", duration=3.0, progress=False)
    limit = np.asarray(preset.build_plant().saturation.limit)
    assert res.status == "ok" and not np.any(funnel_violations(res, 1.0))
    assert np.mean(np.abs(res.u[res.t >= 1.0]) >= 0.999 * limit) <= 0.01
    # measured: worst joint 0.515 mrad with the delay, 0.528 without; before the bound: 5 154 steps outside
    assert np.all(rms_error(res, 1.0) <= 1.3 * rms_error(nominal, 1.0))


@pytest.mark.slow
def test_deadzone_estimate_converges_to_the_widths_with_the_models_desired_compensation():
    """Noise-free XY, deadzone only, zero leakage: with the model's RNEA(q_d, q̇_d, q̈_d) fed forward, the
    reference's inertial demand leaves the error and the widths converge (the terms' Notes)."""
    true_r, true_l = np.array([6.0, 3.0]), np.array([-4.0, -2.0])
    dz = {"deadzone": ar.Deadzone(right=true_r, left=true_l, n_joints=2)}
    res = xy_table_run(["deadzone"], dz, 20.0, deadzone_leakage=0.0, scaling="model",
                       feedforward="inverse_dynamics")
    d_r, d_l = res.diagnostics["deadzone_right"][-1], res.diagnostics["deadzone_left"][-1]
    # measured at 20 s: 5.99 / 3.00 N and −4.00 / −2.00 N (within 0.2 %); without the feed-forward 9–23 % high
    np.testing.assert_allclose(d_r, true_r, rtol=0.1)
    np.testing.assert_allclose(d_l, true_l, rtol=0.1)


def _fields(scale) -> dict:
    import dataclasses

    return {f.name: getattr(scale, f.name) for f in dataclasses.fields(scale)}


def _same(a, b) -> None:
    for key, x in _fields(a).items():
        np.testing.assert_array_equal(np.asarray(x), np.asarray(_fields(b)[key]), err_msg=key)


@pytest.mark.parametrize("with_reference", [False, True])
def test_model_scale_cache_returns_the_computed_figures_and_follows_the_model(with_reference):
    """The inertia figures are reused for the same model and postures, bit for bit; a model changed in place
    (armature, a link's mass) or another reference is recomputed, never served stale; editing a returned array
    does not reach the cache."""
    from adaptive_rb import _inertia as scaling

    robot = ar.load_robot("two_link_arm")
    ref = ar.Sinusoid(amplitude=[0.3, 0.2], frequency=[0.5, 0.7]) if with_reference else None
    scaling._INERTIA_FIGURES.clear()
    first = model_scale(robot, T, reference=ref)
    assert len(scaling._INERTIA_FIGURES) == 1
    first.inertia[:] = -1.0  # the caller's copy only
    again = model_scale(robot, T, reference=ref)
    scaling._INERTIA_FIGURES.clear()
    _same(again, model_scale(robot, T, reference=ref))
    assert np.all(again.inertia > 0)
    robot.model.armature = robot.model.armature + 0.05
    heavier = robot.model.inertias[2].copy()
    heavier.mass = 2.0 * heavier.mass
    robot.model.inertias[2] = heavier
    changed = model_scale(robot, T, reference=ref)
    assert not np.allclose(changed.max_inertia, again.max_inertia)
    scaling._INERTIA_FIGURES.clear()
    _same(changed, model_scale(robot, T, reference=ref))
    if with_reference:
        faster = model_scale(robot, T, reference=ar.Sinusoid(amplitude=[0.3, 0.2], frequency=[1.0, 1.4]))
        assert not np.allclose(faster.reference_torque, changed.reference_torque)
