import functools
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest

import adaptive_rb as ar
from adaptive_rb.model import data_dir, load_example_robot


@functools.lru_cache(maxsize=None)
def cached_robot(source: str, lock: tuple = ()):
    if source in ("xy_table", "two_link_arm"):
        return ar.load_robot(str(data_dir("urdf") / f"{source}.urdf"))
    return load_example_robot(source, lock_joints=list(lock) or None)


@pytest.fixture(scope="session")
def xy_table():
    return cached_robot("xy_table")


@pytest.fixture(scope="session")
def two_link_arm():
    return cached_robot("two_link_arm")


@pytest.fixture
def rng():
    return np.random.default_rng(0)


# ---------------------------------------------------------------- no writes under HOME
# Tests write only under temporary folders. The tuning cache honours $ADAPTIVE_RB_CACHE_DIR
# (adaptive_rb.tuning.default_cache_dir), pointed here at a session folder (subprocesses inherit it);
# every file the library writes goes through adaptive_rb._atomic.atomic_write, which each test guards.
_HOME = Path.home().resolve()


def writes_under_home(path, allowed=()) -> bool:
    """True if ``path`` is under HOME and outside the temporary folders (``allowed`` and the system's)."""
    target = Path(os.path.abspath(os.fspath(path))).resolve()
    for root in (Path(tempfile.gettempdir()).resolve(), *(Path(a).resolve() for a in allowed)):
        if target == root or root in target.parents:
            return False
    return target == _HOME or _HOME in target.parents


@pytest.fixture(scope="session", autouse=True)
def _tuning_cache_in_a_temporary_folder(tmp_path_factory):
    # (no before/after listing of ~/.cache/adaptive_rb: other processes of the same user may write there)
    mp = pytest.MonkeyPatch()
    mp.setenv("ADAPTIVE_RB_CACHE_DIR", str(tmp_path_factory.mktemp("adaptive_rb_cache")))
    yield
    mp.undo()


@pytest.fixture(autouse=True)
def _no_writes_under_home(monkeypatch, tmp_path_factory):
    from adaptive_rb import _atomic

    original = _atomic.atomic_write
    allowed = (tmp_path_factory.getbasetemp(),)

    def guarded(path, *args, **kwargs):
        if writes_under_home(path, allowed):
            raise AssertionError(f"a test wrote {os.fspath(path)!r}, under HOME ({_HOME}): tests write only under "
                                 f"tmp_path")
        return original(path, *args, **kwargs)

    monkeypatch.setattr(_atomic, "atomic_write", guarded)
