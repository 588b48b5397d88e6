"""Robustness margins against what the design did not model: input delay and transmission resonance.

For each controller, on a preset's plant:

* **delay margin**: the largest input delay d (s; whole control periods plus a fraction,
  :class:`~adaptive_rb.plant.transmission.InputDelay`) at which the run still meets the criterion;
* **resonance margin**: the lowest two-mass resonance frequency f_r (Hz) at which it still meets it. Every
  joint gets a :class:`~adaptive_rb.plant.transmission.Transmission` whose resonance √(k (1/J_m + 1/J_l))/2π at
  the initial posture is f_r (J_m the preset's armature, moved to the motor side; J_l = 1/(M_load⁻¹)_jj),
  damping ratio ζ (c = 2 ζ √(k J_eff), J_eff = 1/(1/J_m + 1/J_l)), the encoder on the motor (collocated, the
  servo's usual choice) unless the preset's own ``plant.transmission.encoder`` says otherwise, the preset's
  friction on the motor side, and ⌈20 f_r h⌉ times the preset's substeps (h its plant step) for the
  highest resonance of the batch.

The criterion (absolute), over the window from the preset's transient to the end of the run: a run fails
when it **diverges**, **leaves its funnel** (any control step outside it, controllers with one),
**saturates** (its command at the saturation limit on more than ``saturation_fraction`` (1 %) of the
window's steps, on any joint), or its **RMS error stays above** ``rms_factor`` (2) times the nominal's over
the window (per joint, the nominal being the same controller on the preset's plant in the same study,
floored at the encoder's quantisation RMS, resolution/√12). The window is long enough to hold
``reversals`` (3) velocity reversals of every joint of the preset's reference (:func:`window`): a margin
is then not decided by a run too short to pass a reversal (a relative criterion on a 2 s window called a
controller broken whose one axis doubled a 1.46 µm base while the other improved).

Each margin is found in lockstep on the batch (:mod:`adaptive_rb.batch`, which carries the drive effects):
every controller and every candidate of one search round run in one batch, B = controllers × candidates.
Round 1 tries ``probes`` candidates spread over the range (the delay on a linear grid of (0,
``max_delay``], the resonance on a logarithmic one of [``min_resonance``, ``max_resonance``]); each later
round tries ``probes`` candidates inside the bracket the previous one left (last passing, first failing),
``rounds`` rounds in all: the bracket shrinks by ``probes`` + 1 a round, assuming the pass/fail boundary
is single (a margin, not a map). The nominal runs and the delay candidates share one batch, the resonance
candidates (finer plant steps) another; with ``workers`` = 2 the two run in parallel processes.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

__all__ = ["margins", "window", "plot_margins", "add_subparser", "main", "DEFAULTS"]

DEFAULTS = {"reversals": 3, "rounds": 3, "probes": 5, "max_delay_periods": 20.0, "min_resonance": 2.0,
            "max_resonance": 1000.0, "damping_ratio": 0.05, "rms_factor": 2.0, "saturation_fraction": 0.01,
            "workers": 2}


def _load(spec: str, overrides: Sequence[str]):
    from .presets import load_preset

    p = load_preset(spec)
    return p.with_overrides(list(overrides)) if overrides else p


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

    from .plant.transmission import Transmission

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


def window(preset, reversals: int = DEFAULTS["reversals"], limit: float = 600.0) -> float:
    """The shortest run (s) whose window after the preset's transient holds ``reversals`` velocity reversals
    of every joint of its reference (sign changes of q̇_d, sampled every 10 ms), rounded up to a whole
    second.

    Raises
    ------
    ValueError
        A joint of the reference reverses fewer times within ``limit`` s (pass ``duration``).
    """
    sim = preset.simulation
    T, transient = sim["control_dt"], float(sim["transient"])
    ref = preset.build_reference()
    t = np.arange(transient, transient + limit, max(T, 1e-2))
    v = np.asarray(ref.sample(t).v, dtype=float).reshape(t.size, -1)
    sign = np.sign(v)
    ends = []
    for j in range(v.shape[1]):
        s = sign[:, j]
        nz = np.flatnonzero(s != 0)
        flips = nz[1:][s[nz[1:]] != s[nz[:-1]]]
        if flips.size < reversals:
            raise ValueError(f"margins: joint {j} of the reference of preset {str(preset.path)!r} reverses "
                             f"{flips.size} times in {limit:g} s after the transient, fewer than reversals = "
                             f"{reversals}; give the run's length (--duration)")
        ends.append(t[flips[reversals - 1]])
    return float(math.ceil(max(ends) + T))


def _plants_of(preset, kind: str, values: Sequence[float], cfg: dict) -> tuple[list, int]:
    """The plants of one batch (the nominal for None) and its substeps."""
    from .plant.transmission import InputDelay

    sim = preset.simulation
    T, n = sim["control_dt"], preset.n_joints
    if kind == "delay":
        return [preset.build_plant() if d is None else _with_drive(preset, delay=InputDelay(d, T, n))
                for d in values], int(sim["substeps"])
    h = T / sim["substeps"]
    top = max(values)
    substeps = int(sim["substeps"]) * max(1, math.ceil(20.0 * top * h * (1 + 1e-9)))
    return [_with_drive(preset, transmission=_transmission_for(preset, f, cfg["damping_ratio"], cfg["encoder"]))
            for f in values], substeps


def _probe_batch(task: dict) -> dict:
    """One batch of a search round: every controller's candidates of one kind, in lockstep.

    ``task``: preset, overrides, allow_import, kind ("delay": the nominal plant for a candidate None, else
    an input delay; "resonance"), rows {controller: [values]} and settings. Returns per controller the
    rows' figures over the window (the batch's own order)."""
    import warnings

    from .batch import BatchPlant, simulate_batch
    from .controllers import allowing_imports

    with allowing_imports(task.get("allow_import", ())):
        preset = _load(task["preset"], task["overrides"])
    cfg, rows = task["settings"], task["rows"]
    names = [c for c in rows if rows[c]]
    values = [v for c in names for v in rows[c]]
    plants, substeps = _plants_of(preset, task["kind"], values, cfg)
    nominal = preset.build_plant()
    sim = preset.simulation
    with allowing_imports(task.get("allow_import", ())):
        ctrls = [preset.build_controller(c, plant=nominal) for c in names]
    q0 = sim.get("q0")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = simulate_batch(BatchPlant.from_plants(plants), ctrls, preset.build_reference(), cfg["duration"],
                             control_dt=sim["control_dt"], substeps=substeps, integrator=sim["integrator"],
                             q0=q0, v0=sim.get("v0"), transient=cfg["transient"],
                             groups=[len(rows[c]) for c in names])
    window_steps = int(round((cfg["duration"] - cfg["transient"]) / sim["control_dt"]))
    out: dict[str, list] = {}
    k = 0
    for c in names:
        out[c] = []
        for v in rows[c]:
            sat = res.saturated[k] / max(window_steps, 1)
            out[c].append({"value": v, "diverged": bool(res.diverged[k]), "message": res.messages[k],
                           "rms_error": res.rms_error[k].tolist(), "funnel_violations":
                           res.funnel_violations[k].tolist(), "saturated": sat.tolist(), "substeps": substeps})
            k += 1
    return out


def _verdict(row: dict, nominal: dict | None, floor: np.ndarray, cfg: dict) -> tuple[bool, str]:
    """(passes, why not) of one run under the criterion of the module."""
    if row["diverged"]:
        return False, "diverged"
    rms = np.asarray(row["rms_error"], dtype=float)
    if not np.all(np.isfinite(rms)):
        return False, "no finite RMS"
    if np.any(np.asarray(row["funnel_violations"]) > 0):
        return False, "left its funnel"
    if np.any(np.asarray(row["saturated"]) > cfg["saturation_fraction"]):
        return False, "saturated"
    if nominal is not None:
        bound = cfg["rms_factor"] * np.maximum(np.asarray(nominal["rms_error"]), floor)
        if np.any(rms > bound):
            return False, "RMS above the bound"
    return True, ""


def _candidates(kind: str, bracket: tuple | None, cfg: dict) -> list[float]:
    """The ``probes`` candidates of a round: spread over the range (round 1, ``bracket`` None, the range's
    far end included) or inside the bracket (lo, hi)."""
    P = cfg["probes"]
    if kind == "delay":
        if bracket is None:
            return [cfg["max_delay_periods"] * cfg["control_dt"] * (i + 1) / P for i in range(P)]
        lo, hi = bracket
        return [lo + (hi - lo) * (i + 1) / (P + 1) for i in range(P)]
    if bracket is None:
        lo, hi = math.log(cfg["min_resonance"]), math.log(cfg["max_resonance"])
        return [math.exp(lo + (hi - lo) * i / (P - 1)) for i in range(P)] if P > 1 else [cfg["max_resonance"]]
    lo, hi = (math.log(x) for x in bracket)
    return [math.exp(lo + (hi - lo) * (i + 1) / (P + 1)) for i in range(P)]


def _run_tasks(tasks: list[dict], pool) -> list[dict]:
    """The batches of a round: in this process, or on ``pool`` (a process pool kept over the rounds)."""
    if pool is None or len(tasks) == 1:
        return [_probe_batch(t) for t in tasks]
    return list(pool.map(_probe_batch, tasks))


def _search(base: dict, names: list[str], cfg: dict, floor: np.ndarray, workers: int,
            progress: Callable[[str], None] | None) -> dict:
    """The lockstep search of both margins of every controller (see the module)."""
    if workers > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=2, mp_context=mp.get_context("spawn")) as pool:
            return _rounds(base, names, cfg, floor, pool, progress)
    return _rounds(base, names, cfg, floor, None, progress)


def _rounds(base: dict, names: list[str], cfg: dict, floor: np.ndarray, pool,
            progress: Callable[[str], None] | None) -> dict:
    out: dict[str, dict] = {c: {"delay": {"tried": []}, "resonance": {"tried": []}} for c in names}
    bracket: dict[tuple, Any] = {(c, k): None for c in names for k in ("delay", "resonance")}
    searching = {(c, k) for c in names for k in ("delay", "resonance")}
    nominal: dict[str, dict] = {}
    for r in range(cfg["rounds"]):
        rows = {"delay": {c: ([None] if r == 0 else []) for c in names}, "resonance": {c: [] for c in names}}
        for c, k in sorted(searching):
            rows[k][c] += _candidates(k, bracket[c, k], cfg)
        tasks = [{**base, "kind": k, "rows": rows[k], "settings": cfg} for k in ("delay", "resonance")
                 if any(rows[k].values())]
        results = dict(zip([t["kind"] for t in tasks], _run_tasks(tasks, pool)))
        if r == 0:
            for c in names:
                nominal[c] = results["delay"][c][0]
                ok, why = _verdict(nominal[c], None, floor, cfg)
                out[c]["nominal"] = {**nominal[c], "passes": ok, "why": why}
                if not ok:
                    out[c]["delay"] = {"bound": "fails_nominal"}
                    out[c]["resonance"] = {"bound": "fails_nominal"}
                    searching -= {(c, "delay"), (c, "resonance")}
        for (c, k) in sorted(searching):
            got = [x for x in results[k][c] if x["value"] is not None]
            verdicts = [_verdict(x, nominal[c], floor, cfg) for x in got]
            out[c][k]["tried"] += [[x["value"], ok, why] for x, (ok, why) in zip(got, verdicts)]
            values, passed = [x["value"] for x in got], [ok for ok, _ in verdicts]
            if k == "delay":
                first = next((i for i, ok in enumerate(passed) if not ok), None)
                if first is None:
                    if bracket[c, k] is None:  # the range's end passes
                        out[c][k].update(margin_s=values[-1], bound="at_least")
                        searching.discard((c, k))
                    else:
                        bracket[c, k] = (values[-1], bracket[c, k][1])
                else:
                    lo = values[first - 1] if first else (0.0 if bracket[c, k] is None else bracket[c, k][0])
                    bracket[c, k] = (lo, values[first])
            else:
                # the lowest candidate from which every higher one passes
                good = None
                for i in range(len(values) - 1, -1, -1):
                    if not passed[i]:
                        break
                    good = i
                if bracket[c, k] is None and good is None:
                    out[c][k].update(margin_hz=values[-1], bound="above_range")
                    searching.discard((c, k))
                elif bracket[c, k] is None and good == 0:
                    out[c][k].update(margin_hz=values[0], bound="at_most")
                    searching.discard((c, k))
                elif good is None:
                    bracket[c, k] = (values[-1], bracket[c, k][1])
                else:
                    low = values[good - 1] if good else bracket[c, k][0]
                    bracket[c, k] = (low, values[good])
        if progress:
            progress(f"round {r + 1} of {cfg['rounds']}")
    T = cfg["control_dt"]
    for c, k in searching:
        lo, hi = bracket[c, k]
        if k == "delay":
            out[c][k].update(margin_s=lo, first_failing_s=hi, bound="bracketed")
        else:
            out[c][k].update(margin_hz=hi, last_failing_hz=lo, bound="bracketed")
    for c in names:
        d = out[c]["delay"]
        if "margin_s" in d:
            d["margin_periods"] = d["margin_s"] / T
    return out


def margins(preset: str, controllers: Sequence[str] | None = None, *, overrides: Sequence[str] = (),
            duration: float | None = None, reversals: int = DEFAULTS["reversals"], rounds: int = DEFAULTS["rounds"],
            probes: int = DEFAULTS["probes"], max_delay_periods: float = DEFAULTS["max_delay_periods"],
            min_resonance: float = DEFAULTS["min_resonance"], max_resonance: float = DEFAULTS["max_resonance"],
            damping_ratio: float = DEFAULTS["damping_ratio"], rms_factor: float = DEFAULTS["rms_factor"],
            saturation_fraction: float = DEFAULTS["saturation_fraction"], workers: int = DEFAULTS["workers"],
            progress: Callable[[str], None] | None = None) -> dict:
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
        s per run (default: :func:`window` with ``reversals``).
    reversals : int
        Velocity reversals of every joint the window must hold (default 3).
    rounds, probes : int
        Search rounds, candidates per margin and controller per round (the bracket shrinks by
        ``probes`` + 1 a round).
    max_delay_periods : float
        Delay range (0, max] in control periods.
    min_resonance, max_resonance : float
        Resonance range, Hz.
    damping_ratio : float
        ζ of the transmission.
    rms_factor : float
        RMS allowed over the window, × the nominal run's (≥ 1).
    saturation_fraction : float
        Fraction of the window's steps a joint's command may spend at the saturation limit, in [0, 1).
    workers : int
        Processes: 2 runs the delay and the resonance batch of a round in parallel (at most the cores).

    Returns
    -------
    dict
        JSON-ready: ``settings`` and, per controller, ``nominal`` (its figures, ``passes``, ``why``), ``delay``
        (``margin_s``, ``margin_periods``, ``bound`` in {"bracketed", "at_least", "fails_nominal"},
        ``first_failing_s``, ``tried`` = [value, passes, why]) and ``resonance`` (``margin_hz``, ``bound`` in
        {"bracketed", "at_most", "above_range", "fails_nominal"}, ``last_failing_hz``, ``tried``).
    """
    from .controllers import CONTROLLER_NAMES

    p = _load(preset, overrides)
    names = list(controllers) if controllers else list(CONTROLLER_NAMES)
    for c in names:
        if c not in CONTROLLER_NAMES:
            from ._validate import unknown_name

            raise unknown_name("controller", c, CONTROLLER_NAMES)
    from ._limits import check_count, check_run

    rounds = check_count("margins.rounds (--rounds)", rounds, 12, why="each round is one pass of the batch")
    probes = check_count("margins.probes (--probes)", probes, 64, why="candidates per margin and controller")
    reversals = check_count("margins.reversals (--reversals)", reversals, 1000, why="reversals in the window")
    if not 0 < min_resonance < max_resonance:
        raise ValueError(f"margins needs 0 < min_resonance < max_resonance (Hz); got {min_resonance!r}, "
                         f"{max_resonance!r}")
    if not max_delay_periods > 0:
        raise ValueError(f"margins.max_delay_periods must be > 0; got {max_delay_periods!r}")
    if not damping_ratio >= 0:
        raise ValueError(f"margins.damping_ratio must be >= 0; got {damping_ratio!r}")
    if not rms_factor >= 1:
        raise ValueError(f"margins.rms_factor must be >= 1; got {rms_factor!r}")
    if not 0 <= saturation_fraction < 1:
        raise ValueError(f"margins.saturation_fraction must be in [0, 1); got {saturation_fraction!r}")
    from ._limits import cores, check_workers

    # the default (2) is capped at the cores; a number asked for beyond them is refused
    workers = min(DEFAULTS["workers"], cores()) if workers == DEFAULTS["workers"] else \
        check_workers("margins.workers (--workers)", workers)
    encoder = p.section("plant", "transmission").get("encoder", "motor")
    if p.section("plant", "delay") or p.section("plant", "transmission") or p.section("plant", "current_loop"):
        raise ValueError(f"preset {str(p.path)!r}: plant.delay / plant.transmission / plant.current_loop are set; "
                         f"the margins study adds them itself, on the rigid plant: unset them")
    if "stops" in p.section("plant"):  # the study's plants carry a drive, which the hard stops do not support
        raise ValueError(f"preset {str(p.path)!r}: plant.stops is set; the margins study adds a delay and a "
                         f"transmission to the plant, which are not modelled with hard stops (the study would "
                         f"run without them): remove [plant.stops]")
    transient = float(p.simulation["transient"])
    if duration is None:
        duration = window(p, reversals)
    if not duration > transient:
        raise ValueError(f"margins.duration must exceed the preset's transient ({transient:g} s); got {duration!r}")
    sim = p.simulation  # the resonance probes step the plant ceil(20 f_r h) times finer
    check_run("margins", duration, sim["control_dt"],
              sim["substeps"] * max(1, math.ceil(20.0 * max_resonance * sim["control_dt"] / sim["substeps"])),
              key="margins.duration (--duration)")
    cfg = {"duration": float(duration), "transient": transient, "rounds": int(rounds), "probes": int(probes),
           "reversals": int(reversals), "max_delay_periods": float(max_delay_periods),
           "min_resonance": float(min_resonance), "max_resonance": float(max_resonance),
           "damping_ratio": float(damping_ratio), "rms_factor": float(rms_factor),
           "saturation_fraction": float(saturation_fraction), "encoder": encoder,
           "control_dt": float(sim["control_dt"])}
    from .controllers._user import _ALLOWED

    base = {"preset": preset, "overrides": list(overrides), "allow_import": sorted(_ALLOWED)}
    floor = np.asarray(p.build_plant().sensor.resolution, dtype=float) / math.sqrt(12.0)
    results = _search(base, names, cfg, floor, int(workers), progress)
    from .experiments import joint_units

    window_s = duration - transient
    return {
        "preset": p.name, "joint_names": p.build_robot().joint_names, "units": joint_units(p.build_robot()),
        "settings": {**cfg, "substeps": sim["substeps"], "integrator": sim["integrator"],
                     "criterion": f"fails when it diverges, leaves its funnel, has a joint's command at the "
                                  f"saturation limit on more than {100 * saturation_fraction:g} % of the window's "
                                  f"steps, or a joint's RMS over the window above {rms_factor:g} x the nominal's "
                                  f"(floored at the encoder's resolution/sqrt(12)); window {transient:g}-"
                                  f"{duration:g} s ({window_s:g} s, >= {reversals} velocity reversals per joint)",
                     "resonance_plant": f"two-mass transmission on every joint, resonance f_r at q0, damping "
                                        f"ratio {damping_ratio:g}, encoder on the {encoder} side, friction on the "
                                        f"motor side, substeps x ceil(20 f_r h) of the batch's highest f_r",
                     "path": f"lockstep on the batch: {rounds} rounds of {probes} candidates per margin and "
                             f"controller, every controller in one batch per margin and round"},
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
            rows.append(f"| {name} | fails nominally: {r['nominal']['why']} | | | |")
            continue
        ds = ("≥ " if d["bound"] == "at_least" else "") + f"{1e3 * d['margin_s']:.3g}"
        if d["bound"] == "bracketed":
            ds += f" (fails at {1e3 * d['first_failing_s']:.3g})"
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
                                          "transmission resonance at which it still meets the criterion (no "
                                          "divergence, no funnel exit, at most 1 % of the window's steps "
                                          "saturated, RMS over a window of 3 velocity reversals within 2x "
                                          "nominal), searched in lockstep on the batch.")
    p.add_argument("preset", help="preset name (robots/NAME.toml) or path")
    p.add_argument("--controllers", default=None, help="comma-separated names (default: every registered one)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a preset value")
    p.add_argument("--duration", type=float, default=None,
                   help="s per run (default: the transient + a window of --reversals reversals of every joint)")
    p.add_argument("--reversals", type=int, default=DEFAULTS["reversals"],
                   help="velocity reversals per joint the window holds (default 3)")
    p.add_argument("--rounds", type=int, default=DEFAULTS["rounds"], help="search rounds (default 3)")
    p.add_argument("--probes", type=int, default=DEFAULTS["probes"],
                   help="candidates per margin, controller and round (default 5)")
    p.add_argument("--rms-factor", type=float, default=DEFAULTS["rms_factor"],
                   help="RMS allowed over the window, x the nominal's (default 2)")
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
        study = margins(args.preset, names, overrides=args.set, duration=args.duration, reversals=args.reversals,
                        rounds=args.rounds, probes=args.probes, rms_factor=args.rms_factor, workers=args.workers,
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
