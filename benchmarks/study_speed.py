"""The fair study's tuning batch: CPU seconds per row-step of one lockstep batch per controller, and the projection.

One batch is what ``adaptive-rb tune PRESET --controller C --trials 16 --batch 16 --plants 3`` simulates: the
16 candidate tables (17 with the preset's own, in the first batch) on the nominal plant and 3 perturbed ones,
in one :func:`~adaptive_rb.batch.simulate_batch` over the fair study's tuning window (10 s lengthened to hold
3 velocity reversals per moving joint: 41.134 s on xy_table, 20.5 s on two_link_arm). The fair study (``benchmarks/fair_comparison.py --trials 160 --batch
16``) runs 10 such batches per controller per preset, so its tuning costs about

    Σ_presets Σ_controllers 10 × (CPU s of one batch)

on one core (the held-out evaluation and the nominal comparison runs come on top). Issue 22's target is the
whole study under 10 minutes on the 2-core machine. The figures are CPU seconds of this process
(``time.process_time``) after a short warm-up run (numba's compilation is not counted), printed with the
load average before and after: on a shared machine they are ratios to compare, not asserted anywhere.

``python benchmarks/study_speed.py`` (``--presets xy_table,two_link_arm``, ``--controllers ...``,
``--trials 16``, ``--plants 3``, ``--duration S`` to shorten the window (transient 0.1 S, no reversal count),
``--json``).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import warnings

CONTROLLERS = ("robust_adaptive", "adaptive_gain_matched", "dob", "adrc", "eso_compensated")
PRESETS = ("xy_table", "two_link_arm")
#: Batches per controller per preset in the fair study (160 trials, 16 a batch).
STUDY_BATCHES = 10
#: Issue 22's target for the whole fair study, s.
TARGET_S = 600.0
#: The fair study's tuning window: a FAIR_SPAN-s run lengthened to hold FAIR_REVERSALS velocity reversals per
#: moving joint after FAIR_TRANSIENT s (benchmarks/fair_comparison.py's defaults; 41.134 s on xy_table,
#: 20.5 s on two_link_arm).
FAIR_SPAN, FAIR_TRANSIENT, FAIR_REVERSALS = 10.0, 2.0, 3


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def one_batch(preset: str, controller: str, trials: int = 16, plants: int = 3, duration: float | None = None,
              seed: int = 0) -> dict:
    """CPU s and row-steps of the first tuning batch of ``controller`` on ``preset`` (``trials`` tables)."""
    from adaptive_rb.presets import load_preset
    from adaptive_rb.tuning import tune, window, with_reference
    from adaptive_rb.tuning import objective as _objective

    p = load_preset(preset)
    kw = dict(trials=trials, batch=trials, plants=plants, perturb=0.3, seed=seed, progress=False)
    if duration is None:  # the fair study's window (benchmarks/fair_comparison.py's defaults)
        window_s, _ = window(with_reference(p, None, FAIR_SPAN, FAIR_TRANSIENT), None, FAIR_TRANSIENT, FAIR_REVERSALS)
        short = {"duration": window_s, "transient": FAIR_TRANSIENT, "reversals": FAIR_REVERSALS}
    else:
        short = {"duration": duration, "transient": 0.1 * duration, "reversals": 0}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        tune(p, controller, None, **{**kw, "trials": 2, "batch": 2, "duration": 0.3, "transient": 0.1,
                                     "reversals": 0})  # warm-up: compile the kernels
        before, start = _objective.EVALUATIONS, time.process_time()
        wall = time.perf_counter()
        res = tune(p, controller, None, **short, **kw)
        cpu, wall = time.process_time() - start, time.perf_counter() - wall
    tables = _objective.EVALUATIONS - before
    steps = int(round(res.settings["duration"] / float(p.simulation["control_dt"])))
    rows = tables * (plants + 1)
    return {"preset": preset, "controller": controller, "tables": tables, "rows": rows, "steps": steps,
            "duration_s": res.settings["duration"], "cpu_s": cpu, "wall_s": wall,
            "us_per_row_step": 1e6 * cpu / (rows * steps), "us_per_step": 1e6 * cpu / steps}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default=",".join(PRESETS))
    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    ap.add_argument("--trials", type=int, default=16)
    ap.add_argument("--plants", type=int, default=3)
    ap.add_argument("--duration", type=float, default=None, help="s of a shortened window (transient 10 %% of it, "
                                                                 "no reversal count; default: the fair study's)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rows, load_before = [], _load()
    for preset in [s for s in args.presets.split(",") if s]:
        for controller in [s for s in args.controllers.split(",") if s]:
            r = one_batch(preset, controller, args.trials, args.plants, args.duration)
            r["load"] = _load()
            rows.append(r)
            if not args.json:
                print(f"{preset:13s} {controller:22s} {r['tables']:3d} tables x {args.plants + 1} plants, "
                      f"{r['steps']} steps: {r['cpu_s']:7.1f} CPU-s ({r['wall_s']:.1f} s wall), "
                      f"{r['us_per_step']:6.0f} us/step, {r['us_per_row_step']:5.2f} us/row-step  (load {r['load']})",
                      flush=True)
    projected = STUDY_BATCHES * sum(r["cpu_s"] for r in rows)
    out = {"batches": rows, "projected_tuning_cpu_s": projected, "target_s": TARGET_S, "load_before": load_before,
           "load_after": _load(), "cpus": os.cpu_count()}
    if args.json:
        json.dump(out, sys.stdout, indent=1)
        print()
    else:
        print(f"projected fair-study tuning ({STUDY_BATCHES} batches per controller per preset, one core): "
              f"{projected:.0f} CPU-s = {projected / 60:.1f} min (target {TARGET_S / 60:.0f} min for the whole "
              f"study; load before {load_before}, after {out['load_after']})")
    return 0 if math.isfinite(projected) else 1


if __name__ == "__main__":
    sys.exit(main())
