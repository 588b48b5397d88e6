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


def stack_parameters(cls, controllers, runs, names: tuple[str, ...], shared: tuple[str, ...] = ()):
    """A new ``cls`` over the rows of ``controllers`` (each exactly a ``cls``): controller i's parameters
    ``names`` (each shape (n,) or (n, m)) repeated on ``runs[i]`` consecutive rows, shape (rows, n) or
    (rows, n, m), so one vectorised update computes every controller's law on its own rows (the laws broadcast
    a per-row parameter as they do a per-joint one: the same numbers); the attributes ``shared`` (settings that
    choose the law, which the caller has checked are equal) taken from the first; reset to ``batch=rows``.

    Raises
    ------
    ValueError
        No controllers, a count of runs per controller that is not one integer >= 1 each, a controller of
        another class, or another ``n_joints`` or ``dt`` than the first's.
    """
    owner = f"{cls.__name__}.stacked"
    ctrls = list(controllers)
    runs = list(runs)
    if not ctrls or len(runs) != len(ctrls) or any(isinstance(r, bool) or not isinstance(r, (int, np.integer))
                                                   or r < 1 for r in runs):
        raise ValueError(f"{owner}: runs must give one integer >= 1 per controller ({len(ctrls)}); got {runs!r}")
    first = ctrls[0]
    for i, c in enumerate(ctrls):
        if type(c) is not cls:
            raise ValueError(f"{owner}: controller {i} is a {type(c).__name__}, not a {cls.__name__}")
        if c.n_joints != first.n_joints or c.dt != first.dt:
            raise ValueError(f"{owner}: controller {i} has n_joints = {c.n_joints}, dt = {c.dt:g} s; every one "
                             f"must have those of controller 0 ({first.n_joints}, {first.dt:g} s)")
    out = object.__new__(cls)
    out.n_joints, out.dt = first.n_joints, first.dt
    counts = np.asarray(runs, dtype=np.int64)
    for name in names:
        setattr(out, name, np.repeat(np.stack([np.asarray(getattr(c, name), dtype=float) for c in ctrls]), counts,
                                     axis=0))
    for name in shared:
        setattr(out, name, getattr(first, name))
    out._rows = int(counts.sum())
    out.reset(batch=out._rows)
    return out


def check_rows(owner: str, rows: int | None, batch: tuple[int, ...] | None) -> None:
    """Refuse a ``reset(batch=...)`` of a stacked controller (``rows`` not None) other than its rows."""
    if rows is not None and batch != (rows,):
        raise ValueError(f"{owner}.reset: a stacked controller runs its {rows} rows (batch={rows}); got "
                         f"batch={None if batch is None else batch[0]}")


def check_batch(owner: str, batch: int | None) -> tuple[int, ...] | None:
    if batch is None:
        return None
    if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
        raise ValueError(f"{owner}.reset: batch must be an integer >= 1 or None; got {batch!r}")
    return (int(batch),)
