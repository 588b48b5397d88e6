"""adaptive_rb benchmarks: controller latency, closed-loop throughput, growth with n.

    python benchmarks/run.py [--quick] [--json FILE] [--only SECTION ...]

Prints one table per section and writes everything, with the machine, to
``benchmarks/results.json`` (or FILE). Timings are wall-clock medians over
repeats; the closed-loop figures are reported beside baselines timed in the
same process (interleaved rounds), so the ratios hold up on a loaded machine
better than the absolute numbers do:

* the lean bare loop (:func:`lean_loop`): ``pin.aba`` + the integrator + an
  inline PD law on a precomputed reference array, nothing else per step;
* MuJoCo's Python ``mj_step`` loop with the same PD on the same robot
  (``benchmarks/mujoco_peer.py``; skipped with a note without ``mujoco``,
  ``pip install 'adaptive_rb[bench]'``), checked to be the same system;
* the earlier bare loop (:func:`bare_loop`, evaluates the Python reference
  every step), kept with its earlier targets;
* for batches, ``pin.abaInParallel`` alone on the same B (``batched.aba_limit``).

Targets: a single run at least 0.6x (Euler) and 0.8x (RK4) the lean loop on
every preset, logging on; the Panda batch at B = 1000 at least 0.8x the
abaInParallel limit; the 1000-run XY-table study with the preset's RK4 < 60 s.

Sections are plain functions ``section(cfg) -> dict`` listed in ``SECTIONS``;
add one with ``@section("name")``. A section returns
``{"title": str, "columns": [str, ...], "rows": [[...], ...], **extra}``
(``extra`` goes to the JSON only, e.g. fitted exponents or notes).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
import timeit
import warnings
from pathlib import Path
from typing import Callable

import numpy as np

HERE = Path(__file__).resolve().parent
SECTIONS: list[tuple[str, Callable[[dict], dict]]] = []


def section(name: str):
    """Register ``fn(cfg) -> dict`` as a benchmark section (run in registration order)."""
    def deco(fn):
        SECTIONS.append((name, fn))
        return fn
    return deco


# ------------------------------------------------------------------ helpers
def machine() -> dict:
    import numpy
    import pinocchio

    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        cpu = platform.processor() or "unknown"
    info = {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "numpy": numpy.__version__, "pinocchio": pinocchio.__version__, "platform": platform.platform()}
    try:
        import numba
        info["numba"] = numba.__version__
    except ImportError:
        info["numba"] = None
    try:
        info["load_average"] = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        pass
    return info


def per_call(fn: Callable[[], object], number: int, repeat: int) -> dict:
    """timeit-style: ``repeat`` timings of ``number`` calls; median and IQR of the per-call time, µs."""
    fn()
    times = np.array(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6
    q1, med, q3 = np.percentile(times, [25, 50, 75])
    return {"median_us": float(med), "iqr_us": float(q3 - q1), "min_us": float(times.min())}


def chain_setup(n: int, tmp: Path):
    """A geared n-link planar chain (links 5 cm, 0.1 kg, armature 1 kg·m²) with stick–slip and a deadzone.

    Armature-dominated, as geared joints are, so that decentralised gains track at every n
    (with light joints a 100-link chain under per-joint gains diverges, and a diverging run's
    cost per step is not the one to fit).
    """
    from adaptive_rb.model import chain_urdf, load_robot
    from adaptive_rb.plant.nonlinearities import Deadzone, TustinFriction
    from adaptive_rb.plant import Plant
    from adaptive_rb.reference import Sinusoid

    path = tmp / f"chain{n}.urdf"
    path.write_text(chain_urdf(n, length=0.05, mass=0.1))
    robot = load_robot(str(path), armature=1.0)
    plant = Plant(robot, friction=TustinFriction(0.2, 0.3, 0.1, 0.02, n_joints=n),
                  deadzone=Deadzone(0.1, -0.1, n_joints=n))
    ref = Sinusoid(amplitude=np.full(n, 0.05), frequency=np.linspace(0.5, 1.5, n))
    return plant, ref


#: Gains of the chain's robust adaptive controller (those of tests/test_closed_loop.py::test_thirty_joint_chain).
CHAIN_GAINS = dict(slope=10.0, feedback_gain=30.0, boundary_layer=0.01, bound_adaptation_rate=0.01,
                   bound_leakage=0.05, regressor="local", finite_time_gain=0.1, friction_velocity="desired",
                   stribeck_velocity=0.02, deadzone_leakage=0.05, funnel_final=0.2, funnel_initial_gain=3.0)


def robust_adaptive(n: int, dt: float = 1e-3, **gains):
    from adaptive_rb.controllers import make_controller

    return make_controller("robust_adaptive", n, dt, **{"slope": 10.0, "feedback_gain": 2.0,
                                                        "funnel_final": 0.05, **gains})


def interleaved(measures: dict[str, Callable[[], float]], repeat: int) -> dict[str, list[float]]:
    """Call every measurement once per round, ``repeat`` rounds, so that all see the same load.

    Each measure returns seconds per step; returns ``{name: [seconds per step, ...]}``.
    """
    out: dict[str, list[float]] = {k: [] for k in measures}
    for _ in range(repeat):
        for k, fn in measures.items():
            out[k].append(fn())
    return out


def reference_arrays(reference, steps: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``reference`` sampled at t = k dt, k < steps: q and v, each shape (steps, n) (evaluated once, untimed)."""
    rs = [reference(k * dt) for k in range(steps)]
    return np.array([r.q for r in rs]), np.array([r.v for r in rs])


