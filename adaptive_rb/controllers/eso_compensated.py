"""ESO-based ADRC composed with the paper's friction and deadzone terms, in desired-compensation form, and
optionally its robust part (the ``funnel`` term, :mod:`._eso_funnel`).

The registry name is ``eso_compensated``; :func:`adaptive_rb.controllers.make_controller` builds it through
:func:`adaptive_rb.controllers._baselines.build_baseline`, which resolves the nominal inertia as for ``adrc``
and hands the remaining model-scaled defaults to :func:`eso_compensated_gains`.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._jit import law
from .._validate import per_joint
from ..reference import Reference
from ..scaling import DEADZONE_CAP
from ..terms._common import box_step, leaky_rate, upper_limit
from ..terms.deadzone import deadzone_command, deadzone_side
from ..terms.friction import friction_regressor, friction_torque
from ..terms.sliding import Sliding, sliding_errors
from ._eso_funnel import FUNNEL_KEYS, check_funnel_keys, check_uncertainty, funnel_defaults, funnel_part
from ._inputs import check_batch, check_rows, frozen, read_inputs, stack_parameters
from .adrc import adrc_command, observer_settings, observer_step
from .dob import DOB_CONTROL_RATIO

__all__ = ["ESOCompensatedController", "FunnelState", "ESO_TERMS", "ESO_DEFAULT_TERMS", "STRIBECK_TERMS", "stribeck_damping",
           "ESO_COMPENSATED_DEFAULTS", "ESO_COMPENSATED_INFO", "eso_compensated_gains", "stribeck_observer_torque",
           "STRIBECK_SLOPE", "ADAPTATION_RATIO", "LEAKAGE_RATIO", "DAMPING_RATIO"]

#: The terms this controller may compose with its ESO core (an allow-list; any subset, in any order, with at
#: most one of the two Stribeck terms); ``funnel`` is the paper's robust part on ADRC's tracking variable.
ESO_TERMS = ("friction", "deadzone", "stribeck", "stribeck_observer", "funnel")
#: The default composition: the datasheet friction and deadzone in desired-compensation form and the linear
#: Stribeck damping term.
ESO_DEFAULT_TERMS = ("friction", "deadzone", "stribeck")
#: The two Stribeck terms; they compensate the same slope, so a composition takes at most one.
STRIBECK_TERMS = ("stribeck", "stribeck_observer")

#: max over v of −d/dv [e^(−(v/v_s)²)] · v_s = √(2/e) ≈ 0.858, at v = v_s/√2: the Tustin curve's steepest
#: negative slope is STRIBECK_SLOPE (F_s − F_c)/v_s − F_v.
STRIBECK_SLOPE = math.sqrt(2.0 / math.e)

#: Default adaptation bandwidth of all the estimates of a joint together, as a fraction of ω_c.
ADAPTATION_RATIO = 0.05
#: Default leakage σ_j = LEAKAGE_RATIO ψ̄_j² of each estimate (a relative bias of about 1 %).
LEAKAGE_RATIO = 0.01
#: Default cap of the Stribeck damping term: k_s ≤ DAMPING_RATIO J_n / T.
DAMPING_RATIO = 0.25

#: Fixed defaults (no model); None: model-scaled (:func:`eso_compensated_gains`), or from T for the bandwidths.
ESO_COMPENSATED_DEFAULTS: dict[str, Any] = {
    "nominal_inertia": 1.0, "control_bandwidth": None, "observer_bandwidth": None, "terms": ESO_DEFAULT_TERMS,
    "stribeck_velocity": 0.01, "friction_stribeck_min": None, "friction_initial": 0.0, "friction_rate": 0.0,
    "friction_leakage": None,
    "friction_damping_limit": None, "deadzone_rate": 0.0, "deadzone_initial_right": 0.0,
    "deadzone_initial_left": 0.0, "deadzone_limit": None,
    **{key: None for key in FUNNEL_KEYS},
}

#: key -> (unit, meaning) of the keys no other controller has.
ESO_COMPENSATED_INFO: dict[str, tuple[str, str]] = {
    "terms": ("-", f"the terms composed with the ESO core: a subset of {ESO_TERMS} (at most one of "
                   f"{STRIBECK_TERMS})"),
    "friction_stribeck_min": ("m/s or rad/s", "v_s,min: the smallest Stribeck velocity the Stribeck terms are "
                                                 "sized for (None: stribeck_velocity)"),
    "friction_rate": ("1/s per regressor unit²", "Γ_f of the observer-driven friction update θ̂̇_f = Γ_f (φ_f r − σ_f θ̂_f) "
                                                 "(length 3 or (n, 3); 0, the default: fixed at friction_initial)"),
    "friction_damping_limit": ("N·s/m or N·m·s/rad", "k̄_s: the cap of the Stribeck damping gain k_s (None: 0.25 J_n/T)"),
    "deadzone_rate": ("1/s", "[γ_r, γ_l] of the observer-driven width update (0, the default: fixed widths)"),
    "funnel_friction_uncertainty": ("1", "u in [0, 1): the plant's F_c, F_s within (1 ± u) of friction_initial's; "
                                         "the default ε_∞ holds the jump of a reversal at that corner (None: 0.4; "
                                         "refused with funnel_final given)"),
}


@law
def stribeck_damping(th0, th1, th2, inv_vs, loop_damping, limit):
    """k_s = min(k̄_s, max(0, STRIBECK_SLOPE (F̂_s − F̂_c)/v_s − F̂_v − 2 ω_c J_n)): the damping the loop lacks at the
    steepest Stribeck slope of θ̂_f = (``th0``, ``th1``, ``th2``) (the class Notes), N·s/m or N·m·s/rad;
    ``inv_vs`` = 1/v_s, ``loop_damping`` = 2 ω_c J_n, ``limit`` = k̄_s."""
    slope = STRIBECK_SLOPE * (th1 - th0) * inv_vs - th2
    return np.minimum(np.maximum(slope - loop_damping, 0.0), limit)


def _column(value, n: int, cols: int, owner: str, rule: str) -> np.ndarray:
    return per_joint(owner, value, n, rule=rule, columns=cols)


class ESOCompensatedController:
    """Linear ADRC plus desired-compensation friction and deadzone feed-forward and a Stribeck damping term.

    Parameters
    ----------
    n_joints : int
    dt : float
        Control period T, s.
    nominal_inertia : float or ndarray, shape (n,)
        J_n > 0, kg or kg·m²; b_0 = 1/J_n.
    control_bandwidth, observer_bandwidth : float or ndarray, shape (n,), optional
        ω_c (ω_c T ≤ 0.25, default 0.05/T) and ω_o (ω_o T ≤ 1, default 0.25/T), rad/s, as for
        :class:`~adaptive_rb.controllers.adrc.ADRCController`.
    terms : sequence of str
        A subset of :data:`ESO_TERMS`: ``"friction"`` (F̂_f at q̇_d), ``"deadzone"`` (D̂⁻¹ on the side of the
        desired demand), ``"stribeck"`` (the linear damping term; its slope comes from θ̂_f) or
        ``"stribeck_observer"`` (the Stribeck curve's difference between ẑ_2 and q̇_d), ``"funnel"`` (the paper's
        robust part on ADRC's tracking variable s, :mod:`._eso_funnel`). Empty: ADRC bit for bit. Default
        :data:`ESO_DEFAULT_TERMS`.
    stribeck_velocity : float or ndarray, shape (n,)
        v_s > 0 of the friction regressor, m/s or rad/s (known, not adapted).
    friction_stribeck_min : float or ndarray, shape (n,), optional
        v_s,min > 0, m/s or rad/s: the Stribeck velocity the two Stribeck terms are sized for (the datasheet's
        smallest, so the term covers the steepest slope 0.858 (F_s − F_c)/v_s,min); default
        ``stribeck_velocity``. Must be ≤ ``stribeck_velocity``.
    friction_initial : float or ndarray, shape (3,) or (n, 3)
        θ̂_f(0) = [F̂_c, F̂_s, F̂_v] ≥ 0 (N or N·m, N or N·m, N·s/m or N·m·s/rad).
    friction_rate : float or ndarray, shape (3,) or (n, 3)
        Γ_f ≥ 0 (1/s per regressor unit²: 1/s, 1/s, 1/(s·(m/s)²)); 0 (the default) keeps θ̂_f at its initial
        value.
    friction_leakage : float or ndarray, shape (3,) or (n, 3)
        σ_f ≥ 0, in regressor units².
    friction_damping_limit : float or ndarray, shape (n,)
        k̄_s ≥ 0, N·s/m or N·m·s/rad: the cap of the Stribeck damping gain k_s.
    deadzone_rate : float or ndarray, shape (2,) or (n, 2)
        [γ_r, γ_l] ≥ 0, 1/s (0, the default, keeps the initial widths).
    deadzone_initial_right, deadzone_initial_left : float or ndarray, shape (n,)
        d̂_r(0) ≥ 0 ≥ d̂_l(0), N or N·m.
    deadzone_limit : float or ndarray, shape (2,) or (n, 2)
        [d̄_r, d̄_l] > 0 (inf: none), N or N·m: the projection d̂_r ≤ d̄_r, d̂_l ≥ −d̄_l.
    **funnel
        The ``funnel`` term's keys (:data:`~._eso_funnel.FUNNEL_KEYS`, as robust_adaptive's: ``funnel_final``
        ε_∞, ``funnel_initial`` ε_0 (None: from s(0)), ``funnel_decay_rate``, ``funnel_adaptation_rate``,
        ``funnel_leakage``, ``funnel_initial_gain`` ρ̂(0), ``funnel_gap_floor``, ``funnel_gain_limit`` k̄,
        ``boundary_layer`` δ, ``bound_adaptation_rate``, ``bound_leakage``, ``bound_initial``, ``bound_limit`` K̄,
        ``bound_torque_limit`` L, and ``funnel_friction_uncertainty`` u in [0, 1), the declared relative
        uncertainty of ``friction_initial``'s F_c and F_s that the default ε_∞ was sized for, kept as a record);
        refused unless ``terms`` holds ``"funnel"``, and required when it does (``make_controller`` scales them from
        the model: :func:`~._eso_funnel.funnel_defaults`).

    Notes
    -----
    *Core.* The ESO and the control law of :class:`~adaptive_rb.controllers.adrc.ADRCController` (Gao 2003,
    bandwidth parameterisation; the current discrete ESO of Miklosovic, Radke & Gao 2006), called through the
    same functions (the observer's step :func:`~adaptive_rb.controllers.adrc.eso_update`, ``adrc_command``):

        u_0 = J_n (k_p (q_d − ẑ_1) + k_d (q̇_d − ẑ_2) + q̈_d − ẑ_3),   k_p = ω_c², k_d = 2 ω_c.

    *Desired compensation* (Yao 1997, desired compensation ARC; Hu, Yao & Wang 2011 for the deadzone): the
    friction feed-forward is the paper's F̂_f = θ̂_fᵀ φ_f (eq. 7, :func:`~adaptive_rb.terms.friction.friction_regressor`,
    ``friction_torque``) evaluated at the *reference* velocity q̇_d, and the deadzone inverse
    (:func:`~adaptive_rb.terms.deadzone.deadzone_command`, eqs. 3–4) takes its side p from the sign of the
    desired demand u_ff = J_n (q̈_d − ẑ_3) + F̂_f (the feed-forward and the observer's disturbance estimate,
    without the feedback on the noisy ẑ_1, ẑ_2). Both regressors are exogenous: neither depends on the sign of
    the feedback (the control review's cause of the deadzone law's bias).

    *Indirect adaptation from the observer* (off unless a rate is > 0). The ESO is told only of u_0 + u_s (the feedback and the damping
    term), not of the compensation, so ẑ_3 estimates what the compensation leaves: r = −ẑ_3 / b_0 (N or N·m,
    the sign of a force opposing the command) ≈ F_f(q̇) + τ_dist + D-loss − F̂_f − d̂. The estimates follow the
    gradient of ½ r² with the regressors (a prediction-error law, Slotine & Li's composite/indirect form):

        θ̂̇_f = Γ_f ⊙ (φ_f(q̇_d) r − σ_f ⊙ θ̂_f),   θ̂_f ≥ 0
        d̂̇_r = γ_r (p r − σ d̂_r),  d̂̇_l = γ_l ((1 − p) r − σ d̂_l),   0 ≤ d̂_r ≤ d̄_r, −d̄_l ≤ d̂_l ≤ 0

    (σ-modified rates :func:`~adaptive_rb.terms._common.leaky_rate`, Euler step and box projection
    ``box_step``). The ESO keeps rejecting whatever the terms miss, so the terms only move the work from the
    observer's lag to a feed-forward that is on time at each reversal. The residual holds gravity, the
    disturbance and the deadzone as well as friction, and sgn(q̇_d) is both the Coulomb column and (almost
    always) the deadzone side: measured at Σ Γ ψ̄² = 0.05 ω_c per joint, the friction estimates fit the
    two-link arm's gravity and the XY deadzone widths took its friction (docs/eso_compensated.md), hence the
    default rates of 0 (datasheet compensation).

    *Stribeck damping* (observer-aware friction term). The Tustin curve's negative slope near zero speed,
    up to STRIBECK_SLOPE (F_s − F_c)/v_s − F_v, is negative damping; ADRC loses once it exceeds the loop's
    damping 2 ω_c J_n (docs/eso_compensated.md). The term adds, on the observer's velocity ẑ_2, the damping the
    loop lacks at the estimated steepest slope (the first-order correction of F̂_f from q̇_d to ẑ_2 where the
    slope is steepest, less what the PD already damps):

        u_s = −k_s (ẑ_2 − q̇_d),   k_s = min(k̄_s, max(0, STRIBECK_SLOPE (F̂_s − F̂_c)/v_s − F̂_v − 2 ω_c J_n)),

    and the ESO is told of it (else ẑ_3 would cancel it within ω_o). Smooth in ẑ_2 (no sgn at the estimated
    velocity); k̄_s = 0.25 J_n/T by default keeps the added velocity loop at k_s T/J_n ≤ 0.25.

    *Observer-velocity Stribeck compensation* (``"stribeck_observer"``): the Stribeck part of the friction model
    at the observer's velocity ẑ_2 instead of at q̇_d, oriented by the reference's direction,

        u_s = sgn(q̇_d) (F̂_s − F̂_c) (e^(−(ẑ_2/v_s,min)²) − e^(−(q̇_d/v_s,min)²)),

    the friction observer of Canudas de Wit, Olsson, Åström & Lischinsky (1995) reduced to the Stribeck
    curve and built on the ESO's velocity (the ESO-based friction compensation direction of the control
    review, §2): when the joint lags the reference (|ẑ_2| < |q̇_d|, the stick phase of a stick–slip cycle) it
    adds the static friction the feed-forward at q̇_d left out, and its slope in ẑ_2 cancels the curve's
    negative slope wherever the joint moves with the reference. It is even in ẑ_2 (continuous through ẑ_2 = 0:
    no sgn at the estimated velocity), bounded by F̂_s − F̂_c, and zero when ẑ_2 = q̇_d; the ESO is told of it,
    as of the damping term.

    *Robust part* (``"funnel"``, :mod:`._eso_funnel`): ADRC's feedback is −Γ s with s = ė + (ω_c/2) e on the
    observer's states (e = ẑ_1 − q_d, ė = ẑ_2 − q̇_d) and Γ = 2 ω_c J_n, so the paper's robust terms act on that s:
    u_r = −min(K̂·φ, L) tanh(s/δ) − min(ρ̂/(F(t) − |s|), k̄) s (eqs. 25, 35–37, 42, local regressor), with the run-time
    bounds L and k̄ of robust_adaptive's scaling (the loop's total slope at the centre ≤ 0.75 m/T). The ESO is
    told of u_r. Diagnostics add ``s``, ``funnel_boundary``, ``outside_funnel``, ``outside_count``,
    ``funnel_gain``, ``u_bound``, ``u_funnel``; :attr:`state` holds K̂, ρ̂ and the outside count.

    u = u_0 + u_s + u_r + F̂_f + (D̂⁻¹(u_ff) − u_ff). ``update`` accepts ``(n,)`` or ``(B, n)`` inputs. Diagnostics
    ``e``, ``z1``, ``z2``, ``z3``, ``disturbance_estimate`` (r), ``friction_torque`` (F̂_f),
    ``friction_coulomb``, ``friction_static``, ``friction_viscous`` (θ̂_f), ``stribeck_damping`` (k_s),
    ``deadzone_right``, ``deadzone_left``, ``u``.
    """

    _owner = "ESOCompensatedController"
    _rows: int | None = None  # a stacked controller's rows (:meth:`stacked`)
    #: The parameters a stacked controller holds per row, and the settings its controllers share.
    _STACKED = ("nominal_inertia", "control_bandwidth", "observer_bandwidth", "_b0", "_L", "_kp", "_kd",
                "stribeck_velocity", "friction_stribeck_min", "friction_initial", "friction_rate", "friction_leakage",
                "friction_damping_limit", "deadzone_rate", "deadzone_initial_right", "deadzone_initial_left",
                "deadzone_limit", "_loop_damping", "_inv_vs", "_inv_vs_design", "_f_leak", "_dz_leak", "_dz_lower",
                "_dz_upper")
    _SHARED = ("terms", "_friction", "_deadzone", "_stribeck", "_stribeck_observer", "_robust", "robust") + \
        tuple(FUNNEL_KEYS)

    def __init__(self, n_joints: int, dt: float, nominal_inertia: ArrayLike,
                 control_bandwidth: ArrayLike | None = None, observer_bandwidth: ArrayLike | None = None,
                 terms=ESO_DEFAULT_TERMS, stribeck_velocity: ArrayLike = 0.01,
                 friction_stribeck_min: ArrayLike | None = None, friction_initial: ArrayLike = 0.0,
                 friction_rate: ArrayLike = 0.0, friction_leakage: ArrayLike = 0.0,
                 friction_damping_limit: ArrayLike = 0.0, deadzone_rate: ArrayLike = 0.0,
                 deadzone_initial_right: ArrayLike = 0.0, deadzone_initial_left: ArrayLike = 0.0,
                 deadzone_limit: ArrayLike = np.inf, **funnel: Any):
        owner = self._owner
        n, T = observer_settings(self, owner, n_joints, dt, nominal_inertia, control_bandwidth, observer_bandwidth)
        self.terms = check_terms(f"{owner}.terms", terms)
        self.stribeck_velocity = per_joint(f"{owner}.stribeck_velocity", stribeck_velocity, n, rule="> 0")
        design = self.stribeck_velocity if friction_stribeck_min is None else friction_stribeck_min
        self.friction_stribeck_min = per_joint(f"{owner}.friction_stribeck_min", design, n, rule="> 0")
        if np.any(self.friction_stribeck_min > self.stribeck_velocity):
            raise ValueError(f"{owner}.friction_stribeck_min must be <= stribeck_velocity "
                             f"({self.stribeck_velocity.tolist()}); got {self.friction_stribeck_min.tolist()}")
        self.friction_initial = _column(friction_initial, n, 3, f"{owner}.friction_initial", ">= 0")
        self.friction_rate = _column(friction_rate, n, 3, f"{owner}.friction_rate", ">= 0")
        self.friction_leakage = _column(friction_leakage, n, 3, f"{owner}.friction_leakage", ">= 0")
        self.friction_damping_limit = per_joint(f"{owner}.friction_damping_limit", friction_damping_limit, n,
                                                rule=">= 0")
        self.deadzone_rate = _column(deadzone_rate, n, 2, f"{owner}.deadzone_rate", ">= 0")
        self.deadzone_initial_right = per_joint(f"{owner}.deadzone_initial_right", deadzone_initial_right, n,
                                                rule=">= 0")
        self.deadzone_initial_left = per_joint(f"{owner}.deadzone_initial_left", deadzone_initial_left, n,
                                               rule="<= 0")
        self.deadzone_limit = upper_limit(f"{owner}.deadzone_limit", deadzone_limit, n, columns=2)
        for side, col, init in (("right", 0, self.deadzone_initial_right), ("left", 1, -self.deadzone_initial_left)):
            if np.any(init > self.deadzone_limit[:, col]):
                i = int(np.argmax(init - self.deadzone_limit[:, col]))
                raise ValueError(f"{owner}.deadzone_initial_{side} must be within deadzone_limit; got "
                                 f"|{init[i]:.6g}| > {self.deadzone_limit[i, col]:.6g} at joint {i}")
        self._loop_damping = self._kd * self.nominal_inertia  # 2 ω_c J_n, N·s/m
        self._inv_vs = 1.0 / self.stribeck_velocity
        self._inv_vs_design = 1.0 / self.friction_stribeck_min
        self._f_leak = self.friction_rate * self.friction_leakage
        self._dz_leak = self.deadzone_rate * LEAKAGE_RATIO  # the deadzone regressor p is 0 or 1: ψ̄ = 1
        self._dz_lower = np.stack([np.zeros(n), -self.deadzone_limit[:, 1]], axis=-1)
        self._dz_upper = np.stack([self.deadzone_limit[:, 0], np.zeros(n)], axis=-1)
        self._friction, self._deadzone = "friction" in self.terms, "deadzone" in self.terms
        self._stribeck = "stribeck" in self.terms
        self._stribeck_observer = "stribeck_observer" in self.terms
        unknown = sorted(set(funnel) - set(FUNNEL_KEYS))
        if unknown:
            raise TypeError(f"{owner} got unexpected keyword argument(s) {unknown}; the 'funnel' term's keys are "
                            f"{FUNNEL_KEYS}")
        self._robust = "funnel" in self.terms
        check_funnel_keys(owner, funnel, self._robust, self.terms)
        #: The ``funnel`` term (None when ``terms`` does not hold it): the bound and funnel terms on s.
        self.robust = funnel_part(owner, n, self.control_bandwidth, funnel) if self._robust else None
        for key in FUNNEL_KEYS:  # the resolved gains, None when the term is off
            setattr(self, key, funnel.get(key) if self._robust else None)
        if self._robust:
            self.funnel_final, self.funnel_initial_gain = self.robust.funnel.boundary.final, \
                self.robust.funnel.initial_gain
            if funnel.get("funnel_friction_uncertainty") is not None:
                self.funnel_friction_uncertainty = check_uncertainty(owner, funnel["funnel_friction_uncertainty"], n)
        self.reset()

    @classmethod
    def stackable(cls, controllers) -> bool:
        """Whether :meth:`stacked` takes ``controllers``: the same ``terms``, without the ``funnel`` term (whose
        ε_0 and estimates are the term's own objects)."""
        ctrls = list(controllers)
        return bool(ctrls) and all(type(c) is cls and not c._robust and c.terms == ctrls[0].terms for c in ctrls)

    @classmethod
    def stacked(cls, controllers, runs) -> "ESOCompensatedController":
        """One controller over the rows of several: controller i's gains and estimates' settings on ``runs[i]``
        consecutive rows.

        Parameters
        ----------
        controllers : sequence of ESOCompensatedController
            Same ``n_joints``, ``dt`` and ``terms``, none with the ``funnel`` term (:meth:`stackable`).
        runs : sequence of int
            Rows per controller.

        Returns
        -------
        ESOCompensatedController
            Reset to ``batch=sum(runs)`` (its only batch size); its parameters have shape (rows, n), (rows, n, 2)
            or (rows, n, 3), and its commands on controller i's rows are those controller i computes there.

        Raises
        ------
        ValueError
            Controllers that are not :meth:`stackable`, or as :func:`~adaptive_rb.controllers._inputs.stack_parameters`.
        """
        ctrls = list(controllers)
        if ctrls and not cls.stackable([c for c in ctrls if type(c) is cls]):
            terms = sorted({tuple(c.terms) for c in ctrls if type(c) is cls})
            raise ValueError(f"{cls._owner}.stacked: every controller must have the same terms and none the 'funnel' "
                             f"term; got terms {terms}")
        return stack_parameters(cls, ctrls, runs, cls._STACKED, cls._SHARED)

    @property
    def observer_gains(self) -> np.ndarray:
        """L = [l_1, l_2, l_3] per joint, shape (n, 3) (:func:`~adaptive_rb.controllers.adrc.eso_gains`; (rows, n,
        3) when stacked)."""
        return self._L

    def reset(self, batch: int | None = None) -> None:
        """Back to ẑ = [q, 0, 0] at the next update and the initial estimates; ``batch=B`` fixes the batch size."""
        b = check_batch(self._owner, batch)
        check_rows(self._owner, self._rows, b)
        self._shape = None if b is None else b + (self.n_joints,)
        self._z: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # ẑ_(k−1)
        self._u_told: np.ndarray | None = None  # u_0 + u_s at k − 1, what the observer was told of
        self._theta: np.ndarray | None = None
        self._dz: np.ndarray | None = None
        self._K: np.ndarray | None = None  # K̂ (…, n, 4) and ρ̂ (…, n) of the funnel term
        self._rho: np.ndarray | None = None
        self._count: np.ndarray | None = None  # control steps outside F(t), per joint
        self._funnel = None  # the funnel compensator with ε_0 resolved at the first update
        self._diag: dict[str, np.ndarray] = {}

    def update(self, t: float, q: np.ndarray, v: np.ndarray, ref: Reference) -> np.ndarray:
        """The command u, shape like ``q``, N or N·m (``v`` is checked but not used)."""
        q, v, q_d, v_d, a_d = read_inputs(self._owner, self.n_joints, self._shape, t, q, v, ref)
        self._shape = q.shape
        if self._theta is None:  # (…, n, 3) and (…, n, 2): per joint, or per row and joint when stacked
            self._theta = np.broadcast_to(self.friction_initial, q.shape + (3,)).copy()
            d0 = np.stack([self.deadzone_initial_right, self.deadzone_initial_left], axis=-1)
            self._dz = np.broadcast_to(d0, q.shape + (2,)).copy()
        theta, dz = self._theta, self._dz
        z1, z2, z3 = observer_step(self, q)
        b0, Jn = self._b0, self.nominal_inertia
        u0 = adrc_command(q_d, v_d, a_d, z1, z2, z3, self._kp, self._kd, b0)
        r = -z3 / b0  # what the compensation leaves, as a force opposing the command
        v_d = np.broadcast_to(v_d, q.shape)
        zero = np.zeros(q.shape)
        f_hat, k_s, u_s, u_dz = zero, zero, zero, zero
        if self._friction:
            phi = np.stack(friction_regressor.py_func(v_d, self._inv_vs), axis=-1)
            f_hat = friction_torque.py_func(theta[..., 0], theta[..., 1], theta[..., 2], phi[..., 0], phi[..., 1],
                                            phi[..., 2])
        if self._stribeck:  # the damping the loop lacks at the estimated steepest Stribeck slope, on ẑ_2
            k_s = stribeck_damping.py_func(theta[..., 0], theta[..., 1], theta[..., 2], self._inv_vs_design,
                                           self._loop_damping, self.friction_damping_limit)
            u_s = -k_s * (z2 - v_d)
        if self._stribeck_observer:  # the Stribeck curve at ẑ_2 less at q̇_d, in the reference's direction
            u_s = stribeck_observer_torque.py_func(theta[..., 1] - theta[..., 0], z2, v_d, self._inv_vs_design)
        if self._deadzone:
            u_ff = Jn * (a_d - z3) + f_hat
            u_dz = deadzone_command.py_func(u_ff, dz[..., 0], dz[..., 1]) - u_ff
            side = deadzone_side.py_func(u_ff)
        u_r = zero
        if self._robust:  # the paper's robust part on s = ė + Λ e of the observer's states (module _eso_funnel)
            sig, phi_K, gap, u_b, u_u = self._robust_torques(t, z1, z2, q_d, v_d, a_d)
            u_r = u_b + u_u
        u = u0 + u_s + u_r + f_hat + u_dz
        T = self.dt
        self._z, self._u_told = (z1, z2, z3), u0 + u_s + u_r
        if self._friction:
            rate = leaky_rate.py_func(phi * r[..., None], theta, self.friction_rate, self._f_leak)
            self._theta = box_step.py_func(theta, rate, T, 0.0, np.inf)
        if self._deadzone:
            drive = np.stack([side * r, (1.0 - side) * r], axis=-1)
            rate = leaky_rate.py_func(drive, dz, self.deadzone_rate, self._dz_leak)
            self._dz = box_step.py_func(dz, rate, T, self._dz_lower, self._dz_upper)
        self._diag = {"e": q - q_d, "z1": z1, "z2": z2, "z3": z3, "disturbance_estimate": r, "friction_torque": f_hat,
                      "friction_coulomb": theta[..., 0], "friction_static": theta[..., 1],
                      "friction_viscous": theta[..., 2], "stribeck_damping": k_s, "deadzone_right": dz[..., 0],
                      "deadzone_left": dz[..., 1], "u": u}
        if self._robust:
            outside = gap[1] * 1.0
            self._diag.update({"s": sig.s, "funnel_boundary": self._funnel.boundary(t), "outside_funnel": outside,
                               "outside_count": self._count + gap[1], "funnel_gain": self._rho,
                               "u_bound": u_b, "u_funnel": u_u})
            bounds, fun = self.robust.bounds, self._funnel
            self._K = bounds.step(self._K, sig, phi_K, T)
            self._rho = fun.project(self._rho + T * fun.derivative(self._rho, sig, gap))
            self._count = self._count + gap[1]
        return u

    def _robust_torques(self, t, z1, z2, q_d, v_d, a_d):
        """(Sliding, φ, gap, −min(K̂·φ, L) tanh(s/δ), −min(ρ̂/(F − |s|), k̄) s) of the funnel term at this step; the
        first update after a reset chooses ε_0 from s(0) (when not given) and starts K̂, ρ̂ and the count."""
        part = self.robust
        sig = Sliding(t, *sliding_errors.py_func(z1, z2, q_d, v_d, a_d, part.slope), z2, v_d)
        if self._funnel is None:
            batch = z1.shape[:-1]
            self._funnel = part.funnel.resolve(sig.s)
            if part.funnel.boundary.resolved and np.any(np.abs(sig.s) >= self._funnel.boundary(t)):
                joints = sorted(set(np.nonzero(np.abs(sig.s) >= self._funnel.boundary(t))[-1].tolist()))
                warnings.warn(f"{self._owner}: |s(0)| >= F(0) at joint(s) {joints} (t = {t:.6g} s): those joints "
                              f"start outside the funnel", RuntimeWarning, stacklevel=3)
            self._K, self._rho = part.bounds.initial(batch), part.funnel.initial(batch)
            self._count = np.zeros(z1.shape, dtype=np.int64)
        phi = part.bounds.regressor_of(sig)
        gap = self._funnel.gap(sig)
        return sig, phi, gap, part.bounds.torque(self._K, sig, phi), self._funnel.torque(self._rho, sig, gap)

    @property
    def diagnostics(self) -> dict[str, np.ndarray]:
        return self._diag

    @property
    def state(self) -> FunnelState | None:
        """The ``funnel`` term's estimates and outside count (a frozen snapshot; None without the term).

        Before the first update after a reset: K̂(0), ρ̂(0) and a zero count (shape (n,) unbatched)."""
        if self.robust is None:
            return None
        if self._K is None:
            n = self.n_joints
            shape = () if self._shape is None else self._shape[:-1]
            return FunnelState(frozen(self.robust.bounds.initial(shape)), frozen(self.robust.funnel.initial(shape)),
                               frozen(np.zeros(shape + (n,), dtype=np.int64)))
        return FunnelState(frozen(self._K), frozen(self._rho), frozen(self._count))


@dataclass(frozen=True)
class FunnelState:
    """Snapshot of the ``funnel`` term of :class:`ESOCompensatedController` (read-only arrays).

    Attributes
    ----------
    bound_estimate : ndarray, shape (..., n, 4)
        K̂.
    funnel_gain : ndarray, shape (..., n)
        ρ̂, N or N·m.
    outside_count : ndarray of int, shape (..., n)
        Control steps each joint spent outside F(t) (what the batch reports as funnel violations).
    """

    bound_estimate: np.ndarray
    funnel_gain: np.ndarray
    outside_count: np.ndarray


@law
def stribeck_observer_torque(span, z2, v_d, inv_vs):
    """u_s = sgn(q̇_d) (F̂_s − F̂_c) (e^(−(ẑ_2/v_s)²) − e^(−(q̇_d/v_s)²)), N or N·m, shape of the broadcast inputs.

    ``span`` is F̂_s − F̂_c (N or N·m), ``z2`` the observer's velocity ẑ_2, ``v_d`` q̇_d (m/s or rad/s), ``inv_vs``
    1/v_s,min (the class Notes, *Observer-velocity Stribeck compensation*).
    """
    x, y = z2 * inv_vs, v_d * inv_vs
    return np.sign(v_d) * span * (np.exp(-x * x) - np.exp(-y * y))


def check_terms(owner: str, value) -> tuple[str, ...]:
    """``value`` as a tuple of :data:`ESO_TERMS` (a string is one term; at most one of :data:`STRIBECK_TERMS`);
    refused with owner, rule and value."""
    items = (value,) if isinstance(value, str) else tuple(value)
    if "eso" in items:
        raise ValueError(f"{owner}: 'eso' is this controller's core (ADRC's observer and law, always on); list only "
                         f"the terms composed with it, a subset of {ESO_TERMS}; got {value!r}")
    bad = [item for item in items if item not in ESO_TERMS]
    if bad or len(set(items)) != len(items):
        raise ValueError(f"{owner} must be a subset of {ESO_TERMS} without repeats; got {value!r}")
    if sum(item in STRIBECK_TERMS for item in items) > 1:
        raise ValueError(f"{owner} may hold at most one of {STRIBECK_TERMS} (they compensate the same slope); "
                         f"got {value!r}")
    return items


def eso_compensated_gains(g: dict[str, Any], n: int, dt: float, scale) -> dict[str, Any]:
    """Fill the model-scaled defaults (the None entries) of an ``eso_compensated`` table.

    Parameters
    ----------
    g : dict
        The table with ``nominal_inertia`` resolved (J_n, shape (n,)).
    n : int
    dt : float
        T, s.
    scale : ModelScale or None
        :func:`adaptive_rb.scaling.model_scale` of the robot (with the reference when one is given); None: no
        model (v̄ = 1 and no effort limit).

    Returns
    -------
    dict
        ``g`` with every None default resolved.

    Notes
    -----
    θ̂_f(0) stays 0 (a fixed default, not the URDF's ``<dynamics friction damping>``: a 1 N·m URDF friction fed
    forward at q̇_d on a 1.3e-4 kg·m² joint whose plant has none gave 0.26 rad RMS against ADRC's 5e-6 rad), so
    the defaults are ADRC until a table gives the datasheet friction and deadzone; the leakage
    σ_j = LEAKAGE_RATIO ψ̄_j² with ψ̄ = [1, 1, v̄] (v̄ the reference's largest |q̇_d|, else min(velocity limit, 1));
    k̄_s = DAMPING_RATIO J_n / T; d̄ = DEADZONE_CAP τ_max (inf without an effort limit). The adaptation rates default
    to 0 (fixed, datasheet compensation): adapted from the observer's residual, the friction and deadzone
    estimates also fit gravity and the disturbance (module docs, docs/eso_compensated.md); a rate such as
    Γ_f,j = ADAPTATION_RATIO ω_c / (4 ψ̄_j²) turns the adaptation on.
    """
    g = dict(g)
    T = float(dt)
    Jn = np.broadcast_to(np.asarray(g["nominal_inertia"], dtype=float), (n,))
    if scale is not None:
        vbar, effort = scale.speed_scale(), np.asarray(scale.effort, dtype=float)
    else:
        vbar, effort = np.ones(n), np.full(n, np.inf)
    psi = np.stack([np.ones(n), np.ones(n), vbar], axis=-1)
    if g.get("friction_leakage") is None:
        g["friction_leakage"] = LEAKAGE_RATIO * psi ** 2
    if g.get("friction_damping_limit") is None:
        g["friction_damping_limit"] = DAMPING_RATIO * Jn / T
    if g.get("deadzone_limit") is None:
        g["deadzone_limit"] = np.repeat((DEADZONE_CAP * effort)[:, None], 2, axis=1)
    terms = check_terms(f"{ESOCompensatedController._owner}.terms", g.get("terms", ESO_DEFAULT_TERMS))
    if "funnel" in terms:
        if g.get("control_bandwidth") is None:
            g["control_bandwidth"] = DOB_CONTROL_RATIO / T
        g = funnel_defaults("eso_compensated", g, n, T, scale)
    else:
        g = {key: value for key, value in g.items() if key not in FUNNEL_KEYS or value is not None}
    return g

