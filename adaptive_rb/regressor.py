"""Linear-in-parameters dynamics: Pinocchio's joint-torque regressor, the Slotine–Li regressor,
base (identifiable) parameters and the physically consistent set of the inertial parameters.

Every rigid body b of a :class:`~adaptive_rb.model.Robot` has 10 inertial parameters in
Pinocchio's order (``pinocchio.Inertia.toDynamicParameters``)::

    π_b = [m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]

(kg, kg·m, kg·m²; the rotational inertia is about the body frame's origin, not the centre
of mass), and θ = [π_1, …, π_nb] stacks them over the bodies in joint order, shape
``(10 nb,)`` with nb = ``robot.nv`` for the 1-dof chains adaptive_rb loads. The functions take
a ``Robot`` (they can become methods ``Robot.regressor`` etc. later).

Notes
-----
*Regressor.* ``regressor(robot, q, v, a) @ θ = rnea(q, v, a) − armature ⊙ a``: Pinocchio's
``computeJointTorqueRegressor`` covers the rigid bodies; the reflected rotor inertia
(``model.armature``) is a known diagonal term outside θ.

*Slotine–Li regressor.* ``reference_regressor(robot, q, v, v_r, a_r) @ θ = M(q) a_r +
C(q, v) v_r + G(q)`` (rigid-body M, armature excluded) with Pinocchio's Coriolis matrix,
which is the Christoffel one: C(q, v) w = Σ_jk Γ_ijk v_j w_k with Γ_ijk = Γ_ikj, so
C(q, v) w = C(q, w) v is a *symmetric* bilinear form B(v, w) and h(v) = C(q, v) v = B(v, v).
Polarisation then gives B(v, w) = h((v + w)/2) − h((v − w)/2), hence two regressor calls::

    Y_r = Y_g(q, (v + v_r)/2, a_r) − Y_0(q, (v − v_r)/2, 0)

(Y_g with gravity, Y_0 of a zero-gravity copy of the model, so G enters once). The identity
would be wrong for a non-symmetric factorisation of h; ``tests/test_passivity.py`` checks it
against ``crba``, ``computeCoriolisMatrix`` and ``computeGeneralizedGravity``.

*Physical consistency* (Wensing, Kim & Slotine 2017): π_b is realisable by a mass distribution
iff its pseudo-inertia J(π_b) = [[Σ, h], [hᵀ, m]] (4 × 4, Σ = ½ tr(I) 𝟙 − I the second moment
about the origin, h = m c) is positive definite (semi-definite at the boundary).
"""
from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

__all__ = ["N_PARAMS", "PARAMETER_NAMES", "inertial_parameters", "regressor", "reference_regressor",
           "BaseParameters", "base_parameters", "pseudo_inertia", "parameters_from_pseudo_inertia",
           "is_physically_consistent", "log_det_divergence", "log_det_hessian", "PSEUDO_INERTIA_MAP",
           "PSEUDO_INERTIA_DUAL"]

#: Inertial parameters per body.
N_PARAMS = 10
#: Pinocchio's order of one body's parameters.
PARAMETER_NAMES = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")


def _pseudo_map() -> np.ndarray:
    """A (16, 10): vec(J(π)) = A π (row-major vec of the 4 × 4 pseudo-inertia)."""
    A = np.zeros((16, N_PARAMS))
    for k in range(N_PARAMS):
        p = np.zeros(N_PARAMS)
        p[k] = 1.0
        A[:, k] = _pseudo_one(p).ravel()
    return A


def _pseudo_one(p: np.ndarray) -> np.ndarray:
    m, h = p[0], p[1:4]
    ixx, ixy, iyy, ixz, iyz, izz = p[4:]
    inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    J = np.zeros((4, 4))
    J[:3, :3] = 0.5 * np.trace(inertia) * np.eye(3) - inertia
    J[:3, 3] = J[3, :3] = h
    J[3, 3] = m
    return J


#: vec(J(π)) = PSEUDO_INERTIA_MAP @ π, shape (16, 10).
PSEUDO_INERTIA_MAP = _pseudo_map()


