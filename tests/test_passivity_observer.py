"""Slotine–Li with an observer: passivity_adaptive / passivity_robust_adaptive with ``observer_bandwidth`` > 0.

Checked on what the observer is for: a constant force the regressor cannot hold leaves Slotine–Li a steady error
d/(K_D Λ), which the observer removes; on the two-link arm's friction and deadzone (not in the law without its
compensators) it cuts the worst joint's RMS; its estimate is what it feeds forward; bad values are refused naming
owner, rule and value; batched rows are single runs.
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest

import adaptive_rb as ar
from adaptive_rb.controllers import check_controller, make_controller
from adaptive_rb.metrics import rms_error
from adaptive_rb.presets import load_preset
from adaptive_rb.reference import Reference, Sinusoid

T = 1e-3
MASS = 10.0  # kg, each carriage (the second rides on the first: M = diag(2 MASS, MASS))
FORCE = np.array([20.0, 10.0])  # N, a step at 0.1 s
# two stacked prismatic carriages (the Slotine–Li scaling's regressor needs n >= 2 here)
SLIDER = f"""<robot name="xy"><link name="base"/>
<joint name="x" type="prismatic"><parent link="base"/><child link="a"/><axis xyz="1 0 0"/>
<limit lower="-1" upper="1" effort="1e4" velocity="10"/></joint>
<link name="a"><inertial><mass value="{MASS}"/>
<inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
<joint name="y" type="prismatic"><parent link="a"/><child link="b"/><axis xyz="0 1 0"/>
<limit lower="-1" upper="1" effort="1e4" velocity="10"/></joint>
<link name="b"><inertial><mass value="{MASS}"/>
<inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link></robot>"""
N = 2


@pytest.fixture(scope="module")
def slider():
    return ar.load_robot(SLIDER)


def _late_error(res, start=0.6):
    k = res.t >= start
    return np.sqrt(np.mean((res.q[k] - res.q_d[k]) ** 2, axis=0))


def test_the_observer_removes_the_offset_a_constant_force_leaves(slider):
    plant = ar.Plant(slider, sensor=ar.Sensor(N, resolution=1e-7),
                     disturbance=ar.Disturbance(N, step=FORCE, step_time=0.1))
    ref = Sinusoid([2e-3, 1e-3], [2.0, 3.0])
    runs = {}
    for wo in (0.0, 250.0):
        # γ = 100 (adapting): the model-scaled γ = 1.8e6 of this bare two-carriage model diverges in 9 ms with or
        # without the observer (a scaling matter outside this test)
        ctrl = make_controller("passivity_adaptive", N, T, robot=slider, reference=ref, observer_bandwidth=wo,
                               parameter_adaptation_rate=100.0)
        check_controller(ctrl)
        runs[wo] = (ar.simulate(plant, ctrl, ref, 1.0, progress=False), ctrl)
    plain, ctrl = runs[0.0]
    g = ctrl.gains_in_use
    offset = FORCE / (np.asarray(g["feedback_gain"]) * np.asarray(g["slope"]))
    # without the observer the error settles at about d/(K_D Λ) (the inertia estimate cannot hold a constant force)
    assert np.all((0.5 * offset < _late_error(plain)) & (_late_error(plain) < 1.5 * offset)), (_late_error(plain),
                                                                                             offset)
    observed, octrl = runs[250.0]
    assert np.all(_late_error(observed) < 0.05 * offset), (_late_error(observed), offset)
    # what it feeds forward is its estimate −J_n ẑ_3, and it has found the force (the sign of the plant's F_d)
    d = observed.diagnostics
    Jn = np.asarray(octrl.gains_in_use["nominal_inertia"])
    np.testing.assert_allclose(Jn, [2 * MASS, MASS])  # J_n = max M_ii
    np.testing.assert_allclose(d["u_observer"], -Jn * d["z3"], rtol=1e-12)
    late = observed.t >= 0.6
    assert np.all(np.abs(np.mean(d["u_observer"][late], axis=0) - FORCE) < 0.05 * FORCE), \
        np.mean(d["u_observer"][late], axis=0)


@pytest.mark.slow
def test_on_the_two_link_arm_it_cuts_what_friction_and_the_deadzone_leave():
    """Nominal plant, 6 s, passivity_adaptive (no friction or deadzone compensator) with and without the ESO at
    0.25/T: the worst joint's RMS after 2 s falls to at most 0.2x (measured 0.076x: 867 → 65.6 µrad)."""
    p = load_preset("two_link_arm")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        plain = p.simulate("passivity_adaptive", duration=6.0, progress=False)
        observed = p.simulate("passivity_adaptive", duration=6.0, progress=False, observer_bandwidth=250.0)
    assert plain.meta["status"] == "ok" and observed.meta["status"] == "ok"
    worst, worst_plain = rms_error(observed, 2.0).max(), rms_error(plain, 2.0).max()
    assert worst <= 0.2 * worst_plain, (worst, worst_plain)


