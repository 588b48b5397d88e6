"""The fair study extended: v_s perturbed, the trapezoid reference, the tuning window's reversals, the spectral
chattering figure and the held-out evaluation (issue 23, item 5)."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from adaptive_rb import tuning
from adaptive_rb.metrics import SPECTRAL_CUTOFF_FRACTION, high_frequency_rms
from adaptive_rb.montecarlo import draw_plants
from adaptive_rb.presets import load_preset
from adaptive_rb.reference import Sinusoid, Trapezoid, velocity_reversals
from adaptive_rb.tuning import HeldOut, evaluate_held_out, window, with_reference


@pytest.fixture(scope="module")
def xy():
    return load_preset("xy_table")


@pytest.fixture(scope="module")
def arm():
    return load_preset("two_link_arm")


# ------------------------------------------------------------------ v_s drawn
def test_stribeck_velocity_is_drawn_log_uniform_in_the_declared_range(xy):
    d = draw_plants(xy, 400, 0.3, seed=5)
    nominal = np.asarray(xy.build_plant().friction.stribeck_velocity, dtype=float)
    ratio = d.stribeck_velocity / nominal
    assert ratio.shape == (400, 2)
    assert np.all(ratio >= 0.5) and np.all(ratio <= 2.0)
    log2 = np.log2(ratio)
    # log2 ratio ~ U[-1, 1]: mean 0 and variance 1/3; 800 draws: standard errors 0.02 and 0.01 (5 sigma bounds)
    assert abs(log2.mean()) < 0.1 and abs(log2.var() - 1 / 3) < 0.06
    assert log2.min() < -0.95 and log2.max() > 0.95
    wider = draw_plants(xy, 400, 0.3, seed=5, stribeck_range=2.5)
    assert np.max(wider.stribeck_velocity / nominal) > 2.0 and np.min(wider.stribeck_velocity / nominal) < 0.5
    # drawn last: the other parameters do not depend on it
    for key in ("inertia_scale", "coulomb", "static", "viscous", "deadzone_right", "deadzone_left", "disturbance",
                "sensor_seed"):
        np.testing.assert_array_equal(getattr(d, key), getattr(wider, key))
    assert draw_plants(xy, 3, 0.0, seed=5).stribeck_velocity is None  # p = 0: nominal
    assert draw_plants(xy, 3, 0.3, seed=5, stribeck_range=1.0).stribeck_velocity is None


def test_the_drawn_stribeck_velocity_reaches_the_batch_plant(xy):
    d = draw_plants(xy, 3, 0.3, seed=2)
    bp = d.batch_plant(xy)
    np.testing.assert_array_equal(bp.stribeck_velocity, d.stribeck_velocity)
    np.testing.assert_array_equal(np.asarray(bp.plant(1).friction.stribeck_velocity), d.stribeck_velocity[1])
    sub = d.take([2, 0])
    np.testing.assert_array_equal(sub.stribeck_velocity, d.stribeck_velocity[[2, 0]])


@pytest.mark.parametrize("bad", [0.5, float("nan"), float("inf"), True, "2"])
def test_a_bad_stribeck_range_is_refused(xy, bad):
    with pytest.raises(ValueError, match=r"draw_plants.stribeck_range must be .*>= 1.*got"):
        draw_plants(xy, 2, 0.3, stribeck_range=bad)


# ------------------------------------------------------------------ trapezoid
def test_trapezoid_dwells_cruises_and_reverses():
    ref = Trapezoid(amplitude=[1e-3, 1e-3], speed=[5e-3, 5e-3], acceleration=[0.05, 0.05], dwell=[0.5, 0.6])
    # stroke 2 mm >= v²/a = 0.5 mm: t_m = D/v + v/a = 0.4 + 0.1 s; period 2 (t_m + t_w)
    np.testing.assert_allclose(ref.period, [2.0, 2.2], rtol=1e-12)
    dt = 1e-4
    t = np.arange(0.0, 4.4, dt)
    s = ref.sample(t)
    assert np.max(np.abs(s.v)) == pytest.approx(5e-3, rel=1e-12)
    assert np.max(np.abs(s.a)) == pytest.approx(0.05, rel=1e-12)
    np.testing.assert_allclose(s.q.min(axis=0), -1e-3, rtol=1e-12)
    np.testing.assert_allclose(s.q.max(axis=0), 1e-3, rtol=1e-12)
    # the dwells: at rest on each end for `dwell` s (X: [0, 0.5) at -A, [1.0, 1.5) at +A)
    for lo, hi, q in ((0.0, 0.5, -1e-3), (1.0, 1.5, 1e-3), (2.0, 2.5, -1e-3)):
        w = (t >= lo + dt) & (t < hi - dt)
        np.testing.assert_allclose(s.q[w, 0], q, rtol=0, atol=1e-15)
        assert np.all(s.v[w, 0] == 0) and np.all(s.a[w, 0] == 0)
    # q̇_d is the derivative of q_d: central difference error a·dt/2 at the acceleration's jumps, else O(dt²)
    dq = (s.q[2:] - s.q[:-2]) / (2 * dt)
    np.testing.assert_allclose(dq, s.v[1:-1], atol=0.05 * dt)
    assert list(velocity_reversals(ref, 0.0, 4.4, 1e-3)) == [3, 3]  # at 1, 2, 3 s (X); 1.1, 2.2, 3.3 s (Y)


def test_trapezoid_on_a_short_stroke_is_triangular_and_a_zero_amplitude_holds():
    ref = Trapezoid(amplitude=[1e-4, 0.0], speed=0.05, acceleration=1.0, dwell=0.0, offset=[0.0, 0.3])
    # D = 0.2 mm < v²/a = 2.5 mm: peak √(D a) = 14.1 mm/s, t_m = 2 √(D/a)
    s = ref.sample(np.arange(0.0, 0.06, 1e-5))
    assert np.max(np.abs(s.v[:, 0])) == pytest.approx(np.sqrt(2e-4 * 1.0), rel=1e-3)
    np.testing.assert_allclose(ref.period[0], 4 * np.sqrt(2e-4), rtol=1e-12)
    assert np.all(s.q[:, 1] == 0.3) and np.all(s.v[:, 1] == 0)


def test_a_preset_declares_a_trapezoid_and_its_errors_name_the_key(xy):
    table = {"kind": "trapezoid", "amplitude": [1e-3, 1e-3], "speed": [5e-3, 5e-3], "acceleration": [0.05, 0.05],
             "dwell": [0.5, 0.5]}
    p = with_reference(xy, table)
    assert isinstance(p.build_reference(), Trapezoid)
    assert p.build_reference()(0.0).q.tolist() == [-1e-3, -1e-3]
    cases = [({"speed": [0.0, 5e-3]}, r"xy_table.toml': reference.speed must be > 0; got \[0"),
             ({"amplitude": [-1e-3, 1e-3]}, r"reference.amplitude must be >= 0; got \[-0.001"),
             ({"dwell": [-1.0, 0.5]}, r"reference.dwell must be >= 0; got \[-1"),
             ({"frequency": [1.0, 1.0]}, r"reference.frequency does not apply to kind 'trapezoid'")]
    for change, message in cases:
        with pytest.raises(ValueError, match=message):
            with_reference(xy, {**table, **change})
    with pytest.raises(ValueError, match=r"reference.acceleration is required for kind 'trapezoid'"):
        with_reference(xy, {k: v for k, v in table.items() if k != "acceleration"})
    with pytest.raises(ValueError, match=r"reference.kind must be .*'trapezoid'; got 'trapezium'"):
        with_reference(xy, {**table, "kind": "trapezium"})
    # from the command line: --set replaces the key in the preset
    q = p.with_overrides({"reference.speed": [2e-3, 2e-3]})
    assert q.build_reference().speed.tolist() == [2e-3, 2e-3]


# ----------------------------------------------------------- tuning window
def test_velocity_reversals_of_a_sinusoid_are_the_zeros_of_its_cosine():
    ref = Sinusoid([2e-3, 2e-3], [0.2, 0.25])
    # q̇ ∝ cos(ω t) changes sign at (k + 1/2) π / ω: X at 7.85, 23.6, 39.3 s; Y at 6.28, 18.8, 31.4, 44.0 s
    assert list(velocity_reversals(ref, 2.0, 10.0, 1e-3)) == [1, 1]
    assert list(velocity_reversals(ref, 2.0, 40.0, 1e-3)) == [3, 3]


def test_the_tuning_window_holds_three_reversals_per_joint(xy, arm):
    assert tuning.REVERSALS == 3
    # default: the preset's duration (60 s on XY holds 4 and 5): kept
    assert window(xy, None, 2.0) == (60.0, 2.0)
    # 10 s lengthened: X's third reversal at 2.5 π / 0.2 = 39.27 s, plus 5 % of the 37.27 s span
    ten = with_reference(xy, None, 10.0, 2.0)
    span, _ = window(ten, None, 2.0)
    assert span == pytest.approx(39.27 + 0.05 * 37.27, abs=2e-3)
    assert min(velocity_reversals(xy.build_reference(), 2.0, span, 1e-3)) >= 3
    with pytest.raises(ValueError, match=r"tune.duration \(--duration\) = 10 s holds 1 velocity reversal\(s\) of "
                                         r"joint 'x'.*at least 3 per moving joint.*use a duration >= 41.1"):
        window(xy, 10.0, 2.0)
    assert window(xy, 10.0, 2.0, reversals=0) == (10.0, 2.0)
    assert window(arm, 20.0, 2.0)[0] == 20.0  # the arm's third reversal at 2.5 π / 0.4 = 19.63 s
    with pytest.raises(ValueError, match=r"tune.reversals \(--reversals\) must be an integer >= 0.*got -1"):
        window(arm, None, 2.0, reversals=-1)


@pytest.mark.slow  # ~22 CPU-s: MinimumJerk samples its 2e6 points of the 1000 s search one by one (issue 22's budget)
def test_a_point_to_point_reference_is_refused_as_a_tuning_window(arm):
    jerk = with_reference(arm, {"kind": "minimum_jerk", "start": [0.0, 0.0], "goal": [0.1, 0.1],
                                "move_duration": 1.0}, 5.0, 0.0)
    with pytest.raises(ValueError, match=r"does not reverse its velocity 3 times within 1000 s"):
        window(jerk, None, 0.0)


def test_tune_refuses_a_window_with_too_few_reversals(arm):
    with pytest.raises(ValueError, match=r"tune.duration \(--duration\) = 0.5 s holds 0 velocity reversal"):
        tuning.tune(arm, "pd", None, trials=1, plants=0, duration=0.5, transient=0.1, progress=False)
    settings, _ = tuning.search._settings(arm, 1, 1, 0, 0.3, 0, None, None)
    assert settings["duration"] == 30.0 and settings["reversals"] == 3 and settings["stribeck_range"] == 2.0


# -------------------------------------------------------------- spectral
@pytest.mark.parametrize("f, expected", [(20.0, 0.0), (45.0, 0.0), (55.0, 1.0), (120.0, 1.0), (400.0, 1.0)])
def test_spectral_chattering_of_a_pure_sine_against_its_closed_form(f, expected):
    """A sinusoid of amplitude A has RMS A/√2: all of it above the cutoff (50 Hz at 1 kHz), none below."""
    dt = 1e-3
    assert SPECTRAL_CUTOFF_FRACTION / dt == pytest.approx(50.0)
    t = np.arange(20_000) * dt
    u = 3.0 * np.sin(2 * np.pi * f * t + 0.3)[:, None] + 40.0 * np.sin(0.2 * t)[:, None]  # plus a slow large command
    got = high_frequency_rms(u, dt) / (3.0 / np.sqrt(2))
    # the Hann window's main lobe is ±2 bins (0.1 Hz) and its side lobes fall as 1/f³: 5 Hz off the cutoff the
    # leakage is below 1e-6 of the amplitude
    np.testing.assert_allclose(got, expected, atol=1e-6)


def test_spectral_chattering_of_white_noise_and_the_cutoff():
    rng = np.random.default_rng(0)
    dt = 1e-3
    u = rng.normal(0.0, 2.0, (40_000, 3))
    # a flat spectrum above f_c holds 1 − 2 f_c T of the variance: 0.9 at 50 Hz; sampling error about 0.5 %
    np.testing.assert_allclose(high_frequency_rms(u, dt), 2.0 * np.sqrt(0.9), rtol=0.02)
    np.testing.assert_allclose(high_frequency_rms(u, dt, cutoff=250.0), 2.0 * np.sqrt(0.5), rtol=0.02)
    with pytest.raises(ValueError, match=r"high_frequency_rms.cutoff must be in \(0, 500\) Hz.*got 500"):
        high_frequency_rms(u, dt, cutoff=500.0)
    with pytest.raises(ValueError, match=r"high_frequency_rms.dt must be > 0 s; got 0"):
        high_frequency_rms(u, 0.0)


def test_the_metered_spectral_figure_is_the_logged_commands(arm):
    """The tuner's spectral figure (kept commands) equals metrics.high_frequency_rms on the logged u."""
    from adaptive_rb.batch import simulate_batch

    draws = tuning._plants(arm, 1, 0.3, 0)
    ctrl = tuning._Metered(tuning._build(arm, "adrc", arm.gains("adrc"), arm.build_plant()), 0.1, None, 302)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = simulate_batch(draws.batch_plant(arm), [ctrl], arm.build_reference(), 0.4, transient=0.1, record=True)
    u = res.trace["u"][100:]  # t = k·T >= 0.1 s
    dt = arm.simulation["control_dt"]
    expected = high_frequency_rms(u, dt)
    assert np.all(expected > 0)
    np.testing.assert_allclose(ctrl.spectral(dt), expected, rtol=1e-12)


