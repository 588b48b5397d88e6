"""eso_compensated: ADRC's ESO composed with desired-compensation friction and deadzone terms and a damping term.

Checked on its defining properties: with no terms it is ADRC bit for bit; its observer (fed the feedback only)
tracks a known constant disturbance, and what the observer and the adapted deadzone term hold together equals
it; on a 1-dof plant whose Stribeck slope exceeds ADRC's loop damping it tracks better than ADRC at the same
bandwidths; it is named in a preset table (term tables included) and on the command line; bad values are refused
naming owner, rule and value; batched inputs give the rows of single runs.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

import adaptive_rb as ar
from adaptive_rb.cli import main
from adaptive_rb.controllers import check_controller, make_controller
from adaptive_rb.controllers.eso_compensated import ESOCompensatedController, STRIBECK_SLOPE
from adaptive_rb.metrics import chattering, rms_error
from adaptive_rb.presets import load_preset
from adaptive_rb.reference import Hold, Reference, Sinusoid

MASS = 10.0  # kg
SLIDER = f"""<robot name="slider"><link name="base"/>
<joint name="x" type="prismatic"><parent link="base"/><child link="cart"/><axis xyz="1 0 0"/>
<limit lower="-1" upper="1" effort="1e4" velocity="10"/></joint>
<link name="cart"><inertial><mass value="{MASS}"/>
<inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link></robot>"""
T = 1e-3


@pytest.fixture(scope="module")
def slider():
    return ar.load_robot(SLIDER)


def test_contract_and_gains_in_use(slider):
    ctrl = make_controller("eso_compensated", 1, T, robot=slider, reference=Sinusoid([1e-3], [1.0]))
    check_controller(ctrl)
    g = ctrl.gains_in_use
    assert isinstance(ctrl, ESOCompensatedController)
    np.testing.assert_allclose(g["nominal_inertia"], [MASS])
    # model-scaled: the cap k̄_s = 0.25 J_n/T; the URDF declares no friction, so θ̂_f(0) = 0 (and k_s = 0); fixed rates
    np.testing.assert_allclose(g["friction_damping_limit"], [0.25 * MASS / T])
    np.testing.assert_allclose(g["friction_initial"], [[0.0, 0.0, 0.0]])
    assert g["friction_rate"] == 0.0 and g["deadzone_rate"] == 0.0
    np.testing.assert_allclose(g["deadzone_limit"], [[1e3, 1e3]])  # 0.1 × the 1e4 N effort limit


def test_without_terms_it_is_adrc_bit_for_bit(slider):
    plant = ar.Plant(slider, friction=ar.TustinFriction([5.0], [8.0], [10.0], [1e-3], 1),
                     sensor=ar.Sensor(1, resolution=1e-7), disturbance=ar.Disturbance(1, step=20.0, step_time=0.1))
    ref = Sinusoid([2e-3], [2.0])
    a = ar.simulate(plant, make_controller("adrc", 1, T, robot=slider), ref, 0.5, progress=False)
    b = ar.simulate(plant, make_controller("eso_compensated", 1, T, robot=slider, terms=[]), ref, 0.5,
                    progress=False)
    np.testing.assert_array_equal(a.u, b.u)


def test_observer_and_deadzone_term_hold_a_constant_disturbance(slider):
    F = 50.0  # N, from t = 0.2 s; the reference holds, so the friction regressor is 0 and only the deadzone term adapts
    plant = ar.Plant(slider, disturbance=ar.Disturbance(1, step=F, step_time=0.2))
    plain = ar.simulate(plant, make_controller("eso_compensated", 1, T, robot=slider, terms=[]), Hold([0.0]), 1.0,
                        progress=False)
    # ω_o = 250 rad/s: the triple pole's step response is within 1e-4 of F after 12/ω_o = 48 ms
    np.testing.assert_allclose(plain.diagnostics["disturbance_estimate"][-1], [F], rtol=1e-4)
    assert abs(plain.q[-1, 0]) < 1e-9
    comp = ar.simulate(plant, make_controller("eso_compensated", 1, T, robot=slider, deadzone_rate=[[5.0, 5.0]]),
                       Hold([0.0]), 2.0, progress=False)
    d = comp.diagnostics
    dz = d["deadzone_right"][-1, 0]
    # d̂̇_r = γ (r − σ d̂_r) with r ≈ F − d̂_r: d̂_r → F/(1 + σ), σ = 0.01, at the rate γ (1 + σ) = 5.05/s (1.8 s: 1e-4)
    np.testing.assert_allclose(dz, F / 1.01, rtol=1e-3)
    # the observer keeps what the term does not hold: together they are F (the observer's lag: 1e-3 F)
    np.testing.assert_allclose(d["disturbance_estimate"][-1, 0] + dz, F, rtol=1e-3)
    # the width still creeps (rate 5/s): a slow ramp of what the observer holds; 1e-6 m is 2000x below the F/K_p = 2 mm
    # the same step leaves without an observer (K_p = J_n ω_c² = 2.5e4 N/m)
    assert abs(comp.q[-1, 0]) < 1e-6


FRICTION = [[10.0, 13.0, 20.0]]  # F_c, F_s (N), F_v (N·s/m); v_s = 1 mm/s


def _stribeck_run(robot, name, **gains):
    # F_s − F_c = 3 N at v_s = 1 mm/s: steepest negative slope 0.858 · 3/1e-3 − 20 = 2553 N·s/m, above ADRC's
    # loop damping 2 ω_c J_n = 2 · 50 · 10 = 1000 N·s/m at its default ω_c = 0.05/T
    (fc, fs, fv), = FRICTION
    plant = ar.Plant(robot, friction=ar.TustinFriction([fc], [fs], [fv], [1e-3], 1),
                     sensor=ar.Sensor(1, resolution=1e-7))
    ref = Sinusoid([2e-3], [0.5])
    ctrl = make_controller(name, 1, T, robot=robot, reference=ref, **gains)
    res = ar.simulate(plant, ctrl, ref, 10.0, progress=False)
    return rms_error(res, transient=2.0)[0], chattering(res, 2.0)[0], ctrl


@pytest.mark.slow
def test_beats_adrc_where_the_stribeck_slope_exceeds_its_damping(slider):
    rms_adrc, chat_adrc, _ = _stribeck_run(slider, "adrc")
    rms_eso, chat_eso, ctrl = _stribeck_run(slider, "eso_compensated", stribeck_velocity=1e-3, friction_initial=FRICTION)
    k_s = ctrl.diagnostics["stribeck_damping"]
    np.testing.assert_allclose(k_s, [STRIBECK_SLOPE * 3.0 / 1e-3 - 20.0 - 2 * 50.0 * MASS])  # the damping it lacks
    # measured 5.63 µm against 16.0 µm (0.35x) at 1.40x the chattering; asked: under 0.75x at under 1.5x
    assert rms_eso < 0.75 * rms_adrc, (rms_eso, rms_adrc)
    assert chat_eso < 1.5 * chat_adrc, (chat_eso, chat_adrc)


def test_stribeck_observer_term_is_the_stribeck_curve_at_the_observers_velocity():
    """u_s = sgn(q̇_d) (F̂_s − F̂_c)(e^(−(ẑ_2/v_s)²) − e^(−(q̇_d/v_s)²)): zero when ẑ_2 = q̇_d; even and continuous in
    ẑ_2; when the joint sticks (ẑ_2 = 0) it adds the static friction the feed-forward at q̇_d left out; with ẑ_2 on
    q̇_d's side it is the friction regressor's Stribeck column at ẑ_2 less at q̇_d, so its slope in ẑ_2 cancels the
    curve's steepest slope, −STRIBECK_SLOPE (F_s − F_c)/v_s, at ẑ_2 = v_s/√2."""
    from adaptive_rb.controllers.eso_compensated import stribeck_observer_torque
    from adaptive_rb.terms.friction import friction_regressor

    law = stribeck_observer_torque.py_func
    rng = np.random.default_rng(0)
    span, vs = 7.0, 1e-3
    v_d = rng.uniform(-3e-3, 3e-3, 50)
    z2 = rng.uniform(-3e-3, 3e-3, 50)
    np.testing.assert_array_equal(law(span, v_d, v_d, 1 / vs), 0.0)
    np.testing.assert_allclose(law(span, -z2, v_d, 1 / vs), law(span, z2, v_d, 1 / vs), rtol=0, atol=0)
    np.testing.assert_allclose(law(span, 0.0, v_d, 1 / vs), np.sign(v_d) * span * (1 - np.exp(-(v_d / vs) ** 2)),
                               rtol=1e-12)
    assert np.all(np.abs(law(span, z2, v_d, 1 / vs)) <= span)
    same = np.abs(z2) * np.sign(v_d)  # ẑ_2 on q̇_d's side
    p1 = lambda w: friction_regressor.py_func(w, 1 / vs)[1]  # noqa: E731 (the Stribeck column sgn(w) e^(−(w/v_s)²))
    np.testing.assert_allclose(law(span, same, v_d, 1 / vs), span * (p1(same) - p1(v_d)), rtol=1e-12, atol=1e-12)
    h = 1e-9  # central difference: O(h²) relative to v_s² = 1e-6, far below the 1e-6 asked
    slope = (law(span, vs / np.sqrt(2) + h, 1e-3, 1 / vs) - law(span, vs / np.sqrt(2) - h, 1e-3, 1 / vs)) / (2 * h)
    assert slope == pytest.approx(-STRIBECK_SLOPE * span / vs, rel=1e-6)
    # the compiled form (kernels, export) and the numpy form are one law
    assert stribeck_observer_torque(span, 4e-4, 1e-3, 1 / vs) == pytest.approx(law(span, 4e-4, 1e-3, 1 / vs), rel=1e-12)


