"""The compiled simulation loop against the Python one, and the kernels it is built from.

``simulate(compiled=True)`` restates the step around Pinocchio (sensor, actuator, Tustin
friction, stick resolution, integrator stages, divergence test, logging) in numba
kernels, in the same order of operations as the numpy code of ``simulate(compiled=False)``
and ``Plant.step``. The claim is equality bit for bit, so these tests use
``assert_array_equal``, not a tolerance: a reordered sum or a different exp would show.
"""
import warnings

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import adaptive_rb as ar
from adaptive_rb.plant import _kernels
from adaptive_rb.controllers import make_controller
from adaptive_rb.model import chain_urdf
from adaptive_rb.plant import Plant, constrained_acceleration
from adaptive_rb.presets import load_preset
from adaptive_rb.reference import Hold, MultiSine
from adaptive_rb.simulate import compiled_loop_applies

FIELDS = ("q", "v", "q_meas", "v_meas", "q_d", "v_d", "a_d", "u", "tau", "friction", "disturbance")


def run_both(preset, controller, duration, integrator, reference=None, **kw):
    plant = preset.build_plant()
    out = []
    for compiled in (False, True):
        ctrl = preset.build_controller(controller, plant=plant)
        ref = reference if reference is not None else preset.build_reference()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            out.append(ar.simulate(plant, ctrl, ref, duration, integrator=integrator, progress=False,
                                   compiled=compiled, **kw))
    return out


def assert_same_log(a, b):
    assert a.n_steps == b.n_steps and a.status == b.status
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.diagnostics.keys() == b.diagnostics.keys()
    for key in a.diagnostics:
        np.testing.assert_array_equal(a.diagnostics[key], b.diagnostics[key], err_msg=key)


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_xy_table_stick_slip_is_bit_identical(integrator):
    """The XY table sticks at every reversal (about one step in eight): the holding-force
    resolution, breakaway and masked stages run in the kernels, on a run that amplifies
    a last-bit difference (negative damping of the Stribeck regime)."""
    p = load_preset("xy_table")
    a, b = run_both(p, "robust_adaptive", 2.0, integrator)
    stuck_steps = np.count_nonzero(np.any(a.v == 0.0, axis=1))
    assert stuck_steps > 100  # the stuck path is exercised, not just the sliding one
    assert_same_log(a, b)


def test_noise_disturbance_substeps_and_sampled_reference_are_bit_identical():
    """Position and velocity noise (one stream, drawn in chunks by the compiled loop), a
    sinusoidal and a step disturbance evaluated at every substep, 3 substeps, and a
    reference without a vectorised ``sample`` (called step by step)."""
    p = load_preset("two_link_arm").with_overrides({
        "plant.sensor.position_noise": [1e-5, 0.0], "plant.sensor.velocity_noise": [1e-3, 2e-3],
        "plant.sensor.velocity": "true", "plant.disturbance.step": [0.3, -0.2],
        "plant.disturbance.step_time": 0.4})
    ref = MultiSine([[0.1, 0.02], [0.15, 0.03]], [0.4, 3.0])
    for integrator in ("euler", "rk4"):
        a, b = run_both(p, "adaptive", 1.5, integrator, reference=ref, substeps=3)
        assert np.any(a.disturbance[-1] != a.disturbance[0])
        assert_same_log(a, b)


@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_panda_held_joints_use_the_same_cholesky_solve():
    """Seven joints, several free while others are held: the M_FF solve of the kernels is
    the one the Python loop calls too (phase 1.3 rad: every joint reverses within 0.5 s)."""
    p = load_preset("panda").with_overrides({"reference.phase": [1.3] * 7})
    a, b = run_both(p, "robust_adaptive", 0.6, "rk4")
    held = np.any(a.v == 0.0, axis=1) & np.any(a.v != 0.0, axis=1)
    assert np.count_nonzero(held) > 10
    assert_same_log(a, b)


