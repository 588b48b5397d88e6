"""The Monte-Carlo draws and the tuner's batch carry the preset's drive and stops: never dropped.

A preset with an input delay, a current loop and a two-mass transmission (and one with hard stops) is
drawn; every drawn run's plant must hold the preset's drive exactly, and each row of the drawn batch
must equal the single Python-loop run of that row's own plant to 1e-12 of the signal's size.
"""
import warnings

import numpy as np
import pytest

from adaptive_rb.batch import simulate_batch
from adaptive_rb.montecarlo import draw_plants
from adaptive_rb.plant import stages
from adaptive_rb.presets import load_preset
from adaptive_rb.simulate import simulate

DURATION = 0.05

DRIVES = {
    "delay+current_loop": ["plant.delay.time=0.0015", "plant.current_loop.bandwidth=150.0"],
    "transmission": ["plant.transmission.stiffness=2000.0", "plant.transmission.damping=0.5",
                     "plant.transmission.backlash=1e-6", "simulation.substeps=4"],
}


def _preset(name, overrides):
    return load_preset(name).with_overrides(overrides)


@pytest.mark.parametrize("drive", sorted(DRIVES))
@pytest.mark.parametrize("name", ["xy_table", "two_link_arm"])
def test_drawn_batch_carries_the_drive(name, drive):
    preset = _preset(name, DRIVES[drive])
    nominal = preset.build_plant()
    assert nominal.unmodelled
    draws = draw_plants(preset, 3, 0.3, seed=4)
    bp = draws.batch_plant(preset)
    sim = preset.simulation
    substeps = sim["substeps"]
    for k in range(bp.batch):
        single = bp.plant(k)
        for stage in ("delay", "current_loop", "transmission"):
            want, got = getattr(nominal.drive, stage), getattr(single.drive, stage)
            assert (want is None) == (got is None), (stage, k)
            if want is not None:
                for field in ("time", "bandwidth", "stiffness", "damping", "backlash"):
                    if hasattr(want, field):
                        np.testing.assert_array_equal(getattr(got, field), getattr(want, field))
    ctrl = preset.build_controller("pd", plant=nominal)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = simulate_batch(bp, ctrl, preset.build_reference(), DURATION, substeps=substeps,
                             integrator=sim["integrator"], record=True)
        assert not res.diverged.any(), res.messages
        for k in range(bp.batch):
            plant = bp.plant(k)
            one = simulate(plant, preset.build_controller("pd", plant=nominal), preset.build_reference(), DURATION,
                           control_dt=sim["control_dt"], substeps=substeps, integrator=sim["integrator"],
                           progress=False, compiled=False)
            for signal in ("q", "u", "tau"):
                want = getattr(one, signal)
                scale = max(np.abs(want).max(), 1e-300)
                np.testing.assert_allclose(res.trace[signal][:, k], want, rtol=0, atol=1e-12 * scale,
                                           err_msg=f"{name} {drive} run {k} {signal}")


def test_drawn_batch_carries_the_stops():
    preset = _preset("two_link_arm", ["plant.friction.model=none", "plant.stops.restitution=0.3"])
    bp = draw_plants(preset, 2, 0.3, seed=1).batch_plant(preset)
    assert bp.stops.all()
    sim = preset.simulation
    lim = preset.build_robot().limits
    q0 = lim.upper - 1e-4 * (lim.upper - lim.lower)  # at the upper stops, moving outward: the stops act
    v0 = 0.5 * (lim.upper - lim.lower)
    nominal = preset.build_plant()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = simulate_batch(bp, preset.build_controller("pd", plant=nominal), preset.build_reference(), DURATION,
                             substeps=sim["substeps"], integrator=sim["integrator"], q0=q0, v0=v0, record=True)
        for k in range(bp.batch):
            plant = bp.plant(k)
            assert plant.joint_limits == "stop" and plant.restitution == 0.3
            one = simulate(plant, preset.build_controller("pd", plant=nominal), preset.build_reference(), DURATION,
                           control_dt=sim["control_dt"], substeps=sim["substeps"], integrator=sim["integrator"],
                           q0=q0, v0=v0, progress=False, compiled=False)
            assert np.all(one.q <= lim.upper + 1e-12)
            scale = np.abs(one.q).max()
            np.testing.assert_allclose(res.trace["q"][:, k], one.q, rtol=0, atol=1e-12 * scale)


def test_the_draws_run_their_allow_list_and_refuse_a_stage_they_do_not_list(monkeypatch):
    """The draws copy the nominal plant's stages into the batch: a stage not in stages.SUPPORTS["draws"] is
    refused by name (here the delay, taken off the list), never left out of the drawn runs."""
    preset = _preset("xy_table", DRIVES["delay+current_loop"])
    assert stages.SUPPORTS["draws"] <= stages.SUPPORTS["batch"]
    monkeypatch.setitem(stages.SUPPORTS, "draws", stages.SUPPORTS["draws"] - {"delay"})
    with pytest.raises(ValueError, match=r"xy_table.*the Monte-Carlo draws .*does not run Plant\.drive\.delay "
                                         r".*stage 'delay'"):
        draw_plants(preset, 2, 0.3, seed=0).batch_plant(preset)
