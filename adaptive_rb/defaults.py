"""A default preset for any robot: reference, plant and simulation settings derived from its URDF.

``default_preset("ur10")`` returns the data of a preset (the nested dict a TOML preset parses
to, valid under :data:`adaptive_rb.presets.SCHEMA`) with no controller gains, so each default
controller takes its model-scaled gains. ``preset_toml(data)`` writes it as commented TOML a
user can edit; :func:`derive_defaults` also says what was chosen and why.

Every value is an assumption, stated in :func:`default_preset` and in the TOML's comments.
"""
from __future__ import annotations

import math
import os
import re
import textwrap
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pinocchio as pin

from ._validate import unknown_name
from .model import Robot, load_example_robot, load_robot

__all__ = ["Defaults", "derive_defaults", "default_preset", "preset_for_robot", "preset_toml", "DEFAULT_CONTROLLERS"]

DEFAULT_CONTROLLERS = ("pd", "pid", "adaptive", "robust_adaptive")

GRAVITY_BUDGET = 0.5         # max |G_i(q_d(t))| / effort_i along the reference
SPEED_BUDGET = 0.5           # max |q̇_d,i| / velocity limit_i
AMPLITUDE_FRACTION = 0.1     # of the joint range
AMPLITUDE_CAP = (0.3, 0.05)  # rad (revolute), m (prismatic); also the amplitude of an unbounded joint
BASE_FREQUENCY, FREQUENCY_STEP = 0.5, 0.13   # ω_k = 0.5 (1 + 0.13 k) rad/s
PLACEHOLDER_RATIO = 1e3      # effort limits this far above the model's own torque scale are placeholders
ARMATURE_TIME2 = 1e-3        # armature = effort · 1e-3 s² (a drive that accelerates its rotor at 1000 rad/s²)
DURATION, TRANSIENT = 10.0, 2.0
TORQUE_BUDGET = 0.8          # max over the reference of the whole torque it needs / effort_i (20 % left to feedback)
TRACKING_BUDGET = 0.02       # the slowest closed-loop mode's predicted lag error / amplitude at the highest ω
FREQUENCY_FLOOR = 0.1        # the frequencies are lowered at most to this fraction of ω_k


@dataclass(frozen=True)
class Defaults:
    """A derived preset and the reasons for its values.

    Attributes
    ----------
    data : dict
        The preset (as :func:`default_preset` returns it).
    notes : list of str
        What was chosen for this robot and why (the TOML's header).
    comments : dict
        Dotted key → comment written above that key in the TOML.
    posture : str
        Where the reference is centred: ``"mid-range"``, ``"example-robot-data q0"``,
        ``"neutral"`` or ``"sample k"``.
    gravity_ratio : float
        max over joints and the sampled reference of |G_i(q)| / effort_i.
    torque_ratio : float
        The same with the whole torque the reference needs (RNEA with the armature, plus
        static friction, viscous friction and the deadzone).
    frequency_scale : float
        k ≤ 1: the reference's frequencies are k ω_k (1: as the rule gives them; lowered by the
        torque budget or the tracking rule).
    amplitude_scale : float
        ≤ 1: the amplitudes after the torque budget (1 unless lowering the frequencies to
        the floor was not enough).
    predicted_lag : float
        ρ, the predicted lag error of the model-scaled loop's slowest mode over the amplitude,
        at the reference's highest frequency (Notes of :func:`default_preset`).
    """

    data: dict
    notes: list[str]
    comments: dict[str, str]
    posture: str
    gravity_ratio: float
    torque_ratio: float
    effort_scale: np.ndarray = field(repr=False)
    frequency_scale: float = 1.0
    amplitude_scale: float = 1.0
    predicted_lag: float = 0.0

    def assumptions(self) -> list[str]:
        """The assumptions of this default preset, one line each: reference, friction, deadzone, saturation,
        encoder and armature with their values and the rule behind each (the comments ``init`` writes),
        then the notes. ``run``/``compare`` on a robot without a preset print them on stderr."""
        d, c = self.data, self.comments
        plant, ref = d["plant"], d["reference"]

        def vals(x) -> str:
            return _fmt(x) if isinstance(x, (list, tuple, np.ndarray)) else f"{x:.4g}"

        lines = [f"reference: {ref['kind']} q_d = offset + A sin(w t), offset {vals(ref['offset'])} "
                 f"({c['reference.offset']}), A {vals(ref['amplitude'])} ({c['reference.amplitude']}), "
                 f"w {vals(ref['frequency'])} rad/s"]
        fr = plant.get("friction")
        if fr:
            lines.append(f"friction: {fr['model']}, Coulomb {vals(fr['coulomb'])} ({c['plant.friction.coulomb']}), "
                         f"static {vals(fr['static'])} ({c['plant.friction.static']}), viscous "
                         f"{vals(fr['viscous'])} ({c['plant.friction.viscous']})")
        dz = plant.get("deadzone")
        if dz:
            lines.append(f"deadzone: right {vals(dz['right'])} ({c['plant.deadzone.right']}), left {vals(dz['left'])}")
        sat = plant.get("saturation")
        lines.append(f"saturation: {vals(sat['limit'])} ({c['plant.saturation.limit']})" if sat else
                     "saturation: none (the URDF gives no effort limit)")
        sensor = plant.get("sensor", {})
        lines.append(f"encoder: resolution {vals(sensor.get('resolution', 0.0))} "
                     f"({c['plant.sensor.resolution']}), velocity {sensor.get('velocity', 'true')}")
        arm = d["robot"].get("armature")
        if arm is not None:
            lines.append(f"armature: {vals(arm)} ({c['robot.armature']})")
        lines.append("gains: none written, so every controller takes gains scaled from the model")
        return lines + list(self.notes[3:])  # after the header's three lines (what the file is)

    def toml(self) -> str:
        """The preset as commented TOML (:func:`preset_toml` with these notes and comments)."""
        header = "\n".join(textwrap.fill(n, 100, subsequent_indent="  ") for n in self.notes)
        return preset_toml(self.data, header=header, comments=self.comments)


