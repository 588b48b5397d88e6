"""The Slotine–Li laws in the registry: their names, default tables, model-scaled knobs and builder.

The laws themselves are :mod:`adaptive_rb.controllers.passivity`; this module sizes them for a
robot (the parameter adaptation rate from the regressor's excitation, the funnel and friction
terms from the model scale) and builds them for :func:`~adaptive_rb.controllers.make_controller`.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..regressor import N_PARAMS, inertial_parameters, reference_regressor
from ..terms import DeadzoneInverse, FrictionCompensator, FunnelCompensator
from ._gains import _check_compensation, _in_use, _truth
from .passivity import PassivityAdaptiveController, PassivityRobustAdaptiveController, _body_rates

__all__ = ["PASSIVITY_NAMES", "PASSIVITY_DEFAULTS", "PASSIVITY_INFO", "passivity_knob_keys", "build_passivity",
           "parameter_rate_scale", "excitation_ratio", "friction_velocity_default"]

PASSIVITY_NAMES = ("passivity_adaptive", "passivity_robust_adaptive")

_CORE = {"slope": 10.0, "feedback_gain": 10.0, "parameter_adaptation_rate": 0.0, "adapted_bodies": "all",
         "observer_bandwidth": 0.0, "nominal_inertia": None}
_COMP = {"compensation": ("friction", "deadzone"),
         "friction_adaptation_rate": 1.0, "friction_leakage": 0.01, "friction_initial": 0.0,
         "stribeck_velocity": 0.01, "friction_velocity": "measured",
         "deadzone_adaptation_rate": 1.0, "deadzone_leakage": 0.01,
         "deadzone_initial_right": 0.0, "deadzone_initial_left": 0.0}
_FUNNEL = {"funnel_initial": None, "funnel_final": 0.01, "funnel_decay_rate": 1.0,
           "funnel_adaptation_rate": 1.0, "funnel_leakage": 0.01, "funnel_initial_gain": 0.0,
           "funnel_gap_floor": None}

#: key -> fixed default (``scaling="none"``), per controller.
PASSIVITY_DEFAULTS: dict[str, dict[str, Any]] = {
    "passivity_adaptive": dict(_CORE),
    "passivity_robust_adaptive": {**_CORE, **_COMP, **_FUNNEL},
}
#: key -> (unit, meaning) of the keys the registry does not already describe.
PASSIVITY_INFO: dict[str, tuple[str, str]] = {
    "parameter_adaptation_rate": ("1 (per body)", "γ of the natural (log-det) adaptation of θ̂, scalar or one per "
                                                  "body; model-scaled from adaptation_ratio"),
    "adapted_bodies": ("-", "'all', 'last' or a list of joint names whose body parameters adapt"),
}
_KNOBS = {"passivity_adaptive": ("bandwidth", "feedback_ratio", "adaptation_ratio", "noise_margin"),
          "passivity_robust_adaptive": ("bandwidth", "feedback_ratio", "adaptation_ratio", "noise_margin",
                                        "funnel_gain_ratio", "funnel_cap_ratio")}
#: SI keys computed from the model (given ones override one by one).
PASSIVITY_SCALED_KEYS = {
    "passivity_adaptive": ("slope", "feedback_gain", "parameter_adaptation_rate"),
    "passivity_robust_adaptive": ("slope", "feedback_gain", "parameter_adaptation_rate", "friction_adaptation_rate",
                                  "friction_leakage", "deadzone_adaptation_rate", "deadzone_leakage", "funnel_final",
                                  "funnel_decay_rate", "funnel_adaptation_rate", "funnel_leakage",
                                  "funnel_initial_gain", "funnel_gap_floor"),
}
#: Share of the adaptation budget η the inertial parameters take in the robust law: what the
#: bound estimate K̂ (4 of robust_adaptive's 9 estimates) has there, so both laws spend one budget.
INERTIAL_SHARE_ROBUST = 4.0 / 9.0
_SCALE_SAMPLES = 24


def passivity_knob_keys(name: str) -> tuple[str, ...]:
    """The dimensionless keys of ``passivity_adaptive`` / ``passivity_robust_adaptive``."""
    return _KNOBS[name]


def _operating(x: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """x grown by ``floor`` in magnitude per joint (sign of x, + at 0): the reference's value plus the noise floor."""
    return x + np.where(x >= 0, 1.0, -1.0) * floor


