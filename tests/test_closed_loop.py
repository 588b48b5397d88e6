"""Closed-loop behaviour of every controller on the paper's plants (friction, deadzone,
disturbance, quantized differenced encoders), and on 7- and 30-joint arms.

Runs are 10 s at 1 kHz with the RMS taken after the presets' 2 s transient; the
figures quoted below are the ones measured for these exact runs.
"""
import numpy as np
import pytest

import adaptive_rb as ar
from adaptive_rb.controllers import make_controller
from adaptive_rb.experiments import default_controllers
from adaptive_rb.metrics import chattering, degradations, funnel_violations, rms_error
from adaptive_rb.model import chain_urdf

DURATION, TRANSIENT = 10.0, 2.0
_CACHE = {}

#: The runs of the default test tier: the paper's law on both paper plants (10 s each); every other
#: controller's 10 s run, and the longer runs, are in the slow tier (pyproject: -m "not slow").
FAST = {("xy_table", "robust_adaptive"), ("two_link_arm", "robust_adaptive")}
slow = pytest.mark.slow


def tiered(params):
    """``params`` as pytest params, those outside :data:`FAST` marked slow."""
    return [pytest.param(*p, marks=() if p in FAST else slow) for p in params]


def run(preset_name, controller, duration=DURATION, overrides=None, **gains):
    key = (preset_name, controller, duration, repr(overrides), repr(sorted(gains.items())))
    if key not in _CACHE:
        p = ar.load_preset(preset_name)
        if overrides:
            p = p.with_overrides(overrides)
        plant = p.build_plant()
        ctrl = p.build_controller(controller, plant=plant, **gains)
        _CACHE[key] = ar.simulate(plant, ctrl, p.build_reference(), duration, progress=False)
    return _CACHE[key]


def rms(preset_name, controller, **kw):
    return rms_error(run(preset_name, controller, **kw), TRANSIENT)


# ----------------------------------------------------------------- bounds
# RMS bounds per joint, m (XY table) or rad (arm). Measured (10 s, stick–slip reversals
# located inside the step): XY table, µm: pd 35/33, pid 2.0/2.2, model_based 0.8/2.0,
# sliding_mode 9.0/8.1, adaptive_no_comp 194/149, adaptive 4.97/3.72, robust_adaptive 4.71/3.52
# (5.8/4.8 and 5.0/3.9 before the preset's deadzone box d̄ = 12/6 N; the bounds are unchanged).
# Arm, mrad: pd 14.5/5.1, pid 0.19/0.26, model_based 0.008/0.019, sliding_mode 0.46/1.08,
# adaptive_no_comp 2.1/2.2, adaptive 1.18/0.62, robust_adaptive 0.71/0.47 (ρ̂(0) = [10, 1.6] and
# the K̂ leakage of the preset; 0.54/0.39 with the earlier ρ̂(0) = [20, 3.2], whose elbow leaves the
# funnel at 9.2 s, see the preset).
# Each bound is 1.5× the larger joint's figure: tight enough that a sign error, a lost module
# or a halved gain fails it. The sign sliding modes' figures are converged in the step size
# (1, 4, 16 substeps: XY 9.04/8.12, 9.24/8.08, 9.15/8.12 µm; arm 0.46/1.08, 0.47/1.10,
# 0.46/1.09 mrad) and their bounds are 1.5× the 16-substep figure. The first-order reversals
# before gave 3.7/4.5 µm and 0.34/0.75 mrad at 1 substep, a step-size artefact: the same code
# gave 9.0 µm (X) and 0.46/1.08 mrad at 16 substeps.
BOUNDS = {
    ("xy_table", "pd"): 53e-6, ("xy_table", "pid"): 3.4e-6, ("xy_table", "model_based"): 3.0e-6,
    ("xy_table", "sliding_mode"): 13.7e-6, ("xy_table", "adaptive_no_comp"): 291e-6,
    ("xy_table", "adaptive"): 9.5e-6, ("xy_table", "robust_adaptive"): 7.5e-6,
    ("two_link_arm", "pd"): 22e-3, ("two_link_arm", "pid"): 0.38e-3, ("two_link_arm", "model_based"): 0.033e-3,
    ("two_link_arm", "sliding_mode"): 1.6e-3, ("two_link_arm", "adaptive_no_comp"): 3.2e-3,
    ("two_link_arm", "adaptive"): 1.8e-3, ("two_link_arm", "robust_adaptive"): 0.81e-3,
}


