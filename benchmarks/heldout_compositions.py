"""ADRC and eso_compensated's compositions on the study's held-out set: at the presets' tables, and at the tuned ADRC's
bandwidths of ``docs/fair_comparison_*.json``.

The held-out plants and references of ``benchmarks/fair_comparison.py`` (4 plants drawn with seed 1000, p = 0.4,
v_s x 2.5^U[-1, 1]; the preset's reference, a trapezoid with dwells and a faster sine), run by
:func:`adaptive_rb.tuning.heldout.evaluate_held_out` (each controller built by the one builder,
``Preset.build_controller``, i.e. ``make_controller(NAME, n, dt, robot=..., plant_truth=..., reference=..., **table)``).

``defaults``: untuned, each controller's ``[controllers.NAME]`` table of the preset (eso_compensated's, with ``terms``
adding ``"funnel"`` for the third). ``tuned``: the fair study's tuned ADRC (``presets.NAME.tuning.adrc.table``) against
the composition at the same bandwidths (the preset's datasheet table plus ADRC's ω_c, ω_o): the default terms, the
observer-velocity Stribeck term sized for v_s and for v_s/2, the default terms plus ``funnel``, and the tuner's own
``eso_compensated`` table; on the held-out plants and on the nominal plant with v_s halved (``vs_halved``). Prints
one line per controller and reference (worst joint, m or rad) and writes ``benchmarks/heldout_compositions.json``
(the part not run is kept from the file).

    .venv/bin/python benchmarks/heldout_compositions.py [--part defaults|tuned|all] [--presets xy_table,two_link_arm]
"""
import argparse
import copy
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from fair_comparison import HELD_OUT, TARGETS
from adaptive_rb.presets import load_preset
from adaptive_rb.tuning.heldout import HeldOut, evaluate_held_out
FUNNEL = {"terms": ["friction", "deadzone", "stribeck", "funnel"]}
OBSERVER = {"terms": ["friction", "deadzone", "stribeck_observer"]}
OUT = HERE / "heldout_compositions.json"


def flat_table(preset, name: str) -> dict:
    """The preset's ``[controllers.NAME]`` table as the gain keywords a tuned table holds (``friction.initial``
    -> ``friction_initial``)."""
    out = {}
    for k, v in copy.deepcopy(preset.data["controllers"].get(name, {})).items():
        if isinstance(v, dict):
            out.update({f"{k}_{k2}": v2 for k2, v2 in v.items()})
        else:
            out[k] = v
    return out


def held_out(name: str, plants: int = 4) -> HeldOut:
    return HeldOut(HELD_OUT[name], plants=plants, perturb=0.4, seed=1000, stribeck_range=2.5, duration=20.0,
                   transient=2.0, reversals=3)


def summary(result: dict, controller: str) -> dict:
    """Per reference: worst joint of the nominal and the worst perturbed plant, chattering (TV/s, and RMS of u
    above 0.05/T) per joint at its worst plant, and the degraded runs."""
    out = {}
    for lab, v in result["controllers"][controller].items():
        if "rms_nominal" not in v:
            raise SystemExit(f"{controller} {lab}: {v}")
        out[lab] = {"nominal": max(v["rms_nominal"]), "worst": max(v["rms_worst"]), "worst_plant": v["worst_plant"],
                    "chat": v["chattering_worst"], "spectral": v["chattering_spectral_worst"],
                    "degraded": v["degraded"]}
    return out


def defaults(name: str) -> dict:
    p = load_preset(name)
    held = held_out(name)
    base = flat_table(p, "eso_compensated")
    a = evaluate_held_out(p, {"adrc": flat_table(p, "adrc"), "eso_compensated": base}, held)
    b = evaluate_held_out(p, {"eso_compensated": {**base, **FUNNEL}}, held)
    res = {"adrc": summary(a, "adrc"), "eso": summary(a, "eso_compensated"), "eso+funnel": summary(b, "eso_compensated")}
    res["plants"] = a["plants"]
    return res


def tuned(name: str) -> dict:
    p = load_preset(name)
    study = json.loads((HERE.parent / "docs" / f"fair_comparison_{name}.json").read_text())["presets"][name]["tuning"]
    adrc = study["adrc"]["table"]
    bw = {k: adrc[k] for k in ("control_bandwidth", "observer_bandwidth")}
    base = {**flat_table(p, "eso_compensated"), **bw}
    vs = base["stribeck_velocity"]
    tables = {"adrc": dict(adrc), "stribeck": base, "stribeck_observer": {**base, **OBSERVER},
              "stribeck_observer_vs/2": {**base, **OBSERVER, "friction_stribeck_min": 0.5 * vs},
              "stribeck+funnel": {**base, **FUNNEL}, "tuned_eso": dict(study["eso_compensated"]["table"])}
    fr = p.data["plant"]["friction"]["stribeck_velocity"]
    halved = p.with_overrides({"plant.friction.stribeck_velocity": [0.5 * x for x in fr]})
    out = {"bandwidths": bw, "tables": tables}
    for label, preset, plants in (("held_out", p, 4), ("vs_halved", halved, 0)):
        rows = {}
        for tag, table in tables.items():  # one controller name per evaluation: every table is eso_compensated's
            ctrl = "adrc" if tag == "adrc" else "eso_compensated"
            rows[tag] = summary(evaluate_held_out(preset, {ctrl: table}, held_out(name, plants)), ctrl)
        out[label] = rows
    out["targets"] = [list(t) for t in TARGETS[name]]
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", choices=("defaults", "tuned", "all"), default="all")
    ap.add_argument("--presets", default="xy_table,two_link_arm")
    args = ap.parse_args(argv)
    out = json.loads(OUT.read_text()) if OUT.exists() else {}
    out = {k: v for k, v in out.items() if k in ("defaults", "tuned")}  # an older file: one part, keyed by preset
    parts = ("defaults", "tuned") if args.part == "all" else (args.part,)
    for part in parts:
        for name in args.presets.split(","):
            t0 = time.perf_counter()
            res = (defaults if part == "defaults" else tuned)(name)
            out.setdefault(part, {})[name] = res
            print(f"{part} {name} {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
            groups = {"": res} if part == "defaults" else {k: res[k] for k in ("held_out", "vs_halved")}
            for group, rows in groups.items():
                for tag, d in rows.items():
                    if tag == "plants":
                        continue
                    for lab, v in d.items():
                        print(f"{name:13s} {group:9s} {tag:23s} {lab:10s} nominal {v['nominal']:.4g} worst "
                              f"{v['worst']:.4g} (plant {v['worst_plant']}) chat {[round(c) for c in v['chat']]} "
                              f"degraded {len(v['degraded'])}")
            OUT.write_text(json.dumps(out, indent=1, default=str))


if __name__ == "__main__":
    main()
