"""The plant's stages are declared once (adaptive_rb.plant.stages): every path runs a stage or refuses it by name.

The Python loop is the reference. For a plant with each optional stage (and one with every stage
that can be combined), the compiled loop and the batch must either reproduce the Python loop's log
or refuse, naming the first stage they do not list in ``stages.SUPPORTS``; a stage added to the
declaration (or to a plant without one) and run by one path only is refused by the others.
"""
import dataclasses
import warnings
from dataclasses import dataclass

import numpy as np
import pytest

import adaptive_rb as ar
from adaptive_rb.plant import stages
from adaptive_rb.batch import BatchPlant, simulate_batch
from adaptive_rb.controllers import make_controller
from adaptive_rb.plant.nonlinearities import Deadzone, Disturbance, LuGreFriction, Saturation, Sensor, TustinFriction
from adaptive_rb.reference import Sinusoid
from adaptive_rb.simulate import compiled_loop_applies, simulate
from adaptive_rb.plant.transmission import CurrentLoop, InputDelay, Transmission

DT, SUBSTEPS, DURATION = 1e-3, 4, 0.12


def _ramp(t):
    return np.array([0.5 * t, -0.25 * t])


def _full(n):
    """Every optional stage that can share a plant: Plant keyword -> value."""
    return {
        "saturation": Saturation([60.0, 40.0], n),
        "deadzone": Deadzone([2.0, 1.0], [-1.5, -0.5], n, slope_right=1.1, slope_left=0.9),
        "delay": InputDelay(1.5e-3, DT, n),
        "current_loop": CurrentLoop([300.0, 200.0], n),
        "friction": TustinFriction([4.0, 2.0], [6.0, 3.0], [20.0, 10.0], 1e-3, n),
        "disturbance": Disturbance(n, constant=[0.5, -0.2], amplitude=[1.0, 0.5], frequency=[6.0, 9.0],
                                   function=_ramp),
        "transmission": Transmission([2e6, 1e6], [200.0, 100.0], n, motor_inertia=[2.0, 1.0]),
        "sensor": Sensor(n, resolution=1e-6, position_noise=2e-7, velocity_noise=1e-4, velocity="difference",
                         velocity_cutoff=800.0, seed=5),
    }


#: Stages that exclude others on one plant (LuGre instead of Tustin; stops need friction=None, no drive).
def _alternatives(n):
    return {"lugre": {"friction": LuGreFriction([4.0, 2.0], [6.0, 3.0], 1e-3, 1e5, 300.0, [20.0, 10.0], n)},
            "stops": {"joint_limits": "stop", "restitution": 0.5}}


def _cases(n):
    """(name, Plant keywords): each optional attribute alone, each alternative, and all at once."""
    full = _full(n)
    yield from ((key, {key: value}) for key, value in full.items())
    yield from _alternatives(n).items()
    yield "every stage", full


def test_the_cases_cover_every_declared_stage(xy_table):
    seen = set()
    for _, kw in _cases(xy_table.nv):
        seen |= {s.name for s in stages.active_stages(ar.Plant(xy_table, **kw))}
    assert seen == {s.name for s in stages.STAGES}
    assert set(stages.SUPPORTS["python"]) == seen  # the reference path runs every stage


def test_every_field_of_every_declared_type_is_read_by_a_stage():
    read: dict[type, set] = {}
    for s in stages.STAGES:
        read.setdefault(s.kind, set()).update(s.parameters)
    for kind, names in read.items():
        if dataclasses.is_dataclass(kind):
            assert {f.name for f in dataclasses.fields(kind)} - {"n_joints"} == names, kind.__name__


def _controller(n):
    return make_controller("pd", n, DT, kp=[4000.0, 2000.0], kd=[150.0, 80.0])


def _reference():
    return Sinusoid([0.004, 0.003], [9.0, 12.0])


def _run(path, kw, robot):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        if path == "batch":
            bp = BatchPlant.from_plants([ar.Plant(robot, **kw)], stick_solver="exact")
            res = simulate_batch(bp, _controller(robot.nv), _reference(), DURATION, control_dt=DT, substeps=SUBSTEPS,
                                 record=True)
            return {k: res.trace[k][:, 0] for k in ("q", "q_meas", "v_meas", "u", "tau")}
        res = simulate(ar.Plant(robot, **kw), _controller(robot.nv), _reference(), DURATION, control_dt=DT,
                       substeps=SUBSTEPS, compiled=path == "compiled", progress=False)
        return {k: getattr(res, k) for k in ("q", "q_meas", "v_meas", "u", "tau")}


