"""Inputs a user can get wrong, or that are hostile: each is refused before any work with one line that
names the file or option, the key, the rule and the value, or it takes effect. Never a traceback, a
hang, or a setting that quietly switches off.

Classes: a preset never runs code (``[controllers."module:attr"]`` needs ``--allow-import``); faults in a
user controller's module; bools where numbers belong; sizes and counts checked against their cost;
settings that would quietly switch off; errors blamed on the key the user wrote.
"""
import sys
import textwrap

import numpy as np
import pytest

from adaptive_rb.cli import main
from adaptive_rb.controllers import allowing_imports, make_controller
from adaptive_rb.controllers import _user
from adaptive_rb.model import data_dir
from adaptive_rb.presets import load_preset

XY_URDF = str(data_dir("urdf") / "xy_table.urdf")
SHORT = ("--duration", "0.02", "--transient", "0", "--no-progress")

USER_MODULE = '''\
import numpy as np


class GoodPD:
    def __init__(self, n_joints, dt, kp=100.0, kd=10.0):
        self.n_joints, self.dt, self.diagnostics = n_joints, dt, {}
        self.kp, self.kd = float(kp), float(kd)

    def reset(self):
        pass

    def update(self, t, q, v, ref):
        return self.kp * (ref.q - q) + self.kd * (ref.v - v)


class NoReset:
    def __init__(self, n_joints, dt):
        self.n_joints, self.dt, self.diagnostics = n_joints, dt, {}

    def update(self, t, q, v, ref):
        return np.zeros(self.n_joints)


class NoDt:
    def __init__(self, n_joints, dt):
        self.n_joints, self.diagnostics = n_joints, {}

    def reset(self):
        pass

    def update(self, t, q, v, ref):
        return np.zeros(self.n_joints)


class Raises:
    def __init__(self, n_joints, dt, kp=1.0):
        raise RuntimeError("cannot build")


def a_function(n_joints, dt):
    return 42


NOT_CALLABLE = 3
'''


