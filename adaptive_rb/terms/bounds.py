"""Adaptive bounds on inertia, Coriolis, gravity and disturbance, paper eq. (25)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .._jit import law
from .._validate import per_joint
from ._common import box_step, check_choice, check_n_joints, check_sign, leaky_rate, set_field, sign_of, upper_limit
from .sliding import Sliding

__all__ = ["BoundAdaptation", "bound_torque"]


@law
def bound_torque(k0, k1, k2, k3, phi_a, phi_v, sign_s, limit):
    """−min(K̂ · φ, L) sgn(s) with φ = [φ_a, φ_v, 1, 1]; ``sign_s`` the term's smooth_sign of s, L the
    run-time bound on the product (inf: none)."""
    return -np.minimum(k0 * phi_a + k1 * phi_v + k2 + k3, limit) * sign_s

REGRESSORS = ("global", "local")


@dataclass(frozen=True)
class BoundAdaptation:
    """Robust term −(K̂ φ) ⊙ sgn(s) with adapted bounds K̂ ≥ 0.

    Each joint i holds K̂_i ∈ R⁴, estimates of the bounds k_1..k_4 of Assumption 1.

    Parameters
    ----------
    n_joints : int
    adaptation_rate : float or ndarray, shape (4,) or (n, 4)
        γ_ij > 0 (a length-4 vector applies to every joint).
    leakage : float or ndarray, shape (4,) or (n, 4)
        σ_ij ≥ 0, 1/s per unit of γ (σ-modification).
    initial_estimate : float or ndarray, shape (4,) or (n, 4)
        K̂(0) ≥ 0.
    regressor : {"global", "local"}
        φ = [‖q̈_r‖, ‖q̇_r‖, 1, 1] with norms over all joints (the paper), or the
        decentralised φ_i = [|q̈_r,i|, |q̇_r,i|, 1, 1].
    sign : {"tanh", "exact"}
        sgn(s) as tanh(s/δ) (default) or exact.
    boundary_layer : float or ndarray, shape (n,)
        δ > 0, m/s or rad/s.
    upper_bound : float or ndarray, shape (4,) or (n, 4)
        K̄_ij > 0, the projection's upper bound (inf, the default: none); ≥ K̂(0).
    torque_limit : float or ndarray, shape (n,)
        L_i > 0, N or N·m: the run-time bound on the product, u_i = −min(K̂_i · φ, L_i) sgn(s_i)
        (inf, the default: none).

    Notes
    -----
    Torque (part of eqs. 24, 41) and adaptation law (25)::

        u_i   = −min(K̂_i · φ, L_i) sgn(s_i)
        K̂̇_ij = γ_ij (|s_i| φ_j − σ_ij K̂_ij),   projected onto 0 ≤ K̂ ≤ K̄

    K̄ bounds each column at the design reference's regressor scale ψ̄; on a faster reference φ
    outgrows ψ̄ and the columns' sum can pass the sampled loop's slope limit (a tuned XY table went
    into a saturated relay cycle at 8–12× the design velocity). L bounds the sum at run time, whatever
    the reference: with L = (S − κ_Γ) m δ/T the tanh layer's slope L/δ keeps (Γ + L/δ) T/m ≤ S
    (:mod:`adaptive_rb.scaling`). Clipping the torque, not K̂, leaves the adaptation law (25) as it is.

    The upper bound is a box, so the projection stays the non-expansive clip onto a convex
    set that contains the true bounds (when K̄ is above them); the model-scaled K̄ is in
    :mod:`adaptive_rb.scaling` (it keeps the tanh layer's slope K̂φ/δ below the sampled limit).

    The paper prints −K̂ᵀφ without sgn(s); the Lyapunov step needs the term to
    oppose s (``design/controller.md``).
    """

    n_joints: int
    adaptation_rate: ArrayLike = 1.0
    leakage: ArrayLike = 0.01
    initial_estimate: ArrayLike = 0.0
    regressor: str = "global"
    sign: str = "tanh"
    boundary_layer: ArrayLike = 0.01
    upper_bound: ArrayLike = np.inf
    torque_limit: ArrayLike = np.inf

    #: The table of a preset's ``[controllers.NAME]`` holding this term's gains, and each field's key in
    #: it (field, key): the flat gain key is ``bound_KEY``; :func:`adaptive_rb.terms.from_gains`
    #: builds the term from them by keyword.
    TABLE = "bound"
    TABLE_KEYS = (("adaptation_rate", "adaptation_rate"), ("leakage", "leakage"), ("initial_estimate", "initial"),
                  ("upper_bound", "limit"), ("torque_limit", "torque_limit"))
    KERNEL_BLOCK = (("rate", 4), ("rate_leak", 4), ("inv_delta", 1), ("upper", 4), ("limit", 1))

    def kernel_block(self) -> np.ndarray:
        """γ (4), γσ (4), 1/δ, K̄ (4), L, shape (n, 14)."""
        return np.concatenate([self.adaptation_rate, self._rate_leak, self._inv_delta[:, None], self.upper_bound,
                               self.torque_limit[:, None]], axis=-1)

    def __post_init__(self):
        n = check_n_joints("BoundAdaptation", self.n_joints)
        set_field(self, "n_joints", n)
        for name, rule in (("adaptation_rate", "> 0"), ("leakage", ">= 0"), ("initial_estimate", ">= 0")):
            set_field(self, name, per_joint(f"BoundAdaptation.{name}", getattr(self, name), n,
                                            rule=rule, columns=4))
        set_field(self, "upper_bound", upper_limit("BoundAdaptation.upper_bound", self.upper_bound, n, columns=4))
        set_field(self, "torque_limit", upper_limit("BoundAdaptation.torque_limit", self.torque_limit, n))
        if np.any(self.initial_estimate > self.upper_bound):
            i, j = np.argwhere(self.initial_estimate > self.upper_bound)[0]
            raise ValueError(f"BoundAdaptation.initial_estimate must be <= upper_bound; got "
                             f"{self.initial_estimate[i, j]:.6g} > {self.upper_bound[i, j]:.6g} at joint {i}, column {j}")
        check_choice("BoundAdaptation.regressor", self.regressor, REGRESSORS)
        set_field(self, "_inv_delta", check_sign("BoundAdaptation", self.sign, self.boundary_layer, n))
        set_field(self, "boundary_layer", per_joint("BoundAdaptation.boundary_layer", self.boundary_layer, n))
        set_field(self, "_exact", self.sign == "exact")
        set_field(self, "_local", self.regressor == "local")
        rate_leak = self.adaptation_rate * self.leakage
        rate_leak.setflags(write=False)
        set_field(self, "_rate_leak", rate_leak)

    def initial(self, batch: tuple[int, ...] = ()) -> np.ndarray:
        """K̂(0), shape ``batch + (n, 4)``."""
        return np.broadcast_to(self.initial_estimate, tuple(batch) + self.initial_estimate.shape).copy()


    def regressor_of(self, sig: Sliding) -> np.ndarray:
        """φ, shape ``(..., 1, 4)`` (global, shared by the joints) or ``(..., n, 4)`` (local)."""
        a_r, v_r = sig.a_r, sig.v_r
        if self._local:
            phi = np.ones(a_r.shape + (4,))
            phi[..., 0] = np.abs(a_r)
            phi[..., 1] = np.abs(v_r)
        else:
            phi = np.ones(a_r.shape[:-1] + (1, 4))
            phi[..., 0, 0] = np.sqrt((a_r * a_r).sum(axis=-1))
            phi[..., 0, 1] = np.sqrt((v_r * v_r).sum(axis=-1))
        return phi

    def torque(self, est: np.ndarray, sig: Sliding, phi: np.ndarray | None = None) -> np.ndarray:
        """−min(K̂_i · φ, L_i) sgn(s_i), shape like ``sig.s``, N or N·m.

        Parameters
        ----------
        est : ndarray, shape (..., n, 4)
            K̂.
        sig : Sliding
        phi : ndarray, optional
            φ from :meth:`regressor_of` when already computed this step.
        """
        if phi is None:
            phi = self.regressor_of(sig)
        return bound_torque.py_func(est[..., 0], est[..., 1], est[..., 2], est[..., 3], phi[..., 0], phi[..., 1],
                                    sign_of(sig.s, self._exact, self._inv_delta), self.torque_limit)

    def derivative(self, est: np.ndarray, sig: Sliding, phi: np.ndarray | None = None) -> np.ndarray:
        """K̂̇ = γ ⊙ (|s| φ − σ ⊙ K̂), shape like ``est``."""
        if phi is None:
            phi = self.regressor_of(sig)
        abs_s = np.abs(sig.s)[..., None]
        return leaky_rate.py_func(abs_s * phi, est, self.adaptation_rate, self._rate_leak)

    def project(self, est: np.ndarray) -> np.ndarray:
        """Clip onto 0 ≤ K̂ ≤ K̄ (returns a new array)."""
        return np.minimum(np.maximum(est, 0.0), self.upper_bound)

    def step(self, est: np.ndarray, sig: Sliding, phi: np.ndarray | None = None, dt: float = 1e-3) -> np.ndarray:
        """The next K̂: explicit Euler over ``dt`` (s), projected (:func:`~._common.box_step`)."""
        return box_step.py_func(est, self.derivative(est, sig, phi), dt, 0.0, self.upper_bound)
