"""Any robot without hand tuning: each robot runs on its default preset (plant and reference from
the URDF) with the model-scaled gains, through the same path as `adaptive-rb compare ROBOT`.

The criterion (issue "any robot without hand tuning"): adaptive and robust_adaptive end "ok"
(no divergence, no funnel exit, no saturation or effort excess after the transient), the RMS error
after the transient is at most 5 % of the reference amplitude on every joint, and robust adaptive
is at most 1.1x adaptive on every joint; pd and pid do not diverge.
"""
import json

import numpy as np
import pytest

from adaptive_rb.cli import main
from adaptive_rb.model import chain_urdf
from adaptive_rb.presets import preset_names

pytestmark = pytest.mark.slow

ROBOTS = ["ur3", "ur5", "ur10", "kinova", "xarm7", "z1", "talos_arm", "panda", "bravo7_no_ee", "finger_edu",
          "double_pendulum", "asr_twodof", "chain10", "chain30"]
DURATION = "10"


def _source(name, tmp_path_factory, capsys):
    if name in preset_names():  # panda, ur5: a shipped preset of that name has hand-tuned gains, so the
        # robot's default preset goes through `adaptive-rb init` (which reads the name as a robot), as a user would
        path = tmp_path_factory.mktemp("init") / f"{name}.toml"
        assert main(["init", name, "-o", str(path)]) == 0
        capsys.readouterr()
        return str(path)
    if not name.startswith("chain"):
        return name
    path = tmp_path_factory.mktemp("urdf") / f"{name}.urdf"
    path.write_text(chain_urdf(int(name[5:])))
    return str(path)


@pytest.mark.parametrize("robot", ROBOTS)
def test_default_gains_track_any_robot(robot, capsys, tmp_path_factory):
    source = _source(robot, tmp_path_factory, capsys)
    rc = main(["compare", source, "--controllers", "pd,pid,adaptive,robust_adaptive", "--duration", DURATION,
               "--json", "--no-progress"])
    out, err = capsys.readouterr()
    payload = json.loads(out)
    amplitude = np.abs(np.asarray(payload["preset_values"]["reference"]["amplitude"], dtype=float))
    amplitude = np.broadcast_to(amplitude, (len(payload["joint_names"]),))
    ctrls = payload["controllers"]
    for name in ("adaptive", "robust_adaptive"):
        c = ctrls[name]
        assert c["status"] == "ok", f"{robot} {name}: {c['status']}: {c['message']}"
        rms = np.asarray(c["rms_error"])
        worst = int(np.argmax(rms / amplitude))
        assert np.all(rms <= 0.05 * amplitude), (
            f"{robot} {name}: joint {payload['joint_names'][worst]} RMS {rms[worst]:.3g} > 5 % of "
            f"{amplitude[worst]:.3g}")
    ratio = np.asarray(ctrls["robust_adaptive"]["rms_error"]) / np.asarray(ctrls["adaptive"]["rms_error"])
    assert np.all(ratio <= 1.1), f"{robot}: robust adaptive / adaptive per joint = {np.round(ratio, 3)}"
    for name in ("pd", "pid"):  # pid: its integral is slowed by the slowest mode ratio (scaling Notes)
        assert ctrls[name]["status"] != "diverged", f"{robot} {name}: {ctrls[name]['message']}"
    assert rc in (0, 1)  # pd may be degraded on a heavy arm: reported, not hidden
