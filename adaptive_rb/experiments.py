"""Run and compare controllers on a preset: the shared logic of ``adaptive-rb run`` and ``compare``.

A preset (name in ``robots/`` or a TOML path) plus ``--set`` overrides fixes the
plant, the reference and the gains; every controller of a comparison runs on the
same plant and reference. Figures of merit come from :func:`adaptive_rb.metrics.summarize`
after the preset's ``simulation.transient``. The paper's own numbers
(Jung et al. 2015, Tables 2 and 3) are kept here as data, in SI units, so that a
table can print them beside ours.

>>> outcome = run_controller(prepare("xy_table", duration=2.0), "pd")
>>> outcome.metrics["rms_error"]        # per joint, m
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from ._text import printable
from ._units import effort, position, rate
from .controllers import CONTROLLER_NAMES
from .log import SimResult
from .metrics import degradations, summarize
from .defaults import preset_for_robot
from .presets import GAINS_FROM, Preset, is_preset, load_preset
from .simulate import SimulationDiverged

__all__ = ["PAPER_RESULTS", "RunOutcome", "Comparison", "prepare", "default_controllers", "parse_controllers",
           "run_controller", "compare", "joint_units", "format_table", "JSON_SCHEMA"]

#: Diagnostics reported at the end of a run as "final_estimates" in the JSON (where a controller logs them).
ESTIMATES = ("bound_estimate", "friction_estimate", "deadzone_right", "deadzone_left", "funnel_gain",
             "disturbance_estimate", "mass_estimate")

#: The controller every RMS is divided by in a comparison.
REFERENCE_CONTROLLER = "adaptive"

#: The paper's RMS tracking errors, SI units (m for the XY table, rad for the arm).
#: ``ratio`` is robust adaptive / adaptive as printed in the paper (78 %, 37 %, 38 %, 50 %).
PAPER_RESULTS: dict[str, dict[str, Any]] = {
    "xy_table": {
        "source": "Jung et al. 2015, Table 2 (XY table)",
        "joints": ["X", "Y"],
        "rms_error": {"adaptive": [0.009e-3, 0.027e-3], "robust_adaptive": [0.007e-3, 0.010e-3]},
        "ratio": {"robust_adaptive": [0.78, 0.37]},
    },
    "two_link_arm": {
        "source": "Jung et al. 2015, Table 3 (2-link arm)",
        "joints": ["link 1", "link 2"],
        "rms_error": {"adaptive": [0.008, 0.014], "robust_adaptive": [0.003, 0.007]},
        "ratio": {"robust_adaptive": [0.38, 0.50]},
    },
}

JSON_SCHEMA = """\
`adaptive-rb run|compare PRESET --json` prints one JSON object on stdout:

