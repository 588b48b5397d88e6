"""Nested controller configuration ([controllers.NAME.TERM] tables) and the resolved SI gains in every log.

The term tables are a second spelling of the flat gain keys (``[controllers.robust_adaptive.funnel] final``
is ``funnel_final``): these tests check that both spellings build the same controller, that a nested key
reaches the law it names (the funnel's ε_∞, the bound estimator's σ), that every mistake is refused at
load with the file and the dotted key, and that the gains that ran (model-scaled or not) travel with
the log, its .npz and the CLI's JSON.
"""
import dataclasses
import json
import tomllib
import warnings

import numpy as np
import pytest

from adaptive_rb import terms
from adaptive_rb.cli import main
from adaptive_rb.controllers import controller_defaults, make_controller
from adaptive_rb.defaults import preset_toml
from adaptive_rb.experiments import prepare
from adaptive_rb.log import SimResult
from adaptive_rb.model import data_dir
from adaptive_rb.presets import _plain, load_preset, preset_names, term_keys, term_tables

URDF = data_dir("urdf") / "two_link_arm.urdf"
BASE = f"""
[robot]
source = "{URDF}"
[reference]
kind = "sinusoid"
amplitude = [0.1, 0.15]
frequency = [0.4, 0.4]
[simulation]
duration = 0.2
"""
ADAPTIVE = """
[controllers.adaptive]
slope = 10.0
feedback_gain = [20.0, 3.0]
"""


def write(tmp_path, text, name="p.toml"):
    path = tmp_path / name
    path.write_text(BASE + text)
    return path


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # SI tables without every primary gain warn
        yield


# ------------------------------------------------------------------ the mapping
def test_term_tables_are_declared_on_the_term_classes():
    assert term_tables() == terms.TABLES == ("bound", "deadzone", "finite_time", "friction", "funnel")
    keys = term_keys("robust_adaptive")
    assert keys["funnel"]["final"] == "funnel_final" and keys["finite_time"]["exponent"] == "finite_time_exponent"
    assert keys["deadzone"]["initial_right"] == "deadzone_initial_right"
    assert term_keys("pd") == {} and term_keys("sliding_mode") == {"deadzone": {"right": "deadzone_right",
                                                                                "left": "deadzone_left"}}
    for name in ("robust_adaptive", "passivity_robust_adaptive", "model_based"):  # every prefixed SI key maps
        prefixed = {k for k in controller_defaults(name) if any(k.startswith(t + "_") for t in term_tables())}
        assert prefixed == {flat for keys in term_keys(name).values() for flat in keys.values()}


TABLED = (terms.BoundAdaptation, terms.FiniteTimeTerm, terms.FrictionCompensator, terms.DeadzoneInverse,
          terms.FunnelBoundary, terms.FunnelCompensator)


@pytest.mark.parametrize("cls", TABLED, ids=lambda c: c.__name__)
def test_a_term_table_names_fields_whose_defaults_the_registry_repeats(cls):
    """Each (field, key) of TABLE_KEYS is a field of the term, and the gain TABLE_KEY is a gain of
    robust_adaptive whose default is the field's: the table's facts agree with the class."""
    fields = {f.name: f.default for f in dataclasses.fields(cls)}
    gains = controller_defaults("robust_adaptive")
    assert cls.TABLE in term_tables() and cls.TABLE_KEYS
    for field, key in cls.TABLE_KEYS:
        flat = f"{cls.TABLE}_{key}"
        assert field in fields and flat in gains, (field, flat)
        assert term_keys("robust_adaptive")[cls.TABLE][key] == flat
        default, given = fields[field], gains[flat]
        assert (default is None and given is None) or np.all(np.asarray(default) == np.asarray(given)), flat


