"""URDF → Pinocchio model → M(q), C(q, q̇), G(q) and friends.

Every dynamic quantity comes from Pinocchio's algorithms (``crba``, ``rnea``,
``aba``, ``computeCoriolisMatrix``, ``computeGeneralizedGravity``,
``computeRNEADerivatives``); nothing is re-derived by hand here.
"""
from __future__ import annotations

import os
import re
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ._validate import per_joint, state_vector, unknown_name

__all__ = ["Robot", "load_robot", "load_example_robot", "data_dir", "chain_urdf",
           "ModelError", "ModelWarning", "body_inertia_problems", "mass_matrix_problem", "data_bytes"]


class ModelError(ValueError):
    """A URDF or model whose numbers are physically invalid: the message names the link or
    joint, the rule and the value (negative or non-finite mass, an inertia that is not
    positive semidefinite, a zero joint axis, lower > upper, a singular M(q), ...)."""


class ModelWarning(UserWarning):
    """A physically doubtful but usable inertial (the triangle inequality of the principal
    moments violated, as in several datasheet URDFs)."""


#: Relative slack of the inertia checks: a principal moment may be negative, or exceed the
#: sum of the other two, by this fraction of the body's trace (URDFs print 4-9 digits) ...
INERTIA_RELATIVE_SLACK = 1e-6
#: ... plus this fraction of the robot's largest body trace (junk 1e-18 entries on a
#: point-mass link are physically nil next to a 0.1 kg·m² body).
INERTIA_ROBOT_SLACK = 1e-9
#: M(q) is refused as singular when its Jacobi-scaled form D^-1/2 M D^-1/2 (D = diag M,
#: so revolute and prismatic units compare) has an eigenvalue at or below this, or a
#: diagonal entry is at or below MASS_MATRIX_DIAGONAL_FLOOR x the largest one. Every
#: example-robot-data robot with a regular M stays above 1e-5 and 1e-7 at random q; a
#: joint that moves no mass gives exactly 0, a structural rank loss ~1e-16.
MASS_MATRIX_EIGEN_FLOOR = 1e-9
MASS_MATRIX_DIAGONAL_FLOOR = 1e-12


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


def data_dir(kind: str) -> Path:
    """Directory of the shipped ``urdf`` or ``robots`` files.

    Found beside the package in a source checkout, or inside the installed
    package (``adaptive_rb/urdf``, ``adaptive_rb/robots``) after a regular install.
    """
    if kind not in ("urdf", "robots"):
        raise ValueError(f"data_dir kind must be 'urdf' or 'robots'; got {kind!r}")
    here = Path(__file__).resolve().parent
    installed = here / kind          # a regular install: adaptive_rb/urdf, adaptive_rb/robots
    if installed.is_dir():
        return installed
    checkout = here.parent / kind    # a source checkout or an editable install
    if checkout.is_dir():
        return checkout
    raise FileNotFoundError(f"adaptive_rb's {kind}/ directory is missing (looked in {installed} and {checkout})")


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


# ------------------------------------------------------------ physical checks
def _body_links(model: pin.Model) -> dict[int, list[str]]:
    """The URDF links merged into each body (its joint's child link first, then links fixed to it)."""
    out: dict[int, list[str]] = {i: [] for i in range(model.njoints)}
    for f in model.frames:
        if f.type == pin.FrameType.BODY:
            out[int(f.parentJoint)].append(f.name)
    return out


def _link_label(model: pin.Model, links: dict[int, list[str]], i: int) -> str:
    names = links.get(i) or []
    label = f"link {names[0]!r}" if names else "the body"
    if len(names) > 1:
        label += " (with " + ", ".join(repr(n) for n in names[1:]) + " fixed to it)"
    return f"{label} moved by joint {model.names[i]!r}"


