"""Robot presets: TOML files in ``robots/`` naming a URDF, the plant's true
nonlinearities, the reference, the simulation settings and gains per controller.

The schema is :data:`SCHEMA` (tabled in docs/presets.md). Per-joint values are arrays of
length n (a scalar broadcasts); unknown keys and wrong lengths are errors that
name the file, the key and the rule.

A ``[controllers.NAME]`` table holds the controller's gain keys
(:func:`adaptive_rb.controllers.controller_parameters`), and each term's gains may
be written in a table of their own, one per term (:func:`term_tables`: ``bound``,
``deadzone``, ``finite_time``, ``friction``, ``funnel``), the term's prefix dropped::

    [controllers.robust_adaptive]
    extends = "adaptive"          # adaptive's gains, then these, key by key
    slope = 10.0

    [controllers.robust_adaptive.funnel]
    final = 1.0e-3                # funnel_final, ε_∞
    decay_rate = 5.0              # funnel_decay_rate, a

The term tables are mapped to the flat keys when the preset loads (:func:`term_keys`;
:meth:`Preset.gains` returns flat keys). A gain given both ways in one table, or a key
that the term does not have, is refused naming the file and the dotted key. ``extends``
merges key by key, so a child's ``[..funnel] final`` replaces ``funnel_final`` only.
``--set controllers.robust_adaptive.funnel.final=0.002`` (or the flat
``...robust_adaptive.funnel_final=0.002``) replaces the gain in whichever form the
table wrote it. Keys without a term's prefix (``slope``, ``sign``, ``stribeck_velocity``)
and the dimensionless knobs (``funnel_gain_ratio``) stay in ``[controllers.NAME]``.
"""
from __future__ import annotations

import copy
import functools
import json
import math
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from ._limits import MAX_SUBSTEPS, check_count, check_memory, check_run
from ._validate import has_bool, unknown_name
from .model import Robot, data_dir, load_example_robot
from .model import load_robot as _load_model

__all__ = ["Preset", "load_preset", "load_robot", "preset_names", "is_preset", "SCHEMA", "parse_override",
           "term_tables", "term_keys", "nest_gains"]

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


# ------------------------------------------------------------------ term tables
@functools.lru_cache(maxsize=1)
def term_tables() -> tuple[str, ...]:
    """The term tables a ``[controllers.NAME]`` table may hold, derived from the gain names.

    A term is the longest ``_``-separated prefix shared by two or more SI gain keys of the
    built-in controllers that start with the same word: ``bound``, ``deadzone``, ``finite_time``,
    ``friction``, ``funnel`` (``funnel_final`` is ``final`` of ``[controllers.NAME.funnel]``).
    Keys that start with no term's prefix (``slope``, ``sign``, ``stribeck_velocity``, the
    dimensionless knobs such as ``funnel_gain_ratio``) stay in ``[controllers.NAME]``.

    Returns
    -------
    tuple of str
        Sorted term names.
    """
    from .controllers import CONTROLLER_NAMES, controller_defaults

    groups: dict[str, set[tuple[str, ...]]] = {}
    for name in CONTROLLER_NAMES:
        for key in controller_defaults(name):
            words = tuple(key.split("_"))
            groups.setdefault(words[0], set()).add(words)
    terms = set()
    for members in groups.values():
        if len(members) < 2:
            continue
        size = 1  # the longest common prefix that leaves every member a non-empty rest
        while (all(len(m) > size + 1 for m in members)
               and len({m[size] for m in members}) == 1):
            size += 1
        if all(len(m) > size for m in members):
            terms.add("_".join(next(iter(members))[:size]))
    return tuple(sorted(terms))


def term_keys(controller: str) -> dict[str, dict[str, str]]:
    """The term tables of ``controller``: term -> {key in the term table: the flat gain key}.

    ``term_keys("robust_adaptive")["funnel"]["final"] == "funnel_final"``. Only the SI gain
    keys of the controller (:func:`adaptive_rb.controllers.controller_defaults`) are mapped;
    a term with none of them is absent.
    """
    from .controllers import controller_defaults

    out: dict[str, dict[str, str]] = {}
    for key in controller_defaults(controller):
        for term in term_tables():
            if key.startswith(term + "_"):
                out.setdefault(term, {})[key[len(term) + 1:]] = key
    return out


