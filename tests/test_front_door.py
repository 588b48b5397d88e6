"""What a new user meets first: init's relative URDF path and hint, the assumptions a robot's run prints, one-line
warnings and contract errors, units chosen by magnitude, a tuned table applied with --gains, montecarlo's --set and
schema, and the recommendation compare prints."""
import json
import math
import sys
import textwrap

import numpy as np
import pytest

from adaptive_rb import tuning
from adaptive_rb._units import position, positions, rate
from adaptive_rb.tuned import mark_unfit
from adaptive_rb.cli import main
from adaptive_rb.controllers import register
from adaptive_rb.experiments import compare, prepare
from adaptive_rb.model import data_dir
from adaptive_rb.reference import Sinusoid

XY_URDF = data_dir("urdf") / "xy_table.urdf"


def run_cli(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


# ------------------------------------------------------------------ units
@pytest.mark.parametrize("value, unit, text", [(3e-7, "m", "0.3 µm"), (2.155e-05, "m", "21.6 µm"),
                                               (1.2e-3, "m", "1.2 mm"), (0.0153, "rad", "15.3 mrad"),
                                               (1.5, "rad", "1.5 rad"), (0.0, "m", "0 m"),
                                               (9.9996e-4, "m", "1 mm"), (math.nan, "rad", "nan rad")])
def test_a_position_takes_the_prefix_its_magnitude_needs(value, unit, text):
    assert position(value, unit) == text


def test_status_line_and_rates_carry_units():
    assert positions([2.155e-05, 3.1e-4], ["m", "rad"]) == "[21.6 µm, 310 µrad]"
    assert rate(812.34, "m") == "812.3 N/s" and rate(5.0, "rad") == "5 N·m/s"


# -------------------------------------------------------------- reference
def test_sinusoid_broadcasts_a_scalar_amplitude_to_the_offsets_joints():
    s = Sinusoid(0.3, 0.5, offset=[0.0, -1.57, 1.57, -1.57, -1.57, 0.0])
    assert s.n_joints == 6
    np.testing.assert_array_equal(s.amplitude, 0.3)
    np.testing.assert_allclose(s(0.0).q, [0.0, -1.57, 1.57, -1.57, -1.57, 0.0])
    with pytest.raises(ValueError, match=r"Sinusoid\.offset must be a scalar or have shape \(2,\); got shape \(3,\)"):
        Sinusoid([0.1, 0.2], 0.4, offset=[0.0, 0.0, 0.0])


# ------------------------------------------------------------------- init
def test_init_writes_the_urdf_relative_to_the_preset_and_a_hint_from_the_robots_scale(tmp_path, capsys):
    import tomllib

    urdf = tmp_path / "robot" / "xy.urdf"
    urdf.parent.mkdir()
    urdf.write_text(XY_URDF.read_text())
    out = tmp_path / "presets" / "my.toml"
    out.parent.mkdir()
    rc, _, err = run_cli(capsys, "init", urdf, "-o", out)
    assert rc == 0, err
    text = out.read_text()
    data = tomllib.loads(text)
    assert data["robot"]["source"] == "../robot/xy.urdf"
    # the hint's example is half the model's ε_∞ for this robot (not a fixed 0.01)
    preset = prepare(str(out))
    eps = preset.build_controller("robust_adaptive").gains_in_use["funnel_final"]
    hint = "[" + ", ".join(f"{v:.3g}" for v in 0.5 * np.asarray(eps)) + "]"
    assert f"[controllers.robust_adaptive.funnel] final = {hint}" in text
    # the pair moves together: the copied folder still loads
    moved = tmp_path / "moved"
    (moved / "robot").mkdir(parents=True)
    (moved / "presets").mkdir()
    (moved / "robot" / "xy.urdf").write_text(urdf.read_text())
    (moved / "presets" / "my.toml").write_text(text)
    assert prepare(str(moved / "presets" / "my.toml")).robot_source() == str((moved / "robot" / "xy.urdf").resolve())


def test_run_on_a_urdf_prints_its_assumptions(capsys):
    rc, _, err = run_cli(capsys, "run", XY_URDF, "--controller", "pd", "--duration", "0.2", "--transient", "0.1")
    assert rc in (0, 1), err
    for word in ("no preset, so every value below is an assumption", "reference: sinusoid", "friction: tustin",
                 "deadzone: right", "saturation:", "encoder: resolution", "gains: none written"):
        assert word in err, word


# ---------------------------------------------------- warnings and errors
def _user_module(tmp_path, monkeypatch, body: str, name: str):
    (tmp_path / f"{name}.py").write_text(textwrap.dedent(body))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)


def test_a_user_controller_missing_dt_is_a_one_line_usage_error(tmp_path, monkeypatch, capsys):
    _user_module(tmp_path, monkeypatch, """
        import numpy as np
        class NoDt:
            def __init__(self, n_joints, dt):
                self.n_joints, self.diagnostics = n_joints, {}
            def reset(self):
                pass
            def update(self, t, q, v, ref):
                return np.zeros(self.n_joints)
        """, "nc_nodt")
    rc, _, err = run_cli(capsys, "run", "xy_table", "--controller", "nc_nodt:NoDt", "--duration", "0.1",
                         "--transient", "0.05")
    assert rc == 2
    lines = [line for line in err.splitlines() if "error" in line]
    assert len(lines) == 1 and "lacks dt of the controller contract" in lines[0]
    assert "Traceback" not in err