{
  "schema": "adaptive_rb.experiment/1",
  "command": "run" | "compare",
  "preset": str,                      # preset name
  "preset_path": str,                 # the TOML file it came from
  "preset_values": {...},             # the full preset after --set/--duration overrides
  "overrides": [str, ...],            # the --set KEY=VALUE strings, as given
  "simulation": {"duration": s, "control_dt": s, "substeps": int, "integrator": str,
                 "transient": s},     # metrics use t >= transient
  "joint_names": [str, ...],          # length n
  "units": ["m" | "rad", ...],        # unit of each joint's errors (SI)
  "reference_controller": "adaptive", # RMS ratios are to this controller
  "controllers": {                    # in run order
    NAME: {
      "status": "ok" | "degraded" | "diverged" | "interrupted" | "error",
      "message": str,                 # why it is not "ok", else ""
      "reasons": [str, ...],          # "degraded": after the transient the funnel was left, the
                                      # command saturated on > 1 % of the steps, or |u| exceeded
                                      # the robot's effort limit (one sentence per joint and cause)
      "rms_error": [n floats],        # m or rad, after the transient
      "max_error": [n floats],        # m or rad
      "control_effort": [n floats],   # RMS of u, N or N·m
      "chattering": [n floats],       # total variation of u per second, N/s or N·m/s
      "chattering_spectral": [n floats], # RMS of u above 0.05/T (50 Hz at 1 kHz), N or N·m
      "funnel_violations": [n ints],  # control steps with |s_i| >= F_i(t) (0 without a funnel)
      "rms_ratio": [n floats|null] | null, # rms_error / rms_error of "adaptive" (null if it did not
                                      # run; an entry is null where the ratio is undefined, e.g. 0/0)
      "final_estimates": {NAME: [...]},  # the controller's estimates at the last step (K̂, θ̂_f, d̂, ρ̂, d̂ of an
                                      # observer, the payload body's mass), where it logs them
      "payload": {"mass", "mass_estimate", "mass_error",   # kg: the carrying body's estimate less its nominal
                  "parameters", "parameter_estimate"},      # parameters (presets with plant.payload; Slotine–Li laws)
      "gains_in_use": {KEY: value} | null, # the SI gains that ran (the preset's table, or the model-scaled
                                      # values where it leaves them to the model; flat keys, arrays as
                                      # lists, inf as null); null for a user controller without them
      "failure": null | {"t": s, "joint": int | null, "joint_name": str | null, "kind": str},
                                      # where a "diverged" or "error" run stopped: the time, the joint
                                      # (null when the failure names none, e.g. an exception in the
                                      # controller) and the kind ("diverged" or the exception's type)
      "transient": s,                 # the transient actually used (0 if a diverged run ended before it)
      "steps": int,                   # control steps logged
      "wall_time": s
    }, ...
  },
  "recommendation": null | {          # compare only (Comparison.recommendation): among the "ok" runs, the
      "controller": str | null,       # least worst-joint RMS error / RMS reference motion (null: none ok)
      "worst_share": float, "joint": str,
      "ranking": [{"controller", "status", "worst_share", "joint"}, ...]},
  "interrupted": bool,                # Ctrl-C or SIGTERM ended the command (what finished is here)
  "not_run": [str, ...],              # controllers a comparison did not reach before it was interrupted
  "outputs": {OPTION: {"path": str, "written": bool, "error": str | null}},
                                      # the files asked for (--save, --csv, --plot, --html, --pareto):
                                      # whether each was written after the run, and why not (exit 74)
  "paper": null | {"source": str, "joints": [str, ...],
                   "rms_error": {NAME: [n floats]}, "ratio": {NAME: [n floats]}}
}

Every figure that is undefined (a 0/0 ratio, a non-finite value) is null.

