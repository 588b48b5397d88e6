"""Controllers: baselines and the adaptive laws of the paper, and a registry by name.

>>> ctrl = make_controller("robust_adaptive", n_joints=2, dt=1e-3, slope=10.0, funnel_final=0.01)
"""
from __future__ import annotations

import difflib
from typing import Any, Callable

import numpy as np

from .._validate import unknown_name
from ..terms import (BoundAdaptation, DeadzoneInverse, FiniteTimeTerm, FrictionCompensator, FunnelBoundary,
                     FunnelCompensator)
from .adaptive import (AdaptiveController, AdaptiveState, RobustAdaptiveController, SlidingLawController,
                       SlidingModeController)
from .base import Controller, check_controller
from .model_based import ModelBasedController
from .pd import PDController, PIDController

__all__ = ["Controller", "check_controller", "PDController", "PIDController", "ModelBasedController",
           "SlidingModeController", "SlidingLawController", "AdaptiveController", "RobustAdaptiveController",
           "AdaptiveState", "CONTROLLER_NAMES", "make_controller", "controller_parameters"]

CONTROLLER_NAMES = ("pd", "pid", "model_based", "sliding_mode", "adaptive_no_comp", "adaptive", "robust_adaptive")

COMPENSATIONS = ("friction", "deadzone")

# gain key -> default, per family (flat names for TOML [controllers.NAME] sections)
_PD = {"kp": 100.0, "kd": 20.0, "gravity_compensation": False}
_PID = {**_PD, "ki": 0.0, "integral_limit": float("inf")}
_SURFACE = {"slope": 10.0, "feedback_gain": 10.0}
_MODEL_BASED = {**_SURFACE, "switching_gain": 0.0, "sign": "tanh", "boundary_layer": 0.01,
                "friction_velocity": "measured"}
_SLIDING_MODE = {**_SURFACE, "switching_gain": 1.0, "sign": "exact", "boundary_layer": 0.01,
                 "deadzone_right": 0.0, "deadzone_left": 0.0}
_ADAPTIVE_CORE = {**_SURFACE, "sign": "tanh", "boundary_layer": 0.01, "regressor": "global",
                  "bound_adaptation_rate": 1.0, "bound_leakage": 0.01, "bound_initial": 0.0,
                  "finite_time_gain": 0.5, "finite_time_exponent": 0.5}
_COMP = {"compensation": COMPENSATIONS,
         "friction_adaptation_rate": 1.0, "friction_leakage": 0.01, "friction_initial": 0.0,
         "stribeck_velocity": 0.01, "friction_velocity": "measured",
         "deadzone_adaptation_rate": 1.0, "deadzone_leakage": 0.01,
         "deadzone_initial_right": 0.0, "deadzone_initial_left": 0.0}
_FUNNEL = {"funnel_initial": None, "funnel_final": 0.01, "funnel_decay_rate": 1.0,
           "funnel_adaptation_rate": 1.0, "funnel_leakage": 0.01, "funnel_initial_gain": 0.0,
           "funnel_gap_floor": None}

_DEFAULTS: dict[str, dict[str, Any]] = {
    "pd": _PD,
    "pid": _PID,
    "model_based": _MODEL_BASED,
    "sliding_mode": _SLIDING_MODE,
    "adaptive_no_comp": _ADAPTIVE_CORE,
    "adaptive": {**_ADAPTIVE_CORE, **_COMP},
    "robust_adaptive": {**_ADAPTIVE_CORE, **_COMP, **_FUNNEL},
}


def controller_parameters(name: str) -> set[str]:
    """The valid gain keys of controller ``name`` (what ``make_controller`` accepts as ``**gains``)."""
    if name not in _DEFAULTS:
        raise unknown_name("controller", name, CONTROLLER_NAMES)
    return set(_DEFAULTS[name])


def controller_defaults(name: str) -> dict[str, Any]:
    """Default value of every gain key of controller ``name``."""
    if name not in _DEFAULTS:
        raise unknown_name("controller", name, CONTROLLER_NAMES)
    return dict(_DEFAULTS[name])


def _truth(plant_truth: Any, attr: str) -> Any:
    if plant_truth is None:
        return None
    if isinstance(plant_truth, dict):
        return plant_truth.get(attr)
    return getattr(plant_truth, attr, None)


def _adaptive_terms(n: int, g: dict[str, Any], compensation) -> dict[str, Any]:
    sign, delta = g["sign"], g["boundary_layer"]
    terms: dict[str, Any] = {
        "bounds": BoundAdaptation(n, g["bound_adaptation_rate"], g["bound_leakage"], g["bound_initial"],
                                  regressor=g["regressor"], sign=sign, boundary_layer=delta),
        "finite_time": FiniteTimeTerm(n, g["finite_time_gain"], g["finite_time_exponent"], sign=sign,
                                      boundary_layer=delta),
    }
    if "friction" in compensation:
        terms["friction"] = FrictionCompensator(n, g["friction_adaptation_rate"], g["friction_leakage"],
                                                g["stribeck_velocity"], g["friction_initial"],
                                                velocity=g["friction_velocity"])
    if "deadzone" in compensation:
        terms["deadzone"] = DeadzoneInverse(n, g["deadzone_adaptation_rate"], g["deadzone_leakage"],
                                            g["deadzone_initial_right"], g["deadzone_initial_left"])
    return terms


