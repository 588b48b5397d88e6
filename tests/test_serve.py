"""The fixed-rate runner: each safety stop, the lost-packet bridge, and the loopback drive across a process boundary.

The fast tests drive :func:`adaptive_rb.serve.serve` against an in-process double integrator
(:class:`FakeDrive`); the slow ones start the loopback plant process (UDP on 127.0.0.1) and
kill it, drop its packets, or SIGTERM ``adaptive-rb serve``. No test asserts a wall-clock
figure: a deadline miss is provoked by a controller that sleeps three periods.
"""
import os
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

from adaptive_rb.controllers import make_controller
from adaptive_rb.hardware import HardwareTimeout
from adaptive_rb.reference import Reference
from adaptive_rb.serve import STOP_REASONS, serve

DT = 1e-3


class FakeDrive:
    """Unit masses on a line, one explicit step per write (lockstep), in this process."""

    def __init__(self, n=2, dead_after=None, lose=()):
        self.n_joints = n
        self.q, self.v = np.zeros(n), np.zeros(n)
        self.reads = 0
        self.dead_after, self.lose = dead_after, set(lose)
        self.written, self.stops = [], []

    def now(self):
        return time.monotonic()

    def read(self, timeout):
        self.reads += 1
        if (self.dead_after is not None and self.reads > self.dead_after) or self.reads in self.lose:
            raise HardwareTimeout("FakeDrive: no state")
        return self.q.copy(), self.v.copy()

    def write(self, u):
        self.written.append(np.array(u))
        self.v = self.v + DT * u
        self.q = self.q + DT * self.v

    def safe_stop(self, mode):
        self.stops.append(mode)
        if mode == "zero":
            self.written.append(np.zeros(self.n_joints))

    def close(self):
        pass


def ref(t):
    return Reference(np.array([0.01 * np.sin(t), 0.0]), np.array([0.01 * np.cos(t), 0.0]), np.zeros(2))


def pd():
    return make_controller("pd", 2, DT, kp=400.0, kd=40.0)


class Faulty:
    """A PD that misbehaves from cycle ``at``: returns NaN, sleeps, or raises."""

    def __init__(self, at, what):
        self.inner, self.at, self.what, self.k = pd(), at, what, 0
        self.n_joints, self.dt = 2, DT

    def reset(self):
        self.inner.reset()
        self.k = 0

    @property
    def diagnostics(self):
        return self.inner.diagnostics

    def update(self, t, q, v, r):
        u = self.inner.update(t, q, v, r)
        self.k += 1
        if self.k > self.at:
            if self.what == "nan":
                u = u.copy()
                u[1] = np.nan
            elif self.what == "sleep":
                time.sleep(3 * DT)
            elif self.what == "sigterm":
                os.kill(os.getpid(), signal.SIGTERM)
            elif self.what == "raise":
                raise RuntimeError("encoder fault")
        return u


def test_a_run_completes_and_reports_its_timing():
    hw = FakeDrive()
    res = serve(hw, pd(), ref, 0.2)
    assert res.reason == "completed" and res.cycles == 200 and hw.stops == ["zero"]
    tm = res.timing()
    assert set(tm) >= {"jitter_median_us", "jitter_p99_us", "jitter_max_us", "missed_per_1e4", "lost_packets"}
    assert tm["jitter_median_us"] <= tm["jitter_p99_us"] <= tm["jitter_max_us"]
    np.testing.assert_array_equal(res.u[-1], hw.written[-2])  # the log holds what was written


def test_non_finite_command_stops_with_zero_command_and_is_never_written():
    hw = FakeDrive()
    res = serve(hw, Faulty(20, "nan"), ref, 1.0)
    assert res.reason == "non-finite command" and "joint(s) [1]" in res.message
    assert res.cycles == 20 and hw.stops == ["zero"]
    assert all(np.all(np.isfinite(u)) for u in hw.written) and np.all(hw.written[-1] == 0.0)


def test_controller_error_stops_safely_in_hold():
    hw = FakeDrive()
    res = serve(hw, Faulty(5, "raise"), ref, 1.0, stop_mode="hold")
    assert res.reason == "controller error" and "encoder fault" in res.message and hw.stops == ["hold"]


def test_position_limit_and_following_error_stop():
    hw = FakeDrive()
    hw.q[:] = [0.0, 0.02]
    res = serve(hw, pd(), ref, 1.0, position_limits=([-1.0, -0.01], [1.0, 0.01]))
    assert res.reason == "position limit" and res.cycles == 0 and "q[1] = 0.02 outside [-0.01, 0.01]" in res.message
    hw = FakeDrive()
    hw.q[:] = [0.005, 0.0]
    res = serve(hw, pd(), ref, 1.0, following_error=1e-3)
    assert res.reason == "following error" and "[0]" in res.message and hw.stops == ["zero"]