def test_frictionless_plant_and_pd_are_bit_identical(two_link_arm):
    plant = Plant(two_link_arm, saturation=ar.Saturation([2.0, 1.0], n_joints=2),
                  sensor=ar.Sensor(2, resolution=[1e-4, 0.0]))
    out = []
    for compiled in (False, True):
        ctrl = make_controller("pd", 2, 1e-3, kp=[80.0, 40.0], kd=[8.0, 4.0])
        out.append(ar.simulate(plant, ctrl, ar.Sinusoid([0.3, 0.2], [2.0, 3.0]), 0.5, integrator="rk4",
                               compiled=compiled))
    assert np.any(np.abs(out[0].u) > np.abs(out[0].tau))  # the saturation acted
    assert_same_log(*out)


@settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), integrator=st.sampled_from(["euler", "rk4"]), substeps=st.integers(1, 3))
def test_random_plants_are_bit_identical(two_link_arm, seed, integrator, substeps):
    """Any mix of the plant's pieces: each of Tustin friction, deadzone, saturation, encoder,
    noise, differenced velocity and disturbance on or off, with random levels, under a
    randomly tuned PD law (0.3 s)."""
    rng = np.random.default_rng(seed)
    on = rng.random(7) < 0.6
    n = 2

    def level(lo, hi):
        return np.exp(rng.uniform(np.log(lo), np.log(hi), n))

    fc = level(0.02, 0.5)
    kw = {
        "friction": ar.TustinFriction(fc, fc * rng.uniform(1.0, 2.0, n), level(1e-3, 0.2), level(1e-3, 0.1),
                                      n_joints=n) if on[0] else None,
        "deadzone": ar.Deadzone(level(0.01, 0.3), -level(0.01, 0.3), n_joints=n,
                                slope_right=rng.uniform(0.8, 1.2, n), slope_left=rng.uniform(0.8, 1.2, n))
        if on[1] else None,
        "saturation": ar.Saturation(level(0.5, 5.0), n_joints=n) if on[2] else None,
        "sensor": ar.Sensor(n, resolution=level(1e-6, 1e-3) * (rng.random(n) < 0.8),
                            position_noise=level(1e-6, 1e-4) if on[4] else 0.0,
                            velocity_noise=level(1e-4, 1e-2) if on[5] else 0.0,
                            velocity="difference" if on[5] and rng.random() < 0.5 else "true",
                            velocity_cutoff=float(rng.uniform(50, 500)), seed=int(rng.integers(100)))
        if on[3] else None,
        "disturbance": ar.Disturbance(n, constant=rng.normal(0, 0.2, n), amplitude=level(0.01, 0.3),
                                      frequency=level(0.5, 20.0), step=rng.normal(0, 0.3, n),
                                      step_time=float(rng.uniform(0, 0.3))) if on[6] else None,
    }
    plant = Plant(two_link_arm, **kw)
    kp, kd = level(5.0, 80.0), level(0.5, 8.0)
    ref = ar.Sinusoid(rng.uniform(0.05, 0.3, n), level(0.5, 10.0), phase=rng.uniform(0, 6.3, n))
    out = []
    for compiled in (False, True):
        ctrl = make_controller("pd", n, 1e-3, kp=kp, kd=kd)
        out.append(ar.simulate(plant, ctrl, ref, 0.3, substeps=substeps, integrator=integrator, progress=False,
                               compiled=compiled))
    assert_same_log(*out)


class Law:
    """A two-joint controller u = law(t, q, v) at 1 kHz, without state or diagnostics."""

    n_joints, dt, diagnostics = 2, 1e-3, {}

    def __init__(self, law):
        self.law = law

    def reset(self):
        pass

    def update(self, t, q, v, ref):
        return self.law(t, q, v)


def _fail_at_0_2(t, q, v):
    if t >= 0.2:
        raise RuntimeError("sensor bus timeout")
    return np.array([1.0, -1.0])