def _check_compensation(name: str, value) -> tuple[str, ...]:
    items = (value,) if isinstance(value, str) else tuple(value)
    for item in items:
        if item not in COMPENSATIONS:
            raise ValueError(f"{name}.compensation must be a subset of {COMPENSATIONS}; got {value!r}")
    return items


def _robot_for(name: str, robot, plant_truth, required: bool):
    robot = robot if robot is not None else _truth(plant_truth, "robot")
    if robot is None and required:
        raise ValueError(f"{name}: this controller needs robot= (the true Pinocchio model); got None")
    return robot


def make_controller(name: str, n_joints: int, dt: float, robot=None, plant_truth=None, **gains: Any):
    """Build a registered controller by name.

    Parameters
    ----------
    name : str
        One of :data:`CONTROLLER_NAMES`.
    n_joints : int
    dt : float
        Control period, s.
    robot : Robot, optional
        The true model: required by ``"model_based"``; used by ``"pd"``/``"pid"``
        with ``gravity_compensation=True``. Taken from ``plant_truth.robot`` when None.
    plant_truth : object or dict, optional
        Attributes (or keys) ``friction`` (``force(v)``), ``deadzone`` (``right``,
        ``left``), ``disturbance`` (``d(t)``), ``robot``: the true plant, for
        ``"model_based"`` only.
    **gains
        The controller's gain keys (:func:`controller_parameters`); missing keys
        take their defaults (:func:`controller_defaults`).

        pd: kp, kd, gravity_compensation · pid: + ki, integral_limit ·
        model_based: slope, feedback_gain, switching_gain (ζ), sign, boundary_layer ·
        sliding_mode: slope, feedback_gain, switching_gain (K), sign, boundary_layer,
        deadzone_right, deadzone_left (fixed inverse) ·
        adaptive_no_comp: slope, feedback_gain, sign, boundary_layer, regressor,
        bound_adaptation_rate, bound_leakage, bound_initial, finite_time_gain,
        finite_time_exponent · adaptive: + compensation (subset of
        ("friction", "deadzone"), default both), friction_adaptation_rate,
        friction_leakage, friction_initial, stribeck_velocity, friction_velocity
        ("measured" | "desired"), deadzone_adaptation_rate, deadzone_leakage,
        deadzone_initial_right, deadzone_initial_left · robust_adaptive: +
        funnel_initial (ε_0, None: from s(0)), funnel_final (ε_∞), funnel_decay_rate
        (a), funnel_adaptation_rate (γ_ρ), funnel_leakage (σ_ρ), funnel_initial_gain
        (ρ̂(0)), funnel_gap_floor (None: the paper's Remark 4).

    Raises
    ------
    ValueError
        Unknown name or gain key (naming the controller, the key and the valid
        keys), or an invalid gain value (naming owner.parameter, rule, value).
    """
    if name not in _DEFAULTS:
        raise unknown_name("controller", name, CONTROLLER_NAMES)
    valid = _DEFAULTS[name]
    for key in gains:
        if key not in valid:
            close = difflib.get_close_matches(key, list(valid), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ValueError(f"controller {name!r} has no gain {key!r}{hint} Valid keys: {', '.join(sorted(valid))}")
    g = {**valid, **gains}
    n = n_joints
    if name in ("pd", "pid"):
        grav = g.pop("gravity_compensation")
        if not isinstance(grav, (bool, np.bool_)):
            raise ValueError(f"{name}.gravity_compensation must be true or false; got {grav!r}")
        r = _robot_for(name, robot, plant_truth, required=bool(grav)) if grav else None
        cls: Callable = PDController if name == "pd" else PIDController
        return cls(n, dt, robot=r, **g)
    if name == "model_based":
        r = _robot_for(name, robot, plant_truth, required=True)
        return ModelBasedController(n, dt, r, g["slope"], g["feedback_gain"], g["switching_gain"], sign=g["sign"],
                                    boundary_layer=g["boundary_layer"], friction=_truth(plant_truth, "friction"),
                                    deadzone=_truth(plant_truth, "deadzone"),
                                    disturbance=_truth(plant_truth, "disturbance"),
                                    friction_velocity=g["friction_velocity"])
    if name == "sliding_mode":
        return SlidingModeController(n, dt, **g)
    if name == "adaptive_no_comp":
        return AdaptiveController(n, dt, g["slope"], g["feedback_gain"], **_adaptive_terms(n, g, ()))
    compensation = _check_compensation(name, g["compensation"])
    terms = _adaptive_terms(n, g, compensation)
    if name == "adaptive":
        return AdaptiveController(n, dt, g["slope"], g["feedback_gain"], **terms)
    boundary = FunnelBoundary(n, g["funnel_final"], g["funnel_decay_rate"], g["funnel_initial"])
    funnel = FunnelCompensator(n, boundary, g["funnel_adaptation_rate"], g["funnel_leakage"],
                               g["funnel_initial_gain"], gap_floor=g["funnel_gap_floor"])
    return RobustAdaptiveController(n, dt, g["slope"], g["feedback_gain"], funnel=funnel, **terms)
