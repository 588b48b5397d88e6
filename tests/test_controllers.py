"""Controller contract, batching, errors, funnel bookkeeping and a closed-loop sanity check."""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from adaptive_rb.controllers import (CONTROLLER_NAMES, RobustAdaptiveController, check_controller,
                                     controller_parameters, make_controller)
from adaptive_rb.model import load_robot
from adaptive_rb.reference import Reference
from adaptive_rb.terms import FunnelBoundary, FunnelCompensator

URDF = Path(__file__).resolve().parent.parent / "urdf" / "two_link_arm.urdf"


@pytest.fixture(scope="module")
def two_link_arm():
    return load_robot(str(URDF))


class IdentityRobot:
    """A stand-in rigid body for any n: M = I, C = 0, G = const (for the contract at large n)."""

    def __init__(self, n):
        self.nv, self.name = n, f"identity{n}"

    def mass_matrix(self, q):
        return np.eye(self.nv)

    def coriolis_matrix(self, q, v):
        return np.zeros((self.nv, self.nv))

    def gravity(self, q):
        return np.full(self.nv, 0.3)


class Truth:
    def __init__(self, n, robot):
        from types import SimpleNamespace
        self.robot = robot
        self.friction = SimpleNamespace(force=lambda v: 0.2 * np.sign(v) + 0.1 * v)
        self.deadzone = SimpleNamespace(right=np.full(n, 0.3), left=np.full(n, -0.2))
        self.disturbance = lambda t: np.full(n, 0.05 * np.sin(t))


def build(name, n, robot=None, **gains):
    if robot is None and name.startswith("passivity"):  # the Slotine–Li laws need a Pinocchio model
        from adaptive_rb.model import chain_urdf
        robot = load_robot(chain_urdf(n))
    robot = robot if robot is not None else IdentityRobot(n)
    return make_controller(name, n, 1e-3, robot=robot, plant_truth=Truth(n, robot), **gains)


@pytest.mark.parametrize("n", [2, 7, 30])
@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_every_registered_controller_passes_check_controller(name, n, two_link_arm):
    robot = two_link_arm if n == 2 else None
    check_controller(build(name, n, robot))


def test_robust_adaptive_with_explicit_funnel_and_floored_gap_passes():
    check_controller(build("robust_adaptive", 3, funnel_initial=50.0, funnel_gap_floor=0.5))
    check_controller(build("adaptive", 3, compensation=["deadzone"], regressor="local", friction_velocity="desired"))


def random_inputs(rng, B, n, steps):
    q = rng.normal(scale=0.1, size=(steps, B, n))
    v = rng.normal(scale=0.1, size=(steps, B, n))
    refs = [Reference(*(rng.normal(scale=0.1, size=(B, n)) for _ in range(3))) for _ in range(steps)]
    return q, v, refs


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_batch_of_five_equals_five_single_runs(name, two_link_arm):
    n, B, steps = 2, 5, 30
    q, v, refs = random_inputs(np.random.default_rng(7), B, n, steps)
    batched = build(name, n, two_link_arm, **({"ki": 5.0} if name == "pid" else {}))
    single = build(name, n, two_link_arm, **({"ki": 5.0} if name == "pid" else {}))
    ub, diag_b = [], []
    for k in range(steps):
        ub.append(batched.update(k * 1e-3, q[k], v[k], refs[k]).copy())
        diag_b.append({key: np.array(val) for key, val in batched.diagnostics.items()})
    for b in range(B):
        single.reset()
        for k in range(steps):
            ref = Reference(refs[k].q[b], refs[k].v[b], refs[k].a[b])
            u = single.update(k * 1e-3, q[k, b], v[k, b], ref)
            # element-wise kernels; only reductions over joints (norms) may round differently
            np.testing.assert_allclose(u, ub[k][b], rtol=1e-15, atol=1e-15)
            for key, val in single.diagnostics.items():
                np.testing.assert_allclose(val, diag_b[k][key][b], rtol=1e-15, atol=1e-15, err_msg=key)


def test_reset_with_batch_fixes_the_shape_and_shared_reference_broadcasts():
    ctrl = build("robust_adaptive", 3)
    ctrl.reset(batch=4)
    ref = Reference(np.zeros(3), np.zeros(3), np.zeros(3))
    u = ctrl.update(0.0, np.full((4, 3), 0.01), np.zeros((4, 3)), ref)
    assert u.shape == (4, 3)
    assert ctrl.diagnostics["bound_estimate"].shape == (4, 3, 4)
    with pytest.raises(ValueError, match=r"q and v must have shape \(4, 3\)"):
        ctrl.update(1e-3, np.zeros(3), np.zeros(3), ref)
    with pytest.raises(ValueError, match=r"batch must be an integer >= 1"):
        ctrl.reset(batch=0)


