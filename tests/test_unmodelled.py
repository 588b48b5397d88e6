"""Unmodelled drive dynamics (adaptive_rb.plant.transmission): delay, current loop, two-mass transmission, backlash."""
import numpy as np
import pytest

import adaptive_rb as ar
from adaptive_rb.presets import load_preset
from adaptive_rb.simulate import compiled_loop_applies, simulate
from adaptive_rb.plant.transmission import CurrentLoop, InputDelay, Transmission


class OpenLoop:
    """u_k = table[k] (or a function of t): a controller that ignores the measurement."""

    def __init__(self, dt, n, table=None, fn=None):
        self.dt, self.n_joints, self.table, self.fn = dt, n, table, fn
        self.diagnostics = {}

    def reset(self):
        pass

    def update(self, t, q, v, ref):
        if self.fn is not None:
            return np.asarray(self.fn(t), dtype=float)
        return self.table[int(round(t / self.dt))].copy()


@pytest.fixture(scope="module")
def xy():
    """The XY table's rigid robot (armature 16.9 / 9.7 kg, constant diagonal M)."""
    return load_preset("xy_table").build_robot()


def _load_mass(robot):
    return np.diag(robot.mass_matrix(np.zeros(2))) - robot.armature


@pytest.mark.parametrize("delay_periods, substeps", [(2.37, 1), (2.37, 3), (1.0, 2), (0.5, 1)])
def test_delay_shifts_the_response_by_exactly_its_length(xy, delay_periods, substeps):
    T, N = 1e-3, 60
    rng = np.random.default_rng(3)
    table = rng.uniform(-50.0, 50.0, (N, 2))
    ref = ar.Sinusoid([0.0, 0.0], 0.0)
    base = simulate(ar.Plant(xy), OpenLoop(T, 2, table), ref, N * T, substeps=substeps, compiled=False)
    d = delay_periods * T
    plant = ar.Plant(xy, delay=InputDelay(d, T, 2))
    assert not compiled_loop_applies(plant)
    late = simulate(plant, OpenLoop(T, 2, table), ref, N * T, substeps=substeps, compiled=False)
    # free masses under a zero-order hold: between samples q(t_j + σ) = q_j + v_j σ + ½ u_j / M σ²,
    # which RK4 integrates exactly; the delayed run must be that curve at t_k − d (at rest before t = d)
    mass = np.diag(xy.mass_matrix(np.zeros(2)))
    t = late.t - d
    j = np.floor(t / T + 1e-9).astype(int)
    sigma = (t - j * T)[:, None]
    jj = np.clip(j, 0, N - 1)
    shifted = base.q[jj] + base.v[jj] * sigma + 0.5 * base.tau[jj] / mass * sigma ** 2
    shifted[j < 0] = base.q[0]
    # q ~ 1e-4 m; round-off of a few hundred RK4 steps
    np.testing.assert_allclose(late.q, shifted, rtol=0, atol=1e-15)
    assert np.max(np.abs(late.q - base.q)) > 1e-7  # the delay does shift it


def test_current_loop_is_a_first_order_lag_of_its_bandwidth(xy):
    T, N, c, fc = 1e-3, 40, np.array([30.0, -12.0]), 200.0
    plant = ar.Plant(xy, current_loop=CurrentLoop(fc, 2))
    res = simulate(plant, OpenLoop(T, 2, fn=lambda t: c), ar.Sinusoid([0.0, 0.0], 0.0), N * T, substeps=2,
                   compiled=False)
    w, mass = 2 * np.pi * fc, np.diag(xy.mass_matrix(np.zeros(2)))
    t = res.t[:, None]
    # τ_m = c (1 − e^{−ω t}) → v = c/M (t − (1 − e^{−ω t})/ω); the impulse per step is exact
    np.testing.assert_allclose(res.v, c / mass * (t - (1 - np.exp(-w * t)) / w), rtol=1e-12, atol=1e-16)
    # an ideal loop (inf) on a joint follows the command at once
    res = simulate(ar.Plant(xy, current_loop=CurrentLoop([fc, np.inf], 2)), OpenLoop(T, 2, fn=lambda t: c),
                   ar.Sinusoid([0.0, 0.0], 0.0), N * T, compiled=False)
    np.testing.assert_allclose(res.v[:, 1], c[1] / mass[1] * res.t, rtol=1e-12)