def test_from_gains_builds_by_keyword_and_refuses_a_missing_or_doubled_gain():
    g = {"funnel_final": 0.002, "funnel_decay_rate": 3.0, "funnel_initial": 0.5}
    boundary = terms.from_gains(terms.FunnelBoundary, 2, g)
    np.testing.assert_array_equal(boundary.final, [0.002, 0.002])
    np.testing.assert_array_equal(boundary.decay_rate, [3.0, 3.0])
    np.testing.assert_array_equal(boundary.initial, [0.5, 0.5])
    with pytest.raises(KeyError, match=r"FunnelBoundary.decay_rate: the gain table has no 'funnel_decay_rate'"):
        terms.from_gains(terms.FunnelBoundary, 2, {"funnel_final": 0.002, "funnel_initial": None})
    with pytest.raises(TypeError, match=r"FunnelBoundary: \['final'\] given both by the gain table and as keywords"):
        terms.from_gains(terms.FunnelBoundary, 2, g, final=0.1)


def test_nested_and_flat_tables_build_the_same_controller(tmp_path):
    nested = load_preset(write(tmp_path, ADAPTIVE + """
[controllers.robust_adaptive]
extends = "adaptive"
[controllers.robust_adaptive.funnel]
final = 0.02
decay_rate = 3.0
initial_gain = [1.0, 0.5]
[controllers.robust_adaptive.bound]
leakage = [[0.5, 0.05, 0.05, 0.05], [4.0, 0.05, 0.05, 0.05]]
""", "nested.toml"))
    flat = load_preset(write(tmp_path, ADAPTIVE + """
[controllers.robust_adaptive]
extends = "adaptive"
funnel_final = 0.02
funnel_decay_rate = 3.0
funnel_initial_gain = [1.0, 0.5]
bound_leakage = [[0.5, 0.05, 0.05, 0.05], [4.0, 0.05, 0.05, 0.05]]
""", "flat.toml"))
    assert nested.gains("robust_adaptive") == flat.gains("robust_adaptive")
    a, b = nested.build_controller("robust_adaptive"), flat.build_controller("robust_adaptive")
    np.testing.assert_array_equal(a.funnel.boundary.final, [0.02, 0.02])
    np.testing.assert_array_equal(a.funnel.boundary.decay_rate, b.funnel.boundary.decay_rate)
    np.testing.assert_array_equal(a.bounds.leakage, b.bounds.leakage)
    assert a.bounds.leakage[1, 0] == 4.0
    assert _plain(dict(a.gains_in_use)) == _plain(dict(b.gains_in_use))


def test_extends_merges_term_tables_key_by_key(tmp_path):
    p = load_preset(write(tmp_path, ADAPTIVE + """
[controllers.adaptive.bound]
adaptation_rate = 0.5
leakage = 0.2
[controllers.robust_adaptive]
extends = "adaptive"
[controllers.robust_adaptive.bound]
leakage = 0.3
"""))
    g = p.gains("robust_adaptive")
    assert g["bound_adaptation_rate"] == 0.5 and g["bound_leakage"] == 0.3 and g["feedback_gain"] == [20.0, 3.0]
    ctrl = p.build_controller("robust_adaptive")
    np.testing.assert_array_equal(ctrl.bounds.leakage, np.full((2, 4), 0.3))
    np.testing.assert_array_equal(ctrl.bounds.adaptation_rate, np.full((2, 4), 0.5))
    np.testing.assert_array_equal(p.build_controller("adaptive").bounds.leakage, np.full((2, 4), 0.2))


