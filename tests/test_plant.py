"""Plant and simulator physics: energy, convergence order, stick-slip, nonlinearities, failure handling."""
import numpy as np
import pytest
from hypothesis import given, strategies as st

import adaptive_rb as ar
from adaptive_rb.controllers import PDController
from adaptive_rb.plant import Plant
from adaptive_rb.reference import Hold

BLOCK = """<robot name="block">
  <link name="ground"/>
  <link name="block"><inertial><mass value="{m}"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="x" type="prismatic"><parent link="ground"/><child link="block"/>
    <axis xyz="1 0 0"/><limit lower="-10" upper="10" effort="1000" velocity="10"/></joint>
</robot>"""


class Constant:
    """Open-loop command u(t) = f(t) (a 'controller' that ignores the state)."""

    def __init__(self, fn, n, dt=1e-3):
        self.fn, self.n_joints, self.dt = fn, n, dt

    def reset(self):
        pass

    def update(self, t, q, v, ref):
        return np.asarray(self.fn(t), dtype=float)

    @property
    def diagnostics(self):
        return {}


def block_plant(m=2.0, fc=4.0, fs=6.0, fv=0.0, vs=0.01):
    robot = ar.load_robot(BLOCK.format(m=m))
    return Plant(robot, friction=ar.TustinFriction(fc, fs, fv, vs, n_joints=1))


def run_block(plant, fn, duration, dt=1e-3, substeps=1, integrator="rk4"):
    return ar.simulate(plant, Constant(fn, 1, dt), Hold([0.0]), duration, substeps=substeps,
                       integrator=integrator)


# ----------------------------------------------------------------- energy
def test_unactuated_double_pendulum_conserves_energy_rk4(two_link_arm):
    """Frictionless 2-link arm released from rest: |ΔE| / E_swing ≤ 1e-6 over 10 s at h = 1 ms.

    RK4's local error is O(h⁵); at h = 1 ms the global energy drift over 10 s of a
    swing with periods ~1 s is ~1e-8 relative, so 1e-6 leaves margin yet fails for
    a second-order method or a wrong force.
    """
    plant = Plant(two_link_arm)
    state = plant.initial_state([0.8, -0.4], [0.0, 0.0])
    e0 = two_link_arm.energy(state.q, state.v)
    zero = np.zeros(2)
    energies = []
    for _ in range(10_000):
        state, _ = plant.step(state, zero, 1e-3, "rk4")
        energies.append(two_link_arm.energy(state.q, state.v))
    swing = e0 - two_link_arm.energy([-np.pi / 2, 0.0], zero)  # energy range available
    drift = np.max(np.abs(np.array(energies) - e0)) / swing
    assert drift < 1e-6, drift
    assert np.ptp(np.array(energies)) > 0  # it did move


def _final_state(plant, h, integrator, T=1.0):
    state = plant.initial_state([0.8, -0.4], [0.3, 0.0])
    tau = np.array([1.0, 0.2])
    for _ in range(int(round(T / h))):
        state, _ = plant.step(state, tau, h, integrator)
    return np.concatenate([state.q, state.v])


def test_semi_implicit_euler_converges_at_first_order(two_link_arm):
    plant = Plant(two_link_arm)
    ref = _final_state(plant, 1e-3 / 32, "rk4")
    errs = [np.max(np.abs(_final_state(plant, h, "euler") - ref)) for h in (0.004, 0.002, 0.001)]
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    assert all(1.7 < r < 2.3 for r in ratios), ratios  # halving h halves the error


def test_rk4_converges_at_fourth_order(two_link_arm):
    plant = Plant(two_link_arm)
    ref = _final_state(plant, 1e-3 / 32, "rk4")
    errs = [np.max(np.abs(_final_state(plant, h, "rk4") - ref)) for h in (0.002, 0.001, 0.0005)]
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    # halving h cuts the error about 2⁴ = 16× (measured 13.9 and 15.0, nearing 16 as h → 0)
    assert all(13 < r < 19 for r in ratios), ratios


# ------------------------------------------------------------ stick-slip
def test_block_below_static_friction_stays_stuck():
    plant = block_plant(fc=4.0, fs=6.0)
    res = run_block(plant, lambda t: [5.9], 2.0)
    assert np.all(res.q == 0.0) and np.all(res.v == 0.0)
    np.testing.assert_allclose(res.friction[:, 0], 5.9)  # friction holds exactly the applied force