def body_inertia_problems(model: pin.Model) -> tuple[list[str], list[str]]:
    """Check the inertia of every moving body of ``model`` (``model.inertias[1:]``).

    Pinocchio has merged links joined by fixed joints into one body, and links fixed to
    the world into the (static) universe body, which is not checked: its inertia never
    enters the dynamics.

    Returns
    -------
    errors : list of str
        Non-finite or negative mass, non-finite lever or inertia, an inertia about the
        centre of mass that is not positive semidefinite (a principal moment below
        −slack).
    doubtful : list of str
        Principal moments violating the triangle inequality λ₃ ≤ λ₁ + λ₂ + slack
        (several datasheet URDFs do: Allegro fingertips by 11 % of the trace, PR2 sensor
        mounts by 67 %).

    Notes
    -----
    slack = ``INERTIA_RELATIVE_SLACK`` · tr(I) + ``INERTIA_ROBOT_SLACK`` · max over bodies of tr(I).
    A massless body with rotational inertia (a rotor-like link) is accepted: whether a
    joint moves nothing at all is decided on M(q) (:func:`mass_matrix_problem`).
    """
    links = _body_links(model)
    errors: list[str] = []
    doubtful: list[str] = []
    moments: dict[int, np.ndarray] = {}
    for i in range(1, model.njoints):
        inertia = model.inertias[i]
        mass, lever, rot = float(inertia.mass), np.array(inertia.lever), np.array(inertia.inertia)
        label = _link_label(model, links, i)
        if not np.isfinite(mass) or mass < 0:
            errors.append(f"{label} has mass {mass!r}; a mass must be finite and >= 0 kg")
            continue
        if not (np.all(np.isfinite(lever)) and np.all(np.isfinite(rot))):
            errors.append(f"{label} has a non-finite centre of mass {lever.tolist()} or inertia {rot.tolist()}")
            continue
        moments[i] = np.linalg.eigvalsh(0.5 * (rot + rot.T))
    scale = max((float(np.sum(ev)) for ev in moments.values()), default=0.0)
    for i, ev in moments.items():
        trace = float(np.sum(np.abs(ev)))
        slack = INERTIA_RELATIVE_SLACK * trace + INERTIA_ROBOT_SLACK * scale
        label = _link_label(model, links, i)
        shown = ", ".join(f"{x:.6g}" for x in ev)
        if ev[0] < -slack:
            errors.append(f"{label}: the inertia about the centre of mass must be positive semidefinite; its "
                          f"principal moments are [{shown}] kg·m² (mass {float(model.inertias[i].mass):.6g} kg)")
        elif ev[2] > ev[0] + ev[1] + slack:
            doubtful.append(f"{label}: the principal moments of inertia [{shown}] kg·m² violate the triangle "
                            f"inequality (largest <= sum of the other two) by {ev[2] - ev[0] - ev[1]:.3g} kg·m² "
                            f"({(ev[2] - ev[0] - ev[1]) / trace:.1%} of the trace): no rigid body has them")
    return errors, doubtful


def mass_matrix_problem(M: np.ndarray, joint_names: Sequence[str],
                        q: np.ndarray | None = None) -> tuple[float, str | None]:
    """Whether M is positive definite, and a message naming the joints when it is not.

    Returns
    -------
    eig : float
        Smallest eigenvalue of D^-1/2 M D^-1/2 (D = diag M; dimensionless, 1 for a
        diagonal M), 0 when a diagonal entry is at or below the floor.
    problem : str or None
        Names the joints whose M[i, i] is at most ``MASS_MATRIX_DIAGONAL_FLOOR`` × max
        diag (their motion moves no mass or inertia), or the joints spanning the
        eigenvector of the smallest scaled eigenvalue when it is at most
        ``MASS_MATRIX_EIGEN_FLOOR``.
    """
    M = np.asarray(M, dtype=float)
    where = "" if q is None else f" at q = {np.array2string(np.asarray(q), precision=4, separator=', ', threshold=12)}"
    fix = ("give the link(s) it moves an <inertial>, add armature (rotor inertia) for it, or lock it with "
           "lock_joints=[...]")
    if not np.all(np.isfinite(M)):
        bad = sorted({joint_names[k] for k in np.argwhere(~np.isfinite(M))[:, 0]})
        return float("nan"), f"M(q) is not finite{where} in the rows of joint(s) {bad}"
    d = np.diag(M)
    top = float(np.max(d)) if d.size else 0.0
    zero = np.flatnonzero(d <= MASS_MATRIX_DIAGONAL_FLOOR * max(top, 0.0))
    if top <= 0 or zero.size:
        which = zero if zero.size else np.arange(d.size)
        named = ", ".join(f"{joint_names[k]!r} (M[{k},{k}] = {d[k]:.3g})" for k in which)
        return 0.0, (f"M(q) is singular{where}: the motion of joint(s) {named} moves no mass or inertia "
                     f"(M[i,i] <= {MASS_MATRIX_DIAGONAL_FLOOR:g} x max diag {top:.3g}); {fix}")
    s = 1.0 / np.sqrt(d)
    w, V = np.linalg.eigh(M * s[:, None] * s[None, :])
    eig = float(w[0])
    if eig <= MASS_MATRIX_EIGEN_FLOOR:
        vec = V[:, 0]
        order = [k for k in np.argsort(-np.abs(vec)) if abs(vec[k]) >= 0.1]
        named = ", ".join(f"{joint_names[k]!r} ({vec[k]:+.2f})" for k in order)
        return eig, (f"M(q) is singular{where}: the smallest eigenvalue of D^-1/2 M D^-1/2 (D = diag M) is "
                     f"{eig:.3g} <= {MASS_MATRIX_EIGEN_FLOOR:g}, along joints {named}: together they move no "
                     f"mass or inertia; {fix}")
    return eig, None