def _states(robot, reference, samples: int, seed: int):
    if reference is not None:
        ref = reference.sample(np.linspace(0.0, 20.0, samples))
        return list(zip(ref.q, ref.v, ref.a))
    rng = np.random.default_rng(seed)
    return [(*robot.random_state(rng, max_velocity=1.0), rng.normal(size=robot.nv)) for _ in range(samples)]


def parameter_rate_scale(robot, dt: float, rates: np.ndarray, reference=None, *, samples: int = _SCALE_SAMPLES,
                         seed: int = 0, slope: ArrayLike = 0.0, velocity_noise: ArrayLike = 0.0,
                         position_noise: ArrayLike = 0.0) -> float:
    """max over sampled states of λ_max(T² M⁻¹ Y P₀ Yᵀ) per unit γ (P₀ = (∇²ψ(θ₀))⁻¹ on the adapted bodies).

    The explicit step's analogue of η = γ ψ̄² T²/m (:mod:`adaptive_rb.scaling`): with γ times this
    below κ_Γ the sampled loop of s and θ̃ is stable. States: the reference over 20 s when given,
    else seeded random states within the limits. Y is taken at its size in operation, as
    :mod:`adaptive_rb.scaling` takes the K̂ regressor: q̈_r = q̈_d − Λ ė and q̇_r = q̇_d − Λ e with
    |ė|, |e| at the sensor's noise floor, i.e. |q̈_r,i| = |q̈_d,i| + Λ_i ν_ė,i and |q̇_r,i| = |q̇_d,i| +
    Λ_i ν_e,i (``slope``, ``velocity_noise``, ``position_noise``, shape (n,) or scalars; 0: the
    reference alone).
    """
    from ..regressor import log_det_hessian

    theta0 = inertial_parameters(robot)
    H = log_det_hessian(theta0)
    mask = np.asarray(rates) > 0
    P = np.zeros((H.shape[0] * N_PARAMS,) * 2)
    for b in range(H.shape[0]):
        if mask[b]:
            P[b * N_PARAMS:(b + 1) * N_PARAMS, b * N_PARAMS:(b + 1) * N_PARAMS] = np.linalg.inv(H[b])
    n = robot.nv
    lam = np.broadcast_to(np.asarray(slope, dtype=float), (n,))
    a_floor = lam * np.broadcast_to(np.asarray(velocity_noise, dtype=float), (n,))
    v_floor = lam * np.broadcast_to(np.asarray(position_noise, dtype=float), (n,))
    worst = 0.0
    for q, v, a in _states(robot, reference, samples, seed):
        Y = reference_regressor(robot, q, v, _operating(v, v_floor), _operating(a, a_floor))
        Minv = np.linalg.inv(robot.mass_matrix(q))
        worst = max(worst, float(np.max(np.linalg.eigvals(Minv @ Y @ P @ Y.T).real)))
    return worst * dt ** 2


def excitation_ratio(robot, noise_torque: ArrayLike, reference=None, *, samples: int = _SCALE_SAMPLES,
                     seed: int = 0) -> np.ndarray:
    """χ_b: how far the reference makes each body's torque stand out of the feedback's noise, shape (nb,).

    χ_b = max over the sampled states and the joints i of |(Y_b π_b)_i| / τ_n,i, with Y_b π_b
    the torque body b's model parameters cause along the reference (q̇_r = q̇_d, q̈_r = q̈_d:
    its inertia, Coriolis and gravity) and τ_n,i = K_D,i ν_s,i (``noise_torque``, N or N·m,
    shape (n,)) the torque the sensor's noise floor of s makes the feedback produce. inf where
    τ_n is 0 at every joint (an ideal sensor).
    """
    theta0 = inertial_parameters(robot).reshape(-1, N_PARAMS)
    nb = theta0.shape[0]
    tau_n = np.broadcast_to(np.asarray(noise_torque, dtype=float), (robot.nv,))
    peak = np.zeros((nb, robot.nv))
    for q, v, a in _states(robot, reference, samples, seed):
        Y = reference_regressor(robot, q, v, v, a).reshape(robot.nv, nb, N_PARAMS)
        peak = np.maximum(peak, np.abs(np.einsum("ibk,bk->bi", Y, theta0)))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(tau_n > 0, peak / np.where(tau_n > 0, tau_n, 1.0), np.where(peak > 0, np.inf, 0.0))
    return ratio.max(axis=1)


#: Largest ν_ė / v̄ at which the friction regressor reads the measured velocity (module Notes of build_passivity).
MEASURED_VELOCITY_NOISE = 0.01


