"""Ctrl-C and SIGTERM end a command the same way: what was finished is written, marked interrupted.

SIGTERM is what ``timeout`` and batch schedulers send; :func:`terminate_as_interrupt` maps it to
``KeyboardInterrupt``, which the simulation loops and the studies already turn into an
"interrupted" result that keeps what was computed. :func:`exit_code` is then 128 + the signal
number (130 after Ctrl-C, 143 after SIGTERM), as a shell reports it.
"""
from __future__ import annotations

import contextlib
import signal
from typing import Iterator

__all__ = ["terminate_as_interrupt", "exit_code"]

_received: list[int] = []


def _on_sigterm(signum, frame):
    _received.append(signum)
    raise KeyboardInterrupt(f"signal {signum}")


@contextlib.contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises KeyboardInterrupt (main thread only; elsewhere a no-op)."""
    _received.clear()
    previous = None
    with contextlib.suppress(ValueError):  # signal handlers can be set only in the main thread
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        yield
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def exit_code() -> int:
    """128 + the signal that interrupted the command: SIGTERM if one arrived, else SIGINT (130)."""
    return 128 + (_received[-1] if _received else int(signal.SIGINT))


def terminated() -> bool:
    """Whether SIGTERM arrived inside :func:`terminate_as_interrupt`."""
    return bool(_received)
