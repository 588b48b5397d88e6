"""The plants of a Monte-Carlo study: per-run draws around a preset's plant, and their batch.

Distributions (p = ``perturb`` in [0, 1); every factor independent, per run, and per
joint where the parameter is per joint):

============================  ==========================================================
parameter                     drawn value
============================  ==========================================================
inertia scale α (per run)     U[1 − p, 1 + p]; every link mass and inertia and the armature × α
Coulomb friction F_c          F_c × U[1 − p, 1 + p]
static friction F_s           max(F_s × U[1 − p, 1 + p], drawn F_c)  (keeps F_s ≥ F_c)
viscous friction F_v          F_v × U[1 − p, 1 + p]
Stribeck velocity v_s         v_s × k^U[−1, 1] per joint, k = ``stribeck_range`` (default 2:
                              log-uniform in [v_s/2, 2 v_s]; p = 0 or k = 1: nominal)
deadzone d_r, d_l             each × U[1 − p, 1 + p] (signs kept; slopes nominal)
disturbance (per joint)       constant, amplitude and step × one factor U[0, 1 + p]
                              (p = 0: nominal); frequency, phase, step time nominal
saturation, sensor levels     nominal
sensor noise seed             an independent seed per run (from ``seed``)
payload (optional)            U[0, payload] kg point mass on the last link (per-run models)
delay, current loop,          nominal: the preset's, on every run
transmission, hard stops
============================  ==========================================================

All parameters are drawn up front from ``seed``, then split into chunks, so a fixed
seed gives the same numbers whatever the split and the number of Dask workers.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # the heavy imports (Pinocchio) wait until a study runs, so the CLI starts fast
    from ..batch import BatchPlant
    from ..presets import Preset

__all__ = ["PlantDraws", "draw_plants", "with_payload", "PERTURBATION", "as_preset"]

PERTURBATION = {
    "inertia_scale": "alpha ~ U[1-p, 1+p] per run: all link masses, inertias and the armature x alpha",
    "coulomb": "F_c x U[1-p, 1+p] per joint",
    "static": "max(F_s x U[1-p, 1+p], F_c drawn) per joint",
    "viscous": "F_v x U[1-p, 1+p] per joint",
    "stribeck_velocity": "v_s x k^U[-1, 1] per joint, k = stribeck_range (default 2: v_s/2 to 2 v_s; nominal for "
                         "p = 0)",
    "deadzone": "d_r and d_l each x U[1-p, 1+p] per joint (signs kept, slopes nominal)",
    "disturbance": "constant, amplitude, step x U[0, 1+p] per joint (nominal for p = 0)",
    "saturation": "nominal",
    "sensor": "nominal levels; independent noise seed per run",
    "payload": "optional: U[0, payload] kg point mass at the last joint frame (per-run models, slower path)",
}


def as_preset(preset: str | Path | Preset) -> Preset:
    from ..presets import Preset, load_preset

    return preset if isinstance(preset, Preset) else load_preset(preset)


@dataclass
class PlantDraws:
    """Per-run multipliers and seeds around a preset's plant (see the module table).

    Attributes
    ----------
    perturb : float
    seed : int
    inertia_scale : ndarray, shape (R,)
    coulomb, static, viscous, deadzone_right, deadzone_left, disturbance : ndarray, shape (R, n)
        Drawn values (absolute for friction and deadzone; the disturbance factor).
    sensor_seed : ndarray of int, shape (R,)
    payload : ndarray, shape (R,), optional
        kg.
    stribeck_velocity : ndarray, shape (R, n), optional
        Drawn v_s, m/s or rad/s (None: the preset's, on every run).
    """

    perturb: float
    seed: int
    inertia_scale: np.ndarray
    coulomb: np.ndarray
    static: np.ndarray
    viscous: np.ndarray
    deadzone_right: np.ndarray
    deadzone_left: np.ndarray
    disturbance: np.ndarray
    sensor_seed: np.ndarray
    payload: np.ndarray | None = None
    stribeck_velocity: np.ndarray | None = None

    @property
    def runs(self) -> int:
        return int(self.inertia_scale.shape[0])

    def take(self, index) -> "PlantDraws":
        """The draws of runs ``index``."""
        return PlantDraws(self.perturb, self.seed,
                          **{k: getattr(self, k)[index] for k in ("inertia_scale", "coulomb", "static", "viscous",
                                                                  "deadzone_right", "deadzone_left", "disturbance",
                                                                  "sensor_seed")},
                          payload=None if self.payload is None else self.payload[index],
                          stribeck_velocity=None if self.stribeck_velocity is None else
                          self.stribeck_velocity[index])

    def repeat(self, times: int) -> "PlantDraws":
        """Every run ``times`` times in a row-block layout (block b is a copy of all runs)."""
        idx = np.tile(np.arange(self.runs), times)
        return self.take(idx)

    def batch_plant(self, preset: str | Preset, num_threads: int | None = None,
                    stick_solver: str = "batched") -> BatchPlant:
        """The :class:`~adaptive_rb.batch.BatchPlant` of these runs (options as in BatchPlant)."""
        from ..batch import BatchPlant
        from ..plant import Plant, stages as _stages
        from ..plant.batch import _stacked_drives

        preset = as_preset(preset)
        nominal = preset.build_plant()
        refused = _stages.refusal(nominal, "draws", plant_type=Plant)  # the draws' allow-list (stages.SUPPORTS)
        if refused is not None:
            raise ValueError(f"preset {str(preset.path)!r}: {refused}")
        R = self.runs
        fr = nominal.friction
        kw: dict[str, Any] = {}
        kind = None
        if fr is not None:
            kind = "tustin" if type(fr).__name__ == "TustinFriction" else "lugre"
            kw.update(coulomb=self.coulomb, static=self.static, viscous=self.viscous,
                      stribeck_velocity=fr.stribeck_velocity if self.stribeck_velocity is None else
                      self.stribeck_velocity)
            if kind == "lugre":
                kw.update(stiffness=fr.stiffness, damping=fr.damping)
        if nominal.deadzone is not None:
            dz = nominal.deadzone
            kw["deadzone"] = {"right": self.deadzone_right, "left": self.deadzone_left,
                              "slope_right": dz.slope_right, "slope_left": dz.slope_left}
        if nominal.saturation is not None:
            kw["saturation"] = nominal.saturation.limit
        d = nominal.disturbance
        kw["disturbance"] = {"constant": d.constant * self.disturbance, "amplitude": d.amplitude * self.disturbance,
                             "step": d.step * self.disturbance, "frequency": d.frequency, "phase": d.phase,
                             "step_time": d.step_time}
        s = nominal.sensor
        kw["sensor"] = {"resolution": s.resolution, "position_noise": s.position_noise,
                        "velocity_noise": s.velocity_noise, "velocity": s.velocity,
                        "velocity_cutoff": s.velocity_cutoff, "seed": self.sensor_seed}
        models = None
        if self.payload is not None and np.any(self.payload > 0):
            models = [with_payload(nominal.robot.model, m) for m in self.payload]
        # the preset's drive (delay, current loop, two-mass transmission) and hard stops, undrawn, on every run
        kw.update(_stacked_drives([nominal] * R, lambda get: np.full(R, get(nominal), dtype=float)))
        return BatchPlant(nominal.robot, R, friction=kind, inertia_scale=self.inertia_scale, models=models,
                          num_threads=num_threads, stick_solver=stick_solver, **kw)


def with_payload(model, mass: float):
    """A copy of ``model`` with a point mass ``mass`` (kg) at the origin of the last joint's frame."""
    import pinocchio as pin

    out = model.copy()
    j = out.njoints - 1
    out.inertias[j] = out.inertias[j] + pin.Inertia(float(mass), np.zeros(3), np.zeros((3, 3)))
    return out


def draw_plants(preset: str | Preset, runs: int, perturb: float = 0.3, seed: int = 0,
                payload: float = 0.0, stribeck_range: float = 2.0) -> PlantDraws:
    """Draw ``runs`` plants around ``preset`` (distributions in the module docstring).

    Parameters
    ----------
    preset : str or Preset
    runs : int
    perturb : float
        p in [0, 1).
    seed : int
    payload : float
        Largest payload, kg: a point mass U[0, payload] at the last joint's frame origin per
        run (0: none). A payload changes the model, so those runs use a model each (the
        slower path of :class:`~adaptive_rb.batch.BatchPlant`).
    stribeck_range : float
        k >= 1: each joint's Stribeck velocity × k^U[−1, 1] (log-uniform in [v_s/k, k v_s]) when
        p > 0; 1 (or p = 0) keeps it nominal. Drawn after every other parameter, so the other
        draws do not depend on it.

    Returns
    -------
    PlantDraws
    """
    from .._limits import MAX_RUNS, check_count, check_memory, check_seed

    runs = check_count("draw_plants.runs (--runs)", runs, MAX_RUNS, why="plants of one study")
    seed = check_seed("draw_plants.seed (--seed)", seed)
    p = float(perturb)
    if not 0.0 <= p < 1.0:
        raise ValueError(f"draw_plants.perturb must be in [0, 1); got {perturb!r}")
    k = _stribeck_range(stribeck_range)
    preset = as_preset(preset)
    nominal = preset.build_plant()
    R, n = int(runs), nominal.n_joints
    # the draws (8 arrays of (R, n)) and, per controller, the per-run figures of merit (about 4 of (R, n))
    check_memory(f"draw_plants.runs (--runs) = {R} plants of {n} joints", 8.0 * R * (2 + 12 * n) * 2,
                 "Run fewer plants per study (studies of different seeds can be pooled)")
    rng = np.random.default_rng(seed)
    lo, hi = 1.0 - p, 1.0 + p
    # fixed draw order: every array is drawn in full, whatever the plant has
    alpha = rng.uniform(lo, hi, R)
    f_c, f_s, f_v = (rng.uniform(lo, hi, (R, n)) for _ in range(3))
    f_r, f_l = (rng.uniform(lo, hi, (R, n)) for _ in range(2))
    f_d = rng.uniform(0.0, hi, (R, n)) if p > 0 else np.ones((R, n))
    seeds = rng.integers(0, 2**31 - 1, R)
    fr = nominal.friction
    coulomb = (fr.coulomb if fr is not None else 0.0) * f_c
    static = np.maximum((fr.static if fr is not None else 0.0) * f_s, coulomb)
    viscous = (fr.viscous if fr is not None else 0.0) * f_v
    dz = nominal.deadzone
    right = (dz.right if dz is not None else 0.0) * f_r
    left = (dz.left if dz is not None else 0.0) * f_l
    if payload < 0:
        raise ValueError(f"draw_plants.payload must be >= 0 kg; got {payload!r}")
    load = rng.uniform(0.0, payload, R) if payload > 0 else None  # drawn after the others: they do not move
    v_s = None
    if fr is not None and p > 0 and k > 1:  # drawn last: every other draw is the same whatever k is
        v_s = np.asarray(fr.stribeck_velocity, dtype=float) * k ** rng.uniform(-1.0, 1.0, (R, n))
    return PlantDraws(p, int(seed), alpha, coulomb, static, viscous, right, left, f_d, seeds, load, v_s)


def _stribeck_range(value) -> float:
    """k of the Stribeck velocity's draw: a finite number >= 1 (refused otherwise, naming the parameter)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"draw_plants.stribeck_range must be a number >= 1 (v_s x k^U[-1, 1]); got {value!r}")
    k = float(value)
    if not (np.isfinite(k) and k >= 1.0):
        raise ValueError(f"draw_plants.stribeck_range must be finite and >= 1 (v_s x k^U[-1, 1]); got {value!r}")
    return k