# ---------------------------------------------------------------- refusals at load
@pytest.mark.parametrize("text, match", [
    ("[controllers.robust_adaptive]\nfunnel_final = 0.1\n[controllers.robust_adaptive.funnel]\nfinal = 0.2\n",
     r"controllers\.robust_adaptive\.funnel\.final and controllers\.robust_adaptive\.funnel_final are the same "
     r"gain, given twice"),
    ("[controllers.robust_adaptive.funnel]\nfinall = 0.2\n",
     r"^preset '.*p\.toml': unknown key 'controllers\.robust_adaptive\.funnel\.finall'; did you mean "
     r"'controllers\.robust_adaptive\.funnel\.final'\? Valid: .*controllers\.robust_adaptive\.funnel\.decay_rate"),
    ("[controllers.robust_adaptive.funnel]\ngain_ratio = 2.0\n",  # a knob stays flat, and the message says so
     r"'controllers\.robust_adaptive\.funnel\.gain_ratio'.*knobs .* stay in \[controllers\.robust_adaptive\]"),
    ("[controllers.robust_adaptive.funel]\nfinal = 0.2\n",
     r"^preset '.*p\.toml': unknown term table of 'robust_adaptive': 'controllers\.robust_adaptive\.funel'; "
     r"did you mean 'controllers\.robust_adaptive\.funnel'"),
    ("[controllers.adaptive.funnel]\nfinal = 0.2\n",  # adaptive has no funnel
     r"unknown term table of 'adaptive'.*'controllers\.adaptive\.funnel'"),
    ("[controllers.robust_adaptive.funnel]\nfinal = -1.0\n",  # the value, with the key as written
     r"preset '.*p\.toml': controllers\.robust_adaptive\.funnel\.final = -1\.0 is invalid: .*must be > 0"),
])
def test_a_bad_term_table_is_refused_with_the_file_and_the_dotted_key(tmp_path, text, match):
    with pytest.raises(ValueError, match=match):
        load_preset(write(tmp_path, text))


# ------------------------------------------------------------------ --set
def test_set_a_nested_key_reaches_the_controller_and_replaces_the_flat_one(tmp_path):
    flat = load_preset(write(tmp_path, ADAPTIVE + "[controllers.robust_adaptive]\nfunnel_final = 0.05\n"))
    moved = flat.with_overrides(["controllers.robust_adaptive.funnel.final=0.002"])
    assert moved.gains("robust_adaptive")["funnel_final"] == 0.002  # not refused as given twice
    np.testing.assert_array_equal(moved.build_controller("robust_adaptive").funnel.boundary.final, [0.002] * 2)
    np.testing.assert_array_equal(flat.build_controller("robust_adaptive").funnel.boundary.final, [0.05] * 2)
    back = moved.with_overrides(["controllers.robust_adaptive.funnel_final=0.004"])  # and the other way round
    assert back.gains("robust_adaptive")["funnel_final"] == 0.004
    table = moved.with_overrides(['controllers.robust_adaptive.funnel={decay_rate=4.0, leakage=0.5}'])
    assert {k: table.gains("robust_adaptive")[k] for k in ("funnel_final", "funnel_decay_rate", "funnel_leakage")} \
        == {"funnel_final": 0.002, "funnel_decay_rate": 4.0, "funnel_leakage": 0.5}
    with pytest.raises(ValueError, match=r"unknown key of \[controllers\.robust_adaptive\.funnel\] in --set "
                                         r"'controllers\.robust_adaptive\.funnel\.finall': 'finall'; did you mean "
                                         r"'final'"):
        flat.with_overrides(["controllers.robust_adaptive.funnel.finall=0.002"])
    with pytest.raises(ValueError, match=r"funnel\.final = -0\.002 is invalid"):
        flat.with_overrides(["controllers.robust_adaptive.funnel.final=-0.002"])


def test_set_a_nested_key_on_a_shipped_preset_changes_the_matched_gain():
    """adaptive_gain_matched runs Γ + ρ̂(0)/ε_∞ of robust_adaptive's table: a new ε_∞ must move it."""
    p = prepare("two_link_arm")
    g = p.build_controller("adaptive_gain_matched").gains_in_use
    np.testing.assert_allclose(g["feedback_gain"], np.array([20.0, 3.0]) + np.array([10.0, 1.6]) / 0.4)
    q = p.with_overrides(["controllers.robust_adaptive.funnel.final=0.8"])
    np.testing.assert_allclose(q.build_controller("adaptive_gain_matched").gains_in_use["feedback_gain"],
                               np.array([20.0, 3.0]) + np.array([10.0, 1.6]) / 0.8)


# ------------------------------------------------------------------ shipped presets and the writer
def test_shipped_presets_write_every_term_gain_in_its_table():
    for name in preset_names():
        ctrls = tomllib.loads((data_dir("robots") / f"{name}.toml").read_text()).get("controllers", {})
        for cname, table in ctrls.items():
            flat = {f for keys in term_keys(cname).values() for f in keys.values()}
            assert not flat & set(table), f"{name}: [controllers.{cname}] writes {sorted(flat & set(table))} flat"