# ---------------------------------------------------------------------- loading
_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")
_INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


def _numbers(el: ET.Element | None, attr: str, count: int, what: str, origin: str) -> np.ndarray | None:
    """``count`` finite numbers from ``el.get(attr)`` (None when absent), else a ModelError naming ``what``."""
    if el is None or el.get(attr) is None:
        return None
    raw = el.get(attr)
    try:
        vals = np.array([float(x) for x in raw.split()], dtype=float)
    except ValueError:
        vals = np.array([])
    if vals.shape != (count,) or not np.all(np.isfinite(vals)):
        n = "a finite number" if count == 1 else f"{count} finite numbers"
        raise ModelError(f"URDF {origin}: {what} {attr}= must be {n}; got {raw!r}")
    return vals


def _check_urdf_numbers(root: ET.Element, origin: str) -> None:
    """Per-link and per-joint values of the URDF XML, before urdfdom reads them.

    urdfdom reads ``mass value="nan"`` as a massless link (printing an error and going
    on) and refuses a NaN axis or an inf origin with a generic message; here each is
    named with its link or joint and attribute.
    """
    for link in root.findall("link"):
        lname = link.get("name")
        inertial = link.find("inertial")
        if inertial is None:
            continue
        where = f"link {lname!r} <inertial>"
        for attr in ("xyz", "rpy"):
            _numbers(inertial.find("origin"), attr, 3, f"{where} <origin>", origin)
        mass_el = inertial.find("mass")
        mass = _numbers(mass_el, "value", 1, f"{where} <mass>", origin)
        if mass is not None and mass[0] < 0:
            raise ModelError(f"URDF {origin}: {where} <mass> value= must be >= 0 kg; got {mass_el.get('value')!r}")
        inertia = inertial.find("inertia")
        for key in _INERTIA_KEYS:
            _numbers(inertia, key, 1, f"{where} <inertia>", origin)
    for joint in root.findall("joint"):
        jname, jtype = joint.get("name"), joint.get("type")
        if jtype not in _JOINT_TYPES:
            raise ValueError(f"URDF {origin}: joint {jname!r} has type {jtype!r}; URDF joint types are "
                             f"{', '.join(_JOINT_TYPES)} (adaptive_rb controls revolute, continuous and prismatic "
                             f"ones; a ball joint is three revolute joints)")
        where = f"joint {jname!r}"
        for attr in ("xyz", "rpy"):
            _numbers(joint.find("origin"), attr, 3, f"{where} <origin>", origin)
        if jtype in ("revolute", "continuous", "prismatic", "planar"):
            axis = _numbers(joint.find("axis"), "xyz", 3, f"{where} <axis>", origin)
            if axis is not None and not np.any(axis != 0):
                raise ModelError(f"URDF {origin}: {where} <axis> xyz= must be a nonzero vector; "
                                 f"got {joint.find('axis').get('xyz')!r}")
        limit = joint.find("limit")
        if limit is not None and jtype != "fixed":
            vals = {k: _numbers(limit, k, 1, f"{where} <limit>", origin) for k in ("lower", "upper", "effort", "velocity")}
            for k in ("effort", "velocity"):
                if vals[k] is not None and vals[k][0] < 0:
                    unit = "N or N·m" if k == "effort" else "m/s or rad/s"
                    raise ModelError(f"URDF {origin}: {where} <limit> {k}= must be >= 0 ({unit}; 0 means no "
                                     f"limit); got {limit.get(k)!r}")
            if jtype in ("revolute", "prismatic"):
                lo = 0.0 if vals["lower"] is None else vals["lower"][0]
                hi = 0.0 if vals["upper"] is None else vals["upper"][0]
                if lo > hi:
                    raise ModelError(f"URDF {origin}: {where} <limit> lower= must be <= upper=; got lower = "
                                     f"{limit.get('lower')!r}, upper = {limit.get('upper')!r}")
        dyn = joint.find("dynamics")
        for k in ("damping", "friction"):
            val = _numbers(dyn, k, 1, f"{where} <dynamics>", origin)
            if val is not None and val[0] < 0:
                raise ModelError(f"URDF {origin}: {where} <dynamics> {k}= must be >= 0; got {dyn.get(k)!r}")


