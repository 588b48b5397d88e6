"""A simulated drive: the preset's closed-loop plant in a separate process, over UDP on 127.0.0.1.

The plant process (``python -m adaptive_rb.hardware.loopback PRESET --duration T``) binds an
ephemeral port on the loopback interface only, prints ``PORT <p> N <n> DT <dt>``, waits for the
client's hello (``R``), then runs the project's own :func:`adaptive_rb.simulate` on the preset's
plant (sensor, actuator, friction and stick–slip, disturbance, integrator: the same step as
every run here, compiled where it applies) with a *proxy* controller: at each control instant
the proxy sends the measured state ``X`` (seq = the step, plant time, q, v) to the client and
waits for its command ``S`` (u), which the plant then holds for one period. So the plant steps
in lockstep with the commands while the loop sleeps, and a run is reproducible whatever the
loop's timing. ``H`` (hold) or ``Q`` ends the plant: it stays where it is (a brake); ``S`` with
u = 0 then ``Q`` is the zero-command stop. ``--drop-replies K,...`` loses the state packets of
those steps (the plant still waits for a command): the dropped-packet case. With no command for
``--client-timeout`` s (30) the plant ends too, so a dead client leaves no process behind.
"""
from __future__ import annotations

import argparse
import socket
import struct
import subprocess
import sys
import time

import numpy as np

from . import STOP_MODES, HardwareTimeout

__all__ = ["LoopbackHardware", "start_plant", "serve_plant"]

_HEAD = struct.Struct("<cI")
_HOST = "127.0.0.1"


class _Ended(Exception):
    """The client asked the plant to end (hold or quit)."""


class _Proxy:
    """The controller of the plant process: sends the measured state, returns the client's command."""

    def __init__(self, sock, addr, n, dt, drop, client_timeout):
        self.sock, self.addr, self.n_joints, self.dt = sock, addr, n, dt
        self.drop, self.client_timeout = drop, client_timeout
        self.k = 0
        self.u = np.zeros(n)
        self.cmd = struct.Struct(f"<{n}d")
        self.diagnostics = {}

    def reset(self):
        self.k = 0

    def update(self, t, q, v, ref):
        if self.k not in self.drop:
            self.sock.sendto(_HEAD.pack(b"X", self.k) + struct.pack(f"<{1 + 2 * self.n_joints}d", t, *q, *v),
                             self.addr)
        self.k += 1
        self.sock.settimeout(self.client_timeout)
        while True:
            try:
                data, _ = self.sock.recvfrom(65536)
            except socket.timeout:
                raise _Ended(f"no command for {self.client_timeout} s") from None
            kind, _ = _HEAD.unpack_from(data)
            if kind == b"S":
                self.u = np.array(self.cmd.unpack_from(data, _HEAD.size))
                return self.u.copy()
            if kind in (b"H", b"Q"):
                self.sock.sendto(_HEAD.pack(b"A", self.k), self.addr)
                raise _Ended(kind.decode())


def serve_plant(preset_name: str, duration: float, drop=frozenset(), overrides=(), client_timeout: float = 30.0,
                out=sys.stdout) -> str:
    """Run the plant server (blocking) until the client ends it or ``duration`` s of plant time pass."""
    import warnings

    from ..experiments import prepare
    from ..simulate import simulate

    preset = prepare(preset_name, overrides)
    sim = preset.simulation
    dt, n = sim["control_dt"], preset.n_joints
    ref = preset.build_reference()
    kwargs = dict(control_dt=dt, substeps=sim["substeps"], integrator=sim["integrator"], q0=sim.get("q0"),
                  v0=sim.get("v0"), progress=False)

    # warm-up: a second of the preset's first controller compiles (or loads) every plant kernel the run can
    # reach (reversals, stick–slip) before the client's clock starts; a kernel compiled mid-run stalls the link
    from ..experiments import default_controllers

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        try:
            plant = preset.build_plant()
            warm = preset.build_controller(default_controllers(preset)[0], plant=plant)
            simulate(plant, warm, ref, min(1.0, duration), **kwargs)
        except Exception as exc:  # noqa: BLE001 - a warm-up that fails only costs time later
            print(f"loopback plant: warm-up skipped ({type(exc).__name__}: {exc})", file=sys.stderr)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((_HOST, 0))
    print(f"PORT {sock.getsockname()[1]} N {n} DT {dt!r}", file=out, flush=True)
    sock.settimeout(client_timeout)
    try:
        while True:
            data, addr = sock.recvfrom(65536)
            if _HEAD.unpack_from(data)[0] == b"R":
                break
    except socket.timeout:
        return "no client"
    proxy = _Proxy(sock, addr, n, dt, set(drop), client_timeout)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            simulate(preset.build_plant(), proxy, ref, duration, **kwargs)
    except _Ended as exc:
        return str(exc)
    except Exception as exc:  # noqa: BLE001 - a failed plant ends the link (the client sees it as lost)
        cause = exc.__cause__ or exc.__context__
        if isinstance(cause, _Ended):
            return str(cause)
        return f"ended by {type(exc).__name__}: {str(exc).splitlines()[0]}"
    finally:
        sock.close()
    return "duration"