def test_warnings_print_as_one_line_without_source_paths(tmp_path, monkeypatch, capsys):
    _user_module(tmp_path, monkeypatch, """
        import warnings
        import numpy as np
        class Loud:
            def __init__(self, n_joints, dt):
                warnings.warn("nc_loud: this gain is\\nodd", RuntimeWarning)
                self.n_joints, self.dt, self.diagnostics = n_joints, dt, {}
            def reset(self):
                pass
            def update(self, t, q, v, ref):
                return np.zeros(self.n_joints)
        """, "nc_loud")
    rc, _, err = run_cli(capsys, "run", "xy_table", "--controller", "nc_loud:Loud", "--duration", "0.1",
                         "--transient", "0.05")
    assert rc in (0, 1)
    assert "warning: nc_loud: this gain is\\nodd" in err.splitlines()  # one line: the newline shown escaped
    assert "nc_loud.py" not in err and "warnings.warn" not in err


# ------------------------------------------------------- tuned tables
def test_a_tuned_table_applies_with_gains_and_a_bad_file_is_refused(tmp_path, capsys):
    gains = tmp_path / "tuned.toml"
    gains.write_text("[controllers.adaptive]\nfeedback_ratio = 0.2\nbandwidth = 15.0\n")
    rc, out, err = run_cli(capsys, "run", "xy_table", "--controller", "adaptive", "--gains", gains,
                           "--duration", "0.2", "--transient", "0.1", "--json")
    assert rc in (0, 1), err
    used = json.loads(out)["controllers"]["adaptive"]["gains_in_use"]
    np.testing.assert_allclose(used["slope"], 15.0)  # Λ = bandwidth: the file's knob, not the preset's 10
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant.friction]\ncoulomb = 1.0\n")
    rc, _, err = run_cli(capsys, "run", "xy_table", "--gains", bad, "--duration", "0.2", "--transient", "0.1")
    assert rc == 2 and "holds [controllers.NAME] tables only; got key 'plant'" in err


def _trial(saturated=0.0, over_effort=0.0, ratio=0.5):
    z = np.zeros((1, 2))
    return tuning.Trial(0, {}, {}, z, z, z, 1e-3, np.zeros(2), ratio, saturated=saturated, over_effort=over_effort)


@pytest.mark.parametrize("saturated, over, healthy", [(0.0, 0.5, True), (0.01, 1.0, True), (0.011, 0.5, False),
                                                      (0.0, 1.01, False)])
def test_a_trial_is_feasible_only_when_healthy(saturated, over, healthy):
    """The run status' rules: saturated on at most 1 % of the steps, |u| within the effort limit."""
    t = _trial(saturated, over)
    assert t.healthy is healthy and t.feasible is healthy
    assert (tuning._health_constraint(t) <= 0) is healthy
    assert (tuning._status(t, None) == "infeasible") is (not healthy)


def test_fair_marks_a_controller_that_does_not_track(tmp_path):
    register("nc_zero", lambda n_joints, dt: _Zero(n_joints, dt), replace=True)
    p = prepare("xy_table", duration=0.6, transient=0.2)
    comp = compare(p, ["nc_zero"], bar=False)
    outcome = comp.outcomes["nc_zero"]
    mark_unfit(outcome, None, 0.2)
    assert outcome.status == "degraded"
    assert any("did not track" in r for r in outcome.reasons)


class _Zero:
    def __init__(self, n_joints, dt):
        self.n_joints, self.dt, self.diagnostics = n_joints, dt, {}

    def reset(self):
        pass

    def update(self, t, q, v, ref):
        return np.zeros(np.shape(q))


# ------------------------------------------------------- compare and montecarlo
def test_compare_recommends_the_best_healthy_controller(capsys):
    rc, out, err = run_cli(capsys, "compare", "xy_table", "--controllers", "pd,pid", "--duration", "0.6",
                           "--transient", "0.2", "--json")
    data = json.loads(out)
    rec = data["recommendation"]
    ok = {n: c for n, c in data["controllers"].items() if c["status"] == "ok"}
    shares = [r["worst_share"] for r in rec["ranking"] if r["status"] == "ok"]
    assert shares == sorted(shares)
    if ok:
        assert rec["controller"] == rec["ranking"][0]["controller"] and rec["controller"] in ok
    else:
        assert rec["controller"] is None


@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_montecarlo_takes_set_and_writes_its_schema():
    import subprocess
    from pathlib import Path

    exe = Path(sys.executable).with_name("adaptive-rb")
    out = subprocess.run([str(exe), "montecarlo", "xy_table", "--runs", "2", "--controllers", "adaptive",
                          "--set", "simulation.duration=0.4", "--set", "simulation.transient=0.1", "--json"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["schema"] == "adaptive_rb.montecarlo/1"
    assert data["duration"] == 0.4 and data["overrides"] == ["simulation.duration=0.4", "simulation.transient=0.1"]
    bad = subprocess.run([str(exe), "montecarlo", "xy_table", "--runs", "2", "--set", "plant.frictoin.coulomb=1"],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "frictoin" in bad.stderr
