"""Figures for people: a joint quantity with its unit, the SI prefix chosen by its magnitude.

One home for how the command line and the tables print lengths, angles, efforts and rates:
three significant figures, in µm / mm / m (prismatic joints) or µrad / mrad / rad (revolute),
so that 3e-7 m reads ``0.3 µm``, never ``0.0003 mm``.
"""
from __future__ import annotations

import math
from typing import Sequence

__all__ = ["EFFORT", "position", "positions", "effort", "rate", "joint_units_label"]

#: Effort unit per joint unit: N on a prismatic joint (m), N·m on a revolute one (rad).
EFFORT = {"m": "N", "rad": "N·m"}

_PREFIXES = ((1.0, ""), (1e-3, "m"), (1e-6, "µ"))  # no nm: an encoder count is 0.1 µm or more


def position(value: float, unit: str, digits: int = 3) -> str:
    """``value`` (m or rad) with the prefix its magnitude needs: ``position(2.155e-05, "m") == "21.6 µm"``.

    Parameters
    ----------
    value : float
        In SI (m or rad).
    unit : {"m", "rad"}
    digits : int
        Significant figures (default 3).

    Returns
    -------
    str
        ``"—"`` for None; ``"nan m"``/``"inf rad"`` as such; 0 as ``"0 m"``.
    """
    if value is None:
        return "—"
    v = float(value)
    if not math.isfinite(v) or v == 0.0:
        return f"{v:g} {unit}"
    for scale, prefix in _PREFIXES:
        if abs(v) >= 0.9995 * scale or scale == _PREFIXES[-1][0]:
            return f"{v / scale:.{digits}g} {prefix}{unit}"
    raise AssertionError("unreachable")  # pragma: no cover


def positions(values: Sequence[float], units: Sequence[str], digits: int = 3) -> str:
    """``[21.6 µm, 0.315 mrad]``: one :func:`position` per joint, for status lines."""
    return "[" + ", ".join(position(v, u, digits) for v, u in zip(values, units)) + "]"


def effort(value: float, unit: str, digits: int = 4) -> str:
    """An effort (N or N·m by the joint's unit ``"m"`` or ``"rad"``), ``digits`` significant figures."""
    return "—" if value is None else f"{float(value):.{digits}g} {EFFORT[unit]}"


def rate(value: float, unit: str, digits: int = 4) -> str:
    """An effort per second (chattering: the total variation of u per second), N/s or N·m/s."""
    return "—" if value is None else f"{float(value):.{digits}g} {EFFORT[unit]}/s"


def joint_units_label(units: Sequence[str]) -> str:
    """``"m"``, ``"rad"`` or ``"m or rad"``: the unit of a per-joint array of positions."""
    kinds = sorted(set(units))
    return kinds[0] if len(kinds) == 1 else " or ".join(kinds)