def default_preset(source: str | os.PathLike, lock_joints: Sequence[str] | None = None,
                   name: str | None = None) -> dict:
    """The data of a preset for any robot :func:`adaptive_rb.load_robot` takes, gains left to the model.

    Parameters
    ----------
    source : str or path
        An example-robot-data name (``"ur10"``), a URDF file path, or a shipped preset's
        name (its URDF is used, not its values). URDF text is refused: a preset names a file.
    lock_joints : sequence of str, optional
        Joints fixed at the reference posture. None: every joint whose name contains
        ``finger`` or ``gripper`` (case-insensitive) is locked; pass ``[]`` to lock none.
    name : str, optional
        The preset's name (default: the robot's name or the URDF file's stem).

    Returns
    -------
    dict
        ``name``, ``description``, ``robot``, ``plant``, ``reference``, ``simulation`` and empty
        ``controllers`` tables for pd, pid, adaptive and robust_adaptive.

    Notes
    -----
    The assumptions, per joint i (N·m and rad for revolute joints, N and m for prismatic):

    - Effort scale τ_i: the URDF effort limit; where it has none, the model's own scale
      2 max_q |G_i(q)| + 10 s⁻² · max_q M_ii(q) over 64 seeded postures in the joint range.
      Limits more than 1000× that scale on every joint (e.g. finger_edu's 1000 N·m) are taken
      as placeholders and the model scale is used for friction, deadzone and armature.
    - Position limits: the URDF's; a joint with lower ≥ upper (example-robot-data's
      double_pendulum writes 0, 0) is treated as unbounded.
    - Reference: sinusoids q_d = offset + A sin(ω t). ω_k = 0.5 (1 + 0.13 k) rad/s.
      A = min(10 % of the range, 0.3 rad or 0.05 m), reduced so that A ω ≤ 50 % of the
      velocity limit and offset ± A stays 10 % inside the limits. The offset is the first of
      mid-range (unbounded: the neutral value), example-robot-data's q0, and the neutral
      posture (each moved inside the limits) that keeps |G_i| ≤ 50 % of τ_i at 401 times over
      10 s and 256 seeded points of the box offset ± A; if none does, the one with the lowest
      max |G_i|/τ_i among those and 64 seeded postures. A robot whose best posture needs more
      than its effort limits is an error.
    - Torque budget: the whole torque the reference needs, max_t |RNEA_i(q_d, q̇_d, q̈_d)| (with
      the armature) + static + viscous friction + the deadzone's right width, stays within 80 %
      of τ_i (20 % is left to feedback). Above it, every frequency is multiplied by the largest
      k ∈ [0.1, 1] that meets it (inertia and Coriolis scale as k², viscous friction as k); if
      k = 0.1 is not enough, the amplitudes are lowered too. When the same postures at rest
      (gravity, static friction, deadzone) already exceed the budget, slowing cannot help:
      the reference is kept and the notes say so (talos_arm: URDF friction 1.5 N·m static on a
      3 N·m wrist).
    - Tracking rule: with the model-scaled gains (Γ = 0.3 m/T, Λ = 0.02/T,
      :mod:`adaptive_rb.scaling`) the sliding loop's slowest mode has rate r = 0.3 μ/T, μ =
      min_q λ_min(M(q)⁻¹ diag(m)) (:attr:`~adaptive_rb.scaling.ModelScale.mode_ratio`), and a
      sinusoid of frequency ω in that mode lags by e/A = ρ(ω) = ω² / (√(ω² + Λ²) √(ω² + r²))
      (M ë + (MΛ + Γ) ė + ΓΛ e = −M q̈_d with feedback alone). When ρ at the highest frequency
      exceeds 2 %, the frequencies are lowered until it does not (at most to 0.1 ω_k; below that
      the notes state that the robot is outside what per-joint control can track at 2 %). A
      strongly coupled chain is where this binds: a planar 30-link chain has μ = 3e-4
      (cond M ≈ 2800), r = 0.09/s.
    - Friction (Tustin): Coulomb = URDF ``<dynamics friction>`` where non-zero (Pinocchio's
      ``model.friction``; a zero reads as absent), else 1 % of τ_i; static = 1.5 × Coulomb;
      viscous = URDF ``<dynamics damping>`` where non-zero, else 0.5 % of τ_i per rad/s
      (5 % per m/s); Stribeck velocity 0.02 rad/s or 2 mm/s.
    - Deadzone: right 0.5 %, left −0.4 % of τ_i (asymmetric, like the shipped presets).
    - Saturation at the URDF effort limit; a joint without one (when others have one) at
      100 τ_i, i.e. effectively none; no saturation when no joint has a limit.
    - Encoder: 2π/2¹⁸ rad (18 bits a turn) or 1 µm, velocity by backward difference, no filter.
    - Armature (reflected rotor inertia), only when the model has none: τ_i · 1e-3 s², a drive
      that accelerates its own rotor at 1000 rad/s² (0.15 kg·m² for a 150 N·m joint, as the
      hand-written ur5 preset).
    - Simulation: 10 s, 1 kHz control, RK4, 2 s transient; the run starts on the reference: q0
      defaults to q_d(0), and v0 = q̇_d(0) = A ω is written (starting at rest is a velocity step
      that excites the slowest mode, which on a coupled chain decays at r, the tracking rule's
      rate: 11 s on the 30-link chain, longer than the run).
    """
    return derive_defaults(source, lock_joints, name).data