@pytest.mark.parametrize("preset_name, controller", tiered(BOUNDS))
def test_every_controller_tracks_within_its_bound(preset_name, controller):
    res = run(preset_name, controller)
    assert res.status == "ok"
    r = rms_error(res, TRANSIENT)
    assert np.all(r < BOUNDS[preset_name, controller]), r


@slow
def test_pd_error_is_set_by_stiction_over_stiffness():
    """PD holds the XY table where (F_s + d_r)/k_p balances: 36 µm on X, 36 µm on Y."""
    p = ar.load_preset("xy_table")
    fr, dz, kp = p.section("plant", "friction"), p.section("plant", "deadzone"), p.gains("pd")["kp"]
    stick = (np.array(fr["static"]) + np.array(dz["right"])) / np.array(kp)
    r = rms("xy_table", "pd")
    assert np.all((0.6 * stick < r) & (r < 1.2 * stick)), (r, stick)


@slow
@pytest.mark.parametrize("preset_name", ["xy_table", "two_link_arm"])
def test_orderings_of_the_adaptive_family(preset_name):
    """Oracle < robust adaptive < adaptive < adaptive without compensation, on every joint (10 s).

    Over the XY table's full 60 s the oracle's Y error grows to 3.6 µm, above robust adaptive's
    2.6 µm: there the encoder and the stick at reversals, not the model, limit it.
    """
    r = {c: rms(preset_name, c) for c in ("model_based", "robust_adaptive", "adaptive", "adaptive_no_comp")}
    assert np.all(r["robust_adaptive"] < r["adaptive"]), r
    assert np.all(r["adaptive"] < 0.7 * r["adaptive_no_comp"]), r  # measured 0.03 (XY), 0.55 and 0.28 (arm)
    assert np.all(r["model_based"] < r["robust_adaptive"]), r


@slow
@pytest.mark.parametrize("plant, larger", [
    ({}, "friction"),  # the preset: F_s = 30/15 N against deadzones of 6/3 N
    # a drive with a 5x wider dead band, so its d̄ is too: twice its largest width, as the preset's
    # 12 / 6 N are twice the preset's 6 / 3 N (the preset's box would cut the truth off)
    ({"plant.friction.coulomb": [4.0, 2.0], "plant.friction.static": [6.0, 3.0],
      "plant.deadzone.right": [30.0, 15.0], "plant.deadzone.left": [-25.0, -12.0],
      "controllers.adaptive.deadzone_limit": [[60.0, 60.0], [30.0, 30.0]]}, "deadzone"),
])
def test_the_larger_nonlinearitys_compensation_matters_more(plant, larger):
    """Paper Fig. 5(g)(h) found the deadzone compensation mattered more on its rig. Here the
    ordering follows whichever nonlinearity is larger, and each alone beats none. Both together
    are not much better than the better one alone (measured, preset, 10 s: 4.97/3.72 µm with both,
    9.84/4.94 with friction only, 119/92 with the deadzone only; Y was 4.82 with both before the
    preset's deadzone box): the two sign-like feed-forwards share one identifiable sum."""
    kw = {"overrides": plant} if plant else {}
    only_dz = rms("xy_table", "adaptive", compensation=["deadzone"], **kw)
    only_fr = rms("xy_table", "adaptive", compensation=["friction"], **kw)
    both = rms("xy_table", "adaptive", **kw)
    none = rms("xy_table", "adaptive_no_comp", **kw)
    assert np.all(np.maximum(only_dz, only_fr) < none)
    if larger == "deadzone":
        assert np.all(only_dz < only_fr), (only_dz, only_fr)
    else:
        assert np.all(only_fr < only_dz), (only_fr, only_dz)
    assert np.all(both < none / 3), (both, none)


@pytest.mark.parametrize("preset_name", ["xy_table", "two_link_arm"])
def test_s_stays_inside_a_feasible_funnel(preset_name):
    res = run(preset_name, "robust_adaptive")
    assert np.all(funnel_violations(res, TRANSIENT) == 0)
    s, F = res.diagnostics["s"], res.diagnostics["funnel_boundary"]
    late = res.t >= TRANSIENT
    assert np.all(np.abs(s[late]) < F[late])


# Healthy after the transient (adaptive_rb.metrics.degradations, what `adaptive-rb compare` reports
# as "degraded"): never outside the funnel, at the saturation limit on at most 1 % of the steps,
# |u| within the URDF effort limits. Not listed, degraded by design: sign sliding mode on the arm
# (shoulder at ±10 N·m on 21 % of the steps: the exact sign of K = 8 N·m over 5.7 N·m of gravity).
HEALTHY = [("xy_table", c) for c in ("pd", "pid", "model_based", "sliding_mode", "adaptive_no_comp", "adaptive",
                                     "robust_adaptive")] + \
          [("two_link_arm", c) for c in ("pd", "pid", "model_based", "adaptive_no_comp", "adaptive", "robust_adaptive")]


