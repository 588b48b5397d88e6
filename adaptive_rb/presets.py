"""Robot presets: TOML files in ``robots/`` naming a URDF, the plant's true
nonlinearities, the reference, the simulation settings and gains per controller.

The schema is :data:`SCHEMA` (rendered in README). Per-joint values are arrays of
length n (a scalar broadcasts); unknown keys and wrong lengths are errors that
name the file, the key and the rule.
"""
from __future__ import annotations

import copy
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from ._validate import unknown_name
from .model import Robot, data_dir, load_example_robot, load_robot

__all__ = ["Preset", "load_preset", "preset_names", "SCHEMA", "parse_override"]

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
        "kind": ("str", "'sinusoid', 'minimum_jerk', 'multisine' or 'hold'"),
        "amplitude": ("vec", "sinusoid: m or rad"),
        "frequency": ("vec", "sinusoid: rad/s"),
        "phase": ("vec", "sinusoid: rad"),
        "offset": ("vec", "sinusoid / multisine: m or rad"),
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
    "controllers": ("table", "[controllers.NAME] gains per controller; keys are the controller's parameters"),
}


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
            raise unknown_name(f"key in {where}:", key, schema)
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
        elif kind == "float" and not (isinstance(value, (int, float)) and not isinstance(value, bool)):
            raise ValueError(f"{path} must be a number; got {value!r}")
        elif kind in ("vec", "mat"):
            _check_array(path, value, n, kind)


def _check_array(path: str, value, n: int | None, kind: str) -> None:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{path} must be numeric; got {value!r}") from None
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
    def build_robot(self, lock_joints=None, armature=None) -> Robot:
        """The preset's robot (cached when built with the preset's own settings)."""
        if lock_joints is None and armature is None and self._robot is not None:
            return self._robot
        r = self.section("robot")
        source = r.get("source")
        if source is None:
            raise ValueError(f"preset {self.name!r} ({self.path}) needs robot.source")
        if source.endswith(".urdf"):
            local = (self.path.parent / source)
            source = str(local if local.is_file() else data_dir("urdf") / Path(source).name)
        lock = r.get("lock_joints") if lock_joints is None else lock_joints
        arm = r.get("armature") if armature is None else armature
        if source.endswith(".urdf"):
            robot = load_robot(source, lock_joints=lock, armature=arm)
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
        return Plant(robot, friction=friction,
                     deadzone=Deadzone(n_joints=n, **{"right": 0.0, "left": 0.0, **dz}) if dz else None,
                     saturation=Saturation(n_joints=n, **sat) if sat else None,
                     sensor=Sensor(n_joints=n, **sen), disturbance=Disturbance(n_joints=n, **dist))

    def build_reference(self):
        from .reference import Hold, MinimumJerk, MultiSine, Sinusoid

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
        else:
            raise ValueError(f"reference.kind must be 'sinusoid', 'minimum_jerk', 'multisine' or 'hold'; "
                             f"got {kind!r}")
        if extra - allowed:
            raise ValueError(f"reference.{sorted(extra - allowed)[0]} does not apply to kind {kind!r} "
                             f"(it takes {sorted(allowed)})")
        return ref

    def gains(self, controller: str) -> dict:
        return dict(self.section("controllers", controller))

    def build_controller(self, name: str, robot: Robot | None = None, plant=None, **overrides):
        """Controller ``name`` with this preset's gains (``overrides`` win)."""
        from .controllers import make_controller

        plant = plant or self.build_plant(robot)
        gains = {**self.gains(name), **overrides}
        return make_controller(name, self.n_joints, self.simulation["control_dt"], robot=plant.robot,
                               plant_truth=plant, **gains)

    # ------------------------------------------------------------ overrides
    def with_overrides(self, overrides: dict[str, Any] | list[str]) -> "Preset":
        """A copy with ``{"plant.friction.coulomb": [12, 8], ...}`` (or ``["KEY=VALUE", ...]``) applied."""
        if isinstance(overrides, (list, tuple)):
            overrides = dict(parse_override(s) for s in overrides)
        data = copy.deepcopy(self.data)
        for key, value in overrides.items():
            parts = key.split(".")
            node, spec = data, SCHEMA
            for i, part in enumerate(parts[:-1]):
                if isinstance(spec, dict):
                    if part not in spec:
                        raise unknown_name(f"key in --set {key!r}:", part, spec)
                    spec = spec[part]
                elif spec[0] == "table":  # controllers.NAME
                    from .controllers import CONTROLLER_NAMES

                    if part not in CONTROLLER_NAMES:
                        raise unknown_name(f"controller in --set {key!r}:", part, CONTROLLER_NAMES)
                    spec = "controller"
                node = node.setdefault(part, {})
            last = parts[-1]
            if isinstance(spec, dict):
                if last not in spec or isinstance(spec[last], dict):
                    raise unknown_name(f"key in --set {key!r}:", last,
                                       [k for k, v in spec.items() if not isinstance(v, dict)])
            elif spec == "controller":
                from .controllers import controller_parameters

                valid = controller_parameters(parts[-2])
                if last not in valid:
                    raise unknown_name(f"gain of {parts[-2]!r} in --set {key!r}:", last, valid)
            else:
                raise ValueError(f"--set {key!r}: {'.'.join(parts[:-1])} is not a table")
            node[last] = value
        return _validated(self.name, self.path, data, self._robot)

    def to_dict(self) -> dict:
        return copy.deepcopy(self.data)


def _validated(name: str, path: Path, data: dict, robot: Robot | None = None) -> Preset:
    _check_table(f"preset {name!r}", {k: v for k, v in data.items()}, SCHEMA, None)
    p = Preset(name, path, data, 0, robot)
    robot = p.build_robot() if robot is None else robot
    p._robot = robot
    p.n_joints = robot.nv
    for section in ("robot", "plant", "reference", "simulation"):
        if section in data:
            _check_table(section, data[section], SCHEMA[section], robot.nv)
    ctrls = data.get("controllers", {})
    if ctrls:
        from .controllers import CONTROLLER_NAMES, controller_parameters

        for cname, gains in ctrls.items():
            if cname not in CONTROLLER_NAMES:
                raise unknown_name(f"controller in preset {name!r}:", cname, CONTROLLER_NAMES)
            valid = controller_parameters(cname)
            for key in gains:
                if key not in valid:
                    raise unknown_name(f"gain of {cname!r} in preset {name!r}:", key, valid)
    return p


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