@pytest.mark.parametrize("stiffness", [2.0e6, pytest.param(8.0e6, marks=pytest.mark.slow)])
def test_two_mass_resonance_rings_at_the_two_mass_frequency(xy, stiffness):
    T, duration = 2e-4, 0.25
    plant = ar.Plant(xy, transmission=Transmission(stiffness, 0.0, 2, encoder="motor"))
    impulse = np.array([400.0, 150.0])
    ctrl = OpenLoop(T, 2, fn=lambda t: impulse if t < T / 2 else np.zeros(2))
    res = simulate(plant, ctrl, ar.Sinusoid([0.0, 0.0], 0.0), duration, substeps=4, compiled=False)
    jm, jl = xy.armature, _load_mass(xy)
    expected = np.sqrt(stiffness * (1 / jm + 1 / jl)) / (2 * np.pi)
    delta = res.q_meas - res.q  # motor − load (ideal encoder on the motor)
    for j in range(2):
        x = delta[5:, j]
        i = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))  # upward zero crossings, interpolated
        tc = res.t[5:][i] + T * x[i] / (x[i] - x[i + 1])
        f = (len(tc) - 1) / (tc[-1] - tc[0])
        assert len(tc) > 20
        assert abs(f / expected[j] - 1) < 0.01, (j, f, expected[j])
    # the rigid mode: the momentum J_m q̇_m + J_l q̇_l is the impulse the motor got
    momentum = jm * res.v_meas[-1] + jl * res.v[-1]
    np.testing.assert_allclose(momentum, impulse * T, rtol=1e-9)


def test_backlash_is_a_dead_band_of_its_width_in_the_load_position(xy):
    T, b = 1e-3, 2.0e-5
    plant = ar.Plant(xy, transmission=Transmission(1e6, 100.0, 2, backlash=b))
    q0 = np.zeros(2)
    state = plant.initial_state(q0, np.zeros(2))
    assert np.all(state.q_motor == q0)  # no gravity on the table: the motor starts centred in the gap
    state.q_motor = q0 - b / 2  # on the lower flank, no force
    force = np.array([20.0, 8.0])
    travel, load = [], []
    for _ in range(400):
        plant.actuate(force)
        for _ in range(4):
            state, _ = plant.step(state, force, T / 4)
        travel.append(state.q_motor - (q0 - b / 2))
        load.append(state.q.copy())
    travel, load = np.array(travel), np.array(load)
    for j in range(2):
        still = load[:, j] == q0[j]
        # the load does not move at all while the motor crosses the gap, and moves once it has crossed b
        assert still[0] and not still[-1]
        assert np.all(still[travel[:, j] <= b]), j
        # it moves in the period after the one in which the motor reached b (RK4's position update inside
        # the step of contact only takes the stage velocities, which are still zero: one period's lag at most)
        cross = np.flatnonzero(travel[:, j] > b)[0]
        first = np.flatnonzero(~still)[0]
        assert first - cross in (0, 1), (j, cross, first)
        assert travel[cross - 1, j] <= b < travel[cross, j]
    # then reversed: inside the gap again the load coasts (no force: constant velocity)
    v_before = None
    coasting = 0
    for _ in range(300):
        plant.actuate(-force)
        for _ in range(4):
            state, _ = plant.step(state, -force, T / 4)
        delta = state.q_motor - state.q
        inside = np.abs(delta) < b / 2
        if v_before is not None:
            both = inside & inside_before
            np.testing.assert_array_equal(state.v[both], v_before[both])
            coasting += int(both.sum())
        v_before, inside_before = state.v.copy(), inside
    assert coasting > 10


def test_motor_side_stiction_holds_the_drive(xy):
    """The preset's friction is on the motor: a command below static friction moves neither side."""
    base = load_preset("xy_table").build_plant()
    plant = ar.Plant(xy, friction=base.friction, transmission=Transmission(1e6, 300.0, 2))
    T = 1e-3
    hold = 0.9 * base.friction.static
    res = simulate(plant, OpenLoop(T, 2, fn=lambda t: hold), ar.Sinusoid([0.0, 0.0], 0.0), 0.05, substeps=4,
                   compiled=False)
    np.testing.assert_array_equal(res.q, 0.0)
    np.testing.assert_array_equal(res.q_meas, 0.0)
    np.testing.assert_allclose(res.friction[-1], hold, rtol=1e-12)  # the holding force
    push = 1.2 * base.friction.static
    res = simulate(plant, OpenLoop(T, 2, fn=lambda t: push), ar.Sinusoid([0.0, 0.0], 0.0), 0.05, substeps=4,
                   compiled=False)
    assert np.all(res.q[-1] > 0) and np.all(res.q_meas[-1] > res.q[-1])  # the motor leads, the spring drags


