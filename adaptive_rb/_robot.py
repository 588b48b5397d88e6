"""The :class:`Robot`: a fixed-base Pinocchio model of 1-dof joints with its workspace (``Data``), its
limits, and M(q), C(q, q̇), G(q), RNEA, ABA, Ṁ and the energy from Pinocchio's algorithms.

Build one with :func:`adaptive_rb.model.load_robot` (which re-exports the names of this module).
"""
from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ._model_checks import ModelError, ModelWarning, body_inertia_problems, mass_matrix_problem
from ._validate import state_vector

__all__ = ["Robot", "JointLimits", "data_bytes"]


def data_bytes(nv: int) -> int:
    """Estimated size of one ``pinocchio.Data`` for ``nv`` joints, bytes.

    Pinocchio allocates four nv x nv x nv second-order RNEA-derivative tensors in every
    Data, 32 nv³ bytes, whether or not they are used; the O(nv²) rest is ~280 nv².
    Measured by RSS on ``chain_urdf(nv)``: 37 MB at nv = 100, 267 MB at 200, 900 MB at 300.
    """
    return 32 * nv ** 3 + 280 * nv ** 2


def _memory_bytes() -> int:
    """Physical memory of this machine (or the cgroup limit when lower), bytes."""
    total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    try:
        limit = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if limit.isdigit():
            total = min(total, int(limit))
    except OSError:
        pass
    return int(total)


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits from the URDF, shape ``(n,)``; ``inf`` where the URDF gives none."""

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


class Robot:
    """A fixed-base robot of 1-dof joints, with its Pinocchio model and workspace.

    Build one with :func:`load_robot`. Methods take ``q`` and ``v`` of shape
    ``(nv,)`` (SI units: m or rad, m/s or rad/s) and return fresh arrays.

    Attributes
    ----------
    name : str
    model : pinocchio.Model
        The dynamics model (armature applied, locked joints removed).
    visual_model : pinocchio.GeometryModel or None
        Visual geometry for meshcat, when the source has any.
    joint_names : list of str, length nv
    limits : JointLimits
    """

    def __init__(self, model: pin.Model, name: str, visual_model: pin.GeometryModel | None = None,
                 source: str = "", continuous: Sequence[str] = ()):
        self.model = model
        self.name = name
        self.visual_model = visual_model
        self.source = source
        self.joint_names = [model.names[i] for i in range(1, model.njoints)]
        self._check_joints()
        lower = np.array(model.lowerPositionLimit, dtype=float)
        upper = np.array(model.upperPositionLimit, dtype=float)
        for jname in continuous:
            if jname in self.joint_names:
                k = self.joint_names.index(jname)
                lower[k], upper[k] = -np.inf, np.inf
        # Pinocchio fills missing limits with ±max-double; treat those as unbounded
        lower[lower <= -1e300] = -np.inf
        upper[upper >= 1e300] = np.inf
        # lower >= upper is no range (URDF's default 0, 0 when <limit> omits them, e.g. double_pendulum): unbounded
        none = lower >= upper
        lower[none], upper[none] = -np.inf, np.inf
        vel = np.array(model.velocityLimit, dtype=float)
        eff = np.array(model.effortLimit, dtype=float)
        vel[(vel <= 0) | (vel >= 1e300)] = np.inf
        eff[(eff <= 0) | (eff >= 1e300)] = np.inf
        for k, jname in enumerate(self.joint_names):
            if not (lower[k] <= upper[k]):
                raise ModelError(f"joint {jname!r} of {name!r}: the lower position limit must be <= the upper one; "
                                 f"got lower = {lower[k]!r}, upper = {upper[k]!r}")
        self.limits = JointLimits(lower, upper, vel, eff)
        for arr in (lower, upper, vel, eff):
            arr.setflags(write=False)
        self._check_memory()
        self.data = model.createData()
        self._check_inertias()
        self._check_mass_matrix()
        # the zero-gravity copy used by mass_matrix_derivative is built on first use: a Data
        # holds 32 nv³ bytes (see data_bytes), 1.2 GB at nv = 300 for the pair built eagerly
        self._model_no_gravity: pin.Model | None = None
        self._data_no_gravity = None

    # ------------------------------------------------------------------ sizes
    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    @property
    def armature(self) -> np.ndarray:
        """Reflected rotor inertia added to the diagonal of M, shape ``(nv,)``, kg or kg·m²."""
        return np.array(self.model.armature, dtype=float)

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, nv={self.nv}, joints={self.joint_names})"

    def _check_joints(self) -> None:
        m = self.model
        if m.njoints <= 1:
            raise ValueError(f"robot {self.name!r} has no movable joint")
        for i in range(1, m.njoints):
            j = m.joints[i]
            if j.nq != 1 or j.nv != 1:
                kind = j.shortname()
                what = {"JointModelFreeFlyer": "a floating base", "JointModelPlanar": "a planar joint",
                        "JointModelSpherical": "a spherical joint"}.get(kind, f"a joint with {j.nv} degrees of freedom")
                raise ValueError(
                    f"joint {m.names[i]!r} of {self.name!r} is {what} ({kind}, nq={j.nq}, nv={j.nv}); "
                    f"adaptive_rb controls fixed-base robots of 1-dof joints: pass "
                    f"lock_joints=[{m.names[i]!r}] or use a fixed-base URDF")

    def _check_memory(self) -> None:
        need, have = data_bytes(self.nv), _memory_bytes()
        if 2 * need > have:
            fits = int((have / 64) ** (1 / 3))
            while fits > 1 and 2 * data_bytes(fits) > have:
                fits -= 1
            raise ValueError(
                f"robot {self.name!r} has nv = {self.nv} joints: one pinocchio.Data takes about "
                f"{need / 1e9:.3g} GB (Pinocchio allocates four nv×nv×nv derivative tensors, 32·nv³ bytes) and a "
                f"Robot needs up to two (mass_matrix_derivative uses a second), more than the "
                f"{have / 1e9:.3g} GB of memory here; at most nv ≈ {fits} fits. Lock joints (lock_joints=[...]) "
                f"or use a smaller model")

    def _check_inertias(self) -> None:
        errors, doubtful = body_inertia_problems(self.model)
        if errors:
            raise ModelError(f"robot {self.name!r}: " + "; ".join(errors))
        for msg in doubtful:
            warnings.warn(f"robot {self.name!r}: {msg}", ModelWarning, stacklevel=4)

    def _check_mass_matrix(self, samples: int = 4, seed: int = 0) -> None:
        """M(q) positive definite at a few seeded random configurations inside the limits.

        Random (not neutral) configurations: a massless link between two joints whose axes
        align at q = 0 (icub's neck) makes M singular there only, a measure-zero set.
        """
        rng = np.random.default_rng(seed)
        for _ in range(samples):
            q, _v = self.random_state(rng)
            _eig, problem = mass_matrix_problem(self.mass_matrix(q), self.joint_names, q)
            if problem is not None:
                raise ModelError(f"robot {self.name!r}: {problem}")

    # ----------------------------------------------------------------- inputs
    def _q(self, q: ArrayLike, name: str = "q") -> np.ndarray:
        return state_vector(name, q, self.nv, robot=self.name)

    # --------------------------------------------------------------- dynamics
    def mass_matrix(self, q: ArrayLike) -> np.ndarray:
        """Joint-space inertia M(q), shape ``(nv, nv)``, full and symmetric (armature included)."""
        q = self._q(q)
        M = pin.crba(self.model, self.data, q)
        M = np.triu(M)
        return M + np.triu(M, 1).T

    def coriolis_matrix(self, q: ArrayLike, v: ArrayLike) -> np.ndarray:
        """Christoffel-consistent C(q, q̇), shape ``(nv, nv)``."""
        q, v = self._q(q), self._q(v, "v")
        return np.array(pin.computeCoriolisMatrix(self.model, self.data, q, v))

    def gravity(self, q: ArrayLike) -> np.ndarray:
        """Generalized gravity G(q), shape ``(nv,)``, N or N·m."""
        q = self._q(q)
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, q))

    def nonlinear_effects(self, q: ArrayLike, v: ArrayLike) -> np.ndarray:
        """C(q, q̇) q̇ + G(q), shape ``(nv,)``."""
        q, v = self._q(q), self._q(v, "v")
        return np.array(pin.nonLinearEffects(self.model, self.data, q, v))

    def inverse_dynamics(self, q: ArrayLike, v: ArrayLike, a: ArrayLike) -> np.ndarray:
        """τ = M q̈ + C q̇ + G by RNEA, shape ``(nv,)``."""
        q, v, a = self._q(q), self._q(v, "v"), self._q(a, "a")
        return np.array(pin.rnea(self.model, self.data, q, v, a))

    def forward_dynamics(self, q: ArrayLike, v: ArrayLike, tau: ArrayLike) -> np.ndarray:
        """q̈ = M⁻¹(τ − C q̇ − G) by ABA, shape ``(nv,)``."""
        q, v, tau = self._q(q), self._q(v, "v"), self._q(tau, "tau")
        return np.array(pin.aba(self.model, self.data, q, v, tau))

    def mass_matrix_derivative(self, q: ArrayLike, v: ArrayLike) -> np.ndarray:
        """Ṁ(q, q̇) = Σ_k ∂M/∂q_k q̇_k, shape ``(nv, nv)``, independent of C.

        Notes
        -----
        Column j of Ṁ is ∂(M(q) e_j)/∂q · q̇, read from Pinocchio's RNEA
        derivatives at zero velocity and gravity (so only M(q) q̈ is
        differentiated). Exact up to round-off; it never uses C.
        """
        q, v = self._q(q), self._q(v, "v")
        if self._model_no_gravity is None:
            model = self.model.copy()
            model.gravity.setZero()
            self._data_no_gravity = model.createData()
            self._model_no_gravity = model
        n = self.nv
        zero = np.zeros(n)
        out = np.empty((n, n))
        a = np.zeros(n)
        for j in range(n):
            a[:] = 0.0
            a[j] = 1.0
            dtau_dq, _, _ = pin.computeRNEADerivatives(self._model_no_gravity, self._data_no_gravity,
                                                       q, zero, a)
            out[:, j] = dtau_dq @ v
        return out

    def energy(self, q: ArrayLike, v: ArrayLike) -> float:
        """Kinetic plus potential energy, J: ½ q̇ᵀ M(q) q̇ + Pinocchio's potential energy.

        M comes from ``crba`` and includes the armature (rotor energy ½ I_a q̇²), which
        ``computeKineticEnergy`` counts only on joints whose axis is a positive coordinate axis.
        """
        q, v = self._q(q), self._q(v, "v")
        return float(0.5 * v @ self.mass_matrix(q) @ v + pin.computePotentialEnergy(self.model, self.data, q))

    def neutral(self) -> np.ndarray:
        """Pinocchio's neutral configuration, shape ``(nv,)``."""
        return np.array(pin.neutral(self.model))

    def random_state(self, rng: np.random.Generator, *, max_velocity: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
        """A configuration inside the position limits (±π where unbounded) and a velocity.

        Velocities are uniform in ±min(velocity limit, ``max_velocity``).
        """
        lo = np.where(np.isfinite(self.limits.lower), self.limits.lower, -np.pi)
        hi = np.where(np.isfinite(self.limits.upper), self.limits.upper, np.pi)
        vmax = np.minimum(self.limits.velocity, max_velocity)
        return rng.uniform(lo, hi), rng.uniform(-vmax, vmax)