def nest_gains(table: dict, controller: str | None = None) -> dict:
    """A flat ``[controllers.NAME]`` table with every gain of a term moved into its term table.

    The inverse of the mapping at load: ``{"slope": 10, "funnel_final": 1e-3}`` ->
    ``{"slope": 10, "funnel": {"final": 1e-3}}``. Only the keys of :func:`term_keys` move (of
    ``controller``; without it, or for a controller that cannot be resolved, of any built-in
    controller): knobs such as ``funnel_gain_ratio`` stay. Keys already in term tables stay there.
    """
    from .controllers import CONTROLLER_NAMES

    names = CONTROLLER_NAMES
    if controller is not None:
        try:
            term_keys(controller)
            names = (controller,)
        except (ValueError, ImportError, AttributeError):
            pass
    place = {flat: (term, key) for name in names for term, keys in term_keys(name).items()
             for key, flat in keys.items()}
    out: dict[str, Any] = {}
    nested: dict[str, dict] = {}
    for key, value in table.items():
        if isinstance(value, dict):
            nested.setdefault(key, {}).update(value)
        elif key in place:
            nested.setdefault(place[key][0], {})[place[key][1]] = value
        else:
            out[key] = value
    return {**out, **nested}


def _flattened(cname: str, table: dict, path) -> dict:
    """``[controllers.NAME]`` with its term tables written as flat gain keys (``funnel.final`` -> ``funnel_final``).

    Raises
    ------
    ValueError
        An unknown term or key (naming the file and the full dotted key, and the valid ones), or a
        gain given both in a term table and flat.
    """
    where = f"preset {str(path)!r}"
    flat = {key: value for key, value in table.items() if not isinstance(value, dict)}
    if len(flat) == len(table):
        return flat
    terms = term_keys(cname)
    for term, sub in table.items():
        if not isinstance(sub, dict):
            continue
        if term not in terms:
            from .controllers import controller_parameters

            if term in controller_parameters(cname):  # a user controller's gain that takes a table
                flat[term] = sub
                continue
            raise ValueError(f"{where}: " + str(unknown_name(f"term table of {cname!r}:", f"controllers.{cname}.{term}",
                                                             [f"controllers.{cname}.{t}" for t in terms])))
        for key, value in sub.items():
            dotted = f"controllers.{cname}.{term}.{key}"
            if key not in terms[term]:
                valid = [f"controllers.{cname}.{term}.{k}" for k in terms[term]]
                raise ValueError(f"{where}: {unknown_name('key', dotted, valid)} (the model-scaling knobs and "
                                 f"the keys without a term's prefix stay in [controllers.{cname}])")
            if isinstance(value, dict):
                raise ValueError(f"{where}: {dotted} must be a value, not a table; got {value!r}")
            name = terms[term][key]
            if name in table:
                raise ValueError(f"{where}: {dotted} and controllers.{cname}.{name} are the same gain, given "
                                 f"twice; keep one of them")
            flat[name] = value
    return flat


def _written(ctrls: dict, cname: str, key: str) -> str:
    """The dotted key where gain ``key`` of ``[controllers.cname]`` is written (following ``extends``)."""
    seen = set()
    name = cname
    while name in ctrls and name not in seen:
        seen.add(name)
        table = ctrls[name]
        if key in table:
            return f"controllers.{name}.{key}"
        for term in term_tables():
            if key.startswith(term + "_") and isinstance(table.get(term), dict) \
                    and key[len(term) + 1:] in table[term]:
                return f"controllers.{name}.{term}.{key[len(term) + 1:]}"
        name = table.get("extends")
    return f"controllers.{cname}.{key}"


