"""What every ``adaptive-rb`` subcommand shares: the usage error, the one-line note on stderr, the
writer of a command's output files that keeps the results when a write fails, and ``--allow-import``.

The subcommands' own modules (:mod:`adaptive_rb.cli`, :mod:`adaptive_rb.tuning`,
:mod:`adaptive_rb.margins`, :mod:`adaptive_rb.montecarlo.cli`) import these from here, so none of
them imports the front door back.
"""
from __future__ import annotations

import contextlib
import sys
from typing import Callable

from ._text import printable

__all__ = ["EXIT_WRITE", "EXIT_PIPE", "UsageError", "add_allow_import", "allowed_modules", "allowing"]

#: An output file could not be written after the run (sysexits.h EX_IOERR).
EXIT_WRITE = 74
#: stdout was closed before the table or JSON was printed (128 + SIGPIPE, as a shell reports it).
EXIT_PIPE = 141


class UsageError(Exception):
    """A bad argument: reported on stderr with exit code 2, no traceback."""


def _err(*args) -> None:
    """A note or error on stderr, one line: text from files (names, messages) has its control
    characters escaped (:func:`adaptive_rb._text.printable`)."""
    print(*(printable(a) for a in args), file=sys.stderr, flush=True)


class _Outputs:
    """The files a command writes after its run: each is attempted, a failure is reported and
    remembered, never fatal, so that the table or JSON is still printed.

    ``report`` (option → ``{"path", "written", "error"}``) goes into the JSON as ``"outputs"``;
    ``code`` is :data:`EXIT_WRITE` after a failed write; after Ctrl-C (or SIGTERM) inside a write
    that file is not written (:mod:`adaptive_rb._atomic` leaves the old one), the remaining ones are
    skipped and ``interrupted`` is set.
    """

    def __init__(self) -> None:
        self.report: dict[str, dict] = {}
        self.code = 0
        self.interrupted = False

    def write(self, option: str, path, fn: Callable[[], object]) -> bool:
        """Call ``fn()`` (which writes ``path``); return whether it was written."""
        entry = {"path": str(path), "written": False, "error": None}
        self.report[option] = entry
        if self.interrupted:
            entry["error"] = "not attempted: interrupted"
            return False
        try:
            fn()
        except KeyboardInterrupt:
            self.interrupted = True
            entry["error"] = "interrupted while writing"
            _err(f"interrupted while writing {option} {path}: not written (the remaining outputs are skipped)")
            return False
        except (OSError, ValueError) as exc:
            self.code = EXIT_WRITE
            entry["error"] = f"{type(exc).__name__}: {exc}"
            _err(f"error: {option} {path} was not written ({type(exc).__name__}: {exc}); the results are still "
                 f"printed")
            return False
        entry["written"] = True
        _err(f"wrote {option} {path}")
        return True


def add_allow_import(p) -> None:
    """``--allow-import MODULE`` (repeatable) on a command that loads a preset."""
    p.add_argument("--allow-import", action="append", default=None, metavar="MODULE",
                   help="let the preset's [controllers.\"MODULE:Class\"] tables import MODULE (a preset never "
                        "runs code without it); a module named by --controller(s) is allowed already; repeatable")


def allowed_modules(args) -> list[str]:
    """The modules the command line allows a preset to import: ``--allow-import`` and those of the
    ``module:Class`` names given with ``--controller`` / ``--controllers`` (the user's own say)."""
    modules = list(getattr(args, "allow_import", None) or ())
    for attr in ("controller", "controllers"):
        value = getattr(args, attr, None)
        if isinstance(value, str):
            modules += [m for m in (c.strip().partition(":")[0] for c in value.split(",") if ":" in c)
                        if m and all(part.isidentifier() for part in m.split("."))]  # else resolve refuses it
    return modules


@contextlib.contextmanager
def allowing(args):
    """The block runs with :func:`allowed_modules` allowed; a malformed module name is a usage error."""
    from .controllers import allowing_imports

    try:
        scope = allowing_imports(allowed_modules(args))
        scope.__enter__()
    except ValueError as exc:
        raise UsageError(f"--allow-import: {exc}") from None
    try:
        yield
    finally:
        scope.__exit__(None, None, None)
