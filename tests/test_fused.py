"""The fused kernel of the sliding-variable controllers against the term-by-term path (the source of truth)."""
from __future__ import annotations

import importlib
import itertools
import pkgutil
import warnings

import numpy as np
import pytest

import adaptive_rb.controllers as _controllers
import adaptive_rb.terms as _terms
from adaptive_rb.controllers import CONTROLLER_NAMES, controller_defaults, controller_parameters, make_controller
from adaptive_rb.controllers import _fused
from adaptive_rb.reference import Reference

pytestmark = [pytest.mark.skipif(not _fused.AVAILABLE, reason="numba not installed"),
              pytest.mark.filterwarnings("ignore:.*funnel condition of Remark 3:RuntimeWarning")]

#: Hand-picked combinations of options (interactions: bounds that bind, a funnel started wide, ...);
#: every key of every fused controller is also varied on its own by :func:`generated_variants`.
VARIANTS = [
    ("robust_adaptive", {}),
    ("robust_adaptive", {"funnel_initial": 5.0, "funnel_gap_floor": 0.5, "regressor": "local"}),
    ("robust_adaptive", {"funnel_final": 0.002, "funnel_initial_gain": 2.0, "funnel_adaptation_rate": 50.0,
                         "sign": "exact", "friction_velocity": "desired"}),
    ("robust_adaptive", {"compensation": [], "finite_time_exponent": 0.3}),
    ("adaptive", {"bound_initial": [0.1, 0.2, 0.3, 0.4], "friction_initial": 0.2, "deadzone_initial_right": 0.1,
                  "deadzone_initial_left": -0.2}),
    ("adaptive", {"compensation": ["deadzone"]}),
    ("adaptive", {"bound_limit": [0.02, 0.05, 0.01, np.inf], "deadzone_limit": [0.01, 0.004],
                  "deadzone_adaptation_rate": 500.0}),  # the upper bounds bind
    ("adaptive_no_comp", {}),
    ("sliding_mode", {}),
    ("sliding_mode", {"sign": "tanh", "deadzone_right": 0.3, "deadzone_left": -0.1}),
]


def pair(name, n, gains):
    fast_rates = {"bound_adaptation_rate": 20.0, "friction_adaptation_rate": 20.0, "deadzone_adaptation_rate": 20.0}
    valid = controller_parameters(name)
    gains = {**{k: val for k, val in fast_rates.items() if k in valid}, **gains}
    fast, ref = (make_controller(name, n, 1e-3, **gains) for _ in range(2))
    ref.fused = False  # takes effect at the next update, no reset needed
    return fast, ref


def _option_tuples() -> list[tuple[str, ...]]:
    """Every option tuple the terms and the controllers declare (module-level tuples of strings, e.g.
    ``SIGN_KINDS``, ``REGRESSORS``, ``VELOCITIES``, ``COMPENSATIONS``)."""
    modules = [_controllers, *(importlib.import_module(f"{_terms.__name__}.{m.name}")
                               for m in pkgutil.iter_modules(_terms.__path__))]
    return [value for module in modules for key, value in vars(module).items()
            if not key.startswith("__") and isinstance(value, tuple) and value
            and all(isinstance(x, str) for x in value)]


def _candidates(default):
    """Values other than ``default`` to try for one key, first the likeliest to be valid."""
    if isinstance(default, bool):
        return [not default]
    if isinstance(default, str):
        return [x for options in _option_tuples() if default in options for x in options if x != default]
    if isinstance(default, tuple):  # a subset of options (compensation): every proper subset
        return [c for r in range(len(default)) for c in itertools.combinations(default, r)]
    if default is None:
        return [5.0, 0.5, 0.05]
    d = float(default)
    if np.isinf(d):
        return [0.05, 0.5, 5.0]
    return [1.7 * d, 0.6 * d] if d != 0.0 else [0.3, -0.3, 0.05, -0.05]


