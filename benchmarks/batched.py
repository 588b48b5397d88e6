"""Batched-simulation benchmarks: Panda closed-loop throughput and a 1000-run XY-table study.

``benchmark_batched()`` returns the figures as a dict (``benchmarks/run.py`` prints them);
``python benchmarks/batched.py`` prints them too (``--study-only``: the 1000-run XY study alone, with its
CPU time, on run_study's worker processes (one per idle core); ``--processes=P``: on P of them, 1 in this
process with its ABA floor; ``--aba``: in this process on ABA, the XY table's constant dynamics path
turned off, for a before/after; ``--runs=R``, ``--duration=T``: a shorter study; ``--paths``: the compiled per-run stick–slip step against the vectorised one;
``--panda-quiet``: the Panda batch with its controller's diagnostics kept and not, interleaved; ``--quick``;
``--no-dask``; ``--json``).

Targets (2 cores): ≥ 500,000 closed-loop instance-steps/s for the 7-dof Panda at B = 1000
with semi-implicit Euler and the robust adaptive controller, and at least 0.8× the batched
limit, ``pin.abaInParallel`` alone on the same B (:func:`aba_limit`, 1 and 2 threads, timed in
the same process); a 1000-run XY-table study of 20 s each in under a minute.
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


def aba_limit(batch: int = 1000, steps: int = 200, num_threads: int = 2, repeat: int = 3, seed: int = 0,
              preset: str = "panda") -> dict:
    """``pin.abaInParallel`` alone on a preset's robot (its model, armature included): the batched limit.

    ``steps`` calls on one ``pin.ModelPool`` with ``batch`` states (seeded, inside the joint limits) laid out
    as the batch lays them out ((B, n) C-ordered arrays passed transposed); no integrator, controller or
    plant model around it. Returns the median over ``repeat`` timings of the instance-steps (ABA evaluations)
    per second.
    """
    import numpy as np
    import pinocchio as pin

    from adaptive_rb.presets import load_preset

    robot = load_preset(preset).build_robot()
    rng = np.random.default_rng(seed)
    states = [robot.random_state(rng) for _ in range(batch)]
    q = np.array([s[0] for s in states])
    v = np.array([s[1] for s in states])
    tau = rng.normal(scale=10.0, size=q.shape)
    a = np.empty_like(q)
    pool = pin.ModelPool(robot.model, num_threads)
    pin.abaInParallel(num_threads, pool, q.T, v.T, tau.T, a.T)  # warm-up (thread start, pages)
    walls = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(steps):
            pin.abaInParallel(num_threads, pool, q.T, v.T, tau.T, a.T)
        walls.append(time.perf_counter() - t0)
    if not np.all(np.isfinite(a)):
        raise RuntimeError("aba_limit: abaInParallel returned non-finite accelerations")
    wall = float(np.median(walls))
    return {"robot": preset, "batch": batch, "steps": steps, "threads": num_threads, "wall_s": wall,
            "instance_steps_per_s": batch * steps / wall}


#: The issue's batched target: the closed-loop batch at least this fraction of the abaInParallel limit.
LIMIT_FRACTION = 0.8


def panda_throughput(batch: int = 1000, duration: float = 0.5, controller: str = "robust_adaptive",
                     integrator: str = "euler", num_threads: int | None = None, limit_threads=(1, 2)) -> dict:
    """Closed-loop instance-steps per second of ``batch`` perturbed Pandas in lockstep, in this process,
    and the abaInParallel limit (:func:`aba_limit`, same B, ``limit_threads``) timed right after it.

    ``ratio_to_limit`` is the batch's rate over the best limit; ``limit_met`` whether it is at least
    ``LIMIT_FRACTION``.
    """
    wall, diverged, threads = _panda_chunk(batch, duration, controller, integrator, num_threads)
    steps = int(round(duration / _panda_dt()))
    rate = batch * steps / wall
    limits = {t: aba_limit(batch=batch, steps=min(steps, 200), num_threads=t) for t in limit_threads}
    best = max(r["instance_steps_per_s"] for r in limits.values())
    return {"robot": "panda", "batch": batch, "steps": steps, "integrator": integrator, "controller": controller,
            "wall_s": wall, "instance_steps_per_s": rate, "target": PANDA_TARGET, "met": rate >= PANDA_TARGET,
            "diverged": diverged, "threads": threads,
            "aba_limit": {str(t): r for t, r in limits.items()}, "ratio_to_limit": rate / best,
            "limit_fraction": LIMIT_FRACTION, "limit_met": rate / best >= LIMIT_FRACTION}


def panda_quiet_update(batch: int = 1000, duration: float = 0.1, rounds: int = 3, num_threads: int = 1) -> dict:
    """The Panda batch (Euler, robust adaptive) with the controller's update as a batch runs it now (no
    diagnostics kept: ``reset(batch=B, diagnostics=False)``) and as it ran before (``reset(batch=B)``: the
    14 signal rows written and two output blocks allocated every step), ``rounds`` interleaved rounds in this
    process; medians, the abaInParallel limit timed after, and whether both gave the same RMS errors."""
    import os

    import numpy as np

    import adaptive_rb.batch.lockstep as lockstep
    from adaptive_rb.batch import simulate_batch
    from adaptive_rb.montecarlo import draw_plants
    from adaptive_rb.presets import load_preset

    preset = load_preset("panda")
    plant = draw_plants(preset, batch, 0.3, seed=0).batch_plant(preset, num_threads=num_threads)
    ctrl = preset.build_controller("robust_adaptive", plant=preset.build_plant())
    ref = preset.build_reference()
    quiet = lockstep._reset

    def logged(controller, runs, threads):
        controller.reset(batch=runs)
    walls, rms = {"logged": [], "quiet": []}, {}
    load0 = os.getloadavg()[0]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            for i in range(rounds + 1):  # the first round warms up
                for key, reset in (("logged", logged), ("quiet", quiet)):
                    lockstep._reset = reset
                    t0 = time.perf_counter()
                    res = simulate_batch(plant, ctrl, ref, 0.02 if i == 0 else duration, integrator="euler")
                    if i:
                        walls[key].append(time.perf_counter() - t0)
                        rms[key] = res.rms_error
    finally:
        lockstep._reset = quiet
    steps = int(round(duration / _panda_dt()))
    limits = {t: aba_limit(batch=batch, steps=min(steps, 200), num_threads=t)["instance_steps_per_s"] for t in (1, 2)}
    best = max(limits.values())
    rates = {k: batch * steps / float(np.median(w)) for k, w in walls.items()}
    return {"batch": batch, "steps": steps, "rounds": rounds, "threads": num_threads, "rates": rates,
            "ratio_to_limit": {k: r / best for k, r in rates.items()}, "aba_limit": limits,
            "same_rms": bool(np.array_equal(rms["logged"], rms["quiet"], equal_nan=True)),
            "load_before": load0, "load_after": os.getloadavg()[0]}


def xy_table_study(runs: int = 1000, duration: float = 20.0, controllers=("robust_adaptive",),
                   integrator: str | None = None, workers: int | None = None, count_aba: bool = True,
                   processes: int | None = None, constant: bool = True) -> dict:
    """Wall time of ``run_study("xy_table", runs=..., duration=...)``: in-process (on ``processes`` local
    worker processes, None: ``run_study``'s choice, one per core for this study; their start-up included), or
    on a LocalCluster of ``workers`` (cluster startup included), with the 1-minute load average before and after.

    In-process, also the CPU time of this process and its worker processes and, with ``count_aba`` and one
    process, the study's ABA floor: the rows it passed to ``pin.abaInParallel`` (counted by a wrapper, every
    call) times the cost of one row of ``abaInParallel`` alone on the XY table at B = 1000 and one thread
    (:func:`aba_limit`, timed right after in the same process). ``aba_share`` = floor / wall: the part of
    the study no code around Pinocchio's ABA could remove on one core.

    ``dynamics_path``: :attr:`BatchPlant.dynamics_path` of the study's plants (``"constant"`` on the
    all-prismatic XY table: no ABA row at all). ``constant=False`` (one process only): the batches built
    in this process take the ABA path instead (``BatchDynamics.constant`` off), the same numbers to
    round-off, for a before/after in the same conditions.
    """
    import os
    import resource

    import pinocchio as pin

    import adaptive_rb.batch.lockstep as lockstep
    from adaptive_rb.montecarlo import draw_plants, run_study
    from adaptive_rb.montecarlo.execution import local_processes
    from adaptive_rb.presets import load_preset

    if not constant and (workers is not None or processes != 1):
        raise ValueError("xy_table_study(constant=False) needs processes=1 (the ABA path is set in this process)")
    path = draw_plants(load_preset("xy_table"), 2, 0.3, seed=0).batch_plant("xy_table").dynamics_path
    real_dynamics = lockstep.BatchDynamics
    if not constant:
        def aba_dynamics(plant):
            d = real_dynamics(plant)
            d.constant = False
            return d
        lockstep.BatchDynamics = aba_dynamics
        path = "abaInParallel"
    if workers is None and processes is None:
        processes = local_processes(runs * len(controllers),
                                    int(round(duration / load_preset("xy_table").simulation["control_dt"])))

    with warnings.catch_warnings():  # warm-up: numba's kernels compiled or loaded from its cache, not timed
        warnings.simplefilter("ignore", RuntimeWarning)
        run_study("xy_table", list(controllers), 2, 0.3, seed=0, duration=0.05, transient=0.0, integrator=integrator)
    counted = {"rows": 0, "calls": 0}
    real = pin.abaInParallel
    if count_aba and workers is None and processes == 1:
        def counting(threads, pool, q, v, tau, a):
            counted["rows"] += q.shape[1]
            counted["calls"] += 1
            return real(threads, pool, q, v, tau, a)
        pin.abaInParallel = counting
    load0 = os.getloadavg()[0]
    try:
        children = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0, c0, k0 = time.perf_counter(), time.process_time(), children.ru_utime + children.ru_stime
        short = duration <= load_preset("xy_table").simulation["transient"]  # a shorter study: half a transient
        study = run_study("xy_table", list(controllers), runs, 0.3, seed=0, duration=duration,
                          transient=duration / 2 if short else None,
                          integrator=integrator, workers=workers, processes=1 if workers is not None else processes)
        children = resource.getrusage(resource.RUSAGE_CHILDREN)
        wall = time.perf_counter() - t0
        cpu = time.process_time() - c0 + children.ru_utime + children.ru_stime - k0
    finally:
        pin.abaInParallel = real
        lockstep.BatchDynamics = real_dynamics
    out = {"preset": "xy_table", "dynamics_path": path, "runs": runs, "duration": duration, "controllers": list(controllers),
           "workers": workers, "processes": processes, "integrator": study.settings["integrator"], "wall_s": wall,
           "cpu_s": cpu if workers is None else None, "load_before": load0, "load_after": os.getloadavg()[0],
           "target_s": STUDY_TARGET_S, "met": wall < STUDY_TARGET_S,
           "failures": {k: v["failures"]["total"] for k, v in study.stats.items()}}
    if counted["rows"]:
        lim = aba_limit(batch=1000, steps=200, num_threads=1, preset="xy_table")
        floor = counted["rows"] / lim["instance_steps_per_s"]
        steps = runs * int(round(duration / 1e-3))
        out.update({"aba_rows": counted["rows"], "aba_calls": counted["calls"], "aba_rows_per_run_step":
                    counted["rows"] / steps, "aba_floor_s": floor, "aba_share": floor / wall})
    return out


def stick_slip_paths(runs: int = 30, duration: float = 3.0, preset: str = "xy_table", integrator: str = "rk4") -> dict:
    """The batch's two Tustin stick–slip steps on the same drawn plants, in this process: the compiled per-run
    state machine (``BatchDynamics.compiled``, the default) and the vectorised numpy path (``compiled =
    False``); wall and CPU seconds of each, and the largest difference of their q traces (0.0: the same
    numbers)."""
    import os

    import numpy as np

    import adaptive_rb.batch.lockstep as lockstep
    from adaptive_rb.batch import simulate_batch
    from adaptive_rb.montecarlo import draw_plants
    from adaptive_rb.presets import load_preset

    p = load_preset(preset)
    bp = draw_plants(p, runs, 0.3, seed=0).batch_plant(p)
    real = lockstep.BatchDynamics
    out = {"preset": preset, "runs": runs, "duration": duration, "integrator": integrator,
           "load_before": os.getloadavg()[0]}
    traces = {}
    for compiled in (True, True, False):  # the first: a warm-up of the compiled kernels
        def dynamics(plant, compiled=compiled):
            d = real(plant)
            d.compiled = d.compiled and compiled
            return d
        lockstep.BatchDynamics = dynamics
        try:
            ctrl = p.build_controller("robust_adaptive", plant=p.build_plant())
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                t0, c0 = time.perf_counter(), time.process_time()
                res = simulate_batch(bp, ctrl, p.build_reference(), duration, integrator=integrator, record=True,
                                     transient=0.0)
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        finally:
            lockstep.BatchDynamics = real
        key = "compiled" if compiled else "vectorised"
        out[key] = {"wall_s": wall, "cpu_s": cpu}
        traces[key] = res.trace["q"]
    out["max_abs_dq"] = float(np.nanmax(np.abs(traces["compiled"] - traces["vectorised"])))
    out["speedup_cpu"] = out["vectorised"]["cpu_s"] / out["compiled"]["cpu_s"]
    out["load_after"] = os.getloadavg()[0]
    return out


def benchmark_batched(quick: bool = False, dask: bool = True) -> dict:
    """Both figures; ``quick`` shrinks them (B = 200, 100 runs of 3 s: the XY table's metrics skip a 2 s
    transient) for a smoke run.

    Keys: ``panda`` (in-process, default threads), ``panda_dask`` (two single-thread worker
    processes, when ``dask``), ``xy_table_study`` (in-process, the preset's RK4) and
    ``xy_table_study_euler``.
    """
    batch, dur, runs, length = (200, 0.2, 100, 3.0) if quick else (1000, 1.0, 1000, 20.0)
    out = {"panda": panda_throughput(batch=batch, duration=dur)}
    if dask:
        out["panda_dask"] = panda_throughput_dask(batch=batch, duration=dur)
    out["xy_table_study"] = xy_table_study(runs=runs, duration=length)
    out["xy_table_study_euler"] = xy_table_study(runs=runs, duration=length, integrator="euler")
    return out


if __name__ == "__main__":
    import json
    import sys

    if "--paths" in sys.argv:  # the compiled per-run stick–slip step against the vectorised one
        r = stick_slip_paths()
        print(f"{r['runs']} {r['preset']} plants x {r['duration']:g} s ({r['integrator']}): vectorised "
              f"{r['vectorised']['wall_s']:.1f} s wall / {r['vectorised']['cpu_s']:.1f} s CPU, compiled "
              f"{r['compiled']['wall_s']:.1f} s / {r['compiled']['cpu_s']:.1f} s ({r['speedup_cpu']:.1f}x CPU); "
              f"max |dq| {r['max_abs_dq']:.3g}; load {r['load_before']:.1f} -> {r['load_after']:.1f}")
        sys.exit(0)
    if "--panda-quiet" in sys.argv:  # the batch's controller update without and with its diagnostics
        r = panda_quiet_update()
        print(f"panda B={r['batch']} x {r['steps']} steps, {r['threads']} ABA thread(s), median of {r['rounds']}: "
              f"diagnostics kept {r['rates']['logged']:,.0f}, not kept {r['rates']['quiet']:,.0f} instance-steps/s "
              f"({r['ratio_to_limit']['logged']:.2f} -> {r['ratio_to_limit']['quiet']:.2f} of the best limit; "
              f"limit 1/2 threads {r['aba_limit'][1]:,.0f} / {r['aba_limit'][2]:,.0f}); same RMS: {r['same_rms']}; "
              f"load {r['load_before']:.1f} -> {r['load_after']:.1f}")
        sys.exit(0)
    if "--study-only" in sys.argv:  # the deliverable figure alone: the 1000-run XY study, the preset's RK4
        opt = {a.split("=", 1)[0]: a.split("=", 1)[1] for a in sys.argv if a.startswith("--") and "=" in a}
        aba = "--aba" in sys.argv
        procs = int(opt["--processes"]) if "--processes" in opt else (1 if aba else None)
        out = {"xy_table_study": xy_table_study(runs=int(opt.get("--runs", 1000)),
                                                duration=float(opt.get("--duration", 20.0)), processes=procs,
                                                constant=not aba)}
    else:
        out = benchmark_batched(quick="--quick" in sys.argv, dask="--no-dask" not in sys.argv)
    for key in ("panda", "panda_dask"):
        if key in out:
            p = out[key]
            how = f"{p['workers']} worker processes" if "workers" in p else f"{p['threads']} ABA thread(s)"
            print(f"{key}: B={p['batch']} {p['integrator']} {p['controller']}, {how}: "
                  f"{p['instance_steps_per_s']:,.0f} instance-steps/s "
                  f"(target {p['target']:,.0f}: {'met' if p['met'] else 'missed'})")
            for t, lim in p.get("aba_limit", {}).items():
                print(f"  abaInParallel alone, B={lim['batch']}, {t} thread(s): {lim['instance_steps_per_s']:,.0f} "
                      f"instance-steps/s")
            if "ratio_to_limit" in p:
                print(f"  batch / best limit: {p['ratio_to_limit']:.2f} (target >= {p['limit_fraction']}: "
                      f"{'met' if p['limit_met'] else 'missed'})")
    for key in ("xy_table_study", "xy_table_study_euler"):
        if key not in out:
            continue
        s = out[key]
        print(f"{key}: {s['runs']} runs x {s['duration']:g} s ({s['integrator']}, {', '.join(s['controllers'])}): "
              f"{s['wall_s']:.1f} s (target < {s['target_s']:g} s for 1000 x 20 s: "
              f"{('met' if s['met'] else 'missed') if (s['runs'], s['duration']) == (1000, 20.0) else 'not this study'}), "
              f"load {s['load_before']:.1f} -> {s['load_after']:.1f}"
              + (f", CPU {s['cpu_s']:.1f} s" if s.get("cpu_s") is not None else "")
              + (f", {s['processes']} process(es)" if s.get("processes") else "")
              + f"; dynamics: {s['dynamics_path']}")
        if "aba_floor_s" in s:
            print(f"  ABA alone: {s['aba_rows_per_run_step']:.2f} rows a run-step, {s['aba_floor_s']:.1f} s "
                  f"({s['aba_share']:.2f} of the wall time)")
    if "--json" in sys.argv:
        print(json.dumps(out))