def test_a_lost_packet_is_bridged_and_a_dead_link_stops():
    hw = FakeDrive(lose={30})
    res = serve(hw, pd(), ref, 0.1, read_timeout=1e-4)
    assert res.reason == "completed" and res.lost == 1
    hw = FakeDrive(dead_after=40)
    t0 = time.monotonic()
    res = serve(hw, pd(), ref, 10.0, max_lost=3, read_timeout=1e-4)
    assert res.reason == "lost hardware" and "3 cycles without a state" in res.message
    assert res.cycles == 41 + 2 - 1  # cycles 40 and 41 ran on the last state; the third loss stopped it
    assert time.monotonic() - t0 < 5.0  # bounded: a dead link never hangs the loop


def test_a_streak_of_missed_deadlines_stops():
    hw = FakeDrive()
    res = serve(hw, Faulty(10, "sleep"), ref, 5.0, max_missed=3)
    assert res.reason == "missed deadlines" and res.missed[-3:].all() and res.cycles <= 13 + 1


def test_sigterm_stops_safely():
    from adaptive_rb._interrupt import terminate_as_interrupt

    hw = FakeDrive()
    with terminate_as_interrupt():
        res = serve(hw, Faulty(15, "sigterm"), ref, 5.0)
    assert res.reason == "signal" and hw.stops == ["zero"] and 15 <= res.cycles <= 16


def test_inputs_are_validated_naming_the_parameter():
    for kwargs, msg in ((dict(rate=500.0), "serve.rate must be 1/controller.dt"),
                        (dict(max_missed=0), "serve.max_missed must be an integer >= 1"),
                        (dict(stop_mode="brake"), "serve.stop_mode must be one of"),
                        (dict(following_error=-1.0), "serve.following_error must be > 0"),
                        (dict(position_limits=([1, 1], [0, 2])), "serve.position_limits")):
        with pytest.raises(ValueError, match=msg):
            serve(FakeDrive(), pd(), ref, 0.1, **kwargs)
    assert set(STOP_REASONS) >= {"completed", "lost hardware", "signal"}


# ------------------------------------------------------------- the loopback drive (a separate process)
@pytest.mark.slow
def test_loopback_drive_reproduces_simulate_across_the_process_boundary():
    """In lockstep (no packet late: a generous read timeout), the served run is simulate's run, with the C law."""
    from adaptive_rb.export import CController
    from adaptive_rb.hardware.loopback import LoopbackHardware
    from adaptive_rb.presets import load_preset

    p = load_preset("xy_table")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ref_run = p.simulate("robust_adaptive", duration=0.5, progress=False)
    hw = LoopbackHardware.start("xy_table", 1.0)
    try:
        res = serve(hw, CController(p.build_controller("robust_adaptive")), p.build_reference(), 0.5,
                    read_timeout=0.5, max_missed=10**6, first_read_timeout=60.0)
    finally:
        hw.close()
    assert res.reason == "completed" and res.lost == 0 and res.cycles == 500
    np.testing.assert_allclose(res.q, ref_run.q_meas, rtol=0, atol=1e-9 * np.max(np.abs(ref_run.q_meas)))
    np.testing.assert_allclose(res.u, ref_run.u, rtol=1e-9, atol=1e-9 * np.max(np.abs(ref_run.u)))
    assert hw.process.returncode == 0


@pytest.mark.slow
def test_loopback_killed_plant_and_dropped_packets():
    from adaptive_rb.hardware.loopback import LoopbackHardware
    from adaptive_rb.presets import load_preset

    p = load_preset("xy_table")
    # one dropped state packet: bridged with the last state, counted, the run goes on
    hw = LoopbackHardware.start("xy_table", 1.0, drop_replies=[100])
    try:
        res = serve(hw, p.build_controller("pd"), p.build_reference(), 0.3, read_timeout=0.05, max_missed=10**6,
                    first_read_timeout=60.0)
    finally:
        hw.close()
    assert res.reason == "completed" and res.lost == 1
    # ten in a row: the link counts as lost after max_lost
    hw = LoopbackHardware.start("xy_table", 1.0, drop_replies=range(100, 110))
    try:
        res = serve(hw, p.build_controller("pd"), p.build_reference(), 0.5, read_timeout=0.05, max_missed=10**6,
                    max_lost=4, first_read_timeout=60.0)
    finally:
        hw.close()
    assert res.reason == "lost hardware" and res.lost == 4
    # the plant process killed mid-run
    hw = LoopbackHardware.start("xy_table", 30.0)

    class Killer:
        def __init__(self, inner):
            self.inner, self.n_joints, self.dt, self.k = inner, inner.n_joints, inner.dt, 0

        def reset(self):
            self.inner.reset()

        diagnostics = {}

        def update(self, t, q, v, r):
            self.k += 1
            if self.k == 200:
                hw.process.kill()
            return self.inner.update(t, q, v, r)

    t0 = time.monotonic()
    try:
        res = serve(hw, Killer(p.build_controller("pd")), p.build_reference(), 20.0, read_timeout=0.05,
                    max_missed=10**6, max_lost=5, first_read_timeout=60.0)
    finally:
        hw.close()
    assert res.reason == "lost hardware" and 150 <= res.cycles <= 205
    assert time.monotonic() - t0 < 20.0