def preset_for_robot(source: str | os.PathLike, lock_joints: Sequence[str] | None = None):
    """The default preset of any robot (:func:`default_preset`), validated as a :class:`~adaptive_rb.presets.Preset`.

    Parameters
    ----------
    source : str or path
        An example-robot-data name or a URDF file path.
    lock_joints : sequence of str, optional
        None: finger and gripper joints are locked.
    """
    from .presets import _validated

    data = default_preset(source, lock_joints)
    return _validated(data["name"], Path(f"<default preset of {source}>"), data)


# ---------------------------------------------------------------------------- robot
def _resolve(source: str | os.PathLike) -> tuple[str, bool]:
    """(robot.source for the preset, whether it is an example-robot-data name)."""
    import example_robot_data as erd

    from .presets import load_preset, preset_names

    src = os.fspath(source)
    if "<robot" in src:
        raise ValueError("default_preset.source must be a URDF file path or an example-robot-data name; "
                         "got URDF text (a preset's robot.source names a file: write the text to a .urdf file)")
    if src in erd.ROBOTS and not os.path.exists(src):
        return src, True
    path = Path(src)
    if path.suffix in (".urdf", ".xml") or os.sep in src or path.exists():
        if not path.is_file():
            raise FileNotFoundError(f"URDF file {src!r} does not exist")
        return str(path.resolve()), False  # absolute: a preset reads a source with a separator as a URDF file
    if src in preset_names():
        inner = load_preset(src).robot_source()
        return inner, not os.path.isabs(inner)
    raise unknown_name("robot", src, preset_names() + sorted(erd.ROBOTS))


def _name_meaning(source, src: str, erd_name: bool) -> list[str]:
    """The note saying which robot a name that is also a shipped preset's meant (one name, one meaning said)."""
    from .presets import preset_names

    name = os.fspath(source)
    if name not in preset_names():
        return []
    if erd_name:
        return [f"{name!r} is also a shipped preset (robots/{name}.toml, what `adaptive-rb run {name}` runs, with "
                f"its own armature, plant, reference and gains); this file is derived from example-robot-data's "
                f"{name!r} model instead."]
    return [f"{name!r} is a shipped preset (robots/{name}.toml); this file is derived from its robot.source "
            f"{src!r}, not copied from it."]


def _auto_lock(names: Sequence[str]) -> list[str]:
    """Finger and gripper joints, unless they are all the robot has (finger_edu is one finger)."""
    auto = [j for j in names if "finger" in j.lower() or "gripper" in j.lower()]
    return auto if len(auto) < len(names) else []


