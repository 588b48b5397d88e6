"""The batch carries the drive effects and the stops: run k of a batch is the single run of its plant.

Generated from the preset list: on every preset, the preset's own plant, and that plant with each drive
stage added (input delay, current loop, two-mass transmission with backlash and a load-side encoder,
a disturbance function) and, with the friction removed, with hard stops. Each runs as a batch of one and
as a single Python-loop run; every logged signal must agree to 1e-12 of its size. Then one batch of
runs with different drive parameters: each row must match its own single run.
"""
import warnings

import numpy as np
import pytest

import adaptive_rb as ar
from adaptive_rb.plant import stages
from adaptive_rb.batch import BatchPlant, simulate_batch
from adaptive_rb.margins import _transmission_for
from adaptive_rb.presets import load_preset, preset_names
from adaptive_rb.reference import Sinusoid
from adaptive_rb.simulate import simulate
from adaptive_rb.plant.transmission import CurrentLoop, InputDelay, Transmission

DURATION = 0.06
SIGNALS = ("q", "q_meas", "v_meas", "u", "tau")


def _plant_keywords(plant):
    return dict(friction=plant.friction, deadzone=plant.deadzone, saturation=plant.saturation, sensor=plant.sensor,
                disturbance=plant.disturbance)


def _variants(preset):
    """(name, Plant) on the preset's robot: its own plant and each drive stage (and the stops) added."""
    base = preset.build_plant()
    robot, n = base.robot, base.n_joints
    T = preset.simulation["control_dt"]
    kw = _plant_keywords(base)
    # every joint's two-mass resonance at 60 Hz (at most 20 f_r h <= 1.2: two substeps at 1 ms)
    tr = _transmission_for(preset, 60.0, 0.1, "motor")
    scale = np.abs(robot.limits.upper - robot.limits.lower)
    scale = np.where(np.isfinite(scale), scale, 1.0)
    yield "preset", base
    yield "delay", ar.Plant(robot, **kw, delay=InputDelay(np.linspace(0.4, 2.7, n) * T, T, n))
    yield "current_loop", ar.Plant(robot, **kw, current_loop=CurrentLoop(np.linspace(80.0, 300.0, n), n))
    yield "transmission", ar.Plant(robot, **kw, transmission=Transmission(
        tr.stiffness, tr.damping, n, backlash=1e-5 * scale))
    yield "drive", ar.Plant(robot, **kw, delay=InputDelay(1.5 * T, T, n), current_loop=CurrentLoop(150.0, n),
                            transmission=Transmission(tr.stiffness, tr.damping, n, backlash=2e-6 * scale,
                                                      encoder="load"))
    yield "disturbance_fn", ar.Plant(robot, **{**kw, "disturbance": ar.Disturbance(
        n, constant=base.disturbance.constant, amplitude=base.disturbance.amplitude,
        frequency=base.disturbance.frequency, function=lambda t: np.full(n, 0.3 * np.sin(40.0 * t)))})
    yield "stops", ar.Plant(robot, **{**kw, "friction": None}, joint_limits="stop", restitution=0.5)


#: The paper's two plants run in the default tier; the arms with 6-7 joints (about 10 CPU-s a case) are slow.
PAPER = ("xy_table", "two_link_arm")


def _cases():
    for name in preset_names():
        for variant in ("preset", "delay", "current_loop", "transmission", "drive", "disturbance_fn", "stops"):
            yield pytest.param(name, variant, id=f"{name}-{variant}",
                               marks=() if name in PAPER else pytest.mark.slow)


def _single(preset, plant, q0, substeps, v0=None, reference=None):
    sim = preset.simulation
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = simulate(plant, preset.build_controller("pd", plant=plant), reference or preset.build_reference(), DURATION,
                       control_dt=sim["control_dt"], substeps=substeps, integrator=sim["integrator"], q0=q0,
                       v0=v0, progress=False, compiled=False)
    return {k: getattr(res, k) for k in SIGNALS}


