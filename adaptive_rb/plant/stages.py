"""The plant's step, declared once: its stages in order, and the stages each simulation path runs.

A :class:`~adaptive_rb.plant.Plant` is a robot plus optional effects. Each effect is a
:class:`Stage` of the step, declared here in the order the step applies them:

- actuation: ``saturation`` (Saturation), ``deadzone`` (Deadzone), ``delay`` (InputDelay) and
  ``current_loop`` (CurrentLoop), the last two held by ``Plant.drive``;
- forces: ``tustin`` or ``lugre`` (``Plant.friction``), ``disturbance`` (Disturbance's sinusoid, constant
  and step) and ``disturbance_fn`` (its user ``function``);
- transmission: ``transmission`` (Transmission, held by ``Plant.drive``);
- stops: ``stops`` (``Plant.joint_limits == "stop"``, with ``Plant.restitution``);
- sensing (at the start of each control period): ``quantise`` → ``position_noise`` → ``difference`` →
  ``filter`` → ``velocity_noise`` (Sensor's ``resolution``, ``position_noise``, ``velocity``,
  ``velocity_cutoff``, ``velocity_noise``).

Three paths run a plant: the Python loop (``simulate(compiled=False)``, the reference), the
compiled loop (``simulate(compiled=True)``) and the batch (``simulate_batch`` on
``BatchPlant.from_plants``). :data:`SUPPORTS` is each path's allow-list of stage names, and
:func:`refusal` is the one check every path makes before it runs: a plant that uses a stage
outside the path's list, an effect of a type no stage declares, a field of an effect no stage
reads, or an attribute of the plant that is not declared at all, is refused by name, with the
paths that do run it. A new plant effect is therefore one dataclass, one :class:`Stage` entry
and its name in the lists of the paths that implement it; until then every path refuses it,
none drops it.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from .nonlinearities import Deadzone, Disturbance, LuGreFriction, Saturation, Sensor, TustinFriction
from .transmission import CurrentLoop, InputDelay, Transmission

__all__ = ["Stage", "STAGES", "GROUPS", "PATHS", "SUPPORTS", "STRUCTURE", "refusal", "active_stages"]

#: The groups of the step, in the order it applies them.
GROUPS = ("actuation", "forces", "transmission", "stops", "sensing")


def _present(value) -> bool:
    return value is not None


@dataclass(frozen=True)
class Stage:
    """One stage of the plant's step.

    Parameters
    ----------
    name : str
        The stage's name in :data:`SUPPORTS`.
    group : str
        One of :data:`GROUPS`.
    attribute : str
        Where the plant holds it: an attribute of :class:`~adaptive_rb.plant.Plant`, or
        ``"drive.<name>"`` for an effect of its :class:`~adaptive_rb.plant.transmission.Drive`.
    kind : type
        The exact type the stage runs (a subclass is refused: its overrides would run on one path only).
    parameters : tuple of str
        The fields of ``kind`` the stage reads; every field of a declared type must be read by a stage.
    active : callable, optional
        ``active(value) -> bool``: whether the plant's value uses the stage (default: it is not None).
    """

    name: str
    group: str
    attribute: str
    kind: type
    parameters: tuple[str, ...] = ()
    active: Callable[[Any], bool] = _present

    def __post_init__(self):
        if self.group not in GROUPS:
            raise ValueError(f"Stage.group must be one of {GROUPS}; got {self.group!r} for stage {self.name!r}")


def _any(field: str) -> Callable[[Any], bool]:
    return lambda obj: bool(np.any(getattr(obj, field)))


def _fields(kind: type) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(kind) if f.name != "n_joints")


#: The step's stages, in the order the step applies them (sensing: at the start of a control period).
STAGES: tuple[Stage, ...] = (
    Stage("saturation", "actuation", "saturation", Saturation, ("limit",)),
    Stage("deadzone", "actuation", "deadzone", Deadzone, ("right", "left", "slope_right", "slope_left")),
    Stage("delay", "actuation", "drive.delay", InputDelay, _fields(InputDelay)),
    Stage("current_loop", "actuation", "drive.current_loop", CurrentLoop, _fields(CurrentLoop)),
    Stage("tustin", "forces", "friction", TustinFriction, ("coulomb", "static", "viscous", "stribeck_velocity")),
    Stage("lugre", "forces", "friction", LuGreFriction,
          ("coulomb", "static", "stribeck_velocity", "stiffness", "damping", "viscous")),
    Stage("disturbance", "forces", "disturbance", Disturbance,
          ("constant", "amplitude", "frequency", "phase", "step", "step_time"),
          active=lambda d: bool(np.any(d.constant) or np.any(d.amplitude) or np.any(d.step))),
    Stage("disturbance_fn", "forces", "disturbance", Disturbance, ("function",),
          active=lambda d: d.function is not None),
    Stage("transmission", "transmission", "drive.transmission", Transmission, _fields(Transmission)),
    Stage("stops", "stops", "joint_limits", str, (), active=lambda mode: mode == "stop"),
    Stage("quantise", "sensing", "sensor", Sensor, ("resolution",), active=_any("resolution")),
    Stage("position_noise", "sensing", "sensor", Sensor, ("position_noise", "seed"), active=_any("position_noise")),
    Stage("difference", "sensing", "sensor", Sensor, ("velocity",), active=lambda s: s.velocity == "difference"),
    Stage("filter", "sensing", "sensor", Sensor, ("velocity_cutoff",),
          active=lambda s: s.velocity == "difference" and bool(np.isfinite(s.velocity_cutoff))),
    Stage("velocity_noise", "sensing", "sensor", Sensor, ("velocity_noise", "seed"), active=_any("velocity_noise")),
)

#: Plant attributes that are not stages: what they are.
STRUCTURE = {
    "robot": "the rigid-body dynamics (Pinocchio), run by every path",
    "n_joints": "the robot's nv",
    "drive": "the holder of the delay, current_loop and transmission stages",
    "restitution": "a parameter of the stops stage",
    "joint_limits": "the stops stage's switch",
}

#: The paths that run a plant: name -> how a user selects it.
PATHS = {
    "python": "the Python loop (simulate(compiled=False))",
    "compiled": "the compiled loop (simulate(compiled=True))",
    "batch": "the batch (simulate_batch, BatchPlant.from_plants)",
    "draws": "the Monte-Carlo draws (montecarlo.draw_plants, the tuner's plants)",
}

#: Each path's allow-list: the stages it runs. A stage not listed is refused by name on that path.
SUPPORTS: dict[str, frozenset[str]] = {
    "python": frozenset(s.name for s in STAGES),
    "compiled": frozenset({"saturation", "deadzone", "tustin", "disturbance", "disturbance_fn", "quantise",
                           "position_noise", "difference", "filter", "velocity_noise"}),
    "batch": frozenset({"saturation", "deadzone", "delay", "current_loop", "tustin", "lugre", "disturbance",
                        "disturbance_fn", "transmission", "stops", "quantise", "position_noise", "difference",
                        "filter", "velocity_noise"}),
    # the batch's stages less a disturbance function: the draws scale the disturbance, which a function is not
    "draws": frozenset({"saturation", "deadzone", "delay", "current_loop", "tustin", "lugre", "disturbance",
                        "transmission", "stops", "quantise", "position_noise", "difference", "filter",
                        "velocity_noise"}),
}


def _value(plant, attribute: str):
    """The plant's value at a stage's ``attribute`` (None when it or its holder is absent)."""
    obj = plant
    for part in attribute.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            return None
    return obj


def active_stages(plant) -> tuple[Stage, ...]:
    """The stages of :data:`STAGES` that ``plant`` uses, in the step's order."""
    out = []
    for stage in STAGES:
        value = _value(plant, stage.attribute)
        if value is not None and type(value) is stage.kind and stage.active(value):
            out.append(stage)
    return tuple(out)