def _fused_names() -> list[str]:
    """The built-in controllers with a fused kernel that build without a model."""
    out = []
    for name in CONTROLLER_NAMES:
        try:
            ctrl = make_controller(name, 2, 1e-3)
        except ValueError:
            continue
        if getattr(ctrl, "fused", False):
            out.append(name)
    return out


def generated_variants() -> tuple[list, list]:
    """One variant per (fused controller, gain key, alternative value that builds), from the controllers'
    defaults and the terms' option tuples: a new term's gains or a new option are tested with no list to
    edit. Returns ``(variants, untested)``; ``untested`` lists the keys no candidate value could build."""
    variants, untested = [], []
    for name in _fused_names():
        for key, default in controller_defaults(name).items():
            found = 0
            for value in _candidates(default):
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        pair(name, 3, {key: value})
                except ValueError:
                    continue
                variants.append(pytest.param(name, {key: value}, id=f"{name}-{key}={value!r}"))
                found += 1
                if not isinstance(default, (str, tuple)):  # one numeric alternative; every option
                    break
            if not found:
                untested.append((name, key))
    return variants, untested


GENERATED, UNTESTED = generated_variants()


def inputs(rng, shape, steps, scale):
    return [(rng.normal(scale=scale, size=shape), rng.normal(scale=scale, size=shape),
             Reference(*(rng.normal(scale=scale, size=shape[-1:]) for _ in range(3)))) for _ in range(steps)]


@pytest.mark.parametrize("n", [1, 2, 7, 30])
@pytest.mark.parametrize("name, gains", VARIANTS)
@pytest.mark.parametrize("seed", range(3))
def test_fused_equals_terms(name, gains, n, seed):
    fast, ref = pair(name, n, gains)
    rng = np.random.default_rng(seed)
    scale = (0.01, 0.1, 1.0)[seed]  # inside the funnel, around it, far outside
    for k, (q, v, r) in enumerate(inputs(rng, (n,), 200, scale)):
        t = k * 1e-3
        u_fast, u_ref = fast.update(t, q, v, r), ref.update(t, q, v, r)
        # same formulas; libm vs numpy's tanh/exp/pow and the order of the norm sums differ by ulps
        np.testing.assert_allclose(u_fast, u_ref, rtol=1e-12, atol=1e-12)
    assert fast.fused_calls == 200 and ref.fused_calls == 0  # the kernel ran on one side only
    df, dr = fast.diagnostics, ref.diagnostics
    assert list(df) == list(dr)
    for key in dr:
        assert df[key].shape == dr[key].shape and df[key].dtype == dr[key].dtype, key
        np.testing.assert_allclose(df[key], dr[key], rtol=1e-12, atol=1e-12, err_msg=key)
    sf, sr = fast.state, ref.state
    for field in sf.__dataclass_fields__:
        np.testing.assert_allclose(getattr(sf, field), getattr(sr, field), rtol=1e-12, atol=1e-12, err_msg=field)


def test_every_key_of_every_fused_controller_is_varied():
    names = _fused_names()
    assert {"sliding_mode", "adaptive_no_comp", "adaptive", "robust_adaptive"} <= set(names)
    assert UNTESTED == []
    varied = {(p.values[0], next(iter(p.values[1]))) for p in GENERATED}
    assert varied == {(name, key) for name in names for key in controller_defaults(name)}
    # an option key gets every other declared option: sign, regressor, friction_velocity, compensation
    options = {(p.values[0], k): v for p in GENERATED for k, v in p.values[1].items() if isinstance(v, (str, tuple))}
    assert options[("robust_adaptive", "sign")] == "exact" and options[("adaptive", "regressor")] == "local"