def test_refusals_name_owner_rule_and_value(slider):
    with pytest.raises(ValueError, match=r"PassivityAdaptiveController.observer_bandwidth must be <= 1/T"):
        make_controller("passivity_adaptive", N, T, robot=slider, observer_bandwidth=2e3)
    with pytest.raises(ValueError, match=r"nominal_inertia is the observer's J_n, and observer_bandwidth = 0"):
        make_controller("passivity_adaptive", N, T, robot=slider, nominal_inertia=5.0)
    with pytest.raises(ValueError, match=r"observer_bandwidth must be >= 0"):
        make_controller("passivity_robust_adaptive", N, T, robot=slider, observer_bandwidth=-1.0)
    ctrl = make_controller("passivity_adaptive", N, T, robot=slider, observer_bandwidth=100.0)
    assert ctrl.fused is False
    with pytest.raises(ValueError, match=r"fused: the observer composition .* runs the terms one by one"):
        ctrl.fused = True


def test_batched_rows_are_single_runs(slider):
    rng = np.random.default_rng(7)
    B, steps = 3, 40
    kw = dict(robot=slider, reference=Sinusoid([1e-3, 1e-3], [1.0, 1.5]), observer_bandwidth=200.0,
              parameter_adaptation_rate=100.0)
    batch = make_controller("passivity_robust_adaptive", N, T, **kw)
    singles = [make_controller("passivity_robust_adaptive", N, T, **kw) for _ in range(B)]
    batch.reset(batch=B)
    for k in range(steps):
        q, v = rng.normal(scale=1e-3, size=(B, N)), rng.normal(scale=1e-3, size=(B, N))
        ref = Reference(*(rng.normal(scale=1e-3, size=N) for _ in range(3)))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            u = batch.update(k * T, q, v, ref)
            rows = [c.update(k * T, q[i], v[i], ref) for i, c in enumerate(singles)]
        np.testing.assert_allclose(u, np.stack(rows), rtol=0, atol=1e-9 * max(1.0, float(np.max(np.abs(u)))))


def test_the_tuner_searches_the_observer_bandwidth_when_the_table_turns_it_on():
    from adaptive_rb.tuning.space import search_space

    p = load_preset("two_link_arm")
    on = {d.key: d for d in search_space(p.with_overrides({"controllers.passivity_adaptive.observer_bandwidth": 250.0}),
                                         "passivity_adaptive")}
    off = {d.key for d in search_space(p, "passivity_adaptive")}
    dim = on["observer_bandwidth"]
    assert dim.kind == "si" and dim.base == (250.0, 250.0)
    assert dim.high * 250.0 * p.simulation["control_dt"] <= 1.0 + 1e-12  # never past ω_o T ≤ 1
    assert "observer_bandwidth" not in off and "bandwidth" in on and "bandwidth" in off
