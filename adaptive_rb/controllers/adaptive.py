"""The adaptive (eq. 24) and robust adaptive (eq. 41) laws, and classic sliding mode, built from terms.

Every controller here computes :class:`~adaptive_rb.terms.Sliding` once per
step, sums its terms' torques into u_d, applies the deadzone inverse last,
then advances each estimate by one explicit-Euler step of length ``dt`` and
projects it (what a real-time target does: the estimates used at step k were
computed from the signals of step k − 1).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .._validate import positive_scalar
from ..reference import Reference
from ..terms import (BoundAdaptation, DeadzoneInverse, Feedback, FiniteTimeTerm, FrictionCompensator,
                     FunnelCompensator, GravityFeedforward, SlidingSurface, SwitchingTerm)
from . import _fused
from ._inputs import batch_of, check_batch, frozen, read_inputs

_F8 = np.dtype(np.float64)
#: A batch's update shares its rows among ``reset(threads=)`` numba threads only with this many rows a thread
#: (below, starting the threads costs more than the rows).
THREADED_ROWS = 128
if _fused.AVAILABLE:
    import numba as _numba

__all__ = ["SlidingLawController", "AdaptiveController", "RobustAdaptiveController", "SlidingModeController",
           "AdaptiveState"]


def _spread(a: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``a`` broadcast into ``out`` (every row of a batch), C-contiguous; ``out``."""
    out[...] = a
    return out


@dataclass(frozen=True)
class AdaptiveState:
    """Snapshot of a controller's estimates (read-only arrays; zeros for modules that are off).

    Attributes
    ----------
    bound_estimate : ndarray, shape (..., n, 4)
        K̂.
    friction_estimate : ndarray, shape (..., n, 3)
        θ̂_f = [F̂_c, F̂_s, F̂_v].
    deadzone_right, deadzone_left : ndarray, shape (..., n)
        d̂_r ≥ 0, d̂_l ≤ 0, N or N·m.
    funnel_gain : ndarray, shape (..., n)
        ρ̂.
    funnel_initial : ndarray, shape (..., n)
        ε_0 in use (zeros while not yet chosen or without funnel).
    outside_count : ndarray of int, shape (..., n)
        Control steps each joint spent outside the funnel.
    """

    bound_estimate: np.ndarray
    friction_estimate: np.ndarray
    deadzone_right: np.ndarray
    deadzone_left: np.ndarray
    funnel_gain: np.ndarray
    funnel_initial: np.ndarray
    outside_count: np.ndarray


