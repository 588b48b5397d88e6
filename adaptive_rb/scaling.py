"""Gains from the model: dimensionless or bandwidth knobs, SI gains from the robot and the control period.

:func:`model_scale` measures, per joint, the inertia the loop drives, the control
period, the effort limit and the noise floor of s; :func:`scaled_gains` turns the
user-facing knobs (:data:`KNOBS`) into the SI gains of each controller;
:func:`check_rates` refuses adaptation rates above their discrete-time limit.
``make_controller(name, n, dt, robot=robot)`` calls both (see its docstring for
when the scaling applies).

Notes
-----
Per joint i, with T the control period (s):

*Inertia.* M̄_i = max_q M_ii(q) (armature included; Pinocchio's ``crba`` via
:meth:`Robot.mass_matrix`) over the reference's postures (when a reference is
given) or over 64 seeded random postures within the limits plus neutral. It is
reported (``max_inertia``) but it is **not** the inertia the gains use: a sampled
loop u = −Γ s is stable only if every eigenvalue of T M(q)⁻¹ Γ lies in (0, 2),
and with Γ_i ∝ M̄_i that fails on coupled arms (z1: λ_max(M⁻¹ diag M̄) = 113 over
random postures, ur10: 43). The gains use the *effective inertia*

    m_i = 1 / (c · max_q (M(q)⁻¹)_ii),   c = max_q λ_max(M(q)⁻¹ D),  D = diag(1 / max_q (M⁻¹)_ii)

(1/(M⁻¹)_ii is the inertia joint i sees with the other joints free; c ≥ 1 is the
coupling factor), so that λ_max(T M(q)⁻¹ Γ) ≤ κ_Γ at every sampled posture. On a
decoupled constant-inertia plant (the XY table) m_i = M̄_i = M_ii.

*Noise floor of s* (s = ė + Λ e), from the sensor (encoder count r, Gaussian σ_q, σ_v)::

    ν_e = r/2 + 3 σ_q                                  (position: half a count, 3σ)
    ν_ė = r/T + 3 √2 σ_q / T   (velocity="difference")   the velocity quantum r/T
        = 3 σ_v                (velocity="true")
    ν_s = ν_ė + Λ ν_e

The low-pass on a differenced velocity is ignored (the bound is conservative).

*Gains* (knob, default)::

    Λ   = bandwidth ω_Λ                    (default 0.02/T; refused unless ω_Λ T ≤ 0.1)
    Γ   = κ_Γ m / T                        (feedback_ratio, 0.3; refused unless 0 < κ_Γ < 1)
    ε_∞ = k_ε ν_s                          (noise_margin, 10; refused unless k_ε > 1)
          ν_s = 0 (true velocity, no noise): 0.05 max|q̇_d| with a reference, else Λ·10⁻⁴·range;
          then ε_∞ ≥ 2δ (below) and ε_∞ ≥ 1.5 Δd T/((κ_Γ + κ_cap) m) (robust_adaptive; *Funnel width*)
    δ   = max(ε_∞ / k_ε, D T / (0.3 m))    (the tanh layer: at the noise floor, and wide enough that a
          robust term of the size of the demand D (below) has slope D/δ ≤ 0.3 m/T:
          a narrower layer makes −K̂φ tanh(s/δ) a sampled relay)
    β   = κ_β (m/T) δ^(1−γ)                (finite_time_ratio, 0.05: gain κ_β m/T at |s| = δ)
    K   = max(1.2 D, m δ / T)              (sliding_mode's switching gain: chatter ≈ K T/(m (2 − κ_Γ)))
    ρ̂(0) = κ_ρ ε_∞ m / T                   (funnel_gain_ratio, 0.1: gain κ_ρ m/T at the centre)
    gap floor c = ρ̂(0) T / (κ_cap m ε_∞)   (funnel_cap_ratio, 0.5), so ρ̂/max(F − |s|, c ε_∞) ≤ κ_cap m/T
          while ρ̂ ≤ ρ̂(0): u_u is continuous at the boundary and |u_u| ≤ ρ̂ |s| / (c ε_∞)
    a   = Λ / 2                            (funnel decay rate)
    PD:  k_p = ω² m, k_d = 2 ω m, gravity_compensation on          (critically damped at ω = bandwidth, default 0.05/T, ω T ≤ 0.25)
    PID: k_p = 3 ω² m, k_d = 3 ω m, k_i = μ ω³ m (a triple pole at −ω on a decoupled joint; μ below)
    L   = min(max(S − κ_Γ − κ_ρ, 0.05) m δ/T, 2 τ_max)  (bound_torque_limit: u = −min(K̂·φ, L) sgn s at run
          time; S = 0.75 the slope budget, κ_ρ = 0 without a funnel; τ_max the effort limit): the robust
          term's slope L/δ keeps (Γ + ρ̂(0)/ε_∞ + L/δ) T/m ≤ S on any reference (*Input delay*)
    K̄   = L / (4 ψ̄_j) per column of K̂ (bound_limit: the projection 0 ≤ K̂ ≤ K̄): the same sum at the
          design reference's regressor scale
    k̄   = κ_cap m/T                        (funnel_gain_limit: min(ρ̂/(F − |s|), k̄) at run time, whatever ρ̂)
    d̄   = 0.1 τ_max                        (deadzone_limit: d̂_r ≤ d̄, d̂_l ≥ −d̄; inf without an effort limit)
    φ_f at q̇_d                             (friction_velocity = "desired"; see *Friction* below)

*Input delay.* A sampled loop s_(k+1) = s_k − a s_(k−D) with D whole periods of input delay is stable
iff a < 2 sin(π/(2(2D + 1))): 2, 1, 0.62 for D = 0, 1, 2. Before the run-time bound L the centre slope
could reach 1 + κ_ρ m/T (κ_Γ + K̄'s sum): on the RRR arm of tests/test_scaling.py with 1.5 periods of
delay robust_adaptive left its funnel 5 154 times in 3 s (59 % of the steps saturated). With S = 0.75
it stays inside (worst joint 0.52 mrad, at 0.53 without delay), and the per-column K̄ alone (sized at the
design reference) did not bound the sum on a faster reference (a tuned XY table: 135 µm, 99.8 % saturated).

*Funnel width.* Sampled and gain-capped (Γ + ρ̂/gap ≤ (κ_Γ + κ_cap) m/T), the loop cannot hold s below
s* = Δd T/((κ_Γ + κ_cap) m) after a jump Δd of the disturbance that the compensators have not yet
removed; a funnel narrower than s* is left at every such jump (panda_payload joint 1: s* = 5.2 mrad/s for
its 1.2 N·m stiction, ε_∞ = 4.16 mrad/s, 113 steps outside). Δd = 2 F_c, the model's Coulomb step at a reversal
(:meth:`ModelScale.friction_jump`; the URDF's, zero if none: not the plant's truth), or a caller's larger ``jump``
(eso_compensated's datasheet within its declared uncertainty: ``_eso_funnel.friction_jump``); ε_∞ ≥ 1.5 s*.

*Slowest mode.* μ = min_q λ_min(M(q)⁻¹ diag(m)) ∈ (0, 1] (:attr:`ModelScale.mode_ratio`): with per-joint
gains ∝ m every mode of M⁻¹Γ runs at least μ times slower than a decoupled joint (z1 0.03, panda 0.16,
a planar 30-link chain 3e-4, cond M ≈ 2800). PID: in a mode of that ratio the loop is
s³ + 3μω s² + 3μω² s + μ k_i/m = 0, Hurwitz iff k_i < 9 μ ω³ m (Routh); k_i = ω³ m diverged on panda
and kinova at 2.8 s, k_i = μ ω³ m keeps the decoupled triple pole's margin 9 in the slowest mode.
The sliding loop's slowest mode has rate r = κ_Γ μ / T and lags a sinusoid q_d of frequency ω by
e/A = ω² / (√(ω² + Λ²) √(ω² + r²)) with feedback alone (:func:`slowest_mode_lag`; the default preset
lowers its frequencies until that is ≤ 2 %, :func:`adaptive_rb.defaults.default_preset`).

*Upper bounds.* σ-modification slows the relay drift below but does not stop a wind-up driven by
a transient or by an infeasible reference (30-link chain: K̂ grew until |u| = 1600× the effort
limit). K̄ and d̄ are box projections (non-expansive toward any true value inside them, so the
Lyapunov argument is kept); more than 2 τ_max of robust term, or a deadzone estimate above 10 %
of the drive's rating, is saturation or drift, not compensation. On the XY table with a 90 N
deadzone on Y (past d̄ = 59.7 N) the estimate stops at d̄ (tests/test_scaling.py). The
slope bound on K̄ is what asr_twodof needs (without it, or with K̄ from the effort alone, its K̂
chatters the command to 18x the limit). Its reach (1 − κ_Γ) m δ/T ≥ 2.3 D grows with D, so D
must hold every torque the reference needs, friction included (below).

*Demand.* D_i = max(max|G_i| + M̄_i ā_i, max_t |τ_d,i(t)|) + F_c,i + b_i v̄_i + M̄_i Λ ν_ė,i, where τ_d =
RNEA(q_d, q̇_d, q̈_d) along the reference (Pinocchio's inverse dynamics, when a reference is
given). M̄_i ā_i misses what the other joints' motion asks of joint i: on a planar 10-link chain
(no gravity) the base joint needs 5.9× M̄_1 ā_1, so K̂ grows past D, its slope K̂φ/δ past the
sampled limit, and the command chatters at 45× the effort limit. M̄ Λ ν_ė is what the noise
in a_r = q̈_d − Λ ė asks of the inertia column. F_c + b v̄ is the friction the reference needs as
the *model* states it: the URDF's ``<dynamics friction damping>`` (Pinocchio's ``model.friction``,
``model.damping``; :attr:`ModelScale.friction`), a datasheet value the controller may know, never
the plant's truth (which may differ; the default preset happens to take it as its Coulomb and
viscous friction). talos_arm's wrist declares 1 N·m + 1 N·m·s/rad on a 3 N·m joint: without them
D = 1.15 N·m there and K̄ capped the robust term below the friction the reference needs.

*Friction.* The model-scaled friction regressor φ_f is taken at q̇_d: at stick the measured velocity
is 0, so φ_f(v) = 0 silences the compensator exactly when the breakaway torque is needed, and a
differenced encoder's velocity quantum r/T (0.024 rad/s at 18 bits and 1 kHz) is the size of a
Stribeck velocity, so sgn(v) chatters there; q̇_d has neither problem. θ̂_f still starts at 0, not
at the model's F_c and b: an over-estimated friction feedforward is an active torque (true friction
only dissipates), and z1's URDF friction (1 N·m on a 1.3e-4 kg·m² gripper) fed forward to a plant
without friction diverged in 0.07 s. On a 2-joint wrist with talos_arm's URDF friction on a 3 N·m
joint (tests/test_scaling.py) the adaptive law's worst RMS is 13.7 % of the amplitude with neither
rule, 4.1 % with the friction in D alone, 4.3 % with φ_f at q̇_d alone and 3.5 % with both. On
talos_arm (a 0.139 rad wrist amplitude): 4.7 % and |u| = 3.1 N·m on the 3 N·m joint with neither,
5.2 % with D alone (its wider δ softens the robust term), 3.6 % with φ_f at q̇_d alone, 4.3 % with
both (|u| ≤ 0.9 τ_max).

*Adaptation rates.* Every estimate θ̂_j enters u_d through a regressor ψ_j
(u ∋ ψ_j θ̂_j, θ̂̇_j = −γ_j ψ_j s or γ_j |s| ψ_j) of scale ψ̄_j: K̂: [ā + Λ ν_ė, v̄ + Λ ν_e, 1, 1]
(ā, v̄ = the largest |q̈_d|, |q̇_d| of the reference, or Λ v̄ and min(velocity limit, 1)
without one; for the global regressor the norm over the joints). The noise terms are the size
of |a_r| = |q̈_d − Λ ė| and |v_r| in operation: on a slow reference (talos_arm: ‖ā‖ = 0.28 rad/s²)
with a differenced encoder (Λ ν_ė = 0.48 rad/s² a joint, 1.2 over six) the inertia column's rate
would otherwise be 27× too high, past the limit below, and |u| reaches 1000× the effort limit.
θ̂_f: [1, 1, v̄];
d̂_r, d̂_l: 1 (one of the two is active at a time); ρ̂: 1/c (ψ = s/max(F − |s|, c ε_∞)). The
explicit-Euler step θ̂_{k+1} = θ̂_k − T γ ψ s_k closes, with the zero-order hold
m(s_{k+1} − s_k) = T(−Γ s_k − ψ θ̃_k), the loop

    z² − (2 − a) z + (1 − a + b) = 0,   a = Γ T / m,   b = Σ_j γ_j ψ̄_j² T² / m

and Jury's test gives stability iff 0 < b < a < 2 + b/2. Hence the limit, per joint::

    η = Σ_j γ_j ψ̄_j² T² / m  <  Γ T / m = κ_Γ            (enforced: :func:`check_rates` refuses)

The scaled rates are γ_j = (η / N) m / (T² ψ̄_j²) over the N estimates of the joint
(adaptation_ratio η, default 2e-3, i.e. κ_Γ/150: convergence at ≈ η/(κ_Γ T) 1/s).

*Relay drift.* K̂ and ρ̂ only grow while u_d opposes s (the control review's H1); so did
the deadzone width sum d̂_r − d̂_l until its update paired s_k with the side of the previous
command, p_{k−1} (:mod:`adaptive_rb.terms.deadzone`), under which a chatter shrinks it.
Sampled, an over-estimate K_ex acts as a relay −K_ex sgn(s) with a period-2 chatter |s| = K_ex T / (m (2 − a)) that feeds it, so the
excess grows like exp(r t) with r = γ ψ̄² T / (2 m (2 − a)) — at any rate, only
faster at a higher one (the XY table's Y deadzone estimate at γ_d = 4e4 with the
same-step pairing: predicted 0.98/s, measured 1.1/s). σ-modification bounds it when γσ > r, i.e. σ > σ* = ψ̄² T / (2 m (2 − a)),
a condition on σ alone. The scaled leakages are σ = 2σ* (K̂, d̂, ρ̂; θ̂_f, a true
gradient, gets σ* to bound its bias the same way).

Effort: in the normal regime (|s| ≲ ε_∞) the scaled feedback is |Γ s| ≤ κ_Γ m ε_∞/T;
:attr:`ModelScale.effort` is reported and :func:`scaled_gains` warns when that bound,
or the PD term at the reference's amplitude, exceeds it.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from ._inertia import inertia_figures

__all__ = ["ModelScale", "model_scale", "scaled_gains", "check_rates", "KNOBS", "knob_keys", "rate_limit_ratio",
           "drift_leakage", "slowest_mode_lag", "robust_widths", "robust_torque_limit", "funnel_gains"]

#: Dimensionless / bandwidth knobs: key -> (default, unit, meaning). A default None is
#: computed from T (bandwidth) at scaling time.
KNOBS: dict[str, tuple[Any, str, str]] = {
    "bandwidth": (None, "rad/s", "Λ (sliding laws; default 0.02/T) or the PD/PID closed-loop bandwidth ω "
                                 "(default 0.05/T)"),
    "feedback_ratio": (0.3, "1", "κ_Γ = Γ T / m, < 1"),
    "finite_time_ratio": (0.05, "1", "κ_β: the finite-time term's gain at |s| = δ, in m/T"),
    "adaptation_ratio": (2e-3, "1", "η = Σ γ ψ̄² T²/m over a joint's estimates, < κ_Γ (discrete-time limit)"),
    "noise_margin": (10.0, "1", "k_ε = ε_∞ / ν_s (funnel width over the noise floor of s), > 1"),
    "funnel_gain_ratio": (0.1, "1", "κ_ρ: the funnel's gain ρ̂(0)/ε_∞ at its centre, in m/T"),
    "funnel_cap_ratio": (0.5, "1", "κ_cap: the funnel's gain cap ρ̂/gap at the floored boundary, in m/T"),
}

_FAMILY_KNOBS = {
    "pd": ("bandwidth",),
    "pid": ("bandwidth",),
    "model_based": ("bandwidth", "feedback_ratio", "noise_margin"),
    "sliding_mode": ("bandwidth", "feedback_ratio", "noise_margin"),
    "adaptive_no_comp": ("bandwidth", "feedback_ratio", "finite_time_ratio", "adaptation_ratio", "noise_margin"),
    "adaptive": ("bandwidth", "feedback_ratio", "finite_time_ratio", "adaptation_ratio", "noise_margin"),
    "robust_adaptive": ("bandwidth", "feedback_ratio", "finite_time_ratio", "adaptation_ratio", "noise_margin",
                        "funnel_gain_ratio", "funnel_cap_ratio"),
}

#: The SI keys each controller's scaling computes (a caller may give any of them: it replaces that key
#: alone; ``scaling="none"`` takes the fixed defaults for the rest instead: the shipped presets' form).
SCALED_KEYS = {
    "pd": ("kp", "kd"),
    "pid": ("kp", "kd", "ki"),
    "model_based": ("slope", "feedback_gain", "boundary_layer"),
    "sliding_mode": ("slope", "feedback_gain", "switching_gain", "boundary_layer"),
    "adaptive_no_comp": ("slope", "feedback_gain", "boundary_layer", "bound_adaptation_rate", "bound_leakage",
                         "finite_time_gain", "bound_limit", "bound_torque_limit"),
}
SCALED_KEYS["adaptive"] = SCALED_KEYS["adaptive_no_comp"] + (
    "friction_adaptation_rate", "friction_leakage", "deadzone_adaptation_rate", "deadzone_leakage", "deadzone_limit",
    "friction_velocity_scale")
SCALED_KEYS["robust_adaptive"] = SCALED_KEYS["adaptive"] + (
    "funnel_final", "funnel_decay_rate", "funnel_adaptation_rate", "funnel_leakage", "funnel_initial_gain",
    "funnel_gap_floor", "funnel_gain_limit")

_SAMPLES = 64
_KAPPA_DELTA = 0.3  # the robust terms' tanh(s/δ) at the demand D has slope ≤ 0.3 m/T
#: S: the sampled loop's total slope at the centre, (Γ + ρ̂(0)/ε_∞ + L/δ) T/m, that the scaled robust term leaves
#: (Notes, *Input delay*); ROBUST_FLOOR: the least share of it the robust term keeps, in m/T.
SLOPE_BUDGET = 0.75
ROBUST_FLOOR = 0.05
JUMP_MARGIN = 1.5   # ε_∞ ≥ 1.5 × the |s| a friction jump leaves (Notes, *Funnel width*)
BOUND_CAP = 0.5     # the four K̂ columns together at most min((1 − κ_Γ) m δ/T, 4 × 0.5 × effort)
DEADZONE_CAP = 0.1  # d̄ = 0.1 × the effort limit (a drive datasheet's deadzone is a few % of its rating)
_REFERENCE_HORIZON = 20.0  # s of the reference sampled for postures and speeds
_REFERENCE_POINTS = 400


def knob_keys(name: str) -> tuple[str, ...]:
    """The dimensionless keys controller ``name`` accepts."""
    return _FAMILY_KNOBS[name]


@dataclass(frozen=True)
class ModelScale:
    """What the scaling reads from the robot, the sensor and the reference, per joint.

    Attributes
    ----------
    dt : float
        Control period T, s.
    inertia : ndarray, shape (n,)
        Effective inertia m_i the gains use (Notes of :mod:`adaptive_rb.scaling`), kg or kg·m².
    max_inertia : ndarray, shape (n,)
        M̄_i = max M_ii(q) over the postures, kg or kg·m².
    coupling : float
        c ≥ 1, max λ_max(M⁻¹ D) over the postures.
    effort : ndarray, shape (n,)
        Effort limits, N or N·m (inf where the URDF gives none).
    speed, acceleration : ndarray, shape (n,)
        v̄, ā: the reference's largest |q̇_d|, |q̈_d| (NaN without a reference).
    velocity_limit, position_range : ndarray, shape (n,)
        From the URDF (inf where none).
    velocity_noise, position_noise : ndarray, shape (n,)
        ν_ė (m/s or rad/s) and ν_e (m or rad) of the sensor; zeros for an ideal one.
    gravity : ndarray, shape (n,)
        max |G_i(q)| over the postures, N or N·m.
    reference_torque : ndarray, shape (n,)
        max |τ_d,i| = max |RNEA_i(q_d, q̇_d, q̈_d)| along the reference (Pinocchio's inverse
        dynamics: gravity, inertia and the coupling of every joint's motion), N or N·m; NaN
        without a reference.
    mode_ratio : float
        μ = min over the postures of λ_min(M(q)⁻¹ diag(m)), in (0, 1]: the slowest mode of a loop
        with per-joint gains ∝ m runs μ times slower than a joint of inertia m (1 on a decoupled
        plant; panda 0.026, a planar 30-link chain 3e-4).
    friction, damping : ndarray, shape (n,), optional
        The robot model's nominal joint friction F_c (N or N·m) and damping b (N·s/m or N·m·s/rad):
        the URDF's ``<dynamics friction damping>`` as Pinocchio reads them (``model.friction``,
        ``model.damping``); zeros where the URDF gives none. Part of the model the controller is
        designed from, not the plant's truth (which may differ from it).
    """

    dt: float
    inertia: np.ndarray
    max_inertia: np.ndarray
    coupling: float
    effort: np.ndarray
    speed: np.ndarray
    acceleration: np.ndarray
    velocity_limit: np.ndarray
    position_range: np.ndarray
    velocity_noise: np.ndarray
    position_noise: np.ndarray
    gravity: np.ndarray
    reference_torque: np.ndarray | None = None
    mode_ratio: float = 1.0
    friction: np.ndarray | None = None
    damping: np.ndarray | None = None

    @property
    def n_joints(self) -> int:
        return self.inertia.shape[0]

    def demand(self, slope: np.ndarray) -> np.ndarray:
        """D: the torque the robust terms must cover, shape (n,), N or N·m (module Notes)."""
        slope = np.asarray(slope, dtype=float)
        demand = self.gravity + self.max_inertia * self.acceleration_scale(slope)
        if self.reference_torque is not None and np.all(np.isfinite(self.reference_torque)):
            demand = np.maximum(demand, self.reference_torque)
        return demand + self.model_friction() + self.max_inertia * slope * self.velocity_noise

    def friction_jump(self) -> np.ndarray:
        """Δd = 2 F_c: the step of the model's Coulomb friction at a velocity reversal, shape (n,), N or N·m
        (zeros when the model declares none)."""
        fc = np.zeros(self.n_joints) if self.friction is None else np.asarray(self.friction, dtype=float)
        return 2 * np.broadcast_to(fc, (self.n_joints,))

    def model_friction(self) -> np.ndarray:
        """F_c + b v̄: the model's nominal friction at the reference's speed, shape (n,), N or N·m."""
        fc = 0.0 if self.friction is None else np.asarray(self.friction, dtype=float)
        b = 0.0 if self.damping is None else np.asarray(self.damping, dtype=float)
        return fc + b * self.speed_scale()

    def noise_floor(self, slope: np.ndarray) -> np.ndarray:
        """ν_s = ν_ė + Λ ν_e, shape (n,), m/s or rad/s."""
        return self.velocity_noise + np.asarray(slope, dtype=float) * self.position_noise

    def speed_scale(self) -> np.ndarray:
        """v̄: the reference's speed, else min(velocity limit, 1), shape (n,)."""
        fallback = np.minimum(self.velocity_limit, 1.0)
        return np.where(np.isfinite(self.speed) & (self.speed > 0), self.speed, fallback)

    def acceleration_scale(self, slope: np.ndarray) -> np.ndarray:
        """ā: the reference's acceleration, else Λ v̄, shape (n,)."""
        fallback = np.asarray(slope, dtype=float) * self.speed_scale()
        return np.where(np.isfinite(self.acceleration) & (self.acceleration > 0), self.acceleration, fallback)


