"""``adaptive-rb tune``: the command line of the tuner."""
from __future__ import annotations

import json
import sys
from typing import Any

from .budget import Budget
from .objective import REVERSALS
from .search import tune

__all__ = ["add_subparser", "main"]


def add_subparser(subparsers) -> Any:
    """Register ``tune`` on an argparse subparsers object; returns the parser."""
    p = subparsers.add_parser("tune", help="tune a controller's knobs to a chattering or effort budget",
                              description="Search a controller's dimensionless knobs (its SI gains when it has "
                                          "none) for the least worst-joint RMS error over the nominal plant and N "
                                          "perturbed ones, subject to a per-joint budget; write the tuned "
                                          "[controllers.NAME] table as TOML.")
    _arguments(p)
    return p


def _arguments(p) -> None:
    p.add_argument("preset", help="preset name (robots/NAME.toml) or path, or a robot (example-robot-data name or "
                                  "URDF path)")
    p.add_argument("--controller", required=True, help="controller name")
    p.add_argument("--budget", default=None, metavar="KIND=X",
                   help="chattering=X (N/s or N·m/s) or effort=X (N or N·m), per joint; X a number or one per joint "
                        "(comma-separated); default: no budget")
    p.add_argument("--plants", type=int, default=4, help="perturbed plants beside the nominal one (default 4)")
    p.add_argument("--perturb", type=float, default=0.3, help="relative perturbation p in [0, 1) (default 0.3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--trials", type=int, default=48, help="parameter sets evaluated (default 48)")
    p.add_argument("--batch", type=int, default=8, help="trials per lockstep batch (default 8)")
    p.add_argument("--duration", type=float, default=None,
                   help="s of each tuning run (default: the preset's, lengthened to hold --reversals velocity "
                        "reversals per moving joint after the transient; a shorter value is refused)")
    p.add_argument("--reversals", type=int, default=REVERSALS,
                   help=f"velocity reversals every moving joint's reference makes in a tuning window (default "
                        f"{REVERSALS}; 0 accepts any window)")
    p.add_argument("--transient", type=float, default=None, help="s excluded from the metrics (default: the preset's)")
    p.add_argument("-o", "--output", default=None, metavar="FILE.toml", help="write the tuned [controllers.NAME]")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")
    p.set_defaults(func=main)


def main(args) -> int:
    """Entry point of ``adaptive-rb tune``: 0 when the best is feasible, 1 when no trial met the budget, 2 a usage
    error, 74 when ``-o`` could not be written (the summary is still printed), 128 + the signal number after
    Ctrl-C or SIGTERM."""
    from .._atomic import write_text
    from .._text import printable
    from .._commands import _Outputs

    try:
        if args.output:
            from .._atomic import check_output_path

            check_output_path(args.output, (".toml",), what="-o")
        budget = Budget.parse(args.budget) if args.budget else None
        result = tune(args.preset, args.controller, budget, trials=args.trials, batch=args.batch,
                      plants=args.plants, perturb=args.perturb, seed=args.seed, duration=args.duration,
                      transient=args.transient, reversals=args.reversals, progress=True)
    except (ValueError, FileNotFoundError) as exc:
        print(printable(f"adaptive-rb tune: error: {exc}"), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        from .._interrupt import exit_code

        print("adaptive-rb tune: interrupted", file=sys.stderr)
        return exit_code()
    out = _Outputs()
    if args.output and out.write("-o", args.output, lambda: write_text(args.output, result.to_toml(), what="-o")):
        pass
    summary = result.summary()
    if args.output and out.report["-o"]["written"]:
        summary["output"] = str(args.output)
    summary["outputs"] = out.report
    if args.json:
        json.dump(summary, sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
    else:
        b = result.best
        print(f"{printable(result.preset)} {printable(result.controller)}: {len(result.trials)} trials, nominal + "
              f"{result.settings['plants']} plants; status {result.status}")
        print(f"  worst RMS per joint over the plants {result.rms_text()}")
        print(f"  {result.achieved_text()}")
        block = result.to_toml().split("\n[", 1)[-1].join(["[", ""])
        print("\n".join("  " + printable(line) for line in block.splitlines()))
        if args.output and out.report["-o"]["written"]:
            print(f"  written: {args.output}")
    if out.interrupted:
        from .._interrupt import exit_code

        return exit_code()
    return out.code or (0 if result.status != "infeasible" else 1)
