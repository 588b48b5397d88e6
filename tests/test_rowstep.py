"""The batch's compiled per-run stick–slip step equals its vectorised numpy path, number for number."""
import numpy as np
import pytest

from adaptive_rb.plant import _kernels
from adaptive_rb.plant.batch_dynamics import BatchDynamics
from adaptive_rb.montecarlo import draw_plants
from adaptive_rb.presets import load_preset

pytestmark = pytest.mark.skipif(not _kernels.AVAILABLE, reason="the compiled step needs numba")


def _drive(preset_name, integrator, runs, steps, h, scale, seed=2):
    """Step a batch of drawn plants under sinusoidal torques around the static friction (they stick, break
    away and reverse inside steps), once compiled, once vectorised; one run frozen halfway."""
    p = load_preset(preset_name)
    bp = draw_plants(p, runs, 0.3, seed=seed).batch_plant(p)
    out = []
    for compiled in (True, False):
        dyn = BatchDynamics(bp)
        assert dyn.compiled  # numba present and the ModelPool path
        assert dyn.constant_mass == (preset_name == "xy_table")  # prismatic joints only
        dyn.compiled = compiled
        B, n = bp.batch, bp.n_joints
        rng = np.random.default_rng(seed)
        amp = scale * bp.static * rng.uniform(0.5, 1.5, (B, n))
        freq = rng.uniform(3.0, 12.0, (B, n))
        robot = bp.robot
        q = np.tile(robot.neutral(), (B, 1))
        v = np.zeros((B, n))
        stuck, direction = v == 0.0, np.sign(v)
        active = np.ones(B, bool)
        trace, changes, held = [], 0, 0
        for k in range(steps):
            if k == steps // 2:
                active[1] = False
            g = np.array([robot.gravity(q[r]) for r in range(B)]) if scale < 1.0 else 0.0
            tau = g + amp * np.sin(2 * np.pi * freq * k * h)
            q, v, _, new_stuck, direction = dyn.step(q, v, None, stuck, direction, tau, h, integrator, active)
            changes += int((new_stuck != stuck).sum())
            held += int((new_stuck.sum(axis=1) >= 2).sum())
            stuck = new_stuck
            trace.append((q.copy(), v.copy(), stuck.copy(), direction.copy()))
        out.append((trace, changes, held))
    return out


@pytest.mark.parametrize("integrator", ["rk4", "euler"])
# The XY table holds at most one joint while the other moves (a division), and its M is constant (both
# joints prismatic), so the compiled step reuses the M⁻¹ columns of a segment's start at every stage
# where numpy recomputes them: the same numbers (asserted exactly). The UR5
# holds several at once; their holding forces are solved by Gaussian elimination in the compiled step
# and by LAPACK's LU in numpy: round-off (measured 6e-17 in q, 4e-18 in v over 200 steps).
@pytest.mark.parametrize("preset_name,scale,steps,rtol", [("xy_table", 1.3, 400, 0.0), ("ur5", 1.0, 200, 1e-12)])
def test_compiled_rows_equal_vectorised(preset_name, integrator, scale, steps, rtol):
    (fast, changes, held), (slow, _, _) = _drive(preset_name, integrator, 5, steps, 1e-3, scale)
    assert changes >= 20  # joints stuck and released many times: the resolution and reversal search ran
    if preset_name == "ur5":
        assert held > 0  # several joints held at once: the holding forces solve a system, not a division
    q_scale = max(np.abs(t[0]).max() for t in slow)
    v_scale = max(np.abs(t[1]).max() for t in slow)
    for (qa, va, sa, da), (qb, vb, sb, db) in zip(fast, slow):
        np.testing.assert_allclose(qa, qb, rtol=0, atol=rtol * q_scale)
        np.testing.assert_allclose(va, vb, rtol=0, atol=rtol * v_scale)
        np.testing.assert_array_equal(sa, sb)
        np.testing.assert_array_equal(da, db)
