"""Your own controller is first class: register(name, factory), "module:Class" names on the CLI and in
presets, gains from the factory's signature, and the contract checked with a clear error."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from adaptive_rb.controllers import check_controller, controller_names, controller_parameters, make_controller, register
from adaptive_rb.experiments import prepare, run_controller

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
EXE = Path(sys.executable).with_name("adaptive-rb")
sys.path.insert(0, str(EXAMPLES))
from my_controller import SaturatedPD  # noqa: E402


def test_register_then_run_on_a_preset_with_the_gain_taking_effect():
    name = register("test_saturated_pd", SaturatedPD, replace=True)
    assert name in controller_names() and list(controller_parameters(name)) == ["kp", "kd", "limit"]
    check_controller(make_controller(name, n_joints=2, dt=1e-3))
    p = prepare("xy_table", duration=1.0, transient=0.25)
    stiff = run_controller(p, name)
    soft = run_controller(p.with_overrides([f"controllers.{name}.kp=4.0e3"]), name)
    assert stiff.status == "ok"
    # a 100x lower kp must give a clearly larger error: the --set gain reached the controller
    assert np.all(np.asarray(soft.metrics["rms_error"]) > 2 * np.asarray(stiff.metrics["rms_error"]))


def test_unknown_gain_and_broken_contract_are_refused():
    register("test_saturated_pd", SaturatedPD, replace=True)
    with pytest.raises(ValueError, match="has no gain 'kq'"):
        make_controller("test_saturated_pd", 2, 1e-3, kq=1.0)

    class NoUpdate:
        def __init__(self, n_joints, dt):
            self.n_joints, self.dt, self.diagnostics = n_joints, dt, {}

        def reset(self):
            pass

    register("test_no_update", NoUpdate, replace=True)
    with pytest.raises(TypeError, match="lacks update"):
        make_controller("test_no_update", 2, 1e-3)
    with pytest.raises(ValueError, match="built-in"):
        register("pd", SaturatedPD)


@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_module_class_on_the_command_line(tmp_path):
    """The README's example: `adaptive-rb run xy_table --controller my_controller:SaturatedPD` in examples/."""
    out = subprocess.run([str(EXE), "run", "xy_table", "--controller", "my_controller:SaturatedPD", "--duration",
                          "1", "--transient", "0.25", "--json", "--no-progress"], cwd=EXAMPLES, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    ctrl = json.loads(out.stdout)["controllers"]["my_controller:SaturatedPD"]
    assert ctrl["status"] == "ok" and max(ctrl["rms_error"]) < 1e-3
    bad = subprocess.run([str(EXE), "run", "xy_table", "--controller", "no_such_module:X", "--duration", "1",
                          "--transient", "0.25"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "cannot import module 'no_such_module'" in bad.stderr
