"""What the tuner searches: a controller's knobs (or SI gains) as dimensions, a trial's table, and the one builder."""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

if TYPE_CHECKING:  # heavy imports (Pinocchio, matplotlib) wait until used
    from ..presets import Preset

__all__ = ["Dimension", "search_space"]


@dataclass(frozen=True)
class Dimension:
    """One searched parameter: ``key`` log-uniform in [low, high].

    ``kind`` is "knob" (the value is the knob), "fraction" (adaptation_ratio = value ×
    feedback_ratio) or "si" (the SI gain = value × ``base``, shape (n,)).
    """

    key: str
    low: float
    high: float
    kind: str = "knob"
    base: tuple | None = None
    start: float = 1.0


def _knobs_of(name: str) -> list[str]:
    from ..controllers import controller_parameters
    from ..scaling import KNOBS

    return [k for k in controller_parameters(name) if k in KNOBS]


_KNOB_RANGES = {"feedback_ratio": (0.02, 0.9), "finite_time_ratio": (1e-3, 1.0), "noise_margin": (1.5, 100.0),
                "funnel_gain_ratio": (0.01, 2.0), "funnel_cap_ratio": (0.05, 1.0)}
_SI_KEYS = {"dob": ("control_bandwidth", "observer_bandwidth"), "adrc": ("control_bandwidth", "observer_bandwidth"),
            "eso_compensated": ("control_bandwidth", "observer_bandwidth", "friction_damping_limit",
                                "funnel_final", "funnel_initial_gain")}
#: eso_compensated's ``funnel_final`` and ``funnel_initial_gain`` (ε_∞ and ρ̂(0) of its ``funnel`` term: the width
#: and the centre gain robust_adaptive tunes as noise_margin and funnel_gain_ratio) are searched only when the built
#: controller runs the term; its attributes are None when ``terms`` leaves it out. Unless the preset's table gives
#: ``funnel_final``, the width is searched through the declared friction uncertainty u instead (log-uniform in
#: _UNCERTAINTY), so every width tried keeps the rules' floor: the noise, 2δ and the nominal friction's jump.
_SI_SPAN = 10.0
_UNCERTAINTY = (0.02, 0.95)


def search_space(preset: Preset, name: str) -> list[Dimension]:
    """The dimensions :func:`tune` searches for controller ``name`` on ``preset`` (module Notes)."""
    from ..controllers import CONTROLLER_NAMES
    from ..scaling import KNOBS

    if name not in CONTROLLER_NAMES:
        from .._validate import unknown_name

        raise unknown_name("controller", name, CONTROLLER_NAMES)
    T = float(preset.simulation["control_dt"])
    knobs = _knobs_of(name)
    dims: list[Dimension] = []
    if knobs:
        for key in knobs:
            if key == "bandwidth":
                lo, hi, start = ((0.005 / T, 0.25 / T, 0.05 / T) if name in ("pd", "pid") else
                                 (0.002 / T, 0.1 / T, 0.02 / T))
                dims.append(Dimension(key, lo, hi, start=start))
            elif key == "adaptation_ratio":
                r0 = KNOBS["adaptation_ratio"][0] / KNOBS["feedback_ratio"][0]
                dims.append(Dimension(key, 1e-3, 0.5, kind="fraction", start=r0))
            elif key in _KNOB_RANGES:
                lo, hi = _KNOB_RANGES[key]
                dims.append(Dimension(key, lo, hi, start=float(KNOBS[key][0])))
            else:  # a knob added to scaling.KNOBS later: a decade either side of its default
                d = float(KNOBS[key][0])
                dims.append(Dimension(key, d / _SI_SPAN, d * _SI_SPAN, start=d))
        dims += _observer_dimension(preset, name, T)
        return dims
    # no knobs: its SI gains, log-space around the preset's values (or the model defaults)
    plant = preset.build_plant()
    ctrl = _build(preset, name, _base_table(preset, name, {}), plant)
    table = _preset_table(preset, name)
    keys = list(_SI_KEYS.get(name, ()))
    u = getattr(ctrl, "funnel_friction_uncertainty", None)
    if u is not None and "funnel_final" not in table:  # the width through u (note above)
        keys.remove("funnel_final")
        start = float(np.clip(np.max(u), *_UNCERTAINTY))
        dims.append(Dimension("funnel_friction_uncertainty", *_UNCERTAINTY, start=start))
    keys += [k for k, v in table.items() if k not in keys and _positive_numeric(v)
             and k != "funnel_friction_uncertainty"]
    for key in keys:
        base = table.get(key, getattr(ctrl, key, None))
        if not _positive_numeric(base):
            continue
        b = np.broadcast_to(np.asarray(base, dtype=float), (preset.n_joints,))
        dims.append(Dimension(key, 1 / _SI_SPAN, _SI_SPAN, kind="si", base=tuple(float(x) for x in b)))
    if not dims:
        raise ValueError(f"tune: controller {name!r} has no knobs and no positive numeric gains to search on preset "
                         f"{preset.name!r}")
    return dims


