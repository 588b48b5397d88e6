"""Monte-Carlo robustness studies and gain sweeps on batched simulations, locally or on Dask.

Distributions (p = ``perturb`` in [0, 1); every factor independent, per run, and per
joint where the parameter is per joint):

============================  ==========================================================
parameter                     drawn value
============================  ==========================================================
inertia scale α (per run)     U[1 − p, 1 + p]; every link mass and inertia and the armature × α
Coulomb friction F_c          F_c × U[1 − p, 1 + p]
static friction F_s           max(F_s × U[1 − p, 1 + p], drawn F_c)  (keeps F_s ≥ F_c)
viscous friction F_v          F_v × U[1 − p, 1 + p]
Stribeck velocity v_s         nominal
deadzone d_r, d_l             each × U[1 − p, 1 + p] (signs kept; slopes nominal)
disturbance (per joint)       constant, amplitude and step × one factor U[0, 1 + p]
                              (p = 0: nominal); frequency, phase, step time nominal
saturation, sensor levels     nominal
sensor noise seed             an independent seed per run (from ``seed``)
payload (optional)            U[0, payload] kg point mass on the last link (per-run models)
============================  ==========================================================

All parameters are drawn up front from ``seed``, then split into chunks, so a fixed
seed gives the same numbers whatever the split and the number of Dask workers.
"""
from __future__ import annotations

import itertools
import json
import math
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the heavy imports (Pinocchio) wait until a study runs, so the CLI starts fast
    from matplotlib.figure import Figure

    from .batch import BatchPlant
    from .presets import Preset

__all__ = ["PlantDraws", "draw_plants", "run_study", "StudyResult", "sweep", "SweepResult", "PERTURBATION",
           "add_subparser", "main", "gain_sets", "plot_study", "with_payload"]

PERTURBATION = {
    "inertia_scale": "alpha ~ U[1-p, 1+p] per run: all link masses, inertias and the armature x alpha",
    "coulomb": "F_c x U[1-p, 1+p] per joint",
    "static": "max(F_s x U[1-p, 1+p], F_c drawn) per joint",
    "viscous": "F_v x U[1-p, 1+p] per joint",
    "stribeck_velocity": "nominal",
    "deadzone": "d_r and d_l each x U[1-p, 1+p] per joint (signs kept, slopes nominal)",
    "disturbance": "constant, amplitude, step x U[0, 1+p] per joint (nominal for p = 0)",
    "saturation": "nominal",
    "sensor": "nominal levels; independent noise seed per run",
    "payload": "optional: U[0, payload] kg point mass at the last joint frame (per-run models, slower path)",
}

DEFAULT_CONTROLLERS = ("adaptive", "robust_adaptive")


