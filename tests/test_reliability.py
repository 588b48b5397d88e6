"""Inputs either take effect or are refused (with the file, the key, the rule and the value), and
what a run computed survives interruption: issue-by-issue regression tests of the CLI and presets."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from adaptive_rb.cli import main
from adaptive_rb.experiments import prepare, run_controller
from adaptive_rb.model import data_dir
from adaptive_rb.presets import load_preset

EXE = Path(sys.executable).with_name("adaptive-rb")
SHORT = ("--duration", "0.6", "--transient", "0.2", "--no-progress")


def cli(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def one_json(out: str) -> dict:
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert len(lines) == 1, out
    return json.loads(lines[0])


# ------------------------------------------------------------ --set robot.*
def test_set_robot_armature_changes_the_plant(capsys):
    """--set robot.armature used to be recorded in the JSON and ignored by the run."""
    base = prepare("xy_table", duration=0.6, transient=0.2)
    heavy = prepare("xy_table", ["robot.armature=[1.0, 1.0]"], duration=0.6, transient=0.2)
    assert np.allclose(base.build_robot().armature, [16.9, 9.7])
    assert np.allclose(heavy.build_robot().armature, [1.0, 1.0])
    rms = [run_controller(p, "pd").metrics["rms_error"] for p in (base, heavy)]
    assert not np.allclose(rms[0], rms[1], rtol=1e-3), rms


@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_set_robot_lock_joints_and_name_take_effect(capsys):
    rc, _, err = cli(capsys, "run", "xy_table", "--controller", "pd", *SHORT, "--set", 'robot.lock_joints=["nope"]')
    assert rc == 2 and "nope" in err and "lock_joints" in err
    rc, out, _ = cli(capsys, "run", "xy_table", "--controller", "pd", *SHORT, "--set", 'name="renamed"', "--json")
    assert rc == 0 and one_json(out)["preset"] == "renamed"


def test_set_robot_source_loads_the_other_robot():
    p = prepare("two_link_arm", [f'robot.source="{data_dir("urdf") / "xy_table.urdf"}"',
                                 "robot.armature=[1.0, 1.0]"], duration=0.6, transient=0.2)
    assert p.build_robot().joint_names == ["x", "y"]


# ------------------------------------------------------- missing URDF paths
def test_missing_urdf_is_an_error_not_a_shipped_robot(capsys, tmp_path):
    text = (data_dir("robots") / "two_link_arm.toml").read_text()
    bad = tmp_path / "mine.toml"
    bad.write_text(text.replace('source = "../urdf/two_link_arm.urdf"',
                                'source = "/home/user/my_robots/two_link_arm.urdf"'))
    rc, _, err = cli(capsys, "run", str(bad), *SHORT)
    assert rc == 2
    assert "/home/user/my_robots/two_link_arm.urdf" in err and "does not exist" in err and "robot.source" in err
    # a bare file name is relative to the preset too: no fallback to the package's urdf/
    bare = tmp_path / "bare.toml"
    bare.write_text(text.replace('source = "../urdf/two_link_arm.urdf"', 'source = "two_link_arm.urdf"'))
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_preset(bare)


# --------------------------------------------------------- values at load
@pytest.mark.parametrize("override, key", [
    ("controllers.robust_adaptive.funnel_final=-1", "controllers.robust_adaptive.funnel_final"),
    ("plant.friction.coulomb=[-1.0, 2.0]", "plant.friction.coulomb"),
    ("simulation.transient=nan", "simulation.transient"),
    ("simulation.control_dt=0.0", "simulation.control_dt"),
    ("simulation.q0=[0.5, 0.0]", "simulation.q0"),
    ("simulation.integrator=midpoint", "simulation.integrator"),
])
def test_bad_values_are_refused_at_load_naming_file_and_key(capsys, override, key):
    rc, out, err = cli(capsys, "run", "xy_table", "--duration", "3", "--no-progress", "--set", override)
    assert rc == 2 and out == ""
    assert key in err and "xy_table.toml" in err, err
    assert "steps in" not in err  # refused before any simulation


@pytest.mark.parametrize("duration, words", [("1e9", "GiB"), ("1e-4", "one control period"),
                                             ("1.5", "--transient")])
def test_durations_that_cannot_give_numbers_are_refused(capsys, duration, words):
    rc, _, err = cli(capsys, "run", "xy_table", "--duration", duration, "--no-progress")
    assert rc == 2 and words in err, err


# ------------------------------------------------------------ output paths
@pytest.mark.parametrize("option, name", [("--save", "missing/run.npz"), ("--save", "adir"), ("--csv", "run.npz"),
                                          ("--plot", "missing/x.png"), ("--html", "adir")])
def test_output_paths_are_checked_before_the_run(capsys, tmp_path, option, name):
    (tmp_path / "adir").mkdir()
    rc, out, err = cli(capsys, "run", "xy_table", "--controller", "pd", *SHORT, option, str(tmp_path / name), "--json")
    assert rc == 2 and out == "" and option in err, err
    assert "steps in" not in err
    assert not (tmp_path / "adir.npz").exists()


# --------------------------------------------------------------------- JSON
HOLD = ["reference.kind=hold", "reference.goal=[0.0, 0.0]", 'reference.amplitude=[0.0, 0.0]']


def test_json_survives_a_zero_over_zero_ratio(capsys, tmp_path):
    """Stiction holds the table exactly on a set-point: every RMS is 0 and the ratio 0/0 is null."""
    text = (data_dir("robots") / "xy_table.toml").read_text()
    text = text.replace('kind = "sinusoid"\namplitude = [2.0e-3, 2.0e-3]\nfrequency = [0.2, 0.25]',
                        'kind = "hold"\ngoal = [0.0, 0.0]').replace("../urdf/", str(data_dir("urdf")) + "/")
    assert 'kind = "hold"' in text
    preset = tmp_path / "hold.toml"
    preset.write_text(text)
    rc, out, err = cli(capsys, "compare", str(preset), "--controllers", "pd,adaptive", *SHORT, "--json")
    assert rc == 0, err
    payload = one_json(out)
    assert payload["controllers"]["adaptive"]["rms_error"] == [0.0, 0.0]
    assert payload["controllers"]["pd"]["rms_ratio"] == [None, None]


# ----------------------------------------------------------------- degraded
@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_a_saturated_run_is_degraded_not_ok(capsys):
    args = ("run", "two_link_arm", "--controller", "pd", *SHORT, "--set", "plant.saturation.limit=[0.2, 0.2]")
    rc, out, err = cli(capsys, *args, "--json")
    ctrl = one_json(out)["controllers"]["pd"]
    assert rc == 0 and ctrl["status"] == "degraded", ctrl
    assert any("saturation limit" in r for r in ctrl["reasons"]) and "warning" in err
    rc, _, _ = cli(capsys, *args, "--strict")
    assert rc == 1


def test_a_healthy_run_stays_ok(capsys):
    rc, out, _ = cli(capsys, "run", "xy_table", "--controller", "adaptive", *SHORT, "--json", "--strict")
    ctrl = one_json(out)["controllers"]["adaptive"]
    assert rc == 0 and ctrl["status"] == "ok" and ctrl["reasons"] == []


# --------------------------------------------------------------- montecarlo
@pytest.mark.parametrize("flag, value", [("--workers", "-1"), ("--workers", "0"), ("--chunks", "0"),
                                         ("--runs", "0"), ("--perturb", "1.5")])
def test_montecarlo_refuses_bad_counts(capsys, flag, value):
    rc, _, err = cli(capsys, "montecarlo", "xy_table", "--duration", "0.3", "--transient", "0.1", flag, value)
    assert rc == 2 and flag.lstrip("-") in err, err


def test_montecarlo_unreachable_scheduler_is_a_usage_error(capsys):
    rc, _, err = cli(capsys, "montecarlo", "xy_table", "--runs", "2", "--duration", "0.3", "--transient", "0.1",
                     "--scheduler", "tcp://127.0.0.1:9")
    assert rc == 2 and "scheduler" in err and "Traceback" not in err


def test_montecarlo_reports_each_diverged_plant_and_exits_1(capsys, tmp_path):
    unstable = (Path(__file__).parent / "test_cli.py").read_text().split('UNSTABLE = """\\\n')[1].split('"""')[0]
    preset = tmp_path / "unstable.toml"
    preset.write_text(unstable.replace("{URDF}", str(data_dir("urdf") / "two_link_arm.urdf")))
    rc, out, _ = cli(capsys, "montecarlo", str(preset), "--controllers", "pd", "--runs", "3", "--json")
    assert rc == 1
    failed = json.loads(out)["controllers"]["pd"]["failed_plants"]
    assert [f["plant"] for f in failed] == [0, 1, 2]
    assert all(f["kind"] == "diverged" and f["time"] > 0 and "joint" in f["message"] for f in failed)


# ------------------------------------------------------------------ signals
def _restore_signals():
    # a suite started in the background by a non-interactive shell inherits SIGINT ignored, and Python
    # then (rightly) keeps ignoring it; the command under test must see Ctrl-C as a terminal sends it
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _spawn(*argv):
    return subprocess.Popen([str(EXE), *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"}, preexec_fn=_restore_signals)


def _wait_for(proc, text: str, timeout: float = 120.0) -> str:
    seen = ""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        line = proc.stderr.readline()
        if not line and proc.poll() is not None:
            break
        seen += line
        if text in line:
            return seen
    proc.kill()
    raise AssertionError(f"never saw {text!r}; stderr so far:\n{seen}")


@pytest.mark.slow  # a fresh CLI process running 200 s of PD before the signal (the SIGTERM montecarlo case stays fast)
@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_one_signal_ends_compare_and_keeps_what_finished(sig, code):
    proc = _spawn("compare", "xy_table", "--controllers", "pd,adaptive,robust_adaptive", "--duration", "200",
                  "--no-progress", "--json")
    _wait_for(proc, "  pd ")  # the first controller's line: it finished
    time.sleep(0.5)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    payload = one_json(out)
    assert payload["interrupted"] is True
    assert payload["controllers"]["pd"]["status"] == "ok" and len(payload["controllers"]["pd"]["rms_error"]) == 2
    assert payload["controllers"]["adaptive"]["status"] == "interrupted"
    assert payload["not_run"] == ["robust_adaptive"]


@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_sigterm_ends_montecarlo_and_reports_the_finished_plants():
    proc = _spawn("montecarlo", "xy_table", "--controllers", "adaptive", "--runs", "40", "--chunks", "40",
                  "--duration", "2", "--transient", "0.5", "--json")
    _wait_for(proc, "chunk 1/40 finished")
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    summary = json.loads(out)
    assert summary["interrupted"] is True and 1 <= summary["runs_completed"] < 40
    assert len(summary["controllers"]["adaptive"]["rms_median"]) == 2


# --------------------------------------------------------------- hard stops
def test_hard_stops_turn_a_swing_past_the_limits_into_physics(capsys, tmp_path):
    """A free double pendulum swinging past its URDF limits diverges without stops; with
    [plant.stops] it is a contact: the run is not 'diverged' and q stays inside the limits."""
    urdf = data_dir("urdf") / "two_link_arm.urdf"
    base = (f'name = "swing"\n[robot]\nsource = "{urdf}"\n[plant.friction]\nmodel = "none"\n'
            '[reference]\nkind = "hold"\ngoal = [0.0, 0.0]\n'
            '[simulation]\nduration = 2.0\ntransient = 0.5\nq0 = [1.0, -1.0]\n[controllers.pd]\nkp = 0.0\nkd = 0.0\n'
            'gravity_compensation = false\n')  # free: the scaled PD would hold it up against gravity
    free, stopped = tmp_path / "free.toml", tmp_path / "stopped.toml"
    free.write_text(base)
    stopped.write_text(base + "[plant.stops]\nrestitution = 0.5\n")
    lo, hi = load_preset(stopped).build_robot().limits.lower, load_preset(stopped).build_robot().limits.upper
    rc, out, _ = cli(capsys, "run", str(free), "--controller", "pd", "--json", "--no-progress")
    assert one_json(out)["controllers"]["pd"]["status"] == "diverged"
    res = run_controller(load_preset(stopped), "pd").result
    assert res.status == "ok"
    assert np.all(res.q >= lo - 1e-9) and np.all(res.q <= hi + 1e-9)
    assert np.any(np.isclose(res.q, lo, atol=1e-6) | np.isclose(res.q, hi, atol=1e-6))  # it did reach a stop


# ------------------------------------------------------------ configuration
@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_extends_gives_the_base_table_and_the_log_records_the_configuration(tmp_path):
    p = load_preset("xy_table")
    assert p.gains("robust_adaptive")["feedback_gain"] == p.gains("adaptive")["feedback_gain"] == [1.0e4, 5.0e3]
    moved = p.with_overrides(["controllers.adaptive_no_comp.slope=20.0"])
    assert moved.gains("robust_adaptive")["slope"] == 20.0  # through adaptive -> adaptive_no_comp
    with pytest.raises(ValueError, match="makes a cycle"):
        p.with_overrides(['controllers.adaptive.extends="robust_adaptive"'])
    res = prepare(p, duration=0.3, transient=0.1).simulate("robust_adaptive", progress=False)
    assert res.meta["gains"]["funnel_initial_gain"] == [40.0, 20.0] and res.meta["preset"] == "xy_table"
    res.save(tmp_path / "run.npz")
    from adaptive_rb.log import SimResult

    assert SimResult.load(tmp_path / "run.npz").meta["preset_values"]["simulation"]["duration"] == 0.3
