"""Benchmark: wall time of tuning one controller on the Panda over 8 plants (target < 2 min on 2 cores).

8 plants = the nominal one + 7 drawn at ±30 % (:func:`adaptive_rb.montecarlo.draw_plants`);
``--trials`` parameter sets of robust_adaptive's knobs (:func:`adaptive_rb.tuning.tune`),
``--batch`` of them per lockstep batch, ``--duration`` s runs (transient ``--transient``), RK4
at the preset's 1 kHz. No cache: every trial is simulated. A benchmark, not a test.

    python benchmarks/tune_panda.py [--controller robust_adaptive] [--trials 16] [--batch 16] [--duration 3]
"""
from __future__ import annotations

import argparse
import json
import sys
import time

TARGET_S = 120.0


def benchmark_tune_panda(controller: str = "robust_adaptive", trials: int = 16, batch: int = 16,
                         duration: float = 3.0, transient: float = 1.0, seed: int = 0) -> dict:
    """Tune ``controller`` on the Panda over 8 plants; the wall time and what it found."""
    from adaptive_rb.presets import load_preset
    from adaptive_rb.tuning import tune

    preset = load_preset("panda")
    t0 = time.perf_counter()
    res = tune(preset, controller, None, trials=trials, batch=batch, plants=7, perturb=0.3, seed=seed,
               duration=duration, transient=transient, progress=sys.stderr.isatty())
    wall = time.perf_counter() - t0
    steps = int(round(duration / preset.simulation["control_dt"]))
    runs = res.evaluations * 8
    return {"controller": controller, "trials": trials, "batch": batch, "plants": 8, "duration_s": duration,
            "wall_time_s": wall, "target_s": TARGET_S, "met": wall < TARGET_S,
            "instance_steps_per_s": runs * steps / wall, "best_worst_rms_rad": res.best.score,
            "status": res.status, "diverged_trials": sum(t.diverged > 0 for t in res.trials)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="robust_adaptive")
    ap.add_argument("--trials", type=int, default=16)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--transient", type=float, default=1.0)
    args = ap.parse_args(argv)
    out = benchmark_tune_panda(args.controller, args.trials, args.batch, args.duration, args.transient)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
