"""numba, compiled once, with a cache that knows where each law lives.

Every compiled kernel of adaptive_rb calls laws that live in other modules (a
term's torque and update in :mod:`adaptive_rb.terms`, the friction curve in
:mod:`adaptive_rb.plant.nonlinearities`). numba's on-disk cache (``cache=True``) checks
only the file of the function it compiled, so after an edit of a law's one home
a kernel elsewhere would load its stale machine code and keep the old law: a
silently wrong number. Importing this module (``adaptive_rb/__init__`` does it
first) makes every cached function of the package carry a stamp of the
*contents* of all the package's modules instead: an edit of any of them
recompiles every kernel once, and a reinstall of unchanged source (new files,
new mtimes) loads them.

In a virtual environment the package's kernels are cached in
``<sys.prefix>/var/cache/adaptive_rb/numba`` rather than in ``__pycache__``
beside the installed modules, which ``pip install --force-reinstall`` deletes:
``python3 dev.py test`` reinstalls the checkout before every run and would
otherwise compile every kernel anew each time. ``NUMBA_CACHE_DIR``, when set,
takes precedence; outside a virtual environment the cache stays in
``__pycache__``, as numba places it.

:func:`law` marks an *array-generic* law: plain arithmetic (and ``np.exp``,
``np.minimum``, comparisons used as 0/1 factors) that numpy evaluates on arrays
and numba compiles for the scalars of a kernel's joint loop. One function, so
the term-by-term path, the compiled single run and the batch compute the same law.
"""
from __future__ import annotations

import hashlib
import inspect
import os
import sys
from pathlib import Path

try:  # numba is a dependency; every path has a numpy fallback without it
    import numba
    from numba.core import caching as _caching
except ImportError:  # pragma: no cover
    numba = None
    _caching = None

__all__ = ["AVAILABLE", "njit", "law", "prange", "package_stamp", "tree_stamp", "venv_cache_root"]

AVAILABLE = numba is not None
#: numba's parallel range in a kernel compiled with ``parallel=True`` (a plain range in one without, and
#: in Python).
prange = numba.prange if AVAILABLE else range
_PACKAGE = Path(__file__).resolve().parent
_STAMP: str | None = None


def tree_stamp(root: Path) -> str:
    """SHA-1 of the relative path and the contents of every ``*.py`` file under ``root``.

    Contents, not mtimes: a reinstall rewrites every file with the same bytes and keeps the stamp,
    any edit changes it. Every module counts, not only those that mention numba, since a kernel
    freezes the values of the globals it reads (a constant imported from a plain module included).
    """
    h = hashlib.sha1()
    for path in sorted(Path(root).rglob("*.py")):
        if "__pycache__" in path.parts:
            continue
        data = path.read_bytes()
        h.update(f"{path.relative_to(root).as_posix()}:{len(data)}\n".encode())
        h.update(data)
    return h.hexdigest()


def package_stamp() -> str:
    """:func:`tree_stamp` of the installed package, computed once a process."""
    global _STAMP
    if _STAMP is None:
        _STAMP = tree_stamp(_PACKAGE)
    return _STAMP


def venv_cache_root() -> Path | None:
    """Where the package's kernels are cached in a virtual environment, or None outside one."""
    if sys.prefix == getattr(sys, "base_prefix", sys.prefix):
        return None
    return Path(sys.prefix) / "var" / "cache" / "adaptive_rb" / "numba"


if AVAILABLE:
    class _PackageStamped:
        """A locator mixin: the package's stamp for the file's own (which it covers, by content,
        where older numba versions stamp its mtime and size)."""

        def get_source_stamp(self):
            return package_stamp()

        @classmethod
        def from_function(cls, py_func, py_file):
            try:
                inside = Path(py_file).resolve().is_relative_to(_PACKAGE)
            except (OSError, ValueError):
                inside = False
            return super().from_function(py_func, py_file) if inside else None

    class VenvCacheLocator(_caching._SourceFileBackedLocatorMixin, _caching._CacheLocator):
        """numba's user-provided locator with :func:`venv_cache_root` for ``NUMBA_CACHE_DIR``:
        outside the installed package, so that a reinstall keeps the compiled kernels."""

        def __init__(self, py_func, py_file):
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            self._cache_path = str(venv_cache_root() / self.get_suitable_cache_subpath(py_file))

        def get_cache_path(self):
            return self._cache_path

        @classmethod
        def from_function(cls, py_func, py_file):
            if venv_cache_root() is None:
                return None
            return super().from_function(py_func, py_file)

    #: in numba's order, NUMBA_CACHE_DIR first; then the virtual environment's folder, __pycache__, the user's
    _LOCATORS = tuple(type(f"Package{base.__name__}", (_PackageStamped, base), {})
                      for base in (_caching.UserProvidedCacheLocator, VenvCacheLocator,
                                   _caching.InTreeCacheLocator, _caching.UserWideCacheLocator))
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
