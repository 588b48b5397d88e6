"""Registry entries of the servo baselines ``dob``, ``adrc``, ``adaptive_gain_matched`` and ``eso_compensated``.

:func:`adaptive_rb.controllers.make_controller` hands ``dob``, ``adrc`` and ``eso_compensated`` to :func:`build_baseline`
(and maps ``adaptive_gain_matched``'s resolved gains onto the adaptive law itself).
The model-scaled default of the observers' nominal inertia is J_n,i = M̄_i = max M_ii(q)
(:func:`adaptive_rb.scaling.model_scale`, over the reference's postures when one is given);
their bandwidths default to fractions of 1/T (:mod:`.dob`, :mod:`.adrc`). ``eso_compensated`` (ADRC with the
paper's friction and deadzone terms, :mod:`.eso_compensated`) takes ADRC's and scales its terms'
gains in :func:`~.eso_compensated.eso_compensated_gains`.
"""
from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from ..scaling import knob_keys
from .adrc import ADRCController
from ._gains import _in_use, _truth
from .dob import DisturbanceObserverController
from .eso_compensated import (ESO_COMPENSATED_DEFAULTS, ESO_COMPENSATED_INFO, ESOCompensatedController,
                              eso_compensated_gains)

__all__ = ["BASELINE_NAMES", "BASELINE_DEFAULTS", "BASELINE_INFO", "baseline_knob_keys", "build_baseline"]

BASELINE_NAMES = ("dob", "adrc", "adaptive_gain_matched", "eso_compensated")

# key -> fixed default (no model). None bandwidths: from T (0.05/T; ω_Q = 0.1/T, ω_o = 0.25/T).
BASELINE_DEFAULTS: dict[str, dict[str, Any]] = {
    "dob": {"nominal_inertia": 1.0, "control_bandwidth": None, "observer_bandwidth": None, "damping": 1.0},
    "adrc": {"nominal_inertia": 1.0, "control_bandwidth": None, "observer_bandwidth": None},
    "eso_compensated": ESO_COMPENSATED_DEFAULTS,
}

BASELINE_INFO: dict[str, tuple[str, str]] = {
    "nominal_inertia": ("kg or kg·m²", "J_n of the nominal model J_n q̈ = u − d (model: M̄ = max M_ii(q)); b_0 = 1/J_n "
                                       "(the Slotine–Li laws: the observer's, None: M̄)"),
    "control_bandwidth": ("rad/s", "ω_c of the outer loop: K_p = J_n ω_c², K_d = 2ζ J_n ω_c (None: 0.05/T)"),
    "observer_bandwidth": ("rad/s", "ω_Q of the Q-filter (dob, None: 0.1/T, 0: off) or ω_o of the ESO (adrc, "
                                    "None: 0.25/T; the Slotine–Li laws: the ESO of the model's residual, 0: off)"),
    "damping": ("1", "ζ of the outer loop"),
    **ESO_COMPENSATED_INFO,
}

_SCALING_CHOICES = ("auto", "model", "none")
_ROBOT_ATTRS = ("nv", "mass_matrix", "limits", "random_state", "neutral")


def baseline_knob_keys(name: str) -> tuple[str, ...]:
    """The dimensionless keys of controller ``name`` (none for dob and adrc; robust_adaptive's for the matched law)."""
    if name in ("dob", "adrc", "eso_compensated"):
        return ()
    return knob_keys("robust_adaptive" if name == "adaptive_gain_matched" else name)


def _model(robot, plant_truth):
    if robot is not None:
        return robot
    if isinstance(plant_truth, dict):
        return plant_truth.get("robot")
    return getattr(plant_truth, "robot", None)


#: Largest J_n/J at which the sampled loops were checked stable for every bandwidth they accept
#: (ω_c T = 0.05; DOB ω_Q T ≤ 1: 2.86, ADRC ω_o T in [0.1, 1]: 3).
SAFE_INERTIA_RATIO = 2.8