def _dual_map() -> np.ndarray:
    """S (16, 10): vec(X(g)) = S g is the symmetric X with ⟨X, J(π)⟩ = gᵀπ for every π."""
    E = np.zeros((16, N_PARAMS))  # vec of a symmetric 4 × 4 from its 10 upper-triangle entries
    k = 0
    for i in range(4):
        for j in range(i, 4):
            E[4 * i + j, k] = E[4 * j + i, k] = 1.0
            k += 1
    return E @ np.linalg.inv(PSEUDO_INERTIA_MAP.T @ E)


#: vec(X) = PSEUDO_INERTIA_DUAL @ g with ⟨X, J(π)⟩ = gᵀπ: the gradient gᵀ of a linear function
#: of π written as a symmetric 4 × 4, shape (16, 10).
PSEUDO_INERTIA_DUAL = _dual_map()
for _a in (PSEUDO_INERTIA_MAP, PSEUDO_INERTIA_DUAL):
    _a.setflags(write=False)


def _bodies(theta: np.ndarray, what: str) -> np.ndarray:
    theta = np.asarray(theta, dtype=float)
    if theta.ndim == 0 or theta.shape[-1] % N_PARAMS:
        raise ValueError(f"{what} must have a last axis of 10 per body (10 nb); got shape {theta.shape}")
    return theta.reshape(theta.shape[:-1] + (-1, N_PARAMS))


def inertial_parameters(robot) -> np.ndarray:
    """θ of the robot's model: the 10 parameters of each body in joint order, shape (10 nb,).

    Units kg, kg·m, kg·m² (Pinocchio's ``toDynamicParameters``: inertia about the body origin).
    """
    model = robot.model
    return np.concatenate([np.asarray(model.inertias[i].toDynamicParameters(), dtype=float)
                           for i in range(1, model.njoints)])


