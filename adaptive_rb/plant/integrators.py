"""Fixed-step integrators for q̈ = f(q, q̇) with an optional internal friction state z.

``deriv(q, v, z) -> (a, z_dot)`` gives the acceleration (shape ``(n,)``) and the
friction state's derivative (``None`` when the plant has none). All joints are
1-dof revolute or prismatic, so the configuration space is a vector space and
``q + h v`` is Pinocchio's ``integrate``.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

__all__ = ["INTEGRATORS", "rk4_step", "semi_implicit_euler_step", "recording"]

Deriv = Callable[[np.ndarray, np.ndarray, "np.ndarray | None"], tuple]


def rk4_step(q, v, z, h: float, deriv: Deriv):
    """Classic fourth-order Runge–Kutta step of size ``h`` (s); returns ``(q, v, z)``."""
    a1, z1 = deriv(q, v, z)
    h2 = 0.5 * h
    v2 = v + h2 * a1
    a2, z2 = deriv(q + h2 * v, v2, None if z is None else z + h2 * z1)
    v3 = v + h2 * a2
    a3, z3 = deriv(q + h2 * v2, v3, None if z is None else z + h2 * z2)
    v4 = v + h * a3
    a4, z4 = deriv(q + h * v3, v4, None if z is None else z + h * z3)
    h6 = h / 6.0
    q_new = q + h6 * (v + 2.0 * v2 + 2.0 * v3 + v4)
    v_new = v + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    z_new = None if z is None else z + h6 * (z1 + 2.0 * z2 + 2.0 * z3 + z4)
    return q_new, v_new, z_new


def semi_implicit_euler_step(q, v, z, h: float, deriv: Deriv):
    """Semi-implicit (symplectic) Euler: v⁺ = v + h a(q, v), q⁺ = q + h v⁺."""
    a, zd = deriv(q, v, z)
    v_new = v + h * a
    return q + h * v_new, v_new, None if z is None else z + h * zd


def recording(deriv: Deriv) -> tuple[Deriv, list]:
    """``deriv`` that keeps its first and last accelerations in ``last``: v̇ at the step's start and
    (RK4's stage 4) the estimate at its end, for the crossing search inside a step (Euler has one
    stage, so both are the same). Used by :class:`~adaptive_rb.plant.Plant` and the batch alike.

    Returns
    -------
    recorded : callable
        ``recorded(q, v, z) -> (a, z_dot)``, as ``deriv``.
    last : list
        ``[a_first, a_last]``, each shape like ``a`` (None until the first call).
    """
    last = [None, None]

    def recorded(q, v, z):
        a, zd = deriv(q, v, z)
        if last[0] is None:
            last[0] = a
        last[1] = a
        return a, zd
    return recorded, last


INTEGRATORS = {"rk4": rk4_step, "euler": semi_implicit_euler_step, "semi_implicit_euler": semi_implicit_euler_step}
