"""Disturbance-observer baseline (Ohnishi / Umeno): a nominal inertia, a Q-filter, a PD outer loop."""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .._jit import law
from .._validate import per_joint, positive_scalar
from ..reference import Reference
from ..terms._common import check_n_joints
from ._inputs import check_batch, check_rows, read_inputs, stack_parameters

__all__ = ["DisturbanceObserverController", "dob_law", "DOB_CONTROL_RATIO", "DOB_OBSERVER_RATIO", "MAX_CONTROL_BANDWIDTH_T"]

#: Default control bandwidth ω_c = DOB_CONTROL_RATIO / T (the PD baseline's scaled bandwidth).
DOB_CONTROL_RATIO = 0.05
#: Default Q-filter bandwidth ω_Q = DOB_OBSERVER_RATIO / T (2 ω_c): ω_Q d ≤ 0.15 at d = 1.5 T of input delay.
#: Below ω_Q the Q-filter loop has unit gain, so an input delay d the nominal inverse does not see costs it
#: the phase ω_Q d where it has no margin to spare; on two_link_arm (J_n = max M_ii, up to 1.4x M_11(q)) the
#: default loop held 1.5 T of delay at ω_Q T = 0.07, 0.10 and 0.12 and saturated on 46-59 % of the steps at
#: 0.14 and 0.2 (the old default), and at 0.1 it fails at 2 T: the boundary is ω_Q d ≈ 0.18-0.21
#: (tests/test_delay_tolerance.py).
DOB_OBSERVER_RATIO = 0.1
#: ω_c T above which a bandwidth is refused (the sampled PD departs from its continuous design).
MAX_CONTROL_BANDWIDTH_T = 0.25


@law
def dob_law(q, v, q_d, v_d, a_d, x, first, inertia, kp, kd, gain, alpha):
    """(e, ė, u_fb, d̂, u, the next x): PD on J_n and the sampled Q-filter observer (the class Notes).

    ``first``: the first step after a reset, where x = J_n ω' q̇ (d̂ = 0); ``gain`` = J_n ω', ``alpha`` = α.
    """
    jv = gain * v
    if first:
        x = jv
    d_hat = x - jv
    e = q - q_d
    e_dot = v - v_d
    u_fb = inertia * a_d - kd * e_dot - kp * e
    u = u_fb + d_hat
    return e, e_dot, u_fb, d_hat, u, alpha * x + (1.0 - alpha) * (u + jv)


def check_bandwidth(owner: str, value: ArrayLike, n: int, dt: float, *, limit: float, allow_zero: bool,
                    why: str) -> np.ndarray:
    """A per-joint bandwidth ω (rad/s), > 0 (or ≥ 0) with ω T ≤ ``limit``; errors name owner, rule, value."""
    w = per_joint(owner, value, n, rule=">= 0" if allow_zero else "> 0")
    if np.any(w * dt > limit):
        i = int(np.argmax(w * dt))
        raise ValueError(f"{owner} must be <= {limit:g}/T = {limit / dt:.6g} rad/s at T = {dt:g} s ({why}); "
                         f"got {np.array2string(np.asarray(w), separator=', ')} (joint {i}: ω T = {w[i] * dt:.4g})")
    return w