@pytest.mark.parametrize("preset_name, controller", tiered(HEALTHY))
def test_runs_are_healthy_after_the_transient(preset_name, controller):
    """The arm's robust adaptive law with its earlier ρ̂(0) = [20, 3.2] (centre gain 0.6 m/T) fails
    this: its elbow oscillates at ~110 Hz from the 3.9 s reversal on and both commands saturate."""
    res = run(preset_name, controller)
    plant = ar.load_preset(preset_name).build_plant()
    reasons = degradations(res, TRANSIENT, saturation=plant.saturation.limit, effort=plant.robot.limits.effort)
    assert reasons == []


@slow
def test_the_arms_bound_estimate_does_not_drift_into_a_relay_over_60_s():
    """K̂'s ‖q̈_r‖ column sees the noise Λ r/T of q̈_r; with the constant columns' σ = 0.05 it drifted
    (shoulder 0.09 → 0.5 N·m·s²/rad by 45 s) and the adaptive law then sat at ±10 / ±5 N·m on 17 % and
    19 % of the steps. The preset's σ = 2σ* for that column keeps it healthy and the column bounded."""
    res = run("two_link_arm", "adaptive", duration=60.0)
    plant = ar.load_preset("two_link_arm").build_plant()
    assert degradations(res, TRANSIENT, saturation=plant.saturation.limit, effort=plant.robot.limits.effort) == []
    # 1/(γσ) = 20 s on the shoulder, so the column still settles between the windows (measured
    # 0.21 → 0.24 N·m·s²/rad); the relay multiplied it (0.51 → 2.4 with σ = 0.05)
    k1 = res.diagnostics["bound_estimate"][:, :, 0]
    mid, last = k1[(res.t >= 20) & (res.t < 40)].max(axis=0), k1[res.t >= 40].max(axis=0)
    assert np.all(last <= 1.5 * mid + 1e-9), (mid, last)


@pytest.mark.parametrize("preset_name", ["xy_table", "two_link_arm", *(pytest.param(r, marks=pytest.mark.slow) for r in ("panda", "ur5"))])
def test_every_default_controller_of_a_preset_builds(preset_name):
    """What `adaptive-rb compare PRESET` runs must build, adaptive_gain_matched (Γ + ρ̂(0)/ε_∞) included:
    on the UR5's last wrist joint (m = 0.049 kg·m²) Γ = 100 N·m·s/rad made it Γ T/m = 2.25, past the
    sampled loop's limit of 2, and compare stopped there."""
    p = ar.load_preset(preset_name)
    plant = p.build_plant()
    for name in default_controllers(p):
        assert p.build_controller(name, plant=plant).n_joints == plant.robot.nv, name


def test_leaving_an_infeasible_funnel_never_gives_nan():
    """ε_∞ = 1e-6 m/s is below the s noise: the funnel is left on most steps, u stays finite."""
    res = run("xy_table", "robust_adaptive", duration=3.0, funnel_final=1e-6, funnel_initial=1e-5)
    assert res.status == "ok"
    assert funnel_violations(res, 0.0).min() > 1000
    assert np.all(np.isfinite(res.u)) and np.all(np.isfinite(res.diagnostics["u_funnel"]))
    assert np.all(np.abs(res.u) <= ar.load_robot("xy_table").limits.effort * 10)


@slow
def test_robust_adaptive_chatters_far_less_than_sign_smc():
    """Total variation of u per second: robust adaptive ≪ sign-SMC at comparable error."""
    ra, smc = run("xy_table", "robust_adaptive"), run("xy_table", "sliding_mode")
    assert np.all(rms_error(ra, TRANSIENT) < 1.5 * rms_error(smc, TRANSIENT))
    assert np.all(chattering(ra, TRANSIENT) < chattering(smc, TRANSIENT) / 4)