@pytest.mark.parametrize("name, gains", GENERATED)
def test_fused_equals_terms_for_each_key_alone(name, gains):
    """Each key of each fused controller moved off its default alone, n = 3, around the funnel."""
    fast, ref = pair(name, 3, gains)
    rng = np.random.default_rng(1)
    for k, (q, v, r) in enumerate(inputs(rng, (3,), 50, 0.1)):
        np.testing.assert_allclose(fast.update(k * 1e-3, q, v, r), ref.update(k * 1e-3, q, v, r),
                                   rtol=1e-12, atol=1e-12)
    assert fast.fused_calls == 50 and ref.fused_calls == 0
    for key, val in ref.diagnostics.items():
        np.testing.assert_allclose(fast.diagnostics[key], val, rtol=1e-12, atol=1e-12, err_msg=key)
    sf, sr = fast.state, ref.state
    for field in sf.__dataclass_fields__:
        np.testing.assert_allclose(getattr(sf, field), getattr(sr, field), rtol=1e-12, atol=1e-12, err_msg=field)


@pytest.mark.parametrize("name, gains", VARIANTS[:3])
def test_fused_batch_equals_terms_batch(name, gains):
    n, B = 3, 4
    fast, ref = pair(name, n, gains)
    rng = np.random.default_rng(11)
    for k in range(50):
        q, v = rng.normal(scale=0.1, size=(B, n)), rng.normal(scale=0.1, size=(B, n))
        r = Reference(*(rng.normal(scale=0.1, size=(n,) if k % 2 else (B, n)) for _ in range(3)))
        np.testing.assert_allclose(fast.update(k * 1e-3, q, v, r), ref.update(k * 1e-3, q, v, r),
                                   rtol=1e-12, atol=1e-12)
    assert fast.fused_calls == 50 and ref.fused_calls == 0
    for key, val in ref.diagnostics.items():
        assert fast.diagnostics[key].shape == val.shape, key
        np.testing.assert_allclose(fast.diagnostics[key], val, rtol=1e-12, atol=1e-12, err_msg=key)


@pytest.mark.parametrize("name, gains", VARIANTS)
def test_batch_without_diagnostics_gives_the_same_commands_and_estimates(name, gains):
    """reset(batch=B, diagnostics=False) (the batch's) skips the signal rows and reuses its buffers: the
    commands and the estimates stay the very numbers of the logged kernel, step after step."""
    n, B = 3, 5
    logged, quiet = (make_controller(name, n, 1e-3, **gains) for _ in range(2))
    logged.reset(batch=B)
    quiet.reset(batch=B, diagnostics=False)
    rng = np.random.default_rng(7)
    for k in range(40):
        q, v = rng.normal(scale=0.1, size=(B, n)), rng.normal(scale=0.1, size=(B, n))
        r = Reference(*(rng.normal(scale=0.1, size=(n,) if k % 2 else (B, n)) for _ in range(3)))
        u_logged, u_quiet = logged.update(k * 1e-3, q, v, r), quiet.update(k * 1e-3, q, v, r)
        np.testing.assert_array_equal(u_quiet, u_logged)
        if k:  # the command handed out is the caller's: the next update does not overwrite it
            np.testing.assert_array_equal(previous, previous_copy)
        previous, previous_copy = u_quiet, u_quiet.copy()
        sl, sq = logged.state, quiet.state
        for field in sl.__dataclass_fields__:
            np.testing.assert_array_equal(getattr(sq, field), getattr(sl, field), err_msg=field)
    assert quiet.fused_calls == 40
    assert quiet.diagnostics_packed() is None
    with pytest.raises(ValueError, match=r"diagnostics: not kept after reset\(diagnostics=False\)"):
        quiet.diagnostics
    quiet.reset()  # logged again
    quiet.update(0.0, np.zeros(n), np.zeros(n), Reference(np.zeros(n), np.zeros(n), np.zeros(n)))
    assert quiet.diagnostics["u"].shape == (n,)
    with pytest.raises(ValueError, match=r"reset: diagnostics must be True or False; got 0"):
        quiet.reset(diagnostics=0)


