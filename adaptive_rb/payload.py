"""A rigid payload rigidly attached to a robot's link: the plant's model with it, the controller's without.

>>> plant_robot = with_payload(robot, mass=2.0, com=[0, 0, 0.05], frame="panda_link8")
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

__all__ = ["with_payload", "payload_parameters"]


def _vector(owner: str, value, size: int) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.shape != (size,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner} must be {size} finite numbers; got {value!r}")
    return arr


def _payload_inertia(robot, mass: float, com: ArrayLike, inertia: ArrayLike | None, frame: str | None):
    """The payload as a pin.Inertia in the frame of its parent joint, and that joint's index."""
    owner = "payload"
    if isinstance(mass, bool) or not isinstance(mass, (int, float, np.floating)) or not np.isfinite(mass) \
            or mass <= 0:
        raise ValueError(f"{owner}.mass must be a finite number > 0 kg; got {mass!r}")
    c = _vector(f"{owner}.com", com, 3)
    I6 = np.zeros(6) if inertia is None else _vector(f"{owner}.inertia", inertia, 6)
    ixx, ixy, iyy, ixz, iyz, izz = I6
    Ic = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    eig = np.linalg.eigvalsh(Ic)
    if eig[0] < 0 or eig[2] > eig[0] + eig[1] + 1e-12 * max(1.0, eig[2]):
        raise ValueError(f"{owner}.inertia [Ixx, Ixy, Iyy, Ixz, Iyz, Izz] about the centre of mass must be positive "
                         f"semi-definite with principal moments obeying the triangle inequality; got "
                         f"{I6.tolist()} (principal {eig.tolist()})")
    model = robot.model
    if frame is None:
        joint, placement = model.njoints - 1, pin.SE3.Identity()
    else:
        if not isinstance(frame, str) or not model.existFrame(frame):
            from ._validate import unknown_name
            raise unknown_name("payload.frame", str(frame), [f.name for f in model.frames])
        f = model.frames[model.getFrameId(frame)]
        joint, placement = f.parentJoint, f.placement
    if joint == 0:
        raise ValueError(f"payload.frame {frame!r} is attached to the fixed base, not to a moving link")
    return placement.act(pin.Inertia(float(mass), c, Ic)), joint


def payload_parameters(robot, mass: float, com: ArrayLike = (0.0, 0.0, 0.0), inertia: ArrayLike | None = None,
                       frame: str | None = None) -> tuple[np.ndarray, int]:
    """The payload's 10 inertial parameters in its parent joint's frame (Pinocchio's order) and that body's index.

    The index is the body's position in θ (:mod:`adaptive_rb.regressor`), 0-based.
    """
    inert, joint = _payload_inertia(robot, mass, com, inertia, frame)
    return np.asarray(inert.toDynamicParameters(), dtype=float), joint - 1


def with_payload(robot, mass: float, com: ArrayLike = (0.0, 0.0, 0.0), inertia: ArrayLike | None = None,
                 frame: str | None = None):
    """A copy of ``robot`` carrying a rigid payload.

    Parameters
    ----------
    robot : Robot
    mass : float
        kg, > 0.
    com : array_like, shape (3,)
        Centre of mass in ``frame``, m.
    inertia : array_like, shape (6,), optional
        [Ixx, Ixy, Iyy, Ixz, Iyz, Izz] about the centre of mass in ``frame`` axes, kg·m² (None: a point mass).
    frame : str, optional
        A frame of the model (e.g. the flange); None: the last joint's frame.

    Returns
    -------
    Robot
        Same name, joints, limits and armature; the payload added to the inertia of the body
        that carries ``frame``.
    """
    from .model import Robot

    inert, joint = _payload_inertia(robot, mass, com, inertia, frame)
    model = robot.model.copy()
    model.inertias[joint] = model.inertias[joint] + inert
    continuous = [name for k, name in enumerate(robot.joint_names)
                  if np.isinf(robot.limits.lower[k]) and np.isinf(robot.limits.upper[k])]
    return Robot(model, robot.name, getattr(robot, "visual_model", None), getattr(robot, "source", ""),
                 continuous=continuous)
