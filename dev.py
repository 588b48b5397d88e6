#!/usr/bin/env python3
"""Quickstart driver that needs nothing but Python 3.

    python3 dev.py demo    # build .venv, install adaptive_rb, reproduce the paper's XY-table table (12 controllers)
    python3 dev.py test    # build .venv, install adaptive_rb (a regular install), run the default test tier
                           # (every test not marked slow); `test --all` runs the whole suite, `test -m slow`
                           # the slow tier alone; other arguments go to pytest
    python3 dev.py bench   # the benchmark command (benchmarks/run.py)
    python3 dev.py study   # the README's funnel and compensation figures (benchmarks/funnel_study.py)
    python3 dev.py docs    # the documentation site (mkdocs, API reference from the docstrings) into site/,
                           # warnings as errors; `docs serve` serves it on localhost
    python3 dev.py run ARGS  # the command line, `adaptive-rb ARGS`, from .venv (e.g. `run compare ur10`)

`adaptive-rb` itself is installed in .venv/bin, which is not on the PATH: activate the
environment (`. .venv/bin/activate`; Windows: `.venv\\Scripts\\activate`) to type `adaptive-rb ...`,
or call `.venv/bin/adaptive-rb ...` or `python3 dev.py run ...`.

The first call creates ``.venv`` beside this file and installs the package with
its test and plot extras from PyPI; later calls reinstall only the package, and only when a file
it is built from changed (or something else was installed in its place).
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
PY = BIN / ("python.exe" if os.name == "nt" else "python")
STAMP = VENV / ".installed"
SOURCE_STAMP = VENV / ".installed-source"
#: what the wheel is built from: the metadata files and the folders of pyproject's [tool.setuptools] packages
BUILD_FILES = ("pyproject.toml", "README.md", "setup.py", "setup.cfg", "MANIFEST.in")
BUILD_FOLDERS = ("adaptive_rb", "urdf", "robots")
EXTRAS = {"docs": "docs", "bench": "bench"}
DEMO_CONTROLLERS = ("pd,pid,model_based,sliding_mode,adaptive_no_comp,adaptive,robust_adaptive,adaptive_gain_matched,"
                    "dob,adrc,passivity_adaptive,passivity_robust_adaptive")


def sh(*cmd, **kw) -> None:
    print("+", " ".join(str(c) for c in cmd), file=sys.stderr, flush=True)
    subprocess.run([str(c) for c in cmd], check=True, **kw)


def phase(text: str) -> None:
    print(f"[dev.py] {text}", file=sys.stderr, flush=True)


def ensure_env() -> None:
    if not PY.exists():
        phase(f"1/3 creating the virtual environment {VENV}")
        venv.EnvBuilder(with_pip=True).create(VENV)
    source = source_digest()  # before pip builds: an edit made during the install is seen next time
    if not STAMP.exists() or STAMP.stat().st_mtime < (ROOT / "pyproject.toml").stat().st_mtime:
        phase("2/3 upgrading pip")
        sh(PY, "-m", "pip", "install", "-q", "--upgrade", "pip")
        phase("3/3 installing adaptive_rb and its dependencies from PyPI (pinocchio, numba, ...: a few minutes "
              "the first time; pip reports each package)")
        clear_build_dir()
        # --no-compile: pip would byte-compile every module of every dependency (about 20 CPU-s, half the
        # install); Python compiles, once, only those a run imports
        sh(PY, "-m", "pip", "install", "--progress-bar", "off", "--no-compile", f"{ROOT}[test,plot]")
        STAMP.touch()
        phase(f"installed; `adaptive-rb` is in {BIN}, not on the PATH: `. {VENV.relative_to(ROOT)}/bin/activate` "
              f"to use it by name, or `python3 dev.py run ARGS`")
        write_install_stamp(source)
    elif SOURCE_STAMP.exists() and SOURCE_STAMP.read_text() == install_stamp(source):
        phase("adaptive_rb is installed from this checkout's files as they are: not reinstalled")
    else:  # the dependencies are in place: refresh adaptive_rb itself (a regular, non-editable install)
        clear_build_dir()
        sh(PY, "-m", "pip", "install", "-q", "--no-deps", "--force-reinstall", str(ROOT))
        write_install_stamp(source)


def clear_build_dir() -> None:
    """Remove setuptools' in-tree ``build/`` before pip builds: it copies the package into build/lib but never
    deletes there a module the checkout no longer has, so a moved or deleted module would be installed again."""
    shutil.rmtree(ROOT / "build", ignore_errors=True)


def write_install_stamp(source: str) -> None:
    stamp = install_stamp(source)
    if stamp is None:  # pip left no single record of adaptive_rb: the next call installs again
        SOURCE_STAMP.unlink(missing_ok=True)
    else:
        SOURCE_STAMP.write_text(stamp)


def source_digest(root: Path = ROOT) -> str:
    """SHA-256 of the paths and contents of every file the wheel is built from (any file of the
    package folders, not only the modules; compiled files and __pycache__ left out)."""
    h = hashlib.sha256()
    files = [root / name for name in BUILD_FILES if (root / name).is_file()]
    for folder in BUILD_FOLDERS:
        files += sorted(p for p in (root / folder).rglob("*")
                        if p.is_file() and "__pycache__" not in p.parts and p.suffix not in (".pyc", ".pyo"))
    for path in files:
        data = path.read_bytes()
        h.update(f"{path.relative_to(root).as_posix()}:{len(data)}\n".encode())
        h.update(data)
    return h.hexdigest()


def install_stamp(source: str, venv: Path = VENV) -> str | None:
    """``source`` (the checkout's :func:`source_digest`) and the SHA-256 of pip's RECORD of the
    installed adaptive_rb, or None when it is not installed. A `pip install` by hand of anything
    else rewrites RECORD, so the stamp written after dev.py's last install no longer matches."""
    records = {p.resolve() for p in venv.glob("[Ll]ib*/**/site-packages/adaptive_rb-*.dist-info/RECORD")}
    if len(records) != 1:
        return None
    return f"{source} {hashlib.sha256(records.pop().read_bytes()).hexdigest()}\n"


def main(argv: list[str]) -> int:
    task = argv[0] if argv else "help"
    if task not in ("demo", "test", "bench", "study", "docs", "run"):
        print(__doc__)
        return 0 if task == "help" else 2
    ensure_env()
    if task in EXTRAS:  # the task's own extra (mkdocs for docs, mujoco for the benchmark's peer column)
        stamp = VENV / f".installed-{EXTRAS[task]}"
        if not stamp.exists() or stamp.stat().st_mtime < (ROOT / "pyproject.toml").stat().st_mtime:
            sh(PY, "-m", "pip", "install", "-q", f"{ROOT}[{EXTRAS[task]}]")
            stamp.touch()
    try:
        if task == "run":  # the command line as `adaptive-rb ARGS` would run it, without activating .venv
            return subprocess.run([str(BIN / "adaptive-rb"), *argv[1:]]).returncode
        if task == "demo":
            # the README's Table 2 command: all twelve controllers (a later --controllers of the caller's wins)
            sh(BIN / "adaptive-rb", "compare", "xy_table", "--controllers", DEMO_CONTROLLERS, *argv[1:])
        elif task == "test":
            # from tests/, so the installed package (not the checkout) is what gets imported; --all: an empty
            # marker expression, which overrides pyproject's -m "not slow"
            args = [a for a in argv[1:] if a != "--all"]
            if len(args) < len(argv) - 1:
                args = ["-m", "", *args]
            sh(PY, "-m", "pytest", "-q", "-p", "no:cacheprovider", *args, cwd=ROOT / "tests")
        elif task == "bench":
            sh(PY, ROOT / "benchmarks" / "run.py", *argv[1:])
        elif task == "docs":
            mode = argv[1:2] == ["serve"]
            sh(BIN / "mkdocs", "serve" if mode else "build", "--strict", *argv[1 + mode:], cwd=ROOT,
               env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
        else:
            sh(PY, ROOT / "benchmarks" / "funnel_study.py", *argv[1:])
    except subprocess.CalledProcessError as exc:
        return exc.returncode
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
