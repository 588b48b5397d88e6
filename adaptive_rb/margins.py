"""Robustness margins against what the design did not model: input delay and transmission resonance.

For each controller, on a preset's plant:

* **delay margin**: the largest input delay d (s; whole control periods plus a fraction,
  :class:`~adaptive_rb.transmission.InputDelay`) at which the run still meets the criterion;
* **resonance margin**: the lowest two-mass resonance frequency f_r (Hz) at which it still meets it. Every
  joint gets a :class:`~adaptive_rb.transmission.Transmission` whose resonance √(k (1/J_m + 1/J_l))/2π at
  the initial posture is f_r (J_m the preset's armature, moved to the motor side; J_l = 1/(M_load⁻¹)_jj),
  damping ratio ζ (c = 2 ζ √(k J_eff), J_eff = 1/(1/J_m + 1/J_l)), the encoder on the motor (collocated, the
  servo's usual choice) unless the preset's own ``plant.transmission.encoder`` says otherwise, the preset's
  friction on the motor side, and ⌈20 f_r h⌉ times the preset's substeps (h its plant step).

The criterion, after the preset's transient: status "ok" (no divergence), no control step outside the
funnel (controllers with one), and the RMS error of every joint within ``rms_factor`` (2) times the same
controller's RMS on the nominal plant over the same run.

Each margin is found by bisection (``steps`` = 8 bisections after the two end checks; the delay on a linear
grid of [0, ``max_delay``], the resonance on a logarithmic one of [``min_resonance``, ``max_resonance``]),
assuming the pass/fail boundary is single (a margin, not a map). The batched path
(:mod:`adaptive_rb.batch`) does not carry the drive effects, so each probe is one single run in the Python
loop; controllers run in parallel in at most ``workers`` (2) processes.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

__all__ = ["margins", "plot_margins", "add_subparser", "main", "DEFAULTS"]

DEFAULTS = {"duration": 4.0, "steps": 8, "max_delay_periods": 20.0, "min_resonance": 2.0, "max_resonance": 1000.0,
            "damping_ratio": 0.05, "rms_factor": 2.0, "workers": 2}


def _load(spec: str, overrides: Sequence[str]):
    from .presets import load_preset

    p = load_preset(spec)
    return p.with_overrides(list(overrides)) if overrides else p


def _verdict(res, transient: float, nominal_rms: np.ndarray | None, factor: float) -> tuple[bool, dict]:
    from .metrics import funnel_violations, rms_error

    out: dict[str, Any] = {"status": res.status}
    if res.status != "ok" or res.n_steps == 0 or res.t[-1] < transient:
        return False, out
    rms = rms_error(res, transient)
    exits = funnel_violations(res, transient)
    out.update(rms_error=rms.tolist(), funnel_violations=exits.tolist())
    ok = bool(np.all(np.isfinite(rms)) and not np.any(exits))
    if nominal_rms is not None:
        out["rms_ratio"] = (rms / nominal_rms).tolist()
        ok = ok and bool(np.all(rms <= factor * nominal_rms))
    return ok, out


def _run(preset, controller: str, plant, duration: float, substeps: int | None = None):
    """One run; a divergence or a controller error is a failed run with its status, not an exception."""
    import warnings

    from .simulate import SimulationDiverged, simulate

    sim = preset.simulation
    ctrl = preset.build_controller(controller, plant=plant)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return simulate(plant, ctrl, preset.build_reference(), duration, control_dt=sim["control_dt"],
                            substeps=substeps or sim["substeps"], integrator=sim["integrator"], q0=sim.get("q0"),
                            v0=sim.get("v0"), progress=False, controller_name=controller)
    except SimulationDiverged as exc:
        return exc.result
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        res = getattr(exc, "result", None)
        if res is None:
            raise
        return res


def _with_drive(preset, **drive):
    """The preset's plant with a drive (delay and/or transmission) added; the rest as the preset has it."""
    from .plant import Plant

    base = preset.build_plant()
    if base.drive is not None:
        raise ValueError(f"preset {str(preset.path)!r}: the margins study adds plant.delay and plant.transmission "
                         f"itself; remove them from the preset (or --set) first")
    return Plant(base.robot, friction=base.friction, deadzone=base.deadzone, saturation=base.saturation,
                 sensor=base.sensor, disturbance=base.disturbance, **drive)