def _read_urdf(text: str, origin: str) -> tuple[str, list[str]]:
    """Validate URDF text; rewrite ``continuous`` joints as unbounded ``revolute``.

    Returns the text to hand to Pinocchio and the names of the continuous joints.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        line, col = exc.position
        raise ValueError(f"malformed URDF {origin}: XML error at line {line}, column {col}: {exc}") from None
    if root.tag != "robot":
        raise ValueError(f"malformed URDF {origin}: root element is <{root.tag}>, expected <robot>")
    links = {el.get("name") for el in root.findall("link")}
    if not links:
        raise ValueError(f"malformed URDF {origin}: no <link> element")
    continuous = []
    for joint in root.findall("joint"):
        jname, jtype = joint.get("name"), joint.get("type")
        if jname is None or jtype is None:
            raise ValueError(f"malformed URDF {origin}: a <joint> lacks a name or type attribute")
        for tag in ("parent", "child"):
            el = joint.find(tag)
            link = None if el is None else el.get("link")
            if link not in links:
                raise ValueError(f"malformed URDF {origin}: joint {jname!r} names {tag} link {link!r}, "
                                 f"which is not a <link> of the file")
        if jtype in ("revolute", "prismatic") and joint.find("limit") is None:
            raise ValueError(f"malformed URDF {origin}: {jtype} joint {jname!r} needs a <limit> element")
    _check_urdf_numbers(root, origin)
    for joint in root.findall("joint"):
        jname, jtype = joint.get("name"), joint.get("type")
        if jtype == "continuous":
            continuous.append(jname)
            joint.set("type", "revolute")
            limit = joint.find("limit")
            if limit is None:
                limit = ET.SubElement(joint, "limit", effort="0", velocity="0")
            limit.set("lower", "-1e300")
            limit.set("upper", "1e300")
    if continuous:
        text = ET.tostring(root, encoding="unicode")
    _yourdfpy_gate(text, origin)
    return text, continuous


def _yourdfpy_gate(text: str, origin: str) -> None:
    """yourdfpy's own validation (kinematic tree, joint types) as a second gate."""
    import io
    import logging

    import yourdfpy

    log = logging.getLogger("yourdfpy")
    level = log.level
    log.setLevel(logging.CRITICAL)
    try:
        urdf = yourdfpy.URDF.load(io.BytesIO(text.encode()), build_scene_graph=False, load_meshes=False,
                                  build_collision_scene_graph=False, load_collision_meshes=False)
    except Exception as exc:  # yourdfpy raises several exception types on bad files
        raise ValueError(f"malformed URDF {origin}: {exc}") from None
    finally:
        log.setLevel(level)
    for err in getattr(urdf, "errors", []) or []:
        if "Mesh" in str(err) or "mesh" in str(err):
            continue  # meshes are not loaded here
        raise ValueError(f"malformed URDF {origin}: {err}")


def _build(text: str, origin: str, package_dirs: Sequence[str], free_flyer: bool):
    try:
        if free_flyer:
            model = pin.buildModelFromXML(text, pin.JointModelFreeFlyer())
        else:
            model = pin.buildModelFromXML(text)
    except Exception as exc:
        raise ValueError(f"Pinocchio could not build URDF {origin}: {exc}") from None
    visual = None
    try:
        visual = pin.buildGeomFromUrdfString(model, text, pin.GeometryType.VISUAL,
                                             package_dirs=list(package_dirs))
    except Exception:  # geometry is optional for dynamics; missing meshes must not block it
        visual = None
    return model, visual


