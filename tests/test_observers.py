"""The servo engineer's baselines: disturbance observer, linear ADRC, and the gain-matched adaptive law.

Each observer is checked on its defining property: on a 1-dof mass (a prismatic URDF, no
friction, ideal sensor, RK4 plant, which is exact for a constant force under the ZOH) a
step force F is estimated with the time constant its bandwidth sets and the position
error returns to zero; without the observer the same step leaves e = −F/K_p.
"""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import adaptive_rb as ar
from adaptive_rb.controllers import check_controller
from adaptive_rb.controllers.adrc import ADRCController, eso_gains
from adaptive_rb.controllers.dob import DisturbanceObserverController
from adaptive_rb.controllers.gain_matched import FUNNEL_KEYS, gain_matched_gains
from adaptive_rb.presets import load_preset
from adaptive_rb.reference import Hold, Reference

MASS = 10.0  # kg
SLIDER = f"""<robot name="slider"><link name="base"/>
<joint name="x" type="prismatic"><parent link="base"/><child link="cart"/><axis xyz="1 0 0"/>
<limit lower="-1" upper="1" effort="1e4" velocity="10"/></joint>
<link name="cart"><inertial><mass value="{MASS}"/>
<inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link></robot>"""
T = 1e-3
F = 50.0      # N, the step
T0 = 0.2      # s, its time (a control instant)
DURATION = 0.7


@pytest.fixture(scope="module")
def slider():
    return ar.load_robot(SLIDER)


def _run(robot, ctrl, duration=DURATION):
    plant = ar.Plant(robot, disturbance=ar.Disturbance(1, step=F, step_time=T0))
    return ar.simulate(plant, ctrl, Hold([0.0]), duration, progress=False)


def _time_to(t, y, level):
    """First time after T0 at which y reaches ``level`` (linear interpolation between samples)."""
    after = t >= T0 - 1e-12
    t, y = t[after], y[after]
    k = int(np.argmax(y >= level))
    assert y[k] >= level, f"never reached {level}"
    return t[k - 1] + (level - y[k - 1]) / (y[k] - y[k - 1]) * (t[k] - t[k - 1]) - T0


LEVEL = 1.0 - math.exp(-1.0)  # 63.2 %


# --- the contract ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("make", [
    lambda: DisturbanceObserverController(1, T, MASS),
    lambda: DisturbanceObserverController(3, T, [1.0, 2.0, 3.0], control_bandwidth=20.0, observer_bandwidth=0.0),
    lambda: ADRCController(1, T, MASS),
    lambda: ADRCController(3, T, [1.0, 2.0, 3.0], control_bandwidth=[10, 20, 30], observer_bandwidth=100.0),
])
def test_contract(make):
    check_controller(make())


@pytest.mark.parametrize("cls", [DisturbanceObserverController, ADRCController])
def test_a_batch_is_its_rows_run_alone(cls):
    rng = np.random.default_rng(3)
    B, n, steps = 3, 2, 40
    qs, vs = rng.normal(size=(steps, B, n)), rng.normal(size=(steps, B, n))
    refs = [Reference(*(rng.normal(size=n) for _ in range(3))) for _ in range(steps)]
    batch = cls(n, T, [2.0, 5.0])
    batch.reset(batch=B)
    alone = [cls(n, T, [2.0, 5.0]) for _ in range(B)]
    for k in range(steps):
        u = batch.update(k * T, qs[k], vs[k], refs[k])
        assert u.shape == (B, n)
        d = batch.diagnostics["disturbance_estimate"]
        for b in range(B):
            np.testing.assert_array_equal(u[b], alone[b].update(k * T, qs[k, b], vs[k, b], refs[k]))
            np.testing.assert_array_equal(d[b], alone[b].diagnostics["disturbance_estimate"])