@pytest.mark.parametrize("compiled", [False, True])
def test_divergence_and_bad_commands_keep_the_log_in_both_loops(xy_table, compiled):
    unstable = Law(lambda t, q, v: np.array([2e3 * v[0], 0.0]))  # negative damping
    with pytest.raises(ar.SimulationDiverged, match=r"joint 0 \(x\).*far outside") as info:
        ar.simulate(Plant(xy_table), unstable, Hold([0.0, 0.0]), 10.0, v0=[1e-3, 0.0], compiled=compiled)
    res = info.value.result
    assert 0 < res.n_steps < 10_000 and np.all(np.isfinite(res.q))

    nan_at = Law(lambda t, q, v: np.array([0.0, np.nan if t >= 0.1 else 0.0]))
    with pytest.raises(ar.SimulationDiverged, match=r"non-finite command at joint 1 \(y\), t = 0.1") as info:
        ar.simulate(Plant(xy_table), nan_at, Hold([0.0, 0.0]), 1.0, compiled=compiled)
    assert info.value.result.n_steps == 100


@pytest.mark.parametrize("compiled", [False, True])
def test_an_error_in_user_code_keeps_the_log(xy_table, compiled):
    with pytest.raises(RuntimeError, match="sensor bus timeout") as info:
        ar.simulate(Plant(xy_table), Law(_fail_at_0_2), Hold([0.0, 0.0]), 1.0, compiled=compiled)
    res = info.value.result
    assert res.n_steps == 200 and res.status == "error" and "t = 0.2 s" in res.meta["message"]
    assert np.all(np.isfinite(res.q)) and np.all(res.u == [1.0, -1.0])
    assert any("the log of the 200 steps" in note for note in info.value.__notes__)


def test_compiled_loop_applies_only_where_it_is_exact(two_link_arm):
    lugre = Plant(two_link_arm, friction=ar.LuGreFriction(0.3, 0.45, 0.02, 1e3, 1.0, 0.1, n_joints=2))
    assert compiled_loop_applies(Plant(two_link_arm)) and not compiled_loop_applies(lugre)
    ctrl = make_controller("pd", 2, 1e-3, kp=10.0, kd=1.0)
    with pytest.raises(ValueError, match=r"simulate.compiled=True: the compiled loop .* does not run Plant\.friction "
                                         r"\(LuGreFriction, stage 'lugre'\); the Python loop .* the batch .* run it"):
        ar.simulate(lugre, ctrl, Hold([0.0, 0.0]), 0.01, compiled=True)
    res = ar.simulate(lugre, ctrl, Hold([0.0, 0.0]), 0.01)  # default: the Python loop
    assert res.n_steps == 10


# ----------------------------------------------------------------- kernels
def test_tustin_ufunc_is_the_friction_law():
    fr = ar.TustinFriction([4.0, 0.3], [6.0, 0.45], [1.5, 0.1], [0.01, 0.02], n_joints=2)
    v = np.array([[0.003, -0.05], [-2e-4, 0.2], [1.0, -1e-6]])
    f = _kernels.tustin_sliding(v, np.sign(v), fr.coulomb, fr.static - fr.coulomb, fr.viscous,
                                fr.stribeck_velocity)
    np.testing.assert_allclose(f, fr.force(v), rtol=1e-15, atol=0)
    assert f.shape == v.shape


