"""The studies behind docs/results.md's "What decides whether the funnel pays" and its compensation notes.

    python benchmarks/funnel_study.py [--json FILE] [--only NAME ...]

Each study is a function listed in ``STUDIES`` that prints its figures and returns them;
all of them go to ``benchmarks/funnel_study.json`` (about 6 minutes on 2 cores, most of it the
Monte-Carlo drift study; ``--only`` picks studies). Runs use
the presets with ``--set``-style overrides, the preset's RK4 plant at 1 kHz unless
said, and RMS of the true position after the preset's 2 s transient.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
STUDIES = []


def study(fn):
    STUDIES.append(fn)
    return fn


def run(preset_name: str, controller: str, duration: float, overrides: dict | None = None, **gains):
    """One simulation; returns (SimResult, summarize() dict)."""
    from adaptive_rb.metrics import summarize
    from adaptive_rb.presets import load_preset

    p = load_preset(preset_name)
    if overrides:
        p = p.with_overrides(overrides)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = p.simulate(controller, duration=duration, progress=False, **gains)
    return res, summarize(res, p.simulation["transient"])


def first_exit(res, transient: float) -> list:
    """Time of the first step outside the funnel after the transient, per joint (None if never)."""
    out = res.diagnostics["outside_funnel"][res.t >= transient] > 0
    t = res.t[res.t >= transient]
    return [float(t[np.argmax(out[:, j])]) if out[:, j].any() else None for j in range(out.shape[1])]


def um(x) -> str:
    return "/".join(f"{1e6 * v:.2f}" for v in x)


@study
def funnel_gain(out: dict) -> None:
    """ρ̂(0) against the adaptive law on the XY table, 60 s: ratio, chattering, funnel exits."""
    base, b = run("xy_table", "adaptive", 60.0)
    print(f"adaptive: {um(b['rms_error'])} µm, chattering {b['chattering'][0]:.0f}/{b['chattering'][1]:.0f} N/s")
    rows = []
    for gain in ([0.0, 0.0], None, [80.0, 40.0]):
        kw = {} if gain is None else {"funnel_initial_gain": gain}
        res, m = run("xy_table", "robust_adaptive", 60.0, **kw)
        ratio = (np.array(m["rms_error"]) / np.array(b["rms_error"])).tolist()
        rows.append({"funnel_initial_gain": gain or "preset", "rms_error": m["rms_error"], "ratio": ratio,
                     "chattering": m["chattering"], "funnel_violations": m["funnel_violations"]})
        print(f"rho0 {gain or 'preset'}: {um(m['rms_error'])} µm, ratio {ratio[0]:.1%}/{ratio[1]:.1%}, "
              f"chattering {m['chattering'][0]:.0f}/{m['chattering'][1]:.0f} N/s, exits {m['funnel_violations']}")
    out["funnel_gain"] = {"adaptive": b, "robust_adaptive": rows}


@study
def narrow_funnel(out: dict) -> None:
    """ε_∞ below the noise floor of s (2e-4 m/s on the XY table), 20 s; and the floor itself."""
    _, b = run("xy_table", "adaptive", 20.0)
    narrow = {}
    for gain in (None, [0.0, 0.0]):
        kw = {} if gain is None else {"funnel_initial_gain": gain}
        _, m = run("xy_table", "robust_adaptive", 20.0, funnel_final=2e-4, **kw)
        ratio = (np.array(m["rms_error"]) / np.array(b["rms_error"])).tolist()
        narrow[f"rho0={gain or 'preset'}"] = {"funnel_violations": m["funnel_violations"], "ratio": ratio,
                                             "steps_after_transient": m["steps"] - 2000}
        print(f"eps_inf 2e-4, rho0 {gain or 'preset'}: exits {m['funnel_violations']} of {m['steps'] - 2000} steps "
              f"in 20 s, ratio {ratio[0]:.2f}/{ratio[1]:.2f}")
    floors = {}
    for name in ("xy_table", "two_link_arm"):
        res, _ = run(name, "adaptive", 20.0)
        s = np.abs(res.diagnostics["s"][res.t >= 2.0])
        floors[name] = {"max": s.max(0).tolist(), "p99": np.percentile(s, 99, axis=0).tolist()}
        print(f"|s| under the adaptive law, {name}: max {s.max(0)}, 99th percentile {np.percentile(s, 99, axis=0)}")
    out["narrow_funnel"] = {**narrow, "s_floor": floors}


@study
def deadzone_leakage(out: dict) -> None:
    """The deadzone leakage σ_d the funnel needs: 1e-6 against the preset's 3e-6, XY table, 60 s."""
    rows = {}
    for sigma in (1e-6, 3e-6):
        for gain in (None, [80.0, 40.0]):
            kw = {"deadzone_leakage": sigma, **({} if gain is None else {"funnel_initial_gain": gain})}
            res, m = run("xy_table", "robust_adaptive", 60.0, **kw)
            st = res.diagnostics
            dz = [float(np.abs(st["deadzone_right"]).max()), float(np.abs(st["deadzone_left"]).max())]
            key = f"sigma_d={sigma:g}, rho0={gain or 'preset'}"
            rows[key] = {"rms_error": m["rms_error"], "funnel_violations": m["funnel_violations"],
                         "first_exit": first_exit(res, 2.0), "max_deadzone_estimate": dz}
            print(f"{key}: {um(m['rms_error'])} µm, exits {m['funnel_violations']}, first at "
                  f"{first_exit(res, 2.0)} s, max |d̂_r|, |d̂_l| {dz[0]:.1f}, {dz[1]:.1f} N")
    out["deadzone_leakage"] = rows


