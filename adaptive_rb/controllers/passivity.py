"""Slotine–Li passivity-based adaptive control on Pinocchio's regressor, with physically consistent
(log-det Bregman) natural adaptation of the inertial parameters.

    u_d = Y(q, q̇, q̇_r, q̈_r) θ̂ + diag(armature) q̈_r − K_D s [+ F̂_f − u_u] [− J_n ẑ_3],   u = D̂⁻¹(u_d)

with the framework's s = ė + Λ e, e = q − q_d, q̇_r = q̇_d − Λ e, q̈_r = q̈_d − Λ ė.
``passivity_adaptive`` is the law alone; ``passivity_robust_adaptive`` adds the paper's per-joint
friction compensator, deadzone inverse and funnel term (:mod:`adaptive_rb.terms`); either may add the extended
state observer of the model's residual (``observer_bandwidth`` > 0, :class:`PassivityAdaptiveController` Notes).

Notes
-----
*Why it works.* With the plant M q̈ + C(q, q̇) q̇ + G = u (friction compensated exactly) and
Y θ = M q̈_r + C q̇_r + G (:func:`adaptive_rb.regressor.reference_regressor`),
M ṡ = Y θ̃ − K_D s − C s with θ̃ = θ̂ − θ. Take

    V = ½ sᵀ M s + Σ_b D_ψ(π_b ‖ π̂_b) / γ_b,   ψ(π) = −log det J(π)

(J the 4 × 4 pseudo-inertia, D_ψ its Bregman divergence,
:func:`adaptive_rb.regressor.log_det_divergence`). The natural adaptation
π̂̇_b = −γ_b (∇²ψ(π̂_b))⁻¹ Y_bᵀ s (Lee, Wensing & Park 2018) gives
d/dt D_ψ(π_b ‖ π̂_b) / γ_b = −θ̃_bᵀ Y_bᵀ s, which cancels sᵀ Y θ̃, so that V̇ = −sᵀ K_D s + ½ sᵀ (Ṁ − 2C) s = −sᵀ K_D s: the skew
symmetry of Ṁ − 2C is what cancels the Coriolis term (``tests/test_passivity.py`` checks V(t)
along a run, and that it fails with Cᵀ in the plant).

*Choice of adaptation.* In the pseudo-inertia the law reads d/dt Ĵ⁻¹ = γ X(Y_bᵀ s)
(X: ⟨X, J(π)⟩ = gᵀπ), so the estimate is a Riemannian gradient flow on the cone J ≻ 0: it never
leaves the physically consistent set (m > 0, triangle inequalities of the principal moments),
with no projection, and V keeps its form. A Euclidean gradient with projection onto the
consistent set would also keep the estimate consistent, but the projection (in the P⁻¹
metric, onto a spectrahedron) is itself a semidefinite programme per step and the standard
argument that it does not increase V needs P and the set to match. The discrete step is
the mirror-descent step of the same ψ, Ĵ⁻¹_(k+1) = Ĵ⁻¹_k + γ T X(Y_bᵀ s_k), which is the
natural law to first order in T; it is halved (up to 30 times) whenever Ĵ⁻¹_(k+1) would not be
positive definite (``adaptation_halvings`` counts those), so every estimate is consistent.

*Base parameters.* The gradient Yᵀ s has no component along directions that change no torque
(:func:`adaptive_rb.regressor.base_parameters`), but the natural metric can rotate it into
them; ``adapted_bodies`` restricts adaptation to the bodies whose parameters are uncertain (e.g.
the last link carrying an unknown payload, whose 10 parameters are all identifiable when
the rest of the arm is known), the others keep the model's values.
"""
from __future__ import annotations

import math
import warnings
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike

from .._validate import positive_scalar
from ..reference import Reference
import pinocchio as pin

from ..regressor import (N_PARAMS, PSEUDO_INERTIA_DUAL, _workspace, inertial_parameters, is_physically_consistent,
                         pseudo_inertia, reference_regressor)
from ..terms import DeadzoneInverse, Feedback, FrictionCompensator, FunnelCompensator, SlidingSurface
from ..terms import feedback as _fb
from ..terms import sliding as _sl
from . import _fused as _fz
from ._inputs import batch_of, check_batch, frozen, read_inputs

_F8 = np.dtype(np.float64)

try:
    from numba import njit
except ImportError:  # pragma: no cover
    njit = None

__all__ = ["PassivityAdaptiveController", "PassivityRobustAdaptiveController", "natural_step"]

_MAX_HALVINGS = 30