def _batch(preset, plants, q0, substeps, stick_solver="batched", v0=None, reference=None):
    sim = preset.simulation
    bp = BatchPlant.from_plants(plants, stick_solver=stick_solver)
    ctrl = preset.build_controller("pd", plant=plants[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = simulate_batch(bp, ctrl, reference or preset.build_reference(), DURATION, control_dt=sim["control_dt"],
                             substeps=substeps, integrator=sim["integrator"], q0=q0, v0=v0, record=True)
    assert not res.diverged.any(), res.messages
    return res


def _start(preset, variant):
    """(q0, v0): the reference's start at rest, or for the stops every bounded joint 1e-4 of its span inside
    its upper limit, moving outward at 0.5 spans/s (it reaches the stop within the run)."""
    ref0 = preset.build_reference()(0.0).q
    if variant != "stops":
        return ref0, None
    lim = preset.build_robot().limits
    span = lim.upper - lim.lower
    bounded = np.isfinite(span)
    span = np.where(bounded, span, 0.0)
    return np.where(bounded, lim.upper - 1e-4 * span, ref0), 0.5 * span


def _assert_matches(got, want, label):
    # 1e-12 of each signal's size: abaInParallel (WORLD) and pin.aba (LOCAL) differ by round-off only
    for name, value in want.items():
        scale = max(np.abs(value).max(), 1e-300)
        np.testing.assert_allclose(got[name], value, rtol=0, atol=1e-12 * scale, err_msg=f"{label} {name}")


@pytest.mark.parametrize("name, variant", list(_cases()))
def test_a_batch_of_one_is_the_single_run_on_every_preset_and_stage(name, variant):
    preset = load_preset(name)
    plant = dict(_variants(preset))[variant]
    used = {s.name for s in stages.active_stages(plant)}
    if variant not in ("preset", "drive"):
        assert variant in used, used  # the variant uses the stage it is named after
    assert used <= stages.SUPPORTS["batch"]
    substeps = preset.simulation["substeps"] * (2 if plant.drive is not None and plant.drive.transmission else 1)
    q0, v0 = _start(preset, variant)
    want = _single(preset, plant, q0, substeps, v0)
    res = _batch(preset, [plant], q0, substeps, v0=v0)
    _assert_matches({k: res.trace[k][:, 0] for k in SIGNALS}, want, f"{name} {variant}")
    if variant == "stops":  # the stops acted: the same start without them passes an upper limit, with them none
        upper = preset.build_robot().limits.upper
        free = ar.Plant(plant.robot, **{**_plant_keywords(plant), "friction": None})
        assert np.any(_single(preset, free, q0, substeps, v0)["q"] > upper + 1e-9), name
        assert np.all(want["q"] <= upper + 1e-12), name


def test_rows_with_different_drive_parameters_each_match_their_single_run():
    preset = load_preset("xy_table")
    base = preset.build_plant()
    robot, n = base.robot, base.n_joints
    T = preset.simulation["control_dt"]
    kw = _plant_keywords(base)
    tr = [_transmission_for(preset, f, z, "motor") for f, z in ((40.0, 0.05), (90.0, 0.2))]
    plants = [
        base,
        ar.Plant(robot, **kw, delay=InputDelay([0.3 * T, 2.6 * T], T, n)),
        ar.Plant(robot, **kw, delay=InputDelay(1.7 * T, T, n), current_loop=CurrentLoop([60.0, 400.0], n)),
        ar.Plant(robot, **kw, current_loop=CurrentLoop([200.0, np.inf], n)),
        ar.Plant(robot, **kw, transmission=Transmission(tr[0].stiffness, tr[0].damping, n, backlash=[2e-6, 0.0])),
        ar.Plant(robot, **kw, delay=InputDelay(0.8 * T, T, n),
                 transmission=Transmission(tr[1].stiffness, tr[1].damping, n, backlash=[0.0, 5e-6], encoder="load",
                                           motor_inertia=[12.0, 6.0])),
    ]
    substeps = 2
    ref = Sinusoid([4e-3, 3e-3], [9.0, 12.0])  # fast enough to move through the stiction within the run
    q0 = ref(0.0).q
    res = _batch(preset, plants, q0, substeps, reference=ref)
    runs = []
    for k, plant in enumerate(plants):
        want = _single(preset, plant, q0, substeps, reference=ref)
        _assert_matches({s: res.trace[s][:, k] for s in SIGNALS}, want, f"row {k}")
        runs.append(want["q"])
    # the rows differ: each drive changed its run by far more than the tolerance (1e-12 of ~4 mm)
    assert np.ptp(runs[0]) > 1e-3
    assert min(np.abs(runs[i] - runs[j]).max() for i in range(6) for j in range(i)) > 1e-8


def test_the_batch_refuses_a_delay_built_for_another_control_period():
    preset = load_preset("xy_table")
    base = preset.build_plant()
    plant = ar.Plant(base.robot, **_plant_keywords(base), delay=InputDelay(3e-3, 2e-3, base.n_joints))
    with pytest.raises(ValueError, match=r"run 0: InputDelay.control_period = 0.002 s, but the loop's control "
                                         r"period is 0.001 s"):
        _batch(preset, [plant], None, 1)


def test_a_batch_of_transmissions_only_matches_each_rows_single_run():
    # every row has a transmission and none a delay (the margins' resonance batch): the one-call path
    preset = load_preset("two_link_arm")
    base = preset.build_plant()
    robot, n = base.robot, base.n_joints
    kw = _plant_keywords(base)
    tr = [_transmission_for(preset, f, z, "motor") for f, z in ((30.0, 0.05), (60.0, 0.2), (45.0, 0.0))]
    plants = [ar.Plant(robot, **kw, transmission=tr[0]),
              ar.Plant(robot, **kw, transmission=Transmission(tr[1].stiffness, tr[1].damping, n,
                                                              backlash=[1e-4, 0.0], encoder="load")),
              ar.Plant(robot, **kw, current_loop=CurrentLoop([150.0, np.inf], n), transmission=tr[2])]
    substeps = 3  # 20 f_r h <= 1.2 at 60 Hz needs 2; 3 splits each period into pieces of (t0 + h) - t0
    q0 = preset.build_reference()(0.0).q
    res = _batch(preset, plants, q0, substeps)
    runs = []
    for k, plant in enumerate(plants):
        want = _single(preset, plant, q0, substeps)
        _assert_matches({s: res.trace[s][:, k] for s in SIGNALS}, want, f"row {k}")
        runs.append(want["q"])
    assert min(np.abs(runs[i] - runs[j]).max() for i in range(3) for j in range(i)) > 1e-8


def test_a_two_mass_row_that_does_not_step_keeps_its_state_and_the_others_are_unchanged():
    from adaptive_rb.plant import transmission as tm

    rng = np.random.default_rng(3)
    R, n = 3, 2
    x = {k: np.ascontiguousarray(rng.normal(size=(R, n))) for k in ("ql", "vl", "qm", "vm", "dir", "tq", "cmd", "d")}
    stuck = np.array([[True, False], [False, True], [False, False]])
    P = tm.two_mass_parameters(np.full((R, n), 4e3), np.full((R, n), 2.0), np.full((R, n), 1e-3),
                               np.full((R, n), 0.05), np.full((R, n), 300.0),
                               tuple(np.full((R, n), v) for v in (0.4, 0.6, 0.2, 0.1, 0.01)))
    s = np.full(R, 1e-4)

    def aba(q, v, tau):  # a stand-in load: q̈ = τ − q − v, row by row
        return tau - q - v

    def run(on):
        return tm.two_mass_rows(on, x["ql"], x["vl"], x["qm"], x["vm"], stuck, np.sign(x["dir"]), x["tq"], x["cmd"],
                                x["d"], s, aba, *P, 4, np.empty((tm.N_TM_WORK, R, n)))
    every, some = run(np.ones(R, bool)), run(np.array([True, False, True]))
    np.testing.assert_array_equal(some[:, [0, 2]], every[:, [0, 2]])  # the rows are independent: bit for bit
    kept = np.stack([x["ql"][1], x["vl"][1], x["qm"][1], x["vm"][1], stuck[1], np.sign(x["dir"][1]), np.zeros(n)])
    np.testing.assert_array_equal(some[:, 1], kept)
    assert np.abs(every[:, 1] - kept)[:4].max() > 1e-9  # stepping row 1 would have moved it