def _load(source: str, erd_name: bool, lock: Sequence[str] | None) -> tuple[Robot, list[str], np.ndarray | None]:
    """The robot as the preset will build it, the locked joints, and example-robot-data's q0 on its joints."""
    if not erd_name:
        robot = load_robot(source, lock_joints=lock)
        auto = _auto_lock(robot.joint_names) if lock is None else list(lock)
        return (load_robot(source, lock_joints=auto) if auto and lock is None else robot), auto, None
    import example_robot_data as erd

    full = erd.load(source)  # the reference posture q0 and the joint names, before locking
    names = [full.model.names[i] for i in range(1, full.model.njoints)]
    locked = _auto_lock(names) if lock is None else list(lock)
    robot = load_example_robot(source, lock_joints=locked)
    try:
        idx = [full.model.joints[full.model.getJointId(j)].idx_q for j in robot.joint_names]
        q0 = np.asarray(full.q0, dtype=float)[idx]
    except Exception:  # joints that do not map one to one: no q0 candidate
        q0 = None
    return robot, locked, q0


def _prismatic(robot: Robot) -> np.ndarray:
    kinds = [robot.model.joints[i].shortname() for i in range(1, robot.model.njoints)]
    return np.array(["Prismatic" in k or k.startswith("JointModelP") for k in kinds])


# ---------------------------------------------------------------------- reference
def _sig(x, digits: int = 4):
    """Round to ``digits`` significant digits (plain floats, for readable TOML)."""
    return [float(f"{v:.{digits}g}") for v in np.asarray(x, dtype=float)]


def _compact(x) -> float | list[float]:
    """A per-joint list, or one scalar when every joint has the same value (presets broadcast it)."""
    values = _sig(x)
    return values[0] if len(set(values)) == 1 else values


def _floor_sig(x, digits: int = 3):
    """Round down to ``digits`` significant digits (amplitudes: a bound stays a bound)."""
    out = []
    for v in np.asarray(x, dtype=float):
        if v <= 0:
            out.append(0.0)
            continue
        scale = 10.0 ** (math.floor(math.log10(v)) - digits + 1)
        out.append(float(f"{math.floor(v / scale * (1 + 1e-12)) * scale:.{digits}g}"))
    return out


def _amplitude(offset, lo, hi, cap, omega, vmax):
    rng = np.where(np.isfinite(hi - lo), hi - lo, np.inf)
    amp = np.minimum(AMPLITUDE_FRACTION * rng, cap)
    amp = np.minimum(amp, SPEED_BUDGET * vmax / omega)
    room = np.minimum(offset - lo, hi - offset) / (1 + AMPLITUDE_FRACTION)  # stay 10 % inside the limits
    return np.array(_floor_sig(np.clip(np.minimum(amp, room), 0.0, None)))


def _inside(q, lo, hi, cap):
    """Move ``q`` so that q ± cap (at most a tenth of the range) fits 10 % inside the limits."""
    margin = (1 + AMPLITUDE_FRACTION) * np.minimum(cap, AMPLITUDE_FRACTION * np.where(np.isfinite(hi - lo),
                                                                                     hi - lo, np.inf))
    return np.clip(q, lo + margin, hi - margin)


def _box(offset, amp, omega, rng) -> np.ndarray:
    """Postures along the reference (401 times over the run) and 256 seeded points of offset ± A."""
    t = np.linspace(0.0, DURATION, 401)[:, None]
    along = offset + amp * np.sin(omega * t)
    return np.vstack([along, offset + amp * rng.uniform(-1, 1, (256, offset.size))])


