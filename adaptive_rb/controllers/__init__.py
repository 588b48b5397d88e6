"""Controllers: baselines and the adaptive laws of the paper, and a registry by name.

>>> ctrl = make_controller("robust_adaptive", n_joints=2, dt=1e-3, slope=10.0, funnel_final=0.01)
"""
from __future__ import annotations

import difflib
import warnings
from typing import Any, Callable

import numpy as np

from .._validate import has_bool, like_default, unknown_name
from ..scaling import KNOBS, SCALED_KEYS, check_rates, model_scale, scaled_gains
from ..terms import (BoundAdaptation, DeadzoneInverse, FiniteTimeTerm, FrictionCompensator, FunnelBoundary,
                     FunnelCompensator, GravityFeedforward, from_gains)
from ..terms.gravity import gravity_free
from .adaptive import (AdaptiveController, AdaptiveState, RobustAdaptiveController, SlidingLawController,
                       SlidingModeController)
from ._baselines import BASELINE_NAMES, build_baseline
from ._gains import COMPENSATIONS, _check_compensation, _in_use, _truth  # noqa: F401 (COMPENSATIONS re-exported)
from .adrc import ADRCController
from .base import Controller, check_controller
from .dob import DisturbanceObserverController
from .model_based import ModelBasedController
from .pd import PDController, PIDController

__all__ = ["Controller", "check_controller", "PDController", "PIDController", "ModelBasedController",
           "SlidingModeController", "SlidingLawController", "AdaptiveController", "RobustAdaptiveController",
           "AdaptiveState", "CONTROLLER_NAMES", "make_controller", "controller_parameters", "controller_defaults",
           "Parameter", "DisturbanceObserverController", "ADRCController", "register", "registered",
           "controller_names", "check_name", "allow_import", "allowing_imports",
           "PassivityAdaptiveController", "PassivityRobustAdaptiveController"]

from ._user import allow_import, allowing_imports, is_user, make_user, registered
from .gain_matched import gain_matched_gains
from ._passivity_gains import PASSIVITY_NAMES, build_passivity
from .passivity import PassivityAdaptiveController, PassivityRobustAdaptiveController
from .registry import (_DEFAULTS, _SCALING_CHOICES, CONTROLLER_NAMES, Parameter, check_name, controller_defaults,
                       controller_names, controller_parameters, register)


def _adaptive_terms(n: int, g: dict[str, Any], compensation) -> dict[str, Any]:
    sign, delta = g["sign"], g["boundary_layer"]
    terms: dict[str, Any] = {  # each term by keyword from its table's gains (TABLE_KEYS) and the shared keys
        "bounds": from_gains(BoundAdaptation, n, g, regressor=g["regressor"], sign=sign, boundary_layer=delta),
        "finite_time": from_gains(FiniteTimeTerm, n, g, sign=sign, boundary_layer=delta),
    }
    if "friction" in compensation:
        terms["friction"] = from_gains(FrictionCompensator, n, g, stribeck_velocity=g["stribeck_velocity"])
    if "deadzone" in compensation:
        terms["deadzone"] = from_gains(DeadzoneInverse, n, g)
    return terms


def _robot_for(name: str, robot, plant_truth, required: bool):
    robot = robot if robot is not None else _truth(plant_truth, "robot")
    if robot is None and required:
        raise ValueError(f"{name}: this controller needs robot= (the true Pinocchio model); got None")
    return robot


_PRIMARY = ("kp", "kd", "ki", "slope", "feedback_gain")