def test_diagnostics_split_sums_to_the_command():
    ctrl = build("robust_adaptive", 3)
    rng = np.random.default_rng(3)
    for k in range(20):
        ctrl.update(k * 1e-3, rng.normal(size=3) * 0.01, rng.normal(size=3) * 0.01,
                    Reference(np.zeros(3), np.zeros(3), np.zeros(3)))
    d = ctrl.diagnostics
    parts = sum(d[k] for k in ("u_feedback", "u_bound", "u_friction", "u_finite_time", "u_switching", "u_funnel"))
    np.testing.assert_allclose(parts, d["u_d"], rtol=1e-12, atol=1e-15)
    expected_u = d["u_d"] + np.where(d["u_d"] > 0, d["deadzone_right"], d["deadzone_left"])
    np.testing.assert_allclose(d["u"], expected_u, rtol=1e-15)
    assert d["bound_estimate"].shape == (3, 4) and d["friction_estimate"].shape == (3, 3)


def test_ablation_reports_zeros_for_modules_that_are_off():
    ctrl = build("adaptive_no_comp", 2)
    for k in range(2):  # K̂(0) = 0: the bound term acts from the second step
        ctrl.update(k * 1e-3, np.array([0.1, -0.1]), np.zeros(2), Reference(np.zeros(2), np.zeros(2), np.zeros(2)))
    d = ctrl.diagnostics
    for key in ("u_friction", "u_funnel", "deadzone_right", "deadzone_left", "friction_estimate", "funnel_gain"):
        np.testing.assert_array_equal(d[key], 0.0, err_msg=key)
    np.testing.assert_array_equal(d["u"], d["u_d"])
    assert np.any(d["u_bound"] != 0)


def test_funnel_outside_switches_off_freezes_and_counts():
    n = 2
    funnel = FunnelCompensator(n, FunnelBoundary(n, final=0.01, decay_rate=1.0, initial=0.1), 5.0, 0.0,
                               initial_gain=1.0)
    ctrl = RobustAdaptiveController(n, 1e-3, slope=1.0, feedback_gain=1.0, funnel=funnel)
    ref = Reference(np.zeros(n), np.zeros(n), np.zeros(n))
    v = np.array([0.01, 5.0])   # joint 0 inside (|s| = 0.01 < F), joint 1 far outside
    with pytest.warns(RuntimeWarning, match=r"joint\(s\) \[1\]"):
        ctrl.update(0.0, np.zeros(n), v, ref)
    for k in range(1, 10):
        ctrl.update(k * 1e-3, np.zeros(n), v, ref)
        d = ctrl.diagnostics
        assert np.all(np.isfinite(d["u"]))
        assert d["u_funnel"][1] == 0.0 and d["u_funnel"][0] < 0
        np.testing.assert_array_equal(d["outside_funnel"], [0.0, 1.0])
    st = ctrl.state
    np.testing.assert_array_equal(st.outside_count, [0, 10])
    assert st.funnel_gain[1] == 1.0 and st.funnel_gain[0] > 1.0   # frozen outside, adapting inside
    ctrl.reset()
    np.testing.assert_array_equal(ctrl.state.outside_count, [0, 0])
    np.testing.assert_array_equal(ctrl.state.funnel_gain, [1.0, 1.0])


def test_funnel_initial_chosen_from_the_first_state_without_warning():
    ctrl = build("robust_adaptive", 2, funnel_final=0.01)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ctrl.update(0.0, np.array([0.5, 0.0]), np.zeros(2), Reference(np.zeros(2), np.zeros(2), np.zeros(2)))
    s0 = ctrl.diagnostics["s"]
    np.testing.assert_allclose(ctrl.state.funnel_initial, np.maximum(2 * np.abs(s0), 0.1))
    assert ctrl.diagnostics["outside_funnel"].sum() == 0


