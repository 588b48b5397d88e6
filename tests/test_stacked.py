"""Stacked controllers (one vectorised update for several gain sets) and the tuner's command log."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from adaptive_rb import tuning
from adaptive_rb.controllers.adrc import ADRCController
from adaptive_rb.controllers.dob import DisturbanceObserverController
from adaptive_rb.controllers.eso_compensated import ESOCompensatedController
from adaptive_rb.presets import load_preset
from adaptive_rb.reference import Reference


def _adrc(wc, wo):
    return ADRCController(2, 1e-3, [0.8, 1.3], control_bandwidth=wc, observer_bandwidth=wo)


def _dob(wc, wq):
    return DisturbanceObserverController(2, 1e-3, [0.8, 1.3], control_bandwidth=wc, observer_bandwidth=wq,
                                         damping=[1.0, 0.7])


def _eso(wc, wo):
    """Every estimate adapting (friction and deadzone rates), the Stribeck damping on."""
    return ESOCompensatedController(2, 1e-3, [0.8, 1.3], control_bandwidth=wc, observer_bandwidth=wo,
                                    stribeck_velocity=[0.01, 0.02], friction_initial=[[0.2, 0.3, 1.0], [0.1, 0.2, 0.5]],
                                    friction_rate=[[50.0, 50.0, 10.0], [20.0, 20.0, 5.0]], friction_leakage=0.01,
                                    friction_damping_limit=[wc[0], wc[1]], deadzone_rate=[[5.0, 5.0], [2.0, 2.0]],
                                    deadzone_initial_right=[0.05, 0.02], deadzone_initial_left=[-0.04, -0.01],
                                    deadzone_limit=[[0.5, 0.5], [0.3, 0.3]])


@pytest.mark.parametrize("make", [_adrc, _dob, _eso])
def test_a_stacked_controller_computes_each_controllers_law_on_its_rows(make):
    """Rows of a stacked controller equal each controller run alone on its rows, exactly (same IEEE operations:
    a per-row parameter broadcasts as a per-joint one)."""
    gains = [([30.0, 45.0], [150.0, 200.0]), ([10.0, 60.0], [40.0, 400.0]), ([50.0, 20.0], [250.0, 90.0])]
    runs = [2, 1, 3]
    singles = [make(*g) for g in gains]
    for c, r in zip(singles, runs):
        c.reset(batch=r)
    stacked = type(singles[0]).stacked([make(*g) for g in gains], runs)
    rng = np.random.default_rng(4)
    B = sum(runs)
    edges = np.cumsum([0] + runs)
    for k in range(40):
        t = k * 1e-3
        q, v = rng.normal(0.0, 0.01, (B, 2)), rng.normal(0.0, 0.1, (B, 2))
        ref = Reference(*(rng.normal(0.0, s, 2) for s in (0.01, 0.1, 1.0)))
        u = stacked.update(t, q, v, ref)
        expected = np.concatenate([c.update(t, q[a:b], v[a:b], ref) for c, a, b in zip(singles, edges[:-1],
                                                                                     edges[1:])])
        assert np.array_equal(u, expected), k
        assert np.all(np.abs(u) > 0)
    if make is _eso:  # the estimates moved, each row as its own controller's
        assert np.array_equal(stacked._theta, np.concatenate([c._theta for c in singles]))
        assert not np.array_equal(stacked._theta[0], stacked._theta[2])


def test_stacking_refuses_what_it_cannot_hold():
    with pytest.raises(ValueError, match=r"ADRCController.stacked: runs must give one integer >= 1 per controller "
                                         r"\(2\); got \[1\]"):
        ADRCController.stacked([_adrc(30.0, 150.0), _adrc(20.0, 100.0)], [1])
    with pytest.raises(ValueError, match="controller 1 is a DisturbanceObserverController, not a ADRCController"):
        ADRCController.stacked([_adrc(30.0, 150.0), _dob(30.0, 100.0)], [1, 1])
    other_dt = ADRCController(2, 2e-3, [0.8, 1.3])
    with pytest.raises(ValueError, match=r"controller 1 has n_joints = 2, dt = 0.002 s"):
        ADRCController.stacked([_adrc(30.0, 150.0), other_dt], [1, 1])
    funnel = load_preset("two_link_arm").build_controller("eso_compensated", terms=("friction", "funnel"))
    assert not ESOCompensatedController.stackable([_eso([30.0, 45.0], [150.0, 200.0]), funnel])
    with pytest.raises(ValueError, match="ESOCompensatedController.stacked: every controller must have the same "
                                         "terms and none the 'funnel' term"):
        ESOCompensatedController.stacked([_eso([30.0, 45.0], [150.0, 200.0]), funnel], [1, 1])
    s = DisturbanceObserverController.stacked([_dob(30.0, 100.0), _dob(20.0, 50.0)], [2, 2])
    with pytest.raises(ValueError, match=r"DisturbanceObserverController.reset: a stacked controller runs its 4 "
                                         r"rows \(batch=4\); got batch=3"):
        s.reset(batch=3)


@pytest.mark.parametrize("name", ["adrc", "dob", "eso_compensated"])
def test_the_tuner_scores_a_stacked_batch_as_one_controller_per_table(name):
    """_simulate stacks consecutive ADRC/DOB/ESO tables into one controller: every table's figures equal those of
    that table simulated alone (exactly: the rows are the same loops)."""
    arm = load_preset("two_link_arm")
    draws = tuning._plants(arm, 1, 0.3, 0)
    base = arm.gains(name)
    tables = [base, {**base, "control_bandwidth": 0.6 * np.asarray(arm.build_controller(name).control_bandwidth)}]
    sim = {"duration": 0.3, "transient": 0.1, "substeps": 1, "integrator": "rk4"}
    together = tuning._simulate(arm, name, tables, draws, sim)
    for table, got in zip(tables, together):
        alone = tuning._simulate(arm, name, [table], draws, sim)[0]
        for key in ("rms_error", "chattering", "spectral", "saturated", "over_effort", "control_effort"):
            assert np.array_equal(got[key], alone[key]), key
        assert got["diverged"] == alone["diverged"] == 0
    assert not np.array_equal(together[0]["rms_error"], together[1]["rms_error"])


def test_the_metered_log_grows_past_its_capacity():
    """A capacity shorter than the run keeps every command for the totals, the first ``steps`` for the spectrum."""
    from adaptive_rb.batch import simulate_batch
    from adaptive_rb.metrics import high_frequency_rms

    arm = load_preset("two_link_arm")
    draws = tuning._plants(arm, 1, 0.3, 0)
    ctrl = tuning._Metered(tuning._build(arm, "adrc", arm.gains("adrc"), arm.build_plant()), 0.0, None, 5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = simulate_batch(draws.batch_plant(arm), [ctrl], arm.build_reference(), 1.5, record=True)
    u, dt = res.trace["u"], arm.simulation["control_dt"]
    assert ctrl.steps == len(u) == 1500  # past the log's first 1024 rows
    np.testing.assert_allclose(ctrl.chattering(dt), np.abs(np.diff(u, axis=0)).sum(axis=0) / (1500 * dt),
                               rtol=1e-12)
    np.testing.assert_allclose(ctrl.spectral(dt), high_frequency_rms(u[:5], dt), rtol=1e-12)
    assert np.array_equal(ctrl.health()[1], np.abs(u).max(axis=0))


# ------------------------------------------------------------ the lockstep loop's per-step shortcuts
def test_a_sinusoid_sampled_in_blocks_gives_the_values_of_its_calls():
    """The loop evaluates an exact Sinusoid a block of steps at a time: the same formula on an array of t."""
    from adaptive_rb.batch.lockstep import BLOCK_SAMPLED, REFERENCE_BLOCK

    arm = load_preset("xy_table")
    ref, dt = arm.build_reference(), arm.simulation["control_dt"]
    assert type(ref) in BLOCK_SAMPLED
    k = np.arange(3 * REFERENCE_BLOCK, 4 * REFERENCE_BLOCK)
    block = ref.sample(k * dt)
    for j in (0, 1, 517, REFERENCE_BLOCK - 1):
        one = ref(float(k[j]) * dt)
        for a, b in zip(block, one):  # a last-ulp difference of sin's array loop at most
            np.testing.assert_allclose(a[j], b, rtol=1e-15, atol=1e-15 * np.max(np.abs(b)))


def test_a_subclass_of_an_allow_listed_reference_is_called_each_step():
    """Only the exact types of BLOCK_SAMPLED are sampled in blocks: a subclass that changes __call__ is called."""
    from adaptive_rb.batch import simulate_batch
    from adaptive_rb.reference import Sinusoid

    class Shifted(Sinusoid):
        def __call__(self, t):
            r = super().__call__(t)
            return Reference(r.q + 1e-4, r.v, r.a)

    arm = load_preset("two_link_arm")
    base = arm.build_reference()
    shifted = Shifted(base.amplitude, base.frequency, base.phase, base.offset)
    moved = Sinusoid(base.amplitude, base.frequency, base.phase, np.asarray(base.offset) + 1e-4)
    bp = tuning._plants(arm, 1, 0.3, 0).batch_plant(arm)
    res = []
    for ref in (shifted, moved):
        ctrl = arm.build_controller("adrc", plant=arm.build_plant())
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            res.append(simulate_batch(bp, ctrl, ref, 0.2, q0=base(0.0).q, record=True))
    np.testing.assert_allclose(res[0].trace["q_d"], res[1].trace["q_d"], rtol=0, atol=1e-15)
    np.testing.assert_allclose(res[0].rms_error, res[1].rms_error, rtol=1e-9)


class _NaNAt:
    """A (B, n) controller that returns NaN on row ``row`` from step ``step`` on (else zero)."""

    def __init__(self, n, dt, row, step):
        self.n_joints, self.dt, self.row, self.step = n, dt, row, step

    def reset(self, batch=None):
        self.k = 0

    def update(self, t, q, v, ref):
        u = np.zeros(np.shape(q))
        if self.k >= self.step:
            u[self.row, 1] = np.nan
        self.k += 1
        return u


def test_a_non_finite_command_is_caught_at_its_step_on_its_row():
    """The loop screens the commands with one sum: a NaN still freezes its run at the step it appears."""
    from adaptive_rb.batch import simulate_batch

    arm = load_preset("two_link_arm")
    bp = tuning._plants(arm, 2, 0.3, 0).batch_plant(arm)
    dt = arm.simulation["control_dt"]
    ctrl = _NaNAt(2, dt, row=1, step=37)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = simulate_batch(bp, ctrl, arm.build_reference(), 0.1)
    assert res.diverged.tolist() == [False, True, False]
    assert res.steps[1] == 37 and res.steps[0] == res.steps[2] == 100
    assert res.failure_time[1] == pytest.approx(37 * dt, abs=1e-12)
    assert "non-finite command at joint 1" in res.messages[1]


def test_the_metered_controller_passes_the_batchs_quiet_reset_on():
    """In the batch a metered robust_adaptive is reset with diagnostics=False (its kernel skips the signal rows),
    as the bare controller is; its command log and the batch's figures are the bare controller's."""
    from adaptive_rb.batch import simulate_batch

    arm = load_preset("two_link_arm")
    bp = tuning._plants(arm, 1, 0.3, 0).batch_plant(arm)
    build = lambda: tuning._build(arm, "robust_adaptive", arm.gains("robust_adaptive"), arm.build_plant())  # noqa: E731
    metered, bare = tuning._Metered(build(), 0.05, None, 200), build()
    out = []
    for ctrl in (metered, bare):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            out.append(simulate_batch(bp, ctrl, arm.build_reference(), 0.2, transient=0.05, record=True))
        with pytest.raises(ValueError, match="not kept after reset\\(diagnostics=False\\)"):
            ctrl.diagnostics
    assert np.array_equal(out[0].trace["u"], out[1].trace["u"])
    assert np.array_equal(out[0].rms_error, out[1].rms_error)
    assert np.array_equal(metered._u[:metered.steps], out[1].trace["u"][50:])


def test_a_batched_fused_update_still_names_a_non_finite_input():
    """After its first update a batched robust_adaptive goes straight to the kernel (no read_inputs call); a NaN
    or inf input is still refused by name, and a (B, n) reference is accepted as a shared (n,) one is."""
    arm = load_preset("two_link_arm")
    ctrl = arm.build_controller("robust_adaptive", plant=arm.build_plant())
    ctrl.reset(batch=3)
    ref = arm.build_reference()
    q, v = np.tile(ref(0.0).q, (3, 1)), np.zeros((3, 2))
    u_shared = [ctrl.update(k * 1e-3, q, v, ref(k * 1e-3)) for k in range(3)]
    ctrl.reset(batch=3)
    rows = [ctrl.update(k * 1e-3, q, v, Reference(*(np.tile(a, (3, 1)) for a in ref(k * 1e-3)))) for k in range(3)]
    assert all(np.array_equal(a, b) for a, b in zip(u_shared, rows))
    bad = q.copy()
    bad[1, 1] = np.nan
    with pytest.raises(ValueError, match=r"q contains NaN at joint 1"):
        ctrl.update(3e-3, bad, v, ref(3e-3))
    with pytest.raises(ValueError, match=r"ref.v contains (inf|NaN) at joint 0"):
        ctrl.update(3e-3, q, v, Reference(ref(3e-3).q, np.array([np.inf, 0.0]), ref(3e-3).a))
