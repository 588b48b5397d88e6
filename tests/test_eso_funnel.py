"""eso_compensated's ``funnel`` term: the paper's robust part on the ESO loop's tracking variable.

Checked on what it must do: its model-scaled gains keep the loop's total slope within the scaling's budget on any
robot; on both paper plants (nominal) |s| stays inside F(t) after the transient and the tracking is no worse than
the composition without it; a funnel narrower than the encoder's velocity quantum reports its violations (in the
diagnostics, the state the batch reads and the run's status); it is named in a preset's ``terms`` with its own term
tables and on the command line, refused where it would not take effect, searched by the tuner only when it runs,
and batched rows are single runs.
"""
from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

import adaptive_rb as ar
from adaptive_rb.cli import main
from adaptive_rb.controllers import check_controller, make_controller
from adaptive_rb.metrics import funnel_violations, rms_error
from adaptive_rb.presets import load_preset
from adaptive_rb.reference import Reference, Sinusoid
from adaptive_rb.scaling import SLOPE_BUDGET, model_scale

T = 1e-3
SLIDER = """<robot name="slider"><link name="base"/>
<joint name="x" type="prismatic"><parent link="base"/><child link="cart"/><axis xyz="1 0 0"/>
<limit lower="-1" upper="1" effort="1e4" velocity="10"/></joint>
<link name="cart"><inertial><mass value="10.0"/>
<inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link></robot>"""
DEFAULT = ["friction", "deadzone", "stribeck"]
WITH_FUNNEL = DEFAULT + ["funnel"]


@pytest.fixture(scope="module")
def slider():
    return ar.load_robot(SLIDER)


def _centre_slope(ctrl, m):
    """(Γ + ρ̂(0)/ε_∞ + L/δ) T/m with Γ = 2 ω_c J_n, ADRC's feedback on s."""
    g = ctrl.gains_in_use
    gamma = 2 * np.asarray(g["control_bandwidth"]) * np.asarray(g["nominal_inertia"])
    return (gamma + np.asarray(g["funnel_initial_gain"]) / np.asarray(g["funnel_final"])
            + np.asarray(g["bound_torque_limit"]) / np.asarray(g["boundary_layer"])) * ctrl.dt / m


@pytest.mark.parametrize("preset", ["xy_table", "two_link_arm"])
def test_scaled_gains_keep_the_total_slope_within_the_budget(preset):
    p = load_preset(preset)
    plant = p.build_plant()
    ctrl = p.build_controller("eso_compensated", terms=WITH_FUNNEL)
    check_controller(ctrl)
    g = ctrl.gains_in_use
    m = model_scale(plant.robot, ctrl.dt, reference=p.build_reference(), sensor=plant.sensor).inertia
    np.testing.assert_allclose(ctrl.robust.slope, 0.5 * np.asarray(g["control_bandwidth"]))  # s = ė + (ω_c/2) e
    # L = (S − κ_Γ − κ_ρ) m δ/T (unless the effort cap binds): the centre slope is the budget S, never above it
    assert np.all(_centre_slope(ctrl, m) <= SLOPE_BUDGET * (1 + 1e-12)), _centre_slope(ctrl, m)
    np.testing.assert_allclose(g["funnel_gain_limit"], 0.5 * m / ctrl.dt)  # k̄ = κ_cap m/T
    assert np.all(np.asarray(g["funnel_final"]) >= 2 * np.asarray(g["boundary_layer"]) * (1 - 1e-12))


def test_defaults_on_a_generic_robot_at_the_largest_bandwidth(slider):
    # at ADRC's cap ω_c T = 0.25 its feedback alone is κ_Γ = 0.5; the robust term keeps the floor 0.05 m/T
    ctrl = make_controller("eso_compensated", 1, T, robot=slider, reference=Sinusoid([1e-3], [1.0]),
                           terms=["funnel"], control_bandwidth=250.0)
    check_controller(ctrl)
    slope = _centre_slope(ctrl, 10.0)
    assert slope[0] <= SLOPE_BUDGET * (1 + 1e-12), slope