@pytest.mark.parametrize("name, gains", VARIANTS[:3])
def test_rows_shared_among_threads_give_the_same_numbers(name, gains):
    from adaptive_rb.controllers.adaptive import THREADED_ROWS

    n, B = 3, 2 * THREADED_ROWS + 5
    one, two = (make_controller(name, n, 1e-3, **gains) for _ in range(2))
    one.reset(batch=B, diagnostics=False, threads=1)
    two.reset(batch=B, diagnostics=False, threads=2)
    rng = np.random.default_rng(3)
    for k in range(10):
        q, v = rng.normal(scale=0.1, size=(B, n)), rng.normal(scale=0.1, size=(B, n))
        r = Reference(*(rng.normal(scale=0.1, size=(n,)) for _ in range(3)))
        np.testing.assert_array_equal(two.update(k * 1e-3, q, v, r), one.update(k * 1e-3, q, v, r))
    for field in one.state.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(two.state, field), getattr(one.state, field), err_msg=field)
    assert _fused.run_rows_threaded.signatures  # the threaded kernel ran
    with pytest.raises(ValueError, match=r"reset: threads must be an integer >= 1; got 0"):
        one.reset(threads=0)


def test_the_quiet_kernel_writes_only_the_signal_rows_it_must():
    ctrl = make_controller("robust_adaptive", 2, 1e-3)
    ctrl.reset(batch=3)
    args = [np.full((3, 2), 0.1), np.full((3, 2), -0.2), np.zeros((3, 2)), np.zeros((3, 2)), np.zeros((3, 2)),
            np.zeros((3, 2))]
    span = np.ones((3, 2))
    outs = []
    for signals in (True, False):
        out = np.full((3, _fused.N_SIG, 2), np.nan)
        est_new, count_new = np.empty_like(ctrl._est), np.empty_like(ctrl._count)
        assert _fused.run_rows(0.0, ctrl.dt, *args, ctrl._P, _fused.pack_flags(ctrl, signals), span, ctrl._est,
                               ctrl._count, out, est_new, count_new)
        outs.append(out)
    kept = list(_fused.ALWAYS)
    np.testing.assert_array_equal(outs[1][:, kept], outs[0][:, kept])
    assert np.isfinite(outs[0]).all()
    skipped = [i for i in range(_fused.N_SIG) if i not in kept]
    assert np.isnan(outs[1][:, skipped]).all()  # not written


def test_fused_rejects_non_finite_input_with_the_full_message():
    fast, _ = pair("robust_adaptive", 3, {})
    r = Reference(np.zeros(3), np.zeros(3), np.zeros(3))
    fast.update(0.0, np.zeros(3), np.zeros(3), r)
    before = fast.state
    with pytest.raises(ValueError, match=r"v contains inf at joint 2, t = 0.001 s"):
        fast.update(1e-3, np.zeros(3), np.array([0.0, 0.0, np.inf]), r)
    np.testing.assert_array_equal(fast.state.bound_estimate, before.bound_estimate)
    with pytest.raises(ValueError, match=r"ref.a contains NaN at joint 0"):
        fast.update(1e-3, np.zeros(3), np.zeros(3), Reference(np.zeros(3), np.zeros(3), np.array([np.nan, 0, 0])))


def test_diagnostics_of_a_past_step_are_not_overwritten():
    fast, _ = pair("robust_adaptive", 2, {})
    r = Reference(np.zeros(2), np.zeros(2), np.zeros(2))
    fast.update(0.0, np.array([0.1, 0.0]), np.zeros(2), r)
    d0 = fast.diagnostics
    u0 = d0["u"].copy()
    fast.update(1e-3, np.array([-0.3, 0.2]), np.zeros(2), r)
    np.testing.assert_array_equal(d0["u"], u0)
    assert not np.array_equal(fast.diagnostics["u"], u0)