# ---------------------------------------------------------------------- the preset
def derive_defaults(source: str | os.PathLike, lock_joints: Sequence[str] | None = None,
                    name: str | None = None) -> Defaults:
    """:func:`default_preset` with what was chosen and why (see its Notes for every rule)."""
    src, erd_name = _resolve(source)
    robot, locked, q0 = _load(src, erd_name, lock_joints)
    chose = _name_meaning(source, src, erd_name)
    n, prismatic = robot.nv, _prismatic(robot)
    unit, per_s = np.where(prismatic, "N", "N·m"), np.where(prismatic, "m/s", "rad/s")
    lim = robot.limits
    degenerate = lim.lower >= lim.upper
    lo, hi = np.where(degenerate, -np.inf, lim.lower), np.where(degenerate, np.inf, lim.upper)
    cap = np.where(prismatic, AMPLITUDE_CAP[1], AMPLITUDE_CAP[0])
    rng = np.random.default_rng(0)
    notes = [f"Default preset for {src!r} ({n} joints), written by adaptive_rb.defaults: every value is an",
             "assumption from the URDF (rules in adaptive_rb.defaults.default_preset); edit freely.",
             "No controller gains: pd, pid, adaptive and robust_adaptive take gains scaled from the model."]
    notes += chose
    if locked:
        notes.append(f"Locked {locked} ({'finger/gripper joints, by default' if lock_joints is None else 'as asked'}).")
    if degenerate.any():
        notes.append(f"Joints {_names(robot, degenerate)} have lower >= upper in the URDF: treated as unbounded.")

    # effort scale
    span = np.where(prismatic, 1.0, np.pi)  # sampled range of an unbounded joint, m or rad
    lo_s, hi_s = np.where(np.isfinite(lo), lo, -span), np.where(np.isfinite(hi), hi, span)
    samples = rng.uniform(lo_s, hi_s, (64, n))
    g_max = np.max([np.abs(robot.gravity(q)) for q in samples], axis=0)
    m_max = np.max([np.diag(robot.mass_matrix(q)) for q in samples], axis=0)
    model_scale = 2 * g_max + 10.0 * m_max
    has_limit = np.isfinite(lim.effort)
    effort = np.where(has_limit, lim.effort, model_scale)
    if has_limit.all() and np.all(lim.effort > PLACEHOLDER_RATIO * model_scale):
        notes.append(f"The URDF effort limits {_fmt(lim.effort)} exceed 1000x the model's own torque scale on "
                     f"every joint: taken as placeholders; friction, deadzone and armature use")
        notes.append(f"  2 max|G| + 10 s^-2 max M_ii = {_fmt(model_scale)} instead.")
        effort = model_scale
    elif not has_limit.all():
        notes.append(f"Joints {_names(robot, ~has_limit)} have no effort limit: effort scale 2 max|G| + "
                     f"10 s^-2 max M_ii = {_fmt(model_scale[~has_limit])}.")
    effort = np.array(_sig(effort))

    # reference posture
    omega = np.array(_sig(BASE_FREQUENCY * (1 + FREQUENCY_STEP * np.arange(n))))
    neutral = robot.neutral()
    mid = np.where(np.isfinite(lo) & np.isfinite(hi), (lo_s + hi_s) / 2, neutral)
    named = [("mid-range", mid)]
    if q0 is not None:
        named.append(("example-robot-data q0", q0))
    named.append(("neutral", neutral))
    sampled = [(f"sample {k}", q) for k, q in enumerate(rng.uniform(lo_s, hi_s, (64, n)))]
    box_rng = np.random.default_rng(1)
    scored = []
    for label, q in named + sampled:
        offset = np.array(_sig(_inside(q, lo, hi, cap)))
        amp = _amplitude(offset, lo, hi, cap, omega, lim.velocity)
        ratio = max(np.max(np.abs(robot.gravity(p)) / effort) for p in _box(offset, amp, omega, box_rng))
        scored.append((label, offset, amp, float(ratio)))
    passing = [s for s in scored[:len(named)] if s[3] <= GRAVITY_BUDGET]
    label, offset, amp, g_ratio = passing[0] if passing else min(scored, key=lambda s: s[3])
    tried = ", ".join(f"{s[0]} {s[3]:.2f}" for s in scored[:len(named)])
    notes.append(f"Reference centred at the {label} posture: max |G|/effort along it = {g_ratio:.2f} "
                 f"(budget {GRAVITY_BUDGET}; tried {tried}).")
    if g_ratio > GRAVITY_BUDGET:
        notes.append(f"No candidate met the {GRAVITY_BUDGET:.0%} gravity budget: the lowest was taken; check the "
                     f"posture (a seeded sample may be awkward) and the saturation margin.")
    if g_ratio > 1.0:
        raise ValueError(f"default_preset({src!r}): gravity exceeds the effort limits at every candidate posture "
                         f"(best: {label}, max |G|/effort = {g_ratio:.2f}); write the preset by hand")

    # plant
    urdf_friction, urdf_damping = np.array(robot.model.friction), np.array(robot.model.damping)
    coulomb = np.where(urdf_friction > 0, urdf_friction, 0.01 * effort)
    viscous = np.where(urdf_damping > 0, urdf_damping, np.where(prismatic, 0.05, 0.005) * effort)
    has_armature = np.any(robot.armature > 0)
    armature = robot.armature if has_armature else ARMATURE_TIME2 * effort
    friction = {"model": "tustin", "coulomb": _sig(coulomb), "static": _sig(1.5 * coulomb),
                "viscous": _sig(viscous), "stribeck_velocity": _compact(np.where(prismatic, 2e-3, 0.02))}
    deadzone = {"right": _sig(0.005 * effort), "left": _sig(-0.004 * effort)}
    plant: dict[str, Any] = {"friction": friction, "deadzone": deadzone}
    if has_limit.any():
        plant["saturation"] = {"limit": [float(x) for x in np.where(has_limit, lim.effort, 100 * effort)]}
    plant["sensor"] = {"resolution": _compact(np.where(prismatic, 1e-6, 2 * np.pi / 2 ** 18)),
                       "velocity": "difference"}

    data: dict[str, Any] = {
        "name": name or robot.name,
        "description": f"{src if erd_name else Path(src).name} with default plant and reference "
                       f"(adaptive_rb.defaults): {n} joints",
        "robot": {"source": src, "lock_joints": list(locked), "armature": _sig(armature)},
        "plant": plant,
        "reference": {"kind": "sinusoid", "offset": [float(x) for x in offset], "amplitude": [float(x) for x in amp],
                      "frequency": [float(x) for x in omega]},
        "simulation": {"duration": DURATION, "control_dt": 1e-3, "substeps": 1, "integrator": "rk4",
                       "transient": TRANSIENT},
        "controllers": {c: {} for c in DEFAULT_CONTROLLERS},
    }

    # the whole torque the reference needs, against the effort limits
    m = robot.model.copy()
    m.armature = np.array(data["robot"]["armature"])
    d = m.createData()
    t = np.linspace(0.0, DURATION, 401)[:, None]
    static, viscous, width = (np.array(friction["static"]), np.array(friction["viscous"]),
                              np.array(deadzone["right"]))

    def need(offset, amp, k):
        """max_t of the torque / effort along offset + amp sin(ω t) with q̇, q̈ scaled by k, k² (postures at ω)."""
        qs, vs, accs = (offset + amp * np.sin(omega * t), k * amp * omega * np.cos(omega * t),
                        -k * k * amp * omega ** 2 * np.sin(omega * t))
        return float(np.max([(np.abs(pin.rnea(m, d, q, v, a)) + static + viscous * np.abs(v) + width) / effort
                             for q, v, a in zip(qs, vs, accs)]))

    def largest(ok, lo, hi=1.0):
        """The largest x in [lo, hi] with ok(x) (ok monotone, decreasing in x); lo if none."""
        if ok(hi):
            return hi
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if ok(mid) else (lo, mid)
        return lo

    k_freq, k_amp = 1.0, 1.0
    first, rest = need(offset, amp, 1.0), need(offset, amp, 0.0)
    if first > TORQUE_BUDGET and rest > TORQUE_BUDGET:
        notes.append(f"The default reference needs {first:.2f} of the effort (budget {TORQUE_BUDGET}), but at rest on "
                     f"the same postures (gravity, static friction, deadzone) already {rest:.2f}: slowing it cannot "
                     f"help, the frequencies are kept; check the saturation margin.")
    elif first > TORQUE_BUDGET:
        k_freq = largest(lambda k: need(offset, amp, k) <= TORQUE_BUDGET, FREQUENCY_FLOOR)
        if need(offset, amp, k_freq) > TORQUE_BUDGET:
            k_amp = largest(lambda a: need(offset, a * amp, k_freq) <= TORQUE_BUDGET, 0.0)
        notes.append(f"The default reference needs {first:.2f} of the effort (budget {TORQUE_BUDGET}): frequencies "
                     f"x {k_freq:.3g}" + (f", amplitudes x {k_amp:.3g}" if k_amp < 1 else "") + ".")
    # the slowest mode of the model-scaled sliding loop against the reference's highest frequency
    from .reference import Sinusoid
    from .scaling import model_scale, slowest_mode_lag

    T = float(data["simulation"]["control_dt"])
    amp_k = np.array(_floor_sig(k_amp * amp)) if k_amp < 1 else amp
    scale = model_scale(Robot(m, robot.name), T, reference=Sinusoid(amp_k, k_freq * omega, offset=offset))
    rate = slowest_mode_lag(scale, 0.0)[1]

    def lag(k):
        return slowest_mode_lag(scale, k * float(np.max(omega)))[0]

    rho = lag(k_freq)
    if rho > TRACKING_BUDGET:
        k_track = largest(lambda k: lag(k) <= TRACKING_BUDGET, FREQUENCY_FLOOR * k_freq, k_freq)
        notes.append(f"The model-scaled loop's slowest mode (mu = {scale.mode_ratio:.3g}, rate {rate:.3g}/s) would "
                     f"lag the reference by {rho:.1%} of its amplitude (budget {TRACKING_BUDGET:.0%}): frequencies "
                     f"x {k_track / k_freq:.3g} more.")
        k_freq, rho = k_track, lag(k_track)
        if rho > TRACKING_BUDGET * (1 + 1e-9):
            notes.append(f"Outside what per-joint control can track: even at {FREQUENCY_FLOOR} of the frequencies "
                         f"the slowest mode lags by {rho:.1%} of the amplitude.")
    if k_freq < 1 or k_amp < 1:
        omega = np.array(_floor_sig(k_freq * omega, 4))
        amp = amp_k
        data["reference"]["amplitude"] = [float(x) for x in amp]
        data["reference"]["frequency"] = [float(x) for x in omega]
        rho = lag(1.0)  # at the written frequencies (ω now holds them)
    # start on the reference: q0 is the reference at t = 0 by default, v0 = q̇_d(0) = A ω (a velocity step at t = 0
    # excites the slowest mode, which on a coupled chain decays at r: 0.09/s on the 30-link chain)
    data["simulation"]["v0"] = _sig(amp * omega, 6)
    torque_ratio = need(offset, amp, 1.0)
    notes.append(f"Torque the reference needs (RNEA + static + viscous friction + deadzone) / effort: "
                 f"max {torque_ratio:.2f}; the slowest mode's predicted lag {rho:.2%} of the amplitude.")
    comments = _comments(robot, urdf_friction > 0, urdf_damping > 0, has_armature, has_limit, unit, per_s)
    return Defaults(data, notes, comments, label, g_ratio, torque_ratio, effort, k_freq, k_amp, rho)


