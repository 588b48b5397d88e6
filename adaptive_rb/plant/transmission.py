"""Drive dynamics the paper's design leaves out: input delay, a current loop, a two-mass transmission.

Each effect is off by default and per joint; a :class:`~adaptive_rb.plant.Plant` built with any of
them holds a :class:`Drive` between the amplifier's static nonlinearities D(sat(u)) and the robot:

    u ─ sat ─ D ─ delay d ─ current loop ω_c ─ τ_m → motor J_m ─ spring k, damper c, backlash b ─ load M(q)

* :class:`InputDelay`: the command reaches the motor ``time`` seconds late: whole control periods
  plus a fraction, a ring buffer of the held commands at the control rate and, for the fraction, the
  zero-order hold shifted inside the period (the held value changes at t_k + d_frac, where the plant
  step is split): exact for a zero-order hold.
* :class:`CurrentLoop`: τ̇_m = ω_c (τ_cmd − τ_m), ω_c = 2π·bandwidth, solved exactly over each segment
  of constant τ_cmd.
* :class:`Transmission`: a two-mass drive per joint. The robot's joint coordinate is the LOAD q_l with
  the robot's M(q) *without* its armature; the armature (the reflected rotor inertia) moves to the motor
  side as J_m, a 1-dof inertia per joint driven by τ_m and coupled to the load by

      f = k · bl(q_m − q_l) + c · (q̇_m − q̇_l) · [in contact],   bl(δ) = δ − sgn(δ) b/2 for |δ| > b/2, else 0

  (b the backlash's total width; no force, spring or damper, inside the gap):

      J_m q̈_m = τ_m − f − F_f(q̇_m),   M(q_l) q̈_l + C q̇_l + G = f − F_d

  The preset's friction is the drive's (screw, bearings, gear head): it acts on the motor side, with
  the plant's stick–slip (a motor joint is stuck at q̇_m = 0 while |τ_m − f| ≤ F_s; a reversal is
  decided at the end of the plant step in which q̇_m crosses zero, the step-end rule, since these plants
  run short substeps). The disturbance acts on the load. The encoder reads q_m (``encoder="motor"``,
  the usual servo: collocated) or q_l (``"load"``, a linear scale or a load-side encoder). The system is
  stiff: a plant step h above 1/(20 f_r), f_r = √(k (1/J_m + (M⁻¹)_jj)) / 2π at the initial posture,
  is refused with the number of substeps needed.

The drive keeps the command history, so a plant with a drive serves one simulation at a time:
:meth:`Plant.actuate` (once per control period) records the command, :meth:`Plant.step` (``substeps``
times) applies it, :meth:`Plant.initial_state` resets it. :func:`adaptive_rb.simulate.simulate` runs
such plants in its Python loop, the batch (:mod:`adaptive_rb.plant.batch_drive`) through the same laws on
(B, n) arrays (:func:`delay_pieces`, :func:`lag_mean`, :func:`lag_end`, :func:`two_mass_rows`); the
compiled loop refuses them. The two-mass segment's arithmetic around the load's ABA (stick resolution,
:func:`spring_force`, the motor's Tustin friction, :func:`lag_end`, the integrator's stages, the step-end
rule) is compiled once (``_tm_begin``, ``_tm_stage``, ``_tm_end``): :class:`Drive` calls it on one row,
the batch on all of its rows at once, with Pinocchio's ABA between the stages.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from .. import _jit
from . import nonlinearities as _nl
from .._jit import law
from .._limits import MAX_DELAY_PERIODS
from .._validate import per_joint, positive_scalar

__all__ = ["InputDelay", "CurrentLoop", "Transmission", "Drive", "DriveState", "resonance_frequency", "spring_force",
           "lag_mean", "lag_end", "delay_pieces", "two_mass_parameters", "two_mass_stages", "two_mass_rows",
           "two_mass_segment", "STEPS_PER_RESONANCE", "MAX_CURRENT_LOOP_STEP"]

#: plant steps per period of the transmission's resonance (at least): RK4's relative frequency error is then
#: about (ω h)⁴ / 120 ≈ 8e-5 and its numerical damping (ω h)⁶ / 144 ≈ 7e-6 per step
STEPS_PER_RESONANCE = 20
#: the largest ω_c h of the current loop: its output is exact, but RK4 samples it at three points a step
MAX_CURRENT_LOOP_STEP = 1.0


def _set(obj, name, value):
    object.__setattr__(obj, name, value)


@dataclass(frozen=True)
class InputDelay:
    """Input (computation and amplifier) delay per joint.

    Parameters
    ----------
    time : float or ndarray, shape (n,)
        d ≥ 0, s: ⌊d / T⌋ whole control periods plus the fraction d/T − ⌊d/T⌋, the zero-order hold
        shifted inside the period.
    control_period : float
        T, s: the loop's control period (checked against the loop at run time).
    n_joints : int
    """

    time: ArrayLike
    control_period: float
    n_joints: int

    def __post_init__(self):
        _set(self, "time", per_joint("InputDelay.time", self.time, self.n_joints, rule=">= 0"))
        _set(self, "control_period", positive_scalar("InputDelay.control_period", self.control_period))
        ratio = self.time / self.control_period
        if np.any(ratio > MAX_DELAY_PERIODS):  # its buffer holds one command per period
            raise ValueError(f"InputDelay.time must be at most {MAX_DELAY_PERIODS:.0e} control periods "
                             f"({MAX_DELAY_PERIODS * self.control_period:g} s at T = {self.control_period:g} s); "
                             f"got {np.array2string(self.time, separator=', ', threshold=12)}")
        whole = np.floor(ratio + 1e-9)
        _set(self, "periods", whole.astype(int))
        _set(self, "fraction", np.where(ratio - whole < 1e-9, 0.0, ratio - whole))

    @property
    def is_zero(self) -> bool:
        return not np.any(self.time > 0)


@dataclass(frozen=True)
class CurrentLoop:
    """First-order current (torque) loop per joint: τ̇_m = 2π f_c (τ_cmd − τ_m).

    Parameters
    ----------
    bandwidth : float or ndarray, shape (n,)
        f_c > 0, Hz (the −3 dB frequency); ``inf`` on a joint: an ideal loop there.
    n_joints : int

    Notes
    -----
    τ_m is exact at every plant-step end (the first-order response to the held command). How the
    robot sees it differs with and without a :class:`Transmission`:

    * without one (the rigid path), each plant step of constant command applies the exact *mean*
      of τ_m over the step as a constant force. The velocity is then exact, but the position is
      **second order in h**: each step adds h²·Δτ_m/(12 m) (Δτ_m the change of τ_m over the step, m
      the joint's inertia), a bounded offset h²·(τ_m(t) − τ_m(0))/(12 m) in all: 4.16e-7, 1.04e-7,
      2.6e-8, 6.5e-9, 1.6e-9 m at h = 1, 0.5, 0.25, 0.125, 0.0625 ms for a 10 N command step on a
      2 kg block, f_c = 50 Hz, against the closed form (h²F/(12 m) = 4.17e-7 m at 1 ms), with the
      velocity exact to 1e-13 m/s;
    * with one, RK4 samples the lag's output at its stages, as part of the two-mass state.

    ``benchmarks/plant_accuracy.py`` reproduces the rigid path's table (docs/plant_accuracy.md).
    """

    bandwidth: ArrayLike
    n_joints: int

    def __post_init__(self):
        try:
            bw = np.array(self.bandwidth, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"CurrentLoop.bandwidth must be numeric; got {self.bandwidth!r}") from None
        if bw.ndim == 0:
            bw = np.full(self.n_joints, float(bw))
        if bw.shape != (self.n_joints,):
            raise ValueError(f"CurrentLoop.bandwidth must be a scalar or have shape ({self.n_joints},); "
                             f"got shape {bw.shape}")
        if np.any(np.isnan(bw)) or np.any(bw <= 0):
            raise ValueError(f"CurrentLoop.bandwidth must be > 0 Hz (inf: ideal); got {bw.tolist()}")
        bw.setflags(write=False)
        _set(self, "bandwidth", bw)
        _set(self, "omega", 2.0 * np.pi * bw)


@dataclass(frozen=True)
class Transmission:
    """Two-mass transmission per joint (ball screw's axial or gear's torsional compliance), with backlash.

    Parameters
    ----------
    stiffness : float or ndarray, shape (n,)
        k > 0, N/m or N·m/rad, in the joint's coordinate (reflected through the lead or the gear ratio).
    damping : float or ndarray, shape (n,)
        c ≥ 0, N·s/m or N·m·s/rad.
    n_joints : int
    motor_inertia : float or ndarray, shape (n,), optional
        J_m > 0, kg or kg·m², reflected. Default: the robot's armature, which then leaves the load side.
    backlash : float or ndarray, shape (n,)
        b ≥ 0, m or rad: the total width of the dead band in the deflection.
    encoder : {"motor", "load"}
        Which side the sensor reads.
    """

    stiffness: ArrayLike
    damping: ArrayLike
    n_joints: int
    motor_inertia: ArrayLike | None = None
    backlash: ArrayLike = 0.0
    encoder: str = "motor"

    def __post_init__(self):
        n = self.n_joints
        _set(self, "stiffness", per_joint("Transmission.stiffness", self.stiffness, n, rule="> 0"))
        _set(self, "damping", per_joint("Transmission.damping", self.damping, n, rule=">= 0"))
        _set(self, "backlash", per_joint("Transmission.backlash", self.backlash, n, rule=">= 0"))
        if self.motor_inertia is not None:
            _set(self, "motor_inertia", per_joint("Transmission.motor_inertia", self.motor_inertia, n, rule="> 0"))
        if self.encoder not in ("motor", "load"):
            raise ValueError(f"Transmission.encoder must be 'motor' or 'load'; got {self.encoder!r}")


def resonance_frequency(stiffness, motor_inertia, load_inertia) -> np.ndarray:
    """f_r = √(k (1/J_m + 1/J_l)) / 2π, Hz, per joint (J_l: the load's inertia seen by the joint)."""
    return np.sqrt(np.asarray(stiffness) * (1.0 / np.asarray(motor_inertia) + 1.0 / np.asarray(load_inertia))) \
        / (2.0 * np.pi)


@dataclass
class DriveState:
    """Mutable state of a plant with a drive.

    q, v : ndarray, shape (n,)
        The load (the robot's joint coordinates): what the log calls the true position.
    z : None
    stuck, direction : ndarray, shape (n,)
        Stick–slip of the joint that carries the friction: the motor's with a transmission, else the load's.
    torque : ndarray, shape (n,)
        τ_m, the current loop's output.
    q_motor, v_motor : ndarray, shape (n,), or None
        The motor side (None without a transmission).
    """

    q: np.ndarray
    v: np.ndarray
    z: Any
    stuck: np.ndarray
    direction: np.ndarray
    torque: np.ndarray
    q_motor: np.ndarray | None = None
    v_motor: np.ndarray | None = None


# ------------------------------------------------------------------ the drive's laws
# Written once for :class:`Drive` (arrays (n,)) and the batch (:mod:`adaptive_rb.plant.batch_drive`, arrays (B, n),
# segment lengths (B, 1)). ``spring_force`` and ``lag_end`` are array-generic laws (:func:`adaptive_rb._jit.law`):
# the two-mass kernels below call them with scalars, the other paths with arrays (compiled: the same libm ``exp``
# in every path).
@law
def spring_force(delta, delta_dot, stiffness, damping, half):
    """f = k bl(δ) + c δ̇ in contact (no force inside the backlash gap ±b/2), the force on the load, N or N·m.

    bl(δ) = δ − b/2 above the gap, δ + b/2 below it, 0 inside (the comparisons are 0/1 factors).

    Parameters
    ----------
    delta, delta_dot : float or ndarray, shape (..., n)
        q_m − q_l and q̇_m − q̇_l.
    stiffness, damping, half : float or ndarray, broadcast with ``delta``
        k, c and b/2.
    """
    above = delta > half
    below = delta < -half
    contact = above | below | (half == 0.0)
    return stiffness * ((delta - half) * above + (delta + half) * below) + damping * delta_dot * contact


def lag_mean(cmd, torque, omega, s):
    """The exact mean of the current loop's output over a segment of length ``s`` of constant ``cmd``.

    (1 − e^{−ωs})/(ωs) by expm1: 1 − e^{−x} is 0.0 for x < 1e-16, which made a very slow loop pass the
    command at once, as an ideal one does. ``omega`` = inf: the command itself (an ideal loop).

    Parameters
    ----------
    cmd, torque : ndarray, shape (..., n)
        τ_cmd over the segment and τ_m at its start, N or N·m.
    omega : ndarray, broadcast
        ω_c, rad/s.
    s : float or ndarray, broadcast (e.g. (B, 1))
        s.
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(np.isinf(omega), cmd, cmd + (torque - cmd) * np.where(omega * s > 0, -np.expm1(-omega * s)
                                                                              / (omega * s), 1.0))


@law
def lag_end(cmd, torque, omega, s):
    """τ_m a time ``s`` into a segment of constant ``cmd`` (the exact first-order response), N or N·m:
    cmd + (τ_m(0) − cmd) e^{−ω_c s}. An ideal loop (ω_c = inf) gives ``cmd`` for s > 0; the two-mass kernels
    pass ω_c = 0 and τ_m(0) = cmd there, which gives ``cmd`` at s = 0 too."""
    return cmd + (torque - cmd) * np.exp(-omega * s)


def delay_pieces(periods, switch, t0: float, h: float, T: float):
    """The delayed zero-order hold's pieces of the plant step [t0, t0 + h] (t0: time since the last command).

    Parameters
    ----------
    periods : ndarray of int, shape (..., n)
        ⌊d / T⌋ per joint.
    switch : ndarray, shape (..., n)
        d_frac·T, s: when the held value of each joint changes inside the period.
    t0, h, T : float
        s.

    Returns
    -------
    lengths : ndarray, shape (..., n + 1)
        The pieces' lengths, s, in time order; 0 for a piece that does not exist (a switching time
        outside the step, or shared by two joints).
    lags : ndarray of int, shape (..., n + 1, n)
        Control periods ago of the command each joint holds over each piece.
    """
    inside = (switch > t0 + 1e-12 * T) & (switch < t0 + h - 1e-12 * T)
    cuts = np.sort(np.where(inside, switch, t0 + h), axis=-1)
    shape = cuts.shape[:-1] + (1,)
    edges = np.concatenate((np.full(shape, t0), cuts, np.full(shape, t0 + h)), axis=-1)
    a, b = edges[..., :-1], edges[..., 1:]
    mid = 0.5 * (a + b)
    lags = periods[..., None, :] + (mid[..., :, None] < switch[..., None, :])
    return b - a, lags


# ---------------------------------------------------------------- the two-mass segment, compiled around the ABA
# The parameter block of :func:`two_mass_parameters`, (N_TM_PARAM, R, n): k, c, b/2, J_m, ω_c (0 for an ideal
# loop), 1 where the loop lags (0: ideal), then the motor friction's F_c, F_s, F_s − F_c, F_v, v_s (zeros
# without friction).
(_K, _C, _HALF, _JM, _W, _LAGGED, _FC, _FS, _SPAN, _FV, _VS) = range(11)
N_TM_PARAM = 11
# the workspace of one segment, (N_TM_WORK, R, n): the start state (x = (q_l, q_m), v = (q̇_l, q̇_m·moving)), RK4's
# stage velocities v2, v3, v4 and accelerations a1, a2, a3 of both sides, the motor's acceleration of the stage
# being evaluated, the load's ABA input (q, q̇, f − F_d), the motor's mask, its lag start, F_f at the start
(_QL, _QM, _VL, _VM, _V2L, _V2M, _V3L, _V3M, _V4L, _V4M, _A1L, _A1M, _A2L, _A2M, _A3L, _A3M, _AM, _QA, _VA, _TA,
 _MOVING, _TQ0, _F0, _DIR, _STUCK) = range(25)
N_TM_WORK = 25
#: the stages of each integrator in the two-mass kernels (the same expressions as :mod:`adaptive_rb.plant.integrators`)
TWO_MASS_STAGES = {"rk4": 4, "euler": 1, "semi_implicit_euler": 1}


def two_mass_parameters(stiffness, damping, half, motor_inertia, omega, friction) -> tuple[np.ndarray, bool]:
    """The parameter block of :func:`two_mass_segment`, (N_TM_PARAM, R, n), and whether the motor has friction.

    Parameters
    ----------
    stiffness, damping, half, motor_inertia, omega : ndarray, shape (R, n) or (n,)
        k, c, b/2, J_m, ω_c (inf: ideal loop).
    friction : tuple or None
        (F_c, F_s, F_s − F_c, F_v, v_s) of the motor-side Tustin friction, or None.
    """
    shape = np.shape(stiffness)
    P = np.zeros((N_TM_PARAM,) + shape)
    P[_K], P[_C], P[_HALF], P[_JM] = stiffness, damping, half, motor_inertia
    lagged = np.isfinite(omega)
    P[_W] = np.where(lagged, omega, 0.0)  # an ideal loop (ω_c = inf) follows the command at once
    P[_LAGGED] = lagged
    if friction is not None:
        P[_FC:] = np.broadcast_to(np.asarray(friction, dtype=float), (5,) + shape)
    return P.reshape(N_TM_PARAM, -1, shape[-1]), friction is not None


def _tm_deriv(W, P, cmd, disturbance, tustin, i, j, xl, xm, wl, wm, z):
    """The two-mass derivative at one stage, joint (i, j): the motor's acceleration (row AM) and the load's
    ABA input (rows QA, VA, TA), with the stage's load and motor positions and velocities; J_m q̈_m = τ_m − f
    − F_f(q̇_m) on a moving motor, the load's force f − F_d."""
    wm = wm * W[_MOVING, i, j]
    tau_m = lag_end(cmd[i, j], W[_TQ0, i, j], P[_W, i, j], z)
    f = spring_force(xm - xl, wm - wl, P[_K, i, j], P[_C, i, j], P[_HALF, i, j])
    f_m = _nl.tustin(wm, W[_DIR, i, j], P[_FC, i, j], P[_SPAN, i, j], P[_FV, i, j], P[_VS, i, j]) if tustin else 0.0
    W[_AM, i, j] = (tau_m - f - f_m) / P[_JM, i, j] * W[_MOVING, i, j]
    W[_QA, i, j], W[_VA, i, j], W[_TA, i, j] = xl, wl, f - disturbance[i, j]


def _tm_begin(on, ql, vl, qm, vm, stuck, direction, torque0, cmd, disturbance, P, tustin, W):
    """The segment's start: the motors' stick resolution (joint by joint: the motors are decoupled), the
    friction at the start (row F0: the holding force on a stuck motor), and the first stage's derivative.
    A row off (``on[i]`` False) keeps its state, friction 0, and gives the ABA zeros."""
    for i in range(ql.shape[0]):
        if not on[i]:
            for j in range(ql.shape[1]):
                W[_QL, i, j], W[_QM, i, j], W[_VL, i, j], W[_VM, i, j] = ql[i, j], qm[i, j], vl[i, j], vm[i, j]
                W[_STUCK, i, j], W[_DIR, i, j], W[_F0, i, j] = 1.0 if stuck[i, j] else 0.0, direction[i, j], 0.0
                W[_QA, i, j], W[_VA, i, j], W[_TA, i, j] = 0.0, 0.0, 0.0
            continue
        for j in range(ql.shape[1]):
            st, d = stuck[i, j], direction[i, j]
            if tustin:
                hold = torque0[i, j] - spring_force(qm[i, j] - ql[i, j], vm[i, j] - vl[i, j], P[_K, i, j],
                                                    P[_C, i, j], P[_HALF, i, j])
                if st and abs(hold) > P[_FS, i, j]:
                    st, d = False, np.sign(hold)
                W[_F0, i, j] = hold if st else _nl.tustin(vm[i, j], d, P[_FC, i, j], P[_SPAN, i, j], P[_FV, i, j],
                                                            P[_VS, i, j])
            else:
                W[_F0, i, j] = 0.0
            moving = 0.0 if st else 1.0
            W[_STUCK, i, j], W[_DIR, i, j], W[_MOVING, i, j] = 1.0 - moving, d, moving
            W[_TQ0, i, j] = torque0[i, j] if P[_LAGGED, i, j] > 0.0 else cmd[i, j]
            W[_QL, i, j], W[_QM, i, j], W[_VL, i, j], W[_VM, i, j] = ql[i, j], qm[i, j], vl[i, j], vm[i, j] * moving
            _tm_deriv(W, P, cmd, disturbance, tustin, i, j, ql[i, j], qm[i, j], vl[i, j], W[_VM, i, j], 0.0)


def _tm_stage(stage, on, al, s, cmd, disturbance, P, tustin, W):
    """After RK4 stage ``stage`` (1–3), ``al`` the load's acceleration: the stage's accelerations kept, the next
    stage's state and derivative (rk4_step's expressions: v_k+1 = v + c h a_k, x + c h v_k, t = c h)."""
    ra, rv, rq = (_A1L, _V2L, _VL) if stage == 1 else ((_A2L, _V3L, _V2L) if stage == 2 else (_A3L, _V4L, _V3L))
    for i in range(al.shape[0]):
        if not on[i]:
            continue
        c = 0.5 * s[i] if stage < 3 else s[i]
        for j in range(al.shape[1]):
            W[ra, i, j], W[ra + 1, i, j] = al[i, j], W[_AM, i, j]
            vl = W[_VL, i, j] + c * al[i, j]
            vm = W[_VM, i, j] + c * W[_AM, i, j]
            W[rv, i, j], W[rv + 1, i, j] = vl, vm
            _tm_deriv(W, P, cmd, disturbance, tustin, i, j, W[_QL, i, j] + c * W[rq, i, j],
                      W[_QM, i, j] + c * W[rq + 1, i, j], vl, vm, c)


def _tm_end(stages, on, al, s, tustin, W, out):
    """The integrator's combination (RK4 with ``al`` the fourth stage's load acceleration, or semi-implicit
    Euler for ``stages`` = 1), then the step-end rule (a motor whose velocity crossed zero stops there) into
    ``out`` (q_l, q̇_l, q_m, q̇_m, stuck, direction, friction at the start), (7, R, n); a row off as it was."""
    for i in range(al.shape[0]):
        if not on[i]:
            for j in range(al.shape[1]):
                out[0, i, j], out[1, i, j], out[2, i, j], out[3, i, j] = (W[_QL, i, j], W[_VL, i, j], W[_QM, i, j],
                                                                          W[_VM, i, j])
                out[4, i, j], out[5, i, j], out[6, i, j] = W[_STUCK, i, j], W[_DIR, i, j], 0.0
            continue
        h = s[i]
        h6 = h / 6.0
        for j in range(al.shape[1]):
            am = W[_AM, i, j]
            if stages == 4:
                v = W[_VL, i, j]
                out[0, i, j] = W[_QL, i, j] + h6 * (v + 2.0 * W[_V2L, i, j] + 2.0 * W[_V3L, i, j] + W[_V4L, i, j])
                out[1, i, j] = v + h6 * (W[_A1L, i, j] + 2.0 * W[_A2L, i, j] + 2.0 * W[_A3L, i, j] + al[i, j])
                v = W[_VM, i, j]
                out[2, i, j] = W[_QM, i, j] + h6 * (v + 2.0 * W[_V2M, i, j] + 2.0 * W[_V3M, i, j] + W[_V4M, i, j])
                vm = v + h6 * (W[_A1M, i, j] + 2.0 * W[_A2M, i, j] + 2.0 * W[_A3M, i, j] + am)
            else:
                out[1, i, j] = W[_VL, i, j] + h * al[i, j]
                out[0, i, j] = W[_QL, i, j] + h * out[1, i, j]
                vm = W[_VM, i, j] + h * am
                out[2, i, j] = W[_QM, i, j] + h * vm
            st, d = W[_STUCK, i, j] > 0.0, W[_DIR, i, j]
            if st:
                vm = 0.0
            if tustin:
                if not st and d * vm <= 0.0:
                    vm, st, d = 0.0, True, 0.0
            else:
                d = np.sign(vm)
            out[3, i, j], out[4, i, j], out[5, i, j], out[6, i, j] = vm, 1.0 if st else 0.0, d, W[_F0, i, j]


if _jit.AVAILABLE:
    _tm_deriv = _jit.njit(inline="always")(_tm_deriv)
    _tm_begin, _tm_stage, _tm_end = (_jit.njit(f) for f in (_tm_begin, _tm_stage, _tm_end))


def two_mass_stages(integrator: str) -> int:
    """The stages of ``integrator`` in the two-mass kernels (4: RK4, 1: semi-implicit Euler)."""
    if integrator not in TWO_MASS_STAGES:
        raise ValueError(f"two_mass_segment.integrator must be one of {sorted(TWO_MASS_STAGES)}; got {integrator!r}")
    return TWO_MASS_STAGES[integrator]


def two_mass_rows(on, ql, vl, qm, vm, stuck, direction, torque0, cmd, disturbance, s, aba, P, tustin: bool,
                  stages: int, W):
    """:func:`two_mass_segment` on rows: ``on`` (R,) bool the rows that step (the others keep their state),
    C-contiguous (R, n) float arrays (``stuck`` bool), ``s`` (R,), the parameter block ``P`` and a workspace
    ``W`` (N_TM_WORK, R, n) the caller may reuse; ``aba``'s result is read before its next call (it may reuse
    one buffer). Returns (7, R, n): q_l, q̇_l, q_m, q̇_m, stuck (0/1), direction, the friction at the start."""
    s = np.array(s, dtype=float)  # writable: a read-only s (broadcast) would compile the kernels below again
    _tm_begin(on, ql, vl, qm, vm, stuck, direction, torque0, cmd, disturbance, P, tustin, W)
    for stage in range(1, stages):
        _tm_stage(stage, on, aba(W[_QA], W[_VA], W[_TA]), s, cmd, disturbance, P, tustin, W)
    out = np.empty((7,) + P.shape[1:])
    _tm_end(stages, on, aba(W[_QA], W[_VA], W[_TA]), s, tustin, W, out)
    return out


def two_mass_segment(ql, vl, qm, vm, stuck, direction, torque0, cmd, disturbance, s, *, aba, params,
                     integrator: str):
    """One segment of constant command of the two-mass drive (:class:`Transmission`), for (..., n) arrays.

    The motors' stick resolution at the segment's start (joint by joint: the motors are decoupled), one
    integrator step of the load and motor with the stuck motors held, and the step-end rule: compiled
    (the kernels above, calling :func:`spring_force`, :func:`lag_end` and the Tustin law), with Pinocchio's
    ABA of the load between the stages.

    Parameters
    ----------
    ql, vl, qm, vm : ndarray, shape (..., n)
        Load and motor positions and velocities.
    stuck, direction : ndarray, shape (..., n)
        The motors' stick state (bool) and sliding direction.
    torque0, cmd, disturbance : ndarray, shape (..., n)
        τ_m at the segment's start, the command it follows, and F_d on the load, N or N·m.
    s : float or ndarray, shape (...) or (..., 1)
        The segment's length, s.
    aba : callable
        ``aba(q, v, tau) -> q̈`` of the load (the robot without its armature), C-contiguous arrays (R, n).
    params : tuple
        :func:`two_mass_parameters` of the same rows.
    integrator : str
        "rk4" or "euler" / "semi_implicit_euler".

    Returns
    -------
    ql, vl, qm, vm, stuck, direction, friction : ndarray, shape (..., n)
        At the segment's end; the motor friction at its start (the holding force on the stuck motors).
    """
    shape = np.shape(ql)
    P, tustin = params
    rows = (lambda x: np.ascontiguousarray(np.reshape(x, P.shape[1:])))
    s = np.ascontiguousarray(np.broadcast_to(np.reshape(s, (-1,) if np.ndim(s) else ()), P.shape[1:2]), dtype=float)
    out = two_mass_rows(np.ones(P.shape[1], bool), rows(ql), rows(vl), rows(qm), rows(vm), rows(stuck).astype(bool),
                        rows(direction).astype(float), rows(torque0), rows(cmd), rows(disturbance), s, aba, P, tustin, two_mass_stages(integrator),
                        np.empty((N_TM_WORK,) + P.shape[1:]))
    ql, vl, qm, vm, st, d, f0 = (x.reshape(shape) for x in out)
    return ql, vl, qm, vm, st > 0.0, d, f0


class Drive:
    """The effects between D(sat(u)) and the robot for one :class:`~adaptive_rb.plant.Plant` (see the module).

    Parameters
    ----------
    plant : Plant
        Its robot is the rigid model (armature included); friction, joint stops from it.
    delay : InputDelay, optional
    current_loop : CurrentLoop, optional
    transmission : Transmission, optional
    rigid_type : type, optional
        The class of the rigid load-side plant built with a transmission (default: ``type(plant)``).
    """

    def __init__(self, plant, delay: InputDelay | None = None, current_loop: CurrentLoop | None = None,
                 transmission: Transmission | None = None, *, rigid_type=None):
        from .nonlinearities import LuGreFriction, TustinFriction

        Plant = rigid_type or type(plant)  # the rigid load-side plant's class (plant.py passes Plant: no import back)

        n = plant.n_joints
        robot = plant.robot
        self.delay, self.current_loop, self.transmission = delay, current_loop, transmission
        self.n = n
        friction = plant.friction
        self.friction = friction
        if transmission is not None:
            if isinstance(friction, LuGreFriction):
                raise ValueError("Plant.transmission needs Tustin friction or none on the motor side; got "
                                 "LuGreFriction")
            arm = robot.armature
            jm = transmission.motor_inertia if transmission.motor_inertia is not None else arm
            if np.any(jm <= 0):
                j = int(np.flatnonzero(jm <= 0)[0])
                raise ValueError(f"Plant.transmission needs a motor inertia at joint {robot.joint_names[j]!r}: the "
                                 f"robot's armature there is {arm[j]:g}; give Transmission.motor_inertia "
                                 f"(plant.transmission.motor_inertia) or robot.armature")
            self.motor_inertia = np.array(jm, dtype=float)
            model = robot.model.copy()
            model.armature = np.zeros(model.nv)  # the rotor inertia is on the motor side now
            self.model, self.data = model, model.createData()
            self.half = 0.5 * transmission.backlash
            self.tustin = isinstance(friction, TustinFriction)
            if self.tustin:
                self.span = friction.static - friction.coulomb
        else:
            # the rigid robot as the plant has it (friction, stick–slip, stops), fed segment by segment
            self.rigid = Plant(robot, friction=friction, joint_limits=plant.joint_limits,
                               restitution=plant.restitution)
        self.omega = current_loop.omega if current_loop is not None else np.full(n, np.inf)
        self.ideal_loop = bool(np.all(np.isinf(self.omega)))
        depth = int(delay.periods.max()) + 2 if delay is not None else 1
        self._history = np.zeros((depth, n))  # a ring: row (head + k) % depth is the command k periods ago
        self._head = 0
        self._applied = np.zeros(n)
        self._elapsed = 0.0   # time since the last command, s
        self._commands = 0
        self._checked_h: float | None = None
        self.resonance = None
        self._params = None  # the two-mass kernels' parameter block, built at the first segment

    # ------------------------------------------------------------ commands
    def reset(self) -> None:
        self._history[:] = 0.0
        self._head = 0
        self._applied = np.zeros(self.n)
        self._elapsed, self._commands = 0.0, 0

    def command(self, applied: np.ndarray) -> None:
        """Record D(sat(u_k)), the command of the control period that starts now."""
        d = self.delay
        if d is not None and self._commands > 0 and abs(self._elapsed - d.control_period) > \
                1e-9 * d.control_period:
            raise ValueError(f"InputDelay.control_period = {d.control_period:g} s, but the loop's control period "
                             f"is {self._elapsed:g} s (the plant steps between two commands); build the delay "
                             f"with the loop's control_dt")
        self._head = (self._head - 1) % len(self._history)  # O(n) a period, whatever the delay's length
        self._history[self._head] = applied
        self._applied = np.array(applied, dtype=float)
        self._elapsed = 0.0
        self._commands += 1

    def _segments(self, h: float):
        """(length, command) pieces of the step [elapsed, elapsed + h]: the delayed ZOH's switching points."""
        d, t0 = self.delay, self._elapsed
        if d is None:
            return [(h, self._history[self._head])]
        T = d.control_period
        if t0 + h > T * (1 + 1e-9):
            raise ValueError(f"InputDelay.control_period = {d.control_period:g} s, but the plant stepped "
                             f"{t0 + h:g} s since the last command; build the delay with the loop's control_dt")
        lengths, lags = delay_pieces(d.periods, d.fraction * T, t0, h, T)
        rows = np.arange(self.n)
        return [(length, self._history[(self._head + lag) % len(self._history), rows])
                for length, lag in zip(lengths, lags) if length > 0.0]

    # ------------------------------------------------------------ state
    def initial_state(self, q0: np.ndarray, v0: np.ndarray) -> DriveState:
        """The load at (q0, v0), the current loop at zero torque; with a transmission the motor at the
        static deflection that holds gravity at q0, moving with the load (stuck, with Tustin friction, when
        v0 = 0), the resonance checked against the plant step at the first step."""
        self.reset()
        self._checked_h = None
        n = self.n
        q0, v0 = np.array(q0, dtype=float), np.array(v0, dtype=float)
        zero = np.zeros(n)
        tr = self.transmission
        if tr is None:
            s = self.rigid.initial_state(q0, v0)
            return DriveState(s.q, s.v, s.z, s.stuck, s.direction, zero.copy())
        mass = pin.crba(self.model, self.data, q0)
        mass = np.triu(mass) + np.triu(mass, 1).T
        try:
            np.linalg.cholesky(mass)
            minv_diag = np.diag(np.linalg.inv(mass))
        except np.linalg.LinAlgError:
            raise ValueError(f"Plant.transmission: the load's mass matrix (the robot without its armature) is not "
                             f"positive definite at q0 = {q0}; a joint's load needs mass or inertia") from None
        self.resonance = np.sqrt(tr.stiffness * (1.0 / self.motor_inertia + minv_diag)) / (2.0 * np.pi)
        g = pin.computeGeneralizedGravity(self.model, self.data, q0)
        deflection = np.where(g > 0, g / tr.stiffness + self.half, np.where(g < 0, g / tr.stiffness - self.half, 0.0))
        stuck = (v0 == 0.0) if self.tustin else np.zeros(n, bool)
        return DriveState(q0, v0, None, stuck, np.sign(v0), zero.copy(), q0 + deflection, v0.copy())

    def sensed(self, state: DriveState) -> tuple[np.ndarray, np.ndarray]:
        """(q, v) the encoder reads: the motor's or the load's."""
        if self.transmission is not None and self.transmission.encoder == "motor":
            return state.q_motor, state.v_motor
        return state.q, state.v

    def _check_step(self, h: float) -> None:
        if self._checked_h == h:
            return
        if self.resonance is not None:
            fr = self.resonance
            j = int(np.argmax(fr))
            if h * fr[j] * STEPS_PER_RESONANCE > 1.0 + 1e-9:
                raise ValueError(
                    f"Plant.transmission: the resonance at joint {j} is {fr[j]:.4g} Hz (√(k (1/J_m + 1/J_l))/2π at "
                    f"q0); the plant step h = {h:g} s resolves it with {1.0 / (h * fr[j]):.3g} steps per period, "
                    f"below {STEPS_PER_RESONANCE}: use h <= {1.0 / (STEPS_PER_RESONANCE * fr[j]):.3g} s "
                    f"(multiply simulation.substeps by at least {int(np.ceil(h * fr[j] * STEPS_PER_RESONANCE - 1e-9))})")
        # the two-mass step samples the lag's output at RK4's stages; the rigid one applies its exact mean
        wh = np.where(np.isfinite(self.omega), self.omega * h, 0.0) if self.transmission is not None else 0.0 * h
        if np.any(wh > MAX_CURRENT_LOOP_STEP):
            j = int(np.argmax(wh))
            raise ValueError(
                f"Plant.current_loop: the bandwidth {self.current_loop.bandwidth[j]:g} Hz at joint {j} gives "
                f"ω_c h = {wh[j]:.3g} with the plant step h = {h:g} s, above {MAX_CURRENT_LOOP_STEP:g}: "
                f"multiply simulation.substeps by at least {int(np.ceil(wh[j] / MAX_CURRENT_LOOP_STEP - 1e-9))}")
        self._checked_h = h

    # ------------------------------------------------------------ step
    def step(self, state: DriveState, tau: np.ndarray, h: float, integrator: str = "rk4"):
        """Advance by ``h`` under ``tau`` = D(u_k) − F_d (the net force the loop passes): the motor gets the
        delayed, lagged command, the load the disturbance F_d = D(u_k) − tau. Returns (state, friction at the
        step's start)."""
        self._check_step(h)
        disturbance = self._applied - tau
        friction = None
        torque = state.torque
        state = DriveState(state.q, state.v, state.z, state.stuck.copy(), state.direction.copy(), torque,
                           state.q_motor, state.v_motor)
        for s, cmd in self._segments(h):
            w = self.omega
            if self.transmission is None:
                mean = lag_mean(cmd, torque, w, s)
                inner, f = self.rigid.step(state, mean - disturbance, s, integrator)
                state.q, state.v, state.z, state.stuck, state.direction = (inner.q, inner.v, inner.z, inner.stuck,
                                                                           inner.direction)
            else:
                f = self._two_mass_segment(state, cmd, torque, disturbance, s, integrator)
            if friction is None:
                friction = f
            torque = lag_end(cmd, torque, w, s)
            state.torque = torque
        self._elapsed += h
        return state, friction

    def spring(self, delta: np.ndarray, delta_dot: np.ndarray) -> np.ndarray:
        """f = k bl(δ) + c δ̇ in contact, the force on the load (its reaction on the motor), shape (n,)."""
        tr = self.transmission
        return spring_force(delta, delta_dot, tr.stiffness, tr.damping, self.half)

    def _two_mass_segment(self, state: DriveState, cmd, torque0, disturbance, s: float, integrator: str):
        model, data, aba = self.model, self.data, pin.aba
        if self._params is None:
            fr, tr = self.friction, self.transmission
            friction = (fr.coulomb, fr.static, self.span, fr.viscous, fr.stribeck_velocity) if self.tustin else None
            self._params = two_mass_parameters(tr.stiffness, tr.damping, self.half, self.motor_inertia, self.omega,
                                               friction)
        (state.q, state.v, state.q_motor, state.v_motor, state.stuck, state.direction, f0) = two_mass_segment(
            state.q, state.v, state.q_motor, state.v_motor, state.stuck, state.direction, torque0, cmd,
            disturbance, s, aba=lambda q, v, tau: aba(model, data, q[0], v[0], tau[0])[None], params=self._params,
            integrator=integrator)
        return f0
