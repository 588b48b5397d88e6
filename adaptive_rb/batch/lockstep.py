"""The lockstep loop: B closed loops at once, one vectorised controller (or one per group of runs).

Every run k of a batch is the closed loop of :func:`~adaptive_rb.simulate.simulate`
on its own plant: same sensing, zero-order hold, actuation D(sat(u)), the same
stick–slip step (:mod:`adaptive_rb.plant.batch_dynamics`) and the same divergence test.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ..plant import nonlinearities as _nl
from .._validate import positive_scalar
from ..reference import Reference, Sinusoid
from ..simulate import command_array, divergence_bounds, shares_inputs, step_settings
from ..plant.batch import BatchPlant
from ..plant.batch_drive import BatchDrive, BatchStops
from ..plant.batch_dynamics import BatchDynamics
from .result import BatchResult

__all__ = ["simulate_batch"]

#: The references whose ``sample`` gives, for a block of step times, the values their ``__call__`` gives at
#: each (the same formula on an array of t): the loop evaluates them a block at a time. Exact types only; any
#: other reference is called once a step.
BLOCK_SAMPLED = (Sinusoid,)
#: Steps of the reference evaluated at once.
REFERENCE_BLOCK = 1024


def _noise_streams(plant: BatchPlant):
    """Per-run generators and which of (position, velocity) noise each run draws, as simulate() does."""
    s = plant.sensor
    pos = np.any(s["position_noise"] != 0, axis=1)
    vel = np.any(s["velocity_noise"] != 0, axis=1)
    rows = np.flatnonzero(pos | vel)
    gens = {int(r): np.random.default_rng(int(s["seed"][r])) for r in rows}
    return rows, pos, vel, gens


def _outside_counts(ctrls, slices, B: int, n: int) -> np.ndarray:
    """Cumulative control steps outside the funnel per run and joint (zeros without a funnel)."""
    out = np.zeros((B, n), dtype=np.int64)
    for c, sl in zip(ctrls, slices):
        state = getattr(c, "state", None)
        cnt = getattr(state, "outside_count", None)
        if cnt is not None:
            out[sl] = np.broadcast_to(cnt, (sl.stop - sl.start, n))
    return out


def _reset(controller, runs: int, threads: int) -> None:
    """``reset(batch=runs)``; a controller of the package whose ``reset`` takes ``diagnostics`` and ``threads``
    is also told that the batch logs none (its kernel then skips the signal rows) and how many threads its
    update may share its rows among (the ABA threads): the same commands and estimates."""
    kw = getattr(getattr(type(controller), "reset", None), "__kwdefaults__", None) or {}
    if shares_inputs(controller) and "diagnostics" in kw and "threads" in kw:
        controller.reset(batch=runs, diagnostics=False, threads=threads)
    else:
        controller.reset(batch=runs)


def _fresh(ref: Reference) -> Reference:
    """A copy of ``ref`` whose arrays the controller may edit."""
    return Reference(np.array(ref.q, dtype=float), np.array(ref.v, dtype=float), np.array(ref.a, dtype=float))


def _owner(i: int, controller) -> str:
    return f"simulate_batch: controller {i} ({type(controller).__name__})"


def _bad_shape(i: int, controller, shape: tuple, runs: int, n: int, t: float):
    """Refuse a command that is not one row of n per run of the controller's group."""
    raise ValueError(f"simulate_batch: controller {i} ({type(controller).__name__}) returned shape {shape} for its "
                     f"{runs} runs at t = {t:.6g} s, expected ({runs}, {n}): one row per run")