@pytest.mark.parametrize("integrator", ["rk4", "euler"])
def test_block_above_static_friction_accelerates_at_tau_minus_coulomb_over_m(integrator):
    m, fc, fs, push = 2.0, 4.0, 6.0, 7.0
    plant = block_plant(m=m, fc=fc, fs=fs, vs=0.01)
    res = run_block(plant, lambda t: [push], 1.0, integrator=integrator)
    fast = res.v[:, 0] > 0.1  # ≫ v_s: Stribeck term e^{-100} negligible
    slope = np.polyfit(res.t[fast], res.v[fast, 0], 1)[0]
    np.testing.assert_allclose(slope, (push - fc) / m, rtol=1e-6)


@pytest.mark.parametrize("substeps", [1, 10])
def test_released_block_comes_to_rest_and_stays(substeps):
    plant = block_plant(m=2.0, fc=4.0, fs=6.0, vs=0.01)
    res = run_block(plant, lambda t: [8.0 if t < 0.5 else 0.0], 2.0, substeps=substeps)
    v = res.v[:, 0]
    stop = np.flatnonzero((res.t > 0.5) & (v == 0.0))[0]
    # decelerates at F_c/m (≈ F_s/m at the very end) from v(0.5): stops within v/(F_c/m)
    v_release = v[res.t >= 0.5][0]
    assert res.t[stop] - 0.5 <= v_release / (4.0 / 2.0) + 2e-3
    assert np.all(v[stop:] == 0.0)                      # stays: no chatter around v = 0
    assert np.all(res.q[stop:, 0] == res.q[stop, 0])
    assert np.all(v[: stop] >= 0.0)                     # never reversed


def test_reversal_needs_breakaway_no_chatter():
    """Sinusoidal push of amplitude 10 N (F_s = 6 N): v changes sign only at the reversals."""
    plant = block_plant(m=1.0, fc=4.0, fs=6.0, fv=1.0, vs=0.01)
    res = run_block(plant, lambda t: [10.0 * np.sin(2 * np.pi * t)], 3.0)
    v = res.v[:, 0]
    moving_sign = np.sign(v[v != 0.0])
    flips = np.count_nonzero(np.diff(moving_sign))
    assert flips == 5  # 3 periods: 6 half-cycles, 5 reversals
    stuck = v == 0.0
    assert np.count_nonzero(stuck[1:]) >= 5            # it stops at every reversal ...
    held = stuck[:-1] & stuck[1:]                      # ... and stays through a step only while |u| ≤ F_s
    assert np.all(np.abs(res.u[:-1][held, 0]) <= 6.0)
    assert np.count_nonzero(held) > 0


def event_driven_block(m, fc, fs, fv, vs, force, T, N, q0, v0):
    """q at t = kT, k = 0..N−1, of the block under the force held over each period T (what
    simulate applies): the exact motion between the events, from scipy's DOP853 at rtol 1e-13
    with an event at v = 0. Sliding with σ: m v̇ = F − σ (F_c + (F_s − F_c) e^{−(v/v_s)²}) − F_v v;
    at v = 0 the block reverses (σ = sgn F) if |F| > F_s, else it is held for the rest of the
    period; a held block breaks away at the start of a period with |F| > F_s."""
    from scipy.integrate import solve_ivp

    q, v, sig = q0, v0, float(np.sign(v0))
    out = []
    for k in range(N):
        out.append(q)
        F, t = force(k * T), 0.0
        while True:
            if sig == 0.0:
                if abs(F) <= fs:
                    break  # held until the next period
                sig = float(np.sign(F))

            def rhs(_, y, sig=sig):
                return [y[1], (F - sig * (fc + (fs - fc) * np.exp(-(y[1] / vs) ** 2)) - fv * y[1]) / m]

            def stop(_, y):
                return y[1]

            stop.terminal, stop.direction = True, -sig  # v reaching 0 from the side it moves on
            sol = solve_ivp(rhs, (t, T), [q, v], method="DOP853", rtol=1e-13, atol=1e-15, events=stop)
            if sol.status != 1:
                q, v = sol.y[0, -1], sol.y[1, -1]
                break
            t, q, v, sig = sol.t_events[0][0], sol.y_events[0][0][0], 0.0, 0.0
    return np.array(out)