@slow
def test_estimates_move_toward_the_truth_and_stay_bounded_over_300_s():
    """XY table at 10 mm, 2 rad/s (v ≫ v_s, so the Coulomb level is excited) with extra
    position noise, 300 s.

    While u_d and q̇ share their sign the deadzone width and the Coulomb level enter the
    plant only as their sum, so the sums d̂_r + F̂_c and |d̂_l| + F̂_c are what can
    converge (measured after 250 s: 28.7 vs 26 N and 24.0 vs 24 N on X, 13.1 vs 13 N and
    13.9 vs 12 N on Y). F̂_v is not checked: F_v v is 3 N at these speeds and its regressor v
    (0.02 m/s) is 50× smaller than the others', so at a rate shared by the three it barely moves.
    """
    ov = {"reference.amplitude": [0.01, 0.01], "reference.frequency": [2.0, 2.5],
          "plant.sensor.position_noise": [2e-7, 2e-7]}
    res = run("xy_table", "adaptive", duration=300.0, overrides=ov)
    p = ar.load_preset("xy_table")
    fr, dz = p.section("plant", "friction"), p.section("plant", "deadzone")
    d = res.diagnostics
    theta, d_r, d_l = d["friction_estimate"], d["deadzone_right"], d["deadzone_left"]
    end = res.t >= 250.0
    right = np.mean(d_r[end] + theta[end, :, 0], axis=0)
    left = np.mean(-d_l[end] + theta[end, :, 0], axis=0)
    true_right = np.array(dz["right"]) + np.array(fr["coulomb"])
    true_left = -np.array(dz["left"]) + np.array(fr["coulomb"])
    start_error = np.abs(true_right)  # estimates start at zero
    assert np.all(np.abs(right - true_right) < 0.25 * start_error), (right, true_right)
    assert np.all(np.abs(left - true_left) < 0.25 * true_left), (left, true_left)
    # bounded: no estimate grows over the last 100 s beyond what it reached by 200 s
    for name in ("friction_estimate", "deadzone_right", "deadzone_left", "bound_estimate"):
        x = np.abs(d[name])
        assert np.all(np.isfinite(x))
        mid, last = x[(res.t >= 100) & (res.t < 200)].max(axis=0), x[res.t >= 200].max(axis=0)
        assert np.all(last <= 1.1 * mid + 1e-9), name


@slow
def test_panda_tracks_with_the_same_controller_class():
    res = run("panda", "robust_adaptive", duration=5.0)
    ctrl = ar.load_preset("panda").build_controller("robust_adaptive")
    assert type(ctrl).__name__ == "RobustAdaptiveController"
    amp = ar.load_preset("panda").build_reference().amplitude
    r = rms_error(res, 1.0)
    # measured 0.07–8.1 mrad (joint 4: 4 % of its 0.2 rad): under 5 % of each joint's 0.2–0.3 rad amplitude
    assert np.all(r < 0.05 * amp), r / amp


@slow
def test_thirty_joint_chain():
    """A geared 30-joint planar chain (armature 1 kg·m², links 5 cm, 0.1 kg): the same class tracks.

    Measured: robust adaptive 6.2 % of the 0.05 rad amplitude (adaptive 7.4 %, PD 7.5 %).
    """
    n = 30
    robot = ar.load_robot(chain_urdf(n, length=0.05, mass=0.1), armature=1.0)
    plant = ar.Plant(robot, friction=ar.TustinFriction(0.2, 0.3, 0.1, 0.02, n_joints=n),
                     deadzone=ar.Deadzone(0.1, -0.1, n_joints=n))
    ref = ar.Sinusoid(np.full(n, 0.05), np.linspace(0.5, 1.5, n))
    gains = dict(slope=10.0, feedback_gain=30.0, boundary_layer=0.01, bound_adaptation_rate=0.01,
                 bound_leakage=0.05, regressor="local", finite_time_gain=0.1, friction_velocity="desired",
                 stribeck_velocity=0.02, deadzone_leakage=0.05)
    out = {}
    for name, extra in (("adaptive", {}), ("robust_adaptive", {"funnel_final": 0.2, "funnel_initial_gain": 3.0})):
        ctrl = make_controller(name, n, 1e-3, **gains, **extra)
        res = ar.simulate(plant, ctrl, ref, 3.0, progress=False)
        assert res.status == "ok"
        out[name] = rms_error(res, 1.0)
    assert np.all(out["robust_adaptive"] < 0.1 * 0.05), out["robust_adaptive"]
    assert out["robust_adaptive"].max() < out["adaptive"].max()


def test_simulate_resets_the_controller_and_reproduces_bit_for_bit():
    p = ar.load_preset("two_link_arm")
    plant = p.build_plant()
    ctrl = p.build_controller("robust_adaptive", plant=plant)
    a = ar.simulate(plant, ctrl, p.build_reference(), 1.0, progress=False)
    b = ar.simulate(plant, ctrl, p.build_reference(), 1.0, progress=False)
    assert np.array_equal(a.u, b.u) and np.array_equal(a.q, b.q)
    for key in a.diagnostics:
        assert np.array_equal(a.diagnostics[key], b.diagnostics[key]), key
