"""The ``adaptive-rb`` command line.

::

    adaptive-rb check ROBOT [--samples N] [--seed S]
    adaptive-rb robots [--no-load]
    adaptive-rb run PRESET [--controller NAME] [--duration T] [--gains FILE.toml] [--set KEY=VALUE]...
                    [--json] [--plot FILE.png] [--save FILE.npz] [--csv FILE.csv] [--meshcat] [--html FILE.html]
    adaptive-rb compare PRESET [--controllers a,b,...] [--duration T] [--gains FILE.toml] [--set KEY=VALUE]...
                        [--json] [--plot FILE.png]
    adaptive-rb init ROBOT [--lock JOINT ...] [-o FILE.toml]

``--set KEY=VALUE`` takes one key and value; repeat the flag for more.
PRESET may also be any robot (an example-robot-data name or a URDF path): it then runs on the
default preset that ``init`` writes (a plant and reference derived from the URDF, model-scaled gains).

Tables and ``--json`` go to stdout; progress and notes go to stderr. Exit codes
(docs/exit_codes.md), the first that applies:

- 130 after Ctrl-C, 143 after SIGTERM (what had finished is written and printed first);
- 141 stdout was closed (a broken pipe, e.g. ``| head``): the files were written first;
- 74 an output file (``--save``, ``--csv``, ``--html``, ``--plot``, ``--pareto``) could not be
  written after the run (a full disk, a file-size limit, a folder gone): the others are
  written, the table or JSON printed, and the error named on stderr;
- 2 a usage error (unknown preset, controller or ``--set`` key, bad value, an output path that
  cannot be written, checked before the run), with the message on stderr;
- 1 a failed check, a diverged run, a run whose controller raised an exception or called
  ``sys.exit()`` (status "error"), or a degraded one with ``--strict``;
- 0 success (a degraded run warns on stderr).

Text from a file (joint, body and preset names, messages built from them) is printed through
:func:`adaptive_rb._text.printable`: control characters escaped, one line each.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
import warnings
from typing import Callable, Sequence

from ._commands import (EXIT_PIPE, EXIT_WRITE, UsageError, _err, _Outputs, add_allow_import,  # noqa: F401
                        allowed_modules, allowing)
from ._text import printable

__all__ = ["main", "build_parser", "EXIT_WRITE", "EXIT_PIPE"]

# ----------------------------------------------------------------------- check
def _cmd_check(args) -> int:
    from .checks import check_dynamics, check_physical
    from .model import MASS_MATRIX_EIGEN_FLOOR, ModelError
    from ._limits import MAX_SAMPLES, check_count, check_seed
    from .presets import load_robot

    try:  # the counts first: a bad one is refused before the robot loads
        check_count("--samples", args.samples, MAX_SAMPLES, why="random states")
        check_seed("--seed", args.seed)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    try:
        robot = load_robot(args.robot)
    except ModelError as exc:  # physically invalid numbers: a failed check, not a usage error
        print(printable(f"{args.robot}: physical consistency FAILED at load: {exc}"))
        return 1
    except (ValueError, FileNotFoundError, TypeError) as exc:
        raise UsageError(str(exc)) from None
    t0 = time.perf_counter()
    res = check_dynamics(robot, samples=args.samples, seed=args.seed)
    print(f"{printable(robot.name)}: nv = {robot.nv}, {res.samples} random states (seed {args.seed}), "
          f"{time.perf_counter() - t0:.2f} s")
    rows = [("skew", "max|N + Nᵀ|, N = Ṁ − 2C", res.skew),
            ("power", "|q̇ᵀ (Ṁ − 2C) q̇|", res.power),
            ("rnea", "|C q̇ + G − RNEA(q, q̇, 0)|", res.rnea),
            ("symmetric", "|M − Mᵀ|", res.symmetric)]
    for key, what, val in rows:
        print(f"  {key:<10} {val:10.3e}   {what} (relative)")
    phys = check_physical(robot, samples=args.samples, seed=args.seed)
    massless = f"; massless: {printable(', '.join(phys.massless))}" if phys.massless else ""
    print(f"  {'mass':<10} {phys.min_mass:10.3e}   smallest of {phys.bodies} moving bodies, kg (must be >= 0"
          f"{massless})")
    print(f"  {'inertia':<10} {'ok' if not phys.inertia else 'FAILED':>10}   positive semidefinite, triangle "
          f"inequality, at every body")
    for msg in phys.inertia:
        print(f"    {printable(msg)}")
    print(f"  {'M(q)':<10} {phys.mass_matrix_eig:10.3e}   smallest eigenvalue of D^-1/2 M D^-1/2 "
          f"(must be > {MASS_MATRIX_EIGEN_FLOOR:.0e})")
    if phys.mass_matrix:
        print(f"    {printable(phys.mass_matrix)}")
    ok = res.ok and phys.ok
    print(f"worst residual {res.worst:.3e}, tolerance {res.tolerance:.0e}, physical consistency "
          f"{'ok' if phys.ok else 'FAILED'}: {'ok' if ok else 'FAILED'}")
    return 0 if ok else 1


# ---------------------------------------------------------------------- robots
def _cmd_robots(args) -> int:
    from .model import load_example_robot
    from .presets import load_preset, preset_names

    print("presets (robots/*.toml):")
    for name in preset_names():
        try:
            p = load_preset(name)
            print(f"  {printable(name):<14} n = {p.n_joints:<2} {printable(p.description)}")
        except Exception as exc:  # a broken preset must not hide the others
            print(f"  {printable(name):<14} cannot load: {printable(exc)}")
    from example_robot_data import robots_loader

    loaders = robots_loader.ROBOTS
    fixed = sorted(n for n, cls in loaders.items() if not getattr(cls, "free_flyer", False))
    floating = sorted(n for n in loaders if n not in fixed)
    if args.no_load:
        print("example-robot-data, fixed base by the loader's free_flyer flag (not loaded):")
        print("  " + ", ".join(fixed))
    else:
        print("example-robot-data, fixed base, loaded with adaptive_rb.load_robot:")
        t0 = time.perf_counter()
        for name in fixed:
            try:
                r = load_example_robot(name)
                print(f"  {name:<26} n = {r.nv}")
            except Exception as exc:
                print(f"  {name:<26} does not load: {printable(str(exc).splitlines()[0][:100])}")
        _err(f"(loaded {len(fixed)} robots in {time.perf_counter() - t0:.1f} s; --no-load lists them by flag)")
    print("example-robot-data, floating base (load with lock_joints=['root_joint']):")
    print("  " + ", ".join(floating))
    return 0


# ------------------------------------------------------------------- run/compare
def _prepare(args):
    from .experiments import prepare
    from .presets import is_preset

    try:
        base, lock = args.preset, args.lock
        if not is_preset(base):
            base, lock = _default_preset(args.preset, args.lock), None
        if getattr(args, "gains", None):  # a tuned table file replaces the preset's tables, before --set
            from .tuned import with_gains_file

            base, lock = with_gains_file(prepare(base, (), None, None, lock), args.gains), None
        return prepare(base, args.set or (), args.duration, args.transient, lock)
    except (ValueError, FileNotFoundError) as exc:
        raise UsageError(str(exc)) from None


def _default_preset(robot: str, lock):
    """The default preset of a robot without one (``defaults.preset_for_robot``), its assumptions printed."""
    from pathlib import Path

    from .defaults import derive_defaults
    from .presets import _validated

    d = derive_defaults(robot, lock)
    _err(f"{robot}: no preset, so every value below is an assumption (`adaptive-rb init {robot} -o FILE.toml` "
         f"writes them, commented, for you to edit):")
    for line in d.assumptions():
        _err(f"  {line}")
    return _validated(d.data["name"], Path(f"<default preset of {robot}>"), d.data)


def _progress(name, outcome) -> None:
    from ._units import positions
    from .experiments import joint_units

    m = outcome.metrics
    robot = getattr(outcome.plant, "robot", None)
    units = joint_units(robot) if robot is not None else []
    if m is None:
        rms = "[—]"
    elif len(units) == len(m["rms_error"]):
        rms = positions(m["rms_error"], units)
    else:  # a log without its joint units: SI, said so
        rms = "[" + ", ".join(f"{x:.3e}" for x in m["rms_error"]) + "] (SI: m or rad)"
    _err(f"  {name:<22} {outcome.status:<9} {outcome.result.n_steps} steps in {outcome.wall_time:.1f} s; "
         f"RMS {rms}")


def _emit_json(payload: dict) -> None:
    from .experiments import _jsonable

    sys.stdout.write(json.dumps(_jsonable(payload), allow_nan=False, default=str) + "\n")
    sys.stdout.flush()


#: Suffixes each output option accepts (the path is used exactly as given).
_OUTPUTS = {"save": (".npz",), "csv": (".csv",), "html": (".html", ".htm"), "plot": None}


def _check_outputs(args) -> None:
    """Refuse a bad output path before the run (a usage error), not after it."""
    from ._atomic import check_output_path
    from .plots import FIGURE_SUFFIXES

    for key, suffixes in _OUTPUTS.items():
        suffixes = suffixes or FIGURE_SUFFIXES
        path = getattr(args, key, None)
        if path is not None:
            try:
                check_output_path(path, suffixes, what=f"--{key}")
            except ValueError as exc:
                raise UsageError(str(exc)) from None


def _warn_unhealthy(outcomes) -> None:
    for name, o in outcomes.items():
        if o.status == "degraded":
            _err(f"warning: {name} is degraded: " + "; ".join(o.reasons))


def _exit_code(statuses, strict: bool, write: int = 0) -> int:
    """0 healthy (or degraded without --strict), 1 a diverged, failed or (with --strict) degraded run,
    ``write`` (:data:`EXIT_WRITE`) when an output could not be written, 128 + the signal number when
    interrupted (130 for Ctrl-C, 143 for SIGTERM); an interruption first, then a failed write, then
    the runs."""
    from ._interrupt import exit_code, terminated

    statuses = list(statuses)
    if "interrupted" in statuses or terminated():
        return exit_code()
    if write:
        return write
    bad = {"diverged", "error"} | ({"degraded"} if strict else set())
    return 1 if any(s in bad for s in statuses) else 0


def _cmd_run(args) -> int:
    from .experiments import Comparison, format_table, run_controller

    _check_outputs(args)
    preset = _prepare(args)
    name = args.controller or ("robust_adaptive" if "robust_adaptive" in preset.controller_names
                               else _first_controller(preset))
    _check_controller(name)
    _err(f"{preset.name}: {name}, {preset.simulation['duration']:g} s")
    try:
        outcome = run_controller(preset, name, progress=None if args.progress else False)
    except ValueError as exc:  # an invalid gain or setting in the preset or --set
        raise UsageError(str(exc)) from None
    _progress(name, outcome)
    _warn_unhealthy({name: outcome})
    comp = Comparison(preset, {name: outcome}, list(args.set or ()))
    res = outcome.result
    transient = outcome.metrics["transient"] if outcome.metrics else preset.simulation["transient"]
    out = _Outputs()
    if res.n_steps == 0 and (args.save or args.csv or args.plot or args.html):
        _err("the run logged no step: no file is written")
    elif args.save or args.csv or args.plot or args.html:
        from .experiments import joint_units

        if args.save:
            out.write("--save", args.save, lambda: res.save(args.save))
        if args.csv:
            out.write("--csv", args.csv, lambda: res.to_csv(args.csv))
        if args.plot:
            from .plots import plot_run

            out.write("--plot", args.plot, lambda: plot_run(res, args.plot, plant=outcome.plant, transient=transient,
                                                            units=joint_units(preset.build_robot())))
        if args.html:
            from . import visualize

            out.write("--html", args.html,
                      lambda: visualize.export_html(res, preset.build_robot(), args.html, transient=transient))
    if args.json:
        _emit_json({**comp.to_dict("run"), "outputs": out.report})
    else:
        print(format_table(comp))
    if out.interrupted:
        from ._interrupt import exit_code

        return exit_code()
    if args.meshcat:
        from . import visualize

        robot = preset.build_robot()
        with contextlib.redirect_stdout(sys.stderr):
            replay = visualize.live(res, robot)
        _err(f"meshcat: {replay.url} (Ctrl-C to quit)")
        replay.serve_forever()
    return _exit_code([outcome.status], args.strict, out.code)


def _first_controller(preset) -> str:
    from .experiments import default_controllers

    try:
        return default_controllers(preset)[-1]
    except ValueError as exc:
        raise UsageError(f"{exc}; or pass --controller") from None


def _check_controller(name: str) -> None:
    from .controllers import check_name

    try:
        check_name(name)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _cmd_compare(args) -> int:
    from .experiments import compare, format_recommendation, format_table, joint_units, parse_controllers

    _check_outputs(args)
    preset = _prepare(args)
    try:
        if args.fair and args.controllers is None:  # a fair comparison is of every registered controller
            from .controllers import CONTROLLER_NAMES

            names = list(CONTROLLER_NAMES)
        else:
            names = parse_controllers(args.controllers, preset)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if (args.budget or args.pareto) and not args.fair:
        raise UsageError("--budget and --pareto apply to --fair comparisons")
    if args.fair:  # the tuning window: 10 s by default, lengthened to hold the reversals; a given one is checked
        from .tuning import window, with_reference

        try:
            if args.tune_duration is None:
                base = min(10.0, preset.simulation["duration"])
                tune_transient = min(preset.simulation["transient"], 0.25 * base)
                tune_duration, _ = window(with_reference(preset, None, base, tune_transient), None, tune_transient,
                                          args.reversals)
            else:
                if not args.tune_duration <= preset.simulation["duration"]:
                    raise UsageError(f"--tune-duration must be at most the preset's simulation.duration "
                                     f"({preset.simulation['duration']:g} s; --set simulation.duration=... to "
                                     f"lengthen it); got {args.tune_duration:g} s")
                tune_duration = args.tune_duration
                tune_transient = min(preset.simulation["transient"], 0.25 * tune_duration)
                window(preset, tune_duration, tune_transient, args.reversals)
        except ValueError as exc:
            raise UsageError(str(exc).replace("tune.duration (--duration)", "--tune-duration")) from None
        args.tune_duration = tune_duration
    if args.fair and args.budget is None:
        from .tuning import reference_budget

        args.budget = reference_budget(preset, "robust_adaptive", tune_duration, tune_transient)
        _err(f"budget: {args.budget} (robust_adaptive's chattering at the preset's gains, nominal plant, "
             f"{tune_duration:g} s)")
    elif args.budget == "none":
        args.budget = None
    if args.pareto:
        _check_outputs(argparse.Namespace(plot=args.pareto))
    _err(f"{preset.name}: {', '.join(names)}; {preset.simulation['duration']:g} s each"
         + (f", each first tuned to {args.budget or 'the least error'} ({args.trials} trials, nominal + "
            f"{args.plants} plants, {args.tune_duration:g} s runs)" if args.fair else ""))
    report = None
    out = _Outputs()
    try:
        if args.fair:
            from .tuning import fair_compare

            comp, report = fair_compare(preset, names, args.budget, plants=args.plants, perturb=args.perturb,
                                        seed=args.seed, trials=args.trials, duration=tune_duration,
                                        transient=tune_transient, reversals=args.reversals,
                                        progress=None if args.progress else False)
            comp.overrides = list(args.set or ())
            for name, o in comp.outcomes.items():
                _progress(name, o)
        else:
            comp = compare(preset, names, progress=_progress, overrides=args.set or (),
                           bar=None if args.progress else False)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if report is not None:
        for name, r in report.items():
            _err(f"  tuned {name:<22} {r.status:<10} {r.achieved_text()}")
        if args.pareto:
            from .plots import save_figure
            from .tuning import plot_pareto

            out.write("--pareto", args.pareto, lambda: save_figure(
                plot_pareto(report, units=joint_units(preset.build_robot())), args.pareto, what="--pareto"))
    _warn_unhealthy(comp.outcomes)
    if comp.not_run:
        _err(f"interrupted: not run: {', '.join(comp.not_run)}")
    if args.plot:
        from .plots import plot_comparison

        from .experiments import PAPER_RESULTS, joint_units

        paper = PAPER_RESULTS.get(preset.name, {}).get("rms_error")
        logged = {n: o.result for n, o in comp.outcomes.items() if o.result.n_steps}
        out.write("--plot", args.plot, lambda: plot_comparison(
            logged, args.plot, transient=preset.simulation["transient"], units=joint_units(preset.build_robot()),
            title=f"{printable(preset.name)}: every controller on the same plant and reference", paper=paper))
    if args.json:
        payload = comp.to_dict("compare")
        if report is not None:
            payload["fair"] = {name: r.summary() for name, r in report.items()}
        payload["outputs"] = out.report
        _emit_json(payload)
    else:
        print(format_table(comp))
        if len(comp.outcomes) > 1:
            print(format_recommendation(comp))
    if out.interrupted:
        from ._interrupt import exit_code

        return exit_code()
    return _exit_code([o.status for o in comp.outcomes.values()], args.strict, out.code)


# ------------------------------------------------------------------------ init
def _cmd_init(args) -> int:
    from pathlib import Path

    from ._atomic import check_output_path, write_text
    from .defaults import derive_defaults, override_hint, preset_toml, relative_source
    from .presets import _validated

    if args.output:
        try:
            check_output_path(args.output, (".toml",), what="--output")
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        if Path(args.output).exists() and not args.force:
            raise UsageError(f"--output {args.output!r} exists; pass --force to overwrite it")
    try:
        d = derive_defaults(args.robot, args.lock)
        target = Path(args.output or f"<default preset of {args.robot}>").resolve()
        if args.output:  # a URDF path relative to the preset file: the pair moves (and commits) together
            d.data["robot"]["source"] = relative_source(d.data["robot"]["source"], target)
        preset = _validated(d.data["name"], target, d.data)
        d.comments["controllers"] = override_hint(preset)
    except (ValueError, FileNotFoundError) as exc:
        raise UsageError(str(exc)) from None
    for note in d.notes:  # a name that is also a shipped preset: say which robot this is
        if "shipped preset" in note:
            _err(f"note: {note}")
    text = preset_toml(d.data, header="\n".join(d.notes), comments=d.comments)
    if args.output:
        write_text(args.output, text, what="--output")
        _err(f"wrote {args.output}: run it with `adaptive-rb run {args.output}`")
    else:
        sys.stdout.write(text)
    return 0


# ------------------------------------------------------------- allowed imports
#: The commands that load a preset, so take --allow-import.
_LOADS_PRESET = ("run", "compare", "montecarlo", "tune", "margins", "export", "serve")


# ---------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    from .experiments import JSON_SCHEMA

    parser = argparse.ArgumentParser(prog="adaptive-rb", description="Robust adaptive joint-space control of "
                                     "URDF robots (Jung et al. 2015) on Pinocchio.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("check", help="Ṁ − 2C skew-symmetry and RNEA identities at random states")
    p.add_argument("robot", metavar="ROBOT", help="preset name, URDF path or example-robot-data name")
    p.add_argument("--samples", type=int, default=100, help="random states (default 100)")
    p.add_argument("--seed", type=int, default=0, help="seed of the states (default 0)")
    p.set_defaults(func=_cmd_check)

    p = sub.add_parser("robots", help="list the presets and the fixed-base example-robot-data robots")
    p.add_argument("--no-load", action="store_true",
                   help="do not load the example-robot-data robots (fast; by the loader's free_flyer flag)")
    p.set_defaults(func=_cmd_robots)

    def common(p):
        p.add_argument("preset", metavar="PRESET|ROBOT",
                       help="name in robots/ or a path to a preset TOML; or any robot (an example-robot-data "
                            "name or a URDF path), run on its default preset (see `adaptive-rb init`)")
        p.add_argument("--lock", nargs="+", metavar="JOINT",
                       help="joints to lock (grippers, a floating base); default: the preset's, or for a robot "
                            "its finger and gripper joints")
        p.add_argument("--duration", type=float, help="s (default: the preset's simulation.duration)")
        p.add_argument("--transient", type=float,
                       help="s excluded from the metrics (default: the preset's simulation.transient)")
        p.add_argument("--set", action="append", metavar="KEY=VALUE",
                       help="override one preset value (a TOML literal), e.g. --set plant.friction.coulomb=[12,8]; "
                            "one KEY=VALUE per --set: repeat the flag for more")
        p.add_argument("--gains", metavar="FILE.toml",
                       help="[controllers.NAME] tables (what `adaptive-rb tune -o FILE.toml` writes) in place of "
                            "the preset's; applied before --set")
        p.add_argument("--json", action="store_true", help="print one JSON object on stdout (schema: see --help)")
        p.add_argument("--plot", metavar="FILE.png", help="write a figure")
        p.add_argument("--no-progress", dest="progress", action="store_false",
                       help="no progress bar (it is shown only on a terminal, for runs over 5000 steps)")
        p.add_argument("--strict", action="store_true",
                       help="exit 1 when a run is degraded (funnel left, saturated or over the effort limit "
                            "after the transient), not only when it diverged")

    epilog = JSON_SCHEMA
    p = sub.add_parser("run", help="run one controller on a preset", epilog=epilog,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    common(p)
    p.add_argument("--controller", metavar="NAME", help="a registered name or module:Class (your own controller, "
                   "imported from the working directory); default: robust_adaptive if the preset has it")
    p.add_argument("--save", metavar="FILE.npz", help="save the log (SimResult.save)")
    p.add_argument("--csv", metavar="FILE.csv", help="export the log as CSV")
    p.add_argument("--html", metavar="FILE.html", help="write a self-contained meshcat replay with plots")
    p.add_argument("--meshcat", action="store_true", help="serve the replay live in meshcat (prints the URL)")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("compare", help="every controller on the same plant and reference", epilog=epilog,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    common(p)
    p.add_argument("--controllers", metavar="a,b,...",
                   help="comma-separated (default: those with a [controllers.NAME] section, in the order "
                        "pd, pid, model_based, sliding_mode, adaptive_no_comp, adaptive, robust_adaptive; "
                        "with --fair: every registered controller)")
    fair = p.add_argument_group("fair comparison: every controller first tuned by the same tuner to the same budget "
                                "(adaptive_rb.tuning; cached under $ADAPTIVE_RB_CACHE_DIR, else ~/.cache/adaptive_rb/tuning)")
    fair.add_argument("--fair", action="store_true", help="tune each controller before comparing")
    fair.add_argument("--budget", metavar="KIND=X", help="chattering=X (N/s or N·m/s) or effort=X (N or N·m) per "
                      "joint; default: robust_adaptive's chattering at the preset's gains (the funnel's claim: "
                      "more accuracy at equal chattering); none: the least error")
    fair.add_argument("--trials", type=int, default=32, help="tuning trials per controller (default 32)")
    fair.add_argument("--plants", type=int, default=3, help="perturbed plants beside the nominal one (default 3)")
    fair.add_argument("--perturb", type=float, default=0.3, help="their relative perturbation (default 0.3)")
    fair.add_argument("--seed", type=int, default=0, help="tuner and plant seed (default 0)")
    fair.add_argument("--tune-duration", type=float, default=None,
                      help="s of each tuning run (default 10, lengthened to hold --reversals velocity reversals per "
                           "moving joint after the transient; a given value that holds fewer is refused)")
    fair.add_argument("--reversals", type=int, default=3, help="velocity reversals every moving joint's reference "
                      "makes in a tuning window (default 3; 0 accepts any window)")
    fair.add_argument("--pareto", metavar="F.png", help="RMS error against chattering per joint, each controller's "
                      "front from its tuning trials")
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser("init", help="write the default preset of any robot, with comments, for you to edit")
    p.add_argument("robot", metavar="ROBOT", help="example-robot-data name or URDF path")
    p.add_argument("--lock", nargs="+", metavar="JOINT", help="joints to lock (default: finger and gripper joints)")
    p.add_argument("-o", "--output", metavar="FILE.toml", help="write here (default: print on stdout)")
    p.add_argument("--force", action="store_true", help="overwrite an existing FILE.toml")
    p.set_defaults(func=_cmd_init)

    from .montecarlo import add_subparser as add_montecarlo  # adaptive-rb montecarlo PRESET --runs N ...
    add_montecarlo(sub)
    from .tuning import add_subparser as add_tune  # adaptive-rb tune PRESET|ROBOT --controller NAME ...
    add_tune(sub)
    from .margins import add_subparser as add_margins  # adaptive-rb margins PRESET|ROBOT ...
    add_margins(sub)
    from .export.cli import add_subparser as add_export  # adaptive-rb export PRESET|ROBOT --controller NAME -o DIR
    add_export(sub)
    from .serve import add_subparser as add_serve  # adaptive-rb serve PRESET|ROBOT --controller NAME ...
    add_serve(sub)
    for command in _LOADS_PRESET:
        if not any(a.dest == "allow_import" for a in sub.choices[command]._actions):
            add_allow_import(sub.choices[command])
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning as one line ``warning: MESSAGE`` on stderr (no source path or line: the message names the key)."""
    text = printable(str(message))  # one line: names from files have their control characters escaped
    print(f"warning: {text}", file=sys.stderr if file is None else file, flush=True)


@contextlib.contextmanager
def _one_line_warnings():
    """Inside: warnings print as :func:`_show_warning`; the previous ``warnings.showwarning`` is restored."""

    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        yield


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``adaptive-rb``; returns the exit code."""
    from ._interrupt import exit_code, terminate_as_interrupt

    parser = build_parser()
    args = parser.parse_args(argv)
    with terminate_as_interrupt(), _one_line_warnings():
        try:
            with allowing(args):
                code = int(args.func(args) or 0)
            sys.stdout.flush()  # a closed pipe shows here, not at exit
            return code
        except UsageError as exc:
            _err(f"adaptive-rb {args.command}: error: {exc}")
            return 2
        except KeyboardInterrupt:
            _err("interrupted")
            return exit_code()
        except BrokenPipeError:
            _silence_stdout()
            _err(f"adaptive-rb {args.command}: stdout was closed (broken pipe); the files were written before it")
            return EXIT_PIPE


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's last flush does not fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