@pytest.mark.parametrize("integrator, low, high", [("rk4", 2**3.5, np.inf), ("euler", 1.8, 2.2)])
def test_reversals_converge_at_the_integrators_order(integrator, low, high):
    """A 10 kg block with Tustin friction under a 120 N, 2 Hz sinusoid held over 4 ms periods,
    sliding from v0 = −A/(mω): it reverses four times in 1 s, each time with |F| ≈ 114 N ≫ F_s,
    inside a step. Against the event-driven reference, halving h (4, 2, 1, 0.5 ms: 1–8 substeps)
    must cut the largest error in q by the integrator's factor: RK4 more than 2^3.5 (measured
    2^5.2, 2^4.5, 2^5.5, from 3.1e-8 m to 8.7e-13 m), semi-implicit Euler 2 ± 0.2 (measured 1.98,
    2.00, 2.00). Holding the joint until the next step instead loses up to a step per reversal:
    1e-2 m errors and orders 0–1.5 for both. v_s = 0.1 m/s keeps the Stribeck transient
    (v_s/q̈ ≈ 9 ms) resolved at these steps."""
    m, fc, fs, fv, vs, A, w, T, N = 10.0, 4.0, 6.0, 1.0, 0.1, 120.0, 4 * np.pi, 4e-3, 250
    v0 = -A / (m * w)
    force = lambda t: A * np.sin(w * t)  # noqa: E731
    ref = event_driven_block(m, fc, fs, fv, vs, force, T, N, 0.0, v0)
    plant = block_plant(m=m, fc=fc, fs=fs, fv=fv, vs=vs)
    errs = []
    for substeps in (1, 2, 4, 8):
        res = ar.simulate(plant, Constant(lambda t: [force(t)], 1, T), Hold([0.0]), N * T, substeps=substeps,
                          integrator=integrator, q0=[0.0], v0=[v0])
        v = res.v[:, 0]
        assert np.count_nonzero(np.diff(np.sign(v[v != 0.0]))) == 4  # the reversals happen
        errs.append(np.max(np.abs(res.q[:, 0] - ref)))
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all((low < ratios) & (ratios < high)), (errs, np.log2(ratios))


def test_coupled_sticking_resolved_with_the_other_joints_free(two_link_arm):
    """Shoulder held by stiction while the elbow falls: its holding torque is the constraint force."""
    fr = ar.TustinFriction([5.0, 0.05], [8.0, 0.1], 0.0, 0.01, n_joints=2)
    plant = Plant(two_link_arm, friction=fr)
    res = ar.simulate(plant, Constant(lambda t: [0.0, 0.0], 2), Hold([0.0, 0.0]), 0.2)
    # G_1 ≈ 5.7 N·m < F_s1 = 8 N·m: the shoulder stays while the falling elbow's reaction
    # keeps its holding torque below F_s1 (it reaches 8 N·m only after 0.24 s)
    assert np.all(res.v[:, 0] == 0.0)
    assert np.all(np.abs(res.friction[:, 0]) < 8.0)
    assert res.v[-1, 1] < -0.5                  # G_2 ≈ 1 N·m > F_s2: elbow falls
    k = 150
    q, v = res.q[k], res.v[k]
    M = two_link_arm.mass_matrix(q)
    h = two_link_arm.nonlinear_effects(q, v)
    f2 = fr.force(v)[1]
    a2 = (0.0 - h[1] - f2) / M[1, 1]
    hold = 0.0 - h[0] - M[0, 1] * a2
    np.testing.assert_allclose(res.friction[k, 0], hold, rtol=1e-9)
    # weaker shoulder stiction than the hold: it breaks away too
    weak = Plant(two_link_arm, friction=ar.TustinFriction([2.0, 0.05], [3.0, 0.1], 0.0, 0.01, n_joints=2))
    res2 = ar.simulate(weak, Constant(lambda t: [0.0, 0.0], 2), Hold([0.0, 0.0]), 0.3)
    assert res2.v[-1, 0] < 0


