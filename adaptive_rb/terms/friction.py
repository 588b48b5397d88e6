"""Adaptive Tustin-friction feedforward, paper eqs. (7), (26)–(28)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .._jit import law
from .._validate import per_joint
from ._common import box_step, check_choice, check_n_joints, leaky_rate, set_field, upper_limit
from .sliding import Sliding

__all__ = ["FrictionCompensator", "friction_regressor", "friction_torque", "viscous_normalization"]


@law
def friction_regressor(w, inv_vs):
    """φ_f = (sgn w (1 − e), sgn w e, w), e = exp(−(w/v_s)²): Coulomb, Stribeck and viscous columns."""
    x = w * inv_vs
    E = np.exp(-x * x)
    sgn_w = np.sign(w)
    p1 = E * sgn_w
    return sgn_w - p1, p1, w


@law
def friction_torque(th0, th1, th2, p0, p1, p2):
    """F̂_f = θ̂_fᵀ φ_f."""
    return th0 * p0 + th1 * p1 + th2 * p2

@law
def viscous_normalization(w, inv_vbar2):
    """1 / max(1, (w/v̄)²): the viscous column's rate factor, so that Γ_f,v w² ≤ Γ_f,v v̄² at any speed."""
    return 1.0 / np.maximum(1.0, w * w * inv_vbar2)


VELOCITIES = ("measured", "desired")


