"""Every registered controller's shipped gains under 1.5 control periods of input delay.

Generated over the registry: each built-in controller, on both paper presets (their tables where they give one,
the model-scaled defaults where they do not) and on a generic arm (the default preset of the 3-joint RRR arm of
``test_scaling.rrr_urdf``, every gain model-scaled), runs 4 s without and with an input delay of 1.5 T
(``plant.delay.time``; one period of computation and half a period of PWM and current sampling). With the delay
the run must finish, stay inside its funnel, not sit at the saturation limit on more than 1 % of the steps
(``metrics.degradations``) and keep every joint's RMS error within DELAY_FACTOR of its own run without the delay.

DELAY_FACTOR = 8 is set between the two groups measured (4 s runs): the loops that hold the delay end between
0.9x and 5.9x (model_based on xy_table 5.9x, sliding_mode 5.4x, the others ≤ 4.8x), those that lose it saturate
and end 60x to 210x (robust_adaptive 64x, adaptive_gain_matched 207x on xy_table; DOB at its old ω_Q = 0.2/T 99x
on two_link_arm). The preset tables listed in KNOWN_FAILURES do not meet it (strict xfail: the test fails when
one is fixed, so the list stays true).
"""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from adaptive_rb import metrics
from adaptive_rb.controllers.registry import CONTROLLER_NAMES
from adaptive_rb.defaults import preset_for_robot
from adaptive_rb.presets import load_preset
from adaptive_rb.simulate import SimulationDiverged

from test_scaling import rrr_urdf

DELAY_PERIODS = 1.5
DELAY_FACTOR = 8.0
DURATION = 4.0
PLANTS = ("xy_table", "two_link_arm", "rrr")

#: (plant, controller) -> why the shipped table fails (measured with this test's run, 4 s).
KNOWN_FAILURES = {
    ("xy_table", "robust_adaptive"): "the preset's funnel centre gain ρ̂(0)/ε_∞ = 1.5 M/T (the paper's Remark 4 "
                                     "trade-off): 64x, Y saturated",
    ("xy_table", "adaptive_gain_matched"): "the same centre gain mapped into Γ: 207x, Y saturated",
    ("two_link_arm", "robust_adaptive"): "the preset's SI table with an unbounded K̂ (bound.limit inf): 63x, "
                                         "90 % saturated, outside the funnel",
    ("two_link_arm", "adaptive_gain_matched"): "the robust_adaptive table mapped: 65x, saturated",
    ("two_link_arm", "sliding_mode"): "the preset's exact-sign switching gain saturates the shoulder on 20 % of "
                                      "the steps even without delay",
}


@pytest.fixture(scope="module")
def presets(tmp_path_factory):
    path = tmp_path_factory.mktemp("rrr") / "rrr.urdf"
    path.write_text(rrr_urdf())
    return {"xy_table": load_preset("xy_table"), "two_link_arm": load_preset("two_link_arm"),
            "rrr": preset_for_robot(str(path))}


def _run(preset, controller: str, delay_periods: float):
    n, T = preset.n_joints, preset.simulation["control_dt"]
    p = preset.with_overrides([f"plant.delay.time={[delay_periods * T] * n}"]) if delay_periods else preset
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        try:
            res = p.simulate(controller, duration=DURATION, progress=False)
        except SimulationDiverged as exc:
            res = exc.result
    transient = min(preset.simulation["transient"], DURATION / 2)
    plant = p.build_plant()
    limit = None if plant.saturation is None else plant.saturation.limit
    reasons = metrics.degradations(res, transient, saturation=limit) if res.status == "ok" else [res.status]
    rms = metrics.rms_error(res, transient) if res.status == "ok" else np.full(n, np.inf)
    return rms, reasons


def _cases():
    for plant in PLANTS:
        for name in CONTROLLER_NAMES:
            why = KNOWN_FAILURES.get((plant, name))
            marks = [pytest.mark.xfail(strict=True, reason=why)] if why else []
            yield pytest.param(plant, name, marks=marks, id=f"{plant}-{name}")


@pytest.mark.slow
@pytest.mark.parametrize("plant, controller", list(_cases()))
def test_shipped_gains_tolerate_one_and_a_half_periods_of_input_delay(presets, plant, controller):
    preset = presets[plant]
    base, base_reasons = _run(preset, controller, 0.0)
    assert not base_reasons, f"{plant}/{controller} without delay: {base_reasons}"
    late, reasons = _run(preset, controller, DELAY_PERIODS)
    assert not reasons, f"{plant}/{controller} at {DELAY_PERIODS} T: {reasons}"
    ratio = late / base
    assert np.all(ratio <= DELAY_FACTOR), f"{plant}/{controller}: RMS with/without delay {ratio}"


def test_every_registered_controller_is_in_the_delay_study():
    """The study is generated from the registry: a new built-in name is probed without editing this file, and
    every known failure names a controller and a plant that exist."""
    ids = {(p.values[0], p.values[1]) for p in _cases()}
    assert ids == {(plant, name) for plant in PLANTS for name in CONTROLLER_NAMES}
    assert set(KNOWN_FAILURES) <= ids
