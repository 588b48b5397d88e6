"""The plant: a :class:`~adaptive_rb.model.Robot` plus its servo nonlinearities.

    M(q) q̈ + C(q, q̇) q̇ + G(q) + F_f(q̇) + F_d(t) = D(sat(u))          (paper eq. 1)

Stick–slip with Tustin friction
-------------------------------
Each joint is either *sliding* (friction σ·[F_c + (F_s − F_c) e^{−(v/v_s)²}] + F_v v
with the direction σ = sgn(v) held over an integration step) or *stuck*
(v = 0 exactly, friction is whatever holds it there). At the start of every
integration step the stuck joints' holding forces are solved with the other
joints free:

    q̈_S = 0,  q̈_F = M_FF⁻¹ (τ_F − h_F − F_f,F),  f_S = τ_S − h_S − M_SF q̈_F

(h = C q̇ + G). The stuck joint with the largest |f_i| / F_s,i above 1 breaks
away in the direction of f_i; the rest are solved again, until every remaining
stuck joint holds. A sliding joint whose velocity crosses zero inside a step
is stopped at the crossing: the step is integrated again to the root of the cubic
Hermite interpolant of σ_j v_j over the step (from v and v̇ at both ends), which is
taken, moved by one Newton correction, when σ_j v_j is small there (see
:func:`~adaptive_rb.plant._kernels.crossing_accept`), else refined by secant–Newton
trials in a bracket to 1e-10 of the step; the joint is set to v = 0 and stuck
there, the holding forces are solved at that instant (it reverses if its force exceeds static friction the
other way, otherwise it stays), and the rest of the step is integrated in the
new mode. Reversals thus converge at the integrator's order instead of losing
up to a step. Stuck joints have exactly zero velocity, so there is no chatter
around v = 0 at any step size.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from . import nonlinearities as _nl
from ._kernels import (DENSE_MAX_JOINTS, E_DELTA, E_JOINT, N_EVENT, constrained_solve, crossing_accept, crossing_next,
                       crossing_start, max_events)
from .integrators import INTEGRATORS, recording
from ..model import Robot
from .nonlinearities import Deadzone, Disturbance, LuGreFriction, Saturation, Sensor, TustinFriction

__all__ = ["Plant", "PlantState", "constrained_acceleration", "breakaway_joint", "stop_impulse"]


def breakaway_joint(hold: np.ndarray, static: np.ndarray) -> int | None:
    """The stuck joint to release, as an index into ``hold``: the largest |f_i| / F_s,i above 1
    (:func:`~adaptive_rb.plant.nonlinearities.breakaway`, every entry a stuck joint).

    None when every holding force is within static friction (a joint with F_s = 0 breaks
    away under any non-zero force).
    """
    hold = np.ascontiguousarray(hold, dtype=float)
    k = _nl.breakaway(hold, np.ascontiguousarray(static, dtype=float), np.ones(hold.shape[0], np.bool_))
    return None if k < 0 else int(k)


def constrained_acceleration(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray, tau: np.ndarray,
                             free_idx: np.ndarray, stuck_idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Accelerations with the joints ``stuck_idx`` held, and the forces that hold them.

    q̈_S = 0,  q̈_F = M_FF⁻¹ (τ_F − h_F),  f_S = τ_S − h_S − M_SF q̈_F,  h = C q̇ + G
    (``tau`` is the net force without the stuck joints' friction). Up to
    :data:`~adaptive_rb.plant._kernels.DENSE_MAX_JOINTS` joints, M from ``crba`` and M_FF by Cholesky;
    above, M⁻¹ from ``computeMinverse`` and the Schur complement, O(n²) instead of O(n_F³)
    (:func:`~adaptive_rb.plant._kernels.constrained_solve`).

    Returns
    -------
    a : ndarray, shape (n,)
    hold : ndarray, shape (len(stuck_idx),)
    """
    rhs = tau - pin.nonLinearEffects(model, data, q, v)
    a = np.zeros(model.nv)
    if free_idx.size == 0:
        return a, rhs
    hold = np.empty(stuck_idx.size)
    inverse = model.nv > DENSE_MAX_JOINTS
    mass = pin.computeMinverse(model, data, q) if inverse else pin.crba(model, data, q)
    if not constrained_solve(mass, rhs, free_idx, stuck_idx, a, hold, inverse):
        raise np.linalg.LinAlgError(f"the mass matrix of the free joints {free_idx.tolist()} is not positive "
                                    f"definite at q = {q}")
    return a, hold