A diverged run keeps its partial metrics (over the steps logged before it
diverged) with status "diverged"; so does a run whose controller (or reference, or
disturbance) raised an exception or called sys.exit(), with status "error"; a run with
no logged step has null metrics.
"""


@dataclass
class RunOutcome:
    """One controller's run on a preset.

    Attributes
    ----------
    controller : str
    result : SimResult
        The log (partial if the run diverged).
    metrics : dict or None
        :func:`adaptive_rb.metrics.summarize` after the transient, or None without a logged step.
    status : str
        "ok" (a healthy run), "degraded" (it finished, but after the transient the funnel was
        left, the command saturated on more than 1 % of the steps or exceeded the effort limit:
        ``reasons`` says which), "diverged", "interrupted" or "error".
    message : str
    wall_time : float
        s.
    plant : Plant
        The plant it ran on.
    reasons : list of str
        Why a finished run is "degraded" (:func:`adaptive_rb.metrics.degradations`).
    failure : dict or None
        Where a "diverged" or "error" run stopped: ``{"t": s, "joint": int or None, "joint_name":
        str or None, "kind": "diverged" or the exception's type name}``.
    """

    controller: str
    result: SimResult
    metrics: dict | None
    status: str
    message: str = ""
    wall_time: float = 0.0
    plant: Any = field(default=None, repr=False)
    reasons: list[str] = field(default_factory=list)
    failure: dict | None = None


@dataclass
class Comparison:
    """Every controller of a comparison on one preset, in run order."""

    preset: Preset
    outcomes: dict[str, RunOutcome]
    overrides: list[str] = field(default_factory=list)
    #: Controllers that did not run because the comparison was interrupted before them.
    not_run: list[str] = field(default_factory=list)

    def ratios(self, reference: str = REFERENCE_CONTROLLER) -> dict[str, list[float] | None]:
        """RMS per joint divided by the RMS of ``reference`` (None where either is missing)."""
        ref = self.outcomes.get(reference)
        ref_rms = None if ref is None or ref.metrics is None else np.asarray(ref.metrics["rms_error"])
        out: dict[str, list[float] | None] = {}
        for name, o in self.outcomes.items():
            if ref_rms is None or o.metrics is None:
                out[name] = None
            else:
                with np.errstate(divide="ignore", invalid="ignore"):
                    out[name] = (np.asarray(o.metrics["rms_error"]) / ref_rms).tolist()
        return out

    def recommendation(self) -> dict | None:
        """The controller this comparison recommends for its robot, from its own runs (the stated study).

        Rule: among the runs with status "ok" (healthy: no funnel exit, no saturation beyond 1 % of
        the steps, |u| within the effort limits, not diverged), the least worst-joint RMS error as a
        share of that joint's reference motion (:func:`adaptive_rb.metrics.tracking_share`: a share,
        so prismatic and revolute joints compare). None when no run has a log.

        Returns
        -------
        dict or None
            ``controller`` (None when no run is healthy), ``worst_share``, ``joint``, and ``ranking``:
            per controller run, ``{"controller", "status", "worst_share", "joint"}``, healthy ones first,
            each group by worst share.
        """
        from .metrics import tracking_share

        rows = []
        for name, o in self.outcomes.items():
            if o.metrics is None or not o.result.n_steps:
                continue
            share = tracking_share(o.result, o.metrics["transient"])
            j = int(np.nanargmax(share)) if np.any(np.isfinite(share)) else 0
            worst = float(share[j]) if np.isfinite(share[j]) else float("inf")
            names = o.result.meta.get("joint_names") or [str(i) for i in range(o.result.n_joints)]
            rows.append({"controller": name, "status": o.status, "worst_share": worst, "joint": names[j]})
        if not rows:
            return None
        rows.sort(key=lambda r: (r["status"] != "ok", r["worst_share"]))
        best = rows[0] if rows[0]["status"] == "ok" else None
        return {"controller": best and best["controller"], "worst_share": best and best["worst_share"],
                "joint": best and best["joint"], "ranking": rows}

    def to_dict(self, command: str = "compare") -> dict[str, Any]:
        """The JSON object of :data:`JSON_SCHEMA`."""
        p = self.preset
        robot = p.build_robot()
        ratios = self.ratios()
        ctrls = {}
        for name, o in self.outcomes.items():
            m = o.metrics or {}
            ctrls[name] = {
                "status": o.status, "message": o.message,
                **{k: m.get(k) for k in ("rms_error", "max_error", "control_effort", "chattering",
                                         "chattering_spectral", "funnel_violations", "transient", "steps")},
                "rms_ratio": ratios[name], "wall_time": o.wall_time, "reasons": list(o.reasons),
                "gains_in_use": o.result.meta.get("gains_in_use"), "failure": o.failure,
            }
            if o.metrics is None:
                ctrls[name]["steps"] = o.result.n_steps
            diag = o.result.diagnostics
            if o.result.n_steps:
                ctrls[name]["final_estimates"] = {k: np.asarray(diag[k][-1]).tolist() for k in ESTIMATES if k in diag}
            payload = p.section("plant", "payload")
            if payload and "parameter_estimate" in diag and o.result.n_steps:
                ctrls[name]["payload"] = _payload_estimate(robot, payload, diag["parameter_estimate"][-1])
        return _jsonable({
            "schema": "adaptive_rb.experiment/1", "command": command, "preset": p.name,
            "preset_path": str(p.path), "preset_values": _jsonable(p.to_dict()), "overrides": list(self.overrides),
            "simulation": _jsonable(p.simulation), "joint_names": list(robot.joint_names),
            "units": joint_units(robot), "reference_controller": REFERENCE_CONTROLLER, "controllers": ctrls,
            "interrupted": any(o.status == "interrupted" for o in self.outcomes.values()),
            "not_run": list(self.not_run), "paper": PAPER_RESULTS.get(p.name),
            "recommendation": self.recommendation() if command == "compare" else None,
        })


def _payload_estimate(robot, payload: dict, estimate) -> dict:
    """The payload as the adaptive model sees it: the carrying body's estimate less its nominal parameters."""
    from .payload import payload_parameters
    from .regressor import inertial_parameters

    true, body = payload_parameters(robot, **payload)
    hat = np.asarray(estimate)[body] - inertial_parameters(robot).reshape(-1, 10)[body]
    return {"mass": float(true[0]), "mass_estimate": float(hat[0]), "mass_error": float(hat[0] - true[0]),
            "parameters": true.tolist(), "parameter_estimate": hat.tolist()}


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None  # JSON has no inf/nan: an undefined figure (a 0/0 ratio, say) is null
    return obj


