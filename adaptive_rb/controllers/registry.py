"""The controller registry: every built-in name, its gain keys' defaults, units and meanings.

``make_controller`` (:mod:`adaptive_rb.controllers`) builds from these tables; the builders of
the baselines (:mod:`._baselines`) and of the Slotine–Li laws (:mod:`.passivity`) add their own
entries, and :func:`register` adds a user's controller beside them (:mod:`._user`). The registry
imports those modules and none imports it back.
"""
from __future__ import annotations

import functools
from typing import Any, NamedTuple

import numpy as np

from .._validate import unknown_name
from ..scaling import KNOBS
from . import _user
from ._baselines import BASELINE_DEFAULTS, BASELINE_INFO, BASELINE_NAMES, baseline_knob_keys
from ._gains import COMPENSATIONS
from ._user import is_user, registered, user_parameters
from ._user import resolve as _resolve_user
from ._passivity_gains import PASSIVITY_DEFAULTS, PASSIVITY_INFO, PASSIVITY_NAMES, passivity_knob_keys

__all__ = ["CONTROLLER_NAMES", "COMPENSATIONS", "Parameter", "controller_names", "check_name",
           "controller_parameters", "controller_defaults", "register"]

CONTROLLER_NAMES = ("pd", "pid", "model_based", "sliding_mode", "adaptive_no_comp", "adaptive", "robust_adaptive",
                    *BASELINE_NAMES, *PASSIVITY_NAMES)

# gain key -> default, per family (flat names for TOML [controllers.NAME] sections)
_PD = {"kp": 100.0, "kd": 20.0, "gravity_compensation": False}
_PID = {**_PD, "ki": 0.0, "integral_limit": float("inf")}
_SURFACE = {"slope": 10.0, "feedback_gain": 10.0}
_MODEL_BASED = {**_SURFACE, "switching_gain": 0.0, "sign": "tanh", "boundary_layer": 0.01,
                "friction_velocity": "measured"}
_SLIDING_MODE = {**_SURFACE, "switching_gain": 1.0, "sign": "exact", "boundary_layer": 0.01,
                 "deadzone_right": 0.0, "deadzone_left": 0.0}
_ADAPTIVE_CORE = {**_SURFACE, "sign": "tanh", "boundary_layer": 0.01, "regressor": "global",
                  "bound_adaptation_rate": 1.0, "bound_leakage": 0.01, "bound_initial": 0.0, "bound_limit": np.inf,
                  "bound_torque_limit": np.inf,
                  "finite_time_gain": 0.5, "finite_time_exponent": 0.5, "feedforward": "auto"}
_COMP = {"compensation": COMPENSATIONS,
         "friction_adaptation_rate": 1.0, "friction_leakage": 0.01, "friction_initial": 0.0,
         "stribeck_velocity": 0.01, "friction_velocity": "measured", "friction_velocity_scale": np.inf,
         "deadzone_adaptation_rate": 1.0, "deadzone_leakage": 0.01,
         "deadzone_initial_right": 0.0, "deadzone_initial_left": 0.0, "deadzone_limit": np.inf}
_FUNNEL = {"funnel_initial": None, "funnel_final": 0.01, "funnel_decay_rate": 1.0,
           "funnel_adaptation_rate": 1.0, "funnel_leakage": 0.01, "funnel_initial_gain": 0.0,
           "funnel_gap_floor": None, "funnel_gain_limit": np.inf}

_DEFAULTS: dict[str, dict[str, Any]] = {
    "pd": _PD,
    "pid": _PID,
    "model_based": _MODEL_BASED,
    "sliding_mode": _SLIDING_MODE,
    "adaptive_no_comp": _ADAPTIVE_CORE,
    "adaptive": {**_ADAPTIVE_CORE, **_COMP},
    "robust_adaptive": {**_ADAPTIVE_CORE, **_COMP, **_FUNNEL},
    **BASELINE_DEFAULTS,
    "adaptive_gain_matched": {**_ADAPTIVE_CORE, **_COMP, **_FUNNEL},  # a robust_adaptive table, mapped
    **PASSIVITY_DEFAULTS,
}

_SCALING_CHOICES = ("auto", "model", "none")