@study
def sample_rate(out: dict) -> None:
    """5 kHz control (control_dt = 2e-4) with ρ̂(0) = [80, 40], XY table, 60 s."""
    ov = {"simulation.control_dt": 2e-4}
    _, b = run("xy_table", "adaptive", 60.0, ov)
    _, m = run("xy_table", "robust_adaptive", 60.0, ov, funnel_initial_gain=[80.0, 40.0])
    ratio = (np.array(m["rms_error"]) / np.array(b["rms_error"])).tolist()
    print(f"5 kHz: adaptive {um(b['rms_error'])} µm, robust adaptive {um(m['rms_error'])} µm, "
          f"ratio {ratio[0]:.1%}/{ratio[1]:.1%}")
    out["sample_rate"] = {"adaptive": b["rms_error"], "robust_adaptive": m["rms_error"], "ratio": ratio}


@study
def feedback_gain(out: dict) -> None:
    """Γ × 1, 2, 3 on the XY table (20 s): the adaptive law's X error and the funnel's ratio at that Γ."""
    from adaptive_rb.presets import load_preset

    gamma = np.asarray(load_preset("xy_table").gains("adaptive")["feedback_gain"], dtype=float)
    rows = []
    for k in (1, 2, 3):
        _, b = run("xy_table", "adaptive", 20.0, feedback_gain=(k * gamma).tolist())
        _, m = run("xy_table", "robust_adaptive", 20.0, feedback_gain=(k * gamma).tolist())
        ratio = m["rms_error"][0] / b["rms_error"][0]
        rows.append({"scale": k, "adaptive_x": b["rms_error"][0], "ratio_x": ratio})
        print(f"Gamma x{k}: adaptive X {1e6 * b['rms_error'][0]:.2f} µm, robust/adaptive X {ratio:.2f}")
    out["feedback_gain"] = rows


@study
def compensation(out: dict) -> None:
    """Friction compensation alone, deadzone inverse alone, both, none: adaptive law, XY table, 10 s."""
    rows = {}
    for label, ctrl, kw in (("friction only", "adaptive", {"compensation": ["friction"]}),
                            ("deadzone only", "adaptive", {"compensation": ["deadzone"]}),
                            ("both", "adaptive", {}), ("none", "adaptive_no_comp", {})):
        _, m = run("xy_table", ctrl, 10.0, **kw)
        rows[label] = m["rms_error"]
        print(f"{label}: {um(m['rms_error'])} µm")
    out["compensation"] = rows


@study
def deadzone_drift_montecarlo(out: dict) -> None:
    """Deadzone-estimate drift over the Monte-Carlo's 200 plants (p = 0.3, seed 0), 60 s, σ_d = 1e-6 and 3e-6."""
    from adaptive_rb.batch import simulate_batch
    from adaptive_rb.montecarlo import draw_plants
    from adaptive_rb.presets import load_preset

    p = load_preset("xy_table")
    draws = draw_plants(p, 200, 0.3, 0)
    bp = draws.batch_plant(p)
    fs_fc = draws.static[:, 1] / draws.coulomb[:, 1]
    rows = {}
    for sigma in (1e-6, 3e-6):
        for name in ("adaptive", "robust_adaptive"):
            ctrl = p.build_controller(name, deadzone_leakage=sigma)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                res = simulate_batch(bp, ctrl, p.build_reference(), 60.0, integrator="rk4", transient=2.0)
            st = ctrl.state
            dz = np.maximum(np.abs(st.deadzone_right), np.abs(st.deadzone_left))  # (200, 2), N
            drifted = dz.max(1) > 200.0
            failed = np.flatnonzero(res.funnel_violations.sum(1) > 0)
            row = {"drifted_runs": int(drifted.sum()), "max_deadzone_estimate": dz.max(0).tolist(),
                   "rms_worst": res.rms_error.max(0).tolist(),
                   "fs_fc_y_median_drifted": float(np.median(fs_fc[drifted])) if drifted.any() else None,
                   "fs_fc_y_median_all": float(np.median(fs_fc)), "funnel_exit_runs": failed.tolist(),
                   "worst_y_run": int(np.argmax(res.rms_error[:, 1]))}
            rows[f"{name}, sigma_d={sigma:g}"] = row
            print(f"{name}, sigma_d {sigma:g}: {row['drifted_runs']} runs with |d̂| > 200 N after 60 s "
                  f"(F_s/F_c on Y: median {row['fs_fc_y_median_drifted'] or float('nan'):.2f} against "
                  f"{row['fs_fc_y_median_all']:.2f}); "
                  f"max |d̂| {dz.max(0)} N; worst RMS {um(row['rms_worst'])} µm; {failed.size} runs leave the funnel"
                  f"{' (' + str(failed.tolist()) + ')' if 0 < failed.size <= 5 else ''}, "
                  f"worst Y run {row['worst_y_run']}")
    out["deadzone_drift_montecarlo"] = rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", default=str(HERE / "funnel_study.json"))
    ap.add_argument("--only", nargs="*", choices=[fn.__name__ for fn in STUDIES])
    args = ap.parse_args(argv)
    out: dict = {}
    t_all = time.perf_counter()
    for fn in STUDIES:
        if args.only and fn.__name__ not in args.only:
            continue
        print(f"\n## {fn.__doc__.splitlines()[0]}")
        t0 = time.perf_counter()
        fn(out)
        print(f"({time.perf_counter() - t0:.0f} s)")
    out["seconds"] = round(time.perf_counter() - t_all, 1)
    from adaptive_rb._atomic import write_json

    write_json(args.json, out, indent=1, default=float)
    print(f"\n{out['seconds']:.0f} s; written {args.json}")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(HERE.parent))
    raise SystemExit(main())