def _sensor_noise(sensor, n: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    if sensor is None:
        return np.zeros(n), np.zeros(n)
    for attr in ("resolution", "position_noise", "velocity_noise", "velocity"):
        if not hasattr(sensor, attr):
            raise ValueError(f"model_scale.sensor must be an adaptive_rb.Sensor (no attribute {attr!r}); "
                             f"got {sensor!r}")
    r = np.broadcast_to(np.asarray(sensor.resolution, dtype=float), (n,))
    sq = np.broadcast_to(np.asarray(sensor.position_noise, dtype=float), (n,))
    sv = np.broadcast_to(np.asarray(sensor.velocity_noise, dtype=float), (n,))
    nu_e = r / 2 + 3 * sq
    if sensor.velocity == "difference":
        nu_v = r / dt + 3 * math.sqrt(2.0) * sq / dt
    else:
        nu_v = 3 * sv
    return np.array(nu_v, dtype=float), np.array(nu_e, dtype=float)


def model_scale(robot, dt: float, reference=None, sensor=None, *, samples: int = _SAMPLES,
                seed: int = 0) -> ModelScale:
    """Measure the scales of ``robot`` for control period ``dt``.

    Parameters
    ----------
    robot : Robot
    dt : float
        Control period T > 0, s.
    reference : Trajectory, optional
        Its postures over the first 20 s (400 samples) replace the random ones, and
        give v̄, ā (and the fallback ε_∞ of a noise-free sensor).
    sensor : Sensor, optional
        The noise floor of s (None: an ideal sensor).
    samples : int
        Random postures without a reference (plus neutral).
    seed : int
        Seed of the random postures.

    Returns
    -------
    ModelScale

    Raises
    ------
    ValueError
        ``dt`` not > 0, a reference of the wrong size, a singular M(q).
    """
    if not (isinstance(dt, (int, float, np.floating)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"model_scale.dt must be a finite float > 0 s; got {dt!r}")
    n = robot.nv
    if reference is not None:
        t = np.linspace(0.0, _REFERENCE_HORIZON, _REFERENCE_POINTS)
        ref = reference.sample(t)
        if ref.q.shape[-1] != n:
            raise ValueError(f"model_scale.reference has {ref.q.shape[-1]} joints; robot {robot.name!r} has {n}")
        postures, motion = list(ref.q), (ref.v, ref.a)
        speed, accel = np.max(np.abs(ref.v), axis=0), np.max(np.abs(ref.a), axis=0)
    else:
        rng = np.random.default_rng(seed)
        postures, motion = [robot.random_state(rng)[0] for _ in range(int(samples))] + [robot.neutral()], None
        speed = accel = np.full(n, np.nan)
    max_inertia, gravity, m, c, mu, torque = inertia_figures(robot, postures, motion)
    nu_v, nu_e = _sensor_noise(sensor, n, float(dt))
    lim = robot.limits
    rng_pos = np.array(lim.upper, dtype=float) - np.array(lim.lower, dtype=float)
    friction, damping = (_nominal(robot, key, n) for key in ("friction", "damping"))
    return ModelScale(float(dt), m, max_inertia, c, np.array(lim.effort, dtype=float), speed, accel,
                      np.array(lim.velocity, dtype=float), rng_pos, nu_v, nu_e, gravity, torque,
                      min(1.0, max(mu, 0.0)), friction, damping)


def _nominal(robot, key: str, n: int) -> np.ndarray:
    """The model's ``friction`` or ``damping`` per joint (Pinocchio reads them from the URDF), refused if bad."""
    model = getattr(robot, "model", None)
    value = np.asarray(getattr(model, key, np.zeros(n)), dtype=float).reshape(-1)
    if value.shape != (n,):
        raise ValueError(f"model_scale: {robot.name!r} model.{key} has {value.size} entries; the robot has {n} joints")
    bad = ~np.isfinite(value) | (value < 0)
    if np.any(bad):
        j = int(np.argmax(bad))
        raise ValueError(f"model_scale: {robot.name!r} model.{key} must be finite and >= 0 at every joint; got "
                         f"{float(value[j]):g} at joint {j} ({robot.joint_names[j]!r})")
    return value


def rate_limit_ratio(gains: dict[str, Any]) -> float:
    """κ_Γ: the bound on η = Σ γ ψ̄² T²/m (it equals Γ T/m, see the module Notes)."""
    return float(gains["feedback_ratio"])


def drift_leakage(scale: ModelScale, psi: np.ndarray, a: np.ndarray) -> np.ndarray:
    """σ* = ψ̄² T / (2 m (2 − a)), the leakage that balances the relay drift, shape like ``psi``."""
    m = scale.inertia.reshape((-1,) + (1,) * (np.ndim(psi) - 1))
    a = np.asarray(a, dtype=float).reshape(m.shape)
    return psi ** 2 * scale.dt / (2 * m * (2 - a))


def slowest_mode_lag(scale: ModelScale, frequency: float, bandwidth: float | None = None,
                     feedback_ratio: float | None = None) -> tuple[float, float]:
    """The lag of the model-scaled sliding loop's slowest mode behind a sinusoid, and that mode's rate.

    Parameters
    ----------
    scale : ModelScale
    frequency : float
        ω of the reference, rad/s.
    bandwidth, feedback_ratio : float, optional
        Λ (default 0.02/T) and κ_Γ (default 0.3), as :func:`scaled_gains` uses them.

    Returns
    -------
    lag : float
        ρ = e/A = ω² / (√(ω² + Λ²) √(ω² + r²)), dimensionless.
    rate : float
        r = κ_Γ μ / T, 1/s (μ = :attr:`ModelScale.mode_ratio`).

    Notes
    -----
    With feedback alone (u = −Γ s, Γ = κ_Γ m/T) the error obeys M ë + (MΛ + Γ) ė + ΓΛ e = −M q̈_d;
    in the eigen-direction of M⁻¹Γ with the smallest eigenvalue r the transfer from q_d to e is
    −ω²/((jω + Λ)(jω + r)). The robust and adaptive terms only add gain, so ρ is an upper estimate.
    """
    T = scale.dt
    lam = 0.02 / T if bandwidth is None else float(bandwidth)
    kappa = KNOBS["feedback_ratio"][0] if feedback_ratio is None else float(feedback_ratio)
    rate = kappa * scale.mode_ratio / T
    w = float(frequency)
    return w * w / (math.hypot(w, lam) * math.hypot(w, rate)), rate


def _knob(name: str, key: str, value: Any, n: int, rule, text: str) -> np.ndarray:
    arr = np.array(value, dtype=float) if value is not None else None
    if arr is None or arr.ndim not in (0, 1) or (arr.ndim == 1 and arr.shape != (n,)):
        raise ValueError(f"{name}.{key} must be a scalar or have shape ({n},); got {value!r}")
    arr = np.broadcast_to(arr, (n,)).copy()
    if not np.all(np.isfinite(arr)) or not np.all(rule(arr)):
        raise ValueError(f"{name}.{key} must be {text}; got {np.array2string(arr, separator=', ')}")
    return arr


def _regressor_scales(name: str, scale: ModelScale, slope: np.ndarray, regressor: str):
    # the regressor's size in operation: the reference's plus the noise floor (a_r = q̈_d − Λ ė, v_r = q̇_d − Λ e)
    slope = np.asarray(slope, dtype=float)
    vbar = scale.speed_scale() + slope * scale.position_noise
    abar = scale.acceleration_scale(slope) + slope * scale.velocity_noise
    if regressor == "global":
        vbar_k, abar_k = np.full_like(vbar, np.linalg.norm(vbar)), np.full_like(abar, np.linalg.norm(abar))
    else:
        vbar_k, abar_k = vbar, abar
    psi_K = np.stack([abar_k, vbar_k, np.ones_like(vbar), np.ones_like(vbar)], axis=-1)
    psi_f = np.stack([np.ones_like(vbar), np.ones_like(vbar), vbar], axis=-1)
    return psi_K, psi_f


def _estimates(name: str, compensation) -> int:
    count = 4  # K̂
    if name in ("adaptive", "robust_adaptive"):
        count += 3 * ("friction" in compensation) + 1 * ("deadzone" in compensation)
    return count + (name == "robust_adaptive")


def scaled_gains(name: str, scale: ModelScale, knobs: dict[str, Any], options: dict[str, Any]) -> dict[str, Any]:
    """The model-scaled SI gains of controller ``name``.

    Parameters
    ----------
    name : str
        A controller name (:data:`adaptive_rb.controllers.CONTROLLER_NAMES`).
    scale : ModelScale
    knobs : dict
        Values of the dimensionless keys given by the user (the rest take their defaults).
    options : dict
        The non-scaled keys in use (``regressor``, ``compensation``, ``finite_time_exponent``,
        ``funnel_initial_gain`` / ``funnel_final`` when the user gave them in SI).

    Returns
    -------
    dict
        SI value of every key of ``SCALED_KEYS[name]``, per joint (ndarray, shape (n,)
        or (n, k)).

    Raises
    ------
    ValueError
        A knob outside its rule (naming ``name.key``, the rule and the value).
    """
    n, T, m = scale.n_joints, scale.dt, scale.inertia
    k = {key: knobs.get(key, KNOBS[key][0]) for key in _FAMILY_KNOBS[name]}
    if name in ("pd", "pid"):
        w = _knob(name, "bandwidth", k["bandwidth"] if k["bandwidth"] is not None else 0.05 / T, n,
                  lambda x: (x > 0) & (x * T <= 0.25), f"> 0 rad/s and <= 0.25/T = {0.25 / T:.6g} rad/s")
        if name == "pd":
            return {"kp": w ** 2 * m, "kd": 2 * w * m, "gravity_compensation": True}
        return {"kp": 3 * w ** 2 * m, "kd": 3 * w * m, "ki": scale.mode_ratio * w ** 3 * m,
                "gravity_compensation": True}
    lam = _knob(name, "bandwidth", k["bandwidth"] if k["bandwidth"] is not None else 0.02 / T, n,
                lambda x: (x > 0) & (x * T <= 0.1), f"> 0 rad/s and <= 0.1/T = {0.1 / T:.6g} rad/s (Λ T ≪ 1)")
    kg = _knob(name, "feedback_ratio", k["feedback_ratio"], n, lambda x: (x > 0) & (x < 1), "in (0, 1)")
    ke = _knob(name, "noise_margin", k["noise_margin"], n, lambda x: x > 1, "> 1")
    eps, delta, demand = robust_widths(scale, lam, ke)
    out: dict[str, Any] = {"slope": lam, "feedback_gain": kg * m / T, "boundary_layer": delta}
    if name == "model_based":
        return out
    if name == "sliding_mode":
        out["switching_gain"] = np.maximum(1.2 * demand, m * delta / T)
        return out
    kb = _knob(name, "finite_time_ratio", k["finite_time_ratio"], n, lambda x: x > 0, "> 0")
    eta = _knob(name, "adaptation_ratio", k["adaptation_ratio"], n, lambda x: (x > 0) & (x < kg),
                f"in (0, feedback_ratio) (the discrete-time limit η < κ_Γ = {np.array2string(kg, separator=', ')})")
    gamma_exp = np.broadcast_to(np.asarray(options.get("finite_time_exponent", 0.5), dtype=float), (n,))
    out["finite_time_gain"] = kb * (m / T) * delta ** (1 - gamma_exp)
    compensation = options.get("compensation", ("friction", "deadzone"))
    eta_col = eta / _estimates(name, compensation)
    psi_K, psi_f = _regressor_scales(name, scale, lam, options.get("regressor", "global"))
    base = (eta_col * m / T ** 2)[:, None]
    out["bound_adaptation_rate"] = base / psi_K ** 2
    out["bound_leakage"] = 2 * drift_leakage(scale, psi_K, kg)
    # the four columns together: at most the slope budget S left by the linear gains at the centre,
    # (Γ + ρ̂(0)/ε_∞ + K̂φ/δ) T/m ≤ S (input delay, Notes), and 2 × effort
    kr = (_knob(name, "funnel_gain_ratio", k["funnel_gain_ratio"], n, lambda x: x > 0, "> 0")
          if name == "robust_adaptive" else np.zeros(n))
    total = robust_torque_limit(scale, delta, kg, kr)
    out["bound_limit"] = (total / 4)[:, None] / psi_K
    out["bound_torque_limit"] = total  # the same sum at run time, whatever φ the reference makes
    if name == "adaptive_no_comp":
        return out
    out["friction_adaptation_rate"] = base / psi_f ** 2
    out["friction_leakage"] = drift_leakage(scale, psi_f, kg)
    # the viscous rate normalized above the v̄ it is sized at (none where the reference and the noise give v̄ = 0)
    out["friction_velocity_scale"] = np.where(psi_f[:, 2] > 0, psi_f[:, 2], np.inf)
    out["friction_velocity"] = "desired"  # φ_f at q̇_d: stuck, the measured v = 0 silences φ_f (Notes, *Friction*)
    out["deadzone_adaptation_rate"] = np.repeat(base, 2, axis=1)
    out["deadzone_leakage"] = np.repeat(2 * drift_leakage(scale, np.ones((n, 1)), kg), 2, axis=1)
    out["deadzone_limit"] = np.repeat((DEADZONE_CAP * scale.effort)[:, None], 2, axis=1)  # inf: no effort limit
    if name == "adaptive":
        return out
    kc = _knob(name, "funnel_cap_ratio", k["funnel_cap_ratio"], n, lambda x: (x > 0) & (kg + x < 2),
               "> 0 with feedback_ratio + funnel_cap_ratio < 2 (the sampled loop's limit ΓT/m + cap T/m < 2)")
    out.update(funnel_gains(name, scale, lam, eps, kg, kr, kc, eta_col, options))
    return out


def robust_widths(scale: ModelScale, slope: np.ndarray, noise_margin: np.ndarray):
    """ε_∞ (before the jump rule), δ and the demand D of a robust loop on s = ė + Λ e (module Notes, *Gains*).

    Parameters
    ----------
    scale : ModelScale
    slope : ndarray, shape (n,)
        Λ, 1/s.
    noise_margin : ndarray, shape (n,)
        k_ε > 1.

    Returns
    -------
    eps, delta, demand : ndarray, shape (n,)
        ε_∞ = max(k_ε ν_s, 2δ) (m/s or rad/s; a noise-free sensor: 0.05 max|q̇_d| or Λ·10⁻⁴·range),
        δ = max(ε_∞/k_ε, D T/(0.3 m)) (m/s or rad/s) and D (N or N·m).
    """
    T, m, ke = scale.dt, scale.inertia, noise_margin
    nu = scale.noise_floor(slope)
    if np.any(nu <= 0):
        fallback = slope * 1e-4 * np.where(np.isfinite(scale.position_range), scale.position_range, 2 * np.pi)
        if np.all(np.isfinite(scale.speed)):
            fallback = np.where(scale.speed > 0, 0.05 * scale.speed, fallback)
        eps = np.where(nu > 0, ke * nu, fallback)
    else:
        eps = ke * nu
    demand = scale.demand(slope)
    delta = np.maximum(eps / ke, demand * T / (_KAPPA_DELTA * m))
    eps = np.maximum(eps, 2 * delta)  # the funnel is no narrower than the |s| the demand needs
    return eps, delta, demand


def robust_torque_limit(scale: ModelScale, delta: np.ndarray, feedback_ratio, funnel_ratio) -> np.ndarray:
    """L = min(max(S − κ_Γ − κ_ρ, ROBUST_FLOOR) m δ/T, 2 τ_max): the run-time bound on K̂·φ, shape (n,), N or N·m.

    The robust term's slope L/δ keeps the loop's total slope at the centre, (Γ + ρ̂(0)/ε_∞ + L/δ) T/m, at most
    S = SLOPE_BUDGET on any reference (module Notes, *Input delay*); ``feedback_ratio`` is κ_Γ = Γ T/m of the
    loop's linear feedback on s, ``funnel_ratio`` κ_ρ (0 without a funnel).
    """
    m, T = scale.inertia, scale.dt
    share = np.maximum(SLOPE_BUDGET - np.asarray(feedback_ratio, dtype=float) - funnel_ratio, ROBUST_FLOOR)
    return np.minimum(share * m * delta / T, 4 * BOUND_CAP * scale.effort)


def funnel_gains(name: str, scale: ModelScale, slope, eps, feedback_ratio, gain_ratio, cap_ratio, rate_ratio,
                 options: dict[str, Any], jump=None) -> dict[str, Any]:
    """The funnel's SI gains (``funnel_*`` keys) of a loop −Γ s with κ_Γ = ``feedback_ratio`` (module Notes).

    ε_∞ = max(``eps``, JUMP_MARGIN Δd T/((κ_Γ + κ_cap) m)) (*Funnel width*), a = Λ/2, ρ̂(0) = κ_ρ ε_∞ m/T, the
    gap floor c = ρ̂(0) T/(κ_cap m ε_∞), k̄ = κ_cap m/T, γ_ρ = η_col m c²/T² and σ_ρ = 2σ*; ``options`` may give
    ``funnel_final`` and ``funnel_initial_gain`` in SI (the floor follows them). ``name`` names the caller in
    the warning that ρ̂(0)/ε_∞ is past the cap. Δd: the larger of the model's and ``jump`` (shape (n,), N or N·m).
    """
    n, T, m = scale.n_joints, scale.dt, scale.inertia
    kg, kr, kc = feedback_ratio, gain_ratio, cap_ratio
    # ε_∞ no narrower than the |s| a jump Δd leaves: sampled and gain-capped, the loop holds s* = Δd T/((κ_Γ + κ_cap) m)
    dd = scale.friction_jump() if jump is None else np.maximum(scale.friction_jump(), jump)  # (Notes, *Funnel width*)
    eps = np.maximum(eps, JUMP_MARGIN * dd * T / ((kg + kc) * m))
    eps_used = np.broadcast_to(np.asarray(options.get("funnel_final", eps), dtype=float), (n,))
    rho0 = kr * eps_used * m / T
    rho_used = np.broadcast_to(np.asarray(options.get("funnel_initial_gain", rho0), dtype=float), (n,))
    floor = np.clip(rho_used * T / (kc * m * eps_used), 1e-3, 1.0)
    if np.any(rho_used * T / (kc * m * eps_used) > 1.0):
        warnings.warn(f"{name}: funnel_initial_gain / funnel_final exceeds the cap funnel_cap_ratio·m/T at joint(s) "
                      f"{np.nonzero(rho_used * T / (kc * m * eps_used) > 1.0)[0].tolist()}; the gap floor is "
                      f"clipped to ε_∞ and the funnel's gain ρ̂/ε_∞ stays above the cap", RuntimeWarning, stacklevel=4)
    return {"funnel_final": eps, "funnel_decay_rate": slope / 2, "funnel_initial_gain": rho0,
            "funnel_adaptation_rate": rate_ratio * m / T ** 2 * floor ** 2,
            "funnel_leakage": 2 * drift_leakage(scale, np.ones(n), kg), "funnel_gap_floor": floor,
            "funnel_gain_limit": kc * m / T}


def check_rates(name: str, scale: ModelScale, gains: dict[str, Any], warn: bool = False) -> None:
    """Refuse adaptation rates whose explicit-Euler update is past its discrete-time limit.

    Per joint, η = Σ_j γ_j ψ̄_j² T²/m must be < Γ T/m (Jury's test, module Notes), and
    Γ T/m < 2 (k_d T/m < 2 for PD and PID).

    ``warn=True`` (SI gains the caller chose) issues the same message as a RuntimeWarning
    instead: m is the coupling-reduced effective inertia, a conservative estimate, so a hand-tuned
    table past it may still run (the UR5 preset's model_based Γ = 100 N·m·s/rad is at Γ T/m = 2.1
    on its wrist by m, 1.15 by M_66; it tracks), and the run's status reports it if it does not.

    Raises
    ------
    ValueError
        Naming the controller, the joint, the largest contributing key, the limit and the value.
    """
    def fail(message: str) -> None:
        if not warn:
            raise ValueError(message)
        warnings.warn(message + " (SI gains as given: kept)", RuntimeWarning, stacklevel=4)

    n, T, m = scale.n_joints, scale.dt, scale.inertia
    gkey = "kd" if name in ("pd", "pid") else "feedback_gain"
    G = np.broadcast_to(np.asarray(gains[gkey], dtype=float), (n,))
    a = G * T / m
    if np.any(a >= 2):
        i = int(np.argmax(a))
        fail(f"{name}.{gkey} at joint {i} gives Γ T/m = {a[i]:.4g} (m = {m[i]:.4g}, T = {T:g} s); "
             f"the sampled loop s_(k+1) = (1 − ΓT/m) s_k needs Γ T/m < 2 (Γ < {2 * m[i] / T:.6g})")
        return
    if name not in ("adaptive_no_comp", "adaptive", "robust_adaptive"):
        return
    lam = np.broadcast_to(np.asarray(gains["slope"], dtype=float), (n,))
    psi_K, psi_f = _regressor_scales(name, scale, lam, gains.get("regressor", "global"))
    parts: dict[str, np.ndarray] = {}

    def rate(key, cols):
        return np.broadcast_to(np.asarray(gains[key], dtype=float), (n, cols)) if cols else \
            np.broadcast_to(np.asarray(gains[key], dtype=float), (n,))

    parts["bound_adaptation_rate"] = (rate("bound_adaptation_rate", 4) * psi_K ** 2).sum(axis=1)
    comp = gains.get("compensation", ())
    comp = (comp,) if isinstance(comp, str) else tuple(comp)
    if name != "adaptive_no_comp":
        if "friction" in comp:
            parts["friction_adaptation_rate"] = (rate("friction_adaptation_rate", 3) * psi_f ** 2).sum(axis=1)
        if "deadzone" in comp:
            parts["deadzone_adaptation_rate"] = rate("deadzone_adaptation_rate", 2).max(axis=1)
    if name == "robust_adaptive":
        floor = np.broadcast_to(np.asarray(gains["funnel_gap_floor"] if gains.get("funnel_gap_floor") is not None
                                           else 1.0, dtype=float), (n,))
        parts["funnel_adaptation_rate"] = rate("funnel_adaptation_rate", 0) / floor ** 2
    eta = {key: v * T ** 2 / m for key, v in parts.items()}
    total = sum(eta.values())
    bad = total >= a
    if np.any(bad):
        i = int(np.argmax(total / a))
        key = max(eta, key=lambda kk: eta[kk][i])
        fail(
            f"{name}.{key} at joint {i} is past the discrete-time limit of its Euler update: "
            f"η = Σ γ ψ̄² T²/m = {total[i]:.4g} (of which {key} {eta[key][i]:.4g}) must be < Γ T/m = {a[i]:.4g} "
            f"(m = {m[i]:.4g}, T = {T:g} s); divide the adaptation rates by at least {total[i] / a[i]:.3g}")
