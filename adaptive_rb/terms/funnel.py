"""Funnel boundary and funnel compensator, paper eqs. (35)–(37), (42) with Remark 4."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike

from .._jit import law
from .._validate import _fmt, per_joint
from ._common import check_n_joints, leaky_rate, set_field, upper_limit
from .sliding import Sliding

__all__ = ["FunnelBoundary", "FunnelCompensator", "AUTO_INITIAL_MARGIN", "AUTO_INITIAL_FLOOR", "funnel_boundary",
           "funnel_gap", "funnel_initial", "funnel_torque"]

#: ε_0 chosen from the initial state: max(AUTO_INITIAL_MARGIN·|s(0)|, AUTO_INITIAL_FLOOR·ε_∞).
AUTO_INITIAL_MARGIN = 2.0
AUTO_INITIAL_FLOOR = 10.0
#: A joint is outside the funnel when F − |s| ≤ MIN_GAP·ε_∞ (so u_u stays finite).
MIN_GAP = 1e-12


@law
def funnel_boundary(t, span, decay_rate, final):
    """F(t) = (ε_0 − ε_∞) exp(−a t) + ε_∞ (eq. 37), ``span`` = ε_0 − ε_∞."""
    return span * np.exp(-decay_rate * t) + final


@law
def funnel_gap(F, abs_s, outside_below, floor, floored):
    """(1/(F − |s|) where it applies, outside as 1.0/0.0) (see :meth:`FunnelCompensator.gap`).

    A joint is outside when F − |s| ≤ ``outside_below``. ``floored``: the divisor is
    max(F − |s|, ``floor``) everywhere; else the inverse gap is 0 outside.
    """
    gap = F - abs_s
    outside = (gap <= outside_below) * 1.0
    if floored:
        return 1.0 / np.maximum(gap, floor), outside
    return (1.0 - outside) / np.maximum(gap, floor), outside


@law
def funnel_initial(abs_s0, final):
    """ε_0 chosen from the first filtered error: max(AUTO_INITIAL_MARGIN |s(0)|, AUTO_INITIAL_FLOOR ε_∞)."""
    return np.maximum(AUTO_INITIAL_MARGIN * abs_s0, AUTO_INITIAL_FLOOR * final)


@law
def funnel_torque(rho, s, inv_gap, limit):
    """−u_u = −min(ρ̂ / (F − |s|), k̄) s (eq. 35 with its gain bounded by k̄ at run time; inf: the paper's),
    with ``inv_gap`` from :func:`funnel_gap`."""
    return -np.minimum(rho * inv_gap, limit) * s


@dataclass(frozen=True)
class FunnelBoundary:
    """Prescribed boundary for s: F(t) = (ε_0 − ε_∞) exp(−a t) + ε_∞ (eq. 37).

    The boundary bounds s, so ε carries velocity units (m/s or rad/s), not the
    paper's position units (``design/controller.md``).

    Parameters
    ----------
    n_joints : int
    final : float or ndarray, shape (n,)
        ε_∞ > 0, m/s or rad/s.
    decay_rate : float or ndarray, shape (n,)
        a > 0, 1/s.
    initial : float or ndarray, shape (n,) or (B, n), optional
        ε_0 > ε_∞. None: chosen from the first measured state by :meth:`resolve`.
    """

    n_joints: int
    final: ArrayLike = 0.01
    decay_rate: ArrayLike = 1.0
    initial: ArrayLike | None = None

    #: The table of a preset's ``[controllers.NAME]`` holding this term's gains, and each field's key in
    #: it (field, key): the flat gain key is ``funnel_KEY``; :func:`adaptive_rb.terms.from_gains`
    #: builds the term from them by keyword.
    TABLE = "funnel"
    TABLE_KEYS = (("final", "final"), ("decay_rate", "decay_rate"), ("initial", "initial"))

    def __post_init__(self):
        n = check_n_joints("FunnelBoundary", self.n_joints)
        set_field(self, "n_joints", n)
        eps_inf = per_joint("FunnelBoundary.final", self.final, n, rule="> 0")
        set_field(self, "final", eps_inf)
        set_field(self, "decay_rate", per_joint("FunnelBoundary.decay_rate", self.decay_rate, n, rule="> 0"))
        if self.initial is not None:
            eps0 = np.array(self.initial, dtype=float)
            if eps0.ndim == 2 and eps0.shape[-1] == n:  # one ε_0 per plant of a batch
                if not np.all(np.isfinite(eps0)):
                    raise ValueError(f"FunnelBoundary.initial must be finite; got {_fmt(eps0)}")
                eps0.setflags(write=False)
            else:
                eps0 = per_joint("FunnelBoundary.initial", eps0, n)
            if not np.all(eps0 > eps_inf):
                raise ValueError(f"FunnelBoundary.initial must be > final (ε_0 > ε_∞); got initial "
                                 f"{_fmt(eps0)}, final {_fmt(eps_inf)}")
            set_field(self, "initial", eps0)
            span = eps0 - eps_inf
            span.setflags(write=False)
            set_field(self, "_span", span)

    @property
    def resolved(self) -> bool:
        """Whether ε_0 is known."""
        return self.initial is not None

    def resolve(self, s0: np.ndarray) -> "FunnelBoundary":
        """This boundary with ε_0 chosen from the initial filtered error ``s0`` when it is None.

        ε_0 = max(2 |s(0)|, 10 ε_∞), per joint (shape of ``s0``: ``(n,)`` or ``(B, n)``).
        """
        if self.initial is not None:
            return self
        eps0 = funnel_initial.py_func(np.abs(s0), self.final)
        return replace(self, initial=eps0)

    def __call__(self, t: float) -> np.ndarray:
        """F(t), shape ``(n,)`` (or ``(B, n)`` with a batch ε_0), m/s or rad/s."""
        if self.initial is None:
            raise ValueError("FunnelBoundary.initial is None: call resolve(s0) first")
        return funnel_boundary.py_func(t, self._span, self.decay_rate, self.final)


@dataclass(frozen=True)
class FunnelCompensator:
    """Funnel compensator u_u = ρ̂ s / (F(t) − |s|) with adapted gain ρ̂ ≥ 0.

    Its contribution to u_d is −u_u (eq. 41). The estimate ρ̂ (``funnel_gain``) has
    the shape of s.

    Parameters
    ----------
    n_joints : int
    boundary : FunnelBoundary
        F(t).
    adaptation_rate : float or ndarray, shape (n,)
        γ_ρ > 0.
    leakage : float or ndarray, shape (n,)
        σ_ρ ≥ 0.
    initial_gain : float or ndarray, shape (n,)
        ρ̂(0) ≥ 0, N (or N·m).
    gap_floor : float or ndarray, shape (n,), optional
        None (default, the paper with Remark 4): outside the funnel (|s_i| ≥ F_i)
        u_u,i = 0 and ρ̂_i is frozen; the gain ρ̂/(F − |s|) is unbounded just inside
        and zero outside. A fraction c in (0, 1] per joint: the bounded variant,
        **not the paper's**, that uses the gap max(F − |s|, c ε_∞) everywhere, so
        u_u is continuous at the boundary, its gain is at most ρ̂/(c ε_∞) and it
        stays on (and ρ̂ keeps adapting) outside the funnel. The model-scaled
        gains (:mod:`adaptive_rb.scaling`) choose c from a gain cap.
    gain_limit : float or ndarray, shape (n,)
        k̄ > 0, N·s/m or N·m·s/rad: the run-time bound on the funnel's gain, u_u = min(ρ̂/(F − |s|), k̄) s
        (inf, the default: the paper's unbounded gain). The gap floor bounds the gain only while ρ̂ ≤ ρ̂(0);
        k̄ bounds it whatever ρ̂ has adapted to, so Γ + k̄ stays below the sampled loop's limit.

    Notes
    -----
    ::

        u_u,i = ρ̂_i s_i / (F_i(t) − |s_i|)                       (35)
        ρ̂̇_i  = γ_ρ,i (s_i² / (F_i(t) − |s_i|) − σ_ρ,i ρ̂_i)      (42)

    A joint counts as outside when F − |s| ≤ 10⁻¹² ε_∞; the divisor is never
    zero or negative, so u_u and ρ̂̇ stay finite near and beyond the boundary.
    """

    n_joints: int
    boundary: FunnelBoundary
    adaptation_rate: ArrayLike = 1.0
    leakage: ArrayLike = 0.01
    initial_gain: ArrayLike = 0.0
    gap_floor: float | None = None
    gain_limit: ArrayLike = np.inf

    #: The table of a preset's ``[controllers.NAME]`` holding this term's gains, and each field's key in
    #: it (field, key): the flat gain key is ``funnel_KEY``; :func:`adaptive_rb.terms.from_gains`
    #: builds the term from them by keyword.
    TABLE = "funnel"
    TABLE_KEYS = (("adaptation_rate", "adaptation_rate"), ("leakage", "leakage"), ("initial_gain", "initial_gain"),
                  ("gap_floor", "gap_floor"), ("gain_limit", "gain_limit"))
    KERNEL_BLOCK = (("final", 1), ("decay", 1), ("rate", 1), ("rate_leak", 1), ("floor", 1), ("below", 1),
                    ("limit", 1))

    def kernel_block(self) -> np.ndarray:
        """ε_∞, a, γ_ρ, γ_ρ σ_ρ, the gap floor, the outside threshold, k̄; shape (n, 7)."""
        return np.stack([self.boundary.final, self.boundary.decay_rate, self.adaptation_rate, self._rate_leak,
                         self._floor, self._outside_below, self.gain_limit], axis=-1)

    def __post_init__(self):
        n = check_n_joints("FunnelCompensator", self.n_joints)
        set_field(self, "n_joints", n)
        if not isinstance(self.boundary, FunnelBoundary):
            raise ValueError(f"FunnelCompensator.boundary must be a FunnelBoundary; got {self.boundary!r}")
        if self.boundary.n_joints != n:
            raise ValueError(f"FunnelCompensator.boundary must have n_joints = {n}; "
                             f"got {self.boundary.n_joints}")
        set_field(self, "adaptation_rate",
                  per_joint("FunnelCompensator.adaptation_rate", self.adaptation_rate, n, rule="> 0"))
        set_field(self, "leakage", per_joint("FunnelCompensator.leakage", self.leakage, n, rule=">= 0"))
        set_field(self, "initial_gain",
                  per_joint("FunnelCompensator.initial_gain", self.initial_gain, n, rule=">= 0"))
        set_field(self, "gain_limit", upper_limit("FunnelCompensator.gain_limit", self.gain_limit, n))
        if self.gap_floor is not None:
            c = per_joint("FunnelCompensator.gap_floor", self.gap_floor, n, rule="> 0")
            if np.any(c > 1):
                raise ValueError(f"FunnelCompensator.gap_floor must be in (0, 1] (a fraction of ε_∞); "
                                 f"got {_fmt(c)}")
            c.setflags(write=False)
            set_field(self, "gap_floor", c)
            floor = c * self.boundary.final
        else:
            floor = MIN_GAP * self.boundary.final
        floor.setflags(write=False)
        set_field(self, "_floor", floor)
        outside_below = MIN_GAP * self.boundary.final
        outside_below.setflags(write=False)
        set_field(self, "_outside_below", outside_below)
        rate_leak = self.adaptation_rate * self.leakage
        rate_leak.setflags(write=False)
        set_field(self, "_rate_leak", rate_leak)

    def initial(self, batch: tuple[int, ...] = ()) -> np.ndarray:
        """ρ̂(0), shape ``batch + (n,)``."""
        return np.broadcast_to(self.initial_gain, tuple(batch) + self.initial_gain.shape).copy()

    def resolve(self, s0: np.ndarray) -> "FunnelCompensator":
        """This compensator with ε_0 chosen from ``s0`` if the boundary leaves it None."""
        if self.boundary.resolved:
            return self
        return replace(self, boundary=self.boundary.resolve(s0))

    def gap(self, sig: Sliding) -> tuple[np.ndarray, np.ndarray]:
        """1/(F − |s|) where it applies, and the outside mask; both shaped like ``sig.s``.

        Returns
        -------
        inv_gap : ndarray
            Paper variant: 1/(F − |s|) inside, 0 outside. Floored variant:
            1/max(F − |s|, c ε_∞) everywhere.
        outside : ndarray of bool
            |s| ≥ F (within 10⁻¹² ε_∞).
        """
        inv_gap, outside = funnel_gap.py_func(self.boundary(sig.t), np.abs(sig.s), self._outside_below, self._floor,
                                              self.gap_floor is not None)
        return inv_gap, outside > 0

    def torque(self, est: np.ndarray, sig: Sliding,
               gap: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """−u_u = −min(ρ̂/(F − |s|), k̄) s (0 outside the funnel), shape like ``sig.s``, N or N·m."""
        inv_gap = (self.gap(sig) if gap is None else gap)[0]
        return funnel_torque.py_func(est, sig.s, inv_gap, self.gain_limit)

    def derivative(self, est: np.ndarray, sig: Sliding,
                   gap: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """ρ̂̇ = γ_ρ (s²/(F − |s|) − σ_ρ ρ̂) inside, 0 outside (Remark 4), shape like ``est``."""
        inv_gap, outside = self.gap(sig) if gap is None else gap
        s = sig.s
        rho_dot = leaky_rate.py_func(s * s * inv_gap, est, self.adaptation_rate, self._rate_leak)
        if self.gap_floor is None:
            rho_dot[outside] = 0.0
        return rho_dot

    def project(self, est: np.ndarray) -> np.ndarray:
        """Clip onto ρ̂ ≥ 0 (returns a new array)."""
        return np.maximum(est, 0.0)