def _state(robot, x, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.shape != (robot.nv,):
        raise ValueError(f"{name} must have shape ({robot.nv},) for {robot.name!r}; got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        j = int(np.nonzero(~np.isfinite(arr))[0][0])
        raise ValueError(f"{name} is not finite at joint {j} ({robot.joint_names[j]!r}) for {robot.name!r}; "
                         f"got {arr[j]!r}")
    return arr


def regressor(robot, q, v, a) -> np.ndarray:
    """Pinocchio's joint-torque regressor Y(q, q̇, q̈), shape (nv, 10 nb).

    Y θ = rnea(q, q̇, q̈) − armature ⊙ q̈ for θ = :func:`inertial_parameters` (N or N·m).

    Parameters
    ----------
    robot : Robot
    q, v, a : array_like, shape (nv,)
        rad or m; rad/s or m/s; rad/s² or m/s².
    """
    q, v, a = (_state(robot, x, name) for x, name in ((q, "q"), (v, "v"), (a, "a")))
    # reshaped: Pinocchio returns a one-joint robot's (1, 10 nb) regressor as a vector
    return np.array(pin.computeJointTorqueRegressor(robot.model, robot.data, q, v, a)).reshape(robot.nv, -1)


class _Workspace:
    """A zero-gravity copy of the model and its own Data (the robot's Data is left alone)."""

    def __init__(self, robot):
        self.model = robot.model
        self.data = robot.model.createData()
        self.model_0 = robot.model.copy()
        self.model_0.gravity = pin.Motion.Zero()
        self.data_0 = self.model_0.createData()


_WORKSPACES: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _workspace(robot) -> _Workspace:
    ws = _WORKSPACES.get(robot)
    if ws is None or ws.model is not robot.model:
        ws = _WORKSPACES[robot] = _Workspace(robot)
    return ws


def reference_regressor(robot, q, v, v_r, a_r, *, check: bool = True) -> np.ndarray:
    """The Slotine–Li regressor Y(q, q̇, q̇_r, q̈_r), shape (nv, 10 nb).

    Y θ = M(q) q̈_r + C(q, q̇) q̇_r + G(q) for every θ (rigid bodies; armature excluded), with
    Pinocchio's Christoffel-consistent C (module Notes: two ``computeJointTorqueRegressor``
    calls). With q̇_r = q̇ and q̈_r = q̈ it equals :func:`regressor`.

    Parameters
    ----------
    robot : Robot
    q, v, v_r, a_r : array_like, shape (nv,)
        Position, velocity, reference velocity and reference acceleration (SI).
    check : bool
        Validate shapes and finiteness (the controllers, which validated their inputs, pass False).
    """
    if check:
        q, v, v_r, a_r = (_state(robot, x, name) for x, name in ((q, "q"), (v, "v"), (v_r, "v_r"), (a_r, "a_r")))
    ws = _workspace(robot)
    plus = 0.5 * (v + v_r)
    minus = 0.5 * (v - v_r)
    Y = pin.computeJointTorqueRegressor(ws.model, ws.data, q, plus, a_r).copy()
    Y -= pin.computeJointTorqueRegressor(ws.model_0, ws.data_0, q, minus, 0.0 * a_r)
    return Y.reshape(robot.nv, -1)  # a one-joint robot's (1, 10 nb) comes back from Pinocchio as a vector


@dataclass(frozen=True)
class BaseParameters:
    """The identifiable combinations of θ, from a pivoted QR of stacked regressors.

    Attributes
    ----------
    independent : ndarray of int, shape (r,)
        Columns of Y kept (base columns), in θ's indexing.
    dependent : ndarray of int, shape (10 nb − r,)
        The other columns: Y[:, dependent] = Y[:, independent] @ regrouping.
    regrouping : ndarray, shape (r, 10 nb − r)
        K: θ_base = θ[independent] + K θ[dependent].
    rank : int
        r, the number of base parameters.
    names : tuple of str
        ``"body.parameter"`` of each independent column.

    Notes
    -----
    Y θ = Y[:, independent] θ_base at every state in the span of the samples (for a rigid chain,
    every state: the regrouping is structural). A direction δθ with δθ[independent] =
    −K δθ[dependent] changes no torque: adaptation cannot learn it.
    """

    independent: np.ndarray
    dependent: np.ndarray
    regrouping: np.ndarray
    rank: int
    names: tuple

    def project(self, theta) -> np.ndarray:
        """θ_base = θ[independent] + K θ[dependent], shape (..., r)."""
        theta = np.asarray(theta, dtype=float)
        return theta[..., self.independent] + theta[..., self.dependent] @ self.regrouping.T

    def columns(self, Y) -> np.ndarray:
        """Y_base = Y[:, independent], shape (..., nv, r)."""
        return np.asarray(Y)[..., self.independent]


def base_parameters(robot, samples: int = 100, seed: int = 0, *, tolerance: float | None = None,
                    max_velocity: float = 2.0) -> BaseParameters:
    """The base (identifiable) parameters of ``robot`` from ``samples`` random states.

    Stacks Y(q, q̇, q̈) over seeded random states within the joint limits
    (:meth:`Robot.random_state`, q̈ ~ N(0, 1)), column-scales it, and takes a QR decomposition
    with column pivoting: the first r pivots are the base columns, r the numerical rank
    (|R_kk| > tolerance · |R_11|; default 1e-9 · max(shape)).

    Raises
    ------
    ValueError
        ``samples`` < 1, or fewer stacked rows than parameters (give more samples).
    """
    from scipy.linalg import qr

    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise ValueError(f"base_parameters.samples must be an integer >= 1; got {samples!r}")
    n = robot.nv
    p = N_PARAMS * (robot.model.njoints - 1)
    if samples * n < p:
        raise ValueError(f"base_parameters.samples = {samples} gives {samples * n} rows for {p} parameters of "
                         f"{robot.name!r}; need samples >= {-(-p // n)}")
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(int(samples)):
        q, v = robot.random_state(rng, max_velocity=max_velocity)
        rows.append(regressor(robot, q, v, rng.normal(size=n)))
    W = np.vstack(rows)
    scale = np.linalg.norm(W, axis=0)
    scale[scale == 0] = 1.0
    _, R, piv = qr(W / scale, mode="economic", pivoting=True)
    diag = np.abs(np.diag(R))
    tol = (1e-9 * max(W.shape)) if tolerance is None else float(tolerance)
    r = int(np.sum(diag > tol * diag[0])) if diag.size and diag[0] > 0 else 0
    ind, dep = np.sort(piv[:r]), np.sort(piv[r:])
    # exact regrouping from the unscaled columns: W[:, dep] = W[:, ind] K
    K = np.linalg.lstsq(W[:, ind], W[:, dep], rcond=None)[0] if dep.size else np.zeros((r, 0))
    K[np.abs(K) < 1e-10 * max(1.0, np.abs(K).max(initial=0.0))] = 0.0
    bodies = [robot.model.names[i] for i in range(1, robot.model.njoints)]
    names = tuple(f"{bodies[k // N_PARAMS]}.{PARAMETER_NAMES[k % N_PARAMS]}" for k in ind)
    for a in (ind, dep, K):
        a.setflags(write=False)
    return BaseParameters(ind, dep, K, r, names)


def pseudo_inertia(theta) -> np.ndarray:
    """J(π_b) per body, shape (..., nb, 4, 4), from θ of shape (..., 10 nb)."""
    P = _bodies(theta, "pseudo_inertia.theta")
    return (P @ PSEUDO_INERTIA_MAP.T).reshape(P.shape[:-1] + (4, 4))


def parameters_from_pseudo_inertia(J) -> np.ndarray:
    """θ from the pseudo-inertias J (..., nb, 4, 4), shape (..., 10 nb) (the inverse of :func:`pseudo_inertia`)."""
    J = np.asarray(J, dtype=float)
    if J.shape[-2:] != (4, 4):
        raise ValueError(f"parameters_from_pseudo_inertia.J must have shape (..., nb, 4, 4); got {J.shape}")
    S = J[..., :3, :3]
    tr = np.trace(S, axis1=-2, axis2=-1)[..., None, None]
    inertia = tr * np.eye(3) - S
    out = np.stack([J[..., 3, 3], J[..., 0, 3], J[..., 1, 3], J[..., 2, 3], inertia[..., 0, 0], inertia[..., 0, 1],
                    inertia[..., 1, 1], inertia[..., 0, 2], inertia[..., 1, 2], inertia[..., 2, 2]], axis=-1)
    return out.reshape(out.shape[:-2] + (-1,))


def is_physically_consistent(theta, tolerance: float = 0.0) -> np.ndarray:
    """Per body: λ_min(J(π_b)) > tolerance (mass > 0 and a realisable inertia), bool array (..., nb)."""
    return np.linalg.eigvalsh(pseudo_inertia(theta))[..., 0] > tolerance


def log_det_divergence(theta, theta_hat) -> np.ndarray:
    """Bregman divergence of ψ(π) = −log det J(π) per body, shape (..., nb) (dimensionless, ≥ 0).

    D(π ‖ π̂) = log det(Ĵ J⁻¹) + tr(Ĵ⁻¹ J) − 4: zero iff π = π̂ (Lee, Wensing & Park 2018).
    """
    J, Jh = pseudo_inertia(theta), pseudo_inertia(theta_hat)
    _, logdet = np.linalg.slogdet(Jh)
    _, logdet_true = np.linalg.slogdet(J)
    return logdet - logdet_true + np.trace(np.linalg.solve(Jh, J), axis1=-2, axis2=-1) - 4.0


def log_det_hessian(theta) -> np.ndarray:
    """∇²ψ(π_b) = Aᵀ (J⁻¹ ⊗ J⁻¹) A per body, shape (nb, 10, 10): the metric P⁻¹ of natural adaptation."""
    Jinv = np.linalg.inv(pseudo_inertia(theta))
    A = PSEUDO_INERTIA_MAP
    return np.einsum("ka,bkl,lc->bac", A, np.einsum("bij,bkl->bikjl", Jinv, Jinv).reshape(-1, 16, 16), A)
