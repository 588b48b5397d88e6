"""``adaptive-rb export PRESET|ROBOT --controller NAME -o DIR``: the tuned controller as C99."""
from __future__ import annotations

import re
import shutil
import sys
from typing import Any

__all__ = ["add_subparser", "main"]


def add_subparser(subparsers) -> Any:
    """Register ``export`` on an argparse subparsers object; returns the parser."""
    from .c99 import EXPORTABLE

    p = subparsers.add_parser("export", help="write a tuned controller as dependency-free C99 (one .c, one .h)",
                              description="Write the controller with the preset's gains as C99: fixed n, no "
                                          "allocation, the gains as a parameter struct with the tuned values, the "
                                          "adaptive state in a struct the caller owns (docs/export.md). Exportable: "
                                          + ", ".join(EXPORTABLE) + ".")
    p.add_argument("preset", metavar="PRESET|ROBOT", help="preset name or TOML path, or any robot (its default preset)")
    p.add_argument("--controller", metavar="NAME", required=True, help="one of: " + ", ".join(EXPORTABLE))
    p.add_argument("-o", "--output", metavar="DIR", required=True, help="folder for PREFIX.h and PREFIX.c")
    p.add_argument("--prefix", metavar="NAME", help="C identifier prefix and file name (default: CONTROLLER)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a preset value; repeatable")
    p.add_argument("--lock", nargs="+", metavar="JOINT", help="joints to lock (as for run)")
    p.add_argument("--fmu", action="store_true",
                   help="write an FMI 2.0 co-simulation FMU, DIR/PREFIX.fmu (needs fmpy: the extra 'fmu'), instead of "
                        "the .c and .h")
    p.add_argument("--check", action="store_true",
                   help="also compile it with cc -O2 -std=c99 -Wall -Werror and compare 200 steps with Python")
    p.set_defaults(func=main)
    return p


def _fail(msg: str) -> int:
    print(f"adaptive-rb export: error: {msg}", file=sys.stderr)
    return 2


def main(args) -> int:
    """Entry point: 0 written, 1 ``--check`` failed, 2 a usage error (unknown preset, refused controller...)."""
    from ..experiments import prepare
    from .c99 import check_exportable, export_c, write_export

    try:
        check_exportable(args.controller)
        prefix = args.prefix or re.sub(r"[^A-Za-z0-9_]", "_", args.controller)
        preset = prepare(args.preset, args.set or (), None, None, args.lock)
        ctrl = preset.build_controller(args.controller)
        exp = export_c(ctrl, prefix=prefix, controller=args.controller, robot=preset.name)
        if args.fmu:
            from pathlib import Path

            from .fmu import write_fmu

            paths = (write_fmu(exp, Path(args.output) / f"{prefix}.fmu"),)
        else:
            paths = write_export(exp, args.output)
    except (ValueError, FileNotFoundError, NotImplementedError, OSError, RuntimeError) as exc:
        return _fail(str(exc))
    for path in paths:
        print(path)
    print(f"{args.controller} on {preset.name}: n = {exp.n_joints}, dt = {exp.dt:g} s, prefix {exp.prefix}"
          + (", ε_0 chosen from s(0) at the first update" if exp.auto_initial else ""), file=sys.stderr)
    if args.check:
        return _check(preset, args.controller, ctrl, exp)
    return 0


def _check(preset, name, ctrl, exp) -> int:
    import tempfile
    import warnings

    import numpy as np

    from ..reference import Reference
    from .ccontroller import CController

    if shutil.which("cc") is None:
        return _fail("--check needs the C compiler cc on PATH")
    ref_fn = preset.build_reference()
    with tempfile.TemporaryDirectory() as tmp:
        c = CController(ctrl, tmp, prefix=exp.prefix)
        ctrl.reset()
        rng = np.random.default_rng(0)
        worst = 0.0
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            for k in range(200):
                t = k * ctrl.dt
                ref = ref_fn(t)
                q = ref.q + rng.normal(scale=1e-3, size=ctrl.n_joints)
                v = ref.v + rng.normal(scale=1e-2, size=ctrl.n_joints)
                r = Reference(ref.q, ref.v, ref.a)
                u_py, u_c = ctrl.update(t, q, v, r), c.update(t, q, v, r)
                worst = max(worst, float(np.max(np.abs(u_py - u_c) / np.maximum(np.abs(u_py), 1e-300))))
    ok = worst <= 1e-12
    print(f"check: compiled with cc {' '.join(('-O2', '-std=c99', '-Wall', '-Werror'))}; 200 steps, largest relative "
          f"difference of u to Python {worst:.3g} ({'ok' if ok else 'FAILED'}, bound 1e-12)", file=sys.stderr)
    return 0 if ok else 1
