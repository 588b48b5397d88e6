"""The exported C update against the Python fused kernel, in the same process, at n = 7.

``python benchmarks/export_c.py`` prints one JSON object: the time of one
``robust_adaptive_update`` of the Panda's robust adaptive law (the C exported by
``adaptive-rb export panda --controller robust_adaptive``, compiled with ``cc -O2 -std=c99``,
timed by a C loop over a logged run's 500 inputs), the Python controller's ``update`` (the
numba fused kernel behind it) and the bare kernel call on the same inputs, and the machine's
load average. Target: the C update ≤ 1 µs.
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
#include "robust_adaptive.h"
#include "inputs.h"

int main(void)
{
    robust_adaptive_params p;
    robust_adaptive_state s;
    double u[ROBUST_ADAPTIVE_N], sink = 0.0, best = 1e30;
    int rep, k, j;
    robust_adaptive_init(&p);
    for (rep = 0; rep < REPEATS; ++rep) {
        struct timespec a, b;
        robust_adaptive_reset(&p, &s);
        clock_gettime(CLOCK_MONOTONIC, &a);
        for (k = 0; k < STEPS; ++k) {
            robust_adaptive_update(&p, &s, T[k], Q[k], V[k], QD[k], VD[k], AD[k], u);
            for (j = 0; j < ROBUST_ADAPTIVE_N; ++j) sink += u[j];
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
    return f"static const double {name}[STEPS][ROBUST_ADAPTIVE_N] = {{\n{rows}\n}};\n"


def benchmark_export_c(repeats: int = 200) -> dict:
    """Timings (µs per update) of the exported C and the Python fused kernel on the Panda's robust adaptive law."""
    import numpy as np

    from adaptive_rb.controllers import _fused
    from adaptive_rb.export import export_c, write_export
    from adaptive_rb.presets import load_preset
    from adaptive_rb.reference import Reference

    # the exported law: the model's feed-forward G(q_d) needs Pinocchio at run time and is not exported
    preset = load_preset("panda").with_overrides({"controllers.robust_adaptive.feedforward": "none"})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = preset.simulate("robust_adaptive", duration=0.5, progress=False)
    ctrl = preset.build_controller("robust_adaptive")
    steps = res.n_steps
    with tempfile.TemporaryDirectory() as tmp:
        write_export(export_c(ctrl, prefix="robust_adaptive"), tmp)
        inputs = (f"#define STEPS {steps}\n#define REPEATS {repeats}\n"
                  f"static const double T[STEPS] = {{{', '.join(repr(float(t)) for t in res.t)}}};\n"
                  + "".join(_c_rows(n, a) for n, a in (("Q", res.q_meas), ("V", res.v_meas), ("QD", res.q_d),
                                                       ("VD", res.v_d), ("AD", res.a_d))))
        Path(tmp, "inputs.h").write_text(inputs)
        Path(tmp, "bench.c").write_text(_BENCH_C)
        exe = Path(tmp, "bench")
        subprocess.run(["cc", "-O2", "-std=c99", "-o", str(exe), str(Path(tmp, "bench.c")),
                        str(Path(tmp, "robust_adaptive.c")), "-lm"], check=True, capture_output=True)
        c_ns = float(subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split()[0])

    refs = [Reference(res.q_d[k], res.v_d[k], res.a_d[k]) for k in range(steps)]
    qs, vs = [np.ascontiguousarray(a) for a in res.q_meas], [np.ascontiguousarray(a) for a in res.v_meas]
    ctrl.reset()
    ctrl.update(res.t[0], qs[0], vs[0], refs[0])  # compile / warm up

    def python_update():
        ctrl.reset()
        t0 = time.perf_counter()
        for k in range(steps):
            ctrl.update(res.t[k], qs[k], vs[k], refs[k])
        return (time.perf_counter() - t0) / steps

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

    py_us = min(python_update() for _ in range(20)) * 1e6
    kernel_us = min(kernel_only() for _ in range(20)) * 1e6
    return {"n_joints": 7, "controller": "robust_adaptive", "c_update_us": round(c_ns / 1e3, 4),
            "python_update_us": round(py_us, 3), "python_fused_kernel_call_us": round(kernel_us, 3),
            "speedup_vs_python_update": round(py_us / (c_ns / 1e3), 1), "target_us": TARGET_US,
            "meets_target": c_ns / 1e3 <= TARGET_US, "cflags": "-O2 -std=c99", "loadavg_1min": os.getloadavg()[0],
            "cpus": os.cpu_count()}


if __name__ == "__main__":
    print(json.dumps(benchmark_export_c(), indent=2))
