"""The fair comparison of docs/fair_comparison.md: every controller tuned to the same chattering budget.

Per preset (xy_table, two_link_arm): the budget is the chattering robust_adaptive has at the
preset's own gains on the nominal plant over the tuning window (per joint); every controller is
tuned by :func:`adaptive_rb.tuning.fair_compare` (the same trials, plants and seed) over the
nominal plant plus ``--plants`` plants at ±``--perturb`` (Stribeck velocity × 2^U[−1, 1]), on a window
that holds 3 velocity reversals per joint (10 s lengthened: :func:`adaptive_rb.tuning.window`), then run
on the nominal plant for the preset's duration, and on the held-out set the tuner never saw
(:func:`adaptive_rb.tuning.evaluate_held_out`: ``--heldout-plants`` plants of seed ``--heldout-seed`` at
±``--heldout-perturb``, v_s × ``--heldout-stribeck``^U[−1, 1], on the preset's reference and on the two of
:data:`HELD_OUT`, a trapezoid with dwells and a faster sinusoid). Writes ``docs/fair_comparison_PRESET.json``
and ``docs/fair_comparison_PRESET.png``.

    python benchmarks/fair_comparison.py [--presets xy_table,two_link_arm] [--trials 32] [--plants 3]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CONTROLLERS = ("robust_adaptive", "adaptive_gain_matched", "dob", "adrc", "eso_compensated")

#: The held-out references of the paper plants (the review's cases, issue 23): a point-to-point trapezoid with
#: dwells and a faster sinusoid, as preset [reference] tables.
HELD_OUT = {
    "xy_table": {
        "trapezoid": {"kind": "trapezoid", "amplitude": [1e-3, 1e-3], "speed": [5e-3, 5e-3],
                      "acceleration": [0.05, 0.05], "dwell": [0.5, 0.5]},
        "fast_sine": {"kind": "sinusoid", "amplitude": [1e-3, 1e-3], "frequency": [3.1, 3.7]},
    },
    "two_link_arm": {
        "trapezoid": {"kind": "trapezoid", "amplitude": [0.1, 0.1], "speed": [0.3, 0.3], "acceleration": [2.0, 2.0],
                      "dwell": [0.5, 0.5]},
        "fast_sine": {"kind": "sinusoid", "amplitude": [0.05, 0.05], "frequency": [2.3, 2.9]},
    },
}

#: The issue's targets (worst joint, m or rad): (reference, row, bound); row "nominal" or "worst" (perturbed).
TARGETS = {
    "xy_table": [("preset", "nominal", 0.13e-6), ("preset", "worst", 0.5e-6), ("trapezoid", "worst", 0.7e-6),
                 ("fast_sine", "worst", 0.7e-6)],
    "two_link_arm": [("trapezoid", "worst", 0.05e-3), ("fast_sine", "worst", 0.05e-3)],
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default="xy_table,two_link_arm")
    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    ap.add_argument("--trials", type=int, default=32)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--plants", type=int, default=3)
    ap.add_argument("--perturb", type=float, default=0.3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=None,
                    help="s of each tuning run (default: 10 s lengthened to hold --reversals reversals per joint)")
    ap.add_argument("--transient", type=float, default=2.0)
    ap.add_argument("--reversals", type=int, default=3)
    ap.add_argument("--compare-duration", type=float, default=None, help="s of the nominal comparison runs "
                                                                         "(default: the preset's)")
    ap.add_argument("--heldout-plants", type=int, default=4)
    ap.add_argument("--heldout-perturb", type=float, default=0.4)
    ap.add_argument("--heldout-seed", type=int, default=1000)
    ap.add_argument("--heldout-stribeck", type=float, default=2.5)
    ap.add_argument("--heldout-duration", type=float, default=20.0)
    ap.add_argument("--heldout-reversals", type=int, default=3, help="the preset reference's held-out run holds "
                                                                      "this many reversals per joint (0: as given)")
    ap.add_argument("--cache-dir", default=None)
    ap.add_argument("--out", default=None, help="JSON path (default docs/fair_comparison_PRESET.json for one preset, "
                                                "else docs/fair_comparison.json)")
    args = ap.parse_args(argv)

    from adaptive_rb._atomic import write_json
    from adaptive_rb.plots import save_figure
    from adaptive_rb.presets import load_preset
    from adaptive_rb.tuning import (DEFAULT_CACHE_DIR, HeldOut, evaluate_held_out, fair_compare, plot_pareto,
                                    reference_budget, window, with_reference)

    names = [s for s in args.presets.split(",") if s]
    if args.out is None:
        args.out = str(ROOT / "docs" / (f"fair_comparison_{names[0]}.json" if len(names) == 1 else
                                        "fair_comparison.json"))
    out: dict = {"settings": vars(args), "presets": {}}
    cache = Path(args.cache_dir) if args.cache_dir else DEFAULT_CACHE_DIR
    for name in names:
        p = load_preset(name)
        if name not in HELD_OUT:
            raise SystemExit(f"fair_comparison.py: no held-out references declared for preset {name!r} (HELD_OUT "
                             f"has {sorted(HELD_OUT)})")
        if args.duration is None:
            duration, _ = window(with_reference(p, None, 10.0, args.transient), None, args.transient, args.reversals)
        else:
            duration, _ = window(p, args.duration, args.transient, args.reversals)
        budget = reference_budget(p, "robust_adaptive", duration, args.transient)
        print(f"{name}: budget {budget} (robust_adaptive at the preset's gains, nominal, {duration:g} s)",
              file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        comp, report = fair_compare(p, args.controllers.split(","), budget, args.plants, args.perturb, args.seed,
                                    cache, trials=args.trials, batch=args.batch, duration=duration,
                                    transient=args.transient, reversals=args.reversals,
                                    compare_duration=args.compare_duration,
                                    compare_transient=None if args.compare_duration is None else args.transient,
                                    progress=True)
        wall = time.perf_counter() - t0
        d = comp.to_dict()
        entry = {"budget": list(budget.value), "wall_time_s": wall, "joint_names": d["joint_names"],
                 "units": d["units"], "tuning_window": {"duration": duration, "transient": args.transient,
                                                        "reversals": args.reversals},
                 "nominal": {}, "tuning": {}}
        for c, r in report.items():
            entry["tuning"][c] = r.summary()
            entry["nominal"][c] = {k: d["controllers"][c].get(k) for k in ("status", "rms_error", "chattering",
                                                                            "chattering_spectral", "control_effort",
                                                                            "message")}
        print(f"{name}: tuned and compared in {wall:.0f} s; held-out set", file=sys.stderr, flush=True)
        t1 = time.perf_counter()
        held = HeldOut(HELD_OUT[name], plants=args.heldout_plants, perturb=args.heldout_perturb,
                       seed=args.heldout_seed, stribeck_range=args.heldout_stribeck, duration=args.heldout_duration,
                       transient=args.transient, reversals=args.heldout_reversals)
        entry["held_out"] = evaluate_held_out(p, {c: r.table for c, r in report.items()}, held, args.seed)
        entry["held_out"]["wall_time_s"] = time.perf_counter() - t1
        entry["wall_time_s"] = time.perf_counter() - t0
        wall = entry["wall_time_s"]
        out["presets"][name] = entry
        fig = plot_pareto(report, units=d["units"])
        save_figure(fig, Path(args.out).parent / f"fair_comparison_{name}.png", dpi=110)
        write_json(args.out, out, indent=1, allow_nan=False)
        print(f"{name}: done in {wall:.0f} s", file=sys.stderr, flush=True)
    return 0


def markdown(path: str | Path) -> str:
    """The tables of docs/fair_comparison.md from a JSON this script wrote."""
    data = json.loads(Path(path).read_text())
    lines = []
    for name, e in data["presets"].items():
        unit = e["units"][0]
        scale, su = (1e6, "µm") if unit == "m" else (1e3, "mrad")
        cu, eu = ("N/s", "N") if unit == "m" else ("N·m/s", "N·m")
        j = e["joint_names"]
        fmt = lambda xs, k=scale, f="{:.3g}": " / ".join(f.format(x * k) for x in xs) if xs else "–"  # noqa: E731
        win = e.get("tuning_window", {"duration": data["settings"]["duration"]})
        lines += [f"### {name}: tuning (worst of nominal + {data['settings']['plants']} plants at "
                  f"±{data['settings']['perturb']:.0%}, v_s × 2^U[−1, 1], {win['duration']:.4g} s runs)", "",
                  f"Budget: chattering ≤ {fmt(e['budget'], 1, '{:.0f}')} {cu} ({' / '.join(j)}).", "",
                  f"| controller | status | worst RMS ({su}) | worst chattering ({cu}) | worst u above 50 Hz, RMS "
                  f"({eu}) | achieved / budget | preset gains: worst RMS ({su}) | preset gains: worst chattering "
                  f"({cu}) |", "|---|---|---|---|---|---|---|---|"]
        for c, t in e["tuning"].items():
            ref = t["reference"]
            lines.append(f"| {c} | {t['status']} | {fmt(t['rms_error_worst'])} | {fmt(t['chattering_worst'], 1, '{:.0f}')}"
                         f" | {fmt(t.get('chattering_spectral_worst'), 1)} | {t['achieved_ratio']:.2f} | "
                         + (f"{fmt(ref['rms_error_worst'])} | {fmt(ref['chattering_worst'], 1, '{:.0f}')} |"
                            if ref else "– | – |"))
        rb = e["nominal"].get("robust_adaptive", {}).get("rms_error")
        lines += ["", f"### {name}: tuned controllers on the nominal plant (the preset's duration)", "",
                  f"| controller | RMS ({su}) | RMS / robust adaptive | chattering ({cu}) | u above 50 Hz, RMS ({eu}) "
                  f"| status |", "|---|---|---|---|---|---|"]
        for c, m in e["nominal"].items():
            ratio = " / ".join(f"{a / b:.0%}" for a, b in zip(m["rms_error"], rb)) if rb and m["rms_error"] else "–"
            lines.append(f"| {c} | {fmt(m['rms_error'])} | {ratio} | {fmt(m['chattering'], 1, '{:.0f}')} | "
                         f"{fmt(m.get('chattering_spectral'), 1)} | {m['status']} |")
        lines += ["", "Tuned knobs:", ""]
        for c, t in e["tuning"].items():
            knobs = ", ".join(f"{k} = {v:.3g}" if isinstance(v, float) else f"{k} = {v}"
                              for k, v in t["table"].items() if not isinstance(v, str))
            lines.append(f"- {c}: {knobs}")
        lines.append("")
        h = e.get("held_out")
        if h:
            lines += _held_out_lines(name, h, fmt, su, cu, eu)
    return "\n".join(lines)


def _held_out_lines(name: str, h: dict, fmt, su: str, cu: str, eu: str) -> list[str]:
    st = h["settings"]
    vs = h["plants"]["stribeck_velocity"]
    refs = ", ".join(f"{label} ({r['duration']:.4g} s, reversals {' / '.join(map(str, r['reversals']))})"
                     for label, r in h["references"].items())
    lines = [f"### {name}: held-out set (never seen by the tuner)", "",
             f"Nominal plant + {st['plants']} plants at ±{st['perturb']:.0%}, seed {st['seed']}, v_s × "
             f"{st['stribeck_range']:g}^U[−1, 1]" + (f" (drawn v_s/v_s,nom from {min(min(r) for r in vs[1:]) / vs[0][0]:.2f} "
                                                     f"to {max(max(r) for r in vs[1:]) / vs[0][0]:.2f})" if vs and len(vs) > 1 else "")
             + f"; references: {refs}. Worst = worst perturbed plant (its number).", "",
             f"| controller | reference | nominal RMS ({su}) | worst RMS ({su}) | worst chattering ({cu}) | "
             f"worst u above 50 Hz ({eu}) | degraded runs |", "|---|---|---|---|---|---|---|"]
    for c, per in h["controllers"].items():
        for label, m in per.items():
            if "error" in m:
                lines.append(f"| {c} | {label} | – | – | – | – | not built: {m['error']} |")
                continue
            deg = len(m["degraded"])
            lines.append(f"| {c} | {label} | {fmt(m['rms_nominal'])} | {fmt(m['rms_worst'])} (#{m['worst_plant']}) | "
                         f"{fmt(m['chattering_worst'], 1, '{:.0f}')} | {fmt(m['chattering_spectral_worst'], 1)} | "
                         f"{deg} of {len(m['rms_error'])} |")
    v = h["verdict"]
    lines += ["", "**No tuned table is degraded on any held-out reference: "
              + ("yes.**" if v["no_tuned_table_degraded"] else f"no** ({len(v['degraded'])} runs):"), ""]
    lines += [f"- {x}" for x in v["degraded"][:12]]
    if len(v["degraded"]) > 12:
        lines.append(f"- and {len(v['degraded']) - 12} more (the JSON's held_out.verdict)")
    targets = TARGETS.get(name, [])
    if targets:
        lines += ["", "Targets of issue 23 (worst joint), against the best healthy tuned controller:", "",
                  f"| reference | row | target ({su}) | best controller | its RMS ({su}) | / target | "
                  f"adrc ({su}) | eso_compensated / adrc |", "|---|---|---|---|---|---|---|---|"]
        scale = 1e6 if su == "µm" else 1e3
        for label, row, bound in targets:
            key = "rms_nominal" if row == "nominal" else "rms_worst"
            vals = {c: max(per[label][key]) for c, per in h["controllers"].items()
                    if label in per and "error" not in per[label] and not per[label]["degraded"]}
            if not vals:
                ran = any(label in per for per in h["controllers"].values())
                lines.append(f"| {label} | {row} | {bound * scale:.3g} | {'none healthy' if ran else 'not run'} | – | "
                             f"– | – | – |")
                continue
            best = min(vals, key=vals.get)
            adrc = vals.get("adrc")
            eso = vals.get("eso_compensated")
            lines.append(f"| {label} | {row} | {bound * scale:.3g} | {best} | {vals[best] * scale:.3g} | "
                         f"{vals[best] / bound:.2f} | {adrc * scale:.3g} | " if adrc else
                         f"| {label} | {row} | {bound * scale:.3g} | {best} | {vals[best] * scale:.3g} | "
                         f"{vals[best] / bound:.2f} | – | ")
            lines[-1] += (f"{eso / adrc:.2f} |" if adrc and eso else "– |")
    lines.append("")
    return lines

if __name__ == "__main__":
    sys.exit(main())
