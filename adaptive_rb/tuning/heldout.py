"""The held-out evaluation: tuned tables run on plants and references the tuner never saw.

A tuned table is fitted to its tuning plants (:func:`adaptive_rb.montecarlo.draw_plants` with the tuning
seed) and the preset's reference. :class:`HeldOut` declares another set: plants drawn with another seed and
wider ranges (the Stribeck velocity included), and references beside the preset's (declared as preset
``[reference]`` tables: a trapezoid with dwells, a faster sinusoid). :func:`evaluate_held_out` runs every
tuned table on every held-out plant and reference, each controller built by the one builder
(:meth:`adaptive_rb.presets.Preset.build_controller`, so with the held-out reference as its model, as a user
who applies the table to that reference builds it), and reports the figures apart from the tuning objective,
with the runs that are degraded by the project's rules (diverged, left the funnel, saturated on more than
1 % of the steps, |u| above the effort limit).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ..presets import Preset

from .objective import _plants, _simulate

__all__ = ["HeldOut", "evaluate_held_out", "with_reference"]

#: The Tustin curve's steepest negative slope is this × (F_s − F_c)/v_s (at |q̇| = v_s/√2), less F_v.
_STRIBECK_SLOPE = 0.858


@dataclass(frozen=True)
class HeldOut:
    """A held-out evaluation set (module docstring).

    Parameters
    ----------
    references : dict of str to dict
        Label → a preset ``[reference]`` table (``{"kind": "trapezoid", "amplitude": ..., ...}``), run beside the
        preset's own reference (label ``"preset"``, always included).
    plants : int
        Perturbed plants beside the nominal one.
    perturb : float
        p in [0, 1) of :func:`adaptive_rb.montecarlo.draw_plants`.
    seed : int
        The plants' seed; must differ from the tuning seed (:func:`evaluate_held_out` refuses the same).
    stribeck_range : float
        k >= 1: v_s × k^U[−1, 1].
    duration, transient : float
        s of each run and of its transient. The preset's reference runs at least until it has made
        ``reversals`` velocity reversals per moving joint after the transient.
    reversals : int
        The tuning rule's 3 by default (:func:`adaptive_rb.tuning.window`); 0: ``duration`` as given.
    """

    references: dict = field(default_factory=dict)
    plants: int = 4
    perturb: float = 0.4
    seed: int = 1000
    stribeck_range: float = 2.5
    duration: float = 20.0
    transient: float = 2.0
    reversals: int = 3

    def __post_init__(self):
        from .._limits import check_seed
        from .._validate import has_bool
        from ..montecarlo.draws import _stribeck_range

        if not isinstance(self.references, dict) or not all(isinstance(k, str) and isinstance(v, dict)
                                                             for k, v in self.references.items()):
            raise ValueError(f"HeldOut.references must map labels to [reference] tables (dicts); got "
                             f"{self.references!r}")
        if "preset" in self.references:
            raise ValueError("HeldOut.references: the label 'preset' is the preset's own reference (always run); "
                             "name the extra reference otherwise")
        for label, table in self.references.items():
            if "kind" not in table:
                raise ValueError(f"HeldOut.references[{label!r}] must give its kind (e.g. 'trapezoid', 'sinusoid'); "
                                 f"got keys {sorted(table)}")
        if has_bool(self.plants) or not isinstance(self.plants, (int, np.integer)) or self.plants < 0:
            raise ValueError(f"HeldOut.plants must be an integer >= 0; got {self.plants!r}")
        if not (isinstance(self.perturb, (int, float)) and not has_bool(self.perturb) and 0 <= self.perturb < 1):
            raise ValueError(f"HeldOut.perturb must be in [0, 1); got {self.perturb!r}")
        check_seed("HeldOut.seed", self.seed)
        try:
            _stribeck_range(self.stribeck_range)
        except ValueError as exc:
            raise ValueError(str(exc).replace("draw_plants.stribeck_range", "HeldOut.stribeck_range")) from None
        for key in ("duration", "transient"):
            x = getattr(self, key)
            if has_bool(x) or not isinstance(x, (int, float)) or not math.isfinite(x) or x < 0:
                raise ValueError(f"HeldOut.{key} must be a finite number >= 0 s; got {x!r}")
        if has_bool(self.reversals) or not isinstance(self.reversals, (int, np.integer)) or self.reversals < 0:
            raise ValueError(f"HeldOut.reversals must be an integer >= 0; got {self.reversals!r}")
        if not self.duration > self.transient:
            raise ValueError(f"HeldOut.duration must be > HeldOut.transient ({self.transient:g} s); got "
                             f"{self.duration!r}")

    def to_dict(self) -> dict:
        return {"references": {k: dict(v) for k, v in self.references.items()}, "plants": int(self.plants),
                "perturb": float(self.perturb), "seed": int(self.seed), "stribeck_range": float(self.stribeck_range),
                "duration": float(self.duration), "transient": float(self.transient),
                "reversals": int(self.reversals)}


def with_reference(preset: Preset, table: dict | None, duration: float | None = None,
                   transient: float | None = None) -> Preset:
    """A copy of ``preset`` with its ``[reference]`` replaced whole by ``table`` (None: kept), and the
    simulation's duration and transient set; validated as a preset file is (errors name the key)."""
    from ..presets import _validated

    data = preset.to_dict()
    if table is not None:
        data["reference"] = dict(table)
    sim = dict(data.get("simulation", {}))
    if duration is not None:
        sim["duration"] = float(duration)
    if transient is not None:
        sim["transient"] = float(transient)
    data["simulation"] = sim
    return _validated(preset.name, preset.path, data, getattr(preset, "_robot", None))


