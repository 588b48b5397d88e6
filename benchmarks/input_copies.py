"""What the copies handed to a user controller cost: the same PD law in the compiled loop, once as a
controller of its own module (fresh copies of q, v and the reference each step) and once marked as
adaptive_rb's (the log's rows, :func:`adaptive_rb.simulate.shares_inputs`).

``python benchmarks/input_copies.py [--duration 10] [--repeats 5]`` prints µs per control step of
each, the fastest and the median of the repeats, on the two-link arm preset.
"""
from __future__ import annotations

import argparse
import time

import numpy as np


class UserPD:
    """A user controller: PD on the reference."""

    def __init__(self, n_joints: int, dt: float):
        self.n_joints, self.dt, self.diagnostics = n_joints, dt, {}

    def reset(self) -> None:
        pass

    def update(self, t, q, v, ref):
        return -400.0 * (q - ref.q) - 40.0 * (v - ref.v)


class SharedPD(UserPD):
    """The same law, declared as adaptive_rb's own so that it gets the log's rows."""

    def update(self, t, q, v, ref):
        return -400.0 * (q - ref.q) - 40.0 * (v - ref.v)


SharedPD.__module__ = SharedPD.update.__module__ = "adaptive_rb.benchmark"


def benchmark_input_copies(duration: float = 10.0, repeats: int = 5) -> dict:
    """µs per step of the two controllers: ``{"copies": (min, median), "shared": (min, median)}``."""
    from adaptive_rb.presets import load_preset
    from adaptive_rb.simulate import shares_inputs, simulate

    p = load_preset("two_link_arm")
    plant, ref = p.build_plant(), p.build_reference()
    assert not shares_inputs(UserPD(2, 1e-3)) and shares_inputs(SharedPD(2, 1e-3))
    simulate(plant, UserPD(2, 1e-3), ref, 0.5)  # compile or load the kernels
    times: dict[str, list[float]] = {"copies": [], "shared": []}
    for _ in range(repeats):  # interleaved, so that a change of the machine's load hits both
        for name, cls in (("copies", UserPD), ("shared", SharedPD)):
            t0 = time.perf_counter()
            res = simulate(plant, cls(2, 1e-3), ref, duration)
            times[name].append((time.perf_counter() - t0) / res.n_steps * 1e6)
    return {k: (min(v), float(np.median(v))) for k, v in times.items()}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    for name, (best, median) in benchmark_input_copies(args.duration, args.repeats).items():
        print(f"{name:<7} min {best:7.2f} µs/step, median {median:7.2f} µs/step")
