"""Reference trajectories: each gives q_d, q̇_d, q̈_d at time t."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from ._validate import per_joint, positive_scalar

__all__ = ["Reference", "Trajectory", "Sinusoid", "MinimumJerk", "MultiSine", "FunctionReference",
           "Hold", "Trapezoid", "velocity_reversals"]


class Reference(NamedTuple):
    """Desired position, velocity and acceleration, each shape ``(n,)`` (or ``(B, n)``)."""

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray


class Trajectory:
    """Base class: ``traj(t) -> Reference``; ``n_joints`` says the size."""

    n_joints: int

    def __call__(self, t: float) -> Reference:  # pragma: no cover - interface
        raise NotImplementedError

    def sample(self, t: ArrayLike) -> Reference:
        """Evaluate at every time of ``t`` (shape ``(T,)``): arrays of shape ``(T, n)``."""
        refs = [self(float(ti)) for ti in np.asarray(t, dtype=float)]
        return Reference(*(np.array([getattr(r, f) for r in refs]) for f in ("q", "v", "a")))


@dataclass(frozen=True)
class Sinusoid(Trajectory):
    """q_d = offset + amplitude · sin(frequency · t + phase), per joint.

    Parameters
    ----------
    amplitude : float or array_like, shape (n,)
        m or rad.
    frequency : float or array_like, shape (n,)
        Angular frequency ω, rad/s.
    phase, offset : float or array_like, shape (n,)
        rad; m or rad.

    Notes
    -----
    The number of joints is the length of the first of these that is an array (scalars broadcast
    to it, one joint when all are scalars); an array of another length is refused.
    """

    amplitude: ArrayLike
    frequency: ArrayLike
    phase: ArrayLike = 0.0
    offset: ArrayLike = 0.0

    def __post_init__(self):
        # n from the first per-joint array among amplitude, frequency, phase, offset (a scalar broadcasts:
        # amplitude=0.3 with a 6-joint offset is 6 joints); per_joint refuses arrays of another length
        lengths = [np.size(x) for x in (self.amplitude, self.frequency, self.phase, self.offset)
                   if np.ndim(x) >= 1 and np.size(x) != 1]
        n = lengths[0] if lengths else 1
        amp = np.asarray(self.amplitude, dtype=float)
        object.__setattr__(self, "n_joints", n)
        object.__setattr__(self, "amplitude", per_joint("Sinusoid.amplitude", amp, n))
        object.__setattr__(self, "frequency", per_joint("Sinusoid.frequency", self.frequency, n, rule=">= 0"))
        object.__setattr__(self, "phase", per_joint("Sinusoid.phase", self.phase, n))
        object.__setattr__(self, "offset", per_joint("Sinusoid.offset", self.offset, n))
        _finite_peaks("Sinusoid", np.abs(self.amplitude), self.frequency)

    def __call__(self, t: float) -> Reference:
        w = self.frequency
        arg = w * t + self.phase
        s, c = np.sin(arg), np.cos(arg)
        return Reference(self.offset + self.amplitude * s, self.amplitude * w * c, -self.amplitude * w * w * s)

    def sample(self, t: ArrayLike) -> Reference:
        t = np.asarray(t, dtype=float)[:, None]
        w = self.frequency
        arg = w * t + self.phase
        s, c = np.sin(arg), np.cos(arg)
        return Reference(self.offset + self.amplitude * s, self.amplitude * w * c, -self.amplitude * w * w * s)


def _finite_peaks(owner: str, amplitude: np.ndarray, frequency: np.ndarray, key: str = "frequency") -> None:
    """Refuse a reference whose peak velocity A ω or acceleration A ω² overflows (naming the joint)."""
    with np.errstate(over="ignore", invalid="ignore"):
        bad = ~(np.isfinite(amplitude * frequency) & np.isfinite(amplitude * frequency ** 2))
    if np.any(bad):
        j = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{owner}.{key} at joint {j} makes the reference's peak acceleration amplitude · "
                         f"frequency² overflow (not a finite number); got {np.asarray(frequency)[j]:g} rad/s with "
                         f"amplitude {amplitude[j]:g}")


@dataclass(frozen=True)
class MultiSine(Trajectory):
    """Sum of sinusoids per joint, for excitation.

    Parameters
    ----------
    amplitudes : array_like, shape (n, k)
    frequencies : array_like, shape (n, k) or (k,)
        rad/s.
    phases : array_like, shape (n, k) or (k,), optional
    offset : float or array_like, shape (n,)
    """

    amplitudes: ArrayLike
    frequencies: ArrayLike
    phases: ArrayLike = 0.0
    offset: ArrayLike = 0.0

    def __post_init__(self):
        amp = np.atleast_2d(np.asarray(self.amplitudes, dtype=float))
        n, k = amp.shape
        object.__setattr__(self, "n_joints", n)
        object.__setattr__(self, "amplitudes", per_joint("MultiSine.amplitudes", amp, n, columns=k))
        object.__setattr__(self, "frequencies",
                           per_joint("MultiSine.frequencies", self.frequencies, n, columns=k, rule=">= 0"))
        object.__setattr__(self, "phases", per_joint("MultiSine.phases", self.phases, n, columns=k))
        object.__setattr__(self, "offset", per_joint("MultiSine.offset", self.offset, n))
        with np.errstate(over="ignore", invalid="ignore"):
            w_peak = np.sqrt((np.abs(self.amplitudes) * self.frequencies ** 2).sum(1) /
                             np.maximum(np.abs(self.amplitudes).sum(1), 1e-300))
        _finite_peaks("MultiSine", np.abs(self.amplitudes).sum(1), w_peak, key="frequencies")

    def __call__(self, t: float) -> Reference:
        w, A = self.frequencies, self.amplitudes
        arg = w * t + self.phases
        s, c = np.sin(arg), np.cos(arg)
        return Reference(self.offset + (A * s).sum(1), (A * w * c).sum(1), -(A * w * w * s).sum(1))


@dataclass(frozen=True)
class MinimumJerk(Trajectory):
    """Minimum-jerk point-to-point move from ``start`` to ``goal`` over ``duration`` s, from ``t0``.

    q_d = start + (goal − start)(10τ³ − 15τ⁴ + 6τ⁵), τ = (t − t0)/duration clipped to [0, 1].
    """

    start: ArrayLike
    goal: ArrayLike
    duration: float
    t0: float = 0.0

    def __post_init__(self):
        start = np.atleast_1d(np.asarray(self.start, dtype=float))
        n = start.shape[0]
        object.__setattr__(self, "n_joints", n)
        object.__setattr__(self, "start", per_joint("MinimumJerk.start", start, n))
        object.__setattr__(self, "goal", per_joint("MinimumJerk.goal", self.goal, n))
        object.__setattr__(self, "duration", positive_scalar("MinimumJerk.duration", self.duration))

    def __call__(self, t: float) -> Reference:
        T = self.duration
        tau = min(max((t - self.t0) / T, 0.0), 1.0)
        d = self.goal - self.start
        p = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        dp = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T
        ddp = (60 * tau - 180 * tau**2 + 120 * tau**3) / T**2
        if tau in (0.0, 1.0):
            dp = ddp = 0.0
        return Reference(self.start + d * p, d * dp, d * ddp)


@dataclass(frozen=True)
class Trapezoid(Trajectory):
    """Point-to-point moves between offset − amplitude and offset + amplitude, with dwells, per joint.

    Each joint repeats: dwell at offset − A for ``dwell`` s, a trapezoidal-velocity move to
    offset + A (accelerate at ``acceleration`` to ``speed``, cruise, decelerate), dwell, and the
    move back; it starts at rest at offset − A (t = 0 is the first dwell's start).

    Parameters
    ----------
    amplitude : float or array_like, shape (n,)
        A >= 0, m or rad: the stroke is 2A (0 holds the joint at ``offset``).
    speed : float or array_like, shape (n,)
        Cruise speed v̄ > 0, m/s or rad/s.
    acceleration : float or array_like, shape (n,)
        ā > 0, m/s² or rad/s².
    dwell : float or array_like, shape (n,)
        t_w >= 0, s at each end.
    offset : float or array_like, shape (n,)
        m or rad.

    Notes
    -----
    A stroke D = 2A shorter than v̄²/ā never reaches v̄ (a triangular profile, peak √(D ā)). The move
    lasts t_m = D/v̄ + v̄/ā (or 2√(D/ā)), the period is 2 (t_m + t_w): velocity is continuous,
    acceleration piecewise constant. The number of joints is the length of the first array among the
    parameters (scalars broadcast).
    """

    amplitude: ArrayLike
    speed: ArrayLike
    acceleration: ArrayLike
    dwell: ArrayLike = 0.5
    offset: ArrayLike = 0.0

    def __post_init__(self):
        fields = (self.amplitude, self.speed, self.acceleration, self.dwell, self.offset)
        lengths = [np.size(x) for x in fields if np.ndim(x) >= 1 and np.size(x) != 1]
        n = lengths[0] if lengths else 1
        object.__setattr__(self, "n_joints", n)
        object.__setattr__(self, "amplitude", per_joint("Trapezoid.amplitude", self.amplitude, n, rule=">= 0"))
        object.__setattr__(self, "speed", per_joint("Trapezoid.speed", self.speed, n, rule="> 0"))
        object.__setattr__(self, "acceleration", per_joint("Trapezoid.acceleration", self.acceleration, n,
                                                           rule="> 0"))
        object.__setattr__(self, "dwell", per_joint("Trapezoid.dwell", self.dwell, n, rule=">= 0"))
        object.__setattr__(self, "offset", per_joint("Trapezoid.offset", self.offset, n))
        D, v, a = 2.0 * self.amplitude, self.speed, self.acceleration
        full = D >= v * v / a  # reaches the cruise speed
        peak = np.where(full, v, np.sqrt(D * a))
        ramp = peak / a
        move = np.where(full, D / v + v / a, 2.0 * ramp)
        object.__setattr__(self, "_profile", (peak, ramp, move, 2.0 * (move + self.dwell)))

    @property
    def period(self) -> np.ndarray:
        """2 (t_m + t_w) per joint, s, shape (n,)."""
        return self._profile[3].copy()

    def __call__(self, t: float) -> Reference:
        peak, ramp, move, period = self._profile
        A, a, w = self.amplitude, self.acceleration, self.dwell
        q, v, acc = np.zeros(self.n_joints), np.zeros(self.n_joints), np.zeros(self.n_joints)
        for j in range(self.n_joints):
            if A[j] == 0.0:
                continue
            tau = float(t) % period[j]
            sign, start = 1.0, -A[j]
            half = move[j] + w[j]
            if tau >= half:  # the way back
                tau -= half
                sign, start = -1.0, A[j]
            tm = tau - w[j]  # time into the move (< 0: dwelling)
            if tm <= 0.0:
                x, xd, xdd = 0.0, 0.0, 0.0
            elif tm < ramp[j]:
                x, xd, xdd = 0.5 * a[j] * tm * tm, a[j] * tm, a[j]
            elif tm < move[j] - ramp[j]:
                x, xd, xdd = 0.5 * peak[j] * ramp[j] + peak[j] * (tm - ramp[j]), peak[j], 0.0
            elif tm < move[j]:
                r = move[j] - tm
                x, xd, xdd = 2.0 * A[j] - 0.5 * a[j] * r * r, a[j] * r, -a[j]
            else:
                x, xd, xdd = 2.0 * A[j], 0.0, 0.0
            q[j], v[j], acc[j] = start + sign * x, sign * xd, sign * xdd
        return Reference(self.offset + q, v, acc)


def velocity_reversals(reference: Trajectory, start: float, stop: float, dt: float) -> np.ndarray:
    """Sign changes of q̇_d per joint over [start, stop], sampled every ``dt`` s, shape (n,) of int.

    Samples with q̇_d = 0 (a dwell, a held joint) are skipped, so a reversal through a dwell counts once;
    a joint held still has none.
    """
    t = np.arange(float(start), float(stop) + 0.5 * dt, dt)
    v = np.asarray(reference.sample(t).v, dtype=float).reshape(len(t), -1)
    out = np.zeros(v.shape[1], dtype=int)
    for j in range(v.shape[1]):
        s = np.sign(v[:, j])
        s = s[s != 0]
        out[j] = int(np.count_nonzero(s[1:] != s[:-1]))
    return out


@dataclass(frozen=True)
class Hold(Trajectory):
    """A constant set-point."""

    position: ArrayLike

    def __post_init__(self):
        pos = np.atleast_1d(np.asarray(self.position, dtype=float))
        object.__setattr__(self, "n_joints", pos.shape[0])
        object.__setattr__(self, "position", per_joint("Hold.position", pos, pos.shape[0]))

    def __call__(self, t: float) -> Reference:
        z = np.zeros(self.n_joints)
        return Reference(self.position.copy(), z, z.copy())


class FunctionReference(Trajectory):
    """Wrap a user callable ``f(t) -> (q_d, v_d, a_d)``; outputs are checked for shape and finiteness."""

    def __init__(self, fn: Callable[[float], tuple], n_joints: int):
        self.fn = fn
        self.n_joints = int(n_joints)

    def __call__(self, t: float) -> Reference:
        out = self.fn(t)
        if len(out) != 3:
            raise ValueError(f"FunctionReference: the callable must return (q_d, v_d, a_d); got {len(out)} items")
        arrs = []
        for name, x in zip(("q_d", "v_d", "a_d"), out):
            x = np.asarray(x, dtype=float)
            if x.shape != (self.n_joints,):
                raise ValueError(f"FunctionReference: {name} must have shape ({self.n_joints},); got {x.shape}")
            if not np.all(np.isfinite(x)):
                raise ValueError(f"FunctionReference: {name} is not finite at t = {t:.6g} s")
            arrs.append(x)
        return Reference(*arrs)