def prepare(preset: str | Path | Preset, overrides: Sequence[str] = (), duration: float | None = None,
            transient: float | None = None, lock_joints: Sequence[str] | None = None) -> Preset:
    """Load a preset (or a robot's default preset) and apply ``--set`` overrides and a duration.

    Parameters
    ----------
    preset : str, path or Preset
        A name in ``robots/`` or a TOML path; or a robot without a preset (an
        example-robot-data name or a URDF path), which gets
        :func:`adaptive_rb.defaults.preset_for_robot`: a default plant and reference and the
        model-scaled gains.
    lock_joints : sequence of str, optional
        Joints to lock (``robot.lock_joints``); for a robot without a preset, None locks its
        finger and gripper joints.
    overrides : sequence of str
        ``"KEY=VALUE"`` strings (value a TOML literal), e.g. ``"plant.friction.coulomb=[12, 8]"``.
    duration : float, optional
        s; recorded as ``simulation.duration`` so it shows in the preset values.
    transient : float, optional
        s; recorded as ``simulation.transient`` (it must be shorter than the duration).

    Raises
    ------
    ValueError
        Unknown preset or key (naming it, with the closest valid one), a bad value.
    """
    extra = list(overrides)
    if isinstance(preset, Preset):
        p = preset
    elif is_preset(preset):
        p = load_preset(preset)
    else:
        p = preset_for_robot(preset, lock_joints)
        lock_joints = None
    if lock_joints is not None:
        extra.insert(0, "robot.lock_joints=[" + ", ".join(json.dumps(str(j)) for j in lock_joints) + "]")
    if duration is not None:
        if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be > 0 s; got {duration!r}")
        extra.append(f"simulation.duration={float(duration)!r}")
    if transient is not None:
        if not (isinstance(transient, (int, float)) and math.isfinite(transient) and transient >= 0):
            raise ValueError(f"transient must be >= 0 s; got {transient!r}")
        extra.append(f"simulation.transient={float(transient)!r}")
    try:
        return p.with_overrides(extra) if extra else p
    except ValueError as exc:
        if duration is not None and transient is None and "simulation.transient" in str(exc):
            raise ValueError(f"{exc} (--duration {duration:g} is not longer than the preset's transient: "
                             f"pass --transient, e.g. --transient {duration / 4:g})") from None
        raise


def default_controllers(preset: Preset) -> list[str]:
    """The controllers with a ``[controllers.NAME]`` section, in :data:`CONTROLLER_NAMES` order, and
    ``adaptive_gain_matched`` (the control of the funnel's claim) where ``robust_adaptive`` has one."""
    have = set(preset.controller_names) | {c for c, src in GAINS_FROM.items() if src in preset.controller_names}
    names = [c for c in CONTROLLER_NAMES if c in have] + [c for c in preset.controller_names
                                                           if c not in CONTROLLER_NAMES]  # your own, in file order
    if not names:
        raise ValueError(f"preset {preset.name!r} has no [controllers.NAME] section; "
                         f"pass the controllers explicitly (any of {', '.join(CONTROLLER_NAMES)})")
    return names


def parse_controllers(text: str | Iterable[str] | None, preset: Preset) -> list[str]:
    """``"pd,adaptive"`` → ``["pd", "adaptive"]`` (validated); None → :func:`default_controllers`."""
    if text is None:
        return default_controllers(preset)
    items = [s.strip() for s in (text.split(",") if isinstance(text, str) else text) if s.strip()]
    if not items:
        raise ValueError("--controllers must name at least one controller; got an empty list")
    from .controllers import check_name

    for name in items:
        check_name(name)
    if len(set(items)) != len(items):
        raise ValueError(f"--controllers names a controller twice; got {items}")
    return items