def _resolve_gains(name, n, dt, robot, plant_truth, reference, sensor, gains: dict[str, Any]) -> dict[str, Any]:
    """The SI gains in use: the model-scaled ones (fixed defaults without a model or with ``scaling="none"``),
    then the caller's keys, one by one: a key the caller gives never switches the others off the model."""
    scaling = gains.pop("scaling", "auto")
    if scaling not in _SCALING_CHOICES:
        raise ValueError(f"{name}.scaling must be one of {_SCALING_CHOICES}; got {scaling!r}")
    knobs = {key: gains.pop(key) for key in list(gains) if key in KNOBS}
    model = robot if robot is not None else _truth(plant_truth, "robot")
    if model is not None and not all(hasattr(model, a) for a in ("nv", "mass_matrix", "limits", "random_state",
                                                                    "neutral")):
        if scaling == "model" or knobs:
            raise ValueError(f"{name}: the model-scaled gains need an adaptive_rb Robot (mass_matrix, limits, "
                             f"random_state, neutral); got {model!r}")
        model = None  # a stand-in model (e.g. for model_based only): the fixed defaults
    asked = scaling  # "model" asked for: a rate past its limit is refused even if the caller wrote it
    if scaling == "auto":
        scaling = "model" if model is not None else "none"
    g = {**_DEFAULTS[name], **gains}
    if scaling == "none":
        if knobs:
            why = "scaling='none'" if model is not None else "no robot= is given"
            raise ValueError(f"{name}.{sorted(knobs)[0]} is a model-scaled knob, but {why}: pass robot= "
                             f"(and scaling='model' or 'auto') or give the SI gains instead")
        if model is not None:
            missing = [key for key in SCALED_KEYS[name] if key in _PRIMARY and key not in gains]
            if missing:
                warnings.warn(f"{name}: robot= is given with SI gains, so the omitted {missing} take the fixed "
                              f"defaults {[_DEFAULTS[name][k] for k in missing]}, not the model's scale; pass "
                              f"scaling='model' to scale them", RuntimeWarning, stacklevel=3)
            if getattr(model, "nv", None) == n:  # SI gains meet the same discrete-time limits as scaled ones
                check_rates(name, model_scale(model, dt, reference=reference,
                                              sensor=sensor if sensor is not None else _truth(plant_truth, "sensor")),
                            g, warn=True)
        return g
    if model is None:
        raise ValueError(f"{name}.scaling='model' needs robot= (the gains are scaled from its inertia); got None")
    if getattr(model, "nv", None) != n:
        raise ValueError(f"{name}: robot {getattr(model, 'name', model)!r} has nv = {getattr(model, 'nv', None)}, "
                         f"but n_joints = {n}")
    if sensor is None:
        sensor = _truth(plant_truth, "sensor")
    scale = model_scale(model, dt, reference=reference, sensor=sensor)
    options = {key: g[key] for key in ("regressor", "compensation", "finite_time_exponent") if key in g}
    options.update({key: gains[key] for key in ("funnel_final", "funnel_initial_gain") if key in gains})
    if "compensation" in options:
        options["compensation"] = _check_compensation(name, options["compensation"])
    scaled = scaled_gains(name, scale, knobs, options)
    g = {**_DEFAULTS[name], **scaled, **gains}
    # the scaled rates meet their limit by construction; SI keys of the caller's under "auto" may break it
    # (a warning, as for a table of SI gains); under an explicit scaling="model" it is refused
    check_rates(name, scale, g, warn=asked == "auto" and any(key in SCALED_KEYS[name] for key in gains))
    return g


