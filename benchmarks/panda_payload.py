"""The panda_payload comparison: six controllers on the Panda with an unmodelled 2 kg payload.

    python benchmarks/panda_payload.py [--duration 30] [--json benchmarks/panda_payload.json]
                                       [--plot docs/panda_payload_compare.png]

Runs every controller of ``robots/panda_payload.toml`` at its preset gains (the model-scaled
defaults of one budget), adaptive and robust_adaptive also at ``robots/panda.toml``'s hand-tuned
SI gains (unless --no-variants), and writes per controller the RMS error per joint after the preset's
transient, the worst joint, the chattering (total variation of u per second), and for the
Slotine–Li laws the estimate of the last body's parameters: the payload estimate θ̂_7 − θ_7,nominal
against the true payload (mass, centre of mass, inertia), and the mass estimate over time.
"""
from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from adaptive_rb._atomic import write_json  # noqa: E402
from adaptive_rb.metrics import chattering, rms_error  # noqa: E402
from adaptive_rb.payload import payload_parameters  # noqa: E402
from adaptive_rb.presets import load_preset  # noqa: E402
from adaptive_rb.regressor import inertial_parameters  # noqa: E402
from adaptive_rb.simulate import SimulationDiverged  # noqa: E402

CONTROLLERS = ("pd", "pid", "adaptive", "robust_adaptive", "passivity_adaptive", "passivity_robust_adaptive")
VARIANTS = ("adaptive", "robust_adaptive")


def update_time(preset, repeat: int = 15, number: int = 2000) -> dict:
    """Update time of passivity_robust_adaptive at n = 7 (µs): the minimum over ``repeat`` runs of ``number``
    updates (the minimum, not the median: on a shared machine the others' load only adds), and its parts."""
    import timeit

    import pinocchio as pin

    from adaptive_rb.controllers._inputs import read_inputs
    from adaptive_rb.regressor import _workspace

    plant = preset.build_plant()
    ctrl = preset.build_controller("passivity_robust_adaptive", plant=plant)
    r = preset.build_reference()(0.3)
    q, v = r.q + 1e-3, r.v + 1e-2
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ctrl.update(0.0, q, v, r)

    def best(f, n=number):
        return 1e6 * min(timeit.repeat(f, number=n, repeat=repeat)) / n

    ws = _workspace(ctrl.robot)
    z = np.zeros(7)
    out = {"update_us": best(lambda: ctrl.update(0.3, q, v, r)),
           "regressor_calls_us": best(lambda: (pin.computeJointTorqueRegressor(ws.model, ws.data, q, v, z),
                                               pin.computeJointTorqueRegressor(ws.model_0, ws.data_0, q, v, z))),
           "read_inputs_us": best(lambda: read_inputs("x", 7, (7,), 0.3, q, v, r))}
    ctrl.fused = False
    out["update_terms_us"] = best(lambda: ctrl.update(0.3, q, v, r), number // 10)
    out["statistic"] = f"min over {repeat} repeats"
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=None, help="s (default: the preset's, 30)")
    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    ap.add_argument("--no-variants", action="store_true", help="skip the panda.toml-gain variants")
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "panda_payload.json"))
    ap.add_argument("--plot", default=str(ROOT / "docs" / "panda_payload_compare.png"))
    args = ap.parse_args(argv)
    preset = load_preset("panda_payload")
    robot = preset.build_robot()
    pay = preset.section("plant", "payload")
    true_payload, body = payload_parameters(robot, **pay)
    nominal = inertial_parameters(robot).reshape(-1, 10)[body]
    transient = preset.simulation["transient"]
    out = {"preset": "panda_payload", "duration": args.duration or preset.simulation["duration"],
           "transient": transient, "payload_true": {"mass": pay["mass"], "parameters": true_payload.tolist(),
                                                    "body": robot.joint_names[body]}, "controllers": {}}
    series = {}
    runs = [(name, name, {}) for name in args.controllers.split(",")]
    if not args.no_variants:  # the sliding laws also at the Panda preset's hand-tuned SI gains
        panda = load_preset("panda")
        runs += [(f"{name} (panda.toml gains)", name, panda.gains(name)) for name in VARIANTS]
    for name, controller, gains in runs:
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            try:
                res = preset.simulate(controller, duration=args.duration, progress=False, **gains)
            except SimulationDiverged as exc:
                out["controllers"][name] = {"diverged": str(exc)}
                print(f"{name:28s} diverged: {exc}", file=sys.stderr)
                continue
        rms = rms_error(res, transient)
        ch = chattering(res, transient)
        row = {"rms": rms.tolist(), "worst_rms": float(rms.max()), "worst_joint": int(np.argmax(rms)),
               "chattering": ch.tolist(), "chattering_max": float(ch.max()), "chattering_sum": float(ch.sum()),
               "wall_s": time.perf_counter() - t0}
        if "parameter_estimate" in res.diagnostics:
            est = np.asarray(res.diagnostics["parameter_estimate"])[:, body]
            payload_hat = est[-1] - nominal
            row["payload_estimate"] = payload_hat.tolist()
            row["payload_error"] = (payload_hat - true_payload).tolist()
            row["payload_mass_estimate"] = float(payload_hat[0])
            row["payload_mass_error_percent"] = float(100 * (payload_hat[0] - pay["mass"]) / pay["mass"])
            com_hat = payload_hat[1:4] / payload_hat[0]
            row["payload_com_estimate"] = com_hat.tolist()
            series[name] = (res.t, est[:, 0] - nominal[0])
        row["controller"], row["gains"] = controller, "panda.toml" if gains else "model-scaled (panda_payload.toml)"
        out["controllers"][name] = row
        extra = f", payload mass {row['payload_mass_estimate']:.3f} kg" if "payload_estimate" in row else ""
        print(f"{name:40s} worst RMS {1e3 * row['worst_rms']:8.4f} mrad (joint {row['worst_joint'] + 1}), "
              f"chattering max {row['chattering_max']:8.1f} N·m/s{extra}  [{row['wall_s']:.0f} s]", file=sys.stderr)
    out["update_time"] = update_time(preset)
    t = out["update_time"]
    print(f"passivity_robust_adaptive update at n = 7: {t['update_us']:.1f} µs (of which the two regressor calls "
          f"{t['regressor_calls_us']:.1f} µs, input checks {t['read_inputs_us']:.1f} µs); terms path "
          f"{t['update_terms_us']:.1f} µs", file=sys.stderr)
    write_json(args.json, out, indent=1)
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 3.8))
        names = [k for k in out["controllers"] if "worst_rms" in out["controllers"][k]]
        worst = [1e3 * out["controllers"][k]["worst_rms"] for k in names]
        ax1.barh(names, worst, color=["#999" if not k.startswith("passivity") else "#c33" for k in names])
        ax1.set_xscale("log")
        ax1.set_xlabel("worst-joint RMS error (mrad, log)")
        ax1.invert_yaxis()
        for k, (t, m) in series.items():
            ax2.plot(t, m, label=k)
        ax2.axhline(pay["mass"], color="k", ls="--", lw=1, label="true payload")
        ax2.axhspan(0.9 * pay["mass"], 1.1 * pay["mass"], color="k", alpha=0.08)
        ax2.set_xlabel("t (s)")
        ax2.set_ylabel("payload mass estimate (kg)")
        ax2.legend(fontsize=8)
        fig.suptitle("panda_payload: Panda + unmodelled 2 kg payload, servo nonlinearities of the Panda preset")
        fig.tight_layout()
        from adaptive_rb.plots import save_figure
        save_figure(fig, args.plot)
        plt.close(fig)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