def test_stribeck_terms_refused_together_and_design_velocity_checked(slider):
    with pytest.raises(ValueError, match=r"terms may hold at most one of \('stribeck', 'stribeck_observer'\)"):
        make_controller("eso_compensated", 1, T, robot=slider, terms=["stribeck", "stribeck_observer"])
    with pytest.raises(ValueError, match=r"friction_stribeck_min must be <= stribeck_velocity \(\[0.001\]\); "
                                         r"got \[0.002\]"):
        make_controller("eso_compensated", 1, T, robot=slider, stribeck_velocity=1e-3, friction_stribeck_min=2e-3)
    ctrl = make_controller("eso_compensated", 1, T, robot=slider, stribeck_velocity=1e-3)
    np.testing.assert_array_equal(ctrl.friction_stribeck_min, [1e-3])  # default: the regressor's v_s


@pytest.mark.slow
def test_stribeck_observer_beats_tuned_adrc_on_the_xy_table_with_v_s_halved():
    """xy_table with the plant's Stribeck velocity halved (the controller keeps the datasheet's 1 mm/s): the
    steepest slope 17 010 / 8 500 N·s/m exceeds the tuned ADRC's loop damping 2 ω_c J_n = 12 000 / 5 900; the
    composition with the observer-velocity term sized for v_s/2 tracks better (at more chattering)."""
    xy = load_preset("xy_table").with_overrides(["plant.friction.stribeck_velocity=[5e-4,5e-4]"])
    tuned = {"control_bandwidth": 232.0346, "observer_bandwidth": 993.4536}  # the fair study's ADRC table
    out = {}
    for name, extra in (("adrc", {}), ("eso_compensated", {"terms": ["friction", "deadzone", "stribeck_observer"],
                                                          "friction_stribeck_min": 5e-4})):
        res = xy.simulate(name, duration=10.0, progress=False, **tuned, **extra)
        out[name] = rms_error(res, 2.0).max(), chattering(res, 2.0)
    (e_adrc, c_adrc), (e_eso, c_eso) = out["adrc"], out["eso_compensated"]
    # measured (10 s): worst 0.332 µm against 0.812 µm (0.41x) at 1.55x the chattering; asked: under 0.6x at
    # under 1.7x the chattering per joint
    assert e_eso < 0.6 * e_adrc, (e_eso, e_adrc)
    assert np.all(c_eso < 1.7 * c_adrc), (c_eso, c_adrc)


