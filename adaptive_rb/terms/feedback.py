"""Stateless feedback terms on s: linear −Γ s, finite-time −β|s|^γ sgn(s), switching −K sgn(s)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .._jit import law
from .._validate import per_joint
from ._common import check_exponent, check_n_joints, check_sign, set_field, sign_of
from .sliding import Sliding

__all__ = ["Feedback", "FiniteTimeTerm", "SwitchingTerm", "feedback_torque", "finite_time_torque",
           "switching_torque"]


@law
def feedback_torque(s, gain):
    """−Γ s."""
    return -gain * s


@law
def finite_time_torque(abs_s, sign_s, gain, exponent):
    """−β |s|^γ sgn(s), with ``sign_s`` the term's :func:`~._common.smooth_sign` of s."""
    return -gain * abs_s ** exponent * sign_s


@law
def switching_torque(sign_s, gain):
    """−K sgn(s), with ``sign_s`` the term's :func:`~._common.smooth_sign` of s."""
    return -gain * sign_s


@dataclass(frozen=True)
class Feedback:
    """Linear feedback on the filtered error, u = −Γ s (paper eqs. 16, 24, 41).

    Parameters
    ----------
    n_joints : int
    feedback_gain : float or ndarray, shape (n,)
        Γ > 0, N·s/m or N·m·s/rad.
    """

    n_joints: int
    feedback_gain: ArrayLike = 10.0

    KERNEL_BLOCK = (("gain", 1),)

    def kernel_block(self) -> np.ndarray:
        """Γ, shape (n, 1)."""
        return self.feedback_gain[:, None]

    def __post_init__(self):
        n = check_n_joints("Feedback", self.n_joints)
        set_field(self, "n_joints", n)
        set_field(self, "feedback_gain", per_joint("Feedback.feedback_gain", self.feedback_gain, n, rule="> 0"))

    def torque(self, sig: Sliding) -> np.ndarray:
        """−Γ s, shape like ``sig.s``, N or N·m."""
        return feedback_torque.py_func(sig.s, self.feedback_gain)


@dataclass(frozen=True)
class FiniteTimeTerm:
    """Finite-time term of Remark 1, u = −β |s|^γ ⊙ sgn(s), 0 < γ < 1.

    Parameters
    ----------
    n_joints : int
    gain : float or ndarray, shape (n,)
        β > 0, N or N·m per (m/s)^γ.
    exponent : float or ndarray, shape (n,)
        γ in (0, 1).
    sign : {"tanh", "exact"}
        sgn(s) as tanh(s/δ) (default) or the exact sign. |s|^γ is continuous at 0
        already; the option is kept for uniformity with the other terms.
    boundary_layer : float or ndarray, shape (n,)
        δ > 0, m/s or rad/s.
    """

    n_joints: int
    gain: ArrayLike = 0.5
    exponent: ArrayLike = 0.5
    sign: str = "tanh"
    boundary_layer: ArrayLike = 0.01

    #: The table of a preset's ``[controllers.NAME]`` holding this term's gains, and each field's key in
    #: it (field, key): the flat gain key is ``finite_time_KEY``; :func:`adaptive_rb.terms.from_gains`
    #: builds the term from them by keyword.
    TABLE = "finite_time"
    TABLE_KEYS = (("gain", "gain"), ("exponent", "exponent"))
    KERNEL_BLOCK = (("gain", 1), ("exponent", 1), ("inv_delta", 1))

    def kernel_block(self) -> np.ndarray:
        """β, γ, 1/δ, shape (n, 3)."""
        return np.stack([self.gain, self.exponent, self._inv_delta], axis=-1)

    def __post_init__(self):
        n = check_n_joints("FiniteTimeTerm", self.n_joints)
        set_field(self, "n_joints", n)
        set_field(self, "gain", per_joint("FiniteTimeTerm.gain", self.gain, n, rule="> 0"))
        set_field(self, "exponent", check_exponent("FiniteTimeTerm.exponent", self.exponent, n))
        set_field(self, "_inv_delta", check_sign("FiniteTimeTerm", self.sign, self.boundary_layer, n))
        set_field(self, "boundary_layer", per_joint("FiniteTimeTerm.boundary_layer", self.boundary_layer, n))
        set_field(self, "_exact", self.sign == "exact")

    def torque(self, sig: Sliding) -> np.ndarray:
        """−β |s|^γ ⊙ sgn(s), shape like ``sig.s``, N or N·m."""
        s = sig.s
        return finite_time_torque.py_func(np.abs(s), sign_of(s, self._exact, self._inv_delta), self.gain,
                                          self.exponent)


@dataclass(frozen=True)
class SwitchingTerm:
    """Classic sliding-mode switching, u = −K ⊙ sgn(s) (and −ζ sgn(s) of eq. 16).

    Parameters
    ----------
    n_joints : int
    gain : float or ndarray, shape (n,)
        K ≥ 0, N or N·m.
    sign : {"exact", "tanh"}
        Exact sgn(s) by default (the chattering reference); tanh(s/δ) optional.
    boundary_layer : float or ndarray, shape (n,)
        δ > 0, m/s or rad/s, used with ``sign="tanh"``.
    """

    n_joints: int
    gain: ArrayLike = 1.0
    sign: str = "exact"
    boundary_layer: ArrayLike = 0.01

    KERNEL_BLOCK = (("gain", 1), ("inv_delta", 1))

    def kernel_block(self) -> np.ndarray:
        """K, 1/δ, shape (n, 2)."""
        return np.stack([self.gain, self._inv_delta], axis=-1)

    def __post_init__(self):
        n = check_n_joints("SwitchingTerm", self.n_joints)
        set_field(self, "n_joints", n)
        set_field(self, "gain", per_joint("SwitchingTerm.gain", self.gain, n, rule=">= 0"))
        set_field(self, "_inv_delta", check_sign("SwitchingTerm", self.sign, self.boundary_layer, n))
        set_field(self, "boundary_layer", per_joint("SwitchingTerm.boundary_layer", self.boundary_layer, n))
        set_field(self, "_exact", self.sign == "exact")

    def torque(self, sig: Sliding) -> np.ndarray:
        """−K ⊙ sgn(s), shape like ``sig.s``, N or N·m."""
        return switching_torque.py_func(sign_of(sig.s, self._exact, self._inv_delta), self.gain)