def _names(robot: Robot, mask) -> list[str]:
    return [j for j, m in zip(robot.joint_names, mask) if m]


def _fmt(x) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in np.asarray(x, dtype=float)) + "]"


def _which(robot: Robot, mask, yes: str, no: str) -> str:
    if mask.all():
        return yes
    if not mask.any():
        return no
    return f"{yes} on {_names(robot, mask)}, else {no}"


def _comments(robot, friction_urdf, damping_urdf, has_armature, has_limit, unit, per_s) -> dict[str, str]:
    u = "N·m" if set(unit) == {"N·m"} else "N·m or N"
    return {
        "robot.source": "example-robot-data name or URDF path (relative to this file, or absolute)",
        "robot.lock_joints": "fixed at the reference posture; finger/gripper joints by default",
        "robot.armature": ("the model's own" if has_armature else
                           "reflected rotor inertia = effort scale x 1e-3 s^2 (none in the URDF), kg·m² or kg"),
        "plant.friction.coulomb": _which(robot, friction_urdf, "URDF <dynamics friction>", "1 % of the effort")
                                  + f", {u}",
        "plant.friction.static": "1.5 x Coulomb (stick-slip)",
        "plant.friction.viscous": _which(robot, damping_urdf, "URDF <dynamics damping>",
                                         "0.5 % of the effort per rad/s (5 % per m/s)"),
        "plant.friction.stribeck_velocity": "0.02 rad/s (2 mm/s prismatic)",
        "plant.deadzone.right": f"0.5 % of the effort, {u}",
        "plant.deadzone.left": f"-0.4 % of the effort (asymmetric), {u}",
        "plant.saturation.limit": _which(robot, has_limit, "the URDF effort limit",
                                         "100 x the effort scale (the URDF gives none)") + f", {u}",
        "plant.sensor.resolution": "encoder: 2 pi / 2^18 rad (18 bits a turn), 1 µm prismatic",
        "plant.sensor.velocity": "backward difference of the counts, unfiltered",
        "reference.offset": "the posture named in the header, moved inside the limits",
        "reference.amplitude": "min(10 % of the range, 0.3 rad | 0.05 m), A w <= 50 % of the velocity limit",
        "reference.frequency": "w_k = 0.5 (1 + 0.13 k) rad/s, staggered across joints",
        "simulation.transient": "s excluded from the metrics; q0 defaults to the reference at t = 0",
        "simulation.v0": "the reference's velocity at t = 0 (the run starts on the reference)",
        "controllers": "no gains: each controller takes gains scaled from the model; a key you add replaces "
                       "that gain alone, the others stay scaled (a term's in its own table: "
                       "[controllers.robust_adaptive.funnel] final = ...)",
    }