def evaluate_held_out(preset: Preset, tables: dict[str, dict], held: HeldOut,
                      tuning_seed: int | None = None) -> dict[str, Any]:
    """Every tuned table on every held-out plant and reference (module docstring).

    Parameters
    ----------
    preset : Preset
        The preset the tables were tuned on.
    tables : dict of str to dict
        Controller → its tuned ``[controllers.NAME]`` table (``TuningResult.table``).
    held : HeldOut
    tuning_seed : int, optional
        The tuning's plant seed: a held-out seed equal to it is refused (the plants would be the tuning's).

    Returns
    -------
    dict
        JSON-ready: ``settings`` (the HeldOut), ``plants`` (per plant: inertia scale, v_s, the Stribeck slope
        0.858 (F_s − F_c)/v_s − F_v per joint; row 0 nominal), ``references`` (label → its table, duration, the
        velocity reversals per joint), ``controllers`` (name → label → ``rms_error`` (P, n), ``rms_nominal``,
        ``rms_worst`` and ``worst_plant`` over the perturbed rows, ``chattering_worst``,
        ``chattering_spectral_worst``, ``degraded`` [{plant, reason}]) and ``verdict``
        (``no_tuned_table_degraded`` and the degraded runs, one line each).
    """
    from ..metrics import SATURATION_TOLERANCE
    from ..montecarlo.execution import sim_settings
    from ..reference import velocity_reversals
    from .objective import window
    from .results import _clean

    if tuning_seed is not None and int(held.seed) == int(tuning_seed):
        raise ValueError(f"HeldOut.seed must differ from the tuning seed (the held-out plants would be the tuning "
                         f"plants); got {held.seed!r} for both")
    names = list(tables)
    draws = _plants(preset, int(held.plants), float(held.perturb), int(held.seed), float(held.stribeck_range))
    nominal = preset.build_plant()
    fr = nominal.friction
    plants = {"inertia_scale": draws.inertia_scale, "stribeck_velocity": None, "stribeck_slope": None}
    if fr is not None:
        v_s = draws.stribeck_velocity if draws.stribeck_velocity is not None else np.broadcast_to(
            np.asarray(fr.stribeck_velocity, dtype=float), (draws.runs, preset.n_joints))
        plants["stribeck_velocity"] = v_s
        plants["stribeck_slope"] = _STRIBECK_SLOPE * (draws.static - draws.coulomb) / v_s - draws.viscous
    joint_names = list(preset.build_robot().joint_names)
    refs: dict[str, Any] = {}
    out: dict[str, dict] = {name: {} for name in names}
    degraded: list[str] = []
    for label, table in [("preset", None), *held.references.items()]:
        try:
            pr = with_reference(preset, table, held.duration, held.transient)
            if table is None:  # the preset's reference: at least the tuning rule's 3 reversals per moving joint
                span, _ = window(pr, None, held.transient, int(held.reversals))
                pr = with_reference(preset, None, max(span, held.duration), held.transient)
        except ValueError as exc:
            raise ValueError(f"HeldOut.references[{label!r}]: {exc}") from None
        sim = sim_settings(pr, None, None, None, None)
        T = float(pr.simulation["control_dt"])
        refs[label] = {"table": pr.to_dict()["reference"], "duration": sim["duration"],
                       "transient": sim["transient"],
                       "reversals": velocity_reversals(pr.build_reference(), sim["transient"], sim["duration"], T)}
        metrics = _simulate(pr, names, [tables[n] for n in names], draws, sim)
        for name, m in zip(names, metrics):
            if "error" in m:
                out[name][label] = {"error": m["error"]}
                degraded.append(f"{name} on {label}: not built ({m['error']})")
                continue
            rms = np.asarray(m["rms_error"], dtype=float)
            perturbed = rms[1:] if rms.shape[0] > 1 else rms
            worst_row = int(np.argmax(np.max(np.where(np.isfinite(perturbed), perturbed, np.inf), axis=1)))
            runs = []
            for p in range(rms.shape[0]):
                why = []
                if m["diverged_runs"][p]:
                    why.append("diverged")
                if m["funnel_runs"][p]:
                    why.append("left its funnel after the transient")
                for j in np.flatnonzero(np.asarray(m["saturated"][p]) > SATURATION_TOLERANCE):
                    why.append(f"joint {joint_names[j]!r} at the saturation limit on "
                               f"{100 * m['saturated'][p][j]:.1f} % of the steps")
                for j in np.flatnonzero(np.asarray(m["over_effort"][p]) > 1.0):
                    why.append(f"joint {joint_names[j]!r}: |u| {m['over_effort'][p][j]:.3g}× the effort limit")
                if why:
                    runs.append({"plant": p, "reason": "; ".join(why)})
                    degraded.append(f"{name} on {label}, plant {p}{' (nominal)' if p == 0 else ''}: {'; '.join(why)}")
            out[name][label] = {
                "rms_error": rms, "rms_nominal": rms[0], "rms_worst": np.max(perturbed, axis=0),
                "worst_plant": worst_row + (1 if rms.shape[0] > 1 else 0),
                "chattering_worst": np.max(m["chattering"], axis=0),
                "chattering_spectral_worst": np.max(m["spectral"], axis=0),
                "effort_worst": np.max(m["control_effort"], axis=0), "degraded": runs}
    return _clean({"settings": held.to_dict(), "plants": plants, "references": refs, "controllers": out,
                   "verdict": {"no_tuned_table_degraded": not degraded, "degraded": degraded}})