@pytest.mark.parametrize("cls", [DisturbanceObserverController, ADRCController])
def test_bad_gains_are_refused_by_name(cls):
    name = cls.__name__
    with pytest.raises(ValueError, match=rf"{name}\.nominal_inertia must be > 0"):
        cls(2, T, [1.0, 0.0])
    with pytest.raises(ValueError, match=rf"{name}\.control_bandwidth must be <= 0.25/T = 250 rad/s.*joint 1"):
        cls(2, T, 1.0, control_bandwidth=[100.0, 300.0])
    with pytest.raises(ValueError, match=rf"{name}\.observer_bandwidth must be <= 1/T = 1000 rad/s"):
        cls(1, T, 1.0, observer_bandwidth=2000.0)
    with pytest.raises(ValueError, match=rf"{name}\.dt must be > 0"):
        cls(1, 0.0, 1.0)
    ctrl = cls(2, T, 1.0)
    with pytest.raises(ValueError, match="q contains NaN at joint 1"):
        ctrl.update(0.0, np.array([0.0, np.nan]), np.zeros(2), Reference(np.zeros(2), np.zeros(2), np.zeros(2)))
    with pytest.raises(ValueError, match=r"\(2,\)"):
        ctrl.update(0.0, np.zeros(3), np.zeros(3), Reference(np.zeros(3), np.zeros(3), np.zeros(3)))


def test_adrc_rejects_a_zero_observer_bandwidth():
    with pytest.raises(ValueError, match=r"ADRCController\.observer_bandwidth must be > 0"):
        ADRCController(1, T, 1.0, observer_bandwidth=0.0)


# --- the disturbance observer ---------------------------------------------------------------------------------

@pytest.mark.parametrize("w_q", [50.0, 200.0])
def test_dob_estimates_a_step_with_its_q_filter_time_constant(slider, w_q):
    ctrl = DisturbanceObserverController(1, T, MASS, control_bandwidth=50.0, observer_bandwidth=w_q)
    res = _run(slider, ctrl)
    d_hat = res.diagnostics["disturbance_estimate"][:, 0]
    assert np.all(d_hat[res.t < T0] == 0.0)
    # ZOH-exact first-order Q-filter: d̂(T0 + m T) = (1 − e^(−ω_Q m T)) F, 63 % at 1/ω_Q
    tau = _time_to(res.t, d_hat / F, LEVEL)
    assert tau == pytest.approx(1.0 / w_q, rel=0.10)
    np.testing.assert_allclose(d_hat[-1], F, rtol=1e-6)
    e = res.q[:, 0] - res.q_d[:, 0]
    assert np.max(np.abs(e)) > 0  # the step did push
    # 0.5 s after the step, 25 times the slowest time constant (1/50 s): the error is back at zero
    assert abs(e[-1]) < 1e-3 * F / ctrl.stiffness[0]


def test_dob_off_leaves_the_pd_steady_error(slider):
    ctrl = DisturbanceObserverController(1, T, MASS, control_bandwidth=50.0, observer_bandwidth=0.0)
    res = _run(slider, ctrl)
    assert np.all(res.diagnostics["disturbance_estimate"] == 0.0)
    e = res.q[:, 0] - res.q_d[:, 0]
    kp = MASS * 50.0 ** 2
    # M q̈ = u − F_d: at rest −K_p e = F, e = −F/K_p (the loop's time constant 1/ω_c = 20 ms, 25 of them)
    assert e[-1] == pytest.approx(-F / kp, rel=1e-3)


@pytest.mark.parametrize("ratio", [0.5, 2.0])
def test_dob_removes_the_step_with_a_wrong_nominal_inertia(slider, ratio):
    ctrl = DisturbanceObserverController(1, T, ratio * MASS, control_bandwidth=50.0, observer_bandwidth=200.0)
    res = _run(slider, ctrl, duration=1.2)
    e = res.q[:, 0] - res.q_d[:, 0]
    np.testing.assert_allclose(res.diagnostics["disturbance_estimate"][-1, 0], F, rtol=1e-4)
    assert abs(e[-1]) < 1e-3 * F / ctrl.stiffness[0]


# --- ADRC -----------------------------------------------------------------------------------------------------