def test_the_writer_nests_term_gains_and_they_load_back_the_same(tmp_path):
    flat = {"slope": 10.0, "feedback_gain": [20.0, 3.0], "funnel_final": 0.02, "funnel_gain_ratio": 2.0,
            "bound_leakage": 0.3}
    data = tomllib.loads(BASE)
    data["controllers"] = {"robust_adaptive": dict(flat)}
    text = preset_toml(data, comments={"controllers.robust_adaptive.funnel_final": "ε_∞"})
    back = tomllib.loads(text)["controllers"]["robust_adaptive"]
    assert back == {"slope": 10.0, "feedback_gain": [20.0, 3.0], "funnel_gain_ratio": 2.0,
                    "funnel": {"final": 0.02}, "bound": {"leakage": 0.3}}
    assert "final = 0.02  # ε_∞" in text
    path = tmp_path / "written.toml"
    path.write_text(text)
    assert load_preset(path).gains("robust_adaptive") == flat


# ------------------------------------------------------------------ the gains in use
def test_gains_in_use_are_read_only_and_are_what_the_law_uses():
    ctrl = make_controller("robust_adaptive", 2, 1e-3, slope=10.0, feedback_gain=[20.0, 3.0], funnel_final=0.05)
    g = ctrl.gains_in_use
    assert set(g) == set(controller_defaults("robust_adaptive"))
    np.testing.assert_array_equal(ctrl.funnel.boundary.final, np.broadcast_to(g["funnel_final"], (2,)))
    with pytest.raises(TypeError):
        g["slope"] = 1.0
    assert g["feedback_gain"] == (20.0, 3.0)  # a list given is kept as a tuple
    zero_d = make_controller("adaptive", 2, 1e-3, slope=np.array(10.0), feedback_gain=np.float64(20.0))
    assert _plain(dict(zero_d.gains_in_use))["slope"] == 10.0  # a 0-d array is a number in the log


def test_a_default_preset_run_records_the_scaled_gains_in_meta_npz_and_json(tmp_path, capsys):
    """No gains in the preset: the JSON's Γ is the model-scaled one the controller ran with."""
    p = prepare(str(URDF), duration=0.2, transient=0.05)
    assert p.gains("robust_adaptive") == {}
    ctrl = p.build_controller("robust_adaptive")
    gamma = np.asarray(ctrl.feedback.feedback_gain)
    assert not np.allclose(gamma, controller_defaults("robust_adaptive")["feedback_gain"])  # scaled, not 10
    res = p.simulate("robust_adaptive", progress=False)
    np.testing.assert_allclose(res.meta["gains_in_use"]["feedback_gain"], gamma, rtol=1e-12)
    np.testing.assert_allclose(res.meta["gains_in_use"]["slope"], ctrl.surface.slope, rtol=1e-12)
    assert isinstance(res.meta["gains_in_use"]["feedback_gain"], list)
    res.save(tmp_path / "run.npz")
    assert SimResult.load(tmp_path / "run.npz").meta["gains_in_use"] == res.meta["gains_in_use"]
    rc = main(["run", str(URDF), "--controller", "robust_adaptive", "--duration", "0.2", "--transient", "0.05",
               "--json", "--no-progress"])
    payload = json.loads(capsys.readouterr().out)
    assert rc in (0, 1)
    np.testing.assert_allclose(payload["controllers"]["robust_adaptive"]["gains_in_use"]["feedback_gain"], gamma,
                               rtol=1e-12)


@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_init_output_loads_back_to_the_same_gains_in_use(tmp_path, capsys):
    out = tmp_path / "arm.toml"
    assert main(["init", str(URDF), "-o", str(out)]) == 0
    capsys.readouterr()
    written, derived = load_preset(out), prepare(str(URDF))
    for name in ("pd", "robust_adaptive"):
        assert _plain(dict(written.build_controller(name).gains_in_use)) == \
            _plain(dict(derived.build_controller(name).gains_in_use))