def relative_source(source: str, preset_path: str | os.PathLike) -> str:
    """``robot.source`` as the preset file at ``preset_path`` should write it: a URDF path relative to the
    file's folder (so the two move together), an example-robot-data name unchanged; absolute when no
    relative path exists (another drive)."""
    if not os.path.isabs(source):
        return source
    try:
        return Path(os.path.relpath(source, Path(preset_path).resolve().parent)).as_posix()
    except ValueError:  # Windows: a different drive
        return source


def override_hint(preset) -> str:
    """The comment above a default preset's ``[controllers]``: how to override a gain, with an example value
    derived from the robot's own scale (the model-scaled funnel width ε_∞ of robust_adaptive, halved)."""
    base = ("no gains: each controller takes gains scaled from the model; a key you add replaces that gain "
            "alone, the others stay scaled")
    try:
        eps = np.asarray(preset.build_controller("robust_adaptive").gains_in_use["funnel_final"], dtype=float)
    except (KeyError, ValueError, AttributeError):
        return base
    example = "[" + ", ".join(f"{v:.3g}" for v in 0.5 * eps) + "]"
    return (f"{base} (a term's in its own table: [controllers.robust_adaptive.funnel] final = {example} halves "
            f"the model's funnel width ε_∞, m/s or rad/s)")


