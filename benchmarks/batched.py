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


def panda_throughput(batch: int = 1000, duration: float = 0.5, controller: str = "robust_adaptive",
                     integrator: str = "euler") -> dict:
    """Closed-loop instance-steps per second of ``batch`` perturbed Pandas in lockstep."""
    from adaptive_rb.batch import simulate_batch
    from adaptive_rb.montecarlo import draw_plants
    from adaptive_rb.presets import load_preset

    preset = load_preset("panda")
    plant = draw_plants(preset, batch, 0.3, seed=0).batch_plant(preset)
    ctrl = preset.build_controller(controller, plant=preset.build_plant())
    ref = preset.build_reference()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        simulate_batch(plant, ctrl, ref, 0.02, integrator=integrator)  # warm-up (numba, caches)
        t0 = time.perf_counter()
        res = simulate_batch(plant, ctrl, ref, duration, integrator=integrator)
        wall = time.perf_counter() - t0
    steps = int(round(duration / ctrl.dt))
    rate = batch * steps / wall
    return {"robot": "panda", "batch": batch, "steps": steps, "integrator": integrator, "controller": controller,
            "wall_s": wall, "instance_steps_per_s": rate, "target": PANDA_TARGET, "met": rate >= PANDA_TARGET,
            "diverged": int(res.diverged.sum()), "threads": plant.num_threads}


def xy_table_study(runs: int = 1000, duration: float = 20.0, controllers=("robust_adaptive",),
                   integrator: str | None = None) -> dict:
    """Wall time of ``run_study("xy_table", runs=..., duration=...)`` in-process."""
    from adaptive_rb.montecarlo import run_study

    t0 = time.perf_counter()
    study = run_study("xy_table", list(controllers), runs, 0.3, seed=0, duration=duration, integrator=integrator)
    wall = time.perf_counter() - t0
    return {"preset": "xy_table", "runs": runs, "duration": duration, "controllers": list(controllers),
            "integrator": study.settings["integrator"], "wall_s": wall, "target_s": STUDY_TARGET_S,
            "met": wall < STUDY_TARGET_S,
            "failures": {k: v["failures"]["total"] for k, v in study.stats.items()}}


def benchmark_batched(quick: bool = False) -> dict:
    """Both figures; ``quick`` shrinks them (B = 200, 100 runs of 2 s) for a smoke run."""
    if quick:
        return {"panda": panda_throughput(batch=200, duration=0.2),
                "xy_table_study": xy_table_study(runs=100, duration=2.0)}
    return {"panda": panda_throughput(), "xy_table_study": xy_table_study()}


if __name__ == "__main__":
    import json
    import sys

    out = benchmark_batched(quick="--quick" in sys.argv)
    p, s = out["panda"], out["xy_table_study"]
    print(f"panda B={p['batch']} {p['integrator']} {p['controller']}: {p['instance_steps_per_s']:,.0f} "
          f"instance-steps/s (target {p['target']:,.0f}: {'met' if p['met'] else 'missed'})")
    print(f"xy_table study {s['runs']} runs x {s['duration']:g} s ({s['integrator']}): {s['wall_s']:.1f} s "
          f"(target < {s['target_s']:g} s: {'met' if s['met'] else 'missed'})")
    if "--json" in sys.argv:
        print(json.dumps(out))