def _natural_step(theta, Jinv, g, rate_dt, S, theta_new, Jinv_new):
    """One mirror step per body: Ĵ⁻¹ += c X(g_b), c = γ_b T, halved until Ĵ⁻¹ stays positive definite.

    theta (nb, 10), Jinv (nb, 4, 4), g (nb, 10) = Y_bᵀ s, rate_dt (nb,), S (16, 10); writes
    theta_new, Jinv_new; returns the number of halvings.
    """
    nb = theta.shape[0]
    halvings = 0
    X = np.empty(16)
    A = np.empty((4, 4))
    L = np.empty((4, 4))
    Li = np.empty((4, 4))
    for b in range(nb):
        c = rate_dt[b]
        if c == 0.0:
            theta_new[b, :] = theta[b, :]
            Jinv_new[b, :, :] = Jinv[b, :, :]
            continue
        for k in range(16):
            acc = 0.0
            for j in range(10):
                acc += S[k, j] * g[b, j]
            X[k] = acc
        ok = False
        for _ in range(_MAX_HALVINGS + 1):
            for i in range(4):
                for j in range(4):
                    A[i, j] = Jinv[b, i, j] + c * X[4 * i + j]
            ok = True
            for j in range(4):  # Cholesky A = L Lᵀ
                d = A[j, j]
                for k in range(j):
                    d -= L[j, k] * L[j, k]
                if not d > 1e-300:
                    ok = False
                    break
                L[j, j] = math.sqrt(d)
                for i in range(j + 1, 4):
                    x = A[i, j]
                    for k in range(j):
                        x -= L[i, k] * L[j, k]
                    L[i, j] = x / L[j, j]
            if ok:
                break
            c *= 0.5
            halvings += 1
        if not ok:  # no step keeps it consistent: keep the estimate
            theta_new[b, :] = theta[b, :]
            Jinv_new[b, :, :] = Jinv[b, :, :]
            continue
        for i in range(4):  # L⁻¹ (lower triangular)
            for j in range(4):
                Li[i, j] = 0.0
        for i in range(4):
            Li[i, i] = 1.0 / L[i, i]
            for j in range(i):
                x = 0.0
                for k in range(j, i):
                    x -= L[i, k] * Li[k, j]
                Li[i, j] = x / L[i, i]
        for i in range(4):
            for j in range(4):
                Jinv_new[b, i, j] = 0.5 * (A[i, j] + A[j, i])
        # J = A⁻¹ = L⁻ᵀ L⁻¹
        for i in range(4):
            for j in range(i, 4):
                x = 0.0
                for k in range(j, 4):
                    x += Li[k, i] * Li[k, j]
                A[i, j] = x
                A[j, i] = x
        tr = A[0, 0] + A[1, 1] + A[2, 2]
        theta_new[b, 0] = A[3, 3]
        theta_new[b, 1] = A[0, 3]
        theta_new[b, 2] = A[1, 3]
        theta_new[b, 3] = A[2, 3]
        theta_new[b, 4] = tr - A[0, 0]
        theta_new[b, 5] = -A[0, 1]
        theta_new[b, 6] = tr - A[1, 1]
        theta_new[b, 7] = -A[0, 2]
        theta_new[b, 8] = -A[1, 2]
        theta_new[b, 9] = tr - A[2, 2]
    return halvings


natural_step = njit(cache=True, nogil=True)(_natural_step) if njit is not None else _natural_step
natural_step.__doc__ = _natural_step.__doc__


