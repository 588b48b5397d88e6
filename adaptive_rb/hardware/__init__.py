"""The hardware a fixed-rate loop drives: read the joint state, write the command, a clock.

:class:`Hardware` is the whole contract :func:`adaptive_rb.serve.serve` needs; a robot's SDK
is plugged in by a small class with these five methods (docs/export.md shows UR RTDE and
Dynamixel sketches). :class:`~.loopback.LoopbackHardware` is the simulated drive shipped here:
the preset's plant in a separate process, over UDP on 127.0.0.1.
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["Hardware", "HardwareTimeout", "STOP_MODES", "realtime_priority"]

#: How a safe stop leaves the robot: "zero" commands u = 0 (the drive coasts, friction stops it);
#: "hold" engages the hold (a brake, or the drive's position hold).
STOP_MODES = ("zero", "hold")


class HardwareTimeout(TimeoutError):
    """No joint state arrived within the read timeout (a lost packet, a dead link or drive)."""


@runtime_checkable
class Hardware(Protocol):
    """A robot as the fixed-rate loop sees it.

    Attributes
    ----------
    n_joints : int
    """

    n_joints: int

    def now(self) -> float:
        """The loop's clock, s (monotonic; the hardware's own clock if it has one)."""
        ...

    def read(self, timeout: float) -> tuple[np.ndarray, np.ndarray]:
        """The latest measured (q, v), each shape (n,), m or rad and m/s or rad/s.

        Raises :class:`HardwareTimeout` when none arrives within ``timeout`` s.
        """
        ...

    def write(self, u: np.ndarray) -> None:
        """Send the command u, shape (n,), N or N·m, held by the drive until the next write."""
        ...

    def safe_stop(self, mode: str) -> None:
        """Leave the robot safe (:data:`STOP_MODES`): zero command or hold. Must not raise on a dead link."""
        ...

    def close(self) -> None:
        """Release the connection (after :meth:`safe_stop`)."""
        ...


def realtime_priority(priority: int = 50) -> str:
    """Ask the OS to run this process under SCHED_FIFO at ``priority``; returns what happened.

    Opt-in (``adaptive-rb serve --realtime``): a fixed-rate loop on a loaded machine is otherwise
    preempted for milliseconds. Needs CAP_SYS_NICE (or root); without it the loop runs as before.
    """
    import os

    if not hasattr(os, "sched_setscheduler"):
        return "unavailable on this OS"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
    except (PermissionError, OSError) as exc:
        return f"refused ({exc})"
    return f"SCHED_FIFO {priority}"
