"""URDF → Pinocchio model → M(q), C(q, q̇), G(q) and friends.

Every dynamic quantity comes from Pinocchio's algorithms (``crba``, ``rnea``,
``aba``, ``computeCoriolisMatrix``, ``computeGeneralizedGravity``,
``computeRNEADerivatives``); nothing is re-derived by hand here.
"""
from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ._validate import per_joint, state_vector, unknown_name

__all__ = ["Robot", "load_robot", "load_example_robot", "data_dir", "example_robot_names", "chain_urdf"]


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


def example_robot_names() -> list[str]:
    """Names known to example-robot-data (whether or not they load as fixed-base)."""
    import example_robot_data as erd

    return sorted(erd.ROBOTS)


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
        self.data = model.createData()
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
        self.limits = JointLimits(lower, upper, vel, eff)
        for arr in (lower, upper, vel, eff):
            arr.setflags(write=False)
        self._model_no_gravity = model.copy()
        self._model_no_gravity.gravity.setZero()
        self._data_no_gravity = self._model_no_gravity.createData()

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
                what = "a floating base" if kind in ("JointModelFreeFlyer", "JointModelPlanar") else \
                    f"a joint with {j.nv} degrees of freedom"
                raise ValueError(
                    f"joint {m.names[i]!r} of {self.name!r} is {what} ({kind}, nq={j.nq}, nv={j.nv}); "
                    f"adaptive_rb controls fixed-base robots of 1-dof joints: pass "
                    f"lock_joints=[{m.names[i]!r}] or use a fixed-base URDF")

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
        """Kinetic plus potential energy, J (Pinocchio's kinetic/potential energy)."""
        q, v = self._q(q), self._q(v, "v")
        return float(pin.computeKineticEnergy(self.model, self.data, q, v)
                     + pin.computePotentialEnergy(self.model, self.data, q))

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


# ---------------------------------------------------------------------- loading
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


def load_robot(source: str | os.PathLike, lock_joints: Sequence[str] | None = None,
               armature: ArrayLike | None = None) -> Robot:
    """Load a robot into Pinocchio.

    Parameters
    ----------
    source : str or path
        A preset name in ``robots/`` (``"xy_table"``, ``"two_link_arm"``, ...), a URDF
        file path, a URDF string, or an example-robot-data name (``"ur5"``, ``"panda"``).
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
        floating base or multi-dof joint, an unknown joint in ``lock_joints``.
    FileNotFoundError
        A path that does not exist.
    """
    src = os.fspath(source)
    if "<robot" in src:
        text, continuous = _read_urdf(src, "<string>")
        model, visual = _build(text, "<string>", [], False)
        name = ET.fromstring(text).get("name", "urdf")
        q_ref = None
    elif src.endswith(".urdf") or os.sep in src or os.path.exists(src):
        path = Path(src)
        if not path.is_file():
            raise FileNotFoundError(f"URDF file {str(path)!r} does not exist")
        text, continuous = _read_urdf(path.read_text(), f"{str(path)!r}")
        model, visual = _build(text, str(path), [str(path.parent)], False)
        name = path.stem
        q_ref = None
    else:
        from .presets import preset_names

        presets = preset_names()
        if src in presets:
            from .presets import load_preset

            p = load_preset(src)
            return p.build_robot(lock_joints=lock_joints, armature=armature)
        import example_robot_data as erd

        if src not in erd.ROBOTS:
            raise unknown_name("robot", src, list(presets) + sorted(erd.ROBOTS))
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
