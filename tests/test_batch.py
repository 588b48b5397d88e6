"""Batched simulation: run k of a batch is simulate() of run k."""
import warnings

import numpy as np
import pytest

from adaptive_rb.batch import BatchPlant, scaled_robot, simulate_batch
from adaptive_rb.metrics import funnel_violations, rms_error
from adaptive_rb.montecarlo import draw_plants
from adaptive_rb.presets import load_preset
from adaptive_rb.simulate import SimulationDiverged, simulate

# gains that move each plant through stick-slip (the presets' tuned gains may change)
GAINS = {"xy_table": {"feedback_gain": [3000.0, 1500.0], "slope": 50.0},
         "two_link_arm": {"feedback_gain": [2.0, 1.0], "slope": 10.0}}
NOISY = {"plant.sensor.position_noise": [1e-7, 0.0], "plant.sensor.velocity_noise": [1e-4, 2e-4]}
DURATION = 0.6


@pytest.fixture(scope="module", params=["xy_table", "two_link_arm"])
def noisy_preset(request):
    p = load_preset(request.param)
    return p.with_overrides({**NOISY, "simulation.transient": 0.2})


def _single(plant, preset, name, integrator, duration=DURATION, **extra):
    ctrl = preset.build_controller(name, plant=preset.build_plant(), **GAINS[preset.name], **extra)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return simulate(plant, ctrl, preset.build_reference(), duration, integrator=integrator)


def _batch(bp, preset, name, integrator, duration=DURATION, **extra):
    ctrl = preset.build_controller(name, plant=preset.build_plant(), **GAINS[preset.name], **extra)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return simulate_batch(bp, ctrl, preset.build_reference(), duration, integrator=integrator, record=True,
                              transient=preset.simulation["transient"])


