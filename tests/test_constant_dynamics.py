"""The batch's constant-dynamics path (every joint prismatic: q̈ = M⁻¹ (τ/α − b) from Pinocchio's M⁻¹ and
bias computed once) equals its ABA path, and a robot with a turning joint takes the general path."""
import warnings

import numpy as np
import pytest

import adaptive_rb.batch.lockstep as lockstep
from adaptive_rb.batch import BatchPlant, simulate_batch
from adaptive_rb.model import load_robot
from adaptive_rb.montecarlo import draw_plants
from adaptive_rb.plant.batch import constant_inertia
from adaptive_rb.plant.batch_dynamics import BatchDynamics, constant_dynamics
from adaptive_rb.presets import load_preset

#: Round-off of two exact algorithms in double precision (ABA's recursion against one product with M⁻¹
#: from Pinocchio's own factorisation): ~1e-16 of a signal's size per call, 1e-12 leaves four decades.
TOL = 1e-12


def _chain_urdf(third: str = "prismatic") -> str:
    """Three joints along x, y and an unaligned axis (a fixed rotation between), masses on every link;
    ``third``: the third joint's type."""
    def link(name, mass, com, ixx, iyy, izz):
        return (f'<link name="{name}"><inertial><origin xyz="{com}" rpy="0 0 0"/><mass value="{mass}"/>'
                f'<inertia ixx="{ixx}" ixy="0.001" ixz="0" iyy="{iyy}" iyz="0.0005" izz="{izz}"/></inertial></link>')

    def joint(name, kind, parent, child, xyz, rpy, axis):
        return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
                f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>'
                f'<limit lower="-1.0" upper="1.0" effort="100" velocity="2"/></joint>')
    return "\n".join([
        '<?xml version="1.0"?>', '<robot name="prismatic3">', '<link name="base"/>',
        joint("jx", "prismatic", "base", "a", "0 0 0.1", "0 0 0", "1 0 0"), link("a", 4.0, "0.05 0 0", 0.03, 0.03, 0.04),
        joint("jy", "prismatic", "a", "b", "0.1 0 0", "0.3 0 0.2", "0 1 0"), link("b", 2.5, "0 0.02 0.03", 0.015, 0.02, 0.012),
        joint("jz", third, "b", "c", "0 0.1 0", "0 0.4 0", "0.3 0.5 0.81"), link("c", 1.2, "0.01 0.02 0.05", 0.005, 0.005, 0.006),
        "</robot>"])


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    path = tmp_path_factory.mktemp("chain") / "prismatic3.urdf"
    path.write_text(_chain_urdf())
    return load_robot(path, armature=[0.5, 0.3, 0.2])


def _plant(robot, runs=4, seed=0):
    """Tustin friction drawn per run and an inertia scale α per run (the Monte-Carlo fast path)."""
    rng = np.random.default_rng(seed)
    n = robot.nv
    coulomb = rng.uniform(0.5, 2.0, (runs, n))
    return BatchPlant(robot, runs, friction="tustin", coulomb=coulomb, static=coulomb * rng.uniform(1.2, 1.8, (runs, n)),
                      viscous=rng.uniform(0.1, 1.0, (runs, n)), stribeck_velocity=rng.uniform(1e-3, 1e-2, (runs, n)),
                      inertia_scale=rng.uniform(0.7, 1.3, runs), num_threads=1)


def test_the_presets_and_the_generated_chain_are_decided_from_their_joint_types(chain, tmp_path):
    assert constant_inertia(load_preset("xy_table").build_robot().model)
    assert constant_inertia(chain.model)
    assert [j.shortname() for j in list(chain.model.joints)[1:]] == ["JointModelPX", "JointModelPY",
                                                                     "JointModelPrismaticUnaligned"]
    assert not constant_inertia(load_preset("two_link_arm").build_robot().model)
    path = tmp_path / "one_revolute.urdf"
    path.write_text(_chain_urdf(third="revolute"))
    turning = load_robot(path)
    assert not constant_inertia(turning.model)  # one revolute joint: the general path
    assert _plant(turning).dynamics_path == "abaInParallel"
    dyn = BatchDynamics(_plant(turning))
    assert dyn.constant is False
    with pytest.raises(ValueError, match="constant can be True only on the 'constant' dynamics path.*'abaInParallel'"):
        dyn.constant = True  # its M⁻¹ would be a stand-in: refused, not used
    with pytest.raises(ValueError, match="constant_dynamics: the model's M depends on q"):
        constant_dynamics(turning.model)
    plant = _plant(chain)
    assert plant.dynamics_path == "constant" and BatchDynamics(plant).constant
    exact = BatchPlant(chain, 2, friction="tustin", coulomb=1.0, static=1.5, stick_solver="exact", num_threads=1)
    assert exact.dynamics_path == "abaInParallel"  # "exact": Plant's arithmetic, ABA kept
    draws = draw_plants(load_preset("xy_table"), 3, 0.3, seed=0)
    assert draws.batch_plant("xy_table").dynamics_path == "constant"


