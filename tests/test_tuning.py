"""The tuner (adaptive_rb.tuning): budget constraint, reproducibility, cache, the written TOML."""
from __future__ import annotations

import argparse
import math
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

from adaptive_rb import tuning
from adaptive_rb.presets import load_preset
from adaptive_rb.tuning import Budget, fair_compare, plot_pareto, search_space, tune, with_tuned

# tiny settings: 0.5 s runs, 4 trials in one batch, nominal + 1 perturbed plant (about a second each)
FAST = dict(trials=4, batch=4, plants=1, perturb=0.3, duration=0.5, transient=0.1, reversals=0, progress=False)


@pytest.fixture(scope="module")
def arm():
    return load_preset("two_link_arm")


@pytest.fixture(scope="module")
def free_run(arm):
    """robust_adaptive tuned without a budget: the trials' chattering spread sets the budgets below."""
    return tune(arm, "robust_adaptive", None, seed=3, **FAST)


def test_budget_parse_and_refusals():
    assert Budget.parse("chattering=5000").value == (5000.0,)
    assert Budget.parse("effort = 12, 6").per_joint(2).tolist() == [12.0, 6.0]
    with pytest.raises(ValueError, match="unknown --budget kind 'chatter'; did you mean 'chattering'"):
        Budget.parse("chatter=5")
    with pytest.raises(ValueError, match=r"Budget.value \(chattering\) must be finite and > 0.*-1"):
        Budget.parse("chattering=-1")
    with pytest.raises(ValueError, match="KIND=X"):
        Budget.parse("5000")
    with pytest.raises(ValueError, match=r"must be a scalar or have 2 entries \(one per joint\); got 3"):
        Budget("effort", (1, 2, 3)).per_joint(2)


def test_refusals(arm):
    with pytest.raises(ValueError, match="unknown controller 'robust_adaptve'; did you mean 'robust_adaptive'"):
        tune(arm, "robust_adaptve", None, **FAST)
    with pytest.raises(ValueError, match="tune.trials must be an integer >= 1; got 0"):
        tune(arm, "pd", None, **{**FAST, "trials": 0})
    with pytest.raises(ValueError, match=r"tune.perturb must be in \[0, 1\); got 1.0"):
        tune(arm, "pd", None, **{**FAST, "perturb": 1.0})
    with pytest.raises(ValueError, match="one per joint"):
        tune(arm, "pd", "chattering=1,2,3", **FAST)


