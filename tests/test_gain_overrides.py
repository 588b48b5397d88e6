"""One gain the user sets replaces that gain alone: every other key keeps its model-scaled value, in the three
interfaces (Python ``make_controller``, a preset table incl. a term table, ``--set``)."""
import json

import numpy as np
import pytest

import adaptive_rb as ar
from adaptive_rb.cli import main
from adaptive_rb.controllers import make_controller
from adaptive_rb.defaults import derive_defaults, preset_toml
from adaptive_rb.model import data_dir
from adaptive_rb.presets import load_preset
from adaptive_rb.scaling import model_scale

T = 1e-3
XY_URDF = data_dir("urdf") / "xy_table.urdf"


def _model_feedback(robot, ref):
    """Γ = κ_Γ m / T at the default feedback_ratio κ_Γ = 0.3 (adaptive_rb.scaling, Notes)."""
    return 0.3 * model_scale(robot, T, reference=ref).inertia / T


def _same_except(a, b, changed):
    """Every key of a and b but ``changed`` is equal: strings and choices exactly, numbers to 1e-12 relative
    (the same formula; funnel_final feeds the gap floor c = ρ̂(0) T / (κ_cap m ε_∞) with ρ̂(0) ∝ ε_∞, the same c
    to round-off)."""
    assert set(a) == set(b)
    for key in a:
        if key in changed:
            continue
        va, vb = a[key], b[key]
        try:
            fa, fb = np.asarray(va, dtype=float), np.asarray(vb, dtype=float)
        except (TypeError, ValueError):
            assert va == vb, key
            continue
        np.testing.assert_allclose(fa, fb, rtol=1e-12, atol=0, err_msg=key)


@pytest.mark.parametrize("name, key, value", [("adaptive", "deadzone_leakage", 0.0),
                                               ("robust_adaptive", "funnel_final", 1e-3),
                                               ("robust_adaptive", "slope", 12.0),
                                               ("pid", "ki", 5.0),
                                               ("sliding_mode", "switching_gain", 40.0)])
def test_python_override_replaces_one_key(xy_table, name, key, value):
    """The key given is used as given; every other key is the model's. One stated exception: ρ̂(0) is scaled as
    κ_ρ ε_∞ m/T, so with ε_∞ given it follows it (the funnel's centre gain ρ̂(0)/ε_∞ stays the model's)."""
    ref = ar.Sinusoid([2e-3, 2e-3], [0.2, 0.25])
    scaled = make_controller(name, 2, T, robot=xy_table, reference=ref).gains_in_use
    over = make_controller(name, 2, T, robot=xy_table, reference=ref, **{key: value}).gains_in_use
    np.testing.assert_array_equal(np.asarray(over[key], dtype=float), value)
    # the model gives Γ ≈ 0.3 m/T: thousands of N·s/m on a 17 kg axis, not the fixed default 10
    if "feedback_gain" in scaled:
        np.testing.assert_allclose(scaled["feedback_gain"], _model_feedback(xy_table, ref), rtol=1e-12)
    derived = {"funnel_initial_gain"} if key == "funnel_final" else set()
    _same_except(scaled, over, {key} | derived)
    if derived:
        np.testing.assert_allclose(over["funnel_initial_gain"] / over["funnel_final"],
                                   scaled["funnel_initial_gain"] / scaled["funnel_final"], rtol=1e-12)


def test_python_override_with_a_compensation_subset_keeps_the_model_feedback(xy_table):
    """The issue's example: compensation=["deadzone"], deadzone_leakage=0.0 on the XY table."""
    ref = ar.Sinusoid([2e-3, 2e-3], [0.2, 0.25])
    base = make_controller("adaptive", 2, T, robot=xy_table, reference=ref, compensation=["deadzone"])
    ctrl = make_controller("adaptive", 2, T, robot=xy_table, reference=ref, compensation=["deadzone"],
                           deadzone_leakage=0.0)
    np.testing.assert_array_equal(ctrl.gains_in_use["feedback_gain"], base.gains_in_use["feedback_gain"])
    np.testing.assert_array_equal(ctrl.gains_in_use["slope"], base.gains_in_use["slope"])
    np.testing.assert_array_equal(ctrl.gains_in_use["deadzone_leakage"], 0.0)
    np.testing.assert_allclose(ctrl.gains_in_use["feedback_gain"], _model_feedback(xy_table, ref), rtol=1e-12)


def test_scaling_none_keeps_the_fixed_defaults(xy_table):
    with pytest.warns(RuntimeWarning, match="fixed defaults"):
        g = make_controller("adaptive", 2, T, robot=xy_table, scaling="none", slope=10.0).gains_in_use
    np.testing.assert_array_equal(g["feedback_gain"], 10.0)


def _xy_preset(tmp_path, controllers: str):
    d = derive_defaults(str(XY_URDF))
    data = {k: v for k, v in d.data.items() if k != "controllers"}
    data["robot"] = {**data["robot"], "source": str(XY_URDF)}
    path = tmp_path / "xy.toml"
    path.write_text(preset_toml(data) + controllers)
    return path


def test_preset_term_table_overrides_one_gain(tmp_path):
    path = _xy_preset(tmp_path, "\n[controllers.robust_adaptive]\n\n[controllers.robust_adaptive.funnel]\n"
                                "final = 2.0e-3\n")
    preset = load_preset(path)
    over = preset.build_controller("robust_adaptive").gains_in_use
    scaled = make_controller("robust_adaptive", 2, float(preset.simulation["control_dt"]),
                             robot=preset.build_robot(), reference=preset.build_reference(),
                             sensor=preset.build_plant().sensor).gains_in_use
    np.testing.assert_array_equal(np.asarray(over["funnel_final"], dtype=float), 2e-3)
    np.testing.assert_array_equal(over["feedback_gain"], scaled["feedback_gain"])
    np.testing.assert_array_equal(over["slope"], scaled["slope"])


def test_set_overrides_one_gain(tmp_path, capsys):
    path = _xy_preset(tmp_path, "\n[controllers.adaptive]\n")
    rc = main(["run", str(path), "--controller", "adaptive", "--duration", "0.2", "--transient", "0.1",
               "--json"])
    base = json.loads(capsys.readouterr().out)
    rc2 = main(["run", str(path), "--controller", "adaptive", "--duration", "0.2", "--transient", "0.1",
                "--set", "controllers.adaptive.deadzone.leakage=0.0", "--json"])
    over = json.loads(capsys.readouterr().out)
    assert rc in (0, 1) and rc2 in (0, 1)  # 1: a degraded status on this short run is not what is tested
    g0 = next(iter(base["controllers"].values()))["gains_in_use"]
    g1 = next(iter(over["controllers"].values()))["gains_in_use"]
    np.testing.assert_array_equal(np.asarray(g1["deadzone_leakage"], dtype=float), 0.0)
    assert np.all(np.asarray(g0["feedback_gain"]) > 100.0)  # κ_Γ m/T: hundreds of N·s/m at least, not 10
    for key in g0:
        if key != "deadzone_leakage":
            assert g0[key] == g1[key], key
