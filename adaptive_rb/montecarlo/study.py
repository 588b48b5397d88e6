"""The Monte-Carlo study: every controller on the same drawn plants, and the statistics of the runs."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from .draws import PERTURBATION, PlantDraws, as_preset, draw_plants
from .execution import CHUNK_RUNS, execute, gather, local_processes, portable_preset, sim_settings, split_runs

if TYPE_CHECKING:
    from ..presets import Preset

__all__ = ["run_study", "StudyResult", "failures", "statistics", "DEFAULT_CONTROLLERS"]

DEFAULT_CONTROLLERS = ("adaptive", "robust_adaptive")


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


def statistics(per_run: dict) -> dict:
    """The RMS error's median, 95th percentile and worst per joint over the plants that did not diverge
    (None per joint when every plant diverged), and the failures counted in plants.

    ``failures``: ``diverged`` (plants), ``left_funnel`` (plants that did not diverge and were outside the
    funnel on at least one control step after the transient) and ``total``. The per-run
    ``funnel_violations`` arrays count control steps, as :func:`adaptive_rb.metrics.funnel_violations`.
    """
    rms, diverged = per_run["rms_error"], per_run["diverged"]
    if rms.shape[0] == 0:  # an interrupted study that finished no chunk
        return {"rms_median": [], "rms_p95": [], "rms_worst": [],
                "failures": {"diverged": 0, "left_funnel": 0, "total": 0}}
    funnel = (per_run["funnel_violations"].sum(axis=1) > 0) & ~diverged
    ok = rms[~diverged]
    pick = lambda f: (f(ok, axis=0).tolist() if ok.shape[0] else [None] * rms.shape[1])  # noqa: E731
    return {"rms_median": pick(np.median), "rms_p95": pick(lambda a, axis: np.percentile(a, 95, axis=axis)),
            "rms_worst": pick(np.max),
            "failures": {"diverged": int(diverged.sum()), "left_funnel": int(funnel.sum()),
                         "total": int((diverged | funnel).sum())}}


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
        ``funnel_violations`` (R, n: control steps outside the funnel after the transient), ``diverged`` (R,),
        ``failure_time`` (R,), ``messages``.
    stats : dict of str to dict
        Per controller: ``rms_median``, ``rms_p95``, ``rms_worst`` per joint (over the
        runs that did not diverge; m or rad) and ``failures``, counted in plants (``diverged``,
        ``left_funnel`` after the transient, ``total``; see :func:`statistics`).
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
              transient: float | None = None, progress: Callable[[int, int], None] | None = None,
              processes: int | None = 1) -> StudyResult:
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
        Number of chunks the runs are split into (default: in-process, one per 1000 plants and at least one
        per process; 2 per worker on Dask).
    workers : int, optional
        Workers of the LocalCluster (default 2; one thread each).
    gains : dict, optional
        ``{controller: {gain: value}}`` overrides.
    integrator, substeps, transient : optional
        Default: the preset's simulation settings.
    progress : callable, optional
        ``progress(chunks_done, chunks)`` after each in-process chunk.
    processes : int or None
        In-process (no Dask), the local worker processes the chunks run on: 1 (the default) runs them in this
        process; 2 … the cores this process may use spawns that many; None chooses
        (:func:`~adaptive_rb.montecarlo.execution.local_processes`: one per idle core, at most one per 2e6
        run-steps; ``adaptive-rb montecarlo`` does). The numbers do not depend on it. A script that spawns them must
        start its work under ``if __name__ == "__main__":`` (Python's ``multiprocessing`` imports it again).

    Returns
    -------
    StudyResult
        ``settings["interrupted"]`` after Ctrl-C (or SIGTERM, from the CLI): the statistics are
        over the ``settings["runs_completed"]`` plants of the chunks that finished.
    """
    preset = as_preset(preset)
    controllers = [controllers] if isinstance(controllers, str) else list(controllers)
    if not controllers:
        raise ValueError("run_study.controllers must name at least one controller")
    from .._limits import MAX_RUNS, check_count, check_seed, check_workers

    runs = check_count("run_study.runs (--runs)", runs, MAX_RUNS, why="plants of one study")
    if chunks is not None:
        chunks = check_count("run_study.chunks (--chunks)", chunks, runs, why="at most one chunk per plant")
    if workers is not None:
        workers = check_workers("run_study.workers (--workers)", workers, scheduler=scheduler,
                                hint="; a --scheduler ADDRESS runs on that cluster's own workers")
    if processes is not None:
        processes = check_workers("run_study.processes (--processes)", processes)
    seed = check_seed("run_study.seed (--seed)", seed)
    gains = gains or {}
    specs = [(name, dict(gains.get(name, {}))) for name in controllers]
    for name, g in specs:  # fail early on an unknown name or gain
        preset.build_controller(name, **g)
    draws = draw_plants(preset, runs, perturb, seed)
    sim = sim_settings(preset, duration, integrator, substeps, transient)
    dask = not (scheduler is None and workers is None)
    if dask and processes not in (None, 1):
        raise ValueError(f"run_study.processes (--processes) is for an in-process study; with a Dask scheduler "
                         f"or workers (--scheduler, --workers) the cluster's workers run the chunks; got {processes}")
    if processes is None or dask:  # a user's module:Class controller is imported in this process only
        steps = int(round(sim["duration"] / preset.simulation["control_dt"]))
        processes = 1 if dask or any(":" in name for name in controllers) else local_processes(runs * len(specs),
                                                                                                 steps)
    if chunks is None:
        chunks = 2 * int(workers or 2) if dask else max(math.ceil(runs / CHUNK_RUNS), processes)
    payload = portable_preset(preset)
    tasks = [{"index": i, "preset": payload, "draws": draws.take(idx), "controllers": specs, "sim": sim,
              "plants": idx} for i, idx in enumerate(split_runs(runs, chunks))]
    results, interrupted = execute(tasks, scheduler, workers, progress, processes=processes)
    merged = gather(results, len(specs))
    per_run = {name: m for (name, _), m in zip(specs, merged)}
    stats = {name: statistics(m) for name, m in per_run.items()}
    names = preset.build_robot().joint_names
    for name, m in per_run.items():
        stats[name]["failed_plants"] = failures(m, names)
    done = int(merged[0]["diverged"].shape[0]) if merged else 0
    settings = {"runs": int(runs), "runs_completed": done, "interrupted": interrupted, "seed": int(seed),
                **{k: v for k, v in sim.items() if k not in ("q0", "v0")}}
    from ..experiments import joint_units

    return StudyResult(preset.name, names, draws, settings, per_run, stats, joint_units(preset.build_robot()))