# ------------------------------------------------------------- held out
def test_held_out_inputs_are_refused_by_name(arm):
    with pytest.raises(ValueError, match=r"HeldOut.seed must differ from the tuning seed.*got 3 for both"):
        evaluate_held_out(arm, {"pd": {}}, HeldOut(seed=3), tuning_seed=3)
    with pytest.raises(ValueError, match=r"HeldOut.references: the label 'preset'"):
        HeldOut({"preset": {"kind": "sinusoid"}})
    with pytest.raises(ValueError, match=r"HeldOut.references\['fast'\] must give its kind"):
        HeldOut({"fast": {"amplitude": 1.0}})
    with pytest.raises(ValueError, match=r"HeldOut.perturb must be in \[0, 1\); got 1.5"):
        HeldOut(perturb=1.5)
    with pytest.raises(ValueError, match=r"HeldOut.stribeck_range must be finite and >= 1.*got 0.5"):
        HeldOut(stribeck_range=0.5)
    with pytest.raises(ValueError, match=r"HeldOut.duration must be > HeldOut.transient \(2 s\); got 1"):
        HeldOut(duration=1.0)
    with pytest.raises(ValueError, match=r"HeldOut.references\['trap'\]: .*reference.speed must be > 0; got"):
        evaluate_held_out(arm, {"pd": {}}, HeldOut({"trap": {"kind": "trapezoid", "amplitude": 0.1, "speed": 0.0,
                                                               "acceleration": 1.0}}, plants=0, duration=0.3,
                                                   transient=0.1, reversals=0))


