"""The FMU of the controller: it passes fmpy's validation, and fmpy runs it in the closed loop with our plant.

fmpy (a third-party FMI tool, the ``fmu`` extra) loads the FMU's binary, and a small controller
wrapper steps it (set q, v and the reference, ``doStep(t, dt)``, get u) inside
:func:`adaptive_rb.simulate`; the run must match the Python controller's to 1e-9 (it is the
same C as the export, which matches the Python law bit for bit).
"""
import shutil
import warnings

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="needs the system C compiler cc")

from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

from adaptive_rb.controllers import controller_parameters  # noqa: E402
from adaptive_rb.export import EXPORTABLE, export_c  # noqa: E402
from adaptive_rb.export.fmu import write_fmu  # noqa: E402
from adaptive_rb.presets import load_preset  # noqa: E402
from adaptive_rb.simulate import simulate  # noqa: E402


class FMUController:
    """The controller contract over an FMU, stepped through fmpy."""

    def __init__(self, path, n, dt, tmp):
        md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.n_joints, self.dt, self.diagnostics = n, dt, {}
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path), unzipdir=str(tmp)),
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName="ctrl")
        self.fmu.instantiate()
        self.inputs = [self.vr[f"{name}[{i + 1}]"] for name in ("q", "v", "q_d", "v_d", "a_d") for i in range(n)]
        self.outputs = [self.vr[f"u[{i + 1}]"] for i in range(n)]
        self.reset()

    def reset(self):
        self.fmu.reset()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def update(self, t, q, v, ref):
        self.fmu.setReal(self.inputs, list(np.concatenate([q, v, ref.q, ref.v, ref.a])))
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=self.dt)
        return np.array(self.fmu.getReal(self.outputs))


#: Variants of a law whose FMU the default tier already runs (robust_adaptive, pid), and the DOB (the same per-joint
#: FMU layout as ADRC's); all run in the slow tier, as does every two_link_arm case.
FMU_VARIANTS = {"adaptive_no_comp", "adaptive_gain_matched", "adaptive", "sliding_mode", "pd", "dob"}


@pytest.mark.parametrize("preset", ["xy_table", pytest.param("two_link_arm", marks=pytest.mark.slow)])
@pytest.mark.parametrize("controller", [pytest.param(c, marks=[pytest.mark.slow] if c in FMU_VARIANTS else [])
                                        for c in EXPORTABLE])
def test_fmu_validates_and_its_closed_loop_matches_python(preset, controller, tmp_path):
    p = load_preset(preset)  # the model's feed-forward (G(q_d), Pinocchio at run time) is not exported
    if "feedforward" in controller_parameters(controller):
        p = p.with_overrides({f"controllers.{controller}.feedforward": "none"})
    sim = p.simulation
    ctrl = p.build_controller(controller)
    path = write_fmu(export_c(ctrl, prefix="ctl", controller=controller, robot=preset), tmp_path / "ctl.fmu")
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    params = [v for v in md.modelVariables if v.causality == "parameter"]
    assert params and all(v.variability == "fixed" for v in params)
    runs = {}
    for kind in ("python", "fmu"):
        plant = p.build_plant()
        c = p.build_controller(controller, plant=plant)
        if kind == "fmu":
            c = FMUController(path, c.n_joints, c.dt, tmp_path / "unzipped")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            runs[kind] = simulate(plant, c, p.build_reference(), 1.0, control_dt=sim["control_dt"],
                                  substeps=sim["substeps"], integrator=sim["integrator"], q0=sim.get("q0"),
                                  v0=sim.get("v0"), progress=False)
    py, fmu = runs["python"], runs["fmu"]
    assert fmu.meta["status"] == "ok"
    for key in ("q", "v", "u"):
        a, b = getattr(py, key), getattr(fmu, key)
        np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-9 * np.max(np.abs(a)), err_msg=key)


def test_a_wrong_communication_step_is_refused(tmp_path):
    p = load_preset("xy_table")
    ctrl = p.build_controller("sliding_mode")
    path = write_fmu(export_c(ctrl, prefix="smc"), tmp_path / "smc.fmu")
    c = FMUController(path, 2, ctrl.dt, tmp_path / "u")
    c.fmu.setReal(c.inputs, [0.0] * 10)
    with pytest.raises(Exception, match="fmi2DoStep"):
        c.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=2 * ctrl.dt)