def make_controller(name: str, n_joints: int, dt: float, robot=None, plant_truth=None, *, reference=None,
                    sensor=None, **gains: Any):
    """Build a registered controller by name.

    Parameters
    ----------
    name : str
        One of :data:`CONTROLLER_NAMES`, a name given to :func:`register`, or
        ``"module:Class"`` (imported and registered on first use).
    n_joints : int
    dt : float
        Control period, s.
    robot : Robot, optional
        The true model: required by ``"model_based"``; used by ``"pd"``/``"pid"``
        with ``gravity_compensation=True``. Taken from ``plant_truth.robot`` when None.
    plant_truth : object or dict, optional
        Attributes (or keys) ``friction`` (``force(v)``), ``deadzone`` (``right``,
        ``left``), ``disturbance`` (``d(t)``), ``robot``: the true plant, for
        ``"model_based"`` only (its ``sensor`` also refines the scaled gains).
    reference : Trajectory, optional
        Refines the scaled gains: M̄ over its postures, v̄ and ā from it.
    sensor : Sensor, optional
        The noise floor of s for the scaled gains (default ``plant_truth.sensor``, else ideal).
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

        Dimensionless knobs (:data:`adaptive_rb.scaling.KNOBS`): ``bandwidth``,
        ``feedback_ratio``, ``finite_time_ratio``, ``adaptation_ratio``,
        ``noise_margin``, ``funnel_gain_ratio``, ``funnel_cap_ratio``, and
        ``scaling`` ("auto", "model", "none").

    Notes
    -----
    Which defaults apply. ``scaling="model"``: every SI key the caller omits is
    computed from ``robot`` (:func:`adaptive_rb.scaling.scaled_gains`) and the SI
    keys the caller gives override them one by one: ``deadzone_leakage=0.0`` changes
    that key alone, every other key keeps the value it has without it. The
    adaptation rates in use are checked against their discrete-time limit
    (:func:`adaptive_rb.scaling.check_rates`: an error, except a warning when the
    caller gave SI keys under ``scaling="auto"``). ``scaling="none"``: the fixed defaults of
    :func:`controller_defaults` (no model needed), then the caller's keys: a table
    written whole in SI, such as the shipped presets' (with a warning if ``robot=``
    is given but a primary gain such as ``kp`` or ``feedback_gain`` is left at its
    fixed default). ``scaling="auto"`` (default): "model" when a
    :class:`~adaptive_rb.model.Robot` is known, otherwise "none".

    The built controller's ``gains_in_use`` is the read-only mapping of the SI gains it was
    built with (every SI key of :func:`controller_defaults`: the fixed defaults, the model-scaled
    values or the caller's, whichever applied; knobs and ``scaling`` resolved away). A user
    controller (:func:`register`, ``"module:Class"``) has it only if its factory sets it.

    Raises
    ------
    ValueError
        Unknown name or gain key (naming the controller, the key and the valid
        keys), or an invalid gain value (naming owner.parameter, rule, value).
    """
    if is_user(name):  # register(name, factory) or "module:Class"
        return make_user(name, n_joints, dt, robot, plant_truth, **gains)
    if name not in _DEFAULTS:
        raise unknown_name("controller", name, controller_names())
    params = controller_parameters(name)
    for key in gains:
        if key not in params:
            close = difflib.get_close_matches(key, list(params), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ValueError(f"controller {name!r} has no gain {key!r}{hint} Valid keys: {', '.join(sorted(params))}")
        if has_bool(gains[key]) and not isinstance(params[key].default, (bool, np.bool_)):
            like_default(f"{name}.{key}", gains[key], params[key].default)  # true where a number belongs
    if name == "adaptive_gain_matched":  # robust_adaptive's resolved gains, mapped onto adaptive's table
        g = gain_matched_gains(_resolve_gains("robust_adaptive", n_joints, dt, robot, plant_truth, reference, sensor,
                                              dict(gains)))
        # every SI key is given: the adaptive table's SI path, which checks Γ T/m < 2 and the rates at the
        # new Γ against the model (a warning, as for any SI table; the scaled robust_adaptive gains passed)
        return make_controller("adaptive", n_joints, dt, robot, plant_truth, reference=reference, sensor=sensor,
                               scaling="none", **g)
    if name in BASELINE_NAMES:
        return build_baseline(name, n_joints, dt, robot, plant_truth, reference, sensor, dict(gains))
    if name in PASSIVITY_NAMES:
        return build_passivity(name, n_joints, dt, robot, plant_truth, reference, sensor, dict(gains))
    g = _resolve_gains(name, n_joints, dt, robot, plant_truth, reference, sensor, dict(gains))
    if "feedforward" in g:
        g["feedforward"] = _feedforward(name, g["feedforward"], robot, plant_truth, n_joints)
    return _in_use(_build(name, n_joints, dt, robot, plant_truth, dict(g)), g)


FEEDFORWARDS = ("auto", "gravity_desired", "gravity_measured", "inverse_dynamics", "none")
_AT = {"gravity_desired": "desired", "gravity_measured": "measured", "inverse_dynamics": "inverse_dynamics"}


def _feedforward(name: str, value, robot, plant_truth, n: int) -> str:
    """The ``feedforward`` in use: 'auto' resolved ('gravity_desired' when the model has gravity, else 'none');
    an explicit gravity feed-forward without a model is refused."""
    if not isinstance(value, str) or value not in FEEDFORWARDS:
        raise ValueError(f"{name}.feedforward must be one of {FEEDFORWARDS}; got {value!r}")
    model = robot if robot is not None else _truth(plant_truth, "robot")
    usable = (model is not None and all(hasattr(model, a) for a in ("gravity", "nv", "random_state", "neutral"))
              and getattr(model, "nv", None) == n)
    if value == "auto":
        return "gravity_desired" if usable and not gravity_free(model) else "none"
    if value != "none" and not usable:
        raise ValueError(f"{name}.feedforward={value!r} needs robot= (an adaptive_rb Robot with {n} joints, whose "
                         f"G(q) Pinocchio computes); got {model!r}")
    return value


def _build(name: str, n: int, dt: float, robot, plant_truth, g: dict[str, Any]):
    """Controller ``name`` from its resolved SI gains ``g`` (see :func:`make_controller`)."""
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
    ff = g.get("feedforward", "none")
    gravity = GravityFeedforward(_robot_for(name, robot, plant_truth, required=True), _AT[ff]) if ff != "none" else None
    if name == "adaptive_no_comp":
        return AdaptiveController(n, dt, g["slope"], g["feedback_gain"], gravity=gravity, **_adaptive_terms(n, g, ()))
    compensation = _check_compensation(name, g["compensation"])
    terms = _adaptive_terms(n, g, compensation)
    terms["gravity"] = gravity
    if name == "adaptive":
        return AdaptiveController(n, dt, g["slope"], g["feedback_gain"], **terms)
    funnel = from_gains(FunnelCompensator, n, g, boundary=from_gains(FunnelBoundary, n, g))
    return RobustAdaptiveController(n, dt, g["slope"], g["feedback_gain"], funnel=funnel, **terms)