@pytest.mark.parametrize("case", [name for name, _ in _cases(2)])
def test_every_path_runs_the_reference_step_or_refuses_the_stage_by_name(xy_table, case):
    kw = dict(_cases(xy_table.nv))[case]
    used = stages.active_stages(ar.Plant(xy_table, **kw))
    reference = _run("python", kw, xy_table)
    assert np.all(np.isfinite(reference["q"]))
    for path in ("compiled", "batch"):
        missing = [s for s in used if s.name not in stages.SUPPORTS[path]]
        if missing:
            with pytest.raises(ValueError, match=rf"{stages.PATHS[path].split(' (')[0]} .*does not run "
                                                 rf"Plant\.{missing[0].attribute} .*stage '{missing[0].name}'"):
                _run(path, kw, robot=xy_table)
            continue
        got = _run(path, kw, xy_table)
        # the compiled loop is the Python loop bit for bit; the batch with Plant's stick solver is too on the
        # prismatic XY table (tests/test_batch.py); 1e-12 of each signal's size leaves room for libm's last bit
        for name, value in reference.items():
            scale = max(np.abs(value).max(), 1e-300)
            np.testing.assert_allclose(got[name], value, rtol=0, atol=1e-12 * scale, err_msg=f"{path} {name}")


@dataclass(frozen=True)
class Cogging:
    """A test effect: f = amplitude · sin(2π q / 1 mm)."""

    amplitude: float
    n_joints: int


def _cogged(robot):
    plant = ar.Plant(robot)
    plant.cogging = Cogging(30.0, robot.nv)
    return plant


def _refusals(plant, robot):
    """{path: the message it refuses ``plant`` with, or None}."""
    out = {}
    ctrl, ref = _controller(robot.nv), _reference()
    for path in ("python", "compiled"):
        try:
            simulate(plant, ctrl, ref, 0.002, compiled=path == "compiled", progress=False)
            out[path] = None
        except ValueError as exc:
            out[path] = str(exc)
    try:
        BatchPlant.from_plants([plant])
        out["batch"] = None
    except ValueError as exc:
        out["batch"] = str(exc)
    return out


def test_an_undeclared_plant_effect_is_refused_by_every_path(xy_table):
    out = _refusals(_cogged(xy_table), xy_table)
    for path, message in out.items():
        assert message is not None and "does not run Plant.cogging (Cogging): it is not a declared stage" in message, \
            (path, message)
    assert not compiled_loop_applies(_cogged(xy_table))


@pytest.mark.parametrize("runner", ["python", "compiled", "batch"])
def test_a_declared_stage_run_by_one_path_is_refused_by_the_others(xy_table, monkeypatch, runner):
    stage = stages.Stage("cogging", "forces", "cogging", Cogging, ("amplitude",))
    monkeypatch.setattr(stages, "STAGES", stages.STAGES + (stage,))
    monkeypatch.setitem(stages.SUPPORTS, runner, stages.SUPPORTS[runner] | {"cogging"})
    out = _refusals(_cogged(xy_table), xy_table)
    assert out[runner] is None
    for path, message in out.items():
        if path != runner:
            assert message is not None, path
            assert f"{stages.PATHS[path]} does not run Plant.cogging (Cogging, stage 'cogging'); " \
                   f"{stages.PATHS[runner]} runs it" in message, (path, message)
    assert compiled_loop_applies(_cogged(xy_table)) == (runner == "compiled")


def test_a_field_no_stage_reads_and_a_subclass_are_refused(xy_table, monkeypatch):
    """An allow-list of fields and types: a Tustin field dropped from the declaration, or a friction
    subclass whose overrides only one path would call, is refused rather than ignored."""
    tustin = next(s for s in stages.STAGES if s.name == "tustin")
    thin = dataclasses.replace(tustin, parameters=("coulomb", "static", "stribeck_velocity"))
    friction = _full(2)["friction"]
    with monkeypatch.context() as m:
        m.setattr(stages, "STAGES", tuple(thin if s is tustin else s for s in stages.STAGES))
        for path in ("python", "compiled", "batch"):
            message = stages.refusal(ar.Plant(xy_table, friction=friction), path)
            assert "does not run TustinFriction.viscous (Plant.friction): no stage" in message, path

    class StickyFriction(TustinFriction):
        pass

    sticky = StickyFriction([4.0, 2.0], [6.0, 3.0], [20.0, 10.0], 1e-3, 2)
    with pytest.raises(ValueError, match=r"the compiled loop .* does not run Plant\.friction of type StickyFriction: "
                                         r"the declared stages run TustinFriction, LuGreFriction"):
        simulate(ar.Plant(xy_table, friction=sticky), _controller(2), _reference(), 0.002, compiled=True)
    with pytest.raises(ValueError, match=r"plant 0: the batch .* StickyFriction"):
        BatchPlant.from_plants([ar.Plant(xy_table, friction=sticky)])
    with pytest.raises(ValueError, match=r"stages.refusal path must be one of \['batch', 'compiled', 'draws', 'python'\]; "
                                         r"got 'gpu'"):
        stages.refusal(ar.Plant(xy_table), "gpu")