@pytest.mark.parametrize("robot_name", [pytest.param("panda", marks=pytest.mark.slow), "chain20"])
def test_constrained_solve_matches_a_dense_solve(rng, robot_name):
    """Cholesky of M_FF (7 joints) and the Schur complement of M⁻¹ (20 joints, above
    DENSE_MAX_JOINTS) against numpy's dense solve of the same constrained system."""
    if robot_name == "panda":
        robot = load_preset("panda").build_robot()
    else:
        robot = ar.load_robot(chain_urdf(20, length=0.05, mass=0.1), armature=0.05)
    assert (robot.nv > _kernels.DENSE_MAX_JOINTS) == (robot_name == "chain20")
    model, data = robot.model, robot.data
    for _ in range(20):
        q, v = robot.random_state(rng)
        tau = rng.normal(size=robot.nv)
        stuck = rng.random(robot.nv) < 0.4
        free_idx, stuck_idx = np.flatnonzero(~stuck), np.flatnonzero(stuck)
        a, hold = constrained_acceleration(model, data, q, v, tau, free_idx, stuck_idx)
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        rhs = tau - pin.nonLinearEffects(model, data, q, v)
        expected = np.zeros(robot.nv)
        if free_idx.size:
            expected[free_idx] = np.linalg.solve(M[np.ix_(free_idx, free_idx)], rhs[free_idx])
        np.testing.assert_allclose(a, expected, rtol=1e-9, atol=1e-11 * np.abs(expected).max(initial=1.0))
        assert np.all(a[stuck_idx] == 0.0)
        # the holding forces make the held joints' rows of M q̈ = rhs − f hold
        np.testing.assert_allclose(hold, (rhs - M @ a)[stuck_idx], rtol=1e-9, atol=1e-9 * np.abs(rhs).max())


def test_long_chain_held_steps_are_bit_identical():
    """A 16-joint geared chain (above DENSE_MAX_JOINTS: the M⁻¹ path) with stick–slip, RK4."""
    n = 16
    robot = ar.load_robot(chain_urdf(n, length=0.05, mass=0.1), armature=1.0)
    plant = Plant(robot, friction=ar.TustinFriction(0.2, 0.3, 0.1, 0.02, n_joints=n),
                  deadzone=ar.Deadzone(0.1, -0.1, n_joints=n))
    ref = ar.Sinusoid(np.full(n, 0.05), np.linspace(0.5, 1.5, n), phase=1.3)
    out = []
    for compiled in (False, True):
        ctrl = make_controller("adaptive", n, 1e-3, slope=10.0, feedback_gain=30.0, friction_velocity="desired",
                               stribeck_velocity=0.02, deadzone_leakage=0.05)
        out.append(ar.simulate(plant, ctrl, ref, 0.5, integrator="rk4", progress=False, compiled=compiled))
    held = np.any(out[0].v == 0.0, axis=1) & np.any(out[0].v != 0.0, axis=1)
    assert np.count_nonzero(held) > 50
    assert_same_log(*out)


def test_constrained_solve_reports_a_singular_mass_matrix():
    M = np.array([[1.0, 1.0], [1.0, 1.0]])
    a, hold = np.empty(2), np.empty(0)
    none = np.array([], dtype=np.int64)
    assert not _kernels.constrained_solve(M, np.ones(2), np.array([0, 1]), none, a, hold, False)


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_reversals_inside_a_step_are_bit_identical(integrator):
    """A block reversing under a 120 N sinusoid (F_s = 6 N), 3 substeps of a 4 ms period: every
    reversal is located inside a step by trial integrations, in the kernels and in Plant.step."""
    block = """<robot name="block"><link name="ground"/>
      <link name="block"><inertial><mass value="10"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0"
        iyz="0"/></inertial></link>
      <joint name="x" type="prismatic"><parent link="ground"/><child link="block"/><axis xyz="1 0 0"/>
        <limit lower="-10" upper="10" effort="1000" velocity="10"/></joint></robot>"""
    plant = Plant(ar.load_robot(block), friction=ar.TustinFriction(4.0, 6.0, 1.0, 0.1, n_joints=1))
    law = Law(lambda t, q, v: np.array([120.0 * np.sin(4 * np.pi * t)]))
    law.n_joints, law.dt = 1, 4e-3
    out = [ar.simulate(plant, law, Hold([0.0]), 1.0, substeps=3, integrator=integrator, v0=[-0.95],
                       compiled=compiled) for compiled in (False, True)]
    v = out[0].v[:, 0]
    assert np.count_nonzero(np.diff(np.sign(v[v != 0.0]))) == 4
    assert_same_log(*out)
