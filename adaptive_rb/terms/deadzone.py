"""Adaptive deadzone inverse, paper eqs. (3)–(5), (29)–(30)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .._validate import per_joint
from ._common import check_n_joints, set_field, upper_limit
from .sliding import Sliding

__all__ = ["DeadzoneInverse"]


@dataclass(frozen=True)
class DeadzoneInverse:
    """Certainty-equivalence deadzone inverse with adapted widths d̂_r ≥ 0 ≥ d̂_l.

    The estimate has shape ``(..., n, 2)``: column 0 is d̂_r (``deadzone_right``),
    column 1 is d̂_l (``deadzone_left``), N or N·m.

    Parameters
    ----------
    n_joints : int
    adaptation_rate : float or ndarray, shape (2,) or (n, 2)
        [γ_r, γ_l] ≥ 0 (0 gives a fixed inverse at the initial widths).
    leakage : float or ndarray, shape (2,) or (n, 2)
        [σ_r, σ_l] ≥ 0.
    initial_right : float or ndarray, shape (n,)
        d̂_r(0) ≥ 0, N or N·m.
    initial_left : float or ndarray, shape (n,)
        d̂_l(0) ≤ 0, N or N·m.
    width_limit : float or ndarray, shape (2,) or (n, 2)
        [d̄_r, d̄_l] > 0, N or N·m: the projection keeps d̂_r ≤ d̄_r and d̂_l ≥ −d̄_l (a drive
        datasheet's largest deadzone; inf, the default: no bound).

    Notes
    -----
    ::

        p_i = 1 if u_d,i > 0 else 0                                      (4)
        u_i = (u_d,i + d̂_r,i) p_i + (u_d,i + d̂_l,i)(1 − p_i)            (3)
        D(u) − u_d = −d̃_r p − d̃_l (1 − p),  d̃ = d − d̂                   (5)
        d̂̇_r = −γ_r (s p + σ_r d̂_r),        projected onto 0 ≤ d̂_r ≤ d̄_r      (29)
        d̂̇_l = −γ_l (s (1 − p) + σ_l d̂_l),  projected onto −d̄_l ≤ d̂_l ≤ 0    (30)

    The upper bound is the control review's H1 remedy: while feedback dominates u_d the
    width sum d̂_r − d̂_l only grows (a sampled relay feeding its own chatter), and leakage
    alone only slows that; the box stops it at the datasheet's width.

    As for friction, the paper's |s| is replaced by s (the Lyapunov step
    needs the sign).
    """

    n_joints: int
    adaptation_rate: ArrayLike = 1.0
    leakage: ArrayLike = 0.01
    initial_right: ArrayLike = 0.0
    initial_left: ArrayLike = 0.0
    width_limit: ArrayLike = np.inf

    def __post_init__(self):
        n = check_n_joints("DeadzoneInverse", self.n_joints)
        set_field(self, "n_joints", n)
        for name in ("adaptation_rate", "leakage"):
            set_field(self, name, per_joint(f"DeadzoneInverse.{name}", getattr(self, name), n,
                                            rule=">= 0", columns=2))
        set_field(self, "initial_right",
                  per_joint("DeadzoneInverse.initial_right", self.initial_right, n, rule=">= 0"))
        set_field(self, "initial_left",
                  per_joint("DeadzoneInverse.initial_left", self.initial_left, n, rule="<= 0"))
        set_field(self, "width_limit", upper_limit("DeadzoneInverse.width_limit", self.width_limit, n, columns=2))
        for side, col, init in (("initial_right", 0, self.initial_right), ("initial_left", 1, -self.initial_left)):
            if np.any(init > self.width_limit[:, col]):
                i = int(np.argmax(init - self.width_limit[:, col]))
                raise ValueError(f"DeadzoneInverse.{side} must be within width_limit; got |{init[i]:.6g}| > "
                                 f"{self.width_limit[i, col]:.6g} at joint {i}")
        rate_leak = self.adaptation_rate * self.leakage
        rate_leak.setflags(write=False)
        set_field(self, "_rate_leak", rate_leak)
        lower = np.stack([np.zeros(n), -self.width_limit[:, 1]], axis=-1)
        upper = np.stack([self.width_limit[:, 0], np.zeros(n)], axis=-1)
        lower.setflags(write=False)
        upper.setflags(write=False)
        set_field(self, "_lower", lower)
        set_field(self, "_upper", upper)

    def initial(self, batch: tuple[int, ...] = ()) -> np.ndarray:
        """[d̂_r(0), d̂_l(0)], shape ``batch + (n, 2)``."""
        d0 = np.stack([self.initial_right, self.initial_left], axis=-1)
        return np.broadcast_to(d0, tuple(batch) + d0.shape).copy()

    @staticmethod
    def active(u_d: np.ndarray) -> np.ndarray:
        """p = 1 where u_d > 0 else 0 (eq. 4), float, shape like ``u_d``."""
        return (u_d > 0).astype(float)

    def command(self, est: np.ndarray, u_d: np.ndarray) -> np.ndarray:
        """u = D̂⁻¹(u_d) = u_d + d̂_r p + d̂_l (1 − p), shape like ``u_d``, N or N·m."""
        return u_d + np.where(u_d > 0, est[..., 0], est[..., 1])

    def derivative(self, est: np.ndarray, sig: Sliding, u_d: np.ndarray) -> np.ndarray:
        """[d̂̇_r, d̂̇_l] = −γ ⊙ ([s p, s (1 − p)] + σ ⊙ d̂), shape like ``est``."""
        sp = np.empty(est.shape)
        sp[..., 0] = sig.s * (u_d > 0)
        sp[..., 1] = sig.s - sp[..., 0]
        return -self.adaptation_rate * sp - self._rate_leak * est

    def project(self, est: np.ndarray) -> np.ndarray:
        """Clip onto d̄_r ≥ d̂_r ≥ 0 ≥ d̂_l ≥ −d̄_l (returns a new array)."""
        return np.minimum(np.maximum(est, self._lower), self._upper)