def _contact_lcp(A: np.ndarray, w: np.ndarray, c: np.ndarray, fixed: np.ndarray, active: np.ndarray) -> np.ndarray:
    """λ of the contacts ``active``: y = c − (w − A λ) ≥ 0, λ ≥ 0, λ·y = 0, and y = 0 with λ of
    either sign on ``fixed``; by Murty's least-index principal pivoting (finite: A is positive
    definite, so is every principal block and Schur complement). λ = 0 off ``active``."""
    idx = np.flatnonzero(active)
    A, rhs, fixed = A[np.ix_(idx, idx)], (c - w)[idx], fixed[idx]
    m = idx.size
    tol = 1e-13 * max(float(np.abs(rhs).max(initial=0.0)), 1e-300)
    basic = fixed.copy()
    for _ in range(64 * m + 64):
        lam = np.zeros(m)
        if basic.any():
            b = np.flatnonzero(basic)
            lam[b] = np.linalg.solve(A[np.ix_(b, b)], -rhs[b])
        y = A @ lam + rhs
        bad = np.flatnonzero(~fixed & ((basic & (lam < -tol)) | (~basic & (y < -tol))))
        if bad.size == 0:
            break
        basic[bad[0]] = not basic[bad[0]]
    else:  # pragma: no cover - finite for a positive definite A
        raise np.linalg.LinAlgError(f"the stop impact of contacts {idx.tolist()} did not resolve")
    out = np.zeros(active.size)
    out[idx] = np.where(fixed, lam, np.maximum(lam, 0.0))
    return out


