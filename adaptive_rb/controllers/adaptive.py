"""The adaptive (eq. 24) and robust adaptive (eq. 41) laws, and classic sliding mode, built from terms.

Every controller here computes :class:`~adaptive_rb.terms.Sliding` once per
step, sums its terms' torques into u_d, applies the deadzone inverse last,
then advances each estimate by one explicit-Euler step of length ``dt`` and
projects it (what a real-time target does: the estimates used at step k were
computed from the signals of step k − 1).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .._validate import positive_scalar
from ..reference import Reference
from ..terms import (BoundAdaptation, DeadzoneInverse, Feedback, FiniteTimeTerm, FrictionCompensator,
                     FunnelCompensator, SlidingSurface, SwitchingTerm)
from ._inputs import batch_of, check_batch, frozen, read_inputs

__all__ = ["SlidingLawController", "AdaptiveController", "RobustAdaptiveController", "SlidingModeController",
           "AdaptiveState"]


@dataclass(frozen=True)
class AdaptiveState:
    """Snapshot of a controller's estimates (read-only arrays; zeros for modules that are off).

    Attributes
    ----------
    bound_estimate : ndarray, shape (..., n, 4)
        K̂.
    friction_estimate : ndarray, shape (..., n, 3)
        θ̂_f = [F̂_c, F̂_s, F̂_v].
    deadzone_right, deadzone_left : ndarray, shape (..., n)
        d̂_r ≥ 0, d̂_l ≤ 0, N or N·m.
    funnel_gain : ndarray, shape (..., n)
        ρ̂.
    funnel_initial : ndarray, shape (..., n)
        ε_0 in use (zeros while not yet chosen or without funnel).
    outside_count : ndarray of int, shape (..., n)
        Control steps each joint spent outside the funnel.
    """

    bound_estimate: np.ndarray
    friction_estimate: np.ndarray
    deadzone_right: np.ndarray
    deadzone_left: np.ndarray
    funnel_gain: np.ndarray
    funnel_initial: np.ndarray
    outside_count: np.ndarray


class SlidingLawController:
    """u_d = −Γ s + Σ terms(s), u = D̂⁻¹(u_d): the common engine of the sliding-variable controllers.

    Use :class:`AdaptiveController`, :class:`RobustAdaptiveController` or
    :class:`SlidingModeController`; an ablation is another set of terms (a term
    given as None is off and reports zeros).

    Parameters
    ----------
    n_joints : int
    dt : float
        Control period T, s (zero-order hold on u; Euler step of the estimates).
    slope : float or ndarray, shape (n,)
        Λ > 0, 1/s.
    feedback_gain : float or ndarray, shape (n,)
        Γ > 0, N·s/m or N·m·s/rad.
    bounds : BoundAdaptation, optional
        −(K̂ φ) ⊙ sgn(s), eq. (25).
    friction : FrictionCompensator, optional
        +F̂_f, eqs. (7), (26)–(28).
    finite_time : FiniteTimeTerm, optional
        −β |s|^γ ⊙ sgn(s).
    switching : SwitchingTerm, optional
        −K ⊙ sgn(s).
    funnel : FunnelCompensator, optional
        −u_u, eqs. (35), (42).
    deadzone : DeadzoneInverse, optional
        u = D̂⁻¹(u_d), eqs. (3)–(4), (29)–(30).

    Notes
    -----
    ``update(t, q, v, ref)`` accepts ``q, v`` of shape ``(n,)`` or ``(B, n)`` (a batch
    of plants in lockstep; the reference may be ``(n,)``, shared). The batch is
    fixed by the first update after construction/``reset()`` or by ``reset(batch=B)``.

    ``diagnostics`` (arrays of the last step; estimates are those used for its u):
    ``e, e_dot, s, bound_estimate (…, n, 4), friction_estimate (…, n, 3),
    deadzone_right, deadzone_left, funnel_gain, funnel_boundary, outside_funnel
    (0/1), outside_count (cumulative), u_feedback, u_bound, u_friction,
    u_finite_time, u_switching, u_funnel, u_d, u``. Each ``u_*`` is that term's
    contribution, so u_d is their sum (``u_funnel`` = −u_u).
    """

    _owner = "SlidingLawController"

    def __init__(self, n_joints: int, dt: float, slope: ArrayLike = 10.0, feedback_gain: ArrayLike = 10.0, *,
                 bounds: BoundAdaptation | None = None, friction: FrictionCompensator | None = None,
                 finite_time: FiniteTimeTerm | None = None, switching: SwitchingTerm | None = None,
                 funnel: FunnelCompensator | None = None, deadzone: DeadzoneInverse | None = None):
        owner = self._owner
        self.surface = SlidingSurface(n_joints, slope)
        n = self.n_joints = self.surface.n_joints
        self.dt = positive_scalar(f"{owner}.dt", dt)
        self.feedback = Feedback(n, feedback_gain)
        kinds = (("bounds", bounds, BoundAdaptation), ("friction", friction, FrictionCompensator),
                 ("finite_time", finite_time, FiniteTimeTerm), ("switching", switching, SwitchingTerm),
                 ("funnel", funnel, FunnelCompensator), ("deadzone", deadzone, DeadzoneInverse))
        for name, term, cls in kinds:
            if term is None:
                continue
            if not isinstance(term, cls):
                raise ValueError(f"{owner}.{name} must be a {cls.__name__} or None; got {term!r}")
            if term.n_joints != n:
                raise ValueError(f"{owner}.{name} must have n_joints = {n}; got {term.n_joints}")
        self.bounds, self.friction, self.finite_time = bounds, friction, finite_time
        self.switching, self.funnel, self.deadzone = switching, funnel, deadzone
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self, batch: int | None = None) -> None:
        """Back to the initial estimates; ``batch=B`` fixes the batch size (else the next update does)."""
        self._batch = check_batch(self._owner, batch)
        self._shape = None if self._batch is None else self._batch + (self.n_joints,)
        self._funnel = self.funnel
        self._diag: dict[str, np.ndarray] = {}
        if self._shape is not None:
            self._init_state(self._shape)
        else:
            self._K = self._theta = self._dz = self._rho = self._count = None

    def _init_state(self, shape: tuple[int, ...]) -> None:
        batch = batch_of(shape)
        self._shape = shape
        z = np.zeros(shape)
        z.setflags(write=False)
        z3, z4 = np.zeros(shape + (3,)), np.zeros(shape + (4,))
        z3.setflags(write=False)
        z4.setflags(write=False)
        self._zeros, self._zeros3, self._zeros4 = z, z3, z4
        self._K = self.bounds.initial(batch) if self.bounds else z4
        self._theta = self.friction.initial(batch) if self.friction else z3
        self._dz = self.deadzone.initial(batch) if self.deadzone else None
        self._rho = self.funnel.initial(batch) if self.funnel else z
        self._count = np.zeros(shape, dtype=np.int64)
        self._first = True

    @property
    def state(self) -> AdaptiveState:
        """A frozen snapshot of the current estimates (initial ones before the first update)."""
        if self._shape is None:
            self._init_state((self.n_joints,))
            self._shape = None
        dz = self._dz if self._dz is not None else np.zeros(self._zeros.shape + (2,))
        fun = self._funnel
        eps0 = fun.boundary.initial if fun is not None and fun.boundary.resolved else self._zeros
        return AdaptiveState(frozen(self._K), frozen(self._theta), frozen(dz[..., 0]), frozen(dz[..., 1]),
                             frozen(self._rho), frozen(np.broadcast_to(eps0, self._zeros.shape)),
                             frozen(self._count))

    @property
    def diagnostics(self) -> dict[str, np.ndarray]:
        """Arrays of the last update (see the class Notes for the keys)."""
        return self._diag

    # ----------------------------------------------------------------- update
    def _start(self, sig) -> None:
        """First update after a reset: choose ε_0 if needed, warn if s(0) starts outside the funnel."""
        self._first = False
        if self.funnel is None:
            return
        if not self.funnel.boundary.resolved:
            self._funnel = self.funnel.resolve(sig.s)
            return
        outside = np.abs(sig.s) >= self._funnel.boundary(sig.t)
        if np.any(outside):
            joints = sorted(set(np.nonzero(outside)[-1].tolist()))
            warnings.warn(f"{self._owner}: |s(0)| >= F(0) at joint(s) {joints} (t = {sig.t:.6g} s): the funnel "
                          f"condition of Remark 3 fails; those joints start outside and their funnel term stays "
                          f"off until s enters", RuntimeWarning, stacklevel=3)

    def update(self, t: float, q: np.ndarray, v: np.ndarray, ref: Reference) -> np.ndarray:
        """The command u at time ``t`` (s) for measured ``q``, ``v`` and reference ``ref``.

        Parameters
        ----------
        t : float
        q, v : ndarray, shape (n,) or (B, n)
            m or rad; m/s or rad/s.
        ref : Reference
            q_d, q̇_d, q̈_d, each shape (n,) or (B, n).

        Returns
        -------
        u : ndarray, shape like ``q``
            N or N·m.

        Raises
        ------
        ValueError
            Wrong shape, or NaN/inf in an input (naming the input, joint and t).
        """
        q, v, q_d, v_d, a_d = read_inputs(self._owner, self.n_joints, self._shape, t, q, v, ref)
        if self._shape is None:
            self._init_state(q.shape)
        sig = self.surface(t, q, v, q_d, v_d, a_d)
        if self._first:
            self._start(sig)
        dt = self.dt
        zeros = self._zeros
        K, theta, dz, rho = self._K, self._theta, self._dz, self._rho

        u_fb = self.feedback.torque(sig)
        u_d = u_fb
        bounds, friction, finite_time = self.bounds, self.friction, self.finite_time
        switching, funnel, deadzone = self.switching, self._funnel, self.deadzone
        if bounds is not None:
            phi = bounds.regressor_of(sig)
            u_b = bounds.torque(K, sig, phi)
            u_d = u_d + u_b
        else:
            u_b = zeros
        if friction is not None:
            phi_f = friction.regressor_of(sig)
            u_f = friction.torque(theta, sig, phi_f)
            u_d = u_d + u_f
        else:
            u_f = zeros
        u_ft = finite_time.torque(sig) if finite_time is not None else zeros
        u_sw = switching.torque(sig) if switching is not None else zeros
        if finite_time is not None:
            u_d = u_d + u_ft
        if switching is not None:
            u_d = u_d + u_sw
        if funnel is not None:
            gap = funnel.gap(sig)
            outside = gap[1]
            u_u = funnel.torque(rho, sig, gap)
            u_d = u_d + u_u
            F = funnel.boundary(t)
            self._count = self._count + outside
        else:
            u_u = F = zeros
            outside = zeros
        u = deadzone.command(dz, u_d) if deadzone is not None else u_d

        self._diag = {
            "e": sig.e, "e_dot": sig.e_dot, "s": sig.s,
            "bound_estimate": K, "friction_estimate": theta,
            "deadzone_right": dz[..., 0] if dz is not None else zeros,
            "deadzone_left": dz[..., 1] if dz is not None else zeros,
            "funnel_gain": rho, "funnel_boundary": F,
            "outside_funnel": outside.astype(float) if funnel is not None else zeros,
            "outside_count": self._count,
            "u_feedback": u_fb, "u_bound": u_b, "u_friction": u_f, "u_finite_time": u_ft,
            "u_switching": u_sw, "u_funnel": u_u, "u_d": u_d, "u": u,
        }
        # explicit Euler over one control period, then projection
        if bounds is not None:
            self._K = bounds.project(K + dt * bounds.derivative(K, sig, phi))
        if friction is not None:
            self._theta = friction.project(theta + dt * friction.derivative(theta, sig, phi_f))
        if deadzone is not None:
            self._dz = deadzone.project(dz + dt * deadzone.derivative(dz, sig, u_d))
        if funnel is not None:
            self._rho = funnel.project(rho + dt * funnel.derivative(rho, sig, gap))
        return u


class AdaptiveController(SlidingLawController):
    """Adaptive law (24): u_d = −Γ s − (K̂ φ) ⊙ sgn(s) + F̂_f − β |s|^γ ⊙ sgn(s), u = D̂⁻¹(u_d).

    Parameters
    ----------
    n_joints : int
    dt : float
        Control period, s.
    slope : float or ndarray, shape (n,)
        Λ > 0, 1/s.
    feedback_gain : float or ndarray, shape (n,)
        Γ > 0.
    bounds : BoundAdaptation, optional
    friction : FrictionCompensator, optional
        None: no friction compensation.
    finite_time : FiniteTimeTerm, optional
    deadzone : DeadzoneInverse, optional
        None: no deadzone inverse.

    See :class:`SlidingLawController` for update, diagnostics and batching.
    """

    _owner = "AdaptiveController"

    def __init__(self, n_joints: int, dt: float, slope: ArrayLike = 10.0, feedback_gain: ArrayLike = 10.0, *,
                 bounds: BoundAdaptation | None = None, friction: FrictionCompensator | None = None,
                 finite_time: FiniteTimeTerm | None = None, deadzone: DeadzoneInverse | None = None):
        super().__init__(n_joints, dt, slope, feedback_gain, bounds=bounds, friction=friction,
                         finite_time=finite_time, deadzone=deadzone)


class RobustAdaptiveController(SlidingLawController):
    """Robust adaptive law (41): the adaptive law (24) minus the funnel compensator u_u.

    u_d = −Γ s − (K̂ φ) ⊙ sgn(s) + F̂_f − β |s|^γ ⊙ sgn(s) − u_u,  u = D̂⁻¹(u_d)

    Parameters
    ----------
    n_joints, dt, slope, feedback_gain, bounds, friction, finite_time, deadzone
        As in :class:`AdaptiveController`.
    funnel : FunnelCompensator
        u_u and ρ̂ (eqs. 35, 42, Remark 4). With ``boundary.initial=None``, ε_0
        is chosen at the first update as max(2|s(0)|, 10 ε_∞); an explicit ε_0
        with |s(0)| ≥ F(0) warns, naming the joints.
    """

    _owner = "RobustAdaptiveController"

    def __init__(self, n_joints: int, dt: float, slope: ArrayLike = 10.0, feedback_gain: ArrayLike = 10.0, *,
                 funnel: FunnelCompensator, bounds: BoundAdaptation | None = None,
                 friction: FrictionCompensator | None = None, finite_time: FiniteTimeTerm | None = None,
                 deadzone: DeadzoneInverse | None = None):
        if funnel is None:
            raise ValueError("RobustAdaptiveController.funnel must be a FunnelCompensator; got None "
                             "(without it, use AdaptiveController)")
        super().__init__(n_joints, dt, slope, feedback_gain, bounds=bounds, friction=friction,
                         finite_time=finite_time, funnel=funnel, deadzone=deadzone)


class SlidingModeController(SlidingLawController):
    """Classic first-order sliding mode, u_d = −Γ s − K sgn(s) with the exact sign (chattering reference).

    Parameters
    ----------
    n_joints : int
    dt : float
        Control period, s.
    slope : float or ndarray, shape (n,)
        Λ > 0, 1/s.
    feedback_gain : float or ndarray, shape (n,)
        Γ > 0.
    switching_gain : float or ndarray, shape (n,)
        K ≥ 0, N or N·m.
    sign : {"exact", "tanh"}
        Exact by default; tanh(s/δ) gives the boundary-layer variant.
    boundary_layer : float or ndarray, shape (n,)
        δ > 0, m/s or rad/s (``sign="tanh"``).
    deadzone_right, deadzone_left : float or ndarray, shape (n,)
        Fixed (non-adapted) deadzone inverse widths d_r ≥ 0 ≥ d_l, N or N·m;
        0 and 0 (default) leave u = u_d.
    """

    _owner = "SlidingModeController"

    def __init__(self, n_joints: int, dt: float, slope: ArrayLike = 10.0, feedback_gain: ArrayLike = 10.0,
                 switching_gain: ArrayLike = 1.0, *, sign: str = "exact", boundary_layer: ArrayLike = 0.01,
                 deadzone_right: ArrayLike = 0.0, deadzone_left: ArrayLike = 0.0):
        switching = SwitchingTerm(n_joints, switching_gain, sign=sign, boundary_layer=boundary_layer)
        deadzone = None
        if np.any(np.asarray(deadzone_right, dtype=float) != 0) or np.any(np.asarray(deadzone_left, dtype=float)):
            deadzone = DeadzoneInverse(n_joints, adaptation_rate=0.0, leakage=0.0, initial_right=deadzone_right,
                                       initial_left=deadzone_left)
        super().__init__(n_joints, dt, slope, feedback_gain, switching=switching, deadzone=deadzone)