def test_breakaway_decision_largest_excess_ratio_first():
    """The one stick/breakaway decision (nonlinearities.breakaway, which Plant, the compiled loop and
    the batch call): the largest (|f| − F_s)/F_s above 0 breaks away, not the largest force."""
    from adaptive_rb.plant.nonlinearities import breakaway, breakaway_rows
    from adaptive_rb.plant import breakaway_joint

    fs = np.array([10.0, 1.0, 5.0, 0.0])
    stuck = np.array([True, True, True, False])
    # joint 0 has the largest force (15 N, ratio 0.5), joint 1 0.2, joint 2 (−9 N) the largest ratio, 0.8
    hold = np.array([15.0, 1.2, -9.0, 100.0])  # joint 3 slides: its entry is not read
    assert breakaway(hold, fs, stuck) == 2
    assert breakaway(np.array([9.9, -1.0, 5.0, 100.0]), fs, stuck) == -1  # every |f| ≤ F_s holds
    assert breakaway(np.array([9.9, -1.0, 5.0, 0.0]), fs, ~stuck) == -1   # F_s = 0 under no force holds
    assert breakaway(np.array([9.9, -1.0, 5.0, 1e-12]), fs, ~stuck) == 3  # ... and breaks under any
    assert breakaway(np.array([20.0, 2.0, 0.0, 0.0]), fs, stuck) == 0     # ratio 1.0 vs 1.0: the first
    assert breakaway(np.array([20.0, 2.5, 0.0, 0.0]), fs, stuck) == 1
    assert breakaway(np.array([20.0, np.nan, 50.0, 0.0]), fs, stuck) == 1  # a NaN force first, as argmax
    # the rows form is the same decision, run by run; Plant's wrapper reads only the stuck joints
    H = np.array([hold, [9.9, -1.0, 5.0, 100.0], [20.0, 2.0, 0.0, 0.0]])
    np.testing.assert_array_equal(breakaway_rows(H, np.tile(fs, (3, 1)), np.tile(stuck, (3, 1))), [2, -1, 0])
    assert breakaway_joint(hold[:3], fs[:3]) == 2 and breakaway_joint(np.array([9.0]), np.array([10.0])) is None


@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_lugre_presliding_then_sliding():
    robot = ar.load_robot(BLOCK.format(m=1.0))
    fr = ar.LuGreFriction(coulomb=4.0, static=6.0, stribeck_velocity=0.01, stiffness=1e4, damping=200.0,
                          viscous=0.0, n_joints=1)
    plant = Plant(robot, friction=fr)
    small = ar.simulate(plant, Constant(lambda t: [3.0], 1), Hold([0.0]), 1.0, substeps=10)
    # below F_c: bristles deflect about F/σ0 = 0.3 mm and the block does not slide away
    assert abs(small.q[-1, 0]) < 2 * 3.0 / 1e4
    big = ar.simulate(plant, Constant(lambda t: [8.0], 1), Hold([0.0]), 1.0, substeps=10)
    assert big.q[-1, 0] > 0.5  # slides: accelerates at about (8 − 4)/1 m/s²


# ------------------------------------------------------- nonlinearities
# The laws are compiled at their first call (or loaded from numba's cache): do it here, at
# collection, so that hypothesis' deadline times the law and not its compilation.
ar.Deadzone(1.0, -1.0, 1).apply(np.zeros(1))
ar.Sensor(1, resolution=1e-3).quantize(np.zeros(1))


@given(u=st.floats(-50, 50))
def test_deadzone(u):
    dz = ar.Deadzone(right=3.0, left=-2.0, n_joints=1)
    out = dz.apply(np.array([u]))[0]
    if -2.0 < u < 3.0:
        assert out == 0.0
    elif u >= 3.0:
        assert out == pytest.approx(u - 3.0)
    else:
        assert out == pytest.approx(u + 2.0)


@given(q=st.floats(-1.0, 1.0), res=st.floats(1e-7, 1e-2))
def test_quantization_within_half_a_count(q, res):
    sensor = ar.Sensor(1, resolution=res)
    qm = sensor.quantize(np.array([q]))[0]
    assert abs(qm - q) <= res / 2 * (1 + 1e-9)
    assert abs(qm / res - round(qm / res)) < 1e-6


def test_saturation_clips():
    sat = ar.Saturation([10.0, 5.0], n_joints=2)
    np.testing.assert_array_equal(sat.apply(np.array([12.0, -7.0])), [10.0, -5.0])
    np.testing.assert_array_equal(sat.apply(np.array([3.0, -4.0])), [3.0, -4.0])


def test_actuator_applies_saturation_then_deadzone(xy_table):
    plant = Plant(xy_table, deadzone=ar.Deadzone([6, 3], [-4, -2], n_joints=2),
                  saturation=ar.Saturation([100, 50], n_joints=2))
    np.testing.assert_allclose(plant.actuate(np.array([500.0, -1.0])), [94.0, 0.0])


