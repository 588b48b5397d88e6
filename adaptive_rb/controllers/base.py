"""The controller contract and its conformance checker.

A controller is any object with

- ``n_joints`` (int) and ``dt`` (control period, s);
- ``reset()``: back to the initial estimates;
- ``update(t, q, v, ref) -> u``: the command, shape ``(n,)``, for measured
  ``q``, ``v`` (shape ``(n,)``, or ``(B, n)`` for a batch of plants) and a
  :class:`~adaptive_rb.reference.Reference`;
- ``diagnostics``: a dict of arrays describing the last update (logged by the
  simulator every control step); shapes fixed after the first update.
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ..reference import Reference

__all__ = ["Controller", "check_controller"]


@runtime_checkable
class Controller(Protocol):
    n_joints: int
    dt: float

    def reset(self) -> None: ...

    def update(self, t: float, q: np.ndarray, v: np.ndarray, ref: Reference) -> np.ndarray: ...

    @property
    def diagnostics(self) -> dict[str, np.ndarray]: ...


def check_controller(ctrl: Controller, *, steps: int = 50, seed: int = 0, scale: float = 0.1) -> None:
    """Raise AssertionError unless ``ctrl`` honours the contract.

    Checks: output shape ``(n,)`` and finite; inputs untouched; diagnostics
    finite with fixed shapes; ``reset()`` reproduces the same commands bit for bit.
    """
    n = ctrl.n_joints
    rng = np.random.default_rng(seed)
    qs = rng.normal(scale=scale, size=(steps, n))
    vs = rng.normal(scale=scale, size=(steps, n))
    refs = [Reference(*(rng.normal(scale=scale, size=n) for _ in range(3))) for _ in range(steps)]

    def run():
        ctrl.reset()
        out, shapes = [], None
        for k in range(steps):
            q, v, ref = qs[k].copy(), vs[k].copy(), refs[k]
            ref_copy = Reference(ref.q.copy(), ref.v.copy(), ref.a.copy())
            u = np.asarray(ctrl.update(k * ctrl.dt, q, v, ref))
            if u.shape != (n,):
                raise AssertionError(f"update returned shape {u.shape}, expected ({n},)")
            if not np.all(np.isfinite(u)):
                raise AssertionError(f"update returned a non-finite command at step {k}: {u}")
            if not (np.array_equal(q, qs[k]) and np.array_equal(v, vs[k])
                    and all(np.array_equal(a, b) for a, b in zip(ref, ref_copy))):
                raise AssertionError("update mutated its inputs")
            diag = {key: np.array(val) for key, val in ctrl.diagnostics.items()}
            for key, val in diag.items():
                if not np.all(np.isfinite(val)):
                    raise AssertionError(f"diagnostic {key!r} is not finite at step {k}")
            s = {key: val.shape for key, val in diag.items()}
            if shapes is None:
                shapes = s
            elif s != shapes:
                raise AssertionError(f"diagnostic shapes changed at step {k}: {shapes} -> {s}")
            out.append(u.copy())
        return np.array(out)

    first, second = run(), run()
    if not np.array_equal(first, second):
        raise AssertionError("reset() does not reproduce the run bit for bit")