def stop_impulse(minv: np.ndarray, v: np.ndarray, at: np.ndarray, outward: np.ndarray,
                 restitution: np.ndarray, settle: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The velocities after one simultaneous impact of the joints ``at`` on their stops.

    Newton's restitution law for several unilateral contacts, as a linear complementarity
    problem on the outward velocities w = σ q̇_C (σ = ``outward``, +1 on an upper stop) and the
    inward impulses λ ≥ 0 (Δq̇ = −M⁻¹ e_C σ λ), over the contacts approaching or resting
    (w⁻ ≥ 0):

        w⁺ = w⁻ − A λ,  A = σ (M⁻¹)_CC σ,  c = −e w⁻,
        y = c − w⁺ ≥ 0,  λ ≥ 0,  λ·y = 0,

    solved exactly by Murty's principal pivoting (A is positive definite, so the solution is
    unique and the pivoting finite). A joint hitting its stop alone rebounds at −e·w⁻ with the
    others changed by M⁻¹ e_j λ; a joint resting there (w⁻ = 0) is pushed only if the others'
    impulse would pull it off, else it leaves the stop with the velocity they give it.

    The kinetic energy never rises: it falls by ½ Σ λ_i (w⁻_i + w⁺_i) ≥ 0, each term ≥ 0 because
    w⁻_i ≥ 0 and w⁺_i = −e w⁻_i wherever λ_i > 0. A contact already separating (w⁻ < 0) is left
    out, since catching it would do positive work; if the impulse turns one outward, a
    plastic pass over every contact follows (c = 0: an M-orthogonal projection, dissipative).

    Parameters
    ----------
    minv : ndarray, shape (n, n)
        M⁻¹ at the contact configuration (symmetric).
    v : ndarray, shape (n,)
        q̇ before the impact, rad/s or m/s.
    at : ndarray of int, shape (m,)
        The joints on a stop.
    outward : ndarray, shape (m,)
        σ: +1 on the upper stop, −1 on the lower.
    restitution : ndarray, shape (m,)
        e of each contact, in [0, 1].
    settle : ndarray of bool, shape (m,), optional
        Contacts brought to rest (the resting threshold of :meth:`Plant._impact`): an approaching
        one lands plastically (e = 0); a resting one (w⁻ = 0) is held at w⁺ = 0 whatever the sign
        of its impulse, which does no work there.

    Returns
    -------
    v : ndarray, shape (n,)
        q̇ after the impact; exactly −e·w⁻ (outward) on a rebounding joint, exactly 0 on a resting one.
    rest : ndarray of bool, shape (m,)
        The contacts left at rest on their stops (to be held).
    """
    w = outward * v[at]
    settle = np.zeros(at.size, bool) if settle is None else np.asarray(settle, bool)
    e = np.where(settle, 0.0, restitution)
    c = -e * np.maximum(w, 0.0)
    fixed = settle & (w == 0.0)
    A = outward[:, None] * minv[np.ix_(at, at)] * outward[None, :]
    lam = _contact_lcp(A, w, c, fixed, (w >= 0.0) | fixed)
    v_new = v - minv[:, at] @ (outward * lam)
    w_new = outward * v_new[at]
    scale = 1e-12 * max(1.0, float(np.abs(w).max(initial=0.0)))
    rebound = (lam > 0.0) & (c < 0.0)
    exact = outward * c  # the rebounds' w⁺, exactly
    if np.any(w_new > scale):  # a separating contact turned outward: the plastic pass over them all
        lam2 = _contact_lcp(A, w_new, np.zeros(at.size), fixed, np.ones(at.size, bool))
        v_new = v_new - minv[:, at] @ (outward * lam2)
        w_new = outward * v_new[at]
        rebound &= lam2 == 0.0
        exact = v_new[at]  # the second pass moved the rebounds too
    rest = fixed | (~rebound & (w_new >= -scale))
    v_new[at] = np.where(rest, 0.0, np.where(rebound, exact, v_new[at]))
    return v_new, rest


@dataclass
class PlantState:
    """Mutable integration state of one plant.

    q, v : ndarray, shape (n,)
    z : ndarray, shape (n,), or None
        LuGre bristle deflection.
    stuck : ndarray of bool, shape (n,)
    direction : ndarray, shape (n,)
        σ ∈ {−1, 0, +1}: sliding direction held over the step (0 when stuck).
    """

    q: np.ndarray
    v: np.ndarray
    z: np.ndarray | None
    stuck: np.ndarray
    direction: np.ndarray


class Plant:
    """Robot dynamics with friction, deadzone, saturation, sensor and disturbance.

    Parameters
    ----------
    robot : Robot
    friction : TustinFriction or LuGreFriction, optional
    deadzone : Deadzone, optional
    saturation : Saturation, optional
    sensor : Sensor, optional
    disturbance : Disturbance, optional
    joint_limits : {"none", "stop"}
        "stop": hard stops at the URDF position limits (joints without finite limits, e.g.
        continuous ones, are unaffected). A joint reaching its limit inside a step is stopped
        there (the contact time located like a friction reversal) by an impulse that sets its
        velocity to −e·v and changes the others' consistently, Δq̇ = M⁻¹ e_j λ (so the kinetic
        energy falls by (1 − e²)/2 · v_j² / (M⁻¹)_jj, as a rigid contact with restitution e, the
        way MuJoCo's limited joints act). The joints already resting on their stops take part in
        the same impact (:func:`stop_impulse`, Newton's law for several contacts): each is
        pushed only as hard as needed to stay, or leaves its stop with the velocity the impulse
        gives it. A joint resting on its stop (v = 0) with the net force pressing outward is held
        there (q̈_j = 0, v = 0 exactly, like a stuck joint) and released when the force turns
        inward. With 0 < e < 1 a pressed joint comes to rest after its bounces (an infinite
        sequence of finite total length): the impact is made plastic once the bounces left would
        all end within one plant step, so the joint rests about a step early (at most h/(1 − e))
        and the energy never rises (:meth:`_impact`, Notes). Needs ``friction=None`` for now;
        :func:`~adaptive_rb.simulate.simulate` runs such a plant in its Python loop, the batch runs
        this very step run by run (:mod:`adaptive_rb.plant.batch_drive`); the compiled loop and a drive with
        delay, current loop or transmission refuse stops.
    restitution : float
        e ∈ [0, 1] for ``joint_limits="stop"`` (0: inelastic).
    """

    def __init__(self, robot: Robot, friction: TustinFriction | LuGreFriction | None = None,
                 deadzone: Deadzone | None = None, saturation: Saturation | None = None,
                 sensor: Sensor | None = None, disturbance: Disturbance | None = None,
                 joint_limits: str = "none", restitution: float = 0.0, delay=None, current_loop=None,
                 transmission=None):
        self.robot = robot
        n = self.n_joints = robot.nv
        if joint_limits not in ("none", "stop"):
            raise ValueError(f"Plant.joint_limits must be 'none' or 'stop'; got {joint_limits!r}")
        try:
            e = float(restitution)
        except (TypeError, ValueError):
            raise ValueError(f"Plant.restitution must be a number in [0, 1]; got {restitution!r}") from None
        if not 0.0 <= e <= 1.0:
            raise ValueError(f"Plant.restitution must be in [0, 1]; got {restitution!r}")
        if joint_limits == "stop" and friction is not None:
            raise ValueError(f"Plant.joint_limits='stop' needs friction=None (stops with friction are not "
                             f"implemented yet); got friction={type(friction).__name__}")
        self.joint_limits, self.restitution = joint_limits, e
        for name, obj, kinds in (("friction", friction, (TustinFriction, LuGreFriction)),
                                 ("deadzone", deadzone, (Deadzone,)), ("saturation", saturation, (Saturation,)),
                                 ("sensor", sensor, (Sensor,)), ("disturbance", disturbance, (Disturbance,))):
            if obj is not None:
                if not isinstance(obj, kinds):
                    raise ValueError(f"Plant.{name} must be a {' or '.join(k.__name__ for k in kinds)}; "
                                     f"got {type(obj).__name__}")
                if obj.n_joints != n:
                    raise ValueError(f"Plant.{name} has n_joints = {obj.n_joints}, but robot "
                                     f"{robot.name!r} has {n} joints")
        self.friction = friction
        self.deadzone = deadzone
        self.saturation = saturation
        self.sensor = sensor if sensor is not None else Sensor(n)
        self.disturbance = disturbance if disturbance is not None else Disturbance(n)
        self._model, self._data = robot.model, robot.data
        self._tustin = isinstance(friction, TustinFriction)
        self._lugre = isinstance(friction, LuGreFriction)
        lim = robot.limits
        self._stop_lo = np.where(np.isfinite(lim.lower), lim.lower, -np.inf)
        self._stop_hi = np.where(np.isfinite(lim.upper), lim.upper, np.inf)
        self._stops = joint_limits == "stop" and bool(np.any(np.isfinite(lim.lower) | np.isfinite(lim.upper)))
        self.drive = self._drive(delay, current_loop, transmission)

    def _drive(self, delay, current_loop, transmission):
        """The :class:`~adaptive_rb.plant.transmission.Drive` of the unmodelled effects, or None without any."""
        from .transmission import CurrentLoop, Drive, InputDelay, Transmission

        for name, obj, kind in (("delay", delay, InputDelay), ("current_loop", current_loop, CurrentLoop),
                                ("transmission", transmission, Transmission)):
            if obj is not None:
                if not isinstance(obj, kind):
                    raise ValueError(f"Plant.{name} must be a {kind.__name__}; got {type(obj).__name__}")
                if obj.n_joints != self.n_joints:
                    raise ValueError(f"Plant.{name} has n_joints = {obj.n_joints}, but robot "
                                     f"{self.robot.name!r} has {self.n_joints} joints")
        if delay is None and current_loop is None and transmission is None:
            return None
        if self.joint_limits != "none":
            raise ValueError("Plant.delay, current_loop and transmission need joint_limits='none' (not "
                             "implemented with stops)")
        return Drive(self, delay, current_loop, transmission, rigid_type=Plant)

    @property
    def unmodelled(self) -> bool:
        """Whether the plant has a delay, a current loop or a transmission (run in the Python loop only)."""
        return self.drive is not None

    def sensed(self, state) -> tuple[np.ndarray, np.ndarray]:
        """(q, v) the encoder reads before quantization and noise: the motor side's with a motor-side
        encoder on a transmission, else the joints'."""
        return (state.q, state.v) if self.drive is None else self.drive.sensed(state)

    def __repr__(self) -> str:
        parts = [f"{k}={type(v).__name__}" for k, v in (("friction", self.friction), ("deadzone", self.deadzone),
                                                         ("saturation", self.saturation)) if v is not None]
        return f"Plant({self.robot.name!r}, {', '.join(parts)})"

    # ------------------------------------------------------------- actuator
    def actuate(self, u: np.ndarray) -> np.ndarray:
        """Force or torque actually applied for command ``u``: D(sat(u)), shape ``(n,)``."""
        if self.saturation is not None:  # the laws of nonlinearities, as the kernels and the batch
            u = _nl.saturate(u, self.saturation.limit)
        if self.deadzone is not None:
            dz = self.deadzone
            u = _nl.deadzone(u, dz.right, dz.left, dz.slope_right, dz.slope_left)
        if self.drive is not None:  # the command of the period that starts: into the delay line
            self.drive.command(u)
        return u

    # ---------------------------------------------------------------- state
    def initial_state(self, q0: np.ndarray, v0: np.ndarray) -> PlantState:
        if self.drive is not None:
            return self.drive.initial_state(q0, v0)
        q0, v0 = np.array(q0, dtype=float), np.array(v0, dtype=float)
        stuck = (v0 == 0.0) if self._tustin else np.zeros(self.n_joints, bool)
        if self._stops:  # at rest on a stop: held (released by the first step if the force pulls it off)
            stuck = (v0 == 0.0) & ((q0 >= self._stop_hi) | (q0 <= self._stop_lo))
        z = np.zeros(self.n_joints) if self._lugre else None
        return PlantState(q0, v0, z, stuck, np.sign(v0))

    # ------------------------------------------------------------- dynamics
    def _sliding_friction(self, v: np.ndarray, direction: np.ndarray) -> np.ndarray:
        fr = self.friction  # the one law (nonlinearities.tustin), looked up at call time
        return _nl.tustin(v, direction, fr.coulomb, fr.span, fr.viscous, fr.stribeck_velocity)

    def _constrained(self, q, v, tau, free_idx, stuck_idx):
        """q̈ with the stuck joints held (q̈_S = 0), and the holding forces f_S."""
        return constrained_acceleration(self._model, self._data, q, v, tau, free_idx, stuck_idx)

    def _resolve_sticking(self, state: PlantState, tau: np.ndarray) -> np.ndarray:
        """Release stuck joints whose holding force exceeds static friction (one at a time).

        Returns the friction force at the step start: sliding friction on moving
        joints, the holding force on the joints that stay stuck.
        """
        fs = self.friction.static
        f = self._sliding_friction(state.v, state.direction)
        held = np.zeros(self.n_joints)
        while state.stuck.any():
            stuck_idx = np.flatnonzero(state.stuck)
            free_idx = np.flatnonzero(~state.stuck)
            _, hold = self._constrained(state.q, state.v, tau - f, free_idx, stuck_idx)
            held[stuck_idx] = hold
            j = _nl.breakaway(held, fs, state.stuck)  # the one stick/breakaway decision
            if j < 0:
                f[stuck_idx] = hold
                break
            state.stuck[j] = False
            state.direction[j] = np.sign(held[j])
            f = self._sliding_friction(state.v, state.direction)
        return f

    def derivative_factory(self, state: PlantState, tau: np.ndarray, friction: np.ndarray | None = None):
        """``deriv(q, v, z) -> (a, z_dot)`` with the step's mode (stuck set, direction) frozen.

        ``friction``, when given, is the sliding friction at ``state.v`` (every joint
        moving), reused when ``deriv`` is called at ``state.v`` itself.
        """
        model, data = self._model, self._data
        if self._tustin and friction is not None and not state.stuck.any():
            direction, v0, f0 = state.direction.copy(), state.v, friction
            aba, sliding = pin.aba, self._sliding_friction

            def deriv(q, v, z):
                f = f0 if v is v0 else sliding(v, direction)
                return aba(model, data, q, v, tau - f), None
        elif self._tustin:
            stuck, direction = state.stuck.copy(), state.direction.copy()
            if stuck.any():
                stuck_idx, free_idx = np.flatnonzero(stuck), np.flatnonzero(~stuck)
                moving = (~stuck).astype(float)

                def deriv(q, v, z):
                    v = v * moving
                    a, _ = self._constrained(q, v, tau - self._sliding_friction(v, direction), free_idx,
                                             stuck_idx)
                    return a, None
            else:
                def deriv(q, v, z):
                    return pin.aba(model, data, q, v, tau - self._sliding_friction(v, direction)), None
        elif self._lugre:
            fr = self.friction

            def deriv(q, v, z):
                zd = fr.z_dot(z, v)
                f = fr.stiffness * z + fr.damping * zd + fr.viscous * v
                return pin.aba(model, data, q, v, tau - f), zd
        else:
            def deriv(q, v, z):
                return pin.aba(model, data, q, v, tau), None
        return deriv

    def step(self, state: PlantState, tau: np.ndarray, h: float, integrator: str = "rk4"):
        """Advance ``state`` by ``h`` seconds under the net external force ``tau`` = D(u) − F_d.

        With Tustin friction, a sliding joint whose velocity crosses zero inside the step is
        stopped at the crossing (located by re-integrating to trial lengths, see
        :func:`~adaptive_rb.plant._kernels.crossing_next`), the stick resolution decides there
        whether it reverses or stays, and the rest of the step is integrated in the new mode.

        Returns
        -------
        state : PlantState
            The new state (the input state is not modified).
        friction : ndarray, shape (n,)
            Friction force at the start of the step (the holding force on stuck joints).
        """
        if self.drive is not None:
            return self.drive.step(state, tau, h, integrator)
        step_fn = INTEGRATORS[integrator]
        state = PlantState(state.q, state.v, state.z, state.stuck.copy(), state.direction.copy())
        if self._tustin:
            return self._tustin_step(state, tau, h, step_fn)
        if self._stops:
            return self._stop_step(state, tau, h, step_fn), np.zeros(self.n_joints)
        if self._lugre:
            friction = self.friction.force(state.z, state.v)
        else:
            friction = np.zeros(self.n_joints)
        deriv = self.derivative_factory(state, tau, None)
        state.q, state.v, state.z = step_fn(state.q, state.v, state.z, h, deriv)
        return state, friction

    # ------------------------------------------------------------ joint stops
    def _stop_step(self, state: PlantState, tau: np.ndarray, h: float, step_fn) -> PlantState:
        """:meth:`step` with hard stops (no friction): segments between the contacts inside the step.

        ``state.stuck`` marks the joints resting (held) on a stop, always with v = 0 there. A
        contact is located by the shared crossing search on the distance to the stop
        (:func:`~adaptive_rb.plant._kernels.crossing_start` with x = q − bound, ẋ = v), then resolved by
        :meth:`_impact` together with the held joints. A joint found past its stop at a segment's
        end without a located contact (the event budget spent, or it left the stop it rested on
        from v = 0) is put on it plastically (:meth:`_impact`'s ``unlocated``): the energy-safe rule.
        A joint leaving its stop that would land again within the step gets a segment that ends
        near its apex first, so that its landing is located in the next one.
        """
        model, data = self._model, self._data
        lo, hi = self._stop_lo, self._stop_hi
        budget = max_events(self.n_joints)
        E = np.empty(N_EVENT)
        # a joint on its stop moving outward at the step start is hit there first
        if np.any(((state.q >= hi) & (state.v > 0.0)) | ((state.q <= lo) & (state.v < 0.0))):
            self._impact(state, tau=tau, h=h)
        remaining = h
        for event in range(budget + 1):
            held = state.stuck
            # release a resting joint whose net force turns inward (the largest pull first)
            while held.any():
                free_idx, held_idx = np.flatnonzero(~held), np.flatnonzero(held)
                _, hold = constrained_acceleration(model, data, state.q, state.v, tau, free_idx, held_idx)
                outward = np.where(state.q[held_idx] >= hi[held_idx], 1.0, -1.0)
                pull = -outward * hold  # > 0: the stop would have to pull
                k = int(np.argmax(pull))
                if pull[k] <= 0.0:
                    break
                held = held.copy()
                held[held_idx[k]] = False
            state.stuck = held
            if held.all():  # every joint held, each with v = 0 (the impact's invariant): nothing moves
                return state
            seg = remaining
            leaving = ~held & (((state.q >= hi) & (state.v < 0.0)) | ((state.q <= lo) & (state.v > 0.0)))
            if leaving.any() and event < budget:
                # a joint leaving its stop while pressed back onto it: if it would land within the
                # step, the segment ends near its apex, where it is off the stop, so that its landing,
                # in the next segment, is located (a search needs the joint off the stop at the start)
                a0, _ = self._held_derivative(held, tau)(state.q, state.v, None)
                out = np.where(state.q >= hi, 1.0, -1.0)
                alpha, speed = out * a0, -out * state.v
                apex = np.where(leaving & (alpha > 0.0), speed / np.where(alpha > 0.0, alpha, 1.0), np.inf)
                if 2.0 * apex.min() < remaining:
                    seg = float(apex.min())
            deriv, last = recording(self._held_derivative(held, tau))
            q, v, _ = step_fn(state.q, state.v, None, seg, deriv)
            v = np.where(held, 0.0, v)
            # distance to the stop being approached: x = q − bound, σ = −sign of the approach; the stop
            # is the one the segment ends past (a joint rising off a stop may fall back onto it within
            # the segment), else the one it moves toward
            toward_hi = np.where(q >= hi, True, np.where(q <= lo, False, np.where(state.v != 0.0, state.v > 0.0,
                                                                                   q > state.q)))
            bound = np.where(toward_hi, hi, lo)
            direction = np.where(toward_hi, -1.0, 1.0)
            moving = ~held & np.isfinite(bound) & ((state.v != 0.0) | (q != state.q))
            x0, x1 = state.q - np.where(moving, bound, 0.0), q - np.where(moving, bound, 0.0)
            t = -1.0
            if event < budget and np.any(moving & (direction * x1 <= 0.0)):
                t = crossing_start(x0, x1, state.v, v, direction, ~moving, seg, E)
            s = seg
            contact = -1
            if t > 0.0:
                while t > 0.0:
                    s = t
                    q, v, _ = step_fn(state.q, state.v, None, s, deriv)
                    v = np.where(held, 0.0, v)
                    t = crossing_next(x0, q - np.where(moving, bound, 0.0), v, direction, ~moving, s, E)
                contact = int(E[E_JOINT])
            elif not np.any(moving & (direction * x1 <= 0.0)) and not np.any((q > hi) | (q < lo)):
                state.q, state.v = q, v
                if seg == remaining:
                    return state
                remaining = remaining - seg  # the apex: on to the landing
                continue
            # contact(s) at s: every joint at or past its stop is put on it and hit
            state.q, state.v = q, v
            self._impact(state, contact, bool(toward_hi[contact]) if contact >= 0 else False, tau, h)
            if (contact < 0 and seg == remaining) or remaining - s <= 0.0:
                return state
            remaining = remaining - s
        return state  # pragma: no cover

    def _held_derivative(self, held: np.ndarray, tau: np.ndarray):
        model, data = self._model, self._data
        if not held.any():
            return lambda q, v, z: (pin.aba(model, data, q, v, tau), None)
        free_idx, held_idx = np.flatnonzero(~held), np.flatnonzero(held)
        moving = (~held).astype(float)

        def deriv(q, v, z):
            a, _ = constrained_acceleration(model, data, q, v * moving, tau, free_idx, held_idx)
            return a, None
        return deriv

    def _impact(self, state: PlantState, contact: int = -1, upper: bool = False, tau: np.ndarray | None = None,
                h: float = 0.0) -> None:
        """Resolve the contacts of the joints at or past a stop (``contact``, located on its ``upper``
        or lower stop, and the joints held there) by one simultaneous impulse (:func:`stop_impulse`).

        The located contact rebounds with restitution e, and a held joint the impulse would pull
        off its stop leaves it with the velocity the impulse gives it, unless the contact would
        come back and settle within one step of length ``h`` under the net force ``tau`` (the
        resting threshold below; ``h`` = 0: the bare impulse, no threshold); a
        joint found strictly past its stop (contact not located) lands plastically. Afterwards
        every contact joint either moves inward (released, ``stuck`` False) or rests on its stop
        with v = 0 exactly (held): a held joint never keeps a velocity.

        Notes
        -----
        Resting threshold: a contact leaving its stop at speed r (r = e·w⁻ after a rebound) with
        an outward acceleration α > 0 (the net force pressing it on the stop, the resting joints
        held) returns after 2r/α and, bouncing at r, e·r, e²·r, …, comes to rest after
        2r / ((1 − e) α) in all, as an event-driven solution does. When that is ≤ h it is brought
        to rest now (w⁺ = 0, :func:`stop_impulse`'s ``settle``): it rests at most h early, the
        skipped bounces rising at most α h² (1 − e)² / 8 off the stop, and no energy is gained.
        When a step's event budget runs out first (several bounces a step, e near 1), the next
        landing is unlocated and plastic: at most h/(1 − e) early, bounces below α h²/8 skipped.
        Measured on a pendulum pressed on its stop (1 ms, tests/test_stops.py): held from 0.697,
        1.581, 4.883, 10.336 s against the event-driven 0.6972, 1.5811, 4.8842, 10.3389 s for
        e = 0.2, 0.5, 0.8, 0.9.
        Without it the bounces outnumber a step's event budget and an O(h) velocity and energy
        error is left at every step end (1.6e-3 rad/s at 1 kHz on a pendulum pressed on its stop).
        """
        lo, hi, e = self._stop_lo, self._stop_hi, self.restitution
        tau = np.zeros(self.n_joints) if tau is None else tau
        q, v = state.q.copy(), state.v.copy()
        over, under = q >= hi, q <= lo
        unlocated = (q > hi) | (q < lo)
        if contact >= 0:
            over[contact], under[contact] = upper, not upper
            unlocated[contact] = False
        q = np.where(over, hi, np.where(under, lo, q))
        at = np.flatnonzero(over | under)
        if at.size == 0:
            state.q = q
            return
        outward = np.where(over[at], 1.0, -1.0)
        rest_e = np.where(unlocated[at], 0.0, e)
        minv = pin.computeMinverse(self._model, self._data, q)
        minv = np.triu(minv) + np.triu(minv, 1).T
        v_new, rest = stop_impulse(minv, v, at, outward, rest_e)
        settle = np.zeros(at.size, bool)
        for _ in range(at.size if h > 0.0 else 0):
            # the resting threshold: a contact leaving its stop at a speed it would come back from,
            # bounces included, within one step comes to rest
            w_out = outward * v_new[at]
            leaving = ~rest & (w_out < 0.0) & (rest_e < 1.0)
            if not leaving.any():
                break
            held_now = np.zeros(self.n_joints, bool)
            held_now[at[rest]] = True
            a, _ = constrained_acceleration(self._model, self._data, q, np.where(held_now, 0.0, v_new), tau,
                                            np.flatnonzero(~held_now), np.flatnonzero(held_now))
            alpha = outward * a[at]
            new = leaving & ~settle & (alpha > 0.0) & (-2.0 * w_out <= (1.0 - rest_e) * alpha * h)
            if not new.any():
                break
            settle |= new
            v_new, rest = stop_impulse(minv, v, at, outward, rest_e, settle)
        stuck = state.stuck.copy()
        stuck[at] = rest
        state.q, state.v, state.stuck = q, v_new, stuck

    def _tustin_step(self, state: PlantState, tau: np.ndarray, h: float, step_fn):
        """:meth:`step` with stick–slip: segments between the zero crossings inside the step."""
        friction = None
        budget = max_events(self.n_joints)
        E = np.empty(N_EVENT)
        remaining = h
        for event in range(budget + 1):
            f = self._resolve_sticking(state, tau)
            if friction is None:
                friction = f
            stuck = state.stuck
            if stuck.all():
                return state, friction  # every joint held: nothing moves
            held = stuck.any()
            deriv, last = recording(self.derivative_factory(state, tau, f))
            q, v, _ = step_fn(state.q, state.v, None, remaining, deriv)
            if held:
                v = np.where(stuck, 0.0, v)
            crossed = ~stuck & (state.direction * v <= 0.0)
            t = -1.0
            if crossed.any() and event < budget:
                t = crossing_start(state.v, v, last[0], last[1], state.direction, stuck, remaining, E)
            if t < 0.0:  # no crossing before the end: the step-end rule
                if crossed.any():
                    v = np.where(crossed, 0.0, v)
                    state.stuck = stuck | crossed
                    state.direction = np.where(crossed, 0.0, state.direction)
                state.q, state.v = q, v
                return state, friction
            while t > 0.0:  # trials from the segment start until the crossing is located
                s = t
                q, v, _ = step_fn(state.q, state.v, None, s, deriv)
                if held:
                    v = np.where(stuck, 0.0, v)
                t = crossing_accept(state.v, v, last[1], state.direction, stuck, s, E)
            d = E[E_DELTA]
            if d != 0.0:  # the accepted Hermite root, moved by its Newton correction (kernels' shift_to_crossing)
                q, v, s = q + d * v, v + d * last[1], s + d
            # the state at the crossing (kernels' commit_event): the joint, and any other that
            # reached zero there, stops; the next segment's stick resolution decides
            crossed = ~stuck & (state.direction * v <= 0.0)
            crossed[int(E[E_JOINT])] = True
            state.q, state.v = q, np.where(crossed, 0.0, v)
            state.stuck = stuck | crossed
            state.direction = np.where(crossed, 0.0, state.direction)
            remaining = remaining - s
        raise AssertionError("unreachable: the last segment takes the step-end rule")  # pragma: no cover