def simulate_batch(plant: BatchPlant, controllers, reference, duration: float, *, control_dt: float | None = None,
                   substeps: int = 1, integrator: str = "rk4", q0=None, v0=None, transient: float = 0.0,
                   groups: Sequence[int] | None = None, record: bool = False, noise_block: int = 1000) -> BatchResult:
    """Run B closed loops in lockstep; run k is :func:`~adaptive_rb.simulate.simulate` on ``plant.plant(k)``.

    Parameters
    ----------
    plant : BatchPlant
    controllers : controller or sequence of controllers
        One controller vectorised over the whole batch, or one per group of
        consecutive runs (``groups`` sizes; equal split by default), e.g. one per
        gain set of a sweep or one per law of a study. Each gets ``reset(batch=size)``.
    reference : Trajectory
        Shared by every run.
    duration : float
        s.
    control_dt : float, optional
        Defaults to the controllers' ``dt`` (all equal).
    substeps : int
    integrator : {"rk4", "euler"}
    q0, v0 : array_like, shape (n,) or (B, n), optional
        Default: on the reference at t = 0, at rest.
    transient : float
        s excluded from the figures of merit.
    groups : sequence of int, optional
        Runs per controller.
    record : bool
        Keep the full trajectories in ``trace`` (memory N·B·n per array).
    noise_block : int
        Steps of sensor noise drawn at once per noisy run (same stream as simulate's
        per-step draws).

    Returns
    -------
    BatchResult
        A run that diverges (NaN/inf, q or v far outside the limits, a non-finite
        command) is frozen and flagged with its time; the others go on.

    Raises
    ------
    ValueError
        A controller's command of a shape other than (runs of its group, n).
    """
    B, n = plant.batch, plant.n_joints
    ctrls = list(controllers) if isinstance(controllers, (list, tuple)) else [controllers]
    if groups is None:
        if B % len(ctrls):
            raise ValueError(f"simulate_batch: {B} runs do not split evenly over {len(ctrls)} controllers; "
                             f"pass groups=")
        groups = [B // len(ctrls)] * len(ctrls)
    groups = [int(g) for g in groups]
    if len(groups) != len(ctrls) or sum(groups) != B or min(groups) < 1:
        raise ValueError(f"simulate_batch.groups must give one size >= 1 per controller summing to {B}; got {groups}")
    bounds = np.cumsum([0] + groups)
    slices = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:])]
    duration = positive_scalar("simulate_batch.duration", duration)
    dts = {float(getattr(c, "dt", np.nan)) for c in ctrls}
    if len(dts) > 1:
        raise ValueError(f"simulate_batch: every controller must have the same dt; got {sorted(dts)}")
    control_dt, substeps = step_settings("simulate_batch", dts.pop() if dts else np.nan, control_dt, substeps,
                                         integrator)
    for c in ctrls:
        if getattr(c, "n_joints", n) != n:
            raise ValueError(f"controller has n_joints = {c.n_joints}, plant {plant.robot.name!r} has {n}")

    N = int(round(duration / control_dt))
    ref0 = reference(0.0)
    q = np.ascontiguousarray(np.broadcast_to(np.asarray(ref0.q if q0 is None else q0, dtype=float), (B, n))).copy()
    v = np.ascontiguousarray(np.broadcast_to(np.asarray(0.0 if v0 is None else v0, dtype=float), (B, n))).copy()
    stuck = (v == 0.0) if plant.friction == "tustin" else np.zeros((B, n), bool)
    direction = np.sign(v)
    z = np.zeros((B, n)) if plant.friction == "lugre" else None
    for c, sl in zip(ctrls, slices):
        _reset(c, sl.stop - sl.start, plant.num_threads)
    shared = [shares_inputs(c) for c in ctrls]
    dyn = BatchDynamics(plant)
    lo, hi, vmax = divergence_bounds(plant.robot)
    finite_bounds = bool(np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(np.isfinite(vmax)))
    h = control_dt / substeps
    # the drive effects (delay, current loop, transmission) and the stops, on the runs that have them
    drive = BatchDrive(plant, q, v, control_dt, h) if plant.has_drive.any() else None
    stops = BatchStops(plant, q, v) if plant.stops.any() else None
    if drive is not None:
        stuck = drive.initial_stuck(stuck)
    rigid_runs = ~plant.stops

    def plant_step(q, v, z, stuck, direction, net, active):
        if stops is not None:
            q, v = stops.step(q, v, active & plant.stops, net, h, integrator)
            active = active & rigid_runs
        if drive is not None:
            return drive.step(dyn, q, v, z, stuck, direction, net, h, integrator, active)
        return dyn.step(q, v, z, stuck, direction, net, h, integrator, active)
    limit = plant.saturation
    saturated = np.zeros((B, n), dtype=np.int64)

    sen = plant.sensor
    diff_vel = sen["velocity"] == "difference"
    quantize = bool(np.any(sen["resolution"] > 0))
    res = sen["resolution"]
    lp = _nl.lowpass_gain(sen["velocity_cutoff"], control_dt)
    noise_rows, pos_noisy, vel_noisy, gens = _noise_streams(plant)
    pos_sigma, vel_sigma = sen["position_noise"], sen["velocity_noise"]
    noise_pos = np.zeros((B, n))
    noise_vel = np.zeros((B, n))
    blocks: dict[int, np.ndarray] = {}
    ideal = not diff_vel and not quantize and noise_rows.size == 0
    q_prev = None
    v_filt = np.zeros((B, n))
    zero = np.zeros((B, n))
    no_dist = plant.disturbance_is_zero

    active = np.ones(B, bool)
    diverged = np.zeros(B, bool)
    failure_time = np.full(B, np.nan)
    messages = [""] * B
    steps = np.full(B, N, dtype=np.int64)
    sum_e2 = np.zeros((B, n))
    sum_u2 = np.zeros((B, n))
    max_e = np.zeros((B, n))
    count = np.zeros(B, dtype=np.int64)
    outside = np.zeros((B, n), dtype=np.int64)
    trace: dict[str, np.ndarray] = {}
    if record:
        trace = {k: np.full((N, B, n), np.nan) for k in ("q", "v", "q_meas", "v_meas", "u", "tau")}
        trace["q_d"] = np.full((N, n), np.nan)
    names = plant.robot.joint_names
    owners = [_owner(i, c) for i, c in enumerate(ctrls)]
    sizes = [sl.stop - sl.start for sl in slices]
    block_ref = type(reference) in BLOCK_SAMPLED
    all_active = True  # active.all(), kept as runs freeze
    u = np.zeros((B, n))
    count_start = None  # the controllers' cumulative steps outside the funnel when t reaches the transient
    count_frozen = np.zeros((B, n), dtype=np.int64)

    with np.errstate(all="ignore"):
        for k in range(N):
            t = k * control_dt
            if block_ref:
                j = k % REFERENCE_BLOCK
                if j == 0:
                    refs = reference.sample(np.arange(k, min(k + REFERENCE_BLOCK, N)) * control_dt)
                ref = Reference(refs.q[j], refs.v[j], refs.a[j])
            else:
                ref = reference(t)
            # ------------------------------------------------------ sensing
            sq, sv = (q, v) if drive is None else drive.sensed(q, v)  # the motor side on a motor encoder
            if ideal:
                qm, vm = sq, sv
            else:
                # the sensor laws of nonlinearities, as simulate()'s loops
                qm = _nl.quantize(sq, res) if quantize else sq
                if noise_rows.size:
                    j = k % noise_block
                    if j == 0:
                        left = min(noise_block, N - k)
                        for r in noise_rows:
                            m = n * (int(pos_noisy[r]) + int(vel_noisy[r]))
                            blocks[int(r)] = gens[int(r)].standard_normal((left, m))
                    for r in noise_rows:
                        blk = blocks[int(r)][j]
                        if pos_noisy[r]:
                            noise_pos[r] = blk[:n]
                            if vel_noisy[r]:
                                noise_vel[r] = blk[n:]
                        else:
                            noise_vel[r] = blk
                    qm = np.where(pos_noisy[:, None], qm + pos_sigma * noise_pos, qm)
                if diff_vel:
                    raw = zero if q_prev is None else _nl.difference(qm, q_prev, control_dt)
                    v_filt = _nl.lowpass(v_filt, raw, lp)
                    vm = v_filt
                    q_prev = qm
                else:
                    vm = sv
                if noise_rows.size:
                    vm = np.where(vel_noisy[:, None], vm + vel_sigma * noise_vel, vm)
            if not all_active:  # frozen runs feed their last finite measurement
                qm = np.where(active[:, None], qm, q)
                vm = np.where(active[:, None], vm, 0.0)
            if t >= transient and count_start is None:
                count_start = _outside_counts(ctrls, slices, B, n)
            # ---------------------------------------------------- control
            # a controller not of adaptive_rb gets fresh copies: one that edits its inputs changes neither
            # the plants, nor the metrics, nor another group's inputs
            if len(ctrls) == 1:
                c = ctrls[0]
                u_c = c.update(t, qm, vm, ref) if shared[0] else c.update(t, qm.copy(), vm.copy(), _fresh(ref))
                u = command_array(u_c, t, owners[0])
                if u.shape != (B, n):
                    _bad_shape(0, ctrls[0], u.shape, B, n, t)
            else:
                u = np.empty((B, n))
                for i, (c, sl) in enumerate(zip(ctrls, slices)):
                    u_c = c.update(t, qm[sl], vm[sl], ref) if shared[i] else \
                        c.update(t, qm[sl].copy(), vm[sl].copy(), _fresh(ref))
                    u_c = command_array(u_c, t, owners[i])
                    if u_c.shape != (sizes[i], n):  # never broadcast one command over a group
                        _bad_shape(i, c, u_c.shape, sizes[i], n, t)
                    u[sl] = u_c
            # one sum screens the commands: finite unless some entry is NaN or inf (or the finite ones overflow it)
            bad_u = active & ~np.isfinite(u).all(axis=1) if not (all_active and math.isfinite(u.sum())) else None
            if bad_u is not None and bad_u.any():
                for r in np.flatnonzero(bad_u):
                    j = int(np.flatnonzero(~np.isfinite(u[r]))[0])
                    messages[r] = (f"controller returned a non-finite command at joint {j} ({names[j]}), "
                                   f"t = {t:.6g} s")
                    failure_time[r] = t
                    steps[r] = k
                if count_start is not None:
                    count_frozen[bad_u] = _outside_counts(ctrls, slices, B, n)[bad_u]
                diverged |= bad_u
                active &= ~bad_u
                all_active = bool(active.all())
                stuck[bad_u], v[bad_u], direction[bad_u] = True, 0.0, 0.0
            if not all_active:
                u = np.where(active[:, None], u, 0.0)
            tau_applied = plant.actuate(u)
            if drive is not None:  # the command of the period that starts: into the delay line
                drive.command(tau_applied)
            # ---------------------------------------------------- metrics
            e = q - ref.q
            if t >= transient:
                if all_active:
                    sum_e2 += e * e
                    sum_u2 += u * u
                    np.maximum(max_e, np.abs(e), out=max_e)
                    count += 1
                    if limit is not None:
                        saturated += np.abs(u) >= limit
                else:
                    act = active[:, None]
                    sum_e2 += np.where(act, e * e, 0.0)
                    sum_u2 += np.where(act, u * u, 0.0)
                    np.maximum(max_e, np.where(act, np.abs(e), 0.0), out=max_e)
                    count += active
                    if limit is not None:
                        saturated += act & (np.abs(u) >= limit)
            if record:
                trace["q"][k], trace["v"][k], trace["q_meas"][k], trace["v_meas"][k] = q, v, qm, vm
                trace["u"][k], trace["tau"][k], trace["q_d"][k] = u, tau_applied, ref.q
            # ------------------------------------------------------ plant
            q_old = q
            net = tau_applied if no_dist else tau_applied - plant.disturbance_at(t)
            for i in range(substeps):
                if not no_dist and i:
                    net = tau_applied - plant.disturbance_at(t + i * h)
                q, v, z, stuck, direction = plant_step(q, v, z, stuck, direction, net, active)
            # ------------------------------------------------- divergence
            if finite_bounds:  # NaN and ±inf fail a comparison with a finite bound: the same test
                ok = (q >= lo) & (q <= hi) & (np.abs(v) <= vmax)
            else:
                ok = np.isfinite(q) & np.isfinite(v) & (q >= lo) & (q <= hi) & (np.abs(v) <= vmax)
            if not ok.all():
                bad_rows = active & ~ok.all(axis=1)
                for r in np.flatnonzero(bad_rows):
                    j = int(np.flatnonzero(~ok[r])[0])
                    what = "non-finite" if not (np.isfinite(q[r, j]) and np.isfinite(v[r, j])) \
                        else "far outside its limits"
                    messages[r] = (f"simulation diverged at t = {t + control_dt:.6g} s: joint {j} ({names[j]}) "
                                   f"state is {what} (q = {q[r, j]:.6g}, v = {v[r, j]:.6g})")
                    failure_time[r] = t + control_dt
                    steps[r] = k + 1
                if count_start is not None:
                    count_frozen[bad_rows] = _outside_counts(ctrls, slices, B, n)[bad_rows]
                diverged |= bad_rows
                active &= ~bad_rows
                all_active = bool(active.all())
                frozen = ~active
                q = np.where(frozen[:, None], q_old, q)
                v = np.where(frozen[:, None], 0.0, v)
                if z is not None:
                    z = np.where(frozen[:, None], 0.0, z)
                stuck = stuck | frozen[:, None]
                direction = np.where(frozen[:, None], 0.0, direction)

    if count_start is not None:
        outside = np.where(diverged[:, None], count_frozen, _outside_counts(ctrls, slices, B, n)) - count_start
        outside = np.maximum(outside, 0)
    cnt = np.where(count > 0, count, 1)[:, None]
    nan_rows = (count == 0)[:, None]
    rms = np.where(nan_rows, np.nan, np.sqrt(sum_e2 / cnt))
    effort = np.where(nan_rows, np.nan, np.sqrt(sum_u2 / cnt))
    max_e = np.where(nan_rows, np.nan, max_e)
    meta = {"robot": plant.robot.name, "batch": B, "control_dt": control_dt, "substeps": substeps,
            "integrator": integrator, "duration": duration, "transient": transient, "groups": groups,
            "fast_path": plant.models is None, "num_threads": plant.num_threads}
    if record:
        for r in np.flatnonzero(diverged):
            for key in ("q", "v", "q_meas", "v_meas", "u", "tau"):
                trace[key][steps[r]:, r] = np.nan
    return BatchResult(rms, max_e, effort, outside, diverged, failure_time, steps, messages, trace, meta, saturated)
