"""PD and PID baselines."""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .._jit import law
from .._validate import per_joint, positive_scalar
from ..reference import Reference
from ._inputs import check_batch, read_inputs

__all__ = ["PDController", "PIDController", "pd_law", "pid_integral"]


@law
def pd_law(q, v, q_d, v_d, kp, kd):
    """(e, ė, −K_p e − K_d ė) with e = q − q_d, ė = q̇ − q̇_d."""
    e = q - q_d
    e_dot = v - v_d
    return e, e_dot, -kp * e - kd * e_dot


@law
def pid_integral(u, integral, e, dt, ki, limit):
    """(u − I, the next I = clip(I + T K_i e, −I_max, I_max)): the integral term and its anti-windup step."""
    return u - integral, np.minimum(np.maximum(integral + dt * ki * e, -limit), limit)


def _gravity(robot, q: np.ndarray) -> np.ndarray:
    if q.ndim == 1:
        return robot.gravity(q)
    return np.array([robot.gravity(qb) for qb in q])


def _check_robot(owner: str, robot, n: int) -> None:
    if robot is not None and getattr(robot, "nv", None) != n:
        raise ValueError(f"{owner}.robot must have nv = {n} joints; got {robot!r}")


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
    robot : Robot, optional
        Adds the true gravity G(q) (Pinocchio) to u.

    Notes
    -----
    ``update`` accepts ``(n,)`` or ``(B, n)`` inputs; diagnostics ``e, e_dot, u``.
    """

    _owner = "PDController"

    def __init__(self, n_joints: int, dt: float, kp: ArrayLike = 100.0, kd: ArrayLike = 20.0, robot=None):
        self.n_joints = int(n_joints)
        self.dt = positive_scalar(f"{self._owner}.dt", dt)
        self.kp = per_joint(f"{self._owner}.kp", kp, self.n_joints, rule=">= 0")
        self.kd = per_joint(f"{self._owner}.kd", kd, self.n_joints, rule=">= 0")
        _check_robot(self._owner, robot, self.n_joints)
        self.robot = robot
        self._diag: dict[str, np.ndarray] = {}
        self._shape = None

    def reset(self, batch: int | None = None) -> None:
        """Forget the last step; ``batch=B`` fixes the batch size."""
        b = check_batch(self._owner, batch)
        self._shape = None if b is None else b + (self.n_joints,)
        self._diag = {}

    def _pd(self, t, q, v, ref):
        q, v, q_d, v_d, _ = read_inputs(self._owner, self.n_joints, self._shape, t, q, v, ref)
        self._shape = q.shape
        e, e_dot, u = pd_law.py_func(q, v, q_d, v_d, self.kp, self.kd)
        if self.robot is not None:
            u = u + _gravity(self.robot, q)
        return e, e_dot, u

    def update(self, t: float, q: np.ndarray, v: np.ndarray, ref: Reference) -> np.ndarray:
        """The command u, shape like ``q``, N or N·m."""
        e, e_dot, u = self._pd(t, q, v, ref)
        self._diag = {"e": e, "e_dot": e_dot, "u": u}
        return u

    @property
    def diagnostics(self) -> dict[str, np.ndarray]:
        return self._diag


class PIDController(PDController):
    """u = −K_p e − K_d ė − I (+ G(q)), I = K_i ∫ e dt clamped to ±``integral_limit`` (anti-windup).

    Parameters
    ----------
    n_joints : int
    dt : float
        Control period, s.
    kp, kd : float or ndarray, shape (n,)
        As in :class:`PDController`.
    ki : float or ndarray, shape (n,)
        ≥ 0, N/(m·s) or N·m/(rad·s).
    integral_limit : float or ndarray, shape (n,)
        > 0 (inf: no clamp), N or N·m: bound on the integral torque |I|.
    robot : Robot, optional
        Gravity compensation.

    Notes
    -----
    The integral torque advances by explicit Euler after u is formed,
    I ← clip(I + T K_i e, −I_max, I_max), so the clamp is the anti-windup.
    Diagnostics ``e, e_dot, u_integral, u``.
    """

    _owner = "PIDController"

    def __init__(self, n_joints: int, dt: float, kp: ArrayLike = 100.0, kd: ArrayLike = 20.0,
                 ki: ArrayLike = 0.0, integral_limit: ArrayLike = np.inf, robot=None):
        super().__init__(n_joints, dt, kp, kd, robot)
        self.ki = per_joint(f"{self._owner}.ki", ki, self.n_joints, rule=">= 0")
        lim = np.array(integral_limit, dtype=float)
        if lim.ndim == 0:
            lim = np.full(self.n_joints, float(lim))
        if lim.shape != (self.n_joints,) or np.any(np.isnan(lim)) or np.any(lim <= 0):
            raise ValueError(f"{self._owner}.integral_limit must be > 0 (inf allowed), a scalar or shape "
                             f"({self.n_joints},); got {integral_limit!r}")
        self.integral_limit = lim
        self._integral = None

    def reset(self, batch: int | None = None) -> None:
        super().reset(batch)
        self._integral = None if self._shape is None else np.zeros(self._shape)

    def update(self, t: float, q: np.ndarray, v: np.ndarray, ref: Reference) -> np.ndarray:
        """The command u, shape like ``q``, N or N·m."""
        e, e_dot, u = self._pd(t, q, v, ref)
        if self._integral is None:
            self._integral = np.zeros(self._shape)
        integral = self._integral
        u, self._integral = pid_integral.py_func(u, integral, e, self.dt, self.ki, self.integral_limit)
        self._diag = {"e": e, "e_dot": e_dot, "u_integral": -integral, "u": u}
        return u
