"""The fair comparison of docs/fair_comparison.md: every controller tuned to the same chattering budget.

Per preset (xy_table, two_link_arm): the budget is the chattering robust_adaptive has at the
preset's own gains on the nominal plant over the tuning window (per joint); every controller is
tuned by :func:`adaptive_rb.tuning.fair_compare` (the same trials, plants and seed) over the
nominal plant plus ``--plants`` plants at ±``--perturb``, then run on the nominal plant for the
preset's duration. Writes ``docs/fair_comparison_PRESET.json`` and ``docs/fair_comparison_PRESET.png``.

    python benchmarks/fair_comparison.py [--presets xy_table,two_link_arm] [--trials 32] [--plants 3]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CONTROLLERS = ("robust_adaptive", "adaptive_gain_matched", "dob", "adrc")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default="xy_table,two_link_arm")
    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    ap.add_argument("--trials", type=int, default=32)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--plants", type=int, default=3)
    ap.add_argument("--perturb", type=float, default=0.3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=10.0, help="s of each tuning run")
    ap.add_argument("--transient", type=float, default=2.0)
    ap.add_argument("--cache-dir", default=None)
    ap.add_argument("--out", default=None, help="JSON path (default docs/fair_comparison_PRESET.json for one preset, "
                                                "else docs/fair_comparison.json)")
    args = ap.parse_args(argv)

    from adaptive_rb._atomic import write_json
    from adaptive_rb.experiments import joint_units
    from adaptive_rb.plots import save_figure
    from adaptive_rb.presets import load_preset
    from adaptive_rb.tuning import DEFAULT_CACHE_DIR, fair_compare, plot_pareto, reference_budget

    names = [s for s in args.presets.split(",") if s]
    if args.out is None:
        args.out = str(ROOT / "docs" / (f"fair_comparison_{names[0]}.json" if len(names) == 1 else
                                        "fair_comparison.json"))
    out: dict = {"settings": vars(args), "presets": {}}
    cache = Path(args.cache_dir) if args.cache_dir else DEFAULT_CACHE_DIR
    for name in names:
        p = load_preset(name)
        budget = reference_budget(p, "robust_adaptive", args.duration, args.transient)
        print(f"{name}: budget {budget} (robust_adaptive at the preset's gains, nominal, {args.duration:g} s)",
              file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        comp, report = fair_compare(p, args.controllers.split(","), budget, args.plants, args.perturb, args.seed,
                                    cache, trials=args.trials, batch=args.batch, duration=args.duration,
                                    transient=args.transient, progress=True)
        wall = time.perf_counter() - t0
        d = comp.to_dict()
        entry = {"budget": list(budget.value), "wall_time_s": wall, "joint_names": d["joint_names"],
                 "units": d["units"], "nominal": {}, "tuning": {}}
        for c, r in report.items():
            entry["tuning"][c] = r.summary()
            entry["nominal"][c] = {k: d["controllers"][c][k] for k in ("status", "rms_error", "chattering",
                                                                        "control_effort", "message")}
        out["presets"][name] = entry
        fig = plot_pareto(report, units=d["units"])
        save_figure(fig, ROOT / "docs" / f"fair_comparison_{name}.png", dpi=110)
        write_json(args.out, out, indent=1, allow_nan=False)
        print(f"{name}: done in {wall:.0f} s", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())


def markdown(path: str | Path) -> str:
    """The tables of docs/fair_comparison.md from a JSON this script wrote."""
    data = json.loads(Path(path).read_text())
    lines = []
    for name, e in data["presets"].items():
        unit = e["units"][0]
        scale, su = (1e6, "µm") if unit == "m" else (1e3, "mrad")
        cu = "N/s" if unit == "m" else "N·m/s"
        j = e["joint_names"]
        fmt = lambda xs, k=scale, f="{:.3g}": " / ".join(f.format(x * k) for x in xs)  # noqa: E731
        lines += [f"### {name}: tuning (worst of nominal + {data['settings']['plants']} plants at "
                  f"±{data['settings']['perturb']:.0%}, {data['settings']['duration']:g} s runs)", "",
                  f"Budget: chattering ≤ {fmt(e['budget'], 1, '{:.0f}')} {cu} ({' / '.join(j)}).", "",
                  f"| controller | status | worst RMS ({su}) | worst chattering ({cu}) | achieved / budget | "
                  f"preset gains: worst RMS ({su}) | preset gains: worst chattering ({cu}) |",
                  "|---|---|---|---|---|---|---|"]
        for c, t in e["tuning"].items():
            ref = t["reference"]
            lines.append(f"| {c} | {t['status']} | {fmt(t['rms_error_worst'])} | {fmt(t['chattering_worst'], 1, '{:.0f}')}"
                         f" | {t['achieved_ratio']:.2f} | " + (f"{fmt(ref['rms_error_worst'])} | "
                                                               f"{fmt(ref['chattering_worst'], 1, '{:.0f}')} |"
                                                               if ref else "– | – |"))
        rb = e["nominal"].get("robust_adaptive", {}).get("rms_error")
        lines += ["", f"### {name}: tuned controllers on the nominal plant (the preset's duration)", "",
                  f"| controller | RMS ({su}) | RMS / robust adaptive | chattering ({cu}) | status |", "|---|---|---|---|---|"]
        for c, m in e["nominal"].items():
            ratio = " / ".join(f"{a / b:.0%}" for a, b in zip(m["rms_error"], rb)) if rb and m["rms_error"] else "–"
            lines.append(f"| {c} | {fmt(m['rms_error']) if m['rms_error'] else '–'} | {ratio} | "
                         f"{fmt(m['chattering'], 1, '{:.0f}') if m['chattering'] else '–'} | {m['status']} |")
        lines += ["", "Tuned knobs:", ""]
        for c, t in e["tuning"].items():
            knobs = ", ".join(f"{k} = {v:.3g}" if isinstance(v, float) else f"{k} = {v}"
                              for k, v in t["table"].items() if not isinstance(v, str))
            lines.append(f"- {c}: {knobs}")
        lines.append("")
    return "\n".join(lines)
