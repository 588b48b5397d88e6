"""Every dotted name ``adaptive_rb.x.y`` written in the package, the docs, the README, the examples and the
benchmarks names a module or an attribute that exists: a module moved or renamed leaves no reference behind
(a docstring's ``:mod:`` role, a ``::: adaptive_rb.x`` page, a comment, an error message)."""
import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: a dotted name not preceded by a word, a dot, a slash or a dash (not a file path) and not followed by one
REFERENCE = re.compile(r"(?<![\w./-])adaptive_rb(?:\.[A-Za-z_]\w*)+(?![\w/-])")
#: names written on purpose that are not importable, each with why
NOT_IMPORTABLE = {
    "adaptive_rb.benchmark": "benchmarks/input_copies.py gives its controller this __module__ to pass as shipped",
}


def sources():
    for pattern in ("adaptive_rb/**/*.py", "docs/**/*.md", "examples/*.py", "benchmarks/*.py"):
        yield from sorted(ROOT.glob(pattern))
    yield ROOT / "mkdocs.yml"
    yield ROOT / "README.md"


def references():
    """{dotted name: ["file:line", ...]} over :func:`sources`."""
    found = {}
    for path in sources():
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            for m in REFERENCE.finditer(line):
                found.setdefault(m.group(0), []).append(f"{path.relative_to(ROOT).as_posix()}:{n}")
    return found


def resolves(name: str) -> bool:
    """The longest importable module prefix of ``name``, then an attribute for each remaining part."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for part in parts[i:]:
            if not hasattr(obj, part):
                return False
            obj = getattr(obj, part)
        return True
    return False


def test_every_dotted_reference_names_a_module_or_attribute_that_exists():
    found = references()
    assert len(found) > 50 and "adaptive_rb.plant.nonlinearities" in found  # the scan sees the references
    stale = {name: where[:3] for name, where in found.items() if name not in NOT_IMPORTABLE and not resolves(name)}
    assert stale == {}, f"references to no module or attribute (first places): {stale}"


@pytest.mark.parametrize("name, expected", [("adaptive_rb.plant.rigid.Plant", True), ("adaptive_rb.plant.Plant", True),
                                            ("adaptive_rb.nonlinearities", False),
                                            ("adaptive_rb.batch.plants.BatchPlant", False),
                                            ("adaptive_rb.plant.stages.NO_SUCH_NAME", False)])
def test_the_resolver_tells_a_moved_module_from_a_present_one(name, expected):
    assert resolves(name) is expected


def test_the_scanner_skips_paths_and_schema_ids():
    line = "adaptive_rb/plant/rigid.py, adaptive_rb.experiment/1, tests.adaptive_rb.x, `adaptive_rb.plant.stages`"
    assert [m.group(0) for m in REFERENCE.finditer(line)] == ["adaptive_rb.plant.stages"]
