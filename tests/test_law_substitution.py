"""A law is written once: substituted at its one home, every path runs the new law.

The plant's laws (the Stribeck curve, the encoder's quantization and the drive's deadzone) are
substituted together, in one fresh interpreter, which runs the same short closed loop through
the three paths of adaptive_rb — the Python loop (``simulate(compiled=False)``), the compiled
loop (``simulate(compiled=True)``, numba kernels) and the batched lockstep loop
(``simulate_batch`` on B = 2 identical plants) —
with the laws replaced at their home before anything is compiled, against the same loop as
shipped. The three paths must agree with each other bit for bit, as they do as shipped, each
must obey every new law exactly in its log (friction, measured position, applied force), and
each must move away from the shipped result by a clear margin: a path that kept a copy of an
old law would disagree with the others.

numba resolves a kernel's globals when it first compiles it and, with ``cache=True``,
would load machine code compiled earlier from its on-disk cache (whose index knows the
source files, not a law replaced at run time): the substituted run therefore gets a
fresh, empty ``NUMBA_CACHE_DIR``, so that it compiles every kernel anew (once for the family).
"""
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

pytest.importorskip("numba")

#: every case compiles every kernel anew in a fresh interpreter
pytestmark = pytest.mark.slow

#: The closed loop of every case: the XY table (Tustin stick–slip at every reversal, the motion
#: in the Stribeck regime: the reference peaks at 0.4–0.5 mm/s, v_s = 1 mm/s) under its preset's
#: PD gains, 0.8 s at 1 kHz with RK4, through the Python loop, the compiled loop and a batch of two.
_LOOP = textwrap.dedent("""
    import json, sys, warnings
    import numpy as np

    {substitute}

    from adaptive_rb.plant import _kernels
    from adaptive_rb.plant import nonlinearities as nl
    from adaptive_rb.batch import BatchPlant, simulate_batch
    from adaptive_rb.presets import load_preset
    from adaptive_rb.simulate import simulate

    DURATION = 0.8
    FIELDS = ("q", "q_meas", "u", "tau")
    preset = load_preset("xy_table")
    sim = preset.simulation
    out = {{}}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for name, compiled in (("python", False), ("compiled", True)):
            plant = preset.build_plant()
            ctrl = preset.build_controller("pd", plant=plant)
            res = simulate(plant, ctrl, preset.build_reference(), DURATION, control_dt=sim["control_dt"],
                           substeps=sim["substeps"], integrator=sim["integrator"], progress=False,
                           compiled=compiled)
            out[name] = {{k: getattr(res, k).tolist() for k in FIELDS + ("friction", "v")}}
            out[name]["stuck_steps"] = int(np.count_nonzero(np.any(res.v == 0.0, axis=1)))
        # two identical plants on the ModelPool, with Plant's stick solver
        bp = BatchPlant.from_plants([preset.build_plant(), preset.build_plant()], stick_solver="exact")
        ctrl = preset.build_controller("pd", plant=preset.build_plant())
        res = simulate_batch(bp, ctrl, preset.build_reference(), DURATION, control_dt=sim["control_dt"],
                             substeps=sim["substeps"], integrator=sim["integrator"], record=True)
        out["batch"] = {{k: res.trace[k].tolist() for k in FIELDS}}
    # the law as every path now compiles it, at one speed inside the Stribeck regime
    out["tustin_at_half_vs"] = float(nl.tustin(0.5e-3, 1.0, 20.0, 10.0, 150.0, 1.0e-3))
    out["kernel_alias_is_the_law"] = _kernels.tustin_sliding is nl.tustin
    print(json.dumps(out))
""")

#: Stribeck exponent 2 -> 1: g(v) = F_c + (F_s − F_c) exp(−|v/v_s|), at the law's one home,
#: before anything has been compiled.
_EXPONENT_ONE = textwrap.dedent("""
    import numba
    from adaptive_rb.plant import nonlinearities as _home

    assert not _home.tustin.signatures, "a law was compiled before it could be substituted"

    def _stribeck_exponent_one(v, coulomb, span, stribeck_velocity):
        x = v / stribeck_velocity
        return coulomb + span * np.exp(-np.abs(x))

    _home.stribeck = numba.njit(_stribeck_exponent_one)
""")


