"""A controller law is written once (adaptive_rb.terms): replaced at its home, every path runs the new one.

The paths of a sliding-law controller are the term-by-term numpy update (``ctrl.fused = False``),
the fused numba kernel of one plant, the same kernel over a batch (the lockstep simulator) and
the Slotine–Li kernel, which shares the friction, funnel and deadzone rows. Each case runs in a
fresh interpreter with an empty ``NUMBA_CACHE_DIR``, so that every kernel is compiled against the
law it finds at its home.

The shipped run is made once, from a copy of the package into its own cache; the second test then
edits a law's *source* in that copy: numba's own cache checks only
the file of the function it compiled, so the kernel in ``controllers/_fused.py`` would load its
stale machine code and keep the old law; ``adaptive_rb._jit`` stamps every cached kernel with all
the package's compiled sources, so the edit takes effect.
"""
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("numba")

#: every case compiles every kernel anew in a fresh interpreter
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parent.parent

#: The Stribeck column of the friction compensator's regressor with exponent 1 instead of 2.
_SUBSTITUTE = textwrap.dedent("""
    import numpy as np
    from adaptive_rb._jit import law
    from adaptive_rb.terms import friction

    @law
    def friction_regressor(w, inv_vs):
        x = w * inv_vs
        E = np.exp(-np.abs(x))
        sgn_w = np.sign(w)
        p1 = E * sgn_w
        return sgn_w - p1, p1, w

    friction.friction_regressor = friction_regressor
""")

#: XY table, adaptive law with friction and deadzone compensation, 0.4 s (the plant in its numpy
#: loop: only the controller's kernels compile); and, with ``slotine=True``, the Slotine-Li law
#: with the same compensators on the 2-link arm, 0.2 s (its friction rows are _fused's).
_LOOP = textwrap.dedent("""
    import json, sys, warnings
    import numpy as np
    {substitute}
    from adaptive_rb.batch import BatchPlant, simulate_batch
    from adaptive_rb.presets import load_preset
    from adaptive_rb.simulate import simulate

    warnings.simplefilter("ignore", RuntimeWarning)
    out = {{}}
    p = load_preset("xy_table")
    for path in ("terms", "fused"):
        ctrl = p.build_controller("adaptive")
        ctrl.fused = path == "fused"
        res = simulate(p.build_plant(), ctrl, p.build_reference(), 0.4, progress=False, compiled=False)
        out[path] = res.u.tolist()
        out[path + "_calls"] = ctrl.fused_calls
    bp = BatchPlant.from_plants([p.build_plant(), p.build_plant()])
    res = simulate_batch(bp, p.build_controller("adaptive"), p.build_reference(), 0.4, record=True,
                         transient=0.1)
    out["batch"] = res.trace["u"][:, 0].tolist()
    if {slotine}:
        arm = load_preset("two_link_arm")
        res = arm.simulate("passivity_robust_adaptive", duration=0.2, progress=False, compiled=False)
        out["slotine_li"] = res.u.tolist()
    json.dump(out, sys.stdout)
""")


def _run(substitute: str, cache: Path, pythonpath: Path | None = None, slotine: bool = True) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    proc = subprocess.run([sys.executable, "-c", _LOOP.format(substitute=substitute, slotine=slotine)], env=env, cwd=cache,
                          capture_output=True, text=True, timeout=1800)  # a hang guard (cold compile, loaded machine)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return {k: np.asarray(v) for k, v in json.loads(proc.stdout).items()}


def _distinct(a: dict, b: dict, key: str) -> float:
    return float(np.max(np.abs(a[key] - b[key])) / np.max(np.abs(a[key])))


class Shipped:
    """The shipped laws, run once from a copy of the package (``copy``) into its own numba cache
    (``cache``): the reference of the substituted run, and the cache the edited-source case reuses."""

    def __init__(self, root: Path):
        self.copy = root / "pkg"
        shutil.copytree(ROOT / "adaptive_rb", self.copy / "adaptive_rb", ignore=shutil.ignore_patterns("__pycache__"))
        for sub in ("urdf", "robots"):
            shutil.copytree(ROOT / sub, self.copy / sub)
        self.cache = root / "cache"
        self.cache.mkdir()
        self.run = _run("", self.cache, pythonpath=self.copy)  # compiles every kernel into the cache


@pytest.fixture(scope="module")
def shipped(tmp_path_factory):
    return Shipped(tmp_path_factory.mktemp("shipped"))


def test_a_substituted_friction_law_changes_the_term_path_the_kernels_and_the_batch(shipped, tmp_path):
    new = _run(_SUBSTITUTE, tmp_path)
    for run in (shipped.run, new):
        assert run["fused_calls"] > 0 and run["terms_calls"] == 0  # each path really ran
        # the paths agree as shipped (ulps of libm against numpy's exp/tanh, amplified by stick–slip)
        np.testing.assert_allclose(run["fused"], run["terms"], rtol=0, atol=1e-6 * np.abs(run["terms"]).max())
        np.testing.assert_allclose(run["batch"], run["fused"], rtol=0, atol=1e-6 * np.abs(run["fused"]).max())
    # and each moved: the Stribeck column changes the feedforward at every reversal
    for key in ("terms", "fused", "batch", "slotine_li"):
        assert _distinct(shipped.run, new, key) > 1e-3, key


def test_an_edited_law_source_is_recompiled_not_loaded_stale_from_the_cache(shipped):
    first = shipped.run  # compiled into shipped.cache from the unedited copy
    source = shipped.copy / "adaptive_rb" / "terms" / "friction.py"
    text = source.read_text()
    assert "E = np.exp(-x * x)" in text
    source.write_text(text.replace("E = np.exp(-x * x)", "E = np.exp(-np.abs(x))", 1))
    edited = _run("", shipped.cache, pythonpath=shipped.copy, slotine=False)  # the same cache directory
    assert _distinct(first, edited, "terms") > 1e-3
    assert _distinct(first, edited, "fused") > 1e-3  # a stale kernel would repeat `first` exactly
    np.testing.assert_allclose(edited["fused"], edited["terms"], rtol=0, atol=1e-6 * np.abs(edited["terms"]).max())
