"""Batched simulation: B plants in lockstep, one vectorised controller, batched rigid-body dynamics.

Run k of a batch is :func:`~adaptive_rb.simulate.simulate` on ``plant.plant(k)``.

* :mod:`~adaptive_rb.plant.batch`: :class:`BatchPlant` (parameters per run, the fast path) and
  :func:`scaled_robot`;
* :mod:`~adaptive_rb.plant.batch_dynamics`: the vectorised plant step (``ModelPool``, ``abaInParallel``, stick–slip);
* :mod:`~adaptive_rb.plant.batch_drive`: the drive effects (delay, current loop, two-mass transmission) through the
  laws of :mod:`adaptive_rb.plant.transmission` on (B, n) arrays, and the hard stops run by run;
* :mod:`~adaptive_rb.batch.lockstep`: :func:`simulate_batch`, the closed loops;
* :mod:`~adaptive_rb.batch.result`: :class:`BatchResult`.
"""
from .lockstep import simulate_batch
from ..plant.batch import BatchPlant, default_threads, scaled_robot
from .result import BatchResult

__all__ = ["BatchPlant", "BatchResult", "simulate_batch", "scaled_robot", "default_threads"]