def start_plant(preset: str, duration: float, *, drop_replies=(), overrides=(), realtime: bool = False,
                timeout: float = 300.0) -> tuple[subprocess.Popen, int, int, float]:
    """Start the plant process for ``duration`` s of plant time; returns (process, port, n_joints, dt) once it listens."""
    cmd = [sys.executable, "-m", "adaptive_rb.hardware.loopback", str(preset), "--duration", repr(float(duration))]
    if realtime:
        cmd.append("--realtime")
    if drop_replies:
        cmd += ["--drop-replies", ",".join(str(int(k)) for k in drop_replies)]
    for o in overrides:
        cmd += ["--set", o]
    # the plant's messages (its end, a diverged plant) go to this process's stderr
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    deadline = time.monotonic() + timeout
    line = proc.stdout.readline()  # blocks until the server prints its port (or exits)
    if not line.startswith("PORT ") or time.monotonic() > deadline:
        proc.kill()
        raise RuntimeError(f"the loopback plant for {preset!r} did not start (its stderr above): {line.strip()!r}")
    parts = line.split()
    return proc, int(parts[1]), int(parts[3]), float(parts[5])


class LoopbackHardware:
    """:class:`~adaptive_rb.hardware.Hardware` on the loopback plant process.

    Parameters
    ----------
    port : int
        The plant's UDP port on 127.0.0.1.
    n_joints : int
    process : subprocess.Popen, optional
        The plant process, ended by :meth:`close`.
    """

    def __init__(self, port: int, n_joints: int, process: subprocess.Popen | None = None):
        self.n_joints, self.port, self.process = int(n_joints), int(port), process
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.connect((_HOST, self.port))
        self._hello = False
        self._seq = -1  # the plant step of the last state read
        self._state = struct.Struct(f"<{1 + 2 * self.n_joints}d")
        self._cmd = struct.Struct(f"<{self.n_joints}d")
        #: The plant time of the last state read, s.
        self.plant_time = None

    @classmethod
    def start(cls, preset: str, duration: float, *, drop_replies=(), overrides=(),
              realtime: bool = False) -> "LoopbackHardware":
        """Start the plant process for ``preset`` (``duration`` s of plant time) and connect to it."""
        proc, port, n, _ = start_plant(preset, duration, drop_replies=drop_replies, overrides=overrides,
                                       realtime=realtime)
        return cls(port, n, proc)

    def now(self) -> float:
        return time.monotonic()

    def _send(self, kind: bytes, payload: bytes = b"") -> None:
        try:
            self._sock.send(_HEAD.pack(kind, max(self._seq, 0)) + payload)
        except OSError:  # the plant is gone (ICMP port unreachable): the next read times out
            pass

    def read(self, timeout: float) -> tuple[np.ndarray, np.ndarray]:
        """The plant's next measured state, within ``timeout`` s (:class:`HardwareTimeout` otherwise)."""
        if not self._hello:
            self._send(b"R")
            self._hello = True
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                gone = self.process is not None and self.process.poll() is not None
                raise HardwareTimeout(f"LoopbackHardware: no state after step {self._seq} within "
                                      f"{timeout * 1e3:.3g} ms" + (f"; the plant process exited with code "
                                                                  f"{self.process.returncode}" if gone else ""))
            self._sock.settimeout(left)
            try:
                data = self._sock.recv(65536)
            except (socket.timeout, BlockingIOError):
                continue
            except OSError:  # connection refused: the plant process is gone
                time.sleep(min(left, 1e-3))
                continue
            kind, seq = _HEAD.unpack_from(data)
            if kind != b"X" or seq <= self._seq and self._seq >= 0:
                continue  # an acknowledgement, or a late state
            vals = self._state.unpack_from(data, _HEAD.size)
            n = self.n_joints
            self._seq, self.plant_time = seq, vals[0]
            return np.array(vals[1:1 + n]), np.array(vals[1 + n:1 + 2 * n])

    def write(self, u: np.ndarray) -> None:
        self._send(b"S", self._cmd.pack(*np.asarray(u, dtype=float)))

    def safe_stop(self, mode: str) -> None:
        """"zero": u = 0 for one more period, then the plant ends; "hold": the plant ends where it is."""
        if mode not in STOP_MODES:
            raise ValueError(f"LoopbackHardware.safe_stop mode must be one of {STOP_MODES}; got {mode!r}")
        if mode == "zero":
            self.write(np.zeros(self.n_joints))
            try:
                self.read(0.05)
            except HardwareTimeout:
                pass
        self._send(b"H" if mode == "hold" else b"Q")

    def close(self) -> None:
        self._send(b"Q")
        self._sock.close()
        if self.process is not None:
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
            for f in (self.process.stdout, self.process.stderr):
                if f is not None:
                    f.close()


def _main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m adaptive_rb.hardware.loopback",
                                 description="the preset's plant as a UDP drive on 127.0.0.1")
    ap.add_argument("preset")
    ap.add_argument("--duration", type=float, required=True, help="s of plant time at most")
    ap.add_argument("--drop-replies", default="", help="comma-separated steps whose state packet is lost")
    ap.add_argument("--client-timeout", type=float, default=30.0, help="s without a command that end the plant")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--realtime", action="store_true", help="SCHED_FIFO (see adaptive_rb.hardware.realtime_priority)")
    args = ap.parse_args(argv)
    import faulthandler
    import signal

    if hasattr(signal, "SIGUSR1"):  # kill -USR1 <pid> prints where the plant is (a stalled link's diagnosis)
        faulthandler.register(signal.SIGUSR1)
    if args.realtime:
        from . import realtime_priority

        print(f"loopback plant: {realtime_priority()}", file=sys.stderr)
    drop = {int(k) for k in args.drop_replies.split(",") if k.strip()}
    print(f"loopback plant: {serve_plant(args.preset, args.duration, drop, args.set, args.client_timeout)}",
          file=sys.stderr)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(_main())
