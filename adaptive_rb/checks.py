"""User-facing dynamics checks: Ṁ − 2C skew-symmetry and C q̇ + G = RNEA(q, q̇, 0), and the
physical consistency of the model (masses, inertias, M(q) positive definite)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ._limits import MAX_SAMPLES, check_count, check_seed
from .model import Robot, body_inertia_problems, mass_matrix_problem

__all__ = ["skew_residual", "DynamicsCheck", "check_dynamics", "DEFAULT_TOLERANCE", "PhysicalCheck",
           "check_physical"]

#: Relative tolerance of every residual below. Ṁ comes from RNEA derivatives and C
#: from Pinocchio's Christoffel-consistent algorithm, both exact up to round-off
#: (~n·1e-16 relative); 1e-9 leaves seven orders of margin while a wrong C (Cᵀ, a
#: missing term) gives residuals of order one.
DEFAULT_TOLERANCE = 1e-9


def skew_residual(m_dot: np.ndarray, c: np.ndarray, v: np.ndarray) -> tuple[float, float]:
    """Relative residuals of N = Ṁ − 2C: max|N + Nᵀ| and |q̇ᵀ N q̇|.

    Both are divided by (1 + max|Ṁ| + max|C|)·(1 + ‖q̇‖²) (the second) or
    (1 + max|Ṁ| + max|C|) (the first), so they are dimensionless.
    """
    n_mat = m_dot - 2.0 * c
    scale = 1.0 + np.max(np.abs(m_dot)) + np.max(np.abs(c))
    skew = float(np.max(np.abs(n_mat + n_mat.T)) / scale)
    power = float(abs(v @ n_mat @ v) / (scale * (1.0 + v @ v)))
    return skew, power


@dataclass(frozen=True)
class DynamicsCheck:
    """Worst residuals over the sampled states (all relative; see :func:`skew_residual`)."""

    robot: str
    samples: int
    skew: float
    power: float
    rnea: float
    symmetric: float
    tolerance: float

    @property
    def worst(self) -> float:
        return max(self.skew, self.power, self.rnea, self.symmetric)

    @property
    def ok(self) -> bool:
        return self.worst <= self.tolerance


def check_dynamics(robot: Robot, samples: int = 100, seed: int = 0,
                   tolerance: float = DEFAULT_TOLERANCE) -> DynamicsCheck:
    """Sample states inside the limits and check Property 3 and the RNEA identity.

    Checks, at each (q, q̇): Ṁ − 2C skew (Ṁ from RNEA derivatives, independent of
    C), q̇ᵀ(Ṁ − 2C)q̇ = 0, C q̇ + G = RNEA(q, q̇, 0), and M = Mᵀ.
    """
    samples = check_count("check_dynamics.samples (check --samples)", samples, MAX_SAMPLES, why="random states")
    rng = np.random.default_rng(check_seed("check_dynamics.seed (check --seed)", seed))
    worst = dict(skew=0.0, power=0.0, rnea=0.0, symmetric=0.0)
    for _ in range(int(samples)):
        q, v = robot.random_state(rng)
        m_dot = robot.mass_matrix_derivative(q, v)
        c = robot.coriolis_matrix(q, v)
        skew, power = skew_residual(m_dot, c, v)
        tau0 = np.array(pin.rnea(robot.model, robot.data, q, v, np.zeros(robot.nv)))
        rnea = float(np.max(np.abs(c @ v + robot.gravity(q) - tau0)) / (1.0 + np.max(np.abs(tau0))))
        M = robot.mass_matrix(q)
        sym = float(np.max(np.abs(M - M.T)) / (1.0 + np.max(np.abs(M))))
        for key, val in (("skew", skew), ("power", power), ("rnea", rnea), ("symmetric", sym)):
            worst[key] = max(worst[key], val)
    return DynamicsCheck(robot.name, int(samples), tolerance=tolerance, **worst)


@dataclass(frozen=True)
class PhysicalCheck:
    """Physical consistency of a robot's moving bodies and of M(q) at sampled states.

    Attributes
    ----------
    bodies : int
        Moving bodies checked (links fixed to one another count once, as Pinocchio merges them).
    min_mass : float
        Smallest body mass, kg.
    massless : tuple of str
        Links of the massless bodies (legitimate when M(q) stays positive definite, e.g. the
        intermediate link of a two-joint gimbal); not a failure.
    inertia : tuple of str
        Failures: negative or non-finite mass, an inertia about the centre of mass that is not
        positive semidefinite, principal moments violating the triangle inequality
        (:func:`adaptive_rb.model.body_inertia_problems`; load_robot only warns on the last).
    mass_matrix_eig : float
        Smallest eigenvalue of D^-1/2 M D^-1/2 (D = diag M) over the samples, dimensionless.
    mass_matrix : str or None
        Why M(q) is not positive definite at some sample, naming the joints.
    """

    robot: str
    samples: int
    bodies: int
    min_mass: float
    massless: tuple[str, ...]
    inertia: tuple[str, ...]
    mass_matrix_eig: float
    mass_matrix: str | None

    @property
    def ok(self) -> bool:
        return not self.inertia and self.mass_matrix is None


def check_physical(robot: Robot, samples: int = 100, seed: int = 0) -> PhysicalCheck:
    """Masses >= 0, inertias positive semidefinite with the triangle inequality at every
    moving body, and M(q) positive definite at ``samples`` random states inside the limits.
    """
    samples = check_count("check_physical.samples (check --samples)", samples, MAX_SAMPLES, why="random states")
    seed = check_seed("check_physical.seed (check --seed)", seed)
    model = robot.model
    errors, doubtful = body_inertia_problems(model)
    masses = [float(model.inertias[i].mass) for i in range(1, model.njoints)]
    massless = []
    for i, m in enumerate(masses, start=1):
        if m == 0:
            links = [f.name for f in model.frames if f.type == pin.FrameType.BODY and f.parentJoint == i]
            massless.append(links[0] if links else model.names[i])
    rng = np.random.default_rng(seed)
    worst, problem = np.inf, None
    for _ in range(int(samples)):
        q, _v = robot.random_state(rng)
        eig, why = mass_matrix_problem(robot.mass_matrix(q), robot.joint_names, q)
        worst = min(worst, eig)
        if why is not None and problem is None:
            problem = why
    return PhysicalCheck(robot.name, int(samples), bodies=len(masses), min_mass=min(masses),
                         massless=tuple(massless), inertia=tuple(errors + doubtful),
                         mass_matrix_eig=float(worst), mass_matrix=problem)
