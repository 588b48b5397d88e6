"""Helpers shared by the terms: the sign function option, parameter checks, and a term built from its gains."""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np
from numpy.typing import ArrayLike

from .._jit import law
from .._validate import joint_array, per_joint

SIGN_KINDS = ("tanh", "exact")


def set_field(obj: object, name: str, value: object) -> None:
    """Assign to a frozen dataclass field during ``__post_init__``."""
    object.__setattr__(obj, name, value)


def check_n_joints(owner: str, n_joints: object) -> int:
    """``n_joints`` must be a positive integer."""
    if isinstance(n_joints, bool) or not isinstance(n_joints, (int, np.integer)) or n_joints < 1:
        raise ValueError(f"{owner}.n_joints must be an integer >= 1; got {n_joints!r}")
    return int(n_joints)


def check_sign(owner: str, sign: str, boundary_layer: ArrayLike, n: int) -> np.ndarray:
    """Validate the ``sign`` option and return 1/δ, shape ``(n,)``.

    ``sign="tanh"`` uses tanh(s/δ) with boundary layer δ > 0 per joint;
    ``sign="exact"`` uses sgn(s) (δ is then ignored but still validated).
    """
    if sign not in SIGN_KINDS:
        raise ValueError(f"{owner}.sign must be one of {SIGN_KINDS}; got {sign!r}")
    delta = per_joint(f"{owner}.boundary_layer", boundary_layer, n, rule="> 0")
    inv = 1.0 / delta
    inv.setflags(write=False)
    return inv


@law
def smooth_sign(x, exact, inv_delta):
    """sgn(x) if ``exact`` else tanh(x/δ) (δ = 1/``inv_delta``), element-wise."""
    if exact:
        return np.sign(x)
    return np.tanh(x * inv_delta)


def sign_of(x: np.ndarray, exact: bool, inv_delta: np.ndarray) -> np.ndarray:
    """:func:`smooth_sign` on arrays, shape like ``x``."""
    return smooth_sign.py_func(x, exact, inv_delta)


@law
def leaky_rate(drive, est, rate, rate_leak):
    """θ̂̇ = γ ψ − γ σ θ̂: an adaptation law with its drive ψ (regressor × s) and σ-modification."""
    return rate * drive - rate_leak * est


def check_choice(owner: str, value: str, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise ValueError(f"{owner} must be one of {choices}; got {value!r}")
    return value


def check_exponent(owner: str, value: ArrayLike, n: int) -> np.ndarray:
    """A per-joint exponent strictly inside (0, 1)."""
    arr = per_joint(owner, value, n)
    if not np.all((arr > 0) & (arr < 1)):
        raise ValueError(f"{owner} must be in (0, 1); got {np.array2string(arr, separator=', ')}")
    return arr


def upper_limit(owner: str, value: ArrayLike, n: int, columns: int | None = None) -> np.ndarray:
    """A per-joint upper bound of a projection: > 0, ``inf`` allowed (no bound), NaN refused.

    Shape ``(n,)`` or ``(n, columns)`` (a scalar, or a length-``columns`` vector, is broadcast).
    """
    arr = joint_array(owner, value, n, columns)
    if np.any(np.isnan(arr)) or not np.all(arr > 0):
        raise ValueError(f"{owner} must be > 0 (inf: no bound); got {np.array2string(arr, separator=', ')}")
    arr.setflags(write=False)
    return arr


@law
def box_step(x, x_dot, dt, lower, upper):
    """One explicit-Euler step of an estimate, projected onto ``lower ≤ x ≤ upper`` (a box clip)."""
    return np.minimum(np.maximum(x + dt * x_dot, lower), upper)


def from_gains(cls: type, n_joints: int, gains: Mapping[str, Any], **shared: Any):
    """Term ``cls`` built by keyword from a controller's flat gain table.

    Each field that ``cls.TABLE_KEYS`` names takes the gain ``TABLE_KEY`` of ``gains``
    (:class:`~adaptive_rb.terms.FunnelBoundary` ``final`` is ``funnel_final``, written ``final`` in
    ``[controllers.NAME.funnel]``); ``shared`` gives the other fields (gains without the term's prefix, such
    as ``sign``, and objects such as the funnel compensator's ``boundary``).

    Raises
    ------
    KeyError
        ``gains`` lacks a gain of the term (named with its field).
    TypeError
        A field given both by the table and in ``shared``.
    """
    kw = {}
    for field, key in cls.TABLE_KEYS:
        flat = f"{cls.TABLE}_{key}"
        if flat not in gains:
            raise KeyError(f"{cls.__name__}.{field}: the gain table has no {flat!r}")
        kw[field] = gains[flat]
    twice = sorted(set(kw) & set(shared))
    if twice:
        raise TypeError(f"{cls.__name__}: {twice} given both by the gain table and as keywords")
    return cls(n_joints, **kw, **shared)