def test_named_in_a_preset_with_term_tables_and_refused_when_wrong(tmp_path):
    shipped = load_preset("xy_table")
    g = shipped.gains("eso_compensated")  # [controllers.eso_compensated.friction] initial -> friction_initial
    assert g["friction_initial"] == [[20.0, 30.0, 150.0], [10.0, 15.0, 80.0]] and g["stribeck_velocity"] == 1e-3
    ctrl = shipped.build_controller("eso_compensated")
    assert ctrl.terms == ("friction", "deadzone", "stribeck")
    np.testing.assert_allclose(ctrl.deadzone_initial_right, [6.0, 3.0])
    urdf = (shipped.path.parent / "../urdf/xy_table.urdf").resolve()
    text = shipped.path.read_text().replace('source = "../urdf/xy_table.urdf"', f'source = "{urdf}"')
    text = text.replace("[controllers.eso_compensated]\n",
                        '[controllers.eso_compensated]\nterms = ["friction", "stribeck"]\n'
                        "friction_damping_limit = [5000.0, 2500.0]\n")
    path = tmp_path / "xy_eso.toml"
    path.write_text(text)
    ctrl = load_preset(path).build_controller("eso_compensated")
    assert ctrl.terms == ("friction", "stribeck")
    np.testing.assert_allclose(ctrl.friction_damping_limit, [5000.0, 2500.0])
    path.write_text(text.replace('terms = ["friction", "stribeck"]', 'terms = ["friction", "dob"]'))
    with pytest.raises(ValueError, match=r"terms must be a subset of \('friction', 'deadzone', 'stribeck', 'stribeck_observer', "
                                         r"'funnel'\).*dob"):
        load_preset(path)


