"""Gravity feed-forward from the model: u_g = G(q_d) (desired compensation) or G(q), by Pinocchio.

The paper's laws (24), (41) are model-free: on a gravity-loaded joint the bound K̂ and the deadzone
estimate d̂_r (the only constant terms) must learn G(q) as a bias, and while they do the sliding
variable carries a steady one-signed error. Given the robot's model, the law adds the model's gravity
instead, the desired-compensation form of Sadegh & Horowitz (1990, "Stability and robustness analysis
of a class of adaptive controllers for robotic manipulators", IJRR 9(3)): evaluated on the reference
it is exogenous (no encoder noise, no loop through the measured state, so it adds no phase lag under
an input delay), and the error G(q) − G(q_d) = O(‖e‖) is left to the feedback.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ._common import set_field

__all__ = ["GravityFeedforward", "GRAVITY_AT", "gravity_free"]

#: Where G is evaluated: on the reference ("desired") or the measured position ("measured"); "inverse_dynamics":
#: the whole RNEA(q_d, q̇_d, q̈_d) along the reference (gravity, inertia and Coriolis of the demand).
GRAVITY_AT = ("desired", "measured", "inverse_dynamics")


def gravity_free(robot: Any, samples: int = 8, seed: int = 0) -> bool:
    """True when the model's generalized gravity is exactly zero (a horizontal stage).

    G(q) is checked at ``samples`` random postures (:meth:`Robot.random_state`, seeded) and the neutral
    one; Pinocchio's ``computeGeneralizedGravity`` returns exact zeros when no joint axis has a component
    along gravity, so "exactly zero" is the test, not a tolerance.
    """
    rng = np.random.default_rng(seed)
    postures = [robot.neutral()] + [robot.random_state(rng)[0] for _ in range(samples)]
    return all(not np.any(robot.gravity(q)) for q in postures)


@dataclass(frozen=True)
class GravityFeedforward:
    """u_g = G(q_d) or G(q): the model's generalized gravity, N or N·m, added to u_d.

    Parameters
    ----------
    robot : Robot
        The controller's model (:class:`adaptive_rb.model.Robot`; its ``gravity`` is Pinocchio's
        ``computeGeneralizedGravity``).
    at : {"desired", "measured", "inverse_dynamics"}
        Evaluate G on the reference q_d (default) or on the measured q; or feed forward the model's whole
        inverse dynamics along the reference, RNEA(q_d, q̇_d, q̈_d) (Pinocchio's ``rnea``).
    """

    robot: Any
    at: str = "desired"

    def __post_init__(self):
        if self.at not in GRAVITY_AT:
            raise ValueError(f"GravityFeedforward.at must be one of {GRAVITY_AT}; got {self.at!r}")
        if not (hasattr(self.robot, "gravity") and hasattr(self.robot, "nv")):
            raise ValueError(f"GravityFeedforward.robot must be an adaptive_rb Robot (with gravity and nv); "
                             f"got {self.robot!r}")
        set_field(self, "at", str(self.at))

    @property
    def n_joints(self) -> int:
        return int(self.robot.nv)

    def torque(self, q: np.ndarray, q_d: np.ndarray, v_d: np.ndarray | None = None,
               a_d: np.ndarray | None = None) -> np.ndarray:
        """G at q_d (``at="desired"``) or q, or RNEA(q_d, q̇_d, q̈_d), shape like ``q`` ((n,) or (B, n)), N or N·m.

        A reference shared by a batch (q_d of shape (n,)) is evaluated once.
        """
        shape = np.shape(q)
        if self.at == "inverse_dynamics":
            args = [np.asarray(x, dtype=float) for x in (q_d, v_d, a_d)]
            if all(a.ndim == 1 for a in args):
                tau = self.robot.inverse_dynamics(*args)
                return tau if len(shape) == 1 else np.broadcast_to(tau, shape).copy()
            rows = zip(*(np.broadcast_to(a, shape) for a in args))
            return np.array([self.robot.inverse_dynamics(*row) for row in rows]).reshape(shape)
        x = q_d if self.at == "desired" else q
        x = np.asarray(x, dtype=float)
        if x.ndim == 1:
            g = self.robot.gravity(x)
            return g if len(shape) == 1 else np.broadcast_to(g, shape).copy()
        return np.array([self.robot.gravity(row) for row in x]).reshape(shape)
