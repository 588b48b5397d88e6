"""The exported C update against the Python fused kernel, in the same process, at n = 7.

``python benchmarks/export_c.py`` prints one JSON object: the time of one
``robust_adaptive_update`` of the Panda's robust adaptive law (the C exported by
``adaptive-rb export panda --controller robust_adaptive``, compiled with ``cc -O2 -std=c99``,
timed by a C loop over a logged run's 500 inputs), the Python controller's ``update`` (the
numba fused kernel behind it) and the bare kernel call on the same inputs, and the machine's
load average. Target: the C update ≤ 1 µs. ``"others"`` holds the same C and Python ``update``
timings of the Panda's ``adrc`` and ``eso_compensated`` (the observer-based laws; their Python
update is numpy, no fused kernel).
"""
from __future__ import annotations

import json
import os
import subprocess
import tempfile
import time
import warnings
from pathlib import Path

TARGET_US = 1.0

_BENCH_C = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "ctl.h"
#include "inputs.h"

int main(void)
{
    ctl_params p;
    ctl_state s;
    double u[CTL_N], sink = 0.0, best = 1e30;
    int rep, k, j;
    ctl_init(&p);
    for (rep = 0; rep < REPEATS; ++rep) {
        struct timespec a, b;
        ctl_reset(&p, &s);
        clock_gettime(CLOCK_MONOTONIC, &a);
        for (k = 0; k < STEPS; ++k) {
            ctl_update(&p, &s, T[k], Q[k], V[k], QD[k], VD[k], AD[k], u);
            for (j = 0; j < CTL_N; ++j) sink += u[j];
        }
        clock_gettime(CLOCK_MONOTONIC, &b);
        double ns = ((b.tv_sec - a.tv_sec) * 1e9 + (b.tv_nsec - a.tv_nsec)) / STEPS;
        if (ns < best) best = ns;
    }
    printf("%.3f %.17g\n", best, sink);
    return 0;
}
"""


def _c_rows(name: str, a) -> str:
    rows = ",\n".join("{" + ", ".join(repr(float(x)) for x in row) + "}" for row in a)
    return f"static const double {name}[STEPS][CTL_N] = {{\n{rows}\n}};\n"


def _c_update_ns(ctrl, res, repeats: int) -> float:
    """ns per exported ``update`` of ``ctrl`` (best of ``repeats`` C loops over the logged run ``res``'s inputs)."""
    from adaptive_rb.export import export_c, write_export

    with tempfile.TemporaryDirectory() as tmp:
        write_export(export_c(ctrl, prefix="ctl"), tmp)
        inputs = (f"#define STEPS {res.n_steps}\n#define REPEATS {repeats}\n"
                  f"static const double T[STEPS] = {{{', '.join(repr(float(t)) for t in res.t)}}};\n"
                  + "".join(_c_rows(n, a) for n, a in (("Q", res.q_meas), ("V", res.v_meas), ("QD", res.q_d),
                                                       ("VD", res.v_d), ("AD", res.a_d))))
        Path(tmp, "inputs.h").write_text(inputs)
        Path(tmp, "bench.c").write_text(_BENCH_C)
        exe = Path(tmp, "bench")
        subprocess.run(["cc", "-O2", "-std=c99", "-o", str(exe), str(Path(tmp, "bench.c")),
                        str(Path(tmp, "ctl.c")), "-lm"], check=True, capture_output=True)
        return float(subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split()[0])


def _python_update_us(ctrl, res, refs, qs, vs) -> float:
    """µs per Python ``update`` (best of 20 passes over the logged run)."""
    ctrl.reset()
    ctrl.update(res.t[0], qs[0], vs[0], refs[0])  # compile / warm up

    def one_pass():
        ctrl.reset()
        t0 = time.perf_counter()
        for k in range(res.n_steps):
            ctrl.update(res.t[k], qs[k], vs[k], refs[k])
        return (time.perf_counter() - t0) / res.n_steps

    return min(one_pass() for _ in range(20)) * 1e6


def benchmark_export_c(repeats: int = 200) -> dict:
    """Timings (µs per update) of the exported C and the Python fused kernel on the Panda's robust adaptive law,
    and of the exported C and the Python update of its ADRC and eso_compensated."""
    import numpy as np

    from adaptive_rb.controllers import _fused
    from adaptive_rb.presets import load_preset
    from adaptive_rb.reference import Reference

    # the exported law: the model's feed-forward G(q_d) needs Pinocchio at run time and is not exported
    preset = load_preset("panda").with_overrides({"controllers.robust_adaptive.feedforward": "none"})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = preset.simulate("robust_adaptive", duration=0.5, progress=False)
    ctrl = preset.build_controller("robust_adaptive")
    steps = res.n_steps
    c_ns = _c_update_ns(ctrl, res, repeats)

    refs = [Reference(res.q_d[k], res.v_d[k], res.a_d[k]) for k in range(steps)]
    qs, vs = [np.ascontiguousarray(a) for a in res.q_meas], [np.ascontiguousarray(a) for a in res.v_meas]
    py_us = _python_update_us(ctrl, res, refs, qs, vs)

    P, flags, span = ctrl._P, ctrl._flags, ctrl._span
    est = ctrl._est.copy()
    count = np.zeros(7, dtype=np.int64)
    ff = np.zeros(7)  # the model's feed-forward row of the kernel: none, as exported
    out, est_new, count_new = np.empty((_fused.N_SIG, 7)), np.empty_like(est), np.empty_like(count)

    def kernel_only():
        t0 = time.perf_counter()
        for k in range(steps):
            r = refs[k]
            _fused.run_row(res.t[k], ctrl.dt, qs[k], vs[k], r.q, r.v, r.a, ff, P, flags, span, est, count, out, est_new,
                           count_new)
        return (time.perf_counter() - t0) / steps

    kernel_us = min(kernel_only() for _ in range(20)) * 1e6
    others = {}
    for name in ("adrc", "eso_compensated"):  # on the same logged inputs
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            other = preset.build_controller(name)
        o_ns = _c_update_ns(other, res, repeats)
        o_py = _python_update_us(other, res, refs, qs, vs)
        others[name] = {"c_update_us": round(o_ns / 1e3, 4), "python_update_us": round(o_py, 3),
                        "speedup_vs_python_update": round(o_py / (o_ns / 1e3), 1)}
    return {"n_joints": 7, "controller": "robust_adaptive", "c_update_us": round(c_ns / 1e3, 4),
            "python_update_us": round(py_us, 3), "python_fused_kernel_call_us": round(kernel_us, 3),
            "speedup_vs_python_update": round(py_us / (c_ns / 1e3), 1), "target_us": TARGET_US,
            "meets_target": c_ns / 1e3 <= TARGET_US, "others": others, "cflags": "-O2 -std=c99",
            "loadavg_1min": os.getloadavg()[0], "cpus": os.cpu_count()}


if __name__ == "__main__":
    print(json.dumps(benchmark_export_c(), indent=2))
