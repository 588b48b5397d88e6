"""dev.py reinstalls adaptive_rb only when a file it is built from, or the installed copy, changed."""
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def dev():
    spec = importlib.util.spec_from_file_location("dev_under_test", ROOT / "dev.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _checkout(root: Path) -> Path:
    (root / "adaptive_rb" / "terms").mkdir(parents=True)
    (root / "robots").mkdir()
    (root / "urdf").mkdir()
    (root / "pyproject.toml").write_text("[project]\nname = 'adaptive_rb'\n")
    (root / "adaptive_rb" / "__init__.py").write_text("")
    (root / "adaptive_rb" / "terms" / "friction.py").write_text("def law(x):\n    return 2.0 * x\n")
    (root / "robots" / "xy_table.toml").write_text("[plant]\nslope = 1.0\n")
    (root / "urdf" / "xy_table.urdf").write_text("<robot name='xy'/>\n")
    return root


def test_the_source_digest_covers_every_file_the_wheel_is_built_from_and_nothing_else(dev, tmp_path):
    root = _checkout(tmp_path / "co")
    first = dev.source_digest(root)
    assert first == dev.source_digest(root)
    # files rewritten with the same bytes (a checkout, a copy), compiled files and outside folders: no change
    for path in root.rglob("*"):
        if path.is_file():
            path.write_bytes(path.read_bytes())
    (root / "adaptive_rb" / "__pycache__").mkdir()
    (root / "adaptive_rb" / "__pycache__" / "x.cpython-311.pyc").write_bytes(b"\0")
    (root / "adaptive_rb" / "terms" / "friction.pyc").write_bytes(b"\0")
    (root / "benchmarks").mkdir()
    (root / "benchmarks" / "run.py").write_text("print(1)\n")
    assert dev.source_digest(root) == first
    # one byte of a module, of a robot's table, of the URDF, of pyproject, a new file: each a new digest
    seen = {first}
    for rel, text in (("adaptive_rb/terms/friction.py", "def law(x):\n    return 3.0 * x\n"),
                      ("robots/xy_table.toml", "[plant]\nslope = 2.0\n"),
                      ("urdf/xy_table.urdf", "<robot name='xz'/>\n"),
                      ("pyproject.toml", "[project]\nname = 'adaptive-rb'\n"),
                      ("adaptive_rb/terms/new.py", "")):
        (root / rel).write_text(text)
        digest = dev.source_digest(root)
        assert digest not in seen, rel
        seen.add(digest)


def test_the_install_stamp_follows_pips_record_of_the_installed_copy(dev, tmp_path):
    venv = tmp_path / "venv"
    assert dev.install_stamp("abc", venv) is None  # nothing installed: install
    info = venv / "lib" / "python3.11" / "site-packages" / "adaptive_rb-0.1.0.dist-info"
    info.mkdir(parents=True)
    (info / "RECORD").write_text("adaptive_rb/__init__.py,sha256=AAAA,0\n")
    stamp = dev.install_stamp("abc", venv)
    assert stamp.startswith("abc ") and stamp == dev.install_stamp("abc", venv)
    assert dev.install_stamp("abd", venv) != stamp  # the checkout changed
    (info / "RECORD").write_text("adaptive_rb/__init__.py,sha256=BBBB,0\n")  # installed by hand from elsewhere
    assert dev.install_stamp("abc", venv) != stamp