@pytest.mark.parametrize("which", ["xy_table", "chain"])
@pytest.mark.parametrize("seed", range(5))
def test_constant_accelerations_and_columns_equal_abas(which, seed, chain):
    robot = load_preset("xy_table").build_robot() if which == "xy_table" else chain
    dyn = BatchDynamics(_plant(robot, runs=50, seed=seed))
    assert dyn.constant
    rng = np.random.default_rng(seed)
    n = robot.nv
    q = rng.uniform(-0.5, 0.5, (50, n))
    v = rng.uniform(-1.0, 1.0, (50, n))
    tau = rng.normal(scale=20.0, size=(50, n))
    rows = np.arange(50)
    fast = dyn.aba(rows, q, v, tau)
    dyn.constant = False
    slow = dyn.aba(rows, q, v, tau)
    np.testing.assert_allclose(fast, slow, rtol=0, atol=TOL * np.abs(slow).max())
    stuck = rng.uniform(size=(50, n)) < 0.5
    cols_slow = dyn.minv_columns(q, stuck)
    dyn.constant = True
    cols_fast = dyn.minv_columns(q, stuck)
    np.testing.assert_array_equal(cols_fast == 0.0, cols_slow == 0.0)
    np.testing.assert_allclose(cols_fast, cols_slow, rtol=0, atol=TOL * np.abs(cols_slow).max())
    if which == "chain":
        assert np.abs(dyn.bias).max() > 1.0  # gravity acts on the unaligned joint: the bias is exercised
        assert np.abs(dyn.minv - np.diag(np.diag(dyn.minv))).max() > 1e-3  # and M couples the joints


def _steps(dyn, compiled, integrator, gravity, steps=300, h=1e-3, seed=3):
    """Torques around the static friction (the joints stick, break away and reverse inside steps)."""
    p = dyn.p
    dyn.compiled = dyn.compiled and compiled
    rng = np.random.default_rng(seed)
    B, n = p.batch, p.n_joints
    amp = 1.3 * p.static * rng.uniform(0.5, 1.5, (B, n))
    freq = rng.uniform(3.0, 12.0, (B, n))
    q, v = np.zeros((B, n)), np.zeros((B, n))
    stuck, direction, active = np.ones((B, n), bool), np.zeros((B, n)), np.ones(B, bool)
    g = gravity * p.inertia_scale[:, None]  # held against gravity, as a controller would
    trace, changes = [], 0
    for k in range(steps):
        tau = g + amp * np.sin(2 * np.pi * freq * k * h)
        q, v, _, new, direction = dyn.step(q, v, None, stuck, direction, tau, h, integrator, active)
        changes += int((new != stuck).sum())
        stuck = new
        trace.append((q.copy(), v.copy(), stuck.copy()))
    return trace, changes


@pytest.mark.parametrize("integrator", ["rk4", "euler"])
@pytest.mark.parametrize("compiled", [True, False])
def test_the_stick_slip_step_on_constant_dynamics_equals_aba(chain, integrator, compiled):
    plant = _plant(chain, runs=5, seed=1)
    gravity = chain.gravity(chain.neutral())
    fast, changes = _steps(BatchDynamics(plant), compiled, integrator, gravity)
    ref = BatchDynamics(plant)
    ref.constant = False
    slow, _ = _steps(ref, compiled, integrator, gravity)
    assert changes >= 20  # the resolution, breakaway and reversal search ran
    q_scale = max(np.abs(t[0]).max() for t in slow)
    v_scale = max(np.abs(t[1]).max() for t in slow)
    for (qa, va, sa), (qb, vb, sb) in zip(fast, slow):
        np.testing.assert_allclose(qa, qb, rtol=0, atol=TOL * q_scale)
        np.testing.assert_allclose(va, vb, rtol=0, atol=TOL * v_scale)
        np.testing.assert_array_equal(sa, sb)


def test_the_xy_study_batch_on_constant_dynamics_equals_aba(monkeypatch):
    p = load_preset("xy_table")
    bp = draw_plants(p, 6, 0.3, seed=0).batch_plant(p)
    out = {}
    for constant in (True, False):
        def dynamics(plant, constant=constant):
            d = BatchDynamics(plant)
            d.constant = d.constant and constant
            return d
        monkeypatch.setattr(lockstep, "BatchDynamics", dynamics)
        ctrl = p.build_controller("robust_adaptive", plant=p.build_plant())
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            out[constant] = simulate_batch(bp, ctrl, p.build_reference(), 0.5, record=True, transient=0.1)
    for key in ("q", "v", "u"):
        want = out[False].trace[key]
        np.testing.assert_allclose(out[True].trace[key], want, rtol=0, atol=TOL * np.abs(want).max(), err_msg=key)
    np.testing.assert_allclose(out[True].rms_error, out[False].rms_error, rtol=TOL)