def test_load_side_encoder_reads_the_load(xy):
    T = 1e-3
    plant = ar.Plant(xy, transmission=Transmission(2e6, 100.0, 2, encoder="load"))
    res = simulate(plant, OpenLoop(T, 2, fn=lambda t: np.array([50.0, 20.0])), ar.Sinusoid([0.0, 0.0], 0.0), 0.03,
                   substeps=4, compiled=False)
    np.testing.assert_array_equal(res.q_meas, res.q)


def test_refusals(xy):
    with pytest.raises(ValueError, match=r"resonance at joint 1 is .* Hz.*substeps"):
        simulate(ar.Plant(xy, transmission=Transmission(2e7, 0.0, 2)), OpenLoop(1e-3, 2, fn=lambda t: np.zeros(2)),
                 ar.Sinusoid([0.0, 0.0], 0.0), 0.01, compiled=False)
    with pytest.raises(ValueError, match=r"ω_c h = 6.28"):
        simulate(ar.Plant(xy, current_loop=CurrentLoop(1000.0, 2), transmission=Transmission(1e5, 0.0, 2)), OpenLoop(1e-3, 2, fn=lambda t: np.zeros(2)),
                 ar.Sinusoid([0.0, 0.0], 0.0), 0.01, compiled=False)
    with pytest.raises(ValueError, match=r"InputDelay.control_period = 0.002 s, but the loop's control period is 0.001 s"):
        simulate(ar.Plant(xy, delay=InputDelay(1e-3, 2e-3, 2)), OpenLoop(1e-3, 2, fn=lambda t: np.zeros(2)),
                 ar.Sinusoid([0.0, 0.0], 0.0), 0.01, compiled=False)
    with pytest.raises(ValueError, match=r"Transmission.stiffness must be > 0"):
        Transmission([1e6, 0.0], 0.0, 2)
    with pytest.raises(ValueError, match=r"Transmission.encoder must be 'motor' or 'load'; got 'moter'"):
        Transmission(1e6, 0.0, 2, encoder="moter")
    with pytest.raises(ValueError, match=r"CurrentLoop.bandwidth must be > 0 Hz"):
        CurrentLoop([100.0, -1.0], 2)
    with pytest.raises(ValueError, match=r"InputDelay.time must be >= 0"):
        InputDelay([-1e-3, 0.0], 1e-3, 2)
    with pytest.raises(ValueError, match=r"the compiled loop .* does not run Plant\.drive\.delay \(InputDelay, "
                       r"stage 'delay'\); the Python loop \(simulate\(compiled=False\)\); the batch .* run it"):
        simulate(ar.Plant(xy, delay=InputDelay(1e-3, 1e-3, 2)), OpenLoop(1e-3, 2, fn=lambda t: np.zeros(2)),
                 ar.Sinusoid([0.0, 0.0], 0.0), 0.01, compiled=True)


def test_preset_keys_build_the_effects_and_name_the_key():
    p = load_preset("xy_table").with_overrides({"plant.transmission.stiffness": [2e7, 1e7],
                                                "plant.transmission.damping": [400.0, 100.0],
                                                "plant.delay.time": 1.5e-3, "simulation.substeps": 12})
    plant = p.build_plant()
    assert plant.unmodelled and not compiled_loop_applies(plant)
    np.testing.assert_array_equal(plant.drive.delay.periods, [1, 1])
    np.testing.assert_allclose(plant.drive.delay.fraction, [0.5, 0.5])
    np.testing.assert_array_equal(plant.drive.motor_inertia, [16.9, 9.7])  # the armature, moved to the motor
    with pytest.raises(ValueError, match=r"plant.transmission.backlash must be >= 0"):
        load_preset("xy_table").with_overrides({"plant.transmission.stiffness": 2e7, "simulation.substeps": 12,
                                                "plant.transmission.backlash": -1e-6})
    with pytest.raises(ValueError, match=r"robots/xy_table.toml.*resonance .*simulation.substeps"):
        load_preset("xy_table").with_overrides({"plant.transmission.stiffness": 2e7})


def test_margins_refuses_bad_input():
    from adaptive_rb.margins import margins

    with pytest.raises(ValueError, match=r"unknown controller 'pdd'; did you mean 'pd'"):
        margins("xy_table", ["pdd"])
    with pytest.raises(ValueError, match=r"min_resonance < max_resonance"):
        margins("xy_table", ["pd"], min_resonance=100.0, max_resonance=10.0)
    with pytest.raises(ValueError, match=r"the margins study adds them itself"):
        margins("xy_table", ["pd"], overrides=["plant.delay.time=1e-3"])