def test_held_out_runs_every_table_on_every_reference_and_plant(arm):
    trap = {"kind": "trapezoid", "amplitude": [0.05, 0.05], "speed": [0.3, 0.3], "acceleration": [3.0, 3.0],
            "dwell": [0.05, 0.05]}
    held = HeldOut({"trap": trap}, plants=2, perturb=0.4, seed=11, duration=0.6, transient=0.1, reversals=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        out = evaluate_held_out(arm, {"pd": arm.gains("pd"), "adrc": arm.gains("adrc")}, held, tuning_seed=0)
    assert set(out["controllers"]) == {"pd", "adrc"}
    assert set(out["controllers"]["pd"]) == {"preset", "trap"}
    # t_m = D/v + v/a = 0.433 s: out from 0.05 s, back from 0.533 s: one reversal in [0.1, 0.6] s
    assert out["references"]["trap"]["reversals"] == [1, 1]
    for name in ("pd", "adrc"):
        for label in ("preset", "trap"):
            e = out["controllers"][name][label]
            rms = np.asarray(e["rms_error"])
            assert rms.shape == (3, 2) and np.all(rms > 0)
            np.testing.assert_allclose(e["rms_worst"], rms[1:].max(axis=0))
            assert len(e["chattering_spectral_worst"]) == 2 and min(e["chattering_spectral_worst"]) > 0
    # the nominal row is the run a user gets on that reference (Preset.simulate, the same builder): batch and
    # single-run paths agree to round-off (tests/test_batch.py: 1e-9)
    from adaptive_rb.metrics import rms_error

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        single = with_reference(arm, trap, 0.6, 0.1).simulate("adrc", progress=False)
    np.testing.assert_allclose(out["controllers"]["adrc"]["trap"]["rms_nominal"], rms_error(single, 0.1), rtol=1e-9)
    assert out["controllers"]["adrc"]["trap"]["rms_nominal"] != out["controllers"]["adrc"]["preset"]["rms_nominal"]
    # held-out plants: another seed and the wider v_s range
    vs = np.asarray(out["plants"]["stribeck_velocity"])
    np.testing.assert_array_equal(vs[0], arm.build_plant().friction.stribeck_velocity)
    assert np.all(vs[1:] != vs[0]) and np.all(vs[1:] / vs[0] <= 2.5) and np.all(vs[1:] / vs[0] >= 0.4)
    assert out["verdict"]["no_tuned_table_degraded"] == (not out["verdict"]["degraded"])
