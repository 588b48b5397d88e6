"""Shared input handling for the controllers: cheap checks on the hot path, full messages on failure."""
from __future__ import annotations

import math

import numpy as np

from .._validate import state_vector
from ..reference import Reference

_NAMES = ("q", "v", "ref.q", "ref.v", "ref.a")


def read_inputs(owner: str, n: int, shape: tuple[int, ...] | None, t: float, q, v,
                ref: Reference) -> tuple[np.ndarray, ...]:
    """Return ``q, v, q_d, v_d, a_d`` as float arrays after checking shape and finiteness.

    ``q`` and ``v`` must have ``shape`` (``(n,)`` or ``(B, n)``; any of these when
    ``shape`` is None); each reference array has that shape or ``(n,)`` (one
    reference shared by a batch). One finiteness test runs per call; the
    detailed message (input, joint, t) is built only on failure.
    """
    arrs = (np.asarray(q, dtype=float), np.asarray(v, dtype=float), np.asarray(ref.q, dtype=float),
            np.asarray(ref.v, dtype=float), np.asarray(ref.a, dtype=float))
    qs = arrs[0].shape
    if shape is None:
        ok = qs == (n,) or (len(qs) == 2 and qs[1] == n)
        shape = qs
    else:
        ok = qs == shape
    ok = ok and arrs[1].shape == shape and all(a.shape == shape or a.shape == (n,) for a in arrs[2:])
    if not ok:
        _explain_shape(owner, n, shape, arrs)
    if not math.isfinite(np.concatenate(arrs, axis=None).sum()):  # NaN or inf somewhere (or an overflowing sum of huge finite values)
        for name, a in zip(_NAMES, arrs):
            state_vector(name, a, n, t=t, batch=True)
    return arrs


def _explain_shape(owner: str, n: int, shape: tuple[int, ...], arrs: tuple[np.ndarray, ...]) -> None:
    for name, a in zip(_NAMES, arrs):
        state_vector(name, a, n, batch=True)  # raises on a wrong trailing size or ndim
    want = f"{shape} or ({n},)"
    got = ", ".join(f"{name} {a.shape}" for name, a in zip(_NAMES, arrs))
    raise ValueError(f"{owner}.update: q and v must have shape {shape} (the controller's batch, fixed at "
                     f"the first update or reset(batch=B)) and each reference array {want}; got {got}")


def batch_of(shape: tuple[int, ...]) -> tuple[int, ...]:
    """The batch part of a state shape: ``()`` for ``(n,)``, ``(B,)`` for ``(B, n)``."""
    return tuple(shape[:-1])


def frozen(a: np.ndarray) -> np.ndarray:
    """A read-only copy."""
    out = np.array(a, copy=True)
    out.setflags(write=False)
    return out


def check_batch(owner: str, batch: int | None) -> tuple[int, ...] | None:
    if batch is None:
        return None
    if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
        raise ValueError(f"{owner}.reset: batch must be an integer >= 1 or None; got {batch!r}")
    return (int(batch),)