def _observer_dimension(preset: Preset, name: str, T: float) -> list[Dimension]:
    """The Slotine–Li laws' ``observer_bandwidth`` when the preset's table turns the observer on (> 0): ω_o times
    a factor in [1/10, min(10, 1/(ω_o T))] (its cap ω_o T ≤ 1); none otherwise (the observer stays off)."""
    from ..controllers._passivity_gains import PASSIVITY_NAMES

    if name not in PASSIVITY_NAMES:
        return []
    base = _preset_table(preset, name).get("observer_bandwidth", 0.0)
    if not _positive_numeric(base):
        return []
    b = np.broadcast_to(np.asarray(base, dtype=float), (preset.n_joints,))
    high = float(min(_SI_SPAN, 1.0 / (float(np.max(b)) * T)))
    return [Dimension("observer_bandwidth", 1 / _SI_SPAN, high, kind="si", base=tuple(float(x) for x in b),
                      start=min(1.0, high))]


def _positive_numeric(value) -> bool:
    if isinstance(value, (bool, str)) or value is None:
        return False
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return arr.ndim <= 1 and arr.size > 0 and bool(np.all(np.isfinite(arr)) and np.all(arr > 0))


def _preset_table(preset: Preset, name: str) -> dict:
    """The preset's ``[controllers.NAME]``; for adaptive_gain_matched without one, robust_adaptive's (its definition)."""
    if name == "adaptive_gain_matched" and name not in preset.controller_names:
        return preset.gains("robust_adaptive")
    return preset.gains(name)


#: SI keys kept out of a knob trial's table besides the scaled ones: ε_0 is tied to the ε_∞ the knobs set
#: (None: from s(0), at least a multiple of ε_∞).
_DROPPED = ("funnel_initial",)


def _base_table(preset: Preset, name: str, params: dict[str, float]) -> dict:
    """The controller table of a trial: the preset's table without the keys the scaling computes, plus the knobs."""
    from ..scaling import SCALED_KEYS

    table = _preset_table(preset, name)
    if not _knobs_of(name):
        return {**table, **params}
    family = "robust_adaptive" if name == "adaptive_gain_matched" else name
    scaled = set(SCALED_KEYS.get(family, ()))
    from ..scaling import KNOBS

    kept = {k: v for k, v in table.items() if k not in scaled and k not in KNOBS and k not in _DROPPED
            and k != "scaling"}
    return {**kept, **params}


def _table(dims: Sequence[Dimension], values: dict[str, float], preset: Preset, name: str) -> dict:
    params: dict[str, Any] = {}
    for d in dims:
        x = float(values[d.key])
        if d.kind == "knob":
            params[d.key] = x
        elif d.kind == "si":
            params[d.key] = [float(b * x) for b in d.base] if len(set(d.base)) > 1 else float(d.base[0] * x)
    for d in dims:
        if d.kind == "fraction":
            kg = params.get("feedback_ratio", 0.3)
            params[d.key] = float(values[d.key]) * kg
    return _base_table(preset, name, params)


def _build(preset: Preset, name: str, table: dict, plant):
    """The controller of a trial's ``table``, built as ``compare`` builds it (:meth:`Preset.build_controller`:
    the same model, sensor and reference, so the knobs tuned are the SI gains compared)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return preset.build_controller(name, plant=plant, table=table)
