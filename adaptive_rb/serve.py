"""A fixed-rate loop running any controller against a :class:`~adaptive_rb.hardware.Hardware`.

Each cycle k is released at r_k = r_0 + k T: read (q, v), ``u = controller.update(t_k, q, v,
ref(t_k))``, check u and the state, write u. It records each cycle's release latency (the
jitter: the start minus r_k) and whether u was written by the deadline r_k + T, and stops
safely (the hardware's :meth:`~adaptive_rb.hardware.Hardware.safe_stop`: zero command or hold)
on the first of

- a streak of ``max_missed`` missed deadlines,
- ``max_lost`` consecutive cycles without a state from the hardware (a dead link or drive; a
  single lost packet is bridged with the last state and counted),
- a non-finite command (or an error raised by the controller),
- a position outside ``position_limits`` or a following error |q − q_d| above ``following_error``,
- a signal (Ctrl-C, SIGTERM).

``adaptive-rb serve PRESET|ROBOT --controller NAME`` runs it against the loopback plant
(:mod:`adaptive_rb.hardware.loopback`); docs/export.md shows how to plug in a robot's SDK.
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._validate import positive_scalar
from .hardware import STOP_MODES, Hardware, HardwareTimeout
from .reference import Reference

__all__ = ["serve", "ServeResult", "STOP_REASONS", "add_subparser", "main"]

#: Why a served run ended.
STOP_REASONS = ("completed", "missed deadlines", "lost hardware", "non-finite command", "controller error",
                "position limit", "following error", "signal")


@dataclass(frozen=True)
class ServeResult:
    """What a served run did.

    Attributes
    ----------
    reason : str
        One of :data:`STOP_REASONS`.
    message : str
        The detail (the joint, the value, the count).
    cycles : int
        Cycles whose command was written.
    period : float
        T, s.
    latency : ndarray, shape (cycles,)
        Start of each cycle minus its release time, s (the jitter).
    compute : ndarray, shape (cycles,)
        Start to write of each cycle, s.
    missed : ndarray of bool, shape (cycles,)
        The command was written after the deadline r_k + T.
    lost : int
        Cycles that ran on the last state because none arrived (lost packets).
    t, q, v, u : ndarray
        The log: shape (cycles,) and (cycles, n).
    stop_mode : str
        How the safe stop left the robot ("zero" or "hold").
    """

    reason: str
    message: str
    cycles: int
    period: float
    latency: np.ndarray
    compute: np.ndarray
    missed: np.ndarray
    lost: int
    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    u: np.ndarray
    stop_mode: str
    meta: dict = field(default_factory=dict)

    def timing(self) -> dict[str, float]:
        """Jitter median, 99th percentile and max (µs), compute median and max (µs), misses per 10⁴ cycles."""
        lat = self.latency * 1e6 if self.cycles else np.zeros(1)
        comp = self.compute * 1e6 if self.cycles else np.zeros(1)
        return {"cycles": self.cycles, "rate_hz": 1.0 / self.period,
                "jitter_median_us": float(np.median(lat)), "jitter_p99_us": float(np.percentile(lat, 99)),
                "jitter_max_us": float(np.max(lat)), "compute_median_us": float(np.median(comp)),
                "compute_max_us": float(np.max(comp)), "missed": int(np.count_nonzero(self.missed)),
                "missed_per_1e4": float(1e4 * np.count_nonzero(self.missed) / max(self.cycles, 1)),
                "lost_packets": int(self.lost)}

    def summary(self) -> dict[str, Any]:
        return {"reason": self.reason, "message": self.message, "stop_mode": self.stop_mode, **self.timing(),
                **self.meta}


def _limits(owner: str, limits, n: int):
    if limits is None:
        return None
    lo, hi = (np.broadcast_to(np.asarray(x, dtype=float), (n,)) for x in limits)
    if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo >= hi):
        raise ValueError(f"{owner} must be (lower, upper) with lower < upper per joint; got {lo}, {hi}")
    return lo, hi


def serve(hardware: Hardware, controller, reference, duration: float, *, rate: float | None = None,
          max_missed: int = 10, max_lost: int = 5, read_timeout: float | None = None,
          position_limits=None, following_error=None, stop_mode: str = "zero", spin: float = 2e-4,
          first_read_timeout: float = 2.0, on_start=None) -> ServeResult:
    """Run ``controller`` against ``hardware`` at a fixed rate for ``duration`` s, stopping safely on a fault.

    Parameters
    ----------
    hardware : Hardware
    controller : object of the controller contract
        ``reset()`` is called first.
    reference : callable
        ``reference(t) -> Reference``.
    duration : float
        s; the run ends after round(duration · rate) cycles.
    rate : float, optional
        Hz; default 1 / ``controller.dt`` (a sliding-variable law's gains and estimate steps assume it).
    max_missed : int
        Consecutive missed deadlines that stop the run (≥ 1).
    max_lost : int
        Consecutive cycles without a state that stop it (≥ 1).
    read_timeout : float, optional
        s to wait for a state each cycle (default T/2).
    position_limits : (lower, upper), optional
        Per-joint window of q, m or rad.
    following_error : float or ndarray, shape (n,), optional
        Largest |q − q_d|, m or rad.
    stop_mode : {"zero", "hold"}
    spin : float
        s before each release spent polling the clock instead of sleeping (the OS's sleep overshoots by
        ~50–100 µs).
    first_read_timeout : float
        s to wait for the first state (the link coming up).
    on_start : callable, optional
        Called once the link answered, just before cycle 0.

    Returns
    -------
    ServeResult
    """
    n = hardware.n_joints
    if getattr(controller, "n_joints", n) != n:
        raise ValueError(f"serve: controller.n_joints = {controller.n_joints} but the hardware has {n} joints")
    rate = 1.0 / controller.dt if rate is None else positive_scalar("serve.rate", rate)
    T = 1.0 / rate
    if abs(T - getattr(controller, "dt", T)) > 1e-9 * T:
        raise ValueError(f"serve.rate must be 1/controller.dt = {1 / controller.dt:g} Hz (the controller's gains and "
                         f"estimate steps assume its period); got {rate:g} Hz")
    for name, val in (("max_missed", max_missed), ("max_lost", max_lost)):
        if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < 1:
            raise ValueError(f"serve.{name} must be an integer >= 1; got {val!r}")
    if stop_mode not in STOP_MODES:
        raise ValueError(f"serve.stop_mode must be one of {STOP_MODES}; got {stop_mode!r}")
    limits = _limits("serve.position_limits", position_limits, n)
    follow = None if following_error is None else np.broadcast_to(
        np.asarray(following_error, dtype=float), (n,))
    if follow is not None and not np.all(follow > 0):
        raise ValueError(f"serve.following_error must be > 0; got {following_error!r}")
    read_timeout = T / 2 if read_timeout is None else positive_scalar("serve.read_timeout", read_timeout)
    steps = int(round(positive_scalar("serve.duration", duration) * rate))

    clock = hardware.now
    lat, comp, missed = np.zeros(steps), np.zeros(steps), np.zeros(steps, bool)
    log_t, log_q, log_v, log_u = np.zeros(steps), np.zeros((steps, n)), np.zeros((steps, n)), np.zeros((steps, n))
    reason, message = "completed", f"{steps} cycles"
    lost = lost_streak = miss_streak = 0
    k = 0
    ref = reference(0.0)
    controller.reset()
    controller.update(0.0, ref.q, ref.v, Reference(ref.q, ref.v, ref.a))  # warm-up (compiled kernels), then reset
    controller.reset()
    try:
        q, v = hardware.read(first_read_timeout)
        if on_start is not None:
            on_start()
        release = clock()  # cycle 0 uses the first state
        while k < steps:
            now = clock()
            if release - now > spin:
                time.sleep(release - now - spin)
            while clock() < release:
                pass
            start = clock()
            t = k * T
            if k > 0:  # the state the plant measured after holding u_(k-1) for a period
                try:
                    q, v = hardware.read(read_timeout)
                    lost_streak = 0
                except HardwareTimeout as exc:
                    lost += 1
                    lost_streak += 1
                    if lost_streak >= max_lost:
                        reason, message = "lost hardware", f"{lost_streak} cycles without a state at t = {t:.6g} s ({exc})"
                        break
            ref = reference(t)
            try:
                u = np.asarray(controller.update(t, q, v, Reference(ref.q, ref.v, ref.a)), dtype=float)
            except Exception as exc:  # noqa: BLE001 - any controller failure stops the robot safely
                reason, message = "controller error", f"{type(exc).__name__}: {exc} at t = {t:.6g} s"
                break
            if u.shape != (n,) or not np.all(np.isfinite(u)):
                bad = np.flatnonzero(~np.isfinite(u)) if u.shape == (n,) else []
                reason, message = "non-finite command", f"u = {u} (joint(s) {list(map(int, bad))}) at t = {t:.6g} s"
                break
            if limits is not None and (np.any(q < limits[0]) or np.any(q > limits[1])):
                j = int(np.flatnonzero((q < limits[0]) | (q > limits[1]))[0])
                reason, message = "position limit", (f"q[{j}] = {q[j]:.6g} outside [{limits[0][j]:.6g}, "
                                                     f"{limits[1][j]:.6g}] at t = {t:.6g} s")
                break
            if follow is not None and np.any(np.abs(q - ref.q) > follow):
                j = int(np.argmax(np.abs(q - ref.q) - follow))
                reason, message = "following error", (f"|q − q_d|[{j}] = {abs(q[j] - ref.q[j]):.6g} > "
                                                      f"{follow[j]:.6g} at t = {t:.6g} s")
                break
            hardware.write(u)
            done = clock()
            lat[k], comp[k], missed[k] = start - release, done - start, done > release + T
            log_t[k], log_q[k], log_v[k], log_u[k] = t, q, v, u
            k += 1
            miss_streak = miss_streak + 1 if missed[k - 1] else 0
            if miss_streak >= max_missed:
                reason, message = "missed deadlines", f"{miss_streak} in a row at t = {t:.6g} s"
                break
            release += T
            if clock() > release + T:  # overran by more than a period: skip the lost slots, never burst
                skipped = int((clock() - release) // T)
                release += skipped * T
    except HardwareTimeout as exc:
        reason, message = "lost hardware", f"no first state: {exc}"
    except KeyboardInterrupt as exc:
        reason, message = "signal", f"{exc or 'SIGINT'} at cycle {k}"
    finally:
        hardware.safe_stop(stop_mode)
    return ServeResult(reason, message, k, T, lat[:k], comp[:k], missed[:k], lost, log_t[:k], log_q[:k], log_v[:k],
                       log_u[:k], stop_mode)


# ------------------------------------------------------------------ command line
def add_subparser(subparsers) -> Any:
    """Register ``serve`` on an argparse subparsers object; returns the parser."""
    p = subparsers.add_parser("serve", help="run a controller at a fixed rate against the simulated drive",
                              description="Run CONTROLLER at 1/dt against the preset's plant in a separate process "
                                          "over UDP on 127.0.0.1 (adaptive_rb.hardware.loopback), record deadline "
                                          "misses and jitter, stop safely on a fault (docs/export.md).")
    p.add_argument("preset", metavar="PRESET|ROBOT")
    p.add_argument("--controller", metavar="NAME", required=True)
    p.add_argument("--duration", type=float, default=5.0, help="s (default 5)")
    p.add_argument("--c", dest="use_c", action="store_true", help="run the exported C (CController) as the law")
    p.add_argument("--max-missed", type=int, default=10, help="missed deadlines in a row that stop (default 10)")
    p.add_argument("--max-lost", type=int, default=5, help="cycles without a state in a row that stop (default 5)")
    p.add_argument("--following-error", type=float, help="stop when |q − q_d| exceeds this, m or rad")
    p.add_argument("--stop", choices=STOP_MODES, default="zero", help="safe stop: zero command or hold")
    p.add_argument("--realtime", action="store_true",
                   help="run the loop and the plant under SCHED_FIFO (needs CAP_SYS_NICE; see docs/export.md)")
    p.add_argument("--drop-replies", default="", help="(testing) sequence numbers whose state packet the plant drops")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a preset value; repeatable")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=main)
    return p


def main(args) -> int:
    """0 completed, 1 a safety stop, 2 a usage error, 128 + signal after SIGINT/SIGTERM."""
    from ._interrupt import exit_code
    from .experiments import prepare
    from .hardware.loopback import LoopbackHardware

    try:
        preset = prepare(args.preset, args.set or ())
        ctrl = preset.build_controller(args.controller)
        if args.use_c:
            from .export import CController, check_exportable

            check_exportable(args.controller, ctrl)
            ctrl = CController(ctrl)
        drop = [int(x) for x in args.drop_replies.split(",") if x.strip()]
    except (ValueError, FileNotFoundError, NotImplementedError) as exc:
        print(f"adaptive-rb serve: error: {exc}", file=sys.stderr)
        return 2
    hw = LoopbackHardware.start(args.preset, args.duration + 1.0, drop_replies=drop, overrides=args.set or (),
                                realtime=args.realtime)
    if args.realtime:
        from .hardware import realtime_priority

        print(f"serve: {realtime_priority()}", file=sys.stderr)
    try:
        res = serve(hw, ctrl, preset.build_reference(), args.duration, max_missed=args.max_missed,
                    max_lost=args.max_lost, following_error=args.following_error, stop_mode=args.stop,
                    on_start=lambda: print(f"serve: running {args.controller} at {1 / ctrl.dt:g} Hz", file=sys.stderr,
                                           flush=True))
    finally:
        hw.close()
    import os

    summary = {"preset": preset.name, "controller": args.controller, "c": bool(args.use_c),
               "realtime": bool(args.realtime), **res.summary(), "loadavg_1min": os.getloadavg()[0]}
    if args.json:
        print(json.dumps(summary))
    else:
        tm = res.timing()
        print(f"{preset.name} {args.controller}{' (C)' if args.use_c else ''}: {res.reason} ({res.message}); "
              f"{tm['cycles']} cycles at {tm['rate_hz']:g} Hz, jitter median {tm['jitter_median_us']:.1f} µs, "
              f"p99 {tm['jitter_p99_us']:.1f} µs, max {tm['jitter_max_us']:.1f} µs; missed {tm['missed']} "
              f"({tm['missed_per_1e4']:.1f} per 10⁴ cycles); lost packets {tm['lost_packets']}; stop: {res.stop_mode}")
    sys.stdout.flush()
    if res.reason == "signal":
        return exit_code()
    return 0 if res.reason == "completed" else 1
