"""Benchmark: ``adaptive-rb margins`` in lockstep on the batch against the old path (one single run per probe).

The new path is :func:`adaptive_rb.margins.margins` (every controller's candidates of a round in one batch per
margin). The old path ran every probe as one single run in the Python loop; here it is measured in the same
process on a sample of the very probes the new path ran (``--sample`` per controller and margin, spread over
the candidates it tried), and its total is that mean × the number of probes (its own bisection ran about as
many: 21 runs per controller). Reported: wall and CPU seconds of each, the ratio, the 1-minute load average
before and after (2-core machine shared with other work: wall times are contended, CPU times less so).

    python benchmarks/margins_batch.py xy_table [--duration 40] [--controllers pd,adrc] [--sample 1]

``--sample 0`` skips the old path (the study's own wall and CPU time only). ``--round1 SECONDS`` times, in this
process and instead of the study, one batch of each kind of round 1 (the nominal + delay candidates; the
resonance candidates, at the substeps of their highest) over runs of SECONDS: CPU per control step, per run and
step, the substeps.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import time
import warnings


def _single_probe(preset, name, kind, value, cfg):
    from adaptive_rb.margins import _plants_of
    from adaptive_rb.simulate import SimulationDiverged, simulate

    sim = preset.simulation
    plants, substeps = _plants_of(preset, kind, [value], cfg)
    ctrl = preset.build_controller(name, plant=preset.build_plant())
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            simulate(plants[0], ctrl, preset.build_reference(), cfg["duration"], control_dt=sim["control_dt"],
                     substeps=substeps, integrator=sim["integrator"], progress=False, compiled=False)
    except SimulationDiverged:
        pass


def round1_cost(preset_name: str, names: list, duration: float) -> dict:
    """CPU and wall time of round 1's two batches (``_probe_batch``) over runs of ``duration`` s, and per control
    step (and per run and step) the difference to runs of 0.1 s: the set-up (controllers, plants, compiled
    kernels loaded) left out."""
    from adaptive_rb.margins import DEFAULTS, _candidates, _probe_batch
    from adaptive_rb.presets import load_preset

    preset = load_preset(preset_name)
    sim = preset.simulation
    T = float(sim["control_dt"])
    out = {}
    for kind in ("delay", "resonance"):
        timed = []
        for d in (0.1, 0.1, float(duration)):  # the first loads the compiled kernels and caches: not timed
            cfg = {**DEFAULTS, "duration": d, "transient": min(float(sim["transient"]), d / 2), "encoder": "motor",
                   "control_dt": T}
            values = ([None] if kind == "delay" else []) + _candidates(kind, None, cfg)
            task = {"preset": preset_name, "overrides": [], "kind": kind, "rows": {c: values for c in names},
                    "settings": cfg}
            w0, c0 = time.perf_counter(), time.process_time()
            res = _probe_batch(task)
            timed.append((time.perf_counter() - w0, time.process_time() - c0, int(round(d / T))))
        (_, c_short, n_short), (wall, cpu, steps) = timed[1:]
        rows = len(names) * len(values)
        per_step = (cpu - c_short) / (steps - n_short)
        out[kind] = {"rows": rows, "substeps": res[names[0]][0]["substeps"], "wall_s": wall, "cpu_s": cpu,
                     "setup_cpu_s": c_short - n_short * per_step, "cpu_per_step_ms": 1e3 * per_step,
                     "cpu_per_run_step_ms": 1e3 * per_step / rows}
    return out


def main() -> None:
    from adaptive_rb.controllers import CONTROLLER_NAMES
    from adaptive_rb.margins import margins, table
    from adaptive_rb.presets import load_preset

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("preset")
    ap.add_argument("--duration", type=float, default=None, help="s per run (default: margins' window)")
    ap.add_argument("--controllers", default=None)
    ap.add_argument("--sample", type=int, default=1, help="single runs per controller and margin (old path)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", default=None, help="write the figures here")
    ap.add_argument("--round1", type=float, default=None, metavar="SECONDS",
                    help="time round 1's two batches over runs of SECONDS instead of the study")
    args = ap.parse_args()
    names = args.controllers.split(",") if args.controllers else list(CONTROLLER_NAMES)
    load0 = os.getloadavg()[0]
    if args.round1 is not None:
        out = {"preset": args.preset, "controllers": names, "duration_s": args.round1, "load_before": load0,
               **round1_cost(args.preset, names, args.round1), "load_after": os.getloadavg()[0]}
        print(json.dumps(out, indent=1))
        return
    w0, c0 = time.perf_counter(), time.process_time()
    study = margins(args.preset, names, duration=args.duration, workers=args.workers)
    wall, cpu_self = time.perf_counter() - w0, time.process_time() - c0
    ch = os.times()
    cpu_children = ch.children_user + ch.children_system
    load1 = os.getloadavg()[0]
    cfg = study["settings"]
    probes = sum(len(r[k].get("tried", [])) for r in study["controllers"].values() for k in ("delay", "resonance"))
    probes += len(names)  # the nominal runs
    preset = load_preset(args.preset)
    # the old path: single Python-loop runs of a sample of the same probes
    w0, c0 = time.perf_counter(), time.process_time()
    runs = 0
    for name in names:
        for kind in ("delay", "resonance"):
            tried = study["controllers"][name][kind].get("tried", [])
            if not tried:
                continue
            if args.sample <= 0:
                break
            step = max(1, len(tried) // args.sample)
            for value, _, _ in tried[::step][:args.sample]:
                _single_probe(preset, name, kind, value, cfg)
                runs += 1
    single_wall, single_cpu = time.perf_counter() - w0, time.process_time() - c0
    # no old-path figures without a sampled single run (--sample 0)
    old_wall = single_wall / runs * probes if runs else None
    old_cpu = single_cpu / runs * probes if runs else None
    out = {"preset": args.preset, "controllers": names, "duration_s": cfg["duration"], "rounds": cfg["rounds"],
           "probes_per_round": cfg["probes"], "runs": probes, "batch_wall_s": wall,
           "batch_cpu_s": cpu_self + cpu_children, "single_runs_sampled": runs, "single_wall_per_run_s":
           single_wall / runs if runs else None, "old_path_wall_s_estimate": old_wall, "old_path_cpu_s_estimate":
           old_cpu, "speedup_wall": old_wall / wall if runs else None,
           "speedup_cpu": old_cpu / max(cpu_self + cpu_children, 1e-9) if runs else None,
           "load_before": load0, "load_after": load1, "load_end": os.getloadavg()[0], "cores": os.cpu_count()}
    print(table(study))
    print(json.dumps(out, indent=1))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"benchmark": out, "study": study}, fh, indent=1, default=str)


if __name__ == "__main__":
    main()