def test_packed_diagnostics_unpack_to_the_dict():
    fast, _ = pair("robust_adaptive", 2, {})
    r = Reference(np.zeros(2), np.zeros(2), np.zeros(2))
    fast.update(0.0, np.array([0.1, 0.0]), np.zeros(2), r)
    packed = fast.diagnostics_packed()
    unpacked = fast.unpack_diagnostics(*packed)
    for key, val in fast.diagnostics.items():
        np.testing.assert_array_equal(unpacked[key], val, err_msg=key)
    stacked = fast.unpack_diagnostics(*(np.stack([a, a]) for a in packed))
    assert stacked["bound_estimate"].shape == (2, 2, 4) and stacked["u"].shape == (2, 2)


def test_switching_fused_off_takes_effect_at_the_next_update():
    ctrl, _ = pair("robust_adaptive", 3, {})
    rng = np.random.default_rng(4)
    steps = inputs(rng, (3,), 6, 0.1)
    for k, (q, v, r) in enumerate(steps[:3]):
        ctrl.update(k * 1e-3, q, v, r)
    assert ctrl.fused_calls == 3
    ctrl.fused = False
    for k, (q, v, r) in enumerate(steps[3:], start=3):
        ctrl.update(k * 1e-3, q, v, r)
    assert ctrl.fused_calls == 3  # the per-term path ran the last three updates
    ctrl.fused = True
    ctrl.update(6e-3, *steps[0])
    assert ctrl.fused_calls == 4
    with pytest.raises(ValueError, match=r"RobustAdaptiveController\.fused must be True or False; got 'yes'"):
        ctrl.fused = "yes"


def _argument_kinds(args, positions):
    return tuple((a.dtype.str, a.flags.c_contiguous, a.flags.writeable) for a in (args[i] for i in positions))


def test_the_single_run_and_the_batch_hand_the_law_one_argument_type(monkeypatch):
    """numba compiles a kernel once per combination of its arguments' types (a read-only or F-ordered array is
    another type; each combination a compilation of the whole law, ~1.5 CPU-s): the single run and the batch,
    with a reference per row or shared by the rows, or read-only inputs, hand ``_row`` the same kind of arrays
    (q, v, q_d, v_d, a_d, the feed-forward and the funnel's span: writable, C-ordered float64)."""
    from adaptive_rb.controllers import passivity
    from adaptive_rb.presets import load_preset

    seen = {"sliding": set(), "slotine_li": set()}

    def spy(module, name, key, positions):
        kernel = getattr(module, name)

        def call(*args):
            seen[key].add(_argument_kinds(args, positions))
            return kernel(*args)
        monkeypatch.setattr(module, name, call)

    spy(_fused, "run_row", "sliding", (2, 3, 4, 5, 6, 7, 10))
    spy(_fused, "run_rows", "sliding", (2, 3, 4, 5, 6, 7, 10))
    spy(passivity, "law_row", "slotine_li", (2, 3, 4, 5, 6))
    n, B = 2, 3
    rng = np.random.default_rng(5)
    arm = load_preset("two_link_arm")
    for key, build in (("sliding", lambda: make_controller("robust_adaptive", n, 1e-3)),
                       ("sliding", lambda: make_controller("adaptive", n, 1e-3)),
                       ("slotine_li", lambda: arm.build_controller("passivity_adaptive"))):
        for batch in (None, B):
            ctrl = build()
            ctrl.reset(batch=batch)
            shape = (n,) if batch is None else (B, n)
            for k in range(4):
                q, v = rng.normal(scale=0.01, size=shape), rng.normal(scale=0.01, size=shape)
                if batch is not None and k == 3:  # a caller's read-only arrays are copied, not passed on
                    q.setflags(write=False)
                    v.setflags(write=False)
                r = Reference(*(rng.normal(scale=0.01, size=(n,) if k % 2 else shape) for _ in range(3)))
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    ctrl.update(k * 1e-3, q, v, r)
    for key, kinds in seen.items():
        assert kinds, key  # the kernel ran
        assert all(kind == ("<f8", True, True) for kinds_ in kinds for kind in kinds_), (key, kinds)