def _run(preset, terms, duration, **gains):
    p = load_preset(preset)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return p.simulate("eso_compensated", duration=duration, progress=False, terms=terms, **gains)


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["xy_table", "two_link_arm"])
def test_inside_the_funnel_and_no_worse_than_without_it(preset):
    """Nominal plant, 6 s, the preset's datasheet terms with and without the funnel term: after the 2 s transient no
    step leaves F(t), the robust term never exceeds its run-time bounds, and the worst joint's RMS is at most 1.1x
    the composition's without it (measured: 0.56x on xy_table, 0.90x on two_link_arm)."""
    base = _run(preset, DEFAULT, 6.0)
    res = _run(preset, WITH_FUNNEL, 6.0)
    assert res.meta["status"] == "ok" and base.meta["status"] == "ok"
    d, g = res.diagnostics, res.meta["gains_in_use"]
    after = res.t >= 2.0
    assert np.all(funnel_violations(res, transient=2.0) == 0)
    assert np.all(np.abs(d["s"][after]) < d["funnel_boundary"][after])
    # K̂·φ ≤ L and the funnel's gain ≤ k̄ at every step (1e-12 relative: round-off of min and tanh)
    assert np.all(np.abs(d["u_bound"]) <= np.asarray(g["bound_torque_limit"]) * (1 + 1e-12))
    assert np.all(np.abs(d["u_funnel"]) <= np.asarray(g["funnel_gain_limit"]) * np.abs(d["s"]) * (1 + 1e-12))
    assert np.max(np.abs(d["u_bound"])) > 0 and np.max(np.abs(d["u_funnel"])) > 0  # both parts acted
    worst, worst_base = rms_error(res, 2.0).max(), rms_error(base, 2.0).max()
    assert worst <= 1.1 * worst_base, (worst, worst_base)


