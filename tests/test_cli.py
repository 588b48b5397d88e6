"""End-to-end tests of the `adaptive-rb` command line on short runs (1 s of simulated time)."""
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from adaptive_rb.cli import main
from adaptive_rb.log import SimResult
from adaptive_rb.metrics import summarize
from adaptive_rb.model import data_dir

UNSTABLE = """\
name = "unstable_arm"
description = "2-link arm, PD with a derivative gain far beyond what the 1 ms period allows"
[robot]
source = "{URDF}"
[reference]
kind = "sinusoid"
amplitude = [0.1, 0.15]
frequency = [0.4, 0.4]
[simulation]
duration = 1.0
control_dt = 1.0e-3
transient = 0.5
[controllers.pd]
kp = [1.0e3, 1.0e3]
kd = [1.0e5, 1.0e5]
"""


def run_cli(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def one_json(out: str) -> dict:
    """stdout must hold exactly one JSON object (and nothing else)."""
    payload, end = json.JSONDecoder().raw_decode(out.strip())
    assert out.strip()[end:] == "", "stdout holds more than the JSON object"
    assert isinstance(payload, dict)
    return payload


def test_check_xy_table_prints_residuals(capsys):
    rc, out, _ = run_cli(capsys, "check", "xy_table", "--samples", "20", "--seed", "3")
    assert rc == 0
    for key in ("skew", "power", "rnea", "symmetric"):
        assert key in out
    worst = float(out.split("worst residual")[1].split(",")[0])
    assert worst <= 1e-9
    assert out.rstrip().endswith("ok")


def test_check_unknown_robot_is_a_usage_error(capsys):
    rc, _, err = run_cli(capsys, "check", "xy_tabel")
    assert rc == 2
    assert "did you mean 'xy_table'" in err


@pytest.mark.slow  # loads every preset's robot (Panda, UR5, ...) to print its size
def test_robots_lists_presets_and_example_robots(capsys):
    rc, out, _ = run_cli(capsys, "robots", "--no-load")
    assert rc == 0
    for name in ("xy_table", "two_link_arm", "panda", "ur5"):
        assert name in out
    assert "n = 2" in out and "n = 7" in out  # the XY table / arm and the Panda with fingers locked
    fixed = out.split("fixed base")[1].split("floating base")[0]
    floating = out.split("floating base")[1]
    assert "ur5" in fixed and "talos" not in fixed.replace("talos_arm", "")
    assert "anymal" in floating


def test_run_json_agrees_with_saved_log(capsys, tmp_path):
    npz, csv = tmp_path / "run.npz", tmp_path / "run.csv"
    rc, out, err = run_cli(capsys, "run", "xy_table", "--controller", "robust_adaptive", "--duration", "1", "--transient", "0.5",
                           "--set", "plant.friction.coulomb=[12, 8]", "--json", "--save", str(npz),
                           "--csv", str(csv))
    assert rc == 0, err
    payload = one_json(out)
    entry = payload["controllers"]["robust_adaptive"]
    assert entry["status"] == "ok"
    res = SimResult.load(npz)
    again = summarize(res, entry["transient"])
    # the same arrays through the same arithmetic: equal up to JSON float round-trip
    np.testing.assert_allclose(entry["rms_error"], again["rms_error"], rtol=1e-12, atol=0)
    np.testing.assert_allclose(entry["max_error"], again["max_error"], rtol=1e-12, atol=0)
    assert entry["funnel_violations"] == again["funnel_violations"]
    assert entry["steps"] == res.n_steps == 1000
    # the preset values used, after --duration and --set
    values = payload["preset_values"]
    assert values["simulation"]["duration"] == 1.0
    assert values["plant"]["friction"]["coulomb"] == [12, 8]
    assert payload["overrides"] == ["plant.friction.coulomb=[12, 8]"]
    assert payload["units"] == ["m", "m"] and payload["joint_names"] == ["x", "y"]
    header = csv.read_text().splitlines()[0].split(",")
    assert header[0] == "t" and "q[x]" in header and "funnel_boundary[y]" in header


def test_compare_json_has_every_controller_and_the_paper(capsys):
    rc, out, err = run_cli(capsys, "compare", "xy_table", "--controllers", "pd,adaptive,robust_adaptive",
                           "--duration", "1", "--transient", "0.5", "--json")
    assert rc == 0, err
    payload = one_json(out)
    assert list(payload["controllers"]) == ["pd", "adaptive", "robust_adaptive"]
    for entry in payload["controllers"].values():
        assert entry["status"] == "ok"
        assert len(entry["rms_error"]) == len(entry["max_error"]) == len(entry["funnel_violations"]) == 2
        assert all(r <= m for r, m in zip(entry["rms_error"], entry["max_error"]))
    assert payload["controllers"]["adaptive"]["rms_ratio"] == [1.0, 1.0]
    ra = payload["controllers"]["robust_adaptive"]
    np.testing.assert_allclose(ra["rms_ratio"], np.divide(ra["rms_error"],
                                                          payload["controllers"]["adaptive"]["rms_error"]))
    assert payload["paper"]["ratio"]["robust_adaptive"] == [0.78, 0.37]
    assert "preset_values" in payload and payload["preset_values"]["simulation"]["duration"] == 1.0
    assert "pd" in err  # progress goes to stderr


def test_compare_table_shows_paper_columns(capsys):
    rc, out, _ = run_cli(capsys, "compare", "two_link_arm", "--controllers", "adaptive,robust_adaptive",
                         "--duration", "1", "--transient", "0.5")
    assert rc == 0
    assert "paper RMS" in out and "0.38" in out and "0.50" in out
    assert "mrad" in out and "Table 3" in out


def test_unknown_set_key_exits_2_without_traceback(tmp_path):
    exe = shutil.which("adaptive-rb") or str((__import__("pathlib").Path(sys.executable).parent / "adaptive-rb"))
    proc = subprocess.run([exe, "run", "xy_table", "--duration", "1", "--transient", "0.5", "--set", "plant.frictoin.coulomb=[1, 2]"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "frictoin" in proc.stderr and "did you mean 'friction'" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stdout == ""


def test_unknown_gain_and_controller_exit_2(capsys):
    rc, _, err = run_cli(capsys, "run", "xy_table", "--duration", "1", "--transient", "0.5", "--set", "controllers.adaptive.slop=3")
    assert rc == 2 and "'slop'" in err
    rc, _, err = run_cli(capsys, "compare", "xy_table", "--duration", "1", "--transient", "0.5", "--controllers", "pd,adaptiv")
    assert rc == 2 and "did you mean 'adaptive'" in err


def test_diverged_controller_is_reported_not_raised(capsys, tmp_path):
    preset = tmp_path / "unstable.toml"
    preset.write_text(UNSTABLE.replace("{URDF}", str(data_dir("urdf") / "two_link_arm.urdf")))
    rc, out, _ = run_cli(capsys, "compare", str(preset), "--controllers", "pd,adaptive", "--json")
    assert rc == 1
    payload = one_json(out)
    pd = payload["controllers"]["pd"]
    assert pd["status"] == "diverged" and "diverged" in pd["message"]
    assert pd["steps"] >= 1 and len(pd["rms_error"]) == 2  # partial metrics
    assert payload["paper"] is None


@pytest.mark.slow  # two full-size matplotlib figures (plots.py keeps fast tests in test_visualize.py)
def test_plots_are_written_and_not_blank(capsys, tmp_path):
    import matplotlib.image as mpimg

    cmp_png, run_png = tmp_path / "cmp.png", tmp_path / "run.png"
    rc, _, _ = run_cli(capsys, "compare", "xy_table", "--controllers", "pd,robust_adaptive", "--duration", "1", "--transient", "0.5",
                       "--plot", str(cmp_png))
    assert rc == 0
    rc, _, _ = run_cli(capsys, "run", "two_link_arm", "--controller", "robust_adaptive", "--duration", "1", "--transient", "0.5",
                       "--plot", str(run_png))
    assert rc == 0
    for png, min_rows in ((cmp_png, 600), (run_png, 1000)):
        assert png.stat().st_size > 30_000
        img = mpimg.imread(png)
        assert img.shape[0] >= min_rows  # several panels stacked
        rgb = img[..., :3]
        assert rgb.std() > 0.05  # not a blank canvas
        coloured = np.mean((rgb.max(axis=-1) - rgb.min(axis=-1)) > 0.3)
        assert coloured > 0.002  # coloured traces are drawn, not only axes