def _max_inertia(name: str, model, dt: float, reference) -> np.ndarray:
    """M̄_i = max M_ii(q) over model_scale's postures; warns when M_ii(q) varies past the checked J_n/J."""
    from ..scaling import model_scale

    scale = model_scale(model, dt, reference=reference)
    if reference is not None:  # model_scale's postures: the reference over its first 20 s, 400 points
        postures = list(reference.sample(np.linspace(0.0, 20.0, 400)).q)
    else:  # or 64 seeded random postures plus neutral
        rng = np.random.default_rng(0)
        postures = [model.random_state(rng)[0] for _ in range(64)] + [model.neutral()]
    low = np.min([np.diag(model.mass_matrix(q)) for q in postures], axis=0)
    ratio = scale.max_inertia / low
    if np.any(ratio > SAFE_INERTIA_RATIO):
        i = int(np.argmax(ratio))
        warnings.warn(f"{name}: M_ii(q) of joint {i} ({model.joint_names[i]!r}) varies by {ratio[i]:.3g}x over the "
                      f"{'reference' if reference is not None else 'sampled postures'}, so J_n = max M_ii = "
                      f"{scale.max_inertia[i]:.4g} is {ratio[i]:.3g}x the inertia at some posture; the sampled loop "
                      f"was checked stable only to J_n/J = {SAFE_INERTIA_RATIO}: give nominal_inertia (a smaller "
                      f"J_n is the safe side)", RuntimeWarning, stacklevel=4)
    return scale.max_inertia


def build_baseline(name: str, n: int, dt: float, robot, plant_truth, reference, sensor, gains: dict[str, Any]):
    """Build ``dob``, ``adrc`` or ``eso_compensated`` from validated gain keys (see ``make_controller``, which maps
    ``adaptive_gain_matched`` onto the adaptive law itself)."""
    model = _model(robot, plant_truth)
    scaling = requested = gains.pop("scaling", "auto")
    if scaling not in _SCALING_CHOICES:
        raise ValueError(f"{name}.scaling must be one of {_SCALING_CHOICES}; got {scaling!r}")
    if model is not None and not all(hasattr(model, a) for a in _ROBOT_ATTRS):
        if scaling == "model":
            raise ValueError(f"{name}: the model-scaled nominal inertia needs an adaptive_rb Robot (mass_matrix, "
                             f"limits, random_state, neutral); got {model!r}")
        model = None
    if scaling == "auto":
        scaling = "model" if model is not None and "nominal_inertia" not in gains else "none"
    g = {**BASELINE_DEFAULTS[name], **gains}
    if scaling == "model":
        if model is None:
            raise ValueError(f"{name}.scaling='model' needs robot= (J_n = max M_ii(q) from its inertia); got None")
        if getattr(model, "nv", None) != n:
            raise ValueError(f"{name}: robot {getattr(model, 'name', model)!r} has nv = {getattr(model, 'nv', None)}, "
                             f"but n_joints = {n}")
        if "nominal_inertia" not in gains:
            g["nominal_inertia"] = _max_inertia(name, model, dt, reference)
    elif model is not None and "nominal_inertia" not in gains:
        warnings.warn(f"{name}: robot= is given with scaling='none', so nominal_inertia takes the fixed default "
                      f"{BASELINE_DEFAULTS[name]['nominal_inertia']}, not the model's M̄; pass scaling='model' to "
                      f"scale it", RuntimeWarning, stacklevel=3)
    if name == "eso_compensated":
        from ..scaling import model_scale

        from ._eso_funnel import eso_scale_sensor

        if sensor is None:
            sensor = _truth(plant_truth, "sensor")
        # the terms' rates and bounds need v̄ and τ_max (and the funnel term the noise floor of s, from the sensor
        # as the observer sees it): from the model whenever there is one, unless 'none'
        scale = (model_scale(model, dt, reference=reference, sensor=eso_scale_sensor(sensor))
                 if model is not None and requested != "none" else None)
        if scale is not None and scale.n_joints != n:
            raise ValueError(f"{name}: robot {getattr(model, 'name', model)!r} has nv = {scale.n_joints}, "
                             f"but n_joints = {n}")
        g = eso_compensated_gains(g, n, dt, scale)
        return _in_use(ESOCompensatedController(n, dt, **g), g)
    cls = DisturbanceObserverController if name == "dob" else ADRCController
    return _in_use(cls(n, dt, **g), g)