def _transmission_for(preset, frequency: float, damping_ratio: float, encoder: str):
    """Transmission with every joint's two-mass resonance at ``frequency`` Hz at the initial posture."""
    import pinocchio as pin

    from .transmission import Transmission

    robot = preset.build_robot()
    n = robot.nv
    sim = preset.simulation
    q0 = preset.build_reference()(0.0).q if sim.get("q0") is None else np.broadcast_to(sim["q0"], (n,))
    jm = robot.armature
    if np.any(jm <= 0):
        j = int(np.flatnonzero(jm <= 0)[0])
        raise ValueError(f"preset {str(preset.path)!r}: robot.armature is {jm[j]:g} at joint "
                         f"{robot.joint_names[j]!r}; the resonance margin needs the motor inertia there")
    model = robot.model.copy()
    model.armature = np.zeros(n)
    mass = pin.crba(model, model.createData(), np.asarray(q0, float))
    mass = np.triu(mass) + np.triu(mass, 1).T
    inv_load = np.diag(np.linalg.inv(mass))
    omega = 2 * np.pi * frequency
    k = omega ** 2 / (1.0 / jm + inv_load)
    j_eff = 1.0 / (1.0 / jm + inv_load)
    c = 2.0 * damping_ratio * np.sqrt(k * j_eff)
    return Transmission(k, c, n, encoder=encoder)