class DisturbanceObserverController:
    """PD on the nominal inertia plus a disturbance observer: u = J_n (q̈_d − 2ζω_c ė − ω_c² e) + d̂.

    Parameters
    ----------
    n_joints : int
    dt : float
        Control period T, s.
    nominal_inertia : float or ndarray, shape (n,)
        J_n > 0, kg or kg·m²: the nominal plant J_n q̈ = u − d of each joint.
    control_bandwidth : float or ndarray, shape (n,), optional
        ω_c > 0, rad/s, with ω_c T ≤ 0.25. Default 0.05/T.
    observer_bandwidth : float or ndarray, shape (n,), optional
        ω_Q ≥ 0, rad/s, with ω_Q T ≤ 1 (0: the observer is off, d̂ ≡ 0). Default 0.1/T (= 2 ω_c at
        the default ω_c; :data:`DOB_OBSERVER_RATIO`: tolerates 1.5 T of input delay).
    damping : float or ndarray, shape (n,)
        ζ > 0 of the outer loop (1: critically damped).

    Notes
    -----
    Per joint, with e = q − q_d, ė = q̇ − q̇_d and the measured q̇, the lumped
    disturbance seen by the nominal model is d = u − J_n q̈ (external force, friction,
    gravity, coupling, inertia mismatch, the deadzone: everything but J_n q̈). The
    observer estimates d̂ = Q(s) d with Q(s) = ω_Q/(s + ω_Q) without differentiating q̇:

        d̂ = Q(s)[u + J_n ω_Q q̇] − J_n ω_Q q̇.

    *Discretisation* (ZOH-exact at T). With α = e^(−ω_Q T) and ω' = (1 − α)/T
    (→ ω_Q as ω_Q T → 0), the state x is updated at each control instant k as

        d̂_k = x_k − J_n ω' q̇_k,
        x_(k+1) = α x_k + (1 − α)(u_k + J_n ω' q̇_k).

    Eliminating x gives d̂_k = α d̂_(k−1) + (1 − α) d̄_(k−1), d̄_(k−1) = u_(k−1) − J_n (q̇_k − q̇_(k−1))/T:
    on a rigid joint of inertia J_n under the zero-order hold, d̄_(k−1) is exactly the mean of
    d over [t_(k−1), t_k), so d̂ is the exact sampled first-order low-pass of d: after a step F
    at a control instant t_0, d̂(t_0 + mT) = (1 − e^(−ω_Q m T)) F (63 % at t_0 + 1/ω_Q). On a
    joint of true inertia J the d̂ loop has the pole 1 − (1 − α) J_n/J: stable while
    J_n/J < 2/(1 − α) (11 at ω_Q T = 0.2, 3.2 at ω_Q T = 1), necessary but not sufficient:
    the whole sampled loop at ω_c T = 0.05 was measured stable for J_n/J from 0.2 up to
    10.5, 7.3, 4.2 and 2.9 at ω_Q T = 0.1, 0.2, 0.5 and 1 (a J_n below the true inertia is
    the safe side). The refusal
    ω_Q T ≤ 1 keeps the filter's bandwidth well below the Nyquist rate π/T.

    *Outer loop*: u_fb = J_n (q̈_d − 2ζω_c ė − ω_c² e), i.e. K_p = J_n ω_c², K_d = 2ζ J_n ω_c.
    With ζ = 1 the ZOH loop on J_n q̈ = u is unstable at ω_c T = 1; ω_c T ≤ 0.25 is required.
    With the observer off (ω_Q = 0) a constant disturbance F leaves e = −F/K_p.

    The command u_k the observer uses is the controller's own (before any plant saturation
    or deadzone, which therefore belong to d). ``update`` accepts ``(n,)`` or ``(B, n)``
    inputs. Diagnostics ``e, e_dot, u_feedback, disturbance_estimate`` (d̂, N or N·m), ``u``.
    """

    _owner = "DisturbanceObserverController"
    _rows: int | None = None  # a stacked controller's rows (:meth:`stacked`)
    #: The parameters a stacked controller holds per row.
    _STACKED = ("nominal_inertia", "control_bandwidth", "observer_bandwidth", "damping", "_alpha", "_gain", "_kp",
                "_kd")

    def __init__(self, n_joints: int, dt: float, nominal_inertia: ArrayLike,
                 control_bandwidth: ArrayLike | None = None, observer_bandwidth: ArrayLike | None = None,
                 damping: ArrayLike = 1.0):
        owner = self._owner
        n = self.n_joints = check_n_joints(owner, n_joints)
        T = self.dt = positive_scalar(f"{owner}.dt", dt)
        self.nominal_inertia = per_joint(f"{owner}.nominal_inertia", nominal_inertia, n, rule="> 0")
        wc = DOB_CONTROL_RATIO / T if control_bandwidth is None else control_bandwidth
        self.control_bandwidth = check_bandwidth(
            f"{owner}.control_bandwidth", wc, n, T, limit=MAX_CONTROL_BANDWIDTH_T, allow_zero=False,
            why="the sampled PD on J_n is unstable at ω_c T = 1 for ζ = 1")
        wq = DOB_OBSERVER_RATIO / T if observer_bandwidth is None else observer_bandwidth
        self.observer_bandwidth = check_bandwidth(
            f"{owner}.observer_bandwidth", wq, n, T, limit=1.0, allow_zero=True,
            why="the Q-filter's bandwidth must stay well below the Nyquist rate π/T")
        self.damping = per_joint(f"{owner}.damping", damping, n, rule="> 0")
        self._alpha = np.exp(-self.observer_bandwidth * T)
        self._gain = self.nominal_inertia * (1.0 - self._alpha) / T  # J_n ω'
        self._kp = self.nominal_inertia * self.control_bandwidth ** 2
        self._kd = 2.0 * self.damping * self.nominal_inertia * self.control_bandwidth
        self.reset()

    @classmethod
    def stacked(cls, controllers, runs) -> "DisturbanceObserverController":
        """One controller over the rows of several: controller i's gains on ``runs[i]`` consecutive rows.

        Parameters
        ----------
        controllers : sequence of DisturbanceObserverController
            Same ``n_joints`` and ``dt``.
        runs : sequence of int
            Rows per controller.

        Returns
        -------
        DisturbanceObserverController
            Reset to ``batch=sum(runs)`` (its only batch size); its parameters have shape (rows, n), and its
            commands on controller i's rows are those controller i computes there.
        """
        return stack_parameters(cls, controllers, runs, cls._STACKED)

    @property
    def stiffness(self) -> np.ndarray:
        """K_p = J_n ω_c², shape (n,), N/m or N·m/rad."""
        return self._kp

    def reset(self, batch: int | None = None) -> None:
        """Back to d̂ = 0; ``batch=B`` fixes the batch size."""
        b = check_batch(self._owner, batch)
        check_rows(self._owner, self._rows, b)
        self._shape = None if b is None else b + (self.n_joints,)
        self._x: np.ndarray | None = None
        self._diag: dict[str, np.ndarray] = {}

    def update(self, t: float, q: np.ndarray, v: np.ndarray, ref: Reference) -> np.ndarray:
        """The command u, shape like ``q``, N or N·m."""
        q, v, q_d, v_d, a_d = read_inputs(self._owner, self.n_joints, self._shape, t, q, v, ref)
        self._shape = q.shape
        first = self._x is None  # first step: d̂ = 0
        e, e_dot, u_fb, d_hat, u, self._x = dob_law.py_func(q, v, q_d, v_d, a_d, self._x, first, self.nominal_inertia,
                                                            self._kp, self._kd, self._gain, self._alpha)
        self._diag = {"e": e, "e_dot": e_dot, "u_feedback": u_fb, "disturbance_estimate": d_hat, "u": u}
        return u

    @property
    def diagnostics(self) -> dict[str, np.ndarray]:
        return self._diag
