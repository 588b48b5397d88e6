"""Whether a model is physically valid: the inertia of every moving body, M(q) positive definite, and
the URDF's numbers before urdfdom reads them. Each problem names the link or joint, the rule and the
value (:class:`ModelError`); a doubtful but usable inertial warns (:class:`ModelWarning`).

Used by :class:`adaptive_rb.model.Robot` (at construction) and by :func:`adaptive_rb.model.load_robot`
(on the URDF text); :mod:`adaptive_rb.model` re-exports the public names.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import Sequence

import numpy as np
import pinocchio as pin

__all__ = ["ModelError", "ModelWarning", "body_inertia_problems", "mass_matrix_problem", "INERTIA_RELATIVE_SLACK",
           "INERTIA_ROBOT_SLACK", "MASS_MATRIX_EIGEN_FLOOR", "MASS_MATRIX_DIAGONAL_FLOOR"]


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


# ------------------------------------------------------------ the URDF's numbers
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
