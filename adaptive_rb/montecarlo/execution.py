"""How a study runs: its runs split into chunks, each chunk one lockstep batch, in process (on the local
worker processes of :func:`local_processes` when the study is large enough) or on Dask.

A chunk task is a plain dict (the preset as data, the draws of its plants, the controllers
and the simulation settings), so it pickles to a Dask worker; :func:`run_chunk` rebuilds
the preset there and returns the per-run figures of merit.
"""
from __future__ import annotations

import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

from .._interrupt import defer_further

if TYPE_CHECKING:
    from ..presets import Preset
    from .draws import PlantDraws

__all__ = ["run_chunk", "execute", "split_runs", "sim_settings", "gather", "portable_preset", "local_processes",
           "CHUNK_RUNS", "SCHEDULER_TIMEOUT", "PROCESS_MIN_RUN_STEPS"]


def portable_preset(preset: Preset) -> dict:
    """The preset as plain data (name, path, values, n), to travel with a task to a Dask worker."""
    return {"name": preset.name, "path": str(preset.path), "data": preset.to_dict(), "n": preset.n_joints}


def _rebuild(payload: dict) -> Preset:
    from ..presets import Preset

    return Preset(payload["name"], Path(payload["path"]), payload["data"], payload["n"])


def run_chunk(task: dict) -> dict:
    """Simulate one chunk: every controller (gain set) on every run of the chunk, in one lockstep batch."""
    from ..batch import simulate_batch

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


#: In-process studies run in chunks of at most this many plants, so that Ctrl-C keeps the finished ones. The
#: lockstep loop's cost per step is shared by the runs of a chunk: on the XY table (RK4, robust adaptive,
#: 1 s) a chunk of 100 plants cost 13.0 CPU-µs a run-step, one of 1000 plants 7.1 (benchmarks/batched.py).
CHUNK_RUNS = 1000
#: Seconds to wait for a Dask scheduler before giving up.
SCHEDULER_TIMEOUT = 10.0
#: An in-process study (no Dask) uses one local worker process per this many run-steps (plants x control
#: steps), at most one per core it may use (:func:`local_processes`): a process's start-up costs about
#: 2 CPU-s (the imports and numba's cached kernels), 2e6 run-steps about 15 CPU-s (the XY table, RK4).
PROCESS_MIN_RUN_STEPS = 2_000_000


def _idle_cores(window: float = 0.2) -> float | None:
    """The machine's idle CPUs now: the idle share of ``/proc/stat`` over ``window`` seconds times the CPUs
    (this process sleeps meanwhile, so it is not counted), or None where there is no ``/proc/stat``."""
    import os
    import time

    def sample():
        with open("/proc/stat") as f:
            fields = [float(x) for x in f.readline().split()[1:]]
        return fields[3] + fields[4], sum(fields[:8])  # idle + iowait, every state but guest time
    try:
        idle0, total0 = sample()
        time.sleep(window)
        idle1, total1 = sample()
    except (OSError, ValueError, IndexError):
        return None
    if total1 <= total0:
        return None
    return (os.cpu_count() or 1) * (idle1 - idle0) / (total1 - total0)


