"""Adaptive deadzone inverse, paper eqs. (3)–(5), (29)–(30)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .._jit import law
from .._validate import per_joint
from ._common import box_step, check_n_joints, set_field, upper_limit
from .sliding import Sliding

__all__ = ["DeadzoneInverse", "deadzone_command", "deadzone_rates", "NO_SIDE"]

#: The side before the first command: no deadzone update from s(0).
NO_SIDE = -1.0


@law
def deadzone_command(u_d, d_r, d_l):
    """u = D̂⁻¹(u_d) = u_d + d̂_r p + d̂_l (1 − p), p = [u_d > 0] (eqs. 3–4); N or N·m, shape of u_d."""
    right = u_d > 0.0
    return u_d + (right * d_r + (1.0 - right) * d_l)


@law
def deadzone_side(u_d):
    """p = 1.0 where u_d > 0, else 0.0 (eq. 4): the side of the inverse a command used."""
    return (u_d > 0.0) * 1.0


@law
def deadzone_rates(s, side, d_r, d_l, rate_r, rate_l, rate_leak_r, rate_leak_l):
    """(d̂̇_r, d̂̇_l) = (−γ_r s p⁻ − γ_r σ_r d̂_r, −γ_l s (1 − p⁻) − γ_l σ_l d̂_l) (eqs. 29–30, sampled).

    ``side`` is p⁻, the side of the previous command (:func:`deadzone_side`; ``NO_SIDE`` before
    the first): s_k is the first sample that shows what u_{k−1} did (see the class Notes).
    """
    s_r = s * (side == 1.0)
    s_l = s * (side == 0.0)
    return -rate_r * s_r - rate_leak_r * d_r, -rate_l * s_l - rate_leak_l * d_l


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

    *Sampled, the update pairs s_k with p_{k−1}*, the side of the command u_{k−1} whose effect
    s_k is the first sample to show (m (s_k − s_{k−1}) = T (… − d̃ p_{k−1})): that is the
    discrete-time gradient of ½ m s², as (29)–(30) are the continuous one. Pairing s_k with p_k
    instead correlates the update with the feedback's own sign (u_d ≈ −Γ s, so p_k = 1 exactly
    when s_k < 0): every sample of a period-2 chatter then raises the width sum d̂_r − d̂_l, a
    sampled relay that feeds itself. On the XY table with the deadzone only, no noise, zero
    leakage and the model-scaled rates, that pairing took d̂_r from 6.1/3.2 N at 10 s to the bound
    (120/59.7 N) by 60 s; paired with p_{k−1} it stays at 6.6/3.5 N (true 6/3) and d̂_l at
    −4.6/−2.5 N (true −4/−2) through 90 s (tests/test_scaling.py). That 9–23 % excess is the
    sampled law's fixed point, not a transient: at a half and a quarter of the rate the estimates
    reach the same 6.6/3.5 N and −4.6/−2.5 N by 90 s.

    *Why it settles high, and what removes it.* With the deadzone compensated alone u_d has no
    feed-forward, so it is odd in s (sgn u_d = −sgn s on every step) and the tracking error carries
    the reference's whole inertial demand M q̈_d, whose sign is the side p. The update then correlates
    the side with an error the widths did not cause, and the widths absorb part of that demand as a
    relay in phase with it (the excess scales with the demand, not with γ). Given the model's inverse dynamics along the reference as a feed-forward
    (``feedforward="inverse_dynamics"``, RNEA(q_d, q̇_d, q̈_d), the desired compensation of
    Sadegh & Horowitz 1990 and Hu, Yao & Wang 2011), that demand leaves the error and the same law,
    p_{k−1} pairing unchanged, converges: 5.99 / 3.00 N and −4.00 / −2.00 N at 20 s, within 0.2 %
    of the true 6 / 3 and −4 / −2 N (tests/test_scaling.py).

    The upper bound is a datasheet's bound on the estimate (a drift from a transient or an
    infeasible reference stops there).

    As for friction, the paper's |s| is replaced by s (the Lyapunov step
    needs the sign).
    """

    n_joints: int
    adaptation_rate: ArrayLike = 1.0
    leakage: ArrayLike = 0.01
    initial_right: ArrayLike = 0.0
    initial_left: ArrayLike = 0.0
    width_limit: ArrayLike = np.inf

    #: The table of a preset's ``[controllers.NAME]`` holding this term's gains, and each field's key in
    #: it (field, key): the flat gain key is ``deadzone_KEY``; :func:`adaptive_rb.terms.from_gains`
    #: builds the term from them by keyword.
    TABLE = "deadzone"
    TABLE_KEYS = (("adaptation_rate", "adaptation_rate"), ("leakage", "leakage"), ("initial_right", "initial_right"),
                  ("initial_left", "initial_left"), ("width_limit", "limit"))
    KERNEL_BLOCK = (("rate", 2), ("rate_leak", 2), ("limit", 2))

    def kernel_block(self) -> np.ndarray:
        """[γ_r, γ_l], [γ_r σ_r, γ_l σ_l], [d̄_r, d̄_l], shape (n, 6)."""
        return np.concatenate([self.adaptation_rate, self._rate_leak, self.width_limit], axis=-1)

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
    def initial_side(batch: tuple[int, ...], n: int) -> np.ndarray:
        """p⁻ before the first command: :data:`NO_SIDE`, shape ``batch + (n,)``."""
        return np.full(tuple(batch) + (n,), NO_SIDE)

    @staticmethod
    def side(u_d: np.ndarray) -> np.ndarray:
        """p = 1.0 where u_d > 0 else 0.0 (eq. 4), shape like ``u_d``: the next update's p⁻."""
        return deadzone_side.py_func(u_d)

    def command(self, est: np.ndarray, u_d: np.ndarray) -> np.ndarray:
        """u = D̂⁻¹(u_d) = u_d + d̂_r p + d̂_l (1 − p), shape like ``u_d``, N or N·m."""
        return deadzone_command.py_func(u_d, est[..., 0], est[..., 1])

    def derivative(self, est: np.ndarray, sig: Sliding, side: np.ndarray) -> np.ndarray:
        """[d̂̇_r, d̂̇_l] with p⁻ = ``side`` (the previous command's :meth:`side`), shape like ``est``."""
        rate, rl = self.adaptation_rate, self._rate_leak
        d_r, d_l = deadzone_rates.py_func(sig.s, side, est[..., 0], est[..., 1], rate[:, 0], rate[:, 1], rl[:, 0],
                                          rl[:, 1])
        return np.stack([d_r, d_l], axis=-1)

    def project(self, est: np.ndarray) -> np.ndarray:
        """Clip onto d̄_r ≥ d̂_r ≥ 0 ≥ d̂_l ≥ −d̄_l (returns a new array)."""
        return np.minimum(np.maximum(est, self._lower), self._upper)

    def step(self, est: np.ndarray, sig: Sliding, side: np.ndarray, dt: float) -> np.ndarray:
        """The next estimate: explicit Euler over ``dt`` (s), then the projection (:func:`box_step`)."""
        return box_step.py_func(est, self.derivative(est, sig, side), dt, self._lower, self._upper)
