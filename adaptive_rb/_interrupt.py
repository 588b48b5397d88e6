"""Ctrl-C and SIGTERM end a command the same way: what was finished is written, marked interrupted.

SIGTERM is what ``timeout`` and batch schedulers send; :func:`terminate_as_interrupt` maps it to
``KeyboardInterrupt``, which the simulation loops and the studies already turn into an
"interrupted" result that keeps what was computed. :func:`exit_code` is then 128 + the signal
number (130 after Ctrl-C, 143 after SIGTERM), as a shell reports it.

Once a study has caught the first interruption it calls :func:`defer_further`: while it winds
down and reports what finished (closing a Dask cluster, the plot, the JSON), a second Ctrl-C or
SIGTERM is noted on stderr and does not cut the report short; a third ends the command at once.
"""
from __future__ import annotations

import contextlib
import signal
import sys
from typing import Iterator

__all__ = ["terminate_as_interrupt", "exit_code", "terminated", "defer_further"]

_received: list[int] = []
#: Signals that arrived after :func:`defer_further`, and the handlers it replaced.
_deferred: list[int] = []
_replaced: dict[int, object] = {}


def _on_sigterm(signum, frame):
    _received.append(signum)
    raise KeyboardInterrupt(f"signal {signum}")


@contextlib.contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises KeyboardInterrupt (main thread only; elsewhere a no-op)."""
    _received.clear()
    _deferred.clear()
    previous = None
    with contextlib.suppress(ValueError):  # signal handlers can be set only in the main thread
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        yield
    finally:
        _restore_deferred()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _on_deferred(signum, frame):
    _deferred.append(signum)
    if signum == signal.SIGTERM:
        _received.append(signum)
    if len(_deferred) >= 2:  # the third interruption in all: stop now
        _restore_deferred()
        raise KeyboardInterrupt(f"signal {signum}")
    with contextlib.suppress(OSError, ValueError):
        sys.stderr.write("interrupted again: reporting what finished (once more to quit at once)\n")
        sys.stderr.flush()


def defer_further() -> None:
    """After the first interruption: the next Ctrl-C or SIGTERM is noted, not raised, until the
    command ends (:func:`terminate_as_interrupt` restores the handlers); the one after it raises
    ``KeyboardInterrupt``. A no-op outside the main thread."""
    for signum in (signal.SIGINT, signal.SIGTERM):
        if signum in _replaced:
            continue
        with contextlib.suppress(ValueError):
            _replaced[signum] = signal.signal(signum, _on_deferred)


def _restore_deferred() -> None:
    for signum, handler in list(_replaced.items()):
        with contextlib.suppress(ValueError, TypeError):
            signal.signal(signum, handler)
        del _replaced[signum]


def exit_code() -> int:
    """128 + the signal that interrupted the command: SIGTERM if one arrived, else SIGINT (130)."""
    return 128 + (_received[-1] if _received else int(signal.SIGINT))


def terminated() -> bool:
    """Whether SIGTERM arrived inside :func:`terminate_as_interrupt`."""
    return bool(_received)