def lean_loop(robot, q_ref: np.ndarray, v_ref: np.ndarray, dt: float, integrator: str, kp, kd) -> float:
    """Seconds for ``len(q_ref)`` steps of ``pin.aba`` + ``integrator`` + an inline PD law on a precomputed
    reference (rows of ``q_ref``, ``v_ref``, shape (steps, n)): the honest baseline, nothing else per step.

    Semi-implicit Euler (v⁺ = v + h a, q⁺ = q + h v⁺) or classical RK4 with τ held over the step.
    """
    import pinocchio as pin

    model, data = robot.model, robot.data
    q, v = q_ref[0].copy(), np.zeros(robot.nv)
    h, h2, h6 = dt, 0.5 * dt, dt / 6.0
    aba = pin.aba
    rows = list(zip(q_ref, v_ref))
    t0 = time.perf_counter()
    if integrator == "euler":
        for qr, vr in rows:
            tau = kp * (qr - q) + kd * (vr - v)
            v = v + h * aba(model, data, q, v, tau)
            q = q + h * v
    else:
        for qr, vr in rows:
            tau = kp * (qr - q) + kd * (vr - v)
            a1 = aba(model, data, q, v, tau)
            v2 = v + h2 * a1
            a2 = aba(model, data, q + h2 * v, v2, tau)
            v3 = v + h2 * a2
            a3 = aba(model, data, q + h2 * v2, v3, tau)
            v4 = v + h * a3
            a4 = aba(model, data, q + h * v3, v4, tau)
            q = q + h6 * (v + 2.0 * v2 + 2.0 * v3 + v4)
            v = v + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    elapsed = time.perf_counter() - t0
    if not np.all(np.isfinite(q)):
        raise RuntimeError("lean bare loop diverged; its cost per step is not a figure")
    return elapsed


def bare_loop(robot, reference, steps: int, dt: float, integrator: str, kp, kd) -> float:
    """Seconds for ``steps`` of aba + ``integrator`` + an inline PD law on ``reference`` (no logging).

    The earlier baseline: it evaluates the Python ``reference(t)`` object every step (about half its
    cost with Euler), which flatters the closed loop; :func:`lean_loop` is the honest one.
    """
    import pinocchio as pin

    model, data = robot.model, robot.data
    r0 = reference(0.0)
    q, v = r0.q.copy(), np.zeros(robot.nv)
    h, h2, h6 = dt, 0.5 * dt, dt / 6.0
    aba = pin.aba
    t0 = time.perf_counter()
    if integrator == "euler":
        for k in range(steps):
            r = reference(k * dt)
            tau = kp * (r.q - q) + kd * (r.v - v)
            v = v + h * aba(model, data, q, v, tau)
            q = q + h * v
    else:
        for k in range(steps):
            r = reference(k * dt)
            tau = kp * (r.q - q) + kd * (r.v - v)
            a1 = aba(model, data, q, v, tau)
            v2 = v + h2 * a1
            a2 = aba(model, data, q + h2 * v, v2, tau)
            v3 = v + h2 * a2
            a3 = aba(model, data, q + h2 * v2, v3, tau)
            v4 = v + h * a3
            a4 = aba(model, data, q + h * v3, v4, tau)
            q = q + h6 * (v + 2.0 * v2 + 2.0 * v3 + v4)
            v = v + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    elapsed = time.perf_counter() - t0
    if not np.all(np.isfinite(q)):
        raise RuntimeError("bare loop diverged")
    return elapsed