def local_processes(runs: int, steps: int) -> int:
    """Worker processes for an in-process study of ``runs`` plants of ``steps`` control steps each: the idle
    cores (:func:`_idle_cores`, rounded; without ``/proc/stat``, the cores less the 1-minute load average) of
    those this process may use (``os.sched_getaffinity``), at most one per :data:`PROCESS_MIN_RUN_STEPS`, at
    least 1 (1: no pool, the chunks run in this process). On a loaded machine a second process was slower
    than one (the XY study at load 3–4: docs/performance.md); the idle is measured now, not averaged over the
    last minute, which still counts programs that have just ended (this one's warm-up included)."""
    import os

    from .._limits import cores

    n = cores()
    wanted = min(n, int(runs) * int(steps) // PROCESS_MIN_RUN_STEPS)
    if wanted <= 1:
        return 1
    idle = _idle_cores()
    if idle is None:
        try:
            idle = n - os.getloadavg()[0]
        except (OSError, AttributeError):
            idle = n
    return max(1, min(wanted, int(round(idle))))


def _quiet_worker() -> None:
    """A pool process ignores Ctrl-C (the terminal sends it to the whole group): the parent decides."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _execute_pool(tasks: list[dict], processes: int,
                  progress: Callable[[int, int], None] | None) -> tuple[list[dict], bool]:
    """The chunk tasks on ``processes`` local worker processes (spawned: no OpenMP or numba thread state is
    inherited), one ABA thread each; the results in chunk order, and whether Ctrl-C stopped the study
    (the chunks finished by then are kept)."""
    import multiprocessing

    for t in tasks:
        t["num_threads"] = 1
    pool = multiprocessing.get_context("spawn").Pool(processes, initializer=_quiet_worker)
    pending = [pool.apply_async(run_chunk, (t,)) for t in tasks]
    results: list[dict] = []
    try:
        for job in pending:
            results.append(job.get())
            if progress is not None:
                progress(len(results), len(tasks))
    except KeyboardInterrupt:
        defer_further()  # a second Ctrl-C must not cut the report of what finished short
        pool.terminate()
        pool.join()
        done = [job.get() for job in pending[len(results):] if job.ready() and job.successful()]
        return sorted(results + done, key=lambda r: r["index"]), True
    except BaseException:
        pool.terminate()
        pool.join()
        raise
    pool.close()
    pool.join()
    return results, False


def split_runs(runs: int, chunks: int) -> list[np.ndarray]:
    """The run indices 0 … runs − 1 in ``chunks`` consecutive, non-empty parts (fewer when runs < chunks)."""
    chunks = max(1, min(int(chunks), runs))
    return [a for a in np.array_split(np.arange(runs), chunks) if a.size]


def execute(tasks: list[dict], scheduler: str | None, workers: int | None,
            progress: Callable[[int, int], None] | None = None, processes: int = 1) -> tuple[list[dict], bool]:
    """Run the chunk tasks in-process (scheduler None, workers None) or on dask.distributed.

    In-process, ``processes`` > 1 (and more than one task) runs the chunks on that many local worker
    processes (:func:`_execute_pool`), the same numbers as in this process. Returns the finished chunks'
    results and whether Ctrl-C (or SIGTERM mapped to it) stopped the study early: the chunks finished
    by then are kept. ``progress(done, total)`` is called after each chunk that finishes in-process.
    """
    results: list[dict] = []
    if scheduler is None and workers is None and processes > 1 and len(tasks) > 1:
        return _execute_pool(tasks, min(int(processes), len(tasks)), progress)
    if scheduler is None and workers is None:
        try:
            for t in tasks:
                results.append(run_chunk(t))
                if progress is not None:
                    progress(len(results), len(tasks))
        except KeyboardInterrupt:
            defer_further()  # a second Ctrl-C must not cut the report of what finished short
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
        futures = client.map(run_chunk, tasks, pure=False)
        try:
            results = client.gather(futures)
        except KeyboardInterrupt:
            defer_further()  # a second Ctrl-C must not cut the report of what finished short
            interrupted = True
            results = [f.result() for f in futures if f.status == "finished"]
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return sorted(results, key=lambda r: r["index"]), interrupted


def sim_settings(preset: Preset, duration, integrator, substeps, transient) -> dict:
    """The preset's simulation settings with the given ones (None: the preset's); the transient is checked."""
    sim = preset.simulation
    out = {"duration": float(sim["duration"] if duration is None else duration),
           "integrator": sim["integrator"] if integrator is None else integrator,
           "substeps": int(sim["substeps"] if substeps is None else substeps),
           "transient": float(sim["transient"] if transient is None else transient)}
    if not 0 <= out["transient"] < out["duration"]:
        raise ValueError(f"the transient ({out['transient']:g} s) must be >= 0 and shorter than the duration "
                         f"({out['duration']:g} s), or no sample is left for the metrics")
    from .._limits import MAX_SUBSTEPS, check_count, check_run

    out["substeps"] = check_count("substeps", out["substeps"], MAX_SUBSTEPS, why="plant steps per control period")
    check_run("the study", out["duration"], sim["control_dt"], out["substeps"], key="the study's duration (--duration)")
    for key in ("q0", "v0"):
        if key in sim:
            out[key] = np.asarray(sim[key], dtype=float)
    return out


def gather(results: list[dict], n_specs: int) -> list[dict]:
    """Per controller (gain set), the per-run arrays of the finished chunks concatenated in chunk order."""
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