def _extended(ctrls: dict, name: str, path="the preset", seen: tuple = ()) -> dict:
    """``[controllers.NAME]`` with its term tables flattened and ``extends`` resolved (a chain of tables,
    the later keys winning, key by key: a child's ``[..funnel] final`` overrides only ``funnel_final``)."""
    table = _flattened(name, ctrls[name], path) if name in ctrls else {}
    base = table.pop("extends", None)
    if base is None:
        return table
    if not isinstance(base, str) or base not in ctrls:
        raise ValueError(f"controllers.{name}.extends must name another [controllers.NAME] table of the preset "
                         f"(one of {sorted(k for k in ctrls if k != name)}); got {base!r}")
    if base in seen + (name,):
        raise ValueError(f"controllers.{name}.extends = {base!r} makes a cycle: "
                         f"{' -> '.join(seen + (name, base))}")
    return {**_extended(ctrls, base, path, seen + (name,)), **table}


#: Controllers whose gains, when a preset has no table for them, come from another controller's table.
GAINS_FROM = {"adaptive_gain_matched": "robust_adaptive"}


def preset_names() -> list[str]:
    """Names of the presets shipped in ``robots/``."""
    return sorted(p.stem for p in data_dir("robots").glob("*.toml"))


def _resolve_path(name_or_path: str | Path) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise FileNotFoundError(f"preset file {str(p)!r} does not exist")
        return p
    names = preset_names()
    if str(name_or_path) not in names:
        raise unknown_name("preset", str(name_or_path), names)
    return data_dir("robots") / f"{name_or_path}.toml"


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


