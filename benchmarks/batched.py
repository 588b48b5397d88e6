"""Batched-simulation benchmarks: Panda closed-loop throughput and a 1000-run XY-table study.

``benchmark_batched()`` returns the figures as a dict (``benchmarks/run.py`` prints them);
``python benchmarks/batched.py`` prints them too.

Targets (2 cores): ≥ 500,000 closed-loop instance-steps/s for the 7-dof Panda at B = 1000
with semi-implicit Euler and the robust adaptive controller; a 1000-run XY-table study of
20 s each in under a minute.
"""
from __future__ import annotations

import time
import warnings

PANDA_TARGET = 500_000.0
STUDY_TARGET_S = 60.0


def _panda_dt() -> float:
    from adaptive_rb.presets import load_preset

    return float(load_preset("panda").simulation["control_dt"])


def _panda_chunk(batch: int, duration: float, controller: str, integrator: str, num_threads, start: int = 0,
                 total: int | None = None) -> tuple[float, int, int]:
    """Wall time of runs [start, start + batch) of the Panda batch (a warm-up first).

    Returns (wall s, runs diverged, ABA threads used).
    """

    from adaptive_rb.batch import simulate_batch
    from adaptive_rb.montecarlo import draw_plants
    from adaptive_rb.presets import load_preset

    preset = load_preset("panda")
    draws = draw_plants(preset, total or batch, 0.3, seed=0).take(slice(start, start + batch))
    plant = draws.batch_plant(preset, num_threads=num_threads)
    ctrl = preset.build_controller(controller, plant=preset.build_plant())
    ref = preset.build_reference()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        simulate_batch(plant, ctrl, ref, 0.02, integrator=integrator)  # warm-up (numba, caches)
        t0 = time.perf_counter()
        res = simulate_batch(plant, ctrl, ref, duration, integrator=integrator)
        return time.perf_counter() - t0, int(res.diverged.sum()), plant.num_threads


def panda_throughput_dask(batch: int = 1000, duration: float = 0.5, workers: int = 2,
                          controller: str = "robust_adaptive", integrator: str = "euler") -> dict:
    """The same batch split over a LocalCluster of ``workers`` single-thread processes (startup excluded)."""
    from dask.distributed import Client, LocalCluster

    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        client.run(lambda: __import__("adaptive_rb.batch"))
        parts = [len(a) for a in __import__("numpy").array_split(range(batch), workers)]
        starts = [sum(parts[:i]) for i in range(workers)]
        t0 = time.perf_counter()
        futures = [client.submit(_panda_chunk, b, duration, controller, integrator, 1, s, batch, pure=False)
                   for b, s in zip(parts, starts)]
        out = client.gather(futures)
        total = time.perf_counter() - t0
    steps = int(round(duration / _panda_dt()))
    slowest = max(w for w, _, _ in out)
    rate = batch * steps / slowest
    return {"robot": "panda", "batch": batch, "steps": steps, "workers": workers, "integrator": integrator,
            "controller": controller, "wall_s": slowest, "wall_incl_setup_s": total, "instance_steps_per_s": rate,
            "target": PANDA_TARGET, "met": rate >= PANDA_TARGET, "diverged": sum(d for _, d, _ in out)}


def panda_throughput(batch: int = 1000, duration: float = 0.5, controller: str = "robust_adaptive",
                     integrator: str = "euler", num_threads: int | None = None) -> dict:
    """Closed-loop instance-steps per second of ``batch`` perturbed Pandas in lockstep, in this process."""
    wall, diverged, threads = _panda_chunk(batch, duration, controller, integrator, num_threads)
    steps = int(round(duration / _panda_dt()))
    rate = batch * steps / wall
    return {"robot": "panda", "batch": batch, "steps": steps, "integrator": integrator, "controller": controller,
            "wall_s": wall, "instance_steps_per_s": rate, "target": PANDA_TARGET, "met": rate >= PANDA_TARGET,
            "diverged": diverged, "threads": threads}


def xy_table_study(runs: int = 1000, duration: float = 20.0, controllers=("robust_adaptive",),
                   integrator: str | None = None, workers: int | None = None) -> dict:
    """Wall time of ``run_study("xy_table", runs=..., duration=...)``: in-process, or on a LocalCluster
    of ``workers`` (cluster startup included)."""
    from adaptive_rb.montecarlo import run_study

    t0 = time.perf_counter()
    study = run_study("xy_table", list(controllers), runs, 0.3, seed=0, duration=duration, integrator=integrator,
                      workers=workers)
    wall = time.perf_counter() - t0
    return {"preset": "xy_table", "runs": runs, "duration": duration, "controllers": list(controllers),
            "workers": workers,
            "integrator": study.settings["integrator"], "wall_s": wall, "target_s": STUDY_TARGET_S,
            "met": wall < STUDY_TARGET_S,
            "failures": {k: v["failures"]["total"] for k, v in study.stats.items()}}


def benchmark_batched(quick: bool = False, dask: bool = True) -> dict:
    """Both figures; ``quick`` shrinks them (B = 200, 100 runs of 2 s) for a smoke run.

    Keys: ``panda`` (in-process, default threads), ``panda_dask`` (two single-thread worker
    processes, when ``dask``), ``xy_table_study`` (in-process, the preset's RK4) and
    ``xy_table_study_euler``.
    """
    batch, dur, runs, length = (200, 0.2, 100, 2.0) if quick else (1000, 1.0, 1000, 20.0)
    out = {"panda": panda_throughput(batch=batch, duration=dur)}
    if dask:
        out["panda_dask"] = panda_throughput_dask(batch=batch, duration=dur)
    out["xy_table_study"] = xy_table_study(runs=runs, duration=length)
    out["xy_table_study_euler"] = xy_table_study(runs=runs, duration=length, integrator="euler")
    return out


if __name__ == "__main__":
    import json
    import sys

    out = benchmark_batched(quick="--quick" in sys.argv, dask="--no-dask" not in sys.argv)
    for key in ("panda", "panda_dask"):
        if key in out:
            p = out[key]
            how = f"{p['workers']} worker processes" if "workers" in p else f"{p['threads']} ABA thread(s)"
            print(f"{key}: B={p['batch']} {p['integrator']} {p['controller']}, {how}: "
                  f"{p['instance_steps_per_s']:,.0f} instance-steps/s "
                  f"(target {p['target']:,.0f}: {'met' if p['met'] else 'missed'})")
    for key in ("xy_table_study", "xy_table_study_euler"):
        s = out[key]
        print(f"{key}: {s['runs']} runs x {s['duration']:g} s ({s['integrator']}, {', '.join(s['controllers'])}): "
              f"{s['wall_s']:.1f} s (target < {s['target_s']:g} s: {'met' if s['met'] else 'missed'})")
    if "--json" in sys.argv:
        print(json.dumps(out))
