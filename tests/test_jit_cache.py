"""The compiled kernels' on-disk cache (adaptive_rb._jit): keyed on the package's contents, kept across a reinstall.

``python3 dev.py test`` reinstalls the checkout before every run (new files, new mtimes, and pip
deletes ``__pycache__`` beside the installed modules). The package's stamp is therefore a hash of
its modules' contents, and in a virtual environment the cache lives outside the installed package:
a reinstall of unchanged source loads every kernel, an edit of any module recompiles them.
"""
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("numba")

from adaptive_rb import _jit  # noqa: E402
from adaptive_rb.plant import nonlinearities as nl  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = Path(_jit.__file__).resolve().parent

_KERNEL = "def law(x):\n    return 2.0 * x\n"


def _tree(root: Path) -> Path:
    (root / "sub").mkdir(parents=True)
    (root / "kernel.py").write_text(_KERNEL)
    (root / "sub" / "plain.py").write_text("SCALE = 3.0\n")
    return root


def test_the_stamp_follows_the_contents_not_the_mtimes(tmp_path):
    root = _tree(tmp_path / "pkg")
    first = _jit.tree_stamp(root)
    assert len(first) == 40 and first == _jit.tree_stamp(root)
    # a reinstall: every file rewritten with the same bytes, an hour later
    for path in root.rglob("*.py"):
        path.write_bytes(path.read_bytes())
        st = path.stat()
        os.utime(path, ns=(st.st_atime_ns + 3_600_000_000_000, st.st_mtime_ns + 3_600_000_000_000))
    (root / "sub" / "__pycache__").mkdir()
    (root / "sub" / "__pycache__" / "plain.cpython-311.pyc").write_bytes(b"\0")
    assert _jit.tree_stamp(root) == first
    # one character of a kernel's source, with the same size and the mtime kept: a new stamp
    kernel = root / "kernel.py"
    st = kernel.stat()
    kernel.write_text(_KERNEL.replace("2.0", "3.0"))
    os.utime(kernel, ns=(st.st_atime_ns, st.st_mtime_ns))
    changed = _jit.tree_stamp(root)
    assert changed != first
    # a constant in a module that mentions no numba (a kernel freezes the globals it reads)
    (root / "sub" / "plain.py").write_text("SCALE = 4.0\n")
    assert _jit.tree_stamp(root) not in (first, changed)
    # a module moved: the same bytes under another name
    kernel.write_text(_KERNEL)
    (root / "sub" / "plain.py").write_text("SCALE = 3.0\n")
    assert _jit.tree_stamp(root) == first
    (root / "sub" / "plain.py").rename(root / "sub" / "other.py")
    assert _jit.tree_stamp(root) != first


def test_the_package_kernels_are_stamped_with_the_package_contents():
    nl.quantize(0.25, 0.1)  # compiled or loaded, so that the dispatcher has its cache
    locator = nl.quantize._cache._impl.locator
    assert type(locator).__name__.startswith("Package")
    assert locator.get_source_stamp() == _jit.package_stamp() == _jit.tree_stamp(PACKAGE)
    cache = Path(locator.get_cache_path()).resolve()
    if os.environ.get("NUMBA_CACHE_DIR"):
        assert type(locator).__name__ == "PackageUserProvidedCacheLocator"
    elif _jit.venv_cache_root() is not None:
        # in a virtual environment: outside the installed package, which a reinstall replaces
        assert type(locator).__name__ == "PackageVenvCacheLocator"
        assert _jit.venv_cache_root().resolve() in cache.parents and PACKAGE not in cache.parents
    else:
        assert type(locator).__name__ == "PackageInTreeCacheLocator"


#: one law compiled (or loaded) in a fresh interpreter: which of the two it was
_PROBE = textwrap.dedent("""
    import json
    from adaptive_rb.plant import nonlinearities as nl
    value = nl.quantize(0.26, 0.1)
    stats = nl.quantize.stats
    print(json.dumps({"value": value, "hits": sum(stats.cache_hits.values()),
                      "misses": sum(stats.cache_misses.values())}))
""")


def _probe(copy: Path, cache: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(copy), "NUMBA_CACHE_DIR": str(cache)}
    proc = subprocess.run([sys.executable, "-c", _PROBE], env=env, cwd=copy, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _install(copy: Path) -> None:
    """A reinstall's effect on the files: removed, then written anew (new inodes, new mtimes)."""
    shutil.rmtree(copy, ignore_errors=True)
    shutil.copytree(PACKAGE, copy / "adaptive_rb", ignore=shutil.ignore_patterns("__pycache__"))


@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_a_reinstall_of_unchanged_source_loads_the_kernel_and_an_edit_recompiles_it(tmp_path):
    copy, cache = tmp_path / "site", tmp_path / "numba"
    _install(copy)
    first = _probe(copy, cache)
    assert first["misses"] == 1 and first["hits"] == 0  # an empty cache: compiled
    _install(copy)
    again = _probe(copy, cache)
    assert again == {**first, "hits": 1, "misses": 0}  # the same source: loaded, the same value
    # an edit of a module the law does not live in (one that mentions no numba): compiled anew
    cli = copy / "adaptive_rb" / "cli.py"
    cli.write_text(cli.read_text() + "\n# edited\n")
    edited = _probe(copy, cache)
    assert edited["misses"] == 1 and edited["hits"] == 0 and edited["value"] == first["value"]
