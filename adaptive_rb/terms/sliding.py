"""The filtered error (sliding variable) of paper eqs. (9)–(12), (19)–(20).

    e = q − q_d,   ė = q̇ − q̇_d
    q̇_r = q̇_d − Λ e,   q̈_r = q̈_d − Λ ė
    s = ė + Λ e  (= q̇ − q̇_r)
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from .._jit import law
from .._validate import per_joint
from ._common import check_n_joints, set_field

__all__ = ["Sliding", "SlidingSurface", "sliding_errors"]


@law
def sliding_errors(q, v, q_d, v_d, a_d, slope):
    """(e, ė, s, q̇_r, q̈_r) of the module's equations, each shaped like ``q``."""
    e = q - q_d
    e_dot = v - v_d
    lam_e = slope * e
    return e, e_dot, e_dot + lam_e, v_d - lam_e, a_d - slope * e_dot


class Sliding(NamedTuple):
    """The error signals of one control step, computed once and shared by every term.

    Every array has the shape of the measured ``q``: ``(n,)``, or ``(B, n)`` for a
    batch of plants.

    Attributes
    ----------
    t : float
        Time, s.
    e : ndarray
        e = q − q_d, m or rad.
    e_dot : ndarray
        ė = q̇ − q̇_d, m/s or rad/s.
    s : ndarray
        s = ė + Λ e, m/s or rad/s.
    v_r : ndarray
        q̇_r = q̇_d − Λ e (the paper's ṙ), m/s or rad/s.
    a_r : ndarray
        q̈_r = q̈_d − Λ ė (the paper's r̈), m/s² or rad/s².
    v : ndarray
        Measured velocity q̇, m/s or rad/s.
    v_d : ndarray
        Desired velocity q̇_d, m/s or rad/s.
    """

    t: float
    e: np.ndarray
    e_dot: np.ndarray
    s: np.ndarray
    v_r: np.ndarray
    a_r: np.ndarray
    v: np.ndarray
    v_d: np.ndarray


@dataclass(frozen=True)
class SlidingSurface:
    """s = ė + Λ e with slope Λ = diag(λ_i) > 0.

    Parameters
    ----------
    n_joints : int
    slope : float or ndarray, shape (n,)
        λ > 0, 1/s.
    """

    n_joints: int
    slope: ArrayLike = 10.0

    #: The compiled kernels' per-joint parameter block: (name, width) in column order.
    KERNEL_BLOCK = (("slope", 1),)

    def kernel_block(self) -> np.ndarray:
        """The :data:`KERNEL_BLOCK` columns, shape (n, 1)."""
        return self.slope[:, None]

    def __post_init__(self):
        n = check_n_joints("SlidingSurface", self.n_joints)
        set_field(self, "n_joints", n)
        set_field(self, "slope", per_joint("SlidingSurface.slope", self.slope, n, rule="> 0"))

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray,
                 a_d: np.ndarray) -> Sliding:
        """The error signals at time ``t`` (s) for measured ``q``, ``v`` and the reference.

        Parameters
        ----------
        t : float
        q, v : ndarray, shape (n,) or (B, n)
        q_d, v_d, a_d : ndarray, shape (n,) or (B, n)
            Desired position, velocity, acceleration.

        Returns
        -------
        Sliding
        """
        return Sliding(t, *sliding_errors.py_func(q, v, q_d, v_d, a_d, self.slope), v, v_d)