def _lock(model: pin.Model, visual, lock_joints: Sequence[str], q_ref: np.ndarray | None, name: str):
    names = [model.names[i] for i in range(1, model.njoints)]
    ids = []
    for jname in lock_joints:
        if jname not in names:
            raise unknown_name(f"joint in lock_joints of {name!r}:", jname, names)
        ids.append(model.getJointId(jname))
    if not ids:
        return model, visual
    q0 = pin.neutral(model) if q_ref is None else np.asarray(q_ref, dtype=float)
    if visual is not None:
        try:
            model, visual = pin.buildReducedModel(model, visual, ids, q0)
            return model, visual
        except ValueError:  # ambiguous frame names in the geometry: reduce the dynamics alone
            visual = None
    model = pin.buildReducedModel(model, ids, q0)
    return model, visual


_XML_START = re.compile(r"\A\ufeff?\s*(<\?xml\b.*?\?>\s*)?(<!--.*?-->\s*)*<robot[\s>/]", re.DOTALL)


def _source_kind(source) -> tuple[str, str]:
    """Classify ``load_robot``'s source as ``"text"`` (URDF XML), ``"path"`` or ``"name"``.

    A ``os.PathLike`` is always a path; bytes are URDF text (UTF-8). A str is URDF text when
    it starts, after whitespace, an optional ``<?xml ...?>`` prolog and comments, with
    ``<robot`` (or with ``<`` and names no existing file: malformed XML is then reported as
    such); a path when it has a suffix (``.urdf``, ``.xml``, ...), a path separator, or
    exists; else a preset or example-robot-data name.
    """
    if isinstance(source, (bytes, bytearray)):
        try:
            return "text", bytes(source).decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise ValueError(f"load_robot.source: bytes are read as URDF text and must be UTF-8; {exc}") from None
    if isinstance(source, os.PathLike):
        path = os.fspath(source)
        return "path", os.fsdecode(path)
    if not isinstance(source, str):
        raise TypeError(f"load_robot.source must be a str (preset name, URDF path or URDF text), bytes (URDF "
                        f"text) or an os.PathLike (URDF path); got {type(source).__name__} {source!r:.60}")
    if _XML_START.match(source):
        return "text", source
    stripped = source.lstrip("\ufeff \t\r\n")
    if stripped.startswith("<") and not os.path.exists(source):
        return "text", source
    seps = {os.sep, "/"} | ({os.altsep} if os.altsep else set())
    if any(c in source for c in seps) or Path(source).suffix or os.path.exists(source):
        return "path", source
    return "name", source


def load_robot(source: str | bytes | os.PathLike, lock_joints: Sequence[str] | None = None,
               armature: ArrayLike | None = None) -> Robot:
    """Load a robot into Pinocchio.

    Parameters
    ----------
    source : str, bytes or path
        A preset name in ``robots/`` (``"xy_table"``, ``"two_link_arm"``, ...), a URDF
        file path (any ``os.PathLike``, or a str with a suffix or a path separator), URDF
        text (a str starting with ``<robot``, after an optional ``<?xml ...?>`` prolog and
        comments; or UTF-8 bytes), or an example-robot-data name (``"ur5"``, ``"panda"``).
    lock_joints : sequence of str, optional
        Joints fixed at their reference posture (example-robot-data's, else neutral).
        A preset's own ``lock_joints`` are used when this is None.
    armature : float or array_like, shape (nv,), optional
        Reflected rotor inertia (kg for prismatic, kg·m² for revolute joints) added to
        the model's diagonal. A preset's own armature is used when this is None.

    Returns
    -------
    Robot

    Raises
    ------
    ValueError
        Unknown name (with the closest valid one), malformed URDF (with line), a
        floating base or multi-dof joint, an unknown joint in ``lock_joints``, a model
        too large for the memory (see :func:`data_bytes`).
    ModelError
        (a ValueError) Physically invalid numbers, naming the link or joint and the
        value: non-finite values, negative mass, an inertia that is not positive
        semidefinite, a zero axis, lower > upper, negative effort or velocity limits or
        dynamics, or an M(q) that is singular at random configurations (a joint that
        moves no mass).
    FileNotFoundError
        A path that does not exist.
    TypeError
        A source that is none of the above types.

    Warns
    -----
    ModelWarning
        A body whose principal moments violate the triangle inequality.
    """
    kind, src = _source_kind(source)
    if kind == "text":
        text, continuous = _read_urdf(src, "<string>")
        model, visual = _build(text, "<string>", [], False)
        name = ET.fromstring(text).get("name", "urdf")
        q_ref = None
    elif kind == "path":
        path = Path(src)
        if not path.is_file():
            what = "is a directory, not a file" if path.is_dir() else "does not exist"
            here = "" if path.is_absolute() else f" (relative to the working directory {os.getcwd()})"
            raise FileNotFoundError(f"URDF file {str(path)!r} {what}{here}")
        text, continuous = _read_urdf(path.read_text(), f"{str(path)!r}")
        model, visual = _build(text, str(path), [str(path.parent)], False)
        name = path.stem
        q_ref = None
    else:
        import example_robot_data as erd

        if src not in erd.ROBOTS:
            presets = sorted(p.stem for p in data_dir("robots").glob("*.toml"))
            if src in presets:
                raise ValueError(f"{src!r} is a preset, not a robot file or example-robot-data name: load it with "
                                 f"adaptive_rb.load_robot (adaptive_rb.presets.load_robot), which knows presets")
            raise unknown_name("robot", src, presets + sorted(erd.ROBOTS))
        return load_example_robot(src, lock_joints, armature)
    return _finish(model, visual, name, src, continuous, lock_joints, armature, q_ref)


