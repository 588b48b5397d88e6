"""The model-reference controller of eq. (16): the oracle baseline with the true plant model."""
from __future__ import annotations

import inspect

import numpy as np
from numpy.typing import ArrayLike

from .._validate import per_joint, positive_scalar
from ..reference import Reference
from ..terms import Feedback, SlidingSurface, SwitchingTerm
from ._inputs import check_batch, read_inputs

__all__ = ["ModelBasedController"]


class ModelBasedController:
    """u_d = −Γ s + M(q) q̈_r + C(q, q̇) q̇_r + G(q) + F_f(q̇) + F_d(t) − ζ sgn(s), u = D⁻¹(u_d).

    The ideal baseline: it uses the true model (Pinocchio, through ``robot``), the
    true friction, disturbance and deadzone widths.

    Parameters
    ----------
    n_joints : int
    dt : float
        Control period, s.
    robot : Robot
        The true rigid-body model (``mass_matrix``, ``coriolis_matrix``, ``gravity``).
    slope : float or ndarray, shape (n,)
        Λ > 0, 1/s.
    feedback_gain : float or ndarray, shape (n,)
        Γ > 0.
    switching_gain : float or ndarray, shape (n,)
        ζ ≥ 0, N or N·m (0: none; the model is exact).
    sign : {"tanh", "exact"}
        sgn(s) of the ζ term.
    boundary_layer : float or ndarray, shape (n,)
        δ > 0, m/s or rad/s.
    friction : object, optional
        True friction with ``force(v) -> (n,)`` (e.g. ``TustinFriction``), evaluated at q̇.
    friction_velocity : {"measured", "desired"}
        Evaluate the true friction at the measured q̇ (eq. 16) or at q̇_d (robust to
        velocity noise and to a stuck joint, where F_f(0) = 0 would give no help).
    deadzone : object, optional
        True deadzone with ``right`` (n,), ``left`` (n,) (and optional ``slope_right``,
        ``slope_left``); inverted exactly: u = d_r + u_d/m_r for u_d > 0,
        d_l + u_d/m_l for u_d < 0, 0 at u_d = 0.
    disturbance : callable, optional
        ``d(t) -> (n,)``, the true F_d(t).

    Notes
    -----
    M q̈_r + C(q, q̇) q̇_r uses Pinocchio's CRBA and Christoffel-consistent
    Coriolis matrix (RNEA(q, q̇, q̈_r) would give C q̇ instead of C q̇_r). A batch
    ``(B, n)`` loops over the plants for the model terms. Diagnostics ``e, e_dot,
    s, u_feedback, u_model, u_friction, u_disturbance, u_switching, u_d, u``.
    """

    _owner = "ModelBasedController"

    def __init__(self, n_joints: int, dt: float, robot, slope: ArrayLike = 10.0, feedback_gain: ArrayLike = 10.0,
                 switching_gain: ArrayLike = 0.0, *, sign: str = "tanh", boundary_layer: ArrayLike = 0.01,
                 friction=None, deadzone=None, disturbance=None, friction_velocity: str = "measured"):
        owner = self._owner
        if friction_velocity not in ("measured", "desired"):
            raise ValueError(f"{owner}.friction_velocity must be 'measured' or 'desired'; got {friction_velocity!r}")
        self.friction_velocity = friction_velocity
        self.surface = SlidingSurface(n_joints, slope)
        n = self.n_joints = self.surface.n_joints
        self.dt = positive_scalar(f"{owner}.dt", dt)
        self.feedback = Feedback(n, feedback_gain)
        self.switching = SwitchingTerm(n, switching_gain, sign=sign, boundary_layer=boundary_layer)
        if robot is None or not all(hasattr(robot, m) for m in ("mass_matrix", "coriolis_matrix", "gravity")):
            raise ValueError(f"{owner}.robot must be a Robot (the true model); got {robot!r}")
        if robot.nv != n:
            raise ValueError(f"{owner}.robot must have nv = {n}; got {robot.nv} for {robot.name!r}")
        self.robot = robot
        if friction is not None:
            force = getattr(friction, "force", None)
            if force is None or len([p for p in inspect.signature(force).parameters.values()
                                     if p.default is inspect.Parameter.empty]) != 1:
                raise ValueError(f"{owner}.friction must have a method force(v) -> (n,) (a static friction "
                                 f"model such as TustinFriction); got {friction!r}")
        self.friction = friction
        if deadzone is not None:
            self._dz_right = per_joint(f"{owner}.deadzone.right", getattr(deadzone, "right", None), n, rule=">= 0")
            self._dz_left = per_joint(f"{owner}.deadzone.left", getattr(deadzone, "left", None), n, rule="<= 0")
            self._dz_mr = per_joint(f"{owner}.deadzone.slope_right", getattr(deadzone, "slope_right", 1.0), n,
                                    rule="> 0")
            self._dz_ml = per_joint(f"{owner}.deadzone.slope_left", getattr(deadzone, "slope_left", 1.0), n,
                                    rule="> 0")
        self.deadzone = deadzone
        if disturbance is not None and not callable(disturbance):
            raise ValueError(f"{owner}.disturbance must be a callable d(t) -> (n,); got {disturbance!r}")
        self.disturbance = disturbance
        self.reset()

    def reset(self, batch: int | None = None) -> None:
        """Forget the last step; ``batch=B`` fixes the batch size."""
        b = check_batch(self._owner, batch)
        self._shape = None if b is None else b + (self.n_joints,)
        self._diag: dict[str, np.ndarray] = {}

    @property
    def diagnostics(self) -> dict[str, np.ndarray]:
        return self._diag

    def _model(self, q: np.ndarray, v: np.ndarray, v_r: np.ndarray, a_r: np.ndarray) -> np.ndarray:
        r = self.robot
        return r.mass_matrix(q) @ a_r + r.coriolis_matrix(q, v) @ v_r + r.gravity(q)

    def update(self, t: float, q: np.ndarray, v: np.ndarray, ref: Reference) -> np.ndarray:
        """The command u, shape like ``q``, N or N·m."""
        q, v, q_d, v_d, a_d = read_inputs(self._owner, self.n_joints, self._shape, t, q, v, ref)
        self._shape = q.shape
        sig = self.surface(t, q, v, q_d, v_d, a_d)
        zeros = np.zeros(q.shape)
        u_fb = self.feedback.torque(sig)
        if q.ndim == 1:
            u_m = self._model(q, v, sig.v_r, sig.a_r)
        else:
            u_m = np.array([self._model(q[b], v[b], sig.v_r[b], sig.a_r[b]) for b in range(q.shape[0])])
        v_f = v if self.friction_velocity == "measured" else np.broadcast_to(v_d, q.shape)
        u_f = np.asarray(self.friction.force(v_f), dtype=float) if self.friction is not None else zeros
        u_dist = np.broadcast_to(np.asarray(self.disturbance(t), dtype=float), q.shape) \
            if self.disturbance is not None else zeros
        u_sw = self.switching.torque(sig)
        u_d = u_fb + u_m + u_f + u_dist + u_sw
        if self.deadzone is not None:
            u = np.where(u_d > 0, self._dz_right + u_d / self._dz_mr,
                         np.where(u_d < 0, self._dz_left + u_d / self._dz_ml, 0.0))
        else:
            u = u_d
        self._diag = {"e": sig.e, "e_dot": sig.e_dot, "s": sig.s, "u_feedback": u_fb, "u_model": u_m,
                      "u_friction": u_f, "u_disturbance": u_dist, "u_switching": u_sw, "u_d": u_d, "u": u}
        return u
