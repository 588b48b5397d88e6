"""The preset's schema and its checks: every key a ``robots/*.toml`` file may hold (:data:`SCHEMA`, tabled in
docs/presets.md), the type and length checks of the tables, ``--set KEY=VALUE`` parsing, the
re-keying of a builder's error to the preset file and its TOML key, and the value checks that need the
built robot (the simulation settings) or build the controllers once.

:mod:`adaptive_rb.presets` runs these when a preset loads and re-exports the public names.
"""
from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from ._toml import tomllib

from ._limits import MAX_SUBSTEPS, check_count, check_memory, check_run
from ._preset_gains import _written
from ._validate import has_bool, unknown_name
from .model import Robot

__all__ = ["SCHEMA", "parse_override"]

# kind: "vec" per joint (n,), "mat" per joint (n, k), "float", "int", "str", "strlist"
SCHEMA: dict[str, Any] = {
    "name": ("str", "preset name (defaults to the file name)"),
    "description": ("str", "one line shown by `adaptive-rb robots`"),
    "robot": {
        "source": ("str", "URDF path (relative to the preset, or a file in urdf/) or an example-robot-data name"),
        "lock_joints": ("strlist", "joints fixed at the reference posture (e.g. grippers)"),
        "armature": ("vec", "reflected rotor inertia per joint, kg or kg·m²"),
    },
    "plant": {
        "friction": {
            "model": ("str", "'tustin' (stick-slip), 'lugre' or 'none'"),
            "coulomb": ("vec", "F_c, N or N·m"),
            "static": ("vec", "F_s ≥ F_c, N or N·m"),
            "viscous": ("vec", "F_v, N·s/m or N·m·s/rad"),
            "stribeck_velocity": ("vec", "v_s, m/s or rad/s"),
            "stiffness": ("vec", "LuGre σ_0, N/m or N·m/rad"),
            "damping": ("vec", "LuGre σ_1, N·s/m or N·m·s/rad"),
        },
        "deadzone": {
            "right": ("vec", "d_r ≥ 0, N or N·m"),
            "left": ("vec", "d_l ≤ 0, N or N·m"),
            "slope_right": ("vec", "m_r > 0 (default 1)"),
            "slope_left": ("vec", "m_l > 0 (default 1)"),
        },
        "saturation": {"limit": ("vec", "|u| ≤ limit, N or N·m")},
        "stops": {"restitution": ("float", "hard stops at the URDF position limits (off without this table): "
                                           "e in [0, 1], 0 inelastic; needs plant.friction.model = 'none'")},
        "payload": {  # in the plant only: the controllers get the robot without it
            "mass": ("float", "payload mass, kg"),
            "com": ("vec3", "centre of mass in payload.frame, m"),
            "inertia": ("vec6", "[Ixx, Ixy, Iyy, Ixz, Iyz, Izz] about the centre of mass, kg·m² (default: a point)"),
            "frame": ("str", "frame it is attached to (default: the last joint's)"),
        },
        "delay": {"time": ("vec", "input delay d >= 0, s: whole control periods plus a fraction (computation, "
                                  "amplifier)")},
        "current_loop": {"bandwidth": ("vec", "first-order current/torque loop f_c > 0, Hz (inf: ideal)")},
        "transmission": {  # two-mass drive: the armature moves to the motor side, friction acts there
            "stiffness": ("vec", "k > 0 between motor and load, N/m or N·m/rad (reflected)"),
            "damping": ("vec", "c >= 0, N·s/m or N·m·s/rad"),
            "motor_inertia": ("vec", "J_m > 0, kg or kg·m² (default: robot.armature)"),
            "backlash": ("vec", "b >= 0, total dead band of the deflection, m or rad"),
            "encoder": ("str", "'motor' (default) or 'load': the side the sensor reads"),
        },
        "sensor": {
            "resolution": ("vec", "encoder count, m or rad"),
            "position_noise": ("vec", "σ of Gaussian position noise, m or rad"),
            "velocity_noise": ("vec", "σ of Gaussian velocity noise, m/s or rad/s"),
            "velocity": ("str", "'true' or 'difference' (backward difference of the measured q)"),
            "velocity_cutoff": ("float", "low-pass on the differenced velocity, rad/s"),
            "seed": ("int", "noise seed"),
        },
        "disturbance": {
            "constant": ("vec", "N or N·m"),
            "amplitude": ("vec", "sinusoid amplitude, N or N·m"),
            "frequency": ("vec", "sinusoid frequency, rad/s"),
            "phase": ("vec", "rad"),
            "step": ("vec", "step size, N or N·m"),
            "step_time": ("vec", "s"),
        },
    },
    "reference": {
        "kind": ("str", "'sinusoid', 'minimum_jerk', 'multisine', 'hold' or 'trapezoid'"),
        "amplitude": ("vec", "sinusoid: m or rad; trapezoid: half the stroke, m or rad"),
        "frequency": ("vec", "sinusoid: rad/s"),
        "phase": ("vec", "sinusoid: rad"),
        "offset": ("vec", "sinusoid / multisine / trapezoid: m or rad"),
        "speed": ("vec", "trapezoid: cruise speed, m/s or rad/s"),
        "acceleration": ("vec", "trapezoid: m/s² or rad/s²"),
        "dwell": ("vec", "trapezoid: s at each end of the stroke"),
        "start": ("vec", "minimum_jerk: m or rad"),
        "goal": ("vec", "minimum_jerk / hold: m or rad"),
        "move_duration": ("float", "minimum_jerk: s"),
        "amplitudes": ("mat", "multisine: (n, k), m or rad"),
        "frequencies": ("mat", "multisine: (n, k), rad/s"),
        "phases": ("mat", "multisine: (n, k), rad"),
    },
    "simulation": {
        "duration": ("float", "s"),
        "control_dt": ("float", "control period T, s"),
        "substeps": ("int", "plant steps per control period"),
        "integrator": ("str", "'rk4' or 'euler' (semi-implicit)"),
        "transient": ("float", "s excluded from RMS and maximum error"),
        "q0": ("vec", "initial position (default: the reference at t = 0)"),
        "v0": ("vec", "initial velocity (default: 0)"),
    },
    "controllers": ("table", "[controllers.NAME] gains per controller; keys are the controller's parameters, "
                             "a term's gains also as [controllers.NAME.TERM] tables (funnel_final: [..funnel] final)"),
}


