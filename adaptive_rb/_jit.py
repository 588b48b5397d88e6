"""numba, compiled once, with a cache that knows where each law lives.

Every compiled kernel of adaptive_rb calls laws that live in other modules (a
term's torque and update in :mod:`adaptive_rb.terms`, the friction curve in
:mod:`adaptive_rb.nonlinearities`). numba's on-disk cache (``cache=True``) checks
only the file of the function it compiled, so after an edit of a law's one home
a kernel elsewhere would load its stale machine code and keep the old law: a
silently wrong number. Importing this module (``adaptive_rb/__init__`` does it
first) makes every cached function of the package carry a stamp of all the
package's compiled sources instead: an edit of any of them recompiles every
kernel once.

:func:`law` marks an *array-generic* law: plain arithmetic (and ``np.exp``,
``np.minimum``, comparisons used as 0/1 factors) that numpy evaluates on arrays
and numba compiles for the scalars of a kernel's joint loop. One function, so
the term-by-term path, the compiled single run and the batch compute the same law.
"""
from __future__ import annotations

import hashlib
import inspect
import os
from pathlib import Path

try:  # numba is a dependency; every path has a numpy fallback without it
    import numba
    from numba.core import caching as _caching
except ImportError:  # pragma: no cover
    numba = None
    _caching = None

__all__ = ["AVAILABLE", "njit", "law", "package_stamp"]

AVAILABLE = numba is not None
_PACKAGE = Path(__file__).resolve().parent
_STAMP: str | None = None


def package_stamp() -> str:
    """SHA-1 of (path, size, mtime) of every package module that compiled code can reach.

    Those are the modules that mention numba, :func:`njit` or :func:`law`; computed once a process.
    """
    global _STAMP
    if _STAMP is None:
        h = hashlib.sha1()
        for path in sorted(_PACKAGE.rglob("*.py")):
            text = path.read_text(encoding="utf-8", errors="replace")
            if "numba" in text or "_jit" in text:
                st = path.stat()
                h.update(f"{path.relative_to(_PACKAGE)}:{st.st_size}:{st.st_mtime_ns}\n".encode())
        _STAMP = h.hexdigest()
    return _STAMP


if AVAILABLE:
    class _PackageStamped:
        """A locator mixin: the package's stamp beside the file's own."""

        def get_source_stamp(self):
            return (super().get_source_stamp(), package_stamp())

        @classmethod
        def from_function(cls, py_func, py_file):
            try:
                inside = Path(py_file).resolve().is_relative_to(_PACKAGE)
            except (OSError, ValueError):
                inside = False
            return super().from_function(py_func, py_file) if inside else None

    _LOCATORS = tuple(type(f"Package{base.__name__}", (_PackageStamped, base), {})
                      for base in (_caching.UserProvidedCacheLocator, _caching.InTreeCacheLocator,
                                   _caching.UserWideCacheLocator))
    if not any(getattr(c, "__name__", "").startswith("Package") for c in _caching.CacheImpl._locator_classes):
        _caching.CacheImpl._locator_classes[0:0] = list(_LOCATORS)


def njit(fn=None, **options):
    """``numba.njit(cache=True, nogil=True, **options)``, or ``fn`` itself without numba.

    A function without a source file (defined in ``python -c`` or a notebook) is compiled
    without the on-disk cache, which needs one.
    """
    def wrap(f):
        if not AVAILABLE:
            return f
        try:
            cache = os.path.isfile(inspect.getfile(f))
        except TypeError:
            cache = False
        return numba.njit(cache=cache, nogil=True, **options)(f)
    return wrap(fn) if fn is not None else wrap


def law(fn):
    """Mark ``fn`` as an array-generic law; returns its kernel form, with ``.py_func`` the numpy one.

    The returned object is the numba dispatcher the kernels call with scalars (``fn`` itself
    without numba); ``law_fn.py_func(*arrays)`` evaluates the same source with numpy. A kernel
    reaches a law through its home module (``_dz.deadzone_rates(...)``, ``_dz`` a module global),
    and the numpy path through the module's name at call time, so that a law substituted at its
    home (tests/test_law_substitution.py) is the one every path runs.
    """
    if not AVAILABLE:
        fn.py_func = fn
        return fn
    return njit(fn)


if os.environ.get("ADAPTIVE_RB_PRINT_STAMP"):  # pragma: no cover - a debugging aid
    print(package_stamp())
