"""What every controller builder shares: the truth lookups, the compensation subset, ``gains_in_use``.

A leaf of :mod:`adaptive_rb.controllers`: the registry (:mod:`.registry`), ``make_controller``
and the builders of the baselines (:mod:`._baselines`) and of the Slotine–Li laws
(:mod:`.passivity`) import it; it imports none of them.
"""
from __future__ import annotations

from types import MappingProxyType
from typing import Any

import numpy as np

__all__ = ["COMPENSATIONS"]

COMPENSATIONS = ("friction", "deadzone")


def _truth(plant_truth: Any, attr: str) -> Any:
    if plant_truth is None:
        return None
    if isinstance(plant_truth, dict):
        return plant_truth.get(attr)
    return getattr(plant_truth, attr, None)


def _check_compensation(name: str, value) -> tuple[str, ...]:
    items = (value,) if isinstance(value, str) else tuple(value)
    for item in items:
        if item not in COMPENSATIONS:
            raise ValueError(f"{name}.compensation must be a subset of {COMPENSATIONS}; got {value!r}")
    return items


def _read_only(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        arr = np.array(value)
        arr.setflags(write=False)
        return arr
    if isinstance(value, (list, tuple)):
        return tuple(_read_only(v) for v in value)
    return value


def _in_use(ctrl, gains: dict[str, Any]):
    """Attach ``gains`` (the resolved SI gains that built ``ctrl``) as ``ctrl.gains_in_use``: a read-only
    mapping, arrays read-only and lists as tuples. Returns ``ctrl``."""
    ctrl.gains_in_use = MappingProxyType({key: _read_only(value) for key, value in gains.items()})
    return ctrl