# ------------------------------------------------------------------ errors
@pytest.mark.parametrize("name, gains, match", [
    ("adaptive", {"slope": [1.0, 2.0, 3.0]}, r"SlidingSurface\.slope must be a scalar or have shape \(2,\)"),
    ("adaptive", {"feedback_gain": -1.0}, r"Feedback\.feedback_gain must be > 0"),
    ("robust_adaptive", {"finite_time_exponent": 1.5}, r"FiniteTimeTerm\.exponent must be in \(0, 1\)"),
    ("robust_adaptive", {"funnel_initial": 0.01, "funnel_final": 0.01}, r"FunnelBoundary\.initial must be > final"),
    ("adaptive", {"bound_leakage": [-1, 0, 0, 0]}, r"BoundAdaptation\.leakage must be >= 0"),
    ("adaptive", {"compensation": ["friction", "stiction"]}, r"adaptive\.compensation must be a subset"),
    ("pid", {"integral_limit": 0.0}, r"PIDController\.integral_limit must be > 0"),
    ("pd", {"kp": [1.0, -1.0]}, r"PDController\.kp must be >= 0"),
    ("adaptive_no_comp", {"stribeck_velocity": 0.1},
     r"controller 'adaptive_no_comp' has no gain 'stribeck_velocity'.* Valid keys: .*slope"),
    ("adaptive", {"slop": 1.0}, r"controller 'adaptive' has no gain 'slop'; did you mean 'slope'\?"),
])
def test_bad_gains_are_named(name, gains, match):
    with pytest.raises(ValueError, match=match):
        build(name, 2, **gains)


def test_unknown_controller_name():
    with pytest.raises(ValueError, match=r"unknown controller 'robust_adaptiv'; did you mean 'robust_adaptive'"):
        make_controller("robust_adaptiv", 2, 1e-3)
    with pytest.raises(ValueError, match=r"unknown controller"):
        controller_parameters("pdd")
    assert "funnel_final" in controller_parameters("robust_adaptive")
    assert "funnel_final" not in controller_parameters("adaptive")


def test_model_based_needs_a_robot():
    with pytest.raises(ValueError, match=r"model_based: this controller needs robot="):
        make_controller("model_based", 2, 1e-3)


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
@pytest.mark.parametrize("where, bad, match", [
    ("q", np.nan, r"q contains NaN at joint 1, t = 0\.5 s"),
    ("v", np.inf, r"v contains inf at joint 1, t = 0\.5 s"),
    ("ref.a", np.nan, r"ref\.a contains NaN at joint 1, t = 0\.5 s"),
])
def test_non_finite_inputs_are_errors(name, where, bad, match, two_link_arm):
    ctrl = build(name, 2, two_link_arm)
    q, v = np.zeros(2), np.zeros(2)
    ref = {"q": np.zeros(2), "v": np.zeros(2), "a": np.zeros(2)}
    target = q if where == "q" else v if where == "v" else ref[where.split(".")[1]]
    target[1] = bad
    with pytest.raises(ValueError, match=match):
        ctrl.update(0.5, q, v, Reference(**ref))


def test_wrong_input_shape_is_an_error():
    ctrl = build("adaptive", 2)
    with pytest.raises(ValueError, match=r"q must have shape \(2,\) or \(B, 2\); got \(3,\)"):
        ctrl.update(0.0, np.zeros(3), np.zeros(2), Reference(np.zeros(2), np.zeros(2), np.zeros(2)))


# --------------------------------------------------------------- closed loop
@pytest.mark.parametrize("name, tol", [("pd", 1e-2), ("model_based", 1e-2), ("adaptive", 0.1)])
def test_two_link_arm_tracks_a_sinusoid(name, tol, two_link_arm):
    """1 kHz control, 10 semi-implicit Euler substeps, no friction/deadzone: |e| < tol after 2 s.

    The bare URDF has small inertias (M ~ 0.01–0.05 kg·m²), so the gains stay modest.
    """
    robot = two_link_arm
    dt, steps, sub = 1e-3, 2000, 10
    gains = {"pd": {"kp": 20.0, "kd": 1.0, "gravity_compensation": True},
             "model_based": {"slope": 20.0, "feedback_gain": 1.0}}.get(
        # slow bound adaptation: K̂_1 ‖q̈_r‖ contains Λ‖ė‖, so a fast K̂ makes the bound term a
        # sampled high-gain relay that diverges on this light arm at 1 kHz
        name, {"slope": 10.0, "feedback_gain": 1.0, "bound_adaptation_rate": 0.05, "boundary_layer": 0.1,
               "finite_time_gain": 0.2})
    ctrl = make_controller(name, 2, dt, robot=robot, **gains)
    amp, w = np.array([0.1, 0.15]), 0.4
    q, v = np.array([0.05, -0.05]), np.zeros(2)
    errors = []
    for k in range(steps):
        t = k * dt
        ref = Reference(amp * np.sin(w * t), amp * w * np.cos(w * t), -amp * w * w * np.sin(w * t))
        u = ctrl.update(t, q, v, ref)
        for _ in range(sub):
            v = v + dt / sub * robot.forward_dynamics(q, v, u)
            q = q + dt / sub * v
        errors.append(np.abs(q - ref.q).max())
    assert np.all(np.isfinite(errors))
    assert max(errors[-200:]) < tol, (name, max(errors[-200:]))
