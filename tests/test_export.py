"""The exported C99 is the Python law: compiled with the system cc, replayed and run in the loop.

Every case is generated from the allow-list (``adaptive_rb.export.EXPORTABLE``) on both paper
plants and the 7-joint Panda. The replay feeds a logged run's measured state and reference,
step by step, to a fresh Python controller and to the compiled C, and compares the command,
every signal of the kernel and every adaptive estimate over the whole log. The C is the same
sequence of IEEE operations as the numba kernel (translated from its source; -std=c99 keeps
the compiler from contracting a*b+c into an FMA), so the bound 1e-12 relative is loose: the
runs here agree bit for bit; only libm's exp/tanh/pow against numpy's could differ, in the
last bit (~1e-16 relative).
"""
import functools
import shutil
import signal  # noqa: F401  (kept for parity with the serve tests' imports)
import warnings

import numpy as np
import pytest

from adaptive_rb.controllers import CONTROLLER_NAMES, check_controller, controller_parameters
from adaptive_rb.controllers.adaptive import SlidingLawController
from adaptive_rb.export import EXPORTABLE, NOT_EXPORTABLE, CController, check_exportable, export_c
from adaptive_rb.export._translate import Untranslatable
from adaptive_rb.presets import load_preset
from adaptive_rb.reference import Reference
from adaptive_rb.simulate import simulate

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="needs the system C compiler cc")

RTOL = 1e-12
PLANTS = ("xy_table", "two_link_arm", "panda")


@functools.lru_cache(maxsize=None)
def _preset(name):
    """The preset with its sliding-variable laws' model feed-forward off: G(q_d) needs Pinocchio at run time
    and is not exported (refused by name, test_a_model_feedforward_is_refused_by_name)."""
    p = load_preset(name)
    return p.with_overrides({f"controllers.{c}.feedforward": "none" for c in p.controller_names
                             if "feedforward" in controller_parameters(c)})


def test_a_model_feedforward_is_refused_by_name():
    ctrl = load_preset("two_link_arm").build_controller("robust_adaptive")  # feedforward 'auto': G(q_d)
    with pytest.raises(NotImplementedError, match="feedforward = 'desired' needs the robot's model"):
        export_c(ctrl)


@functools.lru_cache(maxsize=None)
def _log(preset, controller):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return _preset(preset).simulate(controller, duration=0.4 if preset == "panda" else 1.0, progress=False)