# key -> (unit, meaning); the unit "1" is dimensionless, "-" a choice
_INFO: dict[str, tuple[str, str]] = {
    "kp": ("N/m or N·m/rad", "proportional gain K_p"),
    "kd": ("N·s/m or N·m·s/rad", "derivative gain K_d"),
    "ki": ("N/(m·s) or N·m/(rad·s)", "integral gain K_i"),
    "integral_limit": ("N or N·m", "anti-windup clamp on the integral torque"),
    "gravity_compensation": ("-", "add the model's G(q) to u"),
    "slope": ("1/s", "Λ of s = ė + Λ e"),
    "feedback_gain": ("N·s/m or N·m·s/rad", "Γ of −Γ s"),
    "switching_gain": ("N or N·m", "K (sliding_mode) or ζ (model_based) of −K sgn(s)"),
    "sign": ("-", "sgn(s) as 'tanh' (tanh(s/δ)) or 'exact'"),
    "boundary_layer": ("m/s or rad/s", "δ of tanh(s/δ)"),
    "friction_velocity": ("-", "friction regressor at the 'measured' or 'desired' velocity"),
    "friction_velocity_scale": ("m/s or rad/s", "v̄: above it the viscous rate is Γ_f,v (v̄/v)² (inf: the paper's)"),
    "deadzone_right": ("N or N·m", "fixed deadzone inverse width d_r ≥ 0"),
    "deadzone_left": ("N or N·m", "fixed deadzone inverse width d_l ≤ 0"),
    "regressor": ("-", "'global' (norms over joints, the paper) or 'local' bound regressor"),
    "bound_adaptation_rate": ("per K̂ column", "γ of K̂ (length 4 or (n, 4))"),
    "bound_leakage": ("per K̂ column", "σ of K̂"),
    "bound_initial": ("kg, N·s/m, N, N", "K̂(0)"),
    "bound_limit": ("kg, N·s/m, N, N", "K̄: the projection 0 ≤ K̂ ≤ K̄ (inf: none; length 4 or (n, 4))"),
    "bound_torque_limit": ("N or N·m", "L: the robust term at run time, −min(K̂·φ, L) sgn(s) (inf: none; per joint)"),
    "finite_time_gain": ("N/(m/s)^γ", "β of −β|s|^γ sgn(s)"),
    "finite_time_exponent": ("1", "γ in (0, 1)"),
    "compensation": ("-", "subset of ('friction', 'deadzone')"),
    "friction_adaptation_rate": ("per θ̂_f column", "Γ_f (length 3 or (n, 3))"),
    "friction_leakage": ("per θ̂_f column", "σ_f"),
    "friction_initial": ("N, N, N·s/m", "θ̂_f(0) = [F̂_c, F̂_s, F̂_v]"),
    "stribeck_velocity": ("m/s or rad/s", "v_s (known, not adapted)"),
    "deadzone_adaptation_rate": ("N/m or N·m/rad", "[γ_r, γ_l] of d̂"),
    "deadzone_leakage": ("(m/s)/N", "[σ_r, σ_l] of d̂"),
    "deadzone_initial_right": ("N or N·m", "d̂_r(0) ≥ 0"),
    "deadzone_initial_left": ("N or N·m", "d̂_l(0) ≤ 0"),
    "deadzone_limit": ("N or N·m", "[d̄_r, d̄_l]: the projection d̂_r ≤ d̄_r, d̂_l ≥ −d̄_l (inf: none)"),
    "funnel_initial": ("m/s or rad/s", "ε_0 (None: from s(0))"),
    "funnel_final": ("m/s or rad/s", "ε_∞"),
    "funnel_decay_rate": ("1/s", "a of F(t)"),
    "funnel_adaptation_rate": ("N/m or N·m/rad", "γ_ρ"),
    "funnel_leakage": ("(m/s)/N", "σ_ρ"),
    "funnel_initial_gain": ("N or N·m", "ρ̂(0)"),
    "funnel_gap_floor": ("1", "c: the gap max(F − |s|, c ε_∞) (None: the paper's Remark 4); per joint"),
    "funnel_gain_limit": ("N·s/m or N·m·s/rad", "k̄: the funnel's gain at run time, min(ρ̂/(F − |s|), k̄) (inf: "
                                                "none; per joint)"),
    "scaling": ("-", "'auto', 'model' (gains from robot=) or 'none' (the fixed defaults)"),
    "feedforward": ("-", "the model's term in u_d: 'gravity_desired' (G(q_d)), 'gravity_measured' (G(q)), "
                         "'inverse_dynamics' (RNEA(q_d, q̇_d, q̈_d)), 'none', or 'auto' (G(q_d) when robot= has "
                         "gravity, else none)"),
    **BASELINE_INFO,
    **PASSIVITY_INFO,
}


class Parameter(NamedTuple):
    """One gain key of a controller: its fixed default, unit and meaning.

    ``default`` is the value used without a model (``scaling="none"``); with
    ``robot=`` the keys of :data:`adaptive_rb.scaling.SCALED_KEYS` are computed from
    the model instead (:mod:`adaptive_rb.scaling`).
    """

    default: Any
    unit: str
    meaning: str


def controller_names() -> tuple[str, ...]:
    """Every controller name: the built-in :data:`CONTROLLER_NAMES`, then those :func:`register` added."""
    return CONTROLLER_NAMES + registered()


def check_name(name: str) -> str:
    """``name`` if it is a controller (a ``"module:Class"`` name is imported and registered here), else
    a ValueError naming the closest valid name."""
    if name in CONTROLLER_NAMES:
        return name
    if is_user(name):
        return _resolve_user(name)
    raise unknown_name("controller", name, controller_names())


def controller_parameters(name: str) -> dict[str, Parameter]:
    """The gain keys of controller ``name``, in order: key -> :class:`Parameter` (default, unit, meaning).

    The mapping supports ``key in params`` and iteration over the keys (what
    ``make_controller`` accepts as ``**gains``): the SI keys, then the dimensionless
    knobs of :mod:`adaptive_rb.scaling` and ``scaling``.
    """
    if is_user(name):
        return {key: Parameter(default, "", "a gain of this user controller")
                for key, default in user_parameters(name).items()}
    if name not in _DEFAULTS:
        raise unknown_name("controller", name, controller_names())
    out = {key: Parameter(default, *_INFO[key]) for key, default in _DEFAULTS[name].items()}
    for key in (passivity_knob_keys(name) if name in PASSIVITY_NAMES else baseline_knob_keys(name)):
        default, unit, meaning = KNOBS[key]
        out[key] = Parameter(default, unit, meaning)
    out["scaling"] = Parameter("auto", *_INFO["scaling"])
    return out


def controller_defaults(name: str) -> dict[str, Any]:
    """Default value of every SI gain key of controller ``name`` (the fixed defaults, no model)."""
    if is_user(name):
        return user_parameters(name)
    if name not in _DEFAULTS:
        raise unknown_name("controller", name, CONTROLLER_NAMES)
    return dict(_DEFAULTS[name])


@functools.wraps(_user.register)
def register(name: str, factory, *, parameters=None, replace: bool = False) -> str:
    if name in CONTROLLER_NAMES:
        raise ValueError(f"register.name {name!r} is a built-in controller; choose another name")
    return _user.register(name, factory, parameters=parameters, replace=replace)