@pytest.mark.slow
def test_cli_serve_stops_on_sigterm_with_exit_143():
    exe = [sys.executable, "-m", "adaptive_rb.cli"]
    proc = subprocess.Popen(exe + ["serve", "xy_table", "--controller", "pd", "--duration", "60", "--json",
                                   "--max-lost", "1000", "--max-missed", "1000000"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 240
        for line in proc.stderr:
            if line.startswith("serve: running") or time.monotonic() > deadline:
                break
        time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143
    import json
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["reason"] == "signal" and summary["stop_mode"] == "zero" and summary["cycles"] > 100


class _FaultAfter:
    """A preset controller that, from cycle ``at``, returns NaN at joint 1 (``"nan"``) or runs as is (``None``)."""

    def __init__(self, inner, at, what):
        self.inner, self.at, self.what, self.k = inner, at, what, 0
        self.n_joints, self.dt, self.diagnostics = inner.n_joints, inner.dt, {}

    def reset(self):
        self.inner.reset()
        self.k = 0

    def update(self, t, q, v, r):
        u = np.asarray(self.inner.update(t, q, v, r), dtype=float)
        self.k += 1
        if self.what == "nan" and self.k > self.at:
            u = u.copy()
            u[1] = np.nan
        return u


@pytest.mark.slow
def test_loopback_nan_command_and_limit_breach_stop_the_plant_across_the_process_boundary():
    """The stops reach the plant process: after a NaN command (never sent) the zero command is held by the plant
    for one period (its next state is read back), after a limit breach "hold" ends the plant where it is, and
    each time the plant process ends at once by itself (exit 0), not by its 30 s client timeout. The read timeout
    is generous (0.5 s), so the link stays in lockstep on a loaded machine and the plant's time counts its steps."""
    from adaptive_rb.hardware.loopback import LoopbackHardware
    from adaptive_rb.presets import load_preset

    p = load_preset("xy_table")
    dt = p.simulation["control_dt"]
    hw = LoopbackHardware.start("xy_table", 30.0)
    try:
        res = serve(hw, _FaultAfter(p.build_controller("pd"), 120, "nan"), p.build_reference(), 20.0,
                    read_timeout=0.5, max_missed=10**6, max_lost=50, first_read_timeout=60.0)
        t_stop = time.monotonic()
        code = hw.process.wait(timeout=10)
    finally:
        hw.close()
    assert res.reason == "non-finite command" and "joint(s) [1]" in res.message and res.cycles == 120
    assert np.all(np.isfinite(res.u))  # what was written
    assert hw.plant_time == pytest.approx((res.cycles + 1) * dt, abs=1e-12)  # u = 0 held one period, then read
    assert code == 0 and time.monotonic() - t_stop < 10.0

    ref = p.build_reference()
    amp = np.max(np.abs([ref(k * dt).q for k in range(500)]), axis=0)
    j = int(np.argmax(amp))
    upper = np.full(2, np.inf)
    upper[j] = 0.5 * amp[j]  # reached while tracking, within the first half second
    hw = LoopbackHardware.start("xy_table", 30.0)
    try:
        res = serve(hw, p.build_controller("pd"), ref, 20.0, read_timeout=0.5, max_missed=10**6, max_lost=50,
                    first_read_timeout=60.0, position_limits=(np.full(2, -np.inf), upper), stop_mode="hold")
        code = hw.process.wait(timeout=10)
    finally:
        hw.close()
    assert res.reason == "position limit" and f"q[{j}]" in res.message and 0 < res.cycles < 500
    assert hw.plant_time == pytest.approx(res.cycles * dt, abs=1e-12)  # held: no step after the breach
    assert code == 0 and np.all(res.q[:, j] <= upper[j])
