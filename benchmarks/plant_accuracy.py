"""The convergence tables of docs/plant_accuracy.md: a time-varying disturbance (order 1) and the current
loop without a transmission (position order 2), each on a block against its closed form.

    .venv/bin/python benchmarks/plant_accuracy.py      (about 10 s)
"""
from __future__ import annotations

import numpy as np

import adaptive_rb as ar
from adaptive_rb.reference import Hold
from adaptive_rb.plant.transmission import CurrentLoop

BLOCK = """<?xml version="1.0"?><robot name="block"><link name="world"/>
<joint name="x" type="prismatic"><parent link="world"/><child link="b"/><axis xyz="1 0 0"/>
<limit lower="-100" upper="100" effort="1e4" velocity="100"/></joint>
<link name="b"><inertial><mass value="2.0"/>
<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link></robot>"""
M = 2.0


class Command:
    """Open loop: u = ``value`` N at every step."""

    diagnostics: dict = {}
    n_joints = 1

    def __init__(self, value, dt):
        self.value, self.dt = value, dt

    def reset(self):
        pass

    def update(self, t, q, v, ref):
        return np.array([self.value])


def disturbance_order(robot):
    """F_d = 4 sin(2t) N, no input, 2 s at T = 10 ms, substeps 1 … 32: x = sin(2t)/2 − t."""
    plant = ar.Plant(robot, disturbance=ar.Disturbance(1, amplitude=4.0, frequency=2.0))
    rows = []
    for sub in (1, 2, 4, 8, 16, 32):
        errs = []
        for compiled in (False, True):
            res = ar.simulate(plant, Command(0.0, 1e-2), Hold([0.0]), 2.0, substeps=sub, q0=[0.0], v0=[0.0],
                              compiled=compiled)
            errs.append(np.abs(res.q[:, 0] - (np.sin(2 * res.t) / 2 - res.t)).max())
        assert errs[0] == errs[1], errs  # both loops the same
        rows.append((1e-2 / sub, errs[0]))
    return rows


def current_loop_order(robot):
    """A 10 N command step through a 50 Hz current loop, 0.2 s at h = 1 … 0.0625 ms (substeps 1)."""
    w = 2 * np.pi * 50.0
    rows = []
    for h in (1e-3, 5e-4, 2.5e-4, 1.25e-4, 6.25e-5):
        plant = ar.Plant(robot, current_loop=CurrentLoop(50.0, 1))
        res = ar.simulate(plant, Command(10.0, h), Hold([0.0]), 0.2, q0=[0.0], v0=[0.0])
        t = res.t
        x = (10 / M) * (t ** 2 / 2 - t / w + (1 - np.exp(-w * t)) / w ** 2)
        v = (10 / M) * (t - (1 - np.exp(-w * t)) / w)
        rows.append((h, np.abs(res.q[:, 0] - x).max(), np.abs(res.v[:, 0] - v).max()))
    return rows


def main():
    robot = ar.load_robot(BLOCK)
    print("time-varying disturbance, held over each plant step")
    rows = disturbance_order(robot)
    for i, (h, err) in enumerate(rows):
        order = "" if i == 0 else f"  per halving {np.log2(rows[i - 1][1] / err):.3f}"
        print(f"  h = {h * 1e3:7.4f} ms  max |dq| = {err:.3e} m{order}")
    print("current loop, no transmission")
    rows = current_loop_order(robot)
    for i, (h, eq, ev) in enumerate(rows):
        order = "" if i == 0 else f"  per halving {np.log2(rows[i - 1][1] / eq):.3f}"
        print(f"  h = {h * 1e3:7.4f} ms  max |dq| = {eq:.3e} m  max |dv| = {ev:.1e} m/s{order}")
    print(f"  h^2 F / (12 m) at 1 ms = {1e-6 * 10 / (12 * M):.3e} m")


if __name__ == "__main__":
    main()