def _ackermann_current_eso(w_o: float) -> np.ndarray:
    """L of the current estimator ε_(k+1) = (Φ − L H Φ) ε_k with poles (z − e^(−ω_o T))³ (Ackermann)."""
    Phi = np.array([[1.0, T, T * T / 2], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
    H = np.array([[1.0, 0.0, 0.0]])
    C = H @ Phi
    O = np.vstack([C, C @ Phi, C @ Phi @ Phi])
    beta = math.exp(-w_o * T)
    p = np.linalg.matrix_power(Phi - beta * np.eye(3), 3)
    return p @ np.linalg.solve(O, np.array([0.0, 0.0, 1.0]))


def _discrete_eso_step(w_o: float, steps: int) -> np.ndarray:
    """z_3/Δf of the discrete ESO for a step of f at a control instant: 1 − ε_3,k/Δf."""
    Phi = np.array([[1.0, T, T * T / 2], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
    L = _ackermann_current_eso(w_o)[:, None]
    A = (np.eye(3) - L @ np.array([[1.0, 0.0, 0.0]])) @ Phi
    eps, out = np.array([0.0, 0.0, 1.0]), []
    for _ in range(steps):
        out.append(1.0 - eps[2])
        eps = A @ eps
    return np.array(out)


def _continuous_t63(w_o: float) -> float:
    """Root of 1 − e^(−x)(1 + x + x²/2) = 1 − 1/e (x = ω_o t), by bisection."""
    lo, hi = 0.0, 10.0
    for _ in range(100):
        x = 0.5 * (lo + hi)
        lo, hi = (x, hi) if 1.0 - math.exp(-x) * (1 + x + x * x / 2) < LEVEL else (lo, x)
    return lo / w_o


@pytest.mark.parametrize("w_o", [100.0, 250.0, 800.0])
def test_eso_gains_place_a_triple_pole_at_exp_minus_w_o_t(w_o):
    np.testing.assert_allclose(eso_gains(w_o, T), _ackermann_current_eso(w_o), rtol=1e-7)
    Phi = np.array([[1.0, T, T * T / 2], [0.0, 1.0, T], [0.0, 0.0, 1.0]])
    A = (np.eye(3) - eso_gains(w_o, T)[:, None] @ np.array([[1.0, 0.0, 0.0]])) @ Phi
    np.testing.assert_allclose(np.poly(A), np.poly([math.exp(-w_o * T)] * 3), atol=1e-12)


@pytest.mark.parametrize("w_o", [100.0, 250.0])
def test_adrc_estimates_a_step_with_its_observer_response(slider, w_o):
    ctrl = ADRCController(1, T, MASS, control_bandwidth=w_o / 5, observer_bandwidth=w_o)
    res = _run(slider, ctrl)
    z3 = res.diagnostics["z3"][:, 0]
    f = -F / MASS  # q̈ = u/J − F/J: the total disturbance
    # after the start-up transient (z_2 = z_3 = 0 at t = 0, settled by T0) z_3 is at rest
    assert np.max(np.abs(z3[(res.t > T0 - 0.02) & (res.t < T0)])) < 1e-9
    t63 = _time_to(res.t, z3 / f, LEVEL)
    discrete = _discrete_eso_step(w_o, 2000)
    k = int(np.argmax(discrete >= LEVEL))
    t63_discrete = (k - 1 + (LEVEL - discrete[k - 1]) / (discrete[k] - discrete[k - 1])) * T
    assert t63 == pytest.approx(t63_discrete, rel=0.10)
    assert t63 == pytest.approx(_continuous_t63(w_o), rel=0.10)
    np.testing.assert_allclose(res.diagnostics["disturbance_estimate"][-1, 0], F, rtol=1e-6)
    e = res.q[:, 0] - res.q_d[:, 0]
    kp = MASS * ctrl.control_bandwidth[0] ** 2
    assert np.max(np.abs(e)) > 1e-3 * F / kp
    assert abs(e[-1]) < 1e-3 * F / kp


@pytest.mark.parametrize("ratio", [0.5, 2.0])
def test_adrc_removes_the_step_with_a_wrong_b0(slider, ratio):
    ctrl = ADRCController(1, T, ratio * MASS, control_bandwidth=50.0, observer_bandwidth=250.0)
    res = _run(slider, ctrl, duration=1.2)
    e = res.q[:, 0] - res.q_d[:, 0]
    assert abs(e[-1]) < 1e-3 * F / (MASS * 50.0 ** 2)
    np.testing.assert_allclose(res.diagnostics["disturbance_estimate"][-1, 0], F, rtol=1e-4)


def test_adrc_uses_only_the_measured_position():
    a, b = ADRCController(2, T, 1.0), ADRCController(2, T, 1.0)
    rng = np.random.default_rng(0)
    for k in range(20):
        q = rng.normal(size=2)
        ref = Reference(*(rng.normal(size=2) for _ in range(3)))
        np.testing.assert_array_equal(a.update(k * T, q, rng.normal(size=2), ref),
                                      b.update(k * T, q, rng.normal(size=2), ref))


# --- the gain-matched adaptive law ----------------------------------------------------------------------------

def test_gain_matched_feedback_gain_is_gamma_plus_rho0_over_eps_on_the_xy_table():
    table = load_preset("xy_table").gains("robust_adaptive")
    out = gain_matched_gains(table)
    gamma = np.broadcast_to(np.asarray(table["feedback_gain"], float), (2,))
    rho0 = np.broadcast_to(np.asarray(table["funnel_initial_gain"], float), (2,))
    eps = np.broadcast_to(np.asarray(table["funnel_final"], float), (2,))
    np.testing.assert_allclose(out["feedback_gain"], gamma + rho0 / eps, rtol=1e-15)
    np.testing.assert_allclose(out["feedback_gain"], [1e4 + 40.0 / 1e-3, 5e3 + 20.0 / 1e-3], rtol=1e-15)
    assert not set(out) & set(FUNNEL_KEYS)
    assert {k: v for k, v in out.items() if k != "feedback_gain"} == \
        {k: v for k, v in table.items() if k not in FUNNEL_KEYS and k != "feedback_gain"}
    assert table["feedback_gain"] == [1.0e4, 5.0e3]  # the caller's table is untouched


@pytest.mark.parametrize("bad, match", [
    ({"funnel_initial_gain": 1.0, "funnel_final": 1e-3}, "must give 'feedback_gain'"),
    ({"feedback_gain": 1.0, "funnel_final": 1e-3}, "must give 'funnel_initial_gain'"),
    ({"feedback_gain": 1.0, "funnel_initial_gain": 1.0, "funnel_final": None}, "must give 'funnel_final'"),
    ({"feedback_gain": 1.0, "funnel_initial_gain": 1.0, "funnel_final": [1e-3, 0.0]},
     r"robust_adaptive\.funnel_final must be finite and > 0; got \[0.001, 0.   \]"),
    ({"feedback_gain": 1.0, "funnel_initial_gain": -1.0, "funnel_final": 1e-3},
     r"robust_adaptive\.funnel_initial_gain must be finite and >= 0"),
    ({"feedback_gain": [1.0, 2.0], "funnel_initial_gain": [1.0, 2.0, 3.0], "funnel_final": 1e-3},
     "same number of joints"),
])
def test_gain_matched_refuses_an_incomplete_or_bad_table(bad, match):
    with pytest.raises(ValueError, match=match):
        gain_matched_gains(bad)


# --- the registry ---------------------------------------------------------------------------------------------

def test_registry_builds_the_gain_matched_adaptive_law_from_a_robust_adaptive_table():
    from adaptive_rb.controllers import AdaptiveController, make_controller

    preset = load_preset("xy_table")
    xy_table = preset.build_robot()  # with the preset's armature (M = 25.9, 12.7 kg)
    table = preset.gains("robust_adaptive")
    ctrl = make_controller("adaptive_gain_matched", 2, T, robot=xy_table, **table)
    assert type(ctrl) is AdaptiveController
    np.testing.assert_allclose(ctrl.feedback.feedback_gain,
                               np.asarray(table["feedback_gain"]) + np.asarray(table["funnel_initial_gain"])
                               / table["funnel_final"], rtol=1e-15)
    same = make_controller("adaptive", 2, T, robot=xy_table, **gain_matched_gains(table))
    rng = np.random.default_rng(1)
    for k in range(30):
        q, v = rng.normal(scale=1e-4, size=2), rng.normal(scale=1e-4, size=2)
        ref = Reference(*(rng.normal(scale=1e-4, size=2) for _ in range(3)))
        np.testing.assert_array_equal(ctrl.update(k * T, q, v, ref), same.update(k * T, q, v, ref))
    check_controller(ctrl)
    # the matched Γ is checked against the sampled loop's limit Γ T/m < 2: the bare URDF (M = 9, 3 kg) fails it.
    # SI gains are the caller's: a warning, alike for the gain-matched law and the adaptive law given that table
    for name, gains in (("adaptive_gain_matched", table), ("adaptive", gain_matched_gains(table))):
        with pytest.warns(RuntimeWarning, match=r"adaptive\.feedback_gain at joint 1 gives Γ T/m = 8\.33"):
            make_controller(name, 2, T, robot=_bare_xy_table(), **gains)
    # model-scaled gains are refused past the limits instead (they are ours to keep inside them)
    with pytest.raises(ValueError, match=r"discrete-time limit"):
        make_controller("adaptive", 2, T, robot=_bare_xy_table(), adaptation_ratio=0.5)


def _bare_xy_table():
    from adaptive_rb.model import data_dir

    return ar.load_robot(str(data_dir("urdf") / "xy_table.urdf"))


def test_registry_scales_the_nominal_inertia_to_the_largest_m_ii_along_the_reference(two_link_arm):
    from adaptive_rb.controllers import make_controller

    ref = ar.Sinusoid([0.8, 1.2], [0.5, 0.7], offset=[0.0, 0.3])
    fine = ref.sample(np.linspace(0.0, 20.0, 4001)).q
    m_ii = np.array([np.diag(two_link_arm.mass_matrix(q)) for q in fine])
    for name in ("dob", "adrc"):
        ctrl = make_controller(name, 2, T, robot=two_link_arm, reference=ref)
        # M̄ from the registry's sampling of the reference; a 5x finer grid moves the maximum by < 0.1 %
        np.testing.assert_allclose(ctrl.nominal_inertia, m_ii.max(axis=0), rtol=1e-3)
        assert m_ii[:, 0].max() > 1.2 * m_ii[:, 0].min()  # M_11 varies along the reference: the max matters
        np.testing.assert_allclose(ctrl.control_bandwidth, 0.05 / T)
        check_controller(ctrl)
    with pytest.warns(RuntimeWarning, match="nominal_inertia takes the fixed default"):
        make_controller("dob", 2, T, robot=two_link_arm, scaling="none")
    with pytest.raises(ValueError, match=r"dob\.scaling='model' needs robot="):
        make_controller("dob", 2, T, scaling="model")
    with pytest.raises(ValueError, match="controller 'adrc' has no gain 'damping'"):
        make_controller("adrc", 2, T, nominal_inertia=1.0, damping=1.0)


def test_registry_warns_when_m_ii_varies_past_the_checked_ratio(two_link_arm, monkeypatch):
    from adaptive_rb.controllers import _baselines, make_controller

    ref = ar.Sinusoid([0.8, 1.2], [0.5, 0.7], offset=[0.0, 0.3])
    fine = ref.sample(np.linspace(0.0, 20.0, 4001)).q
    m11 = np.array([two_link_arm.mass_matrix(q)[0, 0] for q in fine])
    ratio = m11.max() / m11.min()
    assert 1.2 < ratio < _baselines.SAFE_INERTIA_RATIO  # no warning at the shipped threshold...
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        make_controller("adrc", 2, T, robot=two_link_arm, reference=ref)
    monkeypatch.setattr(_baselines, "SAFE_INERTIA_RATIO", 0.9 * ratio)  # ...and one just under this arm's
    with pytest.warns(RuntimeWarning, match=r"adrc: M_ii\(q\) of joint 0 \('\w+'\) varies by"):
        make_controller("adrc", 2, T, robot=two_link_arm, reference=ref)