def closed_loop(plant, ctrl, reference, steps: int, dt: float, integrator: str,
                compiled: bool | None = None) -> tuple[float, bool]:
    """Seconds per step of :func:`adaptive_rb.simulate` (logging on), and whether the run diverged
    (a diverged run counts the steps it made).

    ``compiled=False`` times simulate's Python loop (the same step, one numpy operation at a time).
    """
    from adaptive_rb.simulate import SimulationDiverged, simulate

    t0 = time.perf_counter()
    try:
        res = simulate(plant, ctrl, reference, steps * dt, integrator=integrator, progress=False, compiled=compiled)
        done, diverged = res.n_steps, False
    except SimulationDiverged as exc:
        done, diverged = max(exc.result.n_steps, 1), True
    return (time.perf_counter() - t0) / done, diverged


def preset_reference(preset):
    """``preset.build_reference()``; a scalar sinusoid amplitude is broadcast to every joint first
    (``Sinusoid`` takes n from the amplitude, so a scalar one fails for n > 1)."""
    amp = preset.section("reference").get("amplitude")
    if amp is not None and np.ndim(amp) == 0:
        preset = preset.with_overrides({"reference.amplitude": [float(amp)] * preset.n_joints})
    return preset.build_reference()


def median(xs) -> float:
    return float(np.median(xs))


# ----------------------------------------------------------------- sections
def _update_inputs(n: int, seed: int = 0):
    from adaptive_rb.reference import Reference

    rng = np.random.default_rng(seed)
    q, v = rng.normal(scale=0.01, size=n), rng.normal(scale=0.01, size=n)
    ref = Reference(rng.normal(scale=0.01, size=n), rng.normal(scale=0.01, size=n), rng.normal(scale=0.01, size=n))
    return q, v, ref


@section("controller_update")
def controller_update(cfg: dict) -> dict:
    """Controller update time: robust adaptive (every module on) at several n, and each controller on the Panda."""
    from adaptive_rb.presets import load_preset

    number, repeat = cfg["update_number"], cfg["update_repeat"]
    rows = []
    for n in (2, 7, 30, 100):
        ctrl = robust_adaptive(n, funnel_final=1.0)  # wide funnel: the funnel term stays active
        q, v, ref = _update_inputs(n)
        ctrl.update(0.0, q, v, ref)
        st = per_call(lambda: ctrl.update(0.1, q, v, ref), number, repeat)
        rows.append([f"robust_adaptive (n={n})", n, st["median_us"], st["iqr_us"]])
    preset = load_preset("panda")
    plant = preset.build_plant()
    r = preset.build_reference()(0.5)
    from adaptive_rb.reference import Reference
    ref = Reference(r.q.copy(), r.v.copy(), r.a.copy())
    q, v = r.q + 1e-3, r.v + 1e-3
    for name in ("pd", "pid", "sliding_mode", "adaptive_no_comp", "adaptive", "robust_adaptive", "model_based"):
        ctrl = preset.build_controller(name, plant=plant)
        ctrl.update(0.0, q, v, ref)
        st = per_call(lambda: ctrl.update(0.5, q, v, ref), number, repeat)
        rows.append([f"{name} (panda)", 7, st["median_us"], st["iqr_us"]])
    return {"title": "Controller update time, µs per call (median, IQR over repeats)",
            "columns": ["controller", "n", "median µs", "IQR µs"], "rows": rows,
            "targets": {"robust_adaptive n=7 <= 12 us": rows[1][2] <= 12.0,
                        "robust_adaptive n=100 <= 30 us": rows[3][2] <= 30.0}}


#: The issue's single-run targets: simulate (robust adaptive on the preset's plant, logging on) at least
#: this fraction of the lean bare loop's steps/s, per integrator.
LEAN_TARGETS = {"euler": 0.6, "rk4": 0.8}
#: The earlier targets, against the bare loop that evaluates a Python Sinusoid every step (kept, never loosened).
LEGACY_TARGETS = {"euler": 0.4, "rk4": 0.6}