def _preset(preset: str | Path | Preset) -> Preset:
    from .presets import Preset, load_preset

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

    @property
    def runs(self) -> int:
        return int(self.inertia_scale.shape[0])

    def take(self, index) -> "PlantDraws":
        """The draws of runs ``index``."""
        return PlantDraws(self.perturb, self.seed,
                          **{k: getattr(self, k)[index] for k in ("inertia_scale", "coulomb", "static", "viscous",
                                                                  "deadzone_right", "deadzone_left", "disturbance",
                                                                  "sensor_seed")},
                          payload=None if self.payload is None else self.payload[index])

    def repeat(self, times: int) -> "PlantDraws":
        """Every run ``times`` times in a row-block layout (block b is a copy of all runs)."""
        idx = np.tile(np.arange(self.runs), times)
        return self.take(idx)

    def batch_plant(self, preset: str | Preset, num_threads: int | None = None,
                    stick_solver: str = "batched") -> BatchPlant:
        """The :class:`~adaptive_rb.batch.BatchPlant` of these runs (options as in BatchPlant)."""
        from .batch import BatchPlant

        preset = _preset(preset)
        nominal = preset.build_plant()
        if nominal.unmodelled:  # the batch has no delay, current loop or transmission: refuse, never drop them
            raise ValueError(f"preset {str(preset.path)!r}: plant.delay, plant.current_loop and plant.transmission "
                             f"are not supported by the batched Monte-Carlo study; unset them (adaptive-rb "
                             f"margins studies them)")
        R = self.runs
        fr = nominal.friction
        kw: dict[str, Any] = {}
        kind = None
        if fr is not None:
            kind = "tustin" if type(fr).__name__ == "TustinFriction" else "lugre"
            kw.update(coulomb=self.coulomb, static=self.static, viscous=self.viscous,
                      stribeck_velocity=fr.stribeck_velocity)
            if kind == "lugre":
                kw.update(stiffness=fr.stiffness, damping=fr.damping)
        if nominal.deadzone is not None:
            dz = nominal.deadzone
            kw["deadzone"] = {"right": self.deadzone_right, "left": self.deadzone_left,
                              "slope_right": dz.slope_right, "slope_left": dz.slope_left}
        if nominal.saturation is not None:
            kw["saturation"] = nominal.saturation.limit
        d = nominal.disturbance
        if d.function is not None:
            raise ValueError("draw_plants: a Disturbance.function cannot be batched")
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
                payload: float = 0.0) -> PlantDraws:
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

    Returns
    -------
    PlantDraws
    """
    if isinstance(runs, bool) or not isinstance(runs, (int, np.integer)) or runs < 1:
        raise ValueError(f"draw_plants.runs must be an integer >= 1; got {runs!r}")
    p = float(perturb)
    if not 0.0 <= p < 1.0:
        raise ValueError(f"draw_plants.perturb must be in [0, 1); got {perturb!r}")
    preset = _preset(preset)
    nominal = preset.build_plant()
    R, n = int(runs), nominal.n_joints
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
    load = rng.uniform(0.0, payload, R) if payload > 0 else None  # drawn last: the other draws do not move
    return PlantDraws(p, int(seed), alpha, coulomb, static, viscous, right, left, f_d, seeds, load)


# ------------------------------------------------------------------ chunks
def _portable(preset: Preset) -> dict:
    return {"name": preset.name, "path": str(preset.path), "data": preset.to_dict(), "n": preset.n_joints}


def _rebuild(payload: dict) -> Preset:
    from .presets import Preset

    return Preset(payload["name"], Path(payload["path"]), payload["data"], payload["n"])


def _run_chunk(task: dict) -> dict:
    """Simulate one chunk: every controller (gain set) on every run of the chunk, in one lockstep batch."""
    from .batch import simulate_batch

    preset = _rebuild(task["preset"])
    draws: PlantDraws = task["draws"]
    specs: list[tuple[str, dict]] = task["controllers"]
    sim = task["sim"]
    nominal = preset.build_plant()
    plant = draws.repeat(len(specs)).batch_plant(preset, num_threads=task.get("num_threads"))
    ctrls = [preset.build_controller(name, plant=nominal, **gains) for name, gains in specs]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = simulate_batch(plant, ctrls, preset.build_reference(), sim["duration"], substeps=sim["substeps"],
                             integrator=sim["integrator"], transient=sim["transient"], q0=sim.get("q0"),
                             v0=sim.get("v0"))
    R = draws.runs
    out = []
    plants = np.asarray(task["plants"])
    for i in range(len(specs)):
        sl = slice(i * R, (i + 1) * R)
        out.append({"rms_error": res.rms_error[sl], "max_error": res.max_error[sl],
                    "control_effort": res.control_effort[sl], "funnel_violations": res.funnel_violations[sl],
                    "diverged": res.diverged[sl], "failure_time": res.failure_time[sl],
                    "messages": res.messages[sl], "plant": plants})
    return {"index": task["index"], "results": out}


#: In-process studies run in chunks of at most this many plants, so that Ctrl-C keeps the finished ones.
CHUNK_RUNS = 100
#: Seconds to wait for a Dask scheduler before giving up.
SCHEDULER_TIMEOUT = 10.0


def _split(runs: int, chunks: int) -> list[np.ndarray]:
    chunks = max(1, min(int(chunks), runs))
    return [a for a in np.array_split(np.arange(runs), chunks) if a.size]


def _execute(tasks: list[dict], scheduler: str | None, workers: int | None,
             progress: Callable[[int, int], None] | None = None) -> tuple[list[dict], bool]:
    """Run the chunk tasks in-process (scheduler None, workers None) or on dask.distributed.

    Returns the finished chunks' results and whether Ctrl-C (or SIGTERM mapped to it) stopped the
    study early: the chunks finished by then are kept. ``progress(done, total)`` is called after
    each chunk that finishes in-process.
    """
    results: list[dict] = []
    if scheduler is None and workers is None:
        try:
            for t in tasks:
                results.append(_run_chunk(t))
                if progress is not None:
                    progress(len(results), len(tasks))
        except KeyboardInterrupt:
            return results, True
        return results, False
    from dask.distributed import Client, LocalCluster

    cluster = None
    if scheduler is None or scheduler == "local":
        cluster = LocalCluster(n_workers=int(workers or 2), threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout=SCHEDULER_TIMEOUT)
        except (OSError, TimeoutError) as exc:
            raise ValueError(f"--scheduler {scheduler!r}: no Dask scheduler answered within "
                             f"{SCHEDULER_TIMEOUT:g} s ({type(exc).__name__}: {exc})") from None
    interrupted = False
    try:
        for t in tasks:
            t["num_threads"] = 1
        futures = client.map(_run_chunk, tasks, pure=False)
        try:
            results = client.gather(futures)
        except KeyboardInterrupt:
            interrupted = True
            results = [f.result() for f in futures if f.status == "finished"]
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return sorted(results, key=lambda r: r["index"]), interrupted


def _sim_settings(preset: Preset, duration, integrator, substeps, transient) -> dict:
    sim = preset.simulation
    out = {"duration": float(sim["duration"] if duration is None else duration),
           "integrator": sim["integrator"] if integrator is None else integrator,
           "substeps": int(sim["substeps"] if substeps is None else substeps),
           "transient": float(sim["transient"] if transient is None else transient)}
    if not 0 <= out["transient"] < out["duration"]:
        raise ValueError(f"the transient ({out['transient']:g} s) must be >= 0 and shorter than the duration "
                         f"({out['duration']:g} s), or no sample is left for the metrics")
    for key in ("q0", "v0"):
        if key in sim:
            out[key] = np.asarray(sim[key], dtype=float)
    return out


def _gather(results: list[dict], n_specs: int) -> list[dict]:
    merged = []
    for i in range(n_specs):
        parts = [r["results"][i] for r in results]
        if not parts:
            merged.append({"rms_error": np.zeros((0, 0)), "max_error": np.zeros((0, 0)),
                           "control_effort": np.zeros((0, 0)), "funnel_violations": np.zeros((0, 0), int),
                           "diverged": np.zeros(0, bool), "failure_time": np.zeros(0), "messages": [],
                           "plant": np.zeros(0, int)})
            continue
        merged.append({k: (sum((p[k] for p in parts), []) if k == "messages" else
                           np.concatenate([p[k] for p in parts])) for k in parts[0]})
    return merged


def failures(per_run: dict, joint_names: Sequence[str]) -> list[dict]:
    """Each failed plant of one controller: its index, what happened, when and at which joint.

    A failure is a divergence, or a step outside the funnel after the transient.
    """
    out = []
    for k, plant in enumerate(per_run["plant"]):
        if per_run["diverged"][k]:
            out.append({"plant": int(plant), "kind": "diverged", "time": float(per_run["failure_time"][k]),
                        "message": per_run["messages"][k]})
        elif per_run["funnel_violations"][k].sum() > 0:
            steps = per_run["funnel_violations"][k]
            where = ", ".join(f"joint {joint_names[j]!r} on {int(steps[j])} steps" for j in np.flatnonzero(steps))
            out.append({"plant": int(plant), "kind": "funnel", "time": None,
                        "message": f"outside the funnel after the transient: {where}"})
    return out


def _stats(per_run: dict) -> dict:
    rms, diverged = per_run["rms_error"], per_run["diverged"]
    if rms.shape[0] == 0:  # an interrupted study that finished no chunk
        return {"rms_median": [], "rms_p95": [], "rms_worst": [],
                "failures": {"diverged": 0, "funnel_violation": 0, "total": 0}}
    funnel = (per_run["funnel_violations"].sum(axis=1) > 0) & ~diverged
    ok = rms[~diverged]
    pick = lambda f: (f(ok, axis=0).tolist() if ok.shape[0] else [None] * rms.shape[1])  # noqa: E731
    return {"rms_median": pick(np.median), "rms_p95": pick(lambda a, axis: np.percentile(a, 95, axis=axis)),
            "rms_worst": pick(np.max),
            "failures": {"diverged": int(diverged.sum()), "funnel_violation": int(funnel.sum()),
                         "total": int((diverged | funnel).sum())}}


# ------------------------------------------------------------------ studies
@dataclass
class StudyResult:
    """Outcome of :func:`run_study`.

    Attributes
    ----------
    preset : str
    joint_names : list of str
    draws : PlantDraws
    settings : dict
        duration, integrator, substeps, transient, runs, perturb, seed.
    per_run : dict of str to dict
        Per controller: ``rms_error``, ``max_error``, ``control_effort`` (R, n),
        ``funnel_violations`` (R, n), ``diverged`` (R,), ``failure_time`` (R,), ``messages``.
    stats : dict of str to dict
        Per controller: ``rms_median``, ``rms_p95``, ``rms_worst`` per joint (over the
        runs that did not diverge; m or rad) and ``failures`` (diverged, funnel_violation
        after the transient, total).
    """

    preset: str
    joint_names: list
    draws: PlantDraws
    settings: dict
    per_run: dict
    stats: dict
    #: "m" or "rad" per joint (the unit of the RMS errors).
    units: list = field(default_factory=list)

    def summary(self) -> dict:
        """One JSON-ready dict: settings, perturbation spec and the per-controller statistics."""
        return {"preset": self.preset, "joint_names": self.joint_names, **self.settings,
                "perturbation": {"perturb": self.draws.perturb, **PERTURBATION},
                "controllers": self.stats}


def run_study(preset: str | Preset, controllers: Sequence[str] = DEFAULT_CONTROLLERS, runs: int = 200,
              perturb: float = 0.3, seed: int = 0, duration: float | None = None, *, scheduler: str | None = None,
              chunks: int | None = None, workers: int | None = None, gains: dict[str, dict] | None = None,
              integrator: str | None = None, substeps: int | None = None,
              transient: float | None = None, progress: Callable[[int, int], None] | None = None) -> StudyResult:
    """Every controller on ``runs`` plants drawn around ``preset``; the distribution of RMS error.

    Parameters
    ----------
    preset : str or Preset
    controllers : sequence of str
        Registered names; gains from the preset's ``[controllers.NAME]`` (``gains`` win).
    runs, perturb, seed
        As in :func:`draw_plants`.
    duration : float, optional
        s (default: the preset's).
    scheduler : str, optional
        None: in-process (unless ``workers``); "local": a LocalCluster; an address
        (``tcp://host:8786``): an existing Dask scheduler.
    chunks : int, optional
        Number of chunks the runs are split into (default 1 in-process, 2 per worker on Dask).
    workers : int, optional
        Workers of the LocalCluster (default 2; one thread each).
    gains : dict, optional
        ``{controller: {gain: value}}`` overrides.
    integrator, substeps, transient : optional
        Default: the preset's simulation settings.
    progress : callable, optional
        ``progress(chunks_done, chunks)`` after each in-process chunk.

    Returns
    -------
    StudyResult
        ``settings["interrupted"]`` after Ctrl-C (or SIGTERM, from the CLI): the statistics are
        over the ``settings["runs_completed"]`` plants of the chunks that finished.
    """
    preset = _preset(preset)
    controllers = [controllers] if isinstance(controllers, str) else list(controllers)
    if not controllers:
        raise ValueError("run_study.controllers must name at least one controller")
    for key, value in (("runs", runs), ("workers", workers), ("chunks", chunks)):
        if value is not None and (isinstance(value, bool) or int(value) != value or value < 1):
            raise ValueError(f"run_study.{key} (--{key}) must be an integer >= 1; got {value!r}")
    gains = gains or {}
    specs = [(name, dict(gains.get(name, {}))) for name in controllers]
    for name, g in specs:  # fail early on an unknown name or gain
        preset.build_controller(name, **g)
    draws = draw_plants(preset, runs, perturb, seed)
    sim = _sim_settings(preset, duration, integrator, substeps, transient)
    dask = not (scheduler is None and workers is None)
    if chunks is None:
        chunks = 2 * int(workers or 2) if dask else math.ceil(runs / CHUNK_RUNS)
    payload = _portable(preset)
    tasks = [{"index": i, "preset": payload, "draws": draws.take(idx), "controllers": specs, "sim": sim,
              "plants": idx} for i, idx in enumerate(_split(runs, chunks))]
    results, interrupted = _execute(tasks, scheduler, workers, progress)
    merged = _gather(results, len(specs))
    per_run = {name: m for (name, _), m in zip(specs, merged)}
    stats = {name: _stats(m) for name, m in per_run.items()}
    names = preset.build_robot().joint_names
    for name, m in per_run.items():
        stats[name]["failed_plants"] = failures(m, names)
    done = int(merged[0]["diverged"].shape[0]) if merged else 0
    settings = {"runs": int(runs), "runs_completed": done, "interrupted": interrupted, "seed": int(seed),
                **{k: v for k, v in sim.items() if k not in ("q0", "v0")}}
    from .experiments import joint_units

    return StudyResult(preset.name, names, draws, settings, per_run, stats, joint_units(preset.build_robot()))


# ------------------------------------------------------------------- sweeps
@dataclass
class SweepResult:
    """Outcome of :func:`sweep`, gain sets ranked best first.

    Attributes
    ----------
    controller : str
    criterion : str
        "max over joints of the worst RMS over the runs" (m or rad); a diverged run scores inf.
    ranked : list of dict
        ``gains``, ``score``, ``rms_error`` (R, n), ``diverged`` (count), ``funnel_violations`` (count of runs).
    """

    controller: str
    criterion: str
    ranked: list = field(default_factory=list)

    @property
    def best(self) -> dict:
        return self.ranked[0]

    def summary(self, top: int = 5) -> dict:
        from .experiments import _jsonable

        return _jsonable({"controller": self.controller, "criterion": self.criterion,
                          "best": [{"gains": r["gains"], "score": r["score"], "diverged": r["diverged"],
                                    "funnel_violations": r["funnel_violations"]} for r in self.ranked[:top]]})


def gain_sets(grid: dict[str, Sequence] | None = None, ranges: dict[str, tuple[float, float]] | None = None,
              samples: int = 0, seed: int = 0) -> list[dict]:
    """Gain sets from a grid (Cartesian product) and/or ``samples`` random ones.

    ``ranges`` maps a gain to (low, high): log-uniform when low > 0, else uniform (scalar gains).
    """
    sets: list[dict] = []
    if grid:
        keys = list(grid)
        sets += [dict(zip(keys, combo)) for combo in itertools.product(*(grid[k] for k in keys))]
    if ranges and samples:
        rng = np.random.default_rng(seed)
        for _ in range(int(samples)):
            s = {}
            for k, (lo, hi) in ranges.items():
                s[k] = float(np.exp(rng.uniform(np.log(lo), np.log(hi))) if lo > 0 else rng.uniform(lo, hi))
            sets.append(s)
    return sets


def sweep(preset: str | Preset, controller: str, sets: Sequence[dict] | None = None, *,
          grid: dict[str, Sequence] | None = None, ranges: dict[str, tuple[float, float]] | None = None,
          samples: int = 0, runs: int = 1, perturb: float = 0.0, seed: int = 0, duration: float | None = None,
          scheduler: str | None = None, chunks: int | None = None, workers: int | None = None,
          integrator: str | None = None, substeps: int | None = None,
          transient: float | None = None) -> SweepResult:
    """Rank controller gain sets on ``runs`` plants (default one: the nominal plant).

    Parameters
    ----------
    preset : str or Preset
    controller : str
    sets : sequence of dict, optional
        Explicit gain sets (added to ``grid`` and ``ranges``), each over the preset's gains.
    grid, ranges, samples
        See :func:`gain_sets`.
    runs, perturb, seed
        Plants as in :func:`draw_plants` (``perturb=0``: ``runs`` copies of the nominal plant).
    scheduler, chunks, workers, duration, integrator, substeps, transient
        As in :func:`run_study`; chunks split the gain sets.

    Returns
    -------
    SweepResult
        Criterion: max over joints of the worst-run RMS error (lower is better).

    Notes
    -----
    Each gain set is its own controller on its own group of the lockstep batch
    (the controllers take per-joint gains of shape (n,), not (B, n)).
    """
    preset = _preset(preset)
    all_sets = [dict(s) for s in (sets or [])] + gain_sets(grid, ranges, samples, seed)
    if not all_sets:
        raise ValueError("sweep needs gain sets: pass sets=, grid= or ranges= with samples=")
    base = preset.gains(controller)
    specs = [(controller, {**base, **s}) for s in all_sets]
    for _, g in specs:
        preset.build_controller(controller, **g)
    draws = draw_plants(preset, runs, perturb, seed)
    sim = _sim_settings(preset, duration, integrator, substeps, transient)
    dask = not (scheduler is None and workers is None)
    if chunks is None:
        chunks = 2 * int(workers or 2) if dask else 1
    payload = _portable(preset)
    groups = [a for a in np.array_split(np.arange(len(specs)), max(1, min(int(chunks), len(specs)))) if a.size]
    tasks = [{"index": i, "preset": payload, "draws": draws, "controllers": [specs[j] for j in g], "sim": sim,
              "plants": np.arange(draws.runs)} for i, g in enumerate(groups)]
    results, interrupted = _execute(tasks, scheduler, workers)
    if interrupted:
        raise KeyboardInterrupt("sweep interrupted")
    flat = [res for r in results for res in r["results"]]
    ranked = []
    for s, res in zip(all_sets, flat):
        rms = res["rms_error"]
        score = float("inf") if res["diverged"].any() else float(np.max(rms))
        ranked.append({"gains": s, "score": score, "rms_error": rms, "diverged": int(res["diverged"].sum()),
                       "funnel_violations": int((res["funnel_violations"].sum(axis=1) > 0).sum())})
    ranked.sort(key=lambda r: r["score"])
    return SweepResult(controller, "max over joints of the worst-run RMS error", ranked)


# ---------------------------------------------------------------------- plot
def plot_study(study: StudyResult, path: str | Path | None = None) -> "Figure":
    """Box plots of the per-run RMS error, one panel per joint, one box per controller.

    Returns the :class:`matplotlib.figure.Figure`; with ``path`` it is also written there
    (atomically, :func:`adaptive_rb.plots.save_figure`).
    """
    from .experiments import _MILLI
    from .plots import _figure, save_figure

    names = list(study.per_run)
    n = len(study.joint_names)
    fig = _figure(figsize=(3.2 * n + 1, 3.8), layout="constrained")
    axes = fig.subplots(1, n, squeeze=False)[0]
    for j, ax in enumerate(axes):
        unit = study.units[j] if study.units else "m"
        data = [1e3 * study.per_run[name]["rms_error"][~study.per_run[name]["diverged"], j] for name in names]
        ax.boxplot(data, showfliers=True)
        ax.set_xticks(range(1, len(names) + 1), names, rotation=20, fontsize=8)
        ax.set_yscale("log")
        ax.set_title(study.joint_names[j], fontsize=9)
        ax.set_ylabel(f"RMS error after the transient [{_MILLI[unit]}]")
        for i, name in enumerate(names):
            fails = study.stats[name]["failures"]["total"]
            if fails:
                ax.annotate(f"{fails} failed", (i + 1, 1.0), xycoords=("data", "axes fraction"), ha="center",
                            va="top", fontsize=7, color="C3")
    s = study.settings
    fig.suptitle(f"{study.preset}: {s.get('runs_completed', s['runs'])} plants, perturb {study.draws.perturb:g}",
                 fontsize=10)
    if path is not None:
        save_figure(fig, path, dpi=110, bbox_inches=None, what="plot_study.path")
    return fig


# ----------------------------------------------------------------------- CLI
def add_subparser(subparsers) -> Any:
    """Register ``montecarlo`` on an argparse subparsers object; returns the parser."""
    p = subparsers.add_parser("montecarlo", help="robustness study over perturbed plants",
                              description="Run controllers on N plants drawn around a preset and report the "
                                          "distribution of RMS tracking error per controller.")
    _arguments(p)
    return p


def _arguments(p) -> None:
    p.add_argument("preset", help="preset name (robots/NAME.toml) or path")
    p.add_argument("--runs", type=int, default=200, help="number of plants (default 200)")
    p.add_argument("--perturb", type=float, default=0.3, help="relative perturbation p in [0, 1) (default 0.3)")
    p.add_argument("--controllers", default=",".join(DEFAULT_CONTROLLERS),
                   help="comma-separated controller names (default adaptive,robust_adaptive)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=None, help="s (default: the preset's)")
    p.add_argument("--transient", type=float, default=None, help="s excluded from the metrics (default: the preset's)")
    p.add_argument("--integrator", default=None, help="rk4 or euler (default: the preset's)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--plot", default=None, metavar="FILE.png", help="box plot of the RMS distributions")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask scheduler address, or 'local' for a LocalCluster")
    p.add_argument("--workers", type=int, default=None, help="LocalCluster workers (implies Dask)")
    p.add_argument("--chunks", type=int, default=None, help="chunks the runs are split into")
    p.set_defaults(func=main)


def main(args) -> int:
    """Entry point of ``adaptive-rb montecarlo``; returns the exit status.

    0 when no plant diverged, 1 when one did, 2 a usage error, 128 + the signal number after
    Ctrl-C or SIGTERM (the plants finished by then are reported).
    """
    try:
        if args.plot:
            from ._atomic import check_output_path
            from .plots import FIGURE_SUFFIXES

            check_output_path(args.plot, FIGURE_SUFFIXES, what="--plot")
        if not 0 <= args.perturb < 1:
            raise ValueError(f"--perturb must be in [0, 1); got {args.perturb!r}")
        study = run_study(args.preset, [c.strip() for c in args.controllers.split(",") if c.strip()], args.runs,
                          args.perturb, args.seed, args.duration, scheduler=args.scheduler, chunks=args.chunks,
                          workers=args.workers, integrator=args.integrator, transient=args.transient,
                          progress=lambda done, total: print(f"montecarlo: chunk {done}/{total} finished",
                                                             file=sys.stderr, flush=True))
    except (ValueError, FileNotFoundError) as exc:
        print(f"adaptive-rb montecarlo: error: {exc}", file=sys.stderr)
        return 2
    from ._interrupt import exit_code

    summary = study.summary()
    s = study.settings
    if args.plot and s["runs_completed"]:
        plot_study(study, args.plot)
        summary["plot"] = str(args.plot)
    diverged = sum(st["failures"]["diverged"] for st in study.stats.values())
    code = exit_code() if s["interrupted"] else (1 if diverged else 0)
    if s["interrupted"]:
        print(f"adaptive-rb montecarlo: interrupted: {s['runs_completed']} of {s['runs']} plants finished; "
              f"reporting those", file=sys.stderr)
    if args.json:
        from .experiments import _jsonable

        json.dump(_jsonable(summary), sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
        return code
    print(f"{study.preset}: {s['runs_completed']} plants (perturb {study.draws.perturb:g}, seed {s['seed']}), "
          f"{s['duration']:g} s, {s['integrator']}; RMS error per joint ({', '.join(study.joint_names)})")
    fmt = lambda xs: "[" + ", ".join("   n/a  " if x is None else f"{x:.3e}" for x in xs) + "]"  # noqa: E731
    for name, st in study.stats.items():
        f = st["failures"]
        print(f"  {name:<18} median {fmt(st['rms_median'])}  p95 {fmt(st['rms_p95'])}  worst {fmt(st['rms_worst'])}"
              f"  failures {f['total']} (diverged {f['diverged']}, funnel {f['funnel_violation']})")
        for f in st["failed_plants"]:
            when = "" if f["time"] is None else f" at t = {f['time']:.6g} s"
            print(f"    plant {f['plant']}: {f['kind']}{when}: {f['message']}")
    if "plot" in summary:
        print(f"  plot: {summary['plot']}")
    return code


if __name__ == "__main__":  # pragma: no cover
    import argparse

    parser = argparse.ArgumentParser(prog="adaptive-rb montecarlo")
    _arguments(parser)
    sys.exit(main(parser.parse_args()))