def _check_table(where: str, table: dict, schema: dict, n: int | None) -> None:
    for key, value in table.items():
        if key not in schema:
            raise unknown_name(f"key in {where or 'the preset'}:", key, schema)
        spec = schema[key]
        path = f"{where}.{key}" if where else key
        if isinstance(spec, dict):
            if not isinstance(value, dict):
                raise ValueError(f"{path} must be a table; got {value!r}")
            _check_table(path, value, spec, n)
            continue
        kind = spec[0]
        if kind == "table":
            if not isinstance(value, dict) or not all(isinstance(v, dict) for v in value.values()):
                raise ValueError(f"{path} must hold [controllers.NAME] tables; got {value!r}")
        elif kind == "str" and not isinstance(value, str):
            raise ValueError(f"{path} must be a string; got {value!r}")
        elif kind == "strlist" and not (isinstance(value, list) and all(isinstance(v, str) for v in value)):
            raise ValueError(f"{path} must be a list of strings; got {value!r}")
        elif kind == "int" and not (isinstance(value, int) and not isinstance(value, bool)):
            raise ValueError(f"{path} must be an integer; got {value!r}")
        elif kind == "float" and not (isinstance(value, (int, float)) and not isinstance(value, bool)
                                      and math.isfinite(value)):
            raise ValueError(f"{path} must be a finite number; got {value!r}")
        elif kind in ("vec", "mat"):
            _check_array(path, value, n, kind)
        elif kind in ("vec3", "vec6"):  # the shape is the builder's (with_payload) to check
            _check_array(path, value, None, kind)
        elif kind not in ("table", "str", "strlist", "int", "float"):  # an allow-list: a new kind must be handled
            raise TypeError(f"SCHEMA kind {kind!r} of {path} has no check")


