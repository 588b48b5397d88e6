"""The servo nonlinearities of the plant: friction, deadzone, saturation, sensors, disturbance.

Each is a small frozen object with per-joint parameters (shape ``(n,)``; a
scalar broadcasts), validated at construction. Units are SI: forces in N for
prismatic joints and N·m for revolute ones, velocities in m/s or rad/s.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from numpy.typing import ArrayLike

from ._validate import per_joint

__all__ = ["TustinFriction", "LuGreFriction", "Deadzone", "Saturation", "Sensor", "Disturbance"]


def _set(obj, name, value):
    object.__setattr__(obj, name, value)


@dataclass(frozen=True)
class TustinFriction:
    """Tustin friction (paper eq. 6) with stiction, per joint.

    F_f(v) = [F_c + (F_s − F_c) exp(−(v/v_s)²)] sgn(v) + F_v v

    At v = 0 the plant sticks while the net force on the joint is below F_s
    (resolved by :class:`~adaptive_rb.plant.Plant`); this object only gives the
    sliding force.

    Parameters
    ----------
    coulomb : float or ndarray, shape (n,)
        F_c ≥ 0, N or N·m.
    static : float or ndarray, shape (n,)
        F_s ≥ F_c, N or N·m.
    viscous : float or ndarray, shape (n,)
        F_v ≥ 0, N·s/m or N·m·s/rad.
    stribeck_velocity : float or ndarray, shape (n,)
        v_s > 0, m/s or rad/s.
    n_joints : int
    """

    coulomb: ArrayLike
    static: ArrayLike
    viscous: ArrayLike
    stribeck_velocity: ArrayLike
    n_joints: int

    def __post_init__(self):
        n = self.n_joints
        _set(self, "coulomb", per_joint("TustinFriction.coulomb", self.coulomb, n, rule=">= 0"))
        _set(self, "static", per_joint("TustinFriction.static", self.static, n, rule=">= 0"))
        _set(self, "viscous", per_joint("TustinFriction.viscous", self.viscous, n, rule=">= 0"))
        _set(self, "stribeck_velocity",
             per_joint("TustinFriction.stribeck_velocity", self.stribeck_velocity, n, rule="> 0"))
        if np.any(self.static < self.coulomb):
            raise ValueError(f"TustinFriction.static must be >= coulomb; got static {self.static}, "
                             f"coulomb {self.coulomb}")

    def magnitude(self, v: np.ndarray) -> np.ndarray:
        """F_c + (F_s − F_c) exp(−(v/v_s)²), the Coulomb–Stribeck level at speed |v|."""
        x = v / self.stribeck_velocity
        return self.coulomb + (self.static - self.coulomb) * np.exp(-x * x)

    def force(self, v: np.ndarray) -> np.ndarray:
        """Sliding friction F_f(v), shape like ``v`` (zero Coulomb part at exactly v = 0)."""
        return self.magnitude(v) * np.sign(v) + self.viscous * v


@dataclass(frozen=True)
class LuGreFriction:
    """LuGre dynamic friction (Canudas de Wit et al. 1995), an alternative plant model.

    ż = v − σ_0 |v| z / g(v),  g(v) = F_c + (F_s − F_c) exp(−(v/v_s)²)
    F = σ_0 z + σ_1 ż + σ_2 v

    It has pre-sliding (bristle) dynamics and so faces the Tustin-based
    compensator with friction it does not model.

    Parameters
    ----------
    coulomb, static, stribeck_velocity : float or ndarray, shape (n,)
        As in :class:`TustinFriction`.
    stiffness : float or ndarray, shape (n,)
        σ_0 > 0, N/m or N·m/rad (bristle stiffness).
    damping : float or ndarray, shape (n,)
        σ_1 ≥ 0, N·s/m or N·m·s/rad (bristle damping).
    viscous : float or ndarray, shape (n,)
        σ_2 ≥ 0.
    n_joints : int
    """

    coulomb: ArrayLike
    static: ArrayLike
    stribeck_velocity: ArrayLike
    stiffness: ArrayLike
    damping: ArrayLike
    viscous: ArrayLike
    n_joints: int

    def __post_init__(self):
        n = self.n_joints
        for name, rule in (("coulomb", ">= 0"), ("static", ">= 0"), ("stribeck_velocity", "> 0"),
                           ("stiffness", "> 0"), ("damping", ">= 0"), ("viscous", ">= 0")):
            _set(self, name, per_joint(f"LuGreFriction.{name}", getattr(self, name), n, rule=rule))
        if np.any(self.static < self.coulomb):
            raise ValueError(f"LuGreFriction.static must be >= coulomb; got static {self.static}, "
                             f"coulomb {self.coulomb}")

    def z_dot(self, z: np.ndarray, v: np.ndarray) -> np.ndarray:
        x = v / self.stribeck_velocity
        g = self.coulomb + (self.static - self.coulomb) * np.exp(-x * x)
        return v - self.stiffness * np.abs(v) * z / g

    def force(self, z: np.ndarray, v: np.ndarray) -> np.ndarray:
        return self.stiffness * z + self.damping * self.z_dot(z, v) + self.viscous * v


@dataclass(frozen=True)
class Deadzone:
    """Asymmetric deadzone (paper eq. 2).

    D(u) = m_r (u − d_r) for u ≥ d_r; 0 for d_l < u < d_r; m_l (u − d_l) for u ≤ d_l.

    Parameters
    ----------
    right : float or ndarray, shape (n,)
        d_r ≥ 0, N or N·m.
    left : float or ndarray, shape (n,)
        d_l ≤ 0, N or N·m.
    slope_right, slope_left : float or ndarray, shape (n,)
        m_r, m_l > 0 (1 in the paper's Assumption 3).
    n_joints : int
    """

    right: ArrayLike
    left: ArrayLike
    n_joints: int
    slope_right: ArrayLike = 1.0
    slope_left: ArrayLike = 1.0

    def __post_init__(self):
        n = self.n_joints
        _set(self, "right", per_joint("Deadzone.right", self.right, n, rule=">= 0"))
        _set(self, "left", per_joint("Deadzone.left", self.left, n, rule="<= 0"))
        _set(self, "slope_right", per_joint("Deadzone.slope_right", self.slope_right, n, rule="> 0"))
        _set(self, "slope_left", per_joint("Deadzone.slope_left", self.slope_left, n, rule="> 0"))

    def apply(self, u: np.ndarray) -> np.ndarray:
        """D(u), shape like ``u``."""
        return np.where(u >= self.right, self.slope_right * (u - self.right),
                        np.where(u <= self.left, self.slope_left * (u - self.left), 0.0))


@dataclass(frozen=True)
class Saturation:
    """Actuator saturation |u| ≤ u_max.

    Parameters
    ----------
    limit : float or ndarray, shape (n,)
        u_max > 0 (``inf`` for none), N or N·m.
    n_joints : int
    """

    limit: ArrayLike
    n_joints: int

    def __post_init__(self):
        lim = np.broadcast_to(np.asarray(self.limit, dtype=float), (self.n_joints,)) \
            if np.ndim(self.limit) == 0 else np.asarray(self.limit, dtype=float)
        if lim.shape != (self.n_joints,):
            raise ValueError(f"Saturation.limit must be a scalar or have shape ({self.n_joints},); "
                             f"got shape {lim.shape}")
        if np.any(np.isnan(lim)) or np.any(lim <= 0):
            raise ValueError(f"Saturation.limit must be > 0 (inf for none); got {lim}")
        _set(self, "limit", lim.copy())

    def apply(self, u: np.ndarray) -> np.ndarray:
        return np.clip(u, -self.limit, self.limit)


@dataclass(frozen=True)
class Sensor:
    """Encoder quantization, seeded Gaussian noise and the velocity estimate.

    q_meas = resolution · round(q / resolution) + N(0, position_noise²)
    v_meas = v + N(0, velocity_noise²)                       (velocity="true")
    v_meas = low-pass((q_meas[k] − q_meas[k−1]) / T)          (velocity="difference")

    Parameters
    ----------
    n_joints : int
    resolution : float or ndarray, shape (n,)
        Encoder count, m or rad (0 for an ideal sensor).
    position_noise, velocity_noise : float or ndarray, shape (n,)
        Standard deviations, m or rad, m/s or rad/s.
    velocity : {"true", "difference"}
        Where the measured velocity comes from.
    velocity_cutoff : float
        Cut-off of the first-order low-pass on the differenced velocity, rad/s
        (``inf``: no filter).
    seed : int
    """

    n_joints: int
    resolution: ArrayLike = 0.0
    position_noise: ArrayLike = 0.0
    velocity_noise: ArrayLike = 0.0
    velocity: str = "true"
    velocity_cutoff: float = float("inf")
    seed: int = 0

    def __post_init__(self):
        n = self.n_joints
        _set(self, "resolution", per_joint("Sensor.resolution", self.resolution, n, rule=">= 0"))
        _set(self, "position_noise", per_joint("Sensor.position_noise", self.position_noise, n, rule=">= 0"))
        _set(self, "velocity_noise", per_joint("Sensor.velocity_noise", self.velocity_noise, n, rule=">= 0"))
        if self.velocity not in ("true", "difference"):
            raise ValueError(f"Sensor.velocity must be 'true' or 'difference'; got {self.velocity!r}")
        if not float(self.velocity_cutoff) > 0:
            raise ValueError(f"Sensor.velocity_cutoff must be > 0 rad/s; got {self.velocity_cutoff!r}")

    @property
    def ideal(self) -> bool:
        return (self.velocity == "true" and not np.any(self.resolution) and not np.any(self.position_noise)
                and not np.any(self.velocity_noise))

    def quantize(self, q: np.ndarray) -> np.ndarray:
        """Round to the nearest count: |q − quantize(q)| ≤ resolution / 2."""
        r = self.resolution
        return np.where(r > 0, np.round(q / np.where(r > 0, r, 1.0)) * r, q)


@dataclass(frozen=True)
class Disturbance:
    """External disturbance F_d(t), the sum of its components, shape ``(n,)``.

    F_d(t) = constant + amplitude · sin(frequency · t + phase) + step · [t ≥ step_time] + function(t)

    It enters the plant as in eq. (1): M q̈ + C q̇ + G + F_f + F_d = D(u).

    Parameters
    ----------
    n_joints : int
    constant, amplitude, step : float or ndarray, shape (n,)
        N or N·m.
    frequency : float or ndarray, shape (n,)
        rad/s.
    phase : float or ndarray, shape (n,)
        rad.
    step_time : float or ndarray, shape (n,)
        s (``inf``: no step).
    function : callable, optional
        ``f(t) -> (n,)``, added to the rest.
    """

    n_joints: int
    constant: ArrayLike = 0.0
    amplitude: ArrayLike = 0.0
    frequency: ArrayLike = 0.0
    phase: ArrayLike = 0.0
    step: ArrayLike = 0.0
    step_time: ArrayLike = float("inf")
    function: Callable[[float], ArrayLike] | None = field(default=None, compare=False)

    def __post_init__(self):
        n = self.n_joints
        for name in ("constant", "amplitude", "frequency", "phase", "step"):
            _set(self, name, per_joint(f"Disturbance.{name}", getattr(self, name), n))
        st = np.broadcast_to(np.asarray(self.step_time, dtype=float), (n,)).copy() \
            if np.ndim(self.step_time) == 0 else np.asarray(self.step_time, dtype=float)
        if st.shape != (n,) or np.any(np.isnan(st)):
            raise ValueError(f"Disturbance.step_time must be a scalar or shape ({n},) without NaN; got {st}")
        _set(self, "step_time", st)
        if self.function is not None and not callable(self.function):
            raise ValueError(f"Disturbance.function must be callable; got {self.function!r}")
        _set(self, "is_zero", self.function is None and not (np.any(self.constant) or np.any(self.amplitude)
                                                              or np.any(self.step)))

    def __call__(self, t: float) -> np.ndarray:
        d = self.constant + self.amplitude * np.sin(self.frequency * t + self.phase) \
            + np.where(t >= self.step_time, self.step, 0.0)
        if self.function is not None:
            extra = np.asarray(self.function(t), dtype=float)
            if extra.shape != (self.n_joints,) or not np.all(np.isfinite(extra)):
                raise ValueError(f"Disturbance.function must return a finite array of shape "
                                 f"({self.n_joints},); got {extra!r} at t = {t:.6g} s")
            d = d + extra
        return d