def test_disturbance_components():
    d = ar.Disturbance(2, constant=[1, 0], amplitude=[0, 2], frequency=[0, 3], step=[5, 0], step_time=[1.0, np.inf])
    np.testing.assert_allclose(d(0.5), [1.0, 2 * np.sin(1.5)])
    np.testing.assert_allclose(d(1.5), [6.0, 2 * np.sin(4.5)])


@pytest.mark.parametrize("make, message", [
    (lambda: ar.TustinFriction([1, 2], [3, 1], 0, 0.01, n_joints=2), r"static must be >= coulomb"),
    (lambda: ar.TustinFriction(1, 2, 0, [0.01, 0.0], n_joints=2), r"stribeck_velocity must be > 0; got \[0.01, 0.  \]"),
    (lambda: ar.Deadzone(right=[1, 2, 3], left=0, n_joints=2), r"Deadzone.right must be a scalar or have shape \(2,\)"),
    (lambda: ar.Deadzone(right=1, left=1, n_joints=2), r"Deadzone.left must be <= 0"),
    (lambda: ar.Saturation(0.0, n_joints=2), r"Saturation.limit must be > 0"),
    (lambda: ar.Sensor(2, velocity="fast"), r"Sensor.velocity must be 'true' or 'difference'"),
])
def test_bad_parameters_name_the_rule(make, message):
    with pytest.raises(ValueError, match=message):
        make()


# -------------------------------------------------------- failure modes
def test_nan_command_raises_with_time_and_keeps_the_log(two_link_arm):
    plant = Plant(two_link_arm)
    ctrl = Constant(lambda t: [np.nan, 0.0] if t >= 0.5 else [0.0, 0.0], 2)
    with pytest.raises(ar.SimulationDiverged, match=r"non-finite command at joint 0 .*t = 0.5 s") as info:
        ar.simulate(plant, ctrl, Hold([0.0, 0.0]), 1.0)
    res = info.value.result
    assert res.n_steps == 500 and res.status == "diverged"
    assert np.all(np.isfinite(res.q)) and res.t[-1] == pytest.approx(0.499)


def test_unstable_loop_diverges_with_the_joint_named(xy_table):
    plant = Plant(xy_table)
    ctrl = Constant(None, 2)
    ctrl.update = lambda t, q, v, ref: np.array([2e3 * v[0], 0.0])  # negative damping: unstable
    with pytest.raises(ar.SimulationDiverged, match=r"joint 0 \(x\).*far outside its limits") as info:
        ar.simulate(plant, ctrl, Hold([0.0, 0.0]), 10.0, v0=[1e-3, 0.0])
    assert 0 < info.value.result.n_steps < 10_000
    assert info.value.t > 0


def test_ctrl_c_keeps_what_was_computed(xy_table):
    class Interrupting(Constant):
        def update(self, t, q, v, ref):
            if t >= 0.25:
                raise KeyboardInterrupt
            return np.zeros(2)

    with pytest.warns(RuntimeWarning, match="interrupted"):
        res = ar.simulate(Plant(xy_table), Interrupting(None, 2), Hold([0.0, 0.0]), 1.0)
    assert res.status == "interrupted" and res.n_steps == 250


def test_same_seed_bit_identical_other_seed_differs():
    preset = ar.presets.load_preset("two_link_arm").with_overrides(
        {"plant.sensor.position_noise": 1e-4, "plant.sensor.velocity_noise": 1e-3})

    def run(seed):
        p = preset.with_overrides({"plant.sensor.seed": seed})
        plant = p.build_plant()
        ctrl = p.build_controller("pd", plant=plant)
        return ar.simulate(plant, ctrl, p.build_reference(), 1.0)

    a, b, c = run(3), run(3), run(4)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.u, b.u)
    assert not np.array_equal(a.q, c.q)