@dataclass
class Preset:
    """A validated preset.

    Attributes
    ----------
    name : str
    path : Path
    data : dict
        The TOML tables (after overrides).
    n_joints : int
    """

    name: str
    path: Path
    data: dict
    n_joints: int
    _robot: Robot | None = field(default=None, repr=False)

    # ------------------------------------------------------------- sections
    def section(self, *keys: str) -> dict:
        d = self.data
        for k in keys:
            d = d.get(k, {})
        return d

    @property
    def description(self) -> str:
        return self.data.get("description", "")

    @property
    def simulation(self) -> dict:
        sim = {"duration": 10.0, "control_dt": 1e-3, "substeps": 1, "integrator": "rk4", "transient": 0.0}
        sim.update(self.section("simulation"))
        return sim

    @property
    def controller_names(self) -> list[str]:
        return list(self.section("controllers"))

    # ------------------------------------------------------------- builders
    def robot_source(self) -> str:
        """``robot.source`` resolved: an absolute URDF path, or an example-robot-data name.

        A source that looks like a path (a ``.urdf``/``.xml`` suffix or a directory
        separator) is taken relative to the preset file and must exist: a missing file is
        an error, never replaced by another robot.
        """
        source = self.section("robot").get("source")
        if source is None:
            raise ValueError(f"preset {str(self.path)!r}: robot.source is required (a URDF path or an "
                             f"example-robot-data name)")
        if source.endswith((".urdf", ".xml")) or "/" in source or os.sep in source:
            path = Path(source).expanduser()
            if not path.is_absolute():
                path = self.path.parent / path
            if not path.is_file():
                raise FileNotFoundError(f"preset {str(self.path)!r}: robot.source = {source!r}: the URDF file "
                                        f"{str(path)!r} does not exist")
            return str(path.resolve())
        return source

    def build_robot(self, lock_joints=None, armature=None) -> Robot:
        """The preset's robot (cached when built with the preset's own settings)."""
        if lock_joints is None and armature is None and self._robot is not None:
            return self._robot
        r = self.section("robot")
        source = self.robot_source()
        lock = r.get("lock_joints") if lock_joints is None else lock_joints
        arm = r.get("armature") if armature is None else armature
        with _owned_by(self.path, {"lock_joints": "robot.lock_joints", "armature": "robot.armature"}):
            if source.endswith((".urdf", ".xml")) or os.sep in source:
                robot = _load_model(Path(source), lock_joints=lock, armature=arm)
            else:
                robot = load_example_robot(source, lock_joints=lock, armature=arm)
        robot.name = self.name
        if lock_joints is None and armature is None:
            self._robot = robot
        return robot

    def build_plant(self, robot: Robot | None = None):
        from .nonlinearities import Deadzone, Disturbance, LuGreFriction, Saturation, Sensor, TustinFriction
        from .plant import Plant

        robot = robot or self.build_robot()
        payload = self.section("plant", "payload")
        if payload:
            from .payload import with_payload
            with _owned_by(self.path, {k: f"plant.payload.{k}" for k in payload}):
                robot = with_payload(robot, **payload)
        n = robot.nv
        fr = dict(self.section("plant", "friction"))
        model = fr.pop("model", "tustin" if fr else "none")
        friction = None
        if model == "tustin":
            for k in ("stiffness", "damping"):
                if k in fr:
                    raise ValueError(f"plant.friction.{k} is a LuGre parameter; set plant.friction.model = 'lugre'")
            friction = TustinFriction(n_joints=n, **{"coulomb": 0.0, "static": 0.0, "viscous": 0.0,
                                                      "stribeck_velocity": 1.0, **fr})
        elif model == "lugre":
            friction = LuGreFriction(n_joints=n, **{"coulomb": 0.0, "static": 0.0, "viscous": 0.0,
                                                     "stribeck_velocity": 1.0, "stiffness": 1e4,
                                                     "damping": 0.0, **fr})
        elif model != "none":
            raise ValueError(f"plant.friction.model must be 'tustin', 'lugre' or 'none'; got {model!r}")
        dz = self.section("plant", "deadzone")
        sat = self.section("plant", "saturation")
        sen = self.section("plant", "sensor")
        dist = self.section("plant", "disturbance")
        stops = self.section("plant", "stops")
        stopped = "stops" in self.section("plant")  # an empty [plant.stops] table turns them on, with e = 0
        if stopped and friction is not None:
            raise ValueError("plant.stops needs plant.friction.model = 'none' (hard stops with stick-slip friction "
                             "are not modelled)")
        if stopped and not np.any(np.isfinite(robot.limits.lower) | np.isfinite(robot.limits.upper)):
            raise ValueError(f"plant.stops: the robot has no finite position limit in its URDF, so hard stops would "
                             f"never act; remove [plant.stops] or give the joints limits")
        plant = Plant(robot, friction=friction,
                      deadzone=Deadzone(n_joints=n, **{"right": 0.0, "left": 0.0, **dz}) if dz else None,
                      saturation=Saturation(n_joints=n, **sat) if sat else None,
                      sensor=Sensor(n_joints=n, **sen), disturbance=Disturbance(n_joints=n, **dist),
                      joint_limits="stop" if stopped else "none", restitution=stops.get("restitution", 0.0),
                      **self._unmodelled(n))
        if plant.drive is not None:  # refuse a resonance the plant step cannot resolve now, not at the first step
            sim, q0 = self.simulation, self.simulation.get("q0")
            plant.drive.initial_state(self.build_reference()(0.0).q if q0 is None else
                                      np.broadcast_to(np.asarray(q0, float), (n,)), np.zeros(n))
            plant.drive._check_step(sim["control_dt"] / sim["substeps"])
        return plant

    def _unmodelled(self, n: int) -> dict:
        """Plant keywords of plant.delay, plant.current_loop and plant.transmission (absent: off)."""
        from .transmission import CurrentLoop, InputDelay, Transmission

        kw: dict = {}
        if self.section("plant", "delay"):
            kw["delay"] = InputDelay(n_joints=n, control_period=self.simulation["control_dt"],
                                     **self.section("plant", "delay"))
        if self.section("plant", "current_loop"):
            kw["current_loop"] = CurrentLoop(n_joints=n, **self.section("plant", "current_loop"))
        tr = self.section("plant", "transmission")
        if tr:
            if "stiffness" not in tr:
                raise ValueError("plant.transmission.stiffness is required when plant.transmission is set")
            kw["transmission"] = Transmission(n_joints=n, **{"damping": 0.0, **tr})
        return kw

    def build_reference(self):
        from .reference import Hold, MinimumJerk, MultiSine, Sinusoid, Trapezoid

        r = dict(self.section("reference"))
        kind = r.pop("kind", "sinusoid")
        n = self.n_joints
        pick = lambda *keys: {k: r[k] for k in keys if k in r}  # noqa: E731
        extra = set(r)
        if kind == "sinusoid":
            allowed = {"amplitude", "frequency", "phase", "offset"}
            kw = {"frequency": 0.0, **pick("frequency", "phase", "offset")}
            ref = Sinusoid(amplitude=np.broadcast_to(np.asarray(r.get("amplitude", 0.0), dtype=float), (n,)), **kw)
        elif kind == "minimum_jerk":
            allowed = {"start", "goal", "move_duration"}
            ref = MinimumJerk(start=np.broadcast_to(r.get("start", 0.0), (n,)),
                              goal=r.get("goal", 0.0), duration=r.get("move_duration", 1.0))
        elif kind == "multisine":
            allowed = {"amplitudes", "frequencies", "phases", "offset"}
            ref = MultiSine(**pick("amplitudes", "frequencies", "phases", "offset"))
        elif kind == "hold":
            allowed = {"goal"}
            ref = Hold(np.broadcast_to(r.get("goal", 0.0), (n,)))
        elif kind == "trapezoid":
            allowed = {"amplitude", "speed", "acceleration", "dwell", "offset"}
            missing = sorted({"amplitude", "speed", "acceleration"} - set(r))
            if missing:
                raise ValueError(f"reference.{missing[0]} is required for kind 'trapezoid' (it takes "
                                 f"{sorted(allowed)})")
            ref = Trapezoid(**{k: np.broadcast_to(np.asarray(r[k], dtype=float), (n,)) for k in allowed if k in r})
        else:
            raise ValueError(f"reference.kind must be 'sinusoid', 'minimum_jerk', 'multisine', 'hold' or "
                             f"'trapezoid'; got {kind!r}")
        if extra - allowed:
            raise ValueError(f"reference.{sorted(extra - allowed)[0]} does not apply to kind {kind!r} "
                             f"(it takes {sorted(allowed)})")
        return ref

    def gains(self, controller: str) -> dict:
        """The ``[controllers.NAME]`` table of ``controller``.

        Flat gain keys: a term table's keys are mapped to their flat names
        (``[controllers.NAME.funnel] final`` is ``funnel_final``, :func:`term_keys`).
        ``extends = "OTHER"`` in a table starts from OTHER's (resolved) table, the table's own
        keys winning one by one. A controller of :data:`GAINS_FROM` without a table of its own takes the
        table it is matched to (``adaptive_gain_matched`` takes ``robust_adaptive``'s and maps it).
        """
        ctrls = self.section("controllers")
        if controller not in ctrls and controller in GAINS_FROM:
            controller = GAINS_FROM[controller]
        return _extended(ctrls, controller, self.path)

    def build_controller(self, name: str, robot: Robot | None = None, plant=None, *, table: dict | None = None,
                         **overrides):
        """Controller ``name`` with this preset's gains (``overrides`` win).

        The one builder of a preset's controllers: ``run``, ``compare``, Monte-Carlo, margins and the
        tuner (:func:`adaptive_rb.tuning.tune`, whose candidates are whole tables) all call it, so the same
        table gives the same SI gains (``gains_in_use``) everywhere: the same model (the nominal plant's
        robot, or the preset's robot without the payload), the same sensor and the same reference.
        ``table``, if given, replaces ``[controllers.NAME]`` whole (``overrides`` still win).
        """
        from .controllers import make_controller

        plant = plant or self.build_plant(robot)
        gains = {**(self.gains(name) if table is None else dict(table)), **overrides}
        model = plant.robot if not self.section("plant", "payload") else (robot or self.build_robot())
        return make_controller(name, self.n_joints, self.simulation["control_dt"], robot=model,
                               plant_truth=plant, reference=self.build_reference(), **gains)

    def simulate(self, controller: str, *, duration: float | None = None, plant=None, progress: bool | None = None,
                 compiled: bool | None = None, **gains):
        """Run controller ``controller`` on this preset: its plant, reference, gains and every
        simulation setting (duration, control period, substeps, integrator, q0, v0).

        Parameters
        ----------
        controller : str
            A registered controller name; its gains come from ``[controllers.NAME]`` (``gains`` win).
        duration : float, optional
            s (default: ``simulation.duration``).
        plant : Plant, optional
            Default: :meth:`build_plant`.
        progress, compiled
            As for :func:`adaptive_rb.simulate`.

        Returns
        -------
        SimResult
            ``meta`` also records the preset (name, path, every value after overrides), the
            controller's gain table (``"gains"``: flat keys, after ``extends`` and ``gains``) and
            the SI gains that ran (``"gains_in_use"``: the controller's ``gains_in_use``, with the
            model-scaled values where the table leaves them to the model; arrays as lists;
            absent for a user controller that does not set it). Raises
            :class:`adaptive_rb.simulate.SimulationDiverged` (with ``.result``) as
            :func:`adaptive_rb.simulate` does.
        """
        from .simulate import simulate

        from .log import SimResult

        sim = self.simulation
        plant = plant if plant is not None else self.build_plant()
        ctrl = self.build_controller(controller, plant=plant, **gains)
        config = {"preset": self.name, "preset_path": str(self.path), "preset_values": self.to_dict(),
                  "gains": {**self.gains(controller), **gains}}
        in_use = getattr(ctrl, "gains_in_use", None)
        if in_use is not None:
            config["gains_in_use"] = _plain(dict(in_use))
        try:
            res = simulate(plant, ctrl, self.build_reference(), sim["duration"] if duration is None else duration,
                           control_dt=sim["control_dt"], substeps=sim["substeps"], integrator=sim["integrator"],
                           q0=sim.get("q0"), v0=sim.get("v0"), progress=progress, controller_name=controller,
                           compiled=compiled)
        except Exception as exc:  # a divergence or an error of user code carries the log so far: and its config
            if isinstance(getattr(exc, "result", None), SimResult):
                exc.result.meta.update(config)
            raise
        res.meta.update(config)  # the full configuration travels with the log (and its .npz)
        return res

    # ------------------------------------------------------------ overrides
    def with_overrides(self, overrides: dict[str, Any] | list[str]) -> "Preset":
        """A copy with ``{"plant.friction.coulomb": [12, 8], ...}`` (or ``["KEY=VALUE", ...]``) applied."""
        if isinstance(overrides, (list, tuple)):
            overrides = dict(parse_override(s) for s in overrides)
        expanded: dict[str, Any] = {}
        for key, value in overrides.items():  # controllers.NAME.TERM = {KEY = ...}: one override per key
            if key.startswith("controllers.") and key.count(".") == 2 and isinstance(value, dict):
                expanded.update({f"{key}.{k}": v for k, v in value.items()})
            else:
                expanded[key] = value
        overrides = expanded
        data = copy.deepcopy(self.data)
        for key, value in overrides.items():
            parts = key.split(".")
            node, spec = data, SCHEMA
            for i, part in enumerate(parts[:-1]):
                if isinstance(spec, dict):
                    if part not in spec:
                        raise unknown_name(f"key in --set {key!r}:", part, spec)
                    spec = spec[part]
                elif spec == "controller":  # controllers.NAME.TERM
                    terms = term_keys(parts[i - 1])
                    if part not in terms:
                        raise unknown_name(f"term table of {parts[i - 1]!r} in --set {key!r}:", part, terms)
                    spec = ("term", parts[i - 1], part)
                elif spec[0] == "term":
                    raise ValueError(f"--set {key!r}: {'.'.join(parts[:i + 1])} is a gain, not a table")
                elif spec[0] == "table":  # controllers.NAME
                    from .controllers import check_name
                    from .controllers._user import check_preset_import

                    try:
                        check_preset_import(part, f"[controllers.{json.dumps(part)}]")
                        check_name(part)
                    except ValueError as exc:
                        raise ValueError(f"--set {key!r}: {exc}") from None
                    spec = "controller"
                node = node.setdefault(part, {})
            last = parts[-1]
            if isinstance(spec, dict):
                if last not in spec or isinstance(spec[last], dict):
                    raise unknown_name(f"key in --set {key!r}:", last,
                                       [k for k, v in spec.items() if not isinstance(v, dict)])
            elif spec == "controller":
                from .controllers import controller_parameters

                valid = {**controller_parameters(parts[-2]), "extends": None}
                if last not in valid:
                    raise unknown_name(f"gain of {parts[-2]!r} in --set {key!r}:", last, valid)
                for term, keys in term_keys(parts[-2]).items():  # the same gain in a term table goes
                    twin = next((k for k, flat in keys.items() if flat == last), None)
                    if twin is not None and isinstance(node.get(term), dict):
                        node[term].pop(twin, None)
                        if not node[term]:
                            del node[term]
            elif isinstance(spec, tuple) and spec[0] == "term":
                _, cname, term = spec
                keys = term_keys(cname)[term]
                if last not in keys:
                    raise unknown_name(f"key of [controllers.{cname}.{term}] in --set {key!r}:", last, keys)
                data["controllers"][cname].pop(keys[last], None)  # the same gain written flat goes
            else:
                raise ValueError(f"--set {key!r}: {'.'.join(parts[:-1])} is not a table")
            node[last] = value
        # a robot.* override changes the model: build it again rather than reuse the cached one
        robot = None if any(k.split(".")[0] == "robot" for k in overrides) else self._robot
        return _validated(data.get("name", self.name), self.path, data, robot)

    def to_dict(self) -> dict:
        return copy.deepcopy(self.data)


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