def friction_velocity_default(scale) -> str:
    """"measured" when the sensor's velocity noise floor ν_ė is at most 1 % of the reference's speed v̄ at every
    joint, else "desired" (the friction regressor's sgn(q̇) would be the noise's sign too often)."""
    nu = np.asarray(scale.velocity_noise, dtype=float)
    return "measured" if np.all(nu <= MEASURED_VELOCITY_NOISE * scale.speed_scale()) else "desired"


def build_passivity(name: str, n: int, dt: float, robot, plant_truth, reference, sensor, gains: dict[str, Any]):
    """Build ``passivity_adaptive`` / ``passivity_robust_adaptive`` from validated gain keys (see ``make_controller``).

    Model-scaled defaults (``scaling`` "auto"/"model"; "none" takes the fixed defaults): Λ and K_D
    as for the sliding laws (:func:`adaptive_rb.scaling.scaled_gains`); γ so that
    γ · :func:`parameter_rate_scale` = η (``adaptation_ratio``; in the robust law
    :data:`INERTIAL_SHARE_ROBUST` η, the friction, deadzone and funnel rates being robust_adaptive's
    scaled ones, which spend the rest of η).

    Notes
    -----
    *The inertial rate on any robot.* Two rules, per adapted body b:

    1. The budget is taken with Y at its size in operation (:func:`parameter_rate_scale`):
       |q̈_r| = |q̈_d| + Λ ν_ė and |q̇_r| = |q̇_d| + Λ ν_e (the sensor's noise floor, as
       :mod:`adaptive_rb.scaling` sizes the K̂ regressor), not the reference's q̈_d alone.
    2. γ_b is multiplied by min(1, χ_b²), χ_b = :func:`excitation_ratio`: the largest torque the
       body's model parameters cause along the reference over the torque K_D ν_s the sensor's
       noise makes the feedback produce. The budget normalises γ by the regressor, so on a
       weakly excited body γ grows as 1/‖Y‖², while an unexplained torque Δτ (noise, friction,
       a disturbance) drives θ̂ at a relative rate ∝ γ ‖Y‖ Δτ / K_D ∝ 1/χ: without the factor the
       estimate is moved by what it does not explain. With a well-excited body (χ ≥ 1: gravity
       on an arm) the rate is the budget's.

    XY table (prismatic, no gravity along the axes, q̈_d = 80 µm/s², 0.1 µm differenced encoder):
    rule 1 alone divides γ by 676 (q̈_r's noise 2 mm/s² against 80 µm/s²), rule 2 by ~3e6
    (χ = 6e-4: 0.5 mN of inertial force against 0.78 N); γ 1.3e11 → 89 and 225. With 1.3e11 the
    first stick phase (s = −5 mm/s, q̈_r = Λ q̇_d: the friction read as inertia) took the mass
    estimate to 1.7e5 kg in 10 ms, then to 1e-7 kg, where the log-det metric (P ∝ m²) freezes it,
    and |u| reached 2.8e5 N over 60 s; even γ = 1e4 reached |u| = 2e13 N. On the arms χ > 1 except
    for a base link turning about the vertical (panda, ur5: only its I_zz acts), whose rate is cut.

    *Friction velocity.* ``friction_velocity`` defaults to "measured" only when the sensor's
    velocity noise floor ν_ė is at most :data:`MEASURED_VELOCITY_NOISE` (1 %) of the reference's
    speed v̄ at every joint, else "desired": sgn(q̇) in the friction regressor is the noise's sign
    whenever |q̇| < ν_ė (XY table: ν_ė = 0.1 mm/s against v̄ = 0.4 mm/s; measured, the viscous
    estimate reached 1e4 N·s/m and drove a 10 Hz stick–slip cycle out of the funnel).
    """
    from ..scaling import check_rates, model_scale, scaled_gains

    owner = name
    model = robot if robot is not None else _truth(plant_truth, "robot")
    if model is None or not hasattr(model, "model"):
        raise ValueError(f"{owner}: this controller needs robot= (the model whose regressor it adapts); got {model!r}")
    if model.nv != n:
        raise ValueError(f"{owner}: robot {model.name!r} has nv = {model.nv}, but n_joints = {n}")
    scaling = gains.pop("scaling", "auto")
    if scaling not in ("auto", "model", "none"):
        raise ValueError(f"{owner}.scaling must be one of ('auto', 'model', 'none'); got {scaling!r}")
    knobs = {key: gains.pop(key) for key in list(gains) if key in _KNOBS[name]}
    g = {**PASSIVITY_DEFAULTS[name], **gains}
    if scaling == "none":
        if knobs:
            raise ValueError(f"{owner}.{sorted(knobs)[0]} is a model-scaled knob, but scaling='none'")
    else:
        if sensor is None:
            sensor = _truth(plant_truth, "sensor")
        scale = model_scale(model, dt, reference=reference, sensor=sensor)
        robust = name == "passivity_robust_adaptive"
        base_name = "robust_adaptive" if robust else "model_based"
        base_knobs = {k: v for k, v in knobs.items() if k != "adaptation_ratio" or robust}
        options = {}
        if robust:
            options["compensation"] = _check_compensation(name, g["compensation"])
            options.update({k: gains[k] for k in ("funnel_final", "funnel_initial_gain") if k in gains})
        scaled = scaled_gains(base_name, scale, base_knobs, options)
        keep = [k for k in PASSIVITY_SCALED_KEYS[name] if k in scaled]
        g = {**PASSIVITY_DEFAULTS[name], **{k: scaled[k] for k in keep}, **gains}
        if "parameter_adaptation_rate" not in gains:
            eta = float(knobs.get("adaptation_ratio", 2e-3))
            if not (0 < eta < float(np.min(np.asarray(knobs.get("feedback_ratio", 0.3), dtype=float)))):
                raise ValueError(f"{owner}.adaptation_ratio must be in (0, feedback_ratio) (the discrete-time limit); "
                                 f"got {eta!r}")
            share = INERTIAL_SHARE_ROBUST if robust else 1.0
            unit = _body_rates(owner, model, 1.0, g["adapted_bodies"])
            lam = np.broadcast_to(np.asarray(g["slope"], dtype=float), (n,))
            worst = parameter_rate_scale(model, dt, unit, reference, slope=lam, velocity_noise=scale.velocity_noise,
                                         position_noise=scale.position_noise)
            noise_torque = np.broadcast_to(np.asarray(g["feedback_gain"], dtype=float), (n,)) * scale.noise_floor(lam)
            chi = excitation_ratio(model, noise_torque, reference)
            g["parameter_adaptation_rate"] = unit * np.minimum(1.0, chi ** 2) * (share * eta / worst) \
                if worst > 0 else 0.0
        if robust:
            if "friction_velocity" not in gains:
                g["friction_velocity"] = friction_velocity_default(scale)
            check_rates("robust_adaptive", scale, {**scaled, **g, "bound_adaptation_rate": 0.0})
    if np.any(np.asarray(g["observer_bandwidth"], dtype=float) > 0) and g["nominal_inertia"] is None \
            and scaling != "none":
        g["nominal_inertia"] = scale.max_inertia  # J_n = max M_ii(q) over the reference, as for adrc
    common = dict(adapted_bodies=g["adapted_bodies"], observer_bandwidth=g["observer_bandwidth"],
                  nominal_inertia=g["nominal_inertia"])
    if name == "passivity_adaptive":
        return _in_use(PassivityAdaptiveController(n, dt, model, g["slope"], g["feedback_gain"],
                                                   g["parameter_adaptation_rate"], **common), g)
    from ..terms import FunnelBoundary

    compensation = _check_compensation(name, g["compensation"])
    friction = FrictionCompensator(n, g["friction_adaptation_rate"], g["friction_leakage"], g["stribeck_velocity"],
                                   g["friction_initial"], velocity=g["friction_velocity"]) \
        if "friction" in compensation else None
    deadzone = DeadzoneInverse(n, g["deadzone_adaptation_rate"], g["deadzone_leakage"], g["deadzone_initial_right"],
                               g["deadzone_initial_left"]) if "deadzone" in compensation else None
    boundary = FunnelBoundary(n, g["funnel_final"], g["funnel_decay_rate"], g["funnel_initial"])
    funnel = FunnelCompensator(n, boundary, g["funnel_adaptation_rate"], g["funnel_leakage"],
                               g["funnel_initial_gain"], gap_floor=g["funnel_gap_floor"])
    return _in_use(PassivityRobustAdaptiveController(n, dt, model, g["slope"], g["feedback_gain"],
                                                     g["parameter_adaptation_rate"], funnel=funnel,
                                                     friction=friction, deadzone=deadzone, **common), g)
