"""Linear active disturbance rejection control (Gao 2003) with a discrete extended state observer."""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .._jit import law
from .._validate import per_joint, positive_scalar
from ..reference import Reference
from ..terms._common import check_n_joints
from ._inputs import check_batch, check_rows, read_inputs, stack_parameters
from .dob import DOB_CONTROL_RATIO, MAX_CONTROL_BANDWIDTH_T, check_bandwidth

__all__ = ["ADRCController", "ADRC_OBSERVER_RATIO", "eso_gains", "eso_update", "adrc_command"]

#: Default observer bandwidth ω_o = ADRC_OBSERVER_RATIO / T (5 ω_c at the default ω_c = 0.05/T).
ADRC_OBSERVER_RATIO = 0.25
#: ω_o T above which an observer bandwidth is refused.
MAX_OBSERVER_BANDWIDTH_T = 1.0


def eso_gains(observer_bandwidth: ArrayLike, dt: float) -> np.ndarray:
    """Gains L of the current discrete ESO with its triple pole at z = e^(−ω_o T).

    Parameters
    ----------
    observer_bandwidth : float or ndarray, shape (n,)
        ω_o > 0, rad/s.
    dt : float
        T, s.

    Returns
    -------
    ndarray, shape (n, 3)
        [l_1, l_2, l_3] = [1 − β³, 3 (1 − β)² (1 + β) / (2T), (1 − β)³ / T²], β = e^(−ω_o T)
        (dimensionless, 1/s, 1/s²).
    """
    b = np.exp(-np.asarray(observer_bandwidth, dtype=float) * dt)
    return np.stack([1.0 - b ** 3, 1.5 * (1.0 - b) ** 2 * (1.0 + b) / dt, (1.0 - b) ** 3 / dt ** 2], axis=-1)


@law
def eso_update(q, z1, z2, z3, u, first, b0, dt, l1, l2, l3):
    """The observer's step: ẑ_k = z̄_k + L (q_k − z̄_(1,k)) with z̄_k = Φ ẑ_(k−1) + Γ u_(k−1) (the class Notes).

    Parameters
    ----------
    q : float or ndarray, shape (n,) or (B, n)
        The measured position q_k, m or rad.
    z1, z2, z3 : float or ndarray, shape like ``q``
        The previous estimate ẑ_(k−1): m or rad, m/s or rad/s, m/s² or rad/s² (ignored when ``first``).
    u : float or ndarray, shape like ``q``
        u_(k−1), the command the observer's model q̈ = b_0 u + f is told of, N or N·m.
    first : bool
        The first step after a reset: z̄_k = [q_k, 0, 0] (the position measured, velocity and disturbance
        unknown), so ẑ_k = [q_k, 0, 0].
    b0 : float or ndarray, shape (n,)
        b_0 = 1/J_n.
    dt : float
        T, s.
    l1, l2, l3 : float or ndarray, shape (n,)
        The columns of :func:`eso_gains`.

    Returns
    -------
    tuple of 3, shape like ``q``
        ẑ_k = (ẑ_1, ẑ_2, ẑ_3).
    """
    acc = z3 + b0 * u
    p1 = z1 + dt * z2 + 0.5 * dt * dt * acc
    p2 = z2 + dt * acc
    p3 = z3
    if first:
        p1 = q
        p2 = q - q
        p3 = q - q
    r = q - p1
    return p1 + l1 * r, p2 + l2 * r, p3 + l3 * r


def adrc_command(q_d, v_d, a_d, z1, z2, z3, kp, kd, b0):
    """u = (k_p (q_d − z_1) + k_d (q̇_d − z_2) + q̈_d − z_3) / b_0, N or N·m, shape of the broadcast inputs."""
    return (kp * (q_d - z1) + kd * (v_d - z2) + a_d - z3) / b0