# --------------------------------------------------------------------------- TOML
_BARE = re.compile(r"[A-Za-z0-9_-]+")
_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


def preset_toml(data: dict, header: str = "", comments: dict[str, str] | None = None) -> str:
    """TOML text of a preset that parses back (``tomllib.loads``) to exactly ``data``, except that
    the gains of a term in a ``[controllers.NAME]`` table are written in its term table
    (``funnel_final`` as ``final`` of ``[controllers.NAME.funnel]``,
    :func:`adaptive_rb.presets.nest_gains`): the same gains once the preset loads.

    Parameters
    ----------
    data : dict
        Nested tables of str, int, float, bool and lists of them (NaN is refused: it would not
        compare equal after the round trip).
    header : str
        Lines written as comments at the top.
    comments : dict, optional
        Dotted key (``"plant.friction.coulomb"``) → comment written above that key; a key of
        :data:`adaptive_rb.presets.SCHEMA` without one gets the schema's description. A gain's
        comment may name it flat (``"controllers.NAME.funnel_final"``) or nested.

    Returns
    -------
    str
    """
    from .presets import SCHEMA, nest_gains

    comments = comments or {}
    done: set[str] = set()  # top-level tables whose own comment is written
    lines = [f"# {line}".rstrip() for line in header.splitlines()]

    def describe(path: tuple[str, ...]) -> str | None:
        key = ".".join(path)
        if key in comments:
            return comments[key]
        if len(path) == 4 and path[0] == "controllers" and f"{'.'.join(path[:2])}.{path[2]}_{path[3]}" in comments:
            return comments[f"{'.'.join(path[:2])}.{path[2]}_{path[3]}"]
        spec: Any = SCHEMA
        for p in path:
            if not isinstance(spec, dict) or p not in spec:
                return None
            spec = spec[p]
        return spec[1] if isinstance(spec, tuple) else None

    def table(path: tuple[str, ...], tab: dict) -> None:
        if len(path) == 2 and path[0] == "controllers":
            tab = nest_gains(tab, path[1])
        scalars = {k: v for k, v in tab.items() if not isinstance(v, dict)}
        subs = {k: v for k, v in tab.items() if isinstance(v, dict)}
        if path and (scalars or not subs):
            lines.append("")
            note = comments.get(".".join(path))
            if path[0] not in done and len(path) > 1 and comments.get(path[0]):
                note = comments[path[0]] + (f"; {note}" if note else "")
            done.add(path[0])
            if note:
                lines.append(f"# {note}")
            lines.append("[" + ".".join(_key(p) for p in path) + "]")
        for k, v in scalars.items():
            note = describe(path + (k,))
            lines.append(f"{_key(k)} = {_value(v, '.'.join(path + (k,)))}" + (f"  # {note}" if note else ""))
        for k, v in subs.items():
            table(path + (k,), v)

    if not isinstance(data, dict):
        raise TypeError(f"preset_toml.data must be a dict of tables; got {type(data).__name__}")
    table((), data)
    return "\n".join(lines).lstrip("\n") + "\n"


def _key(k: str) -> str:
    if not isinstance(k, str):
        raise TypeError(f"preset_toml: table keys must be strings; got {k!r}")
    return k if _BARE.fullmatch(k) else _string(k)


def _string(s: str) -> str:
    return '"' + "".join(_ESCAPES.get(c) or (f"\\u{ord(c):04x}" if ord(c) < 0x20 or ord(c) == 0x7F else c)
                         for c in s) + '"'


def _value(v: Any, where: str) -> str:
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            raise ValueError(f"preset_toml: {where} is NaN, which TOML cannot round-trip")
        return repr(v)  # shortest round-trip form; 'inf', '-inf' and '1e-05' are valid TOML
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (list, tuple, np.ndarray)):
        items = list(v)
        if any(isinstance(x, dict) for x in items):
            raise TypeError(f"preset_toml: {where} is a list of tables, which presets do not use")
        return "[" + ", ".join(_value(x, f"{where}[{i}]") for i, x in enumerate(items)) + "]"
    raise TypeError(f"preset_toml: {where} has unsupported type {type(v).__name__}: {v!r}")
