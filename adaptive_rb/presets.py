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
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._toml import tomllib

# the schema and its checks, and the gain tables, live in their own modules; their public names are re-exported here
from ._preset_gains import GAINS_FROM, _extended, _flattened, _written, nest_gains, term_keys, term_tables
from ._preset_schema import (SCHEMA, _check_controllers, _check_simulation, _check_table, _owned_by,
                             parse_override)
from ._validate import unknown_name
from .model import Robot, data_dir, load_example_robot
from .model import load_robot as _load_model

__all__ = ["Preset", "load_preset", "load_robot", "preset_names", "is_preset", "SCHEMA", "parse_override",
           "term_tables", "term_keys", "nest_gains", "GAINS_FROM"]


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
        from .plant import Deadzone, Disturbance, LuGreFriction, Plant, Saturation, Sensor, TustinFriction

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
            raise ValueError("plant.stops: the robot has no finite position limit in its URDF, so hard stops would "
                             "never act; remove [plant.stops] or give the joints limits")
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
        from .plant.transmission import CurrentLoop, InputDelay, Transmission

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