def _bisect(passes: Callable[[float], bool], lo: float, hi: float, steps: int, log: bool) -> tuple[float, float]:
    """(last passing, first failing) after ``steps`` bisections of [lo, hi]; ``passes(lo)`` is True and
    ``passes(hi)`` False on entry."""
    for _ in range(steps):
        mid = math.sqrt(lo * hi) if log else 0.5 * (lo + hi)
        if passes(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi


def _controller_margins(task: dict) -> dict:
    """Nominal run, delay margin and resonance margin of one controller (runs in a worker process)."""
    from .controllers import allowing_imports

    with allowing_imports(task.get("allow_import", ())):
        preset = _load(task["preset"], task["overrides"])
    name, cfg = task["controller"], task["settings"]
    sim = preset.simulation
    T, transient, duration = sim["control_dt"], cfg["transient"], cfg["duration"]
    factor = cfg["rms_factor"]
    out: dict[str, Any] = {}
    nominal = _run(preset, name, preset.build_plant(), duration)
    ok, info = _verdict(nominal, transient, None, factor)
    out["nominal"] = info
    if not ok:
        out["delay"] = out["resonance"] = {"bound": "fails_nominal"}
        return out
    nominal_rms = np.asarray(info["rms_error"])
    from .transmission import InputDelay

    # ------------------------------------------------------------- delay
    tried: list[list] = []

    def delay_passes(d: float) -> bool:
        plant = _with_drive(preset, delay=InputDelay(d, T, preset.n_joints))
        good, _ = _verdict(_run(preset, name, plant, duration), transient, nominal_rms, factor)
        tried.append([d, good])
        return good

    d_max = cfg["max_delay_periods"] * T
    if delay_passes(d_max):
        out["delay"] = {"margin_s": d_max, "margin_periods": cfg["max_delay_periods"], "bound": "at_least"}
    else:
        lo, hi = _bisect(delay_passes, 0.0, d_max, cfg["steps"], log=False)
        out["delay"] = {"margin_s": lo, "margin_periods": lo / T, "first_failing_s": hi, "bound": "bisected"}
    out["delay"]["tried"] = tried
    # ------------------------------------------------------------- resonance
    tried = []
    encoder = cfg["encoder"]

    def resonance_passes(f: float) -> bool:
        tr = _transmission_for(preset, f, cfg["damping_ratio"], encoder)
        plant = _with_drive(preset, transmission=tr)
        h = T / sim["substeps"]
        sub = sim["substeps"] * max(1, math.ceil(20.0 * f * h * (1 + 1e-9)))
        good, _ = _verdict(_run(preset, name, plant, duration, substeps=sub), transient, nominal_rms, factor)
        tried.append([f, good])
        return good

    f_lo, f_hi = cfg["min_resonance"], cfg["max_resonance"]
    if not resonance_passes(f_hi):
        out["resonance"] = {"margin_hz": f_hi, "bound": "above_range"}
    elif resonance_passes(f_lo):
        out["resonance"] = {"margin_hz": f_lo, "bound": "at_most"}
    else:
        fail, good = _bisect(lambda f: not resonance_passes(f), f_lo, f_hi, cfg["steps"], log=True)
        out["resonance"] = {"margin_hz": good, "last_failing_hz": fail, "bound": "bisected"}
    out["resonance"]["tried"] = tried
    return out


def margins(preset: str, controllers: Sequence[str] | None = None, *, overrides: Sequence[str] = (),
            duration: float | None = None, steps: int = DEFAULTS["steps"],
            max_delay_periods: float = DEFAULTS["max_delay_periods"],
            min_resonance: float = DEFAULTS["min_resonance"], max_resonance: float = DEFAULTS["max_resonance"],
            damping_ratio: float = DEFAULTS["damping_ratio"], rms_factor: float = DEFAULTS["rms_factor"],
            workers: int = DEFAULTS["workers"], progress: Callable[[str], None] | None = None) -> dict:
    """Delay and resonance margins of each controller on ``preset`` (see the module).

    Parameters
    ----------
    preset : str
        A preset name or TOML path.
    controllers : sequence of str, optional
        Default: every registered controller.
    overrides : sequence of str
        ``KEY=VALUE`` as ``--set``.
    duration : float, optional
        s per run (default 4 s, or the preset's transient + 2 s if longer).
    steps : int
        Bisections per margin (after the end checks).
    max_delay_periods : float
        Delay range [0, max] in control periods.
    min_resonance, max_resonance : float
        Resonance range, Hz.
    damping_ratio : float
        ζ of the transmission.
    rms_factor : float
        RMS allowed, × the nominal run's.
    workers : int
        Processes (at most 2 on this project's machines: the default).

    Returns
    -------
    dict
        JSON-ready: ``settings`` and, per controller, ``nominal``, ``delay`` (``margin_s``,
        ``margin_periods``, ``bound`` in {"bisected", "at_least", "fails_nominal"}, ``tried``) and
        ``resonance`` (``margin_hz``, ``bound`` in {"bisected", "at_most", "above_range", "fails_nominal"}).
    """
    from .controllers import CONTROLLER_NAMES

    p = _load(preset, overrides)
    names = list(controllers) if controllers else list(CONTROLLER_NAMES)
    for c in names:
        if c not in CONTROLLER_NAMES:
            from ._validate import unknown_name

            raise unknown_name("controller", c, CONTROLLER_NAMES)
    from ._limits import check_count, check_run

    steps = check_count("margins.steps (--steps)", steps, 52, why="bisections: 2^-52 of the range is a double's "
                                                                  "resolution")
    if not 0 < min_resonance < max_resonance:
        raise ValueError(f"margins needs 0 < min_resonance < max_resonance (Hz); got {min_resonance!r}, "
                         f"{max_resonance!r}")
    if not max_delay_periods > 0:
        raise ValueError(f"margins.max_delay_periods must be > 0; got {max_delay_periods!r}")
    if not damping_ratio >= 0:
        raise ValueError(f"margins.damping_ratio must be >= 0; got {damping_ratio!r}")
    if not rms_factor >= 1:
        raise ValueError(f"margins.rms_factor must be >= 1; got {rms_factor!r}")
    from ._limits import cores, check_workers

    # the default (2) is capped at the cores; a number asked for beyond them is refused
    workers = min(DEFAULTS["workers"], cores()) if workers == DEFAULTS["workers"] else \
        check_workers("margins.workers (--workers)", workers)
    transient = float(p.simulation["transient"])
    if duration is None:
        duration = max(DEFAULTS["duration"], transient + 2.0)
    if not duration > transient:
        raise ValueError(f"margins.duration must exceed the preset's transient ({transient:g} s); got {duration!r}")
    sim = p.simulation  # the resonance probes step the plant ceil(20 f_r h) times finer
    check_run("margins", duration, sim["control_dt"],
              sim["substeps"] * max(1, math.ceil(20.0 * max_resonance * sim["control_dt"] / sim["substeps"])),
              key="margins.duration (--duration)")
    encoder = p.section("plant", "transmission").get("encoder", "motor")
    if p.section("plant", "delay") or p.section("plant", "transmission") or p.section("plant", "current_loop"):
        raise ValueError(f"preset {str(p.path)!r}: plant.delay / plant.transmission / plant.current_loop are set; "
                         f"the margins study adds them itself, on the rigid plant: unset them")
    if "stops" in p.section("plant"):  # the study's plants carry a drive, which the hard stops do not support
        raise ValueError(f"preset {str(p.path)!r}: plant.stops is set; the margins study adds a delay and a "
                         f"transmission to the plant, which are not modelled with hard stops (the study would "
                         f"run without them): remove [plant.stops]")
    cfg = {"duration": float(duration), "transient": transient, "steps": int(steps),
           "max_delay_periods": float(max_delay_periods), "min_resonance": float(min_resonance),
           "max_resonance": float(max_resonance), "damping_ratio": float(damping_ratio),
           "rms_factor": float(rms_factor), "encoder": encoder}
    from .controllers._user import _ALLOWED

    tasks = [{"preset": preset, "overrides": list(overrides), "controller": c, "settings": cfg,
              "allow_import": sorted(_ALLOWED)} for c in names]  # a spawned worker loads the preset again
    results: dict[str, dict] = {}
    if workers == 1 or len(tasks) == 1:
        for t in tasks:
            results[t["controller"]] = _controller_margins(t)
            if progress:
                progress(t["controller"])
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(max_workers=min(int(workers), len(tasks)),
                                 mp_context=mp.get_context("spawn")) as pool:
            futures = {pool.submit(_controller_margins, t): t["controller"] for t in tasks}
            for fut in as_completed(futures):
                results[futures[fut]] = fut.result()
                if progress:
                    progress(futures[fut])
    from .experiments import joint_units

    sim = p.simulation
    return {
        "preset": p.name, "joint_names": p.build_robot().joint_names, "units": joint_units(p.build_robot()),
        "settings": {**cfg, "control_dt": sim["control_dt"], "substeps": sim["substeps"],
                     "integrator": sim["integrator"],
                     "criterion": f"status ok, no step outside the funnel after {transient:g} s, every joint's RMS "
                                  f"after it <= {rms_factor:g} x the nominal run's",
                     "resonance_plant": f"two-mass transmission on every joint, resonance f_r at q0, damping "
                                        f"ratio {damping_ratio:g}, encoder on the {encoder} side, friction on the "
                                        f"motor side, substeps x ceil(20 f_r h)",
                     "path": "single runs in the Python loop, in parallel processes (the batched path does not "
                             "carry the drive effects)"},
        "controllers": {c: results[c] for c in names},
    }


def table(study: dict) -> str:
    """The margins as a Markdown table (delay in ms and control periods, resonance in Hz, RMS with its unit)."""
    from ._units import position

    T = study["settings"]["control_dt"]
    rows = ["| controller | delay margin (ms) | (periods) | lowest resonance (Hz) | nominal RMS |",
            "|---|---|---|---|---|"]
    for name, r in study["controllers"].items():
        d, f = r["delay"], r["resonance"]
        if d["bound"] == "fails_nominal":
            nom = r["nominal"]
            why = nom["status"] if nom["status"] != "ok" else \
                f"{'/'.join(str(x) for x in nom.get('funnel_violations', []))} steps outside the funnel"
            rows.append(f"| {name} | fails nominally: {why} | | | |")
            continue
        ds = ("≥ " if d["bound"] == "at_least" else "") + f"{1e3 * d['margin_s']:.3g}"
        fs = {"at_most": "≤ ", "above_range": "> "}.get(f["bound"], "") + f"{f['margin_hz']:.3g}"
        units = study.get("units") or []
        rms = ", ".join(position(x, u) for x, u in zip(r["nominal"]["rms_error"], units)) \
            if len(units) == len(r["nominal"]["rms_error"]) else \
            ", ".join(f"{x:.3g}" for x in r["nominal"]["rms_error"]) + " (SI: m or rad)"
        rows.append(f"| {name} | {ds} | {d['margin_s'] / T:.3g} | {fs} | {rms} |")
    return "\n".join(rows)


def plot_margins(study: dict, path: str | Path | None = None):
    """Two bar panels: each controller's delay margin (ms) and lowest tolerated resonance (Hz, log)."""
    from .plots import _figure, save_figure

    names = list(study["controllers"])
    fig = _figure(figsize=(9, 3.8), layout="constrained")
    ax_d, ax_f = fig.subplots(1, 2)
    x = np.arange(len(names))
    delay = [1e3 * r["delay"].get("margin_s", np.nan) for r in study["controllers"].values()]
    res = [r["resonance"].get("margin_hz", np.nan) for r in study["controllers"].values()]
    ax_d.bar(x, delay, color="C0")
    ax_d.set_ylabel("largest input delay tolerated [ms]")
    ax_f.bar(x, res, color="C1")
    ax_f.set_yscale("log")
    ax_f.set_ylabel("lowest resonance tolerated [Hz]")
    for ax in (ax_d, ax_f):
        ax.set_xticks(x, names, rotation=35, ha="right", fontsize=8)
    fig.suptitle(f"{study['preset']}: margins ({study['settings']['criterion']})", fontsize=8)
    if path is not None:
        save_figure(fig, path, dpi=110, bbox_inches=None, what="plot_margins.path")
    return fig


# ------------------------------------------------------------------ CLI
def add_subparser(subparsers) -> Any:
    """Register ``margins`` on an argparse subparsers object; returns the parser."""
    p = subparsers.add_parser("margins", help="delay and resonance margins of each controller",
                              description="For each controller, the largest input delay and the lowest "
                                          "transmission resonance at which it still meets the criterion (status "
                                          "ok, no funnel exit after the transient, RMS within 2x nominal), by "
                                          "bisection on single runs.")
    p.add_argument("preset", help="preset name (robots/NAME.toml) or path")
    p.add_argument("--controllers", default=None, help="comma-separated names (default: every registered one)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a preset value")
    p.add_argument("--duration", type=float, default=None, help="s per run (default 4)")
    p.add_argument("--steps", type=int, default=DEFAULTS["steps"], help="bisections per margin (default 8)")
    p.add_argument("--workers", type=int, default=DEFAULTS["workers"], help="processes (default 2)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--plot", default=None, metavar="FILE.png", help="bar plot of the margins")
    p.set_defaults(func=main)
    return p


def main(args) -> int:
    """Entry point of ``adaptive-rb margins``: 0 ok, 2 a usage error, 74 when ``--plot`` could not be written
    (the table or JSON is still printed)."""
    from ._text import printable
    from ._commands import _Outputs

    try:
        if args.plot:
            from ._atomic import check_output_path
            from .plots import FIGURE_SUFFIXES

            check_output_path(args.plot, FIGURE_SUFFIXES, what="--plot")
        names = [c.strip() for c in args.controllers.split(",") if c.strip()] if args.controllers else None
        study = margins(args.preset, names, overrides=args.set, duration=args.duration, steps=args.steps,
                        workers=args.workers,
                        progress=lambda c: print(f"margins: {c} done", file=sys.stderr, flush=True))
    except (ValueError, FileNotFoundError) as exc:
        print(printable(f"adaptive-rb margins: error: {exc}"), file=sys.stderr)
        return 2
    out = _Outputs()
    if args.plot and out.write("--plot", args.plot, lambda: plot_margins(study, args.plot)):
        study["plot"] = str(args.plot)
    if args.json:
        print(json.dumps(study))
    else:
        print("\n".join(printable(line) for line in table(study).splitlines()))  # names from files: one line each
    if out.interrupted:
        from ._interrupt import exit_code

        return exit_code()
    return out.code
