"""Every built-in controller runs on a one-joint robot with its model-scaled defaults.

Pinocchio returns a one-joint robot's (1, k) matrices (the joint-torque regressor) as vectors; a law
that multiplies them as matrices must still get (1, k). Generated from the registry, on a gravity-loaded
revolute pendulum loaded from a URDF file through the default preset a user's ``adaptive-rb run`` builds.
"""
import warnings
from pathlib import Path

import numpy as np
import pytest

import adaptive_rb as ar
from adaptive_rb.controllers import CONTROLLER_NAMES
from adaptive_rb.defaults import default_preset
from adaptive_rb.presets import _validated
from adaptive_rb.regressor import reference_regressor, regressor

PENDULUM = """<?xml version="1.0"?>
<robot name="pendulum"><link name="base"/>
<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0"/><axis xyz="0 1 0"/>
<limit lower="-3" upper="3" effort="20" velocity="5"/></joint>
<link name="l1"><inertial><origin xyz="0.1 0 0"/><mass value="1.0"/>
<inertia ixx="1e-3" ixy="0" ixz="0" iyy="3e-3" iyz="0" izz="3e-3"/></inertial></link></robot>
"""


@pytest.fixture(scope="module")
def preset(tmp_path_factory):
    path = tmp_path_factory.mktemp("one_joint") / "pendulum.urdf"
    path.write_text(PENDULUM)
    data = default_preset(path)
    data["simulation"]["duration"], data["simulation"]["transient"] = 1.0, 0.5
    return _validated("pendulum", Path(path).with_suffix(".toml"), data)


def test_the_regressors_of_one_joint_are_matrices(preset):
    robot = preset.build_robot()
    q = v = a = np.array([0.3])
    Y = regressor(robot, q, v, a)
    assert Y.shape == (1, 10)
    # Y theta = rnea - armature a (the regressor's definition), to round-off
    from adaptive_rb.regressor import inertial_parameters
    import pinocchio as pin
    tau = pin.rnea(robot.model, robot.data, q, v, a) - robot.model.armature * a
    np.testing.assert_allclose(Y @ inertial_parameters(robot), tau, rtol=1e-12, atol=1e-12)
    assert reference_regressor(robot, q, v, v, a).shape == (1, 10)


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_every_controller_runs_on_a_one_joint_robot(preset, name):
    plant = preset.build_plant()
    ctrl = preset.build_controller(name, plant=plant)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = ar.simulate(plant, ctrl, preset.build_reference(), preset.simulation["duration"],
                          control_dt=preset.simulation["control_dt"], progress=False)
    assert res.status in ("ok", "degraded"), (name, res.status, res.message if hasattr(res, "message") else "")
    assert np.all(np.isfinite(res.q))