def pd_gains(preset, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The preset's PD gains (kp, kd), shape (n,) each; 100 and 20 where it has none."""
    g = preset.gains("pd")
    return (np.asarray(g.get("kp", 100.0), dtype=float) * np.ones(n),
            np.asarray(g.get("kd", 20.0), dtype=float) * np.ones(n))


def mujoco_peers(preset, robot, dt: float) -> tuple[dict, dict]:
    """``({integrator: Peer}, same-system figures)``, or ``({}, {"note": why})`` when MuJoCo is unavailable."""
    import mujoco_peer

    if not mujoco_peer.available():
        return {}, {"note": mujoco_peer.MISSING}
    peers = {i: mujoco_peer.build_peer(preset, robot, dt, integrator=i) for i in ("euler", "rk4")}
    p = peers["euler"]
    return peers, {"mass_matrix_max_rel_diff": p.mass_matrix_rel, "bias_max_rel_diff": p.bias_rel}


@section("closed_loop")
def closed_loop_section(cfg: dict) -> dict:
    """Closed-loop steps/s of simulate() beside the lean bare Pinocchio loop and MuJoCo's, in one process.

    Per preset and integrator, interleaved over ``loop_repeat`` rounds: simulate with the preset's robust
    adaptive controller on its plant (logging on); simulate with its PD controller on the friction-free
    plant (the rigid body alone); the lean bare loop (``pin.aba`` + integrator + inline PD on a precomputed
    reference); MuJoCo's ``mj_step`` loop with the same PD (:mod:`mujoco_peer`); the earlier bare loop that
    evaluates the Python reference each step. Ratios are medians of per-round ratios to the lean loop.
    """
    from adaptive_rb.plant import Plant
    from adaptive_rb.presets import load_preset

    steps, repeat = cfg["loop_steps"], cfg["loop_repeat"]
    rows, targets, same_system = [], {}, {}
    for name in ("xy_table", "two_link_arm", "ur5", "panda"):
        preset = load_preset(name)
        plant = preset.build_plant()
        robot = plant.robot
        ref = preset_reference(preset)
        dt = preset.simulation["control_dt"]
        ctrl = preset.build_controller("robust_adaptive", plant=plant)
        ideal = Plant(robot)
        pd = preset.build_controller("pd", plant=ideal)
        n = plant.n_joints
        kp, kd = pd_gains(preset, n)
        q_ref, v_ref = reference_arrays(ref, steps, dt)
        peers, same_system[name] = mujoco_peers(preset, robot, dt)
        for integrator in ("euler", "rk4"):
            def simulated(p=plant, c=ctrl, integrator=integrator):
                per_step, diverged = closed_loop(p, c, ref, steps, dt, integrator)
                if diverged:
                    raise RuntimeError(f"closed_loop: {name} ({type(c).__name__}) diverged with {integrator}; "
                                       f"its cost per step is not a figure")
                return per_step

            measures = {
                "simulate": simulated,
                "pd_ideal": lambda integrator=integrator: simulated(ideal, pd, integrator),
                "lean": lambda integrator=integrator: lean_loop(robot, q_ref, v_ref, dt, integrator, kp, kd) / steps,
                "legacy": lambda integrator=integrator: bare_loop(robot, ref, steps, dt, integrator, kp, kd) / steps,
            }
            if peers:
                import mujoco_peer

                peer = peers[integrator]
                measures["mujoco"] = lambda peer=peer: mujoco_peer.mujoco_loop(peer, q_ref, v_ref, kp, kd) / steps
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                closed_loop(plant, ctrl, ref, 50, dt, integrator)  # warm-up (numba, caches)
                closed_loop(ideal, pd, ref, 50, dt, integrator)
                t = interleaved(measures, repeat)
                python = closed_loop(plant, ctrl, ref, steps, dt, integrator, compiled=False)[0]

            def rate(key):  # None: not measured (MuJoCo missing)
                return 1.0 / median(t[key]) if key in t else None

            def vs(key, base="lean"):  # per-round ratio of steps/s, key : base
                return median([b / x for x, b in zip(t[key], t[base])]) if key in t else None

            ratio, legacy = vs("simulate"), vs("simulate", "legacy")
            goal, old_goal = LEAN_TARGETS[integrator], LEGACY_TARGETS[integrator]
            rows.append([name, n, integrator, rate("simulate"), rate("lean"), ratio, goal,
                         rate("pd_ideal"), vs("pd_ideal"), rate("mujoco"), vs("mujoco"),
                         rate("legacy"), legacy, 1.0 / python])
            targets[f"{name} {integrator}: simulate >= {goal}x the lean bare loop"] = bool(ratio >= goal)
            targets[f"{name} {integrator}: simulate >= {old_goal}x the bare+Sinusoid loop (earlier target)"] = \
                bool(legacy >= old_goal)
    if any("note" in ss for ss in same_system.values()):
        peer_line = next(ss["note"] for ss in same_system.values() if "note" in ss)
    else:
        peer_line = "MuJoCo peer vs Pinocchio, max relative difference at 5 random states: " + "; ".join(
            f"{k} M(q) {ss['mass_matrix_max_rel_diff']:.1e}, bias {ss['bias_max_rel_diff']:.1e}"
            for k, ss in same_system.items())
    footer = ("x/lean: steps/s over those of the lean bare loop (pin.aba + integrator + inline PD on a precomputed "
              "reference), median of per-round ratios; PD ideal = simulate with the PD controller on the "
              "friction-free plant; bare+Sin = the earlier bare loop, which evaluates the Python Sinusoid every "
              "step (sim/bare+Sin is the earlier ratio)\n" + peer_line)
    return {"title": "Closed loop (robust adaptive on the preset's plant, logging on) vs the lean bare loop "
                     "(aba + integrator + PD) and MuJoCo's mj_step loop",
            "columns": ["preset", "n", "integrator", "steps/s", "lean steps/s", "sim/lean", "target",
                        "PD ideal steps/s", "PD/lean", "MuJoCo steps/s", "MuJoCo/lean", "bare+Sin steps/s",
                        "sim/bare+Sin", "Python-loop steps/s"],
            "rows": rows, "targets": targets, "same_system": same_system, "footer": footer}


@section("scaling")
def scaling(cfg: dict) -> dict:
    """Cost per closed-loop step on generated n-link chains, and the log-log slope from n = 10 to 100."""
    ns = cfg["chain_n"]
    steps, repeat = cfg["chain_steps"], cfg["chain_repeat"]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in ns:
            plant, ref = chain_setup(n, Path(tmp))
            q_ref, v_ref = reference_arrays(ref, steps, 1e-3)
            ctrl = robust_adaptive(n, **CHAIN_GAINS)
            q, v, r = _update_inputs(n)
            ctrl.update(0.0, q, v, r)
            upd = per_call(lambda: ctrl.update(0.1, q, v, r), 200, 5)["median_us"]
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                closed_loop(plant, ctrl, ref, 20, 1e-3, "euler")
                sim, bare = [], []
                for _ in range(repeat):
                    per_step, diverged = closed_loop(plant, ctrl, ref, steps, 1e-3, "euler")
                    if diverged:
                        raise RuntimeError(f"scaling: the {n}-link chain diverged; its cost per step is not a figure")
                    sim.append(per_step)
                    bare.append(lean_loop(plant.robot, q_ref, v_ref, 1e-3, "euler", 5.0, 0.5) / steps)
            rows.append([n, median(sim) * 1e6, median(bare) * 1e6, upd])
    arr = np.array([[r[0], r[1], r[2]] for r in rows if r[0] >= 10], dtype=float)
    fit = {}
    if len(arr) >= 2:
        for col, key in ((1, "closed_loop"), (2, "bare")):
            fit[key] = float(np.polyfit(np.log(arr[:, 0]), np.log(arr[:, col]), 1)[0])
    return {"title": "Growth with n (geared planar revolute chain, robust adaptive, semi-implicit Euler)",
            "columns": ["n", "closed-loop µs/step", "lean bare µs/step", "update µs"], "rows": rows,
            "exponent_n10_100": fit,
            "targets": {"closed-loop exponent <= 1.1": bool(fit.get("closed_loop", np.inf) <= 1.1)},
            "footer": "fitted exponent (n = 10..100): closed loop {:.2f}, lean bare loop {:.2f}".format(
                fit.get("closed_loop", float("nan")), fit.get("bare", float("nan")))}


# ------------------------------------------------------------------ driver
@section("batched")
def batched_section(cfg: dict) -> dict:
    """Lockstep batches (ModelPool + abaInParallel): Panda throughput and the 1000-run XY-table study."""
    from batched import benchmark_batched

    out = benchmark_batched(quick=cfg["batched_quick"], dask=True)
    quick = " (quick sizes: not the issue's target)" if cfg["batched_quick"] else ""
    rows, targets = [], {}
    for key in ("panda", "panda_dask"):
        if key in out:
            r = out[key]
            how = f"{r['workers']} Dask workers" if "workers" in r else f"{r['threads']} ABA thread(s)"
            rows.append([f"panda B={r['batch']} {r['integrator']} ({how})", r["instance_steps_per_s"], "instance-steps/s"])
            targets[f"{key}: >= {r['target']:,.0f} instance-steps/s at B={r['batch']}{quick}"] = bool(r["met"])
            for t, lim in r.get("aba_limit", {}).items():
                rows.append([f"  abaInParallel alone, B={lim['batch']}, {t} thread(s) (the limit)",
                             lim["instance_steps_per_s"], "instance-steps/s"])
            if "ratio_to_limit" in r:
                rows.append([f"  {key} / best abaInParallel limit (same process)", r["ratio_to_limit"], "ratio"])
                targets[f"{key}: >= {r['limit_fraction']}x abaInParallel alone at B={r['batch']}{quick}"] = \
                    bool(r["limit_met"])
    for key in ("xy_table_study", "xy_table_study_euler"):
        s = out[key]
        fails = sum(s["failures"].values())
        rows.append([f"xy_table {s['runs']} runs x {s['duration']:g} s, {s['integrator']} ({fails} runs failed)",
                     s["wall_s"], "s"])
        targets[f"{key} ({s['runs']} runs x {s['duration']:g} s, {s['integrator']}): < {s['target_s']:g} s{quick}"] = \
            bool(s["met"])
    return {"title": "Batched Monte-Carlo throughput (robust adaptive throughout)",
            "columns": ["case", "value", "unit"], "rows": rows, "targets": targets, "raw": out}


CONFIGS = {
    "full": {"update_number": 2000, "update_repeat": 15, "loop_steps": 2000, "loop_repeat": 5,
             "chain_n": [2, 5, 10, 20, 30, 50, 70, 100], "chain_steps": 500, "chain_repeat": 3,
             "batched_quick": False},
    "quick": {"update_number": 500, "update_repeat": 5, "loop_steps": 500, "loop_repeat": 3,
              "chain_n": [2, 10, 30, 100], "chain_steps": 200, "chain_repeat": 2, "batched_quick": True},
}


def fmt(x) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        if abs(x) >= 1000:
            return f"{x:,.0f}"
        return f"{x:.3g}" if abs(x) < 10 else f"{x:.1f}"
    return str(x)


def print_table(res: dict) -> None:
    cols, rows = res["columns"], [[fmt(c) for c in r] for r in res["rows"]]
    widths = [max(len(c), *(len(r[i]) for r in rows)) if rows else len(c) for i, c in enumerate(cols)]
    print(f"\n## {res['title']}")
    print("  ".join(c.ljust(w) for c, w in zip(cols, widths)))
    print("  ".join("-" * w for w in widths))
    for r in rows:
        print("  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths))))
    if "footer" in res:
        print(res["footer"])
    for k, ok in res.get("targets", {}).items():
        print(f"  [{'met' if ok else 'MISSED'}] {k}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats and sizes (about a minute)")
    ap.add_argument("--json", default=None,
                    help="output file (default benchmarks/results.json; with --quick, none unless given)")
    ap.add_argument("--only", nargs="*", choices=[name for name, _ in SECTIONS], help="run these sections only")
    args = ap.parse_args(argv)
    if args.json is None and not args.quick:
        args.json = str(HERE / "results.json")
    if args.json is not None:
        from adaptive_rb._atomic import check_output_path

        check_output_path(args.json, (".json",), what="--json")
    cfg = CONFIGS["quick" if args.quick else "full"]
    info = machine()
    print(f"adaptive_rb benchmarks ({'quick' if args.quick else 'full'}) on {info['cpu']}, {info['cores']} cores, "
          f"Python {info['python']}, numpy {info['numpy']}, pinocchio {info['pinocchio']}, numba {info['numba']}")
    out = {"machine": info, "config": cfg, "command": " ".join(["python", "benchmarks/run.py", *(argv or sys.argv[1:])]),
           "sections": {}}
    t_all = time.perf_counter()
    for name, fn in SECTIONS:
        if args.only and name not in args.only:
            continue
        t0 = time.perf_counter()
        res = fn(cfg)
        res["seconds"] = round(time.perf_counter() - t0, 2)
        print_table(res)
        out["sections"][name] = res
    out["seconds"] = round(time.perf_counter() - t_all, 2)
    out["machine"]["load_average_end"] = machine().get("load_average")
    if args.json is None:
        print(f"\n{out['seconds']:.0f} s (quick: not written; pass --json FILE to keep it)")
        return 0
    from adaptive_rb._atomic import write_json

    write_json(args.json, out, indent=2, default=float)
    print(f"\n{out['seconds']:.0f} s; written {args.json}")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(HERE.parent))
    sys.path.insert(0, str(HERE))
    raise SystemExit(main())
