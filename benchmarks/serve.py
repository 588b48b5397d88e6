"""The fixed-rate runner's timing at 1 kHz against the simulated drive, idle and under load.

    python benchmarks/serve.py [--cycles 10000] [--controller robust_adaptive] [--preset xy_table]
                               [--python] [--json FILE]

For each condition, one ``adaptive-rb serve PRESET --controller NAME --c --json`` run (a fresh
process) of ``--cycles`` cycles (default 10⁴, 10 s at the preset's 1 kHz) of the exported C law
(:class:`~adaptive_rb.export.CController`; ``--python``: the Python controller) against the
loopback drive (the preset's plant in a separate process over UDP on 127.0.0.1,
:mod:`adaptive_rb.hardware.loopback`), in the default scheduling class (``--realtime``: also
both conditions again under SCHED_FIFO, the loop and the plant):

- ``idle``: nothing else started by the benchmark (the machine's own load is reported);
- ``load``: one extra process burning a core (``python -c "while True: pass"``, niced 0) for
  the whole run.

Each condition reports the jitter (each cycle's start minus its release time k·T): median, 99th
percentile and max, in µs; the compute time (start to write) median and max; the deadline misses
(the command written after r_k + T) in all and per 10⁴ cycles; the lost packets; and the 1-minute
load average before and after. The run is never stopped on misses (``--max-missed`` 10⁹) nor on
lost packets (``--max-lost`` 1000): the figures are the counts. Prints one JSON object (and writes it to ``--json``).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time


def _burner() -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", "while True: pass"])


def run_condition(preset_name: str, controller: str, cycles: int, use_c: bool, load: bool,
                  realtime: bool = False) -> dict:
    """One ``adaptive-rb serve --json`` run of ``cycles`` cycles, in a fresh process; its summary and the load."""
    from adaptive_rb.experiments import prepare

    dt = prepare(preset_name, ()).simulation["control_dt"]
    cmd = [sys.executable, "-m", "adaptive_rb.cli", "serve", preset_name, "--controller", controller,
           "--duration", repr(cycles * dt), "--json", "--max-missed", str(10**9), "--max-lost", "1000"]
    cmd += ["--c"] * use_c + ["--realtime"] * realtime
    burner = _burner() if load else None
    try:
        if load:
            time.sleep(1.0)  # the burner running before the clock starts
        before = os.getloadavg()[0]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600 + 2 * cycles * dt)
        after = os.getloadavg()[0]
    finally:
        if burner is not None:
            burner.kill()
            burner.wait()
    if proc.returncode not in (0, 1):
        raise RuntimeError(f"{' '.join(cmd)} exited with {proc.returncode}:\n{proc.stderr}")
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    keep = ("reason", "cycles", "rate_hz", "jitter_median_us", "jitter_p99_us", "jitter_max_us", "compute_median_us",
            "compute_max_us", "missed", "missed_per_1e4", "lost_packets")
    name = ("load (1 extra process burning a core)" if load else "idle") + (", --realtime (SCHED_FIFO)" if realtime
                                                                         else "")
    return {"condition": name, **{k: (round(summary[k], 2) if isinstance(summary[k], float) else summary[k])
                                  for k in keep},
            "loadavg_1min_before": before, "loadavg_1min_after": after}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=10_000)
    ap.add_argument("--preset", default="xy_table")
    ap.add_argument("--controller", default="robust_adaptive")
    ap.add_argument("--python", action="store_true", help="serve the Python controller instead of its exported C")
    ap.add_argument("--realtime", action="store_true",
                    help="also both conditions with adaptive-rb serve --realtime (SCHED_FIFO; needs CAP_SYS_NICE)")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args(argv)
    if args.cycles < 1:
        ap.error(f"--cycles must be >= 1; got {args.cycles}")
    rows = [run_condition(args.preset, args.controller, args.cycles, not args.python, load, rt)
            for rt in ((False, True) if args.realtime else (False,)) for load in (False, True)]
    out = {"preset": args.preset, "controller": args.controller, "law": "Python" if args.python else "exported C",
           "rate_hz": rows[0]["rate_hz"], "cycles": args.cycles,
           "cpus": os.cpu_count(), "platform": platform.platform(), "conditions": rows,
           "command": "python benchmarks/serve.py " + " ".join(argv if argv is not None else sys.argv[1:])}
    text = json.dumps(out, indent=1)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            f.write(text + "\n")
    print(text)
    return out


if __name__ == "__main__":
    main()
