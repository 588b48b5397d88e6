"""ADRC, eso_compensated and eso_compensated with the funnel term, at the presets' tables, on the study's held-out set.

The held-out plants and references of ``benchmarks/fair_comparison.py`` (4 plants drawn with seed 1000, p = 0.4,
v_s x 2.5^U[-1, 1]; the preset's reference, a trapezoid with dwells and a faster sine), run by
:func:`adaptive_rb.tuning.heldout.evaluate_held_out`; untuned: each controller's ``[controllers.NAME]`` table of
the preset (eso_compensated's, with ``terms`` adding ``"funnel"`` for the third). Prints one line per
controller and reference (worst joint, m or rad) and writes ``benchmarks/heldout_compositions.json``.

    .venv/bin/python benchmarks/heldout_compositions.py
"""
import copy
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fair_comparison import HELD_OUT
from adaptive_rb.presets import load_preset
from adaptive_rb.tuning.heldout import HeldOut, evaluate_held_out
FUNNEL = {"terms": ["friction", "deadzone", "stribeck", "funnel"]}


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


def main() -> None:
    out = {}
    for name in ("xy_table", "two_link_arm"):
        p = load_preset(name)
        held = HeldOut(HELD_OUT[name], plants=4, perturb=0.4, seed=1000, stribeck_range=2.5, duration=20.0,
                       transient=2.0, reversals=3)
        t0 = time.perf_counter()
        base = flat_table(p, "eso_compensated")
        a = evaluate_held_out(p, {"adrc": flat_table(p, "adrc"), "eso_compensated": base}, held)
        b = evaluate_held_out(p, {"eso_compensated": {**base, **FUNNEL}}, held)
        res = {}
        for r in (a, b):
            for c, d in r["controllers"].items():
                for lab, v in d.items():
                    if "rms_nominal" not in v:
                        raise SystemExit(f"{name} {c} {lab}: {v}")
        for tag, r, c in (("adrc", a, "adrc"), ("eso", a, "eso_compensated"), ("eso+funnel", b, "eso_compensated")):
            res[tag] = {lab: {"nominal": max(v["rms_nominal"]), "worst": max(v["rms_worst"]),
                              "chat": max(v["chattering_worst"]), "degraded": v["degraded"]}
                        for lab, v in r["controllers"][c].items()}
        out[name] = res
        print(name, f"{time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
        for tag, d in res.items():
            for lab, v in d.items():
                print(f"{name:13s} {tag:11s} {lab:10s} nominal {v['nominal']:.3e} worst {v['worst']:.3e} "
                      f"chat {v['chat']:.3g} degraded {len(v['degraded'])}")
    json.dump(out, open(Path(__file__).resolve().parent / "heldout_compositions.json", "w"), indent=1, default=str)


if __name__ == "__main__":
    main()
