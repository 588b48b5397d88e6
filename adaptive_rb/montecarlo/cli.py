"""``adaptive-rb montecarlo``: the subcommand's arguments and its report."""
from __future__ import annotations

import json
import sys
from typing import Any

from .plot import plot_study
from .study import DEFAULT_CONTROLLERS, run_study

__all__ = ["add_subparser", "main", "JSON_SCHEMA"]

#: The ``schema`` key of ``adaptive-rb montecarlo --json`` (bumped when a key changes meaning).
JSON_SCHEMA = "adaptive_rb.montecarlo/1"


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
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override one preset value (a TOML literal), as for run and compare, e.g. --set "
                        "controllers.adaptive.deadzone.leakage=0; one KEY=VALUE per --set: repeat the flag for more")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--plot", default=None, metavar="FILE.png", help="box plot of the RMS distributions")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask scheduler address, or 'local' for a LocalCluster")
    p.add_argument("--workers", type=int, default=None, help="LocalCluster workers (implies Dask)")
    p.add_argument("--chunks", type=int, default=None, help="chunks the runs are split into")
    p.add_argument("--processes", type=int, default=None,
                   help="local worker processes for the chunks, without Dask (default: one per idle core, at most one "
                        "per 2e6 plant x control steps; 1: in this process)")
    from .._commands import add_allow_import

    add_allow_import(p)
    p.set_defaults(func=main)


def main(args) -> int:
    """Entry point of ``adaptive-rb montecarlo``; returns the exit status.

    0 when no plant diverged, 1 when one did, 2 a usage error, 74 when ``--plot`` could not be
    written (the report is still printed), 128 + the signal number after Ctrl-C or SIGTERM (the
    plants finished by then are reported; a second Ctrl-C while they are reported is noted, not
    obeyed: :func:`adaptive_rb._interrupt.defer_further`).
    """
    from .._text import printable
    from .._commands import _Outputs

    try:
        if args.plot:
            from .._atomic import check_output_path
            from ..plots import FIGURE_SUFFIXES

            check_output_path(args.plot, FIGURE_SUFFIXES, what="--plot")
        if not 0 <= args.perturb < 1:
            raise ValueError(f"--perturb must be in [0, 1); got {args.perturb!r}")
        from ..experiments import prepare

        preset = prepare(args.preset, args.set or ())
        study = run_study(preset, [c.strip() for c in args.controllers.split(",") if c.strip()], args.runs,
                          args.perturb, args.seed, args.duration, scheduler=args.scheduler, chunks=args.chunks,
                          workers=args.workers, integrator=args.integrator, transient=args.transient,
                          processes=args.processes,
                          progress=lambda done, total: print(f"montecarlo: chunk {done}/{total} finished",
                                                             file=sys.stderr, flush=True))
    except (ValueError, FileNotFoundError) as exc:
        print(printable(f"adaptive-rb montecarlo: error: {exc}"), file=sys.stderr)
        return 2
    from .._interrupt import exit_code

    summary = {"schema": JSON_SCHEMA, **study.summary(), "overrides": list(args.set or ())}
    s = study.settings
    out = _Outputs()
    if args.plot and s["runs_completed"] and out.write("--plot", args.plot, lambda: plot_study(study, args.plot)):
        summary["plot"] = str(args.plot)
    summary["outputs"] = out.report
    diverged = sum(st["failures"]["diverged"] for st in study.stats.values())
    code = exit_code() if s["interrupted"] or out.interrupted else (out.code or (1 if diverged else 0))
    if s["interrupted"]:
        print(f"adaptive-rb montecarlo: interrupted: {s['runs_completed']} of {s['runs']} plants finished; "
              f"reporting those", file=sys.stderr)
    if args.json:
        from ..experiments import _jsonable

        json.dump(_jsonable(summary), sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
        return code
    from .._units import position
    from ..experiments import joint_units

    units = joint_units(preset.build_robot())
    print(f"{printable(study.preset)}: {s['runs_completed']} plants (perturb {study.draws.perturb:g}, seed {s['seed']}), "
          f"{s['duration']:g} s, {s['integrator']}; RMS error per joint ({printable(', '.join(study.joint_names))})")
    fmt = lambda xs: "[" + ", ".join("n/a" if x is None else position(x, u)  # noqa: E731
                                     for x, u in zip(xs, units)) + "]"
    for name, st in study.stats.items():
        f = st["failures"]
        print(f"  {printable(name):<18} median {fmt(st['rms_median'])}  p95 {fmt(st['rms_p95'])}  worst {fmt(st['rms_worst'])}"
              f"  failures {f['total']} (diverged {f['diverged']}, left the funnel {f['left_funnel']})")
        for f in st["failed_plants"]:
            when = "" if f["time"] is None else f" at t = {f['time']:.6g} s"
            print(f"    plant {f['plant']}: {f['kind']}{when}: {printable(f['message'])}")
    if "plot" in summary:
        print(f"  plot: {summary['plot']}")
    return code