def test_refusals_name_owner_rule_and_value(slider):
    with pytest.raises(ValueError, match=r"ESOCompensatedController.friction_damping_limit must be >= 0"):
        make_controller("eso_compensated", 1, T, robot=slider, friction_damping_limit=-1.0)
    with pytest.raises(ValueError, match=r"ESOCompensatedController.terms .*without repeats; got \['friction', 'friction'\]"):
        make_controller("eso_compensated", 1, T, robot=slider, terms=["friction", "friction"])
    with pytest.raises(ValueError, match=r"has no gain 'friction_adaptation_rate'"):
        make_controller("eso_compensated", 1, T, robot=slider, friction_adaptation_rate=1.0)
    with pytest.raises(ValueError, match=r"observer_bandwidth must be <= 1/T"):
        make_controller("eso_compensated", 1, T, robot=slider, observer_bandwidth=2e3)


def test_batched_rows_are_single_runs(slider):
    rng = np.random.default_rng(3)
    B, steps = 3, 40
    gains = dict(stribeck_velocity=1e-3, friction_initial=FRICTION, friction_rate=[2.0, 2.0, 0.0],
                 deadzone_rate=[3.0, 3.0], deadzone_initial_right=1.0, deadzone_initial_left=-0.5)
    batch = make_controller("eso_compensated", 1, T, robot=slider, **gains)
    singles = [make_controller("eso_compensated", 1, T, robot=slider, **gains) for _ in range(B)]
    batch.reset(batch=B)
    for k in range(steps):
        q, v = rng.normal(scale=1e-3, size=(B, 1)), rng.normal(scale=1e-3, size=(B, 1))
        ref = Reference(*(rng.normal(scale=1e-3, size=1) for _ in range(3)))
        u = batch.update(k * T, q, v, ref)
        rows = [c.update(k * T, q[i], v[i], ref) for i, c in enumerate(singles)]
        np.testing.assert_allclose(u, np.stack(rows), rtol=0, atol=1e-12)


def test_compare_names_it_on_the_command_line(capsys):
    rc = main(["compare", "xy_table", "--controllers", "adrc,eso_compensated", "--duration", "0.3",
               "--transient", "0.1", "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    payload = json.loads(out)
    assert list(payload["controllers"]) == ["adrc", "eso_compensated"]
    entry = payload["controllers"]["eso_compensated"]
    assert entry["status"] == "ok"
    assert entry["gains_in_use"]["terms"] == ["friction", "deadzone", "stribeck"]


def test_the_batch_runs_it_as_single_runs():
    from adaptive_rb.batch import BatchPlant, simulate_batch

    p = load_preset("xy_table")
    nominal = p.build_plant()
    plants = [ar.Plant(nominal.robot, friction=ar.TustinFriction(nominal.friction.coulomb * s, nominal.friction.static * s,
                                                                   nominal.friction.viscous, nominal.friction.stribeck_velocity, 2),
                       deadzone=nominal.deadzone, saturation=nominal.saturation, sensor=None,
                       disturbance=nominal.disturbance) for s in (0.8, 1.2)]
    # the ideal sensor: abaInParallel and pin.aba differ by ~1e-14, which an encoder could turn into one count
    ref = p.build_reference()
    res = simulate_batch(BatchPlant.from_plants(plants), p.build_controller("eso_compensated", plant=nominal), ref,
                         0.3, integrator="rk4", record=True)
    for k in range(2):
        single = ar.simulate(plants[k], p.build_controller("eso_compensated", plant=nominal), ref, 0.3,
                             integrator="rk4", progress=False)
        np.testing.assert_allclose(res.trace["u"][:, k], single.u, rtol=0, atol=1e-9 * np.abs(single.u).max())


def test_defaults_on_a_robot_whose_urdf_declares_friction_are_adrc():
    # the URDF's friction is not fed forward by default: 1 N·m at q̇_d on a 1.3e-4 kg·m² joint whose plant has no
    # friction gave 0.26 rad RMS (ADRC: 5e-6 rad); with the defaults the composition is ADRC, command for command
    urdf = """<robot name="wrist"><link name="base"/>
<joint name="w" type="revolute"><parent link="base"/><child link="l"/><axis xyz="0 0 1"/>
<limit lower="-3" upper="3" effort="5" velocity="10"/><dynamics friction="1.0" damping="1.0"/></joint>
<link name="l"><inertial><mass value="0.1"/><inertia ixx="1e-4" iyy="1e-4" izz="1.3e-4" ixy="0" ixz="0" iyz="0"/>
</inertial></link></robot>"""
    robot = ar.load_robot(urdf)
    ref = Sinusoid([0.2], [2.0])
    plant = ar.Plant(robot, sensor=ar.Sensor(1, resolution=6.28e-5, velocity="difference", velocity_cutoff=300.0))
    a = ar.simulate(plant, make_controller("adrc", 1, T, robot=robot, reference=ref), ref, 0.5, progress=False)
    b = ar.simulate(plant, make_controller("eso_compensated", 1, T, robot=robot, reference=ref), ref, 0.5,
                    progress=False)
    np.testing.assert_array_equal(a.u, b.u)
