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
    # kp 1e5 N/m (kd T / m ~ 0.2: stable sampled) against 1 N/m on a ~9 kg axis, 5 rad/s sinusoids: the stiff gains track far better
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
