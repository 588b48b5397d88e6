"""Where the microseconds of one single-run Euler step go, beside the lean bare Pinocchio loop.

    python benchmarks/step_profile.py [PRESET ...] [--steps N] [--repeat R]

For each preset (default: xy_table and panda), in one process and interleaved rounds (median of
``--repeat``): the closed loop of :func:`adaptive_rb.simulate.simulate` with the robust adaptive
controller, semi-implicit Euler and logging on (the compiled loop), and the lean bare loop of
``benchmarks/run.py`` (``pin.aba`` + Euler + an inline PD on a precomputed reference). Then the parts
of the closed-loop step, each timed alone in a loop of the same calls with the inputs of a real step:

* ``pin.aba`` (one call, the plant's model and data);
* the controller's ``update(t, q, v, ref)`` (its compiled law and the Python around it);
* the diagnostics logger (the controller's packed signals copied into the log's row);
* the loop's Python per step (the reference row as a ``Reference``, the checks on u);
* the rest, by difference: the two compiled plant kernels (``step_start``: actuation, friction, the
  held-joint test; ``euler_finish``: integration, divergence test, the next sensing, the log's rows)
  and their calls.

``bound`` is the lean loop's step over (aba + update): the ratio the closed loop would reach if
everything else cost nothing.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def _per_call(fn, number: int) -> float:
    t0 = time.perf_counter()
    for _ in range(number):
        fn()
    return (time.perf_counter() - t0) / number


def profile(name: str, steps: int = 2000, repeat: int = 5) -> dict:
    """The figures of one preset, µs a step (medians over ``repeat`` interleaved rounds)."""
    import pinocchio as pin

    from adaptive_rb.presets import load_preset
    from adaptive_rb.reference import Reference
    from run import lean_loop, pd_gains, reference_arrays
    from adaptive_rb.simulate import simulate

    preset = load_preset(name)
    dt = float(preset.simulation["control_dt"])
    plant, robot, ref = preset.build_plant(), preset.build_robot(), preset.build_reference()
    kp, kd = pd_gains(preset, robot.nv)
    q_ref, v_ref = reference_arrays(ref, steps, dt)
    ctrl = preset.build_controller("robust_adaptive", plant=plant)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = simulate(plant, ctrl, ref, steps * dt, integrator="euler", progress=False)  # warm-up, and states
    k = steps // 2
    q, v, tau = res.q[k].copy(), res.v[k].copy(), res.tau[k].copy()
    qm, vm = res.q_meas[k].copy(), res.v_meas[k].copy()
    r = Reference(res.q_d[k].copy(), res.v_d[k].copy(), res.a_d[k].copy())
    model, data = plant.robot.model, plant.robot.data
    packed = ctrl.diagnostics_packed
    rows = [np.empty_like(np.asarray(a)) for a in packed()]
    f8 = np.dtype(np.float64)
    new = tuple.__new__

    def logger():
        for buf, a in zip(rows, packed()):
            buf[...] = a

    def glue():
        ref_k = new(Reference, (r.q, r.v, r.a))
        u = ref_k.q
        if type(u) is not np.ndarray or u.dtype != f8 or not u.flags.c_contiguous:
            raise AssertionError
        if u.shape != (robot.nv,):
            raise AssertionError

    parts = {"closed": [], "lean": [], "aba": [], "update": [], "logger": [], "glue": []}
    for _ in range(repeat):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            c = preset.build_controller("robust_adaptive", plant=plant)
            t0 = time.perf_counter()
            simulate(plant, c, ref, steps * dt, integrator="euler", progress=False)
            parts["closed"].append((time.perf_counter() - t0) / steps)
        parts["lean"].append(lean_loop(robot, q_ref, v_ref, dt, "euler", kp, kd) / steps)
        parts["aba"].append(_per_call(lambda: pin.aba(model, data, q, v, tau), steps))
        parts["update"].append(_per_call(lambda: ctrl.update(k * dt, qm, vm, r), steps))
        parts["logger"].append(_per_call(logger, steps))
        parts["glue"].append(_per_call(glue, steps))
    us = {key: 1e6 * float(np.median(vals)) for key, vals in parts.items()}
    us["rest"] = us["closed"] - us["aba"] - us["update"] - us["logger"] - us["glue"]
    return {"preset": name, "n": robot.nv, "steps": steps, "repeat": repeat, "us": us,
            "ratio": us["lean"] / us["closed"], "bound": us["lean"] / (us["aba"] + us["update"]),
            "load": os.getloadavg()[0]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("presets", nargs="*", default=["xy_table", "panda"])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    print("µs a step, Euler, robust adaptive, logging on (medians of interleaved rounds)")
    print(f"{'preset':<14}{'n':>3}{'closed':>9}{'lean':>8}{'aba':>8}{'update':>8}{'logger':>8}{'glue':>7}"
          f"{'rest':>7}{'ratio':>7}{'bound':>7}{'load':>6}")
    for name in args.presets:
        p = profile(name, args.steps, args.repeat)
        u = p["us"]
        print(f"{name:<14}{p['n']:>3}{u['closed']:>9.2f}{u['lean']:>8.2f}{u['aba']:>8.2f}{u['update']:>8.2f}"
              f"{u['logger']:>8.2f}{u['glue']:>7.2f}{u['rest']:>7.2f}{p['ratio']:>7.2f}{p['bound']:>7.2f}"
              f"{p['load']:>6.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
