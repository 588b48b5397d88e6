"""Batched simulation: B plants in lockstep, one vectorised controller, batched rigid-body dynamics.

Run k of a batch is :func:`~adaptive_rb.simulate.simulate` on ``plant.plant(k)``. This package is the loop
and its result:

* :mod:`~adaptive_rb.batch.lockstep`: :func:`simulate_batch`, the closed loops;
* :mod:`~adaptive_rb.batch.result`: :class:`BatchResult`.

The batched plant is on the plant's side (:mod:`adaptive_rb.plant`), with the single one:

* :mod:`~adaptive_rb.plant.batch`: :class:`BatchPlant` (parameters per run, the fast path) and
  :func:`scaled_robot`, re-exported here;
* :mod:`~adaptive_rb.plant.batch_dynamics`: the vectorised plant step (``ModelPool``, ``abaInParallel``, stick–slip);
* :mod:`~adaptive_rb.plant.batch_drive`: the drive effects (delay, current loop, two-mass transmission) through the
  laws of :mod:`adaptive_rb.plant.transmission` on (B, n) arrays, and the hard stops run by run.
"""
from ..plant.batch import BatchPlant, default_threads, scaled_robot
from .lockstep import simulate_batch
from .result import BatchResult

__all__ = ["BatchPlant", "BatchResult", "simulate_batch", "scaled_robot", "default_threads"]