def test_a_too_narrow_funnel_reports_its_violations(capsys):
    # ε_∞ = 1e-7 m/s is a thousandth of the encoder's velocity quantum r/T = 1e-4 m/s: s cannot stay inside
    res = _run("xy_table", WITH_FUNNEL, 1.0, funnel_final=1e-7, funnel_initial=2e-7)
    out = funnel_violations(res, transient=0.5)
    assert np.all(out > 0.5 * np.sum(res.t >= 0.5)), out  # outside on most steps, both joints
    d = res.diagnostics
    np.testing.assert_array_equal(d["outside_count"][-1], np.sum(d["outside_funnel"] > 0, axis=0))
    # compare reports it: the run is degraded, the reason names the funnel, the count is in the JSON
    rc = main(["compare", "xy_table", "--controllers", "eso_compensated", "--duration", "0.6", "--transient", "0.3",
               "--json", "--set", 'controllers.eso_compensated.terms=["friction","deadzone","stribeck","funnel"]',
               "--set", "controllers.eso_compensated.funnel_final=1e-7"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    entry = json.loads(captured.out)["controllers"]["eso_compensated"]
    assert entry["status"] == "degraded" and any("funnel" in r for r in entry["reasons"]), entry["reasons"]
    assert min(entry["funnel_violations"]) > 100


def test_named_in_a_preset_with_its_term_table_and_on_the_command_line(tmp_path, capsys):
    shipped = load_preset("xy_table")
    urdf = (shipped.path.parent / "../urdf/xy_table.urdf").resolve()
    text = shipped.path.read_text().replace('source = "../urdf/xy_table.urdf"', f'source = "{urdf}"')
    text = text.replace("[controllers.eso_compensated]\n",
                        '[controllers.eso_compensated]\nterms = ["friction", "deadzone", "funnel"]\n', 1)
    text = text.replace("[controllers.eso_compensated.deadzone]\n",
                        "[controllers.eso_compensated.funnel]\nfinal = [2.0e-3, 3.0e-3]\n"
                        "[controllers.eso_compensated.bound]\ntorque_limit = [1.0, 0.5]\n"
                        "[controllers.eso_compensated.deadzone]\n", 1)
    path = tmp_path / "xy_funnel.toml"
    path.write_text(text)
    ctrl = load_preset(path).build_controller("eso_compensated")
    assert ctrl.terms == ("friction", "deadzone", "funnel")
    np.testing.assert_allclose(ctrl.robust.funnel.boundary.final, [2e-3, 3e-3])
    np.testing.assert_allclose(ctrl.robust.bounds.torque_limit, [1.0, 0.5])
    # the gap floor follows the ε_∞ given: ρ̂(0)/(c ε_∞) = κ_cap m/T
    np.testing.assert_allclose(ctrl.gains_in_use["funnel_initial_gain"] / (ctrl.gains_in_use["funnel_gap_floor"] *
                                                                           np.array([2e-3, 3e-3])),
                               ctrl.gains_in_use["funnel_gain_limit"])
    rc = main(["compare", "xy_table", "--controllers", "eso_compensated", "--duration", "0.3", "--transient", "0.1",
               "--json", "--set", 'controllers.eso_compensated.terms=["friction","funnel"]'])
    out, err = capsys.readouterr()
    assert rc == 0, err
    entry = json.loads(out)["controllers"]["eso_compensated"]
    assert entry["gains_in_use"]["terms"] == ["friction", "funnel"] and "funnel_final" in entry["gains_in_use"]
    assert entry["funnel_violations"] == [0, 0]


def test_refused_where_it_would_not_take_effect(slider):
    with pytest.raises(ValueError, match=r"ESOCompensatedController.funnel_final is a gain of the 'funnel' term, and "
                                         r"terms = \('friction', 'deadzone', 'stribeck'\) does not hold it.*got 0.001"):
        make_controller("eso_compensated", 1, T, robot=slider, funnel_final=1e-3)
    with pytest.raises(ValueError, match=r"bound_torque_limit is a gain of the 'funnel' term"):
        make_controller("eso_compensated", 1, T, robot=slider, terms=["friction"], bound_torque_limit=2.0)
    # no model: the scaled defaults cannot be computed, so the first missing key is named
    with pytest.raises(ValueError, match=r"eso_compensated.funnel_final is None: the 'funnel' term's defaults are "
                                         r"scaled from the robot's model"):
        make_controller("eso_compensated", 1, T, nominal_inertia=10.0, terms=["funnel"])
    with pytest.raises(ValueError, match=r"'eso' is this controller's core .*always on.*got \['eso', 'funnel'\]"):
        make_controller("eso_compensated", 1, T, robot=slider, terms=["eso", "funnel"])
    with pytest.raises(ValueError, match=r"FunnelBoundary.final must be > 0"):
        make_controller("eso_compensated", 1, T, robot=slider, terms=["funnel"], funnel_final=-1.0)


def test_the_tuner_searches_the_funnel_only_when_it_runs():
    from adaptive_rb.tuning.space import search_space

    p = load_preset("xy_table")
    on = {d.key for d in search_space(p.with_overrides({"controllers.eso_compensated.terms": WITH_FUNNEL}),
                                      "eso_compensated")}
    off = {d.key for d in search_space(p, "eso_compensated")}
    # the width through the declared friction uncertainty (its rules' floor kept), not ε_∞ itself
    assert {"funnel_friction_uncertainty", "funnel_initial_gain", "control_bandwidth"} <= on
    assert "funnel_final" not in on
    assert not off & {"funnel_final", "funnel_initial_gain", "funnel_friction_uncertainty"} and "control_bandwidth" in off
    # a table that gives ε_∞ has it searched instead (u would not take effect)
    given = {d.key for d in search_space(p.with_overrides({"controllers.eso_compensated.terms": WITH_FUNNEL,
                                                           "controllers.eso_compensated.funnel_final": 2e-3}),
                                         "eso_compensated")}
    assert "funnel_final" in given and "funnel_friction_uncertainty" not in given


def _jump_width(ctrl, u):
    """1.5 Δd T/((κ_Γ + κ_cap) m) with Δd = 2 ((1 + u) F̂_s − (1 − u) F̂_c) of the table's friction_initial."""
    g = ctrl.gains_in_use
    m = ctrl.dt * np.asarray(g["funnel_gain_limit"]) / 0.5  # k̄ = κ_cap m/T, κ_cap = 0.5
    kg = 2 * np.asarray(g["control_bandwidth"]) * ctrl.dt * np.asarray(g["nominal_inertia"]) / m
    theta = np.asarray(g["friction_initial"])
    jump = 2 * ((1 + u) * theta[:, 1] - (1 - u) * theta[:, 0])
    return 1.5 * jump * ctrl.dt / ((kg + 0.5) * m)


def test_the_default_width_holds_the_declared_frictions_jump():
    # xy_table: the datasheet's stiction (30 / 15 N) at +40 %, its Coulomb at −40 %: Δd = 60 / 30 N, and ε_∞ = 1.5 s*
    # (5.79 / 5.91 mm/s) is past the noise floor's 10 ν_s ≈ 1.01 mm/s, so the jump rule sets it
    p = load_preset("xy_table")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ctrl = p.build_controller("eso_compensated", terms=WITH_FUNNEL)
        exact = p.build_controller("eso_compensated", terms=WITH_FUNNEL, funnel_friction_uncertainty=0.0)
        bare = p.build_controller("eso_compensated", terms=["deadzone", "stribeck", "funnel"])
    np.testing.assert_allclose(ctrl.gains_in_use["funnel_friction_uncertainty"], [0.4, 0.4])
    np.testing.assert_allclose(ctrl.gains_in_use["funnel_final"], _jump_width(ctrl, 0.4), rtol=1e-12)
    np.testing.assert_allclose(ctrl.gains_in_use["funnel_final"], [5.7915e-3, 5.9055e-3], rtol=1e-4)
    np.testing.assert_allclose(exact.gains_in_use["funnel_final"], _jump_width(exact, 0.0), rtol=1e-12)
    # without the friction term the Coulomb step is not fed forward: Δd = 2 (1 + u) F̂_s
    theta = np.asarray(bare.gains_in_use["friction_initial"])
    np.testing.assert_allclose(bare.gains_in_use["funnel_final"] / ctrl.gains_in_use["funnel_final"],
                               (1.4 * theta[:, 1]) / (1.4 * theta[:, 1] - 0.6 * theta[:, 0]), rtol=1e-12)
    # two_link_arm: the differenced encoder's floor (10 ν_s = 0.636 rad/s) is past the jump's 19 / 72 mrad/s
    arm = load_preset("two_link_arm").build_controller("eso_compensated", terms=WITH_FUNNEL)
    assert np.all(np.asarray(arm.gains_in_use["funnel_final"]) > 5 * _jump_width(arm, 0.4))


def test_the_friction_uncertainty_is_a_term_key_checked_by_name(tmp_path, slider):
    shipped = load_preset("xy_table")
    urdf = (shipped.path.parent / "../urdf/xy_table.urdf").resolve()
    text = shipped.path.read_text().replace('source = "../urdf/xy_table.urdf"', f'source = "{urdf}"')
    text = text.replace("[controllers.eso_compensated]\n", f"[controllers.eso_compensated]\nterms = {WITH_FUNNEL!r}\n"
                        .replace("'", '"'), 1)
    text = text.replace("[controllers.eso_compensated.deadzone]\n",
                        "[controllers.eso_compensated.funnel]\nfriction_uncertainty = 0.2\n"
                        "[controllers.eso_compensated.deadzone]\n", 1)
    path = tmp_path / "xy_u.toml"
    path.write_text(text)
    ctrl = load_preset(path).build_controller("eso_compensated")
    np.testing.assert_allclose(ctrl.funnel_friction_uncertainty, [0.2, 0.2])
    np.testing.assert_allclose(ctrl.gains_in_use["funnel_final"], _jump_width(ctrl, 0.2), rtol=1e-12)
    over = shipped.with_overrides([f"controllers.eso_compensated.terms={WITH_FUNNEL!r}".replace("'", '"'),
                                   "controllers.eso_compensated.funnel_friction_uncertainty=[0.1,0.3]"])
    ctrl = over.build_controller("eso_compensated")
    np.testing.assert_allclose(ctrl.gains_in_use["funnel_final"], _jump_width(ctrl, np.array([0.1, 0.3])), rtol=1e-12)
    # the C export carries ε_∞ and records the u it was sized for
    from adaptive_rb.export import export_c

    assert "u = [0.1, 0.3] (funnel_friction_uncertainty)" in export_c(ctrl).header
    gains = dict(robot=slider, terms=["friction", "funnel"], friction_initial=[2.0, 3.0, 10.0])
    for bad in (1.0, -0.1, float("nan")):
        with pytest.raises(ValueError, match=r"eso_compensated.funnel_friction_uncertainty must be"):
            make_controller("eso_compensated", 1, T, funnel_friction_uncertainty=bad, **gains)
    with pytest.raises(ValueError, match=r"eso_compensated.funnel_friction_uncertainty sizes the default funnel_final"
                                         r".*funnel_final is given.*got 0.2"):
        make_controller("eso_compensated", 1, T, funnel_friction_uncertainty=0.2, funnel_final=1e-3, **gains)
    with pytest.raises(ValueError, match=r"funnel_friction_uncertainty is a gain of the 'funnel' term"):
        make_controller("eso_compensated", 1, T, robot=slider, terms=["friction"], funnel_friction_uncertainty=0.2)
    from adaptive_rb.controllers.eso_compensated import ESOCompensatedController

    built = dict(make_controller("eso_compensated", 1, T, **gains).gains_in_use)
    with pytest.raises(ValueError, match=r"ESOCompensatedController.funnel_friction_uncertainty must be in \[0, 1\)"):
        ESOCompensatedController(1, T, **{**built, "funnel_friction_uncertainty": 2.0})


CORNER = ["plant.friction.static=[42.0,21.0]", "plant.friction.coulomb=[12.0,6.0]",
          "plant.friction.stribeck_velocity=[4.0e-4,4.0e-4]"]


@pytest.mark.slow
def test_a_plant_inside_the_declared_friction_stays_inside_the_default_funnel():
    """xy_table at the corner of the default box (F_s +40 %, F_c −40 %, v_s 0.4×: a Stribeck hump 3× the datasheet's,
    the steepest slope 7.5× its), 20 s (two velocity reversals of Y, one of X): no step leaves the default funnel after
    the 2 s transient (measured: |s|/F at most 0.36 / 0.67). Declared exact (u = 0), the same plant is
    outside the box its funnel holds and leaves it at a reversal of Y (measured: |s|/F 1.8, 18 steps)."""
    p = load_preset("xy_table").with_overrides(CORNER)
    out = {}
    for u in (None, 0.0):
        gains = {} if u is None else {"funnel_friction_uncertainty": u}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            res = p.simulate("eso_compensated", duration=20.0, progress=False, terms=WITH_FUNNEL, **gains)
        after = res.t >= 2.0
        d = res.diagnostics
        out[u] = (np.max(np.abs(d["s"][after]) / d["funnel_boundary"][after], axis=0),
                  funnel_violations(res, transient=2.0))
    inside, violations = out[None]
    assert np.all(violations == 0) and np.all(inside < 1.0), out[None]
    assert np.sum(out[0.0][1]) > 0 and np.max(out[0.0][0]) > 1.0, out[0.0]


def test_batched_rows_are_single_runs(slider):
    rng = np.random.default_rng(5)
    B, steps = 3, 60
    gains = dict(terms=["friction", "funnel"], stribeck_velocity=1e-3, friction_initial=[2.0, 3.0, 10.0])
    batch = make_controller("eso_compensated", 1, T, robot=slider, reference=Sinusoid([1e-3], [1.0]), **gains)
    singles = [make_controller("eso_compensated", 1, T, robot=slider, reference=Sinusoid([1e-3], [1.0]), **gains)
               for _ in range(B)]
    batch.reset(batch=B)
    for k in range(steps):
        q, v = rng.normal(scale=1e-3, size=(B, 1)), rng.normal(scale=1e-3, size=(B, 1))
        ref = Reference(*(rng.normal(scale=1e-3, size=1) for _ in range(3)))
        u = batch.update(k * T, q, v, ref)
        rows = [c.update(k * T, q[i], v[i], ref) for i, c in enumerate(singles)]
        np.testing.assert_allclose(u, np.stack(rows), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(batch.state.outside_count, np.stack([c.state.outside_count for c in singles]))
    np.testing.assert_allclose(batch.state.funnel_gain, np.stack([c.state.funnel_gain for c in singles]), atol=1e-12)


def test_the_batch_counts_the_steps_outside():
    """simulate_batch reads the count from ``ctrl.state.outside_count``: a too-narrow funnel is counted on every run
    (the tuner's and Monte-Carlo's funnel verdicts), the default one on none."""
    from adaptive_rb.batch import BatchPlant, simulate_batch

    p = load_preset("xy_table")
    nominal = p.build_plant()
    plants = BatchPlant.from_plants([nominal, nominal])
    ref = p.build_reference()
    counts = {}
    for label, extra in (("default", {}), ("narrow", {"funnel_final": 1e-7, "funnel_initial": 2e-7})):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            ctrl = p.build_controller("eso_compensated", plant=nominal, terms=WITH_FUNNEL, **extra)
            counts[label] = np.asarray(simulate_batch(plants, ctrl, ref, 0.4, transient=0.2).funnel_violations)
    assert np.all(counts["default"] == 0), counts["default"]
    assert np.all(counts["narrow"] > 100), counts["narrow"]
