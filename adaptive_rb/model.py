"""URDF → Pinocchio model → M(q), C(q, q̇), G(q) and friends.

Every dynamic quantity comes from Pinocchio's algorithms (``crba``, ``rnea``,
``aba``, ``computeCoriolisMatrix``, ``computeGeneralizedGravity``,
``computeRNEADerivatives``); nothing is re-derived by hand here.

The URDF is read and checked here (:func:`load_robot`, :func:`load_example_robot`); the :class:`Robot`
and its dynamics live in ``_robot.py``, the physical checks (:class:`ModelError`, inertias, M(q), the
URDF's numbers) in ``_model_checks.py``; this module re-exports their public names.
"""
from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Sequence

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ._model_checks import (INERTIA_RELATIVE_SLACK, INERTIA_ROBOT_SLACK, MASS_MATRIX_DIAGONAL_FLOOR,
                            MASS_MATRIX_EIGEN_FLOOR, ModelError, ModelWarning, _check_urdf_numbers,
                            body_inertia_problems, mass_matrix_problem)
from ._robot import JointLimits, Robot, data_bytes
from ._validate import per_joint, unknown_name

__all__ = ["Robot", "load_robot", "load_example_robot", "data_dir", "chain_urdf",
           "ModelError", "ModelWarning", "body_inertia_problems", "mass_matrix_problem", "data_bytes",
           "JointLimits", "INERTIA_RELATIVE_SLACK", "INERTIA_ROBOT_SLACK", "MASS_MATRIX_EIGEN_FLOOR",
           "MASS_MATRIX_DIAGONAL_FLOOR"]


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