def test_metered_chattering_is_metrics_chattering(arm):
    """The online total variation equals metrics.chattering's Σ|Δu|/(samples·T) on the logged command."""
    from adaptive_rb.batch import simulate_batch

    draws = tuning._plants(arm, 1, 0.3, 0)
    plant = draws.batch_plant(arm)
    ctrl = tuning._Metered(tuning._build(arm, "robust_adaptive", arm.gains("robust_adaptive"), arm.build_plant()),
                           0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = simulate_batch(plant, [ctrl], arm.build_reference(), 0.4, transient=0.1, record=True)
    u = res.trace["u"]  # (N, B, n)
    dt = arm.simulation["control_dt"]
    window = u[100:]  # t = k·T >= 0.1 s
    expected = np.abs(np.diff(window, axis=0)).sum(axis=0) / (window.shape[0] * dt)
    assert np.all(expected > 0)
    np.testing.assert_allclose(ctrl.chattering(dt), expected, rtol=1e-12)


@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_the_best_respects_a_binding_budget(arm, free_run):
    # a budget below the chattering of the unconstrained best: the tuner must give up error for it
    free_best = free_run.best
    X = 0.7 * free_best.achieved
    res = tune(arm, "robust_adaptive", Budget("chattering", tuple(X)), seed=3, **{**FAST, "trials": 8})
    best = res.best
    achieved = np.max(best.chattering, axis=0)
    np.testing.assert_allclose(best.achieved, achieved)
    if res.status == "infeasible":
        assert not any(t.feasible for t in res.trials)
    else:
        assert np.all(achieved <= X * (1 + 1e-12)), (achieved, X)
        assert res.status == ("bound" if np.max(achieved / X) >= 0.9 else "slack")
        # every trial with a smaller error broke the budget
        for t in res.trials:
            if t.score < best.score:
                assert np.max(np.max(t.chattering, axis=0) / X) > 1.0
    # the unconstrained best itself is over this budget, so the constrained search must not return it
    assert np.max(free_best.achieved / X) > 1.0
    assert best.params != free_best.params or res.status == "infeasible"


@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_same_seed_same_result_other_seed_other_trials(arm, free_run):
    again = tune(arm, "robust_adaptive", None, seed=3, **FAST)
    assert [t.params for t in again.trials] == [t.params for t in free_run.trials]
    assert again.best.table == free_run.best.table
    np.testing.assert_array_equal(again.best.rms_error, free_run.best.rms_error)
    other = tune(arm, "robust_adaptive", None, seed=4, **FAST)
    # trial 0 is the default knobs in every run; the sampled ones follow the seed
    assert other.trials[0].params == free_run.trials[0].params
    assert [t.params for t in other.trials[1:]] != [t.params for t in free_run.trials[1:]]


@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_fair_compare_cache_returns_the_same_without_running(arm, tmp_path):
    names = ["pd", "dob"]
    kw = dict(trials=3, batch=3, duration=0.5, transient=0.1, compare_duration=0.5, compare_transient=0.1,
              reversals=0, progress=False)
    before = tuning.EVALUATIONS
    comp1, rep1 = fair_compare(arm, names, "chattering=300,100", 1, 0.3, 0, tmp_path, **kw)
    ran = tuning.EVALUATIONS - before
    assert ran == 2 * 3 + 1  # 3 trials each, plus pd's preset table as the reference (dob has none here)
    assert len(list(tmp_path.glob("*.json"))) == 2
    mid = tuning.EVALUATIONS
    comp2, rep2 = fair_compare(arm, names, "chattering=300,100", 1, 0.3, 0, tmp_path, **kw)
    assert tuning.EVALUATIONS == mid, "the cache was not used"
    for name in names:
        assert rep2[name].cached and not rep1[name].cached
        assert rep2[name].table == rep1[name].table
        assert rep2[name].status == rep1[name].status
        np.testing.assert_array_equal(rep2[name].best.chattering, rep1[name].best.chattering)
        assert comp2.outcomes[name].metrics["rms_error"] == comp1.outcomes[name].metrics["rms_error"]
    # another budget is another key: it runs again
    fair_compare(arm, ["pd"], "chattering=200,100", 1, 0.3, 0, tmp_path, **kw)
    assert tuning.EVALUATIONS > mid
    # the report carries what the docs need; the figure is object-oriented (no pyplot)
    from matplotlib.figure import Figure

    fig = plot_pareto(rep1, units=["rad", "rad"])
    assert isinstance(fig, Figure) and len(fig.axes) == 2
    s = rep1["pd"].summary()
    assert s["budget"] == {"kind": "chattering", "value": [300.0, 100.0]}
    assert len(s["trials"]) == 3 and {"rms_error_worst", "chattering_worst"} <= set(s["trials"][0])


def test_knobless_controller_searches_its_si_gains_around_the_model_defaults(arm):
    dims = search_space(arm, "dob")
    assert [d.key for d in dims] == ["control_bandwidth", "observer_bandwidth"]
    T = arm.simulation["control_dt"]
    assert all(d.kind == "si" for d in dims)
    np.testing.assert_allclose(dims[0].base, 0.05 / T)  # dob's documented defaults
    np.testing.assert_allclose(dims[1].base, 0.1 / T)
    res = tune(arm, "dob", None, seed=0, **{**FAST, "trials": 2, "batch": 2})
    assert res.trials[0].table["control_bandwidth"] == pytest.approx(0.05 / T)  # trial 0: the base point


def test_written_toml_loads_back_as_a_preset_table(arm, tmp_path):
    from adaptive_rb.defaults import preset_toml
    from adaptive_rb.presets import load_preset as load

    sub = argparse.ArgumentParser().add_subparsers()
    parser = tuning.add_subparser(sub)
    out = tmp_path / "tuned.toml"
    args = parser.parse_args(["two_link_arm", "--controller", "robust_adaptive", "--budget", "chattering=400",
                              "--trials", "3", "--batch", "3", "--plants", "1", "--duration", "0.5",
                              "--transient", "0.1", "--reversals", "0", "-o", str(out)])
    assert tuning.main(args) in (0, 1)
    table = tomllib.loads(out.read_text())["controllers"]["robust_adaptive"]
    assert {"bandwidth", "feedback_ratio", "funnel_gain_ratio"} <= set(table)
    tuned = with_tuned(arm, {"robust_adaptive": table})  # validated as a preset's table
    # the same table in a preset file of its own loads through presets' validation too
    data = arm.to_dict()
    data["robot"]["source"] = arm.robot_source()
    data["controllers"] = {"robust_adaptive": table}
    path = tmp_path / "arm_tuned.toml"
    path.write_text(preset_toml(data))
    loaded = load(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        a = tuned.build_controller("robust_adaptive")
        b = loaded.build_controller("robust_adaptive")
    gain = a.feedback.feedback_gain
    assert np.all(np.isfinite(gain))
    np.testing.assert_allclose(gain, b.feedback.feedback_gain)
    assert not math.isclose(float(gain[0]), 20.0)  # the preset's SI Γ (20) is not what runs: the knobs are
    np.testing.assert_allclose(a.surface.slope, table["bandwidth"])


def test_a_diverged_trial_round_trips_through_strict_json():
    """NaN metrics of a diverged run (inside arrays) are cached as null and read back as NaN / inf."""
    import json

    from adaptive_rb.tuning import Trial

    t = Trial(5, {"bandwidth": 20.0}, {"bandwidth": 20.0}, np.array([[np.nan, 1e-3]]), np.zeros((1, 2)),
              np.zeros((1, 2)), float("inf"), np.array([np.nan, 2.0]), float("inf"), diverged=1, error="diverged")
    back = Trial.from_dict(json.loads(json.dumps(t.to_dict(), allow_nan=False)))
    assert back.score == float("inf") and back.ratio == float("inf") and not back.feasible
    np.testing.assert_array_equal(back.rms_error, t.rms_error)
    np.testing.assert_array_equal(back.achieved, t.achieved)


@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_compare_fair_defaults_to_robust_adaptives_chattering_at_the_presets_gains(arm, tmp_path, capsys,
                                                                                   monkeypatch):
    """``compare --fair`` without --budget: the budget is the funnel's own chattering (the claim's question)."""
    import json

    from adaptive_rb.cli import main
    from adaptive_rb.metrics import chattering

    monkeypatch.setenv(tuning.CACHE_ENV, str(tmp_path))
    budget = tuning.reference_budget(arm, "robust_adaptive", 0.5, 0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = arm.simulate("robust_adaptive", duration=0.5, progress=False)
    np.testing.assert_allclose(budget.value, chattering(res, 0.1), rtol=1e-3)  # rounded to 4 digits
    assert budget.kind == "chattering" and min(budget.value) > 0
    code = main(["compare", "two_link_arm", "--fair", "--controllers", "pd", "--trials", "2", "--plants", "0",
                 "--tune-duration", "0.5", "--reversals", "0", "--set", "simulation.duration=0.5", "--set",
                 "simulation.transient=0.1", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code in (0, 1)
    assert out["fair"]["pd"]["budget"] == {"kind": "chattering", "value": list(budget.value)}


def test_the_cache_folder_follows_the_environment(tmp_path, monkeypatch):
    """$ADAPTIVE_RB_CACHE_DIR moves the cache at call time (a module constant bound as a default did not)."""
    monkeypatch.setenv(tuning.CACHE_ENV, str(tmp_path / "c"))
    assert tuning.default_cache_dir() == tmp_path / "c"
    monkeypatch.delenv(tuning.CACHE_ENV)
    assert tuning.default_cache_dir() == Path("~/.cache/adaptive_rb/tuning").expanduser()


def test_a_write_under_home_fails_the_test():
    """The suite's guard (conftest): the library's writer refuses a path under HOME outside the tmp folders."""
    from adaptive_rb._atomic import write_text

    target = Path.home() / ".cache" / "adaptive_rb" / "guard-probe.txt"
    with pytest.raises(AssertionError, match="under HOME"):
        write_text(target, "x")
    assert not target.exists()


def _same_gains(a, b) -> bool:
    if set(a) != set(b):
        return False
    for key in a:
        x, y = a[key], b[key]
        if isinstance(x, (str, bool, type(None))) or isinstance(y, (str, bool, type(None))):
            if x != y:
                return False
        elif isinstance(x, tuple) and x and isinstance(x[0], str):
            if tuple(x) != tuple(y):
                return False
        elif not np.array_equal(np.asarray(x, dtype=float), np.asarray(y, dtype=float)):
            return False
    return True


def _study_tables(preset: str) -> dict:
    import json

    path = Path(__file__).resolve().parent.parent / "docs" / f"fair_comparison_{preset}.json"
    return {c: t["table"] for c, t in json.loads(path.read_text())["presets"][preset]["tuning"].items()}


@pytest.mark.parametrize("preset", ["xy_table", "two_link_arm"])
def test_every_tuned_table_of_the_study_is_built_by_make_controller_as_the_tuner_built_it(preset):
    """docs/fair_comparison_*.json: every tuned table, compositions included, rebuilt by anyone with
    make_controller(NAME, n, dt, robot=..., plant_truth=..., reference=..., **table) gives the SI gains the tuner
    evaluated (tuning._build, i.e. Preset.build_controller), key by key and bit for bit."""
    from adaptive_rb.controllers import make_controller

    p = load_preset(preset)
    tables = _study_tables(preset)
    assert {"robust_adaptive", "adaptive_gain_matched", "dob", "adrc", "eso_compensated"} <= set(tables)
    plant = p.build_plant()
    for name, table in tables.items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            tuned = tuning._build(p, name, table, plant).gains_in_use
            mine = make_controller(name, p.n_joints, p.simulation["control_dt"], robot=plant.robot, plant_truth=plant,
                                   reference=p.build_reference(), **table).gains_in_use
        assert _same_gains(tuned, mine), name


@pytest.mark.parametrize("name", ["robust_adaptive", pytest.param("adaptive_gain_matched", marks=pytest.mark.slow), "adrc"])
def test_a_tuned_table_runs_with_the_same_si_gains_under_tune_and_compare(name):
    """The study's tuned XY tables: the SI gains the tuner evaluated (tuning._build) are, key by key and bit
    for bit, those `compare` runs (the tuned tables written into the preset, Preset.build_controller)."""
    import json
    from pathlib import Path

    from adaptive_rb.controllers import make_controller

    xy = load_preset("xy_table")
    path = Path(__file__).resolve().parent.parent / "docs" / "fair_comparison_xy_table.json"
    table = json.loads(path.read_text())["presets"]["xy_table"]["tuning"][name]["table"]
    plant = xy.build_plant()
    tuned = tuning._build(xy, name, table, plant).gains_in_use
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        compared = with_tuned(xy, {name: table}).build_controller(name).gains_in_use
    assert _same_gains(tuned, compared)
    if name != "adrc":  # the old build (no reference) gave other gains: δ 0.165 against 1.05e-4 m/s
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            old = make_controller(name, 2, xy.simulation["control_dt"], robot=plant.robot, plant_truth=plant,
                                  **table).gains_in_use
        assert not _same_gains(tuned, old)


@pytest.mark.parametrize("value", ["1000", "nan"])
def test_a_tuning_window_longer_than_the_run_is_refused_not_clipped(value, capsys, tmp_path, monkeypatch):
    """--tune-duration above the preset's simulation.duration exits 2 naming the option, the rule and the value
    (it was clipped to the duration without a word), before any tuning run."""
    from adaptive_rb.cli import main

    monkeypatch.setenv(tuning.CACHE_ENV, str(tmp_path))
    code = main(["compare", "two_link_arm", "--fair", "--controllers", "pd", "--trials", "2", "--plants", "0",
                 "--tune-duration", value])
    err = capsys.readouterr().err
    assert code == 2
    assert "--tune-duration must be at most the preset's simulation.duration (30 s" in err and value in err