def run_controller(preset: Preset, name: str, progress: bool | None = None) -> RunOutcome:
    """Simulate controller ``name`` with the preset's gains, plant, reference and settings.

    A divergence is not raised: the outcome has status "diverged" and metrics over
    the logged steps (after the transient when the run got past it, else from t = 0). Nor is an
    exception that user code (the controller's ``reset`` or ``update``, the reference, the
    disturbance) raised during the run, ``SystemExit`` included: the outcome has status "error",
    the partial log and its metrics, and ``failure`` says when. An error before the run (a bad gain
    or setting) is raised.
    """
    sim = preset.simulation
    plant = preset.build_plant()
    t0 = time.perf_counter()
    message = ""
    failure = None
    try:
        res = preset.simulate(name, plant=plant, progress=progress)
    except SimulationDiverged as exc:
        res, message = exc.result, str(exc)
        joint = exc.joint if exc.joint >= 0 else None
        failure = {"t": float(exc.t), "joint": joint, "kind": "diverged",
                   "joint_name": None if joint is None else str(plant.robot.joint_names[joint])}
    except Exception as exc:  # raised inside the run: it carries the log so far (simulate's keep_log)
        res = getattr(exc, "result", None)
        if not isinstance(res, SimResult):
            raise
        message = res.meta.get("message") or f"{type(exc).__name__}: {exc}"
        failure = {"t": res.n_steps * float(sim["control_dt"]), "joint": None, "joint_name": None,
                   "kind": type(exc).__name__}
    wall = time.perf_counter() - t0
    status = res.status
    message = message or res.meta.get("message", "")
    metrics = _metrics(res, float(sim["transient"]))
    reasons: list[str] = []
    if status == "ok" and metrics is not None:
        sat = plant.saturation.limit if plant.saturation is not None else None
        reasons = degradations(res, metrics["transient"], saturation=sat, effort=plant.robot.limits.effort)
        if reasons:
            status, message = "degraded", "; ".join(reasons)
    return RunOutcome(name, res, metrics, status, message, wall, plant, reasons, failure)


def _metrics(res: SimResult, transient: float) -> dict | None:
    if res.n_steps == 0:
        return None
    if res.t[-1] < transient:  # a run that diverged inside the transient: report what there is
        transient = 0.0
    return summarize(res, transient)


def compare(preset: Preset, controllers: Sequence[str], progress=None, overrides: Sequence[str] = (),
            bar: bool | None = None) -> Comparison:
    """Run each controller on the same preset; ``progress(name, outcome)`` is called after each.

    ``bar`` is simulate's progress bar (None: on a terminal for long runs; False: never).
    An interrupted run (Ctrl-C, or SIGTERM where the caller maps it to KeyboardInterrupt) ends
    the comparison: the controllers after it are listed in ``Comparison.not_run``.
    """
    outcomes: dict[str, RunOutcome] = {}
    for name in controllers:
        outcomes[name] = run_controller(preset, name, progress=bar)
        if progress is not None:
            progress(name, outcomes[name])
        if outcomes[name].status == "interrupted":  # Ctrl-C or SIGTERM ends the whole comparison
            break
    not_run = [name for name in controllers if name not in outcomes]
    return Comparison(preset, outcomes, list(overrides), not_run)


def joint_units(robot) -> list[str]:
    """"m" for a prismatic joint, "rad" for a revolute one (from the Pinocchio joint type)."""
    units = []
    for i in range(1, robot.model.njoints):
        kind = robot.model.joints[i].shortname()
        units.append("m" if ("Prismatic" in kind or kind.startswith("JointModelP")) else "rad")
    return units


# --------------------------------------------------------------------- tables


def _fmt(x, spec: str) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    return format(x, spec)