def _check_array(path: str, value, n: int | None, kind: str) -> None:
    if has_bool(value):
        raise ValueError(f"{path} must be numeric, not a bool (true/false); got {value!r}")
    if isinstance(value, str) or (isinstance(value, list) and any(isinstance(v, (str, dict)) for v in value)):
        raise ValueError(f"{path} must be a number or a list of numbers; got {value!r}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{path} must be numeric; got {value!r}") from None
    if np.any(np.isnan(arr)):
        raise ValueError(f"{path} must not be NaN; got {value!r}")
    if n is None or arr.ndim == 0:
        return
    if kind == "vec" and arr.shape != (n,):
        raise ValueError(f"{path} must have {n} entries (one per joint) or be a scalar; got shape {arr.shape}")
    if kind == "mat" and (arr.ndim != 2 or arr.shape[0] != n):
        raise ValueError(f"{path} must have shape ({n}, k), one row per joint; got shape {arr.shape}")


def parse_override(text: str) -> tuple[str, Any]:
    """``"plant.friction.coulomb=[12, 8]"`` → (key path, value); the value is a TOML literal."""
    if "=" not in text:
        raise ValueError(f"--set expects KEY=VALUE (e.g. plant.friction.coulomb=[12,8]); got {text!r}")
    key, raw = text.split("=", 1)
    key = key.strip()
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # a bare word: take it as a string (e.g. integrator=euler)
    return key, value


#: Where the classes a preset builds take their parameters from: errors raised by
#: ``Class.param`` are reported as the TOML key ``section.param`` of the preset.
_SECTIONS = {"TustinFriction": "plant.friction", "LuGreFriction": "plant.friction", "Deadzone": "plant.deadzone",
             "Saturation": "plant.saturation", "Sensor": "plant.sensor", "Disturbance": "plant.disturbance",
             "InputDelay": "plant.delay", "CurrentLoop": "plant.current_loop", "Transmission": "plant.transmission",
             "Sinusoid": "reference", "MultiSine": "reference", "MinimumJerk": "reference", "Hold": "reference",
             "Trapezoid": "reference"}
_RENAMED = {"MinimumJerk.duration": "move_duration", "Hold.position": "goal"}
_OWNER = re.compile(r"\b([A-Z][A-Za-z]+)\.([a-z_]+)\b")

#: A log holds about this many float64 per joint and step (the 11 logged arrays and the diagnostics).
_LOG_FLOATS_PER_JOINT = 40


class _owned_by:
    """Re-raise a ValueError from building the preset's objects with the preset file and its TOML key."""

    def __init__(self, path: Path, keys: dict[str, str] | None = None):
        self.path, self.keys = path, keys or {}

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if kind is None or not issubclass(kind, (ValueError, TypeError)) or str(exc).startswith("preset "):
            return False

        def key(m):
            cls, param = m.group(1), m.group(2)
            if cls in _SECTIONS:
                return f"{_SECTIONS[cls]}.{_RENAMED.get(f'{cls}.{param}', param)}"
            return self.keys.get(param, m.group(0))

        raise ValueError(f"preset {str(self.path)!r}: {_OWNER.sub(key, str(exc))}") from None