@dataclass(frozen=True)
class FrictionCompensator:
    """Adaptive Tustin-friction feedforward F̂_f = θ̂_fᵀ φ_f, per joint.

    The estimate θ̂_f,i = [F̂_c, F̂_s, F̂_v] (shape ``(..., n, 3)``) is kept ≥ 0.

    Parameters
    ----------
    n_joints : int
    adaptation_rate : float or ndarray, shape (3,) or (n, 3)
        Γ_f > 0.
    leakage : float or ndarray, shape (3,) or (n, 3)
        σ_f ≥ 0.
    stribeck_velocity : float or ndarray, shape (n,)
        v_s > 0, m/s or rad/s (known, not adapted).
    initial_estimate : float or ndarray, shape (3,) or (n, 3)
        θ̂_f(0) ≥ 0: [N or N·m, N or N·m, N·s/m or N·m·s/rad].
    velocity : {"measured", "desired"}
        Evaluate φ_f at the measured q̇ (the paper) or at the desired q̇_d
        (noise-robust, no chattering of sgn(v) around zero speed).
    velocity_scale : float or ndarray, shape (n,)
        v̄ > 0, m/s or rad/s: the speed the viscous rate was sized at; above it the viscous column's rate
        is Γ_f,v (v̄/v)² (a normalized gradient). inf (the default): the paper's unnormalized law.

    Notes
    -----
    With E = exp(−(v/v_s)²)::

        φ_f,i = [(1 − E) sgn(v_i),  E sgn(v_i),  v_i]
        F̂_f,i = θ̂_f,iᵀ φ_f,i                                         (7)
        θ̂̇_f,i = −Γ_f,i ⊙ (s_i φ_f,i + σ_f,i ⊙ θ̂_f,i),  θ̂_f ≥ 0      (26)–(28)

    with the viscous column's Γ_f,v divided by max(1, (v/v̄)²). The sampled update's loop gain is
    Γ_f,v φ_v² T²/m (the discrete-time limit of :mod:`adaptive_rb.scaling`, sized at v̄). On a reference
    faster than the one it was sized for, φ_v = v grows and so does that gain, as v²: a tuned XY table
    (v̄ ≈ 0.4 mm/s) at 3.7 mm/s drove F̂_v to 2.2e6 N·s/m and the command into saturation (1.4 mm RMS).
    The normalization (Ioannou & Sun, *Robust Adaptive Control*, 1996, §4.3, the normalized gradient)
    keeps the gain at its design value at any speed.

    The paper prints |s| in (26)–(28); the Lyapunov cancellation of −s θ̃ᵀφ_f
    needs s itself (with |s| the estimates could only grow).
    """

    n_joints: int
    adaptation_rate: ArrayLike = 1.0
    leakage: ArrayLike = 0.01
    stribeck_velocity: ArrayLike = 0.01
    initial_estimate: ArrayLike = 0.0
    velocity: str = "measured"
    velocity_scale: ArrayLike = np.inf

    #: The table of a preset's ``[controllers.NAME]`` holding this term's gains, and each field's key in
    #: it (field, key): the flat gain key is ``friction_KEY``; :func:`adaptive_rb.terms.from_gains`
    #: builds the term from them by keyword.
    TABLE = "friction"
    TABLE_KEYS = (("adaptation_rate", "adaptation_rate"), ("leakage", "leakage"), ("initial_estimate", "initial"),
                  ("velocity", "velocity"), ("velocity_scale", "velocity_scale"))
    KERNEL_BLOCK = (("rate", 3), ("rate_leak", 3), ("inv_vs", 1), ("inv_vbar2", 1))

    def kernel_block(self) -> np.ndarray:
        """Γ_f (3), Γ_f σ_f (3), 1/v_s, 1/v̄², shape (n, 8)."""
        return np.concatenate([self.adaptation_rate, self._rate_leak, self._inv_vs[:, None],
                               self._inv_vbar2[:, None]], axis=-1)

    def __post_init__(self):
        n = check_n_joints("FrictionCompensator", self.n_joints)
        set_field(self, "n_joints", n)
        for name, rule in (("adaptation_rate", "> 0"), ("leakage", ">= 0"), ("initial_estimate", ">= 0")):
            set_field(self, name, per_joint(f"FrictionCompensator.{name}", getattr(self, name), n,
                                            rule=rule, columns=3))
        vs = per_joint("FrictionCompensator.stribeck_velocity", self.stribeck_velocity, n, rule="> 0")
        set_field(self, "stribeck_velocity", vs)
        check_choice("FrictionCompensator.velocity", self.velocity, VELOCITIES)
        set_field(self, "_desired", self.velocity == "desired")
        inv_vs = 1.0 / vs
        inv_vs.setflags(write=False)
        set_field(self, "_inv_vs", inv_vs)
        vbar = upper_limit("FrictionCompensator.velocity_scale", self.velocity_scale, n)
        set_field(self, "velocity_scale", vbar)
        inv_vbar2 = 1.0 / (vbar * vbar)
        inv_vbar2.setflags(write=False)
        set_field(self, "_inv_vbar2", inv_vbar2)
        rate_leak = self.adaptation_rate * self.leakage
        rate_leak.setflags(write=False)
        set_field(self, "_rate_leak", rate_leak)

    def initial(self, batch: tuple[int, ...] = ()) -> np.ndarray:
        """θ̂_f(0), shape ``batch + (n, 3)``."""
        return np.broadcast_to(self.initial_estimate, tuple(batch) + self.initial_estimate.shape).copy()

    def regressor_of(self, sig: Sliding) -> np.ndarray:
        """φ_f, shape ``sig.v.shape + (3,)``."""
        v = sig.v_d if self._desired else sig.v
        return np.stack(friction_regressor.py_func(v, self._inv_vs), axis=-1)

    def torque(self, est: np.ndarray, sig: Sliding, phi: np.ndarray | None = None) -> np.ndarray:
        """+F̂_f = θ̂_fᵀ φ_f, shape like ``sig.s``, N or N·m (added to u_d)."""
        if phi is None:
            phi = self.regressor_of(sig)
        return friction_torque.py_func(est[..., 0], est[..., 1], est[..., 2], phi[..., 0], phi[..., 1],
                                       phi[..., 2])

    def derivative(self, est: np.ndarray, sig: Sliding, phi: np.ndarray | None = None) -> np.ndarray:
        """θ̂̇_f = −Γ_f ⊙ (s φ_f + σ_f ⊙ θ̂_f), shape like ``est``."""
        if phi is None:
            phi = self.regressor_of(sig)
        rate = leaky_rate.py_func(-(sig.s[..., None] * phi), est, self.adaptation_rate, self._rate_leak)
        rate[..., 2] = rate[..., 2] * viscous_normalization.py_func(phi[..., 2], self._inv_vbar2)
        return rate

    def project(self, est: np.ndarray) -> np.ndarray:
        """Clip onto θ̂_f ≥ 0 (returns a new array)."""
        return np.maximum(est, 0.0)

    def step(self, est: np.ndarray, sig: Sliding, phi: np.ndarray | None = None, dt: float = 1e-3) -> np.ndarray:
        """The next θ̂_f: explicit Euler over ``dt`` (s), projected onto θ̂_f ≥ 0."""
        return box_step.py_func(est, self.derivative(est, sig, phi), dt, 0.0, np.inf)