class SlidingLawController:
    """u_d = −Γ s + Σ terms(s), u = D̂⁻¹(u_d): the common engine of the sliding-variable controllers.

    Use :class:`AdaptiveController`, :class:`RobustAdaptiveController` or
    :class:`SlidingModeController`; an ablation is another set of terms (a term
    given as None is off and reports zeros).

    Parameters
    ----------
    n_joints : int
    dt : float
        Control period T, s (zero-order hold on u; Euler step of the estimates).
    slope : float or ndarray, shape (n,)
        Λ > 0, 1/s.
    feedback_gain : float or ndarray, shape (n,)
        Γ > 0, N·s/m or N·m·s/rad.
    bounds : BoundAdaptation, optional
        −(K̂ φ) ⊙ sgn(s), eq. (25).
    friction : FrictionCompensator, optional
        +F̂_f, eqs. (7), (26)–(28).
    finite_time : FiniteTimeTerm, optional
        −β |s|^γ ⊙ sgn(s).
    switching : SwitchingTerm, optional
        −K ⊙ sgn(s).
    funnel : FunnelCompensator, optional
        −u_u, eqs. (35), (42).
    deadzone : DeadzoneInverse, optional
        u = D̂⁻¹(u_d), eqs. (3)–(4), (29)–(30).
    gravity : GravityFeedforward, optional
        +G(q_d) (or G(q)) from the model, in u_d before the deadzone inverse.

    Notes
    -----
    ``update(t, q, v, ref)`` accepts ``q, v`` of shape ``(n,)`` or ``(B, n)`` (a batch
    of plants in lockstep; the reference may be ``(n,)``, shared). The batch is
    fixed by the first update after construction/``reset()`` or by ``reset(batch=B)``;
    ``reset(batch=B, diagnostics=False)`` (the batch, which logs none) keeps only ``state`` and the
    command: the kernel skips the signal rows, and ``diagnostics`` is refused until the next ``reset()``.

    ``diagnostics`` (arrays of the last step; estimates are those used for its u):
    ``e, e_dot, s, bound_estimate (…, n, 4), friction_estimate (…, n, 3),
    deadzone_right, deadzone_left, funnel_gain, funnel_boundary, outside_funnel
    (0/1), outside_count (cumulative), u_feedback, u_bound, u_friction,
    u_finite_time, u_switching, u_funnel, u_model, u_d, u``. Each ``u_*`` is that term's
    contribution, so u_d is their sum (``u_funnel`` = −u_u; ``u_model`` the gravity feed-forward).
    """

    _owner = "SlidingLawController"

    def __init__(self, n_joints: int, dt: float, slope: ArrayLike = 10.0, feedback_gain: ArrayLike = 10.0, *,
                 bounds: BoundAdaptation | None = None, friction: FrictionCompensator | None = None,
                 finite_time: FiniteTimeTerm | None = None, switching: SwitchingTerm | None = None,
                 funnel: FunnelCompensator | None = None, deadzone: DeadzoneInverse | None = None,
                 gravity: GravityFeedforward | None = None):
        owner = self._owner
        self.surface = SlidingSurface(n_joints, slope)
        n = self.n_joints = self.surface.n_joints
        self.dt = positive_scalar(f"{owner}.dt", dt)
        self.feedback = Feedback(n, feedback_gain)
        kinds = (("bounds", bounds, BoundAdaptation), ("friction", friction, FrictionCompensator),
                 ("finite_time", finite_time, FiniteTimeTerm), ("switching", switching, SwitchingTerm),
                 ("funnel", funnel, FunnelCompensator), ("deadzone", deadzone, DeadzoneInverse),
                 ("gravity", gravity, GravityFeedforward))
        for name, term, cls in kinds:
            if term is None:
                continue
            if not isinstance(term, cls):
                raise ValueError(f"{owner}.{name} must be a {cls.__name__} or None; got {term!r}")
            if term.n_joints != n:
                raise ValueError(f"{owner}.{name} must have n_joints = {n}; got {term.n_joints}")
        self.bounds, self.friction, self.finite_time = bounds, friction, finite_time
        self.switching, self.funnel, self.deadzone = switching, funnel, deadzone
        self.gravity = gravity
        self._fused_on = _fused.AVAILABLE
        #: Number of updates the compiled kernel ran since construction (tests check the kernel did run).
        self.fused_calls = 0
        self._P = _fused.pack_parameters(self)
        self._P.setflags(write=False)
        self._flags = _fused.pack_flags(self)
        self._quiet_flags = _fused.pack_flags(self, signals=False)
        self.reset()

    @property
    def fused(self) -> bool:
        """Run the law as one compiled kernel (default when numba is importable).

        False runs the terms one by one; both give the same u and estimates
        (tests/test_fused.py). An assignment takes effect at the next update.
        """
        return self._fused_on

    @fused.setter
    def fused(self, value: bool) -> None:
        if not isinstance(value, (bool, np.bool_)):
            raise ValueError(f"{self._owner}.fused must be True or False; got {value!r}")
        self._fused_on = bool(value)
        if getattr(self, "_shape", None) is not None and not getattr(self, "_first", True):
            self._use_fused = self._fused_on and _fused.AVAILABLE and self._span.shape == self._shape
            self._hot = self._use_fused
        else:
            self._hot = self._use_fused = False

    # ------------------------------------------------------------------ state
    def reset(self, batch: int | None = None, *, diagnostics: bool = True, threads: int = 1) -> None:
        """Back to the initial estimates; ``batch=B`` fixes the batch size (else the next update does).

        ``diagnostics=False``: the updates until the next reset keep no ``diagnostics`` (the signal rows
        are not written; the command and the estimates are the same numbers), as the batch, which logs
        none, asks. ``threads``: numba threads that share the rows of a batch's update when it has at least
        :data:`THREADED_ROWS` rows a thread (the same numbers; :func:`~adaptive_rb.batch.simulate_batch`
        passes its ABA threads, which count only the idle cores).
        """
        if not isinstance(diagnostics, (bool, np.bool_)):
            raise ValueError(f"{self._owner}.reset: diagnostics must be True or False; got {diagnostics!r}")
        if isinstance(threads, (bool, np.bool_)) or not isinstance(threads, (int, np.integer)) or threads < 1:
            raise ValueError(f"{self._owner}.reset: threads must be an integer >= 1; got {threads!r}")
        self._batch = check_batch(self._owner, batch)
        self._signals = bool(diagnostics)
        self._threads = int(threads)
        self._spare: tuple[np.ndarray, np.ndarray] | None = None  # the quiet updates' reused (out, est_new)
        self._ref_rows: np.ndarray | None = None  # (3, B, n): q_d, q̇_d, q̈_d spread over a batch's rows
        self._shape = None if self._batch is None else self._batch + (self.n_joints,)
        self._funnel = self.funnel
        self._diag: dict[str, np.ndarray] | None = {}
        self._packed: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._hot = self._use_fused = self._shared_span_batch = False  # set by the first update (_start)
        if self._shape is not None:
            self._init_state(self._shape)
        else:
            self._est = self._count = None

    def _init_state(self, shape: tuple[int, ...]) -> None:
        batch = batch_of(shape)
        self._shape = shape
        z = np.zeros(shape)
        z.setflags(write=False)
        self._zeros = z
        self._kernel_zeros = np.zeros(shape)  # the fused kernel's u_g without one: its arrays are writable (below)
        est = np.zeros(shape + (_fused.N_EST,))
        if self.bounds:
            est[..., _fused.EST_K] = self.bounds.initial(batch)
        if self.friction:
            est[..., _fused.EST_THETA] = self.friction.initial(batch)
        if self.deadzone:
            dz = self.deadzone.initial(batch)
            est[..., _fused.EST_DR], est[..., _fused.EST_DL] = dz[..., 0], dz[..., 1]
            est[..., _fused.EST_SIDE] = self.deadzone.initial_side(batch, self.n_joints)
        if self.funnel:
            est[..., _fused.EST_RHO] = self.funnel.initial(batch)
        self._est = est
        self._count = np.zeros(shape, dtype=np.int64)
        self._first = True

    @property
    def state(self) -> AdaptiveState:
        """A frozen snapshot of the current estimates (initial ones before the first update)."""
        if self._shape is None:
            self._init_state((self.n_joints,))
            self._shape = None
        est = self._est
        fun = self._funnel
        eps0 = fun.boundary.initial if fun is not None and fun.boundary.resolved else self._zeros
        return AdaptiveState(frozen(est[..., _fused.EST_K]), frozen(est[..., _fused.EST_THETA]),
                             frozen(est[..., _fused.EST_DR]), frozen(est[..., _fused.EST_DL]),
                             frozen(est[..., _fused.EST_RHO]), frozen(np.broadcast_to(eps0, self._zeros.shape)),
                             frozen(self._count))

    @property
    def diagnostics(self) -> dict[str, np.ndarray]:
        """Arrays of the last update (see the class Notes for the keys)."""
        if not self._signals:
            raise ValueError(f"{self._owner}.diagnostics: not kept after reset(diagnostics=False) (the batch logs "
                             f"none); reset() keeps them again")
        if self._diag is None:  # built on first access after an update
            self._diag = self.unpack_diagnostics(*self._packed)
            if self._shared_span_batch:  # F(t) keeps the shape of a shared ε_0, as the term returns it
                self._diag["funnel_boundary"] = self._diag["funnel_boundary"][0]
        return self._diag

    def diagnostics_packed(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The last update's diagnostics as three arrays (None before the first update).

        ``(signals (…, 13, n), estimates used (…, n, 11), outside_count (…, n))``;
        :meth:`unpack_diagnostics` turns them, or the same arrays stacked along
        new leading axes (a log), into the ``diagnostics`` dict. The simulator
        logs these three instead of the ~20 dict entries.
        """
        return self._packed

    @staticmethod
    def unpack_diagnostics(signals: np.ndarray, estimates: np.ndarray, count: np.ndarray) -> dict[str, np.ndarray]:
        """The ``diagnostics`` dict (views) from :meth:`diagnostics_packed` arrays, with any leading axes."""
        sig = {name: signals[..., i, :] for i, name in enumerate(_fused.SIGNALS)}
        return {
            "e": sig["e"], "e_dot": sig["e_dot"], "s": sig["s"],
            "bound_estimate": estimates[..., _fused.EST_K], "friction_estimate": estimates[..., _fused.EST_THETA],
            "deadzone_right": estimates[..., _fused.EST_DR], "deadzone_left": estimates[..., _fused.EST_DL],
            "funnel_gain": estimates[..., _fused.EST_RHO], "funnel_boundary": sig["funnel_boundary"],
            "outside_funnel": sig["outside_funnel"], "outside_count": count,
            **{name: sig[name] for name in _fused.SIGNALS[5:]},
        }

    # ----------------------------------------------------------------- update
    def _start(self, sig) -> None:
        """First update after a reset: choose ε_0 if needed, warn if s(0) starts outside the funnel."""
        self._first = False
        if self.funnel is not None:
            if not self.funnel.boundary.resolved:
                self._funnel = self.funnel.resolve(sig.s)
            else:
                outside = np.abs(sig.s) >= self._funnel.boundary(sig.t)
                if np.any(outside):
                    joints = sorted(set(np.nonzero(outside)[-1].tolist()))
                    warnings.warn(f"{self._owner}: |s(0)| >= F(0) at joint(s) {joints} (t = {sig.t:.6g} s): the "
                                  f"funnel condition of Remark 3 fails; those joints start outside and their funnel "
                                  f"term stays off until s enters", RuntimeWarning, stacklevel=3)
        shape = self._shape
        span = self._funnel.boundary._span if self._funnel is not None else np.zeros(self.n_joints)
        self._shared_span_batch = self._funnel is not None and len(shape) == 2 and span.ndim == 1
        self._span = np.array(np.broadcast_to(span, shape) if len(shape) == 2 else span, dtype=float, order="C")
        self._use_fused = self.fused and _fused.AVAILABLE and self._span.shape == shape
        self._hot = self._use_fused

    def update(self, t: float, q: np.ndarray, v: np.ndarray, ref: Reference) -> np.ndarray:
        """The command u at time ``t`` (s) for measured ``q``, ``v`` and reference ``ref``.

        Parameters
        ----------
        t : float
        q, v : ndarray, shape (n,) or (B, n)
            m or rad; m/s or rad/s.
        ref : Reference
            q_d, q̇_d, q̈_d, each shape (n,) or (B, n).

        Returns
        -------
        u : ndarray, shape like ``q``
            N or N·m.

        Raises
        ------
        ValueError
            Wrong shape, or NaN/inf in an input (naming the input, joint and t).
        """
        if self._hot:  # float arrays of the right shapes: straight to the compiled kernel (it tests finiteness)
            q_d, v_d, a_d = ref
            shape, nd, f8 = self._shape, np.ndarray, _F8
            row = shape[-1:]  # a reference shared by a batch's rows
            if (type(q) is nd and type(v) is nd and type(q_d) is nd and type(v_d) is nd and type(a_d) is nd
                    and q.shape == shape and v.shape == shape and (q_d.shape == shape or q_d.shape == row)
                    and (v_d.shape == shape or v_d.shape == row) and (a_d.shape == shape or a_d.shape == row)
                    and q.dtype == f8 and v.dtype == f8 and q_d.dtype == f8 and v_d.dtype == f8 and a_d.dtype == f8):
                return self._update_fused(t, q, v, q_d, v_d, a_d)
        q, v, q_d, v_d, a_d = read_inputs(self._owner, self.n_joints, self._shape, t, q, v, ref)
        if self._shape is None:
            self._init_state(q.shape)
        if self._first:
            self._start(self.surface(t, q, v, q_d, v_d, a_d))
        if self._use_fused:
            return self._update_fused(t, q, v, q_d, v_d, a_d)
        return self._update_terms(t, q, v, q_d, v_d, a_d)

    def _feedforward(self, q, q_d, v_d, a_d) -> np.ndarray:
        """The model's feed-forward u_g, shape of the state (zeros without a gravity term)."""
        if self.gravity is None:
            return self._zeros
        return self.gravity.torque(q, q_d, v_d, a_d)

    def _update_fused(self, t, q, v, q_d, v_d, a_d) -> np.ndarray:
        """The whole law in one compiled call (:mod:`._fused`); same u and estimates as the terms."""
        shape, est, count = self._shape, self._est, self._count
        self.fused_calls += 1
        ff = self._feedforward(q, q_d, v_d, a_d)
        if ff is self._zeros:
            ff = self._kernel_zeros
        signals = self._signals
        if signals or self._spare is None:
            out = np.empty(shape[:-1] + (_fused.N_SIG, shape[-1]))
            est_new = np.empty_like(est)
        else:  # nothing keeps the last update's arrays: the signal block and the estimates swap buffers
            out, est_new = self._spare
        count_new = np.empty_like(count)
        flags = self._flags if signals else self._quiet_flags
        if len(shape) == 1:
            ok = _fused.run_row(float(t), self.dt, q, v, q_d, v_d, a_d, ff, self._P, flags, self._span, est,
                                count, out, est_new, count_new)
        else:
            # one argument type for the kernel (_fused.rows_of: writable, C-ordered); a shared (n,) reference row is
            # spread into each row of a buffer the updates reuse
            rows = self._ref_rows
            if rows is None or rows.shape[1:] != shape:
                rows = self._ref_rows = np.empty((3,) + shape)
            q, v, ff = (_fused.rows_of(a, shape) for a in (q, v, ff))
            q_d, v_d, a_d = (_fused.rows_of(a, shape) if a.shape == shape else _spread(a, rows[i])
                             for i, a in enumerate((q_d, v_d, a_d)))
            threads = min(self._threads, shape[0] // THREADED_ROWS)
            if threads > 1:
                _numba.set_num_threads(min(threads, _numba.config.NUMBA_NUM_THREADS))
                kernel = _fused.run_rows_threaded
            else:
                kernel = _fused.run_rows
            ok = kernel(float(t), self.dt, q, v, q_d, v_d, a_d, ff, self._P, flags, self._span, est, count, out,
                        est_new, count_new)
        if not ok:  # NaN or inf somewhere: the full check names the input, joint and t
            read_inputs(self._owner, self.n_joints, shape, t, q, v, Reference(q_d, v_d, a_d))
            raise ValueError(f"{self._owner}.update: non-finite input at t = {t:.6g} s")
        self._diag = None
        self._est, self._count = est_new, count_new
        if not signals:
            self._packed = None
            self._spare = (out, est)
            return out[..., _fused.N_SIG - 1, :].copy()  # the buffer is the next update's
        self._packed = (out, est, count_new)
        return out[..., _fused.N_SIG - 1, :]

    def _update_terms(self, t, q, v, q_d, v_d, a_d) -> np.ndarray:
        """The law term by term (the reference the fused kernel is tested against)."""
        sig = self.surface(t, q, v, q_d, v_d, a_d)
        dt = self.dt
        zeros = self._zeros
        est = self._est
        K, theta, rho = est[..., _fused.EST_K], est[..., _fused.EST_THETA], est[..., _fused.EST_RHO]
        dz = est[..., _fused.EST_DR:_fused.EST_DL + 1]

        u_fb = self.feedback.torque(sig)
        u_d = u_fb
        bounds, friction, finite_time = self.bounds, self.friction, self.finite_time
        switching, funnel, deadzone = self.switching, self._funnel, self.deadzone
        if bounds is not None:
            phi = bounds.regressor_of(sig)
            u_b = bounds.torque(K, sig, phi)
            u_d = u_d + u_b
        else:
            u_b = zeros
        if friction is not None:
            phi_f = friction.regressor_of(sig)
            u_f = friction.torque(theta, sig, phi_f)
            u_d = u_d + u_f
        else:
            u_f = zeros
        u_ft = finite_time.torque(sig) if finite_time is not None else zeros
        u_sw = switching.torque(sig) if switching is not None else zeros
        if finite_time is not None:
            u_d = u_d + u_ft
        if switching is not None:
            u_d = u_d + u_sw
        if funnel is not None:
            gap = funnel.gap(sig)
            outside = gap[1]
            u_u = funnel.torque(rho, sig, gap)
            u_d = u_d + u_u
            F = funnel.boundary(t)
            count = self._count + outside
        else:
            u_u = F = zeros
            outside = zeros
            count = self._count
        u_g = self._feedforward(q, q_d, v_d, a_d)
        u_d = u_d + u_g
        u = deadzone.command(dz, u_d) if deadzone is not None else u_d

        signals = (sig.e, sig.e_dot, sig.s, F, outside, u_fb, u_b, u_f, u_ft, u_sw, u_u, u_g, u_d, u)
        out = np.stack([np.broadcast_to(np.asarray(a, dtype=float), sig.s.shape) for a in signals], axis=-2)
        # explicit Euler over one control period, then projection
        est_new = est.copy()
        if bounds is not None:
            est_new[..., _fused.EST_K] = bounds.project(K + dt * bounds.derivative(K, sig, phi))
        if friction is not None:
            est_new[..., _fused.EST_THETA] = friction.project(theta + dt * friction.derivative(theta, sig, phi_f))
        if deadzone is not None:
            est_new[..., _fused.EST_DR:_fused.EST_DL + 1] = deadzone.step(dz, sig, est[..., _fused.EST_SIDE], dt)
            est_new[..., _fused.EST_SIDE] = deadzone.side(u_d)
        if funnel is not None:
            est_new[..., _fused.EST_RHO] = funnel.project(rho + dt * funnel.derivative(rho, sig, gap))
        self._packed = (out, est, count) if self._signals else None
        self._diag = None
        self._est, self._count = est_new, count
        return out[..., _fused.N_SIG - 1, :]


class AdaptiveController(SlidingLawController):
    """Adaptive law (24): u_d = −Γ s − (K̂ φ) ⊙ sgn(s) + F̂_f − β |s|^γ ⊙ sgn(s), u = D̂⁻¹(u_d).

    Parameters
    ----------
    n_joints : int
    dt : float
        Control period, s.
    slope : float or ndarray, shape (n,)
        Λ > 0, 1/s.
    feedback_gain : float or ndarray, shape (n,)
        Γ > 0.
    bounds : BoundAdaptation, optional
    friction : FrictionCompensator, optional
        None: no friction compensation.
    finite_time : FiniteTimeTerm, optional
    deadzone : DeadzoneInverse, optional
        None: no deadzone inverse.
    gravity : GravityFeedforward, optional
        +G(q_d) from the model (beside the paper's terms; None: the paper's model-free law).

    See Also
    --------
    SlidingLawController : update, diagnostics and batching.
    """

    _owner = "AdaptiveController"

    def __init__(self, n_joints: int, dt: float, slope: ArrayLike = 10.0, feedback_gain: ArrayLike = 10.0, *,
                 bounds: BoundAdaptation | None = None, friction: FrictionCompensator | None = None,
                 finite_time: FiniteTimeTerm | None = None, deadzone: DeadzoneInverse | None = None,
                 gravity: GravityFeedforward | None = None):
        super().__init__(n_joints, dt, slope, feedback_gain, bounds=bounds, friction=friction,
                         finite_time=finite_time, deadzone=deadzone, gravity=gravity)


class RobustAdaptiveController(SlidingLawController):
    """Robust adaptive law (41): the adaptive law (24) minus the funnel compensator u_u.

    u_d = −Γ s − (K̂ φ) ⊙ sgn(s) + F̂_f − β |s|^γ ⊙ sgn(s) − u_u,  u = D̂⁻¹(u_d)

    Parameters
    ----------
    n_joints, dt, slope, feedback_gain, bounds, friction, finite_time, deadzone, gravity
        As in :class:`AdaptiveController`.
    funnel : FunnelCompensator
        u_u and ρ̂ (eqs. 35, 42, Remark 4). With ``boundary.initial=None``, ε_0
        is chosen at the first update as max(2|s(0)|, 10 ε_∞); an explicit ε_0
        with |s(0)| ≥ F(0) warns, naming the joints.
    """

    _owner = "RobustAdaptiveController"

    def __init__(self, n_joints: int, dt: float, slope: ArrayLike = 10.0, feedback_gain: ArrayLike = 10.0, *,
                 funnel: FunnelCompensator, bounds: BoundAdaptation | None = None,
                 friction: FrictionCompensator | None = None, finite_time: FiniteTimeTerm | None = None,
                 deadzone: DeadzoneInverse | None = None, gravity: GravityFeedforward | None = None):
        if funnel is None:
            raise ValueError("RobustAdaptiveController.funnel must be a FunnelCompensator; got None "
                             "(without it, use AdaptiveController)")
        super().__init__(n_joints, dt, slope, feedback_gain, bounds=bounds, friction=friction,
                         finite_time=finite_time, funnel=funnel, deadzone=deadzone, gravity=gravity)


class SlidingModeController(SlidingLawController):
    """Classic first-order sliding mode, u_d = −Γ s − K sgn(s) with the exact sign (chattering reference).

    Parameters
    ----------
    n_joints : int
    dt : float
        Control period, s.
    slope : float or ndarray, shape (n,)
        Λ > 0, 1/s.
    feedback_gain : float or ndarray, shape (n,)
        Γ > 0.
    switching_gain : float or ndarray, shape (n,)
        K ≥ 0, N or N·m.
    sign : {"exact", "tanh"}
        Exact by default; tanh(s/δ) gives the boundary-layer variant.
    boundary_layer : float or ndarray, shape (n,)
        δ > 0, m/s or rad/s (``sign="tanh"``).
    deadzone_right, deadzone_left : float or ndarray, shape (n,)
        Fixed (non-adapted) deadzone inverse widths d_r ≥ 0 ≥ d_l, N or N·m;
        0 and 0 (default) leave u = u_d.
    """

    _owner = "SlidingModeController"

    def __init__(self, n_joints: int, dt: float, slope: ArrayLike = 10.0, feedback_gain: ArrayLike = 10.0,
                 switching_gain: ArrayLike = 1.0, *, sign: str = "exact", boundary_layer: ArrayLike = 0.01,
                 deadzone_right: ArrayLike = 0.0, deadzone_left: ArrayLike = 0.0):
        switching = SwitchingTerm(n_joints, switching_gain, sign=sign, boundary_layer=boundary_layer)
        deadzone = None
        if np.any(np.asarray(deadzone_right, dtype=float) != 0) or np.any(np.asarray(deadzone_left, dtype=float)):
            deadzone = DeadzoneInverse(n_joints, adaptation_rate=0.0, leakage=0.0, initial_right=deadzone_right,
                                       initial_left=deadzone_left)
        super().__init__(n_joints, dt, slope, feedback_gain, switching=switching, deadzone=deadzone)