def _check_simulation(p, robot: Robot) -> None:
    """The simulation settings' values of preset ``p`` (a :class:`~adaptive_rb.presets.Preset`; types and lengths
    are checked by the schema)."""
    from .plant.integrators import INTEGRATORS

    where = f"preset {str(p.path)!r}: simulation"
    sim = p.simulation
    dt, duration, transient = sim["control_dt"], sim["duration"], sim["transient"]
    if not dt > 0:
        raise ValueError(f"{where}.control_dt must be > 0 s; got {dt!r}")
    if not duration >= dt:
        raise ValueError(f"{where}.duration must be at least one control period ({dt:g} s); got {duration!r}")
    if not 0 <= transient < duration:
        raise ValueError(f"{where}.transient must be >= 0 and shorter than simulation.duration ({duration:g} s), "
                         f"or no sample is left for the metrics; got {transient!r}")
    substeps = check_count(f"{where}.substeps", sim["substeps"], MAX_SUBSTEPS,
                           why="plant steps per control period")
    if sim["integrator"] not in INTEGRATORS:
        raise ValueError(f"{where}.integrator must be one of {sorted(INTEGRATORS)}; got {sim['integrator']!r}")
    ratio = duration / dt
    if math.isfinite(ratio):  # the memory first: it is the bound a long run meets on this machine
        check_memory(f"{where}.duration = {duration:g} s at control_dt = {dt:g} s is {ratio:.6g} steps; the log",
                     ratio * robot.nv * _LOG_FLOATS_PER_JOINT * 8.0, "Shorten the run or lengthen control_dt")
    check_run(where, duration, dt, substeps)
    delay = p.section("plant", "delay").get("time")
    if delay is not None and np.any(np.asarray(delay, float) >= duration):  # the command would never arrive
        raise ValueError(f"preset {str(p.path)!r}: plant.delay.time must be shorter than simulation.duration "
                         f"({duration:g} s), or no command reaches the plant within the run; got {delay!r}")
    ref = p.section("reference")
    omega = ref.get("frequencies" if ref.get("kind") == "multisine" else "frequency")
    if omega is not None and np.any(np.asarray(omega, float) >= math.pi / dt):  # aliased: the loop sees another signal
        key = "reference.frequencies" if ref.get("kind") == "multisine" else "reference.frequency"
        raise ValueError(f"preset {str(p.path)!r}: {key} must be below the control loop's Nyquist rate π / "
                         f"control_dt = {math.pi / dt:.6g} rad/s, or the sampled loop sees another signal; got "
                         f"{omega!r}")
    bandwidth = p.section("plant", "current_loop").get("bandwidth")
    if bandwidth is not None:  # a loop slower than the run never passes the command: not a current loop
        f_c = np.broadcast_to(np.asarray(bandwidth, float), (robot.nv,))
        floor = 1.0 / (2.0 * math.pi * duration)
        slow = np.flatnonzero(f_c < floor)
        if slow.size:
            j = int(slow[0])
            raise ValueError(f"preset {str(p.path)!r}: plant.current_loop.bandwidth = {f_c[j]:g} Hz at joint "
                             f"{robot.joint_names[j]!r} has a time constant 1/(2π f_c) longer than "
                             f"simulation.duration ({duration:g} s): the command would not reach the joint within "
                             f"the run. It must be >= 1/(2π duration) = {floor:.3g} Hz (inf: an ideal loop; no "
                             f"[plant.current_loop] table: ideal on every joint)")
    lo, hi = robot.limits.lower, robot.limits.upper
    q0 = sim.get("q0")
    q_start = p.build_reference()(0.0).q if q0 is None else np.broadcast_to(np.asarray(q0, float), (robot.nv,))
    what = "simulation.q0" if q0 is not None else "the reference at t = 0 (the initial position)"
    for j in range(robot.nv):
        if not lo[j] - 1e-9 <= q_start[j] <= hi[j] + 1e-9:
            raise ValueError(f"preset {str(p.path)!r}: {what} puts joint {robot.joint_names[j]!r} at "
                             f"{q_start[j]:.6g}, outside its URDF limits [{lo[j]:.6g}, {hi[j]:.6g}]")


def _check_controllers(p, plant) -> None:
    """Build every controller of preset ``p`` (a :class:`~adaptive_rb.presets.Preset`) once, so a bad gain is
    refused at load with its key."""
    from .controllers import make_controller

    for cname in p.controller_names:
        gains = p.gains(cname)
        try:
            p.build_controller(cname, plant=plant)
        except (ValueError, TypeError) as exc:
            for key, value in gains.items():  # find the gain that is invalid on its own
                try:
                    make_controller(cname, p.n_joints, p.simulation["control_dt"], robot=plant.robot,
                                    plant_truth=plant, **{key: value})
                except (ValueError, TypeError) as alone:
                    raise ValueError(f"preset {str(p.path)!r}: {_written(p.section('controllers'), cname, key)} = "
                                     f"{value!r} is invalid: {alone}") from None
            raise ValueError(f"preset {str(p.path)!r}: the gains of [controllers.{cname}] do not fit together: "
                             f"{exc}") from None