def _plain(obj):
    """``obj`` with arrays and tuples as lists and NumPy scalars as Python numbers (what JSON holds)."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return obj.tolist()  # a 0-d array too (a number)
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _check_simulation(p: Preset, robot: Robot) -> None:
    """The simulation settings' values (types and lengths are checked by the schema)."""
    from .integrators import INTEGRATORS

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


def _check_controllers(p: Preset, plant) -> None:
    """Build every controller of the preset once, so a bad gain is refused at load with its key."""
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


def _validated(name: str, path: Path, data: dict, robot: Robot | None = None) -> Preset:
    """Check every key and value of ``data`` and build the robot: errors name the file and the key."""
    with _owned_by(path):
        _check_table("", dict(data), SCHEMA, None)
    from .controllers._user import check_preset_import

    for cname in data.get("controllers", {}):  # before anything is built or imported
        check_preset_import(cname, f"preset {str(path)!r}: [controllers.{json.dumps(cname)}]")
    p = Preset(name, path, data, 0, robot)
    robot = p.build_robot() if robot is None else robot
    p._robot = robot
    p.n_joints = robot.nv
    with _owned_by(path):
        for section in ("robot", "plant", "reference", "simulation"):
            if section in data:
                _check_table(section, data[section], SCHEMA[section], robot.nv)
    ctrls = data.get("controllers", {})
    if ctrls:
        from .controllers import check_name, controller_parameters

        for cname, gains in ctrls.items():
            try:
                check_name(cname)
            except ValueError as exc:
                raise ValueError(f"preset {str(path)!r}: [controllers.{cname}]: {exc}") from None
            valid = controller_parameters(cname)
            with _owned_by(path):
                own = _flattened(cname, gains, path)
                resolved = _extended(ctrls, cname, path)
            for key in resolved:
                if key not in valid:
                    where = "" if key in own else f" (from {_written(ctrls, cname, key)} by extends)"
                    raise unknown_name(f"gain of {cname!r} in preset {name!r}{where}:", key, valid)
    with _owned_by(path):
        plant = p.build_plant(robot)
        p.build_reference()
    _check_simulation(p, robot)
    _check_controllers(p, plant)
    return p


def load_robot(source, lock_joints=None, armature=None) -> Robot:
    """:func:`adaptive_rb.model.load_robot`, and a shipped preset's name too (``"xy_table"``: its URDF,
    ``lock_joints`` and armature; the arguments given here win). This is ``adaptive_rb.load_robot``."""
    if isinstance(source, str) and source in preset_names():
        return load_preset(source).build_robot(lock_joints=lock_joints, armature=armature)
    return _load_model(source, lock_joints=lock_joints, armature=armature)


def is_preset(spec: str | Path) -> bool:
    """Whether ``spec`` names a preset (a shipped name or a ``.toml`` path) rather than a robot."""
    return Path(spec).suffix == ".toml" or str(spec) in preset_names()


def load_preset(name_or_path: str | Path) -> Preset:
    """Load and validate a preset by name (``robots/NAME.toml``) or path.

    Raises
    ------
    ValueError
        Unknown preset (with the closest name), unknown key, wrong array length.
    """
    path = _resolve_path(name_or_path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"preset {str(path)!r} is not valid TOML: {exc}") from None
    name = data.get("name", path.stem)
    return _validated(name, path, data)