def _run(substitute: str, cache_dir=None) -> dict:
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = str(cache_dir)
    proc = subprocess.run([sys.executable, "-c", _LOOP.format(substitute=substitute)], capture_output=True,
                          text=True, env=env, timeout=1800)  # a hang guard: a cold compile takes minutes under load
    assert proc.returncode == 0, proc.stderr[-4000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    for key in ("python", "compiled", "batch"):
        for name, value in out[key].items():
            if isinstance(value, list):
                out[key][name] = np.array(value)
    return out


@pytest.fixture(scope="module")
def baseline():
    """The three paths as shipped (the usual numba cache)."""
    return _run("")


def _assert_paths_agree(out):
    """The three paths as they agree as shipped: the compiled loop is the Python loop bit for bit,
    and a batch run with Plant's stick solver is its simulate() bit for bit on the prismatic XY
    table (ABA's WORLD and LOCAL conventions coincide there; tests/test_batch.py)."""
    for name in ("q", "q_meas", "u", "tau", "friction"):
        np.testing.assert_array_equal(out["compiled"][name], out["python"][name], err_msg=name)
    for k in range(2):
        for name in ("q", "q_meas", "u", "tau"):
            np.testing.assert_array_equal(out["batch"][name][:, k], out["python"][name], err_msg=name)


def _paths(out):
    """(name, log) of every path's run: each a dict of (N, n) arrays q, q_meas, u, tau."""
    yield "python", out["python"]
    yield "compiled", out["compiled"]
    for k in range(2):
        yield f"batch run {k}", {name: out["batch"][name][:, k] for name in ("q", "q_meas", "u", "tau")}


#: The encoder reads the count below (floor instead of the nearest) and the drive's gain outside
#: the deadband is 25 % higher, both at their one home, before anything has been compiled.
_SENSOR_ACTUATOR = textwrap.dedent("""
    import numba
    from adaptive_rb.plant import nonlinearities as _home

    assert not _home.quantize.signatures and not _home.deadzone.signatures, "compiled before substituted"

    def _quantize_floor(q, resolution):
        ideal = resolution <= 0.0
        return np.floor(q / (resolution + ideal)) * resolution + ideal * q

    def _deadzone_stiffer(u, right, left, slope_right, slope_left):
        return (u >= right) * (1.25 * slope_right * (u - right)) + (u <= left) * (1.25 * slope_left * (u - left))

    _home.quantize = numba.njit(_quantize_floor)
    _home.deadzone = numba.njit(_deadzone_stiffer)
""")


@pytest.fixture(scope="module")
def substituted(tmp_path_factory):
    """The three paths with every plant law of the family substituted, in one fresh interpreter."""
    return _run(_EXPONENT_ONE + _SENSOR_ACTUATOR, cache_dir=tmp_path_factory.mktemp("numba_cache"))


def test_stribeck_exponent_substituted_at_its_home_changes_every_path(substituted, baseline):
    base, sub = baseline, substituted
    # the run exercises stick–slip: the substituted law acts where the joints stop and break away
    assert base["python"]["stuck_steps"] > 50 and sub["python"]["stuck_steps"] > 50
    # the law every path compiled: exp(−(1/2)²) as shipped, exp(−1/2) substituted
    x = 0.5
    assert base["tustin_at_half_vs"] == pytest.approx(20.0 + 10.0 * np.exp(-x * x) + 150.0 * 0.5e-3, rel=1e-15)
    assert sub["tustin_at_half_vs"] == pytest.approx(20.0 + 10.0 * np.exp(-x) + 150.0 * 0.5e-3, rel=1e-15)
    assert base["kernel_alias_is_the_law"] and sub["kernel_alias_is_the_law"]

    _assert_paths_agree(base)
    _assert_paths_agree(sub)

    # the friction both loops log (the force at each step's start) on the sliding steps is the new law,
    # σ [F_c + (F_s − F_c) exp(−|v/v_s|)] + F_v v, to rounding; and the motion is in the Stribeck regime,
    # where the two laws differ (by at most 0.18 (F_s − F_c), at |v| = 0.39 v_s): their RMS difference
    # over the sliding steps exceeds 5 % of F_s − F_c (10 N, 5 N) on each axis
    from adaptive_rb.presets import load_preset

    fr = load_preset("xy_table").build_plant().friction
    for name in ("python", "compiled"):
        v, f = sub[name]["v"], sub[name]["friction"]
        sliding = v != 0.0
        assert sliding.mean() > 0.3, name
        sign = np.sign(v)
        new = sign * (fr.coulomb + fr.span * np.exp(-np.abs(v / fr.stribeck_velocity))) + fr.viscous * v
        old = sign * (fr.coulomb + fr.span * np.exp(-(v / fr.stribeck_velocity) ** 2)) + fr.viscous * v
        np.testing.assert_allclose(f[sliding], new[sliding], rtol=1e-12, atol=1e-9, err_msg=name)
        for j in range(2):
            on = sliding[:, j]
            assert np.sqrt(np.mean((new - old)[on, j] ** 2)) > 0.05 * fr.span[j], (name, j)
    # and each path moved by a clear margin while the paths agree to the last bit: q by more than 2 % of
    # the tracking error's RMS on each axis
    base_q = base["python"]["q"]
    ref = _reference_q(base_q.shape[0])
    size = np.sqrt(np.mean((base_q - ref) ** 2, axis=0))
    for name, log in _paths(sub):
        change = np.sqrt(np.mean((log["q"] - base_q) ** 2, axis=0))
        assert np.all(change > 0.02 * size), (name, change, size)


def test_sensor_and_actuator_laws_substituted_at_their_home_change_every_path(substituted, baseline):
    """quantize and deadzone replaced at their home: every path's log obeys the new laws exactly
    (q_meas = r floor(q / r), τ = 1.25 m (sat(u) − d) outside the band), and the runs move."""
    from adaptive_rb.presets import load_preset

    sub = substituted
    _assert_paths_agree(sub)
    plant = load_preset("xy_table").build_plant()
    r, dz, lim = plant.sensor.resolution, plant.deadzone, plant.saturation.limit
    base = baseline["python"]
    assert np.any(base["q_meas"] != np.floor(base["q"] / r) * r)  # as shipped: the nearest count
    for name, log in _paths(sub):
        np.testing.assert_array_equal(log["q_meas"], np.floor(log["q"] / r) * r, err_msg=name)
        u = np.clip(log["u"], -lim, lim)
        tau = np.where(u >= dz.right, 1.25 * dz.slope_right * (u - dz.right),
                       np.where(u <= dz.left, 1.25 * dz.slope_left * (u - dz.left), 0.0))
        np.testing.assert_array_equal(log["tau"], tau, err_msg=name)
        outside = (u >= dz.right) | (u <= dz.left)
        assert outside.mean() > 0.5, name  # the drive works outside its deadband most of the time
        assert np.sqrt(np.mean((log["q"] - base["q"]) ** 2)) > 1e-7, name  # > one count RMS


def _reference_q(n_steps: int) -> np.ndarray:
    from adaptive_rb.presets import load_preset

    p = load_preset("xy_table")
    ref = p.build_reference()
    dt = p.simulation["control_dt"]
    return np.array([ref(k * dt).q for k in range(n_steps)])