def _unit_alpha_draws(preset, runs=3, seed=4):
    draws = draw_plants(preset, runs, 0.3, seed)
    draws.inertia_scale[:] = 1.0
    return draws


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_exact_stick_solver_reproduces_simulate(noisy_preset, integrator):
    # Plant's own arithmetic on stuck steps; ABA differs only by Pinocchio's WORLD vs LOCAL
    # convention (exactly equal for the prismatic XY table, ~1e-16 relative for the arm)
    p = noisy_preset
    bp = _unit_alpha_draws(p).batch_plant(p, stick_solver="exact")
    res = _batch(bp, p, "robust_adaptive", integrator)
    for k in range(bp.batch):
        single = _single(bp.plant(k), p, "robust_adaptive", integrator)
        scale = np.abs(single.q).max()
        np.testing.assert_allclose(res.trace["q"][:, k], single.q, rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(res.trace["u"][:, k], single.u, rtol=0, atol=1e-9 * np.abs(single.u).max())
        np.testing.assert_allclose(res.trace["q_meas"][:, k], single.q_meas, rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(res.rms_error[k], rms_error(single, p.simulation["transient"]), rtol=1e-9)
        np.testing.assert_array_equal(res.funnel_violations[k], funnel_violations(single, p.simulation["transient"]))


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_batched_stick_solver_matches_simulate(noisy_preset, integrator):
    p = noisy_preset
    bp = _unit_alpha_draws(p).batch_plant(p)  # default: holding forces from M⁻¹ columns, all runs at once
    res = _batch(bp, p, "robust_adaptive", integrator)
    for k in range(bp.batch):
        single = _single(bp.plant(k), p, "robust_adaptive", integrator)
        if p.name == "two_link_arm":
            scale = np.abs(single.q).max()
            np.testing.assert_allclose(res.trace["q"][:, k], single.q, rtol=0, atol=1e-9 * scale)
            np.testing.assert_allclose(res.rms_error[k], rms_error(single, p.simulation["transient"]), rtol=1e-9)
        else:
            # The XY table moves at 0.4 mm/s inside its 1 mm/s Stribeck regime, where friction falls
            # with speed (negative damping ~1e4 N·s/m on ~27 kg): a 1e-16 difference of the holding
            # force grows by e^{~300 t} while slipping. The runs stay the same to ~1e-5 in RMS.
            np.testing.assert_allclose(res.rms_error[k], rms_error(single, p.simulation["transient"]), rtol=1e-3)


def test_sensor_noise_streams_match_per_step_draws():
    p = load_preset("two_link_arm").with_overrides(NOISY)
    bp = _unit_alpha_draws(p, runs=2).batch_plant(p, stick_solver="exact")
    res = _batch(bp, p, "adaptive", "euler", duration=0.3)
    single = _single(bp.plant(1), p, "adaptive", "euler", duration=0.3)
    np.testing.assert_allclose(res.trace["v_meas"][:, 1], single.v_meas, rtol=0, atol=1e-12)


def test_scaled_robot_scales_m_c_g():
    robot = load_preset("two_link_arm").build_robot()
    big = scaled_robot(robot, 1.7)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q, v = robot.random_state(rng)
        # Pinocchio's algorithms, one multiplication apart: round-off only
        np.testing.assert_allclose(big.mass_matrix(q), 1.7 * robot.mass_matrix(q), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(big.nonlinear_effects(q, v), 1.7 * robot.nonlinear_effects(q, v),
                                   rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_inertia_scale_fast_path_equals_scaled_models(integrator):
    p = load_preset("two_link_arm")
    draws = draw_plants(p, 3, 0.3, seed=7)
    assert np.all(draws.inertia_scale != 1.0)
    fast = draws.batch_plant(p)
    robot = p.build_robot()
    models = [scaled_robot(robot, a).model for a in draws.inertia_scale]
    slow = draws.batch_plant(p)
    slow.models, slow.inertia_scale = models, np.ones(3)
    a = _batch(fast, p, "adaptive", integrator)
    b = _batch(slow, p, "adaptive", integrator)
    # q̈ = ABA(q, q̇, τ/α) vs ABA_α(q, q̇, τ): the same dynamics up to round-off
    scale = np.abs(b.trace["q"]).max()
    np.testing.assert_allclose(a.trace["q"], b.trace["q"], rtol=0, atol=1e-9 * scale)
    # the per-run-model path is Plant's arithmetic: it equals simulate() of the scaled plant
    single = _single(fast.plant(2), p, "adaptive", integrator)
    np.testing.assert_allclose(b.trace["q"][:, 2], single.q, rtol=0, atol=1e-12 * scale)


def test_divergence_freezes_one_run_only():
    p = load_preset("two_link_arm").with_overrides({"plant.saturation.limit": 1e12})
    draws = _unit_alpha_draws(p, runs=4, seed=3)
    bp = draws.batch_plant(p)
    ref = p.build_reference()
    good = lambda: p.build_controller("pd", kp=[400.0, 200.0], kd=[20.0, 10.0])  # noqa: E731
    wild = p.build_controller("pd", kp=[1e7, 1e7], kd=[0.0, 0.0])  # explicit Euler far beyond its stability limit
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = simulate_batch(bp, [good(), wild], ref, 1.0, integrator="euler", groups=[3, 1])
        alone = simulate_batch(bp.take(slice(0, 3)), good(), ref, 1.0, integrator="euler")
        with pytest.raises(SimulationDiverged) as exc:
            simulate(bp.plant(3), p.build_controller("pd", kp=[1e7, 1e7], kd=[0.0, 0.0]), ref, 1.0,
                     integrator="euler")
    assert res.diverged.tolist() == [False, False, False, True]
    assert np.isnan(res.failure_time[:3]).all()
    assert res.failure_time[3] == pytest.approx(exc.value.t)
    assert "diverged" in res.messages[3]
    np.testing.assert_array_equal(res.rms_error[:3], alone.rms_error)
    assert np.all(np.isfinite(res.rms_error[:3]))


def test_from_plants_and_take_round_trip():
    p = load_preset("xy_table")
    bp = draw_plants(p, 5, 0.3, seed=1).batch_plant(p)
    again = BatchPlant.from_plants([bp.plant(k) for k in (1, 3)])
    sub = bp.take([1, 3])
    assert again.models is not None  # α ≠ 1: each plant carries its own scaled model
    np.testing.assert_array_equal(again.static, sub.static)
    np.testing.assert_array_equal(again.deadzone["left"], sub.deadzone["left"])
    np.testing.assert_array_equal(again.sensor["seed"], sub.sensor["seed"])
    with pytest.raises(ValueError, match="static must be >= coulomb"):
        BatchPlant(p.build_robot(), 2, friction="tustin", coulomb=2.0, static=1.0)


def test_lugre_batch_matches_simulate():
    from adaptive_rb.plant.nonlinearities import LuGreFriction
    from adaptive_rb.plant import Plant

    p = load_preset("two_link_arm")
    nominal = p.build_plant()
    plants = []
    for k, scale in enumerate((0.8, 1.2)):
        fr = LuGreFriction(0.3 * scale, 0.45 * scale, 0.02, 1e3, 1.0, 0.1, 2)
        # the ideal sensor: abaInParallel (the batch) and pin.aba differ by ~1e-14, and through the preset's
        # 6.3e-5 rad encoder that can flip one count at some step (measured: 1.3e-9 rad from t = 0.07 s on),
        # a discontinuity of the sensor, not a difference of the LuGre laws this compares
        plants.append(Plant(nominal.robot, friction=fr, deadzone=nominal.deadzone, saturation=nominal.saturation,
                            sensor=None, disturbance=nominal.disturbance))
    bp = BatchPlant.from_plants(plants)
    res = _batch(bp, p, "adaptive", "rk4", duration=0.3)
    for k in range(2):
        single = _single(plants[k], p, "adaptive", "rk4", duration=0.3)
        np.testing.assert_allclose(res.trace["q"][:, k], single.q, rtol=0, atol=1e-9 * np.abs(single.q).max())
