"""The plant's side: a robot, its servo and drive effects, and the step that integrates them, single or batched.

What a controller acts on, and nothing of the controller: every simulation path (the Python loop,
the compiled loop, the batch) takes its plant from here.

The package's modules
---------------------
* :mod:`~adaptive_rb.plant.nonlinearities`: the servo effects (:class:`TustinFriction`,
  :class:`LuGreFriction`, :class:`Deadzone`, :class:`Saturation`, :class:`Sensor`,
  :class:`Disturbance`) and the one home of their laws (``stribeck``, ``tustin``, ``lugre_z_dot``,
  ``breakaway``, ``saturate``, ``deadzone``, ``quantize``, ``difference``, ``lowpass``,
  ``disturbance``);
* :mod:`~adaptive_rb.plant.transmission`: the drive effects a design leaves out (:class:`InputDelay`,
  :class:`CurrentLoop`, :class:`Transmission` with backlash) held by a :class:`Drive`, and their laws;
* :mod:`~adaptive_rb.plant.stages`: the plant's step declared once (``STAGES``), each path's allow-list
  (``SUPPORTS``) and ``refusal``, the check every path makes;
* :mod:`~adaptive_rb.plant.integrators`: RK4 and semi-implicit Euler;
* :mod:`~adaptive_rb.plant.rigid`: :class:`Plant` (robot + effects → acceleration), stick–slip
  resolution, hard-stop impacts (:func:`stop_impulse`) and resting contact, one integration step;
* :mod:`~adaptive_rb.plant.batch`: :class:`BatchPlant`, B plants of one robot with their parameters as
  (B, n) arrays (the fast path on one shared model, or one model per run), :func:`scaled_robot`;
* :mod:`~adaptive_rb.plant.batch_dynamics`: ``BatchDynamics``, the vectorised rigid step (ABA on
  Pinocchio's ``ModelPool`` or per run, stick–slip rows, zero crossings);
* :mod:`~adaptive_rb.plant._rowstep`: the batch's Tustin stick–slip step as one compiled state machine
  per run, driven one ``abaInParallel`` round at a time;
* :mod:`~adaptive_rb.plant.batch_drive`: the drive effects and hard stops of the runs of a batch that
  have them (``BatchDrive``, ``BatchStops``), through :mod:`~adaptive_rb.plant.transmission`'s laws.

The compiled kernels of the step (``adaptive_rb.plant._kernels``, with ``_crossings`` and ``_constrained``)
call the laws above; the loops that drive a plant live in :mod:`adaptive_rb.simulate` and
:mod:`adaptive_rb.batch` (``simulate_batch``).

This package re-exports the objects a user builds. The laws are reached through their home module
(``adaptive_rb.plant.nonlinearities.stribeck``), where a law replaced is the one every path runs.
"""
from .nonlinearities import Deadzone, Disturbance, LuGreFriction, Saturation, Sensor, TustinFriction
from .transmission import CurrentLoop, Drive, DriveState, InputDelay, Transmission
from .rigid import Plant, PlantState, breakaway_joint, constrained_acceleration, stop_impulse
from .batch import BatchPlant, default_threads, scaled_robot

__all__ = ["Plant", "PlantState", "constrained_acceleration", "breakaway_joint", "stop_impulse",
           "TustinFriction", "LuGreFriction", "Deadzone", "Saturation", "Sensor", "Disturbance",
           "InputDelay", "CurrentLoop", "Transmission", "Drive", "DriveState",
           "BatchPlant", "scaled_robot", "default_threads"]