def _law_row(t, dt, q, v, q_d, v_d, a_d, Y, theta, Jinv, rate_dt, S, arm, P, flags, span, f_est, dz, rho, count,
             out, theta_new, Jinv_new, f_new, dz_new, rho_new, count_new, g):
    """One plant, after the regressor: u and every next estimate (the terms' laws, as :mod:`._fused` states them).

    Y (n, 10 nb) is the Slotine–Li regressor at this step's q̇_r, q̈_r; ``out`` (N_SIG, n) gets the rows of
    :data:`SIGNALS`. Returns the number of halvings of the natural step.
    """
    n = q.shape[0]
    has_f, f_desired, has_fu, fu_floored, has_dz = flags[3], flags[4], flags[9], flags[10], flags[11]
    p = Y.shape[1]
    for i in range(n):
        e, e_dot, s, v_r, a_r = _sl.sliding_errors(q[i], v[i], q_d[i], v_d[i], a_d[i], P[i, _fz._LAM])
        out[0, i] = e
        out[1, i] = e_dot
        out[2, i] = s
    for j in range(p):
        acc = 0.0
        for i in range(n):
            acc += Y[i, j] * out[2, i]
        g[j // 10, j % 10] = acc
    for i in range(n):
        s = out[2, i]
        abs_s = abs(s)
        a_r = a_d[i] - P[i, _fz._LAM] * out[1, i]
        u_m = arm[i] * a_r
        for j in range(p):
            u_m += Y[i, j] * theta[j // 10, j % 10]
        u_fb = _fb.feedback_torque(s, P[i, _fz._GAIN])
        u_d = u_m + u_fb
        u_f = 0.0
        f_new[i, :] = f_est[i, :]
        if has_f:
            u_f = _fz.friction_row(i, s, v_d[i] if f_desired else v[i], dt, P, f_est, f_new, 0)
            u_d = u_d + u_f
        u_u = 0.0
        F = 0.0
        outside = 0.0
        count_new[i] = count[i]
        rho_new[i] = rho[i]
        if has_fu:
            F, outside, u_u, rho_next = _fz.funnel_row(i, t, s, abs_s, span[i], fu_floored, dt, P, rho[i])
            rho_new[i] = rho_next
            u_d = u_d + u_u
            if outside > 0.0:
                count_new[i] = count[i] + 1
        u = u_d
        dz_new[i, 0] = dz[i, 0]
        dz_new[i, 1] = dz[i, 1]
        dz_new[i, 2] = dz[i, 2]
        if has_dz:
            u = _fz.deadzone_row(i, s, u_d, dt, P, dz, dz_new, 0, 2)
        out[3, i] = F
        out[4, i] = outside
        out[5, i] = u_m
        out[6, i] = u_fb
        out[7, i] = u_f
        out[8, i] = u_u
        out[9, i] = u_d
        out[10, i] = u
    return natural_step(theta, Jinv, g, rate_dt, S, theta_new, Jinv_new)


law_row = njit(cache=True, nogil=True)(_law_row) if njit is not None else None


def _halves(q, v, q_d, v_d, a_d, lam, plus, minus, a_r):
    """(q̇ + q̇_r)/2, (q̇ − q̇_r)/2 and q̈_r for the Slotine–Li regressor (module Notes of adaptive_rb.regressor)."""
    for i in range(q.shape[0]):
        v_r = v_d[i] - lam[i] * (q[i] - q_d[i])
        plus[i] = 0.5 * (v[i] + v_r)
        minus[i] = 0.5 * (v[i] - v_r)
        a_r[i] = a_d[i] - lam[i] * (v[i] - v_d[i])


halves = njit(cache=True, nogil=True)(_halves) if njit is not None else _halves
#: Rows of the fused kernel's signal block.
SIGNALS = ("e", "e_dot", "s", "funnel_boundary", "outside_funnel", "u_model", "u_feedback", "u_friction", "u_funnel",
           "u_d", "u")


def _body_rates(owner: str, robot, rate: ArrayLike, adapted_bodies) -> np.ndarray:
    nb = robot.model.njoints - 1
    names = [robot.model.names[i] for i in range(1, robot.model.njoints)]
    gamma = np.array(rate, dtype=float)
    if gamma.ndim == 0:
        gamma = np.full(nb, float(gamma))
    if gamma.shape != (nb,) or not np.all(np.isfinite(gamma)) or np.any(gamma < 0):
        raise ValueError(f"{owner}.adaptation_rate must be a scalar or one value per body ({nb}) that is finite and "
                         f">= 0; got {np.array2string(np.asarray(rate, dtype=float), separator=', ')}")
    if adapted_bodies is None or (isinstance(adapted_bodies, str) and adapted_bodies == "all"):
        mask = np.ones(nb, dtype=bool)
    elif isinstance(adapted_bodies, str) and adapted_bodies == "last":
        mask = np.arange(nb) == nb - 1
    else:
        items = [adapted_bodies] if isinstance(adapted_bodies, str) else list(adapted_bodies)
        mask = np.zeros(nb, dtype=bool)
        for item in items:
            if item not in names:
                from .._validate import unknown_name
                raise unknown_name(f"{owner}.adapted_bodies: joint", item, names)
            mask[names.index(item)] = True
    return np.where(mask, gamma, 0.0)


class PassivityAdaptiveController:
    """Slotine–Li adaptive control: u_d = Y(q, q̇, q̇_r, q̈_r) θ̂ + armature ⊙ q̈_r − K_D s, u = D̂⁻¹(u_d).

    Parameters
    ----------
    n_joints : int
    dt : float
        Control period T, s (zero-order hold on u; one mirror step of θ̂ per period).
    robot : Robot
        The controller's model: its kinematics, armature, and θ̂(0) (unless ``initial_parameters``).
    slope : float or ndarray, shape (n,)
        Λ > 0, 1/s.
    feedback_gain : float or ndarray, shape (n,)
        K_D > 0 (diagonal), N·m·s/rad or N·s/m.
    adaptation_rate : float or ndarray, shape (nb,)
        γ_b ≥ 0 of the natural adaptation per body (module Notes): Ĵ⁻¹ changes by γ T X(Y_bᵀ s)
        per step, units 1/(N·m·s/rad · kg·m²)-like; 0 freezes a body.
    adapted_bodies : "all", "last", or sequence of str
        Bodies (named by their joint) whose parameters adapt; the others keep θ̂(0).
    initial_parameters : ndarray, shape (10 nb,), optional
        θ̂(0) (default: the model's :func:`~adaptive_rb.regressor.inertial_parameters`); every body
        must be physically consistent (J(π̂_b) ≻ 0).
    friction : FrictionCompensator, optional
    deadzone : DeadzoneInverse, optional
    funnel : FunnelCompensator, optional
    observer_bandwidth : float or ndarray, shape (n,)
        ω_o ≥ 0, rad/s, ω_o T ≤ 1: the extended state observer of the model's residual (0, the default: none;
        > 0 at every joint: on). See Notes.
    nominal_inertia : float or ndarray, shape (n,), optional
        J_n > 0, kg·m² or kg: the observer's b_0 = 1/J_n (required with the observer, refused without it).

    Notes
    -----
    *With an observer* (``observer_bandwidth`` > 0): Slotine–Li adaptive control with disturbance-observer
    compensation, the observer being ADRC's current discrete ESO (Gao 2003; Miklosovic, Radke & Gao 2006; the
    same step :func:`~adaptive_rb.controllers.adrc.eso_update`) with the adaptive model as its known dynamics, the
    structure of a disturbance observer on a manipulator model's residual (Chen, Ballance, Gawthrop & O'Reilly
    2000, a nonlinear DOB for robotic manipulators). Per joint, with u_m = Y θ̂ + armature ⊙ q̈_r the model term,
    M (q̈ − q̈_r) ≈ u − u_m − d, so the ESO, told of u − u_m + J_n q̈_r in q̈ = b_0 u_told + f, estimates
    f ≈ −d/J_n: what the model (and the friction, deadzone and funnel terms) leave. Its estimate is fed forward,
    u_d += −J_n ẑ_3, before the deadzone inverse. The feedback −K_D s is told, so the observer does not cancel it.
    The law then runs the terms one by one (no fused kernel; ``fused`` is False and refuses True);
    diagnostics add ``u_observer`` (−J_n ẑ_3), ``z1``, ``z2``, ``z3``.

    ``update`` accepts ``q, v`` of shape ``(n,)`` or ``(B, n)`` (a lockstep batch: the regressor is
    evaluated plant by plant). Diagnostics: ``e, e_dot, s, u_model, u_feedback, u_friction,
    u_funnel, u_d, u, funnel_boundary, outside_funnel, outside_count, friction_estimate (…, n, 3),
    deadzone_right, deadzone_left, funnel_gain, parameter_estimate (…, nb, 10), mass_estimate
    (…, nb), adaptation_halvings`` (estimates are those used for the step's u).
    """

    _owner = "PassivityAdaptiveController"

    def __init__(self, n_joints: int, dt: float, robot, slope: ArrayLike = 10.0, feedback_gain: ArrayLike = 10.0,
                 adaptation_rate: ArrayLike = 0.0, *, adapted_bodies: str | Sequence[str] = "all",
                 initial_parameters: ArrayLike | None = None, friction: FrictionCompensator | None = None,
                 deadzone: DeadzoneInverse | None = None, funnel: FunnelCompensator | None = None,
                 observer_bandwidth: ArrayLike = 0.0, nominal_inertia: ArrayLike | None = None):
        owner = self._owner
        self.surface = SlidingSurface(n_joints, slope)
        n = self.n_joints = self.surface.n_joints
        self.dt = positive_scalar(f"{owner}.dt", dt)
        self.feedback = Feedback(n, feedback_gain)
        if robot is None or not hasattr(robot, "model") or not hasattr(robot, "armature"):
            raise ValueError(f"{owner}.robot must be an adaptive_rb Robot (the controller's model); got {robot!r}")
        if robot.nv != n:
            raise ValueError(f"{owner}.robot must have nv = {n}; got {robot.nv} for {robot.name!r}")
        if robot.model.njoints - 1 != n:
            raise ValueError(f"{owner}.robot must be a chain of 1-dof joints (one body per joint); {robot.name!r} "
                             f"has {robot.model.njoints - 1} bodies for nv = {n}")
        self.robot = robot
        nb = self.n_bodies = n
        self.body_names = [robot.model.names[i] for i in range(1, robot.model.njoints)]
        theta0 = inertial_parameters(robot) if initial_parameters is None else \
            np.array(initial_parameters, dtype=float)
        if theta0.shape != (N_PARAMS * nb,) or not np.all(np.isfinite(theta0)):
            raise ValueError(f"{owner}.initial_parameters must be finite with shape ({N_PARAMS * nb},); got shape "
                             f"{theta0.shape}")
        ok = is_physically_consistent(theta0)
        if not np.all(ok):
            b = int(np.nonzero(~ok)[0][0])
            lam = float(np.linalg.eigvalsh(pseudo_inertia(theta0))[b, 0])
            raise ValueError(f"{owner}.initial_parameters of body {self.body_names[b]!r} are not physically "
                             f"consistent: the pseudo-inertia must be positive definite; got λ_min = {lam:.3g}")
        self.initial_parameters = frozen(theta0.reshape(nb, N_PARAMS))
        self._Jinv0 = frozen(np.linalg.inv(pseudo_inertia(theta0)))
        self.adaptation_rate = frozen(_body_rates(owner, robot, adaptation_rate, adapted_bodies))
        self._rate_dt = frozen(self.adaptation_rate * self.dt)
        self._armature = frozen(robot.armature)
        for name, term, cls in (("friction", friction, FrictionCompensator), ("deadzone", deadzone, DeadzoneInverse),
                                ("funnel", funnel, FunnelCompensator)):
            if term is not None:
                if not isinstance(term, cls):
                    raise ValueError(f"{owner}.{name} must be a {cls.__name__} or None; got {term!r}")
                if term.n_joints != n:
                    raise ValueError(f"{owner}.{name} must have n_joints = {n}; got {term.n_joints}")
        self.friction, self.deadzone, self.funnel = friction, deadzone, funnel
        self.bounds = self.finite_time = self.switching = None  # the sliding laws' terms this law has not
        self._P = _fz.pack_parameters(self)
        self._P.setflags(write=False)
        self._flags = _fz.pack_flags(self)
        self._observer_settings(owner, n, observer_bandwidth, nominal_inertia)
        self._fused_on = law_row is not None and not self.observer
        self._ws = _workspace(robot)
        self._plus, self._minus, self._a_r, self._zero_n = (np.zeros(n) for _ in range(4))
        self.reset()

    def _observer_settings(self, owner: str, n: int, observer_bandwidth, nominal_inertia) -> None:
        """ω_o (0 everywhere: no observer; else > 0 at every joint, ω_o T ≤ 1), J_n, and the ESO's gains."""
        from .adrc import MAX_OBSERVER_BANDWIDTH_T, eso_gains
        from .dob import check_bandwidth

        w = check_bandwidth(f"{owner}.observer_bandwidth", observer_bandwidth, n, self.dt,
                            limit=MAX_OBSERVER_BANDWIDTH_T, allow_zero=True,
                            why="the observer must stay well below the Nyquist rate π/T")
        self.observer = bool(np.any(w > 0))
        if self.observer and not np.all(w > 0):
            raise ValueError(f"{owner}.observer_bandwidth must be > 0 at every joint or 0 at every joint (off); got "
                             f"{np.array2string(w, separator=', ')}")
        self.observer_bandwidth = frozen(w)
        if not self.observer:
            if nominal_inertia is not None:
                raise ValueError(f"{owner}.nominal_inertia is the observer's J_n, and observer_bandwidth = 0 (off): it "
                                 f"would not take effect; got {nominal_inertia!r}")
            self.nominal_inertia = None
            return
        if nominal_inertia is None:
            raise ValueError(f"{owner}.nominal_inertia (J_n of the observer) must be given with observer_bandwidth > 0")
        from .._validate import per_joint

        self.nominal_inertia = frozen(per_joint(f"{owner}.nominal_inertia", nominal_inertia, n, rule="> 0"))
        self._b0 = 1.0 / self.nominal_inertia
        self._L = eso_gains(w, self.dt)

    # ------------------------------------------------------------------ state
    def reset(self, batch: int | None = None) -> None:
        """Back to θ̂(0) and the terms' initial estimates; ``batch=B`` fixes the batch size."""
        b = check_batch(self._owner, batch)
        self._z = self._u_told = None  # the observer's ẑ_(k−1) and the command it was told of
        self._shape = None if b is None else b + (self.n_joints,)
        self._funnel = self.funnel
        self._first = True
        self._hot = False  # set after the first update: one plant, compiled kernels (see update)
        self._span_b = None
        self._diag: dict[str, np.ndarray] | None = {}
        self._packed = None
        if self._shape is not None:
            self._init_state(self._shape)
        else:
            self._theta = self._Jinv = None

    def _init_state(self, shape: tuple[int, ...]) -> None:
        batch = batch_of(shape)
        self._shape = shape
        self._theta = np.broadcast_to(self.initial_parameters, batch + self.initial_parameters.shape).copy()
        self._Jinv = np.broadcast_to(self._Jinv0, batch + self._Jinv0.shape).copy()
        z = np.zeros(shape)
        self._zeros = z
        self._f_est = self.friction.initial(batch) if self.friction else np.zeros(shape + (3,))
        self._dz = np.zeros(shape + (3,))  # d̂_r, d̂_l, p⁻ (the side of the previous command)
        if self.deadzone:
            self._dz[..., :2] = self.deadzone.initial(batch)
            self._dz[..., 2] = self.deadzone.initial_side(batch, self.n_joints)
        self._rho = self.funnel.initial(batch) if self.funnel else z.copy()
        self._count = np.zeros(shape, dtype=np.int64)
        self._halvings = np.zeros(batch)

    @property
    def parameter_estimate(self) -> np.ndarray:
        """θ̂ per body, shape (…, nb, 10) (a read-only copy; θ̂(0) before the first update)."""
        return frozen(self._theta if self._theta is not None else self.initial_parameters)

    def _start(self, sig) -> None:
        self._first = False
        if self.funnel is None:
            return
        if not self.funnel.boundary.resolved:
            self._funnel = self.funnel.resolve(sig.s)
        elif np.any(np.abs(sig.s) >= self.funnel.boundary(sig.t)):
            joints = sorted(set(np.nonzero(np.abs(sig.s) >= self.funnel.boundary(sig.t))[-1].tolist()))
            warnings.warn(f"{self._owner}: |s(0)| >= F(0) at joint(s) {joints} (t = {sig.t:.6g} s): those joints "
                          f"start outside the funnel and their funnel term stays off until s enters",
                          RuntimeWarning, stacklevel=3)

    # ----------------------------------------------------------------- update
    @property
    def fused(self) -> bool:
        """Run the per-joint terms and the natural step as one compiled kernel (default with numba).

        False runs the terms of :mod:`adaptive_rb.terms` one by one; both give the same u and
        estimates (``tests/test_passivity.py``). Takes effect at the next update.
        """
        return self._fused_on

    @fused.setter
    def fused(self, value: bool) -> None:
        if not isinstance(value, (bool, np.bool_)):
            raise ValueError(f"{self._owner}.fused must be True or False; got {value!r}")
        if value and self.observer:
            raise ValueError(f"{self._owner}.fused: the observer composition (observer_bandwidth > 0) runs the terms "
                             f"one by one (the fused kernel has no observer); got True")
        self._fused_on = bool(value) and law_row is not None

    def diagnostics_packed(self):
        """The last update's diagnostics as 7 arrays (None before the first update); see :meth:`unpack_diagnostics`."""
        return self._packed

    @staticmethod
    def unpack_diagnostics(signals, theta, friction, deadzone, rho, count, halvings,
                           observer=None) -> dict[str, np.ndarray]:
        """The ``diagnostics`` dict (views) from :meth:`diagnostics_packed` arrays, with any leading axes
        (``observer``, with the observer on: [u_o, ẑ_1, ẑ_2, ẑ_3] per joint, shape (…, n, 4))."""
        out = {name: signals[..., i, :] for i, name in enumerate(SIGNALS)}
        out.update({"outside_count": count, "friction_estimate": friction, "deadzone_right": deadzone[..., 0],
                    "deadzone_left": deadzone[..., 1], "funnel_gain": rho, "parameter_estimate": theta,
                    "mass_estimate": theta[..., 0], "adaptation_halvings": halvings})
        if observer is not None:
            out.update({"u_observer": observer[..., 0], "z1": observer[..., 1], "z2": observer[..., 2],
                        "z3": observer[..., 3]})
        return out

    @property
    def diagnostics(self) -> dict[str, np.ndarray]:
        """Arrays of the last update (class Notes)."""
        if self._diag is None:
            self._diag = self.unpack_diagnostics(*self._packed)
        return self._diag

    def update(self, t: float, q: np.ndarray, v: np.ndarray, ref: Reference) -> np.ndarray:
        """The command u (N or N·m), shape like ``q``, for measured ``q``, ``v`` and reference ``ref``.

        Raises
        ------
        ValueError
            Wrong shape, or NaN/inf in an input (naming the input, joint and t).
        """
        if self._hot and self._fused_on:  # one plant, float arrays of the right shape: straight to the kernels
            q_d, v_d, a_d = ref
            shape, nd, f8 = self._shape, np.ndarray, _F8
            if (type(q) is nd and type(v) is nd and type(q_d) is nd and type(v_d) is nd and type(a_d) is nd
                    and q.shape == shape and v.shape == shape and q_d.shape == shape and v_d.shape == shape
                    and a_d.shape == shape and q.dtype == f8 and v.dtype == f8 and q_d.dtype == f8
                    and v_d.dtype == f8 and a_d.dtype == f8 and _fz.all_finite(q, v, q_d, v_d, a_d)):
                return self._update_fused(t, q, v, q_d, v_d, a_d)
        q, v, q_d, v_d, a_d = read_inputs(self._owner, self.n_joints, self._shape, t, q, v, ref)
        if self._shape is None:
            self._init_state(q.shape)
        if self._first:
            self._start(self.surface(t, q, v, q_d, v_d, a_d))
            self._hot = len(self._shape) == 1
        if self._fused_on:
            return self._update_fused(t, q, v, q_d, v_d, a_d)
        return self._update_terms(t, q, v, q_d, v_d, a_d)

    def _span(self, shape):
        if self._span_b is None or self._span_b.shape != shape:  # fixed once ε_0 is chosen (the first update)
            fun = self._funnel
            span = fun.boundary._span if fun is not None else np.zeros(self.n_joints)
            self._span_b = np.broadcast_to(span, shape)
        return self._span_b

    def _update_fused(self, t, q, v, q_d, v_d, a_d) -> np.ndarray:
        robot, theta, Jinv, shape = self.robot, self._theta, self._Jinv, self._shape
        lam = self.surface.slope
        theta_new, Jinv_new = np.empty_like(theta), np.empty_like(Jinv)
        f_new, dz_new, rho_new = np.empty_like(self._f_est), np.empty_like(self._dz), np.empty_like(self._rho)
        count_new = np.empty_like(self._count)
        out = np.empty(shape[:-1] + (len(SIGNALS), shape[-1]))
        g = np.empty((self.n_bodies, N_PARAMS))
        span = self._span(shape)
        args = (self._rate_dt, PSEUDO_INERTIA_DUAL, self._armature, self._P, self._flags)
        if q.ndim == 1:
            ws, plus, minus, a_r, zero = self._ws, self._plus, self._minus, self._a_r, self._zero_n
            halves(q, v, q_d, v_d, a_d, lam, plus, minus, a_r)
            Y = np.subtract(pin.computeJointTorqueRegressor(ws.model, ws.data, q, plus, a_r),
                            pin.computeJointTorqueRegressor(ws.model_0, ws.data_0, q, minus, zero)).reshape(q.size, -1)
            h = law_row(float(t), self.dt, q, v, q_d, v_d, a_d, Y, theta, Jinv, *args, span, self._f_est, self._dz,
                        self._rho, self._count, out, theta_new, Jinv_new, f_new, dz_new, rho_new, count_new, g)
        else:
            h = np.zeros(shape[0])
            q, v, q_d, v_d, a_d = (_fz.rows_of(a, shape) for a in (q, v, q_d, v_d, a_d))
            ws, plus, minus, a_r, zero = self._ws, self._plus, self._minus, self._a_r, self._zero_n
            for r in range(shape[0]):
                halves(q[r], v[r], q_d[r], v_d[r], a_d[r], lam, plus, minus, a_r)
                Y = np.subtract(pin.computeJointTorqueRegressor(ws.model, ws.data, q[r], plus, a_r),
                                pin.computeJointTorqueRegressor(ws.model_0, ws.data_0, q[r], minus,
                                                                zero)).reshape(shape[-1], -1)  # (1, 10 nb) at n = 1
                h[r] = law_row(float(t), self.dt, q[r], v[r], q_d[r], v_d[r], a_d[r], Y, theta[r], Jinv[r], *args,
                             np.ascontiguousarray(span[r]), self._f_est[r], self._dz[r], self._rho[r], self._count[r],
                             out[r], theta_new[r], Jinv_new[r], f_new[r], dz_new[r], rho_new[r], count_new[r], g)
        return self._commit(out, theta_new, Jinv_new, f_new, dz_new, rho_new, count_new, h)

    def _commit(self, out, theta_new, Jinv_new, f_new, dz_new, rho_new, count_new, h, observer=None) -> np.ndarray:
        self._halvings = self._halvings + h
        self._packed = (out, self._theta, self._f_est, self._dz, self._rho, count_new,
                        np.array(self._halvings, dtype=float)) + (() if observer is None else (observer,))
        self._diag = None
        self._theta, self._Jinv = theta_new, Jinv_new
        self._f_est, self._rho, self._dz, self._count = f_new, rho_new, dz_new, count_new
        return out[..., len(SIGNALS) - 1, :]

    def _update_terms(self, t, q, v, q_d, v_d, a_d) -> np.ndarray:
        """The law term by term (the reference the fused kernel is tested against)."""
        sig = self.surface(t, q, v, q_d, v_d, a_d)
        robot, theta, Jinv = self.robot, self._theta, self._Jinv
        s = sig.s
        theta_new = np.empty_like(theta)
        Jinv_new = np.empty_like(Jinv)
        if q.ndim == 1:
            Y = reference_regressor(robot, q, v, sig.v_r, sig.a_r, check=False)
            u_m = Y @ theta.reshape(-1)
            g = (s @ Y).reshape(self.n_bodies, N_PARAMS)
            h = natural_step(theta, Jinv, g, self._rate_dt, PSEUDO_INERTIA_DUAL, theta_new, Jinv_new)
        else:
            u_m = np.empty(q.shape)
            h = np.zeros(q.shape[0])
            v_r, a_r = np.broadcast_to(sig.v_r, q.shape), np.broadcast_to(sig.a_r, q.shape)
            for r in range(q.shape[0]):
                Y = reference_regressor(robot, q[r], v[r], v_r[r], a_r[r], check=False)
                u_m[r] = Y @ theta[r].reshape(-1)
                g = (s[r] @ Y).reshape(self.n_bodies, N_PARAMS)
                h[r] = natural_step(theta[r], Jinv[r], g, self._rate_dt, PSEUDO_INERTIA_DUAL, theta_new[r],
                                    Jinv_new[r])
        u_m = u_m + self._armature * sig.a_r
        u_fb = self.feedback.torque(sig)
        u_d = u_m + u_fb
        zeros = self._zeros
        dt = self.dt
        friction, funnel, deadzone = self.friction, self._funnel, self.deadzone
        if friction is not None:
            phi_f = friction.regressor_of(sig)
            u_f = friction.torque(self._f_est, sig, phi_f)
            u_d = u_d + u_f
            f_new = friction.project(self._f_est + dt * friction.derivative(self._f_est, sig, phi_f))
        else:
            u_f, f_new = zeros, self._f_est
        if funnel is not None:
            gap = funnel.gap(sig)
            outside = gap[1]
            u_u = funnel.torque(self._rho, sig, gap)
            u_d = u_d + u_u
            F = np.broadcast_to(funnel.boundary(t), s.shape)
            count = self._count + outside
            rho_new = funnel.project(self._rho + dt * funnel.derivative(self._rho, sig, gap))
        else:
            u_u, F, outside, count, rho_new = zeros, zeros, zeros, self._count, self._rho
        observed = None
        if self.observer:  # the ESO of the model's residual, its estimate fed forward (class Notes)
            from .adrc import observer_step

            z1, z2, z3 = observer_step(self, q)
            u_o = -z3 / self._b0
            u_d = u_d + u_o
            self._z, self._u_told = (z1, z2, z3), u_d - u_m + self.nominal_inertia * sig.a_r
            observed = np.stack([u_o, z1, z2, z3], axis=-1)
        if deadzone is not None:
            u = deadzone.command(self._dz, u_d)
            dz_new = np.empty_like(self._dz)
            dz_new[..., :2] = deadzone.step(self._dz[..., :2], sig, self._dz[..., 2], dt)
            dz_new[..., 2] = deadzone.side(u_d)
        else:
            u, dz_new = u_d, self._dz
        signals = (sig.e, sig.e_dot, s, F, outside, u_m, u_fb, u_f, u_u, u_d, u)
        out = np.stack([np.broadcast_to(np.asarray(a, dtype=float), s.shape) for a in signals], axis=-2)
        return self._commit(out, theta_new, Jinv_new, f_new, dz_new, rho_new, count, h, observed)


class PassivityRobustAdaptiveController(PassivityAdaptiveController):
    """Slotine–Li adaptive control with the paper's friction compensator, deadzone inverse and funnel term.

    u_d = Y θ̂ + armature ⊙ q̈_r − K_D s + F̂_f − u_u,  u = D̂⁻¹(u_d)

    Parameters are those of :class:`PassivityAdaptiveController`; ``funnel`` is required.
    """

    _owner = "PassivityRobustAdaptiveController"

    def __init__(self, n_joints: int, dt: float, robot, slope: ArrayLike = 10.0, feedback_gain: ArrayLike = 10.0,
                 adaptation_rate: ArrayLike = 0.0, *, funnel: FunnelCompensator,
                 adapted_bodies: str | Sequence[str] = "all", initial_parameters: ArrayLike | None = None,
                 friction: FrictionCompensator | None = None, deadzone: DeadzoneInverse | None = None,
                 observer_bandwidth: ArrayLike = 0.0, nominal_inertia: ArrayLike | None = None):
        if funnel is None:
            raise ValueError("PassivityRobustAdaptiveController.funnel must be a FunnelCompensator; got None "
                             "(without it, use PassivityAdaptiveController)")
        super().__init__(n_joints, dt, robot, slope, feedback_gain, adaptation_rate, adapted_bodies=adapted_bodies,
                         initial_parameters=initial_parameters, friction=friction, deadzone=deadzone, funnel=funnel,
                         observer_bandwidth=observer_bandwidth, nominal_inertia=nominal_inertia)
