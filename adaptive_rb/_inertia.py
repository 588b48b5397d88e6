"""The inertia figures of :func:`~adaptive_rb.scaling.model_scale` over a set of postures, cached per model.

A preset builds several controllers on one robot and one reference; each scales its gains from
the same M(q), G(q) and reference torques. They are computed once per Pinocchio model content
(its full serialisation: inertias, placements, armature, gravity, limits) and postures, and each
caller gets its own copies.
"""
from __future__ import annotations

import hashlib

import numpy as np

__all__ = ["inertia_figures"]

#: The inertia figures of model_scale, per robot content and postures (a few runs of one robot share them).
_INERTIA_FIGURES: dict[bytes, tuple] = {}
_INERTIA_CACHE_SIZE = 32


def _inertia_key(robot, postures, motion) -> bytes | None:
    """A digest of everything :func:`_inertia_figures` reads: the Pinocchio model's full serialisation (inertias,
    placements, armature, gravity, limits), the postures and the reference's (q̇, q̈); None for anything but an adaptive_rb ``Robot``
    (a subclass or a stand-in may compute M(q) its own way, so it is never cached)."""
    from ._robot import Robot

    if type(robot) is not Robot:
        return None
    h = hashlib.sha256(robot.model.saveToString().encode())
    h.update(np.asarray(robot.model.gravity.vector, dtype=float).tobytes())
    for x in (postures, *(motion or ())):
        h.update(np.ascontiguousarray(np.asarray(x, dtype=float)).tobytes())
    h.update(b"motion" if motion is not None else b"postures")
    return h.digest()


def _inertia_figures(robot, postures, motion) -> tuple:
    """(max diag M, max |G|, the scale m, the coupling c, μ, max |τ| of the reference or NaN) over ``postures``
    (and the reference's ``motion`` = (q̇, q̈), or None): the costly part of model_scale."""
    Ms = [robot.mass_matrix(q) for q in postures]
    max_inertia = np.max([np.diag(M) for M in Ms], axis=0)
    gravity = np.max([np.abs(robot.gravity(q)) for q in postures], axis=0)
    try:
        Minv = [np.linalg.inv(M) for M in Ms]
    except np.linalg.LinAlgError:
        raise ValueError(f"model_scale: M(q) of {robot.name!r} is singular at a sampled posture "
                         f"(a joint without inertia? give it armature)") from None
    D = 1.0 / np.max([np.diag(X) for X in Minv], axis=0)
    c = max(1.0, max(float(np.max(np.linalg.eigvals(X * D[None, :]).real)) for X in Minv))
    m = D / c
    root = np.sqrt(m)
    mu = min(float(np.min(np.linalg.eigvalsh(root[:, None] * X * root[None, :]))) for X in Minv)
    if motion is None:
        torque = np.full(robot.nv, np.nan)
    else:
        torque = np.max([np.abs(robot.inverse_dynamics(q, v, a)) for q, v, a in zip(postures, *motion)], axis=0)
    return max_inertia, gravity, m, c, mu, torque


def inertia_figures(robot, postures, motion) -> tuple:
    """(max diag M, max |G|, the scale m, the coupling c, μ, max |τ| of the reference or NaN), each array a fresh
    copy: computed by :func:`_inertia_figures`, or taken from the cache for the same model and postures."""
    key = _inertia_key(robot, postures, motion)
    figures = _INERTIA_FIGURES.get(key) if key is not None else None
    if figures is None:
        figures = _inertia_figures(robot, postures, motion)
        if key is not None:
            _INERTIA_FIGURES[key] = figures
            while len(_INERTIA_FIGURES) > _INERTIA_CACHE_SIZE:
                _INERTIA_FIGURES.pop(next(iter(_INERTIA_FIGURES)))
    return tuple(np.array(x) if isinstance(x, np.ndarray) else x for x in figures)
