"""The servo nonlinearities of the plant: friction, deadzone, saturation, sensors, disturbance.

Each is a small frozen object with per-joint parameters (shape ``(n,)``; a
scalar broadcasts), validated at construction. Units are SI: forces in N for
prismatic joints and N·m for revolute ones, velocities in m/s or rad/s.

The laws themselves are written once, here: the Stribeck curve and Tustin's and LuGre's
friction (:func:`stribeck`, :func:`tustin`, :func:`lugre_z_dot`), the stick/breakaway
decision (:func:`breakaway`), the actuator (:func:`saturate`, :func:`deadzone`), the sensor
(:func:`quantize`, :func:`difference`, :func:`lowpass`) and the disturbance
(:func:`disturbance`). All but the disturbance are compiled by numba (:func:`adaptive_rb._jit.law`):
the compiled loop's kernels (:mod:`adaptive_rb.plant._kernels`) call them with the scalars of
their joint loop, and the numpy paths (:class:`~adaptive_rb.plant.Plant`, simulate()'s
Python loop, the batch of :mod:`adaptive_rb.batch`, the objects below) call the same
compiled function with arrays.
The numpy paths call the compiled form rather than numpy's own: numpy's SIMD ``exp``
differs from libm's in the last bit on about 5 % of arguments (AVX-512), and the compiled
loop is tested bit for bit against the Python one. Each law reaches the others through
this module's globals, so a law replaced here before anything is compiled is the one
every path runs (``tests/test_law_substitution.py``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from numpy.typing import ArrayLike

from .._jit import law, njit
from .._limits import check_seed
from .._validate import number, per_joint

__all__ = ["TustinFriction", "LuGreFriction", "Deadzone", "Saturation", "Sensor", "Disturbance",
           "stribeck", "tustin", "lugre_z_dot", "breakaway", "breakaway_rows", "saturate", "deadzone", "quantize",
           "difference", "lowpass", "lowpass_gain", "disturbance"]


def _set(obj, name, value):
    object.__setattr__(obj, name, value)


# ------------------------------------------------------------------------------ the friction laws
@law
def stribeck(v, coulomb, span, stribeck_velocity):
    """The Coulomb–Stribeck level g(v) = F_c + (F_s − F_c) exp(−(v/v_s)²), N or N·m.

    The one home of the Stribeck curve: Tustin's sliding friction (:func:`tustin`) and
    LuGre's g(v) (:func:`lugre_z_dot`) call it.

    Parameters
    ----------
    v : float or ndarray, shape (...)
        Velocity, m/s or rad/s.
    coulomb : float or ndarray, broadcast with ``v``
        F_c, N or N·m.
    span : float or ndarray, broadcast with ``v``
        F_s − F_c ≥ 0, N or N·m.
    stribeck_velocity : float or ndarray, broadcast with ``v``
        v_s > 0, m/s or rad/s.

    Returns
    -------
    float or ndarray, the broadcast shape
    """
    x = v / stribeck_velocity
    return coulomb + span * np.exp(-x * x)


@law
def tustin(v, direction, coulomb, span, viscous, stribeck_velocity):
    """Sliding Tustin friction σ g(v) + F_v v (paper eq. 6) with σ the sliding direction held.

    Parameters
    ----------
    v : float or ndarray, shape (...)
        Velocity, m/s or rad/s.
    direction : float or ndarray, broadcast with ``v``
        σ ∈ {−1, 0, +1} (``sgn(v)`` while sliding; the step's held direction in the plant).
    coulomb, span, stribeck_velocity
        As in :func:`stribeck`.
    viscous : float or ndarray, broadcast with ``v``
        F_v ≥ 0, N·s/m or N·m·s/rad.

    Returns
    -------
    float or ndarray, the broadcast shape
        N or N·m.
    """
    return direction * stribeck(v, coulomb, span, stribeck_velocity) + viscous * v


@law
def lugre_z_dot(z, v, coulomb, span, stiffness, stribeck_velocity):
    """LuGre's bristle rate ż = v − σ_0 |v| z / g(v), g the Stribeck curve (:func:`stribeck`).

    Parameters
    ----------
    z : float or ndarray, shape (...)
        Bristle deflection, m or rad.
    v : float or ndarray, broadcast with ``z``
        Velocity, m/s or rad/s.
    coulomb, span, stribeck_velocity
        As in :func:`stribeck`.
    stiffness : float or ndarray
        σ_0 > 0, N/m or N·m/rad.

    Returns
    -------
    float or ndarray, the broadcast shape
        m/s or rad/s.
    """
    return v - stiffness * np.abs(v) * z / stribeck(v, coulomb, span, stribeck_velocity)


# ------------------------------------------------------------------------------ the actuator laws
@law
def saturate(u, limit):
    """sat(u) = min(max(u, −u_max), u_max), N or N·m, the broadcast shape of ``u`` and ``limit``
    (``limit`` > 0, ``inf`` for none)."""
    return np.minimum(np.maximum(u, -limit), limit)


@law
def deadzone(u, right, left, slope_right, slope_left):
    """D(u) (paper eq. 2): m_r (u − d_r) for u ≥ d_r, m_l (u − d_l) for u ≤ d_l, 0 between.

    Written with the branch conditions as 0/1 factors (d_l ≤ 0 ≤ d_r, so at most one is 1
    but at u = d_l = d_r = 0, where both terms are 0); for a finite ``u`` it equals the
    piecewise form to the bit.

    Parameters
    ----------
    u : float or ndarray, shape (...)
        Command, N or N·m.
    right, left : float or ndarray, broadcast with ``u``
        d_r ≥ 0, d_l ≤ 0, N or N·m.
    slope_right, slope_left : float or ndarray, broadcast with ``u``
        m_r, m_l > 0.

    Returns
    -------
    float or ndarray, the broadcast shape
        N or N·m.
    """
    return (u >= right) * (slope_right * (u - right)) + (u <= left) * (slope_left * (u - left))


# -------------------------------------------------------------------------------- the sensor laws
@law
def quantize(q, resolution):
    """The encoder count nearest ``q``: r·round(q/r) (half to even), or ``q`` itself where r = 0.

    |q − quantize(q, r)| ≤ r/2. ``q`` finite, m or rad; ``resolution`` r ≥ 0 broadcast with it.
    """
    ideal = resolution <= 0.0
    return np.rint(q / (resolution + ideal)) * resolution + ideal * q


@law
def difference(q, q_prev, dt):
    """The backward difference (q − q_prev) / T, m/s or rad/s (``dt`` = T > 0, s)."""
    return (q - q_prev) / dt


@law
def lowpass(y, x, gain):
    """One step of the first-order low-pass y ← y + α (x − y) (``gain`` = α ∈ (0, 1], see
    :func:`lowpass_gain`), the shape of ``y`` and ``x``."""
    return y + gain * (x - y)


def lowpass_gain(cutoff: float, dt: float) -> float:
    """α = 1 − exp(−ω_c T) of :func:`lowpass` sampled every ``dt`` = T s at cut-off ω_c (rad/s;
    ``inf``: α = 1, no filter). Computed once a run, outside the kernels."""
    return 1.0 - np.exp(-cutoff * dt) if np.isfinite(cutoff) else 1.0


# ---------------------------------------------------------------------------- the disturbance law
def disturbance(t, constant, amplitude, frequency, phase, step, step_time):
    """F_d(t) = constant + amplitude · sin(frequency · t + phase) + step · [t ≥ step_time], N or N·m.

    Evaluated with numpy by :class:`Disturbance` (one run, or a block of steps: ``t`` of shape
    (N, 1)) and by the batch (parameters (B, n)); the compiled loop reads the values it gives.
    Not compiled: no kernel calls it, and numpy's ``sin`` keeps today's values.

    Parameters
    ----------
    t : float or ndarray
        s, broadcast with the parameters.
    constant, amplitude, step : float or ndarray
        N or N·m.
    frequency : float or ndarray
        rad/s.
    phase : float or ndarray
        rad.
    step_time : float or ndarray
        s (``inf``: no step).

    Returns
    -------
    ndarray, the broadcast shape
    """
    return constant + amplitude * np.sin(frequency * t + phase) + np.where(t >= step_time, step, 0.0)


# ------------------------------------------------------------------ the stick/breakaway decision
@njit
def breakaway(hold, static, stuck):
    """The stuck joint that breaks away: the largest |f_i| / F_s,i above 1, or −1 if none.

    The one home of the stick–slip decision (:meth:`~adaptive_rb.plant.Plant.step`, the compiled
    loop's :func:`~adaptive_rb.plant._kernels.resolve_sticking` and the batch's resolution all call it):
    among the joints with ``stuck[i]`` ≠ 0, the excess ratio (|f_i| − F_s,i) / F_s,i (+inf for
    F_s,i = 0 under a non-zero force, 0 under none) is ranked, the first NaN first and the first
    of equals on a tie (as numpy's argmax); that joint breaks away unless its holding force is
    within static friction, |f_i| ≤ F_s,i. The caller releases it in the direction of f_i and
    solves the holding forces of the rest again.

    Parameters
    ----------
    hold : ndarray, shape (n,)
        Holding force f_i on each stuck joint, N or N·m (read on the stuck joints only).
    static : ndarray, shape (n,)
        F_s ≥ 0, N or N·m.
    stuck : ndarray, shape (n,), bool or 0/1 float
        Which joints are stuck.

    Returns
    -------
    int
        The joint index, or −1 when every stuck joint holds.
    """
    best, best_ratio = -1, -np.inf
    for i in range(hold.shape[0]):
        if stuck[i] == 0:
            continue
        fs = static[i]
        excess = abs(hold[i]) - fs
        ratio = excess / fs if fs > 0 else (np.inf if excess > 0 else 0.0)
        if ratio != ratio:  # NaN
            best = i
            break
        if best < 0 or ratio > best_ratio:
            best, best_ratio = i, ratio
    if best < 0 or abs(hold[best]) - static[best] <= 0.0:
        return -1
    return best


@njit
def breakaway_rows(hold, static, stuck):
    """:func:`breakaway` of each row: ``hold``, ``static``, ``stuck`` of shape (R, n); returns (R,) int64."""
    out = np.empty(hold.shape[0], np.int64)
    for r in range(hold.shape[0]):
        out[r] = breakaway(hold[r], static[r], stuck[r])
    return out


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

    Attributes
    ----------
    span : ndarray, shape (n,)
        F_s − F_c, N or N·m (the argument of :func:`tustin`).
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
        _set(self, "span", self.static - self.coulomb)

    def magnitude(self, v: np.ndarray) -> np.ndarray:
        """F_c + (F_s − F_c) exp(−(v/v_s)²) (:func:`stribeck`), the Coulomb–Stribeck level at speed
        |v|; ``v`` of shape (n,) or (..., n)."""
        return stribeck(np.asarray(v, dtype=float), self.coulomb, self.span, self.stribeck_velocity)

    def force(self, v: np.ndarray) -> np.ndarray:
        """Sliding friction F_f(v) (:func:`tustin` with σ = sgn v), shape like ``v`` ((n,) or (..., n));
        zero Coulomb part at exactly v = 0."""
        v = np.asarray(v, dtype=float)
        return tustin(v, np.sign(v), self.coulomb, self.span, self.viscous, self.stribeck_velocity)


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

    Attributes
    ----------
    span : ndarray, shape (n,)
        F_s − F_c, N or N·m (the argument of :func:`lugre_z_dot`).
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
        _set(self, "span", self.static - self.coulomb)

    def z_dot(self, z: np.ndarray, v: np.ndarray) -> np.ndarray:
        """ż (:func:`lugre_z_dot`), m/s or rad/s; ``z`` and ``v`` of shape (n,) or (..., n)."""
        return lugre_z_dot(np.asarray(z, dtype=float), np.asarray(v, dtype=float), self.coulomb, self.span,
                           self.stiffness, self.stribeck_velocity)

    def force(self, z: np.ndarray, v: np.ndarray) -> np.ndarray:
        """F = σ_0 z + σ_1 ż + σ_2 v, N or N·m, shape like ``v``."""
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
        """D(u) (:func:`deadzone`), shape like ``u`` ((n,) or (..., n)), N or N·m."""
        return deadzone(np.asarray(u, dtype=float), self.right, self.left, self.slope_right, self.slope_left)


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
        """sat(u) (:func:`saturate`), shape like ``u`` ((n,) or (..., n)), N or N·m."""
        return saturate(np.asarray(u, dtype=float), self.limit)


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
        if not number("Sensor.velocity_cutoff", self.velocity_cutoff) > 0:
            raise ValueError(f"Sensor.velocity_cutoff must be > 0 rad/s; got {self.velocity_cutoff!r}")
        _set(self, "seed", check_seed("Sensor.seed", self.seed))

    @property
    def ideal(self) -> bool:
        return (self.velocity == "true" and not np.any(self.resolution) and not np.any(self.position_noise)
                and not np.any(self.velocity_noise))

    def quantize(self, q: np.ndarray) -> np.ndarray:
        """Round to the nearest count (:func:`quantize`): |q − quantize(q)| ≤ resolution / 2."""
        return quantize(np.asarray(q, dtype=float), self.resolution)

    def filter_gain(self, control_dt: float) -> float:
        """α of the differenced velocity's low-pass sampled every ``control_dt`` s (:func:`lowpass_gain`)."""
        return lowpass_gain(float(self.velocity_cutoff), control_dt)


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

    Notes
    -----
    Every loop (:func:`~adaptive_rb.simulate.simulate`'s Python and compiled loops, the batch, the
    drive of :mod:`~adaptive_rb.plant.transmission`) evaluates F_d at the start of each plant step,
    t_k + i·h (i = 0 … substeps − 1, h = control_dt / substeps), and holds it over that step; it is
    not evaluated at the integrator's stage times. A constant F_d is exact. A time-varying F_d is
    applied h/2 late on average, so the trajectory error is **first order in h** whatever the
    integrator (RK4's fourth order is lost): on a 2 kg block under F_d = 4 sin(2t) N with no input,
    max |q − q_exact| over 2 s is 1.0e-2, 5.0e-3, 2.5e-3, 1.25e-3, 6.3e-4, 3.1e-4 m at h = 10, 5,
    2.5, 1.25, 0.625, 0.3125 ms (docs/plant_accuracy.md). A step acts from the first plant step
    that starts at or after ``step_time`` (up to h late). Shrink h (``substeps``) until h·|Ḟ_d|/2
    is negligible next to the forces that matter.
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
        """F_d(t) (:func:`disturbance` plus ``function``), shape (n,), N or N·m."""
        d = disturbance(t, self.constant, self.amplitude, self.frequency, self.phase, self.step, self.step_time)
        if self.function is not None:
            extra = np.asarray(self.function(t), dtype=float)
            if extra.shape != (self.n_joints,) or not np.all(np.isfinite(extra)):
                raise ValueError(f"Disturbance.function must return a finite array of shape "
                                 f"({self.n_joints},); got {extra!r} at t = {t:.6g} s")
            d = d + extra
        return d