def run_cli(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def one_line_error(rc, err, *needles):
    """Exit 2, one line on stderr naming every needle, no traceback."""
    assert rc == 2, err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if "error:" in line]
    assert len(lines) == 1, err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    """A module ``trust_user_ctrl`` (plus a broken ``trust_syntax`` and ``trust_boom``) importable from tmp_path."""
    (tmp_path / "trust_user_ctrl.py").write_text(USER_MODULE)
    (tmp_path / "trust_syntax.py").write_text("def broken(:\n    pass\n")
    (tmp_path / "trust_boom.py").write_text("raise RuntimeError('import-time failure')\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    for mod in ("trust_user_ctrl", "trust_syntax", "trust_boom"):
        sys.modules.pop(mod, None)
    for name in [n for n in _user._REGISTRY if n.startswith(("trust_", "builtins:"))]:
        del _user._REGISTRY[name]


def preset_with(tmp_path, controller_tables: str, name="p.toml") -> str:
    path = tmp_path / name
    path.write_text(f'[robot]\nsource = "{XY_URDF}"\n[simulation]\nduration = 0.02\ncontrol_dt = 1e-3\n'
                    '[reference]\namplitude = [2.0e-3, 2.0e-3]\nfrequency = [5.0, 5.0]\n'
                    + textwrap.dedent(controller_tables))
    return str(path)


# ----------------------------------------------------------------- 1. a preset never runs code
def test_builtins_print_in_a_preset_prints_nothing_and_is_refused(tmp_path, capsys):
    path = preset_with(tmp_path, '[controllers."builtins:print"]\n')
    rc, out, err = run_cli(capsys, "run", path, *SHORT)
    line = one_line_error(rc, err, path, '[controllers."builtins:print"]', "--allow-import builtins")
    assert out == "" and "2 0.001" not in err, (out, err)  # print(n_joints, dt) never ran
    assert "builtins:print" not in _user._REGISTRY
    assert "register(" in line


@pytest.mark.parametrize("command", ["run", "compare", "margins", "tune", "montecarlo"])
def test_every_command_that_loads_a_preset_refuses_an_unallowed_module(tmp_path, capsys, user_module, command):
    path = preset_with(tmp_path, '[controllers."trust_user_ctrl:GoodPD"]\nkp = 50.0\n')
    extra = {"tune": ("--controller", "pd"), "montecarlo": ("--runs", "1")}.get(command, ())
    rc, out, err = run_cli(capsys, command, path, *extra)
    one_line_error(rc, err, path, "--allow-import trust_user_ctrl")
    assert "trust_user_ctrl" not in sys.modules  # refused before the import


def test_python_api_refuses_then_allows(tmp_path, user_module):
    path = preset_with(tmp_path, '[controllers."trust_user_ctrl:GoodPD"]\nkp = 50.0\n')
    with pytest.raises(ValueError, match=r"would import module 'trust_user_ctrl'"):
        load_preset(path)
    assert "trust_user_ctrl" not in sys.modules
    with allowing_imports(["trust_user_ctrl"]):
        p = load_preset(path)
    assert p.gains("trust_user_ctrl:GoodPD") == {"kp": 50.0}
    # loading it registered the controller (its code has run, by the user's say); once that is undone,
    # the allowance is seen to have ended with the block
    del _user._REGISTRY["trust_user_ctrl:GoodPD"]
    with pytest.raises(ValueError, match="would import"):
        load_preset(path)


def test_a_registered_controller_needs_no_allowance(tmp_path, user_module):
    import trust_user_ctrl

    _user.register("trust_user_ctrl:GoodPD", trust_user_ctrl.GoodPD)
    p = load_preset(preset_with(tmp_path, '[controllers."trust_user_ctrl:GoodPD"]\nkp = 50.0\n'))
    assert p.build_controller("trust_user_ctrl:GoodPD").kp == 50.0


@pytest.mark.slow
def test_allow_import_runs_the_preset_and_its_gain_takes_effect(tmp_path, capsys, user_module):
    import json

    soft = preset_with(tmp_path, '[controllers."trust_user_ctrl:GoodPD"]\nkp = 1.0\nkd = 1.0\n', "soft.toml")
    stiff = preset_with(tmp_path, '[controllers."trust_user_ctrl:GoodPD"]\nkp = 1.0e5\nkd = 2.0e3\n', "stiff.toml")
    args = ("--controller", "trust_user_ctrl:GoodPD", "--json", "--duration", "0.3", "--transient", "0",
            "--no-progress")
    rms = {}
    for path in (soft, stiff):
        rc, out, err = run_cli(capsys, "run", path, "--allow-import", "trust_user_ctrl", *args)
        assert rc in (0, 1), err
        rms[path] = max(json.loads(out)["controllers"]["trust_user_ctrl:GoodPD"]["rms_error"])
    # kp 1e5 N/m (kd T / m ~ 0.2: stable sampled) against 1 N/m on a ~9 kg axis, 5 rad/s sinusoids:
    # the stiff gains track far better
    assert rms[stiff] < 0.1 * rms[soft]


def test_a_module_named_by_controller_is_the_users_say(tmp_path, capsys, user_module):
    path = preset_with(tmp_path, '[controllers."trust_user_ctrl:GoodPD"]\nkp = 50.0\n')
    rc, out, err = run_cli(capsys, "run", path, "--controller", "trust_user_ctrl:GoodPD", *SHORT)
    assert rc == 0, err


def test_set_of_an_unallowed_module_table_is_refused_before_import(capsys, user_module):
    rc, out, err = run_cli(capsys, "run", "xy_table", "--set", "controllers.trust_user_ctrl:GoodPD.kp=1", *SHORT)
    one_line_error(rc, err, "--set", "--allow-import trust_user_ctrl")
    assert "trust_user_ctrl" not in sys.modules


@pytest.mark.parametrize("module", ["../x", "a/b", "mod.py/", ".rel", "x:y", ""])
def test_allow_import_takes_module_names_only(capsys, module):
    rc, out, err = run_cli(capsys, "run", "xy_table", "--allow-import", module, *SHORT)
    one_line_error(rc, err, "--allow-import", repr(module))


# ------------------------------------------------------- 3. faults in a user controller's module
@pytest.mark.parametrize("spec, needles", [
    ("trust_syntax:X", ["SyntaxError", "trust_syntax.py:1"]),
    ("trust_boom:X", ["RuntimeError: import-time failure", "trust_boom.py:1"]),
    ("./trust_user_ctrl.py:GoodPD", ["not a path", "trust_user_ctrl:GoodPD"]),
    ("trust_user_ctrl.py:GoodPD", ["not a path"]),
    ("../trust_user_ctrl:GoodPD", ["not a path"]),
    ("trust_user_ctrl:NoReset", ["lacks reset"]),
    ("trust_user_ctrl:NoDt", ["lacks dt"]),
    ("trust_user_ctrl:a_function", ["(int) lacks n_joints"]),
    ("trust_user_ctrl:NOT_CALLABLE", ["must be a controller class or a factory", "int"]),
    ("trust_user_ctrl:Missing", ["has no attribute 'Missing'"]),
    ("trust_user_ctrl:Raises", ["RuntimeError: cannot build", "trust_user_ctrl.py:"]),
    ("no_such_module_x:C", ["cannot import module 'no_such_module_x'"]),
])
def test_a_faulty_user_module_is_one_line_exit_2(capsys, user_module, spec, needles):
    rc, out, err = run_cli(capsys, "run", preset_with(user_module, ""), "--controller", spec, *SHORT)
    one_line_error(rc, err, repr(spec), *needles)
    assert out == ""


@pytest.mark.parametrize("value, rule", [('"abc"', "a number"), ("true", "a number"), ('[1, "x"]', "a number")])
def test_a_user_gain_of_the_wrong_type_is_refused_by_key(capsys, user_module, value, rule):
    rc, out, err = run_cli(capsys, "run", preset_with(user_module, ""), "--controller", "trust_user_ctrl:GoodPD",
                           "--set", f"controllers.trust_user_ctrl:GoodPD.kp={value}", *SHORT)
    one_line_error(rc, err, "controllers.trust_user_ctrl:GoodPD.kp", rule, "100.0")


def test_a_user_gain_of_the_right_type_is_accepted(user_module):
    import trust_user_ctrl

    _user.register("trust_user_ctrl:GoodPD", trust_user_ctrl.GoodPD)
    assert make_controller("trust_user_ctrl:GoodPD", 2, 1e-3, kp=3).kp == 3.0
    assert make_controller("trust_user_ctrl:GoodPD", 2, 1e-3, kp=np.float64(2.5)).kp == 2.5


# --------------------------------------------------------- 5. a bool where a number is required
def _schema_keys(schema, prefix=""):
    for key, spec in schema.items():
        if isinstance(spec, dict):
            yield from _schema_keys(spec, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", spec[0]


NUMERIC_KINDS = ("vec", "mat", "vec3", "vec6", "float", "int")


def test_the_schema_kinds_are_all_known():
    from adaptive_rb.presets import SCHEMA

    kinds = {kind for _, kind in _schema_keys(SCHEMA)}
    assert kinds <= set(NUMERIC_KINDS) | {"str", "strlist", "table"}, kinds


@pytest.fixture(scope="module")
def bare_preset(tmp_path_factory):
    path = tmp_path_factory.mktemp("bare") / "bare.toml"
    path.write_text(f'[robot]\nsource = "{XY_URDF}"\n[simulation]\nduration = 0.02\n')
    return load_preset(path)


@pytest.mark.parametrize("key", [k for k, kind in _schema_keys(__import__("adaptive_rb.presets").presets.SCHEMA)
                                 if kind in NUMERIC_KINDS])
@pytest.mark.parametrize("value", [True, False, [True, 1.0]])
def test_every_numeric_preset_key_refuses_a_bool(bare_preset, key, value):
    with pytest.raises(ValueError, match=rf"{key.replace('.', '[.]')} must be .*(numeric|number|integer)") as err:
        bare_preset.with_overrides({key: value})
    assert "bare.toml" in str(err.value)


def _numeric_gains():
    from adaptive_rb._validate import _numeric
    from adaptive_rb.controllers import CONTROLLER_NAMES, controller_parameters

    for name in CONTROLLER_NAMES:
        for key, param in controller_parameters(name).items():
            if _numeric(param.default):
                yield name, key


@pytest.mark.parametrize("name, key", list(_numeric_gains()))
def test_every_numeric_gain_of_every_controller_refuses_a_bool(two_link_arm, name, key):
    for value in (True, [False, 1.0]):
        with pytest.raises(ValueError, match=rf"{key}.* bool"):
            make_controller(name, 2, 1e-3, robot=two_link_arm, **{key: value})


def test_bool_in_a_per_joint_array_is_refused_at_its_owner():
    from adaptive_rb.plant.nonlinearities import TustinFriction

    with pytest.raises(ValueError, match=r"TustinFriction.coulomb must be numeric, not a bool"):
        TustinFriction(n_joints=2, coulomb=[True, 1.0], static=2.0, viscous=0.0, stribeck_velocity=1.0)


# ------------------------------------------------ 2. no input exhausts the machine; 9. errors at the owner
@pytest.fixture
def bare(tmp_path):
    path = tmp_path / "bare.toml"
    path.write_text(f'[robot]\nsource = "{XY_URDF}"\n[reference]\namplitude = 1e-3\nfrequency = 1.0\n'
                    '[simulation]\nduration = 0.02\n[controllers.pd]\nkp = 1.0e4\nkd = 2.0e2\n')
    return str(path)


REFUSED = [  # argv after the preset, the needles of the one-line error
    (["run", "--duration", "1e308"], ["simulation.duration", "at most 1e+08"]),
    (["run", "--duration", "inf"], ["duration must be > 0"]),
    (["run", "--set", "simulation.substeps=1000000000"], ["simulation.substeps", "[1, 1000]", "1000000000"]),
    (["run", "--set", f"simulation.substeps={2**63 - 1}"], ["simulation.substeps", str(2**63 - 1)]),
    (["run", "--set", "simulation.substeps=0"], ["simulation.substeps", "[1, 1000]"]),
    (["run", "--set", "simulation.control_dt=1e-9", "--set", "simulation.substeps=1000", "--duration", "10"],
     ["simulation.duration", "1e+10 steps", "GiB"]),  # the log's memory binds first on any machine
    (["run", "--set", "simulation.substeps=1000", "--duration", "2000"], ["plant steps", "at most 1e+09"]),
    (["run", "--set", "plant.delay.time=1e300"], ["plant.delay.time", "at most 1e+06 control periods", "1.e+300"]),
    (["run", "--set", "plant.delay.time=1e5"], ["plant.delay.time", "at most 1e+06 control periods"]),
    (["run", "--set", "plant.delay.time=0.05"], ["plant.delay.time", "shorter than simulation.duration"]),
    (["run", "--set", "reference.frequency=1e308"], ["reference.frequency", "overflow", "1e+308"]),
    (["run", "--set", "reference.frequency=1e5"], ["reference.frequency", "Nyquist", "3141.59"]),
    (["run", "--set", "plant.sensor.seed=-1"], ["plant.sensor.seed", "[0, 2**63 - 1]", "-1"]),
    (["check", "--samples", "1000000000"], ["--samples", "[1, 1e+06]", "1000000000"]),
    (["check", "--samples", "0"], ["--samples", "[1, 1e+06]"]),
    (["check", "--seed", "-1"], ["--seed", "[0, 2**63 - 1]", "-1"]),
    (["montecarlo", "--seed", "-5", "--runs", "2"], ["--seed", "[0, 2**63 - 1]", "-5"]),
    (["montecarlo", "--runs", "1000000000"], ["--runs", "[1, 1e+06]", "1000000000"]),
    (["montecarlo", "--runs", "0"], ["--runs", "[1, 1e+06]"]),
    (["montecarlo", "--runs", "4", "--chunks", "5"], ["--chunks", "[1, 4]"]),
    (["montecarlo", "--runs", "2", "--workers", "1000"], ["--workers", "CPU cores", "1000"]),
    (["montecarlo", "--runs", "2", "--processes", "1000"], ["--processes", "CPU cores", "1000"]),
    (["montecarlo", "--runs", "2", "--processes", "0"], ["--processes", "CPU cores", "0"]),
    (["montecarlo", "--runs", "2", "--workers", "1", "--processes", "2"], ["--processes", "in-process", "Dask", "2"]),
    (["margins", "--workers", "1000"], ["--workers", "CPU cores", "1000"]),
    (["margins", "--rounds", "1000"], ["--rounds", "[1, 12]", "1000"]),
    (["margins", "--duration", "1e308"], ["--duration", "at most 1e+08"]),
    (["tune", "--controller", "pd", "--seed", "-1"], ["--seed", "-1"]),
    (["tune", "--controller", "pd", "--trials", "1000000000"], ["--trials", "at most 1e+06", "1000000000"]),
    (["montecarlo", "--runs", "2", "--duration", "1e308"], ["--duration", "at most 1e+08"]),
    (["compare", "--fair", "--seed", "-1"], ["--seed", "-1"]),
]


@pytest.mark.parametrize("argv, needles", REFUSED, ids=[" ".join(a) for a, _ in REFUSED])
def test_a_count_or_size_beyond_its_cost_is_refused_before_work(capsys, bare, argv, needles):
    command, rest = argv[0], argv[1:]
    target = "two_link_arm" if command == "check" else bare
    extra = ["--transient", "0"] if command in ("run", "montecarlo") and "--transient" not in rest else []
    rc, out, err = run_cli(capsys, command, target, *rest, *extra)
    line = one_line_error(rc, err, *needles)
    numpy_text = ("expected non-negative integer", "negative dimensions", "array is too big",
                  "cannot convert float infinity", "Maximum allowed size")
    assert not any(t in line for t in numpy_text), line


def test_workers_above_the_cores_need_a_scheduler_address():
    from adaptive_rb._limits import check_workers, cores

    assert check_workers("--workers", cores()) == cores()
    with pytest.raises(ValueError, match="CPU cores"):
        check_workers("--workers", cores() + 1, scheduler="local")
    assert check_workers("--workers", 1000, scheduler="tcp://10.0.0.1:8786") == 1000


def test_the_delay_ring_returns_the_command_whole_periods_back():
    """The delay's buffer is a ring (O(n) a period, whatever its length): through its wrap-around it gives
    the command ``periods + 1`` back before the fraction's switch and ``periods`` back after it."""
    from adaptive_rb.plant import Plant
    from adaptive_rb.plant.transmission import InputDelay
    from adaptive_rb.presets import load_robot

    robot = load_robot("xy_table")
    T = 1e-3
    for periods in (1, 5, 100_000):
        plant = Plant(robot, delay=InputDelay(periods * T + 0.4 * T, T, 2))
        drive = plant.drive
        drive.reset()
        for k in range(periods + 3):  # command k is k + 1 on joint 0, -(k + 1) on joint 1
            drive.command(np.array([k + 1.0, -(k + 1.0)]))
            segs = drive._segments(T)
            drive._elapsed += T
            # the fraction 0.4 T splits the period: first the command periods + 1 back, then periods back
            lags = [periods + 1, periods]
            for (length, cmd), lag in zip(segs, lags):
                want = k + 1.0 - lag if k - lag >= 0 else 0.0
                assert cmd[0] == want and cmd[1] == -want, (periods, k, cmd, want)
            assert [round(s / T, 9) for s, _ in segs] == [0.4, 0.6]
            if k > 8 and periods > 100:
                break


def test_diagnostics_beyond_the_memory_are_refused_at_the_first_step(xy_table):
    from adaptive_rb.plant import Plant
    from adaptive_rb.reference import Hold
    from adaptive_rb.simulate import simulate

    class Hoarder:
        def __init__(self, n_joints, dt):
            self.n_joints, self.dt = n_joints, dt
            self.diagnostics = {"history": np.zeros((4000, 4000))}  # 128 MB a step

        def reset(self):
            pass

        def update(self, t, q, v, ref):
            return np.zeros(self.n_joints)

    with pytest.raises(ValueError, match=r"diagnostics .*'history' of shape \(4000, 4000\).* GiB"):
        simulate(Plant(xy_table), Hoarder(2, 1e-3), Hold(np.zeros(2)), 100.0, control_dt=1e-3, progress=False)


def test_a_diagnostic_that_changes_shape_is_named(xy_table):
    from adaptive_rb.plant import Plant
    from adaptive_rb.reference import Hold
    from adaptive_rb.simulate import simulate

    class Grower:
        def __init__(self, n_joints, dt):
            self.n_joints, self.dt, self.k = n_joints, dt, 0
            self.diagnostics = {"trace": np.zeros(1)}

        def reset(self):
            self.k = 0

        def update(self, t, q, v, ref):
            self.k += 1
            self.diagnostics = {"trace": np.zeros(self.k)}
            return np.zeros(self.n_joints)

    with pytest.raises(ValueError, match=r"diagnostics\['trace'\] has shape \(\d+,\) at step \d+, but \(1,\)"):
        simulate(Plant(xy_table), Grower(2, 1e-3), Hold(np.zeros(2)), 0.01, control_dt=1e-3, progress=False)


# -------------------------------------------------------------- 5. settings that quietly switch off
def test_a_very_slow_current_loop_is_not_an_ideal_one(xy_table):
    """τ̇_m = ω_c (τ_cmd − τ_m) with ω_c = 2π·1e-300 Hz: τ_m stays at 0 over 0.1 s, so a constant 100 N
    command does not move the frictionless axis; an ideal loop moves it by ½ (u/m) t² at once.
    (The segment mean (1 − e^{−ωs})/(ωs) was 0/x = 0 below ωs ~ 1e-16: the command passed at once.)"""
    from adaptive_rb.plant import Plant
    from adaptive_rb.plant.transmission import CurrentLoop

    T, steps = 1e-3, 100
    u = np.array([100.0, 0.0])
    moved = {}
    for label, loop in (("slow", CurrentLoop(1e-300, 2)), ("ideal", CurrentLoop(np.inf, 2)),
                        ("50 Hz", CurrentLoop(50.0, 2))):
        plant = Plant(xy_table, current_loop=loop)
        drive = plant.drive
        drive.reset()
        state = drive.initial_state(np.zeros(2), np.zeros(2))
        for _ in range(steps):
            drive.command(u)
            state, _ = drive.step(state, u, T)
        moved[label] = float(state.q[0])
    assert abs(moved["slow"]) < 1e-12, moved  # τ_m ≤ ω_c t u = 6e-298 N: nothing moves
    assert moved["ideal"] > 0 and 0 < moved["50 Hz"] < moved["ideal"], moved  # a real lag: in between


def test_a_current_loop_slower_than_the_run_is_refused(bare_preset):
    with pytest.raises(ValueError, match=r"bandwidth = 1e-300 Hz at joint 'x' .*>= 1/\(2π duration\)"):
        bare_preset.with_overrides({"plant.current_loop.bandwidth": 1e-300})
    with pytest.raises(ValueError, match=r"plant.current_loop.bandwidth = 1 Hz at joint 'y'"):
        bare_preset.with_overrides({"plant.current_loop.bandwidth": [1000.0, 1.0]})
    assert bare_preset.with_overrides({"plant.current_loop.bandwidth": [1000.0, np.inf]}).build_plant().drive


ARM = str(data_dir("urdf") / "two_link_arm.urdf")


def _arm_preset(tmp_path, extra: str, name="arm.toml") -> str:
    path = tmp_path / name
    path.write_text(f'[robot]\nsource = "{ARM}"\n[plant.friction]\nmodel = "none"\n[reference]\nkind = "hold"\n'
                    f'goal = [0.0, 0.0]\n[simulation]\nduration = 0.5\ntransient = 0.1\n[controllers.pd]\n'
                    f'kp = 10.0\nkd = 1.0\n' + extra)
    return str(path)


def test_an_empty_stops_table_turns_the_stops_on(tmp_path):
    plain = load_preset(_arm_preset(tmp_path, "", "plain.toml")).build_plant()
    empty = load_preset(_arm_preset(tmp_path, "[plant.stops]\n", "empty.toml")).build_plant()
    assert plain.joint_limits == "none"
    assert empty.joint_limits == "stop" and empty.restitution == 0.0  # the schema's default e = 0


def test_stops_on_a_robot_without_limits_are_refused(tmp_path):
    urdf = (tmp_path / "free.urdf")
    urdf.write_text(open(ARM).read().replace('type="revolute"', 'type="continuous"'))
    path = tmp_path / "free.toml"
    path.write_text(f'[robot]\nsource = "{urdf}"\n[plant.friction]\nmodel = "none"\n[plant.stops]\n'
                    f'[simulation]\nduration = 0.1\n')
    with pytest.raises(ValueError, match="plant.stops: the robot has no finite position limit"):
        load_preset(path)


def test_margins_refuses_a_plant_with_stops(tmp_path, capsys):
    rc, out, err = run_cli(capsys, "margins", _arm_preset(tmp_path, "[plant.stops]\nrestitution = 0.5\n"),
                           "--controllers", "pd")
    one_line_error(rc, err, "plant.stops is set", "remove [plant.stops]")


@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_init_of_a_name_that_is_also_a_preset_says_which_robot(capsys):
    rc, out, err = run_cli(capsys, "init", "ur5")
    assert rc == 0, err
    note = "'ur5' is also a shipped preset (robots/ur5.toml"
    assert note in err and "example-robot-data's 'ur5' model" in err
    assert note in out  # and in the file's header
