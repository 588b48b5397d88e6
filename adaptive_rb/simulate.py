"""The closed-loop simulation loop: zero-order hold at the control period, plant substeps."""
from __future__ import annotations

import sys
import warnings

import numpy as np

from ._validate import positive_scalar, state_vector
from .integrators import INTEGRATORS
from .log import SimResult
from .plant import Plant
from .reference import Reference, Trajectory

__all__ = ["simulate", "SimulationDiverged"]


class SimulationDiverged(RuntimeError):
    """The run left the finite or physical range; ``result`` holds the log up to then.

    Attributes
    ----------
    result : SimResult
    t : float
        s.
    joint : int
    """

    def __init__(self, message: str, result: SimResult, t: float, joint: int):
        super().__init__(message)
        self.result, self.t, self.joint = result, t, joint


def divergence_bounds(robot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What counts as diverged: q beyond its limits by more than their span, |v| over 100× its limit.

    Unbounded joints get ±1e6; returns (q_low, q_high, v_max), each shape (n,).
    """
    lim = robot.limits
    span = np.where(np.isfinite(lim.upper - lim.lower), lim.upper - lim.lower, np.inf)
    margin = np.where(np.isfinite(span), np.maximum(span, 1e-3), np.inf)
    lo = np.where(np.isfinite(lim.lower), lim.lower - margin, -1e6)
    hi = np.where(np.isfinite(lim.upper), lim.upper + margin, 1e6)
    vmax = np.where(np.isfinite(lim.velocity), 100.0 * lim.velocity, 1e6)
    return lo, hi, vmax


def step_settings(owner: str, controller_dt: float, control_dt: float | None, substeps, integrator: str):
    """Check the control period (defaults to, and must equal, the controller's dt), substeps and integrator.

    Returns ``(control_dt, substeps)``; ``controller_dt`` is NaN when the controllers disagree or have none.
    """
    if control_dt is None:
        control_dt = controller_dt
    control_dt = positive_scalar(f"{owner}.control_dt", control_dt)
    if np.isfinite(controller_dt) and abs(controller_dt - control_dt) > 1e-12 * control_dt:
        raise ValueError(f"{owner}.control_dt must equal the controller's dt ({controller_dt}); got {control_dt}")
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"{owner}.substeps must be an integer >= 1; got {substeps!r}")
    if integrator not in INTEGRATORS:
        raise ValueError(f"{owner}.integrator must be one of {sorted(INTEGRATORS)}; got {integrator!r}")
    return control_dt, int(substeps)


def simulate(plant: Plant, controller, reference: Trajectory, duration: float, control_dt: float | None = None,
             substeps: int = 1, integrator: str = "rk4", q0=None, v0=None, progress: bool | None = None,
             controller_name: str | None = None) -> SimResult:
    """Run ``controller`` on ``plant`` tracking ``reference`` for ``duration`` seconds.

    Parameters
    ----------
    plant : Plant
    controller : object with ``reset()``, ``update(t, q, v, ref) -> u`` and ``diagnostics``
    reference : Trajectory
        ``reference(t) -> Reference``.
    duration : float
        s.
    control_dt : float, optional
        Control period T, s (zero-order hold on u); defaults to ``controller.dt`` and must equal it.
    substeps : int
        Plant integration steps per control period.
    integrator : {"rk4", "euler"}
        RK4 or semi-implicit Euler.
    q0, v0 : array_like, shape (n,), optional
        Initial state; default: on the reference's start position, at rest.
    progress : bool, optional
        A tqdm bar; default on for runs over 5000 steps when stderr is a terminal.
    controller_name : str, optional
        Recorded in ``meta``.

    Returns
    -------
    SimResult
        ``meta["status"]`` is "ok", or "interrupted" after Ctrl-C (the log so far is kept).

    Raises
    ------
    SimulationDiverged
        NaN/inf, or q or v far outside the robot's limits; ``.result`` keeps the log so far.
    """
    n = plant.n_joints
    duration = positive_scalar("simulate.duration", duration)
    dt = float(getattr(controller, "dt", control_dt if control_dt is not None else np.nan))
    control_dt, substeps = step_settings("simulate", dt, control_dt, substeps, integrator)
    if getattr(controller, "n_joints", n) != n:
        raise ValueError(f"controller has n_joints = {controller.n_joints}, plant {plant.robot.name!r} has {n}")
    if getattr(reference, "n_joints", n) != n:
        raise ValueError(f"reference has n_joints = {reference.n_joints}, plant {plant.robot.name!r} has {n}")

    steps = int(round(duration / control_dt))
    ref0 = reference(0.0)
    q = state_vector("q0", ref0.q if q0 is None else q0, n, robot=plant.robot.name).copy()
    v = state_vector("v0", np.zeros(n) if v0 is None else v0, n, robot=plant.robot.name).copy()
    state = plant.initial_state(q, v)
    controller.reset()

    N = steps
    log = {name: np.full((N, n), np.nan) for name in
           ("q", "v", "q_meas", "v_meas", "q_d", "v_d", "a_d", "u", "tau", "friction", "disturbance")}
    t_log = np.arange(N) * control_dt
    diags: dict[str, np.ndarray] = {}
    lo, hi, vmax = divergence_bounds(plant.robot)
    h = control_dt / substeps

    sensor = plant.sensor
    rng = np.random.default_rng(sensor.seed)
    ideal = sensor.ideal
    q_prev = None
    v_filt = np.zeros(n)
    alpha = 1.0 - np.exp(-sensor.velocity_cutoff * control_dt) if np.isfinite(sensor.velocity_cutoff) else 1.0
    disturb = plant.disturbance
    no_disturbance = disturb.is_zero
    zero = np.zeros(n)
    res_all = bool(np.all(sensor.resolution > 0))  # then quantize(q) == round(q / r) * r, without the masks
    res_any = bool(np.any(sensor.resolution > 0))
    resolution = sensor.resolution
    pos_noise = bool(np.any(sensor.position_noise))
    vel_noise = bool(np.any(sensor.velocity_noise))
    differenced = sensor.velocity == "difference"
    log_q, log_v, log_qm, log_vm = log["q"], log["v"], log["q_meas"], log["v_meas"]
    log_qd, log_vd, log_ad, log_u, log_tau = log["q_d"], log["v_d"], log["a_d"], log["u"], log["tau"]
    log_friction, log_dist = log["friction"], log["disturbance"]
    # a controller may hand its diagnostics over as a few packed arrays (one copy each per step)
    packed_fn = getattr(controller, "diagnostics_packed", None)
    unpack = getattr(controller, "unpack_diagnostics", None)
    packed_logs: list[np.ndarray] | None = None
    actuate, step = plant.actuate, plant.step
    update = controller.update

    if progress is None:
        progress = N > 5000 and sys.stderr.isatty()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=N, unit="step", desc=f"{plant.robot.name}", leave=False, file=sys.stderr)

    meta = {"robot": plant.robot.name, "joint_names": plant.robot.joint_names, "control_dt": control_dt,
            "substeps": substeps, "integrator": integrator, "duration": duration,
            "controller": controller_name or type(controller).__name__, "status": "ok", "message": ""}

    def result_upto(k: int) -> SimResult:
        if packed_logs is not None:
            diagnostics = {key: np.ascontiguousarray(val, dtype=float)
                           for key, val in unpack(*(a[:k] for a in packed_logs)).items()}
        else:
            diagnostics = {key: val[:k] for key, val in diags.items()}
        res = SimResult(t=t_log[:k], **{name: arr[:k] for name, arr in log.items()},
                        diagnostics=diagnostics, meta=meta)
        return res

    k = 0
    try:
        for k in range(N):
            t = k * control_dt
            ref = reference(t)
            # ------------------------------------------------------ sensing
            if ideal:
                qm, vm = state.q, state.v
            else:
                if res_all:
                    qm = np.round(state.q / resolution) * resolution
                elif res_any:
                    qm = sensor.quantize(state.q)
                else:
                    qm = state.q
                if pos_noise:
                    qm = qm + sensor.position_noise * rng.standard_normal(n)
                if differenced:
                    raw = zero if q_prev is None else (qm - q_prev) / control_dt
                    v_filt = v_filt + alpha * (raw - v_filt)
                    vm = v_filt
                    q_prev = qm
                else:
                    vm = state.v
                if vel_noise:
                    vm = vm + sensor.velocity_noise * rng.standard_normal(n)
            # ---------------------------------------------------- control
            u = update(t, qm, vm, ref)
            if type(u) is not np.ndarray or u.dtype != np.float64:
                u = np.asarray(u, dtype=float)
            if u.shape != (n,) or not np.isfinite(u).all():
                meta["status"] = "diverged"
                bad = u.shape != (n,)
                j = 0 if bad else int(np.flatnonzero(~np.isfinite(u))[0])
                msg = (f"controller returned shape {u.shape}, expected ({n},)" if bad else
                       f"controller returned a non-finite command at joint {j} "
                       f"({plant.robot.joint_names[j]}), t = {t:.6g} s")
                meta["message"] = msg
                raise SimulationDiverged(msg, result_upto(k), t, j)
            tau_applied = actuate(u)
            # -------------------------------------------------------- log
            log_q[k], log_v[k] = state.q, state.v
            log_qm[k], log_vm[k] = qm, vm
            log_qd[k], log_vd[k], log_ad[k] = ref.q, ref.v, ref.a
            log_u[k], log_tau[k] = u, tau_applied
            d = zero if no_disturbance else disturb(t)
            log_dist[k] = d
            if k == 0:
                packed = packed_fn() if packed_fn is not None and unpack is not None else None
                if packed is not None:
                    packed_logs = [np.full((N,) + np.shape(a), np.nan) for a in packed]
                else:
                    for key, val in controller.diagnostics.items():
                        val = np.asarray(val, dtype=float)
                        diags[key] = np.full((N,) + val.shape, np.nan)
            if packed_logs is not None:
                for buf, a in zip(packed_logs, packed_fn()):
                    buf[k] = a
            else:
                for key, val in controller.diagnostics.items():
                    diags[key][k] = val
            # ------------------------------------------------------ plant
            net = tau_applied - d
            for i in range(substeps):
                if not no_disturbance and i:
                    net = tau_applied - disturb(t + i * h)
                state, friction = step(state, net, h, integrator)
                if i == 0:
                    log_friction[k] = friction
            # ------------------------------------------------- divergence
            qn, vn = state.q, state.v
            # NaN fails every comparison and vmax is finite; lo or hi may be infinite, hence isfinite(q)
            if not (((qn >= lo) & (qn <= hi) & np.isfinite(qn)).all() and (np.abs(vn) <= vmax).all()):
                bad = ~(np.isfinite(qn) & np.isfinite(vn) & (qn >= lo) & (qn <= hi) & (np.abs(vn) <= vmax))
                j = int(np.flatnonzero(bad)[0])
                what = "non-finite" if not (np.isfinite(qn[j]) and np.isfinite(vn[j])) else "far outside its limits"
                msg = (f"simulation diverged at t = {t + control_dt:.6g} s: joint {j} "
                       f"({plant.robot.joint_names[j]}) state is {what} (q = {qn[j]:.6g}, v = {vn[j]:.6g})")
                meta["status"], meta["message"] = "diverged", msg
                raise SimulationDiverged(msg, result_upto(k + 1), t + control_dt, j)
            if bar is not None and k % 1000 == 999:
                bar.update(1000)
        k = N
    except KeyboardInterrupt:
        meta["status"] = "interrupted"
        meta["message"] = f"interrupted at t = {k * control_dt:.6g} s"
        warnings.warn(f"simulation {meta['message']}; the log up to then is returned", RuntimeWarning,
                      stacklevel=2)
    finally:
        if bar is not None:
            bar.close()
    return result_upto(k)
