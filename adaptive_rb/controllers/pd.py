"""PD and PID baselines."""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .._validate import per_joint, positive_scalar
from ..reference import Reference

__all__ = ["PDController"]


class PDController:
    """u = −K_p e − K_d ė (+ G(q) if a robot is given for gravity compensation).

    Parameters
    ----------
    n_joints : int
    dt : float
        Control period, s.
    kp : float or ndarray, shape (n,)
        N/m or N·m/rad, ≥ 0.
    kd : float or ndarray, shape (n,)
        N·s/m or N·m·s/rad, ≥ 0.
    """

    def __init__(self, n_joints: int, dt: float, kp: ArrayLike, kd: ArrayLike):
        self.n_joints = int(n_joints)
        self.dt = positive_scalar("PDController.dt", dt)
        self.kp = per_joint("PDController.kp", kp, self.n_joints, rule=">= 0")
        self.kd = per_joint("PDController.kd", kd, self.n_joints, rule=">= 0")
        self._diag: dict[str, np.ndarray] = {}

    def reset(self) -> None:
        self._diag = {}

    def update(self, t: float, q: np.ndarray, v: np.ndarray, ref: Reference) -> np.ndarray:
        e = q - ref.q
        e_dot = v - ref.v
        u = -self.kp * e - self.kd * e_dot
        self._diag = {"e": e, "e_dot": e_dot}
        return u

    @property
    def diagnostics(self) -> dict[str, np.ndarray]:
        return self._diag