class ADRCController:
    """Linear ADRC: u = (k_p (q_d − z_1) + k_d (q̇_d − z_2) + q̈_d − z_3) / b_0 per joint.

    Parameters
    ----------
    n_joints : int
    dt : float
        Control period T, s.
    nominal_inertia : float or ndarray, shape (n,)
        J_n > 0, kg or kg·m²; b_0 = 1/J_n.
    control_bandwidth : float or ndarray, shape (n,), optional
        ω_c > 0, rad/s, with ω_c T ≤ 0.25: k_p = ω_c², k_d = 2 ω_c. Default 0.05/T.
    observer_bandwidth : float or ndarray, shape (n,), optional
        ω_o > 0, rad/s, with ω_o T ≤ 1. Default 0.25/T (5 ω_c at the default ω_c).

    Notes
    -----
    Per joint the plant is taken as q̈ = b_0 u + f, with f the total disturbance
    (external force, friction, gravity, coupling and (b − b_0) u), and the extended
    state x = [q, q̇, f] is estimated from the measured q alone (the encoder; the
    measured q̇ is not used). The continuous ESO of Gao (2003),

        ż_1 = z_2 + β_1 (q − z_1),  ż_2 = z_3 + b_0 u + β_2 (q − z_1),  ż_3 = β_3 (q − z_1),

    with β = [3ω_o, 3ω_o², ω_o³] has a triple pole at −ω_o. It is implemented as the
    *current* discrete ESO of Miklosovic, Radke & Gao (2006): the ZOH model of the
    integrator chain, Φ = [[1, T, T²/2], [0, 1, T], [0, 0, 1]], Γ = b_0 [T²/2, T, 0], predicts

        z̄_k = Φ ẑ_(k−1) + Γ u_(k−1),

    and the measurement q_k corrects it, ẑ_k = z̄_k + L (q_k − z̄_(1,k)), with L of
    :func:`eso_gains`. The estimation error obeys ε_k = (I − L H) Φ ε_(k−1) exactly when f
    is constant over each period, with the triple pole z = e^(−ω_o T): the map z = e^(sT) of
    the continuous design (L → T β as ω_o T → 0). It is stable for every ω_o > 0; the bound
    ω_o T ≤ 1 keeps the observer well inside the Nyquist rate π/T, where the pole mapping
    still means a bandwidth and the gain l_3 ≈ ω_o³ T on the encoder's noise stays moderate.

    For a step F of f, z_3 follows the observer's step response, in continuous time
    z_3 / F = 1 − e^(−ω_o t)(1 + ω_o t + (ω_o t)²/2): 63 % at t ≈ 3.28/ω_o.

    The control law uses the current estimate ẑ_k; with b = b_0 the closed loop's poles
    are the observer's and those of the sampled PD z̈ = −ω_c² z − 2ω_c ż under the ZOH
    (separation), which is unstable at ω_c T = 1; ω_c T ≤ 0.25 is required. The controller
    is exactly the nominal inverse, so a mismatch b/b_0 = J_n/J feeds (b − b_0) u into f;
    the sampled loop at ω_c T = 0.05 was checked stable for 0.5 ≤ J_n/J ≤ 3 at every
    ω_o T in [0.1, 1]; it diverges at J_n/J = 0.2 for ω_o T = 0.1 and at J_n/J = 5 for
    ω_o T = 0.1, 0.2, 0.25 and 1).

    ``update`` accepts ``(n,)`` or ``(B, n)`` inputs. Diagnostics ``e`` (q − q_d), ``z1``, ``z2``,
    ``z3`` (f̂, m/s² or rad/s²), ``disturbance_estimate`` (−z_3/b_0: the external force it
    stands for, N or N·m, the sign of the plant's F_d), ``u``.
    """

    _owner = "ADRCController"
    _rows: int | None = None  # a stacked controller's rows (:meth:`stacked`)
    #: The parameters a stacked controller holds per row.
    _STACKED = ("nominal_inertia", "control_bandwidth", "observer_bandwidth", "_b0", "_L", "_kp", "_kd")

    def __init__(self, n_joints: int, dt: float, nominal_inertia: ArrayLike,
                 control_bandwidth: ArrayLike | None = None, observer_bandwidth: ArrayLike | None = None):
        observer_settings(self, self._owner, n_joints, dt, nominal_inertia, control_bandwidth, observer_bandwidth)
        self.reset()

    @classmethod
    def stacked(cls, controllers, runs) -> "ADRCController":
        """One controller over the rows of several: controller i's gains on ``runs[i]`` consecutive rows.

        Parameters
        ----------
        controllers : sequence of ADRCController
            Same ``n_joints`` and ``dt``.
        runs : sequence of int
            Rows per controller.

        Returns
        -------
        ADRCController
            Reset to ``batch=sum(runs)`` (its only batch size); its parameters have shape (rows, n) (``L``:
            (rows, n, 3)), and its commands on controller i's rows are those controller i computes there.
        """
        return stack_parameters(cls, controllers, runs, cls._STACKED)

    @property
    def observer_gains(self) -> np.ndarray:
        """L = [l_1, l_2, l_3] per joint, shape (n, 3) (:func:`eso_gains`; (rows, n, 3) when stacked)."""
        return self._L

    def reset(self, batch: int | None = None) -> None:
        """Back to ẑ = [q, 0, 0] at the next update; ``batch=B`` fixes the batch size."""
        b = check_batch(self._owner, batch)
        check_rows(self._owner, self._rows, b)
        self._shape = None if b is None else b + (self.n_joints,)
        self._z: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # ẑ_(k−1), the last estimate
        self._u_told: np.ndarray | None = None  # u_(k−1), the command the observer was told of
        self._diag: dict[str, np.ndarray] = {}

    def update(self, t: float, q: np.ndarray, v: np.ndarray, ref: Reference) -> np.ndarray:
        """The command u, shape like ``q``, N or N·m (``v`` is checked but not used)."""
        q, v, q_d, v_d, a_d = read_inputs(self._owner, self.n_joints, self._shape, t, q, v, ref)
        self._shape = q.shape
        b0 = self._b0
        z1, z2, z3 = observer_step(self, q)
        u = adrc_command(q_d, v_d, a_d, z1, z2, z3, self._kp, self._kd, b0)
        self._z, self._u_told = (z1, z2, z3), u
        self._diag = {"e": q - q_d, "z1": z1, "z2": z2, "z3": z3, "disturbance_estimate": -z3 / b0, "u": u}
        return u

    @property
    def diagnostics(self) -> dict[str, np.ndarray]:
        return self._diag