def _close(name, a, b, rtol=RTOL):
    """|a − b| ≤ rtol·|a| elementwise, with the floor rtol·max|a| of that signal for entries near 0."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    scale = max(float(np.max(np.abs(a))), 1e-300)
    np.testing.assert_allclose(b, a, rtol=rtol, atol=rtol * scale, err_msg=name)


def _replay(preset, controller, fused=True, ctrl=None):
    res = _log(preset, controller)
    py = ctrl if ctrl is not None else _preset(preset).build_controller(controller)
    pid = not isinstance(py, SlidingLawController)  # one law per joint, its state per joint
    if not pid:
        py.fused = fused
    c = CController(py)
    py.reset()
    c.reset()
    rows = {}

    def keep(key, a, b):
        rows.setdefault(key, ([], []))
        rows[key][0].append(np.array(a, dtype=float))
        rows[key][1].append(np.array(b, dtype=float))

    for k in range(res.n_steps):
        ref = Reference(res.q_d[k], res.v_d[k], res.a_d[k])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            u_py = py.update(res.t[k], res.q_meas[k], res.v_meas[k], ref)
        u_c = c.update(res.t[k], res.q_meas[k], res.v_meas[k], ref)
        keep("u", u_py, u_c)
        if pid:  # every diagnostic, and the integral state (the PID's one estimate)
            assert set(py.diagnostics) == set(c.diagnostics)
            for key in py.diagnostics:
                keep(f"diagnostics.{key}", py.diagnostics[key], c.diagnostics[key])
            keep("estimates", _python_state(py), c.estimates if controller != "pd" else np.zeros(py.n_joints))
            continue
        sig_py, _, count_py = py.diagnostics_packed()
        sig_c, _, count_c = c.diagnostics_packed()
        keep("signals", sig_py, sig_c)
        keep("estimates", py._est, c.estimates)
        keep("count", count_py, count_c)
    return res, {k: (np.array(a), np.array(b)) for k, (a, b) in rows.items()}


def _python_state(py):
    """The Python controller's per-joint state after an update, in the C state's layout (CController.estimates)."""
    name = type(py).__name__
    if name in ("ADRCController", "ESOCompensatedController"):  # [ẑ_1, ẑ_2, ẑ_3, u_told] (+ θ̂_f, d̂)
        z = np.stack([*py._z, py._u_told], axis=-1)
        if name == "ADRCController":
            return z
        x = np.concatenate([z, py._theta, py._dz], axis=-1)
        if py.robust is None:
            return x
        # the funnel term's K̂, ρ̂, ε_0 − ε_∞ and outside count
        span = np.broadcast_to(py._funnel.boundary._span, py._rho.shape)
        return np.concatenate([x, py._K, py._rho[..., None], span[..., None], py._count[..., None]], axis=-1)
    state = {"PIDController": "_integral", "DisturbanceObserverController": "_x"}.get(name)
    return getattr(py, state) if state else np.zeros(py.n_joints)


CASES = [pytest.param(p, c, marks=[pytest.mark.slow] if p == "panda" else []) for p in PLANTS for c in EXPORTABLE]


@pytest.mark.parametrize("preset, controller", CASES)
def test_replayed_log_matches_python_law(preset, controller):
    if getattr(_preset(preset).build_controller(controller), "robot", None) is not None:
        # the preset's PD/PID compensates gravity (panda): G(q) needs Pinocchio at run time, refused by name
        with pytest.raises(NotImplementedError, match="gravity_compensation"):
            CController(_preset(preset).build_controller(controller))
        return
    res, rows = _replay(preset, controller)
    assert res.meta["status"] == "ok"
    np.testing.assert_array_equal(rows["u"][0], res.u)  # the fresh Python controller reproduces the log
    for key, (py, c) in rows.items():
        cols = py.shape[-1] if key == "estimates" and py.ndim == 3 else 0
        for j in range(cols):  # each estimate column on its own scale
            _close(f"{preset}/{controller}: {key}[..., {j}]", py[..., j], c[..., j])
        if not cols:
            _close(f"{preset}/{controller}: {key}", py, c)
    # the run exercised the law: the adaptive estimates (the PID's integral) moved
    if controller not in ("sliding_mode", "pd"):
        assert np.max(np.abs(rows["estimates"][0][-1] - rows["estimates"][0][0])) > 0


def _eso_compositions():
    """Every composition eso_compensated accepts (subsets of ESO_TERMS with at most one Stribeck term)."""
    from itertools import combinations

    from adaptive_rb.controllers.eso_compensated import ESO_TERMS, STRIBECK_TERMS

    return [t for k in range(len(ESO_TERMS) + 1) for t in combinations(ESO_TERMS, k)
            if sum(x in STRIBECK_TERMS for x in t) <= 1]


@pytest.mark.parametrize("preset, terms", [
    pytest.param(p, t, marks=[] if p == "xy_table" and len(t) >= 3 else [pytest.mark.slow])
    for p in ("xy_table", "two_link_arm") for t in _eso_compositions()])
def test_eso_compensated_adaptation_replays_bit_close(preset, terms):
    """The preset's rates are 0 (datasheet compensation); with the observer-driven updates of θ̂_f and d̂ on, and
    with a subset of the terms (folded out of the C), the C follows the Python estimates to the same bound."""
    vs = _preset(preset).build_controller("eso_compensated").stribeck_velocity
    ctrl = _preset(preset).build_controller("eso_compensated", terms=terms, friction_rate=[0.5, 0.5, 5.0],
                                            deadzone_rate=[0.5, 0.5], friction_stribeck_min=0.5 * vs)
    _, rows = _replay(preset, "eso_compensated", ctrl=ctrl)
    py, c = rows["estimates"]
    for j in range(py.shape[-1]):
        _close(f"{terms}: estimates[..., {j}]", py[..., j], c[..., j])
    for key in ("u", *(k for k in rows if k.startswith("diagnostics."))):
        _close(f"{terms}: {key}", *rows[key])
    moved = np.max(np.abs(py[-1] - py[0]), axis=0)  # per state column, over the joints
    assert np.all(moved[:4] > 0)  # the observer and the command it was told of
    if "friction" in terms:
        assert np.all(moved[4:7] > 0)  # θ̂_f adapted
    if "deadzone" in terms:
        assert np.all(moved[7:9] > 0)  # d̂_r, d̂_l adapted
    if not terms:  # ADRC bit for bit: the estimates stay at their initial values
        np.testing.assert_array_equal(moved[4:], 0.0)
    if "stribeck" in terms:
        assert np.max(rows["diagnostics.stribeck_damping"][0]) > 0  # the damping term acted


@pytest.mark.parametrize("controller", ["robust_adaptive", "adaptive"])
def test_replay_matches_the_term_by_term_path(controller):
    """The numpy term path (the fused kernel's reference) agrees with the C to the same bound."""
    _, rows = _replay("xy_table", controller, fused=False)
    for key, (py, c) in rows.items():
        _close(f"terms/{controller}: {key}", py, c)


def test_automatic_initial_funnel_is_chosen_in_c_as_in_python():
    """ε_0 left to the run (every robot's default preset) is chosen from s(0) by the same law."""
    ctrl = _preset("two_link_arm").build_controller("robust_adaptive", funnel_initial=None)
    assert not ctrl.funnel.boundary.resolved
    assert export_c(ctrl).auto_initial
    _, rows = _replay("two_link_arm", "robust_adaptive", ctrl=ctrl)
    for key, (py, c) in rows.items():
        _close(f"auto ε_0: {key}", py, c)
    # F(0) = ε_0 = max(2|s(0)|, 10 ε_∞): the C's first funnel boundary is that value
    s0 = rows["signals"][0][0, 2]
    np.testing.assert_allclose(rows["signals"][1][0, 3], np.maximum(2 * np.abs(s0), 10 * ctrl.funnel.boundary.final),
                               rtol=1e-15)


#: Variants of a law the default tier already closes the loop on (adaptive, pid); all run in the slow tier.
SIL_VARIANTS = {"adaptive_no_comp", "adaptive_gain_matched", "pd"}


@pytest.mark.parametrize("preset", ["xy_table", "two_link_arm"])
@pytest.mark.parametrize("controller", [pytest.param(c, marks=[pytest.mark.slow] if c in SIL_VARIANTS else [])
                                        for c in EXPORTABLE])
def test_closed_loop_with_the_c_controller_matches_python(preset, controller):
    """Software in the loop: simulate with the compiled C as the controller; the state, the command and every
    diagnostic of the run match the Python controller's to 1e-9."""
    p = _preset(preset)
    sim = p.simulation
    runs = {}
    for kind in ("python", "c"):
        plant = p.build_plant()
        ctrl = p.build_controller(controller, plant=plant)
        ctrl = CController(ctrl) if kind == "c" else ctrl
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            runs[kind] = simulate(plant, ctrl, p.build_reference(), 1.0, control_dt=sim["control_dt"],
                                  substeps=sim["substeps"], integrator=sim["integrator"], q0=sim.get("q0"),
                                  v0=sim.get("v0"), progress=False)
    py, c = runs["python"], runs["c"]
    assert c.meta["status"] == "ok"
    for key in ("q", "v", "u", "tau"):
        _close(f"closed loop {key}", getattr(py, key), getattr(c, key), rtol=1e-9)
    assert set(py.diagnostics) == set(c.diagnostics)
    for key in py.diagnostics:
        _close(f"closed loop {key}", py.diagnostics[key], c.diagnostics[key], rtol=1e-9)


@pytest.mark.parametrize("controller", EXPORTABLE)
def test_c_controller_honours_the_contract(controller):
    ctrl = _preset("xy_table").build_controller(controller)
    c = CController(ctrl)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        check_controller(c)
        ctrl.reset()
        ref = Reference(np.array([1e-3, -2e-3]), np.array([0.01, 0.0]), np.zeros(2))
        ctrl.update(0.0, np.zeros(2), np.zeros(2), ref)
    # the same diagnostics keys as the Python controller
    assert set(c.diagnostics) == set(ctrl.diagnostics)


def test_non_finite_input_is_refused_and_leaves_the_state():
    c = CController(_preset("xy_table").build_controller("adaptive"))
    ref = Reference(np.zeros(2), np.zeros(2), np.zeros(2))
    c.update(0.0, np.array([1e-3, 0.0]), np.zeros(2), ref)
    before = c.estimates
    with pytest.raises(ValueError, match="q contains NaN at joint 1"):
        c.update(1e-3, np.array([0.0, np.nan]), np.zeros(2), ref)
    # the C itself refuses too (the binding's check bypassed): returns 1, nothing written
    u = np.full(2, 7.0)
    assert c._update_c(c._pp, c._sp, 1e-3, np.array([0.0, np.inf]), np.zeros(2), np.zeros(2), np.zeros(2),
                       np.zeros(2), u) == 1
    np.testing.assert_array_equal(u, 7.0)
    np.testing.assert_array_equal(c.estimates, before)


def test_allow_list_covers_every_registered_controller_and_refuses_by_name():
    assert set(EXPORTABLE).isdisjoint(NOT_EXPORTABLE)
    assert set(EXPORTABLE) | set(NOT_EXPORTABLE) == set(CONTROLLER_NAMES)
    with pytest.raises(NotImplementedError, match="passivity_adaptive.*Slotine–Li needs Pinocchio"):
        check_exportable("passivity_adaptive")
    with pytest.raises(NotImplementedError, match="'model_based'.*M\\(q\\)"):
        check_exportable("model_based")
    with pytest.raises(NotImplementedError, match="gravity_compensation needs the robot's G\\(q\\)"):
        export_c(_preset("xy_table").build_controller("pd", gravity_compensation=True))
    assert set(NOT_EXPORTABLE) == {"model_based", "passivity_adaptive", "passivity_robust_adaptive"}
    with pytest.raises(NotImplementedError, match="PassivityAdaptiveController cannot be exported"):
        export_c(_preset("xy_table").build_controller("passivity_adaptive"))


def test_generated_c_is_specialised_to_the_terms_that_are_on():
    p = _preset("xy_table")
    sm = export_c(p.build_controller("sliding_mode"), prefix="sm")
    ra = export_c(p.build_controller("robust_adaptive"), prefix="ra")
    assert "funnel_row" not in sm.source and "bound_torque" not in sm.source
    assert "sm_funnel" not in sm.header and "ra_funnel_row" in ra.source and "double bounds_rate[RA_N][4];" in ra.header
    assert "malloc" not in ra.source and "#include <stdlib.h>" not in ra.source


def _other_stribeck_regressor(w, inv_vs):
    """A substituted law: the Stribeck column with exp(−|w/v_s|) (a test double, not the shipped law)."""
    x = abs(w * inv_vs)
    E = np.exp(-x)
    sgn_w = np.sign(w)
    p1 = E * sgn_w
    return sgn_w - p1, p1, w


def test_a_law_replaced_at_its_home_is_the_law_exported(monkeypatch):
    """The export reads the law's source at its home: a new law there is the C's law, nothing else moves."""
    from adaptive_rb._jit import law
    from adaptive_rb.terms import friction as fr

    ctrl = _preset("xy_table").build_controller("adaptive")
    shipped = export_c(ctrl).source
    monkeypatch.setattr(fr, "friction_regressor", law(_other_stribeck_regressor))
    ctrl = _preset("xy_table").build_controller("adaptive")
    ctrl.fused = False  # the numpy term path reads the law at its home at call time
    substituted = export_c(ctrl).source
    assert "exp((-x))" in substituted and "exp((-x))" not in shipped
    _, rows = _replay("xy_table", "adaptive", fused=False, ctrl=ctrl)
    for key, (py, c) in rows.items():
        _close(f"substituted: {key}", py, c)
    monkeypatch.undo()
    _, shipped_rows = _replay("xy_table", "adaptive")
    assert np.max(np.abs(shipped_rows["u"][0] - rows["u"][0])) > 1e-9  # the substitution did change the law


def _other_observer_step(q, z1, z2, z3, u, first, b0, dt, l1, l2, l3):
    """A substituted observer step: half the disturbance correction (a test double, not the shipped law)."""
    acc = z3 + b0 * u
    p1 = z1 + dt * z2 + 0.5 * dt * dt * acc
    p2 = z2 + dt * acc
    p3 = z3
    if first:
        p1 = q
        p2 = q - q
        p3 = q - q
    r = q - p1
    return p1 + l1 * r, p2 + l2 * r, p3 + 0.5 * l3 * r


@pytest.mark.parametrize("controller", ["adrc", "eso_compensated"])
def test_the_observer_step_replaced_at_its_home_is_the_step_both_paths_run(monkeypatch, controller):
    """adrc.eso_update is the one source of the observer's step: substituted there, the Python controller and its
    exported C both run the new step (and agree), and the command changes."""
    from adaptive_rb._jit import law
    from adaptive_rb.controllers import adrc

    _, shipped = _replay("xy_table", controller)
    monkeypatch.setattr(adrc, "eso_update", law(_other_observer_step))
    ctrl = _preset("xy_table").build_controller(controller)
    assert "(0.5 * l3)" in export_c(ctrl).source
    _, rows = _replay("xy_table", controller, ctrl=ctrl)
    for key, (py, c) in rows.items():
        _close(f"substituted observer: {key}", py, c)
    assert np.max(np.abs(shipped["u"][0] - rows["u"][0])) > 1e-9  # the substitution did change the law


def test_eso_compensated_c_holds_only_the_terms_that_are_on():
    p = _preset("xy_table")
    full = export_c(p.build_controller("eso_compensated"), prefix="e").source
    dz = export_c(p.build_controller("eso_compensated", terms=("deadzone",)), prefix="e").source
    core = export_c(p.build_controller("eso_compensated", terms=()), prefix="e").source
    assert all(f"e_{f}(" in full for f in ("friction_regressor", "stribeck_damping", "deadzone_command"))
    assert "e_deadzone_command(" in dz and "e_friction_regressor(" not in dz and "e_stribeck_damping(" not in dz
    assert "e_eso_update(" in core and not any(f"e_{f}(" in core for f in ("friction_regressor", "stribeck_damping",
                                                                           "deadzone_command", "box_step"))


def _with_while(x):
    while x > 0:
        x = x - 1.0
    return x


def test_a_construct_outside_the_subset_is_refused_naming_the_line():
    from adaptive_rb.export._translate import Translator

    tr = Translator("t", "T_N", {}, "P", "t_params", {}, {})
    with pytest.raises(Untranslatable, match=r"_with_while \(line \d+\): While is outside the C subset"):
        tr.function(_with_while)


def test_cli_writes_compilable_ascii_c_and_refuses_by_name(tmp_path, capsys):
    import subprocess

    from adaptive_rb.cli import main

    assert main(["export", "xy_table", "--controller", "sliding_mode", "-o", str(tmp_path / "out"),
                 "--prefix", "smc"]) == 0
    h, c = tmp_path / "out" / "smc.h", tmp_path / "out" / "smc.c"
    for path in (h, c):
        path.read_text(encoding="ascii")  # plain ASCII: any embedded tool chain reads it
    proc = subprocess.run(["cc", "-O2", "-std=c99", "-Wall", "-Werror", "-pedantic", "-c", str(c), "-o",
                           str(tmp_path / "smc.o")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert main(["export", "xy_table", "--controller", "model_based", "-o", str(tmp_path / "no")]) == 2
    assert "'model_based' cannot be exported (needs the robot's M(q)" in capsys.readouterr().err
    assert not (tmp_path / "no").exists()