def test_save_load_and_csv(tmp_path, two_link_arm):
    plant = Plant(two_link_arm)
    ctrl = PDController(2, 1e-3, kp=[50, 20], kd=[5, 2])
    res = ar.simulate(plant, ctrl, ar.Sinusoid([0.1, 0.1], 1.0), 0.2, controller_name="pd")
    path = res.save(tmp_path / "run.npz")
    back = ar.SimResult.load(path)
    for name in ("t", "q", "u", "tau", "q_d"):
        np.testing.assert_array_equal(getattr(back, name), getattr(res, name))
    np.testing.assert_array_equal(back.diagnostics["e"], res.diagnostics["e"])
    assert back.meta["controller"] == "pd"
    csv = res.to_csv(tmp_path / "run.csv").read_text().splitlines()
    assert csv[0].startswith("t,q[shoulder],q[elbow]") and len(csv) == res.n_steps + 1


# ------------------------------------------------------------- presets
@pytest.mark.parametrize("name, bound", [("xy_table", 5e-4), ("two_link_arm", 0.02)])
def test_presets_simulate_under_pd(name, bound):
    """PD on the full plant (friction, deadzone, disturbance, sensor) tracks to a coarse bound.

    PD has no friction or deadzone compensation; the bound only says the loop is stable
    and near the reference (XY table: 2 mm amplitude, so 0.5 mm; arm: 0.1 rad, so 0.02 rad).
    """
    p = ar.presets.load_preset(name)
    plant = p.build_plant()
    res = ar.simulate(plant, p.build_controller("pd", plant=plant), p.build_reference(), 10.0)
    e = res.error[res.t >= 2.0]
    rms = np.sqrt(np.mean(e**2, axis=0))
    assert np.all(rms < bound), rms
    assert np.any(res.tau != res.u)                   # the deadzone acted
    assert np.any(np.diff(res.q_meas[:, 0]) != 0)     # the sensor quantized, did not freeze


@pytest.mark.slow  # 60 s of the XY table
def test_sixty_second_xy_table_run_completes():
    p = ar.presets.load_preset("xy_table")
    plant = p.build_plant()
    res = ar.simulate(plant, p.build_controller("pd", plant=plant), p.build_reference(), 60.0, progress=False)
    assert res.n_steps == 60_000 and res.status == "ok"


# ------------------------------------------------------------ joint stops
@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_free_double_pendulum_swings_into_its_stops(two_link_arm):
    """The unactuated arm released at q = (1.0, −1.0) rad swings past its ±π/2, ±2.5 rad limits:
    without stops the run is reported diverged (the elbow spins to −7.5 rad by 1.25 s). With
    ``joint_limits="stop"`` it is physics: q stays in [lower, upper] at every step, e = 0.5 loses
    energy at each impact and never gains more than RK4's drift between impacts (measured ≤ 1.7e-8 J
    a step at 1 ms, bound 1e-7 J), and e = 1 keeps it (|ΔE| measured 2.1e-6 J over 3 s, bound 2e-5)."""
    lim = two_link_arm.limits
    zero = Constant(lambda t: [0.0, 0.0], 2)
    with pytest.raises(ar.SimulationDiverged, match="far outside its limits"):
        ar.simulate(Plant(two_link_arm), zero, Hold([0.0, 0.0]), 3.0, q0=[1.0, -1.0])
    with pytest.raises(ValueError, match=r"Plant.restitution must be in \[0, 1\]; got 1.5"):
        Plant(two_link_arm, joint_limits="stop", restitution=1.5)
    with pytest.raises(ValueError, match="Plant.joint_limits must be 'none' or 'stop'; got 'hard'"):
        Plant(two_link_arm, joint_limits="hard")
    energies = {}
    for e in (0.5, 1.0):
        plant = Plant(two_link_arm, joint_limits="stop", restitution=e)
        res = ar.simulate(plant, zero, Hold([0.0, 0.0]), 3.0, q0=[1.0, -1.0])
        assert res.status == "ok" and res.meta["integrator"] == "rk4"
        assert np.all((res.q >= lim.lower) & (res.q <= lim.upper))
        assert np.any((res.q - lim.lower < 0.01) | (lim.upper - res.q < 0.01))  # it reached a stop
        energies[e] = np.array([two_link_arm.energy(q, v) for q, v in zip(res.q, res.v)])
    dE = np.diff(energies[0.5])
    assert dE.max() < 1e-7, dE.max()
    assert np.count_nonzero(dE < -1e-3) >= 3                  # impacts, each losing energy
    assert energies[0.5][-1] < energies[0.5][0] - 5.0          # measured 3.96 J → −5.48 J
    assert np.ptp(energies[1.0]) < 2e-5, np.ptp(energies[1.0])