def observer_step(obj, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ẑ_k of ``obj`` (ADRC or a controller on its observer) from its ``_z`` = ẑ_(k−1) and ``_u_told`` = u_(k−1)
    (None after a reset: the first step), by :func:`eso_update`; shape like ``q``."""
    first = obj._z is None
    if first:
        zero = np.zeros(q.shape)
        z, u = (zero, zero, zero), zero
    else:
        z, u = obj._z, obj._u_told
    L = obj._L
    return eso_update.py_func(q, z[0], z[1], z[2], u, first, obj._b0, obj.dt, L[..., 0], L[..., 1], L[..., 2])


def observer_settings(obj, owner: str, n_joints, dt, nominal_inertia, control_bandwidth, observer_bandwidth):
    """Validate and set ``obj``'s ``n_joints``, ``dt``, ``nominal_inertia`` (J_n, (n,)), ``control_bandwidth``
    (ω_c, rad/s, (n,); default DOB_CONTROL_RATIO/T) and ``observer_bandwidth`` (ω_o, rad/s, (n,); default
    ADRC_OBSERVER_RATIO/T): the settings of ADRC and of every controller built on its observer; then the
    derived 1/J_n, the observer gains L (:func:`eso_gains`) and the PD gains ω_c², 2 ω_c. Returns (n, T)."""
    n = obj.n_joints = check_n_joints(owner, n_joints)
    T = obj.dt = positive_scalar(f"{owner}.dt", dt)
    obj.nominal_inertia = per_joint(f"{owner}.nominal_inertia", nominal_inertia, n, rule="> 0")
    wc = DOB_CONTROL_RATIO / T if control_bandwidth is None else control_bandwidth
    obj.control_bandwidth = check_bandwidth(
        f"{owner}.control_bandwidth", wc, n, T, limit=MAX_CONTROL_BANDWIDTH_T, allow_zero=False,
        why="the sampled PD z̈ = −ω_c² z − 2ω_c ż is unstable at ω_c T = 1")
    wo = ADRC_OBSERVER_RATIO / T if observer_bandwidth is None else observer_bandwidth
    obj.observer_bandwidth = check_bandwidth(
        f"{owner}.observer_bandwidth", wo, n, T, limit=MAX_OBSERVER_BANDWIDTH_T, allow_zero=False,
        why="the observer must stay well below the Nyquist rate π/T")
    obj._b0 = 1.0 / obj.nominal_inertia
    obj._L = eso_gains(obj.observer_bandwidth, T)
    obj._kp = obj.control_bandwidth ** 2
    obj._kd = 2.0 * obj.control_bandwidth
    return n, T
