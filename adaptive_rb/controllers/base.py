"""The controller contract and its conformance checker.

A controller is any object with

- ``n_joints`` (int) and ``dt`` (control period, s);
- ``reset()``: back to the initial estimates;
- ``update(t, q, v, ref) -> u``: the command, shape ``(n,)``, for measured
  ``q``, ``v`` (shape ``(n,)``, or ``(B, n)`` for a batch of plants) and a
  :class:`~adaptive_rb.reference.Reference`;
- ``diagnostics``: a dict of arrays describing the last update (logged by the
  simulator every control step); shapes fixed after the first update.

**What the simulators guarantee and require.**

- **Inputs are copies.** :func:`adaptive_rb.simulate`, its compiled loop and
  :func:`adaptive_rb.batch.simulate_batch` pass the ``update`` of any controller not
  defined in adaptive_rb (``module:Class``, ``register``, a subclass overriding
  ``update``) fresh, writable float64 copies of ``q``, ``v``, ``ref.q``, ``ref.v`` and
  ``ref.a`` at every call: editing them in place changes only its own copy, never the
  plant, the log, the metrics or another group's inputs. Copies rather than read-only
  views: a compiled controller keeps the argument types it was compiled for, and one that
  uses its inputs as scratch space keeps working. The built-in controllers,
  which :func:`check_controller` holds to leaving their inputs untouched (tested for each),
  get the log's rows (:func:`adaptive_rb.simulate.shares_inputs`).
- **The command holds real numbers**, shape ``(n,)`` (``(B, n)`` in a batch): a command
  of dtype complex, str, bytes, bool or object is refused by name (TypeError), never
  cast; NaN or inf ends the run as diverged.
- **Failures keep the log.** An exception raised by ``reset()`` or ``update`` (and
  ``SystemExit``, raised again as :class:`adaptive_rb.simulate.ExitInsideRun`) ends the
  run with ``meta["status"] = "error"`` and the log of the steps before it on the
  exception's ``.result``; ``adaptive-rb run``/``compare`` report it with its time and
  save the partial log. ``KeyboardInterrupt`` ends it as "interrupted" (the log so far
  is returned).

**The batched contract.**
:func:`adaptive_rb.batch.simulate_batch` (``montecarlo``, ``tune``) runs
B plants in lockstep. It calls ``reset(batch=B_c)`` once before the first step, where
``B_c`` is the number of consecutive runs the controller drives (all B, or its group's
size when one controller per group is given), and then, every control step,
``update(t, q, v, ref)`` with ``q``, ``v`` of shape ``(B_c, n)`` (the rows of its runs) and
``ref`` one shared :class:`~adaptive_rb.reference.Reference` of shape ``(n,)`` arrays
(broadcast over the rows). It must return ``(B_c, n)``: row r is run r's command; any
other shape is refused, never broadcast. Rows of runs that have diverged keep receiving
their last finite position and zero velocity, and their commands are ignored. A
controller that only supports single runs may accept ``reset()`` without ``batch``;
then only :func:`adaptive_rb.simulate` can run it. The built-in controllers accept
``reset(batch=None)``: ``batch=B`` fixes the batch size, ``None`` lets the first
``update`` fix it.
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