def format_recommendation(comparison: Comparison) -> str:
    """The recommendation of :meth:`Comparison.recommendation` as text, with its rule and its ranking."""
    rec = comparison.recommendation()
    if rec is None:
        return "recommendation: none (no run logged a step)"
    rank = ", ".join(f"{r['controller']} {100 * r['worst_share']:.3g} %" + ("" if r["status"] == "ok" else
                                                                          f" ({r['status']})")
                     for r in rec["ranking"])
    sim = comparison.preset.simulation
    rule = (f"rule: status ok (healthy), then the least worst-joint RMS error as a share of that joint's RMS "
            f"reference motion, on this comparison's runs ({sim['duration']:g} s, transient {sim['transient']:g} s)")
    if rec["controller"] is None:
        return printable(f"recommendation for {comparison.preset.name}: none of these ran healthy ({rule}). "
                         f"Ranking: {rank}")
    return printable(f"recommendation for {comparison.preset.name}: {rec['controller']} (worst joint {rec['joint']!r}: "
                     f"{100 * rec['worst_share']:.3g} % of its motion; {rule}). Ranking: {rank}")


def format_table(comparison: Comparison) -> str:
    """The paper-style table: per controller and joint, RMS and max error after the transient.

    Columns: RMS in SI, RMS and max error with the prefix their magnitude needs (µm, mm, m or
    µrad, mrad, rad; 3 significant figures, :func:`adaptive_rb._units.position`), RMS ratio to the
    adaptive controller, control effort (RMS of u, N or N·m), chattering (total variation of
    u per second, N/s or N·m/s), the spectral chattering (RMS of u above 0.05/T, 50 Hz at 1 kHz,
    :func:`adaptive_rb.metrics.spectral_chattering`; N or N·m), steps outside the funnel, and for the paper's two experiments
    the paper's RMS and ratio beside ours. Every name and message from a file (joint names,
    the preset's name, a failure's text) is shown through :func:`adaptive_rb._text.printable`:
    one line each, control characters escaped.
    """
    p = comparison.preset
    robot = p.build_robot()
    units = joint_units(robot)
    sim = p.simulation
    paper = PAPER_RESULTS.get(p.name)
    ratios = comparison.ratios()
    head = ["controller", "joint", "RMS [SI]", "RMS", "max", "ratio", "effort", "chattering",
            "u > 0.05/T", "funnel out", "status"]
    if paper:
        head[-1:-1] = ["paper RMS", "paper ratio"]
    rows = [head]
    for name, o in comparison.outcomes.items():
        m = o.metrics
        for j, jname in enumerate(robot.joint_names):
            u = units[j]
            row = [printable(name) if j == 0 else "", printable(jname)]
            if m is None:
                row += ["—"] * 8
            else:
                r = ratios[name][j] if ratios[name] is not None else None
                row += [f"{m['rms_error'][j]:.3e} {u}", position(m['rms_error'][j], u),
                        position(m['max_error'][j], u), _fmt(r, ".2f"),
                        effort(m['control_effort'][j], u), rate(m['chattering'][j], u),
                        effort(m['chattering_spectral'][j], u) if m.get('chattering_spectral') else "—",
                        str(m["funnel_violations"][j])]
            if paper:
                prms = paper["rms_error"].get(name)
                prat = paper["ratio"].get(name)
                row += [position(prms[j], u) if prms and j < len(prms) else "",
                        f"{prat[j]:.2f}" if prat and j < len(prat) else ""]
            row.append(o.status if j == 0 else "")
            rows.append(row)
    widths = [max(len(r[c]) for r in rows) for c in range(len(head))]
    used = sorted({o.metrics["transient"] for o in comparison.outcomes.values() if o.metrics})
    window = ", ".join(f"{t:g}" for t in used) if used else f"{sim['transient']:g}"
    lines = [f"{printable(p.name)}: tracking error for t >= {window} s of {sim['duration']:g} s "
             f"(T = {1e3 * sim['control_dt']:g} ms); ratio = RMS / RMS of '{REFERENCE_CONTROLLER}'"]
    for i, r in enumerate(rows):
        lines.append("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
        if i == 0:
            lines.append("  ".join("-" * w for w in widths))
    if paper:
        lines.append(f"paper: {paper['source']}")
    for name, o in comparison.outcomes.items():
        if o.status != "ok":
            lines.append(printable(f"{name}: {o.status}: {o.message}"))
    if comparison.not_run:
        lines.append(printable(f"interrupted: not run: {', '.join(comparison.not_run)}"))
    return "\n".join(lines)