def load_example_robot(name: str, lock_joints: Sequence[str] | None = None,
                       armature: ArrayLike | None = None) -> Robot:
    """Load ``name`` from example-robot-data's URDF (its own presets do not apply).

    Floating-base robots need ``lock_joints=["root_joint"]``; locked joints are
    fixed at example-robot-data's reference posture.
    """
    import example_robot_data as erd
    from example_robot_data import robots_loader

    if name not in erd.ROBOTS:
        raise unknown_name("example-robot-data robot", name, erd.ROBOTS)
    loader = robots_loader.ROBOTS[name]()
    urdf_path = Path(loader.df_path)
    text, continuous = _read_urdf(urdf_path.read_text(), f"{str(urdf_path)!r}")
    model, visual = _build(text, str(urdf_path), [loader.model_path, str(Path(loader.model_path).parent),
                                                  str(Path(loader.model_path).parent.parent)],
                           bool(loader.free_flyer))
    q_ref = None
    if lock_joints:
        try:
            q_ref = np.array(erd.load(name).q0)
        except Exception:  # no reference posture: lock at neutral
            q_ref = None
        if q_ref is not None and q_ref.shape != (model.nq,):
            q_ref = None
    return _finish(model, visual, name, name, continuous, lock_joints, armature, q_ref)


def _finish(model, visual, name, src, continuous, lock_joints, armature, q_ref) -> Robot:
    model, visual = _lock(model, visual, list(lock_joints or []), q_ref, name)
    if armature is not None:
        model.armature = per_joint(f"{name}.armature", armature, model.nv, rule=">= 0").copy()
    robot = Robot(model, name, visual, source=src, continuous=continuous)
    return robot


def chain_urdf(n: int, length: float = 0.1, mass: float = 0.2) -> str:
    """An n-link planar revolute chain (axes along z, so gravity does no work), as a URDF string.

    Parameters
    ----------
    n : int
        Number of links and joints, ≥ 1.
    length : float
        Link length, m (uniform bars, centre of mass at mid-length).
    mass : float
        Link mass, kg.
    """
    if int(n) != n or n < 1:
        raise ValueError(f"chain_urdf.n must be an integer >= 1; got {n!r}")
    parts = ['<?xml version="1.0"?>', f'<robot name="chain{n}">', '<link name="link0"/>']
    inertia = mass * length ** 2 / 12
    for i in range(1, int(n) + 1):
        parts.append(
            f'<joint name="joint{i}" type="revolute"><parent link="link{i - 1}"/><child link="link{i}"/>'
            f'<origin xyz="{length if i > 1 else 0.0} 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>'
            f'<limit lower="-3.0" upper="3.0" effort="50" velocity="10"/></joint>')
        parts.append(
            f'<link name="link{i}"><inertial><origin xyz="{length / 2} 0 0" rpy="0 0 0"/><mass value="{mass}"/>'
            f'<inertia ixx="1e-5" ixy="0" ixz="0" iyy="{inertia}" iyz="0" izz="{inertia}"/></inertial></link>')
    parts.append("</robot>")
    return "\n".join(parts)