def _runners(name: str) -> str:
    paths = [PATHS[p] for p, names in SUPPORTS.items() if name in names]
    return "; ".join(paths) + (" runs it" if len(paths) == 1 else " run it") if paths else "no path runs it yet"


def refusal(plant, path: str, plant_type: type | None = None) -> str | None:
    """Why ``path`` cannot run ``plant``, or None when it runs every stage the plant uses.

    Parameters
    ----------
    plant : Plant
    path : {"python", "compiled", "batch"}
        A key of :data:`SUPPORTS`.
    plant_type : type, optional
        The exact plant class the path runs (a subclass's overrides would be skipped); default: no check.

    Returns
    -------
    str or None
        The first reason, naming the attribute, its type, the stage and the paths that run it.
    """
    if path not in SUPPORTS:
        raise ValueError(f"stages.refusal path must be one of {sorted(SUPPORTS)}; got {path!r}")
    where = PATHS[path]
    supports = SUPPORTS[path]
    if plant_type is not None and type(plant) is not plant_type:
        return (f"{where} runs a {plant_type.__name__} only; got a {type(plant).__name__} "
                f"({PATHS['python']} runs its own methods)")
    holders = {s.attribute.split(".")[0] for s in STAGES}
    for name, value in vars(plant).items():
        if name.startswith("_") or value is None or name in holders or name in STRUCTURE:
            continue
        return (f"{where} does not run Plant.{name} ({type(value).__name__}): it is not a declared stage of "
                f"adaptive_rb.plant.stages.STAGES")
    declared: dict[str, dict[type, set[str]]] = {}
    for s in STAGES:
        declared.setdefault(s.attribute, {}).setdefault(s.kind, set()).update(s.parameters)
    for attribute, kinds in declared.items():
        value = _value(plant, attribute)
        if value is None:
            continue
        if type(value) not in kinds:
            names = ", ".join(k.__name__ for k in kinds)
            return (f"{where} does not run Plant.{attribute} of type {type(value).__name__}: the declared stages "
                    f"run {names} (exactly)")
        if dataclasses.is_dataclass(value):
            unread = [f for f in _fields(type(value)) if f not in kinds[type(value)]]
            if unread:
                return (f"{where} does not run {type(value).__name__}.{unread[0]} (Plant.{attribute}): no stage of "
                        f"adaptive_rb.plant.stages.STAGES reads it")
    for stage in active_stages(plant):
        if stage.name not in supports:
            return (f"{where} does not run Plant.{stage.attribute} ({stage.kind.__name__}, stage {stage.name!r}); "
                    f"{_runners(stage.name)}")
    return